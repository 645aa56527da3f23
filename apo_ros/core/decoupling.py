"""T1, T2 and S: the structural matrices of the observer, eq. (27)-(29).

[T1 T2] [[E, 0], [C, H]] = [I_n, 0]   (27)  gives T1 E + T2 C = I (17) and T2 H = 0 (19).
(27) does not fix T1: its solutions are [T1 T2] = [I 0] M^+ + Y (I - M M^+). The paper's (28)
takes Y = 0, which in its own example gives T1 F = 0 — an observer blind to the faults (NOTES,
erratum 2). We choose Y so that T1 F_i = F_i where that is possible (then M_i = (T1 - I) F_i = 0
in (21)/(23)); otherwise the least-squares nearest T1 F_i to F_i. The observer's fault
directions are T1 F_i (``base_gains``), so its estimate is unbiased either way.

What is left free after that (the members of (27) with T1 F = F) decides whether the algebraic
rows inform the observer: the nearest-to-(28) member can leave the error dynamics with an
invariant zero - a state error that no output sees, or one that looks exactly like a fault
(``invariant_zeros``: the zeros of (T1 A_i + K0_i C, T1 F_i, S C), which no gain of Theorem 1
can move and which make its LMI infeasible when they are not in the open left half-plane).
``compute_decoupling`` then searches the free part for a member without such zeros.

Everything is computed on the model in balanced units (core.scaling) and mapped back, so the
choice does not depend on the units the model is written in.
S = Π1 (I - H H^+)  (29) annihilates H (20).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import AssumptionError
from .model import PlantModel

RANK_RTOL = 1e-9
ZERO_RTOL = 1e-9  # a zero with Re(s) > -ZERO_RTOL * |T1 A| (balanced units) is on or right of the axis


def rank(a: np.ndarray, rtol: float = RANK_RTOL) -> int:
    if a.size == 0:
        return 0
    s = np.linalg.svd(a, compute_uv=False)
    return int(np.sum(s > rtol * max(1.0, s[0])))


def sigma_min(a: np.ndarray) -> float:
    """Smallest of the min(rows, cols) singular values (0.0 for an empty matrix)."""
    if a.size == 0:
        return 0.0
    return float(np.linalg.svd(a, compute_uv=False)[-1])


@dataclass(frozen=True)
class Zeros:
    """The invariant zeros of one vertex's (T1 A_i + K0_i C, T1 F_i, S C) (balanced units):
    ``values`` (k,) complex, ``states`` (n, k) their state directions (unit columns, user
    units), ``fault`` (p_f, k) the fault input that hides behind each (zero columns: a mode
    no output sees at all)."""

    values: np.ndarray
    states: np.ndarray
    fault: np.ndarray

    def bad(self, scale: float) -> np.ndarray:
        """Which zeros are on or right of the imaginary axis."""
        return self.values.real > -ZERO_RTOL * max(1.0, scale)


@dataclass(frozen=True)
class Decoupling:
    T1: np.ndarray  # (n, n)
    T2: np.ndarray  # (n, m)
    S: np.ndarray  # (m, m)
    t1_method: str  # "fault-preserving" or "pinv"
    t1f_residual: float  # max_i ||T1 F_i - F_i||_2 / ||F_i||_2 (balanced units)
    a5_residual: float  # ||[T1 T2] M - [I 0]||_2
    zeros: tuple = ()  # Zeros per vertex, of this T1
    choice: str = ""  # how T1 was picked from the family (27)
    free: int = 0  # dimension of the free part left after T1 F = F (per row of [T1 T2])
    scale: float = 1.0  # |T1 A| over the vertices (balanced): the zeros' tolerance is relative to it
    searched: bool = False  # the free part was searched for a member without such zeros
    balanced: "Decoupling | None" = field(default=None, repr=False)  # the same in balanced units
    scaling: object | None = field(default=None, repr=False)  # core.scaling.Scaling

    def bad_zeros(self) -> list[tuple[int, complex, np.ndarray, np.ndarray]]:
        """(vertex, zero, state direction, fault direction) of every zero on or right of the axis."""
        out = []
        for i, z in enumerate(self.zeros):
            for k in np.flatnonzero(z.bad(self.scale)):
                out.append((i, complex(z.values[k]), z.states[:, k], z.fault[:, k]))
        return out


def augmented_matrix(model: PlantModel) -> np.ndarray:
    """M = [[E, 0], [C, H]] of (27)."""
    n, q = model.n, model.q
    return np.block([[model.E, np.zeros((n, q))], [model.C, model.H]])


def _null(M: np.ndarray, tol: float) -> np.ndarray:
    if M.size == 0:
        return np.eye(M.shape[1])
    _, s, vt = np.linalg.svd(M)
    return vt[int(np.sum(s > tol)):].T


def invariant_zeros(A: np.ndarray, F: np.ndarray, C2: np.ndarray, rtol: float = RANK_RTOL):
    """The finite invariant zeros of (A, F, C2) with C2 F of full column rank: the values s and
    directions (v, w) with (s I - A) v = F w, C2 v = 0. They are the eigenvalues of
    Az = (I - F (C2 F)^+ C2) A on its largest invariant subspace inside ker C2 (computed by the
    usual recursion V_{k+1} = {v in V_k : Az v in V_k}); w = -(C2 F)^+ C2 A v.
    Returns (zeros (k,), V (n, k) orthonormal directions, W (p, k))."""
    Dp = np.linalg.pinv(C2 @ F)
    Az = A - F @ Dp @ C2 @ A
    scale = max(float(np.linalg.norm(A, 2)), float(np.linalg.norm(Az, 2)), 1e-300)
    V = _null(C2, rtol * max(float(np.linalg.norm(C2, 2)), 1e-300))
    while V.shape[1]:
        R = Az @ V - V @ (V.T @ Az @ V)
        keep = _null(R, rtol * scale)
        if keep.shape[1] == V.shape[1]:
            break
        V, _ = np.linalg.qr(V @ keep)
    if not V.shape[1]:
        return np.zeros(0, complex), np.zeros((A.shape[0], 0)), np.zeros((F.shape[1], 0))
    vals, vecs = np.linalg.eig(V.T @ Az @ V)
    dirs = V @ vecs
    return vals, dirs, -Dp @ C2 @ A @ dirs


def _zeros_of(model: PlantModel, T1: np.ndarray, S: np.ndarray) -> tuple[list, float]:
    """Per vertex the zeros of (T1 A_i + K0_i C, T1 F_i, S C), K0_i = -T1 R_i H^+ (the part of
    K that (34) fixes); and the scale their tolerance is relative to."""
    poly = model.polytope()
    SC = S @ model.C
    Hp = np.linalg.pinv(model.H) if model.q else None
    out, scale = [], 0.0
    for i in range(model.h):
        A = T1 @ poly.A[i]
        if model.q:
            A = A - T1 @ poly.R[i] @ Hp @ model.C
        scale = max(scale, float(np.linalg.norm(A, 2)))
        out.append(invariant_zeros(A, T1 @ poly.F[i], SC))
    return out, scale


def _worst(zs: list, scale: float) -> float:
    """The largest real part of a zero over the vertices, relative to ``scale`` (-inf: none)."""
    w = -np.inf
    for vals, _, _ in zs:
        if vals.size:
            w = max(w, float(vals.real.max()) / max(1.0, scale))
    return w


def _solve(model: PlantModel, t1_method: str):
    """[T1 T2] of (27): (28), or the fault-preserving member; plus the basis of what is still
    free (rows B with X + Z B solving the same equations for any Z)."""
    n, m, q = model.n, model.m, model.q
    M = augmented_matrix(model)
    Mp = np.linalg.pinv(M)
    target = np.hstack([np.eye(n), np.zeros((n, q))])
    X0 = target @ Mp  # (28)
    a5 = float(np.linalg.norm(X0 @ M - target, 2))
    if a5 > 1e-8:
        raise AssumptionError(
            f"(27) has no solution: ||[T1 T2] M - [I 0]|| = {a5:.3g} (rank M = {rank(M)}, need n + rank H = {n + rank(model.H)})",
            "A5",
        )
    Nperp = np.eye(n + m) - M @ Mp
    if t1_method == "pinv":
        return X0, np.zeros((0, n + m)), a5
    if t1_method != "fault-preserving":
        raise ValueError(f"t1_method must be 'fault-preserving' or 'pinv', not {t1_method!r}")
    poly = model.polytope()
    F_all = np.hstack(list(poly.F))  # (n, h p)
    G = np.vstack([F_all, np.zeros((m, F_all.shape[1]))])
    NG = Nperp @ G
    NGp = np.linalg.pinv(NG, rcond=1e-10)
    Y = (F_all - X0 @ G) @ NGp
    X = X0 + Y @ Nperp
    free = (np.eye(n + m) - NG @ NGp) @ Nperp  # Z free: (X + Z free) still solves (27) and keeps X G
    _, s, vt = np.linalg.svd(free)
    return X, vt[:int(np.sum(s > 1e-9 * max(1.0, s[0] if s.size else 1.0)))], a5


SEARCH_SCALES = (1.0, -1.0, 0.3, -0.3, 3.0, -3.0)
SEARCH_BUDGET = 20000  # zero computations the structured search may spend before random directions


def _abscissa(model: PlantModel, T1: np.ndarray) -> float:
    """max over the vertices of Re eig(T1 A_i + K0_i C): how unstable the observer's z runs open
    loop. Between two samples the observer runs that open loop (its correction is held), so a member
    of (27) that adds an unstable mode there needs a faster rate (measured: the motor with its twist
    known through the torque row, one sign of the same free direction put a +54 1/s mode into
    T1 A and needed 15 kHz; the other sign none, and ran from 34 Hz)."""
    poly = model.polytope()
    Hp = np.linalg.pinv(model.H) if model.q else None
    worst = -np.inf
    for i in range(model.h):
        A = T1 @ poly.A[i]
        if model.q:
            A = A - T1 @ poly.R[i] @ Hp @ model.C
        worst = max(worst, float(np.max(np.linalg.eigvals(A).real)))
    return worst


def _search(model: PlantModel, X: np.ndarray, B: np.ndarray, S: np.ndarray) -> tuple[np.ndarray, str]:
    """A member X + Z B of the family without zeros on or right of the axis: first one entry of Z
    at a time (row r of [T1 T2] moved along free direction k, both signs, three sizes), of those
    without such zeros the one whose open-loop z dynamics are the least unstable (``_abscissa``),
    then the smallest change; if none alone is enough, the best combined greedily; seeded random
    directions for large models. Returns (X, what was done) - X itself when nothing helps."""
    n = model.n
    rE = rank(model.E)
    zs, scale = _zeros_of(model, X[:, :n], S)
    best_w = _worst(zs, scale)
    d = B.shape[0]

    def score(Xc):
        if rank(Xc[:, :n] @ model.E) < rE:  # the between-samples output model needs T1 E injective on range E
            return np.inf
        z, sc = _zeros_of(model, Xc[:, :n], S)
        return _worst(z, sc)

    cands = []
    if n * d * len(SEARCH_SCALES) * model.h <= SEARCH_BUDGET:
        for c in SEARCH_SCALES:
            for k in range(d):
                for r in range(n):
                    Z = np.zeros((n, d))
                    Z[r, k] = c
                    cands.append(Z)
    else:
        rng = np.random.default_rng(0)
        cands = [c * rng.standard_normal((n, d)) / np.sqrt(n * d) for c in (1.0, 3.0) for _ in range(16)]
    scored = []
    for Z in cands:
        w = score(X + Z @ B)
        free = w < -ZERO_RTOL
        # rounded: two models that differ only in units balance to the same matrices up to rounding,
        # and must pick the same member (ties go to the smaller change, then the first)
        ab = round(_abscissa(model, (X + Z @ B)[:, :n]) / max(1.0, scale), 6) if free else np.inf
        scored.append((not free, ab if free else round(w, 9), float(np.abs(Z).sum()), len(scored), Z, w))
    scored.sort(key=lambda t: t[:4])
    if not scored or scored[0][5] >= best_w:
        return X, ""
    Zbest, w = scored[0][4], scored[0][5]
    for *_, Z, cw in scored[1:]:  # greedy combination while zeros remain on or right of the axis
        if w < -ZERO_RTOL:
            break
        trial = score(X + (Zbest + Z) @ B)
        if trial < w:
            Zbest, w = Zbest + Z, trial
    Xn = X + Zbest @ B
    moved = np.abs(Zbest @ B).max()
    return Xn, (f"moved along {d} free direction(s) of (27) (largest change {moved:.3g}) to remove the zeros of the "
                "nearest member, the open-loop z dynamics kept the least unstable")


def _decouple(model: PlantModel, t1_method: str, Pi1: np.ndarray | None, search: bool) -> Decoupling:
    n, m = model.n, model.m
    X, B, a5 = _solve(model, t1_method)
    if Pi1 is None:
        Pi1 = np.eye(m)
    Hp = np.linalg.pinv(model.H) if model.q else np.zeros((0, m))
    S = Pi1 @ (np.eye(m) - model.H @ Hp)  # (29)
    choice = "(28), the pseudo-inverse solution" if t1_method == "pinv" else "the member of (27) nearest (28) with T1 F = F"
    zs, scale = _zeros_of(model, X[:, :n], S)
    searched = bool(search and B.shape[0] and _worst(zs, scale) > -ZERO_RTOL)
    if searched:
        Xn, why = _search(model, X, B, S)
        if why:
            X, choice = Xn, choice + "; " + why
            zs, scale = _zeros_of(model, X[:, :n], S)
    T1, T2 = X[:, :n], X[:, n:]
    poly = model.polytope()
    t1f = max(float(np.linalg.norm(T1 @ F - F, 2) / max(np.linalg.norm(F, 2), 1e-300)) for F in poly.F)
    zeros = tuple(Zeros(v, d, w) for v, d, w in zs)
    return Decoupling(T1=T1, T2=T2, S=S, t1_method=t1_method, t1f_residual=t1f, a5_residual=a5, zeros=zeros,
                      choice=choice, free=B.shape[0], scale=scale, searched=searched)


def compute_decoupling(model: PlantModel, t1_method: str = "fault-preserving", Pi1: np.ndarray | None = None,
                       search: bool = True) -> Decoupling:
    """T1, T2 from (27) and S from (29), chosen on the model in balanced units and returned in the
    model's (``.balanced``: the same in balanced units, ``.scaling`` the factors). With
    ``search``, a member of the family without invariant zeros on or right of the imaginary
    axis where the nearest one has some (module docstring). Raises AssumptionError when (27)
    has no solution (A5)."""
    from .scaling import balance

    bal, sc = balance(model)
    Pb = None if Pi1 is None else Pi1 * sc.dy[None, :] / sc.dy[:, None]
    db = _decouple(bal, t1_method, Pb, search)
    T1 = sc.dx[:, None] * db.T1 * sc.de[None, :]
    T2 = sc.dx[:, None] * db.T2 / sc.dy[None, :]
    S = sc.dy[:, None] * db.S / sc.dy[None, :]
    zeros = tuple(Zeros(z.values, _unit_cols(sc.dx[:, None] * z.states), sc.df[:, None] * z.fault) for z in db.zeros)
    return Decoupling(T1=T1, T2=T2, S=S, t1_method=t1_method, t1f_residual=db.t1f_residual,
                      a5_residual=db.a5_residual, zeros=zeros, choice=db.choice, free=db.free, scale=db.scale,
                      searched=db.searched, balanced=db, scaling=sc)


def _unit_cols(V: np.ndarray) -> np.ndarray:
    nrm = np.linalg.norm(V, axis=0)
    return V / np.where(nrm > 0, nrm, 1.0)[None, :]
