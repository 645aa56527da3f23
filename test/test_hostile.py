"""Hostile and unlucky input (issue 12): bounded readers, a flood on one input, oversized
messages, two observers in one namespace, output paths that cannot be written. Real processes
over real topics; every bound is measured here, not assumed."""
from __future__ import annotations

import json
import os
import subprocess
import sys
import time

import numpy as np
import pytest

from apo_ros.ros.launch import NodeProcess
from conftest import ROOT
from rosharness import ros_test

GAINS = ROOT / "config" / "circuit_apo.yaml"
PY = sys.executable


def _rss_mib(pid: int) -> float:
    with open(f"/proc/{pid}/status") as fh:
        for line in fh:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    return float("nan")


class _Listener:
    """y (the plant's samples), f_hat and /diagnostics of one namespace, in the test process."""

    def __init__(self, rt, ns):
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.node import Node
        from sensor_msgs.msg import JointState

        from apo_ros.ros.messages import DIAGNOSTICS_QOS, VECTOR_QOS, stamp_to_ns

        self.node = rt.add(Node("listener", namespace=ns, context=rt.context))
        self.y, self.f_hat, self.diags = [], [], []  # stamps [ns]; (wall ns, level, message, values)
        self.subs = {
            "y": self.node.create_subscription(JointState, "y", lambda m: self.y.append(stamp_to_ns(m.header.stamp)),
                                               VECTOR_QOS),
            "f_hat": self.node.create_subscription(JointState, "f_hat",
                                                   lambda m: self.f_hat.append(stamp_to_ns(m.header.stamp)), VECTOR_QOS),
        }

        def diag(msg):
            for st in msg.status:
                if st.name.endswith(f": {ns}"):
                    self.diags.append((time.time_ns(), st.level[0] if isinstance(st.level, bytes) else int(st.level),
                                       st.message, {kv.key: kv.value for kv in st.values}))
        self.node.create_subscription(DiagnosticArray, "/diagnostics", diag, DIAGNOSTICS_QOS)


def _cpu_s(pid: int) -> float:
    with open(f"/proc/{pid}/stat") as fh:
        f = fh.read().rsplit(")", 1)[1].split()
    return (int(f[11]) + int(f[12])) / os.sysconf("SC_CLK_TCK")


def _flood(rt, ns, *args, timeout=120.0, name="flood"):
    p = NodeProcess("bench.flood_node", ["-r", f"__ns:={ns}"], rt.env, timeout, rt.tmp / f"{name}.log", args=list(args))
    rt.procs.append(p)
    return p


def _flood_result(p) -> dict:
    for line in reversed(p.output().splitlines()):
        if line.startswith("{"):
            return json.loads(line)
    raise AssertionError("the flooder said nothing:\n" + p.output()[-2000:])


# ---------------------------------------------------------------------------------------------
# live acceptance: a 10 kHz unpaired flood on u while the plant runs at 1 kHz


def test_live_unpaired_flood_on_u_keeps_estimating_and_names_u(tmp_path):
    ns = "/flood"
    with ros_test(tmp_path) as rt:
        ls = _Listener(rt, ns)
        obs = rt.observer(GAINS, ns)
        rt.spin_until(lambda: ls.subs["f_hat"].get_publisher_count() >= 1, 30, "the observer")
        cpu0 = _cpu_s(obs.proc.pid)
        fl = _flood(rt, ns, "unpaired", "--rate", "10000", "--duration", "9", "--delay", "0.5")
        plant = rt.plant(ns, {"rate": 1000.0, "duration": 6.0, "wait_for_subscribers": 2, "wait_topics": "['y']",
                              "start_delay": 1.0})
        rt.spin_until(lambda: not plant.running() and not fl.running(), 90, "the plant and the flooder")
        rt.spin_for(1.0)
        cpu = _cpu_s(obs.proc.pid) - cpu0
        assert plant.proc.returncode == 0, plant.output()[-2000:]
        assert obs.running(), "the observer died:\n" + obs.output()[-3000:]
        res = _flood_result(fl)
        last = ls.diags[-1][3] if ls.diags else {}
        y = np.array(sorted(set(ls.y)))
        inside = y[(y >= res["start_ns"]) & (y <= res["end_ns"])]  # plant samples sent during the flood
        got = np.isin(inside, np.array(ls.f_hat)).mean() if inside.size else 0.0
        during = [d for d in ls.diags if res["start_ns"] <= d[0] <= res["end_ns"] + 1_000_000_000]
        span = (res["end_ns"] - res["start_ns"]) * 1e-9
        named = [d for d in during if "unpaired messages on u" in d[2]]
        blamed = [d for d in during if "silent: y" in d[2] or "silent: theta" in d[2]]
        print(f"\nflood: {res['sent']} unpaired u at {res['rate']:.0f}/s over {span:.1f} s; plant samples in the "
              f"window {inside.size}, estimated {100 * got:.2f} %; /diagnostics {len(during)} "
              f"({len(during) / span:.1f}/s), naming u {len(named)}, blaming y/theta {len(blamed)}; observer CPU "
              f"{cpu:.1f} s, its counters: samples {last.get('samples')}, unpaired {last.get('unpaired')} (u "
              f"{last.get('unpaired.u')}, y {last.get('unpaired.y')}, theta {last.get('unpaired.theta')}); load "
              f"{os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
        assert res["rate"] >= 9000 and inside.size >= 4000, res
        assert got >= 0.99, f"{100 * got:.2f} % of the complete samples estimated during the flood"
        assert named and not blamed
        assert int(named[-1][3]["unpaired.u"]) > 0.9 * res["sent"] * inside.size / (span * 1000) / 2
        assert len(during) / span <= 10.0, "diagnostics not rate-limited"
        assert obs.stop() == 0
