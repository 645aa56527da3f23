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
import warnings
from dataclasses import asdict, dataclass, field, replace

from ._lazy import cvxpy as cp  # imported on first use: a bad model is refused without it (~2-3 s)
import numpy as np
import scipy.linalg as sla

from .checks import CheckReport, run_checks
from .dae import intersample_model
from .discrete import STABLE, discrete_figures, discrete_stability, lowest_stable_rate, spectral_radius
from .decoupling import RANK_RTOL, Decoupling, compute_decoupling
from ..errors import ApoError, AssumptionError, DesignError, ParameterError
from .model import AffineMatrix, PlantModel
from .observer_gains import ObserverGains, error_dynamics
from .tuning import (TuningReport, analyse, bandwidths, crosstalk, dc_gain, fault_loops, loop_tracking_bandwidth,
                     noise_gains, tune_gamma)

# tolerances of the independent verification (relative to the size of the terms involved)
EQ_RTOL = 1e-8


@dataclass(frozen=True)
class Specification:
    """What the fault estimate must do, per fault channel (``design --track-band --detect
    --false-alarm-rate --detect-within``; docs/tuning.md#designing-from-a-specification).

    Attributes
    ----------
    track_band : tuple of float, optional
        [rad/s] f̂ follows f within 10 % up to this frequency, at the sample rate (one value for
        every channel or one per channel).
    detect : tuple of float, optional
        [input units] the smallest constant fault that must be flagged: within ``window`` s with
        probability 0.9 (core.detectability), one value or one per channel.
    false_alarm_rate : tuple of float
        [1/h] the thresholds are set for it (one value or one per channel).
    window : float
        [s] the time within which a fault of the ``detect`` size must be flagged.
    floor : float
        [input units] no threshold below this (``design --threshold-floor``): the tuning judges
        the detectable size with the thresholds the gains file will have.
    """

    track_band: tuple[float, ...] | None = None
    detect: tuple[float, ...] | None = None
    false_alarm_rate: tuple[float, ...] = (1.0,)
    window: float = 1.0
    floor: float = 0.01

    @property
    def designs(self) -> bool:
        """The tuning is chosen by it (a tracking band or a detectable size is asked for)."""
        return self.track_band is not None or self.detect is not None

    def per_channel(self, name: str, pf: int) -> np.ndarray:
        """(p_f,) the values of ``name``; 0 (track_band) or inf (detect) where not asked for."""
        v = getattr(self, name)
        if v is None:
            return np.full(pf, 0.0 if name == "track_band" else np.inf)
        return np.broadcast_to(np.asarray(v, dtype=float), (pf,)).copy()

    def validate(self, pf: int, rate: float) -> None:
        """ParameterError naming the ``design`` option: a wrong count, a value not positive or not
        finite, a band at or above the Nyquist frequency."""
        for name, opt in (("track_band", "--track-band"), ("detect", "--detect"),
                          ("false_alarm_rate", "--false-alarm-rate")):
            v = getattr(self, name)
            if v is None:
                continue
            vals = list(v) if isinstance(v, (list, tuple, np.ndarray)) else [v]
            if len(vals) not in (1, pf):
                raise ParameterError(f"needs 1 or {pf} values (one per fault channel), got {len(vals)}", opt)
            for x in vals:
                if isinstance(x, bool) or not isinstance(x, (int, float, np.floating)) or not (np.isfinite(x) and x > 0):
                    raise ParameterError(f"needs positive finite numbers, got {x!r}", opt)
            if name == "track_band" and max(vals) >= np.pi * rate:
                raise ParameterError(f"{max(vals):g} rad/s is at or above the Nyquist frequency pi x {rate:g} Hz = "
                                     f"{np.pi * rate:.4g} rad/s: nothing sampled at --rate follows it", opt)
        if not (isinstance(self.floor, (int, float)) and np.isfinite(self.floor) and self.floor >= 0):
            raise ParameterError(f"must be >= 0, got {self.floor!r}", "--threshold-floor")
        w = self.window
        if isinstance(w, bool) or not isinstance(w, (int, float)) or not (np.isfinite(w) and 0 < w <= 60):
            raise ParameterError(f"needs a positive number of seconds (at most 60), got {w!r}", "--detect-within")
        if w * rate < 2:
            raise ParameterError(f"{w:g} s is less than two samples at {rate:g} Hz", "--detect-within")


@dataclass(frozen=True)
class ApoOptions:
    """Options of the APO design. The tuning knobs say what the fault estimate should do; the
    raw knobs (``sigma``, ``gain_scale``, ``gamma``) set (50) directly and switch the tuning off.

    Tuning (the default): every fault channel j gets f̂_j/f_j = c_j (s + σ) / (s² + (α_j + c_j) s
    + c_j σ), a second-order low-pass with damping ``damping``, the same on every plant
    (``tuning.FaultLoop``), by two extra linear constraints in the LMI (``structure``
    "decoupled", F constant over θ): N_i F = -F diag(α) (the fault directions are eigenvectors
    of the error dynamics) and Fᵀ Q F diagonal, and Γ = diag(c_j / (Fᵀ Q F)_jj). Then a fault on
    one channel never shows on another. Each channel is as fast as ``noise_limit`` allows - the
    RMS of its fault-free f̂ at white sensor noise of std ``sensor_noise`` on every output, at
    ``rate`` Hz - up to ``max_bandwidth``; or exactly ``bandwidth`` (rad/s, one value or one
    per channel) when given. ``structure`` "classic" (or "auto" where the decoupled LMI is
    infeasible, F varies with θ, or the eliminated formulation is used) keeps the paper's LMI
    and fits Γ = D (Fᵀ Q F)⁻¹ D to the same bandwidths (channels then couple a little).
    """

    # tuning
    bandwidth: tuple[float, ...] | None = None  # -3 dB bandwidth of f̂/f per fault channel [rad/s]
    max_bandwidth: float = 50.0  # [rad/s] the fastest a channel gets when bandwidth is None
    noise_limit: float | tuple[float, ...] = 0.048  # fault-free f̂ RMS (input units) at sensor_noise: 1 or p_f values
    sensor_noise: float | tuple[float, ...] = 0.01  # std of the white noise on the outputs (output units): 1 or m values
    rate: float = 1000.0  # [Hz] the sample rate the observer runs at: noise, stability and figures are stated there
    discretization: str = "vertex"  # the scheme the observer runs ("vertex" or "exact"): verified at ``rate``
    damping: float = 0.85  # ζ of the fault loop
    proportional: float | tuple[float, ...] | None = None  # κ = c / ω_n per channel (< 2 ζ); None: chosen per channel
    structure: str = "auto"  # "decoupled", "classic" or "auto"
    spec: Specification | None = None  # per-channel requirements: the tuning then meets them with the least noise
    # raw knobs (experts): any of them set means no tuning: Γ = gain_scale * diag(gamma), σ = sigma
    sigma: float | None = None  # σ of (9)/(50) (raw default 50)
    gamma: tuple[float, ...] | None = None  # diag of the base learning rate Γ0 (raw default ones)
    gain_scale: float | None = None  # Γ = gain_scale * Γ0 (raw default 10)
    # the LMI
    mu: float = 0.5  # μ of Lemma 1
    decay: float = 0.0  # [1/s] the state error decays at least this fast: Re eig(N_i) < -decay (2 decay Q in (33))
    margin: float = 1e-3  # Ξ_i (balanced) <= -margin I
    p_min: float = 1e-3  # P1 = P2 = P3 = p_min I
    w_reg: float = 1e-3
    equalities: str = "exact"  # or "relaxed" (Remark 1, corrected)
    t1_method: str = "fault-preserving"  # or "pinv" (the paper's (28))
    solver: str = "CLARABEL"
    formulation: str = "joint"  # or "eliminated": W~_i removed by the projection lemma (large models)

    @property
    def raw(self) -> bool:
        """The raw knobs are in use (no tuning)."""
        return self.sigma is not None or self.gain_scale is not None or self.gamma is not None

    def limits(self, pf: int) -> np.ndarray:
        """(p_f,) the noise limit per fault channel."""
        return np.broadcast_to(np.asarray(self.noise_limit, dtype=float), (pf,)).copy()

    def noise_std(self, m: int) -> np.ndarray:
        """(m,) the sensor noise std per output."""
        return np.broadcast_to(np.asarray(self.sensor_noise, dtype=float), (m,)).copy()

    def validate(self, pf: int, m: int | None = None) -> None:
        for name, count in (("noise_limit", (1, pf)), ("sensor_noise", (1, m) if m else None)):
            v = getattr(self, name)
            vals = list(v) if isinstance(v, (list, tuple, np.ndarray)) else [v]
            ok = all(not isinstance(x, bool) and isinstance(x, (int, float, np.floating)) and np.isfinite(x) and x > 0
                     for x in vals) and (count is None or len(vals) in count)
            if not ok:
                what = "fault channel" if name == "noise_limit" else "output"
                want = f"1 or {count[1]} positive values (one per {what})" if count else "positive values"
                raise ParameterError(f"needs {want}, got {v!r}", f"option {name}")
        pos = ["mu", "margin", "p_min", "max_bandwidth", "rate", "damping"]
        for name in pos + [n for n in ("sigma", "gain_scale") if getattr(self, n) is not None]:
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (np.isfinite(v) and v > 0):
                raise ParameterError(f"must be a positive number, got {v!r}", f"option {name}")
        if not (np.isfinite(self.decay) and self.decay >= 0):
            raise ParameterError(f"must be >= 0, got {self.decay}", "option decay")
        if not (np.isfinite(self.w_reg) and self.w_reg >= 0):
            raise ParameterError(f"must be >= 0, got {self.w_reg}", "option w_reg")
        if self.proportional is not None:
            ks = np.atleast_1d(np.asarray(self.proportional, dtype=float))
            if ks.ndim != 1 or ks.size not in (1, pf) or not np.all(np.isfinite(ks) & (ks > 0) & (ks < 2 * self.damping)):
                raise ParameterError(f"needs 1 or {pf} values in (0, 2 * damping = {2 * self.damping:g}) (the fault pole "
                                  f"alpha = (2 zeta - kappa) omega_n must be positive), got {self.proportional!r}",
                                  "option proportional")
        for name in ("gamma", "bandwidth"):
            v = getattr(self, name)
            if v is None:
                continue
            ok = isinstance(v, (list, tuple)) and len(v) in ((1, pf) if name == "bandwidth" else (pf,))
            if not ok or not all(isinstance(x, (int, float)) and np.isfinite(x) and x > 0 for x in v):
                want = f"1 or {pf}" if name == "bandwidth" else f"{pf}"
                raise ParameterError(f"needs {want} positive entries (one per fault channel), got {v!r}", f"option {name}")
        if self.spec is not None:
            self.spec.validate(pf, self.rate)
            if self.spec.designs and (self.raw or self.bandwidth is not None):
                raise ParameterError("a specification (--track-band, --detect) chooses the loops itself; it cannot be "
                                     "combined with --bandwidth or the raw knobs sigma, gain_scale, gamma",
                                     "--track-band" if self.spec.track_band is not None else "--detect")
        if self.raw and self.bandwidth is not None:
            raise ParameterError("bandwidth is a tuning target; it cannot be combined with the raw knobs sigma, "
                              "gain_scale, gamma", "option bandwidth")
        if self.structure not in ("auto", "decoupled", "classic"):
            raise ParameterError(f"must be 'auto', 'decoupled' or 'classic', got {self.structure!r}", "option structure")
        if self.formulation not in ("joint", "eliminated"):
            raise ParameterError(f"must be 'joint' or 'eliminated', got {self.formulation!r}", "option formulation")
        if self.formulation == "eliminated" and self.equalities != "exact":
            raise ParameterError("the eliminated formulation needs equalities='exact'", "option formulation")
        if self.equalities not in ("exact", "relaxed"):
            raise ParameterError(f"must be 'exact' or 'relaxed', got {self.equalities!r}", "option equalities")
        if self.structure == "decoupled" and (self.formulation != "joint" or self.equalities != "exact" or self.raw):
            raise ParameterError("the decoupled structure needs the joint formulation, exact equalities and the tuning "
                              "(no raw knobs)", "option structure")
        if self.discretization not in ("vertex", "exact"):
            raise ParameterError(f"must be 'vertex' or 'exact', got {self.discretization!r}", "option discretization")
        if self.t1_method not in ("fault-preserving", "pinv"):
            raise ParameterError(f"must be 'fault-preserving' or 'pinv', got {self.t1_method!r}", "option t1_method")
        if self.solver.upper() not in cp.installed_solvers():
            raise ParameterError(f"solver {self.solver!r} not installed ({cp.installed_solvers()})", "option solver")

    def raw_gamma(self, pf: int) -> np.ndarray:
        base = np.ones(pf) if self.gamma is None else np.asarray(self.gamma, dtype=float)
        return (10.0 if self.gain_scale is None else self.gain_scale) * np.diag(base)

    @property
    def raw_sigma(self) -> float:
        return 50.0 if self.sigma is None else float(self.sigma)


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
    tuning: TuningReport | None = None


# ----------------------------------------------------------------------------------------------
# shared pieces


def base_gains(model: PlantModel, dec: Decoupling, K: np.ndarray, kind: str) -> ObserverGains:
    """N_i, L_i, G_i from K_i (25), (26), (16), plus everything the run time needs. The observer's
    fault directions are T1 F_i: the fault enters the z equation as T1 F f, so the error
    dynamics are e' = N e + T1 F e_f with no bias term (F itself when T1 F = F, as in the paper)."""
    poly = model.polytope()
    T1, T2 = dec.T1, dec.T2
    N = np.einsum("ij,hjk->hik", T1, poly.A) + K @ model.C
    L = N @ T2 - K
    G = np.einsum("ij,hjk->hik", T1, poly.B)
    lab = model.labels
    return ObserverGains(
        kind=kind, T1=T1, T2=T2, S=dec.S, C=model.C.copy(), K=K, N=N, L=L, G=G,
        F=np.einsum("ij,hjk->hik", T1, poly.F),
        theta_lo=model.theta_lo, theta_hi=model.theta_hi,
        labels=dict(states=list(lab.states), inputs=list(lab.inputs), outputs=list(lab.outputs),
                    parameters=[p.name for p in model.parameters], faults=list(lab.faults)),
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
    poly = model.polytope()
    for i in range(g.h):  # the observer's fault directions T1 F_i
        rk = np.linalg.matrix_rank(g.F[i], tol=RANK_RTOL * max(1.0, np.linalg.norm(poly.F[i], 2)))
        ver.add(f"T1 F_{i + 1} full column rank", rk == g.pf, f"rank {rk}, need {g.pf}")


# Clarabel at 1e-7 instead of its 1e-8 default: the optimum of these problems sits on a
# degenerate face where the last digit of the dual residual stalls ("almost solved"); every
# result is verified independently afterwards, with our own tolerances.
# faer (supernodal, multithreaded) instead of qdldl for the KKT systems: measured on a random
# n = 32, h = 4 model, 89 s -> 10 s; the same on the circuit.
SOLVER_SETTINGS = {"CLARABEL": dict(tol_feas=1e-7, tol_gap_abs=1e-7, tol_gap_rel=1e-7, direct_solve_method="faer")}


def _solve(prob: cp.Problem, solver: str) -> tuple[str, float]:
    t0 = time.perf_counter()
    settings = SOLVER_SETTINGS.get(solver.upper(), {})
    try:
        with warnings.catch_warnings():  # "Solution may be inaccurate": every result is verified independently
            warnings.simplefilter("ignore")
            try:
                prob.solve(solver=solver.upper(), **settings)
            except cp.error.SolverError:
                if not settings:
                    raise
                prob.solve(solver=solver.upper())  # once more with the solver's own settings (seen: the PIPO
                # LMI of the circuit in balanced units fails at 1e-7 with faer and solves with the defaults)
    except cp.error.SolverError as exc:
        raise DesignError(
            f"solver {solver.upper()} stopped without a solution ({' '.join(str(exc).split()[:3])} ...); Clarabel "
            "does this on infeasible problems, so the LMIs are most likely infeasible with these options "
            "(try a smaller sigma / decay_rate / margin, or --solver SCS)", "LMI") from None
    return prob.status, time.perf_counter() - t0


# ----------------------------------------------------------------------------------------------
# the APO design


def _project_onto_35(Q: np.ndarray, Fs: list[np.ndarray], Z: np.ndarray, diagonal_m: bool = False) -> np.ndarray:
    """Nearest symmetric Q (Frobenius) with F^T Q Z = 0 for every F in Fs (and, with
    ``diagonal_m``, F^T Q F diagonal)."""
    n = Q.shape[0]
    rows = []
    for F in Fs:  # vec(F^T Q Z) = (Z^T ⊗ F^T) vec(Q), column-major vec
        if Z.shape[1]:
            rows.append(np.kron(Z.T, F.T))
        if diagonal_m:
            for a in range(F.shape[1]):
                for b in range(a + 1, F.shape[1]):
                    rows.append(np.kron(F[:, b][None, :], F[:, a][None, :]))
    if not rows:
        return (Q + Q.T) / 2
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


@dataclass
class _Structure:
    """What every LMI solve of one model shares (computed once)."""

    poly: object
    T1: np.ndarray
    SC: np.ndarray
    SCp: np.ndarray
    Hp: np.ndarray
    V: np.ndarray  # orthonormal basis of null(H^T)
    Z: np.ndarray  # basis of null(S C)
    groups: list  # (F, [vertex indices]) per distinct F_i: (35) is stated once per group
    F: np.ndarray  # (h, n, p_f) the observer's fault directions T1 F_i


def _structure(model: PlantModel, dec: Decoupling) -> _Structure:
    poly = model.polytope()
    m, H, T1 = model.m, model.H, dec.T1
    SC = dec.S @ model.C
    Hp = np.linalg.pinv(H) if model.q else np.zeros((0, m))
    groups: list[tuple[np.ndarray, list[int]]] = []
    Fobs = np.einsum("ij,hjk->hik", T1, poly.F)
    for i, F in enumerate(Fobs):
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
    return _Structure(poly, T1, SC, np.linalg.pinv(SC, rcond=RANK_RTOL), Hp,
                      sla.null_space(H.T, rcond=RANK_RTOL) if model.q else np.eye(m),
                      sla.null_space(SC, rcond=RANK_RTOL), groups, Fobs)


@dataclass
class _Solution:
    Q: np.ndarray
    W: np.ndarray  # (h, n, m)
    K: np.ndarray  # (h, n, m)
    U: np.ndarray  # (h, p_f, m)
    status: str
    seconds: float
    eta: float


def _theorem1(model: PlantModel, st: _Structure, o: ApoOptions, sigma: np.ndarray,
              alpha: np.ndarray | None = None) -> _Solution:
    """One solve of the LMIs (33)-(35) at this σ. With ``alpha`` (the decoupled structure) two
    linear constraints are added: N_i F = -F diag(α), i.e. Q T1 A_i F + W_i C F + Q F diag(α) = 0
    (the fault directions are eigenvectors of every N_i), and Fᵀ Q F diagonal. Raises
    DesignError when the solver finds no solution."""
    if o.equalities != "relaxed" and o.formulation != "eliminated":  # the tuning's path (``_JointLmi``)
        return _JointLmi.of(model, st, o, alpha is not None).solve(sigma, alpha, o.decay)
    poly, T1, SC, V, Z, Hp = st.poly, st.T1, st.SC, st.V, st.Z, st.Hp
    n, m, p, h = model.n, model.m, model.pf, model.h
    C, H = model.C, model.H
    relaxed = o.equalities == "relaxed"
    Q = cp.Variable((n, n), symmetric=True)
    cons = [Q >> np.eye(n)]
    eta = None
    if relaxed:
        W = [cp.Variable((n, m)) for _ in range(h)]
        Uv = [cp.Variable((p, m)) for _ in range(h)]
        eta = cp.Variable(nonneg=True)
        for i in range(h):
            X1 = W[i] @ H + Q @ (T1 @ poly.R[i]) if model.q else None
            X2 = st.F[i].T @ Q - Uv[i] @ SC
            for X in (X1, X2):
                if X is None:
                    continue
                r_, c_ = X.shape
                blk = cp.bmat([[eta * np.eye(r_), X], [X.T, eta * np.eye(c_)]])
                cons.append((blk + blk.T) / 2 >> 0)
        objective = eta + 1e-6 * cp.trace(Q)
        for i in range(h):
            cons.append(_xi_balanced(T1 @ poly.A[i], st.F[i], C, Q, W[i], sigma, o) << -o.margin * np.eye(n + p))
    else:
        if Z.shape[1]:  # (35) exactly: F^T Q Z = 0 once per distinct F
            for Fg, _ in st.groups:
                cons.append(Fg.T @ Q @ Z == 0)
        # eliminated: Ξ~_i = Ξ~_i(Q, W~=0) + sym(G_i W~_i P) with G_i = [I; -Σ^-1/2 F_i^T], P = [V^T C, 0]:
        # by the projection lemma a W~_i exists iff both projections are negative definite, so
        # the LMIs are in Q alone (W~_i is found afterwards, vertex by vertex)
        Pm = np.hstack([V.T @ C, np.zeros((V.shape[1], p))])
        NP = sla.null_space(Pm, rcond=RANK_RTOL)
        objective = cp.trace(Q)
        for i in range(h):
            G = np.vstack([np.eye(n), -st.F[i].T / np.sqrt(np.broadcast_to(sigma, (p,)))[:, None]])
            NG = sla.null_space(G.T, rcond=RANK_RTOL)
            X0 = _xi_balanced(T1 @ poly.A[i], st.F[i], C, Q, _w_fixed(model, T1, Hp, Q, i), sigma, o)
            for N_ in (NG, NP):
                if N_.shape[1]:
                    blk = N_.T @ X0 @ N_
                    cons.append((blk + blk.T) / 2 << -o.margin * np.eye(N_.shape[1]))
    prob = cp.Problem(cp.Minimize(objective), cons)
    status, seconds = _solve(prob, o.solver)
    _require_solved(status, Q.value, o, sigma, False)
    # recover numeric gains (independently of the cvxpy expressions)
    Qv = (Q.value + Q.value.T) / 2
    if relaxed:
        Wv = np.array([w.value for w in W])
        Uvals = np.array([u.value for u in Uv])
        return _Solution(Qv, Wv, np.linalg.solve(Qv, Wv), Uvals, status, seconds, float(eta.value))
    Qv = _project_onto_35(Qv, [Fg for Fg, _ in st.groups], Z)
    Wt_vals = []
    for i in range(h):
        wt, secs = _recover_wt(model, o, sigma, T1, Qv, V, Hp, i)
        Wt_vals.append(wt)
        seconds += secs
    return _gains_of(model, st, Qv, Wt_vals, None, status, seconds)


def _require_solved(status: str, Qval, o: ApoOptions, sigma, decoupled: bool) -> None:
    what = "with the decoupling constraints (N_i F = -F diag(alpha), F^T Q F diagonal) " if decoupled else ""
    if status not in ("optimal", "optimal_inaccurate"):
        raise DesignError(
            f"Theorem 1 LMIs (33)-(35) {what}are {status} with sigma={_fmt(sigma)}, mu={o.mu}, margin={o.margin} "
            f"(solver {o.solver}); try another sigma/mu or check the model", "LMI")
    if Qval is None:
        raise DesignError(f"solver {o.solver} returned no solution (status {status})", "LMI")


class _JointLmi:
    """The LMIs (33)-(35) of the joint formulation with exact equalities, compiled once per model
    and structure with σ, α and the decay rate as cvxpy Parameters (DPP): the tuning solves them
    for many (σ, α) and cvxpy's canonicalisation - 0.4 s of each 0.45 s solve on the circuit -
    runs once. The same problem as ``_xi_balanced`` states, the congruence diag(I, Σ^1/2)
    written entrywise: X22_ab = -(Fᵀ Q F)_ab (sqrt(σ_b/σ_a) + sqrt(σ_a/σ_b)) + 2 p_min/μ δ_ab."""

    def __init__(self, model: PlantModel, st: _Structure, o: ApoOptions, decoupled: bool):
        poly, T1, V, Z, Hp = st.poly, st.T1, st.V, st.Z, st.Hp
        n, p, h = model.n, model.pf, model.h
        C = model.C
        self.model, self.st, self.o, self.decoupled = model, st, o, decoupled
        self.isq = cp.Parameter(p, pos=True)  # 1/sqrt(σ)
        self.pair = cp.Parameter((p, p), symmetric=True)  # sqrt(σ_b/σ_a) + sqrt(σ_a/σ_b)
        self.decay = cp.Parameter(nonneg=True)
        self.alpha = cp.Parameter(p) if decoupled else None
        Q = self.Q = cp.Variable((n, n), symmetric=True)
        cons = [Q >> np.eye(n)]
        if Z.shape[1]:
            for Fg, _ in st.groups:
                cons.append(Fg.T @ Q @ Z == 0)
        if decoupled and p > 1:
            off = 1.0 - np.eye(p)
            for Fg, _ in st.groups:
                cons.append(cp.multiply(off, Fg.T @ Q @ Fg) == 0)
        self.Wt = [cp.Variable((n, V.shape[1])) for _ in range(h)]
        W = [_w_fixed(model, T1, Hp, Q, i) + self.Wt[i] @ V.T for i in range(h)]
        for i in range(h):
            TA, F = T1 @ poly.A[i], st.F[i]
            Psi = TA.T @ Q + Q @ TA + o.p_min * np.eye(n) / o.mu + C.T @ W[i].T + W[i] @ C + 2 * self.decay * Q
            X21 = -cp.diag(self.isq) @ (F.T @ (Q @ TA + W[i] @ C))
            X22 = -cp.multiply(self.pair, F.T @ Q @ F) + 2 * o.p_min * np.eye(p) / o.mu
            Xi = cp.bmat([[Psi, X21.T], [X21, X22]])
            cons.append((Xi + Xi.T) / 2 << -o.margin * np.eye(n + p))
            if decoupled:
                cons.append(Q @ (TA @ F) + W[i] @ (C @ F) + (Q @ F) @ cp.diag(self.alpha) == 0)
        self.prob = cp.Problem(cp.Minimize(cp.trace(Q) + o.w_reg * sum(cp.sum_squares(w) for w in self.Wt)), cons)

    @staticmethod
    def of(model: PlantModel, st: _Structure, o: ApoOptions, decoupled: bool) -> "_JointLmi":
        """The compiled problem for these LMI settings, kept on ``st`` (one per model)."""
        key = (decoupled, o.mu, o.margin, o.p_min, o.w_reg, o.solver.upper())
        cache = st.__dict__.setdefault("lmis", {})
        if key not in cache:
            cache[key] = _JointLmi(model, st, o, decoupled)
        return cache[key]

    def solve(self, sigma, alpha, decay: float) -> _Solution:
        p = self.model.pf
        sig = np.broadcast_to(np.asarray(sigma, dtype=float), (p,))
        r = np.sqrt(sig)
        self.isq.value = 1.0 / r
        self.pair.value = r[None, :] / r[:, None] + r[:, None] / r[None, :]
        self.decay.value = float(decay)
        if self.decoupled:
            self.alpha.value = np.asarray(alpha, dtype=float)
        status, seconds = _solve(self.prob, self.o.solver)
        _require_solved(status, self.Q.value, self.o, sig, self.decoupled)
        Qv = (self.Q.value + self.Q.value.T) / 2
        Qv = _project_onto_35(Qv, [Fg for Fg, _ in self.st.groups], self.st.Z, diagonal_m=self.decoupled)
        return _gains_of(self.model, self.st, Qv, [w.value for w in self.Wt], alpha if self.decoupled else None,
                         status, seconds)


def _gains_of(model: PlantModel, st: _Structure, Qv: np.ndarray, Wt_vals, alpha, status: str,
              seconds: float) -> _Solution:
    """K_i, W_i, U_i from a solved Q (projected onto (35)) and the W~_i."""
    poly, T1, V, Hp = st.poly, st.T1, st.V, st.Hp
    C, H, h = model.C, model.H, model.h
    Wv = np.array([_w_fixed(model, T1, Hp, Qv, i) + Wt_vals[i] @ V.T for i in range(h)])
    K = np.linalg.solve(Qv, Wv)  # K_i = Q^-1 W_i
    if alpha is not None:  # make N_i F = -F diag(α) and K_i H = -T1 R_i hold to rounding
        for i in range(h):
            Fi = st.F[i]
            lhs = np.hstack([C @ Fi, H])
            rhs = np.hstack([-Fi @ np.diag(alpha) - T1 @ poly.A[i] @ Fi - K[i] @ C @ Fi,
                             -T1 @ poly.R[i] - K[i] @ H])
            K[i] = K[i] + rhs @ np.linalg.pinv(lhs, rcond=RANK_RTOL)
        Wv = Qv @ K
    Uvals = np.array([st.F[i].T @ Qv @ st.SCp for i in range(h)])  # (35), U_i in row space of SC
    return _Solution(Qv, Wv, K, Uvals, status, seconds, 0.0)


def _fmt(v) -> str:
    v = np.atleast_1d(np.asarray(v, dtype=float))
    return f"{v[0]:.4g}" if np.ptp(v) == 0 else "[" + ", ".join(f"{x:.4g}" for x in v) + "]"


@dataclass
class _Work:
    """One design's model in the user's and in balanced units (core.scaling): the LMIs are
    stated on ``bal`` with ``decb``, the gains handed out in the user's units."""

    model: PlantModel
    bal: PlantModel
    dec: Decoupling  # T1, T2, S in the user's units
    decb: Decoupling  # ... in balanced units
    sc: object  # core.scaling.Scaling
    st: "_Structure"  # of bal, decb

    @staticmethod
    def of(model: PlantModel, dec: Decoupling) -> "_Work":
        """The work of ``model`` with this T1; the last few are kept (by the model's content and
        the T1 method), so that designs of one model in a row (a sweep, ``--tradeoff``) share the
        compiled LMIs (``_JointLmi``)."""
        key = (model.digest, dec.t1_method)
        w = _WORKS.get(key)
        if w is None or not np.array_equal(w.dec.T1, dec.T1):
            bal = dec.scaling.model(model)
            w = _Work(model, bal, dec, dec.balanced, dec.scaling, _structure(bal, dec.balanced))
            _WORKS[key] = w
            while len(_WORKS) > 4:
                _WORKS.pop(next(iter(_WORKS)))
        elif w.model is not model:
            w = replace(w, model=model, dec=dec)  # the same content: the user's objects, the shared LMIs
        return w


_WORKS: dict = {}  # (model digest, T1 method) -> _Work, oldest first


def _apo_gains(w: _Work, sol: _Solution, Gamma: np.ndarray, sigma) -> ObserverGains:
    """The APO of a solution in balanced units, with Γ in balanced units, handed out in the user's."""
    g = base_gains(w.bal, w.decb, sol.K, "apo")
    g.U = sol.U
    g.Gamma = (Gamma + Gamma.T) / 2
    g.sigma = np.broadcast_to(np.asarray(sigma, dtype=float), (w.model.pf,)).copy()
    return w.sc.gains_to_user(g, w.model)


def _decouplable(model: PlantModel, dec: Decoupling, o: ApoOptions) -> str:
    """'' when the decoupled structure applies, else why not."""
    if o.raw:
        return "raw knobs given"
    if o.structure == "classic":
        return "structure classic asked for"
    if o.formulation != "joint" or o.equalities != "exact":
        return "the decoupled structure needs the joint formulation and exact equalities"
    if not model.F.is_constant:
        return "F depends on theta (N(rho) F(rho) = -F alpha cannot hold between the vertices)"
    return ""


def design_apo(model: PlantModel, options: ApoOptions = ApoOptions()) -> DesignResult:
    """Design the APO: checks, T1/T2/S (27)-(29), the Theorem 1 LMIs (33)-(35) with the tuning,
    and the verification of the result, independent of the solver.

    Parameters
    ----------
    model : PlantModel
    options : ApoOptions
        The tuning (default: each fault channel as fast as the noise limit allows) or the raw
        knobs, and the LMI settings.

    Returns
    -------
    DesignResult
        ``.gains`` (ObserverGains: K_i, N_i, L_i, G_i, U_i (h, p_f, m), Γ (p_f, p_f), σ (p_f,),
        ...), ``.checks``, ``.verification`` (check ``.ok`` or call ``.raise_if_failed()``),
        ``.tuning`` (TuningReport: bandwidth (p_f,) rad/s, noise gain, crosstalk, ...),
        ``.solver``, ``.options``, ``.decoupling``.

    Raises
    ------
    ModelError, AssumptionError
        A check failed (its name and number in the message).
    DesignError
        The LMIs are infeasible or the solver failed.
    """
    o = options
    o.validate(model.pf, model.m)
    try:
        dec = compute_decoupling(model, o.t1_method)
    except AssumptionError:
        rep = run_checks(model, None)
        rep.raise_if_failed()
        raise
    rep = run_checks(model, dec)
    rep.raise_if_failed()
    try:
        w = _Work.of(model, dec)
        for lmi in w.st.__dict__.get("lmis", {}).values():
            # cvxpy hands Clarabel the last solver of this problem to update (warm start), whose
            # result then depends on what was solved before to ~1e-4: every design starts afresh,
            # so that it gives what it gives in a process of its own (the shipped gains' test)
            lmi.prob._solver_cache.clear()
        return _design(w, o, rep)
    except ApoError as exc:  # the checks passed; say which LMI failed where, and keep the checks for printing
        exc.checks = rep
        if isinstance(exc, DesignError) and exc.where == "LMI" and not getattr(exc, "details", ""):
            exc.details = _diagnose_lmi(w, o)
        raise


def _diagnose_lmi(w: "_Work", o: ApoOptions) -> str:
    """Why Theorem 1's LMI has no solution, in words: the LMI of each vertex alone (infeasible:
    no gain makes that vertex's error dynamics positive real at this sigma - and which sigma
    would; all feasible alone: no common Q over the box, which is too wide) and what to try."""
    top = float(np.max(o.bandwidth)) if o.bandwidth else o.max_bandwidth
    sigma0 = o.raw_sigma if o.raw else 2.0 * top
    poly = w.bal.polytope()
    oo = replace(o, equalities="exact", formulation="joint")

    def feasible(i: int, sigma: float) -> bool:
        one = replace(w.bal, A=AffineMatrix(poly.A[i][None]), B=AffineMatrix(poly.B[i][None]),
                      F=AffineMatrix(poly.F[i][None]), R=AffineMatrix(poly.R[i][None]), parameters=(), _cache={})
        try:
            _theorem1(one, _structure(one, w.decb), oo, np.full(w.model.pf, sigma))
            return True
        except (ApoError, np.linalg.LinAlgError):
            return False

    theta = [", ".join(f"{p.name} = {v:.4g}" for p, v in zip(w.model.parameters, poly.theta[i])) for i in range(w.bal.h)]
    bad = [i for i in range(w.bal.h) if not feasible(i, sigma0)]
    if bad:
        where = "; ".join(f"vertex {i + 1} ({theta[i]})" if theta[i] else f"vertex {i + 1}" for i in bad)
        other = next((f for f in (10.0, 0.1, 100.0, 0.01) if feasible(bad[0], sigma0 * f)), None)
        hint = (f"at sigma = {sigma0 * other:.4g} vertex {bad[0] + 1} alone is feasible: try "
                + ("--sigma " + f"{sigma0 * other:.4g}" if o.raw else f"--max-bandwidth {top * other:.4g}")
                if other else "no sigma from 0.01x to 100x helps: check the model (the fault directions must be seen "
                "with relative degree one and the zeros must be well in the left half-plane)")
        return (f"LMI diagnosis: (33)-(35) at sigma = {sigma0:.4g} are infeasible at {where} alone: no gain K_i makes "
                f"that vertex's error dynamics strictly positive real with U_i S C = F_i^T Q; {hint}")
    return (f"LMI diagnosis: each of the {w.bal.h} vertices alone is feasible at sigma = {sigma0:.4g}, but no common "
            "Q serves them all: the theta box is too wide for one quadratic Lyapunov function - narrow the box of "
            + ", ".join(p.name for p in w.model.parameters) + " (or split it into several models), or try --structure "
            "classic / another sigma")


def _design(w: "_Work", o: ApoOptions, rep: CheckReport) -> DesignResult:
    model, dec = w.model, w.dec
    pf = model.pf
    if o.raw:
        sigma = np.full(pf, o.raw_sigma)
        sol = _theorem1(w.bal, w.st, o, sigma)
        g = _apo_gains(w, sol, o.raw_gamma(pf), sigma)
        report = analyse(g, o.rate, "raw", o.noise_std(model.m))
    else:
        g, sol, report = _tune(w, o, screen=True)
        if not _certified(w, g, o):
            g, sol, report, o = _faster_errors(w, o, (g, sol, report))
    sigma = report.sigma
    seconds = sol.seconds
    gb = w.sc.gains_to_balanced(g, w.bal)  # the LMI is verified as it was stated, in balanced units
    ver = verify_apo(w.bal, gb, sol.Q, sol.W, o, sigma, user=(model, g))
    if np.ptp(g.sigma) > 0:  # the Lyapunov function e^T Q e + e_f^T (Γ diag(σ))^-1 e_f needs it
        GS = g.Gamma * g.sigma[None, :]
        asym = float(np.abs(GS - GS.T).max() / max(1e-300, np.abs(GS).max()))
        ver.add("Gamma diag(sigma) symmetric", asym <= EQ_RTOL, f"relative asymmetry {asym:.2e} (tol {EQ_RTOL:.0e})")
    dc = dc_gain(g)
    for j, lab in enumerate(model.labels.faults):
        ver.add(f"steady-state f_hat/f ({lab})", 0.5 <= dc[j] <= 1.5,
                f"a constant fault converges to f_hat = {dc[j]:.3g} x f" + ("" if 0.5 <= dc[j] <= 1.5 else
                f": the observer cannot estimate faults on {lab} (T1 F != F)"))
    if report.mode == "decoupled":
        res = max(float(np.abs(g.N[i] @ g.F[i] + g.F[i] @ np.diag(report.loops.alpha)).max()
                        / max(1.0, np.abs(g.N[i]).max() * np.abs(g.F[i]).max())) for i in range(g.h))
        ver.add("N_i F = -F diag(alpha)", res <= EQ_RTOL, f"relative residual {res:.2e} (tol {EQ_RTOL:.0e})")
    verify_at_rate(model, g, o.rate, o.discretization, o.solver, ver, report, gb)
    margins = dict(
        xi_max_eig=max(float(np.max(np.linalg.eigvalsh(_xi(w.bal, gb, sol.Q, sol.W, i, o, sigma)))) for i in range(g.h)),
        n_max_real_eig=max(float(np.max(np.linalg.eigvals(g.N[i]).real)) for i in range(g.h)),
        q_min_eig=float(np.min(np.linalg.eigvalsh(sol.Q))),
        eta=sol.eta,
    )
    g.record = dict(Q=w.sc.q_to_user(sol.Q), margins=margins, tuning=report)
    solver = dict(name=o.solver.upper(), status=sol.status, seconds=seconds, cvxpy=cp.__version__,
                  solves=report.lmi_solves)
    return DesignResult(gains=g, checks=rep, verification=ver, solver=solver, options=asdict(o), decoupling=dec,
                        tuning=report)


def verify_at_rate(model: PlantModel, g: ObserverGains, rate: float, scheme: str, solver: str, ver: Verification,
                   report: TuningReport, balanced: ObserverGains | None = None) -> None:
    """What runs is what is verified: the discrete error dynamics at ``rate`` for ``scheme``
    (core.discrete), the lowest rate that holds from, and the fault figures at the rate, into
    ``ver`` and ``report``. A design unstable at its rate fails here, saying the rate it needs.
    The certificate is sought for ``balanced`` (the same observer in balanced units, so that the
    verdict does not depend on the model's units) when given."""
    cert = balanced if balanced is not None else g
    stab = discrete_stability(cert, rate, scheme, solver)
    low = lowest_stable_rate(cert, rate, scheme, solver)
    report.stability, report.lowest_rate = stab, low
    if stab.certified:
        detail = stab.text() + (f"; certified down to {low:.4g} Hz" if low is not None else "")
    else:
        fast = max(float(np.max(np.abs(np.linalg.eigvals(error_dynamics(g, i))))) for i in range(g.h))
        need = (f"needs >= {low:.4g} Hz" if low is not None else
                f"no rate up to {rate * 1024:.4g} Hz is stable (the fastest error pole is {fast:.3g} rad/s in "
                "continuous time: the design is too fast for any practical rate)")
        detail = f"{need}; {stab.text()} (design for a higher --rate, or a slower observer: --bandwidth / --max-bandwidth)"
    ver.add(f"stable at {rate:g} Hz", stab.certified, detail)
    if stab.certified:
        report.discrete = discrete_figures(model, g, rate, scheme)


NOISE_RTOL = 0.03  # the noise-limited bandwidth search stops within 3 % of the limit
KAPPA_GRID = (0.03, 0.1, 0.35, 1.1)  # loop shapes tried per channel when ``proportional`` is not given


def _targets_policy(o: ApoOptions, start: np.ndarray):
    """The bandwidth search: yields per-channel targets, is sent the noise each gave, and stops
    when every channel is at max_bandwidth with its noise under the limit, or within NOISE_RTOL
    of the limit below it (or after 12 rounds). Noise grows with bandwidth about as a power of
    it; the power is estimated per channel from the last two rounds."""
    B = np.minimum(np.asarray(start, dtype=float).copy(), o.max_bandwidth)
    pf = B.size
    lim = o.limits(pf)
    hist: list[tuple[np.ndarray, np.ndarray]] = []
    stuck = 0
    for _ in range(12):
        noise = yield B.copy()
        hist.append((B.copy(), noise.copy()))
        over = noise > lim * (1 + NOISE_RTOL)
        room = (noise < lim * (1 - NOISE_RTOL)) & (B < o.max_bandwidth * (1 - 1e-9))
        if not (over | room).any():
            return
        power = np.ones(pf)
        if len(hist) >= 2:
            (B0, n0), (B1, n1) = hist[-2], hist[-1]
            with np.errstate(divide="ignore", invalid="ignore"):
                est = np.log(n1 / n0) / np.log(B1 / B0)
            ok = np.isfinite(est) & (np.abs(np.log(B1 / B0)) > 1e-3)
            power = np.where(ok, np.clip(est, 0.3, 3.0), 1.0)
        unstable = np.isinf(noise)  # screened out: unstable at the rate (a noise figure would be meaningless)
        stuck = stuck + 1 if unstable.all() else 0
        if stuck >= 4:  # halving four times in a row did not help: the rate is the limit, not the bandwidth
            return
        with np.errstate(divide="ignore"):
            step = np.where(unstable, 0.5, (lim / noise) ** (1.0 / power))
        B = np.where(over | room, np.minimum(o.max_bandwidth, B * np.clip(step, 0.05, 4.0)), B)


def _run_policy(o: ApoOptions, evaluate, start: np.ndarray):
    """Targets -> (state, noise) through ``evaluate``: the fixed ``bandwidth``, or the
    noise-limited search from ``start``; returns (state, targets, noise, limited_by)."""
    pf = start.size
    if o.bandwidth is not None:
        B = np.broadcast_to(np.asarray(o.bandwidth, dtype=float), (pf,)).copy()
        state, noise = evaluate(B)
        return state, B, noise, ["bandwidth"] * pf
    gen = _targets_policy(o, start)
    B = next(gen)
    best = last = error = None
    while True:
        try:
            state, noise = evaluate(B)
        except DesignError as exc:  # no solution of the LMI this fast (seen: the decoupled one above ~20 rad/s
            error = error or exc    # on a random plant): slower, as for a design unstable at the rate
            noise = np.full(pf, np.inf)
        else:
            last = (state, B.copy(), noise.copy())
            if np.all(noise <= o.limits(pf) * (1 + NOISE_RTOL)) and (best is None or B.sum() > best[1].sum()):
                best = last
        try:
            B = gen.send(noise)
        except StopIteration:
            break
    if last is None:
        raise error
    state, B, noise = best if best is not None else last  # none met the limit: the last (slowest) round
    limited = ["max_bandwidth" if b >= o.max_bandwidth * (1 - 1e-9) else "noise_limit" for b in B]
    return state, B, noise, limited


def _certified(w: _Work, g: ObserverGains, o: ApoOptions) -> bool:
    """Stable at ``o.rate`` (certified in balanced units, as ``verify_at_rate`` does)."""
    return discrete_stability(w.sc.gains_to_balanced(g, w.bal), o.rate, o.discretization, o.solver).certified


DECAY_STEPS = (0.02, 0.05, 0.1, 0.2, 0.4)  # x the fastest bandwidth asked: state-error decay rates tried


def _faster_errors(w: _Work, o: ApoOptions, first):
    """When the tuned design is not stable at the rate: the LMI's state error modes can be slow
    (Re eig(N_i) near 0) and then the sampling pushes them out of the unit circle (seen: a
    vehicle model, -0.075 1/s continuous, x1.00006 per sample at 100 Hz). Raise the decay rate
    the LMI imposes on them, step by step (``DECAY_STEPS`` of the fastest bandwidth asked), and
    keep the first design certified at the rate; when none is, the plain tuning (not screened
    by the rate), whose verification then says the rate it needs. Returns (g, sol, report, o)."""
    top = float(np.max(o.bandwidth)) if o.bandwidth is not None else o.max_bandwidth
    for k in DECAY_STEPS:
        d = max(o.decay, k * top)
        od = replace(o, decay=d)
        try:
            g, sol, report = _tune(w, od, screen=True)
        except DesignError:
            continue
        if _certified(w, g, od):
            report.note = "; ".join(x for x in (report.note, f"state error decay raised to {d:.3g} 1/s (Re eig(N_i) "
                                                f"< -{d:.3g}) for stability at {o.rate:g} Hz") if x)
            return g, sol, report, od
    g, sol, report = _tune(w, o, screen=False)
    return g, sol, report, o


def _tune(w: "_Work", o: ApoOptions, screen: bool):
    """The tuning: the decoupled structure where it applies (and, with ``structure`` "auto", is
    stable at the rate), else the classic one. ``screen``: candidates whose maps are unstable at
    ``o.rate`` count as over the noise limit in the bandwidth search."""
    if o.spec is not None and o.spec.designs:
        return _tune_spec(w, o, screen)
    why_not = _decouplable(w.model, w.dec, o)
    decoupled = None
    if not why_not:
        try:
            decoupled = _tune_decoupled(w, o, screen)
        except DesignError as exc:
            if o.structure == "decoupled":
                raise
            why_not = f"the decoupled structure is infeasible here ({exc.message[:120]})"
        else:
            if o.structure == "decoupled":
                return decoupled
            if _certified(w, decoupled[0], o):
                return _or_classic(w, o, screen, decoupled)
            # N_i F = -F diag(alpha) fixes the fault poles, which can take a large K to hold: the
            # classic LMI may be stable at the rate where the decoupled one is not
            why_not = f"the decoupled design is not stable at {o.rate:g} Hz ({o.discretization} scheme)"
    try:
        g, sol, report = _tune_classic(w, o, screen)
    except DesignError:
        if decoupled is not None:
            return decoupled
        raise
    if decoupled is not None and not _certified(w, g, o):
        return decoupled  # neither is stable at the rate: the default structure is reported
    report.note = why_not
    return g, sol, report


CLASSIC_GAIN = 1.25  # the default takes the classic structure where its slowest channel tracks this much further
CLASSIC_CROSSTALK = 0.05  # ... and a fault shows on another channel's f_hat at most this much (isolation)


def _or_classic(w: "_Work", o: ApoOptions, screen: bool, decoupled):
    """The default tuning (``structure`` auto, no ``bandwidth``, no ``proportional``): the
    decoupled design, unless the classic one, at the same noise limit and maximum bandwidth,
    lets its slowest channel track CLASSIC_GAIN times as far at the sample rate with a crosstalk
    of at most CLASSIC_CROSSTALK at any frequency (measured on a vehicle: the decoupling
    constraints fix the fault poles, which can cost a channel half its band,
    bench/results/spec_front.md). Otherwise the decoupled loops win: their crosstalk is at
    rounding level, so faults stay isolated (a random plant's classic design, 1.5x the band,
    raised a wrong-actuator flag for a fault of 1 in test_any_plant)."""
    if o.bandwidth is not None or o.proportional is not None:
        return decoupled
    try:
        classic = _tune_classic(w, o, screen)
    except DesignError:
        return decoupled
    figs = [discrete_figures(w.model, g, o.rate, o.discretization) for g in (decoupled[0], classic[0])]
    slow = [float(np.min(f.tracking)) for f in figs]
    farther, isolated = slow[1] > CLASSIC_GAIN * slow[0], figs[1].crosstalk <= CLASSIC_CROSSTALK
    if not (farther and isolated and _certified(w, classic[0], o)):
        if farther and not isolated:  # the farther-tracking design left out is said, with its cost and how to take it
            rep = decoupled[2]
            rep.note = "; ".join(x for x in (rep.note, (
                f"the classic structure would track within 10 % to {slow[1]:.3g} rad/s, {slow[1] / slow[0]:.2f}x this "
                f"design's {slow[0]:.3g}, but a fault shows up to {100 * figs[1].crosstalk:.0f} % on another channel's "
                f"f_hat (isolation lost; --structure classic takes it)")) if x)
        return decoupled
    classic[2].note = (f"the classic structure: its slowest channel tracks within 10 % to {slow[1]:.3g} rad/s at the "
                       f"noise limit, {slow[1] / slow[0]:.2f}x the decoupled loops' {slow[0]:.3g} rad/s"
                       + (" (its channels couple a little: the crosstalk below)" if w.model.pf > 1 else ""))
    return classic


def _tune_decoupled(w: "_Work", o: ApoOptions, screen: bool = True):
    """Per-channel second-order loops (``tuning.fault_loops``) under the decoupling constraints.
    Each channel gets the loop shape κ (of KAPPA_GRID, unless ``proportional`` is given) that
    lets f̂ follow f within 10 % up to the highest frequency at its noise limit (a plant whose
    fault is seen weakly wants little proportional action, whose white noise passes straight
    into f̂; a well-seen fault wants more, for tracking), and the bandwidth by ``_run_policy``
    (one LMI solve per round)."""
    pf = w.model.pf
    solve = _DecoupledSolves(w, o)

    def evaluate_with(kappa):
        def evaluate(B):
            sol, loops, g = solve(B, kappa)
            noise = _noise_if_stable(g, o, screen)
            return (g, sol, loops, noise), noise
        return evaluate

    grid = _kappa_grid(o, pf)
    start = np.full(pf, o.max_bandwidth)
    tried = {}
    errors = []
    for k in grid:
        try:
            tried[k] = _run_policy(o, evaluate_with(k), start)
        except DesignError as exc:
            errors.append(exc)
    if not tried:
        raise errors[0]
    tol = o.limits(pf) * (1 + NOISE_RTOL)

    def merit(k, j):  # meets the noise limit first, then tracks to the highest frequency
        _, B, noise, _ = tried[k]
        return (bool(noise[j] <= tol[j]), B[j] * loop_tracking_bandwidth(o.damping, k[j]), -noise[j])

    choice = [max(tried, key=lambda k: merit(k, j)) for j in range(pf)]
    if len(set(choice)) == 1:
        state, B, noise, limited = tried[choice[0]]
    else:  # channels want different shapes: one more search with them, from where each stood
        kappa = np.array([k[j] for j, k in enumerate(choice)])
        start = np.array([tried[k][1][j] for j, k in enumerate(choice)])
        state, B, noise, limited = _run_policy(o, evaluate_with(kappa), start)
    g, sol, loops, _ = state
    tracking = np.array([b * loop_tracking_bandwidth(o.damping, k) for b, k in zip(B, loops.proportional)])
    report = TuningReport("decoupled", loops.sigma, bandwidths(g).min(axis=0), noise_gains(g, o.rate).max(axis=0),
                          crosstalk(g), o.rate, target=B, limited_by=limited, lmi_solves=solve.count, loops=loops,
                          tracking=tracking, noise_rms=noise)
    return g, sol, report


def _tune_classic(w: "_Work", o: ApoOptions, screen: bool = True):
    """The paper's LMI at σ = 2 x the fastest target, then Γ = D (Fᵀ Q F)⁻¹ D fitted to the
    bandwidths (``tuning.tune_gamma``); the noise-limited search needs no new LMI solve."""
    pf = w.model.pf
    top = float(np.max(o.bandwidth)) if o.bandwidth is not None else o.max_bandwidth
    sigma = np.full(pf, 2.0 * top)
    sol = _theorem1(w.bal, w.st, o, sigma)
    g = _apo_gains(w, sol, np.eye(pf), sigma)
    Qu = w.sc.q_to_user(sol.Q)

    def evaluate(B):
        tune_gamma(g, Qu, B)
        noise = _noise_if_stable(g, o, screen)
        return (g.Gamma.copy(), noise), noise

    (Gamma, noise), B, _, limited = _run_policy(o, evaluate, np.full(pf, top))
    g.Gamma = Gamma
    report = TuningReport("classic", sigma, bandwidths(g).min(axis=0), noise_gains(g, o.rate).max(axis=0),
                          crosstalk(g), o.rate, target=B, limited_by=limited, lmi_solves=1, noise_rms=noise)
    return g, sol, report


# ----------------------------------------------------------------------------------------------
# the tuning from a specification: per channel the least noise that meets --track-band and --detect

TRACK_RTOL = 0.02  # a channel meets its tracking band within [1, 1.02] x it (less room: more noise than needed)
SPEC_ROUNDS = 8  # rounds of one search (one LMI solve each)
SPEC_STEP = 1.6  # factor between bandwidths tried while a detection spec is not met


@dataclass
class _Point:
    """One candidate (bandwidth targets ``B``) and its figures per channel at the sample rate:
    fault-free f̂ RMS at the stated sensor noise, 10 % tracking band, smallest detectable fault
    and threshold (inf / 0 where the candidate is not stable at the rate or has no LMI solution)."""

    state: object
    g: ObserverGains | None
    B: np.ndarray
    noise: np.ndarray
    tracking: np.ndarray
    detect: np.ndarray
    threshold: np.ndarray
    shape: tuple = ()  # the loop shape per channel (κ; () for the classic structure)

    @property
    def ok(self) -> bool:
        return self.g is not None


def _spec_figures(w: "_Work", o: ApoOptions, g: ObserverGains, need_detect: np.ndarray, full: bool = False):
    """(noise, tracking, detect, threshold) per channel of gains ``g`` at ``o.rate`` (module
    core.detectability; the smallest detectable fault only for the channels in ``need_detect``
    that track far enough, or, with ``full``, all of them; inf for the others)."""
    from .detectability import noise_statistics, smallest_detectable_sizes, threshold_for_rate
    from .evaluator import DetectionSettings

    pf = g.pf
    spec = o.spec
    tau = DetectionSettings.filter_tau
    stats = noise_statistics(g, o.rate, o.noise_std(g.m), tau)
    noise = stats.f_hat_rms.max(axis=0)
    fig = discrete_figures(w.model, g, o.rate, o.discretization)
    T = np.maximum(threshold_for_rate(spec.per_channel("false_alarm_rate", pf), stats), spec.floor)
    trk = np.asarray(fig.tracking, float)
    if not full:  # the search moves a channel that does not track far enough yet up whatever it detects
        need_detect = need_detect & (trk >= spec.per_channel("track_band", pf) * (1 - 1e-3))
    D = smallest_detectable_sizes(w.model, g, o.rate, o.noise_std(g.m), tau, spec.window, T,
                                  np.flatnonzero(need_detect), o.discretization)
    return noise, trk, D, T


def _spec_search(w: "_Work", o: ApoOptions, evaluate, B0: np.ndarray, shape: tuple, points: list,
                 screen: bool = True) -> dict:
    """The smallest bandwidth per channel that meets the channel's tracking band and detectable
    size, for one loop shape (``evaluate(B) -> (state, g)``, one LMI solve): the tracking band by
    a secant step on log B (it grows about in proportion), the detectable size by steps of
    SPEC_STEP up while it falls with B (a loop too slow for the window) and bisection back;
    without a tracking band, down while the size is met (less noise). A channel whose size grows
    with B where its band is met cannot meet it with this shape ("dead"). Every candidate goes
    into ``points``; returns per channel the best passing point index (or None) and the state."""
    pf = w.model.pf
    spec = o.spec
    TB, Ds = spec.per_channel("track_band", pf), spec.per_channel("detect", pf)
    need_d = np.isfinite(Ds)
    top = 0.25 * np.pi * o.rate  # no loop faster than a quarter of the Nyquist frequency
    B = np.clip(np.asarray(B0, float), 1e-3, top)
    hist: list[list[tuple]] = [[] for _ in range(pf)]  # (B, tracking, detect, noise, point index)
    done, dead = np.zeros(pf, bool), np.zeros(pf, bool)
    last_good = np.full(pf, np.nan)
    best: list[int | None] = [None] * pf
    for _ in range(SPEC_ROUNDS):
        try:
            state, g = evaluate(B)
            if screen and spectral_radius(g, o.rate) >= STABLE:
                raise DesignError("unstable at the rate", "tuning")
            noise, trk, D, T = _spec_figures(w, o, g, need_d & ~dead)
        except DesignError:  # too fast for the LMI or the rate: back towards the last that worked
            points.append(_Point(None, None, B.copy(), np.full(pf, np.inf), np.zeros(pf), np.full(pf, np.inf),
                                 np.zeros(pf), shape))
            moved = ~(done | dead)
            B = np.where(moved, np.where(np.isfinite(last_good), np.sqrt(B * last_good), B / 2), B)
            if not moved.any():
                break
            continue
        points.append(_Point(state, g, B.copy(), noise, trk, D, T, shape))
        k = len(points) - 1
        last_good = B.copy()
        newB = B.copy()
        for j in range(pf):
            hist[j].append((B[j], trk[j], D[j], noise[j], k))
            track_ok = trk[j] >= TB[j] * (1 - 1e-3)
            det_ok = D[j] <= Ds[j]
            if track_ok and det_ok and (best[j] is None or noise[j] < points[best[j]].noise[j]):
                best[j] = k
            if dead[j]:
                continue
            # the bandwidths tried so far for this channel, and what each did
            below_fail = [hb for hb, ht, hd, _, _ in hist[j] if hb < B[j] and (ht < TB[j] * (1 - 1e-3) or hd > Ds[j])]
            if not track_ok:
                slope = _slope([(hb, ht) for hb, ht, *_ in hist[j] if ht > 0])
                newB[j] = B[j] * (TB[j] / max(trk[j], 1e-12)) ** (1.0 / slope) * 1.003
                done[j] = False
            elif not det_ok:
                lower = [(hb, hd) for hb, ht, hd, _, _ in hist[j] if hb < B[j] * (1 - 1e-6) and ht >= TB[j] * (1 - 1e-3)]
                if lower and min(hd for _, hd in lower) <= D[j]:
                    dead[j] = True  # the size grows with B here: faster does not help
                else:
                    newB[j] = B[j] * SPEC_STEP
            else:  # meets both: lower the bandwidth while that keeps them met (less noise)
                fail_lo = max(below_fail) if below_fail else None
                want = B[j]
                if TB[j] > 0 and trk[j] > TB[j] * (1 + TRACK_RTOL):
                    slope = _slope([(hb, ht) for hb, ht, *_ in hist[j] if ht > 0])
                    want = B[j] * (TB[j] / trk[j]) ** (1.0 / slope) * 1.003
                elif TB[j] == 0:
                    want = B[j] / SPEC_STEP
                if fail_lo is not None:
                    want = max(want, np.sqrt(fail_lo * B[j]) if B[j] / fail_lo > 1.03 else B[j])
                done[j] = want >= B[j] * (1 - 1e-3)
                newB[j] = min(want, B[j])
        if np.all(done | dead) and np.allclose(newB, B):
            break
        B = np.clip(newB, 1e-3, top)
    return {"best": best, "dead": dead}


def _slope(pairs) -> float:
    """d log(tracking) / d log(B) from the last two distinct points (1 when unknown), in [0.3, 3]."""
    pts = sorted(set((float(b), float(t)) for b, t in pairs if t > 0 and np.isfinite(t)))
    if len(pts) < 2:
        return 1.0
    (b0, t0), (b1, t1) = pts[-2], pts[-1]
    if abs(np.log(b1 / b0)) < 1e-6:
        return 1.0
    return float(np.clip(np.log(t1 / t0) / np.log(b1 / b0), 0.3, 3.0))


class SpecificationError(DesignError):
    """No tuning meets the specification; ``details`` says per channel what is achievable."""


def _tune_spec(w: "_Work", o: ApoOptions, screen: bool = True):
    """The tuning that meets ``o.spec`` per channel with the least fault-free noise: the decoupled
    loops (each shape of KAPPA_GRID, or ``proportional``, searched by ``_spec_search``; per
    channel the shape with the least noise that meets it; the shapes mixed in one last search),
    or, where that structure does not apply or cannot meet it, the classic one. Raises
    SpecificationError with the achievable figures when neither can."""
    pf = w.model.pf
    why_not = _decouplable(w.model, w.dec, o)
    points: list[_Point] = []
    found = None
    if not why_not:
        found = _spec_decoupled(w, o, points, screen)
        if found is None and o.structure == "decoupled":
            raise _spec_infeasible(w, o, points)
    if found is None and o.structure != "decoupled":
        found = _spec_classic(w, o, points, screen)
        if found is not None and not why_not:
            found[2].note = "the decoupled structure cannot meet the specification here"
    elif found is not None and o.structure == "auto" and o.proportional is None:
        # the classic structure too: where it meets the specification with less noise on every
        # channel, it is the better design (bench/results/spec_front.md: random plants where the
        # decoupling constraints cost noise)
        classic = _spec_classic(w, o, points, screen)
        if classic is not None and discrete_figures(w.model, classic[0], o.rate,
                                                    o.discretization).crosstalk <= CLASSIC_CROSSTALK:
            nd, nc = found[2].noise_rms, classic[2].noise_rms
            if np.all(nc <= nd * (1 - 1e-3)):
                classic[2].note = ("the classic structure meets it with less noise on every channel than the decoupled "
                                   f"loops ({_noise_text_of(nc)} against {_noise_text_of(nd)})")
                found = classic
    if found is None:
        raise _spec_infeasible(w, o, points)
    g, sol, report = found
    report.note = "; ".join(x for x in (report.note, why_not if why_not and report.mode == "classic" else "") if x)
    assert report.target.shape == (pf,)
    return g, sol, report


def _meets(p: _Point, TB: np.ndarray, Ds: np.ndarray) -> np.ndarray:
    return (p.tracking >= TB * (1 - 1e-3)) & (p.detect <= Ds) if p.ok else np.zeros(TB.size, bool)


def _limited(p: _Point, TB: np.ndarray) -> list[str]:
    return ["track_band" if TB[j] > 0 and p.tracking[j] <= TB[j] * (1 + TRACK_RTOL) else "detect"
            for j in range(TB.size)]


def _kappa_grid(o: ApoOptions, pf: int) -> list[tuple[float, ...]]:
    """The loop shapes the decoupled searches try, one κ per channel each: ``proportional`` when
    given, else every KAPPA_GRID shape below 2 ζ (the fault pole α = (2 ζ - κ) ω_n must be positive)."""
    if o.proportional is not None:
        return [tuple(float(k) for k in np.broadcast_to(np.asarray(o.proportional, dtype=float), (pf,)))]
    return [(k,) * pf for k in KAPPA_GRID if k < 2 * o.damping]


class _DecoupledSolves:
    """``_decoupled_candidate`` counting its LMI solves (the report's ``lmi_solves``)."""

    def __init__(self, w: "_Work", o: ApoOptions):
        self.w, self.o, self.count = w, o, 0

    def __call__(self, B, kappa):
        self.count += 1
        return _decoupled_candidate(self.w, self.o, B, kappa)


def _decoupled_candidate(w: "_Work", o: ApoOptions, B, kappa):
    """(solution, loops, gains) of the decoupled structure for bandwidth targets ``B`` and loop
    shapes ``kappa`` (one LMI solve; Γ_jj = c_j / (Fᵀ Q F)_jj)."""
    loops = fault_loops(B, o.damping, kappa)
    sol = _theorem1(w.bal, w.st, o, loops.sigma, loops.alpha)
    M = np.diag(fault_metric_from(w.st, sol.Q))
    return sol, loops, _apo_gains(w, sol, np.diag(loops.c / M), loops.sigma)


def _spec_decoupled(w: "_Work", o: ApoOptions, points: list, screen: bool):
    pf = w.model.pf
    spec = o.spec
    TB, Ds = spec.per_channel("track_band", pf), spec.per_channel("detect", pf)
    solve = _DecoupledSolves(w, o)

    def evaluate_with(kappa):
        def evaluate(B):
            sol, loops, g = solve(B, kappa)
            return (sol, loops), g
        return evaluate

    grid = _kappa_grid(o, pf)
    chosen: list[tuple | None] = [None] * pf  # per channel (noise, kappa, B)
    for kappa in grid:
        t_unit = np.array([loop_tracking_bandwidth(o.damping, k) for k in kappa])
        B0 = np.where(TB > 0, TB / t_unit, 6.0 / spec.window)
        start = len(points)
        try:
            _spec_search(w, o, evaluate_with(np.array(kappa)), B0, kappa, points, screen)
        except DesignError:
            continue
        for p in points[start:]:
            for j in np.flatnonzero(_meets(p, TB, Ds)):
                if chosen[j] is None or p.noise[j] < chosen[j][0]:
                    chosen[j] = (p.noise[j], kappa[j], p.B[j])
    if any(c is None for c in chosen):
        _probe_slower(w, o, points, evaluate_with, [j for j in range(pf) if chosen[j] is None], screen)
        return None
    kappa = np.array([c[1] for c in chosen])
    if len(set(kappa)) > 1:  # channels want different shapes: one more search with them, from where each stood
        _spec_search(w, o, evaluate_with(kappa), np.array([c[2] for c in chosen]), tuple(kappa), points, screen)
    return _spec_pick(w, o, [p for p in points if p.shape], TB, Ds, "decoupled", solve.count)


PROBE_STEPS = 6  # slower loops tried for a channel whose detectable size is not met (``_probe_slower``)


def _probe_slower(w: "_Work", o: ApoOptions, points: list, evaluate_with, channels, screen: bool) -> None:
    """For the report of an infeasible specification: how far a channel that cannot detect the
    size asked at the band asked would track while detecting it. The search only goes up from
    the band asked; a slower loop has less noise and so a lower threshold, which wins until the
    loop gets too slow for the window. From the candidate that detected the smallest fault on
    the channel, its bandwidth divided by SPEC_STEP per step (the other channels kept) until the
    size is met or stops falling, then three bisections back up; every candidate goes into
    ``points``."""
    pf = w.model.pf
    Ds = o.spec.per_channel("detect", pf)
    for j in channels:
        if not np.isfinite(Ds[j]):
            continue
        cands = [p for p in points if p.ok and p.shape and np.isfinite(p.detect[j])]
        if not cands:
            continue
        p0 = min(cands, key=lambda q: q.detect[j])
        evaluate = evaluate_with(np.array(p0.shape, dtype=float))
        mask = np.zeros(pf, bool)
        mask[j] = True

        def at(b, p0=p0, evaluate=evaluate, mask=mask, j=j):
            B = p0.B.copy()
            B[j] = b
            try:
                state, g = evaluate(B)
                if screen and spectral_radius(g, o.rate) >= STABLE:
                    return None
                noise, trk, D, T = _spec_figures(w, o, g, mask, True)
            except DesignError:
                return None
            points.append(_Point(state, g, B, noise, trk, D, T, p0.shape))
            return points[-1]

        hi, last, good = p0.B[j], p0.detect[j], None
        for _ in range(PROBE_STEPS):
            q = at(hi / SPEC_STEP)
            if q is None or q.detect[j] >= last:
                break
            if q.detect[j] <= Ds[j]:
                good = q
                break
            hi, last = hi / SPEC_STEP, q.detect[j]
        if good is None:
            continue
        lo = good.B[j]
        for _ in range(3):  # the fastest that still detects it
            mid = np.sqrt(lo * hi)
            q = at(mid)
            if q is not None and q.detect[j] <= Ds[j]:
                lo = mid
            else:
                hi = mid


def _spec_pick(w: "_Work", o: ApoOptions, cands: list, TB, Ds, mode: str, solves: int, sigma=None):
    """The candidate that meets the spec on every channel with the least noise (summed relative
    to the best each channel had), as the design's gains and TuningReport; None when none does."""
    full = [p for p in cands if p.ok and _meets(p, TB, Ds).all()]
    if not full:
        return None
    ref = np.min([p.noise for p in full], axis=0)
    p = min(full, key=lambda q: float(np.sum(q.noise / np.maximum(ref, 1e-300))))
    g = p.g
    if mode == "decoupled":
        sol, loops = p.state
        tracking = np.array([b * loop_tracking_bandwidth(o.damping, k) for b, k in zip(p.B, loops.proportional)])
        report = TuningReport("decoupled", loops.sigma, bandwidths(g).min(axis=0), noise_gains(g, o.rate).max(axis=0),
                              crosstalk(g), o.rate, target=p.B.copy(), limited_by=_limited(p, TB), lmi_solves=solves,
                              loops=loops, tracking=tracking, noise_rms=p.noise.copy())
    else:
        sol = p.state[0]
        report = TuningReport("classic", np.asarray(sigma, float), bandwidths(g).min(axis=0),
                              noise_gains(g, o.rate).max(axis=0), crosstalk(g), o.rate, target=p.B.copy(),
                              limited_by=_limited(p, TB), lmi_solves=solves, noise_rms=p.noise.copy())
    return g, sol, report


def _spec_classic(w: "_Work", o: ApoOptions, points: list, screen: bool):
    """The classic structure's search: the paper's LMI once, Γ fitted to each round's bandwidths."""
    pf = w.model.pf
    spec = o.spec
    TB, Ds = spec.per_channel("track_band", pf), spec.per_channel("detect", pf)
    B0 = np.where(TB > 0, 10.0 * TB, 6.0 / spec.window)  # a first-order loop tracks to ~B/10
    sigma = np.full(pf, 2.0 * float(np.max(B0)))
    try:
        sol = _theorem1(w.bal, w.st, o, sigma)
    except DesignError:
        return None
    Qu = w.sc.q_to_user(sol.Q)

    def evaluate(B):
        g = _apo_gains(w, sol, np.eye(pf), sigma)
        tune_gamma(g, Qu, B)
        return (sol,), g

    start = len(points)
    _spec_search(w, o, evaluate, B0, (), points, screen)
    return _spec_pick(w, o, points[start:], TB, Ds, "classic", 1, sigma)


def _spec_infeasible(w: "_Work", o: ApoOptions, points: list) -> SpecificationError:
    """What is achievable on each channel that cannot meet the specification, from every
    candidate the search evaluated (and a few more at lower bandwidths for the detection): the
    smallest detectable fault while tracking to the band asked, the band while detecting the
    size asked, and the sensor noise at which both would hold."""
    model = w.model
    pf = model.pf
    spec = o.spec
    TB, Ds = spec.per_channel("track_band", pf), spec.per_channel("detect", pf)
    labels = list(model.labels.faults)
    good = [p for p in points if p.ok]
    std = _noise_text_of(o.sensor_noise)
    fa = spec.per_channel("false_alarm_rate", pf)
    lines, bad = [], []
    for j in range(pf):
        if any(_meets(p, TB, Ds)[j] for p in good):
            continue
        bad.append(labels[j])
        where = f"{labels[j]}: at sensor noise {std} and {fa[j]:g} false alarm(s)/h"
        reach = max((p.tracking[j] for p in good), default=0.0)
        tracking = [p for p in good if p.tracking[j] >= TB[j] * (1 - 1e-3)]
        if TB[j] > 0 and not tracking:
            lines.append(f"{where}, tracking to {TB[j]:g} rad/s is out of reach: the fastest design stable at "
                         f"{o.rate:g} Hz tracks within 10 % to {reach:.3g} rad/s")
            continue
        if not np.isfinite(Ds[j]):
            continue
        p = min(tracking, key=lambda q: q.detect[j])
        text = (f"{where}, tracking to {TB[j]:g} rad/s leaves {p.detect[j]:.3g} as the smallest detectable fault "
                f"(flagged within {spec.window:g} s with probability 0.9)" if TB[j] > 0 else
                f"{where}, the smallest detectable fault is {p.detect[j]:.3g} (flagged within {spec.window:g} s with "
                "probability 0.9)")
        detecting = [q for q in good if q.detect[j] <= Ds[j]]
        if detecting:
            text += f"; detecting {Ds[j]:g} allows tracking to {max(q.tracking[j] for q in detecting):.3g} rad/s"
        # the sensor noise at which this design would detect Ds[j]: every noise figure, the thresholds
        # and so the detectable size scale with it (the blending error and the floor aside)
        if np.isfinite(p.detect[j]) and p.detect[j] > 0:
            need = np.asarray(o.noise_std(model.m)) * Ds[j] / p.detect[j]
            text += f", or needs sensor noise std <= {_noise_text_of(need)}"
        lines.append(text)
    if not bad:  # each channel can, but not in one design
        bad = labels
        lines.append("every channel meets it in some design, but no single design met it on all at once: "
                     "relax one of them a little")
    exc = SpecificationError(f"no tuning meets the specification on {', '.join(bad)} (what is achievable: "
                             "'specification not met' above)", "--track-band/--detect")
    exc.details = "specification not met:\n" + "\n".join("  " + x for x in lines)
    return exc


def _noise_text_of(v) -> str:
    v = np.atleast_1d(np.asarray(v, dtype=float))
    return f"{v[0]:.3g}" if np.ptp(v) == 0 else "[" + ", ".join(f"{x:.3g}" for x in v) + "]"


def _noise_if_stable(g: ObserverGains, o: ApoOptions, screen: bool = True) -> np.ndarray:
    """The tuning's noise figure of a candidate: the fault-free f̂ RMS per channel (worst vertex,
    input units) at the stated sensor noise; infinite when its discrete maps at ``o.rate`` are
    unstable at a vertex, so the search treats it as over the noise limit (a cheap test: the
    full certificate is made once, for the design chosen)."""
    if screen and spectral_radius(g, o.rate) >= STABLE:
        return np.full(g.pf, np.inf)
    return noise_gains(g, o.rate, std=o.noise_std(g.m)).max(axis=0)


def fault_metric_from(st: _Structure, Q: np.ndarray) -> np.ndarray:
    """Fᵀ Q F (of the first distinct F; the decoupled structure has one)."""
    F = st.groups[0][0]
    return F.T @ Q @ F


def _w_fixed(model: PlantModel, T1, Hp, Q, i: int):
    """The part of W_i that solves (34) exactly, -Q T1 R_i H^+ (zero without a disturbance);
    Q a number or a cvxpy variable."""
    return -Q @ (T1 @ model.polytope().R[i] @ Hp) if model.q else np.zeros((model.n, model.m))


def _xi_balanced(TA, F, C, Q, W, sigma: float, o: ApoOptions):
    """Ξ_i of (33) as a cvxpy expression (P1 = p_min I, P2 + P3 = 2 p_min I), balanced by the
    congruence diag(I, sqrt(σ) I): same sign, better conditioned. ``_xi`` below computes the
    unbalanced Ξ_i from numbers on its own, for the verification."""
    n, p = TA.shape[0], F.shape[1]
    sig = np.broadcast_to(np.asarray(sigma, dtype=float), (p,))
    Psi = TA.T @ Q + Q @ TA + o.p_min * np.eye(n) / o.mu + C.T @ W.T + W @ C + 2 * o.decay * Q
    # congruence diag(I, Σ^1/2): X21 -> Σ^-1/2 Fᵀ(...), X22 -> Σ^1/2 sym(Σ^-1 FᵀQF) Σ^1/2
    Di, Dh = np.diag(1 / np.sqrt(sig)), np.diag(np.sqrt(sig))
    X21 = -Di @ F.T @ (Q @ TA + W @ C)
    M = F.T @ Q @ F
    X22 = -(Di @ M @ Dh + Dh @ M @ Di) + 2 * o.p_min * np.eye(p) / o.mu
    Xi = cp.bmat([[Psi, X21.T], [X21, X22]])
    return (Xi + Xi.T) / 2


def _recover_wt(model: PlantModel, o: ApoOptions, sigma: float, T1, Q, V, Hp, i: int) -> tuple[np.ndarray, float]:
    """W~_i for a fixed Q (eliminated formulation): the smallest one with Ξ_i <= -margin/2 I;
    with the solver's seconds."""
    poly = model.polytope()
    Wt = cp.Variable((model.n, V.shape[1]))
    Xi = _xi_balanced(T1 @ poly.A[i], T1 @ poly.F[i], model.C, Q, _w_fixed(model, T1, Hp, Q, i) + Wt @ V.T, sigma, o)
    prob = cp.Problem(cp.Minimize(cp.sum_squares(Wt)), [Xi << -0.5 * o.margin * np.eye(model.n + model.pf)])
    status, secs = _solve(prob, o.solver)
    if status not in ("optimal", "optimal_inaccurate") or Wt.value is None:
        raise DesignError(f"no K_{i + 1} for the Q found (status {status}): the projection-lemma step failed", "LMI")
    return Wt.value, secs


def _xi(model: PlantModel, g: ObserverGains, Q, W, i, o: ApoOptions, sigma: float) -> np.ndarray:
    """Ξ_i of (33) from numbers."""
    TA = g.T1 @ model.polytope().A[i]
    F, C = g.F[i], model.C
    n, p = g.n, g.pf
    Si = np.diag(1 / np.broadcast_to(np.asarray(sigma, dtype=float), (p,)))
    Psi = TA.T @ Q + Q @ TA + o.p_min * np.eye(n) / o.mu + C.T @ W[i].T + W[i] @ C + 2 * o.decay * Q
    X21 = -Si @ F.T @ (Q @ TA + W[i] @ C)
    X22 = -2 * Si @ F.T @ Q @ F + 2 * o.p_min * Si / o.mu
    Xi = np.block([[Psi, X21.T], [X21, (X22 + X22.T) / 2]])
    return (Xi + Xi.T) / 2


def verify_apo(model: PlantModel, g: ObserverGains, Q: np.ndarray, W: np.ndarray, o: ApoOptions,
               sigma: float, user: tuple | None = None) -> Verification:
    """Independent check of a solution: Ξ_i < 0, Q > 0, (34), (35) for (model, g, Q, W) as the
    LMI was stated (balanced units); N_i Hurwitz, (15)-(20) and T1 F_i of full rank for ``user``
    = (model, gains) in the user's units when given, else for (model, g)."""
    ver = Verification()
    qmin = float(np.min(np.linalg.eigvalsh(Q)))
    ver.add("Q positive definite", qmin > 0, f"min eig(Q) = {qmin:.4g}")
    poly = model.polytope()
    SC = g.S @ model.C
    for i in range(g.h):
        lam = float(np.max(np.linalg.eigvalsh(_xi(model, g, Q, W, i, o, sigma))))
        ver.add(f"Xi_{i + 1} negative definite", lam < 0,
                f"max eig(Xi_{i + 1}) = {lam:.4g} (the LMI imposed -{o.margin:g} I on Xi balanced by diag(I, sqrt(sigma) I))")
    qn = float(np.linalg.norm(Q, 2))
    for i in range(g.h):
        if model.q:
            r34 = np.linalg.norm(W[i] @ model.H + Q @ g.T1 @ poly.R[i], 2) / max(1.0, qn * np.linalg.norm(g.T1 @ poly.R[i], 2))
            ver.add(f"(34) vertex {i + 1}", r34 <= EQ_RTOL, f"relative residual {r34:.2e}")
        r35 = np.linalg.norm(g.F[i].T @ Q - g.U[i] @ SC, 2) / max(1.0, qn * np.linalg.norm(g.F[i], 2))
        ver.add(f"(35) vertex {i + 1}", r35 <= EQ_RTOL, f"relative residual {r35:.2e}")
    verify_structure(*(user or (model, g)), ver)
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
