"""The reliability catalogue: every bad input we guard against, one line each.

Each case builds the bad input, feeds it to the part of apo_ros that meets it in use, and says
what must come out: the project's own error naming the field/parameter/file (``error``) or a
counted, reported event while the component keeps running (``event``). ``test_reliability.py``
runs them all; ``tools/gen_docs.py`` writes the table into docs/reliability.md (a test keeps it in
step; ``python test/catalogue.py`` prints it).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parents[1]
CIRCUIT = ROOT / "config" / "circuit.yaml"
GAINS = ROOT / "config" / "circuit_apo.yaml"
REFERENCE = ROOT / "bags" / "paper_circuit"


@dataclass(frozen=True)
class Case:
    id: str
    area: str  # model, gains, scenario, message, stamp, bag
    what: str
    run: Callable  # run(tmp_path) -> (kind, text) with kind "error" / "event"; raises if it crashed
    expect: str  # a substring of the error text / event text
    bound: tuple | None = None  # (seconds, MiB): measured by test_reliability (wall time, tracemalloc peak)


# ---------------------------------------------------------------------------------------------
# model files: through the design workflow (what `design` runs), with a good gains file in place


def _edited(template, edit, path, in_place=False):
    """``template`` (a YAML file) as ``edit(doc)`` leaves it, written to ``path``: edit returns the
    text to write or the document (``in_place``: it edits doc, what else it returns is ignored)."""
    doc = yaml.safe_load(template.read_text())
    text = edit(doc)
    path.write_text(text if isinstance(text, str) else yaml.safe_dump(doc if in_place else text))
    return path


def _model_case(edit):
    def run(tmp):
        from apo_ros.errors import ApoError
        from apo_ros.jobs.design import run_design, write_design

        bad = _edited(CIRCUIT, edit, tmp / "bad.yaml")
        out = tmp / "gains.yaml"
        out.write_bytes(GAINS.read_bytes())
        try:
            write_design(run_design(bad), out)
        except ApoError as exc:
            assert out.read_bytes() == GAINS.read_bytes(), "a good gains file was touched"
            return "error", str(exc)
        raise AssertionError("accepted a bad model")
    return run


def _set(**kw):
    def edit(doc):
        doc.update(kw)
        return doc
    return edit


def _drop(key):
    def edit(doc):
        doc.pop(key)
        return doc
    return edit


SMALL = dict(E=[[1.0, 0.0], [0.0, 1.0]], A=[[-1.0, 0.5], [0.0, -2.0]], B=[[1.0], [0.0]],
             C=[[1.0, 0.0], [0.0, 1.0], [1.0, 1.0]], H=[[0.0], [0.0], [1.0]], R=[[0.0], [1.0]])


def _small(**kw):
    return lambda doc: dict(SMALL, **kw)


# ---------------------------------------------------------------------------------------------
# gains files: through the loader the observer node and the offline run use


def _gains_case(edit):
    def run(tmp):
        from apo_ros.errors import GainsError
        from apo_ros.io.gains import load_gains_text

        doc = yaml.safe_load(GAINS.read_text())
        res = edit(doc["/**"]["ros__parameters"])
        text = res if isinstance(res, str) else yaml.safe_dump(doc)
        try:
            load_gains_text(text, "bad.yaml")
        except GainsError as exc:
            return "error", str(exc)
        raise AssertionError("accepted bad gains")
    return run


def _unstable(P):
    P["N"]["data"] = [x + (50.0 if i % 5 == 0 else 0.0) for i, x in enumerate(P["N"]["data"])]


def _gamma_not_spd(P):
    P["Gamma"]["data"] = [1.0, 0.0, 0.0, -1.0]


# ---------------------------------------------------------------------------------------------
# scenario files


def _scenario_case(doc):
    def run(tmp):
        from apo_ros.errors import ScenarioError
        from apo_ros.core.model import load_model
        from apo_ros.sim.scenario import scenario_from_dict

        try:
            scenario_from_dict(doc, load_model(CIRCUIT))
        except ScenarioError as exc:
            return "error", str(exc)
        raise AssertionError("accepted a bad scenario")
    return run


# ---------------------------------------------------------------------------------------------
# messages and stamps: through the pipeline the observer node runs for every message


def _pipeline():
    from apo_ros.io.gains import load_gains
    from apo_ros.core.pipeline import EstimatorPipeline

    gf = load_gains(GAINS)
    return EstimatorPipeline(gf.gains, gf.detection, gf.runtime.discretization, gf.runtime.reset_after)


def _good(k):
    return 1_000_000_000 + k * 1_000_000, {"u": np.array([1.0, 5.0]), "y": np.array([0.1, 0.2, 0.3]),
                                           "theta": np.array([0.0, 0.0])}


def _feed(p, k, skip=()):
    st, v = _good(k)
    out = []
    for t in ("u", "y", "theta"):
        if t not in skip:
            out += p.add(t, st, v[t])
    return out


def _message_case(inject, resume=21):
    """Feed 20 good samples (k = 0..19), the injection (at k = 20), then 20 good ones from
    k = ``resume``: the pipeline reports the case and keeps estimating (40 good samples out,
    estimates finite). ``resume`` > 21 leaves out samples on purpose (a gap, a silent topic)."""
    def run(tmp):
        p = _pipeline()
        outs = []
        for k in range(20):
            outs += _feed(p, k)
        inject(p)
        for k in range(resume, resume + 20):
            outs += _feed(p, k)
        assert len(outs) >= 39 and all(np.all(np.isfinite(o.f_hat)) for o in outs)
        texts = " | ".join(e.text for e in p.events)
        return "event", texts
    return run


def _raw(topic, data):
    def inject(p):
        from apo_ros.io.cdr import CdrError, decode_joint_state

        try:
            stamp, values, names = decode_joint_state(data)
        except CdrError as exc:
            p.reject(topic, f"undecodable message ({exc})")
            return
        p.add(topic, stamp, values, names)
    return inject


def _add(topic, stamp, values, names=()):
    return lambda p: p.add(topic, stamp, np.asarray(values, float), names)


def _sample(k, **override):
    def inject(p):
        st, v = _good(k)
        v.update({t: np.asarray(x, float) for t, x in override.items()})
        for t in ("u", "y", "theta"):
            p.add(t, st, v[t])
    return inject


def _silent_theta(p):
    for k in range(20, 100):
        _feed(p, k, skip=("theta",))


def _stamp_back(p):
    _sample(5)(p)


def _dup_topic(p):
    st, v = _good(20)
    p.add("u", st, v["u"])
    p.add("u", st, v["u"])


# ---------------------------------------------------------------------------------------------
# bags: through the reader every bag tool uses


def _bag_case(damage, must_read=False):
    def run(tmp):
        import shutil

        from apo_ros.io.bag import BagReader
        from apo_ros.errors import BagError

        folder = tmp / "bag"
        shutil.copytree(REFERENCE, folder)
        (folder / "paper_circuit_0.mcap").rename(folder / "bag_0.mcap")
        meta = folder / "metadata.yaml"
        meta.write_text(meta.read_text().replace("paper_circuit_0.mcap", "bag_0.mcap"))
        target = damage(folder)
        try:
            r = BagReader(target)
            n = sum(1 for _ in r.messages())
        except BagError as exc:
            assert not must_read, f"should have read what is intact: {exc}"
            return "error", str(exc)
        assert r.damage, "damage went unreported"
        return "event", f"{r.damage} ({n} messages read)"
    return run


def _cut(frac):
    def damage(folder):
        f = folder / "bag_0.mcap"
        data = f.read_bytes()
        f.write_bytes(data[: int(len(data) * frac)])
        return folder
    return damage


def _garbage(folder):
    f = folder / "bag_0.mcap"
    data = bytearray(f.read_bytes())
    mid = len(data) // 3
    data[mid:mid + 4096] = np.random.default_rng(0).integers(0, 256, 4096, dtype=np.uint8).tobytes()
    f.write_bytes(bytes(data))
    return folder


def _meta(text):
    def damage(folder):
        (folder / "metadata.yaml").write_text(text)
        return folder
    return damage


def _meta_edit(fn):
    def damage(folder):
        doc = yaml.safe_load((folder / "metadata.yaml").read_text())
        fn(doc["rosbag2_bagfile_information"])
        (folder / "metadata.yaml").write_text(yaml.safe_dump(doc))
        return folder
    return damage


def _overwrite(tmp):
    import shutil

    from apo_ros.io.bag import BagWriter
    from apo_ros.errors import BagError

    folder = tmp / "keep"
    shutil.copytree(REFERENCE, folder)
    before = {f.name: f.read_bytes() for f in folder.iterdir()}
    try:
        BagWriter(folder)
    except BagError as exc:
        assert {f.name: f.read_bytes() for f in folder.iterdir()} == before
        return "error", str(exc)
    raise AssertionError("overwrote a recording")


CASES = [
    # model files
    Case("model-shape", "model", "a matrix of the wrong shape (H 2x1 for m = 3)", _model_case(_set(H=[[2.0], [1.0]])), "H: wrong shape"),
    Case("model-nan", "model", "NaN in a matrix", _model_case(_set(C=[[1.0, 0.0, 0.0, float("nan")], [0.0, 1.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]])), "C[0][3]"),
    Case("model-inf", "model", "an expression that divides by zero", _model_case(_set(constants={"L1": "1/0"})), "division by zero"),
    Case("model-unknown-field", "model", "an unknown top-level field", _model_case(_set(Bee=[[1.0]])), "Bee"),
    Case("model-missing-E", "model", "E missing", _model_case(_drop("E")), "E: missing"),
    Case("model-code", "model", "an expression that tries to call code", _model_case(_set(constants={"L1": "__import__('os').system('true')"})), "constants.L1"),
    Case("model-unsafe-yaml", "model", "a YAML python/object tag", _model_case(lambda d: "!!python/object/apply:os.system ['true']\n"), "not valid YAML"),
    Case("model-not-mapping", "model", "a YAML list instead of a mapping", _model_case(lambda d: "- 1\n- 2\n"), "must be a YAML mapping"),
    Case("model-box", "model", "a parameter box with min >= max", _model_case(_set(parameters=[{"name": "theta1", "min": 1.0, "max": -1.0}, {"name": "theta2", "min": -1.0, "max": 1.0}])), "min (1.0) must be below max"),
    Case("model-singular-pencil", "model", "a singular pencil", _model_case(_small(E=[[1.0, 0.0], [0.0, 0.0]], A=[[-1.0, 0.0], [0.0, 0.0]])), "singular"),
    Case("model-index2", "model", "an index-2 pencil", _model_case(_small(E=[[0.0, 1.0], [0.0, 0.0]], A=[[1.0, 0.0], [0.0, 1.0]])), "index >= 2"),
    Case("model-index1-inside", "model", "a pencil index 1 at every vertex but singular inside the theta box",
         _model_case(_small(E=[[1.0, 0.0], [0.0, 0.0]], A={"constant": [[-1.0, 0.5], [0.3, 0.0]], "th": [[0.0, 0.0], [0.0, 1.0]]},
                            parameters=[{"name": "th", "min": -1.0, "max": 1.0}])), "inside the box at th = 0"),
    Case("model-A1", "model", "A1 violated (F = 0)", _model_case(_small(B=[[0.0], [0.0]])), "A1"),
    Case("model-A2-7", "model", "A2 (7) violated (unobservable mode)", _model_case(_small(A=[[-1.0, 0.0], [0.0, -2.0]], C=[[1.0, 0.0], [1.0, 0.0], [1.0, 0.0]])), "A2 (7)"),
    Case("model-A4", "model", "A4 violated (p + q > m)", _model_case(_small(C=[[1.0, 0.0], [0.0, 1.0]], H=[[1.0, 0.0], [0.0, 1.0]], R=[[0.0, 0.0], [1.0, 0.0]])), "A4"),
    Case("model-A5", "model", "A5 violated", _model_case(_small(E=[[1.0, 0.0], [0.0, 0.0]], A=[[-1.0, 1.0], [0.0, -1.0]], C=[[0.0, 1.0], [0.0, 1.0], [1.0, 0.0]], H=[[1.0], [1.0], [0.0]])), "A5"),
    Case("model-unobservable-error", "model", "an unstable mode seen only through the disturbance output (the LMI would be infeasible: named before it)", _model_case(_small(A=[[-1.0, 0.0], [0.0, 1.0]], C=[[1.0, 0.0], [0.0, 1.0]], H=[[0.0], [1.0]], R=[[0.0], [0.0]])), "an error in x2 is seen by no output"),
    # gains files
    Case("gains-missing", "gains", "a matrix's data missing", _gains_case(lambda P: P["T2"].pop("data")), "parameter 'T2.data'"),
    Case("gains-shape", "gains", "a matrix with the wrong shape", _gains_case(lambda P: P["N"].__setitem__("shape", [4, 4])), "parameter 'N.shape'"),
    Case("gains-nan", "gains", "a non-finite value", _gains_case(lambda P: P["S"]["data"].__setitem__(0, float("inf"))), "parameter 'S.data'"),
    Case("gains-int", "gains", "integers where floats belong (0 instead of 0.0)", _gains_case(lambda P: P["C"].__setitem__("data", [int(x) for x in P["C"]["data"]])), "write 0.0"),
    Case("gains-unstable", "gains", "gains with an unstable N_i", _gains_case(_unstable), "not Hurwitz"),
    Case("gains-gamma", "gains", "Gamma not positive definite", _gains_case(_gamma_not_spd), "parameter 'Gamma.data'"),
    Case("gains-type", "gains", "an unknown observer_type", _gains_case(lambda P: P.__setitem__("observer_type", "kalman")), "parameter 'observer_type'"),
    Case("gains-threshold", "gains", "a threshold list of the wrong length", _gains_case(lambda P: P["detection"].__setitem__("threshold", [0.1])), "parameter 'detection.threshold'"),
    Case("gains-not-params", "gains", "a YAML file that is not a parameter file", _gains_case(lambda P: "just: a mapping\n"), "ros__parameters"),
    Case("gains-unsafe-yaml", "gains", "a YAML python/object tag", _gains_case(lambda P: "!!python/object/apply:os.system ['true']\n"), "not valid YAML"),
    # scenario files
    Case("scenario-field", "scenario", "a sine without omega", _scenario_case({"inputs": {"e1": [{"sine": {"amplitude": 1.0}}]}}), "inputs.e1[0].sine"),
    Case("scenario-box", "scenario", "a theta signal that leaves its box", _scenario_case({"theta": {"theta1": [{"constant": 2.0}]}}), "theta.theta1"),
    # messages
    Case("msg-nan", "message", "NaN in y", _message_case(_sample(20, y=[np.nan, 0.2, 0.3])), "non-finite value nan"),
    Case("msg-inf", "message", "+Inf in u", _message_case(_sample(20, u=[np.inf, 5.0])), "non-finite value inf"),
    Case("msg-length", "message", "y with 2 values instead of 3", _message_case(_sample(20, y=[0.1, 0.2])), "2 values, expected 3"),
    Case("msg-labels", "message", "u with labels that are not the model's", _message_case(_add("u", 1_020_000_000, [1.0, 5.0], ["a", "b"])), "do not match"),
    Case("msg-garbage", "message", "bytes that are not a JointState", _message_case(_raw("y", b"\x00\x01\x00\x00" + b"\xff" * 40)), "undecodable message"),
    Case("msg-truncated", "message", "a JointState cut short", _message_case(_raw("y", b"\x00\x01\x00\x00\x05\x00\x00\x00\x00\x00\x00\x00\x01\x00")), "undecodable message"),
    Case("msg-theta-box", "message", "theta outside its box", _message_case(_sample(20, theta=[0.9, -3.0])), "clipped"),
    Case("msg-silent", "message", "theta falls silent for 80 samples", _message_case(_silent_theta, resume=100), "no theta"),
    # stamps
    Case("stamp-backwards", "stamp", "a complete sample older than the last one (looping bag)", _message_case(_stamp_back), "stamps went back"),
    Case("stamp-duplicate", "stamp", "a second u with the same stamp", _message_case(_dup_topic), "second message with stamp"),
    Case("stamp-repeat", "stamp", "a message repeating the last processed stamp", _message_case(_add("u", 1_019_000_000, [1.0, 5.0])), "repeats the last sample"),
    Case("stamp-gap", "stamp", "80 samples missing (integrated over the true dt)", _message_case(lambda p: None, resume=100), "gap of"),
    # bags
    Case("bag-cut", "bag", "an MCAP file cut in half", _bag_case(_cut(0.5), must_read=True), "cut short"),
    Case("bag-cut-end", "bag", "an MCAP file missing its summary and footer", _bag_case(_cut(0.97), must_read=True), "cut short"),
    Case("bag-garbage", "bag", "4 KiB of garbage inside the MCAP file (one chunk: skipped, its loss counted)",
         _bag_case(_garbage, must_read=True), "messages lost)"),
    Case("bag-empty", "bag", "a zero-length MCAP file", _bag_case(_cut(0.0), must_read=True), "cut short after 0 messages"),
    Case("bag-no-meta", "bag", "metadata.yaml missing", _bag_case(lambda f: ((f / "metadata.yaml").unlink(), f)[1]), "no metadata.yaml"),
    Case("bag-bad-meta", "bag", "metadata.yaml not YAML", _bag_case(_meta(": : [\n")), "not valid YAML"),
    Case("bag-storage", "bag", "a sqlite3 bag", _bag_case(_meta_edit(lambda m: m.__setitem__("storage_identifier", "sqlite3"))), "storage_identifier"),
    Case("bag-missing-file", "bag", "a listed .mcap file missing", _bag_case(lambda f: ((f / "bag_0.mcap").unlink(), f)[1]), "is missing"),
    Case("bag-traversal", "bag", "a file path that leaves the bag folder", _bag_case(_meta_edit(lambda m: m.__setitem__("relative_file_paths", ["../x.mcap"]))), "bad file path"),
    Case("bag-version", "bag", "an unknown metadata version", _bag_case(_meta_edit(lambda m: m.__setitem__("version", 99))), "unsupported version"),
    Case("bag-not-folder", "bag", "a path that is not a folder", _bag_case(lambda f: f / "bag_0.mcap"), "not a bag folder"),
    Case("bag-overwrite", "bag", "recording into an existing bag", _overwrite, "refusing to overwrite"),
]


# ---------------------------------------------------------------------------------------------
# hostile and unlucky input (issue 12): large as well as malformed, each with a measured bound


def _laughs(levels=9, width=9, key="format"):
    lines = [f"a0: &a0 [{', '.join(['lol'] * width)}]"]
    lines += [f"a{i}: &a{i} [{', '.join([f'*a{i - 1}'] * width)}]" for i in range(1, levels)]
    return "\n".join(lines) + f"\n{key}: *a{levels - 1}\n"


def _merges(levels=40):
    lines = ["m0: &m0 {a: 1, b: 2}"] + [f"m{i + 1}: &m{i + 1} {{<<: [*m{i}, *m{i}], k{i}: 1}}" for i in range(levels)]
    return "\n".join(lines) + f"\nname: *m{levels}\n"


def _load_case(loader, text, error_name):
    def run(tmp):
        import apo_ros.errors as errors

        path = tmp / "hostile.yaml"
        path.write_text(text() if callable(text) else text)
        try:
            loader(path)
        except getattr(errors, error_name) as exc:
            assert len(str(exc)) < 1000, "the error quotes too much"
            return "error", str(exc)
        raise AssertionError("accepted hostile YAML")
    return run


def _model_loader(path):
    from apo_ros.core.model import load_model
    load_model(path)


def _gains_loader(path):
    from apo_ros.io.gains import load_gains
    load_gains(path)


def _scenario_loader(path):
    from apo_ros.core.model import load_model
    from apo_ros.sim.scenario import load_scenario
    load_scenario(path, load_model(CIRCUIT))


_DUMPER = getattr(yaml, "CSafeDumper", yaml.SafeDumper)  # libyaml's emitter: setting up is not what is measured


def _circuit_with(**fields):
    doc = yaml.load(CIRCUIT.read_text(), Loader=getattr(yaml, "CSafeLoader", yaml.SafeLoader))
    doc.update(fields)
    return yaml.dump(doc, Dumper=_DUMPER)


def _gains_doc(edit):
    doc = yaml.load(GAINS.read_text(), Loader=getattr(yaml, "CSafeLoader", yaml.SafeLoader))
    edit(doc["/**"]["ros__parameters"])
    return yaml.dump(doc, Dumper=_DUMPER)


def _flood_u(p):
    for j in range(p.s.max_pending + 2000):  # u messages whose stamps nothing else has, more than the window
        p.add("u", 10**15 + j * 10_000, np.ones(2))


def _flood_case(run_inner):
    def run(tmp):
        kind, text = run_inner(tmp)
        level, msg = _last_pipeline[0].health()
        return kind, text + " | health: " + msg
    return run


_last_pipeline = [None]


def _message_case_keep(inject, resume=21):
    inner = _message_case(lambda p: (_last_pipeline.__setitem__(0, p), inject(p)))
    return _flood_case(inner)


def _oversized(p):
    p.too_large("u", 8_000_000, 5000)


# ---------------------------------------------------------------------------------------------
# sources files and the messages they read: through what the observer node and offline load and run

RIG_SOURCES = ROOT / "config" / "examples" / "circuit_rig_sources.yaml"


def _circuit_labels():
    from apo_ros.io.gains import load_gains

    lab = load_gains(GAINS).gains.labels
    return {"inputs": lab["inputs"], "outputs": lab["outputs"], "parameters": lab["parameters"]}


def _sources_file_case(edit):
    """A sources file edited from the rig's, loaded as the node loads it (installed definitions)."""
    def run(tmp):
        from apo_ros.core.sources import SourcesError
        from apo_ros.io.sources import installed_definition, load_sources, topic_readers

        path = _edited(RIG_SOURCES, edit, tmp / "sources.yaml", in_place=True)
        try:
            sm = load_sources(path, _circuit_labels())
            topic_readers(sm, lambda topic, t: installed_definition(t))
        except SourcesError as exc:
            assert str(path) in str(exc) and len(str(exc)) < 1000
            return "error", str(exc)
        raise AssertionError("accepted a bad sources file")
    return run


def _sig(label, **kw):
    def edit(doc):
        doc["signals"][label].update(kw)
    return edit


_TS = None


def _rig_message(topic: str, k: int, **override) -> bytes:
    """The rig's message of ``topic`` for sample k (stamp 1 s + k ms), serialised by rosbags."""
    global _TS
    from rosbags.typesys import Stores, get_typestore

    if _TS is None:
        _TS = get_typestore(Stores.ROS2_JAZZY)
    T = _TS.types
    t = 1_000_000_000 + k * 1_000_000
    hdr = T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=t // 1_000_000_000,
                                                                          nanosec=t % 1_000_000_000), frame_id="r")
    if topic == "/rig/cmd":
        typ, msg = "std_msgs/msg/Float64MultiArray", T["std_msgs/msg/Float64MultiArray"](
            layout=T["std_msgs/msg/MultiArrayLayout"](dim=[], data_offset=0),
            data=np.array(override.get("data", [5.0, 1.0]), float))
    elif topic == "/joint_states":
        typ, msg = "sensor_msgs/msg/JointState", T["sensor_msgs/msg/JointState"](
            header=hdr, name=override.get("name", ["branch_b", "branch_a"]),
            position=np.array(override.get("position", [0.2, 0.1]), float), velocity=np.zeros(0), effort=np.zeros(0))
    elif topic == "/rig/probe":
        typ, msg = "geometry_msgs/msg/PointStamped", T["geometry_msgs/msg/PointStamped"](
            header=hdr, point=T["geometry_msgs/msg/Point"](x=override.get("x", 0.3), y=0.0, z=0.0))
    elif topic == "/rig/temp":
        typ, msg = "sensor_msgs/msg/Temperature", T["sensor_msgs/msg/Temperature"](
            header=hdr, temperature=25.0, variance=0.0)
    else:
        V3 = T["geometry_msgs/msg/Vector3"]
        typ, msg = "nav_msgs/msg/Odometry", T["nav_msgs/msg/Odometry"](
            header=hdr, child_frame_id="b", pose=T["geometry_msgs/msg/PoseWithCovariance"](
                pose=T["geometry_msgs/msg/Pose"](position=T["geometry_msgs/msg/Point"](x=0.0, y=0.0, z=0.0),
                                                 orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0,
                                                                                              w=1.0)),
                covariance=np.zeros(36)),
            twist=T["geometry_msgs/msg/TwistWithCovariance"](twist=T["geometry_msgs/msg/Twist"](
                linear=V3(x=0.0, y=0.0, z=0.0), angular=V3(x=0.0, y=0.0, z=0.0)), covariance=np.zeros(36)))
    return bytes(_TS.serialize_cdr(msg, typ))


def _sources_message_case(inject, resume=21, silent=(), count=20):
    """The rig's topics for 20 samples, the injection, ``count`` more from k = ``resume``
    (``silent`` topics left out of them), through the node's path: FieldReader.read, then push_source (a
    message that cannot be read is rejected as the node rejects it). The pipeline reports the
    case and keeps estimating."""
    def run(tmp):
        from apo_ros.core.pipeline import EstimatorPipeline
        from apo_ros.io.gains import load_gains
        from apo_ros.io.sources import installed_definition, load_sources, topic_readers

        gf = load_gains(GAINS)
        sm = load_sources(RIG_SOURCES, _circuit_labels())
        readers = topic_readers(sm, lambda topic, t: installed_definition(t))
        p = EstimatorPipeline(gf.gains, gf.detection, gf.runtime.discretization, gf.runtime.reset_after, sources=sm)

        def push(topic, data, k):
            try:
                stamp, vals = readers[topic].read(data)
            except Exception as exc:  # what the node does with a message it cannot read
                p.reject(topic, f"unreadable message ({exc})")
                return []
            return p.push_source(topic, stamp if stamp is not None else 1_000_000_000 + k * 1_000_000 + 20_000,
                                 vals).outputs

        def sample(k, skip=()):
            out = []
            for topic in ("/rig/cmd", "/joint_states", "/rig/probe", "/rig/temp", "/rig/odom"):
                if topic not in skip:
                    out += push(topic, _rig_message(topic, k), k)
            return out

        outs = []
        for k in range(20):
            outs += sample(k)
        inject(push)
        for k in range(resume, resume + count):
            outs += sample(k, silent)
        assert all(np.all(np.isfinite(o.f_hat)) for o in outs)
        assert len(outs) >= 19 + count - (count - 100 if silent else 0)  # silent: the hold (0.1 s) still estimates
        return "event", " | ".join(e.text for e in p.events)
    return run


def _push(topic, k, **override):
    return lambda push: push(topic, _rig_message(topic, k, **override), k)


def _push_bytes(topic, data):
    return lambda push: push(topic, data, 20)


SOURCES_CASES = [
    Case("src-unknown-field", "sources", "a field the type does not have (twist.twist.linaer.x)",
         _sources_file_case(_sig("theta2", field="twist.twist.linaer.x")), "linaer"),
    Case("src-not-a-number", "sources", "a path to a struct, not a number (twist.twist.linear)",
         _sources_file_case(_sig("theta2", field="twist.twist.linear")), "twist.twist.linear"),
    Case("src-unknown-type", "sources", "a type that is not installed (geometry_msgs/msg/PointStampd)",
         _sources_file_case(_sig("y3", type="geometry_msgs/msg/PointStampd")), "PointStampd"),
    Case("src-label-missing", "sources", "a label of the model without a source",
         _sources_file_case(lambda d: d["signals"].pop("e2")), "no source for 'e2'"),
    Case("src-label-unknown", "sources", "a label the model does not have",
         _sources_file_case(lambda d: d["signals"].__setitem__("e9", dict(d["signals"]["e1"]))), "'e9' is not a label"),
    Case("src-malformed-path", "sources", "a malformed field path (position[branch_a)",
         _sources_file_case(_sig("y1", field="position[branch_a")), "position[branch_a"),
    Case("src-two-types", "sources", "one topic mapped with two types",
         _sources_file_case(_sig("e2", type="std_msgs/msg/Float32MultiArray")), "two types"),
    Case("src-relative-topic", "sources", "a relative topic name",
         _sources_file_case(_sig("y3", topic="rig/probe")), "not an absolute topic name"),
    Case("src-scale-zero", "sources", "scale 0", _sources_file_case(_sig("theta1", scale=0.0)), "scale 0"),
    Case("src-hold-negative", "sources", "a negative hold",
         _sources_file_case(lambda d: d["timing"]["hold"].__setitem__("inputs", -1.0)), "timing.hold.inputs"),
    Case("src-yaml-laughs", "hostile", "a sources file that is an alias bomb",
         _sources_file_case(lambda d: _laughs(key="signals")), "nodes", (1.0, 64.0)),
    Case("src-huge-index", "hostile", "a path index no sequence can have (data[99999999999999999999])",
         _sources_file_case(_sig("e1", field="data[99999999999999999999]")), "beyond any sequence", (1.0, 64.0)),
    Case("src-array-range", "sources", "an index past a fixed array's end (pose.covariance[36] of 36)",
         _sources_file_case(_sig("theta2", field="pose.covariance[36]")), "is out of range"),
    Case("msg-src-short", "sources", "a Float64MultiArray with one number where data[1] is read",
         _sources_message_case(_push("/rig/cmd", 20, data=[1.0])), "data has 1 entries"),
    Case("msg-src-name", "sources", "a JointState without the joint a path names",
         _sources_message_case(_push("/joint_states", 20, name=["branch_b", "other"])), "no entry 'branch_a'"),
    Case("msg-src-nan", "sources", "NaN in a field a signal reads",
         _sources_message_case(_push("/rig/probe", 20, x=float("nan"))), "non-finite y3 (point.x)"),
    Case("msg-src-garbage", "sources", "bytes that are not the topic's type",
         _sources_message_case(_push_bytes("/rig/odom", b"\x00\x01\x00\x00" + b"\xff" * 40)), "unreadable message"),
    Case("msg-src-count-bomb", "hostile", "a sequence claiming 2^31 elements in a 60-byte message",
         _sources_message_case(_push_bytes("/rig/cmd", b"\x00\x01\x00\x00" + b"\x00" * 8 + b"\xff\xff\xff\x7f" + b"\x00" * 44)),
         "unreadable message", (1.0, 64.0)),
    Case("msg-src-silent-theta", "sources", "a theta source that falls silent (samples skipped after its hold)",
         _sources_message_case(lambda push: None, resume=21, silent=("/rig/temp",), count=150), "theta1 on /rig/temp"),
]


def _output(target_fn):
    def run(tmp):
        from apo_ros.errors import ParameterError
        from apo_ros.files import check_writable

        (tmp / "afile").write_text("x")
        try:
            check_writable(target_fn(tmp), "--output")
        except ParameterError as exc:
            return "error", str(exc)
        raise AssertionError("accepted an output path that cannot be written")
    return run


def _play_type(tmp):
    from apo_ros.errors import BagError
    from apo_ros.io.bag import BagWriter
    from apo_ros.ros.player import resolve_types

    w = BagWriter(tmp / "bag")
    w.add_topic("/x/odd", "nonexistent_msgs/msg/Foo", schema=("nonexistent_msgs/msg/Foo", "ros2msg", b"int32 x\n"))
    w.write("/x/odd", b"\x00\x01\x00\x00\x07\x00\x00\x00", 1000)
    w.close()
    from apo_ros.io.bag import BagReader
    try:
        resolve_types(BagReader(tmp / "bag"))
    except BagError as exc:
        return "error", str(exc)
    raise AssertionError("a type nobody can publish was accepted")


HOSTILE_CASES = [
    Case("yaml-laughs-model", "hostile", "a 0.5 KB model whose format is a billion-laughs alias bomb (9^9 strings)",
         _load_case(_model_loader, _laughs(), "ModelError"), "more than 200000 nodes", (1.0, 64.0)),
    Case("yaml-laughs-name", "hostile", "a model whose name is an alias bomb",
         _load_case(_model_loader, lambda: CIRCUIT.read_text() + "\n" + _laughs(key="description"),
                    "ModelError"), "refused", (1.0, 64.0)),
    Case("yaml-merge-bomb", "hostile", "merge keys doubling 40 times (<<: [*m, *m])",
         _load_case(_model_loader, _merges(), "ModelError"), "nodes", (1.0, 64.0)),
    Case("yaml-recursive", "hostile", "a recursive alias (&e [[1.0, *e]])",
         _load_case(_model_loader, "E: &e [[1.0, *e]]\n", "ModelError"), "recursive alias", (1.0, 64.0)),
    Case("yaml-deep", "hostile", "nesting 40 levels deep", _load_case(_model_loader, "E: " + "[" * 40 + "]" * 40, "ModelError"),
         "nested deeper than 32", (1.0, 64.0)),
    Case("yaml-too-big", "hostile", "a 5 MB model file (checked before it is read)",
         _load_case(_model_loader, "# " + "x" * (5 << 20), "ModelError"), "more than the 4194304", (1.0, 64.0)),
    Case("yaml-gains-alias", "hostile", "a gains file with an alias (ROS refuses them)",
         _load_case(_gains_loader, "/**:\n  ros__parameters: &p\n    a: 1\n    b: *p\n", "GainsError"),
         "aliases (*p) are not allowed", (1.0, 64.0)),
    Case("yaml-gains-quote", "hostile", "a 100 KB observer_type: the error quotes a short prefix",
         _load_case(_gains_loader, lambda: _gains_doc(lambda P: P.__setitem__("observer_type", "k" * 100_000)), "GainsError"),
         "got 'kkkkk", (2.0, 64.0)),
    Case("yaml-scenario-laughs", "hostile", "a scenario file that is an alias bomb",
         _load_case(_scenario_loader, _laughs(key="name"), "ScenarioError"), "more than 100000 nodes", (2.0, 64.0)),
    Case("bag-meta-laughs", "hostile", "a bag's metadata.yaml with an alias bomb",
         _bag_case(_meta(_laughs(key="rosbag2_bagfile_information"))), "more than 100000 nodes", (1.0, 64.0)),
    Case("model-n65", "hostile", "a model with 65 states (at most 64)",
         _load_case(_model_loader, lambda: _circuit_with(E=np.eye(65).tolist()), "ModelError"),
         "65x65 matrix, larger than 64x64", (2.0, 64.0)),
    Case("model-cost", "hostile", "n = 48 with 16 vertices: the design would take hours",
         _load_case(_model_loader, lambda: _circuit_with(E=np.eye(48).tolist(), parameters=[
             {"name": f"p{j}", "min": 0.0, "max": 1.0} for j in range(4)]), "ModelError"), "exceeds 6.71e+07", (2.0, 64.0)),
    Case("model-l9", "hostile", "9 parameters (512 vertices; at most 8)",
         _load_case(_model_loader, lambda: _circuit_with(parameters=[{"name": f"p{j}", "min": 0.0, "max": 1.0}
                                                                     for j in range(9)]), "ModelError"),
         "9 parameters, at most 8", (1.0, 64.0)),
    Case("msg-unpaired-flood", "hostile", "2000 u messages more than pairing.max_pending whose stamps y and theta never have",
         # 1.0 s quiet, 2.15 s under load 4, inside tracemalloc: the bound catches a hang or a pairing that
         # grows with the backlog, not speed (bench/flood.py measures that side by side)
         _message_case_keep(_flood_u), "unpaired messages on u", (5.0, 64.0)),
    Case("msg-oversized", "hostile", "an 8 MB message on u (refused by size before decoding)",
         _message_case_keep(_oversized), "dropped before decoding", (1.0, 64.0)),
    Case("output-directory", "hostile", "design -o onto a directory", _output(lambda t: t), "is a directory", (1.0, 64.0)),
    Case("output-under-file", "hostile", "design -o under a file", _output(lambda t: t / "afile" / "g.yaml"),
         "is a file, not a folder", (1.0, 64.0)),
    Case("play-unknown-type", "hostile", "play of a bag whose topic type cannot be resolved", _play_type,
         "cannot play its type 'nonexistent_msgs/msg/Foo'", (2.0, 64.0)),
]
CASES = CASES + HOSTILE_CASES + SOURCES_CASES


def markdown() -> str:
    lines = ["| id | area | bad input | outcome |", "| --- | --- | --- | --- |"]
    for c in CASES:
        lines.append(f"| `{c.id}` | {c.area} | {c.what} | reported: \"{c.expect}\" |")
    bounded = [c for c in CASES if c.bound]
    if bounded:
        lines += ["", "Measured bounds of the hostile-input cases (wall time and peak traced memory of the case, "
                  "checked by test_reliability.py):", "", "| id | time bound | memory bound |", "| --- | --- | --- |"]
        lines += [f"| `{c.id}` | {c.bound[0]:g} s | {c.bound[1]:g} MiB |" for c in bounded]
    return "\n".join(lines)


if __name__ == "__main__":
    print(markdown())
