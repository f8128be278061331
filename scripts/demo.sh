#!/usr/bin/env bash
# Builds dapf and runs the demo. Works on a fresh Debian machine as root.
# Until the live pipeline lands, the demo is the kinematics and controller tool chain on the
# UR10e: forward kinematics, all inverse-kinematics solutions of that pose, the singularity
# characterisation, the thesis's singularity study (Tables 8.1-8.3), and one d-APF and one
# DLS-APF step for each example scene.
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/deps.sh
cargo build --release -p dapf
dapf=target/release/dapf
q=0.3,-1.2,1.4,-1.0,1.2,0.5
echo "== forward kinematics of q = [$q]"
"$dapf" kin fk --q "$q"
echo
echo "== every IK solution for that TCP pose"
"$dapf" kin fk --json --q "$q" \
  | sed -e 's/.*"tcp":\({[^}]*}\).*/\1/' \
  | "$dapf" kin ik
echo
echo "== singularity characterisation (f, h, g and the singularity distances)"
"$dapf" kin singularity --q "$q"
echo
echo "== singularity study (thesis Tables 8.1-8.3)"
"$dapf" kin singularity-study --samples 10000
echo
for scene in examples/scenes/*.jsonl; do
  echo "== APF steps for $scene"
  "$dapf" apf eval < "$scene"
  echo
done
echo "== the supervisor: start every process of config/default.toml, show them, stop them"
"$dapf" config check config/default.toml
"$dapf" start
sleep 2   # let every process report a measured rate
"$dapf" status
"$dapf" stop
