"""Benchmark - the cost of designing from a specification (issue 25, acceptance 5).

The whole ``design`` command on the circuit, each a process as a user runs it, alternating in one
run so that the shared machine's load falls on all alike:

* ``before``: today's default design as the last release before issue 25 ran it (the code of
  commit ``--base``, exported to a temporary folder, same venv),
* ``default``: the default design now (it also computes the thresholds and the detectability
  report),
* ``spec``: ``--track-band 1.5 --detect 0.5``.

Target: ``spec`` within 2x ``before`` (median wall times).

    .venv/bin/python bench/spec_design_time.py [--rounds 7] [--base ddbf419]
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from common import ROOT, save

PY = sys.executable


def timed(src: Path, *args) -> float:
    env = dict(os.environ, PYTHONPATH=str(src), PYTHONWARNINGS="ignore")
    t = time.perf_counter()
    p = subprocess.run([PY, "-m", "apo_ros", "design", "config/circuit.yaml", *args], cwd=src, capture_output=True,
                       text=True, timeout=600, env=env)
    if p.returncode != 0:
        raise SystemExit(f"design {' '.join(args)} in {src} failed: {p.stderr[-2000:]}")
    return time.perf_counter() - t


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rounds", type=int, default=7)
    ap.add_argument("--base", default="ddbf419", help="the commit whose default design is 'before'")
    a = ap.parse_args()
    base = Path(tempfile.mkdtemp(prefix="apo_base."))
    subprocess.run(f"git -C {ROOT} archive {a.base} | tar -x -C {base}", shell=True, check=True, timeout=120)
    # the exported tree must be the one imported
    who = subprocess.run([PY, "-c", "import apo_ros; print(apo_ros.__file__)"], cwd=base, capture_output=True,
                         text=True, timeout=60, env=dict(os.environ, PYTHONPATH=str(base))).stdout.strip()
    assert who.startswith(str(base)), who
    kinds = {"before": (base, ()), "default": (ROOT, ()), "spec": (ROOT, ("--track-band", "1.5", "--detect", "0.5"))}
    times = {k: [] for k in kinds}
    for _ in range(a.rounds):
        for k, (src, args) in kinds.items():
            times[k].append(timed(src, *args))
    med = {k: float(np.median(v)) for k, v in times.items()}
    ratio = med["spec"] / med["before"]
    table = "\n".join([
        f"`design config/circuit.yaml --track-band 1.5 --detect 0.5` takes {ratio:.2f}x the default design of "
        f"{a.base} (target <= 2x; {med['default'] / med['before']:.2f}x for today's default, which also computes "
        "the thresholds and the detectability report), medians of "
        f"{a.rounds} alternating rounds, each a process:", "",
        "| design | median wall [s] | min | max |", "| --- | --- | --- | --- |"]
        + [f"| {k} | {med[k]:.2f} | {min(v):.2f} | {max(v):.2f} |" for k, v in times.items()])
    save("spec_design_time", {"times": times, "median": med, "ratio_spec_before": ratio,
                              "target_met": ratio <= 2.0, "base": a.base}, table)


if __name__ == "__main__":
    main()
