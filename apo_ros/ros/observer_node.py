"""``observer`` node: u, y, θ in; x_hat, residual, f_hat and /diagnostics out.

    ros2 run apo_ros observer --ros-args --params-file config/circuit_apo.yaml [-r __ns:=/plant1]

The gains come from the parameters (a gains file written by ``design``); they are validated at
start-up and a bad one ends the process with exit code 2 and the parameter's name. The node's
own parameters: the table OBSERVER_PARAMS in apo_ros/ros/params.py (``observer --help``,
config/observer_node.yaml, docs/nodes.md).

Every message is handled inside the pipeline's guard: a bad message is rejected and reported,
never fatal. Health timers run on the steady clock, so STALE is reported under use_sim_time too.
"""
from __future__ import annotations

import sys

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.clock import Clock, ClockType
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState

from ..errors import ParameterError
from ..io.gains import gains_from_flat
from ..core.pipeline import FAULT_STATE, LEVEL_NAMES, EstimatorPipeline, PipelineSettings, status_name
from ..io.cdr import FaultStateEncoder, JointStateEncoder, decode_joint_state
from .messages import DIAGNOSTICS_QOS, VECTOR_QOS, VectorPublisher, ns_to_stamp
from .params import OBSERVER_PARAMS, help_text, wants_help
from .spinning import run_node, spin_events

NODE_PARAMS = {p.name for p in OBSERVER_PARAMS} | {"use_sim_time"}  # not part of the gains


def _param_values(node: Node) -> dict:
    out = {}
    for name, p in node.get_parameters_by_prefix("").items():
        if name in NODE_PARAMS or p.type_ == Parameter.Type.NOT_SET:
            continue
        v = p.value
        if p.type_ in (Parameter.Type.DOUBLE_ARRAY, Parameter.Type.INTEGER_ARRAY, Parameter.Type.STRING_ARRAY,
                       Parameter.Type.BOOL_ARRAY, Parameter.Type.BYTE_ARRAY):
            v = list(v)
        out[name] = v
    return out


class ObserverNode(Node):
    def __init__(self, **kw):
        super().__init__("observer", automatically_declare_parameters_from_overrides=True, **kw)
        gf = gains_from_flat(_param_values(self))
        self.gains_file = gf
        g = gf.gains
        self.options = {p.name: self._param(p.name, p.default) for p in OBSERVER_PARAMS}
        settings = PipelineSettings(
            max_pending=self.options["pairing.max_pending"],
            event_hold=self.options["diagnostics.hold"],
            stale_after=self.options["stale_after"],
        )
        self.pipeline = EstimatorPipeline(g, gf.detection, gf.runtime.discretization, gf.runtime.reset_after, settings)
        out = self.pipeline.output_labels
        self.pub_x = VectorPublisher(self, "x_hat", out["x_hat"])
        self.pub_r = VectorPublisher(self, "residual", out["residual"])
        self.pub_f = VectorPublisher(self, "f_hat", out["f_hat"])
        self.pub_state = None
        if gf.detection is not None:  # the evaluator per sample, for plots (Foxglove: docs/view.md)
            self.pub_state = self.create_publisher(JointState, FAULT_STATE, VECTOR_QOS)
            self.state_encoder = FaultStateEncoder(out["f_hat"], gf.detection.threshold)
        self.diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", DIAGNOSTICS_QOS)
        for topic in ("u", "y", "theta"):
            self.create_subscription(JointState, topic, self._callback(topic), VECTOR_QOS, raw=True)
        self.status_name = status_name(self.get_namespace())
        self.hardware_id = gf.model.name or str(gf.provenance.get("model_name", "plant"))
        self._last_reported = None
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(self.options["diagnostics.period"], lambda: self.publish_diagnostics(force=True), clock=steady)
        kind = g.kind.upper()
        det = "thresholds " + ", ".join(f"{t:.4g}" for t in gf.detection.threshold) if gf.detection else "no thresholds"
        self.get_logger().info(f"{kind} observer ready: n={g.n} m={g.m} p={g.p} p_f={g.pf} h={g.h}, "
                               f"{gf.runtime.discretization} discretisation, {det}; designed for model "
                               f"'{gf.model.name or '?'}' (digest {gf.model.digest[:12] or 'not recorded'})")
        self.publish_diagnostics(force=True)

    def _param(self, name: str, default):
        if not self.has_parameter(name):
            self.declare_parameter(name, default)
        value = self.get_parameter(name).value
        if type(value) is not type(default):
            raise ParameterError(f"must be {type(default).__name__}, got {value!r}", f"parameter '{name}'")
        return value

    def _callback(self, topic: str):
        pipeline = self.pipeline
        pub_state = self.pub_state
        state_encoder = self.state_encoder if pub_state is not None else None
        labels = pipeline.checker.labels[topic]
        layout = JointStateEncoder(labels, len(labels))  # the layout the plant sends: decoded in place

        def cb(data: bytes) -> None:
            try:
                fast = layout.decode(data)
                if fast is not None:
                    stamp, values = fast
                    names = ()  # the labels were the expected ones, byte for byte
                else:
                    stamp, values, names = decode_joint_state(data)
            except Exception as exc:  # a message we cannot even read
                pipeline.reject(topic, f"unreadable message ({exc})")
                self.publish_diagnostics()
                return
            step = pipeline.push(topic, stamp, values, names)
            for out in step.outputs:
                self.pub_f.publish(out.stamp_ns, out.f_hat)  # the estimate first: it is what users wait for
                self.pub_r.publish(out.stamp_ns, out.r)
                self.pub_x.publish(out.stamp_ns, out.x_hat)
                if pub_state is not None:
                    pub_state.publish(state_encoder.encode(out.stamp_ns, out.eps, out.flags))
            if step.report:
                self.publish_diagnostics()
        return cb

    def publish_diagnostics(self, force: bool = False) -> None:
        """On every change of level or message, and periodically (force)."""
        level, message = self.pipeline.health()
        key = (level, message if level != 3 else "stale")
        if not force and key == self._last_reported:
            return
        self._last_reported = key
        kv = self.pipeline.key_values()
        arr = DiagnosticArray()
        out = self.pipeline.last_output
        arr.header.stamp = ns_to_stamp(out.stamp_ns) if out is not None else self.get_clock().now().to_msg()
        st = DiagnosticStatus(level=bytes([level]), name=self.status_name, message=message, hardware_id=self.hardware_id)
        st.values = [KeyValue(key=k, value=v) for k, v in kv]
        arr.status = [st]
        self.diag_pub.publish(arr)
        if level >= 2 and not force:
            self.get_logger().warn(f"{LEVEL_NAMES[level]}: {message}", throttle_duration_sec=1.0)


def spin(node: Node, executor_name: str) -> None:
    if executor_name == "events":
        spin_events(node)
    else:
        ex = SingleThreadedExecutor(context=node.context)
        ex.add_node(node)
        try:
            ex.spin()
        except Exception:
            if rclpy.ok(context=node.context):
                raise  # a shutdown in the middle of a callback is a shutdown, anything else is not


def _run(node: ObserverNode) -> int:
    executor = node.options["executor"]
    if executor not in ("single", "events"):
        raise ParameterError(f"must be 'single' or 'events', got {executor!r}", "parameter 'executor'")
    spin(node, executor)
    return 0


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv if argv is None else argv
    if wants_help(argv):
        print(help_text("observer"))
        return 0
    return run_node(argv, ObserverNode, _run)


if __name__ == "__main__":
    sys.exit(main())
