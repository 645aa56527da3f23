"""Benchmark 1 - live latency: y published by the plant -> f_hat received by a subscriber, against
a bare relay node (same subscriptions, one message out per completed sample, no math), both on
the same samples in the same run. p50 / p99 / max over >= 10 000 samples at 1 kHz; CPU share of
one core for the observer and the relay. Target: observer/relay p50 <= 1.15.

    tools/netns.sh --private .venv/bin/python bench/latency.py [--rate 1000] [--seconds 12] [--executor events]
    tools/netns.sh --private .venv/bin/python bench/latency.py --view   # the same, without and with apo_ros view

With ``--view`` every repeat runs twice, alternately: as above, and with ``apo_ros view`` beside
the observer and the official Foxglove client (tools/view_client) subscribed to every channel it
serves, as Foxglove would be; the result (bench/results/latency_view.md) is the rise of the
observer/relay p50 ratio that the view causes (target <= 5 %).
"""
import argparse
import re
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

import rclpy
from rclpy.node import Node
from sensor_msgs.msg import JointState

from common import ROOT, NodeProcess, Tap, cpu_seconds, pct, require_private_network, ros_env, save
from apo_ros.ros.messages import VECTOR_QOS


def start_view(env: dict, tmp: Path, sched: str) -> tuple[NodeProcess, subprocess.Popen, Path]:
    """``apo_ros view`` and the Foxglove client subscribed to everything it serves, both yielding
    the CPU the same way (``sched``: the view's ``--sched``)."""
    view = NodeProcess("apo_ros", [], env, 600, tmp / "view.log", args=["view", "--port", "0", "--sched", sched])
    end = time.monotonic() + 30
    while not (m := re.search(r"on ws://127\.0\.0\.1:(\d+)", view.output())):
        if time.monotonic() > end or not view.running():
            raise SystemExit("view did not come up:\n" + view.output())
        time.sleep(0.05)
    out = tmp / "client.jsonl"
    lower = {"idle": ["chrt", "--idle", "0"], "nice": ["nice", "-n", "10"], "normal": []}[sched]
    client = subprocess.Popen([*lower, "node", str(ROOT / "tools/view_client/client.mjs"), "--url", f"ws://127.0.0.1:{m.group(1)}"],
                              stdin=subprocess.PIPE, stdout=open(out, "w"), stderr=subprocess.DEVNULL, text=True)
    return view, client, out


def stop_view(view: NodeProcess, client: subprocess.Popen, out: Path) -> dict:
    client.stdin.close()  # the client reports its counts and closes
    try:
        client.wait(15)
    except subprocess.TimeoutExpired:
        client.kill()
        client.wait()
    view.stop()
    import json

    counts = [json.loads(line) for line in out.read_text().splitlines() if '"counts"' in line]
    return counts[-1]["topics"] if counts else {}


def run(rate: float, seconds: float, executor: str, discretization: str, domain: int, view: str | None = None) -> dict:
    """One run; ``view``: None, or how the view and its client yield the CPU (``--sched``)."""
    tmp = Path(tempfile.mkdtemp(prefix="apo_bench_lat_"))
    env = ros_env(domain, str(tmp / "roslog"))
    ns = "/lat"
    viewer = start_view(env, tmp, view) if view else None
    rclpy.init(domain_id=domain)
    node = Node("latency_tap")
    tap = Tap(node, {f"{ns}/y": JointState, f"{ns}/f_hat": JointState, f"{ns}/relay": JointState}, VECTOR_QOS)
    obs = NodeProcess("apo_ros.ros.observer_node", ["--params-file", str(ROOT / "config/circuit_apo.yaml"), "-r", f"__ns:={ns}",
                      "-p", f"executor:={executor}", "-p", f"observer.discretization:={discretization}"], env, 600, tmp / "observer.log")
    relay = NodeProcess("bench.relay_node", ["-r", f"__ns:={ns}"], env, 600, tmp / "relay.log")
    end = time.monotonic() + 30
    outs = [tap.subs[f"{ns}/f_hat"], tap.subs[f"{ns}/relay"]]
    while not all(s.get_publisher_count() >= 1 for s in outs):
        tap.spin(0.1)
        if time.monotonic() > end or not (obs.running() and relay.running()):
            raise SystemExit("observer/relay did not come up:\n" + obs.output() + relay.output())
    plant = NodeProcess("apo_ros.ros.plant_node", ["-r", f"__ns:={ns}", "-p", f"rate:={float(rate)}", "-p",
                        f"duration:={float(seconds)}", "-p", "wait_for_subscribers:=3", "-p", "wait_topics:=['y']"], env, 600, tmp / "plant.log")
    tap.spin(1.0)  # let it start; the CPU window is the steady part
    c_obs, c_rel, t_c = cpu_seconds(obs.proc.pid), cpu_seconds(relay.proc.pid), time.monotonic()
    c_view = cpu_seconds(viewer[0].proc.pid) if viewer else 0.0
    tap.spin(max(1.0, seconds - 2.0))
    d_obs, d_rel, d_t = cpu_seconds(obs.proc.pid) - c_obs, cpu_seconds(relay.proc.pid) - c_rel, time.monotonic() - t_c
    d_view = cpu_seconds(viewer[0].proc.pid) - c_view if viewer else 0.0
    while plant.running():
        tap.spin(0.2)
    tap.spin(1.0)
    for p in (obs, relay):
        p.stop()
    node.destroy_node()
    rclpy.shutdown()
    served = stop_view(*viewer) if viewer else {}
    src = {s: so for s, so, _ in tap.records[f"{ns}/y"]}
    first = min(src) if src else 0
    warm = first + 1_000_000_000  # skip the first second

    def lat(topic):
        return [(rc - src[s]) * 1e-6 for s, _, rc in tap.records[topic] if s in src and s >= warm]

    lo, lr = lat(f"{ns}/f_hat"), lat(f"{ns}/relay")
    sent = len(src)
    return dict(rate=rate, seconds=seconds, executor=executor, discretization=discretization, samples_sent=sent,
                observer_received=len(tap.records[f"{ns}/f_hat"]), relay_received=len(tap.records[f"{ns}/relay"]),
                observer_ms=dict(p50=pct(lo, 50), p99=pct(lo, 99), max=max(lo) if lo else float("nan"), n=len(lo)),
                relay_ms=dict(p50=pct(lr, 50), p99=pct(lr, 99), max=max(lr) if lr else float("nan"), n=len(lr)),
                ratio_p50=pct(lo, 50) / pct(lr, 50) if lr else float("nan"),
                observer_cpu_share=d_obs / d_t, relay_cpu_share=d_rel / d_t,
                view=view, view_cpu_share=d_view / d_t, client_received_f_hat=served.get(f"{ns}/f_hat", 0),
                client_received=sum(served.values()))


def main_view(a) -> None:
    """Without the view and with it (once per ``--view-sched``), alternately, ``repeats`` times
    each, in this one run."""
    import os

    med = lambda xs: float(np.median(xs))  # noqa: E731
    configs = [None, *a.view_sched]
    runs = {c: [] for c in configs}
    load_before = os.getloadavg()[0]  # the machine is shared: how busy it was says how much the numbers mean
    for _ in range(a.repeats):
        for c in configs:
            runs[c].append(run(a.rate, a.seconds, a.executor[0], a.discretization[0], a.domain, c))
    rows = ["| configuration | samples per run | observer p50 / p99 [ms] | relay p50 / p99 [ms] | p50 ratio (median, runs) "
            "| CPU observer / relay / view | f_hat to the Foxglove client |", "| --- | --- | --- | --- | --- | --- | --- |"]
    ratio = {}
    for c, rs in runs.items():
        ratio[c] = med([r["ratio_p50"] for r in rs])
        o = {k: med([r["observer_ms"][k] for r in rs]) for k in ("p50", "p99")}
        l = {k: med([r["relay_ms"][k] for r in rs]) for k in ("p50", "p99")}
        got = ", ".join(f"{r['client_received_f_hat']} of {r['samples_sent']}" for r in rs) if c else "-"
        each = ", ".join(f"{r['ratio_p50']:.3f}" for r in rs)
        rows.append(f"| {f'with view + client, --sched {c}' if c else 'without view'} | {rs[0]['observer_ms']['n']} of "
                    f"{rs[0]['samples_sent']} | {o['p50']:.3f} / {o['p99']:.3f} | {l['p50']:.3f} / {l['p99']:.3f} | "
                    f"{ratio[c]:.3f} ({each}) | {med([r['observer_cpu_share'] for r in rs]):.0%} / "
                    f"{med([r['relay_cpu_share'] for r in rs]):.0%} / {med([r['view_cpu_share'] for r in rs]):.0%} | {got} |")
    rise = {c: ratio[c] / ratio[None] - 1.0 for c in a.view_sched}
    load = (load_before, os.getloadavg()[0])
    save("latency_view", {"runs": [r for rs in runs.values() for r in rs], "ratio_without": ratio[None],
                          "ratio_with": {c: ratio[c] for c in a.view_sched}, "rise": rise, "load_average_1min": load},
         f"Live latency with apo_ros view beside the observer, {a.rate:g} Hz, {a.seconds:g} s per run, {a.repeats} runs "
         f"per configuration alternating in one invocation ({a.executor[0]}, {a.discretization[0]}); the view serves every "
         f"topic to the official Foxglove client subscribed to all of them; the view and the client yield the CPU as "
         f"`--sched` says (idle: Linux SCHED_IDLE; nice: nice 10).\n\n" + "\n".join(rows) +
         "\n\nRise of the observer/relay p50 ratio with the view: " +
         ", ".join(f"--sched {c} {r:+.1%}" for c, r in rise.items()) + " (target <= +5 %). Load average "
         f"(1 min) before / after: {load[0]:.1f} / {load[1]:.1f} on {os.cpu_count()} cores; samples per run below "
         f"the rate x duration minus the skipped first second mean the tap itself was starved of CPU.")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rate", type=float, default=1000.0)
    ap.add_argument("--seconds", type=float, default=12.0)
    ap.add_argument("--executor", nargs="+", default=["events"], choices=["events", "single"])
    ap.add_argument("--discretization", nargs="+", default=["vertex"], choices=["vertex", "exact"])
    ap.add_argument("--repeats", type=int, default=3, help="runs per configuration; the table shows medians")
    ap.add_argument("--domain", type=int, default=61)
    ap.add_argument("--view", action="store_true", help="compare without / with apo_ros view and a Foxglove client")
    ap.add_argument("--view-sched", nargs="+", default=["idle", "nice"], choices=("idle", "nice", "normal"),
                    help="with --view: how the view and its client yield the CPU (the view's --sched), each compared")
    a = ap.parse_args()
    require_private_network()
    if a.view:
        return main_view(a)
    results = []
    rows = ["| executor | scheme | samples per run | observer p50 / p99 / max [ms] | relay p50 / p99 / max [ms] | "
            "p50 ratio (median, runs) | CPU observer / relay |", "| --- | --- | --- | --- | --- | --- | --- |"]
    med = lambda xs: float(np.median(xs))  # noqa: E731
    for ex in a.executor:
        for disc in a.discretization:
            runs = [run(a.rate, a.seconds, ex, disc, a.domain) for _ in range(a.repeats)]
            results += runs
            o = {k: med([r["observer_ms"][k] for r in runs]) for k in ("p50", "p99", "max")}
            l = {k: med([r["relay_ms"][k] for r in runs]) for k in ("p50", "p99", "max")}
            ratios = [r["ratio_p50"] for r in runs]
            rows.append(f"| {ex} | {disc} | {runs[0]['observer_ms']['n']} of {runs[0]['samples_sent']} | "
                        f"{o['p50']:.3f} / {o['p99']:.3f} / {o['max']:.2f} | {l['p50']:.3f} / {l['p99']:.3f} / {l['max']:.2f} | "
                        f"{med(ratios):.2f} ({', '.join(f'{x:.2f}' for x in ratios)}) | "
                        f"{med([r['observer_cpu_share'] for r in runs]):.0%} / {med([r['relay_cpu_share'] for r in runs]):.0%} |")
    save("latency", {"runs": results}, f"Live latency, y published -> f_hat received, {a.rate:g} Hz, medians of {a.repeats} runs "
         f"(target p50 ratio <= 1.15)\n\n" + "\n".join(rows))


if __name__ == "__main__":
    main()
