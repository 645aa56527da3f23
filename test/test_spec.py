"""Designing from a specification (issue 25): the options' errors, an infeasible specification,
the analytic thresholds and detection figures against simulated runs of the plant, and
``montecarlo --check``. Kept cheap: the circuit, short runs; the 10-hour checks are in
bench/spec_check.py."""
import json
import os
import subprocess
import sys

import numpy as np
import pytest

from apo_ros.core.design import ApoOptions, Specification, design_apo
from apo_ros.core.detectability import analyse_detectability, crossing_rate, noise_statistics
from apo_ros.core.evaluator import DetectionSettings, filtered
from apo_ros.core.model import load_model
from apo_ros.core.observer import ObserverCore
from apo_ros.errors import ParameterError
from apo_ros.io.gains import load_gains
from apo_ros.sim.scenario import load_scenario, run_plant, scenario_from_dict
from conftest import ROOT

PY = sys.executable
CIRCUIT = ROOT / "config" / "circuit.yaml"
SHIPPED = ROOT / "config" / "circuit_apo.yaml"


def run(*args, timeout=300):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.run([PY, "-m", "apo_ros", *map(str, args)], cwd=ROOT, capture_output=True, text=True,
                          timeout=timeout, env=env)


@pytest.mark.parametrize("argv, option", [
    (["--track-band", "1", "2", "3"], "--track-band"),  # the circuit has 2 fault channels
    (["--detect", "-0.5"], "--detect"),
    (["--detect", "nan"], "--detect"),
    (["--false-alarm-rate", "0"], "--false-alarm-rate"),
    (["--track-band", "4000"], "--track-band"),  # above pi x 1000 Hz
    (["--track-band", "1", "--noise-limit", "0.1"], "--noise-limit"),
    (["--detect", "0.5", "--bandwidth", "10"], "--detect"),
    (["--detect", "0.5", "--detect-within", "0.0005"], "--detect-within"),
])
def test_a_specification_that_does_not_fit_names_the_option(argv, option):
    from apo_ros.cli.design import main

    with pytest.raises(ParameterError) as exc:
        main([str(CIRCUIT), *argv])
    assert option in str(exc.value.where)


def test_an_infeasible_specification_exits_4_with_what_is_achievable_and_writes_nothing(tmp_path):
    out = tmp_path / "g.yaml"
    p = run("design", CIRCUIT, "--track-band", "1.5", "--detect", "0.02", "--proportional", "1.1", "-o", out)
    assert p.returncode == 4, p.stderr
    assert "no tuning meets the specification on e1, e2" in p.stderr
    lines = [x for x in p.stderr.splitlines() if x.startswith("  e")]
    assert len(lines) == 2
    for x in lines:  # the size that tracking to 1.5 rad/s leaves, and the noise that 0.02 would need
        left = float(x.split("leaves ")[1].split()[0])
        need = float(x.split("needs sensor noise std <= ")[1].split()[0].rstrip(","))
        assert left > 0.02 and need == pytest.approx(0.01 * 0.02 / left, rel=0.02)
    assert not out.exists()


def test_a_specification_is_met_and_tracks_a_sine_noise_free():
    """--track-band 1.5 --detect 0.5 on the circuit: the report says both are met, and a simulated
    noise-free 1.2 rad/s fault is followed within 10 % RMSE."""
    model = load_model(CIRCUIT)
    res = design_apo(model, ApoOptions(spec=Specification((1.5,), (0.5,)), proportional=1.1))
    assert res.verification.ok and np.all(res.tuning.discrete.tracking >= 1.5 * (1 - 1e-3))
    assert np.all(res.tuning.discrete.tracking <= 1.5 * 1.03)  # the least noise: not faster than needed
    det = analyse_detectability(model, res.gains, 1000.0, 0.01, figures=res.tuning.discrete)
    assert np.all(det.smallest <= 0.5)
    doc = {"format": "apo_ros/scenario/1", "name": "sine", "duration": 11.0, "rate": 1000.0, "seed": 3,
           "noise": {"std": 0.0}, "disturbance": {"amplitude": 0.0},
           "faults": {"e1": [{"start": 3.0, "end": 11.0, "signal": [{"sine": {"amplitude": 1.0, "omega": 1.2}}]}]}}
    rec = run_plant(model, scenario_from_dict(doc, model))
    f_hat = ObserverCore(res.gains).run_batch(rec.t_ns, rec.u, rec.y, rec.theta)[2]
    sel = rec.t >= 4.0
    rmse = np.sqrt(np.mean((f_hat[sel, 0] - rec.f[sel, 0]) ** 2)) / np.sqrt(np.mean(rec.f[sel, 0] ** 2))
    assert rmse <= 0.10


def test_the_noise_statistics_and_crossing_rate_agree_with_a_simulated_run():
    """The analytic std of eps and the rate at which it leaves [-T, T] (here at a low T, so that a
    60 s run counts hundreds of crossings) against the plant and the batch observer over a
    fault-free run with theta moving through the box."""
    model = load_model(CIRCUIT)
    gf = load_gains(SHIPPED)
    head = [x for x in SHIPPED.read_text().splitlines() if x.startswith("#")]
    assert any(x.startswith("# detectability and isolability") for x in head)  # the report, in the header
    assert np.allclose(gf.provenance["detectability.threshold"], gf.detection.threshold)
    tau = DetectionSettings.filter_tau
    st = noise_statistics(gf.gains, 1000.0, 0.01, tau)
    sc = load_scenario(None, model).without_faults().with_(noise_std=0.01, duration=62.0, seed=11)
    rec = run_plant(model, sc)
    eps = filtered(rec.t_ns, ObserverCore(gf.gains).run_batch(rec.t_ns, rec.u, rec.y, rec.theta)[2], tau)
    e = eps[rec.t >= 2.0]
    seconds = len(e) / 1000.0
    for j in range(gf.gains.pf):
        sd = e[:, j].std()
        assert st.std[:, j].min() * 0.93 <= sd <= st.std[:, j].max() * 1.07, (j, sd, st.std[:, j])
        T = 2.5 * float(st.std[:, j].mean())
        up = np.sum((e[:-1, j] <= T) & (e[1:, j] > T)) + np.sum((e[:-1, j] >= -T) & (e[1:, j] < -T))
        want = [float(crossing_rate(T, st.m0[i, j], st.rho1[i, j], 1000.0)) * seconds for i in range(gf.gains.h)]
        assert 0.75 * min(want) <= up <= 1.25 * max(want), (j, up, want)


def test_montecarlo_check_confirms_the_shipped_design(tmp_path):
    """``montecarlo --check``: the shipped gains' thresholds raise no more false alarms than 1/h
    allows in 0.01 fault-free hours, and steps of 1.2 x the report's smallest detectable fault are
    flagged within the window on >= 0.9 of the runs, 0.6 x it on <= 0.5 (with statistical margins:
    16 runs each); the analytic probability at each size lies inside the measured interval's reach."""
    out = tmp_path / "chk"
    p = subprocess.run([PY, "-m", "apo_ros", "montecarlo", str(CIRCUIT), str(SHIPPED), "--check", "--runs", "16",
                        "--fault-free-hours", "0.01", "--check-scale", "0.6", "1.2", "-o", str(out),
                        "--engine", "processes", "--workers", "2"], cwd=ROOT, capture_output=True, text=True,
                       timeout=300, env=dict(os.environ, PYTHONPATH=str(ROOT)))
    assert p.returncode == 0, p.stdout + p.stderr
    lines = [x for x in p.stdout.splitlines() if x.startswith("  e")]
    assert len(lines) == 2 and all("set for 1/h" in x for x in lines)
    rec = json.loads((out / "check.json").read_text())
    for c in rec["channels"]:
        assert c["rate_verdict"] in ("within", "below")
        lo, hi = (s for s in c["sizes"])
        assert lo["hits"] <= 8 and hi["hits"] >= 13, c
        for s in (lo, hi):  # measured and predicted agree within the interval, widened for 16 runs
            assert s["ci"][0] - 0.1 <= s["predicted"][0] and s["predicted"][1] <= s["ci"][1] + 0.1, s


def test_the_default_says_which_farther_tracking_design_it_left_out_and_why():
    """A random plant (bench/spec_front.py's random #1) whose classic design tracks twice as far
    but lets a fault show on the other channel: the default keeps the isolating design and says
    so, with figures that are those of ``--structure classic`` at the same limits."""
    import re

    from apo_ros.core.model import model_from_dict
    from apo_ros.sim.synthetic import draw_plant

    doc, _ = draw_plant(4, 4, np.random.default_rng(12345), p=3, pf=2)
    m = model_from_dict(doc, "p")
    d = design_apo(m, ApoOptions())
    assert d.tuning.mode == "decoupled"
    got = re.search(r"the classic structure would track within 10 % to (\S+) rad/s, (\S+)x this design's (\S+), but "
                    r"a fault shows up to (\d+) % on another channel's f_hat \(isolation lost; --structure classic "
                    r"takes it\)", d.tuning.note)
    assert got, d.tuning.note
    c = design_apo(m, ApoOptions(structure="classic"))
    assert c.verification.ok
    band, ratio, own, ct = float(got[1]), float(got[2]), float(got[3]), int(got[4])
    assert band == pytest.approx(c.tuning.discrete.tracking.min(), rel=5e-3)
    assert own == pytest.approx(d.tuning.discrete.tracking.min(), rel=5e-3)
    assert ratio == pytest.approx(band / own, rel=1e-2) and ratio > 1.25
    assert ct == round(100 * c.tuning.discrete.crosstalk) and ct > 5


def test_a_plant_with_slow_observer_modes_designs_without_solver_warnings():
    """The vehicle's observer has modes at |eig| 0.99998 per sample at 1 kHz: scipy's Lyapunov
    solver warned of an ill-conditioned system twice per design although its solution is exact
    (residual 1e-15); the residual is what is checked now, and the user sees no warning."""
    p = run("design", ROOT / "examples" / "models" / "vehicle.yaml")
    assert p.returncode == 0, p.stderr[-2000:]
    assert "Warning" not in p.stderr and "warn" not in p.stderr.lower(), p.stderr[-2000:]
