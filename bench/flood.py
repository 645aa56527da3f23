"""Benchmark - an unpaired flood on u (issue 12): the plant at 1 kHz, bench/flood_node.py sending
10 kHz of u whose stamps y and theta never have; the share of the plant's samples sent during
the flood that come out, for the observer (f_hat) and for the minimal pairing-only node
(bench/relay_node.py: a dict by stamp, one message per completed sample, no math) in the same
run, alternating, with the machine's load average.

    tools/netns.sh --private .venv/bin/python bench/flood.py [--rounds 2] [--rate 10000]
"""
import argparse
import os
import tempfile
import time
from pathlib import Path

import numpy as np

from common import ROOT, NodeProcess, require_private_network, ros_env, save


def one(node: str, rate: float, domain: int, tmp: Path) -> dict:
    import rclpy
    from rclpy.context import Context
    from rclpy.experimental import EventsExecutor
    from rclpy.node import Node
    from sensor_msgs.msg import JointState

    from apo_ros.ros.messages import VECTOR_QOS, stamp_to_ns

    ns = "/flood"
    env = ros_env(domain, str(tmp / "roslog"))
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain)
    ex = EventsExecutor(context=ctx)
    lis = Node("listener", namespace=ns, context=ctx)
    ex.add_node(lis)
    y, out = [], []
    lis.create_subscription(JointState, "y", lambda m: y.append(stamp_to_ns(m.header.stamp)), VECTOR_QOS)
    out_topic = "f_hat" if node == "observer" else "relay"
    sub = lis.create_subscription(JointState, out_topic, lambda m: out.append(stamp_to_ns(m.header.stamp)), VECTOR_QOS)
    procs = []
    try:
        if node == "observer":
            procs.append(NodeProcess("apo_ros.ros.observer_node", ["--params-file", str(ROOT / "config" / "circuit_apo.yaml"),
                                                                   "-r", f"__ns:={ns}"], env, 120, tmp / "node.log"))
        else:
            procs.append(NodeProcess("bench.relay_node", ["-r", f"__ns:={ns}"], env, 120, tmp / "node.log"))
        end = time.monotonic() + 30
        while sub.get_publisher_count() < 1 and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.05)
        fl = NodeProcess("bench.flood_node", ["-r", f"__ns:={ns}"], env, 120, tmp / "flood.log",
                         args=["unpaired", "--rate", str(rate), "--duration", "9", "--delay", "0.5"])
        plant = NodeProcess("apo_ros.ros.plant_node", ["-p", "rate:=1000.0", "-p", "duration:=6.0", "-p",
                                                       "wait_for_subscribers:=2", "-p", "wait_topics:=['y']",
                                                       "-p", "start_delay:=1.0", "-r", f"__ns:={ns}"], env, 120,
                            tmp / "plant.log")
        procs += [fl, plant]
        while plant.running() or fl.running():
            ex.spin_once(timeout_sec=0.05)
        end = time.monotonic() + 1.0
        while time.monotonic() < end:
            ex.spin_once(timeout_sec=0.05)
        import json
        res = json.loads([ln for ln in fl.output().splitlines() if ln.startswith("{")][-1])
        ys = np.array(sorted(set(y)))
        inside = ys[(ys >= res["start_ns"]) & (ys <= res["end_ns"])]
        got = float(np.isin(inside, np.array(out)).mean()) if inside.size else 0.0
        return dict(node=node, flood_rate=res["rate"], samples=int(inside.size), estimated_pct=100 * got,
                    load=os.getloadavg()[0])
    finally:
        for p in procs:
            p.stop(5)
        ex.shutdown()
        rclpy.shutdown(context=ctx)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--rate", type=float, default=10000.0)
    a = ap.parse_args()
    require_private_network()
    rows = []
    for r in range(a.rounds):
        for node in ("relay", "observer"):
            with tempfile.TemporaryDirectory() as tmp:
                row = one(node, a.rate, 70 + len(rows), Path(tmp))
            rows.append(row)
            print(row, flush=True)
    md = [f"Unpaired flood on u at {a.rate:g}/s, plant at 1 kHz: share of the plant's samples sent during the flood "
          "that come out (the observer's f_hat; the pairing-only relay's output), alternating, on "
          f"{os.cpu_count()} cores shared with other work", "",
          "| round | node | flood rate /s | plant samples | out % | load average |", "| --- | --- | --- | --- | --- | --- |"]
    md += [f"| {i // 2 + 1} | {r['node']} | {r['flood_rate']:.0f} | {r['samples']} | {r['estimated_pct']:.2f} | "
           f"{r['load']:.1f} |" for i, r in enumerate(rows)]
    save("flood", dict(rows=rows), "\n".join(md))


if __name__ == "__main__":
    main()
