#!/usr/bin/env python3
"""Write a bag as a rig's own drivers would record the paper's circuit: its signals on topics of
standard types, at their own rates, some without a header - by an independent writer (rosbags),
not ours. With ``--contract DIR`` also the same plant run as a JointState-contract bag (our
writer), for comparing the two (test/test_sources.py, bench/sources.py).

    tools/make_rig_bag.py -o /tmp/rig --contract /tmp/contract [--duration 40] [--rate 1000]

The topics (config/examples/circuit_rig_sources.yaml maps them):

* /rig/cmd (std_msgs/Float64MultiArray, no header: timed by its log time): data = [e2, e1]
* /joint_states (sensor_msgs/JointState): position[branch_a] = y1, position[branch_b] = y2
  (names in another order, velocity and effort too)
* /rig/probe (geometry_msgs/PointStamped): point.x = y3, its stamp jittered within the tolerance
* /rig/temp (sensor_msgs/Temperature, 50 Hz): temperature = (theta1 + 1.25) / 0.05 (the sources
  file's scale 0.05 and offset -1.25 bring it back)
* /rig/odom (nav_msgs/Odometry, 100 Hz): twist.twist.linear.x = theta2
* /rig/truth (sensor_msgs/JointState, for the metrics): position = f1, f2 (the true faults)
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from apo_ros.core.model import load_model  # noqa: E402
from apo_ros.jobs.scenario_bag import T0_NS, write_scenario_bag  # noqa: E402
from apo_ros.sim.scenario import default_scenario, run_plant  # noqa: E402

JITTER_NS = 100_000  # the probe's stamps: up to 0.1 ms off the sample time (the tolerance is 0.2 ms)
LATENCY_NS = 50_000  # log time = stamp + 50 us


def write_rig_bag(folder: str | Path, duration: float = 40.0, rate: float = 1000.0, seed: int = 1,
                  contract: str | Path | None = None, theta_rates=(50.0, 100.0), noise_std: float = 0.01,
                  silent: tuple[str, float, float] | None = None) -> int:
    """The circuit's default scenario (the paper's, with sensor noise ``noise_std``) recorded as a
    rig's topics; ``silent`` (topic, start, end [s]) leaves that topic's messages out in that
    span (a driver that stopped); returns the samples."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    model = load_model(ROOT / "config" / "circuit.yaml")
    sc = default_scenario(model).with_(duration=float(duration), rate=float(rate), seed=int(seed),
                                       noise_std=float(noise_std))
    rec = run_plant(model, sc)
    if contract is not None:
        write_scenario_bag(contract, model, sc, namespace="/circuit")
    ts = get_typestore(Stores.ROS2_JAZZY)
    T = ts.types
    Time, Header = T["builtin_interfaces/msg/Time"], T["std_msgs/msg/Header"]
    rng = np.random.default_rng(seed + 7)

    def header(ns, frame):
        return Header(stamp=Time(sec=int(ns // 1_000_000_000), nanosec=int(ns % 1_000_000_000)), frame_id=frame)

    rows = []  # (log time, topic, msg, type)
    t_ns = rec.t_ns + T0_NS
    lay = T["std_msgs/msg/MultiArrayLayout"](dim=[T["std_msgs/msg/MultiArrayDimension"](label="effort", size=2,
                                                                                          stride=2)], data_offset=0)
    Point, V3 = T["geometry_msgs/msg/Point"], T["geometry_msgs/msg/Vector3"]
    zero_pose = T["geometry_msgs/msg/PoseWithCovariance"](
        pose=T["geometry_msgs/msg/Pose"](position=Point(x=0.0, y=0.0, z=0.0),
                                         orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0)),
        covariance=np.zeros(36))
    step = {name: max(1, int(round(rate / r))) for name, r in zip(("temp", "odom"), theta_rates)}
    for k, t in enumerate(t_ns):
        t = int(t)
        rows.append((t + 20_000, "/rig/cmd", T["std_msgs/msg/Float64MultiArray"](
            layout=lay, data=np.array([rec.u[k, 1], rec.u[k, 0]])), "std_msgs/msg/Float64MultiArray"))
        rows.append((t + LATENCY_NS, "/joint_states", T["sensor_msgs/msg/JointState"](
            header=header(t, "base"), name=["branch_b", "branch_a"], position=np.array([rec.y[k, 1], rec.y[k, 0]]),
            velocity=np.zeros(2), effort=np.array([rec.u[k, 1], rec.u[k, 0]])), "sensor_msgs/msg/JointState"))
        jt = int(rng.integers(-JITTER_NS, JITTER_NS + 1))
        rows.append((t + LATENCY_NS + 5_000, "/rig/probe", T["geometry_msgs/msg/PointStamped"](
            header=header(t + jt, "probe"), point=Point(x=rec.y[k, 2], y=0.0, z=0.0)), "geometry_msgs/msg/PointStamped"))
        if k % step["temp"] == 0:
            rows.append((t + LATENCY_NS + 10_000, "/rig/temp", T["sensor_msgs/msg/Temperature"](
                header=header(t, "tc"), temperature=(rec.theta[k, 0] + 1.25) / 0.05, variance=0.0),
                "sensor_msgs/msg/Temperature"))
        if k % step["odom"] == 0:
            rows.append((t + LATENCY_NS + 12_000, "/rig/odom", T["nav_msgs/msg/Odometry"](
                header=header(t, "odom"), child_frame_id="base", pose=zero_pose,
                twist=T["geometry_msgs/msg/TwistWithCovariance"](
                    twist=T["geometry_msgs/msg/Twist"](linear=V3(x=rec.theta[k, 1], y=0.0, z=0.0),
                                                       angular=V3(x=0.0, y=0.0, z=0.0)),
                    covariance=np.zeros(36))), "nav_msgs/msg/Odometry"))
        rows.append((t + LATENCY_NS + 15_000, "/rig/truth", T["sensor_msgs/msg/JointState"](
            header=header(t, ""), name=list(model.labels.faults), position=np.array(rec.f[k], dtype=float),
            velocity=np.zeros(0), effort=np.zeros(0)), "sensor_msgs/msg/JointState"))
    if silent is not None:
        topic, a, b = silent
        lo, hi = int(t_ns[0] + a * 1e9), int(t_ns[0] + b * 1e9)
        rows = [r for r in rows if not (r[1] == topic and lo <= r[0] < hi)]
    rows.sort(key=lambda r: r[0])
    folder = Path(folder)
    with Writer(folder, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        conns = {}
        for topic, typ in (("/rig/cmd", "std_msgs/msg/Float64MultiArray"), ("/joint_states", "sensor_msgs/msg/JointState"),
                           ("/rig/probe", "geometry_msgs/msg/PointStamped"), ("/rig/temp", "sensor_msgs/msg/Temperature"),
                           ("/rig/odom", "nav_msgs/msg/Odometry"), ("/rig/truth", "sensor_msgs/msg/JointState")):
            conns[topic] = w.add_connection(topic, typ, typestore=ts)
        for log, topic, msg, typ in rows:
            w.write(conns[topic], log, bytes(ts.serialize_cdr(msg, typ)))
    return len(t_ns)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("-o", "--output", required=True, help="new bag folder (rosbags, MCAP)")
    ap.add_argument("--contract", help="also the same run as a JointState-contract bag here (namespace /circuit)")
    ap.add_argument("--duration", type=float, default=40.0, help="[s]")
    ap.add_argument("--rate", type=float, default=1000.0, help="[Hz] of the outputs and commands")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--noise-std", type=float, default=0.01, help="sensor noise on the outputs")
    ap.add_argument("--silent", metavar="TOPIC:START:END", help="leave TOPIC out from START to END [s] (e.g. "
                    "/rig/temp:12:14: a driver that stopped)")
    a = ap.parse_args()
    silent = None
    if a.silent:
        topic, start, end = a.silent.rsplit(":", 2)
        silent = (topic, float(start), float(end))
    n = write_rig_bag(a.output, a.duration, a.rate, a.seed, a.contract, noise_std=a.noise_std, silent=silent)
    print(f"wrote {a.output}: {n} samples" + (f"; the contract bag {a.contract}" if a.contract else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())
