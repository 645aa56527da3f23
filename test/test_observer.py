"""Observer core: exact discretisation, gaps, stamps, and agreement of the two schemes."""
import numpy as np
import pytest

from apo_ros.core.observer import ObserverCore, StampError
from apo_ros.sim.scenario import load_scenario, run_plant

SMALLEST_FAULT = 0.25 * 5.0  # f2 = 0.25 u2


@pytest.fixture(scope="module")
def fault_free_runs(circuit):
    """Fault-free plant runs, 3 s, for d amplitudes 0, 1, 10 at 1 kHz and 10 kHz."""
    out = {}
    for rate in (1000.0, 10000.0):
        for amp in (0.0, 1.0, 10.0):
            sc = load_scenario(None, circuit).without_faults().with_(rate=rate, d_amplitude=amp, duration=3.0)
            out[rate, amp] = run_plant(circuit, sc)
    return out


def _peak(gains, rec, scheme):
    _, R, Fh = ObserverCore(gains, scheme).run(rec.t_ns, rec.u, rec.y, rec.theta)
    sel = rec.t >= 1.0
    return np.abs(R[sel]).max(), np.abs(Fh[sel]).max()


def test_exact_scheme_is_decoupled_to_rounding(apo_design, fault_free_runs):
    """d is decoupled in theory, and the exact ZOH scheme keeps it so: the fault-free residual and
    f_hat stay at rounding level whatever the amplitude of d and the sample rate."""
    for (rate, amp), rec in fault_free_runs.items():
        r, f = _peak(apo_design.gains, rec, "exact")
        assert r < 1e-11 and f < 1e-10, (rate, amp, r, f)


def test_vertex_scheme_error_shrinks_with_the_period_not_with_d(apo_design, fault_free_runs):
    peaks = {k: _peak(apo_design.gains, rec, "vertex") for k, rec in fault_free_runs.items()}
    for k, (r, f) in peaks.items():
        assert f < 0.01 * SMALLEST_FAULT and r < 0.01 * SMALLEST_FAULT, (k, r, f)
    for amp in (0.0, 1.0, 10.0):  # ~dt: ten times smaller at ten times the rate
        assert peaks[10000.0, amp][1] < peaks[1000.0, amp][1] / 5
    # between no disturbance and the paper's amplitude the error does not grow
    assert peaks[1000.0, 1.0][1] < 1.2 * peaks[1000.0, 0.0][1]
    assert peaks[10000.0, 1.0][1] < 1.2 * peaks[10000.0, 0.0][1]


def test_batch_equals_step_by_step(circuit, apo_design, pipo_design):
    """run_batch (vectorised maps, one loop) gives what step gives, with gaps and a restart."""
    rec = run_plant(circuit, load_scenario(None, circuit).with_(duration=12.0, noise_std=0.01))
    keep = np.ones(len(rec.t_ns), bool)
    keep[3000:3003] = False  # a gap of 4 dt
    keep[5000:6200] = False  # a gap longer than reset_after: a restart
    t, u, y, th = rec.t_ns[keep], rec.u[keep], rec.y[keep], rec.theta[keep]
    for g in (apo_design.gains, pipo_design.gains):
        a = ObserverCore(g, "vertex").run(t, u, y, th)
        b = ObserverCore(g, "vertex").run_batch(t, u, y, th)
        for x1, x2 in zip(a, b):
            assert np.abs(x1 - x2).max() <= 1e-9 * max(1.0, np.abs(x1).max())
    with pytest.raises(StampError):
        ObserverCore(apo_design.gains, "vertex").run_batch(t[::-1], u, y, th)


def test_schemes_agree_and_run_equals_step(circuit, apo_design):
    sc = load_scenario(None, circuit).with_(duration=10.0)
    rec = run_plant(circuit, sc)
    a = ObserverCore(apo_design.gains, "exact").run(rec.t_ns, rec.u, rec.y, rec.theta)
    b = ObserverCore(apo_design.gains, "vertex").run(rec.t_ns, rec.u, rec.y, rec.theta)
    assert np.abs(a[2] - b[2]).max() < 1e-3
    core = ObserverCore(apo_design.gains, "exact")
    steps = np.array([core.step(int(t), u, y, th).f_hat for t, u, y, th in zip(rec.t_ns, rec.u, rec.y, rec.theta)])
    assert np.array_equal(steps, a[2])


def test_missing_samples_integrate_over_the_true_dt(circuit, apo_design):
    """With the plant's inputs constant, an observer that misses samples integrates over the true
    dt and stays with one that saw them all (the intra-sample output model uses the estimate, so
    the two differ only while the estimate error is nonzero)."""
    from apo_ros.sim.scenario import scenario_from_dict

    sc = scenario_from_dict(dict(duration=0.6, rate=1000.0, inputs={"e1": [{"constant": 3.0}], "e2": [{"constant": 5.0}]},
                                 theta={"theta1": [{"constant": 0.2}], "theta2": [{"constant": -0.3}]},
                                 faults={"e2": [{"start": 0.0, "end": 1.0, "gain": 0.25}]}), circuit)
    rec = run_plant(circuit, sc)
    missing = {101, 102, 250, 251, 252, 400}
    for scheme in ("exact", "vertex"):
        full = ObserverCore(apo_design.gains, scheme).run(rec.t_ns, rec.u, rec.y, rec.theta)[2]
        core = ObserverCore(apo_design.gains, scheme)
        diff = []
        for k in range(len(rec.t_ns)):
            if k in missing:
                continue
            res = core.step(int(rec.t_ns[k]), rec.u[k], rec.y[k], rec.theta[k])
            assert res.event == "ok" or k == 0
            diff.append(np.abs(res.f_hat - full[k]).max())
        assert max(diff) < 1e-3 * 1.25, (scheme, max(diff))
        assert diff[-1] < 1e-6
        assert np.abs(full[-1] - [0.0, 1.25]).max() < 1e-3  # and both converged to the fault


def test_stamps_must_advance_and_long_gaps_reset(apo_design):
    core = ObserverCore(apo_design.gains, reset_after=0.5)
    u, y, th = np.zeros(2), np.ones(3), np.zeros(2)
    assert core.step(1_000_000, u, y, th).event == "start"
    assert core.step(2_000_000, u, y, th).event == "ok"
    with pytest.raises(StampError):
        core.step(2_000_000, u, y, th)
    with pytest.raises(StampError):
        core.step(1_500_000, u, y, th)
    assert core.step(3_000_000, u, y, th).event == "ok"  # state unharmed by the refused samples
    assert core.step(900_000_000, u, y, th).event == "reset"


def test_start_has_zero_residual(apo_design, circuit):
    rec = run_plant(circuit, load_scenario(None, circuit).with_(duration=0.01))
    res = ObserverCore(apo_design.gains).step(int(rec.t_ns[0]), rec.u[0], rec.y[0], rec.theta[0])
    assert np.abs(res.r).max() < 1e-12 and np.abs(res.f_hat).max() < 1e-12


def test_pipo_core_runs(pipo_design, circuit):
    rec = run_plant(circuit, load_scenario(None, circuit).without_faults().with_(duration=2.0))
    _, R, F = ObserverCore(pipo_design.gains, "exact").run(rec.t_ns, rec.u, rec.y, rec.theta)
    assert np.abs(R[rec.t > 1]).max() < 1e-11 and np.abs(F[rec.t > 1]).max() < 1e-10
    _, R, F = ObserverCore(pipo_design.gains, "vertex").run(rec.t_ns, rec.u, rec.y, rec.theta)
    assert np.abs(F[rec.t > 1]).max() < 0.01 * 1.25



def test_batch_core_without_a_vertex_cache_gives_the_same_estimates():
    """run_batch builds the band from the vertex matrices whether or not they are kept."""
    from apo_ros.io.gains import load_gains
    from conftest import ROOT

    gf = load_gains(ROOT / "config" / "circuit_apo.yaml")
    rng = np.random.default_rng(5)
    N = 3000
    t = 10**9 + np.cumsum(rng.choice([1_000_000, 2_000_000], N))  # two step sizes
    a, b = (ObserverCore(gf.gains, "vertex", vertex_cache_size=k) for k in (16, 0))
    u, y = rng.normal(size=(N, a.p)), rng.normal(size=(N, a.m))
    th = rng.uniform(a.lo, a.hi, size=(N, a.lo.size))
    for part in (slice(0, 1000), slice(1000, N)):
        ea, eb = a.run_batch(t[part], u[part], y[part], th[part]), b.run_batch(t[part], u[part], y[part], th[part])
        assert all(np.array_equal(x, z) for x, z in zip(ea, eb))

@pytest.mark.parametrize("N", [0, 1, 2, 3, 8, 9, 15, 16, 17, 63, 64, 65, 1000, 4099])
def test_affine_scan_is_the_recursion(N):
    """_affine_scan (one banded triangular solve) against the plain loop, for short and long
    records, with zero maps (the restarts run_batch writes) among them."""
    from apo_ros.core.observer import _affine_scan, band_workspace

    rng = np.random.default_rng(N)
    nx = 5
    A = rng.normal(size=(N, nx, nx)) * 0.4 / np.sqrt(nx)
    b = rng.normal(size=(N, nx))
    A[N // 3 :: 97] = 0.0
    x0 = rng.normal(size=nx)
    want = np.empty((N + 1, nx))
    want[0] = cur = x0
    for k in range(N):
        cur = A[k] @ cur + b[k]
        want[k + 1] = cur
    got = _affine_scan(A, b, x0)
    assert got.shape == want.shape
    assert np.abs(got - want).max() <= 1e-12 * max(1.0, np.abs(want).max())
    # a workspace reused after a longer record (run_batch keeps one): the same result
    band = band_workspace(N + 50, nx)
    _affine_scan(rng.normal(size=(N + 49, nx, nx)), rng.normal(size=(N + 49, nx)), x0, band)
    assert np.array_equal(_affine_scan(A, b, x0, band), got)
