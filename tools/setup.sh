#!/usr/bin/env bash
# Create (once) or refresh the project venv .venv with the pinned dependency set.
# ROS 2 Jazzy comes from the ros-jazzy-* wheels: nothing needs to be sourced.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
stamp=.venv/.apo_installed
if [ ! -x .venv/bin/python ] || [ ! -f "$stamp" ] || [ requirements.txt -nt "$stamp" ] || [ constraints.txt -nt "$stamp" ]; then
  echo "setting up .venv (pinned: requirements.txt + constraints.txt)" >&2
  "$PY" -m venv .venv
  .venv/bin/python -m pip install --quiet --disable-pip-version-check -r requirements.txt -c constraints.txt
  touch "$stamp"
fi
