"""Sources files read and checked against the messages: what ``observer -p sources_file:=`` and
``offline --sources`` load (core/sources.py holds the format and the sample rule).

``load_sources(path, labels)`` parses and checks the file against the model's labels;
``topic_readers(sm, definition)`` builds one ``FieldReader`` per topic from the message
definitions - those installed with rclpy (``installed_definition``, the live node) or those a
bag's schemas carry (offline: a bag decodes by its own schema, not by an installed type) - and
turns every problem into a SourcesError naming the file, the signal and the culprit (a field the
type does not have, an unknown type, a malformed path).
"""
from __future__ import annotations

from pathlib import Path
from typing import Callable, Sequence

from ..core.sources import SourceMap, SourcesError, sources_from_dict
from ..errors import BagError
from .fields import FieldReader
from ..files import ANY_YAML, load_yaml
from .msgdef import MsgDefError, parse, resolve

__all__ = ["load_sources", "topic_readers", "installed_definition", "sources_topics"]


def load_sources(path: str | Path, labels: dict[str, Sequence[str]]) -> SourceMap:
    """A sources file (format ``apo_ros/sources/1``) for a model with ``labels`` (inputs, outputs,
    parameters); SourcesError naming the file and the field."""
    doc = load_yaml(path, SourcesError, ANY_YAML)
    return sources_from_dict(doc, labels, str(path))


def sources_topics(path: str | Path) -> list[str]:
    """The topics a sources file reads (``record --sources``): the file checked as it stands,
    without a model (every signal taken as it is labelled)."""
    doc = load_yaml(path, SourcesError, ANY_YAML)
    sig = doc.get("signals") if isinstance(doc, dict) else None
    labels = {"inputs": [str(k) for k in sig]} if isinstance(sig, dict) else {}
    return list(sources_from_dict(doc, labels, str(path)).topics)


def installed_definition(type_name: str) -> str:
    """The ros2msg text of an installed message type (its .msg files under the ament prefixes):
    what a live subscription decodes by. SourcesError when the type is not installed."""
    from .bag import message_definition

    try:
        return message_definition(type_name)
    except BagError as exc:
        pkg = type_name.split("/")[0]
        raise SourcesError(f"unknown message type {type_name} ({exc.message}; a ROS 2 message package is installed "
                           f"with its ros-jazzy-{pkg.replace('_', '-')} wheel)", "type") from None


def topic_readers(sm: SourceMap, definition: Callable[[str, str], str]) -> dict[str, FieldReader]:
    """A FieldReader per topic of ``sm``; ``definition(topic, type_name)`` gives the ros2msg text."""
    out = {}
    for topic, plan in sm.topics.items():
        first = plan.signals[0]
        where = f"{sm.source}: signals.{first.label}"
        try:
            text = definition(topic, plan.type)
        except SourcesError as exc:
            raise SourcesError(exc.message, where) from None
        except BagError as exc:
            raise SourcesError(exc.message, where) from None
        try:
            types = parse(text, plan.type)
        except MsgDefError as exc:
            raise SourcesError(f"the definition of {plan.type} does not parse: {exc}", where) from None
        for s in plan.signals:  # each path on its own first, so that the error names its signal
            try:
                resolve(types, plan.type, s.field)
            except MsgDefError as exc:
                raise SourcesError(f"field {s.field!r} on {topic}: {exc}", f"{sm.source}: signals.{s.label}") from None
        out[topic] = FieldReader(types, plan.type, plan.paths)
    return out
