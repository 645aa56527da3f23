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


def test_fault_preserving_T1_is_the_notes_choice_up_to_the_scale_of_the_algebraic_rows(circuit):
    """NOTES erratum 2: T1 = [[1,0,0,0],[0,1,0,0],[1,-1,1,0],[1,0,0,1]] has T1 F = F in the model's own
    units. T1 is now chosen in balanced units (core.scaling), where T1 F = F; back in the model's units
    that is the NOTES' T1 with its columns on the algebraic rows (3, 4: E zeroes them) scaled - the same
    T1 E, a multiple of the same algebraic equations in T1 A, fault directions T1 F of full rank."""
    import numpy as np

    dec = compute_decoupling(circuit)
    notes = np.array([[1, 0, 0, 0], [0, 1, 0, 0], [1, -1, 1, 0], [1, 0, 0, 1]], float)
    scale = dec.T1[[2, 3], [2, 3]]
    assert np.all(scale > 0)
    assert np.allclose(dec.T1, notes @ np.diag([1.0, 1.0, *scale]), atol=1e-12)
    assert np.allclose(dec.T1 @ circuit.E, notes @ circuit.E, atol=1e-12)
    assert dec.t1f_residual < 1e-12  # T1 F = F in balanced units
    bal = dec.balanced
    assert np.allclose(bal.T1 @ bal.T1 @ dec.scaling.model(circuit).polytope().F[0],
                       bal.T1 @ dec.scaling.model(circuit).polytope().F[0], atol=1e-12)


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


def test_an_unobservable_error_mode_is_named_before_the_lmi():
    # x2 is unstable and seen only through y2, which S removes with the disturbance: no observer.
    # The LMI used to fail on it ("infeasible"); the invariant-zero check names the mode and the state.
    m = small_model(A=[[-1.0, 0.0], [0.0, 1.0]], C=[[1.0, 0.0], [0.0, 1.0]], H=[[0.0], [1.0]], R=[[0.0], [0.0]])
    rep = run_checks(m, compute_decoupling(m))
    assert [c.label() for c in rep.failed] == ["invariant zeros (vertex 1)"]
    assert "unobservable mode at s = 1" in rep.failed[0].detail and "measure x2" in rep.failed[0].detail
    with pytest.raises(AssumptionError, match="x2") as exc:
        design_apo(m, ApoOptions())
    assert exc.value.where.startswith("invariant zeros")
    assert exc.value.checks is not None and len(exc.value.checks.checks) > 10  # every check, for printing


def test_an_infeasible_lmi_says_where_and_what_to_try(circuit):
    """Raw knobs the LMI cannot meet: a DesignError naming the LMI, the checks that passed and a
    diagnosis per vertex."""
    with pytest.raises(DesignError) as exc:
        design_apo(circuit, ApoOptions(sigma=1e-6, gain_scale=1.0))
    assert exc.value.where == "LMI" and exc.value.checks.ok
    assert "infeasible at vertex 1" in exc.value.details and "try --sigma" in exc.value.details
