"""Other plants than the circuit: fault channels on a subset of the actuators, the tuning that
means the same on every plant, gains that know their model, exact fault windows (issue 9)."""
import os
import subprocess
import sys

import numpy as np
import pytest
import yaml

from apo_ros.core.decoupling import compute_decoupling
from apo_ros.core.design import ApoOptions, design_apo
from apo_ros.errors import GainsError, ModelError, ScenarioError
from apo_ros.io.gains import load_gains, model_mismatch, require_model_match
from apo_ros.core.model import load_model, model_from_dict
from apo_ros.core.observer import ObserverCore
from apo_ros.sim.scenario import run_plant, scenario_from_dict
from apo_ros.sim.simulation import simulate
from apo_ros.sim.synthetic import draw_plant, fault_scenario
from apo_ros.core.tuning import bandwidths, fault_loops, noise_gains
from conftest import CIRCUIT, ROOT

CIRCUIT3 = ROOT / "config" / "circuit3.yaml"
PY = sys.executable


def run(*args, timeout=300):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.run([PY, "-m", "apo_ros", *map(str, args)], cwd=ROOT, capture_output=True, text=True,
                          timeout=timeout, env=env)


# ---------------------------------------------------------------------------------------------
# fault channels as a subset of the actuators


def test_subset_model_names_its_fault_channels():
    m = load_model(CIRCUIT3)
    assert (m.p, m.pf) == (3, 2) and m.labels.faults == ("e1", "e3") and m.fault_inputs == (0, 2)
    B = m.B.terms[0]
    assert np.array_equal(m.F.terms[0], B[:, [0, 2]])  # F omitted: the columns of B it names


@pytest.mark.parametrize("change, where, needle", [
    (dict(F=[[0.0, 0.0], [0.0, 0.0], [1.0, 0.0], [0.0, 1.0]],
          labels={"inputs": ["e1", "e2", "e3"]}), "F", "name the fault channels with labels.faults"),
    (dict(labels={"inputs": ["e1", "e2", "e3"], "faults": ["e1", "e9"]}), "labels.faults", "'e9' is not an input"),
    (dict(labels={"inputs": ["e1", "e2", "e3"], "faults": ["e1", "e1"]}), "labels.faults", "distinct"),
    (dict(labels={"inputs": ["e1", "e2", "e3"], "faults": ["e1"]},
          F=[[0.0, 0.0], [0.0, 0.0], [1.0, 0.0], [0.0, 1.0]]), "labels.faults", "F has 2 columns"),
    (dict(labels={"inputs": ["e1", "e2", "e3"], "fault": ["e1"]}), "labels.fault", "unknown field"),
])
def test_bad_fault_channels_are_named(change, where, needle):
    doc = yaml.safe_load(CIRCUIT3.read_text())
    doc.update(change)
    with pytest.raises(ModelError) as e:
        model_from_dict(doc, "m")
    assert e.value.where == where and needle in e.value.message


def test_subset_design_and_gains_follow_the_fault_channels(tmp_path):
    out = tmp_path / "g.yaml"
    p = run("design", CIRCUIT3, "--calibrate", "-o", out)
    assert p.returncode == 0, p.stderr
    gf = load_gains(out)
    g = gf.gains
    assert (g.p, g.pf) == (3, 2) and g.labels["faults"] == ["e1", "e3"]
    assert g.U.shape == (g.h, 2, 3) and g.Gamma.shape == (2, 2) and len(gf.detection.threshold) == 2
    assert gf.model.name == "circuit3" and gf.model.digest == load_model(CIRCUIT3).digest
    doc = yaml.safe_load(out.read_text())["/**"]["ros__parameters"]
    assert doc["dims"]["p"] == 3 and doc["dims"]["p_f"] == 2


def test_subset_plant_simulation_estimates_the_monitored_faults():
    m = load_model(CIRCUIT3)
    res = design_apo(m)
    doc = fault_scenario(yaml.safe_load(CIRCUIT3.read_text()))
    doc["inputs"] = {"e1": [{"sine": {"amplitude": 2.0, "omega": 1.0}}], "e2": [{"constant": 3.0}],
                     "e3": [{"sine": {"amplitude": 1.0, "omega": 0.5}}]}
    sc = scenario_from_dict(doc, m)
    rec = run_plant(m, sc)
    assert rec.f.shape == (sc.n_samples, 2) and rec.u.shape == (sc.n_samples, 3)
    run_ = simulate(m, sc, {"APO": (res.gains, None)}).runs["APO"]
    for fm in run_.metrics.faults:
        assert fm.detection_delay is not None and fm.rmse < 0.2 * fm.f_rms, fm
    assert run_.fault_free.false_alarms.sum() == 0 and run_.metrics.isolation_errors.sum() == 0


def test_a_fault_on_an_unmonitored_actuator_is_refused_by_the_scenario():
    m = load_model(CIRCUIT3)
    with pytest.raises(ScenarioError, match="'e2' is not a fault channel"):
        scenario_from_dict({"faults": {"e2": [{"start": 1.0, "end": 2.0, "gain": 0.5}]}}, m)


def test_a_blind_fault_channel_is_refused(tmp_path):
    """e3 driving the L1 branch: no T1 of (27) keeps T1 F = F, and the observer's fault direction T1 F
    for e3 lies where S C sees nothing (relative degree above one): refused before the LMI, naming e3,
    with every check printed."""
    doc = yaml.safe_load(CIRCUIT3.read_text())
    doc["B"] = [[0.0, 0.0, "1/L1"], [0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]
    bad = tmp_path / "blind.yaml"
    bad.write_text(yaml.safe_dump(doc))
    p = run("design", bad, "-o", tmp_path / "g.yaml")
    assert p.returncode == 3 and not (tmp_path / "g.yaml").exists(), p.stderr
    assert "rank(S C F) = p_f" in p.stderr and "e3" in p.stderr and "Traceback" not in p.stderr
    assert "A2 (8)" in p.stdout and "FAIL" in p.stdout  # the whole table, also on failure


# ---------------------------------------------------------------------------------------------
# the tuning


def test_decoupled_loops_are_exactly_the_asked_shape(circuit):
    """Every channel's f̂/f is the analytic loop of its (ω_n, ζ, κ): bandwidth as asked, no
    crosstalk; the explicit bandwidth and proportional share are honoured."""
    res = design_apo(circuit, ApoOptions(bandwidth=(20.0, 12.0), proportional=0.35))
    tu = res.tuning
    assert tu.mode == "decoupled" and res.verification.ok
    assert np.allclose(tu.bandwidth, [20.0, 12.0], rtol=1e-3)
    assert tu.crosstalk < 1e-9
    loops = fault_loops([20.0, 12.0], 0.85, 0.35)
    assert np.allclose(res.gains.sigma, loops.sigma) and np.allclose(tu.loops.alpha, loops.alpha)


def test_noise_limit_holds_in_a_simulated_fault_free_run(circuit):
    """The predicted fault-free f̂ RMS (from the discrete observer) is what a run gives."""
    o = ApoOptions(noise_limit=0.03, sensor_noise=0.01)
    res = design_apo(circuit, o)
    assert np.all(res.tuning.noise(0.01) <= 0.03 * 1.031)
    doc = dict(duration=12.0, noise={"std": 0.01}, disturbance={"amplitude": 1.0},
               inputs={"e1": [{"sine": {"amplitude": 12.0, "omega": 2.5}}], "e2": [{"constant": 5.0}]},
               theta={"theta1": [{"sine": {"amplitude": 0.5, "omega": 0.7}}], "theta2": [{"constant": 0.3}]})
    rec = run_plant(circuit, scenario_from_dict(doc, circuit))
    _, _, fh = ObserverCore(res.gains).run_batch(rec.t_ns, rec.u, rec.y, rec.theta)
    rms = np.sqrt(np.mean(fh[2000:] ** 2, axis=0))
    assert np.allclose(rms, res.tuning.noise(0.01), rtol=0.15), (rms, res.tuning.noise(0.01))
    # a looser limit gives a faster estimate
    fast = design_apo(circuit, ApoOptions(noise_limit=0.06))
    assert np.all(fast.tuning.bandwidth > res.tuning.bandwidth * 1.2)


def test_raw_knobs_give_the_papers_law(circuit):
    res = design_apo(circuit, ApoOptions(sigma=50.0, gain_scale=10.0))
    # the raw Gamma is stated in balanced units (core.scaling): Gamma = Df (gain_scale I) Df in the model's
    df = compute_decoupling(circuit).scaling.df
    assert res.tuning.mode == "raw" and np.allclose(res.gains.Gamma, 10 * np.diag(df ** 2))
    assert np.allclose(res.gains.sigma, 50.0) and np.allclose(res.tuning.bandwidth, bandwidths(res.gains).min(axis=0))
    assert res.verification.ok and 10 < res.tuning.bandwidth.min() < 100
    assert res.tuning.noise_gain.shape == (2,) and np.allclose(
        res.tuning.noise_gain, noise_gains(res.gains, 1000.0).max(axis=0))


def test_design_prints_what_the_tuning_achieved():
    p = run("design", CIRCUIT, "--tradeoff")
    assert p.returncode == 0, p.stderr
    out = p.stdout
    for needle in ("e1  bandwidth", "within 10 % up to", "fault-free noise", "limited by the noise limit",
                   "crosstalk", "bandwidth-noise trade-off", "* this design"):
        assert needle in out, needle
    assert "the LMI imposed -0.001 I on Xi balanced" in out  # not "(margin -1e-03)" on the unbalanced Xi
    assert "nothing written (no -o/--output given)" in p.stderr


@pytest.mark.parametrize("seed", [3, 11])
def test_default_tuning_on_random_plants(tmp_path, seed):
    """The acceptance on two seeded random plants (n = 4 and 6, singular E, h = 4, 3 inputs of
    which 2 are fault channels), through the commands: design --calibrate at noise 0.01, then
    simulate a step and a slow sine fault: each flagged within 200 ms, no false alarm in a 40 s
    fault-free run, no wrong-actuator flag, f̂ RMSE <= 15 % of the fault's RMS."""
    rng = np.random.default_rng(seed)
    doc, _ = draw_plant(4 if seed == 3 else 6, 4, rng, p=3, pf=2)
    model_file, sc_file, gains = tmp_path / "plant.yaml", tmp_path / "scenario.yaml", tmp_path / "g.yaml"
    model_file.write_text(yaml.safe_dump(doc))
    sc_file.write_text(yaml.safe_dump(fault_scenario(doc)))
    p = run("design", model_file, "--calibrate", "--calibration-scenario", sc_file, "-o", gains)
    assert p.returncode == 0, p.stderr
    m = model_from_dict(doc, "plant")
    gf = load_gains(gains)
    sc = scenario_from_dict(yaml.safe_load(sc_file.read_text()), m)
    res = simulate(m, sc, {"APO": (gf.gains, gf.detection)}).runs["APO"]
    for fm in res.metrics.faults:
        assert fm.detection_delay is not None and fm.detection_delay <= 0.2, fm
        assert fm.rmse <= 0.15 * fm.f_rms, fm
    assert res.fault_free.false_alarms.sum() == 0 and res.metrics.isolation_errors.sum() == 0
    p = run("simulate", "--model", model_file, "--scenario", sc_file, "--apo-gains", gains, "--observers", "apo",
            "--no-plots")
    assert p.returncode == 0, p.stderr
    assert f"thresholds [{', '.join(f'{v:.4g}' for v in gf.detection.threshold)}] from {gains}" in p.stdout


# ---------------------------------------------------------------------------------------------
# gains that know their model


def test_gains_for_another_model_are_refused(tmp_path, circuit_doc):
    """The issue's case: gains designed from a model whose R vertices are in another order."""
    swapped = dict(circuit_doc, R={"constant": [[0.0], [0.0], [0.7], [0.2]], "theta1": [[0.0], [0.0], [0.0], [1.0]],
                                   "theta2": [[0.0], [0.0], [1.0], [0.0]]})
    other = tmp_path / "other.yaml"
    other.write_text(yaml.safe_dump(swapped))
    gains = tmp_path / "g.yaml"
    assert run("design", other, "-o", gains).returncode == 0
    gf = load_gains(gains)
    diffs = model_mismatch(gf, load_model(CIRCUIT))
    assert len(diffs) == 1 and "content differs" in diffs[0]
    with pytest.raises(GainsError, match="designed for model 'circuit'"):
        require_model_match(gf, load_model(CIRCUIT), str(gains))
    p = run("simulate", "--apo-gains", gains, "--observers", "apo", "--duration", "3", "--no-plots")
    assert p.returncode == 2 and str(gains) in p.stderr and "--allow-model-mismatch" in p.stderr
    p = run("simulate", "--apo-gains", gains, "--observers", "apo", "--duration", "3", "--no-plots",
            "--allow-model-mismatch")
    assert p.returncode == 0 and "warning" in p.stderr and "running anyway" in p.stderr
    # dims differ: never runnable
    p = run("simulate", "--model", CIRCUIT3, "--apo-gains", ROOT / "config" / "circuit_apo.yaml", "--observers", "apo",
            "--no-plots", "--allow-model-mismatch")
    assert p.returncode == 2 and "p = 2 in the gains, 3 in the model" in p.stderr


def test_the_same_model_written_differently_matches(tmp_path, circuit_doc):
    """The digest is of the model, not of its file: comments and layout do not matter."""
    again = tmp_path / "again.yaml"
    again.write_text("# reformatted\n" + yaml.safe_dump(circuit_doc, default_flow_style=True))
    assert load_model(again).digest == load_model(CIRCUIT).digest
    assert model_mismatch(load_gains(ROOT / "config" / "circuit_apo.yaml"), load_model(again)) == []


# ---------------------------------------------------------------------------------------------
# scenarios and the PIPO baseline


@pytest.mark.parametrize("rate", [1000.0, 250.0, 200.0, 300.0])
def test_fault_windows_include_both_ends(circuit, rate):
    """Times are integer nanoseconds: the samples at 8 s and 15 s are inside [8, 15] (with
    k * period * 1e-9 the one at 15 s was 15.000000000000002 s and lost its fault)."""
    doc = dict(duration=16.0, rate=rate, faults={"e1": [{"start": 8.0, "end": 15.0, "signal": [{"constant": 1.0}]}]})
    sc = scenario_from_dict(doc, circuit)
    rec = run_plant(circuit, sc)
    on = rec.f[:, 0] != 0
    rel = rec.t_ns - rec.t_ns[0]
    assert np.array_equal(on, (rel >= 8_000_000_000) & (rel <= 15_000_000_000))
    if 1e9 % rate == 0:  # a period of whole nanoseconds: both ends are samples
        assert rec.t[on][0] == 8.0 and rec.t[on][-1] == 15.0 and on.sum() == int(round(7.0 * rate)) + 1


def test_simulate_reports_and_skips_a_baseline_that_cannot_be_designed():
    p = run("simulate", "--decay-rate", "5000", "--duration", "3", "--no-plots")
    assert p.returncode == 0, p.stderr
    assert "PIPO: skipped, it cannot be designed" in p.stderr and "PIPO" not in p.stdout.split("scenario")[1]
    assert "APO" in p.stdout
    p = run("simulate", "--observers", "apo", "--duration", "3", "--no-plots")
    assert p.returncode == 0 and "PIPO" not in p.stdout
