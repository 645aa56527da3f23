"""The paper's assumptions A1-A5 and the conditions the design needs, each checked with a number.

Every check reports its name, whether it passed, the number it measured and the limit it was
compared with; a failure also names the states, inputs, outputs or disturbances it concerns and
says what would change it (e.g. "A1 (vertex 1): rank C F_1 = 1, need 2 - the fault combination
T_l enters only w_l, which no output sees: measure w_l, or drop T_l from labels.faults").

The checks run on the model in balanced units (core.scaling), so a model gets the same verdict
whatever units it is written in; the numbers printed are those of the balanced model (unit-free,
comparable with the relative tolerance RANK_RTOL). Ranks are decided by singular values
against ``RANK_RTOL * max(1, sigma_max)``.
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
        """Raise the error of the first failed check, naming it and its number, with the names of
        the others; the exception carries this report as ``.checks`` (for printing them all)."""
        if self.failed:
            first = self.failed[0]
            others = ", ".join(c.label() for c in self.failed[1:])
            more = f" (also failed: {others})" if others else ""
            exc = first.fatal_error(first.detail + more, first.label())
            exc.checks = self
            raise exc


# ----------------------------------------------------------------------------------------------
# naming directions


def describe(v: np.ndarray, names, rel: float = 0.3) -> str:
    """A direction in words: its entries of at least ``rel`` times the largest, e.g. 'w_l' or
    '0.71 i1 - 0.71 i4' (signs and weights only when more than one entry counts)."""
    v = np.real_if_close(np.asarray(v))
    if np.iscomplexobj(v):
        v = np.abs(v)
    a = np.abs(v)
    if not a.size or a.max() == 0:
        return "(none)"
    v = v / a.max() * (1 if v[np.argmax(a)] > 0 else -1)
    keep = [k for k in np.argsort(-a) if a[k] >= rel * a.max()]
    if len(keep) == 1:
        return str(names[keep[0]])
    parts = []
    for k in keep:
        c = float(v[k])
        parts.append(("- " if c < 0 else "+ ") + (f"{abs(c):.2g} " if abs(abs(c) - 1) > 0.05 else "") + str(names[k]))
    out = " ".join(parts)
    return out[2:] if out.startswith("+ ") else out


def names_of(v: np.ndarray, names, rel: float = 0.3) -> list[str]:
    a = np.abs(np.asarray(v))
    if not a.size or a.max() == 0:
        return []
    return [str(names[k]) for k in np.argsort(-a) if a[k] >= rel * a.max()]


def _or(items) -> str:
    items = list(items)
    return items[0] if len(items) == 1 else ", ".join(items[:-1]) + " or " + items[-1]


# ----------------------------------------------------------------------------------------------
# the checks (on the balanced model; ``sc`` maps directions back to the user's units)


def _tol(a: np.ndarray) -> float:
    s = np.linalg.svd(a, compute_uv=False) if a.size else np.zeros(1)
    return RANK_RTOL * max(1.0, float(s[0]) if s.size else 1.0)


def _rank_check(name: str, a: np.ndarray, want: int, what: str, vertex=None, fatal=AssumptionError,
                explain=None) -> Check:
    """rank a >= want; on failure ``explain(v)`` (v: a right null direction of a) says what it means."""
    if a.size:
        _, s, vt = np.linalg.svd(a)
    else:
        s, vt = np.zeros(0), np.zeros((0, a.shape[1]))
    tol = _tol(a)
    rk = int(np.sum(s > tol))
    smin = float(s[want - 1]) if 0 < want <= s.size else 0.0
    ok = rk >= want
    detail = f"rank {what} = {rk}, need {want}; sigma_{want} = {smin:.3g} (tol {tol:.1g})"
    if not ok and explain is not None and a.shape[1]:
        null = vt[-1] if rk < a.shape[1] else vt[min(want, vt.shape[0]) - 1]
        detail += " - " + explain(null)
    return Check(name, ok, smin, tol, detail, vertex, fatal)


def _e_null_spaces(E: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Z, Y: bases of the right and left null spaces of E (the algebraic directions)."""
    return sla.null_space(E, rcond=RANK_RTOL), sla.null_space(E.T, rcond=RANK_RTOL)


def check_pencil(model: PlantModel, dx: np.ndarray | None = None) -> list[Check]:
    """Regular, index-1 pencil (E, A_i) at every vertex: Y^T A_i Z nonsingular, with Z, Y the
    right and left null spaces of E (index 0 when E is nonsingular)."""
    out = []
    E = model.E
    states = model.labels.states
    dx = np.ones(model.n) if dx is None else dx
    Z, Y = _e_null_spaces(E)
    rng = np.random.default_rng(0)
    for i, A in enumerate(model.polytope().A, start=1):
        if Z.shape[1] == 0:
            out.append(Check("pencil", True, 1.0, 0.0, "E nonsingular: an ODE (index 0)", i, ModelError))
            continue
        A22 = Y.T @ A @ Z
        _, s, vt = np.linalg.svd(A22)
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
        alg = describe(dx * (Z @ vt[-1]), states)
        out.append(Check("pencil", False, smin, tol,
                         f"pencil (E, A_{i}) is {what}: sigma_min(Y^T A_{i} Z) = {smin:.3g} <= {tol:.1g} - the "
                         f"algebraic equations do not determine the algebraic state {alg}: every algebraic state must "
                         "appear in an algebraic row of A that fixes it (or be a differential state)", i, ModelError))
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
              f"sigma_min(Y^T A(theta) Z) = {s[k]:.3g} <= {tol:.1g} (the vertices alone do not show it) - narrow "
              "the box of the parameters so that the algebraic equations stay solvable")
    return Check("pencil (inside the theta box)", ok, float(s[k]), tol, detail, None, ModelError)


def check_a2_observability(model: PlantModel, dx: np.ndarray | None = None) -> list[Check]:
    """(7): rank [sE - A_i; C] = n at every finite generalized eigenvalue s of (A_i, E)."""
    out = []
    E, C = model.E, model.C
    states = model.labels.states
    dx = np.ones(model.n) if dx is None else dx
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
        detail = (f"min over eigenvalues s of sigma_min([sE - A_{i}; C]) = {worst:.3g} at s = {worst_s:.4g} "
                  f"(tol {tol:.1g})")
        if worst <= tol:
            v = np.linalg.svd(np.vstack([worst_s * E - A, C]))[2][-1].conj()
            who = names_of(dx * np.abs(v), states)
            detail += (f" - the mode s = {worst_s:.4g} lives in {describe(dx * np.abs(v), states)}, which no output "
                       f"sees: measure {_or(who)} (or a signal that depends on it)")
        out.append(Check("A2 (7)", worst > tol, worst, tol, detail, i))
    return out


_AUTO = object()


def run_checks(model: PlantModel, dec: Decoupling | None = _AUTO) -> CheckReport:
    """Every check the design needs, each with the number it measured, on the model in balanced
    units (module docstring).

    Parameters
    ----------
    model : PlantModel
        In the user's units.
    dec : Decoupling or None, optional
        T1, T2, S (``compute_decoupling``); computed when not given. None skips the checks that
        need them (when (27) has no solution, A5 reports why).

    Returns
    -------
    CheckReport
        ``.ok``, ``.failed``, ``.text()``; ``.raise_if_failed()`` raises the first failure as
        ModelError (the pencil: the model is unusable) or AssumptionError.
    """
    from .scaling import balance

    if dec is _AUTO:
        try:
            dec = compute_decoupling(model)
        except AssumptionError:
            dec = None
    user = model
    model, sc = balance(user)
    dx, df, dd = sc.dx, sc.df, sc.dd
    lab = user.labels
    states, faults, dist = lab.states, lab.faults, lab.disturbances
    decb = dec.balanced if dec is not None and dec.balanced is not None else dec
    rep = CheckReport()
    rep.checks += check_pencil(model, dx)
    if all(c.passed for c in rep.checks):
        rep.checks.append(check_pencil_inside_box(model))
    poly = model.polytope()
    n, m, pf, q = model.n, model.m, model.pf, model.q  # p of A1, A4 and (35) is the number of fault channels

    def unseen(i):  # a fault combination whose effect C does not see
        def explain(v):
            fw = names_of(df * v, faults)
            where = names_of(dx * (poly.F[i] @ v), states)
            return (f"the fault on {describe(df * v, faults)} enters only {', '.join(where) or 'nothing'}, which no "
                    f"output sees: measure {_or(where)} or drop {_or(fw)} from labels.faults") if where else \
                   f"the fault on {describe(df * v, faults)} enters nothing"
        return explain

    def same_way(v):
        return (f"the fault channels {describe(df * v, faults)} enter the same way: merge them or drop one from "
                "labels.faults")

    for i, F in enumerate(poly.F, start=1):
        c1 = _rank_check("A1", model.C @ F, pf, f"C F_{i}", i, explain=unseen(i - 1))
        c2 = _rank_check("A1", F, pf, f"F_{i}", i, explain=same_way)
        rep.checks.append(c1 if c1.passed is False or c2.passed else c2)
    rep.checks += check_a2_observability(model, dx)

    def algebraic_unseen(v):
        who = names_of(dx * v, states)
        return (f"{describe(dx * v, states)} is neither a differential state nor seen by an output: measure "
                f"{_or(who)} (directly, or a combination C tells apart from the rest)")

    rep.checks.append(_rank_check("A2 (8)", np.vstack([model.E, model.C]), n, "[E; C]", explain=algebraic_unseen))
    rep.checks.append(Check("A3", None, np.nan, np.nan,
                            "bounded fault and fault rate: a property of the fault signal, not of the model"))
    what = "p_f" if pf != user.p else "p"
    rep.checks.append(Check("A4", pf + q <= m, float(pf + q), float(m),
                            f"{what} + q = {pf} + {q} = {pf + q}, m = {m}" + (
                                "" if pf + q <= m else
                                f" - {pf + q - m} more output(s) needed: add sensors, monitor fewer actuators "
                                "(labels.faults) or merge disturbance columns of H and R")))
    rh = rank(model.H)

    def a5_explain(v):
        xs, ds = v[:n], v[n:]
        if np.linalg.norm(ds) < 1e-6 * np.linalg.norm(v):
            return algebraic_unseen(xs)
        return (f"the disturbance {describe(dd * ds, dist)} can hide {describe(dx * xs, states)} in y: measure "
                f"{_or(names_of(dx * xs, states))} in an output the disturbance does not enter")

    rep.checks.append(_rank_check("A5", augmented_matrix(model), n + rh, "[[E, 0], [C, H]]", explain=a5_explain))
    if model.q and rh < q:
        v = np.linalg.svd(model.H)[2][-1]
        rep.checks.append(Check("H full column rank", False, float(rh), float(q),
                                f"rank H = {rh} < q = {q}: the disturbance {describe(dd * v, dist)} is invisible in y "
                                "(it enters the dynamics but no output directly): the paper's method cannot decouple a "
                                "disturbance that only enters the dynamics - merge columns of H and R, or drop it"))
    if dec is None:
        return rep

    for i, F in enumerate(poly.F, start=1):
        c = _rank_check("fault-blindness", decb.T1 @ F, pf, f"T1 F_{i}", i)
        if not c.passed:
            c = Check(c.name, False, c.value, c.limit,
                      c.detail + f" - the observer is blind to faults with this T1 ({dec.t1_method}); "
                                 "use the fault-preserving T1", i)
        rep.checks.append(c)
    def masked(i):
        def explain(v):
            who = describe(df * v, faults)
            if np.linalg.norm(model.C @ decb.T1 @ poly.F[i] @ v) < 1e-6 * max(1.0, np.linalg.norm(poly.F[i] @ v)):
                return (f"the fault on {who} enters the observer's state z = T1 E x only where no output sees it at "
                        "once (S C T1 F v = 0: relative degree above one) - (33)-(35) need every fault channel seen "
                        f"directly: measure a state it drives, or drop {_or(names_of(df * v, faults))} from labels.faults")
            return (f"the fault on {who} shows in y only along the disturbance directions H, which S removes: it "
                    "cannot be told from d - add an output the disturbance does not enter")
        return explain

    for i, F in enumerate(poly.F, start=1):  # with the observer's fault directions T1 F_i
        rep.checks.append(_rank_check("rank(S C F) = p_f", decb.S @ model.C @ decb.T1 @ F, pf, f"S C T1 F_{i}", i,
                                      explain=masked(i - 1)))
    rep.checks += _zero_checks(dec, decb, user)
    rel = dec.t1f_residual
    rep.checks.append(Check("T1 of (27)", None, rel, 1e-9,
                            f"T1: {dec.choice}" + ("" if rel < 1e-9 else
                            f"; T1 F_i != F_i (relative {rel:.3g}): the observer uses T1 F as its fault directions")))
    # the intra-sample output model needs T1 E injective on range(E)
    rE = rank(model.E)
    rT = rank(decb.T1 @ model.E)
    rep.checks.append(Check("T1 E injective on range E", None, float(rT), float(rE),
                            "exact intra-sample output model available" if rT == rE else
                            f"rank T1 E = {rT} < rank E = {rE}: intra-sample output model is a least-squares fit"))
    return rep


def _zero_checks(dec: Decoupling, decb: Decoupling, user: PlantModel) -> list[Check]:
    """Per vertex: the invariant zeros of (T1 A_i + K0_i C, T1 F_i, S C) in the open left half-plane
    (Theorem 1's (33) with (35) is a positive-real condition, impossible with a zero on or right
    of the imaginary axis; an unobservable mode of the error dynamics is such a zero too)."""
    out = []
    lab = user.labels
    for i, (z, zb) in enumerate(zip(dec.zeros, decb.zeros), start=1):
        bad = np.flatnonzero(zb.bad(decb.scale))
        worst = float(zb.values.real.max()) if zb.values.size else -np.inf
        if not bad.size:
            shown = ", ".join(f"{v:.4g}" for v in sorted(zb.values, key=lambda c: -c.real)[:3])
            out.append(Check("invariant zeros", True, worst, 0.0,
                             f"none on or right of the imaginary axis ({zb.values.size} zero(s)"
                             + (f", nearest: {shown}" if shown else "") + ")", i))
            continue
        k = bad[np.argmax(zb.values.real[bad])]
        s0 = complex(zb.values[k])
        st = describe(np.abs(z.states[:, k]), lab.states)
        w = np.abs(z.fault[:, k])
        tiny = 1e-9 * max(1.0, decb.scale)
        re, im = (0.0 if abs(s0.real) < tiny else s0.real), (0.0 if abs(s0.imag) < tiny else s0.imag)
        sval = f"{re:.4g}" if im == 0 else f"{complex(re, im):.4g}"
        if w.max() <= 1e-6 * max(1.0, np.abs(z.states[:, k]).max()):
            what = (f"an error in {st} is seen by no output (an unobservable mode at s = {sval} of (T1 A_{i}, S C)): "
                    f"measure {_or(names_of(np.abs(z.states[:, k]), lab.states))}")
        else:
            fl = describe(w, lab.faults)
            what = (f"invariant zero at s = {sval}: a fault on {fl} with e^(s t) looks exactly like an error in {st} "
                    f"(no gain can tell them apart); measure {_or(names_of(np.abs(z.states[:, k]), lab.states))} (or "
                    f"a signal that depends on it), or drop {_or(names_of(w, lab.faults))} from labels.faults")
        search = ("T1 is unique here (no free part in (27) with T1 F = F)" if not dec.free else
                  f"no member of (27) with T1 F = F removes it ({dec.free} free direction(s) searched)" if dec.searched
                  else f"the family (27) was not searched ({dec.free} free direction(s))")
        out.append(Check("invariant zeros", False, worst, 0.0,
                         f"{len(bad)} zero(s) of (T1 A_{i} + K0_{i} C, T1 F_{i}, S C) on or right of the imaginary "
                         f"axis - {what}; {search}", i))
    return out
