"""The official MCAP conformance files (foxglove/mcap tests/conformance: 416 valid files written
with every combination of the format's optional features - chunked or not, chunk and message
indexes or not, channels and schemas repeated in the summary or not, statistics, summary
offsets, padding, attachments, metadata - each with its expected records as JSON).

Every file is read right by the lower-level reader (``ChunkReader``) streamed (every message in
file order, with its schemas, channels, attachments and metadata records) and in log-time order
(ties in file order, as the official indexed runners sort), and by ``BagReader`` wrapped in a
rosbag2 folder; no damage is reported on any, and ``recover`` leaves every one byte-identical.
Damaged variants of them - cut at every 7th byte of a few files, one chunk's CRC flipped, the
summary cut off - are read up to the damage or around it and reported, never a traceback, and
``recover`` keeps every intact message, attachment and metadata record: what is intact is what
the official ``mcap`` Python stream reader (validating CRCs) reads of the damaged file before
it stops.

The files are looked for in $APO_MCAP_CONFORMANCE, else in ../shared/data/mcap-conformance from
the repository root; where neither exists, every test here is skipped, saying so.
"""
from __future__ import annotations

import io
import json
import os
import shutil
import struct
from pathlib import Path

import pytest
from mcap.reader import make_reader
from mcap.records import Attachment, Channel, Message, Metadata, Schema
from mcap.stream_reader import StreamReader

from apo_ros.io.bag import BagReader, TopicInfo, metadata_document, recover, write_metadata
from apo_ros.io.chunks import ChunkReader
from conftest import ROOT


def _folder() -> Path:
    env = os.environ.get("APO_MCAP_CONFORMANCE")
    return Path(env) if env else ROOT.parent / "shared" / "data" / "mcap-conformance"


DATA = _folder()
FILES = sorted(DATA.glob("*/*.mcap")) if DATA.is_dir() else []
pytestmark = pytest.mark.skipif(not FILES, reason=f"the MCAP conformance files are not here ({DATA}: no "
                                "*/*.mcap; set APO_MCAP_CONFORMANCE to their folder)")


def _value(v):
    if isinstance(v, str) and v.lstrip("-").isdigit():
        return int(v)
    if isinstance(v, list):
        return bytes(int(x) for x in v)
    if isinstance(v, dict):
        return {k: str(x) for k, x in v.items()}
    return v


def expected(path: Path) -> dict:
    """What the file holds, from its JSON: the records in file order as {type, fields}."""
    doc = json.loads(path.with_suffix(".json").read_text())
    out = {"schemas": {}, "channels": {}, "messages": [], "attachments": [], "metadata": []}
    for rec in doc["records"]:
        f = {k: _value(v) for k, v in rec["fields"]}
        if rec["type"] == "Schema":
            out["schemas"][f["id"]] = (f["name"], f["encoding"], f["data"])
        elif rec["type"] == "Channel":
            out["channels"][f["id"]] = (f["topic"], f["message_encoding"], f["schema_id"], f["metadata"])
        elif rec["type"] == "Message":
            out["messages"].append((f["channel_id"], f["sequence"], f["log_time"], f["publish_time"], f["data"]))
        elif rec["type"] == "Attachment":
            out["attachments"].append((f["name"], f["media_type"], f["log_time"], f["create_time"], f["data"]))
        elif rec["type"] == "Metadata":
            out["metadata"].append((f["name"], f["metadata"]))
    return out


def in_log_order(messages: list) -> list:
    """As the official indexed readers give them: by log time, ties in file order."""
    return sorted(messages, key=lambda m: m[2])


def read_low(path: Path, log_time_order: bool) -> tuple[ChunkReader, list]:
    r = ChunkReader([path])
    msgs = []
    for b in r.blocks(log_time_order=log_time_order):
        for i in range(len(b)):
            ch = r.channels[int(b.channel[i])]
            msgs.append((ch.id, int(b.sequence[i]), int(b.log_time[i]), int(b.publish_time[i]), b.data(i)))
    return r, msgs


def wrap(path: Path, folder: Path, exp: dict | None = None) -> Path:
    """The file as a rosbag2 bag folder (metadata.yaml with its topics and counts)."""
    folder.mkdir(parents=True)
    name = f"{folder.name}_0.mcap"
    shutil.copyfile(path, folder / name)
    exp = exp or expected(path)
    topics: dict[str, TopicInfo] = {}
    for cid, topic, *_ in [(c, *v) for c, v in exp["channels"].items()]:
        _, enc, sid, _ = exp["channels"][cid]
        n = sum(1 for m in exp["messages"] if m[0] == cid)
        t = topics.setdefault(topic, TopicInfo(topic, exp["schemas"].get(sid, ("",))[0], [], "", enc))
        t.count += n
    logs = [m[2] for m in exp["messages"]]
    lo, hi = (min(logs), max(logs)) if logs else (0, 0)
    files = [{"path": name, "starting_time": {"nanoseconds_since_epoch": lo}, "duration": {"nanoseconds": hi - lo},
              "message_count": len(logs)}]
    write_metadata(folder, metadata_document(list(topics.values()), files, lo, hi, len(logs)))
    return folder


def snapshot(folder: Path) -> dict:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


def test_every_conformance_file_is_read_right_streamed_and_in_log_time_order_and_left_alone(tmp_path):
    assert len(FILES) == 416, f"{len(FILES)} conformance files in {DATA} (the suite has 416)"
    problems = []
    for k, path in enumerate(FILES):
        exp = expected(path)
        what = path.name
        try:
            r, streamed = read_low(path, log_time_order=False)
            if streamed != exp["messages"]:
                problems.append(f"{what}: streamed messages differ")
            channels = {c.id: (c.topic, c.message_encoding, c.schema_id, c.metadata) for c in r.channels}
            if channels != exp["channels"]:
                problems.append(f"{what}: channels {channels} != {exp['channels']}")
            if r.schemas(0) != exp["schemas"]:
                problems.append(f"{what}: schemas {r.schemas(0)} != {exp['schemas']}")
            for c in r.channels:  # each channel with its schema
                if (c.schema_name, c.schema_encoding, c.schema_data) != exp["schemas"].get(c.schema_id, ("", "", b"")):
                    problems.append(f"{what}: channel {c.id}'s schema")
            got_att = [(a.name, a.media_type, a.log_time, a.create_time, a.data)
                       for a in (r.attachment(ref) for ref in r.attachments)]
            if got_att != exp["attachments"]:
                problems.append(f"{what}: attachments {got_att} != {exp['attachments']}")
            got_meta = [(m.name, m.metadata) for m in (r.metadata_record(ref) for ref in r.metadata)]
            if got_meta != exp["metadata"]:
                problems.append(f"{what}: metadata {got_meta} != {exp['metadata']}")
            r2, indexed = read_low(path, log_time_order=True)
            if indexed != in_log_order(exp["messages"]):
                problems.append(f"{what}: log-time order {[m[2] for m in indexed]}")
            if r.damage or r2.damage or r.lost or r2.lost:
                problems.append(f"{what}: damage reported: {r.damage + r2.damage}")
            bag = wrap(path, tmp_path / f"b{k}", exp)
            before = snapshot(bag)
            br = BagReader(bag)
            topic = {c: v[0] for c, v in exp["channels"].items()}
            got = [(m.topic, m.log_time, m.publish_time, m.data) for m in br.messages()]
            if got != [(topic[m[0]], m[2], m[3], m[4]) for m in in_log_order(exp["messages"])]:
                problems.append(f"{what}: BagReader's messages differ")
            if br.damage:
                problems.append(f"{what}: BagReader reports damage: {br.damage}")
            note = recover(bag)
            if snapshot(bag) != before or "nothing changed" not in note:
                problems.append(f"{what}: recover changed it: {note}")
        except Exception as exc:  # noqa: BLE001 - every file is tried; all problems listed at once
            problems.append(f"{what}: {type(exc).__name__}: {exc}")
    assert not problems, f"{len(problems)} problems:\n" + "\n".join(problems[:40])


def intact(data: bytes) -> dict:
    """What the official mcap stream reader (CRCs validated) reads of ``data`` before it stops:
    messages (channel topic, log time, data), attachments, metadata records."""
    out = {"messages": [], "attachments": [], "metadata": []}
    topics = {}
    try:
        for rec in StreamReader(io.BytesIO(data), validate_crcs=True).records:
            if isinstance(rec, Channel):
                topics[rec.id] = rec.topic
            elif isinstance(rec, Message):
                out["messages"].append((topics.get(rec.channel_id), rec.log_time, rec.data))
            elif isinstance(rec, Attachment):
                out["attachments"].append((rec.name, rec.data))
            elif isinstance(rec, Metadata):
                out["metadata"].append((rec.name, rec.metadata))
            elif isinstance(rec, Schema):
                pass
    except Exception:  # noqa: BLE001 - where the damage is: what was read before it is intact
        pass
    return out


def recovered(folder: Path) -> dict:
    """The recovered bag, read by the official mcap reader, CRCs validated (its summary:
    attachments and metadata through their indexes)."""
    (path,) = folder.glob("*.mcap")
    with open(path, "rb") as fh:
        r = make_reader(fh, validate_crcs=True)
        msgs = [(c.topic, m.log_time, m.data) for _, c, m in r.iter_messages(log_time_order=False)]
        atts = [(a.name, a.data) for a in r.iter_attachments()]
        meta = [(m.name, m.metadata) for m in r.iter_metadata()]
    return {"messages": msgs, "attachments": atts, "metadata": meta}


def check_damaged(original: Path, data: bytes, folder: Path, exp: dict | None = None) -> None:
    """One damaged variant: read without a traceback, the damage reported, every intact
    message read (nothing else); recover keeps every intact message, attachment, metadata."""
    bag = wrap(original, folder, exp)
    (folder / f"{folder.name}_0.mcap").write_bytes(data)
    want = intact(data)
    every = {(m[1], m[2]) for m in intact(original.read_bytes())["messages"]}
    r = BagReader(bag)
    got = [(m.topic, m.log_time, m.data) for m in r.messages()]
    assert r.damage, "no damage reported"
    assert {(t, d) for _, t, d in got} <= every  # nothing invented
    assert sorted(want["messages"]) == sorted(x for x in got if x in set(want["messages"])), "intact messages lost"
    assert [t for _, t, _ in got] == sorted(t for _, t, _ in got)
    note = recover(bag)
    assert "rewrote" in note, note
    back = recovered(bag)
    assert sorted(back["messages"]) == sorted(got)  # every message read is kept
    assert set(want["attachments"]) <= set(back["attachments"]), "an intact attachment lost"
    for m in want["metadata"]:
        assert m in back["metadata"], "an intact metadata record lost"
    assert not BagReader(bag).damage


CUT = ["TenMessages/TenMessages-ch-chx-mx-rch-rsh-st-sum.mcap", "TenMessages/TenMessages-pad-rch-rsh.mcap",
       "OneAttachment/OneAttachment-ax-st-sum.mcap", "OneMetadata/OneMetadata-mdx-pad-st-sum.mcap",
       "OneSchemalessMessage/OneSchemalessMessage-ch-mx-pad.mcap"]


@pytest.mark.parametrize("name", CUT)
def test_cut_at_every_7th_byte_reads_up_to_the_cut_and_recover_keeps_what_is_intact(tmp_path, name):
    original = DATA / name
    data = original.read_bytes()
    for cut in range(0, len(data), 7):
        try:
            check_damaged(original, data[:cut], tmp_path / f"c{cut}")
        except AssertionError as exc:
            raise AssertionError(f"{name} cut at byte {cut} of {len(data)}: {exc}") from None


def test_a_flipped_chunk_crc_costs_that_chunk_and_the_summary_cut_off_costs_nothing(tmp_path):
    n_crc = n_summary = 0
    for k, path in enumerate(FILES):
        data = path.read_bytes()
        with open(path, "rb") as fh:
            summary = make_reader(fh).get_summary()
        chunks = summary.chunk_indexes if summary is not None else []
        if chunks:  # the chunk's uncompressed CRC, one bit flipped
            c = chunks[0]
            at = c.chunk_start_offset + 9 + 24
            (crc,) = struct.unpack_from("<I", data, at)
            if crc:
                bad = bytearray(data)
                bad[at] ^= 0x01
                check_damaged(path, bytes(bad), tmp_path / f"crc{k}")
                n_crc += 1
        (summary_start,) = struct.unpack_from("<Q", data, len(data) - 8 - 20)
        if summary_start:
            cut = data[:summary_start]  # the data section whole, the summary and footer gone
            check_damaged(path, cut, tmp_path / f"sum{k}")
            assert sorted(intact(cut)["messages"]) == sorted(intact(data)["messages"])
            n_summary += 1
    assert n_crc >= 100 and n_summary >= 150, (n_crc, n_summary)


def test_one_damaged_chunk_among_many_costs_only_its_own_messages(tmp_path):
    """TenMessages written again by the official Python writer, one message per chunk, with an
    attachment and a metadata record: one chunk's CRC flipped costs that one message."""
    from mcap.writer import Writer

    src = DATA / "TenMessages" / "TenMessages-ch-chx-mx-rch-rsh-st-sum.mcap"
    exp = expected(src)
    path = tmp_path / "ten.mcap"
    with open(path, "wb") as fh:
        w = Writer(fh, chunk_size=1)
        w.start()
        for sid, (name, enc, data) in exp["schemas"].items():
            w.register_schema(name, enc, data)
        for cid, (topic, enc, sid, meta) in exp["channels"].items():
            w.register_channel(topic, enc, sid, meta)
        for cid, seq, log, pub, data in exp["messages"]:
            w.add_message(cid, log, data, pub, seq)
        w.add_attachment(5, 6, "notes.txt", "text/plain", b"hello")
        w.add_metadata("run", {"robot": "r2"})
        w.finish()
    data = path.read_bytes()
    with open(path, "rb") as fh:
        chunks = sorted(make_reader(fh).get_summary().chunk_indexes, key=lambda c: c.chunk_start_offset)
    assert len(chunks) == 10
    bad = bytearray(data)
    bad[chunks[4].chunk_start_offset + 9 + 24] ^= 0x01
    check_damaged(path, bytes(bad), tmp_path / "b", exp)
    back = recovered(tmp_path / "b")
    assert len(back["messages"]) == 9 and back["attachments"] == [("notes.txt", b"hello")]
    assert back["metadata"] == [("run", {"robot": "r2"})]
