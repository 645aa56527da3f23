"""Fleet commands (no ROS): ``batch`` (every bag of a fleet through the offline pipeline, one
table) and ``montecarlo`` (randomised runs of a design: ROC, delays, isolation, thresholds for a
target false-alarm rate). Both run their tasks on Ray or plain processes (jobs/engine.py)."""
from __future__ import annotations

import argparse
import sys

from ..errors import GainsError, ParameterError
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
    from ..jobs.offline import GAINS_MISFIT

    misfit = [r for r in res.new_rows if r["status"] == "error" and GAINS_MISFIT in r["error"]]
    if misfit:  # the table is written; but gains for another model are a bad argument, not a bag's fault
        raise GainsError(f"the gains do not fit {len(misfit)} of the bags (e.g. {misfit[0]['error']})", a.gains)
    return 0


def batch_entry() -> int:
    return run_main(batch_main)


def montecarlo_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="montecarlo", formatter_class=FORMATTER,
                                 description="N randomised runs of a design drawn from a spec file: per actuator the "
                                             "ROC (detection probability vs false alarms per hour), delay quantiles, "
                                             "isolation rate, f_hat RMSE quantiles; figures and tables in DIR")
    ap.add_argument("model", help="plant model file")
    ap.add_argument("gains", help="gains file designed for it (its detection thresholds are the base of the grid)")
    ap.add_argument("--runs", type=int, default=200, help="how many runs")
    ap.add_argument("-o", "--output", required=True, metavar="DIR", help="folder for the tables and figures")
    ap.add_argument("--spec", help="spec file (format apo_ros/montecarlo/1, docs/fleet.md); default: the built-in one")
    ap.add_argument("--target-false-alarms", type=float, metavar="RATE",
                    help="[1/h] choose per actuator the threshold for at most this false-alarm rate and write a copy "
                         "of the gains with it (provenance and confidence interval in its header)")
    ap.add_argument("--gains-out", help="where that copy goes (default: DIR/gains_<RATE>fa.yaml)")
    ap.add_argument("--chunk", type=int, help="runs per task (default: about four tasks per worker)")
    ap.add_argument("--no-plots", action="store_true", help="do not draw the figures")
    gc = ap.add_argument_group("checking a design against its specification (docs/tuning.md#designing-from-a-"
                               "specification)")
    gc.add_argument("--check", action="store_true",
                    help="instead of the ROC: fault-free runs over --fault-free-hours count the false alarms per "
                         "channel against the rate the thresholds were set for (with its 95 %% interval), and "
                         "--runs step faults per channel of the design's --detect size count how often its flag "
                         "rises within the design's window; one line per channel, exit 1 when not met")
    gc.add_argument("--fault-free-hours", type=float, default=1.0, metavar="H",
                    help="with --check: fault-free hours simulated (runs of the spec file's duration)")
    gc.add_argument("--check-scale", type=float, nargs="+", default=[], metavar="X",
                    help="with --check: also steps of X times the design's smallest detectable fault (its "
                         "report's figure: probability >= 0.9 expected at X >= 1)")
    _engine_options(ap)
    return ap


def montecarlo_main(argv: list[str] | None = None) -> int:
    from ..jobs.montecarlo import check_design, run_montecarlo, summary_table

    a = montecarlo_parser().parse_args(argv)
    if a.check:
        if a.target_false_alarms is not None:
            raise ParameterError("--check checks the thresholds the gains file has; choose new ones without it",
                             "--target-false-alarms")
        with Progress("montecarlo --check", unit="run") as bar:
            chk = check_design(a.model, a.gains, a.output, a.runs, a.fault_free_hours, a.check_scale, a.spec,
                               a.engine, a.ray, a.workers, bar)
        print(chk.text())
        print(f"checked in {chk.seconds:.1f} s -> {a.output}/check.md")
        for f in chk.failed[:10]:
            print(f"  run {f['index']} failed: {f['error']}", file=sys.stderr)
        return 0 if chk.met and not chk.failed else 1
    with Progress("montecarlo", unit="run") as bar:
        res = run_montecarlo(a.model, a.gains, a.runs, a.output, a.spec, a.target_false_alarms, a.gains_out,
                             a.engine, a.ray, a.workers, a.chunk, not a.no_plots, bar)
    print(summary_table(res))
    for w in res.warnings:
        print(f"warning: {w}", file=sys.stderr)
    e = res.engine
    print(f"{len(res.runs)} runs in {res.seconds:.1f} s ({len(res.runs) / max(res.seconds, 1e-9):.1f} runs/s) on "
          f"{e.engine} ({e.address}, {e.workers} workers, up in {e.startup_seconds:.1f} s) -> {a.output}")
    if res.chosen:
        print(f"gains with the chosen thresholds: {res.chosen['gains']}")
    for f in res.failed[:10]:
        print(f"  run {f['index']} failed: {f['error']}", file=sys.stderr)
    return 0 if not res.failed else 1


def montecarlo_entry() -> int:
    return run_main(montecarlo_main)
