"""Benchmark - the cost of `design` by model size: wall time and peak RSS of the whole design
workflow (``apo_ros.jobs.design.run_design``: load, checks, tuned LMI, verification) on seeded
random models (``apo_ros.sim.synthetic.draw_plant``), one fresh process per point, against the
upper estimate ``apo_ros.core.limits.design_estimate`` (docs/formats.md, size limits) - which
was set from these points, so that it is never below what was measured.

    .venv/bin/python bench/design_limits.py [--n 4 8 16 24 32] [--h 2 8] [--keep]

``--keep`` adds the new points to those already in bench/results/design_limits.json.
"""
import argparse
import json
import subprocess
import sys
import tempfile

from common import RESULTS, ROOT, save
from apo_ros.core.limits import design_estimate

CHILD = r"""
import json, resource, sys, time, warnings
warnings.filterwarnings("ignore")
import numpy as np, yaml
from apo_ros.sim.synthetic import draw_plant
from apo_ros.jobs.design import run_design
n, h, seed, path = int(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3]), sys.argv[4]
doc = draw_plant(n, h, np.random.default_rng(seed))
doc = doc[0] if isinstance(doc, tuple) else doc
open(path, "w").write(yaml.safe_dump(doc))
base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
t0 = time.perf_counter()
ok = True
try:
    run_design(path)
except Exception as exc:
    ok = type(exc).__name__
print(json.dumps(dict(n=n, h=h, seconds=time.perf_counter() - t0, ok=ok, base_mib=base / 1024,
                      peak_mib=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024)))
"""


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, nargs="+", default=[4, 8, 16, 24])
    ap.add_argument("--h", type=int, nargs="+", default=[2, 4, 8])
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--keep", action="store_true", help="add to the points already measured")
    a = ap.parse_args()
    old = RESULTS / "design_limits.json"
    rows = json.loads(old.read_text())["rows"] if a.keep and old.exists() else []
    with tempfile.TemporaryDirectory() as tmp:
        for n in a.n:
            for h in a.h:
                out = subprocess.run([sys.executable, "-c", CHILD, str(n), str(h), str(a.seed), f"{tmp}/m.yaml"],
                                     capture_output=True, text=True, timeout=900, cwd=ROOT)
                if out.returncode:
                    print(out.stderr[-2000:], file=sys.stderr)
                    continue
                row = json.loads(out.stdout.strip().splitlines()[-1])
                rows = [r for r in rows if (r["n"], r["h"]) != (n, h)] + [row]
                print(row, flush=True)
    rows.sort(key=lambda r: (r["n"], r["h"]))
    for r in rows:
        est = design_estimate(r["n"], r["h"])
        r["estimate_s"], r["estimate_mib"] = est.seconds, est.mib
    md = ["Design cost by model size (`run_design`: the `design` workflow with the default tuning, random models "
          "from `draw_plant`; one process per point) against the upper estimate `apo_ros.core.limits.design_estimate`",
          "", "| n | h | seconds | estimate s | peak RSS MiB | estimate MiB | result |",
          "| --- | --- | --- | --- | --- | --- | --- |"]
    md += [f"| {r['n']} | {r['h']} | {r['seconds']:.2f} | {r['estimate_s']:.0f} | {r['peak_mib']:.0f} | "
           f"{r['estimate_mib']:.0f} | {r['ok']} |" for r in rows]
    under = [r for r in rows if r["estimate_s"] < r["seconds"] or r["estimate_mib"] < r["peak_mib"]]
    md += ["", f"estimate below the measurement: {len(under)} of {len(rows)} points"]
    save("design_limits", dict(rows=rows), "\n".join(md))


if __name__ == "__main__":
    main()
