"""``plant`` node: the plant simulation core on a timer, publishing u, y, θ, x and f.

    ros2 run apo_ros plant [--ros-args -p scenario:=my.yaml -p rate:=1000.0 -p publish_clock:=true]

Parameters: the table PLANT_PARAMS in apo_ros/ros/params.py (``plant --help``, docs/nodes.md).

Without /clock the stamps are wall time, evenly spaced: t0 + k / rate. Samples are produced
against the steady clock (several per timer tick when the timer is late), so the average rate
is exact whatever the timer jitter.
"""
from __future__ import annotations

import sys
import time

from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy, HistoryPolicy
from rosgraph_msgs.msg import Clock as ClockMsg

from ..errors import ParameterError
from ..core.model import load_model
from ..io.paths import config_file
from ..sim.scenario import ScenarioStream, load_scenario
from .messages import PLANT_TOPICS, VectorPublisher, checked_depth, deliver_last, ns_to_stamp, use_profiles, vector_qos
from .params import PLANT_PARAMS, help_text, parameter_descriptor, wants_help
from .spinning import guarded, run_node, spin_events

BLOCK = 64


class PlantNode(Node):
    def __init__(self, **kw):
        super().__init__("plant", **kw)
        p = {q.name: self._declare(q.name, q.default) for q in PLANT_PARAMS}
        model_path = p["model"] or str(config_file("circuit.yaml"))
        self.model = load_model(model_path)
        sc = load_scenario(p["scenario"] or None, self.model)
        sc = sc.with_(rate=p["rate"] if p["rate"] > 0 else None, seed=p["seed"] if p["seed"] >= 0 else None,
                      noise_std=p["noise_std"] if p["noise_std"] >= 0 else None,
                      d_amplitude=p["d_amplitude"] if p["d_amplitude"] >= 0 else None)
        self.forever = p["duration"] < 0
        if p["duration"] > 0:
            sc = sc.with_(duration=p["duration"])
        self.sc = sc
        self.n_total = None if self.forever else sc.n_samples
        self.publish_clock = bool(p["publish_clock"])
        self.factor = float(p["realtime_factor"]) if self.publish_clock else 1.0
        if not self.factor > 0:
            raise ParameterError(f"must be > 0, got {self.factor}", "parameter 'realtime_factor'")
        self.clock_start_ns = int(round(p["clock_start"] * 1e9))
        self.wait_for = int(p["wait_for_subscribers"])
        self.wait_timeout = float(p["wait_timeout"])
        self.wait_topics = list(p["wait_topics"])
        self.start_delay = float(p["start_delay"])
        self._matched_at = None
        self.failed = 0
        self.exit_when_done = bool(p["exit_when_done"])
        lab = self.model.labels
        self.labels = {"u": lab.inputs, "y": lab.outputs, "theta": tuple(q.name for q in self.model.parameters),
                       "x": lab.states, "f": lab.faults}
        qos = vector_qos(checked_depth(p["qos.depth"]))
        self.pub = {t: VectorPublisher(self, t, self.labels[t], qos) for t in PLANT_TOPICS}
        if self.publish_clock:
            qos = QoSProfile(depth=10, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE)
            self.clock_pub = self.create_publisher(ClockMsg, "/clock", qos)
        self.stream = None
        self.k = 0
        self.block = None
        self.started = None
        self.done = False
        self.wait_since = time.monotonic()
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        period = min(0.001, 1.0 / (sc.rate * self.factor))
        self.timer = self.create_timer(period, guarded(self.context, self._tick), clock=steady)
        self.get_logger().info(
            f"plant '{self.model.name}' (digest {self.model.digest[:12]}), scenario '{sc.name}': {sc.rate:g} Hz, "
            f"{'forever' if self.forever else f'{sc.duration:g} s'}, noise std {sc.noise_text}, seed {sc.seed}"
            + (f", sim time x{self.factor:g}" if self.publish_clock else ""))

    def _declare(self, name: str, default):
        """A parameter of the table, with its descriptor (meaning, unit, range, read-only: the
        plant takes no change while it runs)."""
        kind = Parameter.Type.from_parameter_value(default).value
        return self.declare_parameter(name, default, parameter_descriptor("plant", name, kind, dynamic=False)).value

    def _ready(self) -> bool:
        if self.wait_for <= 0:
            return True
        # matched subscriptions of our own publishers (DDS endpoint matching), not the graph
        # view: a reader the graph already lists may not be matched yet and would miss samples
        have = min(self.pub[t].pub.get_subscription_count() if t in self.pub else self.count_subscribers(t)
                   for t in self.wait_topics)
        if have >= self.wait_for:
            if self._matched_at is None:
                self._matched_at = time.monotonic()
            return time.monotonic() - self._matched_at >= self.start_delay
        if self.wait_timeout > 0 and time.monotonic() - self.wait_since > self.wait_timeout:
            self.get_logger().error(f"no {self.wait_for} subscriber(s) on {', '.join(self.wait_topics)} "
                                    f"after {self.wait_timeout:g} s")
            self.failed = 1
        return False

    def _tick(self) -> None:
        if self.done:
            return
        if self.started is None:
            if not self._ready():
                return
            t0 = self.clock_start_ns if self.publish_clock else self.get_clock().now().nanoseconds
            self.stream = ScenarioStream(self.model, self.sc, t0_ns=t0)
            self.started = time.monotonic()
            self.get_logger().info(f"first sample stamp {t0}")
        due = int((time.monotonic() - self.started) * self.sc.rate * self.factor) + 1
        if self.n_total is not None:
            due = min(due, self.n_total)
        for _ in range(min(due - self.k, 1000)):
            self._publish_one()
        if self.n_total is not None and self.k >= self.n_total:
            self.done = True
            self.get_logger().info(f"done: {self.k} samples")

    def _publish_one(self) -> None:
        i = self.k % BLOCK
        if i == 0:
            self.block = self.stream.next_block(BLOCK)
        b = self.block
        stamp = int(b.t_ns[i])
        if self.publish_clock:
            self.clock_pub.publish(ClockMsg(clock=ns_to_stamp(stamp)))
        for topic, values in (("u", b.u), ("y", b.y), ("theta", b.theta), ("x", b.x), ("f", b.f)):
            self.pub[topic].publish(stamp, values[i])  # u, y, theta first: the observer waits for them
        self.k += 1


def _run(node: PlantNode) -> int:
    spin_events(node, lambda: not (node.done and node.exit_when_done) and not node.failed)
    if node.done:  # let the last samples reach every reliable reader before leaving
        deliver_last([pub.pub for pub in node.pub.values()])
    return node.failed


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv if argv is None else argv
    if wants_help(argv):
        print(help_text("plant"))
        return 0
    use_profiles("fastdds_plant.xml")  # writers with a 100 ms heartbeat
    return run_node(argv, PlantNode, _run)


if __name__ == "__main__":
    sys.exit(main())
