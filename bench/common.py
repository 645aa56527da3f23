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
        from apo_ros.cdr import header_stamp_ns
        from apo_ros.ros.take import drain

        end = time.monotonic() + seconds
        subs = list(self.subs.values())
        while time.monotonic() < end:
            for s, data, info in drain(self.node, subs, 20_000_000):
                self.records[s.topic_name].append((header_stamp_ns(data), info["source_timestamp"], info["received_timestamp"]))


__all__ = ["NodeProcess", "require_private_network", "ros_env", "cpu_seconds", "rss_kib", "pct", "save", "Tap", "ROOT"]
