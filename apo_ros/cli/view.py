"""``view``: the observer's topics (live) or a bag, on a Foxglove WebSocket server for Foxglove or
Lichtblick (docs/view.md).

    apo_ros view [--namespace NS] [--host 127.0.0.1] [--port 8765]     # live, every namespace found
    apo_ros view BAG [--namespace NS] [--port 8765]                     # a bag, with playback control
"""
from __future__ import annotations

import argparse
import os
import sys

from ..errors import ParameterError
from ..view.server import DEFAULT_HOST, DEFAULT_PORT, MESSAGE_BACKLOG, ViewServer
from .common import run_main

NICE = 10  # the view's CPU priority below the observer's and the plant's (bench/results/latency_view.md)
SCHED = "nice"  # how the view yields the CPU: idle (Linux SCHED_IDLE), nice (--nice), normal


def parser() -> argparse.ArgumentParser:
    """The ``view`` command line (its ``--help``)."""
    ap = argparse.ArgumentParser(prog="view", description="the apo topics (live) or a bag on a Foxglove WebSocket "
                                 "server: open ws://127.0.0.1:8765 in Foxglove or Lichtblick with the layout "
                                 "config/foxglove/apo_ros.json (docs/view.md)",
                                 formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    ap.add_argument("bag", nargs="?", help="a bag folder to serve with playback control; without it, the live topics")
    ap.add_argument("--namespace", default="", help="only the topics of this namespace and /diagnostics "
                    "(empty: every namespace found)")
    ap.add_argument("--host", default=DEFAULT_HOST, help="loopback address to listen on")
    ap.add_argument("--port", type=int, default=DEFAULT_PORT, help="port (0: any free one)")
    ap.add_argument("--backlog", type=int, default=MESSAGE_BACKLOG,
                    help="messages queued per client before the oldest is dropped")
    ap.add_argument("--nice", type=int, default=NICE, help="lower this process's CPU priority by this much "
                    "(a view yields the CPU to the nodes it shows; 0 keeps it)")
    ap.add_argument("--sched", choices=("idle", "nice", "normal"), default=SCHED,
                    help="how the view yields the CPU to the nodes it shows: idle = Linux SCHED_IDLE (only "
                    "CPU time no other process wants), nice = lower priority by --nice, normal = as started")
    return ap


def yield_cpu(sched: str, nice: int) -> None:
    """Lower this process's CPU priority as ``--sched``/``--nice`` say."""
    if sched == "idle":
        os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))
    elif sched == "nice" and nice:
        os.nice(nice)


def view_main(argv: list[str] | None = None) -> int:
    ap = parser()
    argv = list(sys.argv[1:] if argv is None else argv)
    ros_args = argv[argv.index("--ros-args"):] if "--ros-args" in argv else []
    args = ap.parse_args(argv[:len(argv) - len(ros_args)])
    if not 0 <= args.nice <= 19:
        raise ParameterError(f"must be 0..19, got {args.nice}", "--nice")
    yield_cpu(args.sched, args.nice)
    if args.bag is not None:
        if ros_args:
            raise ParameterError("--ros-args are for the live view, not a bag", "--ros-args")
        from ..view.bag import serve_bag

        return serve_bag(args.bag, args.host, args.port, args.backlog, args.namespace)
    server = ViewServer(args.host, args.port, "apo_ros view", args.backlog)  # before ROS: a port in use ends it here
    from ..ros.viewer import serve_live

    return serve_live(server, args.namespace, ros_args)


def entry() -> int:
    return run_main(view_main)
