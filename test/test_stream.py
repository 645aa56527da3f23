"""Bags of any length (issue 13), on small bags: the streaming offline run equals the message-by-
message pipeline whatever the block size, its output reads back value for value with rosbags and
the mcap reader; report's streaming metrics equal an in-memory computation over arrays read by
rosbags (with every sample plotted and with envelopes); chunks far out of log order are sorted
and said so; a damaged chunk in the middle costs offline, report and recover exactly its own
messages. The long bags themselves are in bench/long_bags.py."""
import io
import subprocess
import sys

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader
from mcap.exceptions import EndOfFile
from mcap.records import Channel, Message
from mcap.stream_reader import StreamReader
from rosbags.rosbag2 import Reader as RosbagsReader

from apo_ros.core.pipeline import EstimatorPipeline
from apo_ros.io.bag import BagReader, BagWriter, metadata_document, recover, write_metadata
from apo_ros.io.cdr import JOINT_STATE, decode_joint_state
from apo_ros.io.gains import load_gains
from apo_ros.jobs.offline import run_offline
from apo_ros.jobs.report import make_report
from apo_ros.sim.metrics import compute_metrics, fault_windows_from_truth
from apo_ros.sim.simulation import channel_names
from conftest import ROOT
from test_bag import TYPESTORE, assert_same, raw_messages, read_mcap, read_rosbags

sys.path.insert(0, str(ROOT / "tools"))
from make_long_bag import write_jittered_recording, write_long_bag  # noqa: E402

GAINS = ROOT / "config" / "circuit_apo.yaml"
INPUTS = ["/circuit/u", "/circuit/y", "/circuit/theta"]


@pytest.fixture(scope="module")
def long_bag(tmp_path_factory):
    """32 s at 1 kHz from the plant simulation: the paper scenario's faults, zstd chunks."""
    folder = tmp_path_factory.mktemp("stream") / "l32"
    write_long_bag(folder, 32 / 60)
    return folder


@pytest.fixture(scope="module")
def offline_out(long_bag, tmp_path_factory):
    out = tmp_path_factory.mktemp("stream_out") / "o32"
    res = run_offline(long_bag, out, GAINS)
    assert res.samples == 32_000 and res.batch and res.chunks_copied > 0
    return out


def pipeline_message_by_message(folder):
    """f_hat per stamp and the counters of the live node's pipeline fed one message at a time."""
    gf = load_gains(GAINS)
    pipe = EstimatorPipeline(gf.gains, gf.detection, gf.runtime.discretization, gf.runtime.reset_after)
    want = {}
    for m in BagReader(folder).messages(INPUTS):
        for o in pipe.add(m.topic.rsplit("/", 1)[1], *decode_joint_state(m.data)):
            want[o.stamp_ns] = o.f_hat
    return want, pipe.counters


def test_offline_equals_the_message_by_message_pipeline_in_any_block_size(long_bag, offline_out, tmp_path):
    want, counters = pipeline_message_by_message(long_bag)
    small = tmp_path / "small_blocks"
    res = run_offline(long_bag, small, GAINS, block_messages=7_919, outputs_only=True)  # blocks end mid-sample
    assert res.counters == counters and res.samples == len(want) == 32_000
    # the inputs copied with their chunks: every input topic byte for byte, with its log and publish times
    src = raw_messages(long_bag)
    copied = raw_messages(offline_out, list(src))
    for t in src:
        assert src[t] == copied[t], t
    # the outputs read back by two independent readers, value for value (rosbags decodes in Python,
    # the slow part of this test: read once)
    meta = yaml.safe_load((offline_out / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    outputs = [t["topic_metadata"]["name"] for t in meta["topics_with_message_count"]
               if t["topic_metadata"]["name"] not in src]
    assert sorted(outputs) == [f"/circuit/{t}" for t in ("f_hat", "fault_state", "residual", "x_hat")], outputs
    out = read_rosbags(offline_out, outputs)
    assert_same(out, read_mcap(offline_out, outputs))
    for back in (out, read_rosbags(small, ["/circuit/f_hat"])):
        got = {s: v for _, s, v in back["/circuit/f_hat"]}
        assert sorted(got) == sorted(want)
        assert max(np.abs(got[s] - want[s]).max() for s in want) <= 1e-12


def in_memory_metrics(folder):
    """The metrics from arrays held in memory, read by rosbags: samples = stamps shared by f_hat,
    residual and f; flags from fault_state's effort[]; x and x_hat at every sample."""
    series = {}
    with RosbagsReader(folder) as r:
        for conn, _, raw in r.messages():
            if conn.topic.rsplit("/", 1)[1] not in ("f_hat", "residual", "f", "x", "x_hat", "fault_state"):
                continue
            m = TYPESTORE.deserialize_cdr(raw, conn.msgtype)
            stamp = m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec
            value = np.array(m.effort) if conn.topic.endswith("fault_state") else np.array(m.position)
            series.setdefault(conn.topic.rsplit("/", 1)[1], {})[stamp] = value
            if conn.topic.endswith("f_hat"):
                labels = list(m.name)
    keys = sorted(set(series["f_hat"]) & set(series["residual"]) & set(series["f"]))
    get = lambda k: np.array([series[k][s] for s in keys])  # noqa: E731
    t = (np.array(keys) - keys[0]) / 1e9
    f = get("f")
    return compute_metrics(t, f, get("f_hat"), fault_windows_from_truth(t, f), get("fault_state") > 0.5,
                           get("x"), get("x_hat"), get("residual"), channel_names(labels)), len(keys)


def assert_metrics_close(a, b, rtol=1e-12):
    assert len(a.faults) == len(b.faults) > 0
    for fa, fb in zip(a.faults, b.faults):
        for k in ("channel", "label", "start", "end"):
            assert getattr(fa, k) == getattr(fb, k)
        for k in ("amplitude", "f_rms", "rmse", "max_err", "detection_delay", "recovery"):
            x, y = getattr(fa, k), getattr(fb, k)
            assert (x is None) == (y is None), k
            if x is not None:
                assert abs(x - y) <= rtol * max(abs(x), 1e-300), (k, x, y)
    for k in ("fault_free_rms", "fault_free_max", "residual_fault_free_max", "state_rmse", "false_alarms",
              "isolation_errors", "duration"):
        np.testing.assert_allclose(np.asarray(getattr(a, k), float), np.asarray(getattr(b, k), float), rtol=rtol,
                                   atol=0, err_msg=k)


def test_report_streams_metrics_equal_to_an_in_memory_computation(offline_out, tmp_path):
    want, n = in_memory_metrics(offline_out)
    assert sum(fm.detection_delay is not None for fm in want.faults) == 2  # both faults flagged
    every = make_report(offline_out, tmp_path / "every")
    env = make_report(offline_out, tmp_path / "envelope", raw_limit=1_000)  # figures from min/max envelopes
    assert not every.envelope and env.envelope and every.samples == env.samples == {"/circuit": n}
    for rep in (every, env):
        assert_metrics_close(rep.metrics["/circuit"], want)
        assert rep.table == every.table and not rep.late
        assert [f.name for f in rep.files] == ["fig2_residual_r1.png", "fig3_residual_r2.png", "fig3_residual_r3.png", "fig4_fault_f1.png",
                                              "fig5_fault_f2.png"]
        assert all(f.stat().st_size > 20_000 for f in rep.files)


def test_chunks_far_out_of_log_order_are_sorted_and_said_so(long_bag, tmp_path):
    """The input's second half written before its first: offline reads in log-time order (the
    same f_hat as the ordered bag) and says that the chunks were out of order."""
    src = tmp_path / "shuffled"
    msgs = list(BagReader(long_bag).messages(INPUTS))
    half = len(msgs) // 2
    with BagWriter(src, metadata_every=0, crash_safe=False) as w:
        for t in INPUTS:
            w.add_topic(t, JOINT_STATE, BagReader(long_bag).topics[t].qos)
        for m in msgs[half:] + msgs[:half]:
            w.write(m.topic, m.data, m.log_time, m.publish_time)
    with open(src / "shuffled_0.mcap", "rb") as fh:
        ci = make_reader(fh).get_summary().chunk_indexes
    assert ci[0].message_start_time > ci[-1].message_end_time  # really out of order in the file
    p = subprocess.run([sys.executable, "-m", "apo_ros", "offline", str(src), "-o", str(tmp_path / "out"),
                        "--gains", str(GAINS), "--outputs-only"], capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    assert "out of log-time order" in p.stderr
    want, _ = pipeline_message_by_message(long_bag)
    got = {s: v for _, s, v in read_rosbags(tmp_path / "out")["/circuit/f_hat"]}
    assert sorted(got) == sorted(want) and max(np.abs(got[s] - want[s]).max() for s in want) <= 1e-12


def _file_order(path):
    """(topic, log time, data) of every message of an MCAP file in file order, by the official
    mcap stream reader (a crashed file: up to where it ends)."""
    out, topics = [], {}
    try:
        for r in StreamReader(open(path, "rb")).records:
            if isinstance(r, Channel):
                topics[r.id] = r.topic
            elif isinstance(r, Message):
                out.append((topics[r.channel_id], r.log_time, bytes(r.data)))
    except EndOfFile:  # no footer
        pass
    return out


def _f_hat(folder):
    return {s: v for s, v, _ in (decode_joint_state(m.data) for m in BagReader(folder).messages(["/circuit/f_hat"]))}


def test_a_crashed_jittered_recording_and_a_mixed_bag_are_read_in_one_log_time_order(tmp_path):
    """A crashed recording (no summary, no footer) of 300 000 messages whose arrival order jitters
    by up to 3 ms against log time, and a two-file bag of an indexed file (u, y, x) and such an
    unindexed one (theta, f) over the same time: messages() gives one log-time order, ties in
    file order (the bag's files in turn), exactly the stable sort of what the official stream
    reader reads in file order; offline on either gives the f_hat of the ordered bag (to 1e-12,
    as in any block size: the batch core's blocks fall elsewhere)."""
    src = tmp_path / "ordered"
    write_long_bag(src, 1.0)  # 60 s at 1 kHz, five topics: 300 000 messages
    crashed = tmp_path / "crashed"
    assert write_jittered_recording(src, crashed, 3_000_000) == 300_000
    (path,) = crashed.glob("*.mcap")
    file_order = _file_order(path)
    logs = [t for _, t, _ in file_order]
    assert len(file_order) == 300_000 and path.read_bytes()[-8:] != b"\x89MCAP0\r\n"
    late = np.maximum.accumulate(logs) - np.array(logs)  # how far each arrives after a later-logged one
    assert 2_000_000 <= late.max() < 3_000_000 and (late > 0).sum() > 50_000  # jittered through and through
    r = BagReader(crashed)
    got = [(m.topic, m.log_time, m.data) for m in r.messages()]
    assert got == sorted(file_order, key=lambda m: m[1])  # one log-time order, ties in file order
    assert r.damage == "crashed_0.mcap: cut short after 300000 messages (no footer)"

    short = tmp_path / "short"  # 20 s
    write_long_bag(short, 1 / 3)
    mixed = tmp_path / "mixed"  # an indexed file and an unindexed one, interleaved in time
    write_jittered_recording(short, tmp_path / "a", 1, crash=False, topics=["/circuit/u", "/circuit/y", "/circuit/x"])
    write_jittered_recording(short, tmp_path / "b", 3_000_000, topics=["/circuit/theta", "/circuit/f"])
    mixed.mkdir()
    (tmp_path / "a" / "a_0.mcap").rename(mixed / "mixed_0.mcap")
    (tmp_path / "b" / "b_0.mcap").rename(mixed / "mixed_1.mcap")
    info = BagReader(short)
    files = [{"path": f"mixed_{i}.mcap", "starting_time": {"nanoseconds_since_epoch": info.start_ns},
              "duration": {"nanoseconds": info.end_ns - info.start_ns}, "message_count": n}
             for i, n in enumerate((60_000, 40_000))]
    write_metadata(mixed, metadata_document(list(info.topics.values()), files, info.start_ns, info.end_ns, 100_000))
    with open(mixed / "mixed_0.mcap", "rb") as fh:
        assert make_reader(fh).get_summary().chunk_indexes  # indexed
    both = _file_order(mixed / "mixed_0.mcap") + _file_order(mixed / "mixed_1.mcap")
    r = BagReader(mixed)
    got = [(m.topic, m.log_time, m.data) for m in r.messages()]
    assert got == sorted(both, key=lambda m: m[1]) and len(got) == 100_000
    assert r.damage == "mixed_1.mcap: cut short after 40000 messages (no footer)"

    for bag, ordered, n in ((crashed, src, 60_000), (mixed, short, 20_000)):
        want = _f_hat(_offline(ordered, tmp_path / f"o_{ordered.name}", n))
        got = _f_hat(_offline(bag, tmp_path / f"o_{bag.name}", n))
        assert sorted(got) == sorted(want) and len(want) == n
        assert max(np.abs(got[s] - want[s]).max() for s in want) <= 1e-12, bag.name  # as for any block size


def _offline(bag, out, samples):
    res = run_offline(bag, out, GAINS, outputs_only=True)
    assert res.samples == samples and res.batch, res
    return out


def _damage_middle_chunk(folder):
    """Scribble over the middle of the middle chunk; returns every message as (topic, log time,
    data) and the damaged chunk's ones, read before the damage."""
    path = next(folder.glob("*.mcap"))
    with open(path, "rb") as fh:
        reader = make_reader(fh)
        ci = sorted(reader.get_summary().chunk_indexes, key=lambda c: c.chunk_start_offset)
        everything = []
        for _, c, m in reader.iter_messages(log_time_order=False):
            everything.append((c.topic, m.log_time, bytes(m.data)))
    k = len(ci) // 2
    with open(path, "rb") as fh:  # the messages in chunk k, by mcap's own record reader
        fh.seek(ci[k].chunk_start_offset)
        records = StreamReader(io.BytesIO(fh.read(ci[k].chunk_length)), skip_magic=True).records  # its messages
        fh.seek(0)
        topic_of = {cid: c.topic for cid, c in make_reader(fh).get_summary().channels.items()}
    inside = []
    try:
        for r in records:
            if isinstance(r, Message):
                inside.append((topic_of[r.channel_id], r.log_time, bytes(r.data)))
    except EndOfFile:  # the chunk alone has no footer
        pass
    data = bytearray(path.read_bytes())
    at = ci[k].chunk_start_offset + ci[k].chunk_length // 2
    data[at:at + 64] = b"\xff" * 64
    path.write_bytes(bytes(data))
    return everything, inside


def test_a_damaged_middle_chunk_costs_offline_report_and_recover_exactly_that_chunk(offline_out, tmp_path):
    import shutil

    bag = tmp_path / "damaged"
    shutil.copytree(offline_out, bag)
    everything, inside = _damage_middle_chunk(bag)
    assert 0 < len(inside) < len(everything) // 4
    gone = set(inside)
    assert len(gone) == len(inside)  # (topic, log time, data) tells every message apart
    intact = [e for e in everything if e not in gone]
    # offline: every complete sample of the intact messages estimated, the loss reported exactly
    res = run_offline(bag, tmp_path / "off", GAINS, outputs_only=True)
    assert res.lost == len(inside) and "skipped" in res.damage
    other = run_offline(bag, tmp_path / "off_p", GAINS, outputs_only=True, reading="process")
    assert (other.lost, other.damage, other.samples, other.counters) == (res.lost, res.damage, res.samples,
                                                                         res.counters)
    stamps = {}
    for topic, _, data in intact:
        if topic in INPUTS:
            stamps.setdefault(decode_joint_state(data)[0], set()).add(topic)
    complete = sum(len(v) == 3 for v in stamps.values())
    assert res.samples == complete
    # report: the samples f_hat, residual and f of the intact messages share
    rep = make_report(bag, tmp_path / "rep")
    have = {}
    for topic, _, data in intact:
        name = topic.rsplit("/", 1)[1]
        if name in ("f_hat", "residual", "f"):
            have.setdefault(decode_joint_state(data)[0], set()).add(name)
    assert rep.samples["/circuit"] == sum(len(v) == 3 for v in have.values()) and "skipped" in rep.damage
    # recover: a complete bag of every intact message
    note = recover(bag)
    assert "lost" in note or "skipped" in note, note
    back = read_rosbags(bag)
    assert sum(len(v) for v in back.values()) == len(intact)


@pytest.fixture()
def small_disks(tmp_path):
    """A read-only and a 300 KiB file system (tmpfs, mounted as root), unmounted afterwards."""
    ro, full = tmp_path / "ro", tmp_path / "full"
    made = []
    try:
        for d, opts in ((ro, "ro,size=1m"), (full, "size=300k")):
            d.mkdir()
            p = subprocess.run(["mount", "-t", "tmpfs", "-o", opts, "tmpfs", str(d)], capture_output=True, text=True,
                               timeout=30)
            assert p.returncode == 0, f"this test mounts small file systems (as root): {p.stderr}"
            made.append(d)
        yield ro, full
    finally:
        for d in made:
            subprocess.run(["umount", "-l", str(d)], capture_output=True, timeout=30)


def test_output_paths_that_cannot_be_written_end_with_the_error_line_and_leave_nothing(small_disks, tmp_path):
    ro, full = small_disks
    (tmp_path / "a_file").write_text("x")
    ref = str(ROOT / "bags" / "paper_circuit")
    cases = [
        (["offline", ref, "-o", str(ro / "out"), "--gains", str(GAINS)], "Read-only file system", ro),
        (["offline", ref, "-o", str(tmp_path / "a_file" / "out"), "--gains", str(GAINS)], "Not a directory", None),
        (["offline", ref, "-o", str(full / "out"), "--gains", str(GAINS)], "No space left on device", full),
        (["report", ref, "--out", str(ro / "rep")], "Read-only file system", ro),
        (["report", ref, "--out", str(full / "rep")], "No space left on device", None),  # filled up first
    ]
    for args, why, empty in cases:
        if args[0] == "report" and empty is None:
            (full / "filler").write_bytes(bytes(250 * 1024))  # room for one figure or two, not four
        p = subprocess.run([sys.executable, "-m", "apo_ros", *args], capture_output=True, text=True, timeout=120,
                           cwd=ROOT)
        assert p.returncode == 2 and "Traceback" not in p.stderr, (args, p.stderr)
        assert p.stderr.startswith("error (") and why in p.stderr and (str(ro) in p.stderr or str(full) in p.stderr
                                                                      or "a_file" in p.stderr), (args, p.stderr)
        if empty is not None:  # nothing half-written left behind
            assert not list(empty.iterdir()), (args, list(empty.iterdir()))
        leftovers = [f for f in full.rglob("*") if ".tmp" in f.name or f.name.startswith(".")]
        assert not leftovers, (args, leftovers)


def test_reading_ahead_gives_the_same_blocks_and_chunk_calls_in_the_same_order(long_bag):
    """offline and report read ahead in a thread (io/readahead.py): the caller must see exactly
    what it sees without: the same blocks, and every chunk's on_chunk before the block with it."""
    def events(read_ahead):
        seen = []
        for block, topic_of in BagReader(long_bag).blocks(max_messages=7_919, read_ahead=read_ahead,
                                                          on_chunk=lambda raw: seen.append(("chunk", raw.serial))):
            seen.append(("block", len(block), block.log_time.tobytes(), block.channel.tobytes(),
                         b"".join(block.data(i) for i in range(0, len(block), 97)), tuple(topic_of)))
        return seen
    plain, ahead = events(0), events(2)
    assert sum(e[0] == "chunk" for e in plain) > 10 and sum(e[0] == "block" for e in plain) > 10
    assert ahead == plain


def test_reading_ahead_is_bounded_raises_where_reading_failed_and_stops_with_its_caller():
    import threading
    import time

    from apo_ros.io.readahead import read_ahead

    made, closed = [], []

    def produce(callback, fail_at=None):
        try:
            for i in range(1000):
                if i == fail_at:
                    raise ValueError(f"item {i} is damaged")
                callback(("chunk", i))
                made.append(i)
                yield i
        finally:
            closed.append(True)

    def threads():
        return [t for t in threading.enumerate() if t.name == "apo_ros-read-ahead"]

    chunks = []
    it = read_ahead(lambda cb: produce(cb), depth=2, on_chunk=chunks.append)
    assert [next(it) for _ in range(3)] == [0, 1, 2] and chunks == [("chunk", 0), ("chunk", 1), ("chunk", 2)]
    time.sleep(0.5)  # the reader runs ahead, but only so far
    assert 3 <= len(made) <= 3 + 2 + 1, made
    it.close()  # the caller stops early: so does the reader, its generator closed
    assert closed == [True] and not threads()

    made.clear()
    got = []
    with pytest.raises(ValueError, match="item 5 is damaged"):
        for i in read_ahead(lambda cb: produce(cb, fail_at=5), depth=2, on_chunk=lambda c: None):
            got.append(i)
    assert got == [0, 1, 2, 3, 4] and not threads()


def test_writing_back_early_changes_no_byte(tmp_path):
    """ChunkWriter's writeback, both ways (so close's fsync waits less): through the page cache
    (sync_file_range as it writes: the file system refusing O_DIRECT, as _UncachedFile then
    writes) and past it (fdatasync after every piece here), against no writeback; and its
    writing thread."""
    from apo_ros.io import chunks

    assert not sys.platform.startswith("linux") or chunks._sync_file_range is not None
    rng = np.random.default_rng(3)
    K = 20_000
    data = rng.integers(0, 256, (K, 37), dtype=np.uint8)
    log = np.cumsum(rng.integers(1, 1000, K)).astype(np.int64)
    files = []
    for every, how in ((0, "as opened"), (4096, "through the cache"), (4096, "past the cache")):
        path = tmp_path / f"w{every}{how[0]}.mcap"
        w = chunks.ChunkWriter(path, "none", 64 << 10, writeback=every)
        if how == "through the cache" and w.fh.direct:
            w.fh._leave_direct()
        w.SYNC_BYTES = 1
        sid = w.add_schema("std_msgs/msg/Empty", "ros2msg", b"")
        cid = w.add_channel("/t", "cdr", sid, {})
        recs, offs = chunks.message_records(np.full(K, cid), np.arange(K, dtype=np.uint32), log, log, data=data)
        w.write_records(recs, offs, np.full(K, cid), log)
        w.close()
        files.append(path.read_bytes())
    assert files[0] == files[1] == files[2]
    msgs = [m for _, _, m in make_reader(io.BytesIO(files[1])).iter_messages()]
    assert len(msgs) == K and msgs[123].data == data[123].tobytes()
    # the writing thread: gone after close, and after abort (which leaves no file)
    w = chunks.ChunkWriter(tmp_path / "aborted.mcap", "none", 64 << 10)
    w.write_records(recs, offs, np.full(K, cid), log)
    w.abort()
    assert not list(tmp_path.glob("aborted*"))
    import threading

    assert not [t for t in threading.enumerate() if t.name == "apo_ros-chunk-writer"]


def test_the_output_file_past_the_page_cache_holds_exactly_the_bytes_written(tmp_path):
    """_UncachedFile (ChunkWriter's file, O_DIRECT where the file system allows it): pieces of
    any size, bytes or uint8 views, across several aligned buffers and a partial last one; the
    same bytes when O_DIRECT is given up in the middle (a file system refusing it at a write);
    and a ChunkWriter whose backlog is a few bytes (every piece waits for the writing thread)
    writes the same file as one with the default backlog."""
    from apo_ros.io import chunks

    rng = np.random.default_rng(11)
    B = chunks._UncachedFile.BUFFER
    pieces = []
    while sum(len(p) for p in pieces) < 2.5 * B:
        n = int(rng.choice([1, 7, 4096, 65_537, 1 << 20, 3 * (1 << 20) + 5]))
        pieces.append(rng.integers(0, 256, n, dtype=np.uint8))
    want = b"".join(p.tobytes() for p in pieces)
    for leave_at in (None, len(pieces) // 2):
        path = tmp_path / f"u{leave_at}.bin"
        f = chunks._UncachedFile(path)  # past the cache where tmp_path's file system allows it
        for i, p in enumerate(pieces):
            if i == leave_at and f.direct:
                f._leave_direct()
            f.write(p.tobytes() if i % 2 else memoryview(p))
        f.flush()
        f.close()
        assert path.read_bytes() == want
    K = 30_000
    data = rng.integers(0, 256, (K, 41), dtype=np.uint8)
    log = np.cumsum(rng.integers(1, 1000, K)).astype(np.int64)
    files = []
    for backlog in (None, 10):
        path = tmp_path / f"b{backlog}.mcap"
        w = chunks.ChunkWriter(path, "none", 32 << 10)
        if backlog is not None:
            w.BACKLOG_BYTES = backlog
        sid = w.add_schema("std_msgs/msg/Empty", "ros2msg", b"")
        cid = w.add_channel("/t", "cdr", sid, {})
        recs, offs = chunks.message_records(np.full(K, cid), np.arange(K, dtype=np.uint32), log, log, data=data)
        w.write_records(recs, offs, np.full(K, cid), log)  # about 50 chunks, each with its index: 100 pieces
        w.close()
        files.append(path.read_bytes())
    assert files[0] == files[1]
    msgs = [m for _, _, m in make_reader(io.BytesIO(files[1])).iter_messages()]
    assert len(msgs) == K and msgs[-1].data == data[-1].tobytes()


def test_chunks_are_cut_by_size_whatever_the_write_calls_were(tmp_path):
    """ChunkWriter cuts chunks at message boundaries by size alone (a chunk ends before the first
    record that starts chunk_size or more bytes after its first one): records handed over in
    many calls of random sizes (of one or several channels, records of several lengths) give
    the same file, byte for byte, as the same records in one call; every chunk obeys the rule;
    the mcap reader reads every message back."""
    from apo_ros.io import chunks

    rng = np.random.default_rng(11)
    K = 6_000
    lens = rng.choice([5, 40, 300, 2_000], K)
    src = rng.integers(0, 256, int(lens.sum()), dtype=np.uint8)
    start = np.cumsum(lens) - lens
    log = np.cumsum(rng.integers(1, 1000, K)).astype(np.int64)
    ch_of = rng.integers(0, 3, K)

    def write(path, cuts):
        w = chunks.ChunkWriter(path, "none", 16 << 10)
        sid = w.add_schema("std_msgs/msg/Empty", "ros2msg", b"")
        ids = [w.add_channel(f"/t{i}", "cdr", sid, {}) for i in range(3)]
        cid = np.array(ids)[ch_of]
        for a, b in zip(cuts[:-1], cuts[1:]):
            recs, offs = chunks.message_records(cid[a:b], np.arange(a, b, dtype=np.uint32), log[a:b], log[a:b],
                                                src=src, start=start[a:b], size=lens[a:b])
            w.write_records(recs, offs, cid[a:b], log[a:b])
        w.close()
        return path.read_bytes()

    whole = write(tmp_path / "one.mcap", [0, K])
    for seed in range(3):
        inner = np.sort(np.random.default_rng(seed).choice(np.arange(1, K), 40 + 200 * seed, replace=False))
        assert write(tmp_path / f"many{seed}.mcap", [0, *inner.tolist(), K]) == whole, seed
    reader = make_reader(io.BytesIO(whole))
    summary = reader.get_summary()
    assert len(summary.chunk_indexes) > 20
    got = [(m.log_time, m.data) for _, _, m in reader.iter_messages(log_time_order=False)]
    assert [t for t, _ in got] == log.tolist() and got[777][1] == src[start[777]:start[777] + lens[777]].tobytes()
    rec = lens + chunks.MESSAGE_HEADER  # the rule, chunk by chunk, from the chunk indexes' sizes
    first = 0
    for ci in summary.chunk_indexes:
        n = int(np.searchsorted(np.cumsum(rec[first:]), ci.uncompressed_size, side="right"))
        assert rec[first:first + n].sum() == ci.uncompressed_size
        assert rec[first:first + n - 1].sum() < 16 << 10  # the last record starts inside the chunk size
        if first + n < K:  # the next record would have started at or past it
            assert rec[first:first + n].sum() >= 16 << 10
        first += n
    assert first == K


def test_reading_in_a_process_of_its_own_writes_the_same_bag_byte_for_byte(long_bag, offline_out, tmp_path):
    """offline reads long bags in a process of its own (io/readproc.py): the same file as reading
    in a thread, and the same findings (a damaged chunk: test below)."""
    out = tmp_path / "proc"
    res = run_offline(long_bag, out, GAINS, reading="process")
    assert res.samples == 32_000 and res.batch and res.chunks_copied > 0 and res.messages_in == 160_000
    assert res.reader_rss_mb is not None and 20 < res.reader_rss_mb < 400
    (a,), (b,) = offline_out.glob("*.mcap"), out.glob("*.mcap")
    assert a.read_bytes() == b.read_bytes()
    outs = tmp_path / "proc_small"
    res = run_offline(long_bag, outs, GAINS, block_messages=7_919, outputs_only=True, compression="zstd",
                      reading="process")
    thread = run_offline(long_bag, tmp_path / "thread_small", GAINS, block_messages=7_919, outputs_only=True,
                         compression="zstd", reading="thread")
    assert res.counters == thread.counters and res.reader_rss_mb is not None and thread.reader_rss_mb is None
    assert_same(read_rosbags(outs), read_rosbags(tmp_path / "thread_small"))


def test_reading_in_a_process_is_bounded_raises_where_reading_failed_and_stops_with_its_caller(tmp_path):
    import os
    import signal
    import time

    from apo_ros.errors import BagError, ParameterError
    from apo_ros.io.readproc import ReadResult, read_in_process
    from reading_targets import counting, failing_otherwise, made

    def gone(pid) -> bool:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return True
        return False

    # every item and chunk call, in order, through the slots and (too big for a slot) the pipe
    for size, slot in ((10, 1 << 20), (50_000, 1 << 16)):
        seen, res = [], ReadResult()
        for i, pid, arr in read_in_process(counting, (7, None, size, 0.0, None), 2, seen.append, res, slot_bytes=slot):
            assert np.array_equal(arr, np.arange(size) * i) and arr.flags.writeable and pid != os.getpid()
            seen.append(("item", i))
        assert seen == [e for i in range(7) for e in (("chunk", i), ("item", i))]
        assert res.finish == "made 7" and 10 < res.peak_rss_mb < 400
        assert gone(pid)
    # bounded: the reader runs ahead, but only so far; a caller that stops early stops it
    log = tmp_path / "made"
    it = read_in_process(counting, (1000, None, 10, 0.0, str(log)), 2, lambda c: None)
    first = [next(it) for _ in range(3)]
    time.sleep(1.0)
    assert 3 <= made(log) <= 3 + 2 + 1, made(log)
    it.close()
    assert gone(first[0][1])
    # a project error as itself, where it happened; anything else as a BagError saying what
    got = []
    with pytest.raises(BagError, match="this item is damaged") as err:
        for i, pid, _ in read_in_process(counting, (1000, 5, 10, 0.0, None), 2, lambda c: None):
            got.append(i)
    assert got == [0, 1, 2, 3, 4] and err.value.where == "item 5" and gone(pid)
    with pytest.raises(BagError, match="the_input: reading failed .KeyError: 'not a project error'"):
        list(read_in_process(failing_otherwise, (), 2, where="the_input"))
    # closed before its first item, or dropped: stopped all the same
    it = read_in_process(counting, (1000, None, 10, 0.0, None), 2, lambda c: None)
    pid = it.pid
    it.close()
    assert gone(pid)
    it = read_in_process(counting, (1000, None, 10, 0.0, None), 2, lambda c: None)
    pid = it.pid
    del it
    assert gone(pid)
    # what cannot go to a reading process: said before anything starts
    with pytest.raises(BagError, match="the_input: cannot start a reading process"):
        read_in_process(lambda on_chunk: iter(()), (), 2, where="the_input")
    with pytest.raises(ParameterError, match="reading: must be 'auto', 'process' or 'thread'"):
        run_offline(tmp_path / "nowhere", tmp_path / "out", GAINS, reading="processes")
    # a reading process killed: an error naming its exit code, not a hang
    it = read_in_process(counting, (1000, None, 10, 0.2, None), 2, lambda c: None, where="the_input")
    _, pid, _ = next(it)
    os.kill(pid, signal.SIGKILL)
    t = time.monotonic()
    with pytest.raises(BagError, match=r"the_input: the reading process ended without a word \(exit code -9\)"):
        for _ in range(10):
            next(it)
    assert time.monotonic() - t < 10
