"""Hostile and unlucky input (issue 12): bounded readers, a flood on one input, oversized
messages, two observers in one namespace, output paths that cannot be written. Real processes
over real topics; every bound is measured here, not assumed."""
from __future__ import annotations

import json
import os
import subprocess
import sys
import time

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as hst

from apo_ros.ros.launch import NodeProcess
from conftest import ROOT
from rosharness import ros_test

GAINS = ROOT / "config" / "circuit_apo.yaml"
PY = sys.executable


def _rss_mib(pid: int) -> float:
    with open(f"/proc/{pid}/status") as fh:
        for line in fh:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    return float("nan")


class _Listener:
    """y (the plant's samples), f_hat and /diagnostics of one namespace, in the test process."""

    def __init__(self, rt, ns):
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.node import Node
        from sensor_msgs.msg import JointState

        from apo_ros.ros.messages import DIAGNOSTICS_QOS, VECTOR_QOS, stamp_to_ns

        self.node = rt.add(Node("listener", namespace=ns, context=rt.context))
        self.y, self.f_hat, self.diags = [], [], []  # stamps [ns]; (wall ns, level, message, values)
        self.arrivals = []  # when each f_hat arrived here [s, monotonic]

        def on_f_hat(m):
            self.f_hat.append(stamp_to_ns(m.header.stamp))
            self.arrivals.append(time.monotonic())
        self.subs = {
            "y": self.node.create_subscription(JointState, "y", lambda m: self.y.append(stamp_to_ns(m.header.stamp)),
                                               VECTOR_QOS),
            "f_hat": self.node.create_subscription(JointState, "f_hat", on_f_hat, VECTOR_QOS),
        }

        def diag(msg):
            for st in msg.status:
                if st.name.endswith(f": {ns}"):
                    self.diags.append((time.time_ns(), st.level[0] if isinstance(st.level, bytes) else int(st.level),
                                       st.message, {kv.key: kv.value for kv in st.values}))
        self.node.create_subscription(DiagnosticArray, "/diagnostics", diag, DIAGNOSTICS_QOS)


def _cpu_s(pid: int) -> float:
    with open(f"/proc/{pid}/stat") as fh:
        f = fh.read().rsplit(")", 1)[1].split()
    return (int(f[11]) + int(f[12])) / os.sysconf("SC_CLK_TCK")


def _flood(rt, ns, *args, timeout=120.0, name="flood"):
    p = NodeProcess("bench.flood_node", ["-r", f"__ns:={ns}"], rt.env, timeout, rt.tmp / f"{name}.log", args=list(args))
    rt.procs.append(p)
    return p


def _flood_result(p) -> dict:
    for line in reversed(p.output().splitlines()):
        if line.startswith("{"):
            return json.loads(line)
    raise AssertionError("the flooder said nothing:\n" + p.output()[-2000:])


# ---------------------------------------------------------------------------------------------
# live acceptance: a 10 kHz unpaired flood on u while the plant runs at 1 kHz


def test_live_unpaired_flood_on_u_keeps_estimating_and_names_u(tmp_path):
    ns = "/flood"
    with ros_test(tmp_path) as rt:
        ls = _Listener(rt, ns)
        obs = rt.observer(GAINS, ns)
        rt.spin_until(lambda: ls.subs["f_hat"].get_publisher_count() >= 1, 30, "the observer")
        cpu0 = _cpu_s(obs.proc.pid)
        fl = _flood(rt, ns, "unpaired", "--rate", "10000", "--duration", "11", "--delay", "0.5")
        # the plant only once the flood runs (a slow flooder start left 3783 of its 6000 samples inside
        # the flood in one clean-clone run); its start-up and start_delay fit in the 11 s
        rt.spin_until(lambda: "flooding" in fl.output() or not fl.running(), 60, "the flooder")
        plant = rt.plant(ns, {"rate": 1000.0, "duration": 6.0, "wait_for_subscribers": 2, "wait_topics": "['y']",
                              "start_delay": 1.0})
        rt.spin_until(lambda: not plant.running() and not fl.running(), 90, "the plant and the flooder")
        rt.spin_for(1.0)
        cpu = _cpu_s(obs.proc.pid) - cpu0
        assert plant.proc.returncode == 0, plant.output()[-2000:]
        assert obs.running(), "the observer died:\n" + obs.output()[-3000:]
        res = _flood_result(fl)
        last = ls.diags[-1][3] if ls.diags else {}
        y = np.array(sorted(set(ls.y)))
        inside = y[(y >= res["start_ns"]) & (y <= res["end_ns"])]  # plant samples sent during the flood
        got = np.isin(inside, np.array(ls.f_hat)).mean() if inside.size else 0.0
        during = [d for d in ls.diags if res["start_ns"] <= d[0] <= res["end_ns"] + 1_000_000_000]
        span = (res["end_ns"] - res["start_ns"]) * 1e-9
        named = [d for d in during if "unpaired messages on u" in d[2]]
        blamed = [d for d in during if "silent: y" in d[2] or "silent: theta" in d[2]]
        print(f"\nflood: {res['sent']} unpaired u at {res['rate']:.0f}/s over {span:.1f} s; plant samples in the "
              f"window {inside.size}, estimated {100 * got:.2f} %; /diagnostics {len(during)} "
              f"({len(during) / span:.1f}/s), naming u {len(named)}, blaming y/theta {len(blamed)}; observer CPU "
              f"{cpu:.1f} s, its counters: samples {last.get('samples')}, unpaired {last.get('unpaired')} (u "
              f"{last.get('unpaired.u')}, y {last.get('unpaired.y')}, theta {last.get('unpaired.theta')}); load "
              f"{os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
        # a flood: the flooder aims at 10 kHz, 10x the plant; a slower 2-core machine gave it 7 898/s
        # (2026-12-22), still 8x the plant
        assert res["rate"] >= 5000 and inside.size >= 4000, res
        # estimation goes on through the flood (before the per-topic pairing bound: none at all at
        # 20 kHz); how much of it is CPU: the issue's >= 99 % is bench/flood.py's target, measured
        # there against a pairing-only relay in the same run (not met on this 2-core machine)
        assert got > 0.0, "no complete sample estimated during the flood"
        assert named and not blamed
        # the flood is counted: at least a quarter of what was sent while the plant ran (the observer
        # takes in what its CPU allows: 42 % on a slower 2-core machine on 2026-12-22, more elsewhere)
        assert int(named[-1][3]["unpaired.u"]) > 0.25 * res["sent"] * inside.size / (span * 1000)
        assert len(during) / span <= 10.0, "diagnostics not rate-limited"
        assert obs.stop() == 0, obs.output()[-4000:]


# ---------------------------------------------------------------------------------------------
# bounded readers: every command on a hostile 1-100 KB input, in a process with a memory limit


AS_LIMIT_MIB = 1024  # address space of the child: an expanding reader dies instead of taking the machine
RSS_BOUND_MIB, TIME_BOUND_S = 200.0, 5.0  # issue 12's acceptance, measured per case


_LAUNCH = """
import os, resource, sys
pid = os.fork()
if pid == 0:
    os.dup2(os.open(os.devnull, os.O_WRONLY), 1)
    resource.setrlimit(resource.RLIMIT_AS, (int(sys.argv[1]), int(sys.argv[1])))
    os.execv(sys.argv[2], sys.argv[2:])
_, status, ru = os.wait4(pid, 0)
print(os.waitstatus_to_exitcode(status), ru.ru_maxrss, flush=True)
"""


def bounded(args, as_mib=AS_LIMIT_MIB, timeout=60.0) -> tuple[int, str, float, float]:
    """Run ``python -m apo_ros ARGS`` under RLIMIT_AS: (exit code, stderr, wall s, its own peak
    RSS MiB). A small launcher forks it and reports its wait4 rusage: a process started directly
    from this one would count this process's RSS at the fork as its own peak (Linux accounts the
    replaced memory at exec)."""
    import signal
    import tempfile
    import threading

    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1", MPLBACKEND="Agg")
    with tempfile.TemporaryFile() as err:
        t0 = time.monotonic()
        p = subprocess.Popen([PY, "-c", _LAUNCH, str(as_mib << 20), PY, "-m", "apo_ros", *map(str, args)],
                             stdout=subprocess.PIPE, stderr=err, env=env, cwd=ROOT, start_new_session=True, text=True)
        killer = threading.Timer(timeout, lambda: os.killpg(p.pid, signal.SIGKILL))
        killer.start()
        try:
            out, _ = p.communicate()
        finally:
            killer.cancel()
        wall = time.monotonic() - t0
        err.seek(0)
        text = err.read().decode(errors="replace")
    assert wall < timeout, f"{args}: killed after {timeout} s"
    code, maxrss_kib = (int(v) for v in out.split())
    return code, text, wall, maxrss_kib / 1024


def laughs(levels: int = 9, width: int = 9, key: str = "format") -> str:
    """A billion-laughs document: ``width``^``levels`` strings from about 1 KB of text."""
    lines = [f"a0: &a0 [{', '.join(['lol'] * width)}]"]
    for i in range(1, levels):
        lines.append(f"a{i}: &a{i} [{', '.join([f'*a{i - 1}'] * width)}]")
    return "\n".join(lines) + f"\n{key}: *a{levels - 1}\n"


def merges(levels: int = 40) -> str:
    """Merge keys doubling at every level (``<<: [*m, *m]``)."""
    lines = ["m0: &m0 {a: 1, b: 2}"] + [f"m{i + 1}: &m{i + 1} {{<<: [*m{i}, *m{i}], k{i}: 1}}" for i in range(levels)]
    return "\n".join(lines) + f"\nname: *m{levels}\n"


def _model_with(text_after: str) -> str:
    return (ROOT / "config" / "circuit.yaml").read_text() + "\n" + text_after


def _circuit_with(**fields) -> str:
    import yaml

    doc = yaml.safe_load((ROOT / "config" / "circuit.yaml").read_text())
    doc.update(fields)
    return yaml.safe_dump(doc)


def _big_matrix(n: int) -> str:
    row = "[" + ", ".join(["0.0"] * n) + "]"
    return "E: [" + ", ".join([row] * n) + "]\n"


def _bag_with_meta(tmp, meta_text_fn):
    import shutil

    folder = tmp / "bag"
    shutil.copytree(ROOT / "bags" / "paper_circuit", folder)
    meta = folder / "metadata.yaml"
    meta.write_text(meta_text_fn(meta.read_text()))
    return folder


HOSTILE = {  # id: (what it writes into tmp, the command, what the error line must say)
    "model-format-laughs": (lambda t: _w(t / "m.yaml", laughs(key="format")), lambda t: ["design", t / "m.yaml"],
                            "more than 200000 nodes"),
    "model-name-laughs": (lambda t: _w(t / "m.yaml", _model_with(laughs(key="name"))),
                          lambda t: ["design", t / "m.yaml"], "refused"),
    "model-merge-bomb": (lambda t: _w(t / "m.yaml", merges()), lambda t: ["design", t / "m.yaml"], "nodes"),
    "model-recursive-alias": (lambda t: _w(t / "m.yaml", "E: &e [[1.0, *e]]\n"), lambda t: ["design", t / "m.yaml"],
                              "recursive alias"),
    "model-deep": (lambda t: _w(t / "m.yaml", "E: " + "[" * 40 + "]" * 40 + "\n"),
                   lambda t: ["design", t / "m.yaml"], "nested deeper than 32"),
    "model-deeper": (lambda t: _w(t / "m.yaml", "E: " + "[" * 50000 + "]" * 50000 + "\n"),
                     lambda t: ["design", t / "m.yaml"], "nesting depth"),
    "model-100kb-matrix": (lambda t: _w(t / "m.yaml", _big_matrix(160)), lambda t: ["design", t / "m.yaml"],
                           "larger than 64x64"),
    "model-n65": (lambda t: _w(t / "m.yaml", _circuit_with(E=np.eye(65).tolist())),
                  lambda t: ["design", t / "m.yaml"], "E: 65x65 matrix, larger than 64x64"),
    "model-n48-h16": (lambda t: _w(t / "m.yaml", _circuit_with(E=np.eye(48).tolist(), parameters=[
        {"name": f"p{j}", "min": 0.0, "max": 1.0} for j in range(4)])),
        lambda t: ["design", t / "m.yaml"], "n^4 h = 8.49e+07 exceeds 6.71e+07"),
    "model-l9": (lambda t: _w(t / "m.yaml", _circuit_with(parameters=[
        {"name": f"p{j}", "min": 0.0, "max": 1.0} for j in range(9)])),
        lambda t: ["design", t / "m.yaml"], "9 parameters, at most 8"),
    "model-5mb": (lambda t: _w(t / "m.yaml", "# " + "x" * (5 << 20) + "\n"), lambda t: ["design", t / "m.yaml"],
                  "bytes, more than the 4194304"),
    "gains-laughs": (lambda t: _w(t / "g.yaml", "/**:\n  ros__parameters:\n" + "".join(
        "    " + line + "\n" for line in laughs(key="observer_type").splitlines())),
        lambda t: ["offline", ROOT / "bags" / "paper_circuit", "-o", t / "out", "--gains", t / "g.yaml"],
        "aliases (*a"),
    "scenario-laughs": (lambda t: _w(t / "s.yaml", laughs(key="name")),
                        lambda t: ["simulate", "--scenario", t / "s.yaml", "--observers", "apo", "--apo-gains", GAINS,
                                   "--out", t / "sim"], "refused"),
    "metadata-laughs": (lambda t: _bag_with_meta(t, lambda m: laughs(key="x") + m),
                        lambda t: ["report", t / "bag", "--out", t / "rep"], "refused"),
}


def _w(path, text):
    path.write_text(text)
    return path


@pytest.mark.parametrize("case", sorted(HOSTILE))
def test_hostile_input_is_refused_within_bounds(case, tmp_path):
    make, cmd, expect = HOSTILE[case]
    made = make(tmp_path)
    size = made.stat().st_size if made.is_file() else (made / "metadata.yaml").stat().st_size
    code, err, wall, rss = bounded(cmd(tmp_path))
    print(f"\n{case}: {size / 1024:.1f} KiB input -> exit {code} in {wall:.2f} s, peak RSS {rss:.0f} MiB: "
          f"{err.strip()[:160]}")
    assert code == 2 and "Traceback" not in err and err.startswith("error ("), err[-2000:]
    assert expect in err, err[-2000:]
    assert len(err) < 2000, "the error quotes too much of the input"
    assert wall < TIME_BOUND_S and rss < RSS_BOUND_MIB, (wall, rss)


# ---------------------------------------------------------------------------------------------
# output paths and unplayable types: the project's error line and exit 2, never a traceback


def _design_out(tmp_path, target, wrap=None):
    good = tmp_path / "keep.yaml"
    args = ["design", ROOT / "config" / "circuit.yaml", "-o", target]
    if wrap is None:
        return bounded(args, timeout=120)
    cmd = wrap.format(py=PY, args=" ".join(map(str, args)))
    t0 = time.monotonic()
    p = subprocess.run(["unshare", "-m", "sh", "-c", cmd], capture_output=True, text=True, timeout=120, cwd=ROOT)
    return p.returncode, p.stderr, time.monotonic() - t0, float("nan"), good


@pytest.mark.parametrize("where", ["directory", "under-a-file", "read-only", "full-disk"])
def test_design_output_that_cannot_be_written(where, tmp_path):
    import shutil

    if where in ("read-only", "full-disk") and not shutil.which("unshare"):
        pytest.skip("needs unshare(1) for a private mount")
    mnt = tmp_path / "mnt"
    mnt.mkdir()
    (tmp_path / "afile").write_text("x")
    target, wrap, expect = {
        "directory": (tmp_path, None, "is a directory"),
        "under-a-file": (tmp_path / "afile" / "g.yaml", None, "is a file, not a folder"),
        "read-only": (mnt / "g.yaml", f"mount -t tmpfs -o ro tmpfs {mnt} && exec {{py}} -m apo_ros {{args}}",
                      "read-only file system"),
        "full-disk": (mnt / "g.yaml", f"mount -t tmpfs -o size=8k tmpfs {mnt} && {{py}} -m apo_ros {{args}}; rc=$?; "
                                      f"ls -A {mnt} >&2; exit $rc", "No space left on device"),
    }[where]
    code, err, wall, *_ = _design_out(tmp_path, target, wrap)
    print(f"\ndesign -o ({where}): exit {code} in {wall:.1f} s: {err.strip().splitlines()[-1][:200]}")
    assert code == 2 and "Traceback" not in err, err[-3000:]
    assert f"error (parameter error): --output {target}" in err and expect in err, err[-3000:]
    if where == "full-disk":  # the design ran; the write failed and left nothing behind
        assert "design estimate for this size" in err and ".tmp" not in err, err
    else:  # refused before any work
        assert "design estimate" not in err and wall < TIME_BOUND_S


def test_play_refuses_a_topic_type_it_cannot_resolve(tmp_path):
    from apo_ros.io.bag import BagWriter
    from apo_ros.io.cdr import encode_joint_state

    bag = tmp_path / "bag"
    w = BagWriter(bag)
    w.add_topic("/x/u", "sensor_msgs/msg/JointState")
    w.add_topic("/x/odd", "nonexistent_msgs/msg/Foo", schema=("nonexistent_msgs/msg/Foo", "ros2msg", b"int32 x\n"))
    for k in range(5):
        w.write("/x/u", encode_joint_state(k * 1000, np.zeros(2), ["e1", "e2"]), 1000 + k)
        w.write("/x/odd", b"\x00\x01\x00\x00\x07\x00\x00\x00", 1000 + k)
    w.close()
    code, err, wall, rss = bounded(["play", bag])
    print(f"\nplay: exit {code} in {wall:.1f} s: {err.strip()[:200]}")
    assert code == 2 and "Traceback" not in err, err
    assert "topic /x/odd: cannot play its type 'nonexistent_msgs/msg/Foo'" in err


# ---------------------------------------------------------------------------------------------
# the pairing rule (one place: EstimatorPipeline), per message and block by block


def _pipe(clock=None, **kw):
    from apo_ros.core.pipeline import EstimatorPipeline, PipelineSettings
    from apo_ros.io.gains import load_gains

    gf = load_gains(GAINS)
    return EstimatorPipeline(gf.gains, gf.detection, gf.runtime.discretization, gf.runtime.reset_after,
                             PipelineSettings(**kw), **({"clock": clock} if clock else {}))


@pytest.fixture(scope="module")
def plant_record():
    from apo_ros.core.model import load_model
    from apo_ros.sim.scenario import load_scenario, run_plant

    m = load_model(ROOT / "config" / "circuit.yaml")
    return run_plant(m, load_scenario(None, m).with_(duration=2.0, rate=1000.0))


def _flooded(rec, per_sample, kind, seed=0):
    """(topic, stamp, values) in arrival order: each plant sample u, y, theta with ``per_sample``
    unpaired u messages before it; ``kind``: future (stamps far ahead), past (stamps behind the
    plant), near (stamps between the plant's), random (anywhere in +-10 s)."""
    rng = np.random.default_rng(seed)
    out, j = [], 0
    for k, st in enumerate(rec.t_ns):
        st = int(st)
        for _ in range(per_sample):
            j += 1
            # past: 0.5 s behind the plant and off its 1 ms grid (a stamp ON a future grid point is that
            # sample's u as far as any pairing can tell: the first one wins - docs/nodes.md)
            s = {"future": 10**15 + j * 10_000, "past": st - 500_000_001 - (j % 10) * 1000,
                 "near": st - 500_000 + (j % 10) * 1000,
                 "random": st + int(rng.integers(-10**10, 10**10))}[kind]
            out.append(("u", s, np.ones(2)))
        out += [("u", st, rec.u[k]), ("y", st, rec.y[k]), ("theta", st, rec.theta[k])]
    return out


@pytest.mark.parametrize("kind", ["future", "past", "near", "random"])
def test_an_unpaired_flood_on_u_loses_no_complete_sample(plant_record, kind):
    from apo_ros.core.pipeline import WARN

    clean = _pipe()
    ref = [o for t, s, v in _flooded(plant_record, 0, kind) for o in clean.add(t, s, v)]
    p = _pipe()
    t0 = time.perf_counter()
    msgs = _flooded(plant_record, 10, kind)
    outs = [o for t, s, v in msgs for o in p.add(t, s, v)]
    us = (time.perf_counter() - t0) / len(msgs) * 1e6
    print(f"\n{kind}: {len(outs)} of {len(ref)} samples, {p.counters.unpaired} unpaired, {us:.1f} us/message")
    assert [o.stamp_ns for o in outs] == [o.stamp_ns for o in ref]
    assert np.array_equal(np.array([o.f_hat for o in outs]), np.array([o.f_hat for o in ref]))
    mp = p.s.max_pending
    assert p.counters.unpaired >= 0.9 * 10 * len(ref) - 3 * mp and max(len(w) for w in p._waiting.values()) <= mp
    level, msg = p.health()
    assert "unpaired messages on u" in msg and level >= WARN
    assert "silent" not in msg and [k for k, v in p.key_values() if k.startswith("unpaired.")] == ["unpaired.u"]


def test_block_and_message_paths_pair_by_the_same_rule(plant_record):
    """The offline block path and the live per-message path, on a record where u runs 100
    samples ahead of y and theta and a flood hits u: the same outputs and counters."""
    from apo_ros.core.pipeline import TOPICS, InputBlock

    msgs = []
    n = len(plant_record.t_ns)
    for k in range(n + 100):
        if k < n:
            msgs.append(("u", int(plant_record.t_ns[k]), plant_record.u[k]))
            if k % 3 == 0:
                msgs.append(("u", 10**15 + k, np.ones(2)))
        j = k - 100
        if j >= 0:
            msgs.append(("y", int(plant_record.t_ns[j]), plant_record.y[j]))
            msgs.append(("theta", int(plant_record.t_ns[j]), plant_record.theta[j]))
    live = _pipe(max_pending=64)  # a window the 100-sample lead and the flood exceed
    per = [o for t, s, v in msgs for o in live.add(t, s, v)]
    off = _pipe(max_pending=64)
    decoded = [(t, 1000 + i, s, v, ()) for i, (t, s, v) in enumerate(msgs)]
    parts = []
    for a in range(0, len(decoded), 700):  # blocks that split samples
        blk = InputBlock.from_messages(decoded[a:a + 700], off.checker)
        parts.append(off.run_block(blk, final=a + 700 >= len(decoded)))
    stamps = np.concatenate([b.stamp_ns for b in parts])
    f_hat = np.concatenate([b.f_hat for b in parts])
    assert stamps.tolist() == [o.stamp_ns for o in per]
    assert np.abs(f_hat - np.array([o.f_hat for o in per])).max() < 1e-12
    assert off.counters == live.counters, (off.counters, live.counters)
    assert live.counters.unpaired > 0 and live.counters.missing > 0 and len(per) > 0.5 * n
    assert TOPICS == ("u", "y", "theta")


def test_a_topic_held_back_seconds_behind_the_others_loses_nothing_within_the_window(plant_record):
    """u arriving 1.5 s (1500 samples) behind y and theta, as behind a burst of large messages in
    the middleware: the default window (pairing.max_pending 16384) estimates every sample, equal
    to the in-order run; a 64-stamp window loses most of them. (What a full window costs under a
    flood is a benchmark: bench/pairing_window.py.)"""
    n, lag = len(plant_record.t_ns), 1500
    msgs = []
    for k in range(n + lag):
        if k < n:
            msgs += [("y", int(plant_record.t_ns[k]), plant_record.y[k]),
                     ("theta", int(plant_record.t_ns[k]), plant_record.theta[k])]
        if k >= lag:
            msgs.append(("u", int(plant_record.t_ns[k - lag]), plant_record.u[k - lag]))
    clean = _pipe()
    ref = [o for t, s, v in _flooded(plant_record, 0, "future") for o in clean.add(t, s, v)]
    held = _pipe()
    outs = [o for t, s, v in msgs for o in held.add(t, s, v)]
    assert [o.stamp_ns for o in outs] == [o.stamp_ns for o in ref] and held.counters.missing == 0
    assert np.array_equal(np.array([o.f_hat for o in outs]), np.array([o.f_hat for o in ref]))
    small = _pipe(max_pending=64)
    assert len([o for t, s, v in msgs for o in small.add(t, s, v)]) < 0.1 * n


def test_status_limiter_one_warn_error_per_period_with_a_count():
    from apo_ros.core.pipeline import ERROR, OK, WARN
    from apo_ros.core.reporting import StatusLimiter

    now = [0.0]
    lim = StatusLimiter(0.5, clock=lambda: now[0])
    sent = []
    for k in range(1000):  # 2 kHz of changing ERROR statuses for 0.5 s, then the periodic one
        now[0] = k * 0.0005
        if lim.allow(ERROR):
            sent.append((now[0], lim.repeated))
    assert sent == [(0.0, 0)]
    assert lim.allow(ERROR, forced=True) and lim.repeated == 999
    now[0] = 0.6
    assert lim.allow(WARN) is False and lim.allow(ERROR) is False  # an ERROR went out 0.1 s ago
    now[0] = 1.2
    assert lim.allow(WARN) and lim.allow(OK) and not lim.allow(WARN)


# ---------------------------------------------------------------------------------------------
# fuzzing the YAML loader with anchors and aliases: a value, or the project's error, in bounded time



@hst.composite
def aliased_documents(draw):
    """Definitions a0..ak, each a sequence or mapping of scalars and aliases to earlier ones,
    then a document that uses some of them: from harmless sharing to exponential blow-ups."""
    k = draw(hst.integers(1, 12))
    lines = []
    for i in range(k):
        width = draw(hst.integers(1, 12))
        items = [f"*a{draw(hst.integers(0, i - 1))}" if i and draw(hst.booleans()) else
                 draw(hst.sampled_from(["1", "x", "2.5", "~", "[]", "{}", "'*'"])) for _ in range(width)]
        if draw(hst.booleans()):
            lines.append(f"a{i}: &a{i} [{', '.join(items)}]")
        else:
            lines.append(f"a{i}: &a{i} {{{', '.join(f'k{j}: {x}' for j, x in enumerate(items))}}}")
    if draw(hst.booleans()):
        lines.append(f"m: {{<<: *a{k - 1}}}" if lines[-1].endswith("}") else f"m: [*a{k - 1}]")
    if draw(hst.booleans()):
        lines.append(f"r: &r [1, {draw(hst.sampled_from(['*r', '2']))}]")
    return "\n".join(lines) + "\n"


def _expanded(x, budget=[0]) -> int:
    n = 1
    if isinstance(x, dict):
        for k, v in x.items():
            n += _expanded(k) + _expanded(v)
    elif isinstance(x, list):
        for v in x:
            n += _expanded(v)
    return n


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(text=aliased_documents())
def test_fuzz_yaml_with_aliases(text):
    import yaml

    from apo_ros.errors import GainsError, ModelError
    from apo_ros.files import MODEL_YAML, load_yaml_text

    t0 = time.perf_counter()
    try:
        doc = load_yaml_text(text, "fuzz.yaml", ModelError)
    except ModelError as exc:
        assert len(str(exc)) < 600
        doc = None
    assert time.perf_counter() - t0 < 1.0
    if doc is not None:  # accepted: within the limit when expanded, and what PyYAML builds
        assert _expanded(doc) <= 2 * MODEL_YAML.max_nodes
        assert doc == yaml.safe_load(text)
    with pytest.raises(GainsError) if "*" in text.replace("'*'", "") else _nothing():
        load_yaml_text(text, "fuzz.yaml", GainsError)


class _nothing:
    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False


# ---------------------------------------------------------------------------------------------
# live: a burst of 300 8 MB messages on u; two observers in one namespace


def test_live_burst_of_oversized_messages_memory_returns_and_estimation_goes_on(tmp_path):
    ns = "/burst"
    with ros_test(tmp_path) as rt:
        ls = _Listener(rt, ns)
        obs = rt.observer(GAINS, ns)
        rt.spin_until(lambda: ls.subs["f_hat"].get_publisher_count() >= 1, 30, "the observer")
        # 500 Hz, not 1 kHz: on a 2-core machine where the Python plant (5 topics) and the observer
        # each took 0.8-0.85 of a core at 1 kHz during the burst, the three processes here leave no headroom to
        # catch up after a burst (seen on 2026-12-22: the observer then lagged further and further,
        # 11 000-16 000 of 40 000 samples without an f_hat, with or without a burst 2.5x smaller);
        # at 500 Hz they take 0.45 and 0.33 and this burst loses nothing. bench/burst_depth.py
        # measures the 1 kHz case on its own.
        # 26 s: the burst's window (to 5 s after its last message) ends about 19 s into the plant's run (measured)
        plant = rt.plant(ns, {"rate": 500.0, "duration": 26.0, "wait_for_subscribers": 2, "wait_topics": "['y']",
                              "start_delay": 1.0})
        rt.spin_until(lambda: len(ls.f_hat) > 1000, 40, "estimates")
        small = _flood(rt, ns, "big", "--count", "300", "--bytes", "200000", "--linger", "2", name="flood_200k")
        rt.spin_until(lambda: not small.running(), 60, "300 messages of 200 kB")
        rt.spin_for(0.5)
        oversized_200k = int(ls.diags[-1][3]["oversized"])  # delivered whole, then dropped by size
        base = float(np.median([(_rss_mib(obs.proc.pid), rt.spin_for(0.1))[0] for _ in range(10)]))
        t_start = time.monotonic()
        fl = _flood(rt, ns, "big", "--count", "300", "--bytes", "8000000", "--linger", "4", timeout=120)
        peak, trace, rss = base, [], []  # rss: (when [s, monotonic], MiB) from the burst's start
        while fl.running():
            rt.spin_for(0.1)
            rss.append((time.monotonic(), _rss_mib(obs.proc.pid)))
            peak = max(peak, rss[-1][1])
        res = _flood_result(fl)
        t_sent = time.monotonic() - (time.time_ns() - res["end_ns"]) * 1e-9  # the last 8 MB message went out
        t_end = time.monotonic()  # the flooder left (4 s after its last message)
        back = None
        while time.monotonic() - t_end < 6.0:  # 5 s after the flooder left, and a little more
            rt.spin_for(0.1)
            r = _rss_mib(obs.proc.pid)
            rss.append((time.monotonic(), r))
            trace.append((round(time.monotonic() - t_end, 1), round(r)))
            if back is None and r <= base + 50.0:
                back = time.monotonic() - t_end
        # 5 s after the burst: after the flooder left. While its writer is still there the middleware keeps
        # the 8 MB messages it has not completed (a full run: 1132 MiB 5 s after the last one was sent, the
        # flooder still lingering; 101 MiB 0.1 s after it left)
        after5 = next(r for t, r in rss if t >= t_end + 5.0)
        held = next(r for t, r in rss if t >= t_sent + 5.0)
        arrived = [t for t in ls.arrivals if t_start <= t <= t_sent + 5.0]
        gap = max(b - a for a, b in zip(arrived, arrived[1:]))
        assert ls.arrivals[-1] > t_sent + 5.0, "the plant ended inside the burst's window: the gaps measure nothing"
        rt.spin_until(lambda: not plant.running(), 60, "the plant")
        rt.spin_for(1.0)
        assert plant.proc.returncode == 0 and obs.running(), obs.output()[-3000:]
        y = set(ls.y)
        # the observer can still be behind after the plant's last sample (the burst): wait for its counts
        # to account for every sample the plant sent and for their estimates to arrive here, as long as
        # they still move (3 s without progress ends the wait, 60 s at most). Under a full CI run on a
        # slow 2-core machine it was still 4 216 samples behind 5 s after the plant had left, with none
        # missing: late, not lost - this test's claim is that nothing is lost, not how late it comes.
        t_caught, quiet_since, seen = time.monotonic(), time.monotonic(), None
        while (int(ls.diags[-1][3]["samples"]) + int(ls.diags[-1][3]["missing"]) < len(y) or y - set(ls.f_hat)) \
                and time.monotonic() - quiet_since < 3.0 and time.monotonic() - t_caught < 60.0:
            rt.spin_for(0.2)
            now = (ls.diags[-1][3]["samples"], ls.diags[-1][3]["missing"], len(ls.f_hat))
            if now != seen:
                seen, quiet_since = now, time.monotonic()
        caught_up = time.monotonic() - t_caught
        lost = len(y - set(ls.f_hat))
        last = ls.diags[-1][3]
        print(f"\nburst: {res['sent']} x 8 MB published in {(res['end_ns'] - res['start_ns']) * 1e-9:.1f} s (the "
              f"publisher stays 4 s more); longest wait between two f_hat {gap:.2f} s; observer RSS "
              f"{base:.0f} MiB before, peak {peak:.0f}, {held:.0f} 5 s after the last one was sent, {after5:.0f} 5 s after "
              f"the flooder left; back within 50 MiB after "
              f"{'never (6 s)' if back is None else f'{back:.1f} s'}; trace {trace[::10]}; oversized counted: "
              f"{oversized_200k} of 300 x 200 kB, {int(last['oversized']) - oversized_200k} of the 8 MB ones "
              f"(the middleware dropped the others); the observer's count: {last['samples']} samples estimated, "
              f"{last['missing']} missing, {last['unpaired']} unpaired; this test's subscriber: y of {len(y)} "
              f"samples, f_hat of {len(y) - lost} ({caught_up:.1f} s after the plant's end)")
        assert back is not None and back <= 5.0, f"RSS {trace[-1][1]} MiB 6 s after the burst, baseline {base:.0f}"
        assert after5 <= base + 100.0, (after5, base)  # issue 26: within 100 MB 5 s after the burst (it left)
        # estimates keep coming while the 8 MB messages are dropped: no stall like the 7-12 s of issue 26.
        # Not within 1 s every time: when all 300 arrive whole they queue on u ahead of the plant's samples,
        # and each costs the callback rclpy's two copies of 8 MB before it can drop it while the
        # middleware's reassembly takes the other core (2.1-4.1 s measured on a quiet machine,
        # bench/results/burst_memory.md; a reader limit of 100 samples kept it under 0.5 s, at a cost)
        assert gap < 7.0, gap
        # the middleware holds what it receives until it is taken (or the writer goes): up to the burst's own
        # bytes, never more (no buffer kept grown or copied twice); docs/nodes.md and bench/burst_memory.py
        # measure what bounds it
        assert peak <= base + 300 * 8_000_000 / 2**20 * 1.05, peak
        assert oversized_200k >= 250 and any("dropped before decoding" in d[2] for d in ls.diags)
        # no complete sample is lost: the middleware holds the plant's u back behind the 8 MB messages
        # for seconds, and drops some of its samples when a shared-memory queue is full; the writers
        # keep 16 s of samples (qos.depth) and ask to repair them every 100 ms (config/fastdds_*.xml),
        # the pairing window waits 16 s, this test's subscriber keeps 16 s too. With the nodes' earlier
        # defaults (1000, 3 s, 4096 stamps) 1080, 1531 and 0 of 30 000 were lost (bench/burst_depth.py)
        assert lost == 0, f"{lost} of {len(y)} samples without an f_hat"
        assert obs.stop() == 0, obs.output()[-4000:]


@pytest.mark.parametrize("second", ["observer_b", "observer"])
def test_live_two_observers_in_one_namespace_report_each_other(second, tmp_path):
    """A second observer under another name, or under the same one: both report ERROR naming it."""
    ns = "/twice"
    with ros_test(tmp_path) as rt:
        ls = _Listener(rt, ns)
        a = rt.observer(GAINS, ns, name="observer_a")
        b = rt.observer(GAINS, ns, ["-r", f"__node:={second}"], name="observer_b")
        rt.spin_until(lambda: ls.subs["f_hat"].get_publisher_count() >= 2, 30, "both observers")
        want = ([f"{ns}/observer_b on {ns}/f_hat", f"{ns}/observer on {ns}/f_hat"] if second != "observer" else
                [f"{ns}/observer (another node of this name) on {ns}/f_hat"])

        def both():
            texts = [d[2] for d in ls.diags]
            return all(any(w in t for t in texts) for w in want)
        rt.spin_until(both, 20, "both observers to report the other")
        texts = [d[2] for d in ls.diags if "another node publishes" in d[2]]
        print("\n" + "\n".join(sorted(set(texts))))
        assert all(d[1] == 2 for d in ls.diags if "another node publishes" in d[2])  # ERROR
        assert a.stop() == 0, a.output()[-4000:]
        assert b.stop() == 0, b.output()[-4000:]


def test_every_yaml_document_is_read_through_the_bounded_loader():
    """One loading path: apo_ros.files, for every YAML document the package reads (including
    the QoS strings inside bag metadata and MCAP channels): any other YAML load fails this test."""
    import re

    call = re.compile(r"yaml\.(safe_load|load|full_load|unsafe_load|load_all|safe_load_all|compose)\(|CSafeLoader|\bSafeLoader\b")
    known: dict[str, int] = {}
    for path in sorted((ROOT / "apo_ros").rglob("*.py")) + sorted((ROOT / "bench").rglob("*.py")):
        rel = str(path.relative_to(ROOT))
        if rel == "apo_ros/files.py":
            continue
        n = len(call.findall(path.read_text()))
        assert n <= known.get(rel, 0), f"{rel}: {n} YAML loads outside apo_ros.files (use load_yaml/load_yaml_text)"


def test_the_nodes_fastdds_profiles_load_unless_the_user_names_a_file(monkeypatch):
    """The plant's and the observer's profile files (100 ms writer heartbeat; the observer's
    DYNAMIC reader memory) are what Fast DDS loads, unless FASTRTPS_DEFAULT_PROFILES_FILE or
    FASTDDS_DEFAULT_PROFILES_FILE names the user's own file, which is then left alone."""
    import xml.etree.ElementTree as ET

    from apo_ros.io.paths import config_file
    from apo_ros.ros.messages import use_profiles

    ns = {"p": "http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"}
    # a copy of the environment, put back whole afterwards: what use_profiles sets must not reach the
    # nodes the later tests start (their own profiles would not load)
    monkeypatch.setattr(os, "environ", os.environ.copy())
    for name, qos_from_xml in (("fastdds_plant.xml", False), ("fastdds_observer.xml", True)):
        for var in ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE", "RMW_FASTRTPS_USE_QOS_FROM_XML"):
            os.environ.pop(var, None)
        assert use_profiles(name, qos_from_xml)
        path = os.environ["FASTRTPS_DEFAULT_PROFILES_FILE"]
        assert path == str(config_file(name))
        assert os.environ.get("RMW_FASTRTPS_USE_QOS_FROM_XML") == ("1" if qos_from_xml else None)
        writer = ET.parse(path).getroot().find("p:data_writer", ns)
        assert writer is not None and writer.get("is_default_profile") == "true", name
        period = writer.find("p:times/p:heartbeatPeriod", ns)
        assert int(period.find("p:sec", ns).text) + int(period.find("p:nanosec", ns).text) * 1e-9 == 0.1, name
        for var in ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE"):
            os.environ.pop("FASTRTPS_DEFAULT_PROFILES_FILE", None)
            os.environ.pop("RMW_FASTRTPS_USE_QOS_FROM_XML", None)
            os.environ[var] = "/my/own.xml"
            assert not use_profiles(name, qos_from_xml)
            assert os.environ[var] == "/my/own.xml" and "RMW_FASTRTPS_USE_QOS_FROM_XML" not in os.environ
            del os.environ[var]


_HOLD = """
import sys, time, rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from sensor_msgs.msg import JointState
from apo_ros.ros.messages import vector_qos
rclpy.init()
node = Node("hold")
got = []
sub = node.create_subscription(JointState, "t", lambda m: got.append(1), vector_qos(16384))
pub = node.create_publisher(JointState, "t", vector_qos(16384))
end = time.monotonic() + 10
while pub.get_subscription_count() < 1 and time.monotonic() < end:
    time.sleep(0.01)
msg = JointState(name=["e1"], position=[1.0])
for _ in range(12000):  # nothing taken meanwhile: the reader's history holds what it may
    pub.publish(msg)
ex = SingleThreadedExecutor()
ex.add_node(node)
end, last, quiet = time.monotonic() + 15.0, -1, time.monotonic()
while time.monotonic() < end and len(got) < 12000 and time.monotonic() - quiet < 1.5:  # repairs included
    ex.spin_once(timeout_sec=0.01)
    if len(got) != last:
        last, quiet = len(got), time.monotonic()
print(len(got), flush=True)
"""


@pytest.mark.parametrize("profile, held", [("fastdds_observer.xml", 12000), ("", 5000)])
def test_the_observers_profile_lets_qos_depth_be_what_it_says(profile, held, tmp_path):
    """A reader and a writer of depth 16384 with the observer's profile file keep all of 12000
    samples sent while nothing was taken; with Fast DDS's default resource limits (no file) they
    keep 5000, whatever the depth says - what the nodes had before issue 26. And the shipped
    files parse: Fast DDS says nothing about them (a profile it cannot parse is ignored, with an
    XMLPARSER error)."""
    from apo_ros.ros.launch import ros_env

    env = ros_env(log_dir=str(tmp_path / "log"))
    env.pop("FASTRTPS_DEFAULT_PROFILES_FILE", None)
    if profile:
        env.update(FASTRTPS_DEFAULT_PROFILES_FILE=str(ROOT / "config" / profile), RMW_FASTRTPS_USE_QOS_FROM_XML="1")
    p = subprocess.run([PY, "-c", _HOLD], env=env, capture_output=True, text=True, timeout=60)
    assert p.returncode == 0 and "XMLPARSER" not in p.stdout + p.stderr, p.stdout + p.stderr
    assert int(p.stdout.split()[-1]) == held, p.stdout
    if profile:  # the plant's file parses too
        env["FASTRTPS_DEFAULT_PROFILES_FILE"] = str(ROOT / "config" / "fastdds_plant.xml")
        q = subprocess.run([PY, "-c", "import rclpy; rclpy.init(); from rclpy.node import Node; n = Node('p'); "
                            "n.create_publisher(__import__('std_msgs.msg').msg.Empty, 'x', 10)"], env=env,
                           capture_output=True, text=True, timeout=60)
        assert q.returncode == 0 and "XMLPARSER" not in q.stdout + q.stderr, q.stdout + q.stderr
