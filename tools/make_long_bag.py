"""Write a long recording from the plant simulation, for the long-bag tests and benchmarks:
u, y, θ, x and f of one namespace, as the recorder records the plant node (JointState, stamped
with the sample's time, logged 50 µs later), chunked and indexed like a closed recording.

    .venv/bin/python tools/make_long_bag.py --minutes 10 -o /tmp/long10
    .venv/bin/python tools/make_long_bag.py --minutes 60 --rate 1000 --compression zstd -o /tmp/long60

The scenario is the model's default one (the paper scenario for the circuit) with its fault
windows repeated every ``--period`` seconds, so faults come and go over the whole recording.
No ROS. Memory: one block of samples (``--block``) at a time. The bags are not committed.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def repeated(sc, period: float, duration: float):
    """The scenario with its fault windows repeated every ``period`` seconds up to ``duration``."""
    import copy

    out = sc.with_(duration=duration)
    faults = []
    k = 0
    while k * period < duration:
        for w in sc.faults:
            if w.start + k * period < duration:
                v = copy.copy(w)
                v.start, v.end = w.start + k * period, min(w.end + k * period, duration)
                faults.append(v)
        k += 1
    out.faults = faults
    return out


def write_long_bag(folder: str | Path, minutes: float, rate: float = 1000.0, model_path: str | None = None,
                   compression: str = "zstd", period: float = 40.0, namespace: str = "/circuit",
                   block: int = 20_000, progress=None) -> int:
    """Write the bag (apo_ros.jobs.scenario_bag, the recording the fleet tools simulate);
    returns the number of samples. See the module docstring."""
    from apo_ros.core.model import load_model
    from apo_ros.io.paths import config_file
    from apo_ros.jobs.scenario_bag import write_scenario_bag
    from apo_ros.sim.scenario import default_scenario

    model = load_model(model_path or config_file("circuit.yaml"))
    sc = repeated(default_scenario(model).with_(rate=rate), period, minutes * 60.0)
    return write_scenario_bag(folder, model, sc, namespace, compression=compression, block=block, progress=progress)


def write_jittered_recording(src: str | Path, dst: str | Path, jitter_ns: int = 3_000_000, seed: int = 1,
                             crash: bool = True, topics: list[str] | None = None) -> int:
    """``src``'s messages written again by the recorder's crash-safe writer (unchunked, flushed
    per message) in an arrival order that jitters against log time: each message arrives at its
    log time plus a uniform draw of [0, ``jitter_ns``) (log times unchanged). With ``crash``
    the writer is left as a SIGKILL leaves it: no summary, no footer (metadata.yaml as last
    refreshed). ``topics``: only these. Memory: the messages of one jitter window. Returns the
    messages written."""
    import heapq

    import numpy as np

    from apo_ros.io.bag import BagReader, BagWriter

    rng = np.random.default_rng(seed)
    reader = BagReader(src)
    w = BagWriter(dst, metadata_every=1.0)
    heap: list = []
    n = 0

    def write(item) -> None:
        _, _, topic, data, log, pub = item
        w.add_topic(topic, reader.topics[topic].type, reader.topics[topic].qos)
        w.write(topic, data, log, pub)

    for block, topic_of in reader.blocks(topics):
        arrive = block.log_time + rng.integers(0, max(1, jitter_ns), len(block))
        for i in range(len(block)):
            heapq.heappush(heap, (int(arrive[i]), n, topic_of[int(block.channel[i])], block.data(i),
                                  int(block.log_time[i]), int(block.publish_time[i])))
            n += 1
        now = int(block.log_time[-1])  # every later message arrives at or after this
        while heap and heap[0][0] < now:
            write(heapq.heappop(heap))
    while heap:
        write(heapq.heappop(heap))
    if crash:
        w.fh.close()  # what a SIGKILL leaves: the records written so far, no summary, no footer
    else:
        w.close()
    return n


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    ap.add_argument("-o", "--output", required=True, help="new bag folder")
    ap.add_argument("--minutes", type=float, default=10.0, help="length of the recording")
    ap.add_argument("--rate", type=float, default=1000.0, help="[Hz] sample rate")
    ap.add_argument("--model", help="plant model file (default: the circuit)")
    ap.add_argument("--compression", choices=("none", "zstd", "lz4"), default="zstd", help="of the chunks")
    ap.add_argument("--period", type=float, default=40.0, help="[s] the scenario's fault windows repeat this often")
    ap.add_argument("--namespace", default="/circuit", help="of the topics")
    a = ap.parse_args(argv)
    from apo_ros.cli.common import Progress

    t0 = time.perf_counter()
    with Progress("simulate and write", unit="sample") as bar:
        n = write_long_bag(a.output, a.minutes, a.rate, a.model, a.compression, a.period, a.namespace, progress=bar)
    print(f"{n} samples ({5 * n} messages) in {time.perf_counter() - t0:.1f} s -> {a.output}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
