"""Benchmark - `apo_ros montecarlo`: runs of 40 s at 1 kHz (the default spec), wall time and
runs/s with 1 and 2 workers (Ray on this machine, 127.0.0.1) side by side in one run; and the
vectorised plant (DescriptorPlant.run) against the per-sample plant on the same 40 s run. Run
inside the network namespace (Ray):

    tools/netns.sh --private .venv/bin/python bench/montecarlo.py [--runs 1000] [--runs-1 1000]
"""
import argparse
import os
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

from common import ROOT, save
from apo_ros.core.model import load_model
from apo_ros.jobs.montecarlo import run_montecarlo
from apo_ros.sim.scenario import ScenarioStream, default_scenario


def plant_speed(model, repeats: int = 3) -> dict:
    sc = default_scenario(model).with_(noise_std=0.01)
    vec, per = [], []
    for _ in range(repeats):
        t0 = time.perf_counter()
        a = ScenarioStream(model, sc).next_block(sc.n_samples)
        vec.append(time.perf_counter() - t0)
    t0 = time.perf_counter()
    b = ScenarioStream(model, sc).next_block(sc.n_samples, vectorised=False)
    per.append(time.perf_counter() - t0)
    err = float(np.abs(a.x - b.x).max() / np.abs(b.x).max())
    return dict(samples=sc.n_samples, vectorised_seconds=float(np.median(vec)), per_sample_seconds=per[0],
                ratio=per[0] / float(np.median(vec)), max_rel_difference=err)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=1000, help="runs with 2 workers")
    ap.add_argument("--runs-1", type=int, default=1000, help="runs with 1 worker (runs/s is compared)")
    ap.add_argument("--engine", default="ray", choices=("ray", "processes"))
    a = ap.parse_args()
    load0 = os.getloadavg()[0]
    if a.engine == "ray":
        assert os.environ.get("APO_NETNS") == "private", "run through tools/netns.sh --private (Ray)"
    model_path = ROOT / "config" / "circuit.yaml"
    gains = ROOT / "config" / "circuit_apo.yaml"
    model = load_model(model_path)
    plant = plant_speed(model)
    tmp = Path(tempfile.mkdtemp(prefix="apo_bench_mc_"))
    try:
        rows = {}
        for workers, runs in ((2, a.runs), (1, a.runs_1)):
            r = run_montecarlo(model_path, gains, runs, tmp / f"w{workers}", engine=a.engine, workers=workers,
                               figures=workers == 2, target_false_alarms=1.0 if workers == 2 else None)
            assert not r.failed and len(r.runs) == runs
            rows[workers] = dict(runs=runs, seconds=r.seconds, runs_per_s=runs / r.seconds,
                                 startup_seconds=r.engine.startup_seconds)
            if workers == 2:  # its ROC is the figure of docs/fleet.md and docs/benchmarks.md
                from apo_ros.jobs.montecarlo import summary_table

                shutil.copy(tmp / "w2" / "roc.png", ROOT / "bench" / "results" / "montecarlo.png")
                table2 = summary_table(r)
        speedup = rows[2]["runs_per_s"] / rows[1]["runs_per_s"]
        res = dict(plant=plant, workers=rows, speedup=speedup, engine=a.engine)
        lines = [f"`apo_ros montecarlo` with the default spec: runs of 40 s at 1 kHz (40 000 samples each; plant, "
                 f"observer, evaluator over a grid of 42 thresholds), engine {a.engine}", "",
                 "| workers | runs | wall [s] | runs/s | engine up after [s] |", "| --- | --- | --- | --- | --- |"]
        for w in (1, 2):
            x = rows[w]
            lines.append(f"| {w} | {x['runs']} | {x['seconds']:.1f} | {x['runs_per_s']:.2f} | {x['startup_seconds']:.1f} |")
        lines += ["", f"Speedup 1 -> 2 workers (runs/s): {speedup:.2f}x.", "",
                  f"The plant over one 40 s run at 1 kHz ({plant['samples']} samples), same run:", "",
                  "| plant | seconds |", "| --- | --- |",
                  f"| vectorised (`DescriptorPlant.run`) | {plant['vectorised_seconds']:.3f} |",
                  f"| per sample (`state` + `advance`): the baseline | {plant['per_sample_seconds']:.3f} |",
                  f"| ratio | {plant['ratio']:.1f}x |", "",
                  f"Largest difference of x between the two, relative: {plant['max_rel_difference']:.1e}. "
                  f"Machine: {os.cpu_count()} cores, shared with other work while measured (load average "
                  f"{load0:.1f} at the start, {os.getloadavg()[0]:.1f} at the end).", "",
                  f"What the {rows[2]['runs']} runs of 2 workers found (default spec, config/circuit_apo.yaml; thresholds "
                  "for at most 1 false alarm per hour):", "", table2, "", "![ROC](montecarlo.png)"]
        save("montecarlo", res, "\n".join(lines))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
