"""The nodes' parameters, in one table each: the nodes declare their parameters from it,
``--help`` prints it, ``config/observer_node.yaml`` and docs/nodes.md are generated from it
(``python -m apo_ros.ros.params --write``; a test keeps them equal). No rclpy import: the
tables are read without ROS.

The observer's gains (matrices, dims, labels) come from the gains file and are documented with
its format (docs/formats.md; GAINS_PARAMS below); the run-time settings a gains file carries
(``observer.*``, ``detection.*``) are in OBSERVER_GAINS_RUNTIME, with the defaults that apply
when the file leaves them out. The same tables give every parameter its descriptor
(``ros2 param describe``: meaning, unit, range, read-only).
"""
from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path

from ..core.evaluator import DetectionSettings
from ..io.gains import RuntimeSettings

_D = DetectionSettings(threshold=())  # the defaults a gains file's detection.* fall back to
_R = RuntimeSettings()
MAX_QOS_DEPTH = 100_000  # qos.depth: more is memory the middleware may hold per topic, not safety


@dataclass(frozen=True)
class NodeParam:
    name: str
    type: type  # bool, int, float, str, list (of str), tuple (of float)
    default: object
    unit: str  # '' when none
    meaning: str
    live: bool = False  # may be changed on the running node (set_parameters)
    bounds: tuple | None = None  # (lowest, highest) it may take, inclusive; None on a side: unbounded
    limits: str = ""  # what it may take, in words (where the bounds cannot say it: > 0, choices)

    @property
    def type_name(self) -> str:
        return {bool: "bool", int: "int", float: "double", str: "string", list: "string[]", tuple: "double[]"}[self.type]

    def default_text(self) -> str:
        if self.type is str:
            return f"'{self.default}'"
        if self.type is list:
            return "[" + ", ".join(f"'{x}'" for x in self.default) + "]"
        if self.type is tuple:
            return "[" + ", ".join(repr(float(x)) for x in self.default) + "]"
        if self.type is bool:
            return "true" if self.default else "false"
        return repr(self.default)


OBSERVER_PARAMS = (
    NodeParam("gains_file", str, "", "",
              "a gains file to load instead of the gains given as parameters; set on the running node, it swaps "
              "the gains at a sample boundary (validated first, same topics; on any error the old ones keep "
              "running)", live=True),
    NodeParam("lifecycle", bool, False, "",
              "run as a managed (lifecycle) node: configure, activate, deactivate, cleanup, shutdown"),
    NodeParam("sources_file", str, "", "",
              "a sources file (docs/formats.md#sources-file): every input, output and theta of the model from the "
              "robot's own topics, any message type and field, at their own rates; '' = the JointState contract "
              "(u, y, theta in the node's namespace)"),
    NodeParam("sources.reliability", str, "best_effort", "",
              "QoS reliability of the source subscriptions: 'best_effort' (receives from reliable and best-effort "
              "publishers alike, as sensor drivers often are) or 'reliable' (only from reliable ones, lost "
              "messages repaired)", limits="'best_effort' or 'reliable'"),
    NodeParam("pairing.max_pending", int, 16384, "stamps",
              "per input topic, its stamps waiting for the other topics; one more drops the one farthest from "
              "their newest stamp (the oldest when a topic falls silent, the newest when one floods or runs ahead); "
              "16384 is 16 s at 1 kHz, as long as qos.depth keeps messages", live=True, bounds=(1, None)),
    NodeParam("diagnostics.period", float, 0.5, "s", "/diagnostics is published on every change and at least this often; "
              "a WARN/ERROR change is held back when one of that level went out less than this long ago (the next "
              "status counts them as 'repeated')", live=True, bounds=(0.0, None), limits="> 0"),
    NodeParam("diagnostics.hold", float, 1.0, "s", "an input anomaly keeps the status at WARN/ERROR for this long",
              live=True, bounds=(0.0, None), limits="> 0"),
    NodeParam("stale_after", float, 0.5, "s", "without a complete sample for this long the status is STALE", live=True,
              bounds=(0.0, None), limits="> 0"),
    NodeParam("messages.max_bytes", int, 0, "bytes",
              "an input message larger than this is dropped before it is decoded (counted as 'oversized'); 0: "
              "from the gains' dims (4 x a full JointState of that size + 4096); with a sources file, 1 MiB",
              bounds=(0, None)),
    NodeParam("qos.depth", int, 16384, "messages",
              "KEEP_LAST depth of the subscriptions to u, y, theta and of the output publishers: the messages the "
              "middleware keeps per topic while the observer is behind, and a writer keeps to repair what the "
              "transport dropped (depth / rate seconds: 16384 is 16 s at 1 kHz; config/fastdds_observer.xml lets "
              "Fast DDS keep that many, its own limits keep 5000); give the publishers of u, y, theta the same "
              "(plant: qos.depth) and a short heartbeat (config/fastdds_plant.xml). Memory: up to this many "
              "messages per input topic, of whatever size arrives - a count, not bytes (docs/nodes.md, "
              "oversized messages; bench/burst_memory.py)", bounds=(1, MAX_QOS_DEPTH)),
    NodeParam("graph.check_period", float, 1.0, "s",
              "how often the observer looks for other nodes publishing on its output topics (ERROR naming them)",
              bounds=(0.0, None), limits="> 0"),
    NodeParam("executor", str, "events", "",
              "'events' (EventsExecutor in our own loop: zero drops up to 4 kHz here) or 'single' "
              "(SingleThreadedExecutor: up to 2 kHz, higher latency)", limits="'events' or 'single'"),
)

OBSERVER_GAINS_RUNTIME = (  # carried by the gains file; -p name:=value overrides the file
    NodeParam("observer.discretization", str, _R.discretization, "",
              "'vertex' (blended per-vertex ZOH, fast) or 'exact' (one matrix exponential per sample)",
              limits="'vertex' or 'exact'"),
    NodeParam("observer.reset_after", float, _R.reset_after, "s", "a longer gap between samples restarts the observer",
              bounds=(0.0, None), limits="> 0"),
    NodeParam("observer.verified_rate", float, _R.verified_rate, "Hz",
              "the sample rate design verified the discrete observer at (0: not recorded); slower stamps are a WARN",
              bounds=(0.0, None)),
    NodeParam("observer.min_rate", float, _R.min_rate, "Hz",
              "the lowest sample rate the observer is certified stable from (0: not recorded)", bounds=(0.0, None)),
    NodeParam("detection.threshold", tuple, (), "input units",
              "one per fault channel: a flag rises when the filtered f_hat exceeds it; none: no flags", live=True,
              limits="one per fault channel, each > 0"),
    NodeParam("detection.release_ratio", float, _D.release_ratio, "",
              "a flag may fall once |eps| < release_ratio * threshold ...", live=True, bounds=(0.0, 1.0),
              limits="> 0 and <= 1"),
    NodeParam("detection.hold_time", float, _D.hold_time, "s", "... for this long without interruption", live=True,
              bounds=(0.0, None)),
    NodeParam("detection.filter_tau", float, _D.filter_tau, "s", "time constant of the low-pass from f_hat to eps (0: none)",
              live=True, bounds=(0.0, None)),
    NodeParam("detection.warmup", float, _D.warmup, "s", "after a (re)start no flag rises for this long", live=True,
              bounds=(0.0, None)),
)

PLANT_PARAMS = (
    NodeParam("model", str, "", "", "plant model file ('' = the package's config/circuit.yaml)"),
    NodeParam("scenario", str, "", "", "scenario file ('' = the paper scenario for the circuit, else the generic one)"),
    NodeParam("rate", float, 0.0, "Hz", "sample rate (0 = the scenario's)", bounds=(0.0, None)),
    NodeParam("duration", float, 0.0, "s", "(0 = the scenario's, < 0 = run until stopped)"),
    NodeParam("seed", int, -1, "", "random seed of d and the sensor noise (-1 = the scenario's)", bounds=(-1, None)),
    NodeParam("noise_std", float, -1.0, "output units", "sensor noise std on y (< 0 = the scenario's)"),
    NodeParam("d_amplitude", float, -1.0, "", "amplitude of the uniform disturbance d (< 0 = the scenario's)"),
    NodeParam("publish_clock", bool, False, "",
              "drive /clock: stamps are sim time from clock_start, and the graph can run on use_sim_time"),
    NodeParam("clock_start", float, 1.0, "s", "first sim-time stamp"),
    NodeParam("realtime_factor", float, 1.0, "", "with publish_clock: samples per wall second = rate * factor",
              bounds=(0.0, None), limits="> 0"),
    NodeParam("wait_for_subscribers", int, 0, "", "start once each of wait_topics has this many subscribers (0: at once)",
              bounds=(0, None)),
    NodeParam("wait_topics", list, ["u", "y", "theta"], "", "the topics wait_for_subscribers counts"),
    NodeParam("wait_timeout", float, 30.0, "s", "give up waiting (exit 1); 0 = wait forever", bounds=(0.0, None)),
    NodeParam("start_delay", float, 0.5, "s",
              "after the subscribers are matched, before the first sample (readers match a little later)",
              bounds=(0.0, None)),
    NodeParam("exit_when_done", bool, True, "", "exit after the last sample"),
    NodeParam("qos.depth", int, 16384, "messages",
              "KEEP_LAST depth of the publishers (u, y, theta, x, f): samples kept for a subscriber that has not "
              "acknowledged them yet, to repair what the transport dropped; 16384 is 16 s at 1 kHz (observer: "
              "qos.depth)", bounds=(1, MAX_QOS_DEPTH)),
)

NODES = {"observer": (OBSERVER_PARAMS, OBSERVER_GAINS_RUNTIME), "plant": (PLANT_PARAMS, ())}

GAINS_PARAMS = (  # the gains' own parameters, by their first name (docs/formats.md#gains-file)
    ("format", "the gains file format (apo_ros/gains/2)"),
    ("observer_type", "'apo' or 'pipo'"),
    ("model", "the model the gains were designed for (name, digest)"),
    ("dims", "sizes: states n, outputs m, inputs p, fault channels p_f, parameters l, vertices h"),
    ("labels", "the labels of the states, inputs, outputs, parameters and fault channels (the messages' name[])"),
    ("theta", "the box of the scheduling parameters (min, max)"),
    ("T1", "decoupling matrix T1 (27)"), ("T2", "decoupling matrix T2 (28)"), ("S", "residual matrix S (29)"),
    ("C", "the output matrix C"), ("K", "per vertex: observer gain K_i"), ("N", "per vertex: N_i = T1 A_i + K_i C (25)"),
    ("L", "per vertex: L_i = N_i T2 - K_i (26)"), ("G", "per vertex: G_i = T1 B_i (16)"), ("F", "per vertex: F_i (n x p_f)"),
    ("U", "the fault law (50): U_i"), ("Gamma", "the fault law (50): Gamma"), ("sigma", "the fault law (50): one sigma per channel"),
    ("KI", "the PIPO fault law: KI_i"),
    ("intersample", "the output motion between samples (docs/estimator.md)"),
    ("design", "provenance of the design: command, date, model file, options, solver, margins, tuning"),
)


def _words(p: NodeParam) -> str:
    """A parameter's unit, range and whether it can change on a running node, in words."""
    live = "live: acts from the next sample" if p.live else "read-only on a running node (restart it)"
    return "; ".join(x for x in (f"unit: {p.unit}" if p.unit else "", p.limits or _bounds_text(p.bounds), live) if x)


def _bounds_text(bounds) -> str:
    if not bounds:
        return ""
    lo, hi = bounds
    if hi is None:
        return f">= {lo}"
    return f"{lo} to {hi}" if lo is not None else f"<= {hi}"


def describe(node: str, name: str) -> tuple[NodeParam | None, str, str]:
    """(the table row or None, description, constraints in words) of a parameter of ``node``,
    for its descriptor: every row of the node's tables, and (observer) the gains' own."""
    own, runtime = NODES[node]
    for p in own + runtime:
        if p.name == name:
            return p, p.meaning, _words(p)
    head = name.split(".", 1)[0]
    for key, meaning in GAINS_PARAMS:
        if key == head and node == "observer":
            return None, f"from the gains file: {meaning}", ("read-only: defines the observer; set gains_file to "
                                                             "load other gains (docs/formats.md#gains-file)")
    return None, "", ""


def parameter_descriptor(node: str, name: str, value_type: int, dynamic: bool = True):
    """The rcl_interfaces ParameterDescriptor of a parameter (``describe``), with the table's range
    where it has one (``value_type``: the ParameterType of its value); ``dynamic``: dynamically
    typed (the observer checks every value's type itself, to name the parameter when it refuses
    one)."""
    from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType

    p, description, constraints = describe(node, name)
    d = ParameterDescriptor(name=name, type=value_type, description=description, additional_constraints=constraints,
                            read_only=not (p is not None and p.live), dynamic_typing=dynamic)
    if p is not None and p.bounds:
        lo, hi = p.bounds
        if value_type == ParameterType.PARAMETER_DOUBLE:
            d.floating_point_range = [FloatingPointRange(from_value=float("-inf") if lo is None else float(lo),
                                                         to_value=float("inf") if hi is None else float(hi), step=0.0)]
        elif value_type == ParameterType.PARAMETER_INTEGER and lo is not None and hi is not None:
            d.integer_range = [IntegerRange(from_value=int(lo), to_value=int(hi), step=1)]
    return d


def help_text(node: str) -> str:
    """What ``<node> --help`` prints: usage and every parameter (name, type, default, meaning)."""
    own, runtime = NODES[node]
    usage = {"observer": "observer --ros-args --params-file GAINS.yaml [--params-file config/observer_node.yaml] "
                         "[-r __ns:=/plant1] [-p name:=value ...]",
             "plant": "plant [--ros-args [-r __ns:=/plant1] [-p name:=value ...]]"}[node]
    lines = [f"usage: {usage}", "", "parameters (name, type, default, unit: meaning; live: set_parameters on the "
             "running node acts from the next sample):"]
    for p in own:
        lines.append(_help_line(p))
    if runtime:
        lines += ["", "from the gains file (override with -p name:=value):"]
        lines += [_help_line(p) for p in runtime]
    lines += ["", "Floats need a decimal point (-p rate:=200.0). Docs: docs/nodes.md."]
    return "\n".join(lines)


def _help_line(p: NodeParam) -> str:
    unit = f" [{p.unit}]" if p.unit else ""
    live = ", live" if p.live else ""
    return f"  {p.name} ({p.type_name}, default {p.default_text()}{live}){unit}: {p.meaning}"


def wants_help(argv: list[str]) -> bool:
    """-h/--help before any --ros-args."""
    args = argv[1:]
    if "--ros-args" in args:
        args = args[:args.index("--ros-args")]
    return "-h" in args or "--help" in args


def _yaml_value(p: NodeParam) -> str:
    if p.type is float:
        return repr(float(p.default))
    return p.default_text()


def observer_node_yaml() -> str:
    """config/observer_node.yaml: every observer node parameter with its meaning, unit and
    default, in the style of robot_localization's params/ekf.yaml."""
    out = ["# apo_ros observer: the node's own parameters, each with its default. Generated from",
           "# apo_ros/ros/params.py (python -m apo_ros.ros.params --write); a test keeps them equal.",
           "#",
           "#   ros2 run apo_ros observer --ros-args --params-file GAINS.yaml --params-file config/observer_node.yaml",
           "#",
           "# The gains (matrices, dims, labels) are in the gains file `design` writes (docs/formats.md);",
           "# so are its run-time settings, listed at the end of this file as comments with their",
           "# defaults (they apply when the gains file leaves them out; -p name:=value overrides).",
           "/**:", "  ros__parameters:"]
    groups: dict[str, list[NodeParam]] = {}
    for p in OBSERVER_PARAMS:
        head, _, _ = p.name.rpartition(".")
        groups.setdefault(head, []).append(p)
    for head, params in groups.items():
        indent = "    "
        if head:
            out.append(f"{indent}{head}:")
            indent += "  "
        for p in params:
            unit = f" [{p.unit}]" if p.unit else ""
            live = " Live." if p.live else ""
            out.append(f"{indent}# {p.meaning}{unit}. Default {p.default_text()}.{live}")
            out.append(f"{indent}{p.name.rpartition('.')[2]}: {_yaml_value(p)}")
    out.append("    # From the gains file:")
    for p in OBSERVER_GAINS_RUNTIME:
        unit = f" [{p.unit}]" if p.unit else ""
        out.append(f"    #   {p.name} ({p.type_name}, default {p.default_text()}){unit}: {p.meaning}")
    return "\n".join(out) + "\n"


def nodes_markdown_table(node: str) -> str:
    """The parameter table of docs/nodes.md for one node."""
    own, runtime = NODES[node]
    rows = ["| parameter | type | default | unit | range | live | meaning |", "| --- | --- | --- | --- | --- | --- | --- |"]
    for p in own + runtime:
        rows.append(f"| `{p.name}` | {p.type_name} | `{p.default_text()}` | {p.unit} | {p.limits or _bounds_text(p.bounds)} "
                    f"| {'yes' if p.live else ''} | {p.meaning} |")
    return "\n".join(rows)


OBSERVER_NODE_YAML = Path(__file__).resolve().parents[2] / "config" / "observer_node.yaml"

if __name__ == "__main__":
    if "--write" in sys.argv:
        OBSERVER_NODE_YAML.write_text(observer_node_yaml())
        print(f"wrote {OBSERVER_NODE_YAML}")
    else:
        print(observer_node_yaml(), end="")
