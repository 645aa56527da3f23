"""A rig's drivers, live: the messages of a rig bag (tools/make_rig_bag.py, read with rosbags)
published on their own topics at the pace of their log times, each header stamp moved to the
same moment of wall-clock time (``t0`` + its offset in the bag), the headerless ones timed by the
subscriber's receive time as on a robot. Run by test/test_sources.py in its own process:

    python test/rig_publisher.py BAG --info OUT.json [--duration 20] [--bad]

``--bad`` also publishes, at 5, 6 and 7 s, messages the observer cannot use: a /rig/cmd with one
number (the sources file reads data[1]), a /joint_states without the joint 'branch_a', a
/rig/probe whose point.x is NaN. OUT.json gets t0 [ns], the bag's first log time, the counts.
"""
from __future__ import annotations

import argparse
import importlib
import json
import os
import struct
import sys
import time

import rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy

HEADERED = {"sensor_msgs/msg/JointState", "geometry_msgs/msg/PointStamped", "sensor_msgs/msg/Temperature",
            "nav_msgs/msg/Odometry"}  # their first field is std_msgs/Header: stamp at bytes 4..12


def load(bag: str, duration: float):
    from rosbags.rosbag2 import Reader

    rows = []
    with Reader(bag) as r:
        first = None
        for conn, log, raw in r.messages():
            first = log if first is None else first
            if log - first >= duration * 1e9:
                break
            rows.append((log - first, conn.topic, conn.msgtype, bytes(raw)))
    return first, rows


def restamp(raw: bytes, shift: int) -> bytes:
    sec, nsec = struct.unpack_from("<iI", raw, 4)
    t = sec * 1_000_000_000 + nsec + shift
    return raw[:4] + struct.pack("<iI", t // 1_000_000_000, t % 1_000_000_000) + raw[12:]


def bad_messages(t0: int):
    """(seconds into the run, topic, type, CDR bytes) of the three unusable messages, stamped
    between two samples (t0 + their time)."""
    import numpy as np
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_JAZZY)
    T = ts.types

    def stamp(s: float):
        t_ns = t0 + int(s * 1e9)
        return T["builtin_interfaces/msg/Time"](sec=t_ns // 1_000_000_000, nanosec=t_ns % 1_000_000_000)
    lay = T["std_msgs/msg/MultiArrayLayout"](dim=[], data_offset=0)
    short = ts.serialize_cdr(T["std_msgs/msg/Float64MultiArray"](layout=lay, data=np.array([1.0])),
                             "std_msgs/msg/Float64MultiArray")
    js = ts.serialize_cdr(T["sensor_msgs/msg/JointState"](
        header=T["std_msgs/msg/Header"](stamp=stamp(6.0005), frame_id="base"), name=["branch_b"], position=np.array([0.0]),
        velocity=np.zeros(0), effort=np.zeros(0)), "sensor_msgs/msg/JointState")
    probe = ts.serialize_cdr(T["geometry_msgs/msg/PointStamped"](
        header=T["std_msgs/msg/Header"](stamp=stamp(7.0005), frame_id="probe"),
        point=T["geometry_msgs/msg/Point"](x=float("nan"), y=0.0, z=0.0)), "geometry_msgs/msg/PointStamped")
    return [(5.0005, "/rig/cmd", "std_msgs/msg/Float64MultiArray", bytes(short)),
            (6.0005, "/joint_states", "sensor_msgs/msg/JointState", bytes(js)),
            (7.0005, "/rig/probe", "geometry_msgs/msg/PointStamped", bytes(probe))]


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("bag")
    ap.add_argument("--info", required=True)
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--bad", action="store_true")
    ap.add_argument("--wait", type=float, default=3.0, help="[s] for the observer's subscriptions first")
    ap.add_argument("--skip", nargs="*", default=[], help="topics of the bag not to publish")
    ap.add_argument("--nice", type=int, default=-5,
                    help="this process's niceness where allowed: a rig's drivers keep their schedule on a machine "
                         "busy with other work (late drivers time a headerless command late, as on a real rig)")
    a = ap.parse_args()
    try:
        os.nice(a.nice - os.nice(0))
    except OSError:  # not allowed here: run at the niceness given
        pass
    first, rows = load(a.bag, a.duration)
    rows = [r for r in rows if r[1] not in a.skip]
    rclpy.init()
    node = rclpy.create_node("rig_drivers")
    qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
    pubs = {}
    for _, topic, typ, _ in rows:
        if topic not in pubs:
            pkg, sub, name = typ.split("/")
            pubs[topic] = node.create_publisher(getattr(importlib.import_module(f"{pkg}.{sub}"), name), topic, qos)
    end = time.monotonic() + a.wait
    while time.monotonic() < end and any(p.get_subscription_count() == 0 for t, p in pubs.items()
                                         if t != "/rig/truth"):
        time.sleep(0.05)
    time.sleep(0.5)
    t0 = (time.time_ns() // 1_000_000 + 200) * 1_000_000  # a whole millisecond 0.2 s from now
    # the bag's stamps are its log times' clock: stamp' = stamp - (bag start) + t0
    shift = t0 - first
    bad = []
    if a.bad:
        bad = [(int(s * 1e9), topic, typ, raw) for s, topic, typ, raw in bad_messages(t0)]
    mono0 = time.monotonic_ns() + (t0 - time.time_ns())  # monotonic time of t0
    sent = late = 0
    worst = 0
    bi = 0
    for off, topic, typ, raw in rows:
        while bi < len(bad) and bad[bi][0] <= off:
            pubs[bad[bi][1]].publish(bad[bi][3])
            bi += 1
        due = mono0 + off
        now = time.monotonic_ns()
        if due > now + 100_000:  # the messages of one tick go out together: one sleep per tick
            time.sleep((due - now) * 1e-9)
        elif now - due > 1_000_000:
            worst = max(worst, now - due)
            late += 1
        pubs[topic].publish(restamp(raw, shift) if typ in HEADERED else raw)
        sent += 1
    time.sleep(0.5)
    with open(a.info, "w") as fh:
        json.dump({"t0": t0, "bag_start": first, "sent": sent, "late_1ms": late, "worst_late_ns": worst,
                   "bad": len(bad)}, fh)
    node.destroy_node()
    rclpy.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
