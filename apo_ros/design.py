"""APO design: the LMIs of Theorem 1 (33)-(35) with cvxpy + Clarabel, and their verification.

Formulation (see NOTES.md for why each choice):
* Normalisation: the LMIs are homogeneous in (Q, W_i, U_i, P_k), so we impose Q >= I and
  minimise trace(Q) + w_reg * sum_i ||W~_i||_F (the small second term picks a unique,
  well-conditioned W_i; without it the solver ends on a degenerate face).
* Margins: Xi_i <= -margin * I for the strict inequality (33). P1, P2, P3 enter (33) only with a
  plus sign, so they never help feasibility; they are fixed at p_min * I.
* (34) W_i H + Q T1 R_i = 0 is solved exactly by construction:
  W_i = -Q T1 R_i H^+ + W~_i V^T, V an orthonormal basis of null(H^T).
* (35) F_i^T Q = U_i S C becomes F_i^T Q Z = 0 with Z a basis of null(S C) (one block per
  distinct F_i); the solved Q is projected onto that subspace and U_i = F_i^T Q (S C)^+, so (35)
  holds to rounding. U_i is then in the row space of S C.
* Option ``equalities="relaxed"``: the corrected Remark 1, ||W_i H + Q T1 R_i|| <= eta and
  ||F_i^T Q - U_i S C|| <= eta as [[eta I, X], [X^T, eta I]] >= 0, minimising eta.
* Tuning: the fault law (50) uses Gamma = gain_scale * diag(gamma). Theorem 1 holds for any
  Gamma > 0 (Gamma is not in (33)); after the normalisation of Q, gain_scale sets the speed of
  the fault estimate (reported as the poles and bandwidth of the fault-error dynamics).
"""
from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field

import cvxpy as cp
import numpy as np
import scipy.linalg as sla

from .checks import CheckReport, run_checks
from .decoupling import RANK_RTOL, Decoupling, compute_decoupling
from .errors import AssumptionError, DesignError
from .model import PlantModel
from .observer_gains import ObserverGains

# tolerances of the independent verification (relative to the size of the terms involved)
EQ_RTOL = 1e-8


@dataclass(frozen=True)
class ApoOptions:
    sigma: float = 50.0  # σ of (9)/(50)
    mu: float = 0.5  # μ of Lemma 1
    gamma: tuple[float, ...] | None = None  # diag of the base learning rate Γ0 (default I)
    gain_scale: float = 10.0  # Γ = gain_scale * Γ0
    margin: float = 1e-3  # Ξ_i <= -margin I
    p_min: float = 1e-3  # P1 = P2 = P3 = p_min I
    w_reg: float = 1e-3
    equalities: str = "exact"  # or "relaxed" (Remark 1, corrected)
    t1_method: str = "fault-preserving"  # or "pinv" (the paper's (28))
    solver: str = "CLARABEL"
    formulation: str = "joint"  # or "eliminated": W~_i removed by the projection lemma (large models)

    def validate(self, p: int) -> None:
        for name in ("sigma", "mu", "gain_scale", "margin", "p_min"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise DesignError(f"must be a positive number, got {v}", f"option {name}")
        if not (np.isfinite(self.w_reg) and self.w_reg >= 0):
            raise DesignError(f"must be >= 0, got {self.w_reg}", "option w_reg")
        if self.gamma is not None:
            if len(self.gamma) != p or not all(np.isfinite(g) and g > 0 for g in self.gamma):
                raise DesignError(f"needs {p} positive entries, got {list(self.gamma)}", "option gamma")
        if self.formulation not in ("joint", "eliminated"):
            raise DesignError(f"must be 'joint' or 'eliminated', got {self.formulation!r}", "option formulation")
        if self.formulation == "eliminated" and self.equalities != "exact":
            raise DesignError("the eliminated formulation needs equalities='exact'", "option formulation")
        if self.equalities not in ("exact", "relaxed"):
            raise DesignError(f"must be 'exact' or 'relaxed', got {self.equalities!r}", "option equalities")
        if self.t1_method not in ("fault-preserving", "pinv"):
            raise DesignError(f"must be 'fault-preserving' or 'pinv', got {self.t1_method!r}", "option t1_method")
        if self.solver.upper() not in cp.installed_solvers():
            raise DesignError(f"solver {self.solver!r} not installed ({cp.installed_solvers()})", "option solver")

    def Gamma(self, p: int) -> np.ndarray:
        base = np.ones(p) if self.gamma is None else np.asarray(self.gamma, dtype=float)
        return self.gain_scale * np.diag(base)


@dataclass
class Verification:
    items: list[tuple[str, bool, str]] = field(default_factory=list)

    def add(self, name: str, ok: bool, detail: str) -> None:
        self.items.append((name, bool(ok), detail))

    @property
    def ok(self) -> bool:
        return all(ok for _, ok, _ in self.items)

    @property
    def failures(self) -> list[tuple[str, bool, str]]:
        return [it for it in self.items if not it[1]]

    def text(self) -> str:
        return "\n".join(f"  {'ok  ' if ok else 'FAIL'} {name:<34} {detail}" for name, ok, detail in self.items)

    def raise_if_failed(self, what: str = "design") -> None:
        if not self.ok:
            name, _, detail = self.failures[0]
            rest = ", ".join(n for n, _, _ in self.failures[1:])
            raise DesignError(f"verification failed: {detail}" + (f" (also: {rest})" if rest else ""), f"{what}: {name}")


@dataclass
class DesignResult:
    gains: ObserverGains
    checks: CheckReport
    verification: Verification
    solver: dict
    options: dict
    decoupling: Decoupling


# ----------------------------------------------------------------------------------------------
# shared pieces


def intersample_model(model: PlantModel, T1: np.ndarray) -> dict:
    """Pieces of C Π(θ), the output motion between samples when u, d, f and θ are held:
    with E = U diag(Σ1, 0) V^T, x = V1 ξ1 + V2 ξ2, the algebraic part ξ2 = -A22^-1 A21 ξ1 and
    z = T1 E x = T1 U1 Σ1 ξ1, so Δy = C Δx = (C V1 - C V2 A22^-1 A21) (T1 U1 Σ1)^+ Δz."""
    Uu, s, Vt = np.linalg.svd(model.E)
    r = int(np.sum(s > RANK_RTOL * max(1.0, s[0])))
    U1, U2 = Uu[:, :r], Uu[:, r:]
    V1, V2 = Vt[:r].T, Vt[r:].T
    Zp = np.linalg.pinv(T1 @ U1 * s[:r])
    A = model.polytope().A
    return dict(
        Zp=Zp,
        CV1=model.C @ V1,
        CV2=model.C @ V2,
        A21=np.einsum("ij,hjk,kl->hil", U2.T, A, V1),
        A22=np.einsum("ij,hjk,kl->hil", U2.T, A, V2),
    )


def base_gains(model: PlantModel, dec: Decoupling, K: np.ndarray, kind: str) -> ObserverGains:
    """N_i, L_i, G_i from K_i (25), (26), (16), plus everything the run time needs."""
    poly = model.polytope()
    T1, T2 = dec.T1, dec.T2
    N = np.einsum("ij,hjk->hik", T1, poly.A) + K @ model.C
    L = N @ T2 - K
    G = np.einsum("ij,hjk->hik", T1, poly.B)
    lab = model.labels
    return ObserverGains(
        kind=kind, T1=T1, T2=T2, S=dec.S, C=model.C.copy(), K=K, N=N, L=L, G=G, F=poly.F.copy(),
        theta_lo=model.theta_lo, theta_hi=model.theta_hi,
        labels=dict(states=list(lab.states), inputs=list(lab.inputs), outputs=list(lab.outputs),
                    parameters=[p.name for p in model.parameters]),
        **intersample_model(model, T1),
    )


def decoupling_residuals(model: PlantModel, g: ObserverGains) -> dict[str, float]:
    """Relative residuals of the structural conditions (15)-(20) at every vertex."""
    poly = model.polytope()
    E, C, H = model.E, model.C, model.H
    n = model.n
    T1, T2, S = g.T1, g.T2, g.S

    def rel(x, *scales):
        den = max([1.0] + [float(np.linalg.norm(sv, 2)) for sv in scales])
        return float(np.linalg.norm(x, 2)) / den if x.size else 0.0

    out = {"(15)": 0.0, "(16)": 0.0, "(18)": 0.0}
    for i in range(g.h):
        N, L, G = g.N[i], g.L[i], g.G[i]
        out["(15)"] = max(out["(15)"], rel(T1 @ poly.A[i] - L @ C - N @ T1 @ E, T1 @ poly.A[i], N @ T1 @ E))
        out["(16)"] = max(out["(16)"], rel(T1 @ poly.B[i] - G, G))
        out["(18)"] = max(out["(18)"], rel(T1 @ poly.R[i] + N @ T2 @ H - L @ H, T1 @ poly.R[i], L @ H))
    out["(17)"] = rel(T1 @ E - np.eye(n) + T2 @ C, np.eye(n))
    out["(19)"] = rel(T2 @ H, T2)
    out["(20)"] = rel(S @ H, S)
    return out


def verify_structure(model: PlantModel, g: ObserverGains, ver: Verification) -> None:
    """Checks common to every observer: N_i Hurwitz, (15)-(20), no fault blindness."""
    for i in range(g.h):
        ev = np.linalg.eigvals(g.N[i])
        worst = float(np.max(ev.real))
        ver.add(f"N_{i + 1} Hurwitz", worst < 0,
                f"max Re eig(N_{i + 1}) = {worst:+.4g}" + ("" if worst < 0 else f": N_{i + 1} is unstable"))
    for name, val in decoupling_residuals(model, g).items():
        ver.add(f"decoupling {name}", val <= EQ_RTOL, f"relative residual {val:.2e} (tol {EQ_RTOL:.0e})")
    for i in range(g.h):
        rk = np.linalg.matrix_rank(g.T1 @ g.F[i], tol=RANK_RTOL * max(1.0, np.linalg.norm(g.F[i], 2)))
        ver.add(f"T1 F_{i + 1} full column rank", rk == g.p, f"rank {rk}, need {g.p}")


# Clarabel at 1e-7 instead of its 1e-8 default: the optimum of these problems sits on a
# degenerate face where the last digit of the dual residual stalls ("almost solved"); every
# result is verified independently afterwards, with our own tolerances.
# faer (supernodal, multithreaded) instead of qdldl for the KKT systems: measured on a random
# n = 32, h = 4 model, 89 s -> 10 s; the same on the circuit.
SOLVER_SETTINGS = {"CLARABEL": dict(tol_feas=1e-7, tol_gap_abs=1e-7, tol_gap_rel=1e-7, direct_solve_method="faer")}


def _solve(prob: cp.Problem, solver: str) -> tuple[str, float]:
    t0 = time.perf_counter()
    try:
        prob.solve(solver=solver.upper(), **SOLVER_SETTINGS.get(solver.upper(), {}))
    except cp.error.SolverError as exc:
        raise DesignError(
            f"solver {solver.upper()} stopped without a solution ({' '.join(str(exc).split()[:3])} ...); Clarabel "
            "does this on infeasible problems, so the LMIs are most likely infeasible with these options "
            "(try a smaller sigma / decay_rate / margin, or --solver SCS)", "LMI") from None
    return prob.status, time.perf_counter() - t0


# ----------------------------------------------------------------------------------------------
# the APO design


def _project_onto_35(Q: np.ndarray, Fs: list[np.ndarray], Z: np.ndarray) -> np.ndarray:
    """Nearest symmetric Q (Frobenius) with F^T Q Z = 0 for every F in Fs."""
    n = Q.shape[0]
    if Z.shape[1] == 0:
        return (Q + Q.T) / 2
    rows = []
    for F in Fs:  # vec(F^T Q Z) = (Z^T ⊗ F^T) vec(Q), column-major vec
        rows.append(np.kron(Z.T, F.T))
    A = np.vstack(rows)
    # restrict to symmetric matrices: vec(Q) = D s with s the upper triangle
    iu = np.triu_indices(n)
    D = np.zeros((n * n, len(iu[0])))
    for k, (a, b) in enumerate(zip(*iu)):
        D[a + b * n, k] = 1.0
        D[b + a * n, k] = 1.0
    Wgt = np.where(iu[0] == iu[1], 1.0, 2.0)  # Frobenius metric on s
    s0 = Q[iu]
    AD = A @ D
    # min (s - s0)^T W (s - s0)  s.t.  AD s = 0
    Wi = 1.0 / Wgt
    M = (AD * Wi) @ AD.T
    lam = np.linalg.lstsq(M, AD @ s0, rcond=None)[0]
    s = s0 - Wi * (AD.T @ lam)
    Qp = np.zeros((n, n))
    Qp[iu] = s
    return Qp + np.triu(Qp, 1).T


def design_apo(model: PlantModel, options: ApoOptions = ApoOptions()) -> DesignResult:
    """Checks, T1/T2/S, the Theorem 1 LMI and its independent verification.
    Raises AssumptionError (a check failed) or DesignError (infeasible / not verified)."""
    options.validate(model.p)
    try:
        dec = compute_decoupling(model, options.t1_method)
    except AssumptionError:
        rep = run_checks(model, None)
        rep.raise_if_failed()
        raise
    rep = run_checks(model, dec)
    rep.raise_if_failed()

    poly = model.polytope()
    n, m, p, h = model.n, model.m, model.p, model.h
    C, H = model.C, model.H
    T1, S = dec.T1, dec.S
    sig, mu = options.sigma, options.mu
    SC = S @ C
    Hp = np.linalg.pinv(H) if model.q else np.zeros((0, m))
    V = sla.null_space(H.T, rcond=RANK_RTOL) if model.q else np.eye(m)
    Z = sla.null_space(SC, rcond=RANK_RTOL)
    SCp = np.linalg.pinv(SC, rcond=RANK_RTOL)
    # distinct fault matrices: (35) is stated once per distinct F_i
    groups: list[tuple[np.ndarray, list[int]]] = []
    for i, F in enumerate(poly.F):
        for Fg, idx in groups:
            if np.allclose(F, Fg, rtol=0, atol=1e-12 * max(1.0, np.abs(F).max())):
                idx.append(i)
                break
        else:
            groups.append((F, [i]))
    # (34) needs T1 R_i in the row space of H: T1 R_i (I - H^+ H) = 0
    if model.q:
        for i, R in enumerate(poly.R):
            res = np.linalg.norm(T1 @ R @ (np.eye(model.q) - Hp @ H), 2)
            if res > 1e-9 * max(1.0, np.linalg.norm(T1 @ R, 2)):
                raise AssumptionError(f"W_i H = -Q T1 R_{i + 1} has no solution (residual {res:.3g})", "(34)")

    Q = cp.Variable((n, n), symmetric=True)
    cons = [Q >> np.eye(n)]
    relaxed = options.equalities == "relaxed"
    if relaxed:
        W = [cp.Variable((n, m)) for _ in range(h)]
        Uv = [cp.Variable((p, m)) for _ in range(h)]
        eta = cp.Variable(nonneg=True)
        for i in range(h):
            X1 = W[i] @ H + Q @ (T1 @ poly.R[i]) if model.q else None
            X2 = poly.F[i].T @ Q - Uv[i] @ SC
            for X in (X1, X2):
                if X is None:
                    continue
                r_, c_ = X.shape
                blk = cp.bmat([[eta * np.eye(r_), X], [X.T, eta * np.eye(c_)]])
                cons.append((blk + blk.T) / 2 >> 0)
        objective = eta + 1e-6 * cp.trace(Q)
    elif Z.shape[1]:  # (35) exactly: F^T Q Z = 0 once per distinct F
        for Fg, _ in groups:
            cons.append(Fg.T @ Q @ Z == 0)
    rs = np.sqrt(sig)

    def xi_balanced(i, Wi):
        return _xi_balanced(T1 @ poly.A[i], poly.F[i], C, Q, Wi, options)

    eliminated = options.formulation == "eliminated"
    if eliminated:
        # Ξ~_i = Ξ~_i(Q, W~=0) + sym(G_i W~_i P) with G_i = [I; -F_i^T / sqrt(σ)], P = [V^T C, 0]:
        # by the projection lemma a W~_i exists iff both projections are negative definite, so
        # the LMIs are in Q alone (W~_i is found afterwards, vertex by vertex)
        Pm = np.hstack([V.T @ C, np.zeros((V.shape[1], p))])
        NP = sla.null_space(Pm, rcond=RANK_RTOL)
        objective = cp.trace(Q)
        for i in range(h):
            G = np.vstack([np.eye(n), -poly.F[i].T / rs])
            NG = sla.null_space(G.T, rcond=RANK_RTOL)
            X0 = xi_balanced(i, _w_fixed(model, T1, Hp, Q, i))
            for N_ in (NG, NP):
                if N_.shape[1]:
                    blk = N_.T @ X0 @ N_
                    cons.append((blk + blk.T) / 2 << -options.margin * np.eye(N_.shape[1]))
    else:
        if not relaxed:  # W_i = -Q T1 R_i H^+ + W~_i V^T solves (34) for any W~_i
            Wt = [cp.Variable((n, V.shape[1])) for _ in range(h)]
            W = [_w_fixed(model, T1, Hp, Q, i) + Wt[i] @ V.T for i in range(h)]
            objective = cp.trace(Q) + options.w_reg * sum(cp.sum_squares(w) for w in Wt)
        for i in range(h):
            cons.append(xi_balanced(i, W[i]) << -options.margin * np.eye(n + p))
    prob = cp.Problem(cp.Minimize(objective), cons)
    status, seconds = _solve(prob, options.solver)
    if status not in ("optimal", "optimal_inaccurate"):
        raise DesignError(
            f"Theorem 1 LMIs (33)-(35) are {status} with sigma={sig}, mu={mu}, margin={options.margin} "
            f"(solver {options.solver}); try another sigma/mu or check the model", "LMI")
    if Q.value is None:
        raise DesignError(f"solver {options.solver} returned no solution (status {status})", "LMI")

    # recover numeric gains (independently of the cvxpy expressions)
    Qv = (Q.value + Q.value.T) / 2
    if relaxed:
        Wv = np.array([w.value for w in W])
        Uvals = np.array([u.value for u in Uv])
    else:
        Qv = _project_onto_35(Qv, [Fg for Fg, _ in groups], Z)
        if eliminated:
            Wt_vals = []
            for i in range(h):
                wt, secs = _recover_wt(model, options, T1, Qv, V, Hp, i)
                Wt_vals.append(wt)
                seconds += secs
        else:
            Wt_vals = [w.value for w in Wt]
        Wv = np.array([_w_fixed(model, T1, Hp, Qv, i) + Wt_vals[i] @ V.T for i in range(h)])
        Uvals = np.array([poly.F[i].T @ Qv @ SCp for i in range(h)])  # (35), U_i in row space of SC
    K = np.linalg.solve(Qv, Wv)  # K_i = Q^-1 W_i
    g = base_gains(model, dec, K, "apo")
    g.U = Uvals
    g.Gamma = options.Gamma(p)
    g.sigma = float(sig)

    ver = verify_apo(model, g, Qv, Wv, options)
    margins = dict(
        xi_max_eig=max(float(np.max(np.linalg.eigvalsh(_xi(model, g, Qv, Wv, i, options)))) for i in range(h)),
        n_max_real_eig=max(float(np.max(np.linalg.eigvals(g.N[i]).real)) for i in range(h)),
        q_min_eig=float(np.min(np.linalg.eigvalsh(Qv))),
        eta=float(eta.value) if relaxed else 0.0,
    )
    g.record = dict(Q=Qv, margins=margins)
    solver = dict(name=options.solver.upper(), status=status, seconds=seconds, cvxpy=cp.__version__)
    return DesignResult(gains=g, checks=rep, verification=ver, solver=solver, options=asdict(options), decoupling=dec)


def _w_fixed(model: PlantModel, T1, Hp, Q, i: int):
    """The part of W_i that solves (34) exactly, -Q T1 R_i H^+ (zero without a disturbance);
    Q a number or a cvxpy variable."""
    return -Q @ (T1 @ model.polytope().R[i] @ Hp) if model.q else np.zeros((model.n, model.m))


def _xi_balanced(TA, F, C, Q, W, o: ApoOptions):
    """Ξ_i of (33) as a cvxpy expression (P1 = p_min I, P2 + P3 = 2 p_min I), balanced by the
    congruence diag(I, sqrt(σ) I): same sign, better conditioned. ``_xi`` below computes the
    unbalanced Ξ_i from numbers on its own, for the verification."""
    n, p = TA.shape[0], F.shape[1]
    sig, mu, rs = o.sigma, o.mu, np.sqrt(o.sigma)
    Psi = TA.T @ Q + Q @ TA + o.p_min * np.eye(n) / mu + C.T @ W.T + W @ C
    X21 = -(1 / sig) * F.T @ (Q @ TA + W @ C)
    X22 = -(2 / sig) * F.T @ Q @ F + 2 * o.p_min * np.eye(p) / (sig * mu)
    Xi = cp.bmat([[Psi, rs * X21.T], [rs * X21, sig * X22]])
    return (Xi + Xi.T) / 2


def _recover_wt(model: PlantModel, o: ApoOptions, T1, Q, V, Hp, i: int) -> tuple[np.ndarray, float]:
    """W~_i for a fixed Q (eliminated formulation): the smallest one with Ξ_i <= -margin/2 I;
    with the solver's seconds."""
    poly = model.polytope()
    Wt = cp.Variable((model.n, V.shape[1]))
    Xi = _xi_balanced(T1 @ poly.A[i], poly.F[i], model.C, Q, _w_fixed(model, T1, Hp, Q, i) + Wt @ V.T, o)
    prob = cp.Problem(cp.Minimize(cp.sum_squares(Wt)), [Xi << -0.5 * o.margin * np.eye(model.n + model.p)])
    status, secs = _solve(prob, o.solver)
    if status not in ("optimal", "optimal_inaccurate") or Wt.value is None:
        raise DesignError(f"no K_{i + 1} for the Q found (status {status}): the projection-lemma step failed", "LMI")
    return Wt.value, secs


def _xi(model: PlantModel, g: ObserverGains, Q, W, i, o: ApoOptions) -> np.ndarray:
    """Ξ_i of (33) from numbers."""
    TA = g.T1 @ model.polytope().A[i]
    F, C = g.F[i], model.C
    n, p = g.n, g.p
    Psi = TA.T @ Q + Q @ TA + o.p_min * np.eye(n) / o.mu + C.T @ W[i].T + W[i] @ C
    X21 = -(1 / o.sigma) * F.T @ (Q @ TA + W[i] @ C)
    X22 = -(2 / o.sigma) * F.T @ Q @ F + 2 * o.p_min * np.eye(p) / (o.sigma * o.mu)
    Xi = np.block([[Psi, X21.T], [X21, X22]])
    return (Xi + Xi.T) / 2


def verify_apo(model: PlantModel, g: ObserverGains, Q: np.ndarray, W: np.ndarray, o: ApoOptions) -> Verification:
    """Independent check of a solution: Ξ_i < 0, Q > 0, (34), (35), N_i Hurwitz, (15)-(20)."""
    ver = Verification()
    qmin = float(np.min(np.linalg.eigvalsh(Q)))
    ver.add("Q positive definite", qmin > 0, f"min eig(Q) = {qmin:.4g}")
    poly = model.polytope()
    SC = g.S @ model.C
    for i in range(g.h):
        lam = float(np.max(np.linalg.eigvalsh(_xi(model, g, Q, W, i, o))))
        ver.add(f"Xi_{i + 1} negative definite", lam < 0, f"max eig(Xi_{i + 1}) = {lam:.4g} (margin {-o.margin:.0e})")
    qn = float(np.linalg.norm(Q, 2))
    for i in range(g.h):
        if model.q:
            r34 = np.linalg.norm(W[i] @ model.H + Q @ g.T1 @ poly.R[i], 2) / max(1.0, qn * np.linalg.norm(g.T1 @ poly.R[i], 2))
            ver.add(f"(34) vertex {i + 1}", r34 <= EQ_RTOL, f"relative residual {r34:.2e}")
        r35 = np.linalg.norm(g.F[i].T @ Q - g.U[i] @ SC, 2) / max(1.0, qn * np.linalg.norm(g.F[i], 2))
        ver.add(f"(35) vertex {i + 1}", r35 <= EQ_RTOL, f"relative residual {r35:.2e}")
    verify_structure(model, g, ver)
    return ver


def verify_printed_gains(model: PlantModel, dec: Decoupling, K: np.ndarray, U: np.ndarray) -> Verification:
    """Verification of externally given K_i and U (e.g. the paper's printed ones): without a Q,
    it checks what can be checked — N_i Hurwitz, (15)-(20) and the fault gain U S C F."""
    g = base_gains(model, dec, np.asarray(K, float), "apo")
    g.U = np.broadcast_to(np.asarray(U, float), (g.h,) + np.shape(U)).copy()
    ver = Verification()
    verify_structure(model, g, ver)
    for i in range(g.h):
        usc = g.U[i] @ g.S @ model.C @ g.F[i]
        rel = float(np.linalg.svd(usc, compute_uv=False)[-1] / max(1e-300, np.linalg.norm(g.U[i], 2) * np.linalg.norm(g.F[i], 2)))
        ver.add(f"fault gain U S C F_{i + 1}", rel > 1e-2, f"sigma_min(U S C F_{i + 1}) / (|U| |F|) = {rel:.2e}")
    return ver
