"""The vectorised plant run (DescriptorPlant.run, ScenarioStream.next_block) against the
per-sample plant (state + advance): the same numbers to 1e-12, block by block as in one go."""
import numpy as np
import pytest
import scipy.linalg as sla

from apo_ros.core.model import load_model
from apo_ros.sim.plant import DescriptorPlant, expm_many
from apo_ros.sim.scenario import ScenarioStream, load_scenario
from conftest import ROOT


def _per_sample(model, dt, theta, u, f, d):
    p = DescriptorPlant(model)
    x = np.empty((len(u), model.n))
    for k in range(len(u)):
        x[k] = p.state(theta[k], u[k], f[k], d[k])
        p.advance(dt, theta[k], u[k], f[k], d[k])
    return x, p.xi1


@pytest.mark.parametrize("model_file", ["circuit.yaml", "circuit3.yaml"])
def test_run_equals_per_sample(model_file):
    model = load_model(ROOT / "config" / model_file)
    rng = np.random.default_rng(7)
    N, dt = 3000, 1e-3
    t = np.arange(N) * dt
    theta = np.stack([0.45 * np.sin(3 * t + k) * (model.theta_hi[k] - model.theta_lo[k]) for k in range(model.l)], axis=1)
    theta[1000:1500] = theta[1000]  # a stretch of constant θ (the per-sample plant's cache)
    u = rng.uniform(-5, 5, (N, model.p))
    f = np.where(rng.uniform(size=(N, model.pf)) > 0.5, rng.normal(size=(N, model.pf)), 0.0)
    d = rng.uniform(-1, 1, (N, model.q))
    ref, xi_ref = _per_sample(model, dt, theta, u, f, d)
    plant = DescriptorPlant(model)
    x = np.vstack([plant.run(dt, theta[a:b], u[a:b], f[a:b], d[a:b]) for a, b in ((0, 1), (1, 1700), (1700, N))])
    scale = np.abs(ref).max()
    assert scale > 0.1  # the plant moved
    assert np.abs(x - ref).max() <= 1e-12 * max(1.0, scale)
    assert np.abs(plant.xi1 - xi_ref).max() <= 1e-12 * max(1.0, scale)
    assert plant.run(dt, theta[:0], u[:0], f[:0], d[:0]).shape == (0, model.n)


def test_stream_vectorised_equals_per_sample(circuit):
    sc = load_scenario(None, circuit).with_(duration=4.0, noise_std=0.01)
    a = ScenarioStream(circuit, sc).next_block(sc.n_samples, vectorised=False)
    s = ScenarioStream(circuit, sc)
    parts = [s.next_block(n) for n in (1, 1999, 2000)]
    b = {name: np.concatenate([getattr(p, name) for p in parts]) for name in ("t_ns", "u", "f", "d", "theta", "x", "y")}
    for name in ("t_ns", "u", "f", "d", "theta"):  # the random draws grouped or not: the same stream
        assert np.array_equal(b[name], getattr(a, name)), name
    for name in ("x", "y"):
        assert np.abs(b[name] - getattr(a, name)).max() <= 1e-12 * np.abs(getattr(a, name)).max(), name


def test_expm_many_matches_scipy():
    rng = np.random.default_rng(3)
    X = np.concatenate([rng.normal(size=(20, 5, 5)) * s for s in (1e-4, 0.05, 1.0, 4.0)])
    E = expm_many(X)
    for k in range(len(X)):
        ref = sla.expm(X[k])
        assert np.abs(E[k] - ref).max() <= 1e-12 * max(1.0, np.abs(ref).max())
    # a matrix's result does not depend on the others in the stack
    assert np.array_equal(expm_many(X[:7])[3], E[3])
