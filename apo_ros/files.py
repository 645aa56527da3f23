"""File helpers shared by every reader and writer: bounded, safe YAML loading and atomic writes.

Every YAML file apo_ros reads (models, scenarios, gains files, a bag's metadata.yaml) goes
through ``load_yaml``/``load_yaml_text``, with the limits of its kind (``YAML_LIMITS``,
docs/formats.md "Size limits"): the file's size is checked before it is read, and while the
document is composed - before any Python object is built from it - the number of nodes
(aliases counted at the size they expand to), the nesting depth and the aliases themselves.
A billion-laughs document is refused after composing at most its own (small) text.
"""
from __future__ import annotations

import hashlib
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Type

import yaml
from yaml.composer import Composer
from yaml.constructor import SafeConstructor
from yaml.events import AliasEvent, MappingStartEvent, ScalarEvent, SequenceStartEvent
from yaml.resolver import Resolver

from .errors import ApoError, BagError, GainsError, ModelError, ScenarioError

try:  # libyaml's parser when PyYAML has it (about 10x faster), the pure-Python one otherwise
    from yaml._yaml import CParser as _Parser

    def _init_parser(self, text: str) -> None:
        _Parser.__init__(self, text)
except ImportError:  # pragma: no cover - PyYAML without libyaml
    from yaml.parser import Parser as _PyParser
    from yaml.reader import Reader
    from yaml.scanner import Scanner

    class _Parser(Reader, Scanner, _PyParser):  # type: ignore[no-redef]
        def dispose(self) -> None:
            pass

    def _init_parser(self, text: str) -> None:
        Reader.__init__(self, text)
        Scanner.__init__(self)
        _PyParser.__init__(self)


@dataclass(frozen=True)
class YamlLimits:
    """What one kind of YAML file may be: ``max_bytes`` its size, ``max_nodes`` the scalars,
    sequences and mappings of the document as the reader sees it (an alias counts as the whole
    node it repeats), ``max_depth`` the nesting, ``aliases`` whether ``*name`` is allowed at
    all (ROS parameter files refuse them, so gains files do too)."""

    kind: str
    max_bytes: int
    max_nodes: int
    max_depth: int = 32
    aliases: bool = True


MIB = 1 << 20
# one place for every YAML reader's limits (docs/formats.md, "Size limits")
MODEL_YAML = YamlLimits("model file", 4 * MIB, 200_000)
SCENARIO_YAML = YamlLimits("scenario file", 1 * MIB, 100_000)
GAINS_YAML = YamlLimits("gains file", 32 * MIB, 2_000_000, aliases=False)
METADATA_YAML = YamlLimits("bag metadata", 1 * MIB, 100_000)
ANY_YAML = YamlLimits("YAML file", 4 * MIB, 200_000)
YAML_LIMITS = {ModelError: MODEL_YAML, ScenarioError: SCENARIO_YAML, GainsError: GAINS_YAML, BagError: METADATA_YAML}


class YamlLimitError(yaml.YAMLError):
    """A document beyond its ``YamlLimits`` (raised while composing, before anything is built)."""


class _BoundedComposer(Composer):
    """PyYAML's composer with the limits counted as the nodes are composed: every node adds 1,
    an alias adds the expanded size of the node it names (known once that node is complete; an
    alias to a node still open is a recursive structure and refused)."""

    limits: YamlLimits

    def _count(self, k: int) -> None:
        self._nodes += k
        if self._nodes > self.limits.max_nodes:
            raise YamlLimitError(f"more than {self.limits.max_nodes} nodes (aliases counted as what they "
                                 f"repeat): too large for a {self.limits.kind}")

    def compose_node(self, parent, index):
        if self.check_event(AliasEvent):
            event = self.get_event()
            if not self.limits.aliases:
                raise YamlLimitError(f"YAML aliases (*{event.anchor[:40]}) are not allowed in a {self.limits.kind} "
                                     "(ROS 2 parameter files refuse them)")
            node = self.anchors.get(event.anchor)
            if node is None:
                raise yaml.composer.ComposerError(None, None, f"found undefined alias {event.anchor[:40]!r}",
                                                  event.start_mark)
            size = self._sizes.get(id(node))
            if size is None:
                raise YamlLimitError(f"recursive alias *{event.anchor[:40]} (a structure that contains itself)")
            self._count(size)
            return node
        self._depth += 1
        if self._depth > self.limits.max_depth:
            raise YamlLimitError(f"nested deeper than {self.limits.max_depth} levels")
        before = self._nodes
        self._count(1)
        event = self.peek_event()
        anchor = event.anchor
        if anchor is not None and anchor in self.anchors:
            raise yaml.composer.ComposerError("found duplicate anchor", self.anchors[anchor].start_mark,
                                              "second occurrence", event.start_mark)
        self.descend_resolver(parent, index)
        if self.check_event(ScalarEvent):
            node = self.compose_scalar_node(anchor)
        elif self.check_event(SequenceStartEvent):
            node = self.compose_sequence_node(anchor)
        elif self.check_event(MappingStartEvent):
            node = self.compose_mapping_node(anchor)
        self.ascend_resolver()
        self._depth -= 1
        self._sizes[id(node)] = self._nodes - before
        return node


class _Loader(_Parser, _BoundedComposer, SafeConstructor, Resolver):
    def __init__(self, text: str, limits: YamlLimits):
        _init_parser(self, text)
        Composer.__init__(self)
        SafeConstructor.__init__(self)
        Resolver.__init__(self)
        self.limits = limits
        self._nodes = 0
        self._depth = 0
        self._sizes: dict[int, int] = {}

    # the C parser has its own composer: use ours (the methods above) for these
    get_single_node = Composer.get_single_node
    compose_document = Composer.compose_document
    check_node = Composer.check_node
    get_node = Composer.get_node


def _limits_for(error: Type[ApoError], limits: YamlLimits | None) -> YamlLimits:
    if limits is not None:
        return limits
    for cls in error.__mro__:
        if cls in YAML_LIMITS:
            return YAML_LIMITS[cls]
    return ANY_YAML


def load_yaml_text(text: str, source: str, error: Type[ApoError] = ApoError, limits: YamlLimits | None = None) -> Any:
    """Parse YAML text with the safe constructor under ``limits`` (by default those of
    ``error``'s kind, ``YAML_LIMITS``); every failure becomes ``error`` naming ``source``, its
    text at most a short excerpt of the document."""
    lim = _limits_for(error, limits)
    if len(text) > lim.max_bytes:
        raise error(f"{len(text)} characters, more than the {lim.max_bytes} a {lim.kind} may have", source)
    loader = _Loader(text, lim)
    try:
        node = loader.get_single_node()
        if node is None:
            return None
        return loader.construct_document(node)
    except YamlLimitError as exc:
        raise error(f"refused: {exc}", source) from None
    except (yaml.YAMLError, ValueError, TypeError) as exc:  # ValueError: e.g. a timestamp that is no date
        raise error(f"not valid YAML ({' '.join(str(exc).split())[:300]})", source) from None
    except RecursionError:
        raise error("YAML nesting too deep", source) from None
    finally:
        loader.dispose()


def load_yaml(path: str | os.PathLike, error: Type[ApoError] = ApoError, limits: YamlLimits | None = None) -> Any:
    """Read a YAML file under the limits of its kind (``load_yaml_text``); the size is checked
    before the file is read (and at most ``max_bytes`` + 1 bytes are ever read, so a device or
    a growing file cannot make it read forever). Every failure becomes ``error`` naming the file."""
    p = Path(path)
    lim = _limits_for(error, limits)
    try:
        with open(p, "rb") as fh:
            size = os.fstat(fh.fileno()).st_size
            if size > lim.max_bytes:
                raise error(f"{size} bytes, more than the {lim.max_bytes} a {lim.kind} may have "
                            "(docs/formats.md, size limits)", str(p))
            data = fh.read(lim.max_bytes + 1)
    except FileNotFoundError:
        raise error("file not found", str(p)) from None
    except IsADirectoryError:
        raise error("is a directory, not a file", str(p)) from None
    except OSError as exc:
        raise error(f"cannot read file ({exc.strerror or exc})", str(p)) from None
    if len(data) > lim.max_bytes:
        raise error(f"more than the {lim.max_bytes} bytes a {lim.kind} may have (docs/formats.md, size limits)", str(p))
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise error(f"cannot read file (not UTF-8 text: {exc.reason} at byte {exc.start})", str(p)) from None
    return load_yaml_text(text, str(p), error, lim)


def check_writable(path: str | os.PathLike, where: str, error: Type[ApoError] | None = None) -> None:
    """Refuse, before any work, an output file that cannot be written: a directory, a path under
    a file, a folder that is read-only or not ours. ``error`` (default ParameterError) names
    ``where`` (the option) and the path. Writing can still fail later (a full disk): callers
    turn that OSError into the same error (``write_failed``)."""
    from .errors import ParameterError

    error = error or ParameterError
    p = Path(path)
    label = f"{where} {p}"
    if p.is_dir():
        raise error("is a directory; name the file to write", label)
    parent = p.parent
    while not parent.exists() and parent != parent.parent:
        parent = parent.parent
    if not parent.is_dir():
        raise error(f"{parent} is a file, not a folder", label)
    if not os.access(parent, os.W_OK | os.X_OK):
        ro = ""
        try:
            ro = " (read-only file system)" if os.statvfs(parent).f_flag & os.ST_RDONLY else ""
        except OSError:
            pass
        raise error(f"cannot write in {parent}{ro or ' (no permission)'}", label)


def write_failed(exc: OSError, path: str | os.PathLike, where: str, error: Type[ApoError] | None = None) -> ApoError:
    """The project's error for an output file that could not be written (``exc``)."""
    from .errors import ParameterError

    return (error or ParameterError)(f"cannot write: {exc.strerror or exc}", f"{where} {path}")


def file_sha256(path: str | os.PathLike) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
    """Write ``data`` to ``path`` so that readers see either the old file or the whole new one."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".tmp", dir=p.parent)
    try:
        umask = os.umask(0)
        os.umask(umask)
        os.fchmod(fd, 0o666 & ~umask)  # mkstemp makes 0600; give the file the usual permissions
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, p)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise
    try:  # make the rename durable
        dfd = os.open(p.parent, os.O_RDONLY)
        try:
            os.fsync(dfd)
        finally:
            os.close(dfd)
    except OSError:
        pass


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    atomic_write_bytes(path, text.encode("utf-8"))
