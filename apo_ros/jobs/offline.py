"""Offline run: the observer over a bag's u, y, θ, as fast as the core goes, into a new bag (no
ROS needed), streaming: memory does not grow with the bag's length.

The bag is read a block at a time in log-time order (io/chunks.py); each block's u, y, θ are
decoded as arrays (a long bag read and its input bytes gathered in a process of its own,
io/readproc.py, decoded in this one; a shorter one read and decoded in a thread,
io/readahead.py; either runs up to two blocks ahead while the estimator works on the current
one; the output file is written by the writer's own thread)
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
from contextlib import closing
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..core.pipeline import FAULT_STATE, OUTPUT_TOPICS, TOPICS, EstimatorPipeline, InputBlock, InputChecker
from ..core.sources import SourcesError
from ..errors import BagError, GainsError, ParameterError, quote
from ..io.bag import INFINITE_TIME, BagReader, BagWriter
from ..io.cdr import (JOINT_STATE, CdrError, FaultStateEncoder, JointStateEncoder, decode_joint_state, decode_joint_states,
                      header_stamps)
from ..io.gains import load_gains
from ..io.readahead import read_ahead
from ..io.readproc import ReadResult, can_read_in_process, read_in_process

READ_AHEAD = 2  # blocks decoded ahead of the estimator (memory: about 20 MB each at 100 000 messages)
OUTPUT_QOS = [{"history": "keep_last", "depth": 1000, "reliability": "reliable", "durability": "volatile",
               "deadline": INFINITE_TIME, "lifespan": INFINITE_TIME, "liveliness": "automatic",
               "liveliness_lease_duration": INFINITE_TIME, "avoid_ros_namespace_conventions": False}]


@dataclass
class OfflineResult:
    """What ``run_offline`` did: samples estimated, input messages read, seconds end to end
    (read, decode, estimate, encode, write), the pipeline's counters, the damage found in the
    input (and ``lost`` messages with it), the seconds spent estimating, whether every block went
    through the batch core, how many input chunks were copied unchanged, whether the input's
    chunks were far out of log-time order, and the reading process's peak memory [MB] (None:
    read in a thread)."""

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
    reader_rss_mb: float | None = None
    diverged: str = ""  # the first divergence of the estimate, in words ('' if none): the command exits 4
    skipped: dict = field(default_factory=dict)  # sources: label -> (samples skipped, topic, held since [ns])


def namespaces_in(reader: BagReader) -> list[str]:
    """Namespaces that have u, y and theta."""
    ns = {t.rsplit("/", 1)[0] for t in reader.topics}
    return sorted(n for n in ns if all(f"{n}/{t}" in reader.topics for t in ("u", "y", "theta")))


@dataclass
class GatheredInputs:
    """The u, y, θ messages of a read block with their bytes gathered (``gather_inputs``), not yet
    decoded: what ``decode_inputs`` turns into the pipeline's ``InputBlock``. ``topic`` (K,):
    each one's index in TOPICS, in log-time order; ``log_ns`` (K,) [ns]; ``groups``, per topic,
    (where (R,): their places among the K, data (R, L) uint8: their bytes) for each message size."""

    topic: np.ndarray
    log_ns: np.ndarray
    groups: list


def gather_inputs(block, topic_index: np.ndarray) -> GatheredInputs:
    """The u, y, θ messages of a read block, their bytes as one (R, L) array per topic and
    message size (``decode_inputs`` then decodes them). ``topic_index`` (len(block),): each message's index in TOPICS, -1
    for other topics."""
    sel = np.flatnonzero(topic_index >= 0)  # the block's input messages, in log-time order
    topic = topic_index[sel].astype(np.int64)
    groups = []
    for i in range(len(TOPICS)):
        where = np.flatnonzero(topic == i)  # their places among the block's input messages
        rows = sel[where]
        sizes = block.size[rows]
        one_size = len(sizes) and bool(np.all(sizes == sizes[0]))  # the normal case: no sort for np.unique
        grps = [np.arange(len(sizes))] if one_size else [np.flatnonzero(sizes == z) for z in np.unique(sizes)]
        groups.append([(where[g], block.rows_equal_size(rows[g])) for g in grps])
    return GatheredInputs(topic, block.log_time[sel], groups)


def decode_inputs(gathered: GatheredInputs, checker) -> InputBlock:
    """``gather_inputs``' messages as the pipeline's ``InputBlock``: decoded as arrays where a
    topic's messages share one layout (``decode_joint_states``), checked as arrays by the pipeline's checker; anything else
    decoded one by one and left to the per-message rules."""
    K = len(gathered.topic)
    row = np.full(K, -1, np.int64)
    stamp = np.zeros(K, np.int64)
    raw: dict = {}
    values = []
    for i, name in enumerate(TOPICS):
        vecs: list[np.ndarray] = []
        n_ok = 0
        for where, data in gathered.groups[i]:
            same = np.zeros(len(where), bool)
            try:
                st, vals, names, same = decode_joint_states(data)
            except CdrError:
                pass
            if same.any():
                every = bool(same.all())  # the normal case: no copies
                pos = where if every else where[same]  # decoded as arrays
                if not every:
                    st, vals = st[same], vals[same]
                stamp[pos] = st
                v, ok = checker.check_many(name, vals, names)
                n = int(ok.sum())
                row[pos if n == len(ok) else pos[ok]] = n_ok + np.arange(n)
                n_ok += n
                vecs.append(v if n == len(ok) else v[ok])
                for j in np.flatnonzero(~ok):  # rejected by the checker: the per-message rules say why
                    raw[int(pos[j])] = (int(st[j]), vals[j], names)
            for k in np.flatnonzero(~same):  # another layout: decoded one by one
                try:
                    s, v, nm = decode_joint_state(data[k].tobytes())
                    raw[int(where[k])] = (s, v, nm)
                    stamp[where[k]] = s
                except CdrError as exc:
                    raw[int(where[k])] = exc
        values.append(np.concatenate(vecs) if vecs else np.zeros((0, checker.sizes[name])))
    return InputBlock(gathered.topic, gathered.log_ns, stamp, row, tuple(values), raw)


def run_offline(bag: str | Path, out: str | Path, gains_path: str | Path, namespace: str | None = None,
                outputs_only: bool = False, compression: str = "lz4", progress=None,
                block_messages: int = 100_000, reading: str = "auto", sources: str | Path | None = None) -> OfflineResult:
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
    compression : {"lz4", "zstd", "none"}
        Of the new chunks (copied chunks keep their own). lz4 by default: the new topics take
        less than half the space and the run is faster than writing them uncompressed
        (measured on an hour at 1 kHz: a 1.4 GB bag instead of 2.5 GB, and the disk no longer
        the slower side); zstd is smaller still but costs more time than it saves.
    progress : callable(done, total), optional
        Input messages read so far and in all (from metadata.yaml).
    block_messages : int
        Messages per block (memory: a few hundred bytes each, for the block being worked on and
        the ``READ_AHEAD`` blocks decoded ahead of it).
    reading : {"auto", "process", "thread"}
        Where the bag is read, beside the estimator: in a process of its own (its own GIL,
        another core: faster on a long bag; the input bytes gathered there, decoded here;
        io/readproc.py), or in a thread (read and decoded there); "auto": a process for bags of
        at least ``READ_PROCESS_MESSAGES`` messages where one can start (else a thread). The
        results are the same, byte for byte.
    sources : str or Path, optional
        A sources file (docs/formats.md#sources-file): the model's signals from the bag's own
        topics, any message type, decoded by the bag's schemas; samples made by its timing rule
        (core/sources.py) instead of the JointState contract. The outputs go to ``namespace``
        (default /apo). Read in a thread.

    Returns
    -------
    OfflineResult
    """
    t0 = time.perf_counter()
    if reading not in ("auto", "process", "thread"):
        raise ParameterError(f"must be 'auto', 'process' or 'thread', not {quote(reading)}", "reading")
    reader = BagReader(bag)
    sm = readers = None
    if sources is not None:
        gf = load_gains(gains_path)
        sm, readers = _bag_sources(sources, gf, reader, bag)
        namespace = (namespace or "/apo").rstrip("/")
        inputs = list(sm.topics)
        reading = "thread"
    else:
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
    pipe = EstimatorPipeline(g, gf.detection, gf.runtime.discretization, gf.runtime.reset_after, sources=sm)
    if sm is None:
        check_labels(reader, inputs, pipe.checker.labels, gf, gains_path, bag)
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

    copied: set[int] = set()  # serial numbers of input chunks copied unchanged
    estimate = 0.0
    samples_batch = True
    writer = BagWriter(out, compression=compression, metadata_every=0, crash_safe=False)

    def on_chunk(raw) -> None:
        writer.copy_chunk(raw, {copy_ids[c]: n for c, n in raw.counts.items()})
        copied.add(raw.serial)

    args = (str(bag), inputs, sorted(replaced), sorted(copy_ids), outputs_only, block_messages,
            pipe.checker.labels, pipe.checker.sizes)
    found = ReadResult()
    source = None
    if _in_process(reading, reader):  # it starts now: it imports and reads while the writer is set up
        try:  # the bytes gathered there, decoded here: the reading process is the slower side
            source = read_in_process(read_inputs, args + (False,), READ_AHEAD, None if outputs_only else on_chunk,
                                     found, where=str(bag))
        except BagError:
            if reading == "process":
                writer.abort()
                raise
        import scipy.linalg  # noqa: F401 - meanwhile, what the estimator's first block would import
    if source is None and readers is not None:
        source = read_ahead(lambda cb: _keep_return(read_blocks(str(bag), sorted(replaced), sorted(copy_ids),
                                                                outputs_only, block_messages, cb,
                                                                read_sources(readers)), found),
                            READ_AHEAD, None if outputs_only else on_chunk)
    elif source is None:
        source = read_ahead(lambda cb: _keep_return(read_inputs(*args, True, cb), found), READ_AHEAD,
                            None if outputs_only else on_chunk)
    with writer, closing(source):
        for ch in cr.channels:
            if outputs_only or ch.topic in replaced:
                continue
            info = reader.topics.get(ch.topic)
            qos = info.qos if info is not None else []
            type_name = info.type if info is not None else ch.schema_name
            # a copied topic keeps its channel as it was: schema (none: none), metadata, message encoding
            writer.add_topic(ch.topic, type_name, qos, channel_id=ch.id if ch.id in copy_ids else None,
                             schema=(ch.schema_name, ch.schema_encoding, ch.schema_data), metadata=ch.metadata,
                             message_encoding=ch.message_encoding)
        for t in out_topics:
            writer.add_topic(t, JOINT_STATE, OUTPUT_QOS)
        last = None
        for inp, rest, topic_of, read in source:
            a = time.perf_counter()
            if isinstance(inp, SourceArrays):
                for topic, log, exc in inp.rejected:
                    pipe.reject(topic, f"unreadable message at {log * 1e-9:.6f} s ({exc})")
                ob = pipe.run_sources(inp.t, inp.vals, inp.arrival, inp.log_of)
                last = inp
            else:
                if not isinstance(inp, InputBlock):
                    inp = decode_inputs(inp, pipe.checker)
                ob = pipe.run_block(inp, final=False)
            estimate += time.perf_counter() - a
            samples_batch &= ob.batch or not len(ob)
            _write_outputs(writer, out_topics, encoders, ob)
            if rest is not None:
                writer.write_block(*rest, topic_of)
            if progress is not None:
                progress(min(read, total), total)
        if sm is not None:
            empty = {tp: np.zeros(0, np.int64) for tp in sm.topics}
            ob = pipe.run_sources(empty, {tp: np.zeros((0, len(p.signals))) for tp, p in sm.topics.items()}, empty,
                                  last.log_of if last is not None else (lambda a: a), final=True)
        else:
            ob = pipe.run_block(InputBlock.empty(len(TOPICS), pipe.checker.sizes), final=True)
        _write_outputs(writer, out_topics, encoders, ob)
    if progress is not None:
        progress(total, total)
    f = found.finish
    return OfflineResult(pipe.counters.samples, f.read, time.perf_counter() - t0, pipe.counters, f.damage,
                         estimate, samples_batch and pipe.counters.samples > 0, f.lost, len(copied),
                         f.unsorted, found.peak_rss_mb, pipe.first_diverged or "",
                         _skip_summary(pipe) if sm is not None else {})


def _skip_summary(pipe) -> dict:
    """Per signal that skipped samples: (count, topic, since when [ns] or None: no value yet)."""
    a = pipe.assembler
    last = {sk.label: sk for sk in a.skips}
    return {lab: (n, a.sm.signals[lab].topic, last[lab].since if lab in last else None)
            for lab, n in a.skipped.items() if n}


def _bag_sources(path, gf, reader: BagReader, bag):
    """The sources file for these gains, checked against the bag: each topic there, with the type
    the file maps it with, read by the bag's own schema (the installed definition only where the
    bag has none). SourcesError naming the file, the signal and the culprit."""
    from ..io.sources import installed_definition, load_sources, topic_readers

    lab = gf.gains.labels
    sm = load_sources(path, {"inputs": lab["inputs"], "outputs": lab["outputs"], "parameters": lab["parameters"]})
    channels = {ch.topic: ch for ch in reader.chunk_reader().channels}
    for topic, plan in sm.topics.items():
        where = f"{sm.source}: signals.{plan.signals[0].label}"
        info = reader.topics.get(topic)
        have = info.type if info is not None else (channels[topic].schema_name if topic in channels else None)
        if have is None:
            raise SourcesError(f"topic {topic} is not in the bag {bag} (its topics: {sorted(reader.topics)[:12]})", where)
        if have != plan.type:
            raise SourcesError(f"{topic} is mapped as {plan.type}, the bag has it as {have}", where)

    def definition(topic: str, type_name: str) -> str:
        ch = channels.get(topic)
        if ch is not None and ch.schema_encoding == "ros2msg" and ch.schema_data:
            data = ch.schema_data
            return data.decode("utf-8", "replace") if isinstance(data, (bytes, bytearray, memoryview)) else str(data)
        return installed_definition(type_name)

    return sm, topic_readers(sm, definition)


GAINS_MISFIT = "do not fit the bag"  # in the error of gains for another model (batch counts those rows)


def check_labels(reader: BagReader, inputs: list[str], labels: dict, gf, gains_path, bag) -> None:
    """The first message of each input topic names its entries (JointState name[]): they must be
    the gains' labels, in any order - else the gains are for another model, and every message
    would be rejected: GainsError (exit 2) naming the labels on both sides, before any work."""
    seen: dict[str, list[str]] = {}
    for msg in reader.messages(topics=inputs):
        if msg.topic in seen:
            continue
        try:
            _, _, names = decode_joint_state(msg.data)
        except CdrError:
            continue  # the per-message rules report it
        seen[msg.topic] = names
        if len(seen) == len(inputs):
            break
    wrong = []
    for topic, names in seen.items():
        want = labels[topic.rsplit("/", 1)[1]]
        if names and sorted(names) != sorted(want):
            wrong.append(f"{topic}: the bag's {names}, the gains' {want}")
    if wrong:
        model = f" (designed for model '{gf.model.name}')" if gf.model.name else ""
        raise GainsError(f"the gains{model} {GAINS_MISFIT} {bag}: " + "; ".join(wrong), str(gains_path))


@dataclass
class ReadFindings:
    """What reading the bag found (``read_inputs``' return value): input messages read, the
    damage (text, '' if none), messages known lost with it, whether the chunks were far out of
    log-time order (they were sorted)."""

    read: int
    damage: str
    lost: int
    unsorted: bool


def read_inputs(bag: str, inputs: list[str], replaced: list[str], copy_ids: list[int], outputs_only: bool,
                block_messages: int, labels: dict, sizes: dict, decode: bool, chunk_seen):
    """The bag's blocks in log-time order, each as (its u, y, θ gathered, ``gather_inputs``, and
    decoded, ``decode_inputs`` - with ``decode`` False only gathered, for the caller to decode; its
    messages to copy one by one - those of chunks not copied whole, usually none - as
    (block, rows) or None; the topic of each channel; input messages read so far), the chunks
    to copy whole (nothing but channels in ``copy_ids``) passed to ``chunk_seen`` in their
    places. Returns the ``ReadFindings``. Runs in a reading process of its own or a thread
    (``run_offline``): everything it is given and yields pickles."""
    checker = InputChecker(labels, sizes)
    index_of = None  # channel id -> index in TOPICS (-1: other)

    def take(block, topic_of):
        nonlocal index_of
        if index_of is None or len(index_of) != len(topic_of) + 1:
            index_of = np.array([inputs.index(t) if t in inputs else -1 for t in topic_of] + [-1], np.int8)
        gathered = gather_inputs(block, index_of[block.channel])
        return decode_inputs(gathered, checker) if decode else gathered

    return (yield from read_blocks(bag, replaced, copy_ids, outputs_only, block_messages, chunk_seen, take))


def read_blocks(bag: str, replaced: list[str], copy_ids: list[int], outputs_only: bool, block_messages: int,
                chunk_seen, take):
    """``read_inputs`` with ``take(block, topic_of)`` making each block's input (the JointState
    contract's u, y, θ, or a sources file's topics: ``read_sources``)."""
    reader = BagReader(bag)
    cr = reader.chunk_reader()
    copy = set(copy_ids)
    drop = set(replaced)
    whole = np.zeros(0, bool)  # by chunk serial number: copied whole

    def seen(raw) -> None:
        nonlocal whole
        if raw.counts and all(c in copy for c in raw.counts):
            if raw.serial >= len(whole):
                whole = np.concatenate([whole, np.zeros(max(raw.serial + 1 - len(whole), 1024), bool)])
            whole[raw.serial] = True
            # its bytes as arrays (ChunkWriter takes either): out of a reading process's pickle stream, one copy less
            raw.record, raw.index = np.frombuffer(raw.record, np.uint8), np.frombuffer(raw.index, np.uint8)
            chunk_seen(raw)
    copy_mask = None  # copied channels
    for block, topic_of in reader.blocks(max_messages=block_messages, chunk_reader=cr,
                                         on_chunk=None if outputs_only else seen):
        if copy_mask is None or len(copy_mask) != len(topic_of) + 1:
            copy_mask = np.array([not outputs_only and t not in drop for t in topic_of] + [False])
        inp = take(block, topic_of)
        chunk = block.chunk
        done = np.zeros(len(chunk), bool)
        known = (chunk >= 0) & (chunk < len(whole))
        done[known] = whole[chunk[known]]
        rows = np.flatnonzero(copy_mask[block.channel] & ~done)
        yield inp, ((block, rows) if len(rows) else None), topic_of, cr.read
    return ReadFindings(cr.read, reader.damage, reader.lost, reader.unsorted)


@dataclass
class SourceArrays:
    """A block's messages of a sources file's topics, read by their field paths (``read_sources``):
    per topic times [ns] (header stamp, or log time), values (R, k), arrival (their positions in
    the bag's log-time order); the block's log times from ``base`` on; the messages that could not
    be read, as (topic, log time, CdrError)."""

    t: dict
    vals: dict
    arrival: dict
    log_ns: np.ndarray
    base: int
    rejected: list

    def log_of(self, arrival: np.ndarray) -> np.ndarray:
        return self.log_ns[np.asarray(arrival, np.int64) - self.base]


def read_sources(readers: dict):
    """A ``take`` for ``read_blocks``: each block's messages of the readers' topics, read."""
    base = 0

    def take(block, topic_of):
        nonlocal base
        t, vals, arrival, rejected = {}, {}, {}, []
        chan = np.asarray(block.channel)
        for topic, r in readers.items():
            ids = [i for i, name in enumerate(topic_of) if name == topic]
            rows = np.flatnonzero(np.isin(chan, ids)) if ids else np.zeros(0, np.int64)
            ts = np.zeros(len(rows), np.int64)
            vs = np.zeros((len(rows), len(r.paths)))
            ok = np.zeros(len(rows), bool)
            sizes = block.size[rows]
            for size in np.unique(sizes):
                g = np.flatnonzero(sizes == size)
                data = block.rows_equal_size(rows[g])
                st, v, good, errors = r.read_many(data)
                ts[g], vs[g], ok[g] = st, v, good
                rejected += [(topic, int(block.log_time[rows[g[k]]]), exc) for k, exc in errors]
            if not r.stamped:
                ts = block.log_time[rows].astype(np.int64)
            t[topic], vals[topic], arrival[topic] = ts[ok], vs[ok], base + rows[ok].astype(np.int64)
        out = SourceArrays(t, vals, arrival, np.asarray(block.log_time, np.int64).copy(), base, rejected)
        base += len(block)
        return out

    return take


def _keep_return(gen, result: ReadResult):
    """``gen``'s items, its return value kept in ``result.finish``."""
    result.finish = yield from gen


READ_PROCESS_MESSAGES = 1_000_000  # bags of at least this many messages are read in a process of their own


def _in_process(reading: str, reader: BagReader) -> bool:
    if reading == "auto":
        return reader.message_count >= READ_PROCESS_MESSAGES and can_read_in_process()
    return reading == "process"


def _write_outputs(writer: BagWriter, topics: list[str], encoders: list, ob) -> None:
    if not len(ob):
        return
    st = header_stamps(ob.stamp_ns)  # split once for every topic
    rows = [(encoders[0], st, ob.x_hat), (encoders[1], st, ob.r), (encoders[2], st, ob.f_hat)]
    if len(encoders) > 3:
        rows.append((encoders[3], st, ob.eps, ob.flags))  # encoded straight into the records
    writer.write_samples(topics, rows, ob.log_ns)
