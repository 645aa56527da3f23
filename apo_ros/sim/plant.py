"""Exact simulation of the index-1 LPV descriptor plant (1)/(54) with held inputs (no ROS).

With E = U diag(Σ1, 0) V^T and x = V1 ξ1 + V2 ξ2, the algebraic part is eliminated exactly:
    0 = A21 ξ1 + A22 ξ2 + W2 w   ⇒   ξ2 = -A22^-1 (A21 ξ1 + W2 w)
    Σ1 ξ1' = (A11 - A12 A22^-1 A21) ξ1 + (W1 - A12 A22^-1 W2) w,     w = [u; f; d],
and the differential part is advanced by the exact matrix exponential for u, f, d and θ held
over the sample period (zero-order hold, as a DAC holds an actuator command). A22(θ) must be
nonsingular (index 1), which the model checks verify at the vertices and which is re-checked
here at every θ used.

``DescriptorPlant.run`` does the same over a whole record at once: the per-interval maps
ξ1_{k+1} = Φ(θ_k) ξ1_k + Γ(θ_k) w_k are affine in the state, so their matrices are built for
every distinct θ in one batched solve and one batched matrix exponential (``expm_many``); what
is left per sample is one (r, r) product and a sum. Same numbers as ``state`` +
``advance`` sample by sample (to rounding, checked to 1e-12), tens of times faster.
"""
from __future__ import annotations

import numpy as np
import scipy.linalg as sla

from ..core.dae import split_e
from ..errors import ModelError
from ..core.model import PlantModel


def expm_many(X: np.ndarray) -> np.ndarray:
    """e^X for a stack of small matrices, X (K, s, s) -> (K, s, s).

    Scaling and squaring with a Taylor polynomial (Horner), both chosen per matrix from its
    1-norm (scaled to <= 0.5, degree for a remainder below 1e-17 relative), computed with
    batched products for every matrix that shares them: no per-matrix call, and each matrix's
    result does not depend on what else is in the stack. Agrees with scipy.linalg.expm to
    rounding (about 1e-16 relative)."""
    import math

    K, s = X.shape[0], X.shape[-1]
    out = np.empty_like(X)
    if K == 0:
        return out
    nrm = np.abs(X).sum(axis=1).max(axis=1)  # (K,) 1-norms
    sq = np.where(nrm > 0.5, np.ceil(np.log2(np.maximum(nrm, 1e-300) / 0.5)), 0).astype(int)
    th = nrm / 2.0 ** sq
    deg = np.full(K, 30)
    for m in range(30, 0, -1):  # ends at the smallest degree whose Taylor remainder is below 1e-17
        deg = np.where(th ** (m + 1) / math.factorial(m + 1) * np.exp(th) <= 1e-17, m, deg)
    eye = np.eye(s)
    for q, m in {(int(a), int(b)) for a, b in zip(sq, deg)}:
        sel = np.flatnonzero((sq == q) & (deg == m))
        Y = X[sel] / (2.0 ** q)
        E = eye + Y / m
        for k in range(m - 1, 0, -1):
            E = eye + (Y @ E) / k
        for _ in range(q):
            E = E @ E
        out[sel] = E
    return out


class DescriptorPlant:
    def __init__(self, model: PlantModel, x0: np.ndarray | None = None):
        self.model = model
        sp = split_e(model.E)
        self.r = r = sp.r
        self.U1, self.U2, self.V1, self.V2 = sp.U1, sp.U2, sp.V1, sp.V2
        self.inv_s1 = 1.0 / sp.s1
        self.xi1 = np.zeros(r) if x0 is None else self.V1.T @ np.asarray(x0, float)
        # the blocks U^T [A W] V of every affine term, flattened: one product per θ
        W_terms = np.concatenate([model.B.terms, model.F.terms, model.R.terms], axis=2)
        self.nw = W_terms.shape[2]
        blocks = []
        for At, Wt in zip(model.A.terms, W_terms):
            blocks.append(np.concatenate([(self.U1.T @ At @ self.V1).ravel(), (self.U1.T @ At @ self.V2).ravel(),
                                          (self.U2.T @ At @ self.V1).ravel(), (self.U2.T @ At @ self.V2).ravel(),
                                          (self.U1.T @ Wt).ravel(), (self.U2.T @ Wt).ravel()]))
        self._terms = np.array(blocks)  # (l+1, K)
        na = self.V2.shape[1]
        shapes = [(r, r), (r, na), (na, r), (na, na), (r, self.nw), (na, self.nw)]
        ends = np.cumsum([a * b for a, b in shapes])
        self._slices = [(slice(a, b), sh) for a, b, sh in zip(np.concatenate([[0], ends[:-1]]), ends, shapes)]
        self._anorm = max(1.0, float(np.abs(model.A.terms).sum(axis=0).max()))
        self._theta = None
        self._disc: dict = {}

    def _reduce(self, theta: np.ndarray):
        """(Ā, W̄, Pa) for one θ, with x = V1 ξ1 + V2 ξ2 and ξ2 = Pa @ [ξ1; w]."""
        key = tuple(np.asarray(theta, float))
        if key == self._theta:
            return self._red
        flat = np.concatenate([[1.0], key]) @ self._terms
        A11, A12, A21, A22, W1, W2 = (flat[sl].reshape(sh) for sl, sh in self._slices)
        if A22.size:
            try:
                Pa = -np.linalg.solve(A22, np.hstack([A21, W2]))  # ξ2 = Pa [ξ1; w]
            except np.linalg.LinAlgError:
                Pa = None
            if Pa is None or not np.all(np.isfinite(Pa)) or np.abs(Pa).max() > 1e12 * self._anorm:
                raise ModelError(f"the pencil is not index 1 at theta = {list(key)} (A22 singular)", "A")
            Abar = A11 + A12 @ Pa[:, : self.r]
            Wbar = W1 + A12 @ Pa[:, self.r:]
        else:
            Pa = np.zeros((0, self.r + self.nw))
            Abar, Wbar = A11, W1
        Abar = self.inv_s1[:, None] * Abar
        Wbar = self.inv_s1[:, None] * Wbar
        self._theta, self._red = key, (Abar, Wbar, Pa)
        self._disc = {}
        return self._red

    def state(self, theta: np.ndarray, u: np.ndarray, f: np.ndarray, d: np.ndarray) -> np.ndarray:
        """The consistent x at the current time for the inputs applied now."""
        _, _, Pa = self._reduce(theta)
        w = np.concatenate([u, f, d])
        xi2 = Pa @ np.concatenate([self.xi1, w])
        return self.V1 @ self.xi1 + self.V2 @ xi2

    def output(self, x: np.ndarray, d: np.ndarray) -> np.ndarray:
        return self.model.C @ x + self.model.H @ d

    def advance(self, dt: float, theta: np.ndarray, u: np.ndarray, f: np.ndarray, d: np.ndarray) -> None:
        """Exact step over dt with θ, u, f, d held."""
        Abar, Wbar, _ = self._reduce(theta)
        key = float(dt)
        ex = self._disc.get(key)
        if ex is None:
            r, nw = self.r, Wbar.shape[1]
            big = np.zeros((r + nw, r + nw))
            big[:r, :r] = Abar * dt
            big[:r, r:] = Wbar * dt
            ex = sla.expm(big)[:r]
            self._disc[key] = ex
        w = np.concatenate([u, f, d])
        self.xi1 = ex[:, : self.r] @ self.xi1 + ex[:, self.r:] @ w

    def _reduce_many(self, theta: np.ndarray):
        """``_reduce`` for U distinct θ at once: Ā (U, r, r), W̄ (U, r, nw), Pa (U, na, r + nw)."""
        U = theta.shape[0]
        r, nw = self.r, self.nw
        flat = np.einsum("kj,jc->kc", np.hstack([np.ones((U, 1)), theta]), self._terms)
        A11, A12, A21, A22, W1, W2 = (flat[:, sl].reshape((U,) + sh) for sl, sh in self._slices)
        na = A22.shape[1]
        if na:
            with np.errstate(all="ignore"):
                try:
                    Pa = -np.linalg.solve(A22, np.concatenate([A21, W2], axis=2))
                    bad = ~np.all(np.isfinite(Pa), axis=(1, 2)) | (np.abs(Pa).max(axis=(1, 2)) > 1e12 * self._anorm)
                except np.linalg.LinAlgError:  # one of them exactly singular: find which, one by one
                    bad = np.array([np.linalg.matrix_rank(a) < na for a in A22])
                    Pa = None
            if bad.any():
                key = [float(v) for v in theta[int(np.flatnonzero(bad)[0])]]
                raise ModelError(f"the pencil is not index 1 at theta = {key} (A22 singular)", "A")
            Abar = A11 + A12 @ Pa[:, :, :r]
            Wbar = W1 + A12 @ Pa[:, :, r:]
        else:
            Pa = np.zeros((U, 0, r + nw))
            Abar, Wbar = A11, W1
        return self.inv_s1[:, None] * Abar, self.inv_s1[:, None] * Wbar, Pa

    def run(self, dt: float, theta: np.ndarray, u: np.ndarray, f: np.ndarray, d: np.ndarray) -> np.ndarray:
        """``state`` then ``advance`` for every sample of a record, vectorised.

        Parameters
        ----------
        dt : float
            [s] sample period (u, f, d, θ held over each).
        theta : ndarray, shape (N, l)
            Scheduling parameters per sample, inside their box.
        u, f, d : ndarray, shapes (N, p), (N, p_f), (N, q)
            Inputs, faults and disturbances per sample [input units].

        Returns
        -------
        ndarray, shape (N, n)
            The consistent state x_k at each sample (before the step from k to k + 1). The
            plant is left after the last step, ready for the next record (as ``advance`` leaves it).
        """
        theta, u, f, d = (np.asarray(a, dtype=float) for a in (theta, u, f, d))
        N = len(u)
        if N == 0:
            return np.zeros((0, self.model.n))
        W = np.hstack([u, f, d])  # (N, nw)
        keys, inv = np.unique(theta.reshape(N, -1), axis=0, return_inverse=True)
        inv = inv.reshape(-1)
        Abar, Wbar, Pa = self._reduce_many(keys)
        r = self.r
        big = np.zeros((len(keys), r + self.nw, r + self.nw))
        big[:, :r, :r] = Abar * float(dt)
        big[:, :r, r:] = Wbar * float(dt)
        ex = expm_many(big)[:, :r]  # (U, r, r + nw)
        Phi = ex[:, :, :r][inv]
        b = np.einsum("krc,kc->kr", ex[:, :, r:][inv], W)
        xi = np.empty((N + 1, r))
        xi[0] = self.xi1
        cur = self.xi1
        for k in range(N):  # the recursion in order: a record cut into blocks gives the same numbers
            cur = Phi[k] @ cur + b[k]
            xi[k + 1] = cur
        xi2 = np.einsum("kac,kc->ka", Pa[inv], np.hstack([xi[:-1], W]))
        self.xi1 = xi[-1].copy()
        return np.einsum("ij,kj->ki", self.V1, xi[:-1]) + np.einsum("ij,kj->ki", self.V2, xi2)
