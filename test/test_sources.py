"""Sources files (issue 23): the model's signals from a rig's own topics - any message type and
field, at their own rates, with or without a header - offline and live, by one sample rule.

The rig bags are written by an independent writer (rosbags, tools/make_rig_bag.py) from the same
plant run as a JointState-contract bag (our writer); outputs are read back with rosbags.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from apo_ros.core.sources import Assembler, SourcesError, sources_from_dict
from apo_ros.io.fields import FieldReader
from apo_ros.io.msgdef import MsgDefError, parse
from apo_ros.sim.metrics import compute_metrics, fault_windows_from_truth

ROOT = Path(__file__).resolve().parents[1]
PY = sys.executable
RIG_SOURCES = ROOT / "config" / "examples" / "circuit_rig_sources.yaml"
GAINS = ROOT / "config" / "circuit_apo.yaml"
sys.path.insert(0, str(ROOT / "tools"))


# -- the field reader against rosbags' own deserialiser ------------------------------------------
def _typestore():
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


TS = _typestore()
T = TS.types


def _header(rng):
    return T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](
        sec=int(rng.integers(0, 2**31 - 1)), nanosec=int(rng.integers(0, 10**9))),
        frame_id="f" * int(rng.integers(0, 9)))


def _vec3(rng):
    return T["geometry_msgs/msg/Vector3"](x=float(rng.normal()), y=float(rng.normal()), z=float(rng.normal()))


def _joint_state(rng):
    n = int(rng.integers(1, 7))
    names = [f"j{k}" for k in rng.permutation(8)[:n]]
    return T["sensor_msgs/msg/JointState"](header=_header(rng), name=names, position=rng.normal(size=n),
                                           velocity=rng.normal(size=n if rng.random() < 0.7 else 0),
                                           effort=rng.normal(size=n if rng.random() < 0.5 else 0))


def _odometry(rng):
    twist = T["geometry_msgs/msg/TwistWithCovariance"](
        twist=T["geometry_msgs/msg/Twist"](linear=_vec3(rng), angular=_vec3(rng)), covariance=rng.normal(size=36))
    pose = T["geometry_msgs/msg/PoseWithCovariance"](pose=T["geometry_msgs/msg/Pose"](
        position=T["geometry_msgs/msg/Point"](x=float(rng.normal()), y=0.0, z=0.0),
        orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0)), covariance=rng.normal(size=36))
    return T["nav_msgs/msg/Odometry"](header=_header(rng), child_frame_id="c" * int(rng.integers(0, 6)), pose=pose,
                                      twist=twist)


def _multi_array(rng):
    n = int(rng.integers(1, 9))
    dims = [T["std_msgs/msg/MultiArrayDimension"](label="x" * int(rng.integers(0, 5)), size=n, stride=n)
            for _ in range(int(rng.integers(0, 3)))]
    return T["std_msgs/msg/Float64MultiArray"](layout=T["std_msgs/msg/MultiArrayLayout"](dim=dims, data_offset=0),
                                               data=rng.normal(size=n))


def _imu(rng):
    q = T["geometry_msgs/msg/Quaternion"](x=float(rng.normal()), y=0.0, z=0.0, w=1.0)
    return T["sensor_msgs/msg/Imu"](header=_header(rng), orientation=q, orientation_covariance=rng.normal(size=9),
                                    angular_velocity=_vec3(rng), angular_velocity_covariance=rng.normal(size=9),
                                    linear_acceleration=_vec3(rng), linear_acceleration_covariance=rng.normal(size=9))


def _wrench(rng):
    return T["geometry_msgs/msg/WrenchStamped"](header=_header(rng), wrench=T["geometry_msgs/msg/Wrench"](
        force=_vec3(rng), torque=_vec3(rng)))


def _battery(rng):
    n = int(rng.integers(0, 5))
    B = T["sensor_msgs/msg/BatteryState"]
    return B(header=_header(rng), voltage=float(rng.normal()), temperature=float(rng.normal()),
             current=float(rng.normal()), charge=0.0, capacity=0.0, design_capacity=0.0, percentage=0.5,
             power_supply_status=1, power_supply_health=2, power_supply_technology=3, present=True,
             cell_voltage=rng.normal(size=n).astype(np.float32), cell_temperature=rng.normal(size=n).astype(np.float32),
             location="bay", serial_number="s" * int(rng.integers(0, 4)))


def _int_array(rng):
    n = int(rng.integers(1, 6))
    return T["std_msgs/msg/Int32MultiArray"](layout=T["std_msgs/msg/MultiArrayLayout"](dim=[], data_offset=0),
                                             data=rng.integers(-1000, 1000, size=n).astype(np.int32))


def _name_index(msg, path_name):
    return list(msg.name).index(path_name)


# (type, builder, [(path, value-of(msg) or None when the path does not apply to this message)])
CASES = [
    ("sensor_msgs/msg/JointState", _joint_state, [
        ("position[j3]", lambda m: m.position[_name_index(m, "j3")] if "j3" in m.name else None),
        ("velocity[0]", lambda m: m.velocity[0] if len(m.velocity) else None),
        ("effort[j1]", lambda m: m.effort[_name_index(m, "j1")] if "j1" in m.name and len(m.effort) else None),
        ("position[1]", lambda m: m.position[1] if len(m.position) > 1 else None)]),
    ("nav_msgs/msg/Odometry", _odometry, [
        ("twist.twist.linear.x", lambda m: m.twist.twist.linear.x), ("twist.twist.angular.z", lambda m: m.twist.twist.angular.z),
        ("pose.covariance[35]", lambda m: m.pose.covariance[35]), ("pose.pose.position.x", lambda m: m.pose.pose.position.x)]),
    ("std_msgs/msg/Float64MultiArray", _multi_array, [
        ("data[0]", lambda m: m.data[0]), ("data[3]", lambda m: m.data[3] if len(m.data) > 3 else None),
        ("layout.data_offset", lambda m: m.layout.data_offset)]),
    ("sensor_msgs/msg/Imu", _imu, [
        ("angular_velocity.z", lambda m: m.angular_velocity.z), ("linear_acceleration_covariance[8]",
                                                                 lambda m: m.linear_acceleration_covariance[8]),
        ("orientation.x", lambda m: m.orientation.x)]),
    ("geometry_msgs/msg/WrenchStamped", _wrench, [
        ("wrench.torque.y", lambda m: m.wrench.torque.y), ("wrench.force.x", lambda m: m.wrench.force.x)]),
    ("sensor_msgs/msg/BatteryState", _battery, [
        ("voltage", lambda m: m.voltage), ("cell_voltage[1]", lambda m: m.cell_voltage[1] if len(m.cell_voltage) > 1
                                           else None), ("power_supply_health", lambda m: m.power_supply_health),
        ("present", lambda m: 1.0 if m.present else 0.0)]),
    ("std_msgs/msg/Int32MultiArray", _int_array, [("data[0]", lambda m: m.data[0])]),
]


def _definition(type_name: str) -> str:
    """The ros2msg text rosbags generates: an independent definition, not our installed one."""
    return TS.generate_msgdef(type_name, ros_version=2)[0]


@pytest.mark.parametrize("type_name,build,paths", CASES, ids=[c[0] for c in CASES])
@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(seed=st.integers(0, 2**32 - 1))
def test_field_reader_reads_what_rosbags_deserialises(type_name, build, paths, seed):
    """Each path alone, on random messages serialised by rosbags: the value rosbags reads, or an
    error naming the path where the message lacks it (a short array, a missing name)."""
    rng = np.random.default_rng(seed)
    msg = build(rng)
    data = bytes(TS.serialize_cdr(msg, type_name))
    msg = TS.deserialize_cdr(data, type_name)  # the values as the wire holds them (float32 rounded)
    types = parse(_definition(type_name), type_name)
    for path, value_of in paths:
        reader = FieldReader(types, type_name, [path])
        want = value_of(msg)
        if want is None:
            with pytest.raises(Exception) as exc:
                reader.read(data)
            assert path.split("[")[0] in str(exc.value) or "no entry" in str(exc.value), str(exc.value)
            continue
        stamp, vals = reader.read(data)
        assert vals[0] == pytest.approx(float(want), rel=0, abs=0), (path, vals, want)
        if hasattr(msg, "header"):
            assert stamp == msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        else:
            assert stamp is None
    # the vectorised reader agrees with the one-by-one reader on messages of this very layout
    okpaths = [p for p, f in paths if f(msg) is not None]
    reader = FieldReader(types, type_name, okpaths)
    rows = np.frombuffer(data * 3, np.uint8).reshape(3, len(data))
    stamps, vals, ok, errors = reader.read_many(rows)
    one = reader.read(data)
    assert ok.all() and not errors
    assert vals[2].tolist() == one[1] and (one[0] is None or stamps[0] == one[0])


def test_a_ros1_style_time_field_reads_as_a_stamp():
    """Some writers put 'time stamp' (ROS 1 style) in a schema: it is {sec, nanosec} on the wire."""
    text = TS.generate_msgdef("geometry_msgs/msg/PointStamped")[0]  # rosbags' ROS 1 text
    assert "time stamp" in text
    msg = T["geometry_msgs/msg/PointStamped"](header=T["std_msgs/msg/Header"](
        stamp=T["builtin_interfaces/msg/Time"](sec=12, nanosec=345), frame_id="p"),
        point=T["geometry_msgs/msg/Point"](x=1.5, y=2.0, z=3.0))
    data = bytes(TS.serialize_cdr(msg, "geometry_msgs/msg/PointStamped"))
    r = FieldReader(parse(text, "geometry_msgs/msg/PointStamped"), "geometry_msgs/msg/PointStamped", ["point.y"])
    assert r.read(data) == (12_000_000_345, [2.0])


def test_a_path_the_type_does_not_have_names_the_field():
    types = parse(_definition("nav_msgs/msg/Odometry"), "nav_msgs/msg/Odometry")
    with pytest.raises(MsgDefError, match="linaer"):
        FieldReader(types, "nav_msgs/msg/Odometry", ["twist.twist.linaer.x"])
    with pytest.raises(MsgDefError):
        FieldReader(types, "nav_msgs/msg/Odometry", ["twist.twist.linear"])  # a struct, not a number


# -- the sample rule: message by message = in blocks ----------------------------------------------
LABELS = {"inputs": ["u1", "u2"], "outputs": ["y1", "y2", "y3"], "parameters": ["th1"]}
PROP_DOC = {"format": "apo_ros/sources/1", "signals": {
    "y1": {"topic": "/js", "type": "sensor_msgs/msg/JointState", "field": "position[a]"},
    "y2": {"topic": "/js", "type": "sensor_msgs/msg/JointState", "field": "position[b]", "scale": 2.0},
    "u2": {"topic": "/js", "type": "sensor_msgs/msg/JointState", "field": "effort[a]"},
    "y3": {"topic": "/probe", "type": "geometry_msgs/msg/PointStamped", "field": "point.x", "offset": 1.0},
    "u1": {"topic": "/cmd", "type": "std_msgs/msg/Float64MultiArray", "field": "data[0]"},
    "th1": {"topic": "/temp", "type": "sensor_msgs/msg/Temperature", "field": "temperature"}},
    "timing": {"tolerance": 0.0002, "hold": {"inputs": 0.01, "parameters": 0.1}}}


def _stream(rng, n, drops: bool, late: bool):
    ev = []  # (arrival, topic, t, values)
    for k in range(n):
        T_ = k * 1_000_000
        if not (drops and rng.random() < 0.01):
            ev.append((T_ + 30_000 + int(rng.integers(0, 20_000)), "/js", T_, [rng.normal(), rng.normal(), rng.normal()]))
        if not (drops and rng.random() < 0.01):
            ev.append((T_ + 40_000 + int(rng.integers(0, 30_000)), "/probe", T_ + int(rng.integers(-150_000, 150_000)),
                       [rng.normal()]))
        if not (drops and rng.random() < 0.005):
            lag = int(rng.integers(0, 3_000_000)) if late and rng.random() < 0.02 else 0
            a = T_ + 20_000 + int(rng.integers(0, 10_000)) + lag
            ev.append((a, "/cmd", a, [rng.normal()]))  # headerless: timed by its arrival
        if k % 20 == 0 and not (drops and k % 400 == 0):
            ev.append((T_ + 50_000, "/temp", T_, [rng.normal()]))
    ev.sort(key=lambda e: e[0])
    return ev


@settings(max_examples=12, deadline=None)
@given(seed=st.integers(0, 2**31), drops=st.booleans(), late=st.booleans())
def test_assembler_in_blocks_makes_the_samples_it_makes_message_by_message(seed, drops, late):
    """run_block (offline, vectorised) and push (live) are one rule: the same samples, values,
    skips, unmatched outputs and late messages, however the stream is cut into blocks."""
    sm = sources_from_dict(PROP_DOC, LABELS)
    rng = np.random.default_rng(seed)
    ev = _stream(rng, 1500, drops, late)
    a1 = Assembler(sm, 2, 3, 1)
    o1 = [a1.push(tp, t, v, i) for i, (_, tp, t, v) in enumerate(ev)] + [a1.flush()]
    a2 = Assembler(sm, 2, 3, 1)
    o2, i = [], 0
    cut = np.random.default_rng(seed + 1)
    while i < len(ev):
        blk = ev[i:i + int(cut.integers(1, 900))]
        t, v, ar = {}, {}, {}
        for tp in sm.topics:
            sel = [(j + i, e) for j, e in enumerate(blk) if e[1] == tp]
            t[tp] = np.array([e[2] for _, e in sel], np.int64)
            v[tp] = np.array([e[3] for _, e in sel], float).reshape(len(sel), len(sm.topics[tp].signals))
            ar[tp] = np.array([j for j, _ in sel], np.int64)
        o2.append(a2.run_block(t, v, ar))
        i += len(blk)
    o2.append(a2.flush())
    for f in ("t", "u", "y", "theta", "log"):
        assert np.array_equal(np.concatenate([getattr(o, f) for o in o1]), np.concatenate([getattr(o, f) for o in o2])), f
    assert (a1.skipped, a1.unmatched, a1.late) == (a2.skipped, a2.unmatched, a2.late)
    assert sum(len(o) for o in o1) > 0.9 * 1500 * (0.95 if drops else 1.0)


def test_the_sample_rule_holds_inputs_and_skips_what_is_too_old():
    """By hand: y at 0, 1, 2, 3 ms; u at 0.3 ms and 1.05 ms; theta at 0 (then 5 ms). The sample
    at 0 has no u at or before 0 + tolerance: skipped (u). 1 ms takes the newest u at or before
    1.2 ms: u(1.05 ms); 2 ms holds it (0.95 ms old); at 3 ms theta(0) is 3 ms old > its 2.5 ms
    hold: skipped (theta)."""
    doc = {"format": "apo_ros/sources/1", "signals": {
        "y": {"topic": "/y", "type": "geometry_msgs/msg/PointStamped", "field": "point.x"},
        "u": {"topic": "/u", "type": "std_msgs/msg/Float64", "field": "data"},
        "th": {"topic": "/th", "type": "sensor_msgs/msg/Temperature", "field": "temperature"}},
        "timing": {"tolerance": 0.0002, "hold": {"inputs": 0.0025, "parameters": 0.0025}}}
    sm = sources_from_dict(doc, {"inputs": ["u"], "outputs": ["y"], "parameters": ["th"]})
    a = Assembler(sm, 1, 1, 1)
    ms = 1_000_000
    out = []
    for topic, t, v in [("/th", 0, 7.0), ("/y", 0, 10.0), ("/u", 300_000, 1.0), ("/y", ms, 11.0), ("/u", ms + 50_000, 2.0),
                        ("/y", 2 * ms, 12.0), ("/y", 3 * ms, 13.0), ("/u", 5 * ms, 3.0), ("/th", 5 * ms, 8.0)]:
        out.append(a.push(topic, t, [v]))
    out.append(a.flush())
    t = np.concatenate([o.t for o in out])
    u = np.concatenate([o.u for o in out])[:, 0]
    y = np.concatenate([o.y for o in out])[:, 0]
    assert t.tolist() == [ms, 2 * ms]
    assert u.tolist() == [2.0, 2.0] and y.tolist() == [11.0, 12.0]
    assert a.skipped == {"u": 1, "th": 1}


# -- bad sources files: exit 2, the culprit named, nothing written ---------------------------------
def _rig_doc() -> dict:
    return yaml.safe_load(RIG_SOURCES.read_text())


def _bad(doc_change):
    doc = _rig_doc()
    doc_change(doc)
    return doc


BAD_FILES = {
    "unknown_field": (lambda d: d["signals"]["theta2"].update(field="twist.twist.linaer.x"), "linaer"),
    "unknown_type": (lambda d: d["signals"]["y3"].update(type="geometry_msgs/msg/PointStampd"), "PointStampd"),
    "label_missing": (lambda d: d["signals"].pop("e2"), "'e2'"),
    "label_unknown": (lambda d: d["signals"].update(e9=dict(d["signals"]["e1"], field="data[2]")), "'e9'"),
    "malformed_path": (lambda d: d["signals"]["y1"].update(field="position[branch_a"), "position[branch_a"),
    "two_types": (lambda d: d["signals"]["e2"].update(type="std_msgs/msg/Float32MultiArray"), "two types"),
}


@pytest.fixture(scope="module")
def rig(tmp_path_factory):
    """A 40 s rig bag (rosbags) and the same plant run as a contract bag (ours)."""
    from make_rig_bag import write_rig_bag

    d = tmp_path_factory.mktemp("rig")
    n = write_rig_bag(d / "rig", duration=40.0, contract=d / "contract")
    assert n == 40000
    return d


def _offline(*args, timeout=300):
    return subprocess.run([PY, "-m", "apo_ros", "offline", *map(str, args)], cwd=ROOT, capture_output=True, text=True,
                          timeout=timeout, env=dict(os.environ, PYTHONPATH=str(ROOT)))


@pytest.mark.parametrize("case", sorted(BAD_FILES))
def test_a_bad_sources_file_exits_2_naming_the_culprit_offline(case, rig, tmp_path):
    change, culprit = BAD_FILES[case]
    src = tmp_path / f"{case}.yaml"
    src.write_text(yaml.safe_dump(_bad(change)))
    out = tmp_path / "out"
    p = _offline(rig / "rig", "--sources", src, "--gains", GAINS, "-o", out)
    assert p.returncode == 2, p.stderr
    assert "Traceback" not in p.stderr and str(src) in p.stderr and culprit in p.stderr, p.stderr
    assert not out.exists()


def test_the_sources_file_must_match_the_bag(rig, tmp_path):
    """A topic the bag lacks, a type other than the bag's: exit 2, both named."""
    doc = _rig_doc()
    doc["signals"]["y3"]["topic"] = "/rig/probe2"
    src = tmp_path / "s.yaml"
    src.write_text(yaml.safe_dump(doc))
    p = _offline(rig / "rig", "--sources", src, "--gains", GAINS, "-o", tmp_path / "o1")
    assert p.returncode == 2 and "/rig/probe2" in p.stderr and "signals.y3" in p.stderr, p.stderr
    doc = _rig_doc()
    for lab in ("theta1",):
        doc["signals"][lab]["type"] = "sensor_msgs/msg/RelativeHumidity"
        doc["signals"][lab]["field"] = "relative_humidity"
    src.write_text(yaml.safe_dump(doc))
    p = _offline(rig / "rig", "--sources", src, "--gains", GAINS, "-o", tmp_path / "o2")
    assert p.returncode == 2 and "sensor_msgs/msg/Temperature" in p.stderr and "RelativeHumidity" in p.stderr, p.stderr
    assert not (tmp_path / "o1").exists() and not (tmp_path / "o2").exists()


def test_sources_file_errors_name_the_signal():
    import copy

    relative = copy.deepcopy(PROP_DOC["signals"])
    relative["u1"]["topic"] = "rig/cmd"
    for bad, want in [({"format": "apo_ros/sources/2"}, "format"), ({"signals": relative}, "signals.u1"),
                      ({"timing": {"tolerance": -1.0}}, "timing.tolerance")]:
        doc = dict(PROP_DOC, **bad)
        with pytest.raises(SourcesError) as exc:
            sources_from_dict(doc, LABELS, "s.yaml")
        assert want in str(exc.value) and "s.yaml" in str(exc.value)


# -- acceptance 1: offline over the rig's own topics = over the contract -------------------------
def _rosbags_series(bag: Path, topic: str, shift: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """(stamps, position rows) of a JointState topic, read with rosbags."""
    from rosbags.highlevel import AnyReader

    ts, vals = [], []
    with AnyReader([bag]) as r:
        conns = [c for c in r.connections if c.topic == topic]
        assert conns, f"{topic} not in {bag}"
        for c, _, raw in r.messages(connections=conns):
            m = r.deserialize(raw, c.msgtype)
            ts.append(m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec - shift)
            vals.append(np.concatenate([m.position, m.effort]))
    return np.array(ts, np.int64), np.array(vals)


def _metrics(t_est, est, t_true, truth, flags=None):
    """Metrics of an estimate on the samples it has, against the truth at those stamps."""
    idx = np.searchsorted(t_true, t_est)
    assert (t_true[idx] == t_est).all()
    F = truth[idx]
    tt = (t_est - t_true[0]) * 1e-9
    w = fault_windows_from_truth((t_true - t_true[0]) * 1e-9, truth)
    return compute_metrics(tt, F, est, w, flags=flags)


def test_offline_over_a_rigs_own_topics_matches_the_contract_bag(rig, tmp_path):
    p = _offline(rig / "rig", "--sources", RIG_SOURCES, "--gains", GAINS, "-o", tmp_path / "o_rig")
    assert p.returncode == 0, p.stderr
    assert "sources: 0 samples skipped" in p.stdout + p.stderr
    p = _offline(rig / "contract", "--gains", GAINS, "-o", tmp_path / "o_con")
    assert p.returncode == 0, p.stderr
    t_true, truth = _rosbags_series(rig / "rig", "/rig/truth")
    t_r, f_r = _rosbags_series(tmp_path / "o_rig", "/apo/f_hat")
    _, s_r = _rosbags_series(tmp_path / "o_rig", "/apo/fault_state")
    t_c, f_c = _rosbags_series(tmp_path / "o_con", "/circuit/f_hat")
    _, s_c = _rosbags_series(tmp_path / "o_con", "/circuit/fault_state")
    assert len(t_r) >= 0.995 * len(t_true)
    p_f = f_r.shape[1]
    m_r = _metrics(t_r, f_r, t_true, truth, s_r[:, p_f:] > 0.5)
    m_c = _metrics(t_c, f_c, t_true, truth, s_c[:, p_f:] > 0.5)
    assert len(m_r.faults) == 2
    for a, b in zip(m_r.faults, m_c.faults):
        assert abs(a.rmse / b.rmse - 1) <= 0.10, (a.label, a.rmse, b.rmse)
        assert a.detection_delay is not None and b.detection_delay is not None
        assert abs(a.detection_delay - b.detection_delay) <= 0.010, (a.label, a.detection_delay, b.detection_delay)
    assert m_r.false_alarms.sum() == 0 and m_c.false_alarms.sum() == 0
    # report reads the rig run's outputs like any other
    rep = subprocess.run([PY, "-m", "apo_ros", "report", str(tmp_path / "o_rig"), "--out", str(tmp_path / "fig")],
                         cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert rep.returncode == 0, rep.stderr
    assert (tmp_path / "fig" / "fig4_fault_f1.png").stat().st_size > 10_000


# -- acceptance 3 offline: a theta source that falls silent ----------------------------------------
@pytest.fixture(scope="module")
def rig20(tmp_path_factory):
    """20 s of the rig, for the live tests."""
    from make_rig_bag import write_rig_bag

    d = tmp_path_factory.mktemp("rig20")
    write_rig_bag(d / "rig", duration=20.0)
    return d / "rig"


@pytest.fixture(scope="module")
def silent_rig(tmp_path_factory):
    from make_rig_bag import write_rig_bag

    d = tmp_path_factory.mktemp("silent")
    write_rig_bag(d / "rig", duration=10.0, silent=("/rig/temp", 4.0, 6.0))
    return d / "rig"


def test_a_silent_theta_source_skips_samples_after_its_hold_and_estimation_resumes(silent_rig, tmp_path):
    p = _offline(silent_rig, "--sources", RIG_SOURCES, "--gains", GAINS, "-o", tmp_path / "o")
    assert p.returncode == 0, p.stderr
    text = p.stdout + p.stderr
    # temp at 50 Hz: the last before the gap at 3.98 s, held 0.1 s: samples from 4.081 s to 5.999 s skipped
    assert "theta1" in text and "/rig/temp" in text, text
    t, f = _rosbags_series(tmp_path / "o", "/apo/f_hat")
    s = (t - t[0]) * 1e-9
    gap = (s > 4.0805) & (s < 6.0)
    assert not gap.any()
    assert ((s > 3.9) & (s <= 4.08)).sum() >= 179 and ((s >= 6.0) & (s < 7.0)).sum() == 1000
    assert abs((len(t) - (10000 - 1919))) <= 2, len(t)


# -- acceptance 2 and 3 live: the observer next to the rig's drivers --------------------------------
def _record(rt, out: Path, *args):
    from apo_ros.ros.launch import NodeProcess

    rec = NodeProcess("apo_ros.ros.recorder", [], rt.env, 120, out.parent / f"{out.name}.log",
                      args=["-o", str(out), *map(str, args)])
    rt.procs.append(rec)
    return rec


def _publish(rt, bag: Path, duration: float, info: Path, *args):
    cmd = [PY, str(ROOT / "test" / "rig_publisher.py"), str(bag), "--info", str(info), "--duration", str(duration),
           "--wait", "20", *args]
    pub = subprocess.run(cmd, env=rt.env, capture_output=True, text=True, timeout=duration + 90)
    assert pub.returncode == 0, pub.stderr
    return json.loads(info.read_text())


def _live(rt, bag: Path, duration: float, bad: bool, tmp: Path):
    """The observer with the sources file, a recorder of its outputs and the rig's drivers
    (test/rig_publisher.py, the truth left out) for ``duration`` s; returns (info, recorded bag,
    the observer's log)."""
    obs = rt.observer(GAINS, ns="/apo", args=["-p", f"sources_file:={RIG_SOURCES}"])
    rec_bag = tmp / "rec"
    rec = _record(rt, rec_bag, "--topics", "/apo/f_hat", "/diagnostics")
    info = _publish(rt, bag, duration, tmp / "info.json", "--skip", "/rig/truth", *(["--bad"] if bad else []))
    assert obs.proc.poll() is None, "the observer died"
    assert rec.stop() == 0 and obs.stop() == 0
    log = Path(obs.log_path).read_text()
    assert "Traceback" not in log, log
    return info, rec_bag, log


def _diagnostics(bag: Path) -> list[dict]:
    from rosbags.highlevel import AnyReader

    out = []
    with AnyReader([bag]) as r:
        conns = [c for c in r.connections if c.topic == "/diagnostics"]
        for c, _, raw in r.messages(connections=conns):
            for s in r.deserialize(raw, c.msgtype).status:
                if s.name.startswith("apo_ros observer"):
                    out.append({"level": s.level, "message": s.message, **{kv.key: kv.value for kv in s.values}})
    return out


def test_live_with_a_sources_file_estimates_what_offline_does(rig20, tmp_path):
    """Acceptance 2: 20 s of the rig's topics at 1 kHz (stamps moved to now, the command timed
    by its receive time), three unusable messages among them: >= 99 % of the samples estimated,
    the fault window's RMSE within 10 % of offline over the same data, the node alive."""
    from rosharness import ros_test

    with ros_test(tmp_path) as rt:
        info, rec, log = _live(rt, rig20, 20.0, True, tmp_path)
    t_true, truth = _rosbags_series(rig20, "/rig/truth")
    t_l, f_l = _rosbags_series(rec, "/apo/f_hat", info["t0"] - info["bag_start"])
    assert len(t_l) >= 0.99 * len(t_true), (len(t_l), info, log[-600:])
    p = _offline(rig20, "--sources", RIG_SOURCES, "--gains", GAINS, "-o", tmp_path / "o")
    assert p.returncode == 0, p.stderr
    t_o, f_o = _rosbags_series(tmp_path / "o", "/apo/f_hat")
    m_l = _metrics(t_l, f_l, t_true, truth)
    m_o = _metrics(t_o, f_o, t_true, truth)
    assert [f.label for f in m_l.faults] == ["f1"] == [f.label for f in m_o.faults]
    assert abs(m_l.faults[0].rmse / m_o.faults[0].rmse - 1) <= 0.10, (m_l.faults[0].rmse, m_o.faults[0].rmse)
    # the bad messages: rejected, named, the node went on
    d = _diagnostics(rec)
    assert int(d[-1]["rejected"]) == 3, d[-1]
    said = " | ".join(x["message"] + " " + x.get("last_event", "") for x in d)
    assert "data has 1 entries" in said and "no entry 'branch_a'" in said and "non-finite y3" in said, said


def test_record_takes_a_rigs_own_topics_and_offline_reads_the_recording(rig20, tmp_path):
    """``record --sources`` subscribes to the topics a sources file names, whatever their type;
    offline then estimates from the recording (headerless messages timed by their log time)."""
    from rosharness import ros_test

    with ros_test(tmp_path) as rt:
        rec = _record(rt, tmp_path / "rec", "--sources", RIG_SOURCES)
        info = _publish(rt, rig20, 4.0, tmp_path / "info.json", "--skip", "/rig/truth")
        assert rec.stop() == 0
    from rosbags.highlevel import AnyReader

    with AnyReader([tmp_path / "rec"]) as r:
        got = {c.topic: (c.msgtype, c.msgcount) for c in r.connections}
    assert got == {"/rig/cmd": ("std_msgs/msg/Float64MultiArray", 4000), "/joint_states": ("sensor_msgs/msg/JointState",
                   4000), "/rig/probe": ("geometry_msgs/msg/PointStamped", 4000),
                   "/rig/temp": ("sensor_msgs/msg/Temperature", 200), "/rig/odom": ("nav_msgs/msg/Odometry", 400)}, info
    p = _offline(tmp_path / "rec", "--sources", RIG_SOURCES, "--gains", GAINS, "-o", tmp_path / "o")
    assert p.returncode == 0, p.stderr
    t, _ = _rosbags_series(tmp_path / "o", "/apo/f_hat")
    assert len(t) >= 0.99 * 4000


def test_live_a_silent_theta_source_is_named_on_diagnostics_and_estimation_resumes(silent_rig, tmp_path):
    from rosharness import ros_test

    with ros_test(tmp_path) as rt:
        info, rec, log = _live(rt, silent_rig, 10.0, False, tmp_path)
    d = _diagnostics(rec)
    named = [x for x in d if "theta1" in x["message"] and "/rig/temp" in x["message"]]
    assert named, [x["message"] for x in d]
    assert int(d[-1]["skipped.theta1"]) >= 1800, d[-1]
    t_true, _ = _rosbags_series(silent_rig, "/rig/truth")
    t, _ = _rosbags_series(rec, "/apo/f_hat", info["t0"] - info["bag_start"])
    s = (t - t_true[0]) * 1e-9
    assert not ((s > 4.0805) & (s < 6.0)).any()
    assert ((s >= 6.1) & (s < 9.0)).sum() >= 0.99 * 2900  # it resumed by itself
    assert "sources:" in log and "theta1" in log  # the summary at exit names the signal


@pytest.mark.parametrize("case", ["unknown_field", "unknown_type", "label_missing", "malformed_path"])
def test_the_node_refuses_a_bad_sources_file_at_start(case, tmp_path):
    """Acceptance 4, live: exit 2 before anything runs, the file and the culprit named (the types
    checked against the installed definitions, not a bag's)."""
    from rosharness import ros_test

    change, culprit = BAD_FILES[case]
    src = tmp_path / f"{case}.yaml"
    src.write_text(yaml.safe_dump(_bad(change)))
    with ros_test(tmp_path) as rt:
        obs = rt.observer(GAINS, ns="/apo", args=["-p", f"sources_file:={src}"], timeout=60)
        rc = obs.proc.wait(60)
    log = Path(obs.log_path).read_text()
    assert rc == 2, log
    assert str(src) in log and culprit in log and "Traceback" not in log, log


def test_a_managed_node_fails_configure_on_a_bad_sources_file(tmp_path):
    from rosharness import ros_test

    src = tmp_path / "bad.yaml"
    src.write_text(yaml.safe_dump(_bad(BAD_FILES["unknown_field"][0])))
    with ros_test(tmp_path) as rt:
        obs = rt.observer(GAINS, ns="/apo", args=["-p", f"sources_file:={src}", "-p", "lifecycle:=true"], timeout=90)
        from lifecycle_msgs.msg import Transition
        from lifecycle_msgs.srv import ChangeState, GetState

        node = rt.add(rclpy_node(rt))
        change = node.create_client(ChangeState, "/apo/observer/change_state")
        get = node.create_client(GetState, "/apo/observer/get_state")
        rt.spin_until(lambda: change.service_is_ready() and get.service_is_ready(), 30, "lifecycle services")
        fut = change.call_async(ChangeState.Request(transition=Transition(id=Transition.TRANSITION_CONFIGURE)))
        rt.spin_until(fut.done, 30, "configure")
        assert fut.result().success is False
        fut = get.call_async(GetState.Request())
        rt.spin_until(fut.done, 30, "get_state")
        assert fut.result().current_state.label == "unconfigured"
        assert obs.proc.poll() is None  # refused, not dead
    log = Path(obs.log_path).read_text()
    assert "configure failed" in log and "linaer" in log and str(src) in log, log


def rclpy_node(rt):
    import rclpy

    return rclpy.create_node("sources_test", context=rt.context)


def test_the_shipped_sources_files_fit_their_models_and_the_installed_types():
    """config/examples: the arm joint's file against examples/models/motor_flex.yaml, the rig's
    against the circuit, each field path checked against the installed definitions."""
    from apo_ros.core.model import load_model
    from apo_ros.io.sources import installed_definition, load_sources, topic_readers

    for src, model in (("arm_sources.yaml", "examples/models/motor_flex.yaml"),
                       ("circuit_rig_sources.yaml", "config/circuit.yaml")):
        m = load_model(ROOT / model)
        labels = {"inputs": m.labels.inputs, "outputs": m.labels.outputs, "parameters": [p.name for p in m.parameters]}
        sm = load_sources(ROOT / "config" / "examples" / src, labels)
        readers = topic_readers(sm, lambda topic, t: installed_definition(t))
        assert set(readers) == set(sm.topics) and len(sm.signals) == sum(map(len, labels.values()))


def test_unmatched_outputs_and_late_messages_are_warned_naming_the_topic():
    """Through the pipeline the node runs: a joint_states message whose probe never comes has no
    partner within the tolerance and is dropped; a probe not newer than the last one is ignored;
    each is a WARN event naming the topic with the most, and counted."""
    from apo_ros.core.pipeline import EstimatorPipeline
    from apo_ros.io.gains import load_gains
    from apo_ros.io.sources import load_sources

    gf = load_gains(GAINS)
    lab = gf.gains.labels
    sm = load_sources(RIG_SOURCES, {"inputs": lab["inputs"], "outputs": lab["outputs"], "parameters": lab["parameters"]})
    pipe = EstimatorPipeline(gf.gains, gf.detection, gf.runtime.discretization, gf.runtime.reset_after, sources=sm)
    ms = 1_000_000
    for k in range(20):  # 1 kHz: command, both outputs, theta every sample
        t = (1000 + k) * ms
        pipe.push_source("/rig/temp", t, [25.0])
        pipe.push_source("/rig/odom", t, [0.0])
        pipe.push_source("/rig/cmd", t, [0.0, 0.0])
        pipe.push_source("/joint_states", t, [0.0, 0.0])
        if k != 7:  # sample 7: no probe
            pipe.push_source("/rig/probe", t, [0.0])
        if k == 12:  # the same probe again: not newer than the last
            pipe.push_source("/rig/probe", t, [0.0])
    events = {e.kind: e for e in pipe.events}
    assert (pipe.counters.unmatched_outputs, pipe.counters.late) == (1, 1), pipe.counters
    assert events["unmatched"].text.endswith("dropped (/joint_states: 1)"), events["unmatched"].text
    assert "no partner within 0.0002 s" in events["unmatched"].text
    assert events["late"].text == "messages not newer than the last of their topic: ignored (/rig/probe: 1)"
