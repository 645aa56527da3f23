"""Soak: the observer at 1 kHz for 10 minutes (not in CI). Zero dropped samples (the observer's
own counters) and resident memory growth <= 5 MB between the end of the first minute and the end.

    tools/netns.sh .venv/bin/python bench/soak.py [--minutes 10] [--rate 1000]
"""
import argparse
import tempfile
import time
from pathlib import Path

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.experimental import EventsExecutor
from rclpy.node import Node

from common import ROOT, NodeProcess, require_private_network, ros_env, rss_kib, save
from apo_ros.ros.messages import DIAGNOSTICS_QOS


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--rate", type=float, default=1000.0)
    ap.add_argument("--domain", type=int, default=63)
    a = ap.parse_args()
    require_private_network()
    seconds = a.minutes * 60
    tmp = Path(tempfile.mkdtemp(prefix="apo_soak_"))
    env = ros_env(a.domain, str(tmp / "roslog"))
    ns = "/soak"
    rclpy.init(domain_id=a.domain)
    node = Node("soak_watch")
    last = {}

    def diag(msg):
        for s in msg.status:
            if s.name.endswith(ns):
                last.update({kv.key: kv.value for kv in s.values})
    node.create_subscription(DiagnosticArray, "/diagnostics", diag, DIAGNOSTICS_QOS)
    ex = EventsExecutor()
    ex.add_node(node)
    obs = NodeProcess("apo_ros.ros.observer_node", ["--params-file", str(ROOT / "config/circuit_apo.yaml"), "-r", f"__ns:={ns}"],
                      env, seconds + 300, tmp / "observer.log")
    plant = NodeProcess("apo_ros.ros.plant_node", ["-r", f"__ns:={ns}", "-p", f"rate:={a.rate}", "-p", f"duration:={seconds}",
                        "-p", "wait_for_subscribers:=1"], env, seconds + 300, tmp / "plant.log")
    rss = []
    t0 = None
    next_sample = 0.0
    while plant.running():
        ex.spin_once(timeout_sec=0.2)
        if t0 is None and last.get("samples", "0") != "0":
            t0 = time.monotonic()
        if t0 is not None and time.monotonic() >= next_sample:
            rss.append((time.monotonic() - t0, rss_kib(obs.proc.pid)))
            next_sample = time.monotonic() + 10.0
            print(f"t={rss[-1][0]:6.0f} s  observer RSS {rss[-1][1] / 1024:.1f} MB  samples {last.get('samples')} "
                  f"missing {last.get('missing')} gaps {last.get('gaps')}", flush=True)
    end = time.monotonic() + 5
    expected = int(round(a.rate * seconds))
    while time.monotonic() < end and last.get("samples") != str(expected):
        ex.spin_once(timeout_sec=0.2)
    rss.append((time.monotonic() - (t0 or time.monotonic()), rss_kib(obs.proc.pid)))
    obs.stop()
    rclpy.shutdown()
    after_1min = [r for t, r in rss if t >= 60.0]
    growth_mb = (rss[-1][1] - after_1min[0]) / 1024 if after_1min else float("nan")
    dropped = expected - int(last.get("samples", 0))
    ok = dropped == 0 and last.get("missing") == "0" and last.get("gaps") == "0" and growth_mb <= 5.0
    res = dict(minutes=a.minutes, rate=a.rate, expected=expected, estimated=int(last.get("samples", 0)), dropped=dropped,
               missing=int(last.get("missing", 0)), gaps=int(last.get("gaps", 0)), rss_mb=[(t, r / 1024) for t, r in rss],
               rss_growth_mb=growth_mb, ok=ok)
    save("soak", res, f"Soak, {a.minutes:g} min at {a.rate:g} Hz: {'pass' if ok else 'FAIL'} - {res['estimated']} of {expected} "
         f"samples estimated ({dropped} dropped, missing {res['missing']}, gaps {res['gaps']}); observer RSS "
         f"{after_1min[0] / 1024 if after_1min else float('nan'):.1f} MB after 1 min, {rss[-1][1] / 1024:.1f} MB at the end "
         f"(growth {growth_mb:+.2f} MB, target <= 5 MB)")


if __name__ == "__main__":
    main()
