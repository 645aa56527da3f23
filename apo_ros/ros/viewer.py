"""``view`` (live): every apo topic of every namespace found (or of ``--namespace``) and
/diagnostics, subscribed raw - no decode - and served on the Foxglove WebSocket server
(apo_ros.view.server) with the exact CDR bytes and their ros2msg schemas.

Topics are discovered as they appear (every 0.5 s, the recorder's rule: messages.is_apo_topic)
and subscribed with the reliability and durability their publishers offer; a new topic becomes
a new channel for the clients. Log time = the time the message was received (the middleware's
message info), as Foxglove shows live data. No executor: messages are drained from a wait set
(take.py), as the recorder does. SIGINT or SIGTERM ends it with a summary of what was served.
"""
from __future__ import annotations

import time

import rclpy
from rclpy.node import Node

from ..view.server import ViewServer
from .messages import is_apo_topic, subscription_qos
from .recorder import msg_class
from .spinning import run_node
from .take import drain

VIEW_DEPTH = 10_000  # per topic: 10 s at 1 kHz, so a view that yields the CPU (nice) catches up instead of dropping


class Viewer(Node):
    """Discovers the apo topics, subscribes raw and hands every message to ``server``."""

    def __init__(self, server: ViewServer, namespace: str = "", **kw):
        super().__init__("view", **kw)
        self.server = server
        self.namespace = namespace
        self.subs: dict[str, object] = {}

    def discover(self) -> None:
        for name, types in self.get_topic_names_and_types():
            if name in self.subs or not is_apo_topic(name, types, self.namespace):
                continue
            infos = self.get_publishers_info_by_topic(name)
            if not infos:
                continue
            type_name = types[0]
            try:
                cls = msg_class(type_name)
            except (ImportError, AttributeError, ValueError):
                self.get_logger().warn(f"{name}: type {type_name} not available, not served")
                self.subs[name] = None
                continue
            if not self.server.add_channel(name, type_name):
                self.subs[name] = None
                continue
            qos = subscription_qos(name, [i.qos_profile for i in infos], VIEW_DEPTH)
            self.subs[name] = self.create_subscription(cls, name, lambda m: None, qos, raw=True)  # drained

    def run(self, discover_every: float = 0.5) -> None:
        """Serve until SIGINT/SIGTERM."""
        next_scan = 0.0
        log = self.server.log_message
        while rclpy.ok(context=self.context):
            if time.monotonic() >= next_scan:
                self.discover()
                next_scan = time.monotonic() + discover_every
            subs = [s for s in self.subs.values() if s is not None]
            if not subs:
                time.sleep(0.05)
                continue
            for s, data, info in drain(self, subs, 50_000_000):
                log(s.topic_name, data, info["received_timestamp"])


def serve_live(server: ViewServer, namespace: str, ros_args: list[str]) -> int:
    """Run the live view on ``server`` (already listening) until SIGINT/SIGTERM; the exit code."""
    server.log(f"serving the apo topics of {namespace or 'every namespace'} and /diagnostics on {server.url}")

    def finish(node: Viewer) -> None:
        server.log(server.summary())

    try:
        return run_node(["view", *ros_args], lambda: Viewer(server, namespace), lambda node: node.run(), finish)
    finally:
        server.stop()
