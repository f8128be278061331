#!/usr/bin/env bash
# Builds dapf and runs the simulated demo. Works on a fresh Debian machine as root.
#
# The demo is the whole system of config/default.toml in simulation: a simulated depth
# camera renders a UR10e doing battery-cell pick & place while an operator walks in and
# out; segmentation (OpenCV) isolates the operator; the apf process computes the d-APF
# repulsion and limits; the 500 Hz driver loop keeps the robot on task and clear of the
# operator. Every stage is its own process, exchanging frames and joint states through
# iceoryx2 shared memory. It runs for DAPF_DEMO_SECONDS (default 40), printing the status
# table every 5 s, then stops. Before that, a taste of the kinematics and APF tools.
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/deps.sh
cargo build --release -p dapf --bins
dapf=target/release/dapf
q=0.3,-1.2,1.4,-1.0,1.2,0.5
echo "== forward kinematics and singularity characterisation of q = [$q]"
"$dapf" kin fk --q "$q"
"$dapf" kin singularity --q "$q"
echo
echo "== one d-APF and one DLS-APF step with a person beside the arm"
"$dapf" apf eval < examples/scenes/person_beside_arm.jsonl
echo
echo "== the live system (config/default.toml)"
"$dapf" config check config/default.toml
"$dapf" stop >/dev/null 2>&1 || true   # a demo left running before
"$dapf" start
trap '"$dapf" stop' EXIT
echo "probe column: camera = scenario time s, segmentation = operator pixels,"
echo "apf = closest control point to the operator m (- = none within rho), driver = task loops"
seconds=${DAPF_DEMO_SECONDS:-40}
for ((t = 5; t <= seconds; t += 5)); do
  sleep 5
  echo "-- t = ${t} s"
  "$dapf" status
done
echo
echo "== the driver's log"
"$dapf" logs driver | tail -n 5
echo
echo "Run it yourself: $dapf start; $dapf status --watch; $dapf logs driver -f; $dapf stop"
