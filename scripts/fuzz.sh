#!/usr/bin/env bash
# Benchmark-style fuzz run: CASES inputs (default 100000) for every target of tests/fuzz.rs
# (each wire type's validate, the TOML schema, URDF loading, PNG replay input), then a
# table of inputs, accepted, rejected, panics and wall time per target.
# DAPF_FUZZ_SEED (default 1) picks the seed; a failure prints its seed and case index.
# Usage: scripts/fuzz.sh [CASES]
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/deps.sh
cases="${1:-100000}"
log="$(mktemp)"
trap 'rm -f "$log"' EXIT
set +e
DAPF_FUZZ_CASES="$cases" cargo test --release --test fuzz -- --nocapture --test-threads=1 \
  2>&1 | tee "$log" | grep --line-buffered -E 'fuzz [a-z_0-9]+: |FAILED|panicked|^error'
status=${PIPESTATUS[0]}
set -e
echo
printf '%-24s %9s %9s %9s %7s %7s %9s\n' target inputs accepted rejected panics failed time_s
# fuzz <target>: N inputs, A accepted, R rejected, P panics, F failed checks, T s
# (libtest prints `test <name> ... ` before a test's own output, on the same line.)
sed -nE 's/^.*fuzz ([a-z_0-9]+): ([0-9]+) inputs, ([0-9]+) accepted, ([0-9]+) rejected, ([0-9]+) panics, ([0-9]+) failed checks, ([0-9.]+) s$/\1 \2 \3 \4 \5 \6 \7/p' "$log" |
  while read -r target n a r p f t; do
    printf '%-24s %9s %9s %9s %7s %7s %9s\n' "$target" "$n" "$a" "$r" "$p" "$f" "$t"
  done
if [ "$status" -ne 0 ]; then
  tail -n 40 "$log" >&2
  echo "fuzz: FAILED (the failing cases are printed above; inputs are saved in target/tmp/fuzz-failures)" >&2
fi
exit "$status"
