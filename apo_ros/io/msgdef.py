"""ROS 2 message definitions (the ros2msg text a bag's schema or the installed .msg files hold),
parsed into field lists, and field paths into them (no ROS).

The text is the main type's fields, then each dependency after a line of '=' and
``MSG: pkg/msg/Name`` (or ``pkg/Name``), as rosbag2 and the MCAP ros2msg profile store it. A field
line is ``TYPE NAME [DEFAULT]``; ``TYPE NAME=VALUE`` is a constant (no data); ``#`` starts a
comment. TYPE is a primitive, ``string``/``string<=N``, a nested type (``pkg/Name`` or, inside
package pkg, ``Name``), with ``[]``, ``[<=N]`` (sequences) or ``[N]`` (arrays) after it.

A **field path** names one number in a message: dotted names into nested types
(``twist.twist.linear.x``), ``[i]`` to index a sequence or array, ``[name]`` (not an integer) to
pick the entry of that array at the index of ``name`` in the same message's ``name`` field (a
string sequence, as in sensor_msgs/JointState). ``resolve`` checks a path against a definition
and says what is wrong with it, naming the field.
"""
from __future__ import annotations

import re
from dataclasses import dataclass

PRIMITIVE_SIZES = {"bool": 1, "byte": 1, "char": 1, "int8": 1, "uint8": 1, "int16": 2, "uint16": 2, "int32": 4,
                   "uint32": 4, "int64": 8, "uint64": 8, "float32": 4, "float64": 8}
NUMERIC = set(PRIMITIVE_SIZES)  # every primitive reads as a number
STRINGS = ("string", "wstring")
MAX_TYPES = 512  # types in one definition
MAX_LINES = 20000


class MsgDefError(ValueError):
    """A definition that does not parse, or a path it does not have; the message says which."""


@dataclass(frozen=True)
class Field:
    name: str
    base: str  # a primitive, "string", "wstring" or a full nested type name (pkg/msg/Name)
    kind: str  # "one", "sequence" (count on the wire) or "array" (fixed length)
    length: int = 0  # for "array"; the bound for a bounded sequence (not on the wire)

    @property
    def nested(self) -> bool:
        return self.base not in PRIMITIVE_SIZES and self.base not in STRINGS


_FIELD = re.compile(r"^\s*([A-Za-z][A-Za-z0-9_/]*(?:<=\d+)?)(\[(?:<=)?(\d*)\])?\s+([A-Za-z][A-Za-z0-9_]*)\s*(=)?")
_DELIM = re.compile(r"^={10,}\s*$")


def full_name(name: str, pkg: str = "") -> str:
    """pkg/msg/Name for 'pkg/Name', 'pkg/msg/Name' or, inside package ``pkg``, 'Name'."""
    parts = name.split("/")
    if len(parts) == 1:
        if not pkg:
            raise MsgDefError(f"type {name!r} has no package")
        parts = [pkg, "msg", parts[0]]
    elif len(parts) == 2:
        parts = [parts[0], "msg", parts[1]]
    if len(parts) != 3 or not all(parts):
        raise MsgDefError(f"not a message type name: {name!r}")
    return "/".join(parts)


_ROS1_TIME = {"time": "builtin_interfaces/msg/Time", "duration": "builtin_interfaces/msg/Duration"}


def parse(text: str, main: str) -> dict[str, list[Field]]:
    """The types of a ros2msg definition text: {full type name: fields}; ``main`` names the first."""
    main = full_name(main)
    types: dict[str, list[Field]] = {}
    current, pkg = main, main.split("/")[0]
    fields: list[Field] = []
    uses_ros1_time: set[str] = set()
    lines = text.splitlines()
    if len(lines) > MAX_LINES:
        raise MsgDefError(f"definition of {main} has more than {MAX_LINES} lines")
    for raw in lines:
        line = raw.split("#", 1)[0].rstrip()
        if _DELIM.match(raw.strip()):
            types[current] = fields
            current, fields = "", []
            continue
        if not line.strip():
            continue
        if line.strip().startswith("MSG:"):
            current = full_name(line.strip()[4:].strip())
            pkg = current.split("/")[0]
            continue
        m = _FIELD.match(line)
        if not m:
            raise MsgDefError(f"{current or main}: cannot read the line {raw.strip()[:80]!r}")
        base, brackets, count, name, const = m.groups()
        if const:  # a constant: no data on the wire
            continue
        bound = 0
        if base.startswith("string<=") or base.startswith("wstring<="):
            base = base.split("<=")[0]
        if base == "Header" and pkg != "std_msgs":
            base = "std_msgs/Header"
        if base in _ROS1_TIME:  # 'time stamp' (ROS 1 style, as some writers still put it): {sec, nanosec}
            base = _ROS1_TIME[base]
            uses_ros1_time.add(base)
        if base not in PRIMITIVE_SIZES and base not in STRINGS:
            base = full_name(base, pkg)
        if brackets is None:
            kind, length = "one", 0
        elif "<=" in brackets or not count:
            kind, length = "sequence", int(count) if count else bound
        else:
            kind, length = "array", int(count)
        fields.append(Field(name, base, kind, length))
        if len(types) > MAX_TYPES:
            raise MsgDefError(f"definition of {main} has more than {MAX_TYPES} types")
    if current:
        types[current] = fields
    for t in uses_ros1_time:
        types.setdefault(t, [Field("sec", "int32", "one"), Field("nanosec", "uint32", "one")])
    if main not in types:
        raise MsgDefError(f"the definition has no fields for {main}")
    for t, fs in types.items():
        for f in fs:
            if f.nested and f.base not in types:
                raise MsgDefError(f"{t}: field {f.name!r} has type {f.base}, which the definition does not define")
    return types


@dataclass(frozen=True)
class Step:
    """One step of a resolved path: into ``field`` of the struct ``of``, then an index (int), a
    name (str, looked up in the struct's ``name`` field) or nothing (None)."""

    of: str
    field: Field
    index: int | str | None = None


_STEP = re.compile(r"^([A-Za-z][A-Za-z0-9_]*)(?:\[([^\[\]]+)\])?$")


def resolve(types: dict[str, list[Field]], main: str, path: str) -> list[Step]:
    """The steps of ``path`` into ``main``, ending at a number; MsgDefError naming the culprit."""
    main = full_name(main)
    if not isinstance(path, str) or not path or len(path) > 256:
        raise MsgDefError(f"a field path is a non-empty text of at most 256 characters, got {path!r}")
    parts = path.split(".")
    steps: list[Step] = []
    current = main
    for k, part in enumerate(parts):
        m = _STEP.match(part.strip())
        if not m:
            raise MsgDefError(f"malformed field path {path!r} at {part!r} (names, '.', [index] or [name])")
        name, idx = m.groups()
        fields = {f.name: f for f in types[current]}
        if name not in fields:
            raise MsgDefError(f"{current} has no field {name!r} (its fields: {', '.join(fields) or 'none'})")
        f = fields[name]
        last = k == len(parts) - 1
        index: int | str | None = None
        if idx is not None:
            if f.kind == "one":
                raise MsgDefError(f"{current}.{name} is not an array: [{idx}] cannot index it")
            idx = idx.strip()
            if re.fullmatch(r"-?\d+", idx):
                index = int(idx)
                if index < 0:
                    raise MsgDefError(f"{current}.{name}[{idx}]: negative index")
                if f.kind == "array" and index >= f.length:
                    raise MsgDefError(f"{current}.{name} has {f.length} entries: [{index}] is out of range")
                if f.kind == "sequence" and f.length and index >= f.length:
                    raise MsgDefError(f"{current}.{name} has at most {f.length} entries: [{index}] is out of range")
                if index > 0xFFFFFFFF:
                    raise MsgDefError(f"{current}.{name}[{idx}]: beyond any sequence (a CDR sequence has at most "
                                      "4294967295 entries)")
            else:
                names = fields.get("name")
                if names is None or names.base != "string" or names.kind == "one":
                    raise MsgDefError(f"{current}.{name}[{idx}]: picking by name needs a 'name' string array in "
                                      f"{current}, which has none")
                if names is f:
                    raise MsgDefError(f"{current}.name[{idx}]: the names themselves are not numbers")
                index = idx
        elif f.kind != "one":
            raise MsgDefError(f"{current}.{name} is an array: say which entry, e.g. {name}[0]")
        steps.append(Step(current, f, index))
        if last:
            if f.nested:
                raise MsgDefError(f"{path!r} ends at {current}.{name}, a {f.base}, not a number: go on into it "
                                  f"(its fields: {', '.join(x.name for x in types[f.base])})")
            if f.base in STRINGS:
                raise MsgDefError(f"{path!r} ends at {current}.{name}, a string, not a number")
        else:
            if not f.nested:
                raise MsgDefError(f"{current}.{name} is a {f.base}: {'.'.join(parts[k + 1:])!r} cannot follow it")
            current = f.base
    return steps


def header_path(types: dict[str, list[Field]], main: str) -> bool:
    """Whether ``main`` has a top-level ``header`` of std_msgs/Header (then it is timed by its stamp)."""
    f = {x.name: x for x in types[full_name(main)]}.get("header")
    return f is not None and f.base == "std_msgs/msg/Header" and f.kind == "one"
