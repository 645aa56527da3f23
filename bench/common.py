"""Shared by the benchmarks: processes under the network rule, CPU time from /proc, latency
capture with the middleware's message info, and result files (bench/results/)."""
from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from apo_ros.ros.launch import NodeProcess, require_private_network, ros_env  # noqa: E402

RESULTS = ROOT / "bench" / "results"
TICK = os.sysconf("SC_CLK_TCK")


def cpu_seconds(pid: int) -> float:
    """User + system CPU time of a process (all threads) so far."""
    with open(f"/proc/{pid}/stat") as fh:
        fields = fh.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / TICK


def rss_kib(pid: int) -> int:
    with open(f"/proc/{pid}/status") as fh:
        for line in fh:
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    return 0


def pct(a, q) -> float:
    return float(np.percentile(np.asarray(a, float), q)) if len(a) else float("nan")


def save(name: str, result: dict, table: str) -> None:
    RESULTS.mkdir(parents=True, exist_ok=True)
    result = dict(result, date=time.strftime("%Y-%m-%d %H:%M:%S"), machine=os.uname().machine, cores=os.cpu_count())
    (RESULTS / f"{name}.json").write_text(json.dumps(result, indent=2, default=float))
    (RESULTS / f"{name}.md").write_text(table + "\n")
    print(table)


class Tap:
    """Subscribes to topics in this process and records, per message, the middleware's source
    and receive timestamps (drained from a wait set like the recorder: apo_ros.ros.take)."""

    def __init__(self, node, topics: dict[str, type], qos):
        self.node = node
        self.subs = {t: node.create_subscription(cls, t, lambda m: None, qos, raw=True) for t, cls in topics.items()}
        self.records: dict[str, list[tuple[int, int, int]]] = {t: [] for t in topics}  # (stamp, source, received)

    def spin(self, seconds: float) -> None:
        from apo_ros.io.cdr import header_stamp_ns
        from apo_ros.ros.take import drain

        end = time.monotonic() + seconds
        subs = list(self.subs.values())
        while time.monotonic() < end:
            for s, data, info in drain(self.node, subs, 20_000_000):
                self.records[s.topic_name].append((header_stamp_ns(data), info["source_timestamp"], info["received_timestamp"]))


class WatchedRun:
    """A plant and an observer (the shipped APO gains) in namespace ``ns``, each its own process,
    and a watcher here that keeps the observer's latest /diagnostics KeyValues (``last``): the
    observer's own counters say whether every sample was estimated."""

    def __init__(self, ns: str, rate: float, seconds: float, domain: int, timeout: float, observer_args=(), tag="run"):
        import tempfile

        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.experimental import EventsExecutor
        from rclpy.node import Node

        from apo_ros.ros.messages import DIAGNOSTICS_QOS

        self._rclpy = rclpy
        self.expected = int(round(rate * seconds))
        self.last: dict[str, str] = {}
        self.tmp = Path(tempfile.mkdtemp(prefix=f"apo_bench_{tag}_"))
        env = ros_env(domain, str(self.tmp / "roslog"))
        rclpy.init(domain_id=domain)
        self.node = Node(f"{tag}_watch")

        def diag(msg):
            for st in msg.status:
                if st.name.endswith(ns):
                    self.last.update({kv.key: kv.value for kv in st.values})
        self.node.create_subscription(DiagnosticArray, "/diagnostics", diag, DIAGNOSTICS_QOS)
        self.ex = EventsExecutor()
        self.ex.add_node(self.node)
        self.obs = NodeProcess("apo_ros.ros.observer_node", ["--params-file", str(ROOT / "config/circuit_apo.yaml"),
                               "-r", f"__ns:={ns}", *observer_args], env, timeout, self.tmp / "observer.log")
        self.plant = NodeProcess("apo_ros.ros.plant_node", ["-r", f"__ns:={ns}", "-p", f"rate:={float(rate)}", "-p",
                                 f"duration:={float(seconds)}", "-p", "wait_for_subscribers:=1"], env, timeout,
                                 self.tmp / "plant.log")

    def spin(self, timeout_sec: float) -> None:
        self.ex.spin_once(timeout_sec=timeout_sec)

    def flowing(self) -> bool:
        return self.last.get("samples", "0") != "0"

    def finish(self, wait: float) -> dict:
        """After the plant ends: wait up to ``wait`` s for the last count, stop everything, and
        return expected / estimated / dropped / missing / gaps and ok (nothing lost)."""
        end = time.monotonic() + wait
        while time.monotonic() < end and self.last.get("samples") != str(self.expected):
            self.spin(0.1)
        self.spin(0.6)  # one more periodic diagnostics
        self.obs.stop()
        self.ex.shutdown()
        self.node.destroy_node()
        self._rclpy.shutdown()
        estimated = int(self.last.get("samples", 0))
        missing, gaps = int(self.last.get("missing", 0)), int(self.last.get("gaps", 0))
        return dict(expected=self.expected, estimated=estimated, dropped=self.expected - estimated, missing=missing,
                    gaps=gaps, ok=estimated == self.expected and self.last.get("missing") == "0" and self.last.get("gaps") == "0")


__all__ = ["WatchedRun", "NodeProcess", "require_private_network", "ros_env", "cpu_seconds", "rss_kib", "pct", "save", "Tap", "ROOT"]
