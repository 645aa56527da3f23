"""Integration over real topics: plant and observer in separate processes, real DDS (loopback in
a private network namespace). Rates are modest or on sim time: correctness, not speed."""
import numpy as np
import pytest
import yaml
from rclpy.node import Node
from sensor_msgs.msg import JointState

from apo_ros.io.gains import load_gains
from apo_ros.core.observer import ObserverCore
from apo_ros.core.pipeline import OK, STALE, WARN
from apo_ros.ros.collector import Collector, flags_from_diagnostics
from apo_ros.ros.messages import VECTOR_QOS, to_msg
from apo_ros.sim.scenario import load_scenario, run_plant
from conftest import ROOT
from rosharness import ros_test

GAINS = ROOT / "config" / "circuit_apo.yaml"
PAPER_RATE = 200.0  # Hz; sim time at 2x: 40 s of scenario in ~20 s


def _levels_at(diags, t_ns):
    recs = sorted(diags, key=lambda d: d.stamp_ns)
    stamps = np.array([d.stamp_ns for d in recs])
    idx = np.searchsorted(stamps, t_ns, side="right") - 1
    return np.array([recs[i].level if i >= 0 else -1 for i in idx])


@pytest.fixture(scope="module")
def paper_live(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("paper_live")
    with ros_test(tmp) as rt:
        col = rt.add(Collector("/circuit", topics=("u", "y", "theta", "f", "f_hat", "fault_state"), context=rt.context))
        obs = rt.observer(GAINS, "/circuit", ["-p", "use_sim_time:=true"])
        rt.spin_until(lambda: col.matched(["f_hat"]), 30, "the observer's outputs")
        plant = rt.plant("/circuit", {"rate": PAPER_RATE, "publish_clock": "true", "realtime_factor": 2.0,
                                      "wait_for_subscribers": 2, "wait_timeout": 60.0})
        n = int(40 * PAPER_RATE)
        rt.spin_until(lambda: col.counts["f_hat"] >= n or not plant.running() and col.counts["f_hat"] >= col.counts["f"],
                      timeout=120, what="all f_hat samples")
        rt.spin_for(1.0)
        assert plant.wait(10) == 0, plant.output()
        assert obs.running(), obs.output()
        # stopped before the module's other tests run (its process limit counts from its start)
        assert obs.stop() == 0, obs.output()[-4000:]
        yield col, n


def test_live_f_hat_equals_offline_core_and_meets_tolerances(paper_live):
    col, n = paper_live
    got = col.collected(("u", "y", "theta", "f", "f_hat"))
    assert len(got.t_ns) == n, f"{len(got.t_ns)} of {n} samples made it through"
    gf = load_gains(GAINS)
    _, _, fh = ObserverCore(gf.gains, gf.runtime.discretization).run(got.t_ns, got.data["u"], got.data["y"], got.data["theta"])
    assert np.abs(fh - got.data["f_hat"]).max() <= 1e-9
    # the same tolerances as the offline core (issue 2)
    t = (got.t_ns - got.t_ns[0]) * 1e-9
    f, f_hat = got.data["f"], got.data["f_hat"]
    sel = (t >= 21.0) & (t <= 30.0)
    assert np.abs(f_hat[sel, 1] - f[sel, 1]).max() < 0.02 * 1.25
    sel = (t >= 9.0) & (t <= 15.0)
    assert np.sqrt(np.mean((f_hat[sel, 0] - f[sel, 0]) ** 2)) < 0.1 * np.sqrt(np.mean(f[sel, 0] ** 2))
    for j, end, amp in ((0, 15.0, 4.2), (1, 30.0, 1.25)):
        after = (t >= end + 1.0) & (t <= end + 5.0)
        assert np.abs(f_hat[after, j]).max() < 0.05 * amp
    quiet = (t >= 2.0) & (t < 8.0)
    assert np.abs(f_hat[quiet]).max() < 0.0125


def test_fault_state_carries_the_evaluator_per_sample(paper_live):
    """fault_state: position = eps (the filtered f_hat), velocity = thresholds, effort = flags;
    equal to an independent evaluator over the f_hat the observer published."""
    from apo_ros.core.evaluator import ResidualEvaluator

    col, n = paper_live
    got = col.collected(("f_hat", "fault_state"))
    assert len(got.t_ns) == n and col.labels["fault_state"] == ["e1", "e2"]
    det = load_gains(GAINS).detection
    flags, eps = ResidualEvaluator(det).run(got.t_ns, got.data["f_hat"])
    assert np.abs(got.data["fault_state"] - eps).max() < 1e-12
    th = np.array([col.fault_state[k][0] for k in got.t_ns])
    fl = np.array([col.fault_state[k][1] for k in got.t_ns])
    assert np.allclose(th, det.threshold) and np.array_equal(fl, flags.astype(float))
    assert fl[:, 0].any() and fl[:, 1].any()


def test_diagnostics_warn_inside_fault_windows_ok_outside(paper_live):
    col, n = paper_live
    got = col.collected(("f", "f_hat"))
    t = (got.t_ns - got.t_ns[0]) * 1e-9
    levels = _levels_at(col.diagnostics, got.t_ns)
    flags = flags_from_diagnostics(col.diagnostics, ["e1", "e2"], got.t_ns)
    for j, (a, b) in enumerate(((8.0, 15.0), (20.0, 30.0))):
        inside = (t >= a + 0.1) & (t <= b)
        assert np.all(levels[inside] == WARN)
        assert np.all(flags[inside, j]) and not np.any(flags[inside, 1 - j])
    outside = (t >= 2.0) & (t <= 39.0) & ~((t >= 8.0) & (t <= 16.0)) & ~((t >= 20.0) & (t <= 31.0))
    assert np.all(levels[outside] == OK)
    warn = [d for d in col.diagnostics if d.level == WARN]
    assert warn and "fault detected" in warn[0].message
    kv = warn[0].values
    assert {"residual_norm", "threshold.e1", "threshold.e2", "fault.e1", "fault.e2"} <= set(kv)
    # and STALE once the plant stopped
    assert col.diagnostics[-1].level == STALE


COUNTERS = {"samples", "rejected", "duplicates", "missing", "gaps", "resets", "clipped", "errors", "unpaired", "oversized",
            "diverged"}


def assert_documented_keys(statuses, channels=("e1", "e2"), thresholds=True) -> None:
    """Every /diagnostics status has the KeyValues docs/nodes.md lists as always there, and the
    others only when it says: the estimate's from the first estimate on, the thresholds with
    detection, unpaired.<topic> once that topic had unpaired stamps, the events once one happened."""
    always = {f"fault.{c}" for c in channels} | COUNTERS | {"active", "gains_file", "repeated"}
    estimate = {"residual_norm", "stamp"} | {f"f_hat.{c}" for c in channels}
    detection = {f"threshold.{c}" for c in channels}
    topics = {"unpaired.u", "unpaired.y", "unpaired.theta"}
    seen_estimate = False
    for st in statuses:
        keys = set(st.values)
        assert always <= keys <= always | estimate | detection | topics | {"last_event", "recent_events",
                                                                          "rate_warning"}, keys
        assert (detection <= keys) == thresholds and keys & estimate in (set(), estimate), keys
        seen_estimate = seen_estimate or estimate <= keys
        assert (estimate <= keys) == seen_estimate, keys  # from the first estimate on, in every status
        assert "recent_events" not in keys or "last_event" in keys
        assert not keys & topics or int(st.values["unpaired"]) > 0, st.values


def test_diagnostics_keys_are_the_documented_ones(paper_live):
    col, _ = paper_live
    assert len(col.diagnostics) > 10
    assert_documented_keys(col.diagnostics)


class Injector(Node):
    """Publishes u, y, theta of a recorded plant run, with anomalies at chosen samples."""

    def __init__(self, rec, labels, context):
        super().__init__("injector", namespace="/bad", context=context)
        self.rec, self.labels = rec, labels
        self.pubs = {t: self.create_publisher(JointState, t, VECTOR_QOS) for t in ("u", "y", "theta")}
        self.k = 0
        self.done = False

    def send(self, topic, stamp, values, labels=None):
        self.pubs[topic].publish(to_msg(int(stamp), np.asarray(values, float), self.labels[topic] if labels is None else labels))

    def tick(self):
        r, k = self.rec, self.k
        if k >= len(r.t_ns):
            self.done = True
            return
        st = r.t_ns[k]
        silent_theta = 600 <= k < 800  # theta stops for 1 s
        if k == 300:
            self.send("y", st, [np.nan, 1.0, 1.0])  # NaN: rejected, sample 300 incomplete
        elif k == 350:
            self.send("y", st, r.y[k][:2], self.labels["y"][:2])  # wrong length
        else:
            self.send("y", st, r.y[k])
        self.send("u", st, r.u[k])
        if k == 400:
            self.send("u", st, r.u[k])  # duplicate stamp
        if not silent_theta:
            self.send("theta", st, r.theta[k])
        if k == 450:  # a complete sample 0.5 s in the past: stamps went backwards
            back = int(st - 500_000_000)
            for topic in ("u", "y", "theta"):
                self.send(topic, back, getattr(r, topic)[k])
        self.k += 1


def test_bad_inputs_are_reported_and_the_estimate_recovers(circuit, tmp_path):
    sc = load_scenario(None, circuit).with_(rate=200.0, duration=28.0)
    full = run_plant(circuit, sc)
    sel = full.t >= 18.0  # from 18 s: f2 starts at 20 s, after the anomalies
    rec = type(full)(*(getattr(full, k)[sel] for k in ("t_ns", "u", "f", "d", "theta", "x", "y")))
    rec.t_ns[:] = rec.t_ns + 5_000_000_000  # stamps from 23 s
    with ros_test(tmp_path) as rt:
        col = rt.add(Collector("/bad", topics=("f_hat",), context=rt.context))
        obs = rt.observer(GAINS, "/bad")
        inj = rt.add(Injector(rec, {"u": ["e1", "e2"], "y": ["y1", "y2", "y3"], "theta": ["theta1", "theta2"]}, rt.context))
        rt.spin_until(lambda: all(p.get_subscription_count() >= 1 for p in inj.pubs.values()) and col.matched(["f_hat"]),
                      30, "the observer")
        rt.spin_for(0.5)
        inj.create_timer(1.0 / 200.0, inj.tick)
        rt.spin_until(lambda: inj.done, 120, "the injector")
        rt.spin_for(1.0)
        assert obs.running(), "the observer died:\n" + obs.output()
        # each anomaly is reported: in the status message, or among the recent events while a
        # more severe status (ERROR) holds the message
        msgs = " | ".join(f"{d.message} | {d.values.get('recent_events', '')}" for d in col.diagnostics)
        for needle in ("non-finite", "2 values, expected 3", "stamps went back", "second message with stamp",
                       "silent: theta", "incomplete"):
            assert needle in msgs, (needle, msgs[:3000])
        last = col.diagnostics[-1].values
        assert int(last["rejected"]) == 2 and int(last["duplicates"]) >= 1 and int(last["resets"]) >= 1
        assert int(last["missing"]) >= 190
        assert "last_event" in last
        assert_documented_keys(col.diagnostics)  # with events, rejections and resets
        # recovered: at the end (f2 = 1.25 active since 20 s) f_hat agrees with an undisturbed run
        got = col.collected(("f_hat",))
        gf = load_gains(GAINS)
        ref = ObserverCore(gf.gains).run(rec.t_ns, rec.u, rec.y, rec.theta)[2]
        idx = np.searchsorted(rec.t_ns, got.t_ns[-200:])
        assert np.abs(got.data["f_hat"][-200:] - ref[idx]).max() < 1e-3
        assert np.abs(got.data["f_hat"][-1] - [0.0, 1.25]).max() < 0.01
        assert obs.stop() == 0, obs.output()[-4000:]


@pytest.mark.parametrize("edit, name", [
    (lambda P: P["C"].__setitem__("data", [int(x) for x in P["C"]["data"]]), "C.data"),
    (lambda P: P["T2"].pop("data"), "T2.data"),
    (lambda P: P["N"].__setitem__("shape", [4, 4]), "N.shape"),
    (lambda P: P["S"]["data"].__setitem__(0, float("nan")), "S.data"),
    (lambda P: P.pop("observer_type"), "observer_type"),
])
def test_bad_gains_file_exits_nonzero_naming_the_parameter(tmp_path, edit, name):
    doc = yaml.safe_load(GAINS.read_text())
    edit(doc["/**"]["ros__parameters"])
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump(doc))
    with ros_test(tmp_path) as rt:
        obs = rt.observer(bad, timeout=60)
        code = obs.wait(60)
        out = obs.output()
    assert code == 2, out
    assert f"parameter '{name}'" in out, out


@pytest.mark.parametrize("node, value", [("observer", "0"), ("observer", "100001"), ("observer", "1000.0"),
                                         ("plant", "0"), ("plant", "-5")])
def test_bad_qos_depth_exits_2_naming_the_parameter(tmp_path, node, value):
    with ros_test(tmp_path) as rt:
        if node == "observer":
            p = rt.observer(GAINS, args=["-p", f"qos.depth:={value}"], timeout=60)
        else:
            p = rt.plant(params={"qos.depth": value}, timeout=60)
        code = p.wait(60)
        out = p.output()
    assert code == 2, out
    assert "parameter 'qos.depth'" in out and "Traceback" not in out, out


def test_another_qos_depth_on_both_sides_estimates_every_sample(tmp_path):
    """qos.depth 1000 (not the default, 16384) on the observer and on the plant: the nodes match
    and every sample comes out."""
    with ros_test(tmp_path) as rt:
        col = rt.add(Collector("/deep", topics=("y", "f_hat"), context=rt.context))
        rt.observer(GAINS, "/deep", args=["-p", "qos.depth:=1000"])
        rt.spin_until(lambda: col.matched(["f_hat"]), 30, "the observer")
        plant = rt.plant("/deep", {"rate": 500.0, "duration": 3.0, "wait_for_subscribers": 2, "wait_topics": "['y']",
                                     "qos.depth": 1000})
        rt.spin_until(lambda: not plant.running(), 60, "the plant")
        rt.spin_until(lambda: col.counts["f_hat"] >= 1500, 10, "every estimate")
        assert plant.proc.returncode == 0, plant.output()
    assert set(col.samples["f_hat"]) == set(col.samples["y"]) and len(col.samples["y"]) == 1500


def test_two_plants_two_observers_no_crosstalk(circuit, tmp_path):
    # different seeds, noise and lengths: crosstalk would show in the values and in the counts
    scenarios = {"/p1": dict(seed=1, duration=10.0), "/p2": dict(seed=7, noise_std=0.01, duration=8.0)}
    expected = {ns: int(200.0 * p["duration"]) for ns, p in scenarios.items()}
    with ros_test(tmp_path) as rt:
        cols = {ns: rt.add(Collector(ns, topics=("u", "y", "theta", "f_hat"), context=rt.context, name=f"col{ns[-1]}"))
                for ns in scenarios}
        for ns in scenarios:
            rt.observer(GAINS, ns, name=f"observer{ns[-1]}")
        rt.spin_until(lambda: all(c.matched(["f_hat"]) for c in cols.values()), 30, "the observers' outputs")
        plants = [rt.plant(ns, {"rate": 200.0, "wait_for_subscribers": 2, **p}, name=f"plant{ns[-1]}")
                  for ns, p in scenarios.items()]
        rt.spin_until(lambda: all(not p.running() for p in plants), 90, "both plants")
        rt.spin_for(1.0)
        assert all(p.wait(5) == 0 for p in plants)
        gf = load_gains(GAINS)
        results = {}
        for ns, col in cols.items():
            got = col.collected(("u", "y", "theta", "f_hat"))
            assert len(got.t_ns) == expected[ns], (ns, len(got.t_ns))
            fh = ObserverCore(gf.gains).run(got.t_ns, got.data["u"], got.data["y"], got.data["theta"])[2]
            assert np.abs(fh - got.data["f_hat"]).max() <= 1e-9, ns
            results[ns] = got
        # the two plants really differ (different noise and disturbance), so crosstalk would show
        k = min(expected.values())
        assert np.abs(results["/p1"].data["y"][:k] - results["/p2"].data["y"][:k]).max() > 0.01
        for ns, col in cols.items():  # each observer counted only its own plant's samples
            assert col.diagnostics[-1].values["samples"] == str(expected[ns]), ns


@pytest.mark.parametrize("executor", ["events", "single"])
@pytest.mark.parametrize("sig", [2, 15])  # SIGINT, SIGTERM
def test_clean_shutdown(tmp_path, executor, sig):
    """The EventsExecutor ignores signals while spinning; our spin_once loop must not."""
    import time

    with ros_test(tmp_path) as rt:
        obs = rt.observer(GAINS, args=["-p", f"executor:={executor}"], timeout=60)
        # 4 kHz: callbacks run most of the time, so the signal often lands inside one
        plant = rt.plant(params={"rate": 4000.0, "duration": -1.0}, timeout=60)
        end = time.monotonic() + 30
        while "observer ready" not in obs.output() or "plant 'circuit'" not in plant.output():
            assert time.monotonic() < end and obs.running() and plant.running(), obs.output() + plant.output()
            time.sleep(0.1)
        time.sleep(1.0)  # messages flowing
        for p in (obs, plant):
            t0 = time.monotonic()
            p.proc.send_signal(sig)
            assert p.wait(10) == 0, p.output()
            assert time.monotonic() - t0 < 5.0
            assert not p.killed


HANGING_NODE = """
import sys, time
from rclpy.node import Node
from apo_ros.ros.spinning import run_node, spin_events

class Hanging(Node):
    def destroy_node(self):  # stands for a call into rclpy or the middleware that never returns
        print("destroying", flush=True)
        time.sleep(60)

def make():
    node = Hanging("hanging")
    print("ready", flush=True)
    return node

sys.exit(run_node(sys.argv, make, spin_events))
"""


def test_a_shutdown_that_hangs_is_cut_after_the_grace_with_every_stack(tmp_path):
    """The node's shutdown is bounded (spinning.SHUTDOWN_GRACE): stuck after SIGINT, it prints
    every thread's stack and exits 1 well before a supervisor's SIGKILL."""
    import subprocess
    import sys
    import threading
    import time

    from apo_ros.ros.launch import ros_env
    from apo_ros.ros.spinning import SHUTDOWN_GRACE
    from rosharness import require_network_rule

    require_network_rule()
    script = tmp_path / "hanging.py"
    script.write_text(HANGING_NODE)
    proc = subprocess.Popen([sys.executable, str(script)], env=ros_env(199, str(tmp_path / "log")),
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    guard = threading.Timer(60.0, proc.kill)  # whatever happens, including before "ready"
    guard.start()
    try:
        assert proc.stdout.readline().strip() == "ready"
        t0 = time.monotonic()
        proc.send_signal(2)
        out, _ = proc.communicate(timeout=SHUTDOWN_GRACE + 10)
        took = time.monotonic() - t0
    finally:
        guard.cancel()
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 1, out
    assert SHUTDOWN_GRACE - 0.5 < took < SHUTDOWN_GRACE + 3, took
    assert "destroying" in out and "Timeout" in out and "in destroy_node" in out, out


def test_observer_killed_and_restarted_recovers_within_2_s(tmp_path):
    """SIGKILL the observer mid-run while a fault is active, start a new one: its f_hat is back
    within tolerance within 2 s of its first output."""

    from apo_ros.ros.launch import shm_clean

    sc = tmp_path / "fault.yaml"
    # The new observer's first estimate came 1-4 s of plant time after the kill (a step of about 3 s
    # at times, Fast DDS's discovery period: bench/burst_depth.py), and more than 12 s once under a
    # full CI run on a slow machine (its start: imports, the gains, discovery). That start is not
    # what this test claims, so the plant runs long (90 s) and the test waits for 4.5 s of the new
    # observer's estimates, however late they begin (2 s to settle, more than 2 s checked), then
    # ends the plant.
    sc.write_text(yaml.safe_dump({
        "duration": 90.0, "rate": 200.0, "seed": 3,
        "inputs": {"e1": [{"sine": {"amplitude": 12.0, "omega": 2.5}}], "e2": [{"constant": 5.0}]},
        "faults": {"e2": [{"start": 3.0, "end": 100.0, "gain": 0.25}]},
        "theta": {"theta1": [{"sine": {"amplitude": 0.5, "omega": 0.7}}], "theta2": [{"constant": 0.3}]},
        "disturbance": {"amplitude": 1.0}}))
    with ros_test(tmp_path) as rt:
        col = rt.add(Collector("/kill", topics=("f", "f_hat"), context=rt.context))
        first = rt.observer(GAINS, "/kill", name="observer_a")
        rt.spin_until(lambda: col.matched(["f_hat"]), 30, "the first observer")
        plant = rt.plant("/kill", {"scenario": str(sc), "wait_for_subscribers": 1, "wait_topics": "['y', 'f']"})
        rt.spin_until(lambda: col.counts["f_hat"] >= 1200, 60, "6 s of estimates")  # f2 active since 3 s
        first.proc.kill()
        first.proc.wait()
        shm_clean()
        killed_at = max(col.samples["f_hat"])
        second = rt.observer(GAINS, "/kill", name="observer_b")

        def estimates_after_the_kill():
            return sorted(s for s in col.samples["f_hat"] if s > killed_at)

        def four_and_a_half_seconds():
            after = estimates_after_the_kill()
            return bool(after) and after[-1] - after[0] >= 4_500_000_000
        rt.spin_until(four_and_a_half_seconds, 80, "4.5 s of the restarted observer's estimates", poll=0.2)
        assert second.running() and plant.running(), second.output()
    after = estimates_after_the_kill()
    restart = after[0]
    print(f"\nrestart: the new observer's first estimate {(restart - killed_at) * 1e-9:.1f} s of plant time "
          "after the last one of the killed observer")
    settled = [s for s in after if s >= restart + 2_000_000_000]
    assert len(settled) > 400  # > 2 s of estimates after settling
    err = max(abs(col.samples["f_hat"][s][1] - 1.25) for s in settled)
    assert err < 0.02 * 1.25, err
    assert max(abs(col.samples["f_hat"][s][0]) for s in settled) < 0.05 * 4.2


def test_demo_runs_the_paper_scenario_and_reports_metrics_from_the_topics(tmp_path):
    """The README's main job (tools/demo.sh runs the same command at 1 kHz in real time): plant
    and observer as processes, metrics computed from the topics. Here on sim time, 2x (at 4x, 800
    samples per wall-clock second, the observer on sim time - one spin_once per event - fell
    behind on a slower 2-core machine on 2026-12-22: 4 492 of 6 400 samples in time)."""
    import re
    import subprocess
    import sys

    with ros_test(tmp_path) as rt:
        p = subprocess.run([sys.executable, "-m", "apo_ros", "demo", "--rate", "200", "--duration", "32", "--speed", "2",
                            "--logs", str(tmp_path / "logs")], cwd=ROOT, env=rt.env, capture_output=True, text=True,
                           timeout=180)
    assert p.returncode == 0, p.stdout + p.stderr
    out = p.stdout
    assert "6400 of 6400 samples estimated on the topics" in out, out
    from apo_ros.ros.demo import plant_rate, plant_samples  # what the demo reads off the plant's log
    plant_log = (tmp_path / "logs" / "plant.log").read_text()
    assert plant_samples(plant_log) == 6400 and float(plant_rate(plant_log)) == 200.0, plant_log[-1000:]
    assert "warning:" not in out

    def value(label):
        m = re.search(re.escape(label) + r"\s+([-+0-9.e]+)", out)
        assert m, (label, out)
        return float(m.group(1))
    assert value("f1 (e1) [8, 15] s: RMSE / RMS(f)") < 10.0  # percent
    assert value("f2 (e2) [20, 30] s: RMSE / RMS(f)") < 2.0
    for f, w in (("f1 (e1)", "[8, 15]"), ("f2 (e2)", "[20, 30]")):
        assert 0 < value(f"{f} {w} s: detection delay [ms]") < 50.0
        assert value(f"{f} {w} s: back below 5 % after [s]") < 1.0
        assert value(f"fault-free stretches: false alarms, {f}") == 0
    status = [ln for ln in out.replace("\r", "\n").splitlines() if re.match(r"\s*[0-9.]+ s \| e1 ", ln)]
    assert status, out  # the status line: time | per channel f/f_hat | samples | state (cut to a terminal's width)
    assert all(re.match(r"\s*[0-9.]+ s \| e1 \S+ \| e2 \S+ \| \d+ samples($| \| (OK|WARN|ERROR|STALE): )", ln)
               for ln in status), status
    from apo_ros.ros.demo import status_line

    assert status_line.__defaults__ == (80,)  # on a terminal: its width, 80 columns without one


def test_subset_of_actuators_end_to_end_over_topics(tmp_path):
    """A plant with three inputs of which two are fault channels (config/circuit3.yaml): its
    plant node publishes 3 inputs and 2 true faults, the observer 2 fault estimates, each named
    after its actuator, and the live f_hat equals the offline core's."""
    model = ROOT / "config" / "circuit3.yaml"
    gains = ROOT / "config" / "circuit3_apo.yaml"
    n = 400
    with ros_test(tmp_path) as rt:
        col = rt.add(Collector("/c3", topics=("u", "y", "theta", "f", "f_hat"), context=rt.context))
        obs = rt.observer(gains, "/c3", ["-p", "use_sim_time:=true"])
        rt.spin_until(lambda: col.matched(["f_hat"]), 30, "the observer's outputs")
        plant = rt.plant("/c3", {"model": str(model), "rate": 200.0, "duration": n / 200.0, "publish_clock": "true",
                                 "realtime_factor": 2.0, "wait_for_subscribers": 2})
        rt.spin_until(lambda: col.counts["f_hat"] >= n or not plant.running() and col.counts["f_hat"] >= col.counts["f"],
                      60, "the f_hat samples")
        assert plant.wait(10) == 0, plant.output()
        assert "designed for model 'circuit3'" in obs.output()
        assert obs.stop() == 0, obs.output()[-4000:]
    assert col.labels["u"] == ["e1", "e2", "e3"] and col.labels["f"] == ["e1", "e3"]
    assert col.labels["f_hat"] == ["e1", "e3"]
    got = col.collected(("u", "y", "theta", "f_hat"))
    assert len(got.t_ns) == n
    gf = load_gains(gains)
    _, _, fh = ObserverCore(gf.gains).run(got.t_ns, got.data["u"], got.data["y"], got.data["theta"])
    assert np.abs(fh - got.data["f_hat"]).max() <= 1e-9


def test_a_diverging_observer_reports_error_and_restarts_live(tmp_path):
    """Gains verified for 10 kHz (raw knobs far too fast) run on a 200 Hz plant: the observer node
    never dies and never publishes an absurd estimate; /diagnostics says ERROR 'diverged' and that
    the rate is below the verified one, the observer restarts each time, and it logs a summary."""
    from apo_ros.core.design import ApoOptions
    from apo_ros.jobs.design import run_design, write_design

    model = ROOT / "examples" / "models" / "motor_flex.yaml"
    gains = tmp_path / "fast.yaml"
    write_design(run_design(model, apo=ApoOptions(sigma=50.0, gain_scale=1e4, rate=1e4)), gains)
    with ros_test(tmp_path) as rt:
        col = rt.add(Collector("/m", topics=("f_hat",), context=rt.context))
        obs = rt.observer(gains, "/m")
        rt.spin_until(lambda: col.matched(["f_hat"]), 30, "the observer's outputs")
        plant = rt.plant("/m", {"model": str(model), "rate": 200.0, "duration": 3.0, "wait_for_subscribers": 1})
        rt.spin_until(lambda: not plant.running(), 60, "the plant")
        rt.spin_for(1.0)
        assert obs.running(), "the observer died:\n" + obs.output()
        msgs = " | ".join(f"{d.message} | {d.values.get('recent_events', '')}" for d in col.diagnostics)
        assert "the observer diverged" in msgs and any(d.level == 2 for d in col.diagnostics), msgs[:3000]
        assert "below the 1e+04 Hz the gains were verified for (NOT certified stable" in msgs, msgs[:3000]
        assert any("rate_warning" in d.values for d in col.diagnostics)
        last = col.diagnostics[-1].values
        assert int(last["diverged"]) >= 1 and int(last["samples"]) >= 1
        got = col.collected(("f_hat",))
        assert np.all(np.isfinite(got.data["f_hat"])) and np.abs(got.data["f_hat"]).max() < 1e12
        assert obs.stop() == 0, obs.output()[-4000:]
        assert "observer summary:" in obs.output() and "diverged" in obs.output()
