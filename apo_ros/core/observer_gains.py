"""The observer's gains as the run time sees them, and what they imply about the fault estimate
(error dynamics, frequency response, bandwidth). Plain numpy: loading gains never imports the
LMI solver."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class ObserverGains:
    """Everything the observer (9)+(50) or the PIPO needs at run time, per vertex in ρ order."""

    kind: str  # "apo" or "pipo"
    T1: np.ndarray
    T2: np.ndarray
    S: np.ndarray
    C: np.ndarray
    K: np.ndarray  # (h, n, m)   K_i of (25)-(26)
    N: np.ndarray  # (h, n, n)   N_i = T1 A_i + K_i C            (25)
    L: np.ndarray  # (h, n, m)   L_i = N_i T2 - K_i              (26)
    G: np.ndarray  # (h, n, p)   G_i = T1 B_i                    (16)
    F: np.ndarray  # (h, n, p_f) fault directions (the columns of B of the fault channels, or F)
    theta_lo: np.ndarray
    theta_hi: np.ndarray
    # APO fault law (50): f_hat = Γ Σ ρ_i U_i (r + σ ∫ r), with σ per fault channel:
    # f_hat = Γ U r + Γ diag(σ) U ∫ r (the paper's scalar σ when all entries are equal)
    U: np.ndarray | None = None  # (h, p_f, m)
    Gamma: np.ndarray | None = None  # (p_f, p_f)
    sigma: np.ndarray | None = None  # (p_f,)
    # PIPO fault law: d f_hat/dt = Σ ρ_i KI_i r
    KI: np.ndarray | None = None  # (h, p_f, m)
    # intra-sample output model (exact ZOH discretisation): between samples
    # y(s) - y_k = C Π(θ) (z(s) - z_k), C Π(θ) = (CV1 - CV2 A22(θ)^-1 A21(θ)) Zp
    Zp: np.ndarray | None = None  # (r, n)
    CV1: np.ndarray | None = None  # (m, r)
    CV2: np.ndarray | None = None  # (m, n - r)
    A21: np.ndarray | None = None  # (h, n - r, r)
    A22: np.ndarray | None = None  # (h, n - r, n - r)
    labels: dict = field(default_factory=dict)
    record: dict = field(default_factory=dict)  # design record: Q, margins, options, provenance

    @property
    def h(self) -> int:
        return self.N.shape[0]

    @property
    def n(self) -> int:
        return self.N.shape[1]

    @property
    def m(self) -> int:
        return self.C.shape[0]

    @property
    def p(self) -> int:
        """Number of inputs u."""
        return self.G.shape[2]

    @property
    def pf(self) -> int:
        """Number of fault channels (entries of f_hat)."""
        return self.F.shape[2]



def error_dynamics(g: ObserverGains, i: int) -> np.ndarray:
    """Matrix of the (e, e_f) error dynamics at vertex i (f_dot = 0):
    APO:  e' = N e + F e_f,  e_f' = -Γ U S C e' - Γ diag(σ) U S C e       (21), (40)
    PIPO: e' = N e + F e_f,  e_f' = -KI S C e"""
    N, F, SC = g.N[i], g.F[i], g.S @ g.C
    p = g.pf
    if g.kind == "apo":
        GU = g.Gamma @ g.U[i] @ SC
        GSU = g.Gamma @ (np.asarray(g.sigma)[:, None] * g.U[i]) @ SC
        low = np.hstack([-GU @ N - GSU, -GU @ F])
    else:
        low = np.hstack([-g.KI[i] @ SC, np.zeros((p, p))])
    return np.vstack([np.hstack([N, F]), low])


def fault_response(g: ObserverGains, i: int, omega: float) -> np.ndarray:
    """Frequency response f_hat/f (per fault channel, diagonal) at ω rad/s, frozen vertex i."""
    Ae = error_dynamics(g, i)
    n, p = g.n, g.pf
    s = 1j * omega
    Bf = np.vstack([np.zeros((n, p)), np.eye(p)])
    Ef = np.linalg.solve(s * np.eye(n + p) - Ae, Bf * s)[n:]  # e_f / f
    return np.diag(np.eye(p) - Ef)


def bandwidth(g: ObserverGains, i: int) -> np.ndarray:
    """-3 dB frequency (rad/s) of f_hat/f per actuator at vertex i (log search)."""
    w = np.logspace(-3, 5, 400)
    mags = np.array([np.abs(fault_response(g, i, wi)) for wi in w])
    out = []
    for j in range(g.pf):
        below = np.where(mags[:, j] < 1 / np.sqrt(2))[0]
        out.append(float(w[below[0]]) if below.size else np.inf)
    return np.array(out)
