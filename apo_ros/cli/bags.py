"""Bag commands without ROS: ``offline`` (the observer over a bag, into a new bag), ``report``
(Figures 2-5 and metrics from a bag), ``recover`` (make a cut-short bag complete)."""
from __future__ import annotations

import argparse
import sys

from ..io.bag import recover
from ..jobs.offline import run_offline
from ..io.paths import config_file
from ..errors import DesignError
from .common import Progress, run_main


FORMATTER = argparse.ArgumentDefaultsHelpFormatter


def offline_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="offline", formatter_class=FORMATTER,
                                 description="the observer over a bag's u, y, theta, as fast as possible, writing "
                                             "x_hat, residual, f_hat and fault_state into a new bag")
    ap.add_argument("bag", help="input bag folder")
    ap.add_argument("-o", "--output", required=True, help="new bag folder (must not exist, or be empty)")
    ap.add_argument("--gains", default=str(config_file("circuit_apo.yaml")), help="gains file")
    ap.add_argument("--namespace", help="whose u, y, theta (default: the only namespace that has them); with "
                    "--sources, where the outputs go (default /apo)")
    ap.add_argument("--sources", metavar="FILE",
                    help="sources file: the model's signals from the bag's own topics, any message type and field, "
                         "at their own rates (docs/formats.md#sources-file), instead of u, y, theta JointStates")
    ap.add_argument("--outputs-only", action="store_true", help="do not copy the input messages into the new bag")
    ap.add_argument("--compression", choices=("lz4", "zstd", "none"), default="lz4",
                    help="of the new bag's chunks (the copied input chunks keep their own)")
    return ap


def report_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="report", formatter_class=FORMATTER,
                                 description="Figures 2-5 (PNG) and, with the true f, the metrics from a bag")
    ap.add_argument("bag", help="bag folder with f_hat and residual topics")
    ap.add_argument("--out", default="out/report", help="folder for the PNG files")
    ap.add_argument("--namespace", nargs="+", help="observer namespaces (default: every one with f_hat)")
    return ap


def recover_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="recover", formatter_class=FORMATTER, description=recover.__doc__)
    ap.add_argument("bag", help="bag folder (a complete one is left as it is)")
    return ap


def offline_main(argv: list[str] | None = None) -> int:
    a = offline_parser().parse_args(argv)
    with Progress("offline") as bar:
        res = run_offline(a.bag, a.output, a.gains, a.namespace, a.outputs_only, a.compression, bar,
                          sources=a.sources)
    c = res.counters
    how = "batch core" if res.batch else "partly message by message"
    print(f"{res.samples} samples from {res.messages_in} messages in {res.seconds:.2f} s "
          f"({res.samples / max(res.seconds, 1e-9):,.0f} samples/s end to end; estimating {res.estimate_seconds:.2f} s, "
          f"{how}; {res.chunks_copied} input chunks copied as they were) -> {a.output}")
    print(f"rejected {c.rejected}, missing {c.missing}, gaps {c.gaps}, resets {c.resets}, clipped {c.clipped}, "
          f"diverged {c.diverged}")
    if a.sources:
        print(f"sources: {c.skipped} samples skipped, {c.unmatched_outputs} output messages without a partner, "
              f"{c.late} messages older than their topic's last")
        for lab, (n, topic, since) in res.skipped.items():
            held = "no value yet" if since is None else f"its last value from {since * 1e-9:.6f} s"
            print(f"  skipped {n}: {lab} on {topic} older than its hold ({held})")
    if res.reader_rss_mb is not None:
        print(f"read in a process of its own (peak memory {res.reader_rss_mb:.0f} MB, beside this one's)")
    if res.unsorted:
        print("note: the input's chunks are out of log-time order in the file; they were read in log-time order", file=sys.stderr)
    if res.damage:
        print(f"warning: {res.damage}; what was intact was used", file=sys.stderr)
    if res.diverged:  # the output is kept (every sample before and after, the observer restarted), but it failed
        raise DesignError(f"{c.diverged} sample(s) diverged, the first: {res.diverged}", f"offline {a.bag}")
    return 0


def report_main(argv: list[str] | None = None) -> int:
    from ..jobs.report import ENVELOPE_BINS, RAW_LIMIT, make_report  # here: its imports (scipy, matplotlib) are report's

    a = report_parser().parse_args(argv)
    with Progress("report") as bar:
        rep = make_report(a.bag, a.out, a.namespace, bar)
    print(rep.table)
    how = (f"min/max envelopes of {ENVELOPE_BINS} bins per curve (more than {RAW_LIMIT} samples)" if rep.envelope
           else "every sample")
    print(f"samples: {', '.join(f'{ns} {n}' for ns, n in rep.samples.items())}; figures show {how}")
    print("figures: " + " ".join(str(f) for f in rep.files))
    if rep.late:
        print(f"note: {rep.late} messages stamped before samples already aligned were left out", file=sys.stderr)
    if rep.damage:
        print(f"warning: {rep.damage}; what was intact was used", file=sys.stderr)
    return 0


def recover_main(argv: list[str] | None = None) -> int:
    a = recover_parser().parse_args(argv)
    with Progress("recover") as bar:
        note = recover(a.bag, bar)
    print(note)
    return 0


def offline_entry() -> int:
    return run_main(offline_main)


def report_entry() -> int:
    return run_main(report_main)


def recover_entry() -> int:
    return run_main(recover_main)
