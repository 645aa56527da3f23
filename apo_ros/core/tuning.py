"""What a set of gains does to the fault estimate, and the tuning that sets it (no ROS, no LMI).

The LMIs (33)-(35) fix K_i, U_i and Q but not the learning rate Γ: Theorem 1 holds for any
symmetric Γ > 0, and the LMIs are homogeneous, so a raw Γ means nothing until Q is normalised
and differs from plant to plant. The tuning here states what the user cares about instead:

* **bandwidth** of f̂/f per fault channel (rad/s, -3 dB, worst vertex), from the frozen-vertex
  (e, e_f) error dynamics (21), (40);
* **crosstalk**: the largest |f̂_j/f_k| (j != k) over frequency: a fault on channel k seen on j;
* **noise gain**: the RMS of the fault-free f̂_j per unit white sensor noise (std 1 on every
  output, at the sample rate), through the discrete observer the run time steps.

``tune_gamma`` solves for Γ = D (Fᵀ Q F)⁻¹ D, D = diag(d) > 0 (symmetric positive definite):
with (35), U S C F = Fᵀ Q F, so Γ U S C F = D (Fᵀ Q F)⁻¹ D Fᵀ Q F, which is c·I when every
d_j² = c: the channels decouple to first order (NOTES: "Γ and coupling"), and D sets each
channel's speed. The d_j are found by a fixed-point iteration on the measured bandwidths.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .observer_gains import ObserverGains, error_dynamics

BANDWIDTH_GRID = np.logspace(-3, 5, 481)  # rad/s


def _fault_responses(g: ObserverGains, i: int, omega: np.ndarray) -> np.ndarray:
    """f̂/f at vertex i for every ω (continuous time, frozen vertex): (len(ω), p_f, p_f); entry
    [k, j, l] is f̂_j per unit f_l. The observer's fault directions are T1 F (design.base_gains),
    so the bias term M_i f of (21) is zero."""
    Ae = error_dynamics(g, i)
    n, p = g.n, g.pf
    s = 1j * np.asarray(omega, dtype=float)
    Bf = np.vstack([np.zeros((n, p)), np.eye(p)])
    lhs = s[:, None, None] * np.eye(n + p) - Ae  # (K, n+p, n+p)
    Ef = np.linalg.solve(lhs, Bf[None] * s[:, None, None])[:, n:]  # e_f per unit f
    return np.eye(p)[None] - Ef


def dc_gain(g: ObserverGains) -> np.ndarray:
    """(p_f,) the worst-vertex steady-state f̂_j / f_j of a constant fault (1 when T1 F = F)."""
    H = np.array([np.diag(_fault_responses(g, i, np.array([1e-6]))[0]).real for i in range(g.h)])
    return H[np.argmax(np.abs(H - 1), axis=0), np.arange(g.pf)]


def bandwidths(g: ObserverGains) -> np.ndarray:
    """(h, p_f) -3 dB frequencies [rad/s] of f̂_j/f_j per vertex (np.inf: never below -3 dB on
    the grid, up to 1e5 rad/s). The first grid crossing is refined by bisection on a log scale."""
    out = np.empty((g.h, g.pf))
    w = BANDWIDTH_GRID
    lim = 1 / np.sqrt(2)
    for i in range(g.h):
        mag = np.abs(np.diagonal(_fault_responses(g, i, w), axis1=1, axis2=2))  # (K, p_f)
        for j in range(g.pf):
            below = np.flatnonzero(mag[:, j] < lim)
            if not below.size:
                out[i, j] = np.inf
                continue
            k = below[0]
            if k == 0:
                out[i, j] = w[0]
                continue
            lo, hi = np.log(w[k - 1]), np.log(w[k])
            for _ in range(30):
                mid = 0.5 * (lo + hi)
                if abs(_fault_responses(g, i, np.array([np.exp(mid)]))[0, j, j]) < lim:
                    hi = mid
                else:
                    lo = mid
            out[i, j] = float(np.exp(hi))
    return out


def crosstalk(g: ObserverGains) -> float:
    """max over vertices, frequencies and j != k of |f̂_j / f_k| (0 for one channel)."""
    if g.pf == 1:
        return 0.0
    worst = 0.0
    off = ~np.eye(g.pf, dtype=bool)
    for i in range(g.h):
        H = np.abs(_fault_responses(g, i, BANDWIDTH_GRID[::4]))
        worst = max(worst, float(H[:, off].max()))
    return worst


def response_at(g: ObserverGains, omega: float) -> np.ndarray:
    """(h, p_f) complex f̂_j/f_j at ω rad/s per vertex."""
    return np.array([np.diag(_fault_responses(g, i, np.array([omega]))[0]) for i in range(g.h)])


def noise_gains(g: ObserverGains, rate: float, discretization: str = "vertex", points: int = 1024,
                std=None) -> np.ndarray:
    """(h, p_f): RMS of the fault-free f̂_j per unit sensor-noise std (white, independent on every
    output, one draw per sample at ``rate`` Hz) - or, with ``std`` (one value or one per output,
    output units), the RMS at that noise - at each frozen vertex, through the discrete
    observer the run time steps: f̂_k = Cf ξ_k + Df y_k, ξ_{k+1} = Φ ξ_k + Γy y_k. Computed as
    (1/π) ∫_0^π |H(e^{jω})|² dω on ``points`` midpoints (H has marginal modes - the part of ∫ r
    that U does not see - that never reach f̂, so a Lyapunov equation would be singular)."""
    from .observer import ObserverCore

    core = ObserverCore(g, discretization if discretization == "vertex" else "vertex")
    dt_ns = int(round(1e9 / rate))
    M = core._vertex_step_matrix(dt_ns).reshape(g.h, core.nx, core.nx + core.p + core.m)
    nx, p = core.nx, core.p
    w = (np.arange(points) + 0.5) * np.pi / points
    z = np.exp(1j * w)
    out = np.empty((g.h, g.pf))
    var = np.ones(g.m) if std is None else np.broadcast_to(np.asarray(std, dtype=float) ** 2, (g.m,))
    for i in range(g.h):
        Phi, Gy = M[i, :, :nx], M[i, :, nx + p:]
        Cf, Df = core.Cf_v[i], core.Df_v[i]
        X = np.linalg.solve(z[:, None, None] * np.eye(nx) - Phi, Gy[None].astype(complex))  # (K, nx, m)
        H = Df[None] + Cf[None] @ X  # (K, p_f, m)
        out[i] = np.sqrt(np.mean(np.sum(np.abs(H) ** 2 * var[None, None, :], axis=2), axis=0))
    return out


@dataclass
class Tuning:
    """The tuned fault law and what it achieves (worst vertex per channel)."""

    Gamma: np.ndarray  # (p_f, p_f) symmetric positive definite
    bandwidth: np.ndarray  # (p_f,) rad/s achieved
    target: np.ndarray  # (p_f,) rad/s asked for
    iterations: int
    converged: bool


def fault_metric(g: ObserverGains, Q: np.ndarray) -> np.ndarray:
    """Fᵀ Q F averaged over the vertices (= U S C F by (35) when F is constant)."""
    return np.mean([F.T @ Q @ F for F in g.F], axis=0)


def tune_gamma(g: ObserverGains, Q: np.ndarray, target, max_iter: int = 40, rtol: float = 2e-3) -> Tuning:
    """Γ = D (Fᵀ Q F)⁻¹ D with D chosen so that each channel's worst-vertex bandwidth equals
    ``target`` (rad/s, one value or one per channel). Sets ``g.Gamma``; returns what it reached
    (a bandwidth the plant cannot give - the state error dynamics bound it - ends with
    ``converged`` False and the closest Γ found)."""
    pf = g.pf
    target = np.broadcast_to(np.asarray(target, dtype=float), (pf,)).copy()
    Minv = np.linalg.inv(fault_metric(g, Q))
    Minv = (Minv + Minv.T) / 2
    d = np.sqrt(target / 2.0)  # Γ ≈ (target/2) M⁻¹ is close for a fast state error
    best = None
    for it in range(1, max_iter + 1):
        g.Gamma = (d[:, None] * Minv) * d[None, :]
        bw = bandwidths(g).min(axis=0)
        err = np.abs(np.log(np.where(np.isfinite(bw), bw, 1e12) / target))
        if best is None or err.max() < best[0]:
            best = (err.max(), g.Gamma.copy(), bw.copy())
        if err.max() < rtol:
            return Tuning(g.Gamma, bw, target, it, True)
        ratio = np.where(np.isfinite(bw), target / bw, 0.5)
        d = d * np.clip(ratio, 0.25, 4.0) ** 0.5
    g.Gamma = best[1]
    return Tuning(g.Gamma, best[2], target, max_iter, bool(best[0] < 0.05))


# ----------------------------------------------------------------------------------------------
# the decoupled fault loop: one scalar second-order loop per channel


def loop_response(c: float, alpha: float, sigma: float, omega) -> np.ndarray:
    """f̂_j/f_j = c (s + σ) / (s² + (α + c) s + c σ) at s = jω, the loop of a decoupled channel
    (fault direction an eigenvector of N with eigenvalue -α, Γ M = c on that channel)."""
    s = 1j * np.asarray(omega, dtype=float)
    return c * (s + sigma) / (s * s + (alpha + c) * s + c * sigma)


def loop_bandwidth(c: float, alpha: float, sigma: float) -> float:
    """-3 dB frequency [rad/s] of ``loop_response`` (first crossing, refined by bisection)."""
    w = BANDWIDTH_GRID
    mag = np.abs(loop_response(c, alpha, sigma, w))
    below = np.flatnonzero(mag < 1 / np.sqrt(2))
    if not below.size:
        return float("inf")
    k = below[0]
    lo, hi = np.log(w[max(k - 1, 0)]), np.log(w[k])
    for _ in range(50):
        mid = 0.5 * (lo + hi)
        if abs(loop_response(c, alpha, sigma, np.exp(mid))) < 1 / np.sqrt(2):
            hi = mid
        else:
            lo = mid
    return float(np.exp(hi))


@dataclass(frozen=True)
class FaultLoops:
    """Per-channel loop parameters: c_j (Γ M on the channel), α_j (the fault pole:
    N F_j = -α_j F_j), σ_j (of (50)), ω_n,j and the resulting -3 dB bandwidth."""

    c: np.ndarray  # (p_f,)
    alpha: np.ndarray  # (p_f,)
    sigma: np.ndarray  # (p_f,)
    omega_n: np.ndarray  # (p_f,)
    bandwidth: np.ndarray  # (p_f,) -3 dB of each loop [rad/s]

    @property
    def proportional(self) -> np.ndarray:
        """κ_j = c_j / ω_n,j."""
        return self.c / self.omega_n


def loop_unit_bandwidth(damping: float, proportional: float) -> float:
    """-3 dB bandwidth of the loop shape (ζ, κ) at ω_n = 1: c = κ, α = 2ζ - κ, σ = 1/κ."""
    return loop_bandwidth(proportional, 2 * damping - proportional, 1.0 / proportional)


def loop_tracking_bandwidth(damping: float, proportional: float, tol: float = 0.1) -> float:
    """The frequency [rad/s] up to which f̂ follows f within ``tol`` (|1 - f̂/f| <= tol), for
    the loop shape (ζ, κ) scaled to a -3 dB bandwidth of 1 rad/s."""
    unit = loop_unit_bandwidth(damping, proportional)
    k, z = proportional, damping
    w = np.logspace(-5, 1, 3001)
    err = np.abs(1 - loop_response(k, 2 * z - k, 1 / k, w))
    above = np.flatnonzero(err > tol)
    if not above.size:
        return float("inf")
    i = above[0]
    lo, hi = np.log(w[max(i - 1, 0)]), np.log(w[i])
    for _ in range(50):
        mid = 0.5 * (lo + hi)
        if abs(1 - loop_response(k, 2 * z - k, 1 / k, np.exp(mid))) > tol:
            hi = mid
        else:
            lo = mid
    return float(np.exp(lo)) / unit


def fault_loops(bandwidth, damping: float, proportional) -> FaultLoops:
    """Loops with -3 dB bandwidths ``bandwidth`` (rad/s per channel), all of one shape scaled in
    frequency: ω_n,j = B_j / (bandwidth at ω_n = 1), c_j = κ ω_n,j, α_j = (2ζ - κ) ω_n,j and
    σ_j = ω_n,j / κ, so that f̂_j/f_j = c_j (s + σ_j) / (s² + 2ζ ω_n,j s + ω_n,j²): a
    second-order low-pass of damping ζ with a zero at -σ_j, the same on every plant."""
    B = np.atleast_1d(np.asarray(bandwidth, dtype=float))
    zeta = float(damping)
    kappa = np.broadcast_to(np.asarray(proportional, dtype=float), B.shape)
    wn = B / np.array([loop_unit_bandwidth(zeta, k) for k in kappa])
    c, alpha, sigma = kappa * wn, (2 * zeta - kappa) * wn, wn / kappa
    bw = np.array([loop_bandwidth(cj, aj, sj) for cj, aj, sj in zip(c, alpha, sigma)])
    return FaultLoops(c, alpha, sigma, wn, bw)


@dataclass
class TuningReport:
    """What the design's tuning did and what the fault estimate achieves (worst vertex)."""

    mode: str  # "decoupled", "classic" or "raw"
    sigma: np.ndarray  # (p_f,) σ of (50) per channel
    bandwidth: np.ndarray  # (p_f,) achieved -3 dB bandwidth of f̂_j/f_j [rad/s]
    noise_gain: np.ndarray  # (p_f,) fault-free f̂_j RMS per unit sensor-noise std, at ``rate``
    crosstalk: float  # max |f̂_j/f_k|, j != k
    rate: float
    target: np.ndarray | None = None  # (p_f,) bandwidths asked for (None: raw knobs)
    limited_by: list[str] | None = None  # per channel: "max_bandwidth", "noise_limit", "bandwidth"
    lmi_solves: int = 1
    note: str = ""  # e.g. why the decoupled structure was not used
    loops: FaultLoops | None = None
    tracking: np.ndarray | None = None  # (p_f,) [rad/s]: f̂ within 10 % of f up to here (decoupled loops)
    # at the sample rate, for the scheme that runs (core.discrete): what the run shows
    stability: object | None = None  # DiscreteStability at ``rate``
    lowest_rate: float | None = None  # [Hz] the lowest rate it is certified stable from (None: not found)
    discrete: object | None = None  # DiscreteFigures at ``rate``: bandwidth, tracking, DC and band-edge crosstalk

    noise_rms: np.ndarray | None = None  # (p_f,) fault-free f̂ RMS at the stated sensor noise (input units)

    def noise(self, sensor_noise=None) -> np.ndarray:
        """The fault-free f̂ RMS per channel: at the sensor noise the design stated (``noise_rms``),
        or at ``sensor_noise`` (one std for every output)."""
        if sensor_noise is None and self.noise_rms is not None:
            return self.noise_rms
        return self.noise_gain * (0.01 if sensor_noise is None else sensor_noise)


def analyse(g: ObserverGains, rate: float, mode: str, std=None) -> TuningReport:
    """The figures of a set of gains whose tuning was not ours (raw knobs, the PIPO); ``std``:
    the sensor noise (one value or one per output) the noise RMS is stated at."""
    sigma = np.asarray(g.sigma, dtype=float) if g.sigma is not None else np.zeros(g.pf)
    gain = noise_gains(g, rate).max(axis=0)
    rms = None if std is None else noise_gains(g, rate, std=std).max(axis=0)
    return TuningReport(mode, sigma, bandwidths(g).min(axis=0), gain, crosstalk(g), rate, noise_rms=rms)
