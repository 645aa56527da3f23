"""The observer as it runs: its discrete error dynamics at the sample rate, and the fault response
of the sampled plant and the discrete observer together (no ROS).

Theorem 1 certifies the continuous-time error dynamics; the run time steps a discrete map per
sample (``ObserverCore.transition``: the vertex maps blended with ρ(θ_k), or the ``exact``
scheme's map at θ_k). Because the observer's between-samples output model is exact when the
estimation error is zero, the error ξ - ξ* obeys the same map, ε_{k+1} = Φ(θ_k) ε_k, so the
observer is stable at a rate exactly when these maps are:

* ``vertex`` scheme: Φ(θ) = Σ ρ_i(θ) Φ_i is affine in ρ, so one P > 0 with Φ_iᵀ P Φ_i < P at
  every vertex (a common quadratic Lyapunov function, an LMI) proves ||ε_{k+1}||_P <=
  λ ||ε_k||_P for every sequence of θ in the box, λ = max_i ||Φ_i||_P < 1.
* ``exact`` scheme: Φ(θ) is not affine in ρ; the same LMI is stated at the vertices and at a
  grid of points inside the box, and λ is the largest ||Φ(θ)||_P over them: certified at those
  points, not between them.

The integral state η = ∫ r of the APO has directions that U never reads (when m > p_f): they
neither feed back nor reach f̂, so they are left out (``seen_basis``); the maps are stated on
what remains.

The fault response (``fault_response``) is that of plant and observer sampled together at a
frozen vertex: the plant with f held over each interval (sim.plant steps it so), the observer's
map, f̂_k read at the sample - the f̂/f that a run at this rate shows, with the discretisation's
crosstalk and the sample-and-hold lag, which the continuous figures (core.tuning) do not have.
"""
from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from ._lazy import cvxpy as cp
from .dae import sampled, split_e
from .observer import ObserverCore
from .observer_gains import ObserverGains

__all__ = ["DiscreteStability", "discrete_stability", "lowest_stable_rate", "seen_basis", "error_maps",
           "sampled_loops", "fault_response", "step_response", "DiscreteFigures", "discrete_figures"]

GRID_PER_AXIS = 5  # exact scheme: points per θ axis where the maps are checked (vertices included)
GRID_MAX = 64  # ... at most this many points (seeded random ones inside the box beyond it)
STABLE = 1.0 - 1e-9  # λ below this counts as a contraction


def seen_basis(g: ObserverGains) -> np.ndarray:
    """(k, nx) orthonormal rows: the part of ξ = [z; η] that feeds back or reaches f̂ (all of z;
    of η its component in the row space of the U_i, for the APO)."""
    n = g.n
    if g.kind != "apo":
        return np.eye(n + g.pf)
    U = np.vstack(list(g.U))  # (h p_f, m)
    _, s, Vt = np.linalg.svd(U)
    k = int(np.sum(s > 1e-10 * max(1.0, s[0] if s.size else 1.0)))
    top = np.hstack([np.eye(n), np.zeros((n, g.m))])
    return np.vstack([top, np.hstack([np.zeros((k, n)), Vt[:k]])])


def _thetas(g: ObserverGains, scheme: str) -> np.ndarray:
    """Where the maps are stated: the vertices; for ``exact`` also a grid inside the box."""
    lo, hi = g.theta_lo, g.theta_hi
    l = lo.size
    bits = (np.arange(g.h)[:, None] >> (l - 1 - np.arange(l))[None, :]) & 1
    vert = np.where(bits == 0, hi, lo).reshape(g.h, l)
    if scheme != "exact" or l == 0:
        return vert
    if GRID_PER_AXIS ** l <= GRID_MAX:
        axes = [np.linspace(a, b, GRID_PER_AXIS) for a, b in zip(lo, hi)]
        grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, l)
    else:
        grid = np.random.default_rng(0).uniform(lo, hi, size=(GRID_MAX, l))
    inner = grid[~np.any(np.all(np.isclose(grid[:, None, :], vert[None]), axis=2), axis=1)]
    return np.vstack([vert, inner])


def error_maps(g: ObserverGains, rate: float, scheme: str = "vertex",
               core: ObserverCore | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The per-sample error maps at ``rate`` Hz on the seen part of ξ: (maps (N, k, k), θ (N, l))
    at the vertices (and, for ``exact``, the grid points)."""
    core = core if core is not None and core.discretization == scheme else ObserverCore(g, scheme)
    Pb = seen_basis(g)
    dt_ns = int(round(1e9 / rate))
    th = _thetas(g, scheme)
    return np.array([Pb @ core.transition(dt_ns, t)[0] @ Pb.T for t in th]), th


@dataclass(frozen=True)
class DiscreteStability:
    """The discrete error dynamics at one sample rate.

    Attributes
    ----------
    rate : float
        [Hz]
    scheme : str
        "vertex" or "exact".
    radius : ndarray, shape (N,)
        Spectral radius of each map (vertices first): its per-sample growth when θ stays there.
    growth : float
        λ: the certified per-sample bound ||ε_{k+1}||_P <= λ ||ε_k||_P over every θ sequence
        (nan when no common P was found).
    certified : bool
        λ < 1: stable at this rate.
    method : str
        How it was certified, in words.
    worst : int
        Index (0-based) of the map with the largest radius.
    thetas : ndarray, shape (N, l)
    """

    rate: float
    scheme: str
    radius: np.ndarray
    growth: float
    certified: bool
    method: str
    worst: int
    thetas: np.ndarray

    @property
    def decay_per_second(self) -> float:
        """-ln(λ) * rate: the certified decay rate of the error [1/s] (negative: growth)."""
        return float(-np.log(self.growth) * self.rate) if np.isfinite(self.growth) and self.growth > 0 else float("nan")

    def text(self) -> str:
        where = f"vertex {self.worst + 1}" if self.worst < len(self.radius) else "a grid point"
        if self.certified:
            slow = -np.log(float(np.max(self.radius))) * self.rate
            return (f"stable at {self.rate:g} Hz ({self.scheme} scheme): a {self.method} bounds the error's "
                    f"per-sample growth by x{self.growth:.8g} for every theta sequence; frozen at a vertex its "
                    f"slowest mode decays at {slow:.4g} 1/s (spectral radius {float(np.max(self.radius)):.8g})")
        r = float(self.radius[self.worst])
        if r >= STABLE:
            return (f"unstable at {self.rate:g} Hz ({self.scheme} scheme): the per-sample error growth is x{r:.6g} at "
                    f"{where} (theta = {_fmt(self.thetas[self.worst])})")
        return (f"not certified at {self.rate:g} Hz ({self.scheme} scheme): every map is stable (largest spectral "
                f"radius {r:.6g} at {where}) but no common quadratic Lyapunov function exists, so switching between "
                "them may grow")


def _fmt(v) -> str:
    return "[" + ", ".join(f"{x:.4g}" for x in np.ravel(v)) + "]"


def _balanced(maps: np.ndarray) -> np.ndarray:
    """The maps under one diagonal similarity D⁻¹ Φ_i D (LAPACK's balancing of Σ |Φ_i|, powers of
    2): the same spectra and the same certificate (P -> D P D), but states in very different
    units (rad next to N) no longer make the LMI ill-conditioned (measured: a vehicle model's
    maps, condition 8.6e7, failed in Clarabel and solved once balanced)."""
    import scipy.linalg as sla

    _, (d, _) = sla.matrix_balance(np.abs(maps).sum(axis=0), permute=False, separate=True)
    return maps * (1.0 / d)[None, :, None] * d[None, None, :]


def _growth(maps: np.ndarray, P: np.ndarray) -> float:
    """max_i ||Φ_i||_P = max_i sqrt(λ_max(Φ_iᵀ P Φ_i, P)), computed from the numbers."""
    import scipy.linalg as sla

    w = np.linalg.eigvalsh(P)
    if not np.all(np.isfinite(P)) or w[0] <= 0:
        return float("nan")
    return float(np.sqrt(max(float(sla.eigh(M.T @ P @ M, P, eigvals_only=True)[-1]) for M in maps)))


def _common_lyapunov(maps: np.ndarray, solver: str = "CLARABEL") -> np.ndarray | None:
    """P > 0 with Φ_iᵀ P Φ_i - P < 0 for every map, or None. The Lyapunov equation of each map
    first (one map, or maps close enough, need no LMI); then the LMI min trace P s.t. P >= I,
    Φ_iᵀ P Φ_i - P <= -c I with c = 1, and where that fails c = 1 - ρ² (ρ the largest spectral
    radius: the scale of the decrease at a high rate)."""
    import scipy.linalg as sla

    k = maps.shape[1]
    for M in (maps.mean(axis=0), *maps[:4]):
        if np.max(np.abs(np.linalg.eigvals(M))) >= STABLE:
            continue
        try:
            P = sla.solve_discrete_lyapunov(M.T, np.eye(k))
        except (ValueError, np.linalg.LinAlgError):
            continue
        P = (P + P.T) / 2
        if _growth(maps, P) < STABLE:
            return P
    if len(maps) == 1:
        return None
    eye = np.eye(k)
    rho = max(float(np.max(np.abs(np.linalg.eigvals(M)))) for M in maps)
    # -I first; then -(1 - rho^2) I, the decrease a contraction by rho can give: at a high rate
    # the maps are close to I, and -I asks P for ~1/(1 - rho^2) (seen: a random plant at
    # 1 kHz with a 0.22 1/s mode, rho 0.99978, failed in Clarabel; certified with the second)
    for c in (1.0, 1.0 - rho * rho):
        Pv = cp.Variable((k, k), symmetric=True)
        cons = [Pv >> eye]
        for M in maps:
            X = M.T @ Pv @ M - Pv
            cons.append((X + X.T) / 2 << -c * eye)
        prob = cp.Problem(cp.Minimize(cp.trace(Pv) / k), cons)
        try:
            with warnings.catch_warnings():  # "Solution may be inaccurate": the growth below is computed from numbers
                warnings.simplefilter("ignore")
                prob.solve(solver=solver.upper())
        except cp.error.SolverError:
            continue
        if Pv.value is None or prob.status not in ("optimal", "optimal_inaccurate"):
            continue
        P = (Pv.value + Pv.value.T) / 2
        if _growth(maps, P) < STABLE:
            return P
    return None


def discrete_stability(g: ObserverGains, rate: float, scheme: str = "vertex", solver: str = "CLARABEL",
                       core: ObserverCore | None = None) -> DiscreteStability:
    """Whether the observer's error dynamics are stable at ``rate`` Hz for the ``scheme`` it runs
    (module docstring): spectral radii, then a common quadratic Lyapunov function."""
    maps, th = error_maps(g, rate, scheme, core)
    radius = np.array([float(np.max(np.abs(np.linalg.eigvals(M)))) for M in maps])
    worst = int(np.argmax(radius))
    maps = _balanced(maps)
    h = g.h
    what = (f"common quadratic Lyapunov function of the {h} vertex maps" if scheme == "vertex" else
            f"common quadratic Lyapunov function of the exact maps at {len(maps)} points of the theta box "
            f"({h} vertices and a grid; not certified between the points)")
    if radius[worst] >= STABLE:
        return DiscreteStability(rate, scheme, radius, float("nan"), False, what, worst, th)
    P = _common_lyapunov(maps, solver)
    lam = _growth(maps, P) if P is not None else float("nan")
    return DiscreteStability(rate, scheme, radius, lam, bool(lam < STABLE), what, worst, th)


def spectral_radius(g: ObserverGains, rate: float, scheme: str = "vertex", core: ObserverCore | None = None) -> float:
    """The largest spectral radius of the error maps at ``rate``: >= 1 means unstable (cheap,
    no LMI; necessary for stability, not sufficient when θ moves)."""
    maps, _ = error_maps(g, rate, scheme, core)
    return max(float(np.max(np.abs(np.linalg.eigvals(M)))) for M in maps)


def lowest_stable_rate(g: ObserverGains, rate: float, scheme: str = "vertex", solver: str = "CLARABEL",
                       span: float = 1024.0, steps: int = 10) -> float | None:
    """The lowest sample rate [Hz] from which up to ``rate`` (or, when ``rate`` itself fails, up to
    the first certified rate above it) the error dynamics are certified stable. The spectral
    radius (cheap) is followed down from ``rate`` on a geometric grid (factor √2, within
    ``span``) and refined by ``steps`` bisections; the common Lyapunov certificate is then
    sought there and, where it fails, 2^(1/8) higher at a time. None when no rate up to
    ``rate * span`` is stable."""
    core = ObserverCore(g, scheme)

    def radius_ok(r: float) -> bool:
        return spectral_radius(g, r, scheme, core) < STABLE

    f = np.sqrt(2.0)
    if radius_ok(rate):
        good, bad = rate, None
        r = rate / f
        while r >= rate / span:
            if not radius_ok(r):
                bad = r
                break
            good = r
            r /= f
    else:
        bad, good = rate, None
        r = rate * f
        while r <= rate * span:
            if radius_ok(r):
                good = r
                break
            bad = r
            r *= f
        if good is None:
            return None
    if bad is not None:
        for _ in range(steps):  # geometric bisection between the last failing and the first good rate
            mid = float(np.sqrt(good * bad))
            if radius_ok(mid):
                good = mid
            else:
                bad = mid
    r = float(good)
    top = rate * span
    while r <= top:  # the certificate, from where the spectral radius first allows it
        if discrete_stability(g, r, scheme, solver, core).certified:
            return r
        r *= 2 ** 0.125
    return None


# ----------------------------------------------------------------------------------------------
# the fault response of plant and observer sampled together


def sampled_loops(model, g: ObserverGains, rate: float, scheme: str = "vertex",
                  core: ObserverCore | None = None) -> list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]]:
    """The sampled plant and the discrete observer together at every frozen vertex, from the
    fault to f̂: per vertex (A, B, C, D) with s_{k+1} = A s_k + B f_k, f̂_k = C s_k + D f_k
    (f held over each sample interval, f̂ read at the samples; u = d = 0, no noise; s = 0 is
    the fault-free steady state)."""
    core = core if core is not None and core.discretization == scheme else ObserverCore(g, scheme)
    dt_ns = int(round(1e9 / rate))
    dt = dt_ns * 1e-9
    Pb = seen_basis(g)
    poly = model.polytope()
    sp = split_e(model.E)
    C = model.C
    out = []
    for i in range(g.h):
        Phi_p, Gam_f, Cx, Dx = sampled(sp, poly.A[i], poly.F[i], dt)
        Phi_o, _, Gam_y = core.transition(dt_ns, poly.theta[i])
        Phi_r, Gy = Pb @ Phi_o @ Pb.T, Pb @ Gam_y
        Cf, Df = core.Cf_v[i] @ Pb.T, core.Df_v[i]
        r, k = Phi_p.shape[0], Phi_r.shape[0]
        out.append((np.block([[Phi_p, np.zeros((r, k))], [Gy @ C @ Cx, Phi_r]]), np.vstack([Gam_f, Gy @ C @ Dx]),
                    np.hstack([Df @ C @ Cx, Cf]), Df @ C @ Dx))
    return out


def fault_response(model, g: ObserverGains, rate: float, omega: np.ndarray, scheme: str = "vertex",
                   core: ObserverCore | None = None, chunk: int = 64) -> np.ndarray:
    """f̂/f of the sampled plant and the discrete observer at every frozen vertex: (h, K, p_f, p_f)
    complex, entry [i, k, j, l] the f̂_j per unit f_l at ω_k rad/s, vertex i (``sampled_loops``)."""
    return _fault_response_of(sampled_loops(model, g, rate, scheme, core), rate, omega, g.pf, chunk)


def _fault_response_of(loops, rate: float, omega, pf: int, chunk: int = 64) -> np.ndarray:
    dt = int(round(1e9 / rate)) * 1e-9
    omega = np.asarray(omega, dtype=float)
    z = np.exp(1j * omega * dt)
    out = np.empty((len(loops), omega.size, pf, pf), dtype=complex)
    for i, (Ac, Bc, Cc, Dc) in enumerate(loops):
        s = Ac.shape[0]
        for a in range(0, omega.size, chunk):
            zz = z[a:a + chunk]
            X = np.linalg.solve(zz[:, None, None] * np.eye(s) - Ac, np.broadcast_to(Bc, (zz.size,) + Bc.shape))
            out[i, a:a + chunk] = Cc @ X + Dc
    return out


def step_response(model, g: ObserverGains, rate: float, steps: int, scheme: str = "vertex",
                  filter_tau: float = 0.0, core: ObserverCore | None = None) -> np.ndarray:
    """The response to a unit step fault from sample 0 on: (h, steps, p_f, p_f), entry [i, k, j, l]
    the f̂_j (low-pass filtered with ``filter_tau`` as the evaluator makes ε, when > 0) at sample
    k per unit step on f_l, vertex i (``sampled_loops``, fault-free steady state before)."""
    A, B, C, D = (np.array(m) for m in zip(*sampled_loops(model, g, rate, scheme, core)))  # every vertex at once
    pf = g.pf
    a = float(np.exp(-(int(round(1e9 / rate)) * 1e-9) / filter_tau)) if filter_tau > 0 else 0.0
    out = np.empty((g.h, steps, pf, pf))
    s = np.zeros(B.shape)
    eps = np.zeros((g.h, pf, pf))
    for k in range(steps):
        eps = a * eps + (1.0 - a) * (C @ s + D)
        out[:, k] = eps
        s = A @ s + B
    return out


@dataclass(frozen=True)
class DiscreteFigures:
    """The fault estimate as it runs at ``rate`` (worst vertex per channel).

    Attributes
    ----------
    rate : float
        [Hz]
    bandwidth : ndarray, shape (p_f,)
        [rad/s] first frequency where |f̂_j/f_j| < 1/√2 (inf: not below it up to Nyquist).
    tracking : ndarray, shape (p_f,)
        [rad/s] f̂_j follows f_j within 10 % (|1 - f̂_j/f_j| <= 0.1) up to here.
    dc : ndarray, shape (p_f, p_f)
        Steady-state f̂_j per unit constant f_l (worst vertex by magnitude off the diagonal).
    crosstalk_edge : ndarray, shape (p_f, p_f)
        |f̂_j / f_l| at channel l's band edge (its bandwidth), worst vertex; diagonal zero.
    crosstalk : float
        max over vertices, frequencies up to Nyquist and j != l of |f̂_j / f_l|.
    """

    rate: float
    bandwidth: np.ndarray
    tracking: np.ndarray
    dc: np.ndarray
    crosstalk_edge: np.ndarray
    crosstalk: float


def _crossing(grid: np.ndarray, bad: np.ndarray, value, steps: int = 24) -> float:
    """The frequency where ``bad`` first becomes True: the grid interval found, then ``steps``
    bisections on a log scale with ``value(ω) -> bool`` (True: bad). inf when never bad; the
    grid's first point when bad from the start."""
    idx = np.flatnonzero(bad)
    if not idx.size:
        return float("inf")
    k = int(idx[0])
    if k == 0:
        return float(grid[0])
    lo, hi = np.log(grid[k - 1]), np.log(grid[k])
    for _ in range(steps):
        mid = 0.5 * (lo + hi)
        if value(np.exp(mid)):
            hi = mid
        else:
            lo = mid
    return float(np.exp(lo))


def _response_at(loop, z: complex) -> np.ndarray:
    """f̂/f (p_f, p_f) of one vertex's ``sampled_loops`` entry at z."""
    A, B, C, D = loop
    return C @ np.linalg.solve(z * np.eye(A.shape[0]) - A, B) + D


def discrete_figures(model, g: ObserverGains, rate: float, scheme: str = "vertex", points: int = 400,
                     core: ObserverCore | None = None) -> DiscreteFigures:
    """Bandwidth, 10 % tracking band, DC and band-edge crosstalk of f̂/f at ``rate``
    (``fault_response`` on a log grid from 1e-3 rad/s to the Nyquist frequency π·rate; the
    band and the bandwidth refined between grid points by bisection)."""
    core = core if core is not None and core.discretization == scheme else ObserverCore(g, scheme)
    nyq = np.pi * rate
    grid = np.geomspace(1e-3, nyq * 0.999, points)
    loops = sampled_loops(model, g, rate, scheme, core)
    H = _fault_response_of(loops, rate, np.concatenate([[1e-5], grid]), g.pf)  # (h, K+1, p, p)
    dc_all, Hg = H[:, 0], H[:, 1:]
    pf = g.pf
    diag = np.diagonal(Hg, axis1=2, axis2=3)  # (h, K, p)
    dt = int(round(1e9 / rate)) * 1e-9

    def at(i, j, test):
        return lambda w: test(_response_at(loops[i], np.exp(1j * w * dt))[j, j])

    bw = np.array([min(_crossing(grid, np.abs(diag[i, :, j]) < 1 / np.sqrt(2), at(i, j, lambda v: abs(v) < 1 / np.sqrt(2)))
                       for i in range(g.h)) for j in range(pf)])
    trk = np.array([min(_crossing(grid, np.abs(1 - diag[i, :, j]) > 0.1, at(i, j, lambda v: abs(1 - v) > 0.1))
                        for i in range(g.h)) for j in range(pf)])
    dc = np.empty((pf, pf))
    edge = np.zeros((pf, pf))
    for j in range(pf):
        for l in range(pf):
            v = dc_all[:, j, l].real
            dc[j, l] = v[np.argmax(np.abs(v - (1.0 if j == l else 0.0)))]
            if j != l:
                w = bw[l] if np.isfinite(bw[l]) else grid[-1]
                edge[j, l] = max(float(abs(_response_at(lp, np.exp(1j * w * dt))[j, l])) for lp in loops)
    off = ~np.eye(pf, dtype=bool)
    ct = float(np.abs(Hg)[:, :, off].max()) if pf > 1 else 0.0
    return DiscreteFigures(rate, bw, trk, dc, edge, ct)
