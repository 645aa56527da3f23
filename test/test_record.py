"""record and play over real topics: complete bags on SIGINT, ≤ 0.1 % lost on SIGKILL, and a
bag played into a live observer reproduces the recorded f_hat."""
import signal
import threading
import time

import numpy as np
import pytest
import scipy.stats
from rclpy.node import Node
from rclpy.qos import QoSProfile
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from apo_ros.io.bag import BagReader
from apo_ros.io.cdr import decode_joint_state, encode_joint_state
from apo_ros.ros.collector import Collector
from apo_ros.ros.launch import NodeProcess
from apo_ros.ros.take import Receiver
from apo_ros.ros.messages import VECTOR_QOS, to_msg
from conftest import ROOT
from rosharness import ros_test
from test_bag import REFERENCE, assert_same, check_layout, read_mcap, read_rosbags

GAINS = ROOT / "config" / "circuit_apo.yaml"


def _bag_values(folder, topic):
    return {decode_joint_state(m.data)[0]: decode_joint_state(m.data)[1] for m in BagReader(folder).messages([topic])}


def test_cdr_encoder_matches_the_wire(tmp_path):
    with ros_test(tmp_path) as rt:
        node = rt.add(Node("wire", context=rt.context))
        got = []
        node.create_subscription(JointState, "w", lambda m: got.append(m), VECTOR_QOS, raw=True)
        pub = node.create_publisher(JointState, "w", VECTOR_QOS)
        rt.spin_until(lambda: pub.get_subscription_count() >= 1, 10, "matching")
        cases = [(123_456_789_012, [], []), (5, [1.5], ["e1"]), (10**18 + 7, [1.0, -2.0, 3.25], ["y1", "y2", "y3"]),
                 (1, np.linspace(-1, 1, 4), ["i1", "i2", "i3", "i4"])]
        for stamp, values, labels in cases:
            pub.publish(to_msg(stamp, np.asarray(values, float), labels))
        rt.spin_until(lambda: len(got) == len(cases), 10, "messages")
        for raw, (stamp, values, labels) in zip(got, cases):
            assert raw == encode_joint_state(stamp, values, labels)
            s, v, n = decode_joint_state(raw)
            assert s == stamp and np.array_equal(v, values) and n == labels


def _record(rt, out, *extra):
    p = NodeProcess("apo_ros.ros.recorder", [], rt.env, 120, rt.tmp / f"record_{out.name}.log",
                    args=["-o", str(out), *extra])
    rt.procs.append(p)
    return p


def test_sigint_finishes_a_complete_bag(tmp_path):
    with ros_test(tmp_path) as rt:
        col = rt.add(Collector("/r", topics=("u", "y", "theta", "f"), context=rt.context))
        rec = _record(rt, tmp_path / "run", "--namespace", "/r")
        rt.spin_for(1.0)
        plant = rt.plant("/r", {"rate": 200.0, "duration": 3.0, "wait_for_subscribers": 2})
        rt.spin_until(lambda: not plant.running(), 60, "the plant")
        rt.spin_for(1.0)
        rec.proc.send_signal(signal.SIGINT)
        assert rec.wait(30) == 0, rec.output()
    meta = check_layout(tmp_path / "run")
    counts = {t["topic_metadata"]["name"]: t["message_count"] for t in meta["topics_with_message_count"]}
    for t in ("u", "y", "theta", "f", "x"):
        assert counts[f"/r/{t}"] == 600
    a, b = read_rosbags(tmp_path / "run"), read_mcap(tmp_path / "run")
    for topic in a:
        assert [x[1] for x in a[topic]] == [x[1] for x in b[topic]]
    # log time = receive time, publish time = the source timestamp: a little earlier
    for m in BagReader(tmp_path / "run").messages(["/r/u"]):
        assert 0 <= m.log_time - m.publish_time < 500_000_000
    # what the recorder got is what a subscriber got
    assert sorted(_bag_values(tmp_path / "run", "/r/f")) == sorted(col.samples["f"])


def test_sigkill_loses_at_most_a_tenth_of_a_percent(tmp_path):
    with ros_test(tmp_path) as rt:
        col = rt.add(Collector("/k", topics=("u", "y", "theta", "x", "f"), context=rt.context))
        rec = _record(rt, tmp_path / "killed", "--namespace", "/k")
        rt.spin_for(1.0)
        plant = rt.plant("/k", {"rate": 500.0, "duration": -1.0, "wait_for_subscribers": 2})
        rt.spin_until(lambda: col.counts["u"] > 5000, 60, "10 s of samples")
        kill_ns = time.time_ns()
        rec.proc.kill()
        rec.proc.wait()
        rt.spin_for(0.5)
        plant.stop()
    folder = tmp_path / "killed"
    # what was sent up to 20 ms before the kill had reached the recorder (delivery takes < 1 ms
    # at the median, ~5 ms at p99 here): a recorder buffering even 20 ms would fail the 0.1 %
    sent = {t: {s for s in col.samples[t] if s < kill_ns - 20_000_000} for t in ("u", "y", "theta", "x", "f")}
    total = sum(len(v) for v in sent.values())
    direct = BagReader(folder)
    got = {}
    for m in direct.messages():
        got.setdefault(m.topic.rsplit("/", 1)[-1], set()).add(decode_joint_state(m.data)[0] if m.type.endswith("JointState") else None)
    assert "cut short" in direct.damage
    lost = sum(len(sent[t] - got.get(t, set())) for t in sent)
    assert total > 20000 and lost <= 0.001 * total, (lost, total)
    # after `recover`, an independent reader sees the same
    from apo_ros.io.bag import recover

    recover(folder)
    back = read_rosbags(folder)
    assert_same(back, read_mcap(folder))
    lost2 = sum(len(sent[t] - {s for _, s, _ in back.get(f"/k/{t}", [])}) for t in sent)
    assert lost2 == lost


def _play(rt, *args, name="play"):
    p = NodeProcess("apo_ros.ros.player", [], rt.env, 180, rt.tmp / f"{name}.log", args=[str(a) for a in args])
    rt.procs.append(p)
    return p


def test_play_into_a_live_observer_reproduces_the_recorded_f_hat(tmp_path):
    recorded = _bag_values(REFERENCE, "/circuit/f_hat")
    with ros_test(tmp_path) as rt:
        col = rt.add(Collector("/circuit", topics=("f_hat",), context=rt.context))
        obs = rt.observer(GAINS, "/circuit")
        rt.spin_until(lambda: col.matched(["f_hat"]), 30, "the observer's outputs")
        # at 4x: 800 samples/s, inside what the observer keeps up with (the values do not depend on the pace)
        play = _play(rt, REFERENCE, "--topics", "/circuit/u", "/circuit/y", "/circuit/theta", "--rate", "4.0",
                     "--wait-for-subscribers", "1")
        rt.spin_until(lambda: play.proc.poll() is not None, 120, "the player")
        rt.spin_for(1.0)
        assert play.proc.returncode == 0, play.output()
        assert obs.running()
    live = col.samples["f_hat"]
    assert len(live) == len(recorded) == 8000
    assert max(np.abs(live[s] - recorded[s]).max() for s in recorded) <= 1e-9


def test_play_loop_offset_filter_and_clock(tmp_path):
    with ros_test(tmp_path) as rt:
        node = rt.add(Node("watch", context=rt.context))
        clocks = []
        node.create_subscription(Clock, "/clock", lambda m: clocks.append(m.clock.sec * 10**9 + m.clock.nanosec),
                                 QoSProfile(depth=100))
        col = rt.add(Collector("/circuit", topics=("u", "f_hat", "x"), context=rt.context))
        rt.observer(GAINS, "/circuit")
        play = _play(rt, REFERENCE, "--topics", "/circuit/u", "/circuit/y", "/circuit/theta", "--start-offset", "37.0",
                     "--loop", "--clock", "--wait-for-subscribers", "1")
        rt.spin_until(lambda: col.counts["f_hat"] >= 1500, 60, "two passes")
        play.proc.send_signal(signal.SIGINT)
        assert play.wait(20) == 0, play.output()
        rt.spin_for(0.5)
    assert col.counts["x"] == 0  # filtered out
    first = min(col.samples["u"])
    bag_u = sorted(_bag_values(REFERENCE, "/circuit/u"))
    assert first >= bag_u[0] + 37_000_000_000 - 10_000_000  # started 37 s in
    diag = " | ".join(f"{d.message} {d.values.get('recent_events', '')}" for d in col.diagnostics)
    assert "stamps went back" in diag  # the loop restarted: the observer reset
    log_times = [m.log_time for m in BagReader(REFERENCE).messages(["/circuit/u", "/circuit/y", "/circuit/theta"])]
    assert clocks and min(clocks) >= min(log_times) + 37_000_000_000 and max(clocks) <= max(log_times)


def test_play_keeps_the_original_timing_scaled_by_rate_and_the_recorded_qos(tmp_path):
    """A bag of 400 messages 10 ms apart, recorded best-effort + transient-local: played at
    --rate 2, they arrive 5 ms apart (a fit over all of them) from a publisher offering the
    recorded QoS."""
    from rclpy.qos import DurabilityPolicy, ReliabilityPolicy

    from apo_ros.io.bag import BagWriter
    from apo_ros.ros.messages import qos_to_dict

    offered = qos_to_dict(QoSProfile(depth=50, reliability=ReliabilityPolicy.BEST_EFFORT,
                                     durability=DurabilityPolicy.TRANSIENT_LOCAL))
    folder = tmp_path / "timed"
    with BagWriter(folder) as w:
        w.add_topic("/t/u", "sensor_msgs/msg/JointState", [offered])
        for k in range(400):
            st = 5_000_000_000 + k * 10_000_000
            w.write("/t/u", encode_joint_state(st, [float(k)], ["e1"]), st, st)
    with ros_test(tmp_path) as rt:
        node = rt.add(Node("watch", context=rt.context))
        got = []
        # timed by the middleware's receive timestamp in a thread of its own (Receiver), so that
        # the watcher's executor running late under load cannot bend the player's timing
        watch = Receiver(node, {"/t/u": JointState},
                         QoSProfile(depth=1000, reliability=ReliabilityPolicy.BEST_EFFORT),
                         lambda topic, data, received: got.append((received, decode_joint_state(data)[0])),
                         threading.Lock(), poll_s=0.02)
        play = _play(rt, folder, "--rate", "2.0", "--wait-for-subscribers", "1")
        rt.spin_until(lambda: node.count_publishers("/t/u") > 0, 30, "the player's publisher")
        info = node.get_publishers_info_by_topic("/t/u")
        rt.spin_until(lambda: len(got) >= 400 or not play.running(), 60, "the whole bag")
        rt.spin_for(0.3)
        watch.close()
        assert play.wait(20) == 0, play.output()
    assert info[0].qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT
    assert info[0].qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL
    assert len(got) >= 390  # best effort over loopback: (almost) all
    wall, stamp = (np.array(x, dtype=float) for x in zip(*got))
    # Theil-Sen: a player that was descheduled once and caught up does not bend the fit
    slope = scipy.stats.theilslopes(wall - wall[0], stamp - stamp[0])[0]
    assert slope == pytest.approx(0.5, rel=0.03)  # half the recorded spacing at --rate 2
    assert (wall[-1] - wall[0]) * 1e-9 == pytest.approx((stamp[-1] - stamp[0]) * 1e-9 / 2, rel=0.05)


@pytest.mark.parametrize("size", ["200k", "300k"])
def test_record_onto_a_disk_without_room_leaves_no_reserve_file(tmp_path, size):
    """Room for less than the 256 KiB reserve (200k: the recording cannot start; it left a
    partial .apo_reserve and no bag), or for little more (300k: it records a few hundred
    messages): exit 2 with the error line, and no reserve or temporary file is left - nothing at
    all when nothing could be written, only the bag (recoverable) otherwise."""
    import subprocess

    disk = tmp_path / "disk"
    disk.mkdir()
    mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(disk)], capture_output=True,
                             text=True, timeout=30)
    assert mounted.returncode == 0, f"this test mounts a small tmpfs (as root): {mounted.stderr}"
    try:
        with ros_test(tmp_path) as rt:
            rec = _record(rt, disk / "bag", "--namespace", "/room")
            plant = rt.plant("/room", {"rate": 500.0, "duration": -1.0}) if size != "200k" else None
            code = rec.wait(60)
            if plant is not None:
                plant.stop()
        out = rec.output()
        left = sorted(p.name for p in (disk / "bag").iterdir()) if (disk / "bag").exists() else []
    finally:
        subprocess.run(["umount", "-l", str(disk)], capture_output=True, timeout=30)
    assert code == 2 and "Traceback" not in out and "No space left on device" in out, out
    if size == "200k":
        assert "nothing was written" in out and left == [], (left, out)
    else:
        assert left == ["bag_0.mcap", "metadata.yaml"], left


def test_record_onto_a_full_disk_keeps_a_recoverable_bag_with_its_true_count(tmp_path):
    """A 600 KiB file system fills up within seconds at 500 Hz: record ends with the project's
    error line naming the file (exit 2, no traceback), leaves no temporary file, and its
    metadata.yaml counts exactly the messages the file holds; recover (elsewhere) completes it."""
    import shutil
    import subprocess

    disk = tmp_path / "disk"
    disk.mkdir()
    mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=600k", "tmpfs", str(disk)], capture_output=True,
                             text=True, timeout=30)
    assert mounted.returncode == 0, f"this test mounts a small tmpfs (as root): {mounted.stderr}"
    try:
        with ros_test(tmp_path) as rt:
            rec = _record(rt, disk / "bag", "--namespace", "/full")
            rt.spin_for(1.0)
            plant = rt.plant("/full", {"rate": 500.0, "duration": -1.0, "wait_for_subscribers": 1})
            code = rec.wait(60)
            plant.stop()
        out = rec.output()
        assert code == 2, out
        assert "Traceback" not in out and "error (bag error): " in out and "bag_0.mcap: cannot write (No space left" in out, out
        assert "recover" in out and "recorded" in out, out
        assert not [p.name for p in (disk / "bag").iterdir() if p.name.endswith(".tmp") or p.name.startswith(".")]
        meta = (disk / "bag" / "metadata.yaml").read_text()
        import yaml

        count = yaml.safe_load(meta)["rosbag2_bagfile_information"]["message_count"]
        copy = tmp_path / "copy"
        shutil.copytree(disk / "bag", copy)
    finally:
        subprocess.run(["umount", "-l", str(disk)], capture_output=True, timeout=30)
    held = sum(1 for _ in BagReader(copy).messages())
    assert count == held > 1000, (count, held)
    from apo_ros.io.bag import recover

    recover(copy)
    assert sum(len(v) for v in read_rosbags(copy).values()) == held
