"""Offline run: the observer over a bag's u, y, θ, as fast as the core goes, into a new bag (no
ROS needed), streaming: memory does not grow with the bag's length.

The bag is read a block at a time in log-time order (io/chunks.py); each block's u, y, θ are
decoded as arrays (both in a thread that runs up to two blocks ahead, io/readahead.py, while
the estimator works on the current one; the output file is written by the writer's own thread)
and go through the same ``EstimatorPipeline`` the live observer node uses
(``run_block``: pairing, checks, core, evaluator), so the f_hat written here equals the live
one on the same input. Where the messages are clean (the normal case) the batch core and the
vectorised evaluator compute a block at once; anything unusual goes message by message through
the same rules. The new bag holds x_hat, residual, f_hat and, with detection thresholds,
fault_state (JointState, stamped with their samples' stamps, logged at the log time of the
message that completed the sample) and, unless ``outputs_only``, every other message of the
input bag: chunks without an old estimate in them are copied as they are (compressed bytes and
all), the others message by message.
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..core.pipeline import FAULT_STATE, OUTPUT_TOPICS, TOPICS, EstimatorPipeline, InputBlock
from ..errors import BagError
from ..io.bag import INFINITE_TIME, BagReader, BagWriter
from ..io.cdr import (JOINT_STATE, CdrError, FaultStateEncoder, JointStateEncoder, decode_joint_state, decode_joint_states,
                      header_stamps)
from ..io.gains import load_gains
from ..io.readahead import read_ahead

READ_AHEAD = 2  # blocks decoded ahead of the estimator (memory: about 20 MB each at 100 000 messages)
OUTPUT_QOS = [{"history": "keep_last", "depth": 1000, "reliability": "reliable", "durability": "volatile",
               "deadline": INFINITE_TIME, "lifespan": INFINITE_TIME, "liveliness": "automatic",
               "liveliness_lease_duration": INFINITE_TIME, "avoid_ros_namespace_conventions": False}]


@dataclass
class OfflineResult:
    """What ``run_offline`` did: samples estimated, input messages read, seconds end to end
    (read, decode, estimate, encode, write), the pipeline's counters, the damage found in the
    input (and ``lost`` messages with it), the seconds spent estimating, whether every block went
    through the batch core, and how many input chunks were copied unchanged."""

    samples: int
    messages_in: int
    seconds: float
    counters: object
    damage: str
    estimate_seconds: float = 0.0
    batch: bool = False
    lost: int = 0
    chunks_copied: int = 0
    unsorted: bool = False


def namespaces_in(reader: BagReader) -> list[str]:
    """Namespaces that have u, y and theta."""
    ns = {t.rsplit("/", 1)[0] for t in reader.topics}
    return sorted(n for n in ns if all(f"{n}/{t}" in reader.topics for t in ("u", "y", "theta")))


def input_block(block, topic_index: np.ndarray, checker) -> InputBlock:
    """The u, y, θ messages of a read block as the pipeline's ``InputBlock``: decoded as arrays
    where a topic's messages share one layout (``decode_joint_states``), checked as arrays by the
    pipeline's checker; anything else decoded one by one and left to the per-message rules.
    ``topic_index`` (len(block),): each message's index in TOPICS, -1 for other topics."""
    sel = np.flatnonzero(topic_index >= 0)  # the block's input messages, in log-time order
    K = len(sel)
    topic = topic_index[sel].astype(np.int64)
    row = np.full(K, -1, np.int64)
    stamp = np.zeros(K, np.int64)
    raw: dict = {}
    values = []
    for i, name in enumerate(TOPICS):
        where = np.flatnonzero(topic == i)  # their places among the block's input messages
        rows = sel[where]
        vecs: list[np.ndarray] = []
        n_ok = 0
        sizes = block.size[rows]
        one_size = len(sizes) and bool(np.all(sizes == sizes[0]))  # the normal case: no sort for np.unique
        for grp in [np.arange(len(sizes))] if one_size else [np.flatnonzero(sizes == z) for z in np.unique(sizes)]:
            same = np.zeros(len(grp), bool)
            try:
                st, vals, names, same = decode_joint_states(block.rows_equal_size(rows[grp]))
            except CdrError:
                pass
            if same.any():
                every = bool(same.all())  # the normal case: no copies
                lay = grp if every else grp[same]  # decoded as arrays
                if not every:
                    st, vals = st[same], vals[same]
                pos = where[lay]
                stamp[pos] = st
                v, ok = checker.check_many(name, vals, names)
                n = int(ok.sum())
                row[pos if n == len(ok) else pos[ok]] = n_ok + np.arange(n)
                n_ok += n
                vecs.append(v if n == len(ok) else v[ok])
                for j in np.flatnonzero(~ok):  # rejected by the checker: the per-message rules say why
                    raw[int(pos[j])] = (int(st[j]), vals[j], names)
            for k in grp[~same]:  # another layout: decoded one by one
                try:
                    s, v, nm = decode_joint_state(block.data(int(rows[k])))
                    raw[int(where[k])] = (s, v, nm)
                    stamp[where[k]] = s
                except CdrError as exc:
                    raw[int(where[k])] = exc
        values.append(np.concatenate(vecs) if vecs else np.zeros((0, checker.sizes[name])))
    return InputBlock(topic, block.log_time[sel], stamp, row, tuple(values), raw)


def run_offline(bag: str | Path, out: str | Path, gains_path: str | Path, namespace: str | None = None,
                outputs_only: bool = False, compression: str = "none", progress=None,
                block_messages: int = 100_000) -> OfflineResult:
    """The observer over a bag's u, y, θ of one namespace, into a new bag, streaming.

    Parameters
    ----------
    bag, out : str or Path
        The input bag folder and the new one (must not exist, or be empty; it appears complete
        or not at all).
    gains_path : str or Path
        A gains file.
    namespace : str, optional
        Whose u, y, θ (default: the only namespace that has them).
    outputs_only : bool
        Write only x_hat, residual, f_hat, fault_state (default: also a copy of every other
        input message).
    compression : {"none", "zstd", "lz4"}
        Of the new chunks (copied chunks keep their own).
    progress : callable(done, total), optional
        Input messages read so far and in all (from metadata.yaml).
    block_messages : int
        Messages per block (memory: a few hundred bytes each, for the block being worked on and
        the ``READ_AHEAD`` blocks decoded ahead of it).

    Returns
    -------
    OfflineResult
    """
    t0 = time.perf_counter()
    reader = BagReader(bag)
    names = namespaces_in(reader)
    if namespace is None:
        if len(names) != 1:
            raise BagError(f"needs --namespace: the bag has u, y, theta in {names or 'no namespace'}", str(bag))
        namespace = names[0]
    namespace = namespace.rstrip("/")
    if namespace not in names:
        raise BagError(f"no {namespace}/u, /y and /theta in the bag (namespaces with them: {names})", str(bag))
    inputs = [f"{namespace}/{t}" for t in TOPICS]
    reader.check_types(inputs)
    gf = load_gains(gains_path)
    g = gf.gains
    pipe = EstimatorPipeline(g, gf.detection, gf.runtime.discretization, gf.runtime.reset_after)
    out_names = list(OUTPUT_TOPICS) + ([FAULT_STATE] if gf.detection is not None else [])
    out_topics = [f"{namespace}/{t}" for t in out_names]
    encoders = [JointStateEncoder(lab, len(lab)) for lab in pipe.output_labels.values()]
    if gf.detection is not None:  # the evaluator per sample, as the live node publishes it
        encoders.append(FaultStateEncoder(pipe.output_labels["f_hat"], gf.detection.threshold))
    replaced = {f"{namespace}/{t}" for t in OUTPUT_TOPICS + (FAULT_STATE,)}
    cr = reader.chunk_reader()
    total = max(1, reader.message_count)
    single = len(reader.files) == 1
    copy_ids: dict[int, str] = {}  # input channel id -> topic (one file), copied under the same id
    if single and not outputs_only:
        copy_ids = {ch.id: ch.topic for ch in cr.channels if ch.topic not in replaced}

    def copied_whole(raw) -> bool:  # a chunk with nothing but copied channels: written as it is
        return bool(raw.counts) and all(c in copy_ids for c in raw.counts)

    def decoded(chunk_seen):
        """The blocks' u, y, θ decoded (``input_block``) and the block's messages to copy one by
        one (those of chunks not copied whole; usually none), with the messages read so far:
        run ahead of the estimator in a thread of its own (read_ahead), the chunks to copy
        whole passed to ``chunk_seen`` in their places."""
        whole: set[int] = set()

        def seen(raw) -> None:
            if copied_whole(raw):
                whole.add(raw.serial)
                chunk_seen(raw)
        index_of = copy_mask = None  # channel id -> index in TOPICS (-1: other); copied channels
        for block, topic_of in reader.blocks(max_messages=block_messages, chunk_reader=cr,
                                             on_chunk=None if outputs_only else seen):
            if index_of is None or len(index_of) != len(topic_of) + 1:
                index_of = np.array([inputs.index(t) if t in inputs else -1 for t in topic_of] + [-1], np.int8)
                copy_mask = np.array([not outputs_only and t not in replaced for t in topic_of] + [False])
            inp = input_block(block, index_of[block.channel], pipe.checker)
            rows = np.flatnonzero(copy_mask[block.channel] & ~np.isin(block.chunk, list(whole)))
            yield inp, ((block, rows) if len(rows) else None), topic_of, cr.read

    copied: set[int] = set()  # serial numbers of input chunks copied unchanged
    estimate = 0.0
    samples_batch = True
    writer = BagWriter(out, compression=compression, metadata_every=0, crash_safe=False)
    with writer:
        for ch in cr.channels:
            if outputs_only or ch.topic in replaced:
                continue
            info = reader.topics.get(ch.topic)
            qos = info.qos if info is not None else []
            type_name = info.type if info is not None else ch.schema_name
            if ch.id in copy_ids:
                writer.add_topic(ch.topic, type_name, qos, channel_id=ch.id,
                                 schema=(ch.schema_name, ch.schema_encoding, ch.schema_data), metadata=ch.metadata)
            else:
                writer.add_topic(ch.topic, type_name, qos)
        for t in out_topics:
            writer.add_topic(t, JOINT_STATE, OUTPUT_QOS)

        def on_chunk(raw) -> None:
            writer.copy_chunk(raw, {copy_ids[c]: n for c, n in raw.counts.items()})
            copied.add(raw.serial)

        for inp, rest, topic_of, read in read_ahead(decoded, READ_AHEAD, None if outputs_only else on_chunk):
            a = time.perf_counter()
            ob = pipe.run_block(inp, final=False)
            estimate += time.perf_counter() - a
            samples_batch &= ob.batch or not len(ob)
            _write_outputs(writer, out_topics, encoders, ob)
            if rest is not None:
                writer.write_block(*rest, topic_of)
            if progress is not None:
                progress(min(read, total), total)
        ob = pipe.run_block(InputBlock.empty(len(TOPICS), pipe.checker.sizes), final=True)
        _write_outputs(writer, out_topics, encoders, ob)
    if progress is not None:
        progress(total, total)
    return OfflineResult(pipe.counters.samples, cr.read, time.perf_counter() - t0, pipe.counters, reader.damage,
                         estimate, samples_batch and pipe.counters.samples > 0, reader.lost, len(copied),
                         reader.unsorted)


def _write_outputs(writer: BagWriter, topics: list[str], encoders: list, ob) -> None:
    if not len(ob):
        return
    st = header_stamps(ob.stamp_ns)  # split once for every topic
    rows = [(encoders[0], st, ob.x_hat), (encoders[1], st, ob.r), (encoders[2], st, ob.f_hat)]
    if len(encoders) > 3:
        rows.append((encoders[3], st, ob.eps, ob.flags))  # encoded straight into the records
    writer.write_samples(topics, rows, ob.log_ns)
