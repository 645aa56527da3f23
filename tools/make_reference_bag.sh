#!/usr/bin/env bash
# Regenerate bags/paper_circuit: the paper scenario (200 Hz, 40 s, real time) with the shipped APO
# gains, every plant and observer topic of /circuit and /diagnostics, recorded by `record` and
# zstd-compressed. Runs in a private network namespace.
set -euo pipefail
cd "$(dirname "$0")/.."
tools/setup.sh
out=bags/paper_circuit
tmp=$(mktemp -d "${TMPDIR:-/tmp}/apo_refbag.XXXXXX")
exec tools/netns.sh --private bash -c "
set -euo pipefail
py=.venv/bin/python
\$py -m apo_ros observer --ros-args --params-file config/circuit_apo.yaml -r __ns:=/circuit > $tmp/observer.log 2>&1 &
obs=\$!
\$py -m apo_ros record -o $tmp/paper_circuit --namespace /circuit --compression zstd > $tmp/record.log 2>&1 &
rec=\$!
sleep 3
timeout 120 \$py -m apo_ros plant --ros-args -r __ns:=/circuit -p rate:=200.0 -p wait_for_subscribers:=2 > $tmp/plant.log 2>&1
sleep 1
kill -INT \$rec; wait \$rec
kill -INT \$obs; wait \$obs || true
rm -rf $out.new && mv $tmp/paper_circuit $out.new && rm -rf $out && mv $out.new $out
tail -1 $tmp/record.log
du -sh $out
"
