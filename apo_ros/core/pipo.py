"""PI polytopic observer (PIPO) baseline, designed with its own LMI.

Same structure as the APO (T1, T2, S and the decoupling (15)-(20)), but the fault estimate is a
pure integral of the residual:  d f_hat/dt = Σ ρ_i KI_i r. With K_i = K0_i + K~_i V^T
(K0_i = -T1 R_i H^+ decouples d, V a basis of null(H^T)) the error ε = (e, e_f) obeys, for a
constant fault,
    ε' = (Ā_i + K̄_i C̄) ε,   Ā_i = [[T1 A_i + K0_i C, F_i], [0, 0]],   C̄ = [V^T C, 0],
    K̄_i = [K~_i; -KI~_i]  (KI_i S C = KI~_i V^T C).
The design is the decay-rate LMI  He(P Ā_i + Y_i C̄) + 2 α P <= -margin I,  P >= I,
K̄_i = P^-1 Y_i, minimising trace(P) + w_reg Σ ||Y_i||². The decay rate α is the PIPO's speed knob
(NOTES: with enough bandwidth a PI observer also tracks a time-varying fault).
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

from ._lazy import cvxpy as cp  # imported on first use: a bad model is refused without it (~2-3 s)
import numpy as np
import scipy.linalg as sla

from .checks import run_checks
from .decoupling import RANK_RTOL, compute_decoupling
from .design import DesignResult, Verification, _solve, base_gains, decoupling_residuals, verify_at_rate, EQ_RTOL
from .observer_gains import error_dynamics
from .tuning import analyse
from ..errors import DesignError, ParameterError
from .model import PlantModel


@dataclass(frozen=True)
class PipoOptions:
    decay_rate: float = 20.0  # α [1/s]
    margin: float = 1e-3
    w_reg: float = 1e-4
    t1_method: str = "fault-preserving"
    solver: str = "CLARABEL"
    rate: float = 1000.0  # [Hz] the sample rate the observer runs at: verified there, figures stated there
    discretization: str = "vertex"  # the scheme it runs ("vertex" or "exact")

    def validate(self) -> None:
        if not (np.isfinite(self.decay_rate) and self.decay_rate >= 0):
            raise ParameterError(f"must be >= 0, got {self.decay_rate}", "option decay_rate")
        for name in ("margin",):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ParameterError(f"must be a positive number, got {v}", f"option {name}")
        if not (np.isfinite(self.rate) and self.rate > 0):
            raise ParameterError(f"must be a positive number, got {self.rate}", "option rate")
        if self.discretization not in ("vertex", "exact"):
            raise ParameterError(f"must be 'vertex' or 'exact', got {self.discretization!r}", "option discretization")
        if self.solver.upper() not in cp.installed_solvers():
            raise ParameterError(f"solver {self.solver!r} not installed", "option solver")


def design_pipo(model: PlantModel, options: PipoOptions = PipoOptions()) -> DesignResult:
    """Design the PI polytopic observer baseline (decay-rate LMI, see the module docstring).

    Returns a DesignResult like ``design_apo`` (``.gains.KI`` (h, p_f, m) instead of U, Γ, σ);
    raises AssumptionError or DesignError."""
    options.validate()
    user = model
    udec = compute_decoupling(model, options.t1_method)
    rep = run_checks(model, udec)
    rep.raise_if_failed()
    sc, dec = udec.scaling, udec.balanced  # the LMI is stated in balanced units (core.scaling)
    model = sc.model(user)
    poly = model.polytope()
    n, m, p, h = model.n, model.m, model.pf, model.h  # p: fault channels here
    C, H, T1 = model.C, model.H, dec.T1
    Hp = np.linalg.pinv(H) if model.q else np.zeros((0, m))
    V = sla.null_space(H.T, rcond=RANK_RTOL) if model.q else np.eye(m)
    K0 = np.array([-T1 @ poly.R[i] @ Hp if model.q else np.zeros((n, m)) for i in range(h)])
    Cb = np.hstack([V.T @ C, np.zeros((V.shape[1], p))])
    Pv = cp.Variable((n + p, n + p), symmetric=True)
    Y = [cp.Variable((n + p, V.shape[1])) for _ in range(h)]
    cons = [Pv >> np.eye(n + p)]
    for i in range(h):
        Ab = np.block([[T1 @ poly.A[i] + K0[i] @ C, T1 @ poly.F[i]], [np.zeros((p, n + p))]])  # fault directions T1 F
        X = Pv @ Ab + Y[i] @ Cb
        cons.append(X + X.T + 2 * options.decay_rate * Pv << -options.margin * np.eye(n + p))
    prob = cp.Problem(cp.Minimize(cp.trace(Pv) + options.w_reg * sum(cp.sum_squares(y) for y in Y)), cons)
    status, seconds = _solve(prob, options.solver)
    if status not in ("optimal", "optimal_inaccurate") or Pv.value is None:
        raise DesignError(f"PIPO decay-rate LMI is {status} for decay_rate={options.decay_rate}", "PIPO LMI")
    P = (Pv.value + Pv.value.T) / 2
    Kbar = np.array([np.linalg.solve(P, Y[i].value) for i in range(h)])  # (h, n+p, m-rank H)
    Sp = np.linalg.pinv(dec.S)
    K = K0 + Kbar[:, :n, :] @ V.T
    KI = -Kbar[:, n:, :] @ V.T @ Sp
    gb = base_gains(model, dec, K, "pipo")
    gb.KI = KI
    g = sc.gains_to_user(gb, user)
    ver = verify_pipo(model, gb, P, Y=[y.value for y in Y], options=options, user=(user, g))
    report = analyse(g, options.rate, "pipo")
    verify_at_rate(user, g, options.rate, options.discretization, options.solver, ver, report, gb)
    g.record = dict(P=sc.error_form_to_user(P), margins=dict(
        lmi_max_eig=max(float(np.max(np.linalg.eigvalsh(_lmi(model, gb, P, i, options)))) for i in range(h)),
        error_max_real_eig=max(float(np.max(np.linalg.eigvals(error_dynamics(g, i)).real)) for i in range(h)),
    ))
    solver = dict(name=options.solver.upper(), status=status, seconds=seconds, cvxpy=cp.__version__, solves=1)
    return DesignResult(gains=g, checks=rep, verification=ver, solver=solver, options=asdict(options), decoupling=udec,
                        tuning=report)


def _lmi(model, g, P, i, o: PipoOptions) -> np.ndarray:
    Ae = error_dynamics(g, i)
    X = P @ Ae
    return X + X.T + 2 * o.decay_rate * P


def verify_pipo(model: PlantModel, g, P, Y, options: PipoOptions, user: tuple | None = None) -> Verification:
    """The decay LMI and P > 0 for (model, g, P) as stated (balanced units); the error dynamics
    and (15)-(20) for ``user`` = (model, gains) in the user's units when given."""
    ver = Verification()
    pmin = float(np.min(np.linalg.eigvalsh(P)))
    ver.add("P positive definite", pmin > 0, f"min eig(P) = {pmin:.4g}")
    um, ug = user or (model, g)
    for i in range(g.h):
        lam = float(np.max(np.linalg.eigvalsh(_lmi(model, g, P, i, options))))
        ver.add(f"decay LMI vertex {i + 1}", lam < 0, f"max eig = {lam:.4g}")
        ev = float(np.max(np.linalg.eigvals(error_dynamics(ug, i)).real))
        ver.add(f"error dynamics {i + 1} Hurwitz", ev < 0, f"max Re eig = {ev:+.4g}")
    for name, val in decoupling_residuals(um, ug).items():
        ver.add(f"decoupling {name}", val <= EQ_RTOL, f"relative residual {val:.2e} (tol {EQ_RTOL:.0e})")
    return ver
