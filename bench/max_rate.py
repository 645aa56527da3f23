"""Benchmark 2 - the highest sample rate the observer sustains for 30 s with zero dropped
samples, per executor option. A rate passes when the observer's own counters (from its last
/diagnostics) show every plant sample estimated, none missing, no gap. Target: >= 2 kHz.

    tools/netns.sh .venv/bin/python bench/max_rate.py [--seconds 30] [--rates 1000 2000 3000 4000]
"""
import argparse
import tempfile
import time
from pathlib import Path

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.experimental import EventsExecutor
from rclpy.node import Node

from common import ROOT, NodeProcess, cpu_seconds, require_private_network, ros_env, save
from apo_ros.ros.messages import DIAGNOSTICS_QOS


def trial(rate: float, seconds: float, executor: str, domain: int) -> dict:
    tmp = Path(tempfile.mkdtemp(prefix="apo_bench_rate_"))
    env = ros_env(domain, str(tmp / "roslog"))
    ns = "/rate"
    rclpy.init(domain_id=domain)
    node = Node("rate_watch")
    last = {}

    def diag(msg):
        for st in msg.status:
            if st.name.endswith(ns):
                last.update({kv.key: kv.value for kv in st.values})
    node.create_subscription(DiagnosticArray, "/diagnostics", diag, DIAGNOSTICS_QOS)
    ex = EventsExecutor()
    ex.add_node(node)
    obs = NodeProcess("apo_ros.ros.observer_node", ["--params-file", str(ROOT / "config/circuit_apo.yaml"), "-r", f"__ns:={ns}",
                      "-p", f"executor:={executor}"], env, 600, tmp / "observer.log")
    plant = NodeProcess("apo_ros.ros.plant_node", ["-r", f"__ns:={ns}", "-p", f"rate:={float(rate)}", "-p",
                        f"duration:={float(seconds)}", "-p", "wait_for_subscribers:=1"], env, 600, tmp / "plant.log")
    cpu = None  # (observer, plant CPU seconds, time) once samples flow
    while plant.running():
        ex.spin_once(timeout_sec=0.1)
        if cpu is None and last.get("samples", "0") != "0":
            cpu = (cpu_seconds(obs.proc.pid), cpu_seconds(plant.proc.pid), time.monotonic())
        if cpu is not None and len(cpu) == 3 and time.monotonic() - cpu[2] > seconds * 0.8:
            cpu = ((cpu_seconds(obs.proc.pid) - cpu[0]) / (time.monotonic() - cpu[2]),
                   (cpu_seconds(plant.proc.pid) - cpu[1]) / (time.monotonic() - cpu[2]))
    end = time.monotonic() + 3.0
    expected = int(round(rate * seconds))
    while time.monotonic() < end and last.get("samples") != str(expected):
        ex.spin_once(timeout_sec=0.1)
    ex.spin_once(timeout_sec=0.6)  # one more periodic diagnostics
    obs.stop()
    ex.shutdown()
    node.destroy_node()
    rclpy.shutdown()
    samples = int(last.get("samples", 0))
    dropped = expected - samples
    res = dict(rate=rate, executor=executor, expected=expected, estimated=samples, dropped=dropped,
               missing=int(last.get("missing", 0)), gaps=int(last.get("gaps", 0)),
               ok=dropped == 0 and last.get("missing") == "0" and last.get("gaps") == "0")
    if cpu is not None and len(cpu) == 2:
        res["observer_cpu_share"], res["plant_cpu_share"] = cpu
    return res


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=30.0)
    ap.add_argument("--rates", type=float, nargs="+", default=[1000.0, 2000.0, 2500.0, 3000.0, 4000.0, 5000.0])
    ap.add_argument("--executor", nargs="+", default=["events", "single"], choices=["events", "single"])
    ap.add_argument("--domain", type=int, default=62)
    a = ap.parse_args()
    require_private_network()
    runs, best = [], {}
    for ex in a.executor:
        best[ex] = 0.0
        for rate in sorted(a.rates):
            r = trial(rate, a.seconds, ex, a.domain)
            runs.append(r)
            print(f"{ex:7s} {rate:7.0f} Hz: {'ok' if r['ok'] else 'DROPS'} ({r['estimated']} of {r['expected']}, "
                  f"missing {r['missing']}, gaps {r['gaps']})", flush=True)
            if not r["ok"]:
                break
            best[ex] = rate
    rows = ["| executor | highest rate with zero drops over %g s | observer CPU there | first failing rate |" % a.seconds,
            "| --- | --- | --- | --- |"]
    for ex in a.executor:
        fails = [r for r in runs if r["executor"] == ex and not r["ok"]]
        fail = f"{fails[0]['rate']:.0f} Hz ({fails[0]['dropped']} of {fails[0]['expected']} dropped)" if fails else "none tried"
        okr = [r for r in runs if r["executor"] == ex and r["ok"] and r["rate"] == best[ex]]
        cpu = f"{okr[0]['observer_cpu_share']:.0%}" if okr and okr[0].get("observer_cpu_share") is not None else "-"
        rows.append(f"| {ex} | {best[ex]:.0f} Hz | {cpu} | {fail} |")
    save("max_rate", {"runs": runs, "best": best}, "Max sustained sample rate (target >= 2 kHz)\n\n" + "\n".join(rows))


if __name__ == "__main__":
    main()
