"""rosbag2 bag folders with one MCAP file, written and read with the ``mcap`` package (no ROS).

Layout (what rosbag2 Jazzy writes, and what rosbags and Foxglove read):

    <folder>/metadata.yaml        rosbag2_bagfile_information, version 9
    <folder>/<folder>_0.mcap      profile ros2; schemas ros2msg with the full dependency text;
                                  message encoding cdr; channel metadata offered_qos_profiles
                                  (YAML) and topic_type_hash (RIHS01)

Crash safety: the writer is unchunked and flushes every message to the OS, so a SIGKILL loses
at most the message being written; metadata.yaml is rewritten (atomically) every second while
recording and at the end. A file cut short has no footer: ``BagReader`` then reads it linearly
up to the first damaged record (``damage`` says where), and ``recover`` rewrites the intact
part as a complete file plus a fresh metadata.yaml (the damaged original is kept beside it as
``*.damaged``). When a recording closes cleanly its file is rewritten chunked and indexed, as
rosbag2 writes it (zstd- or lz4-compressed if asked), and replaces the crash-safe one
atomically: indexed readers (rosbags, ros2 bag) need no time order inside the file.
"""
from __future__ import annotations

import json
import os
import re
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator

import yaml
from mcap.exceptions import EndOfFile, McapError
from mcap.reader import make_reader
from mcap.records import Channel, Footer, Message, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from .. import __version__
from ..errors import BagError
from .files import atomic_write_text, load_yaml

BAG_VERSION = 9
CHUNK_SIZE = 256 * 1024  # finished files: a damaged copy loses at most one chunk of messages
INFINITE_TIME = {"sec": 9223372036, "nsec": 854775807}
DELIMITER = "=" * 80 + "\n"
_MSG_FIELD_TYPE = re.compile(r"(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+")
_PRIMITIVES = {"bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16", "int32", "uint32",
               "int64", "uint64", "string", "wstring"}


# ----------------------------------------------------------------------------------------------
# message definitions and type hashes, from the installed interface files


def _share_dirs() -> list[Path]:
    dirs = []
    for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        if prefix:
            dirs.append(Path(prefix) / "share")
    dirs.append(Path(sys.prefix) / "share")
    return dirs


def _interface_file(type_name: str, ext: str) -> Path:
    parts = type_name.split("/")
    if len(parts) == 2:
        parts = [parts[0], "msg", parts[1]]
    if len(parts) != 3:
        raise BagError(f"not a message type name: {type_name!r}", "type")
    pkg, ns, name = parts
    for share in _share_dirs():
        p = share / pkg / ns / f"{name}{ext}"
        if p.is_file():
            return p
    raise BagError(f"no {ext} file for {type_name} under {[str(d) for d in _share_dirs()]}", "type")


def message_definition(type_name: str) -> str:
    """The ros2msg text rosbag2 stores: the type's .msg, then each dependency (depth first,
    sorted by name as written) after an 80 '=' line and 'MSG: <name>'."""
    seen: set[str] = set()

    def spec(name: str) -> tuple[str, list[str]]:
        text = _interface_file(name, ".msg").read_text()
        pkg = name.split("/")[0]
        deps = set()
        for m in _MSG_FIELD_TYPE.finditer(text):
            t = m.group(1)
            if t in _PRIMITIVES:
                continue
            deps.add(t if "/" in t else f"{pkg}/{t}")
        return text, sorted(deps)

    def rec(name: str, depth: int) -> str:
        if depth <= 0:
            raise BagError(f"definition of {type_name} nests too deep", "type")
        text, deps = spec(name)
        out = text
        for d in deps:
            if d not in seen:
                seen.add(d)
                out += "\n" + DELIMITER + f"MSG: {d}\n" + rec(d, depth - 1)
        return out

    return rec(type_name, 50)


def type_hash(type_name: str) -> str:
    """RIHS01 type description hash, from the .json rosidl installs next to the .msg."""
    try:
        doc = json.loads(_interface_file(type_name, ".json").read_text())
        for h in doc.get("type_hashes", []):
            if h.get("type_name") == type_name:
                return h["hash_string"]
    except BagError:
        pass
    return ""


# ----------------------------------------------------------------------------------------------
# metadata


@dataclass
class TopicInfo:
    name: str
    type: str
    qos: list[dict] = field(default_factory=list)  # rosbag2 v9 dicts (history, depth, ...)
    type_hash: str = ""
    serialization_format: str = "cdr"
    count: int = 0


def _time(ns: int) -> dict:
    return {"nanoseconds_since_epoch": int(ns)}


def metadata_document(topics: list[TopicInfo], files: list[dict], start_ns: int, end_ns: int, count: int,
                      compression: str = "") -> dict:
    duration = max(0, int(end_ns) - int(start_ns)) if count else 0
    return {"rosbag2_bagfile_information": {
        "version": BAG_VERSION,
        "storage_identifier": "mcap",
        "duration": {"nanoseconds": duration},
        "starting_time": _time(start_ns if count else 0),
        "message_count": int(count),
        "topics_with_message_count": [
            {"topic_metadata": {"name": t.name, "type": t.type, "serialization_format": t.serialization_format,
                                "offered_qos_profiles": t.qos, "type_description_hash": t.type_hash},
             "message_count": int(t.count)} for t in topics],
        "compression_format": "",
        "compression_mode": "",
        "relative_file_paths": [f["path"] for f in files],
        "files": files,
        "custom_data": {"writer": f"apo_ros {__version__}"} | ({"compression": compression} if compression else {}),
        "ros_distro": "jazzy",
    }}


def write_metadata(folder: Path, doc: dict) -> None:
    atomic_write_text(folder / "metadata.yaml", yaml.safe_dump(doc, sort_keys=False, default_flow_style=False))


# ----------------------------------------------------------------------------------------------
# writing


_COMPRESSION = {"none": CompressionType.NONE, "zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4}


class BagWriter:
    def __init__(self, folder: str | Path, compression: str = "none", metadata_every: float = 1.0,
                 crash_safe: bool = True):
        self.folder = Path(folder)
        if compression not in ("none", "zstd", "lz4"):
            raise BagError(f"compression must be none, zstd or lz4, got {compression!r}", "compression")
        if self.folder.exists() and (not self.folder.is_dir() or any(self.folder.iterdir())):
            raise BagError("already exists and is not empty; refusing to overwrite a recording", str(self.folder))
        self.folder.mkdir(parents=True, exist_ok=True)
        self.compression = compression
        self.file_name = f"{self.folder.name}_0.mcap"
        self.path = self.folder / self.file_name
        self.crash_safe = crash_safe
        self.fh = open(self.path, "wb")
        if crash_safe:  # unchunked, every message flushed to the OS; rewritten indexed at close
            self.writer = Writer(self.fh, use_chunking=False, compression=CompressionType.NONE)
        else:  # chunked and indexed straight away (offline outputs: nothing to lose in a crash)
            self.writer = Writer(self.fh, use_chunking=True, compression=_COMPRESSION[compression], chunk_size=CHUNK_SIZE)
        self.writer.start(profile="ros2", library=f"apo_ros {__version__}")
        self.topics: dict[str, TopicInfo] = {}
        self._channels: dict[str, int] = {}
        self._schemas: dict[str, int] = {}
        self.count = 0
        self.start_ns: int | None = None
        self.end_ns = 0
        self.metadata_every = metadata_every
        self._last_meta = 0.0
        self.closed = False
        self._write_metadata()

    def add_topic(self, name: str, type_name: str, qos: list[dict] | None = None) -> int:
        if name in self._channels:
            return self._channels[name]
        sid = self._schemas.get(type_name)
        if sid is None:
            sid = self.writer.register_schema(type_name, "ros2msg", message_definition(type_name).encode())
            self._schemas[type_name] = sid
        info = TopicInfo(name, type_name, list(qos or []), type_hash(type_name))
        meta = {"offered_qos_profiles": yaml.safe_dump(info.qos, sort_keys=False).strip() if info.qos else "",
                "topic_type_hash": info.type_hash}
        cid = self.writer.register_channel(name, "cdr", sid, meta)
        self.topics[name] = info
        self._channels[name] = cid
        self.fh.flush()
        return cid

    def write(self, topic: str, data: bytes, log_time_ns: int, publish_time_ns: int | None = None) -> None:
        info = self.topics[topic]
        self.writer.add_message(self._channels[topic], log_time=int(log_time_ns), data=data,
                                publish_time=int(log_time_ns if publish_time_ns is None else publish_time_ns),
                                sequence=info.count & 0xFFFFFFFF)
        if self.crash_safe:
            self.fh.flush()  # to the OS: a SIGKILL loses nothing written so far
        info.count += 1
        self.count += 1
        if self.start_ns is None or log_time_ns < self.start_ns:
            self.start_ns = int(log_time_ns)
        self.end_ns = max(self.end_ns, int(log_time_ns))
        if self.metadata_every and time.monotonic() - self._last_meta > self.metadata_every:
            self._write_metadata()

    def _write_metadata(self) -> None:
        self._last_meta = time.monotonic()
        files = [{"path": self.file_name, "starting_time": _time(self.start_ns or 0),
                  "duration": {"nanoseconds": max(0, self.end_ns - (self.start_ns or 0))}, "message_count": self.count}]
        write_metadata(self.folder, metadata_document(list(self.topics.values()), files, self.start_ns or 0,
                                                      self.end_ns, self.count, "" if self.compression == "none" else self.compression))

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        self.writer.finish()
        self.fh.close()
        # the crash-safe file is unchunked and in arrival order; the finished one is chunked and
        # indexed (what rosbag2 writes; indexed readers need no time order), compressed if asked
        if self.crash_safe:
            _rewrite(self.path, self.path, _COMPRESSION[self.compression])
        self._write_metadata()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _rewrite(src: Path, dst: Path, compression: CompressionType) -> tuple[int, str]:
    """Copy every readable message of ``src`` into a complete, chunked and indexed ``dst``
    (indexed readers such as rosbags then need no time order in the file). Returns the number
    of messages and the damage found in ``src`` ('' if none). ``dst`` may be ``src``: the new
    file replaces it atomically."""
    tmp = dst.with_name(dst.name + ".tmp")
    n = 0
    scan = _Scan(src)
    with open(tmp, "wb") as out:
        w = Writer(out, use_chunking=True, compression=compression, chunk_size=CHUNK_SIZE)
        w.start(profile="ros2", library=f"apo_ros {__version__}")
        schemas: dict[int, int] = {}  # source id -> id in the new file
        channels: dict[int, int] = {}
        for sc, ch, rec in scan.messages():
            if ch.id not in channels:
                if sc is not None and sc.id not in schemas:
                    schemas[sc.id] = w.register_schema(sc.name, sc.encoding, sc.data)
                channels[ch.id] = w.register_channel(ch.topic, ch.message_encoding, schemas.get(ch.schema_id, 0),
                                                     dict(ch.metadata))
            w.add_message(channels[ch.id], log_time=rec.log_time, data=rec.data, publish_time=rec.publish_time,
                          sequence=rec.sequence)
            n += 1
        w.finish()
        out.flush()
        os.fsync(out.fileno())
    os.replace(tmp, dst)
    return n, scan.damage


class _Scan:
    """Iterates every record of an MCAP file up to the first damaged one; ``damage`` then says
    what happened ('' for a complete file)."""

    def __init__(self, path: Path):
        self.path = path
        self.damage = ""
        self.count = 0  # messages read so far

    def __iter__(self):
        footer = False
        try:
            with open(self.path, "rb") as fh:
                for rec in StreamReader(fh, validate_crcs=True, record_size_limit=1 << 30).records:
                    if isinstance(rec, Message):
                        self.count += 1
                    yield rec
                    if isinstance(rec, Footer):
                        footer = True
                        break
        except EndOfFile:
            self.damage = f"{self.path.name}: cut short after {self.count} messages (no footer)"
            return
        except Exception as exc:  # whatever the parser trips over in a damaged file (OverflowError, ...)
            self.damage = (f"{self.path.name}: cut short or damaged after {self.count} messages "
                           f"({type(exc).__name__}: {str(exc)[:120]})")
            return
        if not footer:
            self.damage = f"{self.path.name}: cut short after {self.count} messages (no footer)"

    def messages(self) -> Iterator[tuple[Schema | None, Channel, Message]]:
        """The messages (with their channel and schema) up to the damage; a message whose
        channel record was lost is skipped."""
        schemas: dict[int, Schema] = {}
        channels: dict[int, Channel] = {}
        for rec in self:
            if isinstance(rec, Schema):
                schemas[rec.id] = rec
            elif isinstance(rec, Channel):
                channels[rec.id] = rec
            elif isinstance(rec, Message):
                ch = channels.get(rec.channel_id)
                if ch is not None:
                    yield schemas.get(ch.schema_id), ch, rec


# ----------------------------------------------------------------------------------------------
# reading


@dataclass
class BagMessage:
    topic: str
    type: str
    data: bytes
    log_time: int
    publish_time: int


def _field(d: dict, key: str, where: str, kind=None):
    if not isinstance(d, dict) or key not in d:
        raise BagError("missing", f"{where}.{key}")
    v = d[key]
    if kind is not None and not isinstance(v, kind):
        raise BagError(f"expected {getattr(kind, '__name__', kind)}, got {type(v).__name__}", f"{where}.{key}")
    return v


class BagReader:
    """Reads a bag folder; raises BagError (naming the file and field) and never anything else."""

    def __init__(self, folder: str | Path):
        self.folder = Path(folder)
        meta_path = self.folder / "metadata.yaml"
        if not self.folder.is_dir():
            raise BagError("not a bag folder (no such directory)", str(self.folder))
        if not meta_path.is_file():
            raise BagError("no metadata.yaml: not a complete bag folder (try `recover`)", str(self.folder))
        doc = load_yaml(meta_path, BagError)
        where = f"{meta_path}: rosbag2_bagfile_information"
        info = _field(doc, "rosbag2_bagfile_information", str(meta_path), dict)
        self.version = _field(info, "version", where, int)
        if not 4 <= self.version <= 9:
            raise BagError(f"unsupported version {self.version}", f"{where}.version")
        storage = _field(info, "storage_identifier", where, str)
        if storage != "mcap":
            raise BagError(f"storage {storage!r} is not supported (only mcap)", f"{where}.storage_identifier")
        paths = _field(info, "relative_file_paths", where, list)
        self.files = []
        for p in paths:
            if not isinstance(p, str) or not p or Path(p).is_absolute() or ".." in Path(p).parts:
                raise BagError(f"bad file path {p!r}", f"{where}.relative_file_paths")
            fp = self.folder / p
            if not fp.is_file():
                raise BagError(f"listed file {p!r} is missing", f"{where}.relative_file_paths")
            self.files.append(fp)
        self.topics: dict[str, TopicInfo] = {}
        for k, t in enumerate(_field(info, "topics_with_message_count", where, list)):
            tw = f"{where}.topics_with_message_count[{k}]"
            tm = _field(t, "topic_metadata", tw, dict)
            name = _field(tm, "name", f"{tw}.topic_metadata", str)
            qos = tm.get("offered_qos_profiles", [])
            if isinstance(qos, str):  # version <= 8: a YAML string
                try:
                    qos = yaml.safe_load(qos) or []
                except yaml.YAMLError:
                    qos = []
            self.topics[name] = TopicInfo(name, _field(tm, "type", f"{tw}.topic_metadata", str),
                                          qos if isinstance(qos, list) else [], str(tm.get("type_description_hash", "")),
                                          str(tm.get("serialization_format", "cdr")), int(t.get("message_count", 0) or 0))
        self.message_count = info.get("message_count", 0)
        # the recorded time range [ns] as metadata.yaml states it (0 where it says nothing usable)
        start = info.get("starting_time")
        duration = info.get("duration")
        self.start_ns = start.get("nanoseconds_since_epoch", 0) if isinstance(start, dict) else 0
        length = duration.get("nanoseconds", 0) if isinstance(duration, dict) else 0
        if not isinstance(self.start_ns, int) or not isinstance(length, int) or self.start_ns < 0 or length < 0:
            self.start_ns, length = 0, 0
        self.end_ns = self.start_ns + length
        self.damage = ""

    def messages(self, topics=None, log_time_order: bool = True, start_ns: int | None = None) -> Iterator[BagMessage]:
        """Messages in log-time order, or with ``log_time_order=False`` in file order (about
        twice as fast; a damaged file is always read in file order, up to the damage); with
        ``start_ns``, only those logged at or after it [ns] (an indexed file seeks to it)."""
        want = set(topics) if topics is not None else None
        for path in self.files:
            yield from self._file_messages(path, want, log_time_order, start_ns)

    def _file_messages(self, path: Path, want, log_time_order: bool, start_ns: int | None = None) -> Iterator[BagMessage]:
        # what the indexed pass yielded before it hit damage, so the linear pass does not repeat
        # it: in file order the linear pass meets the same messages in the same order (a count
        # suffices); in log-time order they are remembered one by one
        done: set = set()
        yielded = 0
        try:
            with open(path, "rb") as fh:
                reader = make_reader(fh, validate_crcs=True)  # a scribbled chunk is damage, not data
                if reader.get_summary() is None:
                    raise McapError("no summary")
                for schema, channel, msg in reader.iter_messages(topics=list(want) if want else None,
                                                                 start_time=start_ns, log_time_order=log_time_order):
                    if log_time_order:
                        done.add((channel.topic, msg.log_time, msg.sequence, len(msg.data)))
                    yielded += 1
                    yield BagMessage(channel.topic, schema.name if schema else "", msg.data, msg.log_time, msg.publish_time)
                return
        except GeneratorExit:
            raise
        except Exception:  # no footer, bad summary, corrupted chunk: read what is intact, linearly
            pass
        scan = _Scan(path)
        skip = 0 if log_time_order else yielded
        for sc, ch, rec in scan.messages():
            if want is not None and ch.topic not in want or start_ns is not None and rec.log_time < start_ns:
                continue
            if skip:
                skip -= 1
                continue
            if done and (ch.topic, rec.log_time, rec.sequence, len(rec.data)) in done:
                continue
            yield BagMessage(ch.topic, sc.name if sc else "", rec.data, rec.log_time, rec.publish_time)
        self.damage = scan.damage or f"{path.name}: index unreadable, read linearly"


def _metadata_agrees(folder: Path, scans: dict) -> bool:
    """metadata.yaml reads and lists exactly these files with their message counts."""
    try:
        reader = BagReader(folder)
    except BagError:
        return False
    if sorted(reader.files) != sorted(scans):
        return False
    total = sum(s.count for s in scans.values())
    return reader.message_count == total and sum(t.count for t in reader.topics.values()) == total


def recover(folder: str | Path) -> str:
    """Make a cut-short or damaged bag complete again: every intact message is rewritten into a
    complete, indexed MCAP file and metadata.yaml is rebuilt from it; a damaged file is kept as
    <name>.damaged beside it."""
    folder = Path(folder)
    if not folder.is_dir():
        raise BagError("no such bag folder", str(folder))
    files = sorted(folder.glob("*.mcap"))
    if not files:
        raise BagError("no .mcap file in the folder", str(folder))
    report = []
    scans = {}
    for path in files:
        scans[path] = scan = _Scan(path)
        for _ in scan:
            pass
    if not any(s.damage for s in scans.values()) and _metadata_agrees(folder, scans):
        return (f"{folder}: complete ({sum(s.count for s in scans.values())} messages in {len(files)} file(s), "
                "metadata.yaml agrees): nothing changed")
    for path in files:
        scan = scans[path]
        if scan.damage:
            kept = path.with_name(path.name + ".damaged")
            os.replace(path, kept)
            n, _ = _rewrite(kept, path, CompressionType.NONE)
            report.append(f"{scan.damage}; rewrote the {n} intact messages into {path.name} (original kept as {kept.name})")
        else:
            report.append(f"{path.name}: complete ({scan.count} messages)")
    topics: dict[str, TopicInfo] = {}
    infos = []
    total, start, end = 0, None, 0
    for path in files:
        n_file, s_file, e_file = 0, None, 0
        for sc, ch, r in _Scan(path).messages():
            if ch.topic not in topics:
                qos_text = ch.metadata.get("offered_qos_profiles", "")
                try:
                    qos = (yaml.safe_load(qos_text) or []) if qos_text else []
                except yaml.YAMLError:
                    qos = []
                topics[ch.topic] = TopicInfo(ch.topic, sc.name if sc else "", qos if isinstance(qos, list) else [],
                                             ch.metadata.get("topic_type_hash", ""))
            topics[ch.topic].count += 1
            n_file += 1
            s_file = r.log_time if s_file is None else min(s_file, r.log_time)
            e_file = max(e_file, r.log_time)
        infos.append({"path": path.name, "starting_time": _time(s_file or 0),
                      "duration": {"nanoseconds": max(0, e_file - (s_file or 0))}, "message_count": n_file})
        total += n_file
        if s_file is not None:
            start = s_file if start is None else min(start, s_file)
        end = max(end, e_file)
    write_metadata(folder, metadata_document(list(topics.values()), infos, start or 0, end, total))
    return "\n".join(report + [f"metadata.yaml rebuilt: {total} messages on {len(topics)} topics"])
