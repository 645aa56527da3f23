"""The residual evaluator on its own: threshold, hysteresis (release ratio and hold time),
warm-up and the low-pass filter, on synthetic f_hat records with known crossing times."""
import numpy as np
import pytest

from apo_ros.core.evaluator import DetectionSettings, ResidualEvaluator, derive_thresholds
from apo_ros.errors import GainsError

RATE = 1000.0
DT_NS = int(1e9 / RATE)


def record(seconds, f):
    t = np.arange(int(seconds * RATE)) * DT_NS + 10**9
    return t, np.column_stack([f((t - t[0]) * 1e-9), np.zeros(len(t))])


def first(mask, t):
    k = np.flatnonzero(mask)
    return (t[k[0]] - t[0]) * 1e-9 if k.size else None


def test_flag_rises_above_threshold_and_falls_after_hold_below_release():
    # 0 until 2 s, 1.0 until 4 s, then 0.4 (between release 0.25 and threshold 0.5), 0 from 5 s
    f = lambda s: np.where(s < 2, 0.0, np.where(s < 4, 1.0, np.where(s < 5, 0.4, 0.0)))  # noqa: E731
    t, fh = record(8, f)
    ev = ResidualEvaluator(DetectionSettings(threshold=(0.5, 0.5), release_ratio=0.5, hold_time=0.3,
                                             filter_tau=0.0, warmup=1.0))
    flags, _ = ev.run(t, fh)
    assert first(flags[:, 0], t) == pytest.approx(2.0)
    assert flags[(t - t[0]) < 4.999e9, 0][2000:].all()  # 0.4 is above the release level: still flagged
    off = first(~flags[:, 0] & ((t - t[0]) > 2e9), t)
    assert off == pytest.approx(5.3, abs=2e-3)  # below release from 5 s, held 0.3 s
    assert not flags[:, 1].any()


def test_zero_crossings_of_a_sinusoidal_fault_do_not_drop_the_flag():
    f = lambda s: np.where((s >= 2) & (s < 6), 2.0 * np.sin(2.5 * s), 0.0)  # noqa: E731
    t, fh = record(8, f)
    flags, _ = ResidualEvaluator(DetectionSettings(threshold=(0.5, 0.5), hold_time=0.3, filter_tau=0.0)).run(t, fh)
    on = first(flags[:, 0], t)
    s = (t - t[0]) * 1e-9
    assert on == pytest.approx(2.0)  # |2 sin 5| = 1.9
    assert flags[(s > on) & (s < 6.0), 0].all()  # sin(2.5 t) is below 0.25 for < 0.3 s around each zero
    assert not flags[s > 6.5, 0].any()
    # without a hold the flag drops at each zero crossing
    bare, _ = ResidualEvaluator(DetectionSettings(threshold=(0.5, 0.5), hold_time=0.0, filter_tau=0.0)).run(t, fh)
    assert np.count_nonzero(np.diff(bare[:, 0].astype(int)) == -1) >= 4  # at 2.5 t = 2π, 3π, 4π and at 6 s


def test_warmup_suppresses_flags_after_a_start_and_after_a_reset():
    f = lambda s: np.ones_like(s)  # noqa: E731  (a large f_hat right from the start)
    t, fh = record(3, f)
    ev = ResidualEvaluator(DetectionSettings(threshold=(0.5, 0.5), warmup=1.0, filter_tau=0.0))
    flags, _ = ev.run(t, fh)
    assert first(flags[:, 0], t) == pytest.approx(1.0)
    ev.reset()
    again, _ = ev.run(t + 10**10, fh)
    assert first(again[:, 0], t) == pytest.approx(1.0)


def test_filter_delays_and_smooths_as_its_time_constant_says():
    t, fh = record(1, lambda s: (s >= 0.2).astype(float))
    _, eps = ResidualEvaluator(DetectionSettings(threshold=(5.0, 5.0), filter_tau=0.01)).run(t, fh)
    s = (t - t[0]) * 1e-9
    k = np.searchsorted(s, 0.21)  # one time constant after the step
    assert eps[k, 0] == pytest.approx(1 - np.exp(-1.1), abs=1e-3)  # 11 samples of the step, dt/tau = 0.1
    # white noise: the filter takes out most of it
    rng = np.random.default_rng(1)
    noise = rng.standard_normal((len(t), 2))
    _, e2 = ResidualEvaluator(DetectionSettings(threshold=(5.0, 5.0), filter_tau=0.01)).run(t, noise)
    assert e2[100:].std() < 0.3 * noise.std()


def test_derived_threshold_never_flags_its_own_fault_free_record():
    rng = np.random.default_rng(3)
    t, _ = record(20, lambda s: s)
    fh = 0.05 * rng.standard_normal((len(t), 2))
    th = derive_thresholds(t, fh)
    flags, _ = ResidualEvaluator(DetectionSettings(threshold=th)).run(t, fh)
    assert not flags[(t - t[0]) > 2e9].any()
    with pytest.raises(ValueError, match="settling"):
        derive_thresholds(t[:100], fh[:100])


@pytest.mark.parametrize("field, value", [("release_ratio", 0.0), ("release_ratio", 1.5), ("hold_time", -1.0),
                                          ("filter_tau", float("nan")), ("warmup", -0.1)])
def test_bad_settings_name_the_parameter(field, value):
    s = DetectionSettings(threshold=(0.5, 0.5), **{field: value})
    with pytest.raises(GainsError, match=f"detection.{field}"):
        s.validate(2)
    with pytest.raises(GainsError, match="detection.threshold"):
        DetectionSettings(threshold=(0.5,)).validate(2)
