"""Detectability and isolability of a design: what the residual evaluator's flags can tell at a
stated false-alarm rate, from the noise statistics of ε through the discrete observer (no ROS,
no simulation).

The evaluator (core.evaluator) compares ε_j, f̂_j low-pass filtered (``filter_tau``), with a
threshold T_j. Fault-free, ε_j is the response of the discrete observer and the filter to the
white sensor noise (std per output, one draw per sample at ``rate``): a zero-mean Gaussian
sequence, stationary at a frozen vertex. Its variance m0 and lag-one correlation ρ1 come from a
discrete Lyapunov equation (``noise_statistics``), exactly, on the part of the observer's state
that reaches f̂ (core.discrete.seen_basis).

**Threshold for a false-alarm rate** (``threshold_for_rate``). A flag rises at an upcrossing of
+T or a downcrossing of -T. For the sampled sequence the probability of an upcrossing between two
samples is P(ε_k <= T < ε_{k+1}) = 2 T_Owen(u, sqrt((1 - ρ1) / (1 + ρ1))), u = T / sqrt(m0)
(Owen's T function: exact for the bivariate normal pair), so the rate is

    ν(T) = 2 · rate · 2 T_Owen(u, sqrt((1 - ρ1)/(1 + ρ1)))   per second, both signs.

For T >> sqrt(m0) and ρ1 -> 1 this is Rice's formula ν = 2 · (1/2π) sqrt(m2/m0) exp(-T²/2m0)
with m2 = 2 (m0 - r1) rate² the second spectral moment of the sampled ε (the variance of its
first difference per sample, times rate²); ``NoiseStatistics`` reports m2 and the Rice zero-
crossing rate. T_j is the level whose ν equals the stated rate at the worst vertex, plus
``bias`` (a deterministic fault-free f̂, such as the vertex scheme's blending error). The
evaluator counts a rising flag once and keeps it up until |ε| < release_ratio · T for
``hold_time``, so crossings that come in a cluster raise one alarm: the measured rate is at or
below ν (``montecarlo`` measures it).

**Smallest detectable fault** (``detection_probability``, ``smallest_detectable``). A constant
fault a on channel l from sample 0 moves the mean of ε_j along a · E_jl[k], E the step response
of the sampled plant, the discrete observer and the filter (core.discrete.step_response). The
probability that the flag rises within ``window`` seconds is taken from the survival of a
first-order Markov chain of the samples: P(no flag) = P(ε_0 <= T) Π_k P(ε_k <= T | ε_{k-1} <= T)
with the bivariate normal of consecutive samples (means a E[k-1], a E[k], correlation ρ1), for
each sign. The smallest detectable fault D_l is the smallest a flagged with probability
``probability`` (0.9) within the window, at the worst vertex; the detection time of a fault of
2 D_l is when that probability is reached for it. Below T (a mean that never reaches the
threshold) a fault is still flagged by the noise riding on it, which is why D_l can be smaller
than T_l.

**Isolation**: a step on l raises flag j != l through the crosstalk E_jl; the smallest step on l
that raises flag j with probability 0.1 within the window bounds the faults that are isolated
(flag l alone). The fault-to-noise ratio of a channel is |ε_l / f_l| at DC over the std of ε_l.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .discrete import seen_basis, step_response
from .observer import ObserverCore
from .observer_gains import ObserverGains

__all__ = ["NoiseStatistics", "noise_statistics", "crossing_rate", "threshold_for_rate", "detection_probability",
           "smallest_detectable", "ChannelReport", "Detectability", "analyse_detectability", "DETECT_PROBABILITY", "WRONG_FLAG_PROBABILITY"]

DETECT_PROBABILITY = 0.9  # a fault counts as detectable when flagged within the window this often
WRONG_FLAG_PROBABILITY = 0.1  # ... and as isolated while another flag rises less often than this
_U_MAX = 40.0  # thresholds are sought below 40 noise std


@dataclass(frozen=True)
class NoiseStatistics:
    """The fault-free ε at every frozen vertex (sensor noise white, ``std`` per output, at ``rate``).

    Attributes
    ----------
    rate : float
        [Hz]
    filter_tau : float
        [s] the evaluator's low-pass (0: ε = f̂).
    m0 : ndarray, shape (h, p_f)
        Variance of ε_j [input units²].
    rho1 : ndarray, shape (h, p_f)
        Correlation of consecutive samples of ε_j.
    f_hat_rms : ndarray, shape (h, p_f)
        RMS of the fault-free f̂_j itself (before the filter): what ``tuning.noise_gains`` computes.
    """

    rate: float
    filter_tau: float
    m0: np.ndarray
    rho1: np.ndarray
    f_hat_rms: np.ndarray

    @property
    def std(self) -> np.ndarray:
        """(h, p_f) sqrt(m0)."""
        return np.sqrt(self.m0)

    @property
    def m2(self) -> np.ndarray:
        """(h, p_f) the second spectral moment of the sampled ε, 2 (m0 - r1) rate² [units²/s²]."""
        return 2.0 * self.m0 * (1.0 - self.rho1) * self.rate ** 2

    @property
    def rice_zero_rate(self) -> np.ndarray:
        """(h, p_f) Rice's rate of upcrossings of zero, (1/2π) sqrt(m2/m0) [1/s]."""
        return np.sqrt(self.m2 / self.m0) / (2 * np.pi)


def noise_statistics(g: ObserverGains, rate: float, std, filter_tau: float) -> NoiseStatistics:
    """``NoiseStatistics`` of ε at every vertex: a discrete Lyapunov equation on the observer's seen
    state and the filter, driven by white noise of std ``std`` (one value or one per output)."""
    import scipy.linalg as sla

    core = ObserverCore(g, "vertex")  # at a vertex both schemes step the vertex's own map
    dt_ns = int(round(1e9 / rate))
    M = core._vertex_step_matrix(dt_ns).reshape(g.h, core.nx, core.nx + core.p + core.m)
    Pb = seen_basis(g)
    nx, p, pf = core.nx, core.p, g.pf
    W = np.diag(np.broadcast_to(np.asarray(std, dtype=float) ** 2, (g.m,)))
    a = float(np.exp(-dt_ns * 1e-9 / filter_tau)) if filter_tau > 0 else 0.0
    m0 = np.empty((g.h, pf))
    rho = np.empty((g.h, pf))
    frms = np.empty((g.h, pf))
    for i in range(g.h):
        Phi, Gy = Pb @ M[i, :, :nx] @ Pb.T, Pb @ M[i, :, nx + p:]
        Cf, Df = core.Cf_v[i] @ Pb.T, core.Df_v[i]
        k = Phi.shape[0]
        # s_k = [ξ_k; ε_{k-1}]: ε_k = (1 - a)(Cf ξ_k + Df v_k) + a ε_{k-1}
        A = np.block([[Phi, np.zeros((k, pf))], [(1 - a) * Cf, a * np.eye(pf)]])
        B = np.vstack([Gy, (1 - a) * Df])
        C = np.hstack([(1 - a) * Cf, a * np.eye(pf)])
        D = (1 - a) * Df
        X = sla.solve_discrete_lyapunov(A, B @ W @ B.T)
        X = (X + X.T) / 2
        var = np.diag(C @ X @ C.T + D @ W @ D.T)
        r1 = np.diag(C @ (A @ X @ C.T + B @ W @ D.T))
        m0[i] = np.maximum(var, 0.0)
        rho[i] = np.clip(r1 / np.where(var > 0, var, 1.0), -1 + 1e-12, 1 - 1e-12)
        Xf = X[:k, :k]
        frms[i] = np.sqrt(np.maximum(np.diag(Cf @ Xf @ Cf.T + Df @ W @ Df.T), 0.0))
    return NoiseStatistics(float(rate), float(filter_tau), m0, rho, frms)


# -- the bivariate normal of consecutive samples ----------------------------------------------------
def _owens_t(h, a):
    from scipy.special import owens_t

    return owens_t(h, a)


def _bvn_upper(h, k, r):
    """P(X > h, Y > k) for standard normals with correlation r (Owen's T function; element-wise)."""
    from scipy.special import ndtr

    h = np.where(np.asarray(h, float) == 0, 1e-300, h)
    k = np.where(np.asarray(k, float) == 0, 1e-300, k)
    s = np.sqrt(1.0 - r * r)
    # Φ2(-h, -k; r) by Owen (1956): ½Φ(-h) + ½Φ(-k) - T(-h, a_h) - T(-k, a_k) - β
    hh, kk = -h, -k
    ah = (kk - r * hh) / (hh * s)
    ak = (hh - r * kk) / (kk * s)
    beta = np.where(hh * kk > 0, 0.0, 0.5)
    val = 0.5 * ndtr(hh) + 0.5 * ndtr(kk) - _owens_t(hh, ah) - _owens_t(kk, ak) - beta
    return np.clip(val, 0.0, 1.0)


_FAR = 8.5  # standardised levels beyond this: P(X > 8.5) = 9.5e-18, nothing to compute


def _up(h0, h1, r):
    """P(X_0 <= h0, X_1 > h1): an upcrossing between two samples at standardised levels h0, h1
    (zero where both are above ``_FAR``; P(X_1 > h1) where h0 is: then X_0 <= h0 is certain)."""
    from scipy.special import ndtr

    h0, h1 = np.broadcast_arrays(np.asarray(h0, float), np.asarray(h1, float))
    out = np.zeros(h0.shape)
    near = np.minimum(h0, h1) <= _FAR
    calm = near & (h0 > _FAR)
    out[calm] = ndtr(-h1[calm])
    rest = near & ~calm
    if rest.any():
        out[rest] = ndtr(-h1[rest]) - _bvn_upper(h0[rest], h1[rest], r)
    return np.clip(out, 0.0, 1.0)


def crossing_rate(T, m0, rho1, rate: float):
    """ν(T) [1/s]: the rate at which the zero-mean stationary ε crosses out of [-T, T] (module
    docstring), element-wise."""
    u = np.asarray(T, float) / np.sqrt(m0)
    a = np.sqrt((1.0 - rho1) / (1.0 + rho1))
    return 2.0 * rate * 2.0 * _owens_t(u, a)


def threshold_for_rate(per_hour, stats: NoiseStatistics, bias=0.0) -> np.ndarray:
    """(p_f,) T_j with ``crossing_rate`` = ``per_hour`` / 3600 at the worst vertex, plus ``bias``
    (one value or one per channel, input units); ``per_hour`` one value or one per channel."""
    from scipy.optimize import brentq

    h, pf = stats.m0.shape
    target = np.broadcast_to(np.asarray(per_hour, float), (pf,)) / 3600.0
    out = np.zeros(pf)
    for j in range(pf):
        for i in range(h):
            m0, r = stats.m0[i, j], stats.rho1[i, j]
            if m0 <= 0:
                continue

            def excess(u):
                return np.log(crossing_rate(u * np.sqrt(m0), m0, r, stats.rate) + 1e-320) - np.log(target[j])

            u = brentq(excess, 0.0, _U_MAX, xtol=1e-10) if excess(_U_MAX) < 0 < excess(0.0) else (
                0.0 if excess(0.0) <= 0 else _U_MAX)
            out[j] = max(out[j], u * np.sqrt(m0))
    return out + np.broadcast_to(np.asarray(bias, float), (pf,))


def detection_probability(mean: np.ndarray, T: float, m0: float, rho1: float, last_only: bool = False):
    """(K,) the probability that a flag at ±``T`` has risen by each sample when ε has the mean
    ``mean`` (K,) on top of the stationary fault-free noise (m0, rho1): the first-order Markov
    survival of the module docstring, for each sign. With ``last_only`` the probability at the
    last sample (a float): the samples after the mean has settled (to 1e-6 of its size) add one
    and the same factor each, which is applied once."""
    from scipy.special import ndtr

    mean = np.asarray(mean, float)
    K = len(mean)
    n = K
    if last_only and K > 2:
        moving = np.flatnonzero(np.abs(mean - mean[-1]) > 1e-6 * max(float(np.abs(mean).max()), 1e-300))
        n = min(K, (int(moving[-1]) + 3) if moving.size else 2)
    s = np.sqrt(m0)
    logS = np.zeros(n)
    tail = 0.0
    for sign in (1.0, -1.0):
        lev = (T - sign * mean[:n]) / s  # standardised distance to the threshold
        first = np.log(max(float(ndtr(lev[0])), 1e-300))
        up = _up(lev[:-1], lev[1:], rho1)
        stay = np.log1p(-np.minimum(up / np.maximum(ndtr(lev[:-1]), 1e-300), 1.0 - 1e-16))
        logS += np.concatenate([[first], first + np.cumsum(stay)])
        tail += (K - n) * float(stay[-1]) if n < K else 0.0
    if last_only:
        return float(1.0 - np.exp(logS[-1] + tail))
    return 1.0 - np.exp(logS)


def _smallest(prob_at, target: float, guess: float, cap: float) -> float:
    """The smallest a >= 0 with prob_at(a) >= target (prob_at increasing in a), to 0.1 %: a
    bracket from ``guess`` by factors of 2 (inf when none is found below ``cap``), then Brent's
    method on the probit of the probability (smooth and close to linear in a)."""
    from scipy.optimize import brentq
    from scipy.special import ndtri

    if prob_at(0.0) >= target:
        return 0.0
    z = float(ndtri(target))

    def f(a):
        return float(ndtri(min(max(prob_at(a), 1e-15), 1 - 1e-15))) - z

    lo, hi = 0.0, guess
    fhi = f(hi)
    while fhi < 0:
        lo, hi = hi, 2.0 * hi
        if hi > cap:
            return float("inf")
        fhi = f(hi)
    if lo == 0.0:  # shrink from above too: the bracket is then tight on both sides
        while hi > 1e-12 * guess:
            mid = 0.5 * hi
            fm = f(mid)
            if fm < 0:
                lo = mid
                break
            hi = mid
    return float(brentq(f, lo, hi, xtol=1e-12, rtol=1e-3))


def smallest_detectable(E: np.ndarray, T: float, stats: NoiseStatistics, j: int, l: int,
                        probability: float = DETECT_PROBABILITY, worst=min, guess: float | None = None) -> float:
    """The smallest step on channel l that raises flag j (threshold ``T``) within the window of
    ``E`` (the step responses (h, K, p_f, p_f), ``step_response``) with ``probability``, for
    ``worst`` (min: the least probability over the vertices; max: the largest)."""
    def p(a):
        return worst(detection_probability(a * E[i, :, j, l], T, stats.m0[i, j], stats.rho1[i, j], True)
                     for i in range(E.shape[0]))

    g0 = guess if guess is not None and guess > 0 else max(T, 1e-12)
    return _smallest(p, probability, g0, 1e6 * max(T, g0))


@dataclass(frozen=True)
class ChannelReport:
    """One fault channel's figures (worst vertex).

    Attributes
    ----------
    label : str
    threshold : float
        [input units] T for the stated false-alarm rate.
    false_alarm_rate : float
        [1/h] the rate T was set for.
    alarm_rate : float
        [1/h] the crossing rate of T itself at the worst vertex (``false_alarm_rate`` unless a
        floor or given thresholds moved T): the evaluator's false alarms are at or below it.
    noise_std : float
        [input units] std of the fault-free ε (worst vertex).
    f_hat_rms : float
        [input units] RMS of the fault-free f̂.
    rice_zero_rate : float
        [1/s] Rice's zero-upcrossing rate of ε (how fast the noise moves).
    smallest_detectable : float
        [input units] the smallest constant fault flagged with probability ``DETECT_PROBABILITY``
        within ``window`` s (inf: none up to 1e6 x T).
    detection_time : float
        [s] when a constant fault of 2 x ``smallest_detectable`` is flagged with that probability.
    tracking : float
        [rad/s] f̂ follows f within 10 % up to here (at the sample rate; inf: up to Nyquist).
    bandwidth : float
        [rad/s] -3 dB of f̂/f at the sample rate.
    dc : float
        Steady-state ε/f of a constant fault on this channel (worst vertex).
    fault_to_noise : float
        |dc| / ``noise_std``: a unit constant fault in noise std of ε [1/input units].
    isolated_up_to : float
        [input units] the smallest step on this channel that raises another flag with probability
        ``WRONG_FLAG_PROBABILITY`` within the window (inf: none up to 1e6 x T).
    wrong_flag : str
        The label of that other flag ('' when none).
    """

    label: str
    threshold: float
    false_alarm_rate: float
    alarm_rate: float
    noise_std: float
    f_hat_rms: float
    rice_zero_rate: float
    smallest_detectable: float
    detection_time: float
    tracking: float
    bandwidth: float
    dc: float
    fault_to_noise: float
    isolated_up_to: float
    wrong_flag: str

    @property
    def isolable(self) -> bool:
        """Faults of the detectable size raise this flag alone (``isolated_up_to`` above it)."""
        return bool(self.isolated_up_to > self.smallest_detectable)


@dataclass(frozen=True)
class Detectability:
    """What the flags of a design can tell (``analyse_detectability``).

    Attributes
    ----------
    channels : list of ChannelReport
    window : float
        [s] the detection window of ``smallest_detectable``.
    probability : float
        ``DETECT_PROBABILITY``.
    rate : float
        [Hz]
    sensor_noise : ndarray, shape (m,)
        The sensor noise std per output the figures hold for.
    crosstalk_dc : ndarray, shape (p_f, p_f)
        [j, l]: steady-state ε_j per unit constant fault on l.
    crosstalk_edge : ndarray, shape (p_f, p_f)
        [j, l]: |ε_j / f_l| at l's band edge (diagonal zero).
    visibility : ndarray, shape (h, p_f)
        Singular values of S C F per vertex (balanced units): how strongly each fault direction
        shows in the decoupled outputs; p_f nonzero ones = no structurally blind combination.
    weakest : ndarray, shape (p_f,)
        The combination of faults (user units, unit norm) seen least, at the worst vertex.
    noise : NoiseStatistics
    """

    channels: list
    window: float
    probability: float
    rate: float
    sensor_noise: np.ndarray
    crosstalk_dc: np.ndarray
    crosstalk_edge: np.ndarray
    visibility: np.ndarray
    weakest: np.ndarray
    noise: NoiseStatistics

    @property
    def thresholds(self) -> tuple[float, ...]:
        return tuple(float(c.threshold) for c in self.channels)

    @property
    def smallest(self) -> np.ndarray:
        return np.array([c.smallest_detectable for c in self.channels])


def analyse_detectability(model, g: ObserverGains, rate: float, sensor_noise, false_alarm_rate=1.0,
                          window: float = 1.0, filter_tau: float = 0.002, scheme: str = "vertex",
                          bias=0.0, figures=None, decoupling=None, probability: float = DETECT_PROBABILITY,
                          thresholds=None, floor: float = 0.0) -> Detectability:
    """The detectability and isolability of gains ``g`` for ``model`` at ``rate`` Hz.

    Parameters
    ----------
    model : PlantModel
    g : ObserverGains
    rate : float
        [Hz] the rate the observer runs at.
    sensor_noise : float or array_like
        Std of the white sensor noise, one value or one per output (output units).
    false_alarm_rate : float or array_like
        [1/h] per channel (one value for all): the thresholds are set for it.
    window : float
        [s] the smallest detectable fault is flagged within this time with ``probability``.
    filter_tau : float
        [s] the evaluator's low-pass (``DetectionSettings.filter_tau``).
    scheme : str
        The discretisation that runs ("vertex" or "exact").
    bias : float or array_like
        [input units] a deterministic fault-free |f̂| added to the thresholds (the blending error).
    figures : DiscreteFigures, optional
        The design's figures at ``rate`` (core.discrete.discrete_figures) for the tracking band and
        the bandwidth; computed when not given.
    decoupling : Decoupling, optional
        For the visibility of the fault directions (balanced units); from the model when not given.
    thresholds : array_like, optional
        Use these thresholds (e.g. a gains file's) instead of those for ``false_alarm_rate``.
    floor : float
        [input units] no threshold below this (``design --threshold-floor``).

    Returns
    -------
    Detectability
    """
    from .decoupling import compute_decoupling
    from .discrete import discrete_figures

    pf = g.pf
    std = np.broadcast_to(np.asarray(sensor_noise, float), (g.m,)).copy()
    stats = noise_statistics(g, rate, std, filter_tau)
    fa = np.broadcast_to(np.asarray(false_alarm_rate, float), (pf,)).copy()
    bias_v = np.broadcast_to(np.asarray(bias, float), (pf,))
    T = (np.asarray(thresholds, float) if thresholds is not None else
         np.maximum(threshold_for_rate(fa, stats, bias), float(floor)))
    fig = figures if figures is not None else discrete_figures(model, g, rate, scheme)
    K = max(2, int(np.floor(window * rate + 1e-9)) + 1)
    E = step_response(model, g, rate, K, scheme, filter_tau)  # (h, K, pf, pf)
    labels = list(g.labels["faults"])
    chans = []
    for l in range(pf):
        D = smallest_detectable(E, T[l], stats, l, l, probability)
        # the detection time of 2 D at the worst vertex: when the probability first reaches the target
        t_det = float("inf")
        if np.isfinite(D):
            worst = 0.0
            for i in range(g.h):
                P = detection_probability(2 * D * E[i, :, l, l], T[l], stats.m0[i, l], stats.rho1[i, l])
                k = np.flatnonzero(P >= probability)
                worst = max(worst, (k[0] / rate) if k.size else float("inf"))
            t_det = worst
        iso, who = float("inf"), ""
        for j in range(pf):
            if j != l:  # from the step whose crosstalk alone reaches the threshold
                peak = float(np.abs(E[:, :, j, l]).max())
                guess = T[j] / peak if peak > 0 else float("inf")
                a = (smallest_detectable(E, T[j], stats, j, l, WRONG_FLAG_PROBABILITY, max, guess=guess)
                     if guess < 1e6 * max(T[l], 1e-12) else float("inf"))
                if a < iso:
                    iso, who = a, labels[j]
        dc = float(fig.dc[l, l])
        sd = float(np.max(stats.std[:, l]))
        level = max(float(T[l] - bias_v[l]), 0.0)
        nu = max(float(crossing_rate(level, stats.m0[i, l], stats.rho1[i, l], rate)) for i in range(g.h)) * 3600.0
        chans.append(ChannelReport(labels[l], float(T[l]), float(fa[l]), nu, sd, float(np.max(stats.f_hat_rms[:, l])),
                                   float(np.max(stats.rice_zero_rate[:, l])), D, t_det, float(fig.tracking[l]),
                                   float(fig.bandwidth[l]), dc, abs(dc) / sd if sd > 0 else float("inf"), iso, who))
    # the visibility of the fault directions, in balanced units (as the checks state it)
    dec = decoupling if decoupling is not None else compute_decoupling(model)
    bal, decb = dec.scaling.model(model), dec.balanced
    vis = np.empty((g.h, pf))
    weakest, smin = np.zeros(pf), np.inf
    for i, Fb in enumerate(bal.polytope().F):
        _, s, vt = np.linalg.svd(decb.S @ bal.C @ decb.T1 @ Fb)
        vis[i] = s[:pf] if s.size >= pf else np.concatenate([s, np.zeros(pf - s.size)])
        if vis[i, -1] < smin:
            smin = vis[i, -1]
            v = dec.scaling.df * vt[-1]  # back to the user's fault units
            weakest = v / max(np.linalg.norm(v), 1e-300)
    return Detectability(chans, float(window), float(probability), float(rate), std, np.asarray(fig.dc, float),
                         np.asarray(fig.crosstalk_edge, float), vis, weakest, stats)
