"""The paper's assumptions A1-A5 and the conditions the design needs, each checked with a number.

Every check reports its name, whether it passed, the number it measured and the limit it was
compared with, so a failure says exactly what is wrong (e.g. "A1 (vertex 2): sigma_min(C F_2) =
0 <= 1e-09"). Ranks are decided by singular values against ``RANK_RTOL * max(1, sigma_max)``.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.linalg as sla

from .decoupling import RANK_RTOL, Decoupling, augmented_matrix, compute_decoupling, rank, sigma_min
from ..errors import AssumptionError, ModelError
from .model import PlantModel


@dataclass(frozen=True)
class Check:
    name: str  # e.g. "A1", "A2 (7)", "pencil"
    passed: bool | None  # None: informational (not a model property)
    value: float
    limit: float
    detail: str
    vertex: int | None = None  # 1-based vertex index where the check is per vertex
    fatal_error: type = AssumptionError

    def label(self) -> str:
        return self.name if self.vertex is None else f"{self.name} (vertex {self.vertex})"

    def line(self) -> str:
        status = {True: "ok  ", False: "FAIL", None: "info"}[self.passed]
        return f"  {status} {self.label():<34} {self.detail}"


@dataclass
class CheckReport:
    checks: list[Check] = field(default_factory=list)

    @property
    def failed(self) -> list[Check]:
        return [c for c in self.checks if c.passed is False]

    @property
    def ok(self) -> bool:
        return not self.failed

    def text(self) -> str:
        return "\n".join(c.line() for c in self.checks)

    def raise_if_failed(self) -> None:
        """Raise the error of the first failed check, naming it and its number."""
        if self.failed:
            first = self.failed[0]
            others = ", ".join(c.label() for c in self.failed[1:])
            more = f" (also failed: {others})" if others else ""
            raise first.fatal_error(first.detail + more, first.label())


def _tol(a: np.ndarray) -> float:
    s = np.linalg.svd(a, compute_uv=False) if a.size else np.zeros(1)
    return RANK_RTOL * max(1.0, float(s[0]) if s.size else 1.0)


def _rank_check(name: str, a: np.ndarray, want: int, what: str, vertex=None, fatal=AssumptionError) -> Check:
    s = np.linalg.svd(a, compute_uv=False) if a.size else np.zeros(0)
    tol = _tol(a)
    rk = int(np.sum(s > tol))
    smin = float(s[want - 1]) if 0 < want <= s.size else 0.0
    ok = rk >= want
    detail = f"rank {what} = {rk}, need {want}; sigma_{want} = {smin:.3g} (tol {tol:.1g})"
    return Check(name, ok, smin, tol, detail, vertex, fatal)


def _e_null_spaces(E: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Z, Y: bases of the right and left null spaces of E (the algebraic directions)."""
    return sla.null_space(E, rcond=RANK_RTOL), sla.null_space(E.T, rcond=RANK_RTOL)


def check_pencil(model: PlantModel) -> list[Check]:
    """Regular, index-1 pencil (E, A_i) at every vertex: Y^T A_i Z nonsingular, with Z, Y the
    right and left null spaces of E (index 0 when E is nonsingular)."""
    out = []
    E = model.E
    Z, Y = _e_null_spaces(E)
    rng = np.random.default_rng(0)
    for i, A in enumerate(model.polytope().A, start=1):
        if Z.shape[1] == 0:
            out.append(Check("pencil", True, 1.0, 0.0, "E nonsingular: an ODE (index 0)", i, ModelError))
            continue
        A22 = Y.T @ A @ Z
        s = np.linalg.svd(A22, compute_uv=False)
        tol = RANK_RTOL * max(1.0, float(np.linalg.norm(A, 2)))
        smin = float(s[-1])
        if smin > tol:
            out.append(Check("pencil", True, smin, tol,
                             f"regular, index 1: sigma_min(Y^T A_{i} Z) = {smin:.3g} > {tol:.1g}", i, ModelError))
            continue
        # not index 1: tell a singular pencil from a higher index one
        regular = any(
            sigma_min(s0 * E - A) > tol for s0 in rng.standard_normal(4) * 10 + 1j * rng.standard_normal(4) * 10
        )
        what = "index >= 2 (regular but not index 1)" if regular else "singular (det(sE - A) = 0 for all s)"
        out.append(Check("pencil", False, smin, tol,
                         f"pencil (E, A_{i}) is {what}: sigma_min(Y^T A_{i} Z) = {smin:.3g} <= {tol:.1g}", i, ModelError))
    return out


def check_pencil_inside_box(model: PlantModel, per_axis: int = 5, max_points: int = 4096) -> Check:
    """Index 1 inside the θ box, not only at its vertices: Y^T A(θ) Z is affine in θ, and an
    affine matrix can be singular inside a box whose corners are all fine (a(θ) = θ on
    [-1, 1]). Checked on a grid of ``per_axis`` points per parameter (seeded random points
    when that grid would exceed ``max_points``); the plant simulation needs it everywhere."""
    Z, Y = _e_null_spaces(model.E)
    if Z.shape[1] == 0 or model.A.is_constant:
        return Check("pencil (inside the theta box)", True, 1.0, 0.0, "A does not depend on theta or E is nonsingular",
                     None, ModelError)
    lo, hi = model.theta_lo, model.theta_hi
    if per_axis ** model.l <= max_points:
        axes = [np.linspace(a, b, per_axis) for a, b in zip(lo, hi)]
        thetas = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, model.l)
    else:
        thetas = np.random.default_rng(0).uniform(lo, hi, size=(max_points, model.l))
    A = model.A.at(thetas)  # (N, n, n)
    s = np.linalg.svd(Y.T @ A @ Z, compute_uv=False)[:, -1]
    k = int(np.argmin(s))
    tol = RANK_RTOL * max(1.0, float(np.max(np.linalg.norm(A, 2, axis=(1, 2)))))
    where = ", ".join(f"{p.name} = {v:.4g}" for p, v in zip(model.parameters, thetas[k]))
    ok = bool(s[k] > tol)
    detail = (f"index 1 at {len(thetas)} points of the box: min sigma_min(Y^T A(theta) Z) = {s[k]:.3g} at {where}"
              if ok else f"the pencil (E, A(theta)) is not index 1 inside the box at {where}: "
              f"sigma_min(Y^T A(theta) Z) = {s[k]:.3g} <= {tol:.1g} (the vertices alone do not show it)")
    return Check("pencil (inside the theta box)", ok, float(s[k]), tol, detail, None, ModelError)


def check_a2_observability(model: PlantModel) -> list[Check]:
    """(7): rank [sE - A_i; C] = n at every finite generalized eigenvalue s of (A_i, E)."""
    out = []
    E, C = model.E, model.C
    for i, A in enumerate(model.polytope().A, start=1):
        alpha, beta = sla.eigvals(A, E, homogeneous_eigvals=True)
        finite = np.abs(beta) > 1e-10 * np.maximum(1.0, np.abs(alpha))
        worst, worst_s = np.inf, None
        for s0 in alpha[finite] / beta[finite]:
            M = np.vstack([s0 * E - A, C])
            v = sigma_min(M)
            if v < worst:
                worst, worst_s = v, s0
        if worst_s is None:
            out.append(Check("A2 (7)", True, np.inf, 0.0, "no finite eigenvalue", i))
            continue
        tol = RANK_RTOL * max(1.0, float(np.linalg.norm(np.vstack([A, C]), 2)), abs(worst_s))
        out.append(Check("A2 (7)", worst > tol, worst, tol,
                         f"min over eigenvalues s of sigma_min([sE - A_{i}; C]) = {worst:.3g} at s = {worst_s:.4g} (tol {tol:.1g})", i))
    return out


_AUTO = object()


def run_checks(model: PlantModel, dec: Decoupling | None = _AUTO) -> CheckReport:
    """Every check the design needs, each with the number it measured.

    Parameters
    ----------
    model : PlantModel
    dec : Decoupling or None, optional
        T1, T2, S (``compute_decoupling``); computed when not given. None skips the checks that
        need them (when (27) has no solution, A5 reports why).

    Returns
    -------
    CheckReport
        ``.ok``, ``.failed``, ``.text()``; ``.raise_if_failed()`` raises the first failure as
        ModelError (the pencil: the model is unusable) or AssumptionError.
    """
    if dec is _AUTO:
        try:
            dec = compute_decoupling(model)
        except AssumptionError:
            dec = None
    rep = CheckReport()
    rep.checks += check_pencil(model)
    if all(c.passed for c in rep.checks):
        rep.checks.append(check_pencil_inside_box(model))
    poly = model.polytope()
    n, m, pf, q = model.n, model.m, model.pf, model.q  # p of A1, A4 and (35) is the number of fault channels
    for i, F in enumerate(poly.F, start=1):
        c1 = _rank_check("A1", model.C @ F, pf, f"C F_{i}", i)
        c2 = _rank_check("A1", F, pf, f"F_{i}", i)
        rep.checks.append(c1 if c1.passed is False or c2.passed else c2)
    rep.checks += check_a2_observability(model)
    rep.checks.append(_rank_check("A2 (8)", np.vstack([model.E, model.C]), n, "[E; C]"))
    rep.checks.append(Check("A3", None, np.nan, np.nan,
                            "bounded fault and fault rate: a property of the fault signal, not of the model"))
    what = "p_f" if pf != model.p else "p"
    rep.checks.append(Check("A4", pf + q <= m, float(pf + q), float(m),
                            f"{what} + q = {pf} + {q} = {pf + q}, m = {m}" + (
                                "" if pf + q <= m else " (monitor fewer actuators: fault channels in labels.faults)")))
    rh = rank(model.H)
    rep.checks.append(_rank_check("A5", augmented_matrix(model), n + rh, "[[E, 0], [C, H]]"))
    if model.q and rh < q:
        rep.checks.append(Check("H full column rank", False, float(rh), float(q),
                                f"rank H = {rh} < q = {q}: a disturbance direction is invisible in y; merge columns of H and R"))
    if dec is None:
        return rep
    for i, F in enumerate(poly.F, start=1):
        rep.checks.append(_rank_check("rank(S C F) = p_f", dec.S @ model.C @ F, pf, f"S C F_{i}", i))
    for i, F in enumerate(poly.F, start=1):
        c = _rank_check("fault-blindness", dec.T1 @ F, pf, f"T1 F_{i}", i)
        if not c.passed:
            c = Check(c.name, False, c.value, c.limit,
                      c.detail + f" - the observer is blind to faults with this T1 ({dec.t1_method})", i)
        rep.checks.append(c)
    rel = dec.t1f_residual
    rep.checks.append(Check("T1 F = F", None, rel, 1e-9,
                            "T1 F_i = F_i: M_i = 0, unbiased fault estimate" if rel < 1e-9 else
                            f"T1 F_i != F_i (relative {rel:.3g}): f_hat tends to F^+ T1 F f, a bias"))
    # the intra-sample output model needs T1 E injective on range(E)
    rE = rank(model.E)
    rT = rank(dec.T1 @ model.E)
    rep.checks.append(Check("T1 E injective on range E", None, float(rT), float(rE),
                            "exact intra-sample output model available" if rT == rE else
                            f"rank T1 E = {rT} < rank E = {rE}: intra-sample output model is a least-squares fit"))
    return rep
