"""CDR (XCDR1, little endian) of the vector message, ``sensor_msgs/msg/JointState``, for bags.

Why not rclpy.serialization: ``serialize_message`` leaves alignment padding unzeroed and
over-reports the length of a JointState by 4-8 bytes, which strict readers (rosbags) reject.
The encoder below produces the same bytes as a live publisher puts on the wire (a test compares
them with raw-subscription bytes), so recorded and offline-written bags are alike. Only the
fields this package uses are written: header (stamp, frame_id), name[], position[]; velocity[]
and effort[] are empty. The decoder reads any JointState (velocity and effort are skipped).
"""
from __future__ import annotations

import struct

import numpy as np

JOINT_STATE = "sensor_msgs/msg/JointState"  # the one message type apo_ros reads and writes
_CDR_LE = b"\x00\x01\x00\x00"
_U32 = struct.Struct("<I")
_STAMP = struct.Struct("<iI")


class CdrError(ValueError):
    """Bytes that are not a well-formed JointState."""


def _pad(buf: bytearray, align: int) -> None:
    buf += b"\x00" * ((-(len(buf) - 4)) % align)


def _string(buf: bytearray, text: str) -> None:
    _pad(buf, 4)
    raw = text.encode("utf-8") + b"\x00"
    buf += _U32.pack(len(raw))
    buf += raw


def _doubles(buf: bytearray, values) -> None:
    vals = np.ascontiguousarray(values, dtype="<f8")
    _pad(buf, 4)
    buf += _U32.pack(vals.size)
    if vals.size:
        _pad(buf, 8)
        buf += vals.tobytes()


def encode_joint_state(stamp_ns: int, values, labels, frame_id: str = "", velocity=(), effort=()) -> bytes:
    """CDR of a JointState: header (stamp, frame_id), name[] = labels, position[] = values,
    velocity[] and effort[] (empty unless given)."""
    buf = bytearray(_CDR_LE)
    buf += _STAMP.pack(int(stamp_ns // 1_000_000_000), int(stamp_ns % 1_000_000_000))
    _string(buf, frame_id)
    _pad(buf, 4)
    buf += _U32.pack(len(labels))
    for lab in labels:
        _string(buf, lab)
    for seq in (values, velocity, effort):
        _doubles(buf, seq)
    return bytes(buf)


class FaultStateEncoder:
    """The ``fault_state`` message per sample: name[] the fault channels, position[] the
    evaluation signal ε, velocity[] the thresholds (constant: encoded once), effort[] the flags
    (1.0 flagged, 0.0 not)."""

    def __init__(self, labels, thresholds, frame_id: str = ""):
        p = self.p = len(labels)
        buf = bytearray(_CDR_LE)
        buf += _STAMP.pack(0, 0)
        _string(buf, frame_id)
        _pad(buf, 4)
        buf += _U32.pack(p)
        for lab in labels:
            _string(buf, lab)
        _pad(buf, 4)
        buf += _U32.pack(p)
        _pad(buf, 8)
        self.head = bytes(buf[12:])  # frame_id, names, position's count and padding
        mid = bytearray(buf + bytes(8 * p))  # the offsets below continue from here
        start = len(mid)
        _doubles(mid, np.asarray(thresholds, dtype=float))
        _pad(mid, 4)
        mid += _U32.pack(p)
        _pad(mid, 8)
        self.middle = bytes(mid[start:])  # velocity[] = thresholds, effort's count and padding

    def encode(self, stamp_ns: int, eps: np.ndarray, flags: np.ndarray) -> bytes:
        return b"".join((_CDR_LE, _STAMP.pack(stamp_ns // 1_000_000_000, stamp_ns % 1_000_000_000), self.head,
                         eps.astype("<f8", copy=False).tobytes(), self.middle,
                         flags.astype("<f8").tobytes()))

    @property
    def width(self) -> int:
        """[bytes] of every message."""
        return 12 + len(self.head) + 8 * self.p + len(self.middle) + 8 * self.p

    @property
    def template(self) -> bytes:
        """The bytes every message shares, zeros where the stamp, ε and the flags go."""
        return b"".join((_CDR_LE, bytes(8), self.head, bytes(8 * self.p), self.middle, bytes(8 * self.p)))

    def encode_many(self, stamp_ns: np.ndarray, eps: np.ndarray, flags: np.ndarray, out: np.ndarray | None = None,
                    preset: bool = False) -> np.ndarray:
        """``encode`` for K samples at once: (K, L) uint8, row k the bytes of sample k (into
        ``out``, a (K, L) uint8 array or view, when given; with ``preset`` its rows already hold
        ``template`` and only the stamps and values are written); ``stamp_ns`` (K,) [ns] or their
        ``header_stamps``."""
        K, p = len(stamp_ns), self.p
        a = 12 + len(self.head)
        b = a + 8 * p + len(self.middle)
        rows = np.empty((K, self.width), np.uint8) if out is None else out
        if not preset:
            set_bytes(rows, 0, _CDR_LE)
            set_bytes(rows, 12, self.head)
            set_bytes(rows, a + 8 * p, self.middle)
        _stamps_into(rows, stamp_ns)
        set_bytes(rows, a, np.ascontiguousarray(eps, dtype="<f8").reshape(K, p).view(np.uint8))
        set_bytes(rows, b, np.ascontiguousarray(flags, dtype="<f8").reshape(K, p).view(np.uint8))
        return rows


def set_bytes(rows: np.ndarray, start: int, src) -> None:
    """Bytes ``start``.. of every row of ``rows`` (K, L) uint8 (a view whose rows may be apart
    in memory) set to ``src``: the same bytes for every row, or (K, n) uint8 one row each. As
    one n-byte item per row (a void view): 3-4x faster than a (K, n) byte-slice assignment for
    the short runs of a message (measured: 32 bytes x 20 000 rows 0.28 ms against 1.05 ms)."""
    if isinstance(src, (bytes, bytearray)):
        n = len(src)
        if not n:
            return
        rows[:, start:start + n].view(np.dtype((np.void, n)))[:, 0] = np.frombuffer(src, np.dtype((np.void, n)))[0]
        return
    n = src.shape[1]
    if not n or not len(rows):
        return
    item = np.dtype((np.void, n))
    rows[:, start:start + n].view(item)[:, 0] = np.ascontiguousarray(src).view(item)[:, 0]


def header_stamps(stamp_ns: np.ndarray) -> np.ndarray:
    """Header stamps of K samples [ns] as their 8 CDR bytes each (sec int32, nanosec uint32):
    (K, 8) uint8. Encoders take these in place of ``stamp_ns`` (several topics of the same
    samples then split the stamps once)."""
    t = np.asarray(stamp_ns, dtype=np.int64)
    st = np.empty((len(t), 2), "<u4")
    st[:, 0] = (t // 1_000_000_000).astype("<i4").view("<u4")
    st[:, 1] = t % 1_000_000_000
    return st.view(np.uint8)


def _stamps_into(rows: np.ndarray, stamp_ns: np.ndarray) -> None:
    """Header stamps of K samples into bytes 4..12 of each row: ``stamp_ns`` (K,) [ns] or
    ``header_stamps`` of them."""
    st = stamp_ns if getattr(stamp_ns, "dtype", None) == np.uint8 and stamp_ns.ndim == 2 else header_stamps(stamp_ns)
    set_bytes(rows, 4, st)


def decode_joint_states(rows: np.ndarray, fields: tuple[str, ...] = ("position",)) -> tuple:
    """``decode_joint_state`` for K messages of one size at once.

    Parameters
    ----------
    rows : ndarray of uint8, shape (K, L)
        The messages' bytes.
    fields : tuple of {"position", "velocity", "effort"}
        The arrays to return.

    Returns
    -------
    stamp_ns : ndarray of int64, shape (K,)
    position : ndarray, shape (K, n)
        (then velocity and effort, if asked for, in the order of ``fields``)
    names : list of str
        name[] of the first message; every row marked ``same`` has exactly these names (and
        frame_id, and array sizes).
    same : ndarray of bool, shape (K,)
        Rows laid out byte for byte as the first one outside the stamp and the three arrays'
        values (decoded here); the others must go through ``decode_joint_state`` one by one.

    Raises CdrError when the first message does not decode.
    """
    K, L = rows.shape
    first = rows[0].tobytes()
    _, _, names = decode_joint_state(first)
    c = _Cursor(first)  # where each array's values start in the first message
    c.pos = 12
    c.string()
    for _ in range(c.u32()):
        c.string()
    spans = {}
    for name in ("position", "velocity", "effort"):
        if c.pos >= L and name != "position":
            spans[name] = (c.pos, 0)
            continue
        n = c.u32()
        if n:
            c.align(8)
        if c.pos + 8 * n > L:
            raise CdrError("truncated")
        spans[name] = (c.pos, n)
        c.pos += 8 * n
    fixed = np.ones(L, bool)
    fixed[4:12] = False
    for start, n in spans.values():
        fixed[start:start + 8 * n] = False
    same = _rows_agree(rows, fixed) & bool(rows[0, 0] == 0 and rows[0, 1] == 1)
    st = _byte_columns(rows, 4, 12).view("<u4")
    stamp = st[:, 0].view("<i4").astype(np.int64) * 1_000_000_000 + st[:, 1].astype(np.int64)
    out = [stamp]
    for name in fields:
        start, n = spans[name]
        out.append(_byte_columns(rows, start, start + 8 * n).view("<f8").astype(float).reshape(K, n) if n
                   else np.zeros((K, 0)))
    return (*out, names, same)


def _rows_agree(rows: np.ndarray, fixed: np.ndarray) -> np.ndarray:
    """Rows of ``rows`` (K, L) uint8 whose bytes at ``fixed`` (L,) bool equal the first row's:
    (K,) bool. Eight bytes at a time (each row's run of whole 8-byte words, XORed with the
    first row's, masked, ORed column by column), the last L mod 8 bytes one by one: 2.3x
    faster than comparing the gathered ``rows[:, fixed]`` (0.58 ms against 1.33 ms for
    20 935 x 68 bytes)."""
    K, L = rows.shape
    W = L // 8
    if rows.strides != (L, 1) or not K:  # not one run of rows: the plain comparison
        return np.all(rows[:, fixed] == rows[0, fixed], axis=1)
    masks = np.where(fixed, 0xFF, 0).astype(np.uint8)[:8 * W].view("<u8")
    words = np.ndarray((K, W), "<u8", buffer=rows, strides=(L, 8))
    acc = np.zeros(K, "<u8")
    for j in np.flatnonzero(masks).tolist():
        col = words[:, j]
        acc |= (col ^ col[0]) & masks[j]
    same = acc == 0
    for j in np.flatnonzero(fixed[8 * W:]).tolist():
        same &= rows[:, 8 * W + j] == rows[0, 8 * W + j]
    return same


def _byte_columns(rows: np.ndarray, a: int, b: int) -> np.ndarray:
    """Bytes a..b of every row of ``rows`` (K, L) uint8 as a new (K, b - a) array, each row's
    run copied as one item (4x faster than ``rows[:, a:b].copy()`` for a few bytes a row)."""
    K = len(rows)
    if b <= a or not K:
        return np.zeros((K, max(0, b - a)), np.uint8)
    if rows.strides[1] != 1:  # bytes of a row not next to each other: the plain copy
        return rows[:, a:b].copy()
    return rows[:, a:b].view(np.dtype((np.void, b - a)))[:, 0].copy().view(np.uint8).reshape(K, b - a)


def joint_state_max_bytes(labels, slack: float = 4.0, extra: int = 4096) -> int:
    """The largest serialised JointState an input topic with ``labels`` accepts: a full message
    of that size (a 256-character frame_id, the names, position, velocity and effort) times
    ``slack``, plus ``extra`` bytes. Anything larger cannot be a valid sample and is dropped
    before it is decoded (the observer's ``messages.max_bytes`` = 0)."""
    size = len(labels)
    v = np.zeros(size)
    full = len(encode_joint_state(0, v, labels, "f" * 256, velocity=v, effort=v))
    return int(full * slack) + extra


class JointStateEncoder:
    """``encode_joint_state`` for fixed labels and size, with everything but the stamp and the
    values encoded once (the per-sample path of the observer node)."""

    def __init__(self, labels, size: int, frame_id: str = ""):
        whole = encode_joint_state(0, np.zeros(size), labels, frame_id)
        self.size = size
        self.middle = whole[12: len(whole) - 8 - 8 * size]  # frame_id, names, count, padding
        self.tail = whole[len(whole) - 8:]

    def decode(self, data: bytes) -> tuple[int, np.ndarray] | None:
        """(stamp_ns, values) of a message laid out exactly as this encoder writes it (same
        labels, size and frame_id); None for anything else (use ``decode_joint_state``)."""
        n = len(self.middle)
        if len(data) != 12 + n + 8 * self.size + 8 or data[:4] != _CDR_LE or data[12:12 + n] != self.middle:
            return None
        sec, nsec = _STAMP.unpack_from(data, 4)
        return sec * 1_000_000_000 + nsec, np.frombuffer(data, "<f8", self.size, 12 + n).astype(float)

    @property
    def width(self) -> int:
        """[bytes] of every message."""
        return 12 + len(self.middle) + 8 * self.size + 8

    @property
    def template(self) -> bytes:
        """The bytes every message shares, zeros where the stamp and the values go."""
        return b"".join((_CDR_LE, bytes(8), self.middle, bytes(8 * self.size), self.tail))

    def encode_many(self, stamp_ns: np.ndarray, values: np.ndarray, out: np.ndarray | None = None,
                    preset: bool = False) -> np.ndarray:
        """``encode`` for K samples at once: (K, L) uint8, row k the bytes of sample k (into
        ``out``, a (K, L) uint8 array or view, when given; with ``preset`` its rows already hold
        ``template`` and only the stamps and values are written); ``stamp_ns`` (K,) [ns] or their
        ``header_stamps``."""
        K = len(stamp_ns)
        a = 12 + len(self.middle)
        rows = np.empty((K, self.width), np.uint8) if out is None else out
        if not preset:
            set_bytes(rows, 0, _CDR_LE)
            set_bytes(rows, 12, self.middle)
            set_bytes(rows, a + 8 * self.size, self.tail)
        _stamps_into(rows, stamp_ns)
        set_bytes(rows, a, np.ascontiguousarray(values, dtype="<f8").reshape(K, self.size).view(np.uint8))
        return rows

    def encode(self, stamp_ns: int, values: np.ndarray) -> bytes:
        if values.size != self.size:
            raise CdrError(f"{values.size} values, the encoder was made for {self.size}")
        return b"".join((_CDR_LE, _STAMP.pack(stamp_ns // 1_000_000_000, stamp_ns % 1_000_000_000), self.middle,
                         values.astype("<f8", copy=False).tobytes(), self.tail))


class _Cursor:
    __slots__ = ("data", "pos")

    def __init__(self, data: bytes):
        self.data = data
        self.pos = 4

    def align(self, a: int) -> None:
        self.pos += (-(self.pos - 4)) % a

    def u32(self) -> int:
        self.align(4)
        if self.pos + 4 > len(self.data):
            raise CdrError("truncated")
        (v,) = _U32.unpack_from(self.data, self.pos)
        self.pos += 4
        return v

    def string(self) -> str:
        n = self.u32()
        end = self.pos + n
        if n == 0 or end > len(self.data) or self.data[end - 1] != 0:
            raise CdrError("bad string")
        s = self.data[self.pos:end - 1].decode("utf-8", "replace")
        self.pos = end
        return s

    def doubles(self) -> np.ndarray:
        n = self.u32()
        if n == 0:
            return np.zeros(0)
        self.align(8)
        end = self.pos + 8 * n
        if end > len(self.data):
            raise CdrError("truncated")
        out = np.frombuffer(self.data, dtype="<f8", count=n, offset=self.pos).astype(float)
        self.pos = end
        return out


def decode_joint_state(data: bytes) -> tuple[int, np.ndarray, list[str]]:
    """(stamp_ns, position, name) of a CDR JointState."""
    if len(data) < 12 or data[:2] != b"\x00\x01":
        raise CdrError("not little-endian CDR" if len(data) >= 4 else "too short")
    sec, nsec = _STAMP.unpack_from(data, 4)
    c = _Cursor(data)
    c.pos = 12
    c.string()  # frame_id
    count = c.u32()
    if count > 100_000:
        raise CdrError("implausible name count")
    names = [c.string() for _ in range(count)]
    pos = c.doubles()
    return sec * 1_000_000_000 + nsec, pos, names


def header_stamp_ns(data: bytes) -> int | None:
    """The header stamp of any message that starts with a std_msgs/Header (or a Clock)."""
    if len(data) < 12:
        return None
    sec, nsec = _STAMP.unpack_from(data, 4)
    return sec * 1_000_000_000 + nsec
