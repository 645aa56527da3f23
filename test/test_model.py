"""Model file: vertices and weights built from the affine model, validation naming the field."""
import numpy as np
import pytest
import yaml

from apo_ros.sim import paper
from apo_ros.errors import ModelError
from apo_ros.core.model import load_model, model_from_dict
from conftest import edited


def test_circuit_dimensions(circuit):
    assert (circuit.n, circuit.m, circuit.p, circuit.q, circuit.l, circuit.h) == (4, 3, 2, 1, 2, 4)
    assert circuit.labels.inputs == ("e1", "e2")


def test_vertices_match_the_printed_A_and_reversed_R(circuit):
    poly = circuit.polytope()
    # the printed A_i, to the paper's 2-decimal rounding
    assert np.abs(poly.A - paper.A).max() < 0.0077 + 1e-12
    # erratum 1: the printed R_i are the affine R_4, R_3, R_2, R_1
    assert np.allclose(poly.R, paper.R[::-1])
    assert not np.allclose(poly.R, paper.R)


def test_rho_is_the_papers_weighting(circuit):
    th1, th2 = 0.13, -0.42
    expect = [(th1 + 0.5) * (th2 + 1) / 2, (th1 + 0.5) * (1 - th2) / 2,
              (0.5 - th1) * (th2 + 1) / 2, (0.5 - th1) * (1 - th2) / 2]
    assert np.allclose(circuit.rho(np.array([th1, th2])), expect)


def test_rho_reproduces_the_affine_matrices(circuit):
    rng = np.random.default_rng(3)
    poly = circuit.polytope()
    for theta in rng.uniform(circuit.theta_lo, circuit.theta_hi, (20, 2)):
        rho = circuit.rho(theta)
        assert rho.min() >= 0 and abs(rho.sum() - 1) < 1e-14
        for aff, vert in ((circuit.A, poly.A), (circuit.R, poly.R), (circuit.B, poly.B)):
            assert np.allclose(np.tensordot(rho, vert, 1), aff.at(theta), atol=1e-12)
    # vectorised form equals the single-theta form
    th = rng.uniform(circuit.theta_lo, circuit.theta_hi, (5, 2))
    assert np.allclose(circuit.rho(th), [circuit.rho(t) for t in th])


def test_expressions_and_constants(circuit):
    assert circuit.A.terms[0][0, 2] == pytest.approx(3 / 0.3)
    assert circuit.A.terms[1][0, 0] == pytest.approx(-1 / 0.3)


@pytest.mark.parametrize("change, where", [
    (dict(C=[[1.0, 0.0, 0.0], [0.0, 1.0, 1.0], [0.0, 0.0, 0.0]]), "C"),          # wrong shape
    (dict(E=[[1.0, 0.0, 0.0, 0.0], [0.0, float("nan"), 0.0, 0.0], [0.0] * 4, [0.0] * 4]), "E[1][1]"),
    (dict(H=[[2.0], [1.0]]), "H"),
    (dict(B=[[0.0, 0.0], [0.0, 0.0], [1.0, 0.0]]), "B"),
    (dict(R={"constant": [[0.0], [0.0], [0.7], [0.2]], "theta3": [[0.0]] * 4}), "R"),
    (dict(A={"theta1": [[0.0] * 4] * 4}), "A"),
    (dict(E="identity"), "E"),
    (dict(parameters=[{"name": "theta1", "min": 1.0, "max": -1.0}]), "parameters[0]"),
    (dict(parameters=[{"name": "theta1", "min": 0.0}]), "parameters[0]"),
    (dict(E=None), "E"),
    (dict(bogus=1), "bogus"),
    (dict(constants={"L1": "1/0"}), "constants.L1"),
    (dict(constants={"L1": "__import__('os')"}), "constants.L1"),
    (dict(constants={"L1": "nope + 1"}), "constants.L1"),
])
def test_bad_model_names_the_field(circuit_doc, change, where):
    with pytest.raises(ModelError) as exc:
        model_from_dict(edited(circuit_doc, **change), "bad")
    assert exc.value.where.startswith(where), str(exc.value)


def test_load_errors_name_the_file(tmp_path):
    bad = tmp_path / "m.yaml"
    bad.write_text("E: [[1.0, 0.0]\n")
    with pytest.raises(ModelError, match=str(bad)):
        load_model(bad)
    with pytest.raises(ModelError, match="not found"):
        load_model(tmp_path / "missing.yaml")
    bad.write_text("!!python/object/apply:os.system ['true']\n")
    with pytest.raises(ModelError, match="not valid YAML"):
        load_model(bad)


def test_model_file_round_trips_through_yaml(circuit_doc, tmp_path):
    path = tmp_path / "c.yaml"
    path.write_text(yaml.safe_dump(circuit_doc))
    m = load_model(path)
    assert np.allclose(m.polytope().A, load_model("config/circuit.yaml").polytope().A)


@pytest.mark.parametrize("l", [1, 2, 4, 5, 6])
def test_the_run_time_blend_is_the_models_rho(l):
    """The observer (which has only the gains) blends its vertices with the weights the model
    builds the vertices with, for the float path (l <= 4) and the numpy paths."""
    from apo_ros.core.observer import blend_weights, blend_weights_many

    rng = np.random.default_rng(l)
    lo = -rng.uniform(0.5, 2, l)
    hi = rng.uniform(0.5, 2, l)
    model = model_from_dict(dict(E=[[1.0]], A={"constant": [[-1.0]], **{f"t{j}": [[0.1]] for j in range(l)}},
                                 B=[[1.0]], C=[[1.0], [2.0]], parameters=[{"name": f"t{j}", "min": float(lo[j]),
                                                                          "max": float(hi[j])} for j in range(l)]))
    th = rng.uniform(lo, hi, size=(20, l))
    want = model.rho(th)
    assert np.allclose(blend_weights_many(th, lo, hi), want, rtol=0, atol=1e-14)
    assert np.allclose([blend_weights(t, lo, hi) for t in th], want, rtol=0, atol=1e-14)
