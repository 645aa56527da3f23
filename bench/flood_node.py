"""A hostile publisher (issue 12): floods one input topic of an observer namespace.

    python -m bench.flood_node unpaired --rate 10000 --duration 8 [--labels e1 e2] --ros-args -r __ns:=/x
    python -m bench.flood_node big --count 300 --bytes 8000000 --ros-args -r __ns:=/x

``unpaired``: well-formed JointState messages with the model's labels whose stamps no other topic
has (1e6 s ahead of the wall clock, 10 us apart), ``--rate`` per second in batches every 1 ms.
``big``: ``--count`` messages of ``--bytes`` each (position[] of zeros, stamps 1e6 s ahead), as
fast as the middleware takes them. Both start once the topic has a subscriber and end by
printing one JSON line: what was sent, and the wall-clock window [ns] it was sent in.
"""
import argparse
import json
import sys
import time

import numpy as np
import rclpy
from rclpy.node import Node
from sensor_msgs.msg import JointState

from apo_ros.io.cdr import JointStateEncoder
from apo_ros.ros.messages import vector_qos

AHEAD_NS = 1_000_000 * 1_000_000_000


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("mode", choices=("unpaired", "big"))
    ap.add_argument("--topic", default="u")
    ap.add_argument("--labels", nargs="+", default=["e1", "e2"])
    ap.add_argument("--rate", type=float, default=10000.0, help="[messages/s] unpaired")
    ap.add_argument("--duration", type=float, default=8.0, help="[s] unpaired")
    ap.add_argument("--count", type=int, default=300, help="big: how many")
    ap.add_argument("--bytes", type=int, default=8_000_000, help="big: the size of each")
    ap.add_argument("--wait", type=float, default=30.0, help="[s] for a subscriber")
    ap.add_argument("--delay", type=float, default=0.0, help="[s] after the subscriber is there")
    ap.add_argument("--linger", type=float, default=1.0, help="[s] to stay after the last message (reliable delivery)")
    ap.add_argument("--depth", type=int, default=1000,
                    help="KEEP_LAST depth of its writer (not the nodes' 16384: a reliable writer far ahead of a "
                         "reader pays per message for every sample it keeps unacknowledged, and a flooder should "
                         "flood)")
    args, ros_args = ap.parse_known_args()
    rclpy.init(args=["flood", *ros_args])
    node = Node("flood")
    pub = node.create_publisher(JointState, args.topic, vector_qos(args.depth))
    end = time.monotonic() + args.wait
    while pub.get_subscription_count() < 1:
        if time.monotonic() > end:
            print(json.dumps({"error": "no subscriber"}), flush=True)
            return 1
        time.sleep(0.02)
    time.sleep(args.delay)
    print("flooding", flush=True)  # for whoever must start something once the flood runs
    sent = 0
    t0 = time.time_ns()
    if args.mode == "unpaired":
        enc = JointStateEncoder(args.labels, len(args.labels))
        per_ms = args.rate / 1000.0
        values = np.ones(len(args.labels))
        start = time.monotonic()
        stop = start + args.duration
        base = t0 + AHEAD_NS
        while True:
            now = time.monotonic()
            if now >= stop:
                break
            due = int((now - start) * 1000.0 * per_ms) + 1
            while sent < due:
                pub.publish(enc.encode(base + sent * 10_000, values))
                sent += 1
            time.sleep(max(0.0, start + sent / args.rate - time.monotonic()))
    else:
        size = max(1, (args.bytes - 64) // 8)
        enc = JointStateEncoder([], size)  # no names: a bare position[] of that size
        big = bytearray(enc.encode(0, np.zeros(size)))
        for k in range(args.count):
            st = t0 + AHEAD_NS + k * 1_000_000
            big[4:12] = np.array([st // 1_000_000_000, st % 1_000_000_000], "<u4").tobytes()
            pub.publish(bytes(big))
            sent += 1
    t1 = time.time_ns()
    print(json.dumps({"mode": args.mode, "sent": sent, "start_ns": t0, "end_ns": t1,
                      "rate": sent / max((t1 - t0) * 1e-9, 1e-9)}), flush=True)
    time.sleep(args.linger)
    node.destroy_node()
    rclpy.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
