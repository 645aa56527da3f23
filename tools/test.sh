#!/usr/bin/env bash
# Set up .venv if needed, then run the test suite inside a private network namespace.
set -euo pipefail
cd "$(dirname "$0")/.."
tools/setup.sh
exec tools/netns.sh --private .venv/bin/python -m pytest "$@"
