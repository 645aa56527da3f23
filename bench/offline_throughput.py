"""Benchmark 3 - offline throughput: samples/s of the observer core over a recorded bag, the
batch core (ObserverCore.run_batch) against a straightforward per-sample numpy implementation
(the core's step, one sample at a time) on the same data in the same run; medians of repeats.
Also the exact scheme step by step, and the whole `offline` command (read, decode, estimate,
encode, write). Target: >= 200 000 samples/s.

    .venv/bin/python bench/offline_throughput.py [--bag bags/paper_circuit] [--repeats 7]
"""
import argparse
import shutil
import statistics
import tempfile
import time
from pathlib import Path

from common import ROOT, save
from apo_ros.io.bag import BagReader
from apo_ros.io.gains import load_gains
from apo_ros.core.observer import ObserverCore
from apo_ros.io.cdr import decode_joint_state
from apo_ros.jobs.offline import run_offline
import numpy as np


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--bag", default=str(ROOT / "bags" / "paper_circuit"))
    ap.add_argument("--gains", default=str(ROOT / "config" / "circuit_apo.yaml"))
    ap.add_argument("--namespace", default="/circuit")
    ap.add_argument("--repeats", type=int, default=7)
    a = ap.parse_args()
    gf = load_gains(a.gains)
    g = gf.gains
    t0 = time.perf_counter()
    reader = BagReader(a.bag)
    msgs = list(reader.messages())
    t_read = time.perf_counter() - t0
    inputs = {f"{a.namespace}/{t}": t for t in ("u", "y", "theta")}
    t0 = time.perf_counter()
    series = {name: {} for name in inputs.values()}  # stamp -> values, per input topic
    for m in msgs:
        if m.topic in inputs:
            stamp, values, _ = decode_joint_state(m.data)
            series[inputs[m.topic]][stamp] = values
    keys = sorted(set(series["u"]) & set(series["y"]) & set(series["theta"]))
    t = np.array(keys, dtype=np.int64)
    u, y, th = (np.array([series[k][s] for s in keys]) for k in ("u", "y", "theta"))
    t_decode = time.perf_counter() - t0
    N = len(t)

    def rate(fn, repeats):
        times = []
        for _ in range(repeats):
            s = time.perf_counter()
            fn()
            times.append(time.perf_counter() - s)
        return N / statistics.median(times), statistics.median(times)

    batch, _ = rate(lambda: ObserverCore(g, "vertex").run_batch(t, u, y, th), a.repeats)
    step, _ = rate(lambda: ObserverCore(g, "vertex").run(t, u, y, th), max(3, a.repeats // 2))
    exact, _ = rate(lambda: ObserverCore(g, "exact").run(t, u, y, th), 3)
    ends = []
    for _ in range(3):
        out = Path(tempfile.mkdtemp(prefix="apo_bench_off_")) / "out"
        s = time.perf_counter()
        run_offline(a.bag, out, a.gains, a.namespace)
        ends.append(time.perf_counter() - s)
        shutil.rmtree(out.parent)
    end_to_end = N / statistics.median(ends)
    res = dict(samples=N, messages=len(msgs), batch_samples_per_s=batch, step_samples_per_s=step,
               exact_step_samples_per_s=exact, ratio_batch_over_step=batch / step,
               end_to_end_samples_per_s=end_to_end, read_seconds=t_read, decode_seconds=t_decode,
               read_us_per_message=t_read / len(msgs) * 1e6)
    table = "\n".join([
        f"Offline throughput over {Path(a.bag).name} ({N} samples, {len(msgs)} messages; target >= 200 000 samples/s)",
        "",
        "| what | samples/s |",
        "| --- | --- |",
        f"| batch core (`run_batch`, vertex) | {batch:,.0f} |",
        f"| per-sample numpy core (`step`, vertex): the baseline | {step:,.0f} |",
        f"| ratio batch / per-sample | {batch / step:.1f} |",
        f"| per-sample, exact scheme (one expm per sample) | {exact:,.0f} |",
        f"| whole `offline` command (MCAP read + decode + core + encode + write) | {end_to_end:,.0f} |",
        "",
        f"Reading the bag with the mcap package: {t_read / len(msgs) * 1e6:.1f} us per message ({t_read:.2f} s); "
        f"decoding u, y, theta: {t_decode:.2f} s.",
    ])
    save("offline_throughput", res, table)


if __name__ == "__main__":
    main()
