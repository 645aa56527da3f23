"""The live demo: plant and observer as separate processes on real topics, a live one-line
status, and at the end the metrics computed from the topics (f_hat against the true f per fault
window, detection delays from /diagnostics)."""
from __future__ import annotations

import os
import re
import shutil
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.experimental import EventsExecutor

from ..errors import ApoError
from ..io.gains import load_gains, require_model_match
from ..core.model import load_model
from ..io.paths import config_file
from ..sim.metrics import RunMetrics, compute_metrics, fault_windows_from_truth, metrics_table, seconds_from_start
from ..sim.simulation import channel_names
from ..core.pipeline import LEVEL_NAMES
from .collector import Collector, flags_from_diagnostics
from .launch import NodeProcess, require_private_network, ros_env


DEMO_TOPICS = ("x", "f", "x_hat", "residual", "f_hat")  # what the metrics need (fewer topics, less load)
# After the plant's last sample the observer and this collector may still be behind it (a loaded
# machine: on 2 cores at 1 kHz the three processes take about 1.6 of them): wait until every
# sample the plant sent is here and estimated, or nothing new has come for QUIET_S, at most
# CATCH_UP_S (the middleware keeps qos.depth = 16 s of samples at 1 kHz).
QUIET_S, CATCH_UP_S = 2.0, 30.0


@dataclass
class DemoOptions:
    gains: str
    model: str = ""  # '' = the package's circuit
    scenario: str = ""
    allow_model_mismatch: bool = False
    namespace: str = "/apo"
    rate: float = 0.0
    duration: float = 0.0
    noise_std: float = -1.0
    speed: float = 0.0  # > 0: sim time (/clock) at this many times real time
    domain_id: int | None = None
    log_dir: str = "out/demo"
    executor: str = "events"
    allow_network: bool = False  # the demo is meant for tools/netns.sh; this skips the check


@dataclass
class DemoResult:
    metrics: RunMetrics
    samples: int
    expected: int
    plant_rc: int
    observer_rc: int
    table: str


def status_line(col: Collector, labels, width: int = 80) -> str:
    """One line of at most ``width`` - 1 characters: time, per fault channel f and f̂, the
    observer's status, samples so far."""
    f = col.latest("f")
    fh = col.latest("f_hat")
    if f is None or fh is None:
        return "waiting for the first samples..."[: width - 1]
    t = (f[0] - min(col.samples["f"])) / 1e9
    parts = [f"{t:6.2f} s"]
    for j, lab in enumerate(labels):
        parts.append(f"{lab} {f[1][j]:+.2f}/{fh[1][j]:+.2f}")
    d = col.diagnostics[-1] if col.diagnostics else None
    parts.append(f"{col.counts['f_hat']} samples")
    line = " | ".join(parts)
    if d is not None:  # the status last, cut to what fits
        line += f" | {LEVEL_NAMES.get(d.level, d.level)}: {d.message}"
    return line[: width - 1]


def run_demo(o: DemoOptions, out=sys.stdout) -> DemoResult | None:
    """The demo; None when SIGINT/SIGTERM ended it early (the nodes are stopped cleanly)."""
    if not o.allow_network:
        require_private_network()
    gf = load_gains(o.gains)
    model_path = o.model or str(config_file("circuit.yaml"))
    require_model_match(gf, load_model(model_path), o.gains, o.allow_model_mismatch,
                        lambda t: print(t, file=sys.stderr))
    labels = gf.gains.labels["faults"]
    logs = Path(o.log_dir)
    logs.mkdir(parents=True, exist_ok=True)
    domain = o.domain_id if o.domain_id is not None else int(os.environ.get("ROS_DOMAIN_ID", "0"))
    env = ros_env(domain, str(logs / "ros"))
    sim = o.speed > 0
    # start once the observer (on y) and this collector (on f) are listening
    plant_args = ["-r", f"__ns:={o.namespace}", "-p", "wait_for_subscribers:=1", "-p", "wait_topics:=['y', 'f']",
                  "-p", "wait_timeout:=30.0"]
    for name, val in (("model", model_path), ("scenario", o.scenario), ("rate", o.rate), ("duration", o.duration),
                      ("noise_std", o.noise_std)):
        if (isinstance(val, str) and val) or (not isinstance(val, str) and val > 0 or (name == "noise_std" and val >= 0)):
            plant_args += ["-p", f"{name}:={float(val) if not isinstance(val, str) else val}"]
    if sim:
        plant_args += ["-p", "publish_clock:=true", "-p", f"realtime_factor:={float(o.speed)}"]
    obs_args = ["--params-file", o.gains, "-r", f"__ns:={o.namespace}", "-p", f"executor:={o.executor}"]
    if sim:
        obs_args += ["-p", "use_sim_time:=true"]
    rclpy.init(domain_id=domain)
    col = Collector(o.namespace, topics=DEMO_TOPICS)
    ex = EventsExecutor()
    ex.add_node(col)
    observer = NodeProcess("apo_ros.ros.observer_node", obs_args, env, timeout=3600, log=logs / "observer.log")
    end = time.monotonic() + 30.0  # the observer's outputs reach us before the first sample is sent
    while not col.matched(["f_hat"]) and observer.running() and time.monotonic() < end:
        ex.spin_once(timeout_sec=0.05)
    plant = NodeProcess("apo_ros.ros.plant_node", plant_args, env, timeout=3600, log=logs / "plant.log")
    tty = out.isatty()
    width = shutil.get_terminal_size((80, 24)).columns if tty else 200
    last_print = 0.0
    interrupted = False
    try:
        while plant.running():
            try:
                ex.spin_once(timeout_sec=0.02)
            except (ExternalShutdownException, KeyboardInterrupt):
                interrupted = True
                break
            if not rclpy.ok():  # SIGINT/SIGTERM (rclpy's handlers shut the context down)
                interrupted = True
                break
            now = time.monotonic()
            if now - last_print > (0.2 if tty else 5.0):
                line = status_line(col, labels, width)
                print(f"\r{line}\x1b[K" if tty else line, end="" if tty else "\n", file=out, flush=True)
                last_print = now
            if not observer.running():
                break
        sent = plant_samples(plant.output()) if not interrupted else None
        if not interrupted:
            interrupted = not catch_up(ex, col, sent)
        if interrupted:
            end_line = f"interrupted after {col.counts['f_hat']} samples"
        else:
            total = sent if sent is not None else col.counts["f"]
            end_line = f"finished: {col.counts['f_hat']} of {total} samples estimated"
            if col.counts["f"] < total:
                end_line += f" (the truth f of {col.counts['f']} reached this demo)"
            if col.counts["f_hat"] < total:  # samples the middleware dropped: the machine did not keep up
                end_line += (f"\nwarning: {total - col.counts['f_hat']} samples without an estimate: plant, observer "
                             f"and this demo did not keep up at {plant_rate(plant.output()) or 'this'} Hz on "
                             f"{os.cpu_count()} cores (the observer's own count: {observer_count(col)}); "
                             "try a lower --rate")
        print(f"\r{end_line}\x1b[K" if tty else end_line, file=out, flush=True)
    finally:
        plant_rc = plant.stop() if interrupted else plant.wait(10)
        observer_rc = observer.stop()
        ex.shutdown()
        col.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
    if interrupted:
        return None
    if plant_rc != 0 or observer_rc != 0:
        raise ApoError(f"plant exited {plant_rc}, observer {observer_rc}; logs in {logs}: "
                       + " ".join((plant.output()[-600:] + " " + observer.output()[-600:]).split()), "demo")
    got = col.collected(DEMO_TOPICS)
    t = seconds_from_start(got.t_ns)
    f = got.data["f"]
    flags = flags_from_diagnostics(col.diagnostics, labels, got.t_ns)
    windows = fault_windows_from_truth(t, f)
    met = compute_metrics(t, f, got.data["f_hat"], windows, flags, got.data["x"], got.data["x_hat"], got.data["residual"],
                          channel_names(labels))
    table = metrics_table({"APO (live)" if gf.gains.kind == "apo" else "PIPO (live)": met})
    return DemoResult(met, len(got.t_ns), sent if sent is not None else col.counts["f"], plant_rc, observer_rc, table)


def plant_rate(log: str) -> str | None:
    """The plant's rate as its start-up line gives it (``...: 1000 Hz, 40 s, ...``)."""
    found = re.findall(r"'[^']*': ([0-9.]+) Hz, ", log)
    return found[-1] if found else None


def observer_count(col: Collector) -> str:
    """samples / missing / gaps from the observer's last /diagnostics."""
    v = col.diagnostics[-1].values if col.diagnostics else {}
    return ", ".join(f"{v[k]} {k}" for k in ("samples", "missing", "gaps") if k in v) or "none"


def plant_samples(log: str) -> int | None:
    """The samples the plant sent, from its last log line ``done: N samples`` (None without one)."""
    found = re.findall(r"done: (\d+) samples", log)
    return int(found[-1]) if found else None


def catch_up(ex, col: Collector, sent: int | None) -> bool:
    """Spin until the collector has f and f_hat of every one of the ``sent`` samples, or nothing
    new came for ``QUIET_S``, at most ``CATCH_UP_S`` (see QUIET_S). False if SIGINT/SIGTERM
    came meanwhile."""
    start = time.monotonic()
    last, since = None, start
    while time.monotonic() - start < CATCH_UP_S:
        if not rclpy.ok():
            return False
        c = (col.counts["f"], col.counts["f_hat"])
        if (sent is None or c[0] >= sent) and c[1] >= c[0]:
            return True
        if c != last:
            last, since = c, time.monotonic()
        elif time.monotonic() - since > QUIET_S:
            return True
        try:
            ex.spin_once(timeout_sec=0.05)
        except (ExternalShutdownException, KeyboardInterrupt):
            return False
    return True
