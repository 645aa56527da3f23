"""``record``: topics into a rosbag2 bag folder (MCAP), exact CDR bytes from raw subscriptions.

    python -m apo_ros record -o bags/run1                 # every apo topic and /diagnostics
    python -m apo_ros record -o bags/run1 --namespace /plant1 --duration 40
    python -m apo_ros record -o bags/run1 --topics /plant1/u /plant1/f_hat
    python -m apo_ros record -o bags/rig --sources rig_sources.yaml   # the topics a sources file reads
    python -m apo_ros record -o bags/all --all                         # every topic, of any installed type

Log time = the time the recorder received the message, publish time = the publisher's source
timestamp (both from the middleware's message info). Topics are discovered as they appear
(every 0.5 s); each is subscribed with the reliability and durability its publishers offer, and
their offered QoS profiles go into metadata.yaml and the MCAP channel.

No executor: the messages and their info are drained from a wait set (see take.py for why).
SIGINT or SIGTERM finishes the file; see bag.py for what a SIGKILL leaves and how ``recover``
mends it.
"""
from __future__ import annotations

import argparse
import importlib
import os
import sys
import time

import rclpy
from rclpy.node import Node

from ..errors import ApoError, error_line, exit_code
from ..io.bag import BagWriter
from .messages import is_apo_topic, qos_to_dict, subscription_qos
from .spinning import run_node
from .take import drain


def msg_class(type_name: str):
    pkg, ns, name = type_name.split("/")
    return getattr(importlib.import_module(f"{pkg}.{ns}"), name)


class Recorder(Node):
    def __init__(self, writer: BagWriter, topics: list[str] | None = None, namespace: str = "",
                 every: bool = False, **kw):
        super().__init__("recorder", **kw)
        self.writer = writer
        self.explicit = list(topics or [])
        self.every = every  # --all: every topic of the graph but the hidden ones (as ros2 bag record -a)
        self.namespace = namespace.rstrip("/")
        self.subs: dict[str, object] = {}
        self.received = 0

    def wanted(self, name: str, types: list[str]) -> bool:
        if self.explicit:
            return name in self.explicit
        if self.every:
            return not any(part.startswith("_") for part in name.split("/"))
        return is_apo_topic(name, types, self.namespace)

    def discover(self) -> None:
        for name, types in self.get_topic_names_and_types():
            if name in self.subs or not self.wanted(name, types):
                continue
            infos = self.get_publishers_info_by_topic(name)
            if not infos:
                continue
            type_name = types[0]
            offered = [i.qos_profile for i in infos]
            qos = subscription_qos(name, offered)
            try:
                cls = msg_class(type_name)
            except (ImportError, AttributeError, ValueError):
                self.get_logger().warn(f"{name}: type {type_name} not available, not recorded")
                self.subs[name] = None
                continue
            self.writer.add_topic(name, type_name, [qos_to_dict(q) for q in offered])
            sub = self.create_subscription(cls, name, lambda m: None, qos, raw=True)  # drained, never called
            self.subs[name] = sub
            self.get_logger().info(f"recording {name} ({type_name})")

    def run(self, duration: float = 0.0, discover_every: float = 0.5, warn_after: float = 3.0) -> None:
        """Record until SIGINT/SIGTERM (or ``duration`` seconds, if > 0); say so on stderr when
        nothing matched after ``warn_after`` seconds (a publisher in another ROS graph - another
        network namespace or ROS_DOMAIN_ID - is invisible)."""
        t0 = time.monotonic()
        end = t0 + duration if duration > 0 else None
        next_scan = 0.0
        warned = False
        while rclpy.ok(context=self.context) and (end is None or time.monotonic() < end):
            if time.monotonic() >= next_scan:
                self.discover()
                next_scan = time.monotonic() + discover_every
            if not warned and not self.received and time.monotonic() - t0 > warn_after:
                warned = True
                what = ", ".join(self.explicit) if self.explicit else "any topic" if self.every else (
                    f"the apo topics of {self.namespace}" if self.namespace else "any apo topic")
                print(f"warning: record: nothing received after {warn_after:g} s: no publisher of {what} in this ROS "
                      f"graph (ROS_DOMAIN_ID {os.environ.get('ROS_DOMAIN_ID', '0')}; with tools/netns.sh every "
                      "terminal joins the same one)", file=sys.stderr, flush=True)
            subs = [s for s in self.subs.values() if s is not None]
            if not subs:
                time.sleep(0.05)
                continue
            for s, data, info in drain(self, subs, 50_000_000):
                self.writer.write(s.topic_name, data, info["received_timestamp"], info["source_timestamp"])
                self.received += 1


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="record", description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    ap.add_argument("-o", "--output", required=True, help="bag folder to create (must not exist, or be empty)")
    ap.add_argument("--topics", nargs="+", help="exactly these topics, of any installed message type (default: every "
                    "apo topic and /diagnostics)")
    ap.add_argument("--sources", metavar="FILE", help="the topics a sources file reads (docs/formats.md#sources-file), "
                    "with any --topics")
    ap.add_argument("-a", "--all", action="store_true", help="every topic of the graph, of any installed message type "
                    "(the hidden ones, with a part starting '_', left out)")
    ap.add_argument("--namespace", default="", help="only the apo topics of this namespace ('' = every one)")
    ap.add_argument("--duration", type=float, default=0.0, help="[s] stop after this long (0 = at SIGINT/SIGTERM)")
    ap.add_argument("--compression", choices=("none", "zstd", "lz4"), default="none",
                    help="compress the file when the recording ends cleanly")
    ap.add_argument("--allow-empty", action="store_true",
                    help="exit 0 even when nothing was recorded (by default that is exit code 1)")
    return ap


def main(argv: list[str] | None = None) -> int:
    args, ros_args = parser().parse_known_args(sys.argv[1:] if argv is None else argv)
    topics = list(args.topics or [])
    if args.sources:
        from ..io.sources import sources_topics

        try:
            topics += [t for t in sources_topics(args.sources) if t not in topics]
        except ApoError as exc:
            print(error_line(exc), file=sys.stderr)
            return 2
    if args.all and topics:
        print("error: record: --all records every topic; leave out --topics/--sources, or --all", file=sys.stderr)
        return 2
    try:
        writer = BagWriter(args.output, compression=args.compression)
    except ApoError as exc:
        print(error_line(exc), file=sys.stderr)
        return 2

    closing: list[int] = []

    def finish(node: Recorder) -> None:
        try:
            writer.close()
        except ApoError as exc:  # e.g. a full disk: the bag is kept as written, with its true count
            print(error_line(exc), file=sys.stderr)
            closing.append(exit_code(exc))
        counts = ", ".join(f"{t.name} {t.count}" for t in writer.topics.values())
        print(f"recorded {writer.count} messages into {args.output}: {counts}", file=sys.stderr)

    code = run_node(["record", *ros_args], lambda: Recorder(writer, topics, args.namespace, args.all),
                    lambda node: node.run(args.duration), finish)
    if not writer.closed:  # rclpy never started: the empty bag is still closed properly
        try:
            writer.close()
        except ApoError as exc:
            print(error_line(exc), file=sys.stderr)
            closing.append(exit_code(exc))
    code = code or (closing[0] if closing else 0)
    if code == 0 and writer.count == 0 and not args.allow_empty:
        print(f"error: record: nothing was recorded into {args.output} (--allow-empty accepts that)", file=sys.stderr)
        return 1
    return code


if __name__ == "__main__":
    sys.exit(main())
