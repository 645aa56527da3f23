"""Benchmark - `apo_ros batch` over 20 simulated bags: 1 worker against 2, on Ray (started on
this machine, 127.0.0.1) and on plain processes, side by side in one run; and the engines'
start-up cost (a job of no-op tasks). Target: speedup >= 1.8x with 2 workers on 2 cores.
Run inside the network namespace (Ray):

    tools/netns.sh --private .venv/bin/python bench/batch.py [--bags 20] [--seconds 20]
"""
import argparse
import copy
import os
import shutil
import tempfile
import time
from pathlib import Path

from common import ROOT, save
from apo_ros.core.model import load_model
from apo_ros.jobs.batch import run_batch
from apo_ros.jobs.engine import probe, run_tasks
from apo_ros.jobs.scenario_bag import write_scenario_bag
from apo_ros.sim.scenario import PAPER_SCENARIO, scenario_from_dict


def startup(engine: str, workers: int, tasks: int = 4) -> float:
    t0 = time.perf_counter()
    list(run_tasks(probe, list(range(tasks)), engine, None, workers))
    return time.perf_counter() - t0


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--bags", type=int, default=20)
    ap.add_argument("--seconds", type=float, default=20.0, help="length of each bag at 1 kHz")
    ap.add_argument("--repeats", type=int, default=2, help="runs of each configuration (the fastest counts)")
    a = ap.parse_args()
    load0 = os.getloadavg()[0]
    assert os.environ.get("APO_NETNS") == "private", "run through tools/netns.sh --private (Ray)"
    tmp = Path(tempfile.mkdtemp(prefix="apo_bench_batch_"))
    try:
        model = load_model(ROOT / "config" / "circuit.yaml")
        for i in range(a.bags):
            doc = copy.deepcopy(PAPER_SCENARIO)
            doc.update(duration=a.seconds, seed=100 + i, noise={"std": 0.005})
            doc["faults"] = {"e1" if i % 2 == 0 else "e2": [{"start": a.seconds * 0.4, "end": a.seconds * 0.6, "gain": 0.3}]}
            write_scenario_bag(tmp / "bags" / f"robot{i:02d}", model, scenario_from_dict(doc, model))
        gains = ROOT / "config" / "circuit_apo.yaml"
        res, best = {}, {}
        configs = [(e, w) for e in ("processes", "ray") for w in (1, 2)]
        for rep in range(a.repeats):  # interleaved, the fastest of the repeats (the machine is shared)
            for engine, workers in configs if rep % 2 == 0 else configs[::-1]:
                r = run_batch([str(tmp / "bags")], tmp / f"res_{engine}{workers}", gains, force=True, engine=engine,
                              workers=workers)
                assert r.errors == 0 and r.ran == a.bags
                if (engine, workers) not in best or r.seconds < best[(engine, workers)][0]:
                    best[(engine, workers)] = (r.seconds, r.engine.startup_seconds)
        rows = [(e, w, *best[(e, w)]) for e, w in configs]
        for engine, workers, secs, up in rows:
            res[f"{engine}_{workers}_seconds"] = secs
            res[f"{engine}_{workers}_startup_seconds"] = up
        sp = {e: res[f"{e}_1_seconds"] / res[f"{e}_2_seconds"] for e in ("processes", "ray")}
        res.update(speedup_processes=sp["processes"], speedup_ray=sp["ray"], bags=a.bags, seconds_per_bag=a.seconds,
                   samples=int(a.bags * a.seconds * 1000))
        noop = {(e, w): min(startup(e, w) for _ in range(a.repeats)) for e in ("processes", "ray") for w in (1, 2)}
        res.update({f"noop_{e}_{w}_seconds": v for (e, w), v in noop.items()})
        lines = [f"`apo_ros batch` over {a.bags} bags of {a.seconds:g} s at 1 kHz ({a.bags * a.seconds * 1000:,.0f} samples), "
                 f"every bag again (--force), the fastest of {a.repeats} interleaved repeats; target: >= 1.8x with 2 workers", "",
                 "| engine | workers | wall [s] | bags/s | engine up after [s] | speedup 1 -> 2 |", "| --- | --- | --- | --- | --- | --- |"]
        for engine, workers, secs, up in rows:
            lines.append(f"| {engine} | {workers} | {secs:.1f} | {a.bags / secs:.2f} | {up:.2f} | "
                         f"{'' if workers == 1 else f'{sp[engine]:.2f}x'} |")
        lines += ["", "Start-up cost: a job of 4 no-op tasks, wall time [s] (Ray: start a local cluster on 127.0.0.1, "
                  "run, stop; processes: spawn the pool, import, run):", "",
                  "| engine | 1 worker | 2 workers |", "| --- | --- | --- |"]
        for e in ("processes", "ray"):
            lines.append(f"| {e} | {noop[(e, 1)]:.2f} | {noop[(e, 2)]:.2f} |")
        lines += ["", f"Machine: {os.cpu_count()} cores, shared with other work while measured (load average "
                  f"{load0:.1f} at the start, {os.getloadavg()[0]:.1f} at the end; the speedup is what "
                  "2 workers got of it)."]
        save("batch", res, "\n".join(lines))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
