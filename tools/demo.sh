#!/usr/bin/env bash
# The main job on a fresh machine: set up, design the APO for the paper's circuit (checks, LMI,
# verification, thresholds), then run the paper scenario live - plant and observer as separate
# processes on real topics, inside a private network namespace - with a live status line and
# the metrics computed from the topics at the end. Extra arguments go to the demo
# (e.g. --noise-std 0.01, --speed 2, --duration 20).
set -euo pipefail
cd "$(dirname "$0")/.."
tools/setup.sh
mkdir -p out
.venv/bin/python -m apo_ros design config/circuit.yaml --calibrate -o out/circuit_apo.yaml
exec tools/netns.sh --private .venv/bin/python -m apo_ros demo --gains out/circuit_apo.yaml "$@"
