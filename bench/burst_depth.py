"""Benchmark - the middleware settings of the vector topics (issue 12): ``qos.depth`` (the same on
the observer, the plant and this benchmark's listener), the plant's and the observer's writers'
heartbeat period (the shipped config/fastdds_plant.xml and config/fastdds_observer.xml give 100 ms;
``DEPTH:3`` is Fast DDS's default, 3 s, in copies of those files) and, optionally, the observer's
``pairing.max_pending`` (``DEPTH:HEARTBEAT:PENDING``; default: the node's), the variants
alternating in one run:

* **burst**: the plant at 1 kHz for 30 s; 300 messages of 8 MB on u (bench/flood_node.py) once
  2000 samples are estimated; the plant's samples that never got an f_hat (the issue asks for
  none), the observer's own counts, its peak RSS and how long after the burst it was back
  within 50 MiB of its baseline;
* **restart**: the plant at 200 Hz for 14 s; 6 s in, the observer is SIGKILLed and a new one
  started (the shared memory the dead one left removed first); in plant time from its last
  estimate: the new one's first (process start included) and the start of the unbroken run of
  estimates it ends with, or "never".

    tools/netns.sh --private .venv/bin/python bench/burst_depth.py [--rounds 3]
        [--variants 1000:3:4096 16384:3 1000 16384] [--only burst|restart]
"""
import argparse
import json
import os
import tempfile
import time
from pathlib import Path

from common import ROOT, NodeProcess, require_private_network, ros_env, rss_kib, save

GAINS = ROOT / "config" / "circuit_apo.yaml"
DEFAULT_HEARTBEAT = 0.1  # [s] the plant's and the observer's writers (their shipped profile files)
SHIPPED_PERIOD = "<sec>0</sec>\n        <nanosec>100000000</nanosec>"  # that period as the files write it


class World:
    """A listener (y, f_hat) in a context of its own, and the node processes of one measurement."""

    def __init__(self, domain: int, tmp: Path, ns: str, heartbeat: float, depth: int = 1000):
        import rclpy
        from rclpy.context import Context
        from rclpy.experimental import EventsExecutor
        from rclpy.node import Node
        from diagnostic_msgs.msg import DiagnosticArray
        from sensor_msgs.msg import JointState

        from apo_ros.ros.messages import DIAGNOSTICS_QOS, stamp_to_ns, vector_qos

        self.rclpy, self.ns, self.tmp = rclpy, ns, tmp
        self.env = ros_env(domain, str(tmp / "roslog"))
        self.ctx = Context()
        rclpy.init(context=self.ctx, domain_id=domain)
        self.ex = EventsExecutor(context=self.ctx)
        node = Node("listener", namespace=ns, context=self.ctx)
        self.ex.add_node(node)
        self.y, self.f_hat, self.arrivals = [], [], []  # stamps [ns]; f_hat's arrival times here [s, monotonic]

        def on_f_hat(m):
            self.f_hat.append(stamp_to_ns(m.header.stamp))
            self.arrivals.append(time.monotonic())
        node.create_subscription(JointState, "y", lambda m: self.y.append(stamp_to_ns(m.header.stamp)), vector_qos(depth))
        self.sub = node.create_subscription(JointState, "f_hat", on_f_hat, vector_qos(depth))
        self.diag: dict = {}  # the observer's latest /diagnostics KeyValues (its own counters)
        node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, DIAGNOSTICS_QOS)
        self.procs: list[NodeProcess] = []
        self.node_env = {"observer": self.env, "plant": self.env}  # the shipped profiles: 100 ms
        if heartbeat != DEFAULT_HEARTBEAT:  # copies of them with another heartbeat period
            period = f"<sec>{int(heartbeat)}</sec><nanosec>{round(heartbeat % 1 * 1e9)}</nanosec>"
            files = {}
            for node in ("plant", "observer"):
                text = (ROOT / "config" / f"fastdds_{node}.xml").read_text()
                assert SHIPPED_PERIOD in text, node
                files[node] = tmp / f"fastdds_{node}.xml"
                files[node].write_text(text.replace(SHIPPED_PERIOD, period))
            self.node_env = {"plant": dict(self.env, FASTRTPS_DEFAULT_PROFILES_FILE=str(files["plant"])),
                             "observer": dict(self.env, FASTRTPS_DEFAULT_PROFILES_FILE=str(files["observer"]),
                                              RMW_FASTRTPS_USE_QOS_FROM_XML="1")}  # as with its own file

    def _on_diag(self, msg) -> None:
        for st in msg.status:
            if st.name.startswith("apo_ros observer"):
                self.diag = {kv.key: kv.value for kv in st.values}

    def start(self, module: str, ros_args: list[str], log: str, args=None, env=None, timeout=120) -> NodeProcess:
        p = NodeProcess(module, [*ros_args, "-r", f"__ns:={self.ns}"], env or self.env, timeout, self.tmp / log, args=args)
        self.procs.append(p)
        return p

    def observer(self, depth: int, log: str = "observer.log", pending: int | None = None) -> NodeProcess:
        extra = [] if pending is None else ["-p", f"pairing.max_pending:={pending}"]
        return self.start("apo_ros.ros.observer_node", ["--params-file", str(GAINS), "-p", f"qos.depth:={depth}", *extra], log,
                          env=self.node_env["observer"])

    def plant(self, params: dict) -> NodeProcess:
        return self.start("apo_ros.ros.plant_node", [a for k, v in params.items() for a in ("-p", f"{k}:={v}")], "plant.log",
                          env=self.node_env["plant"])

    def spin(self, seconds: float, until=None) -> bool:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            if until is not None and until():
                return True
            self.ex.spin_once(timeout_sec=0.05)
        return until is not None and until()

    def close(self) -> None:
        for p in self.procs:
            p.stop(5)
        self.ex.shutdown()
        self.rclpy.shutdown(context=self.ctx)


def burst(depth: int, heartbeat: float, domain: int, tmp: Path, pending: int | None = None) -> dict:
    w = World(domain, tmp, "/burst", heartbeat, depth)
    try:
        obs = w.observer(depth, pending=pending)
        w.spin(30, lambda: w.sub.get_publisher_count() >= 1)
        plant = w.plant({"rate": 1000.0, "duration": 30.0, "wait_for_subscribers": 2, "wait_topics": "['y']",
                         "start_delay": 1.0, "qos.depth": depth})
        w.spin(40, lambda: len(w.f_hat) > 2000)
        base = rss_kib(obs.proc.pid) / 1024
        fl = w.start("bench.flood_node", [], "flood.log", args=["big", "--count", "300", "--bytes", "8000000",
                                                                "--linger", "4"])
        peak = base
        while fl.running():
            w.spin(0.1)
            peak = max(peak, rss_kib(obs.proc.pid) / 1024)
        t_end, back = time.monotonic(), None
        while time.monotonic() - t_end < 8.0:
            w.spin(0.1)
            if back is None and rss_kib(obs.proc.pid) / 1024 <= base + 50:
                back = time.monotonic() - t_end
        w.spin(60, lambda: not plant.running())
        w.spin(5.0)  # the observer catches up
        res = json.loads([ln for ln in fl.output().splitlines() if ln.startswith("{")][-1])
        y = set(w.y)
        d = w.diag
        return dict(depth=depth, heartbeat=heartbeat, samples=len(y), lost=len(y - set(w.f_hat)), burst_s=(res["end_ns"] - res["start_ns"]) * 1e-9,
                    rss_base=base, rss_peak=peak, rss_back_s=back, load=os.getloadavg()[0],
                    pending=pending, **{k: int(d.get(k, -1)) for k in ("missing", "unpaired", "oversized")}, estimated=int(d.get("samples", -1)))
    finally:
        w.close()


def restart(depth: int, heartbeat: float, domain: int, tmp: Path, pending: int | None = None) -> dict:
    from apo_ros.ros.launch import shm_clean

    w = World(domain, tmp, "/kill", heartbeat, depth)
    try:
        first = w.observer(depth, "observer_a.log", pending)
        w.spin(30, lambda: w.sub.get_publisher_count() >= 1)
        plant = w.plant({"rate": 200.0, "duration": 14.0, "wait_for_subscribers": 1, "wait_topics": "['y']",
                         "qos.depth": depth})
        w.spin(60, lambda: len(w.f_hat) >= 1200)
        first.proc.kill()
        first.proc.wait()
        shm_clean()
        killed_at = max(w.f_hat)
        w.observer(depth, "observer_b.log", pending)
        w.spin(60, lambda: not plant.running())
        w.spin(0.5)
        after = sorted(s for s in w.f_hat if s > killed_at)
        # from the kill to the start of the last unbroken run of estimates (none missing at 200 Hz)
        k = len(after) - 1
        while k > 0 and after[k] - after[k - 1] <= 7_500_000:
            k -= 1
        return dict(depth=depth, heartbeat=heartbeat, pending=pending, gap_s=(after[0] - killed_at) * 1e-9 if after else None,
                    steady_s=(after[k] - killed_at) * 1e-9 if after else None, after=len(after), load=os.getloadavg()[0])
    finally:
        w.close()


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--variants", nargs="+", default=["1000:3:4096", "16384:3", "1000", "16384"],
                    help="DEPTH[:HEARTBEAT [s][:PENDING]] (default: the shipped 0.1 s and the node's pairing window); "
                         "1000:3:4096 is what the nodes had before")
    ap.add_argument("--only", choices=("burst", "restart"))
    a = ap.parse_args()
    require_private_network()
    def variant(v: str):
        f = v.split(":") + ["", ""]
        return int(f[0]), float(f[1]) if f[1] else DEFAULT_HEARTBEAT, int(f[2]) if f[2] else None
    variants = [variant(v) for v in a.variants]
    bursts, restarts = [], []
    domain = 80
    for r in range(a.rounds):
        for depth, hb, pending in variants:
            for kind, fn, rows in (("burst", burst, bursts), ("restart", restart, restarts)):
                if a.only and kind != a.only:
                    continue
                with tempfile.TemporaryDirectory() as tmp:
                    row = fn(depth, hb, domain, Path(tmp), pending)
                domain += 1
                row["round"] = r + 1
                rows.append(row)
                print(kind, row, flush=True)
    md = [f"`qos.depth` (observer, plant, listener), the writers' heartbeat period and the observer's pairing window, "
          f"alternating, {a.rounds} rounds, on {os.cpu_count()} cores shared with other work; the shipped defaults: "
          f"16384, 0.1 s, 16384; before: 1000, 3 s, 4096", "",
          "Burst: plant at 1 kHz, 300 x 8 MB on u; samples without an f_hat at the listener (target: none)", "",
          "| round | depth | heartbeat | pairing window | plant samples | lost | the observer's count: estimated / "
          "missing / unpaired / 8 MB messages taken | burst s | observer RSS MiB before / peak | back within 50 MiB "
          "after | load |",
          "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]

    def back(b):
        return "never (8 s)" if b["rss_back_s"] is None else f"{b['rss_back_s']:.1f} s"

    def gap(r, key="gap_s"):
        return "never" if r[key] is None else f"{r[key]:.2f} s"

    from apo_ros.core.pipeline import PipelineSettings

    def window(row):
        return f"{row['pending']}" if row["pending"] is not None else f"{PipelineSettings().max_pending} (default)"

    md += [f"| {b['round']} | {b['depth']} | {b['heartbeat']:g} s | {window(b)} | {b['samples']} | {b['lost']} | "
           f"{b['estimated']} / {b['missing']} / {b['unpaired']} / {b['oversized']} | {b['burst_s']:.1f} | {b['rss_base']:.0f} / "
           f"{b['rss_peak']:.0f} | {back(b)} | {b['load']:.1f} |" for b in bursts]
    md += ["", "Restart: plant at 200 Hz, observer SIGKILLed 6 s in and a new one started; in plant time from the "
           "last estimate of the old one: the first of the new one, and the start of its unbroken run to the end "
           "(the plant sends about 1450 samples after the kill)", "",
           "| round | depth | heartbeat | pairing window | first estimate | estimates unbroken from | estimates after the "
           "kill | load |",
           "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    md += [f"| {r['round']} | {r['depth']} | {r['heartbeat']:g} s | {window(r)} | {gap(r)} | {gap(r, 'steady_s')} | {r['after']} | "
           f"{r['load']:.1f} |" for r in restarts]
    save("burst_depth", dict(bursts=bursts, restarts=restarts), "\n".join(md))


if __name__ == "__main__":
    main()
