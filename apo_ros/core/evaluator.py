"""Residual evaluation: per-actuator fault flags with a threshold and hysteresis (no ROS).

The per-actuator evaluation signal is the fault law's output, f_hat = Γ U (r + σ ∫ r) (50): the
residual r projected onto each actuator's fault direction and integrated, i.e. the residual
turned into one signal per actuator. The residual itself cannot serve: once f_hat has caught
up with a constant fault, r returns to zero while the fault is still there.

    ε_j  = first-order low-pass of f_hat_j (time constant ``filter_tau``, exact for any dt)
    flag_j rises when |ε_j| > threshold_j, and falls once |ε_j| < release_ratio * threshold_j
    has held for ``hold_time`` seconds (so a sinusoidal fault crossing zero stays flagged).
    For ``warmup`` seconds after a (re)start no flag rises: the estimate is still converging
    from its initial condition (an observer started on a running plant).

``design`` sets the thresholds for a false-alarm rate from the noise statistics of ε
(core.detectability); ``derive_thresholds`` (safety * max_t |ε_j(t)| of a fault-free run after a
settling time) is the simulated cross-check behind ``design --calibrate``.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from .observer import forward_substitution


class Detection(NamedTuple):
    """The evaluator over a record of N samples (unpacks as ``flags, eps``).

    Attributes
    ----------
    flags : ndarray of bool, shape (N, p_f)
        Fault flag per sample and fault channel.
    eps : ndarray, shape (N, p_f)
        The evaluation signal: f̂ low-pass filtered (``filter_tau``), compared with the threshold.
    """

    flags: np.ndarray
    eps: np.ndarray


@dataclass(frozen=True)
class DetectionSettings:
    """How the residual evaluator turns f̂ into fault flags (``detection.*`` parameters).

    Attributes
    ----------
    threshold : tuple of float, length p_f
        Per fault channel [input units]: a flag rises when |ε_j| exceeds it.
    release_ratio : float
        A flag may fall once |ε_j| < release_ratio * threshold_j (hysteresis), in (0, 1].
    hold_time : float
        [s] ... for this long without interruption.
    filter_tau : float
        [s] time constant of the first-order low-pass that makes ε from f̂ (0: none).
    warmup : float
        [s] after a (re)start no flag rises while the estimate converges.
    """

    threshold: tuple[float, ...]
    release_ratio: float = 0.5
    hold_time: float = 0.3  # s
    filter_tau: float = 0.002  # s
    warmup: float = 1.0  # s after a (re)start during which no flag rises (the estimate converges)

    def validate(self, p: int) -> None:
        from ..errors import GainsError

        if len(self.threshold) != p or not all(np.isfinite(t) and t > 0 for t in self.threshold):
            raise GainsError(f"needs {p} positive finite thresholds, got {list(self.threshold)}", "detection.threshold")
        if not (0 < self.release_ratio <= 1):
            raise GainsError(f"must be in (0, 1], got {self.release_ratio}", "detection.release_ratio")
        if not (np.isfinite(self.hold_time) and self.hold_time >= 0):
            raise GainsError(f"must be >= 0, got {self.hold_time}", "detection.hold_time")
        if not (np.isfinite(self.filter_tau) and self.filter_tau >= 0):
            raise GainsError(f"must be >= 0, got {self.filter_tau}", "detection.filter_tau")
        if not (np.isfinite(self.warmup) and self.warmup >= 0):
            raise GainsError(f"must be >= 0, got {self.warmup}", "detection.warmup")


class ResidualEvaluator:
    """Per-channel fault flags from f̂ with a threshold and hysteresis (see the module docstring).

    Parameters
    ----------
    settings : DetectionSettings
    """

    def __init__(self, settings: DetectionSettings):
        self.update(settings)
        self.reset()

    def update(self, settings: DetectionSettings) -> None:
        """New settings from the next sample on; ε, the flags and the hold timers carry over."""
        self.s = settings
        self.on = np.asarray(settings.threshold, dtype=float)
        self.off = self.on * settings.release_ratio
        self.hold_ns = int(round(settings.hold_time * 1e9))
        self.warmup_ns = int(round(settings.warmup * 1e9))

    def reset(self) -> None:
        p = self.on.size
        self.eps = np.zeros(p)
        self.flags = np.zeros(p, dtype=bool)
        self.quiet_since = np.full(p, -1, dtype=np.int64)  # stamp since |ε| < off, -1: not quiet
        self.t_ns: int | None = None
        self.t0_ns: int | None = None

    def step(self, t_ns: int, f_hat: np.ndarray) -> np.ndarray:
        """Update with one sample; returns the flags (a view, do not keep)."""
        if self.t0_ns is None:
            self.t0_ns = t_ns
        if self.t_ns is None or self.s.filter_tau == 0:
            self.eps[:] = f_hat
        else:
            a = np.exp(-(t_ns - self.t_ns) * 1e-9 / self.s.filter_tau)
            self.eps *= a
            self.eps += (1.0 - a) * f_hat
        self.t_ns = t_ns
        mag = np.abs(self.eps)
        rise = mag > self.on
        if t_ns - self.t0_ns < self.warmup_ns:
            rise[:] = False
        quiet = mag < self.off
        self.quiet_since[~quiet] = -1
        newly = quiet & (self.quiet_since < 0)
        self.quiet_since[newly] = t_ns
        fall = self.flags & quiet & (t_ns - self.quiet_since >= self.hold_ns)
        self.flags |= rise
        self.flags &= ~fall
        return self.flags

    def run(self, t_ns: np.ndarray, f_hat: np.ndarray) -> Detection:
        """``step`` over a record: t_ns (N,) [ns], f_hat (N, p_f) -> Detection (flags, eps),
        continuing from the evaluator's state (so a long record can be fed block by block).
        Vectorised: the same numbers as ``step`` sample by sample, to rounding (ε by
        ``first_order`` when the period is constant; the flags from the last rise or release
        before each sample)."""
        t = np.asarray(t_ns, dtype=np.int64)
        F = np.asarray(f_hat, dtype=float)
        N = len(t)
        p = self.on.size
        if N == 0:
            return Detection(np.zeros((0, p), bool), np.zeros((0, p)))
        if self.t0_ns is None:
            self.t0_ns = int(t[0])
        E = self._eps(t, F)
        mag = np.abs(E)
        k = np.arange(N)[:, None]
        rise = mag > self.on
        rise[t - self.t0_ns < self.warmup_ns] = False
        quiet = mag < self.off
        prev_quiet = np.vstack([(self.quiet_since >= 0)[None, :], quiet[:-1]])
        run_start = np.maximum.accumulate(np.where(quiet & ~prev_quiet, k, -1), axis=0)
        since = np.where(run_start >= 0, t[np.maximum(run_start, 0)], self.quiet_since[None, :])
        fall = quiet & (t[:, None] - since >= self.hold_ns)
        last = np.maximum.accumulate(np.where(rise | fall, k, -1), axis=0)
        cols = np.arange(p)[None, :]
        flags = np.where(last >= 0, ~fall[np.maximum(last, 0), cols], self.flags[None, :])
        self.eps = E[-1].copy()
        self.flags = flags[-1].copy()
        self.quiet_since = np.where(quiet[-1], since[-1], -1).astype(np.int64)
        self.t_ns = int(t[-1])
        return Detection(flags, E)

    def _eps(self, t: np.ndarray, F: np.ndarray) -> np.ndarray:
        """ε over a record from the current state, as ``step`` computes it."""
        tau = self.s.filter_tau
        if tau == 0:
            return F.copy()
        E = np.empty_like(F)
        if self.t_ns is None:
            E[0] = F[0]
            start, prev_t, prev = 1, int(t[0]), F[0]
        else:
            start, prev_t, prev = 0, self.t_ns, self.eps
        if start >= len(t):
            return E
        dts = np.diff(np.concatenate([[prev_t], t[start:]]))
        if np.all(dts == dts[0]):
            a = np.exp(-int(dts[0]) * 1e-9 / tau)  # step's expression: the same double
            E[start:] = first_order(a, (1.0 - a) * F[start:], prev)
            return E
        eps = prev.copy()
        for j in range(start, len(t)):
            a = np.exp(-int(dts[j - start]) * 1e-9 / tau)
            eps *= a
            eps += (1.0 - a) * F[j]
            E[j] = eps
        return E


def first_order(a: float, c: np.ndarray, e0: np.ndarray) -> np.ndarray:
    """E_k = a E_{k-1} + c_k for k = 0..N-1 with E_{-1} = e0 (c (N, p), e0 (p,) -> E (N, p)),
    in compiled code: the recursion is the unit lower-bidiagonal system E_k - a E_{k-1} = c_k,
    solved by ``forward_substitution`` (LAPACK ``dtbtrs``, every column at once), which computes
    c_k - (-a) E_{k-1}, the recursion's own operations: equal to the sample-by-sample loop
    (bit for bit with the OpenBLAS here; to rounding wherever a BLAS fuses the multiply-add).
    A blocked product with powers of a was 3.7x slower (16 ms against 4.3 ms for 100 000 x 2,
    most of it a Python loop holding the GIL that the reading thread waits for)."""
    c = np.asarray(c, dtype=float)
    N, p = c.shape
    if N == 0:
        return np.zeros((0, p))
    ab = np.empty((2, N))  # band storage: the unit diagonal (not read), then -a below it
    ab[0] = 1.0
    ab[1] = -a
    rhs = np.array(c, order="F")  # a copy, solved in place
    rhs[0] += a * np.asarray(e0, dtype=float)
    return forward_substitution(ab, rhs, overwrite=True)


def filtered(t_ns: np.ndarray, f_hat: np.ndarray, tau: float) -> np.ndarray:
    """The evaluation signal ε over a record (same filter as the evaluator)."""
    ev = ResidualEvaluator(DetectionSettings(threshold=(1.0,) * f_hat.shape[1], filter_tau=tau))
    return ev.run(t_ns, f_hat)[1]


def derive_thresholds(t_ns: np.ndarray, f_hat_fault_free: np.ndarray, settle: float = 2.0,
                      safety: float = 1.5, filter_tau: float | None = None) -> tuple[float, ...]:
    """threshold_j = safety * max |ε_j| over a fault-free record, after ``settle`` seconds."""
    eps = filtered(t_ns, f_hat_fault_free, DetectionSettings.filter_tau if filter_tau is None else filter_tau)
    sel = (t_ns - t_ns[0]) * 1e-9 >= settle
    if not np.any(sel):
        raise ValueError(f"the fault-free record is shorter than the settling time {settle} s")
    peak = np.abs(eps[sel]).max(axis=0)
    floor = 1e-9  # a noise-free run would give a zero threshold
    return tuple(float(max(safety * pk, floor)) for pk in peak)
