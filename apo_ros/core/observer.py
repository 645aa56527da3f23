"""Discrete-time observer core (no ROS): the APO (9) with the fault law (50), or the PIPO.

Continuous-time observer, state ξ = [z; η] (APO: η = ∫ r from start-up, so (50) reads
f_hat = Γ U(ρ) (r + σ η); PIPO: η = f_hat):
    ξ' = A(ρ) ξ + Bu(ρ) u + By(ρ) y,    x_hat = z + T2 y,   r = S (y - C x_hat),
    f_hat = Cf(ρ) ξ + Df(ρ) y.

Discretisation: between samples k and k+1 the plant's u, f, d and θ are held (zero-order hold,
as a DAC holds a command), so the measured output moves only with the consistent motion of the
DAE: y(s) = y_k + C Π(θ) (z_true(s) - z_true,k) (see design.intersample_model). The observer
models its y(s) the same way with its own z, y(s) ≈ y_k + C Π(θ) (z(s) - z_k), which turns the
interval into an LTI ODE in ξ with constant forcing, integrated exactly. The model is exact
whenever the estimate error e = z_true - z is zero, so for a ZOH plant the disturbance
decoupling holds exactly in discrete time: the fault-free residual stays at rounding level,
whatever the amplitude of d. While e ≠ 0 (transients, faults) the per-interval error is
C Π (e(s) - e_k) = O(dt |ė|), and it vanishes with e.

Two schemes:
* ``vertex`` (default): the exact discretisation of every vertex, cached per dt, blended with
  ρ_k. Error per step ||Σ ρ_i e^{A_i dt} - e^{A(ρ) dt}|| <= (dt²/2) max_i,j ||A_i - A_j||
  max_i ||A_i|| + O(dt³): it shrinks with dt² per step (dt once the errors settle); measured on
  the circuit, fault-free |f_hat| <= 4.4e-5 at 1 kHz and 4.4e-6 at 10 kHz, the same for d = 0 and
  d in [-1, 1]. Cheap: one matrix-vector product per sample, and batchable (``run_batch``).
* ``exact``: the interval's matrices at the sample's θ, one matrix exponential per sample
  (size nξ + 1): no blending error, fault-free residual at rounding level for any d; about four
  times the cost per sample.

dt is taken from consecutive sample stamps (integer nanoseconds). A gap longer than
``reset_after`` seconds restarts the observer from the new sample; shorter gaps are integrated
over the true dt with the last inputs held. A stamp that does not advance raises StampError.
"""
from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.lib.stride_tricks import as_strided

from ._lazy import scipy_linalg as sla
from .observer_gains import ObserverGains


class StampError(ValueError):
    """A sample stamp is not later than the previous one."""


@dataclass
class StepResult:
    """The observer's outputs at one sample."""

    x_hat: np.ndarray  # (n,) state estimate x̂ = z + T2 y [state units]
    r: np.ndarray  # (m,) residual r = S (y - C x̂) [output units]
    f_hat: np.ndarray  # (p_f,) fault estimate (50) [input units]
    event: str  # "start", "ok", "reset" (after a gap longer than reset_after)


class Estimates(NamedTuple):
    """The observer's outputs over a record of N samples (unpacks as ``x_hat, r, f_hat``).

    Attributes
    ----------
    x_hat : ndarray, shape (N, n)
        State estimate x̂ = z + T2 y (9), in the model's state units.
    r : ndarray, shape (N, m)
        Residual r = S (y - C x̂) (9), in output units; ~0 without a fault.
    f_hat : ndarray, shape (N, p_f)
        Fault estimate (50) per fault channel, in input units.
    """

    x_hat: np.ndarray
    r: np.ndarray
    f_hat: np.ndarray


def blend_weights(theta: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """ρ(θ) in the paper's order (same as model.PlantModel.rho), for one θ."""
    l = lo.size
    if l <= 4:  # plain floats: a few microseconds less per sample than numpy for h <= 16
        rho = [1.0]
        for j in range(l):
            w = (float(theta[j]) - float(lo[j])) / (float(hi[j]) - float(lo[j]))
            wl = 1.0 - w
            rho = [x for r in rho for x in (r * w, r * wl)]  # bit 0 (upper) first, θ1 most significant
        return np.array(rho)
    return blend_weights_many(np.asarray(theta, dtype=float)[None, :], lo, hi)[0]


class ObserverCore:
    """The APO (9) + (50) or the PIPO in discrete time, sample by sample or over a record.

    Parameters
    ----------
    gains : ObserverGains
        From ``design_apo``/``design_pipo`` (``.gains``) or a gains file (``load_gains(p).gains``).
    discretization : {"vertex", "exact"}
        "vertex": each vertex's exact ZOH discretisation blended with ρ(θ_k) (fast, batchable);
        "exact": the interval's matrices at θ_k, one matrix exponential per sample.
    reset_after : float
        [s] a gap between samples longer than this restarts the observer from the new sample.
    vertex_cache_size : int
        How many distinct sample periods keep their per-vertex step matrices.

    Notes
    -----
    Inputs per sample: stamp t_ns [int ns, strictly increasing], u (p,) [input units],
    y (m,) [output units], θ (l,) inside its box (the caller clips). See the module docstring
    for the discretisation and its error.
    """

    def __init__(self, gains: ObserverGains, discretization: str = "vertex", reset_after: float = 1.0,
                 vertex_cache_size: int = 16):
        if discretization not in ("exact", "vertex"):
            raise ValueError(f"discretization must be 'exact' or 'vertex', not {discretization!r}")
        self.g = g = gains
        self.kind = g.kind
        self.discretization = discretization
        self.reset_after_ns = int(round(reset_after * 1e9))
        self._band = None  # run_batch's band workspace for _banded_scan (grown to the longest block)
        n, m, p, h = g.n, g.m, g.p, g.h
        self.n, self.m, self.p, self.h = n, m, p, h  # p inputs u
        self.pf = g.pf  # fault channels: entries of f_hat
        self.n_eta = m if g.kind == "apo" else self.pf
        self.nx = n + self.n_eta
        self.SC = g.S @ g.C
        self.Dr = g.S @ (np.eye(m) - g.C @ g.T2)  # r = Dr y - SC z
        self.init_map = np.linalg.pinv(self.SC) @ self.Dr  # z0 with r0 = 0
        self.lo, self.hi = g.theta_lo, g.theta_hi
        self.r_alg = g.CV2.shape[1]  # n - rank E
        # per-vertex continuous matrices
        mats = [self._continuous(g.N[i], g.L[i], g.G[i], g.F[i], self._law(i)) for i in range(h)]
        self.A_v = np.array([mm[0] for mm in mats])
        self.Bu_v = np.array([mm[1] for mm in mats])
        self.By_v = np.array([mm[2] for mm in mats])
        self.Cf_v = np.array([mm[3] for mm in mats])
        self.Df_v = np.array([mm[4] for mm in mats])
        # the observer is linear in ρ unless the APO has both F_i and U_i varying
        self.linear_in_rho = g.kind == "pipo" or _same(g.F) or _same(g.U)
        self.common_out = _same(self.Cf_v) and _same(self.Df_v)
        if self.common_out:  # [x_hat; r; f_hat] = O @ [ξ; y] in one product
            I_n = np.hstack([np.eye(n), np.zeros((n, self.n_eta))])
            self._out_map = np.vstack([
                np.hstack([I_n, g.T2]),
                np.hstack([-self.SC, np.zeros((m, self.n_eta)), self.Dr]),
                np.hstack([self.Cf_v[0], self.Df_v[0]]),
            ])
            self._xy = np.zeros(self.nx + m)
        if discretization == "exact":
            self._prepare_exact()
        self._cache: OrderedDict[int, np.ndarray] = OrderedDict()
        self._cache_band: dict[int, np.ndarray] = {}  # the same Φ'_i as band_blocks, for run_batch
        self._cache_size = vertex_cache_size
        self.reset()

    # -- construction -------------------------------------------------------------------------
    def _prepare_exact(self) -> None:
        """What the ``exact`` scheme blends at every sample, stacked once."""
        g, n, m, p, h = self.g, self.n, self.m, self.p, self.h
        # one flat stack per vertex so that blending is a single (h,) @ (h, K) product
        parts = [self.A_v, self.Bu_v, self.By_v, g.A21, g.A22]
        self._flat_shapes = [a.shape[1:] for a in parts]
        self._flat = np.hstack([a.reshape(h, -1) for a in parts])
        ends = np.cumsum([int(np.prod(sh)) for sh in self._flat_shapes])
        self._flat_slices = [slice(a, b) for a, b in zip(np.concatenate([[0], ends[:-1]]), ends)]
        self._big = np.zeros((self.nx + 1, self.nx + 1))
        # common case (e.g. the circuit): the algebraic block does not depend on θ, so C Π is
        # constant and the interval matrices are linear in ρ: blend them directly
        if _same(g.A21) and _same(g.A22) and self.linear_in_rho:
            CPi = self._c_pi(g.A21[0], g.A22[0])
            fast = []
            for i in range(h):
                Abar, ByCP = self._interval(self.A_v[i], self.Bu_v[i], self.By_v[i], CPi)
                forcing = np.hstack([self.Bu_v[i], self.By_v[i], -ByCP[:, :n]])  # b = forcing @ [u; y; z_k]
                fast.append(np.hstack([Abar, forcing]).ravel())
            self._fast = np.array(fast)  # (h, nx * (nx + p + m + n))
            self._fast_cols = self.nx + p + m + n
        else:
            self._fast = None
        self._uyz = np.zeros(p + m + n)

    def _law(self, i):
        g = self.g
        return g.U[i] if g.kind == "apo" else g.KI[i]

    def _continuous(self, N, L, G, F, law):
        """(A, Bu, By, Cf, Df) of the continuous observer for one set of primitives."""
        g, n, m, p, pf = self.g, self.n, self.m, self.p, self.pf
        SC, Dr = self.SC, self.Dr
        if g.kind == "apo":
            GU = g.Gamma @ law
            Cf = np.hstack([-GU @ SC, g.Gamma @ (g.sigma[:, None] * law)])  # f_hat = Γ U r + Γ diag(σ) U η
            Df = GU @ Dr
            A = np.block([[N + F @ Cf[:, :n], F @ Cf[:, n:]], [-SC, np.zeros((m, m))]])
            By = np.vstack([L + F @ Df, Dr])
        else:
            Cf = np.hstack([np.zeros((pf, n)), np.eye(pf)])
            Df = np.zeros((pf, m))
            A = np.block([[N, F], [-law @ SC, np.zeros((pf, pf))]])
            By = np.vstack([L, law @ Dr])
        Bu = np.vstack([G, np.zeros((self.n_eta, p))])
        return A, Bu, By, Cf, Df

    def _c_pi(self, A21, A22):
        """C Π for one θ: the output motion between samples per unit motion of z."""
        g = self.g
        if self.r_alg == 0:
            return g.CV1 @ g.Zp
        return (g.CV1 - g.CV2 @ np.linalg.solve(A22, A21)) @ g.Zp

    def _interval(self, A, Bu, By, CPi):
        """Interval ODE: ξ' = Ā ξ + Bu u + By y - By CΠ z_k (Ā = A + By CΠ J)."""
        Abar = A.copy()
        ByCP = By @ CPi
        Abar[:, : self.n] += ByCP
        return Abar, ByCP

    def _step_block(self, A, Bu, By, CPi, dt: float) -> np.ndarray:
        """[Φ Γu Γy] (nx, nx + p + m) of one interval of length dt for one set of continuous
        matrices: the interval ODE integrated exactly, the z_k input folded into Φ."""
        nx, n, p, m = self.nx, self.n, self.p, self.m
        Abar, ByCP = self._interval(A, Bu, By, CPi)
        nb = p + m + n
        big = np.zeros((nx + nb, nx + nb))
        big[:nx, :nx] = Abar * dt
        big[:nx, nx:nx + p] = Bu * dt
        big[:nx, nx + p:nx + p + m] = By * dt
        big[:nx, nx + p + m:] = -ByCP * dt
        ex = sla.expm(big)
        Phi = ex[:nx, :nx].copy()
        Phi[:, :n] += ex[:nx, nx + p + m:]  # the z_k-input folds into Φ
        return np.hstack([Phi, ex[:nx, nx:nx + p + m]])

    def _vertex_step_matrix(self, dt_ns: int) -> np.ndarray:
        """Stacked [Φ'_i Γu_i Γy_i] of every vertex for this dt, (h * nx, nx + p + m)."""
        M = self._cache.get(dt_ns)
        if M is not None:
            self._cache.move_to_end(dt_ns)
            return M
        dt = dt_ns * 1e-9
        g = self.g
        M = np.vstack([self._step_block(self.A_v[i], self.Bu_v[i], self.By_v[i], self._c_pi(g.A21[i], g.A22[i]), dt)
                       for i in range(self.h)])
        self._cache[dt_ns] = M
        self._cache_band[dt_ns] = band_blocks(M.reshape(self.h, self.nx, -1)[:, :, :self.nx])
        if len(self._cache) > self._cache_size:
            old, _ = self._cache.popitem(last=False)
            del self._cache_band[old]
        return M

    def transition(self, dt_ns: int, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The map this scheme steps over one interval of ``dt_ns`` held at ``theta``:
        ξ_{k+1} = Φ ξ_k + Γu u_k + Γy y_k -> (Φ (nx, nx), Γu (nx, p), Γy (nx, m)). ``vertex``:
        the ρ(θ)-blend of the vertex maps; ``exact``: the interval's own map at θ (what
        ``step`` computes sample by sample), for analysis (core.discrete)."""
        rho = blend_weights(np.asarray(theta, dtype=float), self.lo, self.hi)
        nx, p = self.nx, self.p
        if self.discretization == "vertex":
            M = np.tensordot(rho, self._vertex_step_matrix(int(dt_ns)).reshape(self.h, nx, -1), 1)
        else:
            g = self.g
            A, Bu, By, A21, A22 = (np.tensordot(rho, a, 1) for a in (self.A_v, self.Bu_v, self.By_v, g.A21, g.A22))
            if not self.linear_in_rho:
                N, L, G, F, U = (np.tensordot(rho, a, 1) for a in (g.N, g.L, g.G, g.F, g.U))
                A, Bu, By, _, _ = self._continuous(N, L, G, F, U)
            M = self._step_block(A, Bu, By, self._c_pi(A21, A22), dt_ns * 1e-9)
        return M[:, :nx], M[:, nx:nx + p], M[:, nx + p:]

    # -- state --------------------------------------------------------------------------------
    def reset(self) -> None:
        self.xi = np.zeros(self.nx)
        self.t_ns: int | None = None
        self._u = np.zeros(self.p)
        self._y = np.zeros(self.m)
        self._rho = np.zeros(self.h)
        self._v = np.zeros(self.nx + self.p + self.m)

    def _advance(self, dt_ns: int) -> None:
        """Propagate ξ over [t_k, t_k + dt] with the held sample k."""
        rho = self._rho
        if self.discretization == "vertex":
            v = self._v
            v[: self.nx] = self.xi
            v[self.nx:self.nx + self.p] = self._u
            v[self.nx + self.p:] = self._y
            M = self._vertex_step_matrix(dt_ns)
            self.xi = rho @ (M @ v).reshape(self.h, self.nx)
            return
        g, n = self.g, self.n
        nx = self.nx
        big = self._big
        dt = dt_ns * 1e-9
        if self._fast is not None:
            M = (rho @ self._fast).reshape(nx, self._fast_cols)
            uyz = self._uyz
            uyz[: self.p] = self._u
            uyz[self.p:self.p + self.m] = self._y
            uyz[self.p + self.m:] = self.xi[:n]
            big[:nx, :nx] = M[:, :nx] * dt
            big[:nx, nx] = (M[:, nx:] @ uyz) * dt
            ex = sla.expm(big)
            self.xi = ex[:nx, :nx] @ self.xi + ex[:nx, nx]
            return
        flat = rho @ self._flat
        A, Bu, By, A21, A22 = (flat[sl].reshape(sh) for sl, sh in zip(self._flat_slices, self._flat_shapes))
        if not self.linear_in_rho:  # the APO with F_i and U_i both varying: assemble at ρ
            N, L, G, F, U = (rho @ a.reshape(self.h, -1) for a in (g.N, g.L, g.G, g.F, g.U))
            A, Bu, By, _, _ = self._continuous(N.reshape(g.N.shape[1:]), L.reshape(g.L.shape[1:]),
                                               G.reshape(g.G.shape[1:]), F.reshape(g.F.shape[1:]),
                                               U.reshape(g.U.shape[1:]))
        Abar, ByCP = self._interval(A, Bu, By, self._c_pi(A21, A22))
        b = Bu @ self._u + By @ self._y - ByCP @ self.xi[:n]
        big[:nx, :nx] = Abar * dt
        big[:nx, nx] = b * dt
        ex = sla.expm(big)
        self.xi = ex[:nx, :nx] @ self.xi + ex[:nx, nx]

    def _outputs(self, y: np.ndarray, rho: np.ndarray):
        if self.common_out:
            xy = self._xy
            xy[: self.nx] = self.xi
            xy[self.nx:] = y
            o = self._out_map @ xy
            n, m = self.n, self.m
            return o[:n], o[n:n + m], o[n + m:]
        z = self.xi[: self.n]
        x_hat = z + self.g.T2 @ y
        r = self.Dr @ y - self.SC @ z
        if self.linear_in_rho:
            f_hat = np.tensordot(rho, self.Cf_v, 1) @ self.xi + np.tensordot(rho, self.Df_v, 1) @ y
        else:  # APO with U_i and F_i varying: Cf, Df are linear in U(ρ)
            Ur = np.tensordot(rho, self.g.U, 1)
            f_hat = self.g.Gamma @ (Ur @ r + self.g.sigma * (Ur @ self.xi[self.n:]))
        return x_hat, r, f_hat

    def step(self, t_ns: int, u: np.ndarray, y: np.ndarray, theta: np.ndarray) -> StepResult:
        """One sample: propagate from the previous sample over the true dt, then output at this
        one. t_ns [int ns] after the previous stamp (else StampError), u (p,), y (m,), theta (l,)
        inside its box (the caller clips and reports)."""
        event = "ok"
        if self.t_ns is None:
            event = "start"
        else:
            dt_ns = int(t_ns) - self.t_ns
            if dt_ns <= 0:
                raise StampError(f"stamp {t_ns} ns is not after the previous one ({self.t_ns} ns)")
            if dt_ns > self.reset_after_ns:
                self.reset()
                event = "reset"
            else:
                self._advance(dt_ns)
        rho = blend_weights(theta, self.lo, self.hi)
        if self.t_ns is None:  # (re)start: z0 such that r0 = 0, η0 = 0
            self.xi[:] = 0.0
            self.xi[: self.n] = self.init_map @ y
        self.t_ns = int(t_ns)
        self._u[:] = u
        self._y[:] = y
        self._rho = rho
        x_hat, r, f_hat = self._outputs(self._y, rho)
        return StepResult(x_hat, r, f_hat, event)

    def run_batch(self, t_ns: np.ndarray, u: np.ndarray, y: np.ndarray, theta: np.ndarray) -> Estimates:
        """``run`` for a whole record at once (t_ns (N,), u (N, p), y (N, m), theta (N, l)) for
        the ``vertex`` scheme (the ``exact`` one falls back to ``run``): the per-sample maps
        ξ_{k+1} = A_k ξ_k + b_k (A_k, b_k blended for every sample in one product) are built
        vectorised, the recursion is one banded triangular solve (_banded_scan, the maps written
        straight into its band by one GEMM) and the outputs are
        vectorised again. Same result as ``run`` (to rounding), tens of times faster. Like
        ``run`` it continues from where the core is (a fresh or reset core starts at the first
        sample), so a long record can be fed block by block."""
        if self.discretization != "vertex":
            return self.run(t_ns, u, y, theta)
        t_ns = np.asarray(t_ns, dtype=np.int64)
        N = len(t_ns)
        n, p, m, nx, h = self.n, self.p, self.m, self.nx, self.h
        g = self.g
        if N == 0:
            return Estimates(np.empty((0, n)), np.empty((0, m)), np.empty((0, self.pf)))
        u, y, theta = (np.asarray(a, dtype=float) for a in (u, y, theta))
        rho = blend_weights_many(theta, self.lo, self.hi)  # (N, h)
        v = np.hstack([u, y])  # (N, p + m)
        fresh = self.t_ns is None
        if fresh:  # map k: sample k -> k + 1
            t_all, rho_from, v_from = t_ns, rho[:-1], v[:-1]
        else:  # map k: sample k - 1 -> k, sample -1 being the core's last one
            t_all = np.concatenate([[self.t_ns], t_ns])
            rho_from = np.vstack([self._rho[None, :], rho[:-1]])
            v_from = np.vstack([np.concatenate([self._u, self._y])[None, :], v[:-1]])
        dt = np.diff(t_all)
        if np.any(dt <= 0):
            k = int(np.flatnonzero(dt <= 0)[0]) + 1
            raise StampError(f"stamp {t_all[k]} ns is not after the previous one ({t_all[k - 1]} ns)")
        K = len(dt)
        if self._band is None or len(self._band) < K + 1:  # the scan's workspace, kept for the next block
            self._band = band_workspace(K + 1, nx)
        band = self._band[:K + 1]
        flat = band.reshape(K + 1, 2 * nx * nx)
        b = np.empty((K, nx))
        steps = np.unique(dt)
        for d in steps:  # usually one value: then every map at once, without index copies
            if d > self.reset_after_ns:
                continue
            M = self._vertex_step_matrix(int(d)).reshape(h, nx, nx + p + m)
            B = self._cache_band.get(int(d))
            if B is None:  # not kept (a vertex cache of size 0)
                B = band_blocks(M[:, :, :nx])
            if len(steps) == 1:  # -Σ_i ρ_i A_i in the scan's band layout, one GEMM straight into it
                np.matmul(rho_from, B, out=flat[:K])
                b[:] = _blend_apply(rho_from, M[:, :, nx:], v_from)
            else:
                sel = np.flatnonzero(dt == d)
                flat[sel] = rho_from[sel] @ B
                b[sel] = _blend_apply(rho_from[sel], M[:, :, nx:], v_from[sel])
        # a restart (gap longer than reset_after) maps whatever came before to the start value
        init = y @ self.init_map.T  # z0 with r0 = 0 at every possible restart (sample k of this block)
        gap = np.flatnonzero(dt > self.reset_after_ns)
        flat[gap] = 0.0
        flat[K] = 0.0  # the last block column has no map
        b[gap] = 0.0
        if fresh:
            x0 = np.zeros(nx)
            x0[:n] = init[0]
            b[gap, :n] = init[gap + 1]
            xi = _banded_scan(band, b, x0)
        else:
            b[gap, :n] = init[gap]
            xi = _banded_scan(band, b, self.xi)[1:]
        with np.errstate(over="ignore", invalid="ignore"):  # a diverged run is its caller's error to report
            z = xi[:, :n]
            x_hat = z + y @ g.T2.T
            r = y @ self.Dr.T - z @ self.SC.T
            if self.common_out:
                f_hat = xi @ self.Cf_v[0].T + y @ self.Df_v[0].T
            elif self.linear_in_rho:
                f_hat = _blend_apply(rho, self.Cf_v, xi) + _blend_apply(rho, self.Df_v, y)
            else:
                Ur = np.einsum("ki,iqm->kqm", rho, g.U)
                inner = np.einsum("kqm,km->kq", Ur, r) + g.sigma * np.einsum("kqm,km->kq", Ur, xi[:, n:])
                f_hat = inner @ g.Gamma.T
        # leave the core as ``run`` would: at the last sample, ready to continue
        self.xi = xi[-1].copy()
        self.t_ns = int(t_ns[-1])
        self._u, self._y, self._rho = u[-1].copy(), y[-1].copy(), rho[-1].copy()
        return Estimates(x_hat, r, f_hat)

    def run(self, t_ns: np.ndarray, u: np.ndarray, y: np.ndarray, theta: np.ndarray) -> Estimates:
        """``step`` over a whole record, sample by sample: t_ns (N,) [ns], u (N, p), y (N, m),
        theta (N, l) -> Estimates (x_hat (N, n), r (N, m), f_hat (N, p_f))."""
        N = len(t_ns)
        X = np.empty((N, self.n))
        R = np.empty((N, self.m))
        Fh = np.empty((N, self.pf))
        for k in range(N):
            res = self.step(int(t_ns[k]), u[k], y[k], theta[k])
            X[k], R[k], Fh[k] = res.x_hat, res.r, res.f_hat
        return Estimates(X, R, Fh)


def _blend_apply(rho: np.ndarray, M: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Σ_i ρ_ki M_i v_k for every k (rho (K, h), M (h, r, c), v (K, c) -> (K, r)) as one GEMM:
    the outer products ρ_k ⊗ v_k (K, h c) times M stacked as (h c, r)."""
    K, h = rho.shape
    c = v.shape[1]
    return (rho[:, :, None] * v[:, None, :]).reshape(K, h * c) @ M.transpose(0, 2, 1).reshape(h * c, -1)


def _affine_scan(A: np.ndarray, b: np.ndarray, x0: np.ndarray, band: np.ndarray | None = None) -> np.ndarray:
    """ξ_0 = x0, ξ_{k+1} = A_k ξ_k + b_k for all k (A (N, nx, nx), b (N, nx) -> ξ (N + 1, nx)),
    in compiled code and without a Python loop: the recursion is the unit lower-triangular
    banded system ξ_{k+1} - A_k ξ_k = b_k, ξ_0 = x0 (order (N + 1) nx, 2 nx - 1 subdiagonals),
    solved by forward substitution with LAPACK's ``dtbtrs`` - the recursion itself, in another
    summation order (equal to the sample-by-sample loop to rounding).

    ``band``: a workspace (at least N + 1, nx, 2 nx) from ``band_workspace``, reused across calls
    (no fresh zeroed 16 MB array per 20 000 samples of the circuit); its entries outside those
    written here are zero and stay so."""
    N, nx = b.shape
    # band storage (Fortran order, as LAPACK reads it): ab[d, c] = L[c + d, c]; the entry of
    # -A_k[i, j] is row (k + 1) nx + i, column k nx + j, so d = nx + i - j. Built as its C-order
    # transpose band[k, j, d] (= ab[d, k nx + j]): column j of every A_k is one contiguous run
    if band is None:
        band = band_workspace(N + 1, nx)
    band = band[:N + 1]
    band[N] = 0.0  # the last block column has no A (a longer earlier call wrote one there)
    # band[k, j, nx - j + i] = -A_k[i, j] in one pass: that entry sits at flat offset
    # k 2nx² + j (2nx - 1) + i + nx, a plain strided view (N, nx, nx) of the workspace
    it = band.itemsize
    entries = as_strided(band.reshape(-1)[nx:], shape=(N, nx, nx), strides=(2 * nx * nx * it, (2 * nx - 1) * it, it),
                         writeable=True)
    np.negative(A.transpose(0, 2, 1), out=entries)
    return _banded_scan(band, b, x0)


def band_blocks(A: np.ndarray) -> np.ndarray:
    """-A_i in ``_affine_scan``'s band layout of one block column, flattened (A (h, nx, nx) ->
    (h, 2 nx²)): Σ_i ρ_ki of these rows is block column k of the band (run_batch: one GEMM
    writes the whole band, with the zeros in between)."""
    h, nx, _ = A.shape
    B = np.zeros((h, nx, 2 * nx))
    for j in range(nx):
        B[:, j, nx - j:2 * nx - j] = -A[:, :, j]
    return B.reshape(h, 2 * nx * nx)


def _banded_scan(band: np.ndarray, b: np.ndarray, x0: np.ndarray) -> np.ndarray:
    """ξ of the recursion whose maps are already in the band workspace (N + 1, nx, 2 nx)
    (``_affine_scan``), b (N, nx), ξ_0 = x0 -> ξ (N + 1, nx)."""
    N, nx = b.shape
    n = (N + 1) * nx
    ab = band[:N + 1].reshape(n, 2 * nx).T
    rhs = np.empty(n)
    rhs[:nx] = x0
    rhs[nx:] = b.ravel()
    return forward_substitution(ab, rhs).reshape(N + 1, nx)


def forward_substitution(ab: np.ndarray, rhs: np.ndarray, overwrite: bool = False) -> np.ndarray:
    """x of L x = rhs for a unit lower-triangular banded L in LAPACK band storage ``ab``
    (kd + 1, n) (row d: the d-th subdiagonal; row 0, the unit diagonal, is not read), rhs (n,)
    or (n, k): LAPACK ``dtbtrs``, the recursion x_i = rhs_i - Σ_d L_{i,i-d} x_{i-d} in compiled
    code (``_affine_scan``; the evaluator's ``first_order``). ``overwrite``: rhs may be solved
    in place (when it is a Fortran-ordered float array)."""
    x, info = sla.lapack.dtbtrs(ab, rhs, uplo="L", trans="N", diag="U", overwrite_b=int(overwrite))
    if info != 0:
        raise RuntimeError(f"LAPACK dtbtrs failed (info {info})")
    return x


def band_workspace(rows: int, nx: int) -> np.ndarray:
    """A zeroed workspace for ``_affine_scan`` of up to ``rows`` - 1 maps of order ``nx``."""
    return np.zeros((rows, nx, 2 * nx))


def _same(a: np.ndarray | None) -> bool:
    if a is None:
        return True
    return bool(np.allclose(a, a[0], rtol=0, atol=1e-14 * max(1.0, float(np.abs(a).max()))))


def blend_weights_many(theta: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """``blend_weights`` for an (N, l) array of θ: (N, h)."""
    N, l = theta.shape[0], lo.size
    rho = np.ones((N, 1))
    for j in range(l):
        w = ((theta[:, j] - lo[j]) / (hi[j] - lo[j]))[:, None]
        rho = np.stack([rho * w, rho * (1.0 - w)], axis=2).reshape(N, -1)
    return rho
