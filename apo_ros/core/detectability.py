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

**Smallest detectable fault** (``flag_levels``, ``smallest_detectable_sizes``). A constant
fault a on channel l from sample 0 moves the mean of ε_j along a · E_jl[k], E the step response
of the sampled plant, the discrete observer and the filter (core.discrete.step_response). Whether
the flag rises within ``window`` seconds is a first-passage question of a Gaussian process with a
long memory, which no formula of consecutive samples answers: a first-order Markov chain of the
samples forgets the slow part of the noise from one sample to the next and, for a fault below
the threshold (flagged by the noise riding on it), overstated the probability (0.995 where 17 of
20 simulated runs flagged). So it is counted on ``DETECT_PATHS`` sample paths of the exact noise
model (``noise_paths``: the same linear system, started in its stationary distribution, seeded,
no plant simulated): path q flags a fault of size a exactly when a exceeds its level
min_k (T - n_qk) / E[k], so P(flag | a) is the fraction of levels below a, for every a at once.
The smallest detectable fault D_l is the size flagged on ``probability`` (0.9) of the paths at
the worst vertex; the detection time of a fault of 2 D_l is when that fraction of paths has
flagged it. Below T (a mean that never reaches the threshold) a fault is still flagged by the
noise riding on it, which is why D_l can be smaller than T_l. Every noise figure scales with the
sensor noise, and D with it.

**Isolation**: a step on l raises flag j != l through the crosstalk E_jl; the smallest step on l
that raises flag j with probability 0.1 within the window bounds the faults that are isolated
(flag l alone). The fault-to-noise ratio of a channel is |ε_l / f_l| at DC over the std of ε_l.
"""
from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from .discrete import seen_basis, step_response
from .observer import ObserverCore
from .observer_gains import ObserverGains

__all__ = ["NoiseStatistics", "noise_statistics", "crossing_rate", "threshold_for_rate", "noise_paths", "flag_levels",
           "size_for", "probability_at", "detection_time", "smallest_detectable_sizes", "window_steps", "ChannelReport",
           "Detectability", "analyse_detectability", "DETECT_PROBABILITY", "WRONG_FLAG_PROBABILITY", "DETECT_PATHS"]

DETECT_PROBABILITY = 0.9  # a fault counts as detectable when flagged within the window this often
WRONG_FLAG_PROBABILITY = 0.1  # ... and as isolated while another flag rises less often than this
DETECT_PATHS = 1000  # noise sample paths per vertex for the detection figures (0.9 to +-0.01)
DETECT_SEED = 25  # their seed: a design prints the same figures every time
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

def _eps_systems(g: ObserverGains, rate: float, std, filter_tau: float):
    """Per vertex the fault-free ε as a linear system driven by the sensor noise v_k (white, std
    ``std``): s_{k+1} = A s_k + B v_k, ε_k = C s_k + D v_k with s = [seen observer state; ε_{k-1}],
    and its stationary covariance X: a list of (A, B, C, D, X), and W = cov(v)."""
    import scipy.linalg as sla

    core = ObserverCore(g, "vertex")  # at a vertex both schemes step the vertex's own map
    dt_ns = int(round(1e9 / rate))
    M = core._vertex_step_matrix(dt_ns).reshape(g.h, core.nx, core.nx + core.p + core.m)
    Pb = seen_basis(g)
    nx, p, pf = core.nx, core.p, g.pf
    W = np.diag(np.broadcast_to(np.asarray(std, dtype=float) ** 2, (g.m,)))
    a = float(np.exp(-dt_ns * 1e-9 / filter_tau)) if filter_tau > 0 else 0.0
    out = []
    for i in range(g.h):
        Phi, Gy = Pb @ M[i, :, :nx] @ Pb.T, Pb @ M[i, :, nx + p:]
        Cf, Df = core.Cf_v[i] @ Pb.T, core.Df_v[i]
        k = Phi.shape[0]
        # ε_k = (1 - a)(Cf ξ_k + Df v_k) + a ε_{k-1}
        A = np.block([[Phi, np.zeros((k, pf))], [(1 - a) * Cf, a * np.eye(pf)]])
        B = np.vstack([Gy, (1 - a) * Df])
        C = np.hstack([(1 - a) * Cf, a * np.eye(pf)])
        D = (1 - a) * Df
        Q = B @ W @ B.T
        # scipy's direct solver warns of an ill-conditioned Kronecker system on observers with slow
        # modes (the vehicle's: |eig| 0.99998 at 1 kHz) although its solution is exact to 1e-15..1e-11:
        # the residual is checked instead of the condition number
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", sla.LinAlgWarning)
            X = sla.solve_discrete_lyapunov(A, Q)
        resid = np.linalg.norm(A @ X @ A.T - X + Q) / max(float(np.linalg.norm(Q)), 1e-300)
        if not np.isfinite(resid) or resid > 1e-6:  # said only when it matters (the figures are then unreliable)
            warnings.warn(f"the fault-free noise statistics at vertex {i + 1} and {rate:g} Hz are inexact (Lyapunov "
                          f"residual {resid:.2g}): the observer has a mode too close to the unit circle", RuntimeWarning)
        out.append((A, B, C, D, (X + X.T) / 2, Cf, Df, k))
    return out, W


def noise_statistics(g: ObserverGains, rate: float, std, filter_tau: float) -> NoiseStatistics:
    """``NoiseStatistics`` of ε at every vertex: a discrete Lyapunov equation on the observer's seen
    state and the filter, driven by white noise of std ``std`` (one value or one per output)."""
    systems, W = _eps_systems(g, rate, std, filter_tau)
    pf = g.pf
    m0, rho, frms = (np.empty((g.h, pf)) for _ in range(3))
    for i, (A, B, C, D, X, Cf, Df, k) in enumerate(systems):
        var = np.diag(C @ X @ C.T + D @ W @ D.T)
        r1 = np.diag(C @ (A @ X @ C.T + B @ W @ D.T))
        m0[i] = np.maximum(var, 0.0)
        rho[i] = np.clip(r1 / np.where(var > 0, var, 1.0), -1 + 1e-12, 1 - 1e-12)
        Xf = X[:k, :k]
        frms[i] = np.sqrt(np.maximum(np.diag(Cf @ Xf @ Cf.T + Df @ W @ Df.T), 0.0))
    return NoiseStatistics(float(rate), float(filter_tau), m0, rho, frms)


# -- the rate of threshold crossings: the bivariate normal of consecutive samples ----------------------------------------------------
def _owens_t(h, a):
    from scipy.special import owens_t

    return owens_t(h, a)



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


# -- the detection of a step: sample paths of the exact noise model ---------------------------------
def noise_paths(g: ObserverGains, rate: float, std, filter_tau: float, steps: int, paths: int = DETECT_PATHS,
                seed: int = DETECT_SEED) -> np.ndarray:
    """(h, paths, steps, p_f) float32: per vertex ``paths`` fault-free sample paths of ε over
    ``steps`` samples: the system of ``noise_statistics`` started in its stationary distribution
    and driven by seeded white noise, the same draws at every vertex (deterministic: a design
    prints the same figures every time). All vertices are stepped together."""
    systems, W = _eps_systems(g, rate, std, filter_tau)
    z0, V = _draws(paths, systems[0][0].shape[0], steps, g.m, seed)
    sd = np.sqrt(np.diag(W))
    At = np.stack([A.T for A, *_ in systems])
    Bt = np.stack([(B * sd).T for _, B, *_ in systems])
    Ct = np.stack([C.T for _, _, C, *_ in systems])
    Dt = np.stack([(D * sd).T for _, _, _, D, *_ in systems])
    s = np.empty((g.h, paths, At.shape[1]))
    for i, (*_, X, _, _, _) in enumerate(systems):
        lam, U = np.linalg.eigh(X)
        s[i] = z0 @ (U * np.sqrt(np.maximum(lam, 0.0))).T
    out = np.empty((g.h, paths, steps, g.pf), np.float32)
    chunk = 128
    d = At.shape[1]
    f32 = np.float32  # sampling noise: single precision halves the memory traffic, which is the cost
    At, Bt, Ct, Dt, s = (x.astype(f32) for x in (At, Bt, Ct, Dt, s))
    hist = np.empty((chunk, paths, d), f32)
    for i in range(g.h):  # per vertex: 2-D products (BLAS), the noise into the state in one product per chunk
        si = s[i]
        for a in range(0, steps, chunk):
            b = min(a + chunk, steps)
            Vc = V[a:b].reshape(-1, g.m)
            VB = (Vc @ Bt[i]).reshape(b - a, paths, d)
            for k in range(b - a):
                hist[k] = si
                si = si @ At[i] + VB[k]
            eps = (hist[:b - a].reshape(-1, d) @ Ct[i] + Vc @ Dt[i]).reshape(b - a, paths, g.pf)
            out[i, :, a:b] = eps.transpose(1, 0, 2)
    return out


_DRAWS: dict = {}


def _draws(paths: int, dim: int, steps: int, m: int, seed: int):
    """The seeded standard normals of ``noise_paths`` (the last set kept: a tuning asks for the
    same ones for every candidate)."""
    key = (paths, dim, steps, m, seed)
    if key not in _DRAWS:
        rng = np.random.default_rng(seed)
        _DRAWS.clear()
        _DRAWS[key] = (rng.standard_normal((paths, dim)), rng.standard_normal((steps, paths, m), dtype=np.float32))
    return _DRAWS[key]


def flag_levels(mean: np.ndarray, T: float, noise: np.ndarray) -> np.ndarray:
    """(paths,) for each noise path (paths, K) the smallest a >= 0 at which |a·mean_k + n_k|
    exceeds T at some sample k of the window (``mean`` (K,): ε per unit fault): the path flags a
    fault of size a exactly when a is above its level, so P(flagged within the window | a) is the
    fraction of levels <= a. The crossing of -T on the far side of a growing mean is left out
    (it only becomes rarer as a grows: below the fault-free rate). inf for a path that a mean of
    zero never lets cross."""
    mean = np.asarray(mean, float)
    use = np.abs(mean) > 1e-12 * max(float(np.abs(mean).max()), 1e-300)
    if not use.any():
        return np.full(noise.shape[0], np.inf)
    sgn = np.sign(mean[use])
    lv = (T - noise[:, use] * sgn) / np.abs(mean[use])
    return np.maximum(lv.min(axis=1), 0.0)


def size_for(levels: np.ndarray, probability: float) -> float:
    """The smallest a flagged on at least ``probability`` of the paths (``flag_levels``)."""
    lv = np.sort(np.asarray(levels, float))
    k = int(np.ceil(probability * lv.size)) - 1
    return float(lv[min(max(k, 0), lv.size - 1)])


def probability_at(levels: np.ndarray, size: float) -> float:
    """The fraction of paths that flag a fault of ``size`` (``flag_levels``)."""
    return float(np.mean(np.asarray(levels) <= size))


def detection_time(size: float, mean: np.ndarray, T: float, noise: np.ndarray, probability: float,
                   rate: float) -> float:
    """[s] the time by which a fault of ``size`` has been flagged on ``probability`` of the
    noise paths (inf: not within the window)."""
    hit = np.abs(size * np.asarray(mean, float)[None, :] + noise) > T
    first = np.where(hit.any(axis=1), hit.argmax(axis=1), np.iinfo(np.int64).max)
    k = np.sort(first)[min(int(np.ceil(probability * first.size)) - 1, first.size - 1)]
    return float(k / rate) if k < np.iinfo(np.int64).max else float("inf")


def smallest_detectable_sizes(model, g: ObserverGains, rate: float, std, filter_tau: float, window: float,
                              thresholds, channels=None, scheme: str = "vertex",
                              probability: float = DETECT_PROBABILITY) -> np.ndarray:
    """(p_f,) the smallest constant fault per channel flagged within ``window`` s with
    ``probability`` at the worst vertex (inf for the channels not in ``channels``)."""
    pf = g.pf
    chans = range(pf) if channels is None else list(channels)
    out = np.full(pf, np.inf)
    if not chans:
        return out
    K = window_steps(window, rate)
    E = step_response(model, g, rate, K, scheme, filter_tau)
    worst = np.zeros(pf)
    for i, n in enumerate(noise_paths(g, rate, std, filter_tau, K)):  # (paths, K, p_f) per vertex
        for j in chans:
            worst[j] = max(worst[j], size_for(flag_levels(E[i, :, j, j], thresholds[j], n[:, :, j]), probability))
    out[list(chans)] = worst[list(chans)]
    return out


def window_steps(window: float, rate: float) -> int:
    """Samples in a detection window of ``window`` s at ``rate`` (the step's own sample included)."""
    return max(2, int(np.floor(window * rate + 1e-9)) + 1)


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
    levels : ndarray, shape (h, p_f, paths)
        Per vertex and channel the ``flag_levels`` of a step on that channel: the smallest
        detectable fault and ``probability`` come from them.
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
    levels: np.ndarray

    @property
    def thresholds(self) -> tuple[float, ...]:
        return tuple(float(c.threshold) for c in self.channels)

    @property
    def smallest(self) -> np.ndarray:
        return np.array([c.smallest_detectable for c in self.channels])

    def probability_of(self, size: float, channel: int) -> tuple[float, float]:
        """The probability that a step of ``size`` on ``channel`` raises its flag within the
        window: (least, largest) over the vertices (the noise paths' ``flag_levels``)."""
        p = [probability_at(lv, size) for lv in self.levels[:, channel]]
        return float(min(p)), float(max(p))


def analyse_detectability(model, g: ObserverGains, rate: float, sensor_noise, false_alarm_rate=1.0,
                          window: float = 1.0, filter_tau: float = 0.002, scheme: str = "vertex",
                          bias=0.0, figures=None, decoupling=None, probability: float = DETECT_PROBABILITY,
                          thresholds=None, floor: float = 0.0, paths: int = DETECT_PATHS) -> Detectability:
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
    paths : int
        Noise sample paths per vertex for the detection figures (``noise_paths``).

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
    K = window_steps(window, rate)
    E = step_response(model, g, rate, K, scheme, filter_tau)  # (h, K, pf, pf)
    labels = list(g.labels["faults"])
    levels = np.empty((g.h, pf, paths))
    t_det = np.zeros(pf)
    wrong = np.full((pf, pf), np.inf)  # [j, l]: the step on l that raises flag j with WRONG_FLAG_PROBABILITY
    D = np.zeros(pf)
    noises = []
    for i, n in enumerate(noise_paths(g, rate, std, filter_tau, K, paths)):
        for l in range(pf):
            levels[i, l] = flag_levels(E[i, :, l, l], T[l], n[:, :, l])
            for j in range(pf):
                if j != l:
                    wrong[j, l] = min(wrong[j, l], size_for(flag_levels(E[i, :, j, l], T[j], n[:, :, j]),
                                                            WRONG_FLAG_PROBABILITY))
        noises.append(n)
    for l in range(pf):
        D[l] = max(size_for(levels[i, l], probability) for i in range(g.h))
        t_det[l] = (max(detection_time(2 * D[l], E[i, :, l, l], T[l], noises[i][:, :, l], probability, rate)
                        for i in range(g.h)) if np.isfinite(D[l]) else float("inf"))
    del noises
    chans = []
    for l in range(pf):
        others = [j for j in range(pf) if j != l]
        jw = min(others, key=lambda j: wrong[j, l]) if others else None
        iso, who = (float(wrong[jw, l]), labels[jw]) if jw is not None and np.isfinite(wrong[jw, l]) else (float("inf"), "")
        dc = float(fig.dc[l, l])
        sd = float(np.max(stats.std[:, l]))
        level = max(float(T[l] - bias_v[l]), 0.0)
        nu = max(float(crossing_rate(level, stats.m0[i, l], stats.rho1[i, l], rate)) for i in range(g.h)) * 3600.0
        chans.append(ChannelReport(labels[l], float(T[l]), float(fa[l]), nu, sd, float(np.max(stats.f_hat_rms[:, l])),
                                   float(np.max(stats.rice_zero_rate[:, l])), float(D[l]), float(t_det[l]),
                                   float(fig.tracking[l]), float(fig.bandwidth[l]), dc,
                                   abs(dc) / sd if sd > 0 else float("inf"), iso, who))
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
                         np.asarray(fig.crosstalk_edge, float), vis, weakest, stats, levels)
