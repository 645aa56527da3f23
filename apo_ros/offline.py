"""Offline run: the observer over a bag's u, y, θ, as fast as the core goes, into a new bag (no
ROS needed: bag.py reads and writes the MCAP, cdr.py the messages).

The messages go, in the bag's log-time order, through the same ``EstimatorPipeline`` the live
observer node uses (pairing, checks, core step, evaluator), so the f_hat written here equals
the live one on the same input. The new bag holds x_hat, residual and f_hat (JointState, stamped
with their samples' stamps, logged at the log time of the message that completed the sample)
and, unless ``outputs_only``, a copy of every other message of the input bag.
"""
from __future__ import annotations

import sys
import time
from dataclasses import dataclass
from pathlib import Path

from .bag import BagReader, BagWriter
from .cdr import CdrError, decode_joint_state, encode_joint_state
from .errors import BagError
from .gains import load_gains
from .pipeline import EstimatorPipeline

OUTPUTS = ("x_hat", "residual", "f_hat")
JOINT_STATE = "sensor_msgs/msg/JointState"
OUTPUT_QOS = [{"history": "keep_last", "depth": 1000, "reliability": "reliable", "durability": "volatile",
               "deadline": {"sec": 9223372036, "nsec": 854775807}, "lifespan": {"sec": 9223372036, "nsec": 854775807},
               "liveliness": "automatic", "liveliness_lease_duration": {"sec": 9223372036, "nsec": 854775807},
               "avoid_ros_namespace_conventions": False}]


@dataclass
class OfflineResult:
    samples: int
    messages_in: int
    seconds: float
    counters: object
    damage: str


def namespaces_in(reader: BagReader) -> list[str]:
    """Namespaces that have u, y and theta."""
    ns = {t.rsplit("/", 1)[0] for t in reader.topics}
    return sorted(n for n in ns if all(f"{n}/{t}" in reader.topics for t in ("u", "y", "theta")))


def run_offline(bag: str | Path, out: str | Path, gains_path: str | Path, namespace: str | None = None,
                outputs_only: bool = False, compression: str = "none", progress=None) -> OfflineResult:
    reader = BagReader(bag)
    names = namespaces_in(reader)
    if namespace is None:
        if len(names) != 1:
            raise BagError(f"needs --namespace: the bag has u, y, theta in {names or 'no namespace'}", str(bag))
        namespace = names[0]
    namespace = namespace.rstrip("/")
    if namespace not in names:
        raise BagError(f"no {namespace}/u, /y and /theta in the bag (namespaces with them: {names})", str(bag))
    gf = load_gains(gains_path)
    g = gf.gains
    pipe = EstimatorPipeline(g, gf.detection, gf.runtime.discretization, gf.runtime.reset_after)
    inputs = {f"{namespace}/{t}": t for t in ("u", "y", "theta")}
    out_topics = {t: f"{namespace}/{t}" for t in OUTPUTS}
    labels = {"x_hat": g.labels["states"], "residual": [f"r{i + 1}" for i in range(g.m)], "f_hat": g.labels["inputs"]}
    writer = BagWriter(out, compression=compression, metadata_every=0, flush_every_message=False)
    t0 = time.perf_counter()
    n_in = 0
    total = sum(reader.topics[t].count for t in reader.topics) or 1
    try:
        for t in out_topics.values():
            writer.add_topic(t, JOINT_STATE, OUTPUT_QOS)
        for m in reader.messages():
            n_in += 1
            if progress is not None and n_in % 20000 == 0:
                progress(n_in, total)
            topic = inputs.get(m.topic)
            if topic is None:
                if not outputs_only and m.topic not in out_topics.values():
                    info = reader.topics.get(m.topic)
                    if info is not None:
                        writer.add_topic(m.topic, info.type, info.qos)
                        writer.write(m.topic, m.data, m.log_time, m.publish_time)
                continue
            if not outputs_only:
                info = reader.topics[m.topic]
                writer.add_topic(m.topic, info.type, info.qos)
                writer.write(m.topic, m.data, m.log_time, m.publish_time)
            try:
                stamp, values, names_ = decode_joint_state(m.data)
            except CdrError as exc:
                pipe.reject(m.topic, f"undecodable message ({exc})")
                continue
            for o in pipe.add(topic, stamp, values, names_):
                for name, vec in (("x_hat", o.x_hat), ("residual", o.r), ("f_hat", o.f_hat)):
                    writer.write(out_topics[name], encode_joint_state(o.stamp_ns, vec, labels[name]), m.log_time, m.log_time)
    finally:
        writer.close()
    if progress is not None:
        progress(total, total)
    return OfflineResult(pipe.counters.samples, n_in, time.perf_counter() - t0, pipe.counters, reader.damage)


def text_progress(stream=sys.stderr):
    tty = stream.isatty()
    state = {"last": -1}

    def show(done: int, total: int) -> None:
        pct = min(100, int(100 * done / total))
        if tty:
            bar = "#" * (pct // 4)
            stream.write(f"\r[{bar:<25}] {pct:3d}% {done}/{total} messages")
            if pct == 100:
                stream.write("\n")
            stream.flush()
        elif pct // 10 != state["last"]:
            state["last"] = pct // 10
            stream.write(f"{pct}% ({done}/{total} messages)\n")
    return show
