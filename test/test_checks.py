"""Each assumption, violated by a minimal model, fails by name with its number."""
import pytest

from apo_ros.core.checks import check_pencil, check_pencil_inside_box, run_checks
from apo_ros.core.decoupling import compute_decoupling
from apo_ros.core.design import ApoOptions, design_apo
from apo_ros.errors import AssumptionError, DesignError, ModelError
from conftest import small_model


def test_circuit_passes_every_check(circuit):
    rep = run_checks(circuit, compute_decoupling(circuit))
    assert rep.ok, rep.text()
    names = {c.name for c in rep.checks}
    for name in ("pencil", "A1", "A2 (7)", "A2 (8)", "A4", "A5", "rank(S C F) = p_f", "fault-blindness"):
        assert name in names
    assert all(c.vertex for c in rep.checks if c.name in ("pencil", "A1", "A2 (7)"))


def test_small_model_passes(tmp_path):
    m = small_model()
    assert run_checks(m, compute_decoupling(m)).ok


VIOLATIONS = {
    "A1": dict(B=[[0.0], [0.0]]),
    "A2 (7)": dict(A=[[-1.0, 0.0], [0.0, -2.0]], C=[[1.0, 0.0], [1.0, 0.0], [1.0, 0.0]]),
    "A2 (8)": dict(E=[[1.0, 0.0], [0.0, 0.0]], A=[[-1.0, 1.0], [0.0, -1.0]], C=[[1.0, 0.0], [1.0, 0.0], [1.0, 0.0]]),
    "A4": dict(C=[[1.0, 0.0], [0.0, 1.0]], H=[[1.0, 0.0], [0.0, 1.0]], R=[[0.0, 0.0], [1.0, 0.0]]),
    "A5": dict(E=[[1.0, 0.0], [0.0, 0.0]], A=[[-1.0, 1.0], [0.0, -1.0]], C=[[0.0, 1.0], [0.0, 1.0], [1.0, 0.0]],
               H=[[1.0], [1.0], [0.0]]),
    "rank(S C F) = p_f": dict(C=[[1.0, 0.0], [0.0, 1.0], [1.0, 1.0]], H=[[1.0], [0.0], [1.0]]),
}


@pytest.mark.parametrize("name", sorted(VIOLATIONS))
def test_each_violation_is_reported_by_name(name):
    m = small_model(**VIOLATIONS[name])
    with pytest.raises(AssumptionError) as exc:
        design_apo(m, ApoOptions())
    assert exc.value.where.startswith(name), str(exc.value)
    # the failing check carries the number it measured
    assert any(ch in str(exc.value) for ch in "0123456789")


def test_pinv_T1_is_refused_as_fault_blind(circuit):
    dec = compute_decoupling(circuit, "pinv")
    assert abs(dec.T1 @ circuit.polytope().F[0]).max() < 1e-12  # erratum 2: T1 F = 0
    with pytest.raises(AssumptionError, match="blind to faults") as exc:
        design_apo(circuit, ApoOptions(t1_method="pinv"))
    assert exc.value.where.startswith("fault-blindness")


def test_fault_preserving_T1_is_the_notes_choice(circuit):
    import numpy as np

    dec = compute_decoupling(circuit)
    expect = np.array([[1, 0, 0, 0], [0, 1, 0, 0], [1, -1, 1, 0], [1, 0, 0, 1]], float)
    assert np.allclose(dec.T1, expect, atol=1e-12)
    assert dec.t1f_residual < 1e-12


@pytest.mark.parametrize("E, A, what", [
    ([[1.0, 0.0], [0.0, 0.0]], [[-1.0, 0.0], [0.0, 0.0]], "singular"),
    ([[0.0, 1.0], [0.0, 0.0]], [[1.0, 0.0], [0.0, 1.0]], "index >= 2"),
])
def test_bad_pencils(E, A, what):
    m = small_model(E=E, A=A)
    with pytest.raises(ModelError, match=what) as exc:
        design_apo(m, ApoOptions())
    assert exc.value.where.startswith("pencil")


def test_pencil_singular_inside_the_box_but_not_at_its_corners_is_refused():
    """A22(theta) = theta on [-1, 1]: index 1 at both vertices, singular at theta = 0."""
    m = small_model(E=[[1.0, 0.0], [0.0, 0.0]], A={"constant": [[-1.0, 0.5], [0.3, 0.0]], "th": [[0.0, 0.0], [0.0, 1.0]]},
                    parameters=[{"name": "th", "min": -1.0, "max": 1.0}])
    assert all(c.passed for c in check_pencil(m))  # the vertices alone do not show it
    with pytest.raises(ModelError, match="not index 1 inside the box at th = 0") as exc:
        design_apo(m, ApoOptions())
    assert exc.value.where == "pencil (inside the theta box)"
    # shifted so that it is singular only outside the box: accepted by this check
    ok = small_model(E=[[1.0, 0.0], [0.0, 0.0]], A={"constant": [[-1.0, 0.5], [0.3, -2.0]], "th": [[0.0, 0.0], [0.0, 1.0]]},
                     parameters=[{"name": "th", "min": -1.0, "max": 1.0}])
    assert check_pencil_inside_box(ok).passed


def test_infeasible_lmi_is_a_clear_design_error():
    # x2 is unstable and seen only through y2, which S removes with the disturbance: no observer
    m = small_model(A=[[-1.0, 0.0], [0.0, 1.0]], C=[[1.0, 0.0], [0.0, 1.0]], H=[[0.0], [1.0]], R=[[0.0], [0.0]])
    assert run_checks(m, compute_decoupling(m)).ok
    with pytest.raises(DesignError, match="infeasible|failed") as exc:
        design_apo(m, ApoOptions())
    assert exc.value.where == "LMI"
