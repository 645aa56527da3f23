"""T1, T2 and S: the structural matrices of the observer, eq. (27)-(29).

[T1 T2] [[E, 0], [C, H]] = [I_n, 0]   (27)  gives T1 E + T2 C = I (17) and T2 H = 0 (19).
(27) does not fix T1: its solutions are [T1 T2] = [I 0] M^+ + Y (I - M M^+). The paper's (28)
takes Y = 0, which in its own example gives T1 F = 0 — an observer blind to the faults (NOTES,
erratum 2). We choose Y so that T1 F_i = F_i where that is possible (then M_i = (T1 - I) F_i = 0
in (21)/(23)); otherwise the least-squares nearest T1 F_i to F_i, and the caller reports the bias.
S = Π1 (I - H H^+)  (29) annihilates H (20).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import AssumptionError
from .model import PlantModel

RANK_RTOL = 1e-9


def rank(a: np.ndarray, rtol: float = RANK_RTOL) -> int:
    if a.size == 0:
        return 0
    s = np.linalg.svd(a, compute_uv=False)
    return int(np.sum(s > rtol * max(1.0, s[0])))


def sigma_min(a: np.ndarray) -> float:
    """Smallest of the min(rows, cols) singular values (0.0 for an empty matrix)."""
    if a.size == 0:
        return 0.0
    return float(np.linalg.svd(a, compute_uv=False)[-1])


@dataclass(frozen=True)
class Decoupling:
    T1: np.ndarray  # (n, n)
    T2: np.ndarray  # (n, m)
    S: np.ndarray  # (m, m)
    t1_method: str  # "fault-preserving" or "pinv"
    t1f_residual: float  # max_i ||T1 F_i - F_i||_2 / ||F_i||_2
    a5_residual: float  # ||[T1 T2] M - [I 0]||_2


def augmented_matrix(model: PlantModel) -> np.ndarray:
    """M = [[E, 0], [C, H]] of (27)."""
    n, q = model.n, model.q
    return np.block([[model.E, np.zeros((n, q))], [model.C, model.H]])


def compute_decoupling(model: PlantModel, t1_method: str = "fault-preserving", Pi1: np.ndarray | None = None) -> Decoupling:
    """T1, T2 from (27) and S from (29). Raises AssumptionError when (27) has no solution (A5)."""
    n, m, q = model.n, model.m, model.q
    M = augmented_matrix(model)
    Mp = np.linalg.pinv(M)
    target = np.hstack([np.eye(n), np.zeros((n, q))])
    X0 = target @ Mp  # (28)
    a5 = float(np.linalg.norm(X0 @ M - target, 2))
    if a5 > 1e-8:
        raise AssumptionError(
            f"(27) has no solution: ||[T1 T2] M - [I 0]|| = {a5:.3g} (rank M = {rank(M)}, need n + rank H = {n + rank(model.H)})",
            "A5",
        )
    X = X0
    if t1_method == "fault-preserving":
        poly = model.polytope()
        F_all = np.hstack(list(poly.F))  # (n, h p)
        G = np.vstack([F_all, np.zeros((m, F_all.shape[1]))])
        Nperp = np.eye(n + m) - M @ Mp
        Y = (F_all - X0 @ G) @ np.linalg.pinv(Nperp @ G, rcond=1e-10)
        X = X0 + Y @ Nperp
    elif t1_method != "pinv":
        raise ValueError(f"t1_method must be 'fault-preserving' or 'pinv', not {t1_method!r}")
    T1, T2 = X[:, :n], X[:, n:]
    poly = model.polytope()
    t1f = max(
        float(np.linalg.norm(T1 @ F - F, 2) / max(np.linalg.norm(F, 2), 1e-300)) for F in poly.F
    )
    if Pi1 is None:
        Pi1 = np.eye(m)
    Hp = np.linalg.pinv(model.H) if q else np.zeros((0, m))
    S = Pi1 @ (np.eye(m) - model.H @ Hp)  # (29)
    return Decoupling(T1=T1, T2=T2, S=S, t1_method=t1_method, t1f_residual=t1f, a5_residual=a5)
