"""Benchmark - the cost of the pairing window (issue 12): the observer's pipeline in one process
(``EstimatorPipeline.add``, what the live node calls per message; no ROS), a 1 kHz circuit
record with 10 unpaired u messages before each plant sample (a 10 kHz flood whose stamps y and
theta never have), for several ``pairing.max_pending`` windows, alternating in one run.

The window fills with the flood's stamps (the 16384 one after 1.6 s of the 8 s record), so this
is the full window's cost against a nearly empty one's: waiting stamps are sorted lists (bisect),
so it should not grow with the window. Target: the default window (16384) costs less than 1.2x
the 64-stamp one per plant sample.

    .venv/bin/python bench/pairing_window.py [--seconds 8] [--rounds 3]
"""
from __future__ import annotations

import argparse
import os
import time

import numpy as np

from common import ROOT, save

WINDOWS = (64, 1024, 4096, 16384)


def flooded(rec, per_sample: int) -> list[tuple[str, int, np.ndarray]]:
    """(topic, stamp, values) in arrival order: ``per_sample`` unpaired u messages (stamps far in
    the future, never the plant's) before each plant sample's u, y, theta."""
    out, j = [], 0
    ones = np.ones(rec.u.shape[1])
    for k, st in enumerate(rec.t_ns.tolist()):
        for _ in range(per_sample):
            j += 1
            out.append(("u", 10**15 + j * 10_000, ones))
        out += [("u", st, rec.u[k]), ("y", st, rec.y[k]), ("theta", st, rec.theta[k])]
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=8.0, help="of the 1 kHz record")
    ap.add_argument("--rounds", type=int, default=3, help="alternations of the windows")
    a = ap.parse_args()
    from apo_ros.core.model import load_model
    from apo_ros.core.pipeline import EstimatorPipeline, PipelineSettings
    from apo_ros.io.gains import load_gains
    from apo_ros.sim.scenario import load_scenario, run_plant

    m = load_model(ROOT / "config" / "circuit.yaml")
    rec = run_plant(m, load_scenario(None, m).with_(duration=a.seconds, rate=1000.0))
    msgs = flooded(rec, 10)
    gf = load_gains(ROOT / "config" / "circuit_apo.yaml")
    n = len(rec.t_ns)
    per_sample: dict[int, list[float]] = {w: [] for w in WINDOWS}
    estimated: dict[int, int] = {}
    load0 = os.getloadavg()[0]
    for _ in range(a.rounds):
        for w in WINDOWS:
            p = EstimatorPipeline(gf.gains, gf.detection, gf.runtime.discretization, gf.runtime.reset_after,
                                  PipelineSettings(max_pending=w))
            got = 0
            t0 = time.perf_counter()
            for topic, stamp, values in msgs:
                got += len(p.add(topic, stamp, values))
            per_sample[w].append((time.perf_counter() - t0) / n)
            estimated[w] = got
    med = {w: float(np.median(v)) for w, v in per_sample.items()}
    default = PipelineSettings().max_pending
    ratio = med[default] / med[64]
    res = dict(samples=n, flood_per_sample=10, rounds=a.rounds, windows=list(WINDOWS),
               seconds_per_sample={str(w): v for w, v in per_sample.items()},
               median_us_per_sample={str(w): med[w] * 1e6 for w in WINDOWS},
               estimated={str(w): estimated[w] for w in WINDOWS}, default_window=default,
               ratio_default_to_64=ratio,
               load_before=load0, load_after=os.getloadavg()[0])
    rows = [f"| {w} | {med[w] * 1e6:.0f} us | {estimated[w]:,} of {n:,} |" for w in WINDOWS]
    table = "\n".join([
        f"The observer's pipeline in one process, {n:,} samples at 1 kHz with 10 unpaired u messages before "
        f"each (a 10 kHz flood), per `pairing.max_pending`, median of {a.rounds} alternating rounds",
        "",
        "| window [stamps] | time per plant sample (its 3 messages and 10 flood messages) | samples estimated |",
        "| --- | --- | --- |",
        *rows,
        "",
        f"Target: the default window ({default}) under 1.2x the 64-stamp one per plant sample: {ratio:.2f}x. "
        f"Load average {load0:.1f} before, {res['load_after']:.1f} after (2 cores).",
    ])
    save("pairing_window", res, table)


if __name__ == "__main__":
    main()
