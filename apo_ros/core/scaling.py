"""Balanced units: the model in the diagonal scaling that makes its entries as close to 1 as can
be, so that no verdict depends on the units the user wrote it in (no ROS).

A change of units is a diagonal scaling of the states, inputs, disturbances and outputs, and a
user may write any equation row multiplied by a constant. With x = Dx x̃, u = Du ũ, d = Dd d̃,
y = Dy ỹ and the equations multiplied by De:

    Ẽ = De E Dx,  Ã = De A Dx,  B̃ = De B Du,  F̃ = De F Df,  R̃ = De R Dd,
    C̃ = Dy⁻¹ C Dx,  H̃ = Dy⁻¹ H Dd    (Df: the scale of each fault channel's input).

``balance`` chooses the logarithms of those factors by least squares on the logarithms of the
nonzero entries (every entry's row factor plus column factor should cancel its magnitude; for
θ-dependent entries the largest magnitude over the vertices). The solution is unique up to a
shift that leaves every entry unchanged, so two models that differ only in units (or in the
scaling of their equations) balance to the same matrices, to rounding: the checks, T1, T2, S
and the LMIs are computed there, and the gains are mapped back to the user's units exactly
(``to_user``). The design's rank and zero tolerances are relative in those units.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from .dae import intersample_model
from .model import AffineMatrix, PlantModel
from .observer_gains import ObserverGains

__all__ = ["Scaling", "balance"]


@dataclass(frozen=True)
class Scaling:
    """The balancing factors (vectors of the diagonals): de (n,) equations, dx (n,) states,
    du (p,) inputs, dd (q,) disturbances, dy (m,) outputs, df (p_f,) fault channels (their
    inputs' du)."""

    de: np.ndarray
    dx: np.ndarray
    du: np.ndarray
    dd: np.ndarray
    dy: np.ndarray
    df: np.ndarray

    def model(self, model: PlantModel) -> PlantModel:
        """The model in balanced units (same labels, θ box and name)."""
        de, dx, du, dd, dy, df = self.de, self.dx, self.du, self.dd, self.dy, self.df

        def aff(M: AffineMatrix, right: np.ndarray) -> AffineMatrix:
            return AffineMatrix(de[None, :, None] * M.terms * right[None, None, :])

        return dataclasses.replace(
            model, E=de[:, None] * model.E * dx[None, :], C=model.C * dx[None, :] / dy[:, None],
            H=model.H * dd[None, :] / dy[:, None], A=aff(model.A, dx), B=aff(model.B, du), F=aff(model.F, df),
            R=aff(model.R, dd), _cache={})

    def gains_to_user(self, g: ObserverGains, user: PlantModel) -> ObserverGains:
        """Gains designed on the balanced model, in the user's units: the same observer (z =
        Dx z̃, r = Dy r̃, f̂ = Df f̃̂). The between-samples output model is rebuilt from the
        user's model and T1."""
        return _transform(g, self.dx, self.de, self.du, self.dy, self.df, user)

    def gains_to_balanced(self, g: ObserverGains, balanced: PlantModel) -> ObserverGains:
        """The inverse of ``gains_to_user``."""
        return _transform(g, 1 / self.dx, 1 / self.de, 1 / self.du, 1 / self.dy, 1 / self.df, balanced)

    def q_to_user(self, Q: np.ndarray) -> np.ndarray:
        """A quadratic form in the balanced state error e~ (e = Dx e~) in the user's: Dx⁻¹ Q Dx⁻¹."""
        return Q / self.dx[:, None] / self.dx[None, :]

    def error_form_to_user(self, P: np.ndarray) -> np.ndarray:
        """A quadratic form in (e~, e~_f) (the PIPO's P) in the user's (e, e_f)."""
        d = np.concatenate([self.dx, self.df])
        return P / d[:, None] / d[None, :]

    @property
    def spread(self) -> float:
        """The largest ratio between two factors of the states (1: the units were balanced already)."""
        return float(self.dx.max() / self.dx.min())


def _transform(g: ObserverGains, dx, de, du, dy, df, model: PlantModel) -> ObserverGains:
    """g's observer in the coordinates x' = dx x (states), u' = du u, y' = dy y, f' = df f with
    the equations multiplied by 1/de (``Scaling`` maps balanced -> user with its own factors)."""
    def both(M, left, right):  # diag(left) M diag(right) (per vertex for an (h, r, c) stack)
        if M is None:
            return None
        return np.asarray(M, dtype=float) * left[:, None] * right[None, :]

    T1 = both(g.T1, dx, de)
    out = dataclasses.replace(
        g, T1=T1, T2=both(g.T2, dx, 1 / dy), S=both(g.S, dy, 1 / dy), C=both(g.C, dy, 1 / dx),
        K=both(g.K, dx, 1 / dy), N=both(g.N, dx, 1 / dx), L=both(g.L, dx, 1 / dy), G=both(g.G, dx, 1 / du),
        F=both(g.F, dx, 1 / df), U=both(g.U, 1 / df, 1 / dy), Gamma=both(g.Gamma, df, df),
        KI=both(g.KI, df, 1 / dy), labels=dict(g.labels), record=dict(g.record),
        **intersample_model(model, T1))
    return out


def _log_magnitudes(M: np.ndarray) -> np.ndarray:
    """log |M_ij| (nan where zero) of a matrix or of the largest magnitude over a vertex stack."""
    a = np.abs(M).max(axis=0) if M.ndim == 3 else np.abs(M)
    with np.errstate(divide="ignore"):
        return np.where(a > 0, np.log(np.where(a > 0, a, 1.0)), np.nan)


def balance(model: PlantModel) -> tuple[PlantModel, Scaling]:
    """The model in balanced units and the factors (module docstring)."""
    n, p, q, m = model.n, model.p, model.q, model.m
    poly = model.polytope()
    # unknowns: log de (n), log dx (n), log du (p), log dd (q), log dy (m)
    oe, ox, ou, od, oy = 0, n, 2 * n, 2 * n + p, 2 * n + p + q
    size = oy + m
    fin = np.array(model.fault_inputs, dtype=int)
    rows, rhs = [], []

    def add(M, row_off, col_off, row_sign=1.0, col_sign=1.0, cols=None):
        L = _log_magnitudes(M)
        for i, j in zip(*np.nonzero(np.isfinite(L))):
            r = np.zeros(size)
            r[row_off + i] += row_sign
            r[col_off + (cols[j] if cols is not None else j)] += col_sign
            rows.append(r)
            rhs.append(-L[i, j])

    add(model.E, oe, ox)
    add(poly.A, oe, ox)
    add(poly.B, oe, ou)
    add(poly.F, oe, ou, cols=fin)
    if q:
        add(poly.R, oe, od)
        add(model.H, oy, od, row_sign=-1.0)
    add(model.C, oy, ox, row_sign=-1.0)
    if rows:
        s = np.linalg.lstsq(np.array(rows), np.array(rhs), rcond=None)[0]
    else:
        s = np.zeros(size)
    s = np.clip(s, -300.0, 300.0)
    ex = np.exp(s)
    du = ex[ou:ou + p]
    sc = Scaling(de=ex[oe:oe + n], dx=ex[ox:ox + n], du=du, dd=ex[od:od + q], dy=ex[oy:oy + m], df=du[fin])
    return sc.model(model), sc
