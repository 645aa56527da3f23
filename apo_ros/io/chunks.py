"""MCAP at the level of chunks, with numpy: what lets ``offline``, ``report``, ``play`` and
``recover`` stream a bag of any length in bounded memory at millions of messages per second.

Why not only a library (bench/results/readers.md: every message of the 10-minute bench bag, 3
million, read raw, each reader a process, side by side): this module 1.4 s in log-time order;
the ``mcap`` package (pure Python, the official reader) 30 s with its stream reader in file
order and 64 s with its seeking reader in log-time order; rosbags 17 s; the one Rust-backed MCAP
reader on PyPI, roboto-mcap-codec, 13 s (one channel at a time, into Arrow); each 9 to 47 times
longer (8 to 31 in a quieter run), and ``offline`` must stay within twice this module's read.
They build one Python object per message; here a chunk is read, bounded, decompressed and CRC-
checked once, and its message records are located from the chunk's MessageIndex records as
arrays: no per-message Python. A file without a chunk index is indexed by a walk over its
records (a Python loop per record: 4.7 s for the same 3 million messages crashed - no summary,
no footer - in 157 MB against 136 MB indexed), which no library does: mcap's seeking reader and
rosbags refuse such a file, mcap's stream reader gives file order only (36 s). The ``mcap``
package still parses the summary (schemas, channels, chunk, attachment and metadata indexes),
attachment and metadata records, and serialises every record that is not a message. The official
conformance suite (416 files, test/test_conformance.py) guards what is hand-written here, and a
damaged chunk costs exactly its own messages.

Reading: ``ChunkReader(paths).blocks()`` yields ``MessageBlock`` s - columns (channel, log time,
publish time, sequence, data offset and size into one byte buffer) - in log-time order (ties in
file order, as a stable sort of the file order gives) across every file, holding only the pieces
(chunks, runs of top-level messages) that overlap in time. Writing: ``ChunkWriter`` takes
columns too and writes chunked, indexed files (message indexes, chunk indexes, statistics,
summary offsets) that rosbags and the ``mcap`` reader read.

Limits (documented in docs/formats.md): a chunk may declare at most ``MAX_CHUNK_BYTES``
uncompressed and at most ``MAX_RATIO`` times its compressed size (plus 1 MiB); a summary at most
``MAX_SUMMARY_BYTES``; anything beyond is damage, reported, and skipped.
"""
from __future__ import annotations

import errno
import io
import mmap
import os
import queue
import struct
import sys
import threading
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator, Sequence

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

MAGIC = b"\x89MCAP0\r\n"
OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK, OP_MESSAGE_INDEX = 1, 2, 3, 4, 5, 6, 7
OP_CHUNK_INDEX, OP_ATTACHMENT, OP_ATTACHMENT_INDEX, OP_STATISTICS, OP_METADATA, OP_METADATA_INDEX = 8, 9, 10, 11, 12, 13
OP_SUMMARY_OFFSET, OP_DATA_END = 14, 15
MAX_CHUNK_BYTES = 64 << 20  # uncompressed, per chunk
MAX_RATIO = 100  # uncompressed <= MAX_RATIO * compressed + 1 MiB
MAX_SUMMARY_BYTES = 64 << 20
MAX_RECORD_BYTES = MAX_CHUNK_BYTES + (1 << 20)  # a top-level record (a chunk stored uncompressed, with its header)
RUN_BYTES = 1 << 20  # a file's top-level messages are read in runs of about this many bytes (as a chunk)
WINDOW = 4 << 20  # a file without a chunk index is walked this many bytes at a time
MESSAGE_HEADER = 31  # opcode 1, length 8, channel 2, sequence 4, log time 8, publish time 8
_REC = struct.Struct("<BQ")
_MSG_HEAD = np.dtype([("op", "u1"), ("len", "<u8"), ("channel", "<u2"), ("seq", "<u4"), ("log", "<u8"),
                      ("pub", "<u8")])
assert _MSG_HEAD.itemsize == MESSAGE_HEADER


class ChunkDamage(Exception):
    """One chunk (or record) that cannot be used; the reader reports it and goes on."""


@dataclass
class ChannelInfo:
    """A channel of one file, with its schema (name and encoding; data as bytes)."""
    file: int
    id: int
    topic: str
    message_encoding: str
    metadata: dict
    schema_name: str
    schema_encoding: str
    schema_data: bytes
    schema_id: int = 0  # 0: a channel without a schema


@dataclass
class MessageBlock:
    """Messages as columns, in log-time order (ties in file order).

    ``channel`` indexes ``ChunkReader.channels``; ``start``/``size`` locate each message's data
    (the serialised message, CDR) in ``buf``; ``record`` is the start of its whole message
    record (header + data) in ``buf``.
    """
    channel: np.ndarray  # (K,) int
    log_time: np.ndarray  # (K,) int64 [ns]
    publish_time: np.ndarray  # (K,) int64 [ns]
    sequence: np.ndarray  # (K,) uint32
    start: np.ndarray  # (K,) int64
    size: np.ndarray  # (K,) int64
    buf: np.ndarray  # uint8
    chunk: np.ndarray  # (K,) int64: the serial number of the chunk it came from (-1: not from an indexed chunk)

    def __len__(self) -> int:
        return len(self.channel)

    def data(self, i: int) -> bytes:
        s = int(self.start[i])
        return self.buf[s:s + int(self.size[i])].tobytes()

    def take(self, rows: np.ndarray) -> "MessageBlock":
        return MessageBlock(self.channel[rows], self.log_time[rows], self.publish_time[rows], self.sequence[rows],
                            self.start[rows], self.size[rows], self.buf, self.chunk[rows])

    def rows_equal_size(self, rows: np.ndarray) -> np.ndarray | None:
        """The data of ``rows`` as an (R, L) uint8 array when all have one size L, else None."""
        if not len(rows):
            return np.zeros((0, 0), np.uint8)
        sizes = self.size[rows]
        L = int(sizes[0])
        if np.any(sizes != L):
            return None
        if L == 0 or len(self.buf) < L:
            return np.zeros((len(rows), L), np.uint8)
        return byte_rows(self.buf, self.start[rows], L)


def byte_rows(buf: np.ndarray, starts: np.ndarray, L: int) -> np.ndarray:
    """``buf[s:s + L]`` for every s of ``starts`` as one (R, L) uint8 array: each run taken as
    one L-byte item of an overlapping view (no (R, L) index array; 1.6x faster than rows of a
    sliding_window_view for the short runs of a message, measured 0.96 ms against 1.58 ms
    for 20 935 x 68 bytes)."""
    if not L or not len(starts):
        return np.zeros((len(starts), L), np.uint8)
    items = np.ndarray(shape=(buf.size - L + 1,), dtype=np.dtype((np.void, L)), buffer=buf, strides=(1,))
    return items[starts].view(np.uint8).reshape(len(starts), L)


def _empty_block() -> MessageBlock:
    z = np.zeros(0, np.int64)
    return MessageBlock(z, z, z, np.zeros(0, np.uint32), z, z, np.zeros(0, np.uint8), z)


def concat_blocks(blocks: Sequence[MessageBlock]) -> MessageBlock:
    """One block from several (their buffers concatenated), in the given order."""
    blocks = [b for b in blocks if len(b)]
    if not blocks:
        return _empty_block()
    if len(blocks) == 1:
        return blocks[0]
    shift = np.cumsum([0] + [b.buf.size for b in blocks[:-1]])
    return MessageBlock(np.concatenate([b.channel for b in blocks]), np.concatenate([b.log_time for b in blocks]),
                        np.concatenate([b.publish_time for b in blocks]), np.concatenate([b.sequence for b in blocks]),
                        np.concatenate([b.start + s for b, s in zip(blocks, shift)]),
                        np.concatenate([b.size for b in blocks]), np.concatenate([b.buf for b in blocks]),
                        np.concatenate([b.chunk for b in blocks]))


# ----------------------------------------------------------------------------------------------
# reading


def _decompress(compression: str, data: bytes | memoryview, size: int) -> bytes:
    if compression == "":
        return bytes(data)
    if compression == "zstd":
        import zstandard

        return zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
    if compression == "lz4":
        import lz4.frame

        d = lz4.frame.LZ4FrameDecompressor()
        out = d.decompress(bytes(data), max_length=size)
        if not d.eof and len(out) >= size:
            raise ChunkDamage(f"lz4 data longer than the declared {size} bytes")
        return out
    raise ChunkDamage(f"unknown compression {compression!r}")


def check_chunk_size(uncompressed: int, compressed: int) -> None:
    """The declared sizes of a chunk against the limits (before anything is decompressed)."""
    if uncompressed > MAX_CHUNK_BYTES:
        raise ChunkDamage(f"declares {uncompressed} bytes uncompressed (limit {MAX_CHUNK_BYTES})")
    if uncompressed > MAX_RATIO * compressed + (1 << 20):
        raise ChunkDamage(f"declares {uncompressed} bytes from {compressed} compressed (more than "
                          f"{MAX_RATIO}:1; a decompression bomb?)")


def parse_chunk(body: bytes | memoryview) -> tuple[bytes, int, int]:
    """A Chunk record's body -> (the decompressed records, message_start_time, message_end_time);
    sizes bounded, CRC checked. Raises ChunkDamage."""
    mv = memoryview(body)
    if len(mv) < 40:
        raise ChunkDamage("chunk record too short")
    start, end, usize, ucrc, clen = struct.unpack_from("<QQQII", mv, 0)
    if 32 + clen + 8 > len(mv):
        raise ChunkDamage("chunk compression field runs past the record")
    comp = bytes(mv[32:32 + clen]).decode("utf-8", "replace")
    (rlen,) = struct.unpack_from("<Q", mv, 32 + clen)
    if 40 + clen + rlen > len(mv):
        raise ChunkDamage(f"chunk records declare {rlen} bytes, the record holds {len(mv) - 40 - clen}")
    data = mv[40 + clen:40 + clen + rlen]  # what follows is padding (later fields): ignored
    check_chunk_size(usize, rlen)
    try:
        buf = _decompress(comp, data, usize)
    except ChunkDamage:
        raise
    except Exception as exc:  # zstd/lz4 errors on scribbled data
        raise ChunkDamage(f"{comp} data does not decompress ({type(exc).__name__}: {str(exc)[:80]})") from None
    if len(buf) != usize:
        raise ChunkDamage(f"decompressed to {len(buf)} bytes, declared {usize}")
    if ucrc and zlib.crc32(buf) != ucrc:
        raise ChunkDamage("CRC of the decompressed chunk does not match")
    return buf, start, end


def walk_messages(buf: bytes, limit: int | None = None) -> tuple[np.ndarray, list[tuple[int, bytes]]]:
    """Offsets of the Message records in a run of records (a chunk's content), and the other
    records (opcode, body) met on the way (Schema/Channel records inside unchunked files).
    Raises ChunkDamage on a record that runs past the end."""
    offs = []
    other = []
    pos, n = 0, len(buf)
    unpack = _REC.unpack_from
    while pos < n:
        if pos + 9 > n:
            raise ChunkDamage(f"a record header is cut at byte {pos}")
        op, ln = unpack(buf, pos)
        end = pos + 9 + ln
        if end > n or (limit is not None and ln > limit):
            raise ChunkDamage(f"a record at byte {pos} declares {ln} bytes, past the end")
        if op == OP_MESSAGE:
            offs.append(pos)
        elif op in (OP_SCHEMA, OP_CHANNEL):
            other.append((op, bytes(buf[pos + 9:end])))
        pos = end
    return np.array(offs, dtype=np.int64), other


def _message_columns(buf: np.ndarray, offs: np.ndarray):
    """Header fields of the message records at ``offs`` (vectorised), validated."""
    if not len(offs):
        z = np.zeros(0, np.int64)
        return z, z, z, np.zeros(0, np.uint32), z
    if int(offs.max()) + MESSAGE_HEADER > buf.size or int(offs.min()) < 0:
        raise ChunkDamage("a message index points past the chunk")
    head = sliding_window_view(buf, MESSAGE_HEADER)[offs].view(_MSG_HEAD).ravel()
    length = head["len"].astype(np.int64)
    if np.any(head["op"] != OP_MESSAGE) or np.any(length < MESSAGE_HEADER - 9) or \
            np.any(offs + 9 + length > buf.size):
        raise ChunkDamage("a message index points at something that is not a message record")
    return (head["channel"].astype(np.int64), head["log"].astype(np.int64), head["pub"].astype(np.int64),
            head["seq"].astype(np.uint32), length - (MESSAGE_HEADER - 9))


@dataclass
class _ChunkRef:
    """Where a file's messages are, one piece at a time: a Chunk record (from the summary's chunk
    index, or found by the scan of a file without one), or a run of top-level Message records
    (``run``: the records in [offset, offset + length), found by the scan)."""
    file: int
    offset: int  # of the chunk record (or the run's first record)
    length: int  # of the chunk record (or the run)
    index_offsets: dict  # channel id -> MessageIndex record offset
    index_length: int
    start: int  # earliest log time of its messages [ns]
    end: int  # latest
    count: int | None  # messages (None: unknown)
    compression: str = ""
    compressed_size: int = 0
    uncompressed_size: int = 0
    run: bool = False


@dataclass
class RawChunk:
    """A chunk as it is in its file (``ChunkWriter.copy_chunk`` writes it unchanged): its
    record and its MessageIndex records; ``counts`` messages per channel id."""
    serial: int
    file: int
    record: bytes
    index: bytes
    index_offsets: dict  # channel id -> offset of its MessageIndex record within ``index``
    counts: dict  # channel id -> messages
    start: int
    end: int
    compression: str
    compressed_size: int
    uncompressed_size: int


@dataclass
class AttachmentRef:
    """An Attachment record of file ``file`` (from the summary's attachment index or the scan);
    ``ChunkReader.attachment`` reads it."""
    file: int
    offset: int  # of the record
    length: int  # of the record
    name: str
    media_type: str
    log_time: int
    create_time: int
    data_size: int


@dataclass
class MetadataRef:
    """A Metadata record of file ``file``; ``ChunkReader.metadata_record`` reads it."""
    file: int
    offset: int
    length: int
    name: str


@dataclass
class _File:
    path: Path
    size: int
    chunks: list = field(default_factory=list)  # _ChunkRef, in file order
    data_end: int | None = None  # where the data section ends (the summary's start), if a footer says so
    footer: bool = False  # the file ends with a Footer record and the magic
    scanned: bool = False  # its data section was walked (no usable chunk index, or a summary that lacks channels)
    read: int = 0  # messages yielded from it so far


class _Window:
    """A file read ``WINDOW`` bytes at a time, for walking its records in order."""

    def __init__(self, fh, size: int):
        self.fh, self.size = fh, size
        self.buf, self.base = b"", 0

    def at(self, pos: int, n: int) -> tuple[bytes, int]:
        """(buffer, index of ``pos`` in it) holding at least ``n`` bytes from ``pos`` (fewer only at the end)."""
        i = pos - self.base
        if i < 0 or i + n > len(self.buf):
            self.fh.seek(pos)
            self.buf, self.base, i = self.fh.read(max(WINDOW, n)), pos, 0
        return self.buf, i

    def read(self, pos: int, n: int) -> bytes:
        buf, i = self.at(pos, n)
        return bytes(buf[i:i + n])


class ChunkReader:
    """Streams the messages of one or more MCAP files (a bag's files) in log-time order.

    Parameters
    ----------
    paths : sequence of path
        The files, in the bag's order.
    topics : iterable of str, optional
        Only these topics (the others are skipped without being copied out).
    scan : bool
        Walk every file's data section even where its summary indexes it (``recover``: every
        attachment and metadata record, indexed or not).

    Any valid MCAP file is read whole (the official conformance suite guards it, test/
    test_conformance.py): with a chunk index its chunks are read where the index says; a file
    without one (unchunked, chunks not indexed, no summary, cut short) is walked once first, its
    records' headers only (``_scan``), which indexes it as a chunked file is: its chunks and its
    runs of top-level messages (``RUN_BYTES`` each) with their log-time ranges. Schemas and
    channels that the summary does not repeat are found the same way (the walk stops when every
    channel the chunk index names is known). Every file's pieces are then merged by log time in
    one pass (``blocks``).

    After (or during) ``blocks()``: ``damage`` lists what could not be read (file, where, why)
    and ``lost`` counts the messages known to be lost with it (a damaged chunk's message count
    comes from its message index); ``unsorted`` says whether the pieces of a file were out of
    log-time order in it (they were read in log-time order). A file without a chunk index is not
    damage; a file without a footer (cut short) is.
    """

    def __init__(self, paths: Sequence[str | Path], topics=None, scan: bool = False):
        self.files = [_File(Path(p), Path(p).stat().st_size) for p in paths]
        self.want = set(topics) if topics is not None else None
        self.channels: list[ChannelInfo] = []
        self._channel_key: dict[tuple[int, int], int] = {}
        self._schemas: dict[tuple[int, int], tuple[str, str, bytes]] = {}
        self.attachments: list[AttachmentRef] = []
        self.metadata: list[MetadataRef] = []
        self.damage: list[str] = []
        self.lost = 0
        self.lost_unknown = False  # a damaged chunk whose message count is not known
        self.unsorted = False
        self.read = 0  # messages yielded so far
        for k, f in enumerate(self.files):
            with open(f.path, "rb") as fh:
                self._open(k, f, fh, scan)
        for ch in self.channels:  # schemas found after their channels (not repeated in the summary)
            if ch.schema_id and not ch.schema_name and not ch.schema_encoding:
                ch.schema_name, ch.schema_encoding, ch.schema_data = \
                    self._schemas.get((ch.file, ch.schema_id), ("", "", b""))

    # -- channels -------------------------------------------------------------------------------
    def _add_schema(self, k: int, body: bytes) -> None:
        sid, = struct.unpack_from("<H", body, 0)
        pos = 2
        name, pos = _string(body, pos)
        enc, pos = _string(body, pos)
        (n,) = struct.unpack_from("<I", body, pos)
        if pos + 4 + n > len(body):
            raise ChunkDamage("schema data runs past the record")
        if sid:  # 0 is no schema
            self._schemas.setdefault((k, sid), (name, enc, bytes(body[pos + 4:pos + 4 + n])))

    def _add_channel(self, k: int, body: bytes) -> None:
        cid, sid = struct.unpack_from("<HH", body, 0)
        pos = 4
        topic, pos = _string(body, pos)
        enc, pos = _string(body, pos)
        (mlen,) = struct.unpack_from("<I", body, pos)
        pos += 4
        meta = {}
        end = pos + mlen
        if end > len(body):
            raise ChunkDamage("channel metadata runs past the record")
        while pos < end:
            key, pos = _string(body, pos)
            val, pos = _string(body, pos)
            meta[key] = val
        self._register(k, cid, sid, topic, enc, meta)

    def _register(self, k, cid, sid, topic, enc, meta) -> None:
        if (k, cid) in self._channel_key:
            return
        sname, senc, sdata = self._schemas.get((k, sid), ("", "", b""))
        self._channel_key[(k, cid)] = len(self.channels)
        self.channels.append(ChannelInfo(k, cid, topic, enc, meta, sname, senc, sdata, sid))

    def channel_of(self, file: int, cid: int) -> int | None:
        return self._channel_key.get((file, cid))

    def topic_ids(self, topic: str) -> list[int]:
        return [i for i, c in enumerate(self.channels) if c.topic == topic]

    def schemas(self, file: int) -> dict[int, tuple[str, str, bytes]]:
        """The schemas of file ``file`` found so far: id -> (name, encoding, data)."""
        return {sid: s for (k, sid), s in self._schemas.items() if k == file}

    def _unresolved(self, k: int, ids=None) -> bool:
        """Whether a channel of file ``k`` (of ``ids``, or any) is unknown or lacks its schema."""
        if ids is not None and any((k, c) not in self._channel_key for c in ids):
            return True
        return any(ch.file == k and ch.schema_id and (k, ch.schema_id) not in self._schemas
                   and (ids is None or ch.id in ids) for ch in self.channels)

    # -- opening: the summary, or a scan of the data section --------------------------------------
    def _open(self, k: int, f: _File, fh, scan: bool) -> None:
        index = self._open_summary(k, f, fh)
        if index is None or scan:
            self._scan(k, f, fh)
            return
        chunks, stats = index
        for ci in chunks:
            f.chunks.append(_ChunkRef(k, ci.chunk_start_offset, ci.chunk_length, dict(ci.message_index_offsets),
                                      ci.message_index_length, ci.message_start_time, ci.message_end_time, None,
                                      ci.compression, ci.compressed_size, ci.uncompressed_size))
        f.chunks.sort(key=lambda c: c.offset)
        ids = set()
        for c in f.chunks:
            ids.update(c.index_offsets)
        no_index = any(not c.index_offsets and c.uncompressed_size for c in f.chunks)  # channels unknown
        n_ch = sum(1 for kk, _ in self._channel_key if kk == k)
        n_sc = sum(1 for kk, _ in self._schemas if kk == k)
        short = stats is not None and (stats.channel_count > n_ch or stats.schema_count > n_sc)
        blind = no_index and stats is None  # chunks whose channels nothing names: all of them walked
        if blind or short or self._unresolved(k, ids):
            # channels or schemas only in the data section (not repeated in the summary): found there
            self._scan(k, f, fh, until_known=None if (blind or short) else ids)

    def _open_summary(self, k: int, f: _File, fh):
        """(chunk indexes, statistics) from the summary, with its schemas, channels, attachment
        and metadata indexes; None when there is no chunk index to read the file by (no summary,
        none in it, or no footer: the file is scanned then). A summary that fails its CRC or
        does not parse is damage."""
        from mcap.records import AttachmentIndex, Channel, ChunkIndex, MetadataIndex, Schema, Statistics
        from mcap.stream_reader import StreamReader

        tail_len = 29 + len(MAGIC)
        if f.size < len(MAGIC) + tail_len:
            return None
        fh.seek(f.size - tail_len)
        tail = fh.read(tail_len)
        op, ln = _REC.unpack_from(tail, 0)
        if tail[-len(MAGIC):] != MAGIC or op != OP_FOOTER or ln != 20:
            return None  # no footer: cut short (the scan says so)
        summary_start, _, crc = struct.unpack_from("<QQI", tail, 9)
        footer_at = f.size - tail_len
        if summary_start == 0:  # no summary: valid
            f.footer, f.data_end = True, footer_at
            return None
        where = f"{f.path.name}: summary at byte {summary_start}"
        if not len(MAGIC) <= summary_start <= footer_at:
            self.damage.append(f"{where}: outside the file; read without it")
            return None
        f.footer, f.data_end = True, summary_start
        size = footer_at - summary_start
        if size > MAX_SUMMARY_BYTES:
            self.damage.append(f"{where}: {size} bytes (limit {MAX_SUMMARY_BYTES}); read without it")
            return None
        fh.seek(summary_start)
        data = fh.read(size)
        if crc and zlib.crc32(tail[:1 + 8 + 8 + 8], zlib.crc32(data)) != crc:
            self.damage.append(f"{where}: its CRC does not match; read without it")
            return None
        chunks, stats, recs = [], None, []
        try:
            for rec in _summary_records(StreamReader(io.BytesIO(data), skip_magic=True,
                                                     record_size_limit=MAX_SUMMARY_BYTES)):
                recs.append(rec)
        except Exception as exc:  # noqa: BLE001 - a summary that does not parse: damage, the file is scanned
            self.damage.append(f"{where}: does not parse ({type(exc).__name__}); read without it")
            return None
        for rec in recs:
            if isinstance(rec, Schema):
                if rec.id:
                    self._schemas.setdefault((k, rec.id), (rec.name, rec.encoding, bytes(rec.data)))
            elif isinstance(rec, Channel):
                self._register(k, rec.id, rec.schema_id, rec.topic, rec.message_encoding, dict(rec.metadata))
            elif isinstance(rec, ChunkIndex):
                chunks.append(rec)
            elif isinstance(rec, Statistics):
                stats = rec
            elif isinstance(rec, AttachmentIndex):
                self.attachments.append(AttachmentRef(k, rec.offset, rec.length, rec.name, rec.media_type,
                                                      rec.log_time, rec.create_time, rec.data_size))
            elif isinstance(rec, MetadataIndex):
                self.metadata.append(MetadataRef(k, rec.offset, rec.length, rec.name))
        if not chunks and not (stats is not None and stats.message_count == 0 and stats.attachment_count
                               == len([a for a in self.attachments if a.file == k]) and stats.metadata_count
                               == len([m for m in self.metadata if m.file == k])):
            return None  # no chunk index: the data section is scanned (unless the statistics say it is empty)
        return chunks, stats

    def _scan(self, k: int, f: _File, fh, until_known: set | None = None) -> None:
        """Walk file ``k``'s data section record by record (headers only; a window of ``WINDOW``
        bytes at a time), in file order: schemas and channels registered, its chunks (with the
        MessageIndex records after them) and its runs of top-level messages (with their log-time
        range) indexed in ``f.chunks``, attachments and metadata records listed. A chunk is
        decompressed here only when its channels are not known otherwise (no message index, or
        channels not seen yet). With ``until_known`` (channel ids): only schemas and channels are
        wanted (the summary indexes the chunks), the walk stops once those are all known.
        Damage (a record past the end, garbage) is reported and the walk resynchronises on the
        next valid record; a file that ends before a footer is reported cut short."""
        name = f.path.name
        discover = until_known is not None
        fh.seek(0)
        head = fh.read(len(MAGIC))
        if head != MAGIC:
            if not discover:
                self.damage.append(f"{name}: cut short after 0 messages (empty)" if len(head) < len(MAGIC)
                                   and MAGIC.startswith(head) else f"{name}: not an MCAP file (bad magic)")
            return
        if not discover:  # the scan lists them all, indexed or not
            self.attachments = [a for a in self.attachments if a.file != k]
            self.metadata = [m for m in self.metadata if m.file != k]
        end = f.data_end if f.data_end is not None else f.size
        win = _Window(fh, f.size)
        unpack, unpack_log = _REC.unpack_from, struct.Struct("<Q").unpack_from
        refs: list[_ChunkRef] = []
        found = 0  # messages found (where counts are known)
        finished = False  # a DataEnd record, or the data section's end as the footer gives it
        run_at = run_end = -1  # the run of top-level messages being gathered: [run_at, run_end)
        run_lo = run_hi = run_n = 0
        chunk: _ChunkRef | None = None  # the last chunk, gathering the MessageIndex records after it
        pos = len(MAGIC)
        buf, base = win.buf, win.base
        while True:
            if pos >= end:
                finished = f.data_end is not None and pos == end
                break
            i = pos - base
            if i < 0 or i + 23 > len(buf):
                buf, i = win.at(pos, 23)
                base = pos - i
                if len(buf) - i < 9:
                    if not discover:
                        self.damage.append(f"{name}: cut short at byte {pos} (a record header is cut)")
                    break
            op, ln = unpack(buf, i)
            nxt = pos + 9 + ln
            if op == OP_MESSAGE and nxt <= end and MESSAGE_HEADER - 9 <= ln <= MAX_RECORD_BYTES and i + 23 <= len(buf):
                if not discover:
                    (log,) = unpack_log(buf, i + 15)
                    if pos != run_end or pos - run_at >= RUN_BYTES:
                        if run_n:
                            refs.append(_ChunkRef(k, run_at, run_end - run_at, {}, 0, run_lo, run_hi, run_n, run=True))
                            found += run_n
                        run_at, run_lo, run_hi, run_n = pos, log, log, 0
                    run_n += 1
                    run_end = nxt
                    if log < run_lo:
                        run_lo = log
                    elif log > run_hi:
                        run_hi = log
                pos = nxt
                continue
            cut = None  # a record cut by the end of the file whose known fields may all be there
            if nxt > f.size and end == f.size and op in (OP_CHUNK, OP_SCHEMA, OP_CHANNEL, OP_ATTACHMENT, OP_METADATA) \
                    and (op != OP_CHUNK or _chunk_ref(k, pos, f.size - pos - 9,
                                                      win.read(pos + 9, min(f.size - pos - 9, 4096))) is not None):
                cut, ln, nxt = ln, f.size - pos - 9, f.size  # read as far as it goes, as the official reader does
            elif nxt > end or (ln > MAX_RECORD_BYTES and op == OP_CHUNK) or op == OP_MESSAGE:
                if chunk is not None:  # its message indexes may be cut: it is walked instead
                    chunk.index_offsets, chunk.index_length, chunk.count = {}, 0, None
                nxt2 = self._resync(k, fh, pos + 1, end)
                if not discover:
                    what = "cut short" if nxt > f.size and nxt2 is None else "damaged"
                    self.damage.append(f"{name}: {what} at byte {pos} (a record declares {ln} bytes)"
                                       + (f"; resumed at byte {nxt2}" if nxt2 is not None else ""))
                buf, base = win.buf, win.base
                if nxt2 is None:
                    break
                pos = nxt2
                continue
            if run_n and not discover:  # a record other than a message ends the run
                refs.append(_ChunkRef(k, run_at, run_end - run_at, {}, 0, run_lo, run_hi, run_n, run=True))
                found += run_n
            run_n, run_end = 0, -1
            if op != OP_MESSAGE_INDEX and chunk is not None:
                found += self._settle_chunk(k, f, chunk, win, discover)
                chunk = None
                if discover and not self._unresolved(k, until_known):
                    return
            if op == OP_CHUNK:
                chunk = _chunk_ref(k, pos, ln, win.read(pos + 9, min(ln, 4096)))
                if chunk is None:
                    if not discover and cut is None:
                        self.damage.append(f"{name}: chunk at byte {pos}: its header does not parse; skipped")
                else:
                    refs.append(chunk)
            elif op == OP_MESSAGE_INDEX:
                if chunk is not None and ln >= 6:
                    cid, nbytes = struct.unpack_from("<HI", win.read(pos + 9, 6))
                    if not chunk.index_offsets:
                        chunk.index_length = 0
                    chunk.index_offsets[cid] = pos
                    chunk.index_length = nxt - min(chunk.index_offsets.values())
                    chunk.count = (chunk.count or 0) + nbytes // 16
            elif op in (OP_SCHEMA, OP_CHANNEL):
                try:
                    (self._add_schema if op == OP_SCHEMA else self._add_channel)(k, win.read(pos + 9, ln))
                except (ChunkDamage, struct.error):
                    if not discover:
                        self.damage.append(f"{name}: unreadable {'schema' if op == OP_SCHEMA else 'channel'} record "
                                           f"at byte {pos}")
                if discover and not self._unresolved(k, until_known):
                    return
            elif op == OP_ATTACHMENT and not discover:
                a = _attachment_ref(k, pos, ln, win.read(pos + 9, min(ln, 1 << 20)))
                if a is None:
                    self.damage.append(f"{name}: unreadable attachment record at byte {pos}")
                else:
                    self.attachments.append(a)
            elif op == OP_METADATA and not discover:
                try:
                    mname, _ = _string(win.read(pos + 9, min(ln, 1 << 20)), 0)
                    self.metadata.append(MetadataRef(k, pos, 9 + ln, mname))
                except (ChunkDamage, struct.error):
                    self.damage.append(f"{name}: unreadable metadata record at byte {pos}")
            elif op == OP_DATA_END or op == OP_FOOTER:
                finished = True
                if op == OP_FOOTER and nxt + len(MAGIC) == f.size and win.read(nxt, len(MAGIC)) == MAGIC:
                    f.footer = True  # a footer with more fields than this reader knows (padding)
                break
            pos = nxt
            if cut is not None:
                if not discover:
                    self.damage.append(f"{name}: cut short at byte {pos - 9 - ln} (a record declares {cut} bytes)")
                break
        if chunk is not None:
            found += self._settle_chunk(k, f, chunk, win, discover)
        if discover:
            return
        if run_n:
            refs.append(_ChunkRef(k, run_at, run_end - run_at, {}, 0, run_lo, run_hi, run_n, run=True))
            found += run_n
        f.chunks, f.scanned = refs, True
        if not finished or not f.footer:
            self.damage.append(f"{name}: cut short after {found} messages (no footer)")

    def _settle_chunk(self, k: int, f: _File, c: _ChunkRef, win: _Window, discover: bool) -> int:
        """A chunk found by the scan, its MessageIndex records gathered: decompressed and walked
        when its channels are not all known (schemas and channels registered from it); its
        message count (0 where unknown)."""
        if c.index_offsets and not self._unresolved(k, c.index_offsets):
            return c.count or 0
        try:
            buf, _, _ = parse_chunk(win.read(c.offset + 9, c.length - 9))
            offs, other = walk_messages(buf)
            for op, body in other:
                (self._add_schema if op == OP_SCHEMA else self._add_channel)(k, body)
        except (ChunkDamage, struct.error):
            return c.count or 0  # reported when the chunk is read
        if not c.index_offsets:
            c.count = len(offs)
        return len(offs)

    def attachment(self, ref: AttachmentRef):
        """The Attachment record at ``ref`` (``mcap.records.Attachment``), CRC checked; raises
        ChunkDamage."""
        from mcap.data_stream import ReadDataStream
        from mcap.records import Attachment

        body = self._record_body(ref.file, ref.offset, ref.length, 9)
        try:
            rec = Attachment.read(ReadDataStream(io.BytesIO(body)))
            used = 8 + 8 + 4 + len(rec.name.encode()) + 4 + len(rec.media_type.encode()) + 8 + len(rec.data)
            (crc,) = struct.unpack_from("<I", body, used)  # then padding, if any (later fields)
        except Exception as exc:  # noqa: BLE001 - a record that does not parse is damage
            raise ChunkDamage(f"attachment does not parse ({type(exc).__name__})") from None
        if crc and zlib.crc32(body[:used]) != crc:
            raise ChunkDamage("attachment CRC does not match")
        return rec

    def metadata_record(self, ref: MetadataRef):
        """The Metadata record at ``ref`` (``mcap.records.Metadata``); raises ChunkDamage."""
        from mcap.data_stream import ReadDataStream
        from mcap.records import Metadata

        body = self._record_body(ref.file, ref.offset, ref.length, 12)
        try:
            return Metadata.read(ReadDataStream(io.BytesIO(body)))
        except Exception as exc:  # noqa: BLE001
            raise ChunkDamage(f"metadata record does not parse ({type(exc).__name__})") from None

    def _record_body(self, k: int, offset: int, length: int, opcode: int) -> bytes:
        f = self.files[k]
        if offset < 0 or length < 9 or offset + length > f.size or length > MAX_RECORD_BYTES:
            raise ChunkDamage("the record is outside the file")
        with open(f.path, "rb") as fh:
            fh.seek(offset)
            raw = fh.read(length)
        op, ln = _REC.unpack_from(raw, 0)
        if op != opcode or (ln != length - 9 and not (ln > length - 9 and offset + length == f.size)):  # or cut short
            raise ChunkDamage(f"not the record the index names (opcode {op})")
        return raw[9:]

    # -- blocks ---------------------------------------------------------------------------------
    def blocks(self, max_messages: int = 200_000, start_ns: int | None = None,
               on_chunk=None, log_time_order: bool = True) -> Iterator[MessageBlock]:
        """The messages of every file in log-time order (ties in file order: the bag's files in
        turn), a block at a time (about ``max_messages`` each; a block never splits equal log
        times). Every file's pieces (chunks; runs of top-level messages) are taken in order of
        their earliest log time; a message is passed on once no piece still to be read can hold
        an earlier one (its log time is below the next piece's start): exact, whatever the file
        order, holding only the messages of pieces that overlap in time. ``start_ns``: only
        messages logged at or after it (pieces that end before it are not read).
        ``on_chunk(RawChunk)`` sees each indexed chunk as read. ``log_time_order`` False: the
        messages in file order (a streamed read: file by file, piece by piece)."""
        refs = [c for f in self.files for c in f.chunks if start_ns is None or c.end >= start_ns]
        rank = {id(c): r for r, c in enumerate(refs)}  # file order (files in turn, each's pieces in order)
        for f in self.files:
            starts = [c.start for c in f.chunks if c.count != 0]
            if any(b < a for a, b in zip(starts, starts[1:])):
                self.unsorted = True  # pieces out of log order in the file: read in log order here
        if not log_time_order:
            for serial, c in enumerate(refs):
                blk = self._load(c, serial, on_chunk)
                if blk is not None and start_ns is not None:
                    blk = blk.take(np.flatnonzero(blk.log_time >= start_ns))
                if blk is not None and len(blk):
                    self.read += len(blk)
                    yield blk
            return
        sources = sorted(refs, key=lambda c: (c.start, rank[id(c)]))
        pending: list[tuple[np.ndarray, MessageBlock]] = []  # (file-order key of each message, block) not emitted
        out: list[MessageBlock] = []
        out_n = 0

        def emit(before: int | None):
            """Everything pending with log time < before (all if None), sorted by log time, ties
            in file order."""
            nonlocal pending
            if not pending:
                return None
            keys = np.concatenate([k for k, _ in pending]) if len(pending) > 1 else pending[0][0]
            whole = concat_blocks([b for _, b in pending])
            if len(keys) > 1 and np.any(keys[1:] < keys[:-1]):  # into file order first
                o = np.argsort(keys, kind="stable")
                whole, keys = whole.take(o), keys[o]
            order = np.argsort(whole.log_time, kind="stable")
            if before is not None:
                cut = int(np.searchsorted(whole.log_time[order], before, side="left"))
                now, later = order[:cut], order[cut:]
            else:
                now, later = order, order[:0]
            if len(later):
                later = np.sort(later)  # file order kept
                pending = [(keys[later], _compact(whole.take(later)))]
            else:
                pending = []
            return whole.take(now) if len(now) else None

        for serial, c in enumerate(sources):
            blk = self._load(c, serial, on_chunk)
            if blk is not None and start_ns is not None:
                blk = blk.take(np.flatnonzero(blk.log_time >= start_ns))
            if blk is not None and len(blk):
                lo = int(blk.log_time.min())
                if lo < c.start:  # a lying chunk index or chunk header: said, read as well as it goes
                    f = self.files[c.file]
                    self.damage.append(f"{f.path.name}: {'run' if c.run else 'chunk'} at byte {c.offset} declares "
                                       f"its messages from {c.start} ns, holds one at {lo} ns: log-time order not "
                                       "guaranteed around it")
                ready = emit(c.start)
                if ready is not None:
                    out.append(ready)
                    out_n += len(ready)
                pending.append((rank[id(c)] * _INNER + np.arange(len(blk)), blk))
                self.files[c.file].read += len(blk)
                if out_n >= max_messages:
                    merged = concat_blocks(out)
                    self.read += len(merged)
                    yield _compact(merged)
                    out, out_n = [], 0
        ready = emit(None)
        if ready is not None:
            out.append(ready)
        if out:
            merged = concat_blocks(out)
            self.read += len(merged)
            yield _compact(merged)

    def _keep(self, channel: np.ndarray) -> np.ndarray:
        if self.want is None:
            return np.ones(len(channel), bool)
        keep = np.array([self.channels[c].topic in self.want for c in range(len(self.channels))] + [False])
        return keep[channel]

    def _load(self, c: _ChunkRef, serial: int = -1, on_chunk=None) -> MessageBlock | None:
        """The block of a piece, its messages in file order (None if it is damaged: reported)."""
        blk = self._load_run(c, serial) if c.run else self._load_chunk(c, serial, on_chunk)
        return _compact(blk) if blk is not None and self.want is not None else blk

    def _load_run(self, c: _ChunkRef, serial: int) -> MessageBlock | None:
        """A run of top-level message records (found by the scan)."""
        f = self.files[c.file]
        with open(f.path, "rb") as fh:
            fh.seek(c.offset)
            raw = fh.read(c.length)
        try:
            if len(raw) != c.length:
                raise ChunkDamage("the file is shorter than when it was opened")
            offs, _ = walk_messages(raw)
            arr = np.frombuffer(raw, np.uint8)
            cols = _message_columns(arr, offs)
        except ChunkDamage as exc:
            self.damage.append(f"{f.path.name}: messages at byte {c.offset}: {exc}; skipped ({c.count} messages lost)")
            self.lost += c.count or 0
            return None
        blk, _ = self._columns_block(c.file, arr, offs, cols, serial, f"{f.path.name}: messages at byte {c.offset}")
        return blk

    def _load_chunk(self, c: _ChunkRef, serial: int = -1, on_chunk=None) -> MessageBlock | None:
        f = self.files[c.file]
        where = f"{f.path.name}: chunk at byte {c.offset}"
        try:
            if c.offset < 0 or c.length < 9 or c.offset + c.length > f.size:
                raise ChunkDamage("the chunk index points outside the file")
            with open(f.path, "rb") as fh:
                fh.seek(c.offset)
                raw = fh.read(c.length)
                idx_raw = b""
                lo = 0
                if c.index_offsets:
                    lo = min(c.index_offsets.values())
                    hi = lo + c.index_length
                    if lo < c.offset + c.length or hi > f.size or c.index_length > MAX_CHUNK_BYTES:
                        raise ChunkDamage("the chunk index's message index range is outside the file")
                    fh.seek(lo)
                    idx_raw = fh.read(c.index_length)
            counts = c.count
            offsets_by_channel = None
            if idx_raw:
                try:
                    offsets_by_channel = _message_indexes(idx_raw, c.index_offsets, lo)
                    counts = sum(len(v) for v in offsets_by_channel.values())
                except ChunkDamage:
                    offsets_by_channel = None
            op, ln = _REC.unpack_from(raw, 0)
            if op != OP_CHUNK or (ln != c.length - 9 and not (ln > c.length - 9 and c.offset + c.length == f.size)):
                raise ChunkDamage(f"not a chunk record (opcode {op}, length {ln})")
            buf, _, _ = parse_chunk(memoryview(raw)[9:])
        except ChunkDamage as exc:
            self.damage.append(f"{where}: {exc}; skipped"
                               + (f" ({counts} messages lost)" if counts is not None else " (message count unknown)"))
            self.lost += counts or 0
            self.lost_unknown = self.lost_unknown or counts is None
            return None
        arr = np.frombuffer(buf, np.uint8)
        try:
            if offsets_by_channel is None:
                raise ChunkDamage("no usable message index")
            offs = np.sort(np.concatenate(list(offsets_by_channel.values()))) if offsets_by_channel else \
                np.zeros(0, np.int64)
            cols = _message_columns(arr, offs)
        except ChunkDamage:
            try:
                offs, _ = walk_messages(buf)
                cols = _message_columns(arr, offs)
            except ChunkDamage as exc:
                self.damage.append(f"{where}: {exc}; skipped")
                return None
        blk, n_unknown = self._columns_block(c.file, arr, offs, cols, serial, where)
        if on_chunk is not None and offsets_by_channel is not None and not n_unknown:
            on_chunk(RawChunk(serial, c.file, raw, idx_raw, {k: v - lo for k, v in c.index_offsets.items()},
                              {k: len(v) for k, v in offsets_by_channel.items()}, c.start, c.end,
                              c.compression, c.compressed_size, c.uncompressed_size))
        return blk

    def _columns_block(self, k: int, arr: np.ndarray, offs: np.ndarray, cols, serial: int, where: str):
        """The block of the message records at ``offs`` of file ``k`` (``cols``: their header
        columns): channels mapped to this reader's, messages of unknown channels counted as lost
        (returned too), only the wanted topics kept."""
        cid, log, pub, seq, size = cols
        ch = np.array([self._channel_key.get((k, int(i)), -1) for i in range(int(cid.max()) + 1)]
                      if len(cid) else [], dtype=np.int64)
        gid = ch[cid] if len(cid) else cid
        unknown = gid < 0
        n_unknown = int(unknown.sum())
        if n_unknown:
            self.damage.append(f"{where}: {n_unknown} messages of unknown channels; skipped")
            self.lost += n_unknown
        keep = ~unknown
        if self.want is not None:
            keep &= self._keep(np.where(unknown, len(self.channels), gid))
        return MessageBlock(gid[keep], log[keep], pub[keep], seq[keep], offs[keep] + MESSAGE_HEADER, size[keep], arr,
                            np.full(int(keep.sum()), serial, np.int64)), n_unknown

    def _resync(self, k: int, fh, start: int, size: int) -> int | None:
        """The next offset after ``start`` where a chunk record that parses (CRC and all), or a
        message record of a known channel followed by another record, begins; None if none."""
        window = 1 << 20
        pos = start
        while pos < size:
            fh.seek(pos)
            data = fh.read(window + 16)
            j = 0
            while True:
                cands = [x for x in (data.find(b"\x06", j), data.find(b"\x05", j)) if 0 <= x < min(window, len(data) - 11)]
                if not cands:
                    break
                j = min(cands)
                op, at = data[j], pos + j
                (ln,) = struct.unpack_from("<Q", data, j + 1)
                if ln <= MAX_RECORD_BYTES and at + 9 + ln <= size:
                    if op == OP_CHUNK:
                        fh.seek(at + 9)
                        try:
                            parse_chunk(fh.read(ln))
                            return at
                        except ChunkDamage:
                            pass
                    elif ln >= 22:
                        (cid,) = struct.unpack_from("<H", data, j + 9)
                        if (k, cid) in self._channel_key and _plausible_message(fh, at, ln, size):
                            return at
                j += 1
            pos += window
        return None


def _plausible_message(fh, at: int, ln: int, size: int) -> bool:
    """A message record at ``at`` whose end is followed by another record header (or the end)."""
    end = at + 9 + ln
    if end == size:
        return True
    fh.seek(end)
    nxt = fh.read(9)
    if len(nxt) < 9:
        return False
    op, ln2 = _REC.unpack(nxt)
    return op in (OP_MESSAGE, OP_CHUNK, OP_MESSAGE_INDEX, OP_SCHEMA, OP_CHANNEL, OP_DATA_END, OP_FOOTER) and \
        end + 9 + ln2 <= size


_INNER = 1 << 26  # a piece holds fewer messages than this (MAX_CHUNK_BYTES / the smallest message record)


def _chunk_ref(k: int, pos: int, ln: int, head: bytes) -> _ChunkRef | None:
    """A Chunk record at ``pos`` (``ln`` bytes after its opcode and length), from the first
    bytes of its body: its time range, sizes and compression; None if they do not parse."""
    try:
        start, end, usize, _, clen = struct.unpack_from("<QQQII", head, 0)
        comp = bytes(head[32:32 + clen]).decode("utf-8", "replace")
        (rlen,) = struct.unpack_from("<Q", head, 32 + clen)
    except struct.error:
        return None
    if 40 + clen + rlen > ln:
        return None
    return _ChunkRef(k, pos, 9 + ln, {}, 0, start, end, None, comp, rlen, usize)


def _attachment_ref(k: int, pos: int, ln: int, body: bytes) -> AttachmentRef | None:
    """An Attachment record at ``pos`` from the first bytes of its body; None if they do not parse."""
    try:
        log, create = struct.unpack_from("<QQ", body, 0)
        name, at = _string(body, 16)
        media, at = _string(body, at)
        (size,) = struct.unpack_from("<Q", body, at)
    except (struct.error, ChunkDamage):
        return None
    if at + 8 + size + 4 > ln:
        return None
    return AttachmentRef(k, pos, 9 + ln, name, media, log, create, size)


def _summary_records(reader):
    """The records of a summary section (the stream ends without a footer: EndOfFile there)."""
    from mcap.exceptions import EndOfFile

    try:
        yield from reader.records
    except EndOfFile:
        return


def _compact(b: MessageBlock) -> MessageBlock:
    """A block whose buffer holds only its own messages' records (so a kept remainder does not
    pin whole chunks in memory)."""
    if not len(b):
        return _empty_block()
    used = int((b.size + MESSAGE_HEADER).sum())
    if used * 2 >= b.buf.size:
        return b
    starts = b.start - MESSAGE_HEADER
    lens = b.size + MESSAGE_HEADER
    new_start = np.empty(len(b), np.int64)
    parts, at = [], 0
    for L in np.unique(lens).tolist():  # one row copy per record, grouped by length (a topic's are alike)
        rows = np.flatnonzero(lens == L)
        parts.append(sliding_window_view(b.buf, L)[starts[rows]].ravel())
        new_start[rows] = at + np.arange(len(rows), dtype=np.int64) * L
        at += len(rows) * L
    return MessageBlock(b.channel, b.log_time, b.publish_time, b.sequence, new_start + MESSAGE_HEADER, b.size,
                        np.concatenate(parts), b.chunk)


def _message_indexes(raw: bytes, offsets: dict, base: int) -> dict:
    """channel id -> message offsets in the chunk, from the MessageIndex records."""
    out = {}
    for cid, off in offsets.items():
        p = off - base
        if p < 0 or p + 15 > len(raw):
            raise ChunkDamage("message index outside its range")
        op, ln = _REC.unpack_from(raw, p)
        ch, nbytes = struct.unpack_from("<HI", raw, p + 9)
        if op != OP_MESSAGE_INDEX or ch != cid or nbytes % 16 or 15 + nbytes > 9 + ln or p + 15 + nbytes > len(raw):
            raise ChunkDamage("bad message index record")
        pairs = np.frombuffer(raw, dtype="<u8", count=nbytes // 8, offset=p + 15).reshape(-1, 2)
        out[cid] = pairs[:, 1].astype(np.int64)
    return out


def _string(body, pos: int) -> tuple[str, int]:
    (n,) = struct.unpack_from("<I", body, pos)
    if pos + 4 + n > len(body):
        raise ChunkDamage("string runs past the record")
    return bytes(body[pos + 4:pos + 4 + n]).decode("utf-8", "replace"), pos + 4 + n


# ----------------------------------------------------------------------------------------------
# writing


def message_records(channel: np.ndarray, sequence: np.ndarray, log_time: np.ndarray, publish_time: np.ndarray,
                    data: np.ndarray | None = None, src: np.ndarray | None = None, start: np.ndarray | None = None,
                    size: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Message records, vectorised: (the records as one uint8 array, the offset of each).
    The data is either ``data`` (K, L) uint8 (one size for all) or ranges of ``src``
    (``start``/``size``)."""
    K = len(channel)
    if data is not None:
        L = data.shape[1]
        lens = np.full(K, L, dtype=np.int64)
    else:
        lens = np.asarray(size, dtype=np.int64)
    rec_len = lens + MESSAGE_HEADER
    offs = np.cumsum(rec_len) - rec_len
    out = np.empty(int(rec_len.sum()), np.uint8)
    head = _message_heads(np.empty(K, _MSG_HEAD), rec_len, channel, sequence, log_time, publish_time)
    hb = head.view(np.uint8).reshape(K, MESSAGE_HEADER)
    if data is not None:
        rows = out.reshape(K, MESSAGE_HEADER + L) if K else out.reshape(0, MESSAGE_HEADER + L)
        rows[:, :MESSAGE_HEADER] = hb
        rows[:, MESSAGE_HEADER:] = data
    else:
        start = np.asarray(start, dtype=np.int64)
        for L in np.unique(lens).tolist():  # records of one length at a time, each a row copy
            rows = np.flatnonzero(lens == L)
            dst = sliding_window_view(out, MESSAGE_HEADER + L, writeable=True)
            body = sliding_window_view(src, L)[start[rows]] if L else np.zeros((len(rows), 0), np.uint8)
            dst[offs[rows]] = np.hstack([hb[rows], body])
    return out, offs


def _message_heads(head: np.ndarray, rec_len, channel, sequence, log_time, publish_time) -> np.ndarray:
    """Message record headers (``_MSG_HEAD`` items, in place) for records of ``rec_len`` bytes
    each (header included)."""
    head["op"] = OP_MESSAGE
    head["len"] = np.asarray(rec_len) - 9
    head["channel"] = channel
    head["seq"] = sequence
    head["log"] = log_time
    head["pub"] = publish_time
    return head


def interleaved_records(log_time: np.ndarray, parts) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Message records of K samples of several channels at once, interleaved sample by sample
    (row k: sample k's record on each channel in turn), built in one buffer: each part is
    (channel, sequence (K,), L, fill, template), ``fill(out, preset)`` writing the K messages'
    bytes into ``out``, a (K, L) uint8 view of the buffer (an encoder's ``encode_many(...,
    out=out, preset=preset)``), ``template`` the L bytes every message of the part shares (zeros
    where they differ), or None. When every part has one, every row starts as the same bytes
    (one copy: record headers and messages' constant parts) and ``fill`` is told so (preset
    True: only what varies is written). Log (= publish) times (K,) [ns]. Returns (the records
    as one uint8 array, the offset of each record, the channel of each), in file order."""
    K = len(log_time)
    widths = [MESSAGE_HEADER + int(L) for _, _, L, _, _ in parts]
    W = sum(widths)
    merged = np.empty((K, W), np.uint8)
    preset = all(p[4] is not None for p in parts)
    if preset and K:
        heads = np.zeros(len(parts), _MSG_HEAD)
        heads["op"] = OP_MESSAGE
        heads["len"] = np.array(widths) - 9
        heads["channel"] = [p[0] for p in parts]
        merged[:] = np.frombuffer(b"".join(h.tobytes() + p[4] for h, p in zip(heads, parts)), np.uint8)
    col = 0
    for (channel, sequence, L, fill, _), w in zip(parts, widths):
        head = merged[:, col:col + MESSAGE_HEADER].view(_MSG_HEAD)[:, 0]
        if preset:  # what varies: the header's sequence and times
            head["seq"] = sequence
            head["log"] = log_time
            head["pub"] = log_time
        else:
            _message_heads(head, w, channel, sequence, log_time, log_time)  # the header fields, in place
        fill(merged[:, col + MESSAGE_HEADER:col + w], preset)
        col += w
    offs = (np.arange(K, dtype=np.int64)[:, None] * W + (np.cumsum(widths) - widths)[None, :]).ravel()
    ch = np.tile(np.array([p[0] for p in parts], dtype=np.int64), K)
    return merged.reshape(-1), offs, ch


def _joined(pieces: list) -> tuple:
    """Pieces (records, offsets, channels, log times) as one (no copy for a single piece)."""
    if len(pieces) == 1:
        return pieces[0]
    shift = np.cumsum([0] + [p[0].size for p in pieces[:-1]])
    return (np.concatenate([p[0] for p in pieces]), np.concatenate([p[1] + s for p, s in zip(pieces, shift)]),
            np.concatenate([p[2] for p in pieces]), np.concatenate([p[3] for p in pieces]))


class ChunkWriter:
    """A chunked, indexed MCAP file written from columns (profile ros2). Schemas and channels
    are registered first (``add_schema``, ``add_channel``, with the ids the caller chooses or
    the next free ones); ``write_records`` adds messages as prebuilt records (``message_records``)
    and cuts them into chunks of about ``chunk_size`` bytes; ``close`` writes the summary. The
    file appears under its name only when complete (written to ``<name>.tmp``, then renamed).

    Parameters
    ----------
    path : path
    compression : {"none", "zstd", "lz4"}
    chunk_size : int
        [bytes] uncompressed chunk size.
    library : str
        The Header record's library field.
    writeback : int
        [bytes] ask the OS to start writing the file out every this many bytes (Linux:
        ``sync_file_range``, which does not wait), so that the ``fsync`` in ``close`` finds
        little left to do; 0: never. A file written past the page cache (``_UncachedFile``)
        is fdatasync'ed every ``SYNC_BYTES`` instead, in the writing thread: the disk's own
        write cache then holds little at ``close`` (measured, 2.5 GB: close's fsync 0.09 s
        with a sync every 128 MB, 2.5-3.1 s without; the same total time).

    The file itself is written by a thread of its own (``write`` calls, the chunks' CRCs and
    the write-back, all of which release the GIL), so that the caller's work overlaps with the
    writing (``_UncachedFile``: past the page cache where it can) and the checksums; at most
    ``BACKLOG_BYTES`` (plus one piece) wait for it, which rides out the disk's slower moments
    (16 pieces of about a chunk each were not enough: ``offline`` of the 60-minute bench bag
    waited 1.3-3.7 s for the disk; with 96 pieces, about 100 MB, not at all). An error of
    that thread (a full disk) is raised by the next call here that writes, or by ``close``.
    """

    BACKLOG_BYTES = 32 << 20
    SYNC_BYTES = 128 << 20  # written past the page cache: fdatasync this often (with ``writeback``)

    def __init__(self, path: str | Path, compression: str = "none", chunk_size: int = 1 << 20,
                 library: str = "apo_ros", writeback: int = 0):
        from mcap.records import Header, Statistics

        self.path = Path(path)
        self.tmp = self.path.with_name(self.path.name + ".tmp")
        self.compression = {"none": "", "zstd": "zstd", "lz4": "lz4"}[compression]
        self.chunk_size = chunk_size
        self._writeback = int(writeback) if _sync_file_range is not None else 0
        self._written_back = 0
        self.fh = _UncachedFile(self.tmp)
        self._q: queue.Queue = queue.Queue()  # bounded in bytes: _queued, _room
        self._queued = 0
        self._room = threading.Condition()
        self._failed: BaseException | None = None
        self._thread = threading.Thread(target=self._work, name="apo_ros-chunk-writer", daemon=True)
        self._thread.start()
        self.schemas: dict[int, object] = {}
        self.channels: dict[int, object] = {}
        self.chunk_indexes: list = []
        self.attachment_indexes: list = []
        self.metadata_indexes: list = []
        self.stats = Statistics(message_count=0, schema_count=0, channel_count=0, attachment_count=0,
                                metadata_count=0, chunk_count=0, message_start_time=0, message_end_time=0,
                                channel_message_counts={})
        self._first = True
        self._pos = 0
        self._write(MAGIC)
        self._write(_record(Header(profile="ros2", library=library)))
        self._parts: list[tuple] = []  # pending records: (records uint8, offsets, channel, log)
        self._pending_bytes = 0
        self._cctx = None
        if self.compression == "zstd":
            import zstandard

            self._cctx = zstandard.ZstdCompressor(level=1)

    def _write(self, b, chunk_head: tuple | None = None) -> None:
        """Hand ``b`` to the writing thread (after the header of a chunk whose records ``b``
        is, when ``chunk_head`` is (start, end, records), the CRC computed there)."""
        if self._failed is not None:
            raise self._failed
        with self._room:  # pieces are bytes or 1-D uint8 views: len is their size
            while self._queued > self.BACKLOG_BYTES and self._failed is None and self._thread.is_alive():
                self._room.wait(0.1)
            self._queued += len(b)
        self._q.put((b, chunk_head))
        self._pos += len(b) + (_chunk_head_size(self.compression) if chunk_head is not None else 0)

    def _work(self) -> None:
        """The writing thread: every piece in order; after a failure the rest are dropped."""
        pos = 0
        while True:
            job = self._q.get()
            if job is None:
                return
            b, chunk_head = job
            with self._room:
                self._queued -= len(b)
                self._room.notify()
            if self._failed is not None:
                continue
            try:
                if chunk_head is not None:
                    start, end, raw = chunk_head
                    head = _chunk_head(self.compression, start, end, raw, len(b))
                    self.fh.write(head)
                    pos += len(head)
                self.fh.write(b)
                pos += len(b)
                if not self._writeback:
                    continue
                if self.fh.direct:  # written past the page cache: the device's own cache, flushed now and then
                    if pos - self._written_back >= self.SYNC_BYTES:
                        os.fdatasync(self.fh.fileno())
                        self._written_back = pos
                elif pos - self._written_back >= self._writeback:
                    self.fh.flush()
                    _sync_file_range(self.fh.fileno(), self._written_back, pos - self._written_back)
                    self._written_back = pos
            except BaseException as exc:  # for the caller's thread
                self._failed = exc

    def _drain(self) -> None:
        """Wait until the writing thread has written everything handed to it, and stop it."""
        if self._thread.is_alive():
            self._q.put(None)
            self._thread.join()
        if self._failed is not None:
            raise self._failed

    def add_schema(self, name: str, encoding: str, data: bytes, sid: int | None = None) -> int:
        from mcap.records import Schema

        sid = sid if sid is not None else max(self.schemas, default=0) + 1
        s = Schema(id=sid, name=name, encoding=encoding, data=data)
        self.schemas[sid] = s
        self._write(_record(s))
        return sid

    def add_channel(self, topic: str, message_encoding: str, schema_id: int, metadata: dict,
                    cid: int | None = None) -> int:
        from mcap.records import Channel

        cid = cid if cid is not None else max(self.channels, default=-1) + 1
        if cid in self.channels:
            raise ValueError(f"channel id {cid} taken")
        c = Channel(id=cid, topic=topic, message_encoding=message_encoding, schema_id=schema_id,
                    metadata=dict(metadata))
        self.channels[cid] = c
        self._write(_record(c))
        return cid

    def add_attachment(self, name: str, media_type: str, log_time: int, create_time: int, data: bytes) -> None:
        """An Attachment record (outside the chunks, indexed in the summary)."""
        from mcap.records import Attachment, AttachmentIndex

        self._flush(final=True)  # the messages before it stay before it
        offset = self._pos
        rec = _record(Attachment(create_time=create_time, log_time=log_time, name=name, media_type=media_type,
                                 data=data))
        self._write(rec)
        self.attachment_indexes.append(AttachmentIndex(offset=offset, length=len(rec), log_time=log_time,
                                                       create_time=create_time, data_size=len(data), name=name,
                                                       media_type=media_type))

    def add_metadata(self, name: str, metadata: dict) -> None:
        """A Metadata record (outside the chunks, indexed in the summary)."""
        from mcap.records import Metadata, MetadataIndex

        self._flush(final=True)
        offset = self._pos
        rec = _record(Metadata(name=name, metadata=dict(metadata)))
        self._write(rec)
        self.metadata_indexes.append(MetadataIndex(offset=offset, length=len(rec), name=name))

    def write_records(self, records: np.ndarray, offsets: np.ndarray, channel: np.ndarray, log_time: np.ndarray,
                      sorted_by_log: bool = False) -> None:
        """Messages as records (``message_records``), in the order they should be in the file.
        They are buffered and cut into chunks; each chunk's messages are in log-time order when
        ``sorted_by_log``."""
        if not len(offsets):
            return
        self._parts.append((records, offsets, np.asarray(channel), np.asarray(log_time, dtype=np.int64)))
        self._pending_bytes += records.size
        if self._pending_bytes >= self.chunk_size:
            self._flush(final=False)

    def _flush(self, final: bool) -> None:
        """Cut the buffered records at message boundaries into chunks of about chunk_size bytes
        (a chunk ends before the first record that starts chunk_size or more bytes after its
        first one) and write them; unless ``final``, a last, partial chunk is kept for later
        (when a chunk was written before it). Records are copied only to join the pieces of
        a chunk that spans two ``write_records`` calls; the others are written from where they
        are."""
        if not self._parts:
            return
        parts, self._parts, self._pending_bytes = self._parts, [], 0
        held: list = []  # pieces (records, offsets, channels, log times) of the chunk being gathered
        held_bytes = 0
        written = 0
        for recs, offs, ch, log in parts:
            a, n = 0, len(offs)
            while a < n:
                base = int(offs[a]) - held_bytes  # where the chunk being gathered starts, in this part
                j = max(int(np.searchsorted(offs, base + self.chunk_size, side="left")), a if held else a + 1)
                lo = int(offs[a])
                hi = int(offs[j]) if j < n else recs.size
                held.append((recs[lo:hi], offs[a:j] - lo, ch[a:j], log[a:j]))
                held_bytes += hi - lo
                if j == n:
                    break
                self._chunk(*_joined(held))  # the next record starts a new chunk
                held, held_bytes, written = [], 0, written + 1
                a = j
        if held:
            if final or not written:
                self._chunk(*_joined(held))
            else:
                self._parts, self._pending_bytes = held, held_bytes

    def _chunk(self, recs: np.ndarray, offs: np.ndarray, ch: np.ndarray, log: np.ndarray) -> None:
        from mcap.records import ChunkIndex

        raw = memoryview(np.ascontiguousarray(recs))  # no copy: compressed, checksummed and written from here
        if self.compression == "zstd":
            data = self._cctx.compress(raw)
        elif self.compression == "lz4":
            import lz4.frame

            data = lz4.frame.compress(raw)
        else:
            data = raw
        start, end = int(log.min()), int(log.max())
        chunk_offset = self._pos
        self._write(data, chunk_head=(start, end, raw))  # the Chunk record, its records as they are
        rec_len = self._pos - chunk_offset
        index_start = self._pos
        index_offsets = {}
        pieces = []
        for c in np.flatnonzero(np.bincount(ch)).tolist():  # the chunk's channels, in id order (no sort)
            rows = np.flatnonzero(ch == c)
            pairs = np.empty((len(rows), 2), "<u8")
            pairs[:, 0] = log[rows]
            pairs[:, 1] = offs[rows]
            body = struct.pack("<HI", c, pairs.nbytes) + pairs.tobytes()
            index_offsets[c] = index_start + sum(len(p) for p in pieces)
            pieces.append(_REC.pack(OP_MESSAGE_INDEX, len(body)) + body)
            self.stats.channel_message_counts[c] = self.stats.channel_message_counts.get(c, 0) + len(rows)
        blob = b"".join(pieces)
        self._write(blob)
        self.chunk_indexes.append(ChunkIndex(message_start_time=start, message_end_time=end,
                                             chunk_start_offset=chunk_offset, chunk_length=rec_len,
                                             message_index_offsets=index_offsets, message_index_length=len(blob),
                                             compression=self.compression, compressed_size=len(data),
                                             uncompressed_size=len(raw)))
        st = self.stats
        if st.message_count == 0:
            st.message_start_time, st.message_end_time = start, end
        else:
            st.message_start_time = min(st.message_start_time, start)
            st.message_end_time = max(st.message_end_time, end)
        st.message_count += len(offs)
        st.chunk_count += 1

    def copy_chunk(self, raw: RawChunk) -> None:
        """A chunk of another file, written as it is (compressed bytes and message indexes): its
        channel ids must mean the same channels here."""
        from mcap.records import ChunkIndex

        self._flush(final=True)
        chunk_offset = self._pos
        self._write(raw.record)
        index_start = self._pos
        self._write(raw.index)
        self.chunk_indexes.append(ChunkIndex(
            message_start_time=raw.start, message_end_time=raw.end, chunk_start_offset=chunk_offset,
            chunk_length=len(raw.record), message_index_offsets={c: index_start + o for c, o in raw.index_offsets.items()},
            message_index_length=len(raw.index), compression=raw.compression, compressed_size=raw.compressed_size,
            uncompressed_size=raw.uncompressed_size))
        st = self.stats
        n = sum(raw.counts.values())
        if st.message_count == 0:
            st.message_start_time, st.message_end_time = raw.start, raw.end
        else:
            st.message_start_time = min(st.message_start_time, raw.start)
            st.message_end_time = max(st.message_end_time, raw.end)
        st.message_count += n
        st.chunk_count += 1
        for c, k in raw.counts.items():
            st.channel_message_counts[c] = st.channel_message_counts.get(c, 0) + k

    def close(self) -> None:
        """Write the last chunk and the summary; fsync; rename the file into place."""
        from mcap.records import DataEnd, Footer, SummaryOffset

        self._flush(final=True)
        self._write(_record(DataEnd(data_section_crc=0)))
        summary_start = self._pos
        groups = []
        st = self.stats
        st.schema_count, st.channel_count = len(self.schemas), len(self.channels)
        st.attachment_count, st.metadata_count = len(self.attachment_indexes), len(self.metadata_indexes)
        for opcode, recs in ((OP_SCHEMA, list(self.schemas.values())), (OP_CHANNEL, list(self.channels.values())),
                             (OP_STATISTICS, [st]), (OP_CHUNK_INDEX, self.chunk_indexes),
                             (OP_ATTACHMENT_INDEX, self.attachment_indexes), (OP_METADATA_INDEX, self.metadata_indexes)):
            if not recs:
                continue
            start = self._pos
            self._write(b"".join(_record(r) for r in recs))
            groups.append(SummaryOffset(group_opcode=opcode, group_start=start, group_length=self._pos - start))
        summary_offset_start = self._pos
        self._write(b"".join(_record(g) for g in groups))
        self._write(_record(Footer(summary_start=summary_start, summary_offset_start=summary_offset_start,
                                   summary_crc=0)))
        self._write(MAGIC)
        self._drain()
        self.fh.flush()
        os.fsync(self.fh.fileno())
        self.fh.close()
        os.replace(self.tmp, self.path)

    def abort(self) -> None:
        """Remove the unfinished file."""
        self._failed = self._failed or OSError("aborted")  # the pieces still waiting are dropped
        try:
            self._drain()
        except BaseException:  # noqa: BLE001 - whatever stopped it, the file goes
            pass
        try:
            self.fh.close()
        except OSError:  # e.g. its buffer cannot be written to a full disk: it goes anyway
            pass
        finally:
            self.tmp.unlink(missing_ok=True)


def _chunk_head_format(compression: str) -> str:
    """struct format of a Chunk record before its records: opcode, length, start and end time,
    uncompressed size and CRC, compression and records length."""
    return f"<BQQQQII{len(compression.encode())}sQ"


def _chunk_head_size(compression: str) -> int:
    """Bytes of a Chunk record before its records."""
    return struct.calcsize(_chunk_head_format(compression))


def _chunk_head(compression: str, start: int, end: int, raw, data_len: int) -> bytes:
    """Everything of a Chunk record before its records (``_chunk_head_format``)."""
    comp = compression.encode()
    length = _chunk_head_size(compression) - 9 + data_len  # the record's length after opcode and length
    return struct.pack(_chunk_head_format(compression), OP_CHUNK, length, start, end, len(raw), zlib.crc32(raw),
                       len(comp), comp, data_len)


class _UncachedFile:
    """The ChunkWriter's output, written past the OS page cache where the file system allows it
    (Linux ``O_DIRECT``). Measured here side by side, 2.5 GB in 1 MiB pieces then fsync:
    through the page cache 3.0-4.1 s of kernel CPU (copying into the cache and writing it
    back), with O_DIRECT 0.2 s plus 0.45 s of copying into the aligned buffer, the same wall
    time (the disk's) - CPU that ``offline`` needs for its own work on two cores. Bytes are
    gathered in a page-aligned buffer of ``BUFFER`` bytes written whole (O_DIRECT wants
    aligned addresses, offsets and lengths); the last, partial one is written through the
    cache by ``flush`` (O_DIRECT turned off for it). Where O_DIRECT is refused (EINVAL: some
    file systems), at ``open`` or at a write, the file is written through the cache from there
    on: the same bytes. ``write`` / ``flush`` / ``close``; an OSError (a full disk) is the
    caller's.
    """

    BUFFER = 8 << 20  # a multiple of every block size O_DIRECT may require (4096)

    def __init__(self, path: Path):
        flags = os.O_WRONLY | os.O_CREAT | os.O_TRUNC
        direct = getattr(os, "O_DIRECT", 0)
        self.fd = -1
        if direct:
            try:
                self.fd = os.open(path, flags | direct, 0o644)
            except OSError as exc:
                if exc.errno != errno.EINVAL:
                    raise
        self.direct = self.fd >= 0
        if not self.direct:
            self.fd = os.open(path, flags, 0o644)
        self._buf = None
        if self.direct:  # page-aligned
            raw = np.empty(self.BUFFER + mmap.PAGESIZE, np.uint8)
            at = -raw.ctypes.data % mmap.PAGESIZE
            self._buf = raw[at:at + self.BUFFER]
        self._at = 0  # bytes waiting in the buffer

    def write(self, data) -> None:
        if not self.direct:  # data: bytes or a 1-D uint8 view
            if self._at:  # gathered before O_DIRECT was given up: first
                self._write_buffer()
            self._write_all(memoryview(data))
            return
        src = np.frombuffer(data, np.uint8)
        i, n = 0, src.size
        while i < n:
            k = min(n - i, self.BUFFER - self._at)
            self._buf[self._at:self._at + k] = src[i:i + k]  # a numpy copy: the GIL is released
            self._at += k
            i += k
            if self._at == self.BUFFER:
                self._write_buffer()

    def _write_buffer(self) -> None:
        view, self._at = memoryview(self._buf)[:self._at], 0
        if not self.direct:
            self._write_all(view)
            return
        try:
            done = os.write(self.fd, view)
        except OSError as exc:
            if exc.errno != errno.EINVAL:
                raise
            done = 0
        if done < len(view):  # refused or short: the rest through the cache
            self._leave_direct()
            self._write_all(view[done:])

    def _leave_direct(self) -> None:
        import fcntl

        fcntl.fcntl(self.fd, fcntl.F_SETFL, fcntl.fcntl(self.fd, fcntl.F_GETFL) & ~os.O_DIRECT)
        self.direct = False

    def _write_all(self, view: memoryview) -> None:
        while len(view):
            view = view[os.write(self.fd, view):]

    def fileno(self) -> int:
        return self.fd

    def flush(self) -> None:
        """What waits in the buffer, written (O_DIRECT off for the partial buffer: the file's
        end need not be aligned)."""
        if self._at:
            if self.direct:
                self._leave_direct()
            self._write_buffer()

    def close(self) -> None:
        if self.fd >= 0:
            os.close(self.fd)
            self.fd = -1
        self._buf = None


def _libc_sync_file_range():
    """Linux's sync_file_range(fd, offset, nbytes, SYNC_FILE_RANGE_WRITE) - start writing a range
    of a file out, without waiting - or None where there is none."""
    if not sys.platform.startswith("linux"):
        return None
    try:
        import ctypes

        fn = ctypes.CDLL(None, use_errno=True).sync_file_range
    except (OSError, AttributeError):
        return None
    fn.argtypes = [ctypes.c_int, ctypes.c_int64, ctypes.c_int64, ctypes.c_uint]

    def start_writeback(fd: int, offset: int, nbytes: int) -> None:
        fn(fd, offset, nbytes, 2)  # a failure here costs only the head start: fsync still runs
    return start_writeback


_sync_file_range = _libc_sync_file_range()


def _record(rec) -> bytes:
    from mcap.data_stream import RecordBuilder

    b = RecordBuilder()
    rec.write(b)
    return b.end()
