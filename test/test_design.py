"""Theorem 1 with Clarabel: the circuit verifies independently; wrong gains are rejected."""
import copy

import numpy as np
import pytest

from apo_ros.sim import paper
from apo_ros.core.decoupling import compute_decoupling
from apo_ros.core.design import ApoOptions, design_apo, verify_apo, verify_printed_gains
from apo_ros.core.observer_gains import bandwidth, error_dynamics, fault_response
from apo_ros.errors import ParameterError, DesignError
from apo_ros.core.model import AffineMatrix
from apo_ros.core.observer import ObserverCore
from apo_ros.sim.scenario import load_scenario, run_plant


def test_circuit_design_verifies(circuit, apo_design):
    res = apo_design
    assert res.solver["name"] == "CLARABEL" and res.solver["status"] == "optimal"
    assert res.verification.ok, res.verification.text()
    g, m = res.gains, res.gains.record["margins"]
    assert m["xi_max_eig"] < 0 and m["n_max_real_eig"] < 0 and m["q_min_eig"] >= 1 - 1e-6
    names = [n for n, _, _ in res.verification.items]
    for i in range(1, 5):
        assert f"Xi_{i} negative definite" in names and f"N_{i} Hurwitz" in names
    for eq in ("(15)", "(16)", "(17)", "(18)", "(19)", "(20)"):
        assert f"decoupling {eq}" in names
    # (34) and (35) hold to rounding
    Q = g.record["Q"]
    SC = g.S @ g.C
    poly = circuit.polytope()
    for i in range(g.h):
        assert np.abs(g.F[i].T @ Q - g.U[i] @ SC).max() < 1e-9 * np.abs(Q).max()
        assert np.abs(g.K[i] @ circuit.H + g.T1 @ poly.R[i]).max() < 1e-12


def test_verification_is_independent_and_catches_a_bad_solution(circuit, apo_design):
    g = copy.deepcopy(apo_design.gains)
    Q = g.record["Q"]
    W = Q @ g.K
    opts = ApoOptions()
    assert verify_apo(circuit, g, Q, W, opts, g.sigma).ok
    # a Q that is not a certificate: Xi fails, and says which vertex
    ver = verify_apo(circuit, g, -Q, W, opts, g.sigma)
    assert not ver.ok and any(n.startswith("Xi_") for n, _, _ in ver.failures)
    # gains that destabilise N_2
    g.N[1] = g.N[1] + 100 * np.eye(4)
    ver = verify_apo(circuit, g, Q, W, opts, g.sigma)
    assert ("N_2 Hurwitz", False) in [(n, ok) for n, ok, _ in ver.items]
    with pytest.raises(DesignError, match="N_2 is unstable"):
        ver.raise_if_failed()


def test_papers_printed_gains_are_rejected_naming_the_unstable_N(circuit):
    """Erratum 3: with the printed K_2..K_4, N_i has eigenvalues with positive real part."""
    # with the paper's own T1 (28): N_2, N_3, N_4 unstable, +0.045 .. +0.176
    ver = verify_printed_gains(circuit, compute_decoupling(circuit, "pinv"), paper.K, paper.U)
    with pytest.raises(DesignError, match=r"N_2 is unstable"):
        ver.raise_if_failed("paper")
    worst = {n: float(d.split("= ")[1].split(":")[0]) for n, ok, d in ver.items if n.endswith("Hurwitz")}
    assert worst["N_1 Hurwitz"] < 0
    for i in (2, 3, 4):
        assert 0.04 < worst[f"N_{i} Hurwitz"] < 0.18
    # the printed U has rows almost proportional to H^T: U S ~ 0, no fault gain (with any T1)
    assert any(n.startswith("fault gain") for n, ok, _ in ver.failures)
    ver = verify_printed_gains(circuit, compute_decoupling(circuit), paper.K, paper.U)
    assert any(n.startswith("fault gain") for n, ok, _ in ver.failures)


def test_printed_order_R_breaks_decoupling(circuit):
    """Erratum 1: an observer designed with the R_i in the printed order is not decoupled from d."""
    wrong = copy.copy(circuit)
    terms = circuit.R.terms.copy()
    terms[1:] *= -1  # R(-theta): exactly the printed vertex order on this symmetric box
    object.__setattr__(wrong, "R", AffineMatrix(terms))
    object.__setattr__(wrong, "_cache", {})
    assert np.allclose(wrong.polytope().R, paper.R)
    sc = load_scenario(None, circuit).without_faults().with_(duration=3.0)
    rec = run_plant(circuit, sc)  # the true plant
    sel = rec.t > 1.0
    out = {}
    for name, model in (("right", circuit), ("printed", wrong)):
        g = design_apo(model, ApoOptions()).gains
        _, R, _ = ObserverCore(g, "exact").run(rec.t_ns, rec.u, rec.y, rec.theta)
        out[name] = np.abs(R[sel]).max()
    assert out["right"] < 1e-12
    assert out["printed"] > 1e-3


def test_relaxed_equalities_remark1(circuit):
    res = design_apo(circuit, ApoOptions(equalities="relaxed"))
    assert res.verification.ok, res.verification.text()
    assert res.gains.record["margins"]["eta"] < 1e-5


def test_gain_scale_sets_the_fault_estimation_speed(circuit):
    """The knob means the same after normalisation: more gain, faster f_hat, more noise in it."""
    sc = load_scenario(None, circuit).without_faults().with_(noise_std=0.01, duration=4.0, seed=11)
    rec = run_plant(circuit, sc)
    sel = rec.t > 1.0
    rows = []
    for gs in (2.0, 10.0, 50.0):
        g = design_apo(circuit, ApoOptions(gain_scale=gs)).gains
        bw = bandwidth(g, 0)
        err = np.abs(1 - fault_response(g, 0, 2.5))
        _, _, fh = ObserverCore(g, "vertex").run(rec.t_ns, rec.u, rec.y, rec.theta)
        rows.append((bw.min(), err.max(), np.sqrt(np.mean(fh[sel] ** 2))))
    bws, errs, noise = zip(*rows)
    assert bws[0] < bws[1] < bws[2]
    assert errs[0] > errs[1] > errs[2]
    assert noise[0] < noise[1] < noise[2]


def test_error_dynamics_are_stable(apo_design, pipo_design):
    for g in (apo_design.gains, pipo_design.gains):
        for i in range(g.h):
            assert np.linalg.eigvals(error_dynamics(g, i)).real.max() < 0


def test_pipo_design_verifies(pipo_design):
    assert pipo_design.verification.ok, pipo_design.verification.text()
    assert pipo_design.gains.kind == "pipo"


def test_bad_options_name_the_option(circuit):
    for kw, name in ((dict(sigma=-1.0), "sigma"), (dict(gamma=(1.0,)), "gamma"), (dict(solver="NOPE"), "solver")):
        with pytest.raises(ParameterError) as exc:  # a bad argument (exit 2), not a failed design
            design_apo(circuit, ApoOptions(**kw))
        assert name in exc.value.where


def test_eliminated_formulation_verifies_and_keeps_the_margin(circuit):
    """The projection-lemma form (LMIs in Q alone, then one LMI per vertex for W~_i) gives gains
    that pass the same independent verification; the balanced Xi_i <= -margin/2 it imposes
    means Xi_i <= -margin / (2 sigma) unbalanced."""
    opts = ApoOptions(formulation="eliminated")
    res = design_apo(circuit, opts)
    assert res.verification.ok, res.verification.text()
    assert res.tuning.mode == "classic" and "joint formulation" in res.tuning.note
    sigma = float(np.max(res.gains.sigma))
    assert res.gains.record["margins"]["xi_max_eig"] <= -0.5 * opts.margin / sigma * (1 - 1e-6)
    with pytest.raises(ParameterError, match="formulation"):
        design_apo(circuit, ApoOptions(formulation="eliminated", equalities="relaxed"))
