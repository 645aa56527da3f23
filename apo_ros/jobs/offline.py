"""Offline run: the observer over a bag's u, y, θ, as fast as the core goes, into a new bag (no
ROS needed: bag.py reads and writes the MCAP, cdr.py the messages).

The messages go, in the bag's log-time order, through the same ``EstimatorPipeline`` the live
observer node uses (pairing, checks, core step, evaluator), so the f_hat written here equals
the live one on the same input. When every input message is well formed and u, y, θ carry the
same increasing stamps (the normal case) and the gains use the ``vertex`` scheme, the pipeline
would pair them one to one with no event: the batch core (``ObserverCore.run_batch``) then
computes the same numbers several times faster. The new bag holds x_hat, residual and f_hat (JointState, stamped
with their samples' stamps, logged at the log time of the message that completed the sample)
and, unless ``outputs_only``, a copy of every other message of the input bag.
"""
from __future__ import annotations

import sys
import time
from dataclasses import dataclass
from pathlib import Path


from ..io.bag import INFINITE_TIME, BagReader, BagWriter
from ..io.cdr import JOINT_STATE, CdrError, FaultStateEncoder, JointStateEncoder, decode_joint_state
from ..errors import BagError
from ..io.gains import load_gains
from ..core.pipeline import FAULT_STATE, OUTPUT_TOPICS, TOPICS, EstimatorPipeline

OUTPUT_QOS = [{"history": "keep_last", "depth": 1000, "reliability": "reliable", "durability": "volatile",
               "deadline": INFINITE_TIME, "lifespan": INFINITE_TIME, "liveliness": "automatic",
               "liveliness_lease_duration": INFINITE_TIME, "avoid_ros_namespace_conventions": False}]


@dataclass
class OfflineResult:
    samples: int
    messages_in: int
    seconds: float  # end to end: read, decode, estimate, encode, write
    counters: object
    damage: str
    estimate_seconds: float = 0.0  # read, decode and estimate (no writing)
    batch: bool = False  # the clean-input batch path was used


def namespaces_in(reader: BagReader) -> list[str]:
    """Namespaces that have u, y and theta."""
    ns = {t.rsplit("/", 1)[0] for t in reader.topics}
    return sorted(n for n in ns if all(f"{n}/{t}" in reader.topics for t in ("u", "y", "theta")))


def _decode_inputs(msgs, inputs: dict) -> list[tuple]:
    """(topic, log_time, stamp, values, names) of every input message, or (topic, log_time,
    CdrError) for one that does not decode: decoded once for whichever path runs."""
    out = []
    for m in msgs:
        topic = inputs.get(m.topic)
        if topic is None:
            continue
        try:
            out.append((topic, m.log_time, *decode_joint_state(m.data)))
        except CdrError as exc:
            out.append((topic, m.log_time, exc))
    return out


def run_offline(bag: str | Path, out: str | Path, gains_path: str | Path, namespace: str | None = None,
                outputs_only: bool = False, compression: str = "none", progress=None) -> OfflineResult:
    """The observer over a bag's u, y, θ of one namespace, into a new bag.

    Parameters
    ----------
    bag, out : str or Path
        The input bag folder and the new one (must not exist, or be empty).
    gains_path : str or Path
        A gains file.
    namespace : str, optional
        Whose u, y, θ (default: the only namespace that has them).
    outputs_only : bool
        Write only x_hat, residual, f_hat (default: also a copy of every other input message).
    compression : {"none", "zstd", "lz4"}
    progress : callable(done, total), optional

    Returns
    -------
    OfflineResult
        samples, messages in, seconds, the pipeline's counters, the damage found in the input.
    """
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
    inputs = {f"{namespace}/{t}": t for t in TOPICS}
    out_topics = {t: f"{namespace}/{t}" for t in OUTPUT_TOPICS}
    encoders = {t: JointStateEncoder(lab, len(lab)) for t, lab in pipe.output_labels.items()}
    replaced = {f"{namespace}/{t}" for t in OUTPUT_TOPICS + (FAULT_STATE,)}
    state = None
    if gf.detection is not None:  # the evaluator per sample, as the live node publishes it
        out_topics[FAULT_STATE] = f"{namespace}/{FAULT_STATE}"
        state = FaultStateEncoder(pipe.output_labels["f_hat"], gf.detection.threshold)
    t0 = time.perf_counter()
    total = 2 * max(1, sum(t.count for t in reader.topics.values()))  # read every message, then write
    msgs = []
    for m in reader.messages(log_time_order=False):  # file order is twice as fast; sorted below
        msgs.append(m)
        if progress is not None and len(msgs) % 20000 == 0:
            progress(len(msgs), total)
    msgs.sort(key=lambda m: m.log_time)  # stable (equal log times keep file order); linear when already sorted
    block = pipe.run_decoded(_decode_inputs(msgs, inputs))
    core_seconds = time.perf_counter() - t0
    writer = BagWriter(out, compression=compression, metadata_every=0, crash_safe=False)
    try:
        for tname in out_topics.values():
            writer.add_topic(tname, JOINT_STATE, OUTPUT_QOS)
        if not outputs_only:
            for m in msgs:
                if m.topic in replaced:
                    continue  # the old estimates are replaced by the new ones
                info = reader.topics.get(m.topic)
                if info is not None:
                    writer.add_topic(m.topic, info.type, info.qos)  # registers once
                    writer.write(m.topic, m.data, m.log_time, m.publish_time)
        for j in range(len(block)):
            stamp, log = int(block.stamp_ns[j]), int(block.log_ns[j])
            for name, vec in (("x_hat", block.x_hat[j]), ("residual", block.r[j]), ("f_hat", block.f_hat[j])):
                writer.write(out_topics[name], encoders[name].encode(stamp, vec), log, log)
            if state is not None:
                writer.write(out_topics[FAULT_STATE], state.encode(stamp, block.eps[j], block.flags[j]), log, log)
            if progress is not None and j % 10000 == 0:
                progress(len(msgs) + (total - len(msgs)) * j // max(1, len(block)), total)
    finally:
        writer.close()
    if progress is not None:
        progress(total, total)
    return OfflineResult(pipe.counters.samples, len(msgs), time.perf_counter() - t0, pipe.counters, reader.damage,
                         core_seconds, block.batch)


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
