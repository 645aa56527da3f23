"""What design verifies is what runs (issue 27), on plants written as a user would write them
(examples/models): a stiff DC motor, the same motor with the twist known only through an
algebraic row, a single-track vehicle in N and in kN. Real LMI solves, real plant runs."""
import subprocess
import sys

import numpy as np
import pytest
import yaml

from apo_ros.core.checks import run_checks
from apo_ros.core.decoupling import compute_decoupling
from apo_ros.core.design import ApoOptions, design_apo
from apo_ros.core.discrete import discrete_stability, fault_response
from apo_ros.core.model import load_model
from apo_ros.core.observer import ObserverCore
from apo_ros.core.pipo import PipoOptions, design_pipo
from apo_ros.errors import DesignError
from apo_ros.io.gains import load_gains
from apo_ros.jobs.design import run_design, write_design
from apo_ros.sim.scenario import default_scenario, run_plant, scenario_from_dict
from apo_ros.sim.simulation import simulate
from conftest import ROOT

MODELS = ROOT / "examples" / "models"
MOTOR, TORQUE, VEHICLE, VEHICLE_KN = (MODELS / f for f in ("motor_flex.yaml", "motor_torque.yaml", "vehicle.yaml",
                                                            "vehicle_kn.yaml"))
PY = sys.executable


def run(*args, timeout=300):
    return subprocess.run([PY, "-m", "apo_ros", *map(str, args)], capture_output=True, text=True, timeout=timeout,
                          cwd=ROOT)


@pytest.fixture(scope="module")
def motor():
    return load_model(MOTOR)


def _step_run(model, g, rate):
    """The model's generic scenario (a step on the first fault channel over [8, 15] s), 20 s."""
    sc = default_scenario(model).with_(rate=rate, duration=20.0)
    return simulate(model, sc, {"APO": (g, None)}, validate=False).runs["APO"]


@pytest.mark.parametrize("rate", [500.0, 1000.0])
def test_a_stiff_plant_at_its_rate_is_designed_and_runs_finite(motor, rate):
    """The electrical pole (-4000 rad/s) is 4x (1 kHz) and 8x (500 Hz) the sample rate in rad/s:
    the APO and the PIPO are verified at that rate, and their run estimates the step within 10 %."""
    assert max(abs(np.linalg.eigvals(motor.polytope().A[0][:4, :4]))) > 2 * rate
    for res in (design_apo(motor, ApoOptions(rate=rate)), design_pipo(motor, PipoOptions(rate=rate))):
        assert res.verification.ok, res.verification.text()
        assert res.tuning.stability.certified and res.tuning.lowest_rate <= rate
        fm = _step_run(motor, res.gains, rate).metrics.faults[0]
        assert np.isfinite(fm.rmse) and fm.rmse < 0.1 * fm.f_rms, (res.gains.kind, fm)


def test_a_rate_the_design_cannot_meet_is_refused_with_the_rate_it_needs(motor):
    """At 100 Hz the PIPO of this motor grows x1.3 per sample: exit 4, no gains, the rate it needs."""
    res = design_pipo(motor, PipoOptions(rate=100.0))
    assert not res.verification.ok
    with pytest.raises(DesignError, match=r"needs >= [0-9.]+ Hz; unstable at 100 Hz .* growth is x1\.[0-9]+"):
        res.verification.raise_if_failed("PIPO design")
    p = run("design", MOTOR, "--observer", "pipo", "--rate", "100", "-o", "/nonexistent/never.yaml")
    assert p.returncode == 4 and "needs >=" in p.stderr and "no gains file written" in p.stderr, p.stderr


def test_the_discrete_response_is_what_a_run_shows(motor):
    """f_hat/f of the sampled plant + discrete observer against a plant run with a sine fault."""
    g = design_apo(motor, ApoOptions()).gains
    w = 25.0
    th = motor.polytope().theta[0]
    doc = {"duration": 12.0, "rate": 1000.0, "inputs": {u: [{"constant": 0.0}] for u in motor.labels.inputs},
           "faults": {"V": [{"start": 0.0, "end": 12.0, "signal": [{"sine": {"amplitude": 1.0, "omega": w}}]}]},
           "theta": {"k_shaft": [{"constant": float(th[0])}]}}
    rec = run_plant(motor, scenario_from_dict(doc, motor))
    f_hat = ObserverCore(g).run_batch(rec.t_ns, rec.u, rec.y, rec.theta).f_hat
    sel = rec.t > 6.0
    basis = np.c_[np.sin(w * rec.t[sel]), np.cos(w * rec.t[sel])]
    amp = [np.hypot(*np.linalg.lstsq(basis, f_hat[sel, j], rcond=None)[0]) for j in range(2)]
    pred = np.abs(fault_response(motor, g, 1000.0, np.array([w]))[0, 0, :, 0])
    assert np.allclose(amp, pred, rtol=2e-3, atol=1e-4), (amp, pred)


def test_a_twist_known_only_through_the_algebraic_row_is_designed():
    """The T1 nearest (28) leaves the twist unobservable (zeros at s = 0, LMI infeasible for any knob);
    another member of (27) with T1 F = F has none: the checks say so and the design succeeds."""
    m = load_model(TORQUE)
    near = run_checks(m, compute_decoupling(m, search=False))
    zero = [c for c in near.failed if c.name == "invariant zeros"]
    assert zero and "s = 0" in zero[0].detail and "phi" in zero[0].detail, near.text()
    dec = compute_decoupling(m)
    assert dec.searched and not dec.bad_zeros() and "free direction" in dec.choice
    res = design_apo(m, ApoOptions())
    assert res.verification.ok and res.tuning.stability.certified


def test_the_same_vehicle_in_n_and_in_kn_gets_the_same_verdict_and_observer():
    si, kn = load_model(VEHICLE), load_model(VEHICLE_KN)
    a, b = run_checks(si), run_checks(kn)
    assert [(c.label(), c.passed) for c in a.checks] == [(c.label(), c.passed) for c in b.checks]
    assert a.ok
    for c, d in zip(a.checks, b.checks):  # the numbers are those of the balanced model: the same
        assert (np.isnan(c.value) and np.isnan(d.value)) or np.isclose(c.value, d.value, rtol=1e-6, atol=1e-9)
    ra, rb = design_apo(si, ApoOptions(rate=100.0)), design_apo(kn, ApoOptions(rate=100.0))
    assert ra.verification.ok and rb.verification.ok
    # the same observer: z = T1 E x in N and in kN differ by the tyre-force scale only
    assert np.allclose(ra.tuning.noise(), rb.tuning.noise(), rtol=1e-6)
    assert np.allclose(ra.tuning.discrete.bandwidth, rb.tuning.discrete.bandwidth, rtol=1e-6)
    assert np.isclose(ra.tuning.stability.growth, rb.tuning.stability.growth, rtol=1e-9)
    # without the search of the family (27), the zero that hides a steering fault is named
    rep = run_checks(si, compute_decoupling(si, search=False))
    z = [c for c in rep.failed if c.name == "invariant zeros"]
    assert z and "fault on delta" in z[0].detail and "beta" in z[0].detail


def test_design_at_100_hz_calibrates_at_100_hz(tmp_path):
    out = tmp_path / "g.yaml"
    p = run("design", VEHICLE, "--rate", "100", "--calibrate", "--calibration-duration", "12", "-o", out)
    assert p.returncode == 0, p.stderr
    assert "run at 100 Hz (scenario generic" in p.stdout and "at the sample rate (100 Hz" in p.stdout
    gf = load_gains(out)
    assert gf.runtime.verified_rate == 100.0 and 0 < gf.runtime.min_rate <= 100.0
    assert gf.provenance["calibration.rate"] == 100.0
    assert "generic calibration inputs: delta 0.05, Mz 500" in p.stdout  # the model's nominal amplitudes


@pytest.fixture(scope="module")
def diverging(tmp_path_factory, motor):
    """Gains verified at 10 kHz with raw knobs far too fast for 1 kHz (x9 per sample there)."""
    path = tmp_path_factory.mktemp("fast") / "fast.yaml"
    write_design(run_design(MOTOR, apo=ApoOptions(sigma=50.0, gain_scale=1e4, rate=1e4),
                            calibration=None), path)
    g = load_gains(path)
    assert g.runtime.min_rate > 1000.0 and not discrete_stability(g.gains, 1000.0).certified
    return path


def test_a_diverged_simulation_is_an_error_not_a_table(diverging):
    p = run("simulate", "--model", MOTOR, "--apo-gains", diverging, "--observers", "apo", "--no-plots",
            "--rate", "1000", "--duration", "12")
    assert p.returncode == 4, p.stdout + p.stderr
    assert "APO" in p.stderr and "diverged" in p.stderr and "certified stable from" in p.stderr
    assert "nan" not in p.stdout and "Traceback" not in p.stderr


def test_a_diverged_montecarlo_is_an_error(diverging, tmp_path):
    gains = tmp_path / "g.yaml"
    doc = yaml.safe_load(diverging.read_text())
    doc["/**"]["ros__parameters"]["detection"] = {"threshold": [0.5, 0.05]}
    gains.write_text(yaml.safe_dump(doc))
    spec = tmp_path / "spec.yaml"
    spec.write_text("duration: 4.0\nfaults: {onset: [2.6, 3.0], duration: [0.5, 1.0]}\n")
    p = run("montecarlo", MOTOR, gains, "--runs", "4", "--spec", spec, "-o", tmp_path / "mc", "--engine", "processes",
            "--workers", "1")
    assert p.returncode == 4 and "diverged in 4 of 4 runs" in p.stderr and "run 0" in p.stderr, p.stderr
    assert not (tmp_path / "mc" / "summary.json").exists()


def test_a_diverged_offline_run_exits_4_and_keeps_its_output(diverging, motor, tmp_path):
    from apo_ros.jobs.scenario_bag import write_scenario_bag

    bag = tmp_path / "bag"
    write_scenario_bag(bag, motor, default_scenario(motor).with_(duration=3.0), namespace="/motor")
    p = run("offline", bag, "-o", tmp_path / "out", "--gains", diverging)
    assert p.returncode == 4 and "diverged" in p.stderr and "offline" in p.stderr, p.stdout + p.stderr
    assert "Traceback" not in p.stderr and (tmp_path / "out" / "metadata.yaml").exists()


def test_offline_with_another_models_gains_names_the_labels(diverging, tmp_path):
    p = run("offline", ROOT / "bags" / "paper_circuit", "-o", tmp_path / "out", "--gains", diverging)
    assert p.returncode == 2, p.stderr
    assert "['e1', 'e2']" in p.stderr and "['V', 'T_l']" in p.stderr and "motor_flex" in p.stderr
    assert not (tmp_path / "out").exists()


def test_every_check_is_printed_on_success_and_on_failure(tmp_path):
    ok = run("design", MOTOR)
    assert ok.returncode == 0 and "invariant zeros (vertex 2)" in ok.stdout and "stable at 1000 Hz" in ok.stdout
    doc = yaml.safe_load(MOTOR.read_text())
    doc["C"] = doc["C"][:2]  # only i and w_m measured: T_l's fault enters w_l, which no output sees
    doc["labels"]["outputs"] = ["i_meas", "w_m_meas"]
    del doc["labels"]["units"]
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump(doc))
    p = run("design", bad, "-o", tmp_path / "g.yaml")
    assert p.returncode == 3 and not (tmp_path / "g.yaml").exists()
    assert "A1 (vertex 1)" in p.stdout and "FAIL" in p.stdout and "ok   pencil" in p.stdout  # the whole table
    assert "the fault on T_l enters only w_l, which no output sees: measure w_l" in p.stderr
    lmi = run("design", MOTOR, "--sigma", "1e-6", "--gain-scale", "1")
    assert lmi.returncode == 4 and "ok   A1" in lmi.stdout and "LMI diagnosis" in lmi.stdout, lmi.stdout + lmi.stderr
    only = run("design", bad, "--checks-only")
    assert only.returncode == 3 and "A2 (8)" in only.stdout


@pytest.mark.parametrize("args, where", [
    (["--noise-std", "0.01", "0.02"], "option sensor_noise"),  # 5 outputs: 1 or 5 values
    (["--noise-limit", "0.1", "0.1", "0.1"], "option noise_limit"),  # 2 fault channels
    (["--noise-std", "-1"], "--noise-std"),
    (["--threshold-floor", "nan"], "--threshold-floor"),
])
def test_bad_noise_options_name_the_option(args, where):
    p = run("design", MOTOR, *args)
    assert p.returncode == 2 and where in p.stderr and "Traceback" not in p.stderr, p.stderr


def test_per_output_noise_and_the_blending_error_are_reported():
    p = run("design", VEHICLE, "--rate", "100", "--noise-std", "0.001", "0.05", "0.05")
    assert p.returncode == 0, p.stderr
    assert "at sensor noise [0.001, 0.05, 0.05]" in p.stdout
    assert "blending error of the vertex scheme" in p.stdout and "use --discretization exact" in p.stdout


def test_the_tools_print_their_usage():
    for tool in ("tools/setup.sh", "tools/netns.sh"):
        p = subprocess.run([str(ROOT / tool), "--help"], capture_output=True, text=True, timeout=30, cwd=ROOT)
        assert p.returncode == 0 and "usage" in (p.stdout + p.stderr).lower() or "tools/netns.sh" in p.stdout, tool


def test_no_detection_delay_for_a_flag_already_up():
    from apo_ros.sim.metrics import compute_metrics

    t = np.arange(0, 10, 0.001)
    f = np.where((t >= 5) & (t <= 7), 1.0, 0.0)[:, None]
    flags = ((t >= 4.0) & (t <= 8.0))[:, None]  # a false alarm already up at the onset
    fm = compute_metrics(t, f, f, [(0, 5.0, 7.0)], flags).faults[0]
    assert fm.flag_up_at_onset and fm.detection_delay is None
    late = ((t >= 5.01) & (t <= 8.0))[:, None]
    fm2 = compute_metrics(t, f, f, [(0, 5.0, 7.0)], late).faults[0]
    assert not fm2.flag_up_at_onset and abs(fm2.detection_delay - 0.01) < 2e-3


def test_batch_with_another_models_gains_names_the_labels_and_exits_2(diverging, tmp_path):
    p = run("batch", ROOT / "bags" / "paper_circuit", "-o", tmp_path / "res", "--gains", diverging,
            "--engine", "processes", "--workers", "1")
    assert p.returncode == 2, p.stdout + p.stderr
    assert "do not fit" in p.stderr and "['e1', 'e2']" in p.stderr and "['V', 'T_l']" in p.stderr
