"""Gains file: ROS 2 parameter YAML, float-typed, validated with the parameter named, atomic."""
import copy
import numpy as np
import pytest
import yaml

from apo_ros.errors import GainsError
from apo_ros.core.evaluator import DetectionSettings
from apo_ros.io.gains import GainsFile, RuntimeSettings, gains_to_yaml, load_gains, load_gains_text, write_gains


@pytest.fixture(params=["apo", "pipo"])
def gains_file(request, apo_design, pipo_design):
    res = apo_design if request.param == "apo" else pipo_design
    return GainsFile(copy.deepcopy(res.gains), DetectionSettings((0.3, 0.25)), RuntimeSettings("vertex", 0.5),
                     {"model_sha256": "abc", "margins": {"x": 1.0}, "options": {"sigma": 50.0, "gamma": None}})


def test_round_trip(tmp_path, gains_file):
    path = tmp_path / "g.yaml"
    write_gains(path, gains_file, "a header\nline two")
    back = load_gains(path)
    g0, g1 = gains_file.gains, back.gains
    for name in ("T1", "T2", "S", "C", "K", "N", "L", "G", "F", "Zp", "CV1", "CV2", "A21", "A22"):
        assert np.array_equal(getattr(g0, name), getattr(g1, name)), name
    if g0.kind == "apo":
        assert np.array_equal(g0.U, g1.U) and np.array_equal(g0.Gamma, g1.Gamma) and np.array_equal(g0.sigma, g1.sigma)
    else:
        assert np.array_equal(g0.KI, g1.KI)
    assert back.detection == gains_file.detection and back.runtime == gains_file.runtime
    text = path.read_text()
    assert text.startswith("# a header\n# line two\n/**:\n  ros__parameters:\n")


def test_every_array_value_is_a_float_literal(tmp_path, gains_file):
    text = gains_to_yaml(gains_file)
    doc = yaml.safe_load(text)["/**"]["ros__parameters"]

    def walk(d, key=""):
        for k, v in d.items():
            name = f"{key}.{k}" if key else k
            if isinstance(v, dict):
                yield from walk(v, name)
            else:
                yield name, v

    n_arrays = 0
    for name, v in walk(doc):
        if name.endswith(".data") or name.startswith(("theta.", "detection.threshold")):
            n_arrays += 1
            assert isinstance(v, list) and all(type(x) is float for x in v), name
        if name.endswith(".shape"):
            assert all(type(x) is int for x in v), name
    assert n_arrays > 10  # (a YAML 1.1 loader reads 0 as int and 1e-05 as str: both would fail above)


def _doc(gf):
    return yaml.safe_load(gains_to_yaml(gf))


def _text(doc):
    return yaml.safe_dump(doc)


@pytest.mark.parametrize("edit, name", [
    (lambda P: P["T2"].pop("data"), "T2.data"),
    (lambda P: P["N"].__setitem__("shape", [4, 4]), "N.shape"),
    (lambda P: P["S"]["data"].__setitem__(2, float("nan")), "S.data"),
    (lambda P: P["C"].__setitem__("data", [int(x) for x in P["C"]["data"]]), "C.data"),
    (lambda P: P.__setitem__("observer_type", "kalman"), "observer_type"),
    (lambda P: P.__setitem__("format", "v0"), "format"),
    (lambda P: P["dims"].__setitem__("h", 3), "dims.h"),
    (lambda P: P["theta"].__setitem__("min", [1.0, 2.0]), "theta.min"),
    (lambda P: P["detection"].__setitem__("threshold", [0.1]), "detection.threshold"),
    (lambda P: P["observer"].__setitem__("discretization", "euler"), "observer.discretization"),
    (lambda P: P["N"].__setitem__("data", [x + (50.0 if i % 5 == 0 else 0.0) for i, x in enumerate(P["N"]["data"])]), "N.data"),
])
def test_bad_gains_name_the_parameter(apo_design, edit, name):
    gf = GainsFile(copy.deepcopy(apo_design.gains), DetectionSettings((0.3, 0.3)), RuntimeSettings(), {})
    doc = _doc(gf)
    edit(doc["/**"]["ros__parameters"])
    with pytest.raises(GainsError) as exc:
        load_gains_text(_text(doc), "g.yaml")
    assert f"parameter '{name}'" in str(exc.value), str(exc.value)


def test_not_a_parameter_file(tmp_path):
    p = tmp_path / "x.yaml"
    p.write_text("just: a mapping\n")
    with pytest.raises(GainsError, match="ros__parameters"):
        load_gains(p)


def test_failed_write_keeps_the_old_file(tmp_path, apo_design):
    path = tmp_path / "g.yaml"
    good = GainsFile(copy.deepcopy(apo_design.gains), None, RuntimeSettings(), {})
    write_gains(path, good)
    before = path.read_bytes()
    bad = copy.deepcopy(good)
    bad.gains.N[0, 0, 0] = np.inf
    with pytest.raises(GainsError):
        write_gains(path, bad)
    assert path.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["g.yaml"]  # no temp file left behind


def test_a_writer_killed_mid_write_leaves_the_old_file_whole(tmp_path):
    """atomic_write_bytes under a real SIGKILL in the middle of writing 300 MB: the target
    still holds the old file, byte for byte (a plain open-and-write would leave a torn file)."""
    import signal
    import subprocess
    import sys
    import time

    target = tmp_path / "gains.yaml"
    target.write_bytes(b"old: 1.0\n" * 1000)
    before = target.read_bytes()
    child = subprocess.Popen(
        [sys.executable, "-c",
         "import sys; from apo_ros.files import atomic_write_bytes; data = b'x' * (300 << 20); "
         "print('ready', flush=True); atomic_write_bytes(sys.argv[1], data)", str(target)],
        stdout=subprocess.PIPE, text=True)
    try:
        assert child.stdout.readline().strip() == "ready"
        deadline = time.monotonic() + 30
        while not any(t.stat().st_size > 0 for t in tmp_path.glob(".gains.yaml.*.tmp")):  # writing has begun
            assert time.monotonic() < deadline and child.poll() is None, "the writer never started writing"
            time.sleep(0.001)
        child.send_signal(signal.SIGKILL)
        child.wait(timeout=30)
    finally:
        if child.poll() is None:
            child.kill()
    assert child.returncode == -signal.SIGKILL  # killed before it finished
    left = list(tmp_path.glob(".gains.yaml.*.tmp"))
    assert left and left[0].stat().st_size < 300 << 20  # the kill landed mid-write
    assert target.read_bytes() == before


def ros_tools_mismatches(path) -> list[str]:
    """The parameters of a gains file that `ros2 param load` would read as another type or value
    than the node holds from ``--params-file``: rclpy's loader (parameter_dict_from_yaml_file)
    turns every value into str() and reads it through YAML again, so an ISO date became a
    datetime and the whole load failed (issue 26)."""
    from rclpy.parameter import parameter_dict_from_yaml_file, parameter_value_to_python

    from apo_ros.io.gains import _flatten

    ours = _flatten(yaml.safe_load(open(path))["/**"]["ros__parameters"])
    try:
        theirs = {k: parameter_value_to_python(m.value) for k, m in
                  parameter_dict_from_yaml_file(str(path), use_wildcard=True).items()}
    except Exception as exc:  # what `ros2 param load` then dies of
        return [f"rclpy's loader failed: {exc!r}"]

    def typed(v):
        return [typed(x) for x in v] if isinstance(v, (list, tuple)) else (type(v).__name__, v)
    return [f"{k}: {ours.get(k)!r} read back as {theirs.get(k)!r}" for k in sorted(set(ours) | set(theirs))
            if typed(ours.get(k)) != typed(theirs.get(k))]


@pytest.mark.parametrize("name", ["circuit_apo.yaml", "circuit3_apo.yaml", "circuit_pipo.yaml"])
def test_shipped_gains_read_back_by_ros_tools_as_the_node_holds_them(name):
    from conftest import ROOT

    assert ros_tools_mismatches(ROOT / "config" / name) == []


def test_the_iso_date_that_ros_tools_could_not_load_is_caught(tmp_path):
    """The check above fails on what design wrote before (design.date as ISO 8601: the loader makes it
    a datetime, which the message then cannot carry - `ros2 param load` died of a TypeError)."""
    from conftest import ROOT

    import re

    text, n = re.subn(r"date: \d{4}-\d\d-\d\d \d\d:\d\d:\d\d UTC", "date: '2026-12-15T19:58:49+00:00'",
                      (ROOT / "config" / "circuit_apo.yaml").read_text())
    assert n == 1
    (tmp_path / "old.yaml").write_text(text)
    assert ros_tools_mismatches(tmp_path / "old.yaml") == [
        "design.date: '2026-12-15T19:58:49+00:00' read back as datetime.datetime(2026, 12, 15, 19, 58, 49, "
        "tzinfo=datetime.timezone.utc)"]
