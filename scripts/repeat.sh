#!/usr/bin/env bash
# Runs `cargo test <args>` N times in a row and reports how many runs passed and how long
# each took; the output of a failed run is kept. Meant for flakiness hunts, not for CI:
#
#   scripts/repeat.sh 20 -- --release -p dapf --test supervisor -- --test-threads=1
#
# Options (before --): -x stops at the first failure.
# Exit status: 0 when every run passed, 1 otherwise, 2 on a usage error.
set -u

usage() {
    echo "usage: $0 N [-x] -- <cargo test arguments>" >&2
    exit 2
}

[ $# -ge 2 ] || usage
runs=$1
shift
[[ $runs =~ ^[1-9][0-9]*$ ]] || usage
stop_at_failure=0
while [ $# -gt 0 ] && [ "$1" != "--" ]; do
    case $1 in
        -x) stop_at_failure=1 ;;
        *) usage ;;
    esac
    shift
done
[ "${1:-}" = "--" ] || usage
shift

cd "$(dirname "$0")/.."
logs=$(mktemp -d /tmp/dapf-repeat.XXXXXX)
# Build first, so that the first run's time is the tests' own.
if ! cargo test --no-run "$@" >"$logs/build.log" 2>&1; then
    echo "build failed; see $logs/build.log" >&2
    exit 1
fi

passed=0
done_runs=0
times=()
for i in $(seq "$runs"); do
    begin=$(date +%s.%N)
    cargo test "$@" >"$logs/run$i.log" 2>&1
    status=$?
    end=$(date +%s.%N)
    t=$(awk -v a="$begin" -v b="$end" 'BEGIN { printf "%.3f", b - a }')
    times+=("$t")
    done_runs=$i
    if [ $status -eq 0 ]; then
        passed=$((passed + 1))
        printf 'run %d/%d: ok in %.1f s\n' "$i" "$runs" "$t"
        rm -f "$logs/run$i.log"
    else
        printf 'run %d/%d: FAILED (exit %d) in %.1f s; output in %s\n' \
            "$i" "$runs" "$status" "$t" "$logs/run$i.log"
        grep -E '^(test .* FAILED|---- .* ----|thread .* panicked)' "$logs/run$i.log" | sed 's/^/    /'
        [ $stop_at_failure -eq 1 ] && break
    fi
done

printf '%s\n' "${times[@]}" | awk -v passed="$passed" -v runs="$done_runs" '
    { s += $1; if (NR == 1 || $1 < min) min = $1; if ($1 > max) max = $1 }
    END { printf "passed %d/%d; per run: mean %.1f s, min %.1f s, max %.1f s\n",
          passed, runs, s / NR, min, max }'
[ "$passed" -eq "$runs" ]
