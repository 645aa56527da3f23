"""The topic contract, and the one place where messages become arrays and back.

Every vector topic is ``sensor_msgs/JointState``: a header stamp plus a labelled float vector
(``name[]`` = labels, ``position[]`` = values; ``velocity`` and ``effort`` stay empty). It is a
standard type every ROS tool can show and record, it carries the stamp the observer pairs by,
and its labels say what each entry is. (``std_msgs/Float64MultiArray`` has no header; fixed-size
geometry types do not fit n, m, p.)

Per plant namespace:          published by     labels
  u        inputs [model units]   plant        model labels.inputs
  y        outputs                plant        labels.outputs
  theta    scheduling parameters  plant        labels.parameters
  x        true state (evaluation)  plant      labels.states
  f        true fault (evaluation)  plant      labels.faults
  x_hat    state estimate         observer     labels.states
  residual r = S (y - C x_hat)    observer     r1 .. rm
  f_hat    fault estimate         observer     labels.faults
  fault_state  evaluator per sample  observer  labels.faults: position[] = eps (the filtered
           f_hat the flags compare), velocity[] = thresholds, effort[] = flag (1.0 / 0.0);
           published only when the gains have detection thresholds
/diagnostics  diagnostic_msgs/DiagnosticArray   observer
/clock        rosgraph_msgs/Clock               plant, when it drives sim time

u, y, theta, x and f of one sample share one header stamp; the observer stamps x_hat, residual
and f_hat with the stamp of the sample they come from. The nodes' per-sample path reads and
writes the CDR bytes directly (apo_ros/cdr.py, byte-identical to rclpy's messages - a test
compares them with what a live publisher sends): a third of the cost of message objects.
QoS: RELIABLE, KEEP_LAST(16384), VOLATILE for the vector topics (no sample is dropped at the
rates this package runs, nor behind a burst of large messages; equal results live and offline
rely on it); /diagnostics RELIABLE, KEEP_LAST(10). The plant's and the observer's writers send a
heartbeat every 100 ms (config/fastdds_plant.xml, config/fastdds_observer.xml: ``use_profiles``),
so that a sample the transport dropped is asked for again within 0.1 s instead of 3 s.
"""
from __future__ import annotations

import os
import time

import numpy as np
from builtin_interfaces.msg import Time
from rclpy.duration import Duration
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState

from ..errors import ParameterError, quote
from ..io.cdr import JOINT_STATE, JointStateEncoder
from ..core.topics import FAULT_STATE, OUTPUT_TOPICS, in_namespace
from .params import MAX_QOS_DEPTH

DEFAULT_QOS_DEPTH = 16384  # 16 s at 1 kHz: what a writer keeps to repair what a burst made the transport drop


def vector_qos(depth: int = DEFAULT_QOS_DEPTH) -> QoSProfile:
    """The QoS of every vector topic (JointState): reliable, volatile, KEEP_LAST(``depth``)."""
    return QoSProfile(depth=depth, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)


def checked_depth(value) -> int:
    """The nodes' ``qos.depth`` parameter: an int in [1, MAX_QOS_DEPTH], else ParameterError."""
    if isinstance(value, bool) or not isinstance(value, int) or not 1 <= value <= MAX_QOS_DEPTH:
        raise ParameterError(f"must be an integer from 1 to {MAX_QOS_DEPTH}, got {quote(value)}", "parameter 'qos.depth'")
    return value


VECTOR_QOS = vector_qos()
SOURCE_MAX_BYTES = 1 << 20  # a source message larger than this is dropped before it is read (messages.max_bytes 0)


def source_qos(depth: int, reliability: str) -> QoSProfile:
    """The QoS of a sources file's subscriptions: KEEP_LAST(``depth``), volatile, best effort (the
    default: it matches reliable and best-effort publishers) or reliable."""
    if reliability not in ("best_effort", "reliable"):
        raise ParameterError(f"must be 'best_effort' or 'reliable', got {quote(reliability)}",
                             "parameter 'sources.reliability'")
    rel = ReliabilityPolicy.BEST_EFFORT if reliability == "best_effort" else ReliabilityPolicy.RELIABLE
    return QoSProfile(depth=depth, history=HistoryPolicy.KEEP_LAST, reliability=rel,
                      durability=DurabilityPolicy.VOLATILE)


def message_class(type_name: str, where: str = "type"):
    """The rclpy class of a message type 'pkg/msg/Name'; SourcesError when it is not installed."""
    import importlib

    from ..core.sources import SourcesError

    parts = type_name.split("/")
    if len(parts) == 2:
        parts = [parts[0], "msg", parts[1]]
    try:
        mod = importlib.import_module(f"{parts[0]}.{parts[1]}")
        return getattr(mod, parts[2])
    except (ImportError, AttributeError, IndexError, ValueError):
        raise SourcesError(f"message type {type_name} is not installed (its Python package: ros-jazzy-"
                           f"{parts[0].replace('_', '-')})", where) from None
FINAL_ACK_TIMEOUT = 5.0  # [s] > Fast DDS's default writer heartbeat period (3 s): a lost last message is asked for again


def use_profiles(file_name: str, qos_from_xml: bool = False) -> bool:
    """Before ROS starts: Fast DDS's default profiles from config/``file_name``, unless
    FASTRTPS_DEFAULT_PROFILES_FILE (or FASTDDS_DEFAULT_PROFILES_FILE) names a file of the
    user's own, which then wins. ``qos_from_xml`` also sets RMW_FASTRTPS_USE_QOS_FROM_XML=1
    (unless set), so that rmw keeps the file's memory policies; depth, reliability and
    durability still come from the node's QoS profiles. Whether the file was taken."""
    from ..io.paths import config_file

    xml = config_file(file_name)
    if not xml.exists() or os.environ.get("FASTRTPS_DEFAULT_PROFILES_FILE") or \
            os.environ.get("FASTDDS_DEFAULT_PROFILES_FILE"):
        return False
    os.environ["FASTRTPS_DEFAULT_PROFILES_FILE"] = str(xml)
    if qos_from_xml:
        os.environ.setdefault("RMW_FASTRTPS_USE_QOS_FROM_XML", "1")
    return True


def deliver_last(publishers, timeout: float = FINAL_ACK_TIMEOUT) -> bool:
    """Before a publishing node leaves: wait, ``timeout`` seconds in all, until every reliable
    reader has acknowledged everything ``publishers`` sent. A last message the transport dropped
    is repaired only once the writer's next heartbeat (every 3 s with Fast DDS's defaults) makes
    the reader ask for it, so a shorter wait can lose it. Whether all were acknowledged."""
    end = time.monotonic() + timeout
    ok = True
    for pub in publishers:
        left = max(0.0, end - time.monotonic())
        ok = pub.wait_for_all_acked(Duration(nanoseconds=int(left * 1e9))) and ok
    return ok
DIAGNOSTICS_QOS = QoSProfile(depth=10, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.VOLATILE)
PLANT_TOPICS = ("u", "y", "theta", "x", "f")
OBSERVER_TOPICS = OUTPUT_TOPICS + (FAULT_STATE,)
DIAGNOSTICS = "/diagnostics"


def is_apo_topic(name: str, types: list[str], namespace: str = "") -> bool:
    """Whether a discovered topic is one ``record`` and ``view`` take by default: /diagnostics,
    and every vector topic of the contract (JointState) in ``namespace`` ('' or '/': every
    namespace)."""
    if name == DIAGNOSTICS:
        return True
    base = name.rpartition("/")[2]
    return in_namespace(name, namespace) and base in PLANT_TOPICS + OBSERVER_TOPICS and JOINT_STATE in types


def subscription_qos(name: str, offered: list, depth: int = DEFAULT_QOS_DEPTH) -> QoSProfile:
    """The QoS a raw listener (``record``, ``view``) subscribes to a topic with: the reliability
    and durability its first publisher offers, a deep queue (``depth``; /diagnostics as published)."""
    return QoSProfile(depth=DIAGNOSTICS_QOS.depth if name == DIAGNOSTICS else depth,
                      reliability=offered[0].reliability, durability=offered[0].durability)


def stamp_to_ns(stamp) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def ns_to_stamp(ns: int) -> Time:
    return Time(sec=int(ns // 1_000_000_000), nanosec=int(ns % 1_000_000_000))


def to_msg(stamp_ns: int, values: np.ndarray, labels, frame_id: str = "") -> JointState:
    msg = JointState()
    msg.header.stamp = ns_to_stamp(stamp_ns)
    msg.header.frame_id = frame_id
    msg.name = list(labels)
    msg.position = np.asarray(values, dtype=float).tolist()
    return msg


def from_msg(msg: JointState) -> tuple[int, np.ndarray, list[str]]:
    """(stamp_ns, values, labels) of a vector message."""
    return stamp_to_ns(msg.header.stamp), np.asarray(msg.position, dtype=float), list(msg.name)


class VectorPublisher:
    """Publishes one labelled vector topic of fixed size as CDR bytes encoded by apo_ros.io.cdr
    (byte-identical to what rclpy would send; skips building a message object per sample)."""

    def __init__(self, node, topic: str, labels, qos=VECTOR_QOS):
        self.pub = node.create_publisher(JointState, topic, qos)
        self.encoder = JointStateEncoder(list(labels), len(labels))

    def publish(self, stamp_ns: int, values: np.ndarray) -> None:
        self.pub.publish(self.encoder.encode(int(stamp_ns), values))


# ----------------------------------------------------------------------------------------------
# QoS <-> the rosbag2 (metadata version 9) dictionaries

_INFINITE_NS = 9223372036854775807


def _dur(d) -> dict:
    ns = d.nanoseconds if hasattr(d, "nanoseconds") else int(d)
    if ns >= _INFINITE_NS or ns <= 0 and ns != 0:
        return {"sec": 9223372036, "nsec": 854775807}
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def qos_to_dict(q: QoSProfile) -> dict:
    def name(e) -> str:
        return e.name.lower().replace("rmw_qos_policy_", "") if hasattr(e, "name") else str(e)

    return {
        "history": name(q.history), "depth": int(q.depth), "reliability": name(q.reliability),
        "durability": name(q.durability), "deadline": _dur(q.deadline), "lifespan": _dur(q.lifespan),
        "liveliness": name(q.liveliness), "liveliness_lease_duration": _dur(q.liveliness_lease_duration),
        "avoid_ros_namespace_conventions": bool(q.avoid_ros_namespace_conventions),
    }


def qos_from_dicts(profiles: list, default: QoSProfile = VECTOR_QOS) -> QoSProfile:
    """The QoS to publish a recorded topic with: the first offered profile (reliability,
    durability, history, depth); anything unreadable falls back to ``default``."""
    if not profiles or not isinstance(profiles[0], dict):
        return default
    d = profiles[0]
    try:
        rel = ReliabilityPolicy.BEST_EFFORT if str(d.get("reliability", "")).lower() in ("best_effort", "2") else ReliabilityPolicy.RELIABLE
        dur = DurabilityPolicy.TRANSIENT_LOCAL if str(d.get("durability", "")).lower() in ("transient_local", "1") else DurabilityPolicy.VOLATILE
        hist = HistoryPolicy.KEEP_ALL if str(d.get("history", "")).lower() in ("keep_all", "2") else HistoryPolicy.KEEP_LAST
        depth = int(d.get("depth", default.depth)) or default.depth
        return QoSProfile(depth=max(1, min(depth, 100000)), history=hist, reliability=rel, durability=dur)
    except (TypeError, ValueError):
        return default
