"""Fleet commands (no ROS): ``batch`` (every bag of a fleet through the offline pipeline, one
table) and ``montecarlo`` (randomised runs of a design: ROC, delays, isolation, thresholds for a
target false-alarm rate). Both run their tasks on Ray or plain processes (jobs/engine.py)."""
from __future__ import annotations

import argparse
import sys

from ..io.paths import config_file
from ..jobs.engine import ENGINES, RAY_MIN_TASKS
from .common import Progress, run_main

FORMATTER = argparse.ArgumentDefaultsHelpFormatter


def _engine_options(ap: argparse.ArgumentParser) -> None:
    ap.add_argument("--ray", metavar="ADDRESS",
                    help="send the work to this Ray cluster (HOST:PORT of its head, or ray://HOST:10001); "
                         "default: this machine")
    ap.add_argument("--workers", type=int, help="parallel tasks on this machine (default: its cores)")
    ap.add_argument("--engine", choices=ENGINES, default="auto",
                    help=f"ray, plain processes, or auto: Ray with --ray or from {RAY_MIN_TASKS} tasks on, "
                         "else processes (docs/fleet.md)")


def batch_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="batch", formatter_class=FORMATTER,
                                 description="every bag under the given folders or globs through the offline "
                                             "pipeline: one row per bag and namespace in RESULTS/bags.parquet "
                                             "and RESULTS/bags.csv (docs/fleet.md lists the columns)")
    ap.add_argument("paths", nargs="+", metavar="PATH", help="bag folders, folders with bags in them, or globs")
    ap.add_argument("-o", "--output", required=True, metavar="RESULTS",
                    help="results folder; bags already in it with the same path and content hash are skipped")
    ap.add_argument("--gains", default=str(config_file("circuit_apo.yaml")), help="gains file")
    ap.add_argument("--namespace", help="only this namespace of each bag (default: every one with u, y, theta)")
    ap.add_argument("--force", action="store_true", help="run every bag again, even those already done")
    ap.add_argument("--outputs", metavar="DIR", help="also keep each bag's output bag (x_hat, residual, f_hat, "
                                                     "fault_state) in this folder")
    _engine_options(ap)
    return ap


def batch_main(argv: list[str] | None = None) -> int:
    from ..jobs.batch import run_batch

    a = batch_parser().parse_args(argv)
    with Progress("batch", unit="bag") as bar:
        res = run_batch(a.paths, a.output, a.gains, a.namespace, a.force, a.engine, a.ray, a.workers,
                        a.outputs, bar)
    how = (f"{res.engine.engine} ({res.engine.address}, {res.engine.workers} workers, "
           f"up in {res.engine.startup_seconds:.1f} s)") if res.engine else "nothing to run"
    print(f"{res.ran} bags run, {res.skipped} unchanged and skipped, {res.errors} with errors, "
          f"in {res.seconds:.1f} s on {how} -> {res.parquet}, {res.csv}")
    for r in res.new_rows:
        if r["status"] != "ok":
            print(f"  {r['status']}: {r['bag']}: {r['error']}", file=sys.stderr)
    return 0


def batch_entry() -> int:
    return run_main(batch_main)
