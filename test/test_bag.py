"""Bags without ROS: the rosbag2/MCAP layout, read back by rosbags and by mcap's reader with the
same values; the reference recording; damaged bags; offline runs and reports."""
import shutil

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader
from rosbags.rosbag2 import Reader as RosbagsReader
from rosbags.typesys import Stores, get_typestore

from apo_ros.io.bag import BagReader, BagWriter, message_definition, recover, type_hash
from apo_ros.io.cdr import decode_joint_state, decode_joint_states, encode_joint_state
from apo_ros.errors import BagError
from apo_ros.jobs.offline import run_offline
from apo_ros.jobs.report import make_report
from conftest import ROOT

REFERENCE = ROOT / "bags" / "paper_circuit"
GAINS = ROOT / "config" / "circuit_apo.yaml"
TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
JS = "sensor_msgs/msg/JointState"
QOS = [{"history": "keep_last", "depth": 1000, "reliability": "reliable", "durability": "volatile",
        "deadline": {"sec": 9223372036, "nsec": 854775807}, "lifespan": {"sec": 9223372036, "nsec": 854775807},
        "liveliness": "automatic", "liveliness_lease_duration": {"sec": 9223372036, "nsec": 854775807},
        "avoid_ros_namespace_conventions": False}]


def read_rosbags(folder, topics=None):
    """{topic: [(log_time, stamp_ns, values)]} through rosbags (an independent implementation);
    only ``topics`` if given."""
    out = {}
    with RosbagsReader(folder) as r:
        conns = None if topics is None else [c for c in r.connections if c.topic in topics]
        for conn, t, raw in r.messages(connections=conns) if conns is not None else r.messages():
            if conn.msgtype == JS:
                m = TYPESTORE.deserialize_cdr(raw, conn.msgtype)
                out.setdefault(conn.topic, []).append(
                    (t, m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec, np.array(m.position)))
            else:
                out.setdefault(conn.topic, []).append((t, None, None))
    return out


def read_mcap(folder, topics=None):
    """The same through mcap's own reader and our CDR decoder."""
    out = {}
    files = yaml.safe_load((folder / "metadata.yaml").read_text())["rosbag2_bagfile_information"]["relative_file_paths"]
    for f in files:
        with open(folder / f, "rb") as fh:
            # in file order, then a stable sort by log time: the order log_time_order=True gives (ties in
            # file order), without its heap of Python comparisons (the slow part of this reader here)
            for schema, channel, msg in make_reader(fh).iter_messages(topics=topics, log_time_order=False):
                if schema.name == JS:
                    stamp, values, _ = decode_joint_state(msg.data)
                    out.setdefault(channel.topic, []).append((msg.log_time, stamp, values))
                else:
                    out.setdefault(channel.topic, []).append((msg.log_time, None, None))
    for records in out.values():
        records.sort(key=lambda r: r[0])
    return out


def raw_messages(folder, topics=None):
    """{topic: [(log_time, publish_time, bytes)]} through mcap's own reader, not decoded: what a
    copy must keep byte for byte (in log-time order, ties in file order); only ``topics`` if given."""
    out = {}
    files = yaml.safe_load((folder / "metadata.yaml").read_text())["rosbag2_bagfile_information"]["relative_file_paths"]
    for f in files:
        with open(folder / f, "rb") as fh:
            for _, channel, msg in make_reader(fh).iter_messages(topics=topics, log_time_order=False):
                out.setdefault(channel.topic, []).append((msg.log_time, msg.publish_time, bytes(msg.data)))
    for records in out.values():
        records.sort(key=lambda r: r[0])
    return out


def assert_same(a, b):
    assert set(a) == set(b)
    for topic in a:
        assert len(a[topic]) == len(b[topic]), topic
        for (t1, s1, v1), (t2, s2, v2) in zip(a[topic], b[topic]):
            assert t1 == t2 and s1 == s2, topic
            assert (v1 is None and v2 is None) or np.array_equal(v1, v2), topic


def check_layout(folder):
    meta = yaml.safe_load((folder / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["version"] == 9 and meta["storage_identifier"] == "mcap" and meta["ros_distro"] == "jazzy"
    assert meta["relative_file_paths"] == [f"{folder.name}_0.mcap"] == [f["path"] for f in meta["files"]]
    assert meta["message_count"] == sum(t["message_count"] for t in meta["topics_with_message_count"])
    for t in meta["topics_with_message_count"]:
        tm = t["topic_metadata"]
        assert tm["serialization_format"] == "cdr" and tm["type_description_hash"].startswith("RIHS01_")
        assert isinstance(tm["offered_qos_profiles"], list) and tm["offered_qos_profiles"]
        assert {"history", "depth", "reliability", "durability", "deadline"} <= set(tm["offered_qos_profiles"][0])
    with open(folder / meta["relative_file_paths"][0], "rb") as fh:
        reader = make_reader(fh)
        assert reader.get_header().profile == "ros2"
        summary = reader.get_summary()
        assert summary.statistics.message_count == meta["message_count"]
        for ch in summary.channels.values():
            assert ch.message_encoding == "cdr"
            assert {"offered_qos_profiles", "topic_type_hash"} <= set(ch.metadata)
            assert ch.metadata["topic_type_hash"].startswith("RIHS01_")
            sc = summary.schemas[ch.schema_id]
            assert sc.encoding == "ros2msg"
            assert sc.data.decode() == message_definition(sc.name)
    return meta


@pytest.mark.parametrize("labels", [["u1"], ["u1", "u2"], ["i_L", "v_C", "x3"]])
def test_batch_decoding_takes_a_row_only_when_laid_out_as_the_first(labels):
    """decode_joint_states marks a row ``same`` exactly when every byte outside its stamp and
    its values equals the first row's: one byte changed anywhere else (frame_id, names, array
    lengths, the CDR header, padding) takes that row out, changed stamps and values do not;
    stamps and values decode as decode_joint_state decodes them, row by row."""
    rng = np.random.default_rng(len(labels))
    K = 64
    msgs = [encode_joint_state(int(rng.integers(0, 2**40)), rng.normal(size=len(labels)), labels, frame_id="base")
            for _ in range(K)]
    rows = np.frombuffer(b"".join(msgs), np.uint8).reshape(K, -1).copy()
    L = rows.shape[1]
    value_at = len(msgs[0]) - 8 * len(labels) - 8  # position's values, then velocity's and effort's lengths
    free = set(range(4, 12)) | set(range(value_at, value_at + 8 * len(labels)))
    for b in range(L):
        bad = rows.copy()
        bad[5] = rows[5]
        bad[5, b] ^= 0x5A
        st, pos, names, same = decode_joint_states(bad)
        assert names == labels
        assert same[5] == (b in free), b
        assert same.sum() == K - 1 + (b in free)
        for k in np.flatnonzero(same)[:8]:
            s1, v1, _ = decode_joint_state(bad[k].tobytes())
            assert st[k] == s1 and np.array_equal(pos[k], v1)


def test_message_definition_has_the_full_dependency_text():
    text = message_definition(JS)
    assert text.startswith("# This is a message that holds data")
    parts = text.split("\n" + "=" * 80 + "\n")
    assert [p.splitlines()[0] for p in parts[1:]] == ["MSG: std_msgs/Header", "MSG: builtin_interfaces/Time"]
    assert type_hash(JS) == "RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e"
    # rosbags parses our definitions
    from rosbags.typesys import get_types_from_msg
    assert "sensor_msgs/msg/JointState" in get_types_from_msg(parts[0], JS)


def _write_bag(folder, n=500, compression="none"):
    with BagWriter(folder, compression=compression) as w:
        w.add_topic("/a/u", JS, QOS)
        w.add_topic("/a/y", JS, QOS)
        for k in range(n):
            st = 1_000_000_000 + k * 1_000_000
            w.write("/a/u", encode_joint_state(st, [k * 0.5, -k], ["e1", "e2"]), st + 10, st)
            w.write("/a/y", encode_joint_state(st, [np.pi * k, 1e-300, -0.0], ["y1", "y2", "y3"]), st + 20, st)
    return folder


@pytest.mark.parametrize("compression", ["none", "zstd"])
def test_written_bag_reads_back_identically_with_rosbags_and_mcap(tmp_path, compression):
    folder = _write_bag(tmp_path / "b", compression=compression)
    meta = check_layout(folder)
    assert meta["message_count"] == 1000
    a, b = read_rosbags(folder), read_mcap(folder)
    assert_same(a, b)
    assert a["/a/y"][3][2][0] == np.pi * 3
    ours = {}
    for m in BagReader(folder).messages():
        stamp, values, _ = decode_joint_state(m.data)
        ours.setdefault(m.topic, []).append((m.log_time, stamp, values))
    assert_same(a, ours)


@pytest.mark.parametrize("preset", [True, False])
def test_samples_written_at_once_are_the_messages_encoded_one_by_one(tmp_path, preset):
    """BagWriter.write_samples (offline's outputs) against encode() per sample, read back by
    the mcap reader: the bytes, sequence numbers and times of every message; with the
    encoders' templates (every row starts as their shared bytes) and without."""
    from apo_ros.io.cdr import FaultStateEncoder, JointStateEncoder

    class NoTemplate:  # the same encoder, without a template: every byte written per part
        def __init__(self, enc):
            self.enc, self.width = enc, enc.width

        def encode_many(self, *args, out=None, preset=False):
            assert not preset
            return self.enc.encode_many(*args, out=out)

    rng = np.random.default_rng(7)
    K = 1000
    t = 10**12 + np.cumsum(rng.integers(1, 10**6, K))
    x, f = rng.normal(size=(K, 3)), rng.normal(size=(K, 2))
    flags = rng.random((K, 2)) > 0.5
    js, fs = JointStateEncoder(["a", "bb", "ccc"], 3, "frame"), FaultStateEncoder(["u1", "u2"], [0.5, 2.0])
    folder = tmp_path / "s"
    with BagWriter(folder, metadata_every=0, crash_safe=False) as w:  # as offline writes
        for name in ("/n/x_hat", "/n/fault_state"):
            w.add_topic(name, JS, QOS)
        for a, b in ((0, 400), (400, K)):  # two calls: sequence numbers go on
            encs = (js, fs) if preset else (NoTemplate(js), NoTemplate(fs))
            w.write_samples(["/n/x_hat", "/n/fault_state"],
                            [(encs[0], t[a:b], x[a:b]), (encs[1], t[a:b], f[a:b], flags[a:b])], t[a:b] + 7)
    (path,) = folder.glob("*.mcap")
    got = {}
    with open(path, "rb") as fh:
        for _, channel, msg in make_reader(fh).iter_messages(log_time_order=False):
            got.setdefault(channel.topic, []).append((msg.sequence, msg.log_time, msg.publish_time, bytes(msg.data)))
    assert got["/n/x_hat"] == [(k, int(t[k]) + 7, int(t[k]) + 7, js.encode(int(t[k]), x[k])) for k in range(K)]
    assert got["/n/fault_state"] == [(k, int(t[k]) + 7, int(t[k]) + 7, fs.encode(int(t[k]), f[k], flags[k]))
                                     for k in range(K)]


def test_reference_recording_reads_identically():
    assert REFERENCE.is_dir() and sum(f.stat().st_size for f in REFERENCE.iterdir()) < 5_000_000
    meta = check_layout(REFERENCE)
    topics = {t["topic_metadata"]["name"] for t in meta["topics_with_message_count"]}
    assert {f"/circuit/{t}" for t in ("u", "y", "theta", "x", "f", "x_hat", "residual", "f_hat")} | {"/diagnostics"} <= topics
    a, b = read_rosbags(REFERENCE), read_mcap(REFERENCE)
    assert_same(a, b)
    assert len(a["/circuit/f_hat"]) == 8000


def test_offline_run_reproduces_the_recorded_live_f_hat(tmp_path):
    out = tmp_path / "offline"
    res = run_offline(REFERENCE, out, GAINS)
    assert res.samples == 8000 and res.counters.missing == 0 and res.counters.rejected == 0
    check_layout(out)
    live = {s: v for _, s, v in read_rosbags(REFERENCE)["/circuit/f_hat"]}
    offline = read_rosbags(out)
    assert_same(offline, read_mcap(out))
    assert len(offline["/circuit/f_hat"]) == 8000
    for _, s, v in offline["/circuit/f_hat"]:
        assert np.abs(v - live[s]).max() <= 1e-9
    assert len(offline["/circuit/u"]) == 8000  # the input topics are copied
    # fault_state, read by rosbags (a strict CDR reader): eps, thresholds and flags per sample,
    # equal to an independent evaluator over the offline f_hat
    from apo_ros.core.evaluator import ResidualEvaluator
    from apo_ros.io.gains import load_gains

    det = load_gains(GAINS).detection
    states = []
    with RosbagsReader(out) as r:
        conns = [c for c in r.connections if c.topic == "/circuit/fault_state"]
        for conn, t, raw in r.messages(connections=conns):
            m = TYPESTORE.deserialize_cdr(raw, conn.msgtype)
            states.append((m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec, np.array(m.position),
                           np.array(m.velocity), np.array(m.effort), list(m.name)))
    assert len(states) == 8000 and states[0][4] == ["e1", "e2"]
    t_ns = np.array([s[0] for s in states])
    f_hat = np.array([v for _, _, v in sorted(offline["/circuit/f_hat"], key=lambda r: r[1])])
    flags, eps = ResidualEvaluator(det).run(t_ns, f_hat)
    assert np.abs(np.array([s[1] for s in states]) - eps).max() < 1e-12
    assert np.allclose(np.array([s[2] for s in states]), det.threshold)
    assert np.array_equal(np.array([s[3] for s in states]), flags.astype(float)) and flags.any()


def test_offline_counts_gaps_as_the_live_pipeline_does(tmp_path):
    """Five samples cut out of the reference inputs: the offline run reports the gap, and its
    counters and f_hat are those of the live node's pipeline fed message by message."""
    from apo_ros.io.gains import load_gains
    from apo_ros.core.pipeline import EstimatorPipeline

    reader = BagReader(REFERENCE)
    inputs = [m for m in reader.messages(["/circuit/u", "/circuit/y", "/circuit/theta"])]
    stamps = sorted({decode_joint_state(m.data)[0] for m in inputs})
    cut = set(stamps[3000:3005])
    src = tmp_path / "gap"
    with BagWriter(src) as w:
        for m in inputs:
            if decode_joint_state(m.data)[0] not in cut:
                w.add_topic(m.topic, m.type, reader.topics[m.topic].qos)
                w.write(m.topic, m.data, m.log_time, m.publish_time)
    res = run_offline(src, tmp_path / "out", GAINS, outputs_only=True)
    gf = load_gains(GAINS)
    pipe = EstimatorPipeline(gf.gains, gf.detection, gf.runtime.discretization, gf.runtime.reset_after)
    want = {}
    for m in BagReader(src).messages():
        for o in pipe.add(m.topic.rsplit("/", 1)[1], *decode_joint_state(m.data)):
            want[o.stamp_ns] = o.f_hat
    assert pipe.counters.gaps == 1 and res.counters == pipe.counters
    got = {s: v for _, s, v in read_rosbags(tmp_path / "out")["/circuit/f_hat"]}
    assert sorted(got) == sorted(want) and len(got) == 8000 - 5
    assert max(np.abs(got[s] - want[s]).max() for s in want) <= 1e-9


def test_report_from_the_reference_bag(tmp_path):
    rep = make_report(REFERENCE, tmp_path)
    assert sorted(f.name for f in rep.files) == ["fig2_residual_r1.png", "fig3_residual_r2.png", "fig3_residual_r3.png",
                                                 "fig4_fault_f1.png", "fig5_fault_f2.png"]
    met = rep.metrics["/circuit"]
    f1, f2 = met.faults
    assert f1.rmse < 0.1 * f1.f_rms and f2.max_err < 0.02 * 1.25
    assert f1.detection_delay is not None and f1.detection_delay < 0.05  # flags from the recorded diagnostics
    assert "detection delay" in rep.table


def test_cut_short_recording_reads_everything_written_and_recovers(tmp_path):
    """What a SIGKILL leaves: an unchunked file without footer, and a metadata.yaml from the
    last refresh. Every message written so far is readable, and `recover` completes the bag."""
    w = BagWriter(tmp_path / "live", metadata_every=0.0)
    w.add_topic("/a/u", JS, QOS)
    for k in range(1234):
        st = 1_000_000_000 + k * 1_000_000
        w.write("/a/u", encode_joint_state(st, [float(k), 0.0], ["e1", "e2"]), st, st)
    folder = tmp_path / "killed"
    shutil.copytree(tmp_path / "live", folder)  # the files as the kill left them (writer never closed)
    (folder / "live_0.mcap").rename(folder / "killed_0.mcap")
    meta = (folder / "metadata.yaml").read_text().replace("live_0.mcap", "killed_0.mcap")
    (folder / "metadata.yaml").write_text(meta)
    r = BagReader(folder)
    got = [decode_joint_state(m.data)[1][0] for m in r.messages()]
    assert "cut short after 1234 messages" in r.damage and got == [float(k) for k in range(1234)]
    assert "rewrote the 1234 intact messages" in recover(folder)
    back = read_rosbags(folder)
    assert len(back["/a/u"]) == 1234
    assert_same(back, read_mcap(folder))
    check_layout(folder)
    w.close()


@pytest.mark.parametrize("cut", [0.3, 0.75, 0.999])
def test_truncated_finished_bag_reads_the_intact_chunks_and_recovers(tmp_path, cut):
    folder = _write_bag(tmp_path / "cut", n=12000)
    path = folder / "cut_0.mcap"
    data = path.read_bytes()
    path.write_bytes(data[: int(len(data) * cut)])
    r = BagReader(folder)
    got = list(r.messages())  # no exception
    assert r.damage and 0 < len(got) <= 24000  # a cut in the summary section loses no message
    assert len(got) > 24000 * cut - 2 * 256 * 1024 / 60  # at most about a chunk lost
    report = recover(folder)
    assert "rewrote" in report and (folder / "cut_0.mcap.damaged").exists()
    back = read_rosbags(folder)  # a complete bag again, for an independent reader
    assert_same(back, read_mcap(folder))
    assert sum(len(v) for v in back.values()) == len(got)
    check_layout(folder)


def test_corrupted_bags_give_clear_errors(tmp_path):
    folder = _write_bag(tmp_path / "c", n=100)
    (folder / "metadata.yaml").write_text("rosbag2_bagfile_information: {version: 9, storage_identifier: sqlite3}\n")
    with pytest.raises(BagError, match="storage_identifier"):
        BagReader(folder)
    (folder / "metadata.yaml").write_text(": : not yaml [\n")
    with pytest.raises(BagError, match="not valid YAML"):
        BagReader(folder)
    (folder / "metadata.yaml").unlink()
    with pytest.raises(BagError, match="no metadata.yaml"):
        BagReader(folder)
    with pytest.raises(BagError, match="no such directory"):
        BagReader(tmp_path / "nope")
    # garbage in the middle of the file: what comes before it is still read
    folder = _write_bag(tmp_path / "g", n=1000)
    path = folder / "g_0.mcap"
    data = bytearray(path.read_bytes())
    data[len(data) // 2: len(data) // 2 + 64] = b"\xff" * 64
    path.write_bytes(bytes(data))
    r = BagReader(folder)
    got = list(r.messages())
    assert r.damage and len(got) < 2000


@pytest.mark.parametrize("chunk", [0, 4, 9])
def test_a_damaged_chunk_costs_exactly_its_own_messages(tmp_path, chunk):
    """Scribbled bytes inside one chunk (caught by its CRC): the reader skips that chunk by the
    chunk index and reads every other one; the loss it reports is that chunk's message count
    (from its message index), and nothing is read twice."""
    folder = _write_bag(tmp_path / "d", n=50000)
    path = folder / "d_0.mcap"
    with open(path, "rb") as fh:
        summary = make_reader(fh).get_summary()
    ci = sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)
    assert len(ci) >= 10
    with open(path, "rb") as fh:  # the damaged chunk's messages, read before the damage
        everything = [(c.topic, m.log_time, m.data) for _, c, m in make_reader(fh).iter_messages(log_time_order=False)]
    data = bytearray(path.read_bytes())
    k = ci[chunk].chunk_start_offset + ci[chunk].chunk_length // 2
    data[k:k + 64] = b"\xff" * 64
    path.write_bytes(bytes(data))
    r = BagReader(folder)
    got = [(m.topic, m.log_time, m.data) for m in r.messages()]
    assert "CRC" in r.damage and "skipped" in r.damage, r.damage
    assert len(got) == len(set(got))  # nothing twice
    assert [t for _, t, _ in got] == sorted(t for _, t, _ in got)
    lost = set(everything) - set(got)
    assert set(got) <= set(everything)
    assert r.lost == len(lost) > 0  # the reported loss is what is missing
    # what is missing is exactly the damaged chunk's time range
    assert all(ci[chunk].message_start_time <= t <= ci[chunk].message_end_time for _, t, _ in lost)
    assert len(got) == len(everything) - len(lost)


def test_writer_refuses_to_overwrite_a_recording(tmp_path):
    folder = _write_bag(tmp_path / "keep", n=10)
    before = {f.name: f.read_bytes() for f in folder.iterdir()}
    with pytest.raises(BagError, match="refusing to overwrite"):
        BagWriter(folder)
    assert {f.name: f.read_bytes() for f in folder.iterdir()} == before


def f_hat_of(folder):
    """{stamp: f_hat} of an offline output (BagReader and our CDR decoder: fast)."""
    out = {}
    for m in BagReader(folder).messages(["/circuit/f_hat"]):
        stamp, values, _ = decode_joint_state(m.data)
        out[stamp] = values
    return out


@pytest.fixture(scope="module")
def reference_offline(tmp_path_factory):
    out = tmp_path_factory.mktemp("reference_offline") / "out"
    return run_offline(REFERENCE, out, GAINS), f_hat_of(out)


@pytest.mark.parametrize("variant", ["channels not repeated", "schemas not repeated", "unchunked"])
def test_a_bag_rewritten_by_the_official_writer_gives_offline_the_same_f_hat(tmp_path, variant, reference_offline):
    """The reference bag's file written again by the official Python mcap Writer without
    repeating its channels in the summary, without repeating its schemas, or unchunked (all
    legal MCAP): offline gives the same f_hat (8000 samples) as on the original, finds no
    damage, checks the input types, and its output keeps every copied topic's schema."""
    from mcap.writer import Writer

    def rewrite(folder, rename=""):
        shutil.copytree(REFERENCE, folder)
        (path,) = folder.glob("*.mcap")
        with open(path, "wb") as fh, open(REFERENCE / path.name, "rb") as src:
            w = Writer(fh, use_chunking=variant != "unchunked", repeat_channels=variant != "channels not repeated",
                       repeat_schemas=variant != "schemas not repeated")
            w.start(profile="ros2", library="mcap python")
            reader = make_reader(src)
            summary = reader.get_summary()
            sids = {sid: w.register_schema(rename if rename and s.name == JS else s.name, s.encoding, s.data)
                    for sid, s in summary.schemas.items()}
            cids = {cid: w.register_channel(c.topic, c.message_encoding, sids[c.schema_id], c.metadata)
                    for cid, c in summary.channels.items()}
            for _, ch, m in reader.iter_messages(log_time_order=False):
                w.add_message(cids[ch.id], m.log_time, m.data, m.publish_time, m.sequence)
            w.finish()
        return path

    folder = tmp_path / "paper_circuit"
    path = rewrite(folder)
    assert path.read_bytes() != (REFERENCE / path.name).read_bytes()
    with open(path, "rb") as fh:
        s = make_reader(fh).get_summary()
    assert {"channels not repeated": not s.channels, "schemas not repeated": not s.schemas,
            "unchunked": not s.chunk_indexes}[variant]
    res = run_offline(folder, tmp_path / "out", GAINS)
    want, want_f = reference_offline
    assert res.samples == want.samples == 8000 and not res.damage and res.counters == want.counters
    got = f_hat_of(tmp_path / "out")
    assert got.keys() == want_f.keys() and all(np.array_equal(got[s], want_f[s]) for s in want_f)
    with open(REFERENCE / path.name, "rb") as fh:
        s_in = make_reader(fh).get_summary()
    schema_in = {c.topic: s_in.schemas[c.schema_id] for c in s_in.channels.values()}
    with open(tmp_path / "out" / "out_0.mcap", "rb") as fh:
        s_out = make_reader(fh).get_summary()
    outputs = {f"/circuit/{t}" for t in ("x_hat", "residual", "f_hat", "fault_state")}
    copied = [c for c in s_out.channels.values() if c.topic not in outputs]
    assert len(copied) == len(schema_in) - len(outputs & set(schema_in)) > 5
    for c in copied:
        sc = s_out.schemas[c.schema_id]
        want_sc = schema_in[c.topic]
        assert (sc.name, sc.encoding, sc.data) == (want_sc.name, want_sc.encoding, want_sc.data) and sc.data, c.topic
    # the type check sees the schemas: a contract topic whose schema is another type is refused
    rewrite(tmp_path / "bad", rename="sensor_msgs/msg/JointStatX")
    with pytest.raises(BagError, match="schema 'sensor_msgs/msg/JointStatX'"):
        run_offline(tmp_path / "bad", tmp_path / "out_bad", GAINS)
