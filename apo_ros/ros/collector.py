"""A node that collects one plant namespace's topics (plant and observer) by stamp, plus the
observer's /diagnostics: what the demo shows live and computes its metrics from, and what the
integration tests check."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from sensor_msgs.msg import JointState

from .messages import DIAGNOSTICS_QOS, OBSERVER_TOPICS, PLANT_TOPICS, VECTOR_QOS, from_msg, stamp_to_ns


@dataclass
class DiagRecord:
    stamp_ns: int
    level: int
    message: str
    values: dict


@dataclass
class Collected:
    """Arrays aligned on the stamps every listed topic has."""

    t_ns: np.ndarray
    data: dict = field(default_factory=dict)


class Collector(Node):
    def __init__(self, namespace: str = "", topics=PLANT_TOPICS + OBSERVER_TOPICS, name: str = "collector", **kw):
        super().__init__(name, namespace=namespace or None, **kw)
        self.ns = self.get_namespace().rstrip("/")
        self.samples: dict[str, dict[int, np.ndarray]] = {t: {} for t in topics}
        self.labels: dict[str, list[str]] = {}
        self.counts = {t: 0 for t in topics}
        self.diagnostics: list[DiagRecord] = []
        self.fault_state: dict[int, tuple[np.ndarray, np.ndarray]] = {}  # stamp -> (thresholds, flags)
        self.subscriptions_by_topic = {t: self.create_subscription(JointState, t, self._cb(t), VECTOR_QOS) for t in topics}
        self.create_subscription(DiagnosticArray, "/diagnostics", self._diag, DIAGNOSTICS_QOS)

    def _cb(self, topic: str):
        store = self.samples[topic]

        def cb(msg: JointState) -> None:
            stamp, values, names = from_msg(msg)
            store[stamp] = values
            if topic == "fault_state":  # eps in position[], thresholds in velocity[], flags in effort[]
                self.fault_state[stamp] = (np.asarray(msg.velocity, float), np.asarray(msg.effort, float))
            self.counts[topic] += 1
            if topic not in self.labels:
                self.labels[topic] = names
        return cb

    def _diag(self, msg: DiagnosticArray) -> None:
        for st in msg.status:
            if not st.name.endswith(f": {self.ns or '/'}"):
                continue  # another namespace's observer
            self.diagnostics.append(DiagRecord(stamp_to_ns(msg.header.stamp), st.level[0] if isinstance(st.level, bytes) else int(st.level),
                                               st.message, {kv.key: kv.value for kv in st.values}))

    def matched(self, topics) -> bool:
        """Every one of ``topics`` has a matched publisher (DDS endpoint matching is done)."""
        return all(self.subscriptions_by_topic[t].get_publisher_count() >= 1 for t in topics)

    def latest(self, topic: str):
        store = self.samples[topic]
        if not store:
            return None
        k = max(store)
        return k, store[k]

    def collected(self, topics) -> Collected:
        common = None
        for t in topics:
            keys = set(self.samples[t])
            common = keys if common is None else common & keys
        t_ns = np.array(sorted(common or []), dtype=np.int64)
        return Collected(t_ns, {t: np.array([self.samples[t][k] for k in t_ns]) for t in topics})


def flags_from_diagnostics(diags: list[DiagRecord], labels: list[str], t_ns: np.ndarray) -> np.ndarray:
    """Per-sample fault flags reconstructed from the (on-change) diagnostics stream."""
    flags = np.zeros((len(t_ns), len(labels)), dtype=bool)
    if not diags:
        return flags
    recs = sorted((d for d in diags if "fault." + labels[0] in d.values), key=lambda d: d.stamp_ns)
    stamps = np.array([d.stamp_ns for d in recs], dtype=np.int64)
    for j, lab in enumerate(labels):
        vals = np.array([d.values.get(f"fault.{lab}") == "true" for d in recs])
        idx = np.searchsorted(stamps, t_ns, side="right") - 1
        ok = idx >= 0
        flags[ok, j] = vals[idx[ok]]
    return flags
