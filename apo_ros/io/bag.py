"""rosbag2 bag folders with MCAP files (no ROS): written, read as a stream, recovered.

Layout (what rosbag2 Jazzy writes, and what rosbags and Foxglove read):

    <folder>/metadata.yaml        rosbag2_bagfile_information, version 9
    <folder>/<folder>_0.mcap      profile ros2; schemas ros2msg with the full dependency text;
                                  message encoding cdr; channel metadata offered_qos_profiles
                                  (YAML) and topic_type_hash (RIHS01)

Reading goes through io/chunks.py: a chunk at a time, in log-time order across every file of the
bag (indexed or not: a file without a chunk index is indexed by a walk over its records first),
in bounded memory; any valid MCAP file is read whole (the official conformance suite guards it);
a damaged chunk (bad CRC, a lying size, a decompression bomb) is skipped using the chunk index
and costs exactly its own messages; a file cut short is read up to the damage, resynchronising
after it.

Crash safety: ``record`` writes unchunked and flushes every message to the OS, so a SIGKILL
loses at most the message being written; metadata.yaml is rewritten (atomically) every second
while recording and at the end. ``recover`` rewrites what is intact as a complete file plus a
fresh metadata.yaml (a damaged original is kept beside it as ``*.damaged``; a valid file is
never rewritten; what is rewritten keeps every schema, channel - its message encoding, no
schema where it had none - attachment and metadata record found intact). When a recording
closes cleanly its file is rewritten chunked and indexed, as rosbag2 writes it (zstd- or
lz4-compressed if asked). Offline outputs are written chunked and indexed from the start
(io/chunks.py ``ChunkWriter``) and appear only when complete.
"""
from __future__ import annotations

import json
import functools
import os
import re
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator

import yaml
import numpy as np
from mcap.writer import CompressionType, Writer

from .. import __version__
from ..core.topics import expected_type
from ..errors import BagError
from .chunks import ChunkDamage, ChunkReader, ChunkWriter, MessageBlock, interleaved_records, message_records
from ..files import atomic_write_text, load_yaml, load_yaml_text
from .readahead import read_ahead as _read_ahead

BAG_VERSION = 9
CHUNK_SIZE = 1 << 20  # finished files' chunks (uncompressed): a damaged copy loses at most one chunk
WRITEBACK_BYTES = 8 << 20  # a finished file's writer starts the OS writing it out this often (fsync then waits less)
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


class _DirectFile:
    """The crash-safe recording's file: the mcap writer hands it one whole record per ``write``,
    which goes straight to the OS (no buffer: a SIGKILL loses nothing written); a write that
    fails (a full disk) cuts the file back to the last whole record, so the file holds exactly
    the messages counted."""

    def __init__(self, path: Path):
        self.fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        self.pos = 0

    def write(self, data) -> int:
        view = memoryview(data)
        done = 0
        try:
            while done < len(view):
                done += os.write(self.fd, view[done:])
        except OSError:
            os.ftruncate(self.fd, self.pos)
            raise
        self.pos += done
        return done

    def tell(self) -> int:
        return self.pos

    def flush(self) -> None:
        pass

    def close(self) -> None:
        if self.fd >= 0:
            os.close(self.fd)
            self.fd = -1


def _output(method):
    """An output bag's write (not a recording's): an OSError (a full disk, a file system gone
    read-only) aborts the bag, leaving nothing behind, and is a BagError naming the file."""
    @functools.wraps(method)
    def guarded(self, *args, **kw):
        try:
            return method(self, *args, **kw)
        except OSError as exc:
            if self.crash_safe:
                raise
            self.abort()
            raise BagError(f"cannot write ({exc.strerror or exc}); the unfinished bag was removed",
                           str(self.path)) from None
    return guarded


RESERVE_BYTES = 256 * 1024  # kept free by a recording for its metadata.yaml, should the disk fill up


class BagWriter:
    """Writes a bag folder: one MCAP file plus metadata.yaml (rosbag2 v9).

    Parameters
    ----------
    folder : str or Path
        The new bag folder (must not exist, or be empty: a recording is never overwritten).
    compression : {"none", "zstd", "lz4"}
        Of the finished file's chunks.
    metadata_every : float
        [s] rewrite metadata.yaml this often while writing (0: only at the end).
    crash_safe : bool
        True (``record``): unchunked, every message flushed to the OS, so a SIGKILL loses at most
        the message being written; the file is rewritten chunked and indexed at ``close``.
        False (``offline`` and other outputs): chunked and indexed straight away, written from
        columns (``write_rows``, ``write_block``, ``copy_chunk``) at millions of messages per
        second (io/chunks.py); the file appears under its name only when complete.
    """

    def __init__(self, folder: str | Path, compression: str = "none", metadata_every: float = 1.0,
                 crash_safe: bool = True):
        self.folder = Path(folder)
        if compression not in ("none", "zstd", "lz4"):
            raise BagError(f"compression must be none, zstd or lz4, got {compression!r}", "compression")
        if self.folder.exists() and (not self.folder.is_dir() or any(self.folder.iterdir())):
            raise BagError("already exists and is not empty; refusing to overwrite a recording", str(self.folder))
        created = not self.folder.exists()
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise BagError(f"cannot create the bag folder ({exc.strerror or exc})", str(self.folder)) from None
        self.compression = compression
        self.file_name = f"{self.folder.name}_0.mcap"
        self.path = self.folder / self.file_name
        self.crash_safe = crash_safe
        self.topics: dict[str, TopicInfo] = {}
        self._channels: dict[str, int] = {}
        self._schemas: dict[str, int] = {}
        self.count = 0
        self.start_ns: int | None = None
        self.end_ns = 0
        self.metadata_every = metadata_every
        self._last_meta = 0.0
        self.closed = False
        self.failed = False
        self._reserve = self.folder / ".apo_reserve"
        try:
            if crash_safe:  # unchunked, every message flushed to the OS; rewritten indexed at close
                self._reserve.write_bytes(bytes(RESERVE_BYTES))  # room for metadata.yaml should the disk fill up
                self.fh = _DirectFile(self.path)
                self.writer = Writer(self.fh, use_chunking=False, compression=CompressionType.NONE)
                self.writer.start(profile="ros2", library=f"apo_ros {__version__}")
                self.chunks = None
            else:
                self.fh = None
                self.writer = None
                self.chunks = ChunkWriter(self.path, compression, CHUNK_SIZE, library=f"apo_ros {__version__}",
                                          writeback=WRITEBACK_BYTES)
            self._pending: list = []  # crash_safe=False: per-message writes, turned into records in bulk
            self._write_metadata()
        except OSError as exc:  # e.g. a disk without room for the reserve: nothing of a recording yet
            self._remove_unstarted(created)
            raise BagError(f"cannot start writing ({exc.strerror or exc}); nothing was written", str(self.path)) from None

    def add_topic(self, name: str, type_name: str, qos: list[dict] | None = None, channel_id: int | None = None,
                  schema: tuple[str, str, bytes] | None = None, metadata: dict | None = None,
                  message_encoding: str = "cdr") -> int:
        """Register a topic (once; later calls return its channel id). ``channel_id``,
        ``schema`` (name, encoding, data; all three empty: a channel without a schema, schema id
        0), ``metadata`` and ``message_encoding`` copy a channel of another file as it was
        (``copy_chunk`` needs the same ids)."""
        if name in self._channels:
            return self._channels[name]
        sname, senc, sdata = schema or (type_name, "ros2msg", b"")
        if schema is None:
            sdata = message_definition(type_name).encode()
        key = f"{sname}\0{senc}\0{hash(sdata)}"
        info = TopicInfo(name, type_name, list(qos or []), type_hash(type_name) if schema is None else
                         (metadata or {}).get("topic_type_hash", ""), message_encoding)
        meta = metadata if metadata is not None else {
            "offered_qos_profiles": yaml.safe_dump(info.qos, sort_keys=False).strip() if info.qos else "",
            "topic_type_hash": info.type_hash}
        schemaless = not (sname or senc or sdata)
        if self.crash_safe:
            sid = 0 if schemaless else self._schemas.get(key)
            if sid is None:
                sid = self._schemas[key] = self.writer.register_schema(sname, senc, sdata)
            cid = self.writer.register_channel(name, message_encoding, sid, meta)
            self.fh.flush()
        else:
            sid = 0 if schemaless else self._schemas.get(key)
            if sid is None:
                sid = self._schemas[key] = self.chunks.add_schema(sname, senc, sdata)
            cid = self.chunks.add_channel(name, message_encoding, sid, meta, channel_id)
        self.topics[name] = info
        self._channels[name] = cid
        return cid

    def _seen(self, start: int, end: int, n: int) -> None:
        self.count += n
        if self.start_ns is None or start < self.start_ns:
            self.start_ns = int(start)
        self.end_ns = max(self.end_ns, int(end))
        if self.metadata_every and time.monotonic() - self._last_meta > self.metadata_every:
            try:
                self._write_metadata()
            except OSError:  # no room for it now (its temporary file is removed): again at the next interval
                pass

    def write(self, topic: str, data: bytes, log_time_ns: int, publish_time_ns: int | None = None) -> None:
        """One message (the recorder's path; offline outputs use ``write_rows``)."""
        info = self.topics[topic]
        pub = int(log_time_ns if publish_time_ns is None else publish_time_ns)
        if self.crash_safe:
            try:
                self.writer.add_message(self._channels[topic], log_time=int(log_time_ns), data=data, publish_time=pub,
                                        sequence=info.count & 0xFFFFFFFF)
                self.fh.flush()  # to the OS: a SIGKILL loses nothing written so far
            except OSError as exc:  # e.g. a full disk: what is written stays, counted
                self.failed = True
                self._release_reserve()
                try:
                    self._write_metadata()  # the true count, in the room kept for it
                except OSError:
                    pass
                raise BagError(f"cannot write ({exc.strerror or exc}) after {self.count} messages; what was written "
                               f"is kept: `apo_ros recover {self.folder}` completes it", str(self.path)) from None
        else:
            self._pending.append((self._channels[topic], info.count & 0xFFFFFFFF, int(log_time_ns), pub, data))
            if len(self._pending) >= 50_000:
                self._flush_pending()
        info.count += 1
        self._seen(log_time_ns, log_time_ns, 1)

    @_output
    def _flush_pending(self) -> None:
        if not self._pending:
            return
        ch, seq, log, pub, datas = zip(*self._pending)
        self._pending = []
        size = np.fromiter((len(d) for d in datas), np.int64, len(datas))
        src = np.frombuffer(b"".join(datas), np.uint8)
        recs, offs = message_records(np.array(ch), np.array(seq, np.uint32), np.array(log, np.int64),
                                     np.array(pub, np.int64), src=src, start=np.cumsum(size) - size, size=size)
        self.chunks.write_records(recs, offs, np.array(ch), np.array(log, np.int64))

    @_output
    def write_rows(self, topic: str, rows: np.ndarray, log_ns: np.ndarray, publish_ns: np.ndarray | None = None) -> None:
        """K messages of one topic at once: ``rows`` (K, L) uint8 their bytes (an encoder's
        ``encode_many``), log times (K,) [ns] (publish times default to them)."""
        K = len(log_ns)
        if not K:
            return
        self._flush_pending()
        info = self.topics[topic]
        cid = self._channels[topic]
        log = np.asarray(log_ns, dtype=np.int64)
        seq = ((info.count + np.arange(K)) & 0xFFFFFFFF).astype(np.uint32)
        recs, offs = message_records(np.full(K, cid), seq, log, log if publish_ns is None else publish_ns, data=rows)
        self.chunks.write_records(recs, offs, np.full(K, cid), log)
        info.count += K
        self._seen(int(log.min()), int(log.max()), K)

    @_output
    def write_samples(self, topics: list[str], rows: list, log_ns: np.ndarray) -> None:
        """K samples of several topics at once, interleaved sample by sample in the file (a
        chunk then covers a stretch of time): ``rows[i]`` = (encoder, *arrays) the messages of
        ``topics[i]``, the encoder's ``encode_many(*arrays, out=...)`` writing them straight
        into the records (no copy); log (= publish) times (K,) [ns]."""
        K = len(log_ns)
        if not K:
            return
        self._flush_pending()
        log = np.asarray(log_ns, dtype=np.int64)
        parts = []
        for t, r in zip(topics, rows):
            info = self.topics[t]
            seq = ((info.count + np.arange(K)) & 0xFFFFFFFF).astype(np.uint32)
            enc, *args = r
            parts.append((self._channels[t], seq, enc.width,
                          lambda out, preset, enc=enc, args=args: enc.encode_many(*args, out=out, preset=preset),
                          getattr(enc, "template", None)))
            info.count += K
        recs, offs, ch = interleaved_records(log, parts)
        self.chunks.write_records(recs, offs, ch, np.repeat(log, len(topics)))
        self._seen(int(log.min()), int(log.max()), K * len(topics))

    @_output
    def write_block(self, block: MessageBlock, rows: np.ndarray, topic_of: list[str]) -> None:
        """Messages of a read block (``rows`` of it) copied as they are (data, log and publish
        time, sequence); ``topic_of[channel]`` names each channel's topic here."""
        if not len(rows):
            return
        self._flush_pending()
        sub = block.take(rows)
        ids = np.array([self._channels.get(t, -1) for t in topic_of], dtype=np.int64)[sub.channel]
        recs, offs = message_records(ids, sub.sequence, sub.log_time, sub.publish_time, src=sub.buf, start=sub.start,
                                     size=sub.size)
        self.chunks.write_records(recs, offs, ids, sub.log_time)
        for t, n in zip(*np.unique(np.array(topic_of, dtype=object)[sub.channel], return_counts=True)):
            self.topics[t].count += int(n)
        self._seen(int(sub.log_time.min()), int(sub.log_time.max()), len(rows))

    @_output
    def copy_chunk(self, chunk, counts: dict[str, int]) -> None:
        """A chunk of another file written as it is (``ChunkReader``'s raw chunk, whose channel
        ids this file uses for the same topics); ``counts`` its messages per topic."""
        self._flush_pending()
        self.chunks.copy_chunk(chunk)
        for t, n in counts.items():
            self.topics[t].count += n
        self._seen(chunk.start, chunk.end, sum(counts.values()))

    def _write_metadata(self) -> None:
        self._last_meta = time.monotonic()
        files = [{"path": self.file_name, "starting_time": _time(self.start_ns or 0),
                  "duration": {"nanoseconds": max(0, self.end_ns - (self.start_ns or 0))}, "message_count": self.count}]
        write_metadata(self.folder, metadata_document(list(self.topics.values()), files, self.start_ns or 0,
                                                      self.end_ns, self.count, "" if self.compression == "none" else self.compression))

    def close(self) -> None:
        """Finish the file (crash-safe: rewrite it chunked and indexed) and metadata.yaml."""
        if self.closed:
            return
        self.closed = True
        if not self.crash_safe:
            try:
                self._flush_pending()
                self.chunks.close()
                self._write_metadata()
            except OSError as exc:
                self.abort()
                raise BagError(f"cannot write ({exc.strerror or exc}); the unfinished bag was removed",
                               str(self.path)) from None
            return
        problem = None
        self._release_reserve()
        try:
            self.writer.finish()
            self.fh.close()
        except OSError as exc:  # a full disk: the file stays as written (a cut-short recording)
            problem = exc
            try:
                self.fh.close()
            except OSError:
                pass
        if problem is None:
            try:  # the crash-safe file is unchunked and in arrival order; the finished one is chunked
                # and indexed (what rosbag2 writes; indexed readers need no time order)
                _rewrite(self.path, self.path, self.compression)
            except OSError as exc:  # its temporary file is removed; the original stays
                problem = exc
        try:
            self._write_metadata()  # the true count of what the file holds
        except OSError as exc:
            problem = problem or exc
        if problem is not None:
            raise BagError(f"cannot finish the recording ({problem.strerror or problem}); its {self.count} messages "
                           f"are kept in {self.file_name} as written: `apo_ros recover {self.folder}` completes it",
                           str(self.path)) from None

    def _remove_unstarted(self, created: bool) -> None:
        """What a bag that could not start left (the reserve, a file's first bytes, a partial
        metadata.yaml) is removed, and the folder if this writer created it."""
        fh = getattr(self, "fh", None)
        if fh is not None:
            fh.close()
        if getattr(self, "chunks", None) is not None:
            self.chunks.abort()
        for path in (self._reserve, self.path, self.folder / "metadata.yaml"):
            path.unlink(missing_ok=True)
        if created:
            try:
                self.folder.rmdir()
            except OSError:  # not empty: files of someone else's
                pass

    def _release_reserve(self) -> None:
        try:
            self._reserve.unlink()
        except FileNotFoundError:
            pass

    def abort(self) -> None:
        """Stop without finishing (an offline run that failed): the partial file and the
        metadata.yaml written so far are removed, and the folder if it is then empty."""
        self.closed = True
        if self.chunks is not None:
            self.chunks.abort()
        if not self.crash_safe:
            (self.folder / "metadata.yaml").unlink(missing_ok=True)
            try:
                self.folder.rmdir()
            except OSError:
                pass

    def __enter__(self):
        return self

    def __exit__(self, exc_type, *exc):
        if exc_type is not None and not self.crash_safe:
            self.abort()
        else:
            self.close()


def _rewrite(src: Path, dst: Path, compression: str, tick=None) -> tuple[int, str]:
    """Copy everything readable of ``src`` into a complete, chunked and indexed ``dst``
    (streaming: bounded memory): every schema and channel with its id (a channel without a
    schema keeps schema id 0, every channel its message encoding), every intact message (in
    log-time order), every intact attachment and metadata record. ``src`` is walked whole (its
    index, if any, is not trusted). Returns the number of messages and the damage found in
    ``src`` ('' if none). ``dst`` may be ``src``: the new file replaces it atomically."""
    reader = ChunkReader([src], scan=True)
    w = ChunkWriter(dst, compression, CHUNK_SIZE, library=f"apo_ros {__version__}", writeback=WRITEBACK_BYTES)
    n = 0
    try:
        for sid, (name, encoding, data) in sorted(reader.schemas(0).items()):
            w.add_schema(name, encoding, data, sid)
        ids = np.array([ch.id for ch in reader.channels] + [0], dtype=np.int64)  # reader channel -> channel id
        for ch in reader.channels:
            w.add_channel(ch.topic, ch.message_encoding, ch.schema_id if ch.schema_id in w.schemas else 0,
                          ch.metadata, ch.id)
        for block in reader.blocks():
            cid = ids[block.channel]
            recs, offs = message_records(cid, block.sequence, block.log_time, block.publish_time, src=block.buf,
                                         start=block.start, size=block.size)
            w.write_records(recs, offs, cid, block.log_time)
            n += len(block)
            if tick is not None:
                tick(len(block))
        for what, refs, read, add in (
                ("attachment", reader.attachments, reader.attachment,
                 lambda r: w.add_attachment(r.name, r.media_type, r.log_time, r.create_time, r.data)),
                ("metadata", reader.metadata, reader.metadata_record, lambda r: w.add_metadata(r.name, r.metadata))):
            for ref in refs:
                try:
                    rec = read(ref)
                except ChunkDamage as exc:
                    reader.damage.append(f"{src.name}: {what} {ref.name[:80]!r} at byte {ref.offset}: {exc}; left out")
                    continue
                add(rec)
        w.close()
    except BaseException:
        w.abort()
        raise
    return n, "; ".join(reader.damage)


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
    if kind is not None and (not isinstance(v, kind) or (kind is int and isinstance(v, bool))):
        raise BagError(f"expected {getattr(kind, '__name__', kind)}, got {type(v).__name__}", f"{where}.{key}")
    return v


class BagReader:
    """A bag folder (metadata.yaml and its MCAP files), read as a stream in log-time order.

    Raises BagError (naming the file and field) and never anything else. ``blocks`` gives the
    messages as columns (``MessageBlock``, io/chunks.py) a block at a time in bounded memory;
    ``messages`` one by one. A damaged chunk or record costs only its own messages: ``damage``
    says what was skipped and ``lost`` how many messages that was (when known).
    """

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
                raise BagError(f"bad file path {str(p)[:80]!r}", f"{where}.relative_file_paths")
            fp = self.folder / p
            if not fp.is_file():
                raise BagError(f"listed file {p[:80]!r} is missing", f"{where}.relative_file_paths")
            self.files.append(fp)
        self.topics: dict[str, TopicInfo] = {}
        for k, t in enumerate(_field(info, "topics_with_message_count", where, list)):
            tw = f"{where}.topics_with_message_count[{k}]"
            tm = _field(t, "topic_metadata", tw, dict)
            name = _field(tm, "name", f"{tw}.topic_metadata", str)
            qos = tm.get("offered_qos_profiles", [])
            if isinstance(qos, str):  # version <= 8: a YAML string
                try:
                    qos = load_yaml_text(qos, f"{tw}.topic_metadata.offered_qos_profiles", BagError) or []
                except BagError:
                    qos = []
            count = t.get("message_count", 0) or 0
            if isinstance(count, bool) or not isinstance(count, int) or count < 0:
                raise BagError(f"expected a count (an integer >= 0), got {str(count)[:40]!r}", f"{tw}.message_count")
            self.topics[name] = TopicInfo(name, _field(tm, "type", f"{tw}.topic_metadata", str),
                                          qos if isinstance(qos, list) else [], str(tm.get("type_description_hash", "")),
                                          str(tm.get("serialization_format", "cdr")), count)
        count = info.get("message_count", 0) or 0
        if isinstance(count, bool) or not isinstance(count, int) or count < 0:
            raise BagError(f"expected a count (an integer >= 0), got {str(count)[:40]!r}", f"{where}.message_count")
        self.message_count = count
        # the recorded time range [ns] as metadata.yaml states it (0 where it says nothing usable)
        start = info.get("starting_time")
        duration = info.get("duration")
        self.start_ns = start.get("nanoseconds_since_epoch", 0) if isinstance(start, dict) else 0
        length = duration.get("nanoseconds", 0) if isinstance(duration, dict) else 0
        if not isinstance(self.start_ns, int) or not isinstance(length, int) or self.start_ns < 0 or length < 0:
            self.start_ns, length = 0, 0
        self.end_ns = self.start_ns + length
        self._damage: list[str] = []
        self.lost = 0
        self.unsorted = False

    @property
    def damage(self) -> str:
        """What could not be read, '' if nothing (a damaged chunk, a file cut short, ...)."""
        return "; ".join(self._damage)

    def check_types(self, topics) -> None:
        """The topics apo_ros reads must have the types of the topic contract (``u`` a
        JointState, ...): a BagError naming the topic otherwise."""
        for t in topics:
            want = expected_type(t)
            info = self.topics.get(t)
            if want and info is not None and info.type != want:
                raise BagError(f"topic {t} is {info.type[:80]!r} in metadata.yaml, the topic contract needs {want}",
                               str(self.folder))

    def chunk_reader(self, topics=None) -> ChunkReader:
        """The files' reader (schemas, channels and chunk indexes read; nothing else yet); a
        contract topic whose schema is not the contract's type is a BagError."""
        try:
            reader = ChunkReader(self.files, topics)
        except OSError as exc:
            raise BagError(f"cannot read ({exc.strerror or exc})", str(self.folder)) from None
        for ch in reader.channels:
            want = expected_type(ch.topic)
            if want and ch.schema_name and ch.schema_name != want and (topics is None or ch.topic in set(topics)):
                raise BagError(f"topic {ch.topic} has schema {ch.schema_name[:80]!r} in the MCAP file, the topic "
                               f"contract needs {want}", str(self.files[ch.file]))
        return reader

    def blocks(self, topics=None, max_messages: int = 200_000, start_ns: int | None = None,
               on_chunk=None, chunk_reader: ChunkReader | None = None,
               read_ahead: int = 0) -> Iterator[tuple[MessageBlock, list[str]]]:
        """(block, topic of each channel) a block at a time, in log-time order; with
        ``start_ns`` only messages logged at or after it [ns] (earlier chunks are not read).
        ``on_chunk(chunk)`` sees every chunk as it is read (``copy_chunk``), before the block
        with its messages. ``read_ahead``: blocks read ahead in a background thread while the
        caller works on this one (io/readahead.py; same blocks and calls, in the same order)."""
        reader = chunk_reader if chunk_reader is not None else self.chunk_reader(topics)
        if read_ahead > 0:
            source = _read_ahead(lambda cb: reader.blocks(max_messages, start_ns=start_ns, on_chunk=cb),
                                 read_ahead, on_chunk)
        else:
            source = reader.blocks(max_messages, start_ns=start_ns, on_chunk=on_chunk)
        try:
            for block in source:
                yield block, [c.topic for c in reader.channels]
        except OSError as exc:
            raise BagError(f"cannot read ({exc.strerror or exc})", str(self.folder)) from None
        finally:
            source.close()  # a reader thread stops here, before its findings are read
            self._damage = list(dict.fromkeys(self._damage + reader.damage))
            self.lost = max(self.lost, reader.lost)
            self.unsorted = self.unsorted or reader.unsorted
            self.channels = reader.channels

    def messages(self, topics=None, log_time_order: bool = True, start_ns: int | None = None) -> Iterator[BagMessage]:
        """Messages one by one, in log-time order (``log_time_order`` is kept for callers: the
        order is always by log time, ties in file order); with ``start_ns`` only those logged at
        or after it [ns]."""
        for block, topic_of in self.blocks(topics, max_messages=20_000, start_ns=start_ns):
            types = {}
            for i in range(len(block)):
                c = int(block.channel[i])
                t = topic_of[c]
                if t not in types:
                    types[t] = self.topics[t].type if t in self.topics else ""
                yield BagMessage(t, types[t], block.data(i), int(block.log_time[i]), int(block.publish_time[i]))


def _metadata_agrees(folder: Path, counts: dict[Path, int]) -> bool:
    """metadata.yaml reads and lists exactly these files with their message counts."""
    try:
        reader = BagReader(folder)
    except BagError:
        return False
    if sorted(reader.files) != sorted(counts):
        return False
    total = sum(counts.values())
    return reader.message_count == total and sum(t.count for t in reader.topics.values()) == total


def recover(folder: str | Path, progress=None) -> str:
    """Make a cut-short or damaged bag complete again: only a damaged file is touched - every
    intact message (a damaged chunk costs only its own), schema, channel, attachment and
    metadata record of it is rewritten, streaming, into a complete, indexed MCAP file, and the
    damaged file kept as <name>.damaged beside it - and metadata.yaml is rebuilt. A bag whose
    files are valid (any valid MCAP file: indexed or not) and whose metadata agrees is left
    alone, byte for byte. ``progress(done, total)``: messages
    handled so far over the passes (total None while the first pass counts them)."""
    folder = Path(folder)
    done, total = 0, None

    def tick(n: int) -> None:
        nonlocal done
        done += n
        if progress is not None:
            progress(done if total is None else min(done, total), total)

    if not folder.is_dir():
        raise BagError("no such bag folder", str(folder))
    files = sorted(folder.glob("*.mcap"))
    if not files:
        raise BagError("no .mcap file in the folder", str(folder))
    (folder / ".apo_reserve").unlink(missing_ok=True)  # a killed recording's reserved room: free it first
    report = []
    scans: dict[Path, ChunkReader] = {}
    counts: dict[Path, int] = {}
    try:
        for path in files:
            scans[path] = r = ChunkReader([path])
            counts[path] = 0
            for b in r.blocks():
                counts[path] += len(b)
                tick(len(b))
    except OSError as exc:
        raise BagError(f"cannot read ({exc.strerror or exc})", str(folder)) from None
    if not any(s.damage for s in scans.values()) and _metadata_agrees(folder, counts):
        return (f"{folder}: complete ({sum(counts.values())} messages in {len(files)} file(s), "
                "metadata.yaml agrees): nothing changed")
    damaged = sum(counts[p] for p in files if scans[p].damage)
    total = done + damaged + sum(counts.values())  # then the rewrites and the metadata pass
    try:
        for path in files:
            scan = scans[path]
            if scan.damage:
                kept = path.with_name(path.name + ".damaged")
                os.replace(path, kept)
                n, _ = _rewrite(kept, path, "none", tick)
                lost = f", {scan.lost} messages lost" if scan.lost else ""
                report.append(f"{'; '.join(scan.damage)}{lost}; rewrote the {n} intact messages into {path.name} "
                              f"(original kept as {kept.name})")
            else:
                report.append(f"{path.name}: complete ({counts[path]} messages)")
    except OSError as exc:
        raise BagError(f"cannot write ({exc.strerror or exc}); the original files are unchanged or kept as "
                       "*.damaged", str(folder)) from None
    topics: dict[str, TopicInfo] = {}
    infos = []
    total, start, end = 0, None, 0
    for path in files:
        r = ChunkReader([path])
        n_file, s_file, e_file = 0, None, 0
        for block in r.blocks():
            for c, n in zip(*np.unique(block.channel, return_counts=True)):
                ch = r.channels[int(c)]
                if ch.topic not in topics:
                    qos_text = ch.metadata.get("offered_qos_profiles", "")
                    try:
                        qos = (load_yaml_text(qos_text, f"{path.name}: channel {ch.topic}", BagError) or []) \
                            if qos_text else []
                    except BagError:  # unreadable QoS (or an alias bomb): recovered without it
                        qos = []
                    topics[ch.topic] = TopicInfo(ch.topic, ch.schema_name, qos if isinstance(qos, list) else [],
                                                 ch.metadata.get("topic_type_hash", ""), ch.message_encoding)
                topics[ch.topic].count += int(n)
            n_file += len(block)
            tick(len(block))
            if len(block):
                lo, hi = int(block.log_time.min()), int(block.log_time.max())
                s_file = lo if s_file is None else min(s_file, lo)
                e_file = max(e_file, hi)
        infos.append({"path": path.name, "starting_time": _time(s_file or 0),
                      "duration": {"nanoseconds": max(0, e_file - (s_file or 0))}, "message_count": n_file})
        total += n_file
        if s_file is not None:
            start = s_file if start is None else min(start, s_file)
        end = max(end, e_file)
    write_metadata(folder, metadata_document(list(topics.values()), infos, start or 0, end, total))
    return "\n".join(report + [f"metadata.yaml rebuilt: {total} messages on {len(topics)} topics"])
