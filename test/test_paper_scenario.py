"""The paper's scenario end to end (plant -> APO and PIPO), against the issue's tolerances."""
import numpy as np
import pytest

from apo_ros.sim.scenario import load_scenario
from apo_ros.sim.simulation import simulate

F1_WINDOW, F2_WINDOW = (8.0, 15.0), (20.0, 30.0)
SMALLEST_FAULT = 1.25  # f2 = 0.25 * 5


@pytest.fixture(scope="module")
def noise_free(circuit, apo_design, pipo_design):
    sc = load_scenario(None, circuit)
    return simulate(circuit, sc, {"APO": (apo_design.gains, None), "PIPO": (pipo_design.gains, None)})


@pytest.fixture(scope="module")
def noisy(circuit, apo_design, pipo_design):
    sc = load_scenario(None, circuit).with_(noise_std=0.01)
    return simulate(circuit, sc, {"APO": (apo_design.gains, None), "PIPO": (pipo_design.gains, None)})


def test_f2_within_2_percent_after_1_s(noise_free):
    res = noise_free
    t, f, fh = res.record.t, res.record.f, res.runs["APO"].f_hat
    sel = (t >= F2_WINDOW[0] + 1.0) & (t <= F2_WINDOW[1])
    assert np.abs(fh[sel, 1] - f[sel, 1]).max() < 0.02 * 1.25


def test_f1_rmse_below_10_percent_of_its_rms(noise_free):
    res = noise_free
    t, f, fh = res.record.t, res.record.f, res.runs["APO"].f_hat
    sel = (t >= 9.0) & (t <= 15.0)
    rmse = np.sqrt(np.mean((fh[sel, 0] - f[sel, 0]) ** 2))
    assert rmse < 0.10 * np.sqrt(np.mean(f[sel, 0] ** 2))


def test_f_hat_returns_below_5_percent_within_1_s(noise_free):
    res = noise_free
    t, fh = res.record.t, res.runs["APO"].f_hat
    for j, (a, b), amp in ((0, F1_WINDOW, 0.35 * 12.0), (1, F2_WINDOW, 1.25)):
        after = (t >= b + 1.0) & (t <= b + 5.0)
        assert np.abs(fh[after, j]).max() < 0.05 * amp
    fm = {m.channel: m for m in res.runs["APO"].metrics.faults}
    assert fm[0].recovery < 1.0 and fm[1].recovery < 1.0


def test_fault_free_residual_and_estimate_below_1_percent(noise_free):
    for name in ("APO", "PIPO"):
        run = noise_free.runs[name]
        ff = run.fault_free  # the separate 40 s fault-free run
        assert ff.residual_fault_free_max < 0.01 * SMALLEST_FAULT
        assert ff.fault_free_max.max() < 0.01 * SMALLEST_FAULT
        # and before the first fault in the faulty run
        t = noise_free.record.t
        sel = (t >= 1.0) & (t < F1_WINDOW[0])
        assert np.abs(run.r[sel]).max() < 0.01 * SMALLEST_FAULT
        assert np.abs(run.f_hat[sel]).max() < 0.01 * SMALLEST_FAULT


@pytest.mark.parametrize("name", ["APO", "PIPO"])
def test_noise_no_false_alarms_and_fast_detection(noisy, name):
    run = noisy.runs[name]
    assert run.fault_free.duration >= 39.9
    assert run.fault_free.false_alarms.sum() == 0  # 40 s fault-free run, thresholds from another one
    assert run.metrics.false_alarms.sum() == 0 and run.metrics.isolation_errors.sum() == 0
    for fm in run.metrics.faults:
        assert fm.detection_delay is not None and fm.detection_delay < 0.050, (fm.label, fm.detection_delay)
    # WARN inside the windows, OK outside: flags on for most of each window
    t = noisy.record.t
    for j, (a, b) in enumerate((F1_WINDOW, F2_WINDOW)):
        inside = (t >= a + 0.05) & (t <= b)
        assert run.flags[inside, j].mean() > 0.99
        outside = (t >= 2.0) & ~((t >= a) & (t <= b + 1.0))
        assert not run.flags[outside, j].any()


def test_noise_f_hat_rms_is_measured(noisy):
    for name in ("APO", "PIPO"):
        ff = noisy.runs[name].fault_free
        assert np.all(ff.fault_free_rms > 0.001) and np.all(ff.fault_free_rms < 0.2)
