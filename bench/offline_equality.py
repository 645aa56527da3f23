"""Benchmark - ``offline`` against the message-by-message path on a long bag (issue 13): the
10-minute 1 kHz bag of bench/long_bags.py through ``apo_ros offline``, and the same bag's u, y,
theta decoded by an independent reader (rosbags) and fed one message at a time, in log order,
to ``EstimatorPipeline.add`` (the live node's path); f_hat of both, stamp by stamp.

    .venv/bin/python bench/offline_equality.py [--dir /tmp/apo_long] [--minutes 10]
"""
import argparse
import shutil
import sys
import time
from pathlib import Path

import numpy as np

from common import save
from long_bags import GAINS, PY, ensure_bag, run


def stamp(m) -> int:
    return int(m.header.stamp.sec) * 1_000_000_000 + int(m.header.stamp.nanosec)


def main() -> int:
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore

    from apo_ros.core.pipeline import TOPICS, EstimatorPipeline
    from apo_ros.io.gains import load_gains

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--dir", default="/tmp/apo_long", help="where the long bags are (generated if missing)")
    ap.add_argument("--minutes", type=float, default=10.0)
    a = ap.parse_args()
    d = Path(a.dir)
    bag, out = d / f"l{a.minutes:g}", d / f"eq{a.minutes:g}"
    ensure_bag(bag, a.minutes)
    shutil.rmtree(out, ignore_errors=True)
    t0 = time.perf_counter()
    r = run([PY, "-m", "apo_ros", "offline", str(bag), "-o", str(out), "--gains", str(GAINS)], 3600)
    if r["rc"] != 0:
        sys.exit(r["err"])
    t_off = time.perf_counter() - t0
    ts = get_typestore(Stores.ROS2_JAZZY)
    gf = load_gains(GAINS)
    pipe = EstimatorPipeline(gf.gains, gf.detection, gf.runtime.discretization, gf.runtime.reset_after)
    ref: dict[int, np.ndarray] = {}
    t0 = time.perf_counter()
    with Reader(bag) as rd:
        conns = [c for c in rd.connections if c.topic.rsplit("/", 1)[-1] in TOPICS]
        for c, _, raw in rd.messages(connections=conns):
            m = ts.deserialize_cdr(raw, c.msgtype)
            for o in pipe.add(c.topic.rsplit("/", 1)[-1], stamp(m), m.position, list(m.name)):
                ref[o.stamp_ns] = o.f_hat
    t_ref = time.perf_counter() - t0
    got: dict[int, np.ndarray] = {}
    with Reader(out) as rd:
        for c, _, raw in rd.messages(connections=[c for c in rd.connections if c.topic.endswith("/f_hat")]):
            m = ts.deserialize_cdr(raw, c.msgtype)
            got[stamp(m)] = np.asarray(m.position)
    keys = sorted(ref)
    same = got.keys() == ref.keys()
    diff = float(np.abs(np.array([ref[k] for k in keys]) - np.array([got.get(k, np.nan) for k in keys])).max()) \
        if same else float("nan")
    scale = float(np.abs(np.array([ref[k] for k in keys])).max())
    shutil.rmtree(out, ignore_errors=True)
    save("offline_equality", dict(minutes=a.minutes, samples=len(ref), offline_samples=len(got), same_stamps=same,
                                  max_abs_difference=diff, max_abs_f_hat=scale, offline_seconds=t_off,
                                  per_message_seconds=t_ref),
         f"`offline` against the message-by-message path (rosbags decoding, `EstimatorPipeline.add` per message) "
         f"on the {a.minutes:g}-minute 1 kHz bag:\n\n| samples | same stamps | largest difference of f_hat | largest magnitude of f_hat "
         f"| offline (process) | per message |\n| --- | --- | --- | --- | --- | --- |\n"
         f"| {len(ref):,} | {'yes' if same else 'NO'} | {diff:.1e} | {scale:.3g} | {t_off:.1f} s | {t_ref:.1f} s |\n\n"
         f"Target: equal to 1e-12 (issue 13).")
    return 0 if same and diff <= 1e-12 else 1


if __name__ == "__main__":
    sys.exit(main())
