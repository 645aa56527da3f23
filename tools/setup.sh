#!/usr/bin/env bash
# Create (once) or refresh the project venv .venv: the pinned dependency set (requirements.txt +
# constraints.txt), then apo_ros itself, editable (`import apo_ros` and the `apo_ros` command work
# from any folder). ROS 2 Jazzy comes from the ros-jazzy-* wheels: nothing needs to be sourced.
set -euo pipefail
case "${1:-}" in
  -h|--help)
    sed -n '2,4p' "$0" | sed 's/^# \{0,1\}//'
    echo "usage: tools/setup.sh        (PYTHON=python3.12 tools/setup.sh for another interpreter)"
    exit 0 ;;
  "") ;;
  *) echo "tools/setup.sh: no arguments expected, got '$1' (see --help)" >&2; exit 2 ;;
esac
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
stamp=.venv/.apo_installed
if [ ! -x .venv/bin/python ] || [ ! -f "$stamp" ] || [ requirements.txt -nt "$stamp" ] || [ constraints.txt -nt "$stamp" ] \
   || [ setup.py -nt "$stamp" ]; then
  echo "setting up .venv (pinned: requirements.txt + constraints.txt)" >&2
  "$PY" -m venv .venv
  .venv/bin/python -m pip install --quiet --disable-pip-version-check -r requirements.txt -c constraints.txt
  .venv/bin/python -m pip install --quiet --disable-pip-version-check --no-deps --no-build-isolation -e .
  # the wheels of apo_ros's own dependencies, for the test that installs apo_ros into a fresh venv
  # inside the network namespace (no index reachable there)
  .venv/bin/python -m pip download --quiet --disable-pip-version-check --no-build-isolation -d .venv/wheelhouse \
    -c constraints.txt .
  touch "$stamp"
fi
# The Foxglove WebSocket protocol client that the view's tests and benchmark run against
# `apo_ros view` (tools/view_client: the official npm packages, pinned by its package-lock.json).
# Installed here, outside the network namespace; the tests run inside it, with no network.
client=tools/view_client
if [ ! -f "$client/node_modules/.package-lock.json" ] || [ "$client/package-lock.json" -nt "$client/node_modules/.package-lock.json" ]; then
  if command -v npm >/dev/null 2>&1; then
    echo "installing $client (npm ci: pinned by package-lock.json)" >&2
    (cd "$client" && npm ci --no-audit --no-fund --loglevel=error)
  else
    echo "warning: npm not found: the view's tests need Node.js 20 and npm (then run tools/setup.sh again)" >&2
  fi
fi
