#!/usr/bin/env bash
# The main job on a fresh machine: set up, design the APO for the paper's circuit (checks, LMI,
# verification, thresholds), then run the paper scenario live - plant and observer as separate
# processes on real topics, inside a private network namespace - with a live status line and
# the metrics computed from the topics at the end. At 500 Hz (the scenario's own rate is 1 kHz):
# three Python processes share the 2 cores this must run on, and on a slower 2-core machine
# (2026-12-22) they took about 1.6 of them at 1 kHz and the middleware dropped 38-41 % of the
# samples of a 40 s run; at 500 Hz none. Extra arguments go to the demo and win (e.g.
# --rate 1000, --noise-std 0.01, --speed 2, --duration 20).
set -euo pipefail
cd "$(dirname "$0")/.."
tools/setup.sh
mkdir -p out
.venv/bin/python -m apo_ros design config/circuit.yaml --calibrate -o out/circuit_apo.yaml
exec tools/netns.sh --private .venv/bin/python -m apo_ros demo --gains out/circuit_apo.yaml --rate 500 "$@"
