"""The topic contract (no heavy imports: bag tools and the player read it without the maths):
the topic names under an observer's namespace and the message type of each. docs/nodes.md
describes every topic."""
from __future__ import annotations

TOPICS = ("u", "y", "theta")
OUTPUT_TOPICS = ("x_hat", "residual", "f_hat")
FAULT_STATE = "fault_state"  # per sample, with detection thresholds: eps, threshold and flag per fault channel
PLANT_TOPICS = ("u", "y", "theta", "x", "f")
VECTOR_TYPE = "sensor_msgs/msg/JointState"  # every vector topic of the contract
DIAGNOSTICS = "/diagnostics"
DIAGNOSTICS_TYPE = "diagnostic_msgs/msg/DiagnosticArray"


def in_namespace(topic: str, namespace: str) -> bool:
    """Whether ``topic`` (e.g. /plant1/f_hat) lies directly in ``namespace`` ('' or '/': any)."""
    namespace = namespace.rstrip("/")
    return not namespace or topic.rpartition("/")[0] == namespace


def expected_type(topic: str) -> str | None:
    """The message type the topic contract gives ``topic`` (``/ns/u`` ... ``/ns/fault_state``:
    JointState; /diagnostics: DiagnosticArray), None for a topic outside it."""
    if topic == DIAGNOSTICS:
        return DIAGNOSTICS_TYPE
    return VECTOR_TYPE if topic.rpartition("/")[2] in PLANT_TOPICS + OUTPUT_TOPICS + (FAULT_STATE,) else None
