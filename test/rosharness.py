"""Running real nodes in separate processes for the integration tests, under the network rule
(the suite runs inside tools/netns.sh; every test gets its own ROS_DOMAIN_ID and log dir)."""
from __future__ import annotations

import itertools
import os
import time
from contextlib import contextmanager
from pathlib import Path

import pytest
import rclpy
from rclpy.context import Context
from rclpy.experimental import EventsExecutor

from apo_ros.ros.launch import NodeProcess, network_is_private, ros_env

_domains = itertools.count(1 + (os.getpid() % 10) * 20)


def require_network_rule() -> None:
    if not network_is_private() or os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE") != "LOCALHOST":
        pytest.fail("ROS tests must run inside a private network namespace with "
                    "ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST: use ./tools/test.sh")


class RosTest:
    """One test's ROS world: a domain id, an env for child processes, an rclpy context."""

    def __init__(self, tmp: Path):
        require_network_rule()
        self.domain = next(_domains)
        self.tmp = tmp
        self.env = ros_env(self.domain, str(tmp / "roslog"))
        self.procs: list[NodeProcess] = []
        self.context = Context()
        rclpy.init(context=self.context, domain_id=self.domain)
        self.executor = EventsExecutor(context=self.context)

    def observer(self, gains, ns: str = "", args=(), timeout: float = 120.0, name: str = "observer") -> NodeProcess:
        ros_args = ["--params-file", str(gains), *args]
        if ns:
            ros_args += ["-r", f"__ns:={ns}"]
        p = NodeProcess("apo_ros.ros.observer_node", ros_args, self.env, timeout, self.tmp / f"{name}.log")
        self.procs.append(p)
        return p

    def plant(self, ns: str = "", params: dict | None = None, timeout: float = 120.0, name: str = "plant") -> NodeProcess:
        ros_args = []
        for k, v in (params or {}).items():
            ros_args += ["-p", f"{k}:={v}"]
        if ns:
            ros_args += ["-r", f"__ns:={ns}"]
        p = NodeProcess("apo_ros.ros.plant_node", ros_args, self.env, timeout, self.tmp / f"{name}.log")
        self.procs.append(p)
        return p

    def add(self, node):
        self.executor.add_node(node)
        return node

    def spin_until(self, cond, timeout: float, what: str = "condition", poll: float = 0.0) -> None:
        """Spin until ``cond()``; with ``poll`` [s] it is asked at most that often (a costly
        condition asked after every callback would slow this process down)."""
        end = time.monotonic() + timeout
        asked = time.monotonic()
        while not cond():
            if time.monotonic() > end:
                raise AssertionError(f"timed out after {timeout} s waiting for {what}")
            while True:
                self.executor.spin_once(timeout_sec=0.02)
                if time.monotonic() - asked >= poll:
                    break
            asked = time.monotonic()

    def spin_for(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.02)

    def close(self) -> None:
        for p in self.procs:
            p.stop(timeout=10)
        self.executor.shutdown()
        rclpy.shutdown(context=self.context)


@contextmanager
def ros_test(tmp: Path):
    t = RosTest(tmp)
    try:
        yield t
    finally:
        t.close()
