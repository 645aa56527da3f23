"""``demo``: the paper scenario live - plant and observer as separate processes on real topics,
a live status line, and the metrics computed from the topics at the end. Run it through
tools/netns.sh (it refuses to start DDS on a real network interface)."""
from __future__ import annotations

import argparse
import sys

from ..io.paths import config_file
from ..ros.demo import DemoOptions, run_demo
from .common import run_main


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="demo", description=__doc__, formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    ap.add_argument("--gains", default=str(config_file("circuit_apo.yaml")), help="gains file (the shipped APO)")
    ap.add_argument("--model", default="", help="plant model file ('' = the package's circuit)")
    ap.add_argument("--allow-model-mismatch", action="store_true",
                    help="run gains designed for another model anyway (with a warning)")
    ap.add_argument("--scenario", default="", help="scenario file ('' = the paper scenario for the circuit)")
    ap.add_argument("--namespace", default="/apo", help="the plant's and the observer's namespace")
    ap.add_argument("--rate", type=float, default=0.0, help="sample rate [Hz] (0 = the scenario's, 1 kHz)")
    ap.add_argument("--duration", type=float, default=0.0, help="[s] (0 = the scenario's, 40 s)")
    ap.add_argument("--noise-std", type=float, default=-1.0, help="sensor noise std (< 0 = the scenario's)")
    ap.add_argument("--speed", type=float, default=0.0,
                    help="run on sim time (/clock) this many times faster than real time (0 = real time, wall stamps)")
    ap.add_argument("--executor", choices=("events", "single"), default="events",
                    help="the observer's executor (docs/nodes.md)")
    ap.add_argument("--logs", default="out/demo", help="folder for the nodes' logs")
    ap.add_argument("--allow-network", action="store_true",
                    help="run even outside a private network namespace (DDS then uses your real network)")
    return ap


def main(argv: list[str] | None = None) -> int:
    a = parser().parse_args(argv)
    res = run_demo(DemoOptions(gains=a.gains, model=a.model, allow_model_mismatch=a.allow_model_mismatch,
                               scenario=a.scenario, namespace=a.namespace, rate=a.rate, duration=a.duration,
                               noise_std=a.noise_std, speed=a.speed, log_dir=a.logs, executor=a.executor,
                               allow_network=a.allow_network))
    if res is None:  # interrupted (SIGINT/SIGTERM): the nodes were stopped, nothing to report
        return 0
    print(f"{res.samples} of {res.expected} samples estimated on the topics; metrics from the topics:")
    print(res.table)
    return 0


def entry() -> int:
    return run_main(main, interrupted=0)  # Ctrl-C before rclpy took over the signals: still a clean stop


if __name__ == "__main__":
    sys.exit(entry())
