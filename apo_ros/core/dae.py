"""The index-1 descriptor system split into its differential and algebraic parts (no ROS).

With E = U diag(Σ1, 0) Vᵀ (SVD) and x = V1 ξ1 + V2 ξ2, the rows U2ᵀ of E ẋ = A x + W w are
algebraic: 0 = A21 ξ1 + A22 ξ2 + W2 w, so ξ2 = -A22⁻¹ (A21 ξ1 + W2 w) when the pencil is
index 1 (A22 nonsingular), and Σ1 ξ1' = (A11 - A12 A22⁻¹ A21) ξ1 + (W1 - A12 A22⁻¹ W2) w.
One place for this split: the plant simulation (sim.plant), the observer's between-samples
output model (design.intersample_model) and the sampled plant the discrete analysis uses
(``sampled``) all start from ``split_e``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._lazy import scipy_linalg as sla
from .decoupling import RANK_RTOL
from .model import PlantModel


@dataclass(frozen=True)
class ESplit:
    """E = U1 diag(s1) V1ᵀ: r = rank E, U1 (n, r), U2 (n, n - r), V1 (n, r), V2 (n, n - r)."""

    r: int
    U1: np.ndarray
    U2: np.ndarray
    V1: np.ndarray
    V2: np.ndarray
    s1: np.ndarray


def split_e(E: np.ndarray) -> ESplit:
    U, s, Vt = np.linalg.svd(E)
    r = int(np.sum(s > RANK_RTOL * max(1.0, s[0])))
    return ESplit(r, U[:, :r], U[:, r:], Vt[:r].T, Vt[r:].T, s[:r])


def reduced(sp: ESplit, A: np.ndarray, W: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(Ā (r, r), W̄ (r, nw), Pa (n - r, r + nw)) of one frozen θ: ξ1' = Ā ξ1 + W̄ w and
    ξ2 = Pa [ξ1; w]. Raises numpy's LinAlgError when A22 is singular (not index 1)."""
    r = sp.r
    A11, A12 = sp.U1.T @ A @ sp.V1, sp.U1.T @ A @ sp.V2
    A21, A22 = sp.U2.T @ A @ sp.V1, sp.U2.T @ A @ sp.V2
    W1, W2 = sp.U1.T @ W, sp.U2.T @ W
    if A22.size:
        Pa = -np.linalg.solve(A22, np.hstack([A21, W2]))
        Abar, Wbar = A11 + A12 @ Pa[:, :r], W1 + A12 @ Pa[:, r:]
    else:
        Pa = np.zeros((0, r + W.shape[1]))
        Abar, Wbar = A11, W1
    return Abar / sp.s1[:, None], Wbar / sp.s1[:, None], Pa


def sampled(sp: ESplit, A: np.ndarray, W: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The plant sampled with w held over each interval of ``dt`` seconds (zero-order hold, as
    the plant simulation steps it): ξ1_{k+1} = Φ ξ1_k + Γ w_k and the consistent state at the
    sample x_k = Cx ξ1_k + Dx w_k -> (Φ, Γ, Cx (n, r), Dx (n, nw))."""
    Abar, Wbar, Pa = reduced(sp, A, W)
    r, nw = sp.r, W.shape[1]
    big = np.zeros((r + nw, r + nw))
    big[:r, :r] = Abar * dt
    big[:r, r:] = Wbar * dt
    ex = sla.expm(big)[:r]
    Cx = sp.V1 + sp.V2 @ Pa[:, :r]
    Dx = sp.V2 @ Pa[:, r:]
    return ex[:, :r], ex[:, r:], Cx, Dx


def intersample_model(model: PlantModel, T1: np.ndarray) -> dict:
    """Pieces of C Π(θ), the output motion between samples when u, d, f and θ are held:
    with E = U diag(Σ1, 0) V^T, x = V1 ξ1 + V2 ξ2, the algebraic part ξ2 = -A22^-1 A21 ξ1 and
    z = T1 E x = T1 U1 Σ1 ξ1, so Δy = C Δx = (C V1 - C V2 A22^-1 A21) (T1 U1 Σ1)^+ Δz."""
    sp = split_e(model.E)
    U2, V1, V2 = sp.U2, sp.V1, sp.V2
    Zp = np.linalg.pinv(T1 @ sp.U1 * sp.s1)
    A = model.polytope().A
    return dict(
        Zp=Zp,
        CV1=model.C @ V1,
        CV2=model.C @ V2,
        A21=np.einsum("ij,hjk,kl->hil", U2.T, A, V1),
        A22=np.einsum("ij,hjk,kl->hil", U2.T, A, V2),
    )
