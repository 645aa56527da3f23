#!/usr/bin/env bash
# The main job on a fresh machine: set up, design the APO and PIPO for the paper's circuit, run the
# paper scenario and print the metrics; figures go to out/simulate/.
set -euo pipefail
cd "$(dirname "$0")/.."
tools/setup.sh
.venv/bin/python -m apo_ros design config/circuit.yaml --calibrate -o out/circuit_apo.yaml
.venv/bin/python -m apo_ros simulate --out out/simulate "$@"
