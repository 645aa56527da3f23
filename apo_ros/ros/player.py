"""``play``: publish a bag with its original timing (the recorded log times).

    python -m apo_ros play bags/paper_circuit [--rate 2.0] [--loop] [--start-offset 5.0]
        [--topics /circuit/u /circuit/y /circuit/theta] [--clock] [--wait-for-subscribers 1]

Each topic is published with the QoS recorded in metadata.yaml, as the exact recorded CDR bytes.
``--rate`` scales time (2.0 = twice as fast), ``--start-offset`` skips the first seconds,
``--loop`` starts again at the end (the stamps then go back: an observer resets), ``--clock``
publishes /clock with the bag time for nodes on use_sim_time, ``--wait-for-subscribers N``
starts once every played topic has N subscribers.
"""
from __future__ import annotations

import argparse
import sys
import time

import rclpy
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock

from ..io.bag import BagReader
from ..errors import ApoError, BagError, ParameterError, error_line, quote
from .messages import deliver_last, ns_to_stamp, qos_from_dicts
from .recorder import msg_class
from .spinning import run_node


def resolve_types(reader: BagReader, topics: list[str] | None = None) -> dict[str, type]:
    """The message class of every topic to play; BagError naming the topic and its type for one
    this installation cannot resolve (checked before ROS starts: nothing is published)."""
    out = {}
    for name in [t for t in reader.topics if topics is None or t in topics]:
        type_name = reader.topics[name].type
        try:
            out[name] = msg_class(type_name)
        except (ValueError, ImportError, AttributeError) as exc:
            why = "not a ROS 2 message type name" if isinstance(exc, ValueError) else "no such message type here"
            raise BagError(f"cannot play its type {quote(type_name)}: {why} (a package missing, or a misspelt name in "
                           f"the bag; --topics can leave it out)", f"{reader.folder}: topic {name}") from None
    return out


class Player(Node):
    def __init__(self, reader: BagReader, topics: list[str] | None = None, clock: bool = False, **kw):
        super().__init__("player", **kw)
        self.reader = reader
        names = [t for t in reader.topics if topics is None or t in topics]
        missing = [t for t in (topics or []) if t not in reader.topics]
        if missing:
            raise ApoError(f"not in the bag (it has {sorted(reader.topics)})", f"topic {missing[0]}")
        self.types = resolve_types(reader, names)
        self.pubs = {}
        for name in names:
            info = reader.topics[name]
            self.pubs[name] = self.create_publisher(self.types[name], name, qos_from_dicts(info.qos))
        self.clock_pub = None
        if clock:
            self.clock_pub = self.create_publisher(Clock, "/clock", QoSProfile(
                depth=10, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE))
        self.published = 0

    def wait_for(self, n: int, timeout: float) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if all(p.get_subscription_count() >= n for p in self.pubs.values()):
                return True
            time.sleep(0.05)
        return False

    def play_once(self, rate: float, start_offset: float) -> bool:
        """One pass; False if interrupted."""
        t0 = None
        wall0 = None
        last_clock = None
        for m in self.reader.messages(list(self.pubs)):
            if not rclpy.ok(context=self.context):
                return False
            if t0 is None:
                t0 = m.log_time + int(start_offset * 1e9)
            if m.log_time < t0:
                continue
            if wall0 is None:
                wall0 = time.monotonic()
            due = wall0 + (m.log_time - t0) * 1e-9 / rate
            delay = due - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            if self.clock_pub is not None and m.log_time != last_clock:
                self.clock_pub.publish(Clock(clock=ns_to_stamp(m.log_time)))
                last_clock = m.log_time
            self.pubs[m.topic].publish(m.data)
            self.published += 1
        return True


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="play", description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    ap.add_argument("bag", help="bag folder")
    ap.add_argument("--rate", type=float, default=1.0, help="time scale: 2.0 plays twice as fast")
    ap.add_argument("--loop", action="store_true", help="start again at the end (the stamps go back: an observer resets)")
    ap.add_argument("--start-offset", type=float, default=0.0, help="[s] skip this much of the start")
    ap.add_argument("--topics", nargs="+", help="only these topics (default: all)")
    ap.add_argument("--clock", action="store_true", help="publish /clock with the bag time (for use_sim_time)")
    ap.add_argument("--wait-for-subscribers", type=int, default=0,
                    help="start once every played topic has this many subscribers (0 = at once)")
    ap.add_argument("--wait-timeout", type=float, default=30.0,
                    help="[s] give up waiting for subscribers (exit 1) after this long")
    return ap


def main(argv: list[str] | None = None) -> int:
    args, ros_args = parser().parse_known_args(sys.argv[1:] if argv is None else argv)
    if not args.rate > 0:
        print(error_line(ParameterError(f"must be > 0, got {args.rate}", "--rate")), file=sys.stderr)
        return 2
    try:
        reader = BagReader(args.bag)
        resolve_types(reader, args.topics)
    except ApoError as exc:
        print(error_line(exc), file=sys.stderr)
        return 2

    def run(node: Player) -> int:
        if args.wait_for_subscribers and not node.wait_for(args.wait_for_subscribers, args.wait_timeout):
            print(f"error: not every topic had {args.wait_for_subscribers} subscriber(s) after {args.wait_timeout:g} s",
                  file=sys.stderr)
            return 1
        node.get_logger().info(f"playing {args.bag} at rate {args.rate:g}{' in a loop' if args.loop else ''}")
        while node.play_once(args.rate, args.start_offset) and args.loop:
            pass
        deliver_last(node.pubs.values())  # let reliable readers get the last messages
        if reader.damage:
            print(f"warning: {reader.damage} (played what is intact)", file=sys.stderr)
        return 0

    def finish(node: Player) -> None:
        print(f"published {node.published} messages", file=sys.stderr)

    return run_node(["play", *ros_args], lambda: Player(reader, args.topics, args.clock), run, finish)


if __name__ == "__main__":
    sys.exit(main())
