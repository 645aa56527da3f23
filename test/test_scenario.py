"""Scenarios: the built-in paper scenario, user files, and a streamed plant equal to a batch one."""
import numpy as np
import pytest

from apo_ros.errors import ScenarioError
from apo_ros.files import load_yaml
from apo_ros.sim.scenario import PAPER_SCENARIO, ScenarioStream, load_scenario, run_plant, scenario_from_dict
from conftest import ROOT


def test_paper_scenario_file_equals_the_builtin():
    doc = load_yaml(ROOT / "config" / "paper_scenario.yaml")
    assert doc == PAPER_SCENARIO


def test_paper_signals(circuit):
    sc = load_scenario(None, circuit)
    rec = run_plant(circuit, sc.with_(duration=31.0))
    t = rec.t
    assert np.allclose(rec.u[:, 0], 12 * np.sin(2.5 * t)) and np.allclose(rec.u[:, 1], 5.0)
    in1 = (t >= 8) & (t <= 15)
    in2 = (t >= 20) & (t <= 30)
    assert np.allclose(rec.f[in1, 0], 0.35 * rec.u[in1, 0]) and np.all(rec.f[~in1, 0] == 0)
    assert np.allclose(rec.f[in2, 1], 1.25) and np.all(rec.f[~in2, 1] == 0)
    assert rec.d.min() >= -1 and rec.d.max() <= 1 and rec.d.std() > 0.5
    assert rec.theta.min(axis=0) == pytest.approx(circuit.theta_lo, abs=1e-3)
    assert rec.theta.max(axis=0) == pytest.approx(circuit.theta_hi, abs=1e-3)
    # the plant is the DAE: algebraic rows hold at every sample
    A = np.array([circuit.A.at(th) for th in rec.theta[:50]])
    B = circuit.B.at(rec.theta[0])
    R = np.array([circuit.R.at(th) for th in rec.theta[:50]])
    alg = np.einsum("kij,kj->ki", A, rec.x[:50]) + (rec.u[:50] + rec.f[:50]) @ B.T + np.einsum("kij,kj->ki", R, rec.d[:50])
    assert np.abs(alg[:, 2:]).max() < 1e-12
    assert np.allclose(rec.y, rec.x @ circuit.C.T + rec.d @ circuit.H.T)


def test_seeded_and_streamed_equals_batch(circuit):
    sc = load_scenario(None, circuit).with_(duration=1.0, noise_std=0.01)
    a = run_plant(circuit, sc)
    s = ScenarioStream(circuit, sc)
    parts = [s.next_block(n) for n in (1, 299, 700)]
    for name in ("t_ns", "u", "f", "d", "theta", "x", "y"):
        assert np.array_equal(np.concatenate([getattr(p, name) for p in parts]), getattr(a, name)), name
    b = run_plant(circuit, sc.with_(seed=2))
    assert not np.allclose(a.d, b.d)


def test_user_scenario(circuit):
    sc = scenario_from_dict(dict(duration=2.0, rate=100.0, inputs={"e1": [{"step": {"time": 1.0, "value": 2.0}}],
                                                                  "e2": [{"ramp": {"start": 0.5, "slope": 1.0, "stop": 1.5}}]},
                                 faults={"e1": [{"start": 1.2, "end": 1.4, "signal": [{"constant": 0.5}]}]},
                                 noise={"std": 0.0}, disturbance={"amplitude": 0.0}), circuit)
    rec = run_plant(circuit, sc)
    t = rec.t
    assert np.allclose(rec.u[:, 0], np.where(t >= 1.0, 2.0, 0.0))
    assert np.allclose(rec.u[:, 1], np.clip(t, 0.5, 1.5) - 0.5)
    assert np.allclose(rec.f[:, 0], np.where((t >= 1.2) & (t <= 1.4), 0.5, 0.0))


@pytest.mark.parametrize("doc, where", [
    (dict(inputs={"e3": []}), "inputs"),
    (dict(inputs={"e1": [{"sine": {"amplitude": 1.0}}]}), "inputs.e1[0].sine"),
    (dict(inputs={"e1": [{"square": {}}]}), "inputs.e1[0]"),
    (dict(faults={"e1": [{"start": 2.0, "end": 1.0, "gain": 1.0}]}), "faults.e1[0]"),
    (dict(theta={"theta1": [{"constant": 2.0}]}), "theta.theta1"),
    (dict(rate=-1.0), "rate"),
    (dict(noise={"std": -0.1}), "noise.std"),
    (dict(seed=1.5), "seed"),
    (dict(initial_state=[0.0]), "initial_state"),
    (dict(durtion=1.0), "durtion"),
])
def test_bad_scenarios_name_the_field(circuit, doc, where):
    with pytest.raises(ScenarioError) as exc:
        scenario_from_dict(doc, circuit)
    assert exc.value.where.startswith(where), str(exc.value)
