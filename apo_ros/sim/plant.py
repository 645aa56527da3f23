"""Exact simulation of the index-1 LPV descriptor plant (1)/(54) with held inputs (no ROS).

With E = U diag(Σ1, 0) V^T and x = V1 ξ1 + V2 ξ2, the algebraic part is eliminated exactly:
    0 = A21 ξ1 + A22 ξ2 + W2 w   ⇒   ξ2 = -A22^-1 (A21 ξ1 + W2 w)
    Σ1 ξ1' = (A11 - A12 A22^-1 A21) ξ1 + (W1 - A12 A22^-1 W2) w,     w = [u; f; d],
and the differential part is advanced by the exact matrix exponential for u, f, d and θ held
over the sample period (zero-order hold, as a DAC holds an actuator command). A22(θ) must be
nonsingular (index 1), which the model checks verify at the vertices and which is re-checked
here at every θ used.
"""
from __future__ import annotations

import numpy as np
import scipy.linalg as sla

from ..core.decoupling import RANK_RTOL
from ..errors import ModelError
from ..core.model import PlantModel


class DescriptorPlant:
    def __init__(self, model: PlantModel, x0: np.ndarray | None = None):
        self.model = model
        U, s, Vt = np.linalg.svd(model.E)
        r = int(np.sum(s > RANK_RTOL * max(1.0, s[0])))
        self.r = r
        self.U1, self.U2 = U[:, :r], U[:, r:]
        self.V1, self.V2 = Vt[:r].T, Vt[r:].T
        self.inv_s1 = 1.0 / s[:r]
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
