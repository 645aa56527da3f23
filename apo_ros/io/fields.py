"""Numbers at field paths in CDR messages of any type (no ROS): what a sources file maps onto the
model's signals, read from a bag's bytes or from a live raw subscription alike.

``FieldReader(types, type_name, paths)`` walks a message's CDR (XCDR1 little endian, as ROS 2
writes it: primitives aligned to their size, at most 8, counted from the end of the 4-byte
encapsulation header; strings and sequences with a uint32 count) to the fields the paths name,
and the header stamp when the type has a ``header``. Walking costs tens of microseconds in
Python, so each walk leaves a **layout**: the byte offset of every target and a fingerprint -
every count read on the way (and, for ``[name]`` steps, the bytes of the names). A message of
the same length whose fingerprint matches has the same offsets: ``read`` then costs a few
unpacks, and ``read_many`` reads a whole block of equal-length messages with numpy
(fingerprints compared column-wise; the rows that differ are walked one by one).
"""
from __future__ import annotations

import struct

import numpy as np

from .cdr import CdrError
from .msgdef import PRIMITIVE_SIZES, Field, full_name, header_path, resolve

_FMT = {"bool": "?", "byte": "B", "char": "B", "int8": "b", "uint8": "B", "int16": "<h", "uint16": "<H",
        "int32": "<i", "uint32": "<I", "int64": "<q", "uint64": "<Q", "float32": "<f", "float64": "<d"}
_DTYPE = {"bool": "u1", "byte": "u1", "char": "u1", "int8": "i1", "uint8": "u1", "int16": "<i2", "uint16": "<u2",
          "int32": "<i4", "uint32": "<u4", "int64": "<i8", "uint64": "<u8", "float32": "<f4", "float64": "<f8"}
_U32 = struct.Struct("<I")
MAX_LAYOUTS = 16  # per message length
MAX_COUNT = 1 << 24  # a count beyond this is not a message of this type


class _Layout:
    """Where the targets are in messages that share this fingerprint."""

    __slots__ = ("offsets", "bases", "counts", "blobs", "checks", "unpack", "order")

    def __init__(self, offsets, bases, counts, blobs):
        self.offsets = offsets  # per target: byte offset
        self.bases = bases  # per target: primitive type
        self.counts = counts  # [(pos, value)] uint32 counts read on the way
        self.blobs = blobs  # [(pos, bytes)] name strings a [name] step compared
        # the fingerprint as (start, end, bytes), adjacent pieces joined: a few slice compares
        pieces = sorted([(p, _U32.pack(v)) for p, v in counts] + list(blobs))
        checks: list[list] = []
        for p, b in pieces:
            if checks and checks[-1][1] == p:
                checks[-1][1] += len(b)
                checks[-1][2] += b
            else:
                checks.append([p, p + len(b), b])
        self.checks = [tuple(c) for c in checks]
        # every target in one unpack: the offsets in order, pad bytes between them
        order = sorted(range(len(offsets)), key=lambda k: offsets[k])
        fmt, at = "<", 0
        for k in order:
            gap = offsets[k] - at
            if gap < 0:  # two paths at one place: read it twice from a second format
                fmt, at = None, 0
                break
            fmt += f"{gap}x{_FMT[bases[k]][-1]}"
            at = offsets[k] + PRIMITIVE_SIZES[bases[k]]
        self.unpack = struct.Struct(fmt) if fmt else None
        self.order = [order.index(k) for k in range(len(offsets))]

    def matches(self, data) -> bool:
        for a, b, blob in self.checks:
            if data[a:b] != blob:
                return False
        return True

    def values(self, data) -> list:
        if self.unpack is None:
            return [struct.unpack_from(_FMT[b], data, o)[0] for o, b in zip(self.offsets, self.bases)]
        got = self.unpack.unpack_from(data)
        return [got[i] for i in self.order]


class _Walk:
    """One message's walk: position, the counts and names it read, the targets it found."""

    def __init__(self, data: bytes):
        self.data = data
        self.pos = 4
        self.counts: list[tuple[int, int]] = []
        self.blobs: list[tuple[int, bytes]] = []

    def align(self, a: int) -> None:
        self.pos += (-(self.pos - 4)) % a

    def need(self, n: int) -> None:
        if self.pos + n > len(self.data):
            raise CdrError(f"message too short: {len(self.data)} bytes")

    def u32(self, keep: bool = True) -> int:
        self.align(4)
        self.need(4)
        v = _U32.unpack_from(self.data, self.pos)[0]
        if keep:
            self.counts.append((self.pos, v))
        self.pos += 4
        if v > MAX_COUNT:
            raise CdrError(f"implausible count {v}")
        return v

    def skip_primitive(self, base: str, count: int = 1) -> None:
        s = PRIMITIVE_SIZES[base]
        if count:
            self.align(min(s, 8))
        self.need(s * count)
        self.pos += s * count

    def string(self) -> bytes:
        n = self.u32()
        self.need(n)
        start = self.pos
        self.pos += n
        return self.data[start:start + max(n - 1, 0)]


class FieldReader:
    """Reads the numbers at ``paths`` (and the header stamp) from CDR messages of ``type_name``,
    whose definition ``types`` holds (``msgdef.parse``). Raises MsgDefError when a path does not
    fit the type (at construction); CdrError for a message it cannot read."""

    def __init__(self, types: dict, type_name: str, paths: list[str]):
        self.types = types
        self.type_name = full_name(type_name)
        self.paths = list(paths)
        self.steps = [resolve(types, self.type_name, p) for p in self.paths]
        self.stamped = header_path(types, self.type_name)
        if self.stamped:
            self.steps.append(resolve(types, self.type_name, "header.stamp.sec"))
            self.steps.append(resolve(types, self.type_name, "header.stamp.nanosec"))
        self._layouts: dict[int, list[_Layout]] = {}
        # what the walk must visit: per struct path prefix, the fields wanted below it
        self._want = _tree(self.steps)

    # -- walking ---------------------------------------------------------------------------------
    def _walk(self, data) -> _Layout:
        if len(data) < 4 or data[0] != 0 or data[1] not in (1, 3):
            raise CdrError("not little-endian CDR" if len(data) >= 4 else "message too short")
        w = _Walk(bytes(data))
        found: dict[tuple, tuple[int, str]] = {}
        self._struct(w, self.type_name, self._want, (), found, top=True)
        offsets, bases = [], []
        for k, steps in enumerate(self.steps):
            key = tuple((s.field.name, s.index) for s in steps)
            if key not in found:
                raise CdrError(f"no value at {self._path(k)}")
            pos, base = found[key]
            offsets.append(pos)
            bases.append(base)
        return _Layout(offsets, bases, w.counts, w.blobs)

    def _path(self, k: int) -> str:
        return self.paths[k] if k < len(self.paths) else "header.stamp"

    def _struct(self, w: _Walk, type_name: str, want: dict, prefix: tuple, found: dict, top: bool = False) -> None:
        """Walk one struct; ``want``: {field name: {index or None: subtree or True}}. Only the
        message itself may be left unread after its last wanted field (a nested struct is walked
        to its end: what follows it starts there)."""
        fields = self.types[type_name]
        last = max((i for i, f in enumerate(fields) if f.name in want), default=-1) if top else len(fields)
        names: list[bytes] | None = None
        for i, f in enumerate(fields):
            if i > last:
                return  # nothing wanted after this: the rest of the message is not read
            sub = want.get(f.name)
            if f.name == "name" and f.base == "string" and f.kind != "one":
                names = self._strings(w, f)
                continue
            if sub is None:
                self._skip(w, f)
                continue
            self._field(w, f, sub, prefix, found, names)

    def _strings(self, w: _Walk, f: Field) -> list[bytes]:
        n = f.length if f.kind == "array" else w.u32()
        out = []
        start = w.pos
        for _ in range(n):
            out.append(w.string())
        w.blobs.append((start, w.data[start:w.pos]))
        return out

    def _skip(self, w: _Walk, f: Field) -> None:
        n = 1 if f.kind == "one" else (f.length if f.kind == "array" else w.u32())
        if f.base in PRIMITIVE_SIZES:
            w.skip_primitive(f.base, n)
        elif f.base in ("string", "wstring"):
            for _ in range(n):
                if f.base == "wstring":
                    c = w.u32()
                    w.need(4 * c)
                    w.pos += 4 * c
                else:
                    w.string()
        else:
            for _ in range(n):
                self._skip_struct(w, f.base)

    def _skip_struct(self, w: _Walk, type_name: str) -> None:
        for f in self.types[type_name]:
            self._skip(w, f)

    def _field(self, w: _Walk, f: Field, sub: dict, prefix: tuple, found: dict, names) -> None:
        if f.kind == "one":
            key = prefix + ((f.name, None),)
            if f.nested:
                self._struct(w, f.base, sub[None], key, found)
            else:
                w.align(min(PRIMITIVE_SIZES[f.base], 8))
                w.need(PRIMITIVE_SIZES[f.base])
                found[key] = (w.pos, f.base)
                w.pos += PRIMITIVE_SIZES[f.base]
            return
        n = f.length if f.kind == "array" else w.u32()
        wanted: dict[int, list] = {}
        for idx, s in sub.items():
            if isinstance(idx, str):
                if names is None:
                    raise CdrError(f"no name[] before {f.name} to find {idx!r} in")
                try:
                    at = [x.decode("utf-8", "replace") for x in names].index(idx)
                except ValueError:
                    raise CdrError(f"no entry {idx!r} in name[] (names: {[x.decode('utf-8', 'replace') for x in names][:8]})") from None
            else:
                at = idx
            if at >= n:
                raise CdrError(f"{f.name} has {n} entries: no [{idx}]")
            wanted.setdefault(at, []).append((idx, s))
        if f.base in PRIMITIVE_SIZES:
            size = PRIMITIVE_SIZES[f.base]
            if n:
                w.align(min(size, 8))
            w.need(size * n)
            base = w.pos
            for at, entries in wanted.items():
                for idx, _ in entries:
                    found[prefix + ((f.name, idx),)] = (base + at * size, f.base)
            w.pos += size * n
            return
        for j in range(n):  # a sequence or array of structs
            if j not in wanted:
                self._skip_struct(w, f.base)
                continue
            entries = wanted[j]
            merged: dict = {}
            for _, s in entries:
                _merge(merged, s)
            first = prefix + ((f.name, entries[0][0]),)
            self._struct(w, f.base, merged, first, found)
            for idx, _ in entries[1:]:  # the same element named another way ([0] and [joint_a])
                other = prefix + ((f.name, idx),)
                for key in [k for k in found if k[:len(first)] == first]:
                    found[other + key[len(first):]] = found[key]

    # -- reading -----------------------------------------------------------------------------------
    def _layout(self, data) -> _Layout:
        cands = self._layouts.get(len(data))
        if cands:
            for lay in cands:
                if lay.matches(data):
                    return lay
        lay = self._walk(data)
        cands = self._layouts.setdefault(len(data), [])
        if len(cands) < MAX_LAYOUTS:
            cands.append(lay)
        return lay

    def read(self, data) -> tuple[int | None, list]:
        """(header stamp [ns] or None, the values, one per path, as Python numbers) of one message."""
        lay = self._layout(data)
        vals = lay.values(data)
        stamp = None
        if self.stamped:
            nsec = vals.pop()
            sec = vals.pop()
            stamp = int(sec) * 1_000_000_000 + int(nsec)
        return stamp, vals

    def read_many(self, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, list]:
        """Messages of equal length as rows (R, L) uint8 -> (stamps (R,) int64 (0 when
        unstamped), values (R, len(paths)), ok (R,) bool, errors [(row, CdrError)])."""
        R = len(rows)
        K = len(self.paths)
        stamps = np.zeros(R, np.int64)
        vals = np.zeros((R, K))
        ok = np.zeros(R, bool)
        errors: list = []
        if not R:
            return stamps, vals, ok, errors
        todo = np.arange(R)
        while todo.size:
            first = int(todo[0])
            try:
                lay = self._layout(rows[first].tobytes())
            except CdrError as exc:
                errors.append((first, exc))
                todo = todo[1:]
                continue
            sel = rows[todo]
            match = np.ones(len(todo), bool)
            for pos, val in lay.counts:
                match &= sel[:, pos:pos + 4].copy().view("<u4")[:, 0] == val
            for pos, blob in lay.blobs:
                match &= np.all(sel[:, pos:pos + len(blob)] == np.frombuffer(blob, np.uint8), axis=1)
            take = todo[match]
            cols = []
            for o, b in zip(lay.offsets, lay.bases):
                s = PRIMITIVE_SIZES[b]
                cols.append(rows[take, o:o + s].copy().view(_DTYPE[b])[:, 0].astype(float))
            if self.stamped:
                nsec, sec = cols.pop(), cols.pop()
                stamps[take] = sec.astype(np.int64) * 1_000_000_000 + nsec.astype(np.int64)
            if K:
                vals[take] = np.column_stack(cols)
            ok[take] = True
            todo = todo[~match]
        return stamps, vals, ok, errors


def _merge(into: dict, other: dict) -> None:
    for k, v in other.items():
        if k in into and isinstance(into[k], dict) and isinstance(v, dict):
            _merge(into[k], v)
        elif k not in into or v is True:
            into[k] = v if not isinstance(v, dict) else {**v}


def _tree(steps_list) -> dict:
    """The paths as one tree {field: {index: subtree or True}}, so one walk finds them all."""
    root: dict = {}
    for steps in steps_list:
        node = root
        for k, s in enumerate(steps):
            slot = node.setdefault(s.field.name, {})
            if k == len(steps) - 1:
                slot.setdefault(s.index, True)
            else:
                node = slot.setdefault(s.index, {})
    return root
