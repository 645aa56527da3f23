"""Plant model: the affine LPV descriptor system (1)/(4), its θ box (3) and polytope (5)-(6).

A model file (YAML) gives E, C, H and the affine matrices M(θ) = M_0 + Σ_j θ_j M_j for
M ∈ {A, B, F, R}, plus the parameter names and bounds. The vertices and the multilinear weights
ρ(θ) are built here, in the paper's ρ ordering; no vertex matrix is ever typed by hand.

Vertex ordering (Section 4 of the paper): vertex i (1-based) takes, for parameter j (j = 1 the
most significant), bit b_j of (i - 1): b_j = 0 puts θ_j at its upper bound, b_j = 1 at its lower
bound, and ρ_i(θ) = Π_j w_j with w_j = (θ_j - lo_j)/(hi_j - lo_j) for b_j = 0 and
(hi_j - θ_j)/(hi_j - lo_j) for b_j = 1. For l = 2 this is exactly the paper's ρ_1..ρ_4.
"""
from __future__ import annotations

import ast
import hashlib
import json
import math
import operator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from ..errors import ModelError, quote
from ..files import file_sha256, load_yaml
from .limits import MAX_PARAMETERS, MAX_SIGNALS, MAX_STATES, size_refusal

MODEL_FORMAT = "apo_ros/model/1"

MAX_DIMENSION = max(MAX_STATES, MAX_SIGNALS)  # rows and columns of any matrix, checked before its entries


@dataclass(frozen=True)
class AffineMatrix:
    """M(θ) = terms[0] + Σ_j θ_j terms[j+1]; ``terms`` has shape (l+1, rows, cols)."""

    terms: np.ndarray

    @property
    def shape(self) -> tuple[int, int]:
        return self.terms.shape[1], self.terms.shape[2]

    def at(self, theta: np.ndarray) -> np.ndarray:
        """M(θ) for θ of shape (l,), or a stack for θ of shape (N, l)."""
        theta = np.asarray(theta, dtype=float)
        coeff = np.concatenate([np.ones(theta.shape[:-1] + (1,)), theta], axis=-1)
        return np.tensordot(coeff, self.terms, axes=(-1, 0))

    @property
    def is_constant(self) -> bool:
        return not np.any(self.terms[1:])


@dataclass(frozen=True)
class Parameter:
    name: str
    lo: float
    hi: float


@dataclass(frozen=True)
class Labels:
    states: tuple[str, ...]
    inputs: tuple[str, ...]
    outputs: tuple[str, ...]
    disturbances: tuple[str, ...]
    faults: tuple[str, ...] = ()  # the fault channels: one input label per column of F
    units: dict = field(default_factory=dict, compare=False, hash=False)  # label -> unit text (labels.units)


@dataclass(frozen=True)
class Polytope:
    """The h = 2^l vertices S_i = [A_i, B_i, F_i, R_i, C, H] of the θ box, in ρ order."""

    theta: np.ndarray  # (h, l) the vertex parameter values
    A: np.ndarray  # (h, n, n)
    B: np.ndarray  # (h, n, p)
    F: np.ndarray  # (h, n, p_f)
    R: np.ndarray  # (h, n, q)

    @property
    def h(self) -> int:
        return self.A.shape[0]


@dataclass(frozen=True)
class PlantModel:
    name: str
    E: np.ndarray
    C: np.ndarray
    H: np.ndarray
    A: AffineMatrix
    B: AffineMatrix
    F: AffineMatrix
    R: AffineMatrix
    parameters: tuple[Parameter, ...]
    labels: Labels
    source: str = ""
    sha256: str = ""
    description: str = ""
    nominal: dict = field(default_factory=dict, compare=False)  # input label -> typical amplitude (``nominal``)
    _cache: dict = field(default_factory=dict, compare=False, repr=False)

    # dimensions, named as in the paper
    @property
    def n(self) -> int:
        return self.E.shape[0]

    @property
    def m(self) -> int:
        return self.C.shape[0]

    @property
    def p(self) -> int:
        """Number of inputs (actuators), the columns of B."""
        return self.B.shape[1]

    @property
    def pf(self) -> int:
        """Number of fault channels p_f <= p, the columns of F (the paper's p when F = B)."""
        return self.F.shape[1]

    @property
    def fault_inputs(self) -> tuple[int, ...]:
        """For each fault channel, the index of the input it is named after."""
        return tuple(self.labels.inputs.index(lab) for lab in self.labels.faults)

    @property
    def q(self) -> int:
        return self.H.shape[1]

    @property
    def l(self) -> int:  # noqa: E743 - the paper's name
        return len(self.parameters)

    @property
    def h(self) -> int:
        return 2 ** self.l

    @property
    def theta_lo(self) -> np.ndarray:
        return np.array([p.lo for p in self.parameters], dtype=float)

    @property
    def theta_hi(self) -> np.ndarray:
        return np.array([p.hi for p in self.parameters], dtype=float)

    def vertex_bits(self) -> np.ndarray:
        """(h, l) array: bit 0 = parameter at its upper bound, 1 = at its lower bound."""
        l = self.l
        i = np.arange(self.h)[:, None]
        j = np.arange(l)[None, :]
        return (i >> (l - 1 - j)) & 1

    def polytope(self) -> Polytope:
        if "polytope" not in self._cache:
            bits = self.vertex_bits()
            theta = np.where(bits == 0, self.theta_hi, self.theta_lo).reshape(self.h, self.l)
            self._cache["polytope"] = Polytope(
                theta=theta,
                A=self.A.at(theta),
                B=self.B.at(theta),
                F=self.F.at(theta),
                R=self.R.at(theta),
            )
        return self._cache["polytope"]

    def rho(self, theta: np.ndarray) -> np.ndarray:
        """Polytopic coordinates ρ(θ) (5) for θ of shape (l,) or (N, l); θ is used as given."""
        theta = np.asarray(theta, dtype=float)
        lo, hi = self.theta_lo, self.theta_hi
        w_up = (theta - lo) / (hi - lo)  # weight of the upper bound, per parameter
        w = np.stack([w_up, 1.0 - w_up], axis=-1)  # (..., l, 2) indexed by bit
        bits = self.vertex_bits()  # (h, l)
        out = np.ones(theta.shape[:-1] + (self.h,))
        for j in range(self.l):
            out = out * w[..., j, bits[:, j]]
        return out

    def clip_theta(self, theta: np.ndarray) -> np.ndarray:
        return np.clip(theta, self.theta_lo, self.theta_hi)

    @property
    def digest(self) -> str:
        """sha256 of what the model *is* (matrices, θ box, labels), not of how its file is
        written: a reformatted or commented file keeps its digest, a changed number does not.
        Gains files record it, and everything that runs gains against a model compares it."""
        if "digest" not in self._cache:
            h = hashlib.sha256(b"apo_ros model digest 1\n")
            for name in ("E", "C", "H"):
                a = np.ascontiguousarray(getattr(self, name), dtype="<f8")
                h.update(f"{name}{a.shape}".encode() + a.tobytes())
            for name in ("A", "B", "F", "R"):
                a = np.ascontiguousarray(getattr(self, name).terms, dtype="<f8")
                h.update(f"{name}{a.shape}".encode() + a.tobytes())
            h.update(json.dumps([[q.name, q.lo, q.hi] for q in self.parameters]).encode())
            lab = self.labels
            h.update(json.dumps([lab.states, lab.inputs, lab.outputs, lab.disturbances, lab.faults]).encode())
            self._cache["digest"] = h.hexdigest()
        return self._cache["digest"]


# ----------------------------------------------------------------------------------------------
# loading

_BINOPS = {
    ast.Add: operator.add,
    ast.Sub: operator.sub,
    ast.Mult: operator.mul,
    ast.Div: operator.truediv,
    ast.Pow: operator.pow,
}
_UNOPS = {ast.UAdd: operator.pos, ast.USub: operator.neg}


def _evaluate(text: str, constants: Mapping[str, float], where: str) -> float:
    """Evaluate an arithmetic expression over numbers and named constants (no calls, no names
    beyond ``constants``)."""
    if len(text) > 500:
        raise ModelError("expression longer than 500 characters", where)
    try:
        tree = ast.parse(text.strip(), mode="eval")
    except (SyntaxError, ValueError):
        raise ModelError(f"cannot parse expression {quote(text)}", where) from None

    def ev(node: ast.AST) -> float:
        if isinstance(node, ast.Expression):
            return ev(node.body)
        if isinstance(node, ast.Constant) and type(node.value) in (int, float):
            return float(node.value)
        if isinstance(node, ast.Name):
            if node.id not in constants:
                raise ModelError(f"unknown constant {quote(node.id)} in {quote(text)}", where)
            return constants[node.id]
        if isinstance(node, ast.BinOp) and type(node.op) in _BINOPS:
            a, b = ev(node.left), ev(node.right)
            if isinstance(node.op, ast.Pow) and abs(b) > 64:
                raise ModelError(f"exponent too large in {quote(text)}", where)
            return _BINOPS[type(node.op)](a, b)
        if isinstance(node, ast.UnaryOp) and type(node.op) in _UNOPS:
            return _UNOPS[type(node.op)](ev(node.operand))
        raise ModelError(f"only numbers, constants and + - * / ** are allowed: {quote(text)}", where)

    try:
        value = ev(tree)
    except ZeroDivisionError:
        raise ModelError(f"division by zero in {quote(text)}", where) from None
    except (OverflowError, RecursionError):
        raise ModelError(f"expression overflows: {quote(text)}", where) from None
    if isinstance(value, complex):
        raise ModelError(f"expression is complex: {quote(text)}", where)
    return float(value)


def _scalar(value: Any, constants: Mapping[str, float], where: str) -> float:
    if isinstance(value, bool):
        raise ModelError(f"expected a number, got {quote(value)}", where)
    if isinstance(value, (int, float)):
        out = float(value)
    elif isinstance(value, str):
        out = _evaluate(value, constants, where)
    else:
        raise ModelError(f"expected a number or an expression, got {type(value).__name__}", where)
    if not math.isfinite(out):
        raise ModelError(f"value is not finite ({out})", where)
    return out


def _matrix(value: Any, shape: tuple[int | None, int | None], constants, where: str) -> np.ndarray:
    """A matrix given as a list of rows; ``0`` is the zero matrix (when the shape is known)."""
    rows_exp, cols_exp = shape
    if value is None:
        raise ModelError("missing", where)
    if isinstance(value, (int, float)) and not isinstance(value, bool) and value == 0:
        if rows_exp is None or cols_exp is None:
            raise ModelError("a zero matrix '0' needs a known shape here", where)
        return np.zeros((rows_exp, cols_exp))
    if not isinstance(value, list) or not all(isinstance(r, list) for r in value):
        raise ModelError("expected a matrix written as a list of rows, e.g. [[1.0, 0.0], [0.0, 1.0]]", where)
    nrows = len(value)
    ncols = len(value[0]) if nrows else 0
    if nrows > MAX_DIMENSION or ncols > MAX_DIMENSION:
        raise ModelError(f"{nrows}x{ncols} matrix, larger than {MAX_DIMENSION}x{MAX_DIMENSION} (at most "
                         f"{MAX_STATES} states and {MAX_SIGNALS} inputs, outputs, disturbances; docs/formats.md, "
                         "size limits)", where)
    for i, row in enumerate(value):
        if len(row) != ncols:
            raise ModelError(f"row {i} has {len(row)} entries, row 0 has {ncols}", where)
    if (rows_exp is not None and nrows != rows_exp) or (cols_exp is not None and ncols != cols_exp):
        want = f"{'?' if rows_exp is None else rows_exp}x{'?' if cols_exp is None else cols_exp}"
        raise ModelError(f"wrong shape {nrows}x{ncols}, expected {want}", where)
    out = np.empty((nrows, ncols))
    for i, row in enumerate(value):
        for j, v in enumerate(row):
            out[i, j] = _scalar(v, constants, f"{where}[{i}][{j}]")
    return out


def _affine(value: Any, shape, param_names: Sequence[str], constants, where: str) -> AffineMatrix:
    """An affine matrix: a plain matrix (constant) or a mapping {constant: M0, <param>: Mj}."""
    rows, cols = shape
    if isinstance(value, dict):
        unknown = [k for k in value if k != "constant" and k not in param_names]
        if unknown:
            raise ModelError(
                f"unknown term {quote(unknown[0])}; terms are 'constant' and the parameter names {list(param_names)}",
                where,
            )
        if "constant" not in value:
            raise ModelError("missing the 'constant' term", where)
        m0 = _matrix(value["constant"], (rows, cols), constants, f"{where}.constant")
        terms = [m0]
        for name in param_names:
            if name in value:
                terms.append(_matrix(value[name], m0.shape, constants, f"{where}.{name}"))
            else:
                terms.append(np.zeros_like(m0))
    else:
        m0 = _matrix(value, (rows, cols), constants, where)
        terms = [m0] + [np.zeros_like(m0) for _ in param_names]
    return AffineMatrix(np.stack(terms))


def _labels(raw: Any, key: str, count: int, prefix: str) -> tuple[str, ...]:
    if raw is None or key not in raw:
        return tuple(f"{prefix}{i + 1}" for i in range(count))
    vals = raw[key]
    if not isinstance(vals, list) or not all(isinstance(v, str) and v for v in vals):
        raise ModelError("expected a list of non-empty strings", f"labels.{key}")
    if len(vals) != count:
        raise ModelError(f"has {len(vals)} names, expected {count}", f"labels.{key}")
    if len(set(vals)) != len(vals):
        raise ModelError("names must be distinct", f"labels.{key}")
    return tuple(vals)


def _fault_labels(raw: Any, inputs: tuple[str, ...]) -> tuple[str, ...] | None:
    """labels.faults: the input each column of F is named after (None when not given)."""
    if raw is None or "faults" not in raw:
        return None
    vals = raw["faults"]
    if not isinstance(vals, list) or not vals or not all(isinstance(v, str) and v for v in vals):
        raise ModelError("expected a non-empty list of input labels, one per column of F", "labels.faults")
    unknown = [v for v in vals if v not in inputs]
    if unknown:
        raise ModelError(f"{quote(unknown[0])} is not an input; fault channels are named after inputs {list(inputs)}",
                         "labels.faults")
    if len(set(vals)) != len(vals):
        raise ModelError("names must be distinct", "labels.faults")
    return tuple(vals)


def model_from_dict(doc: Any, source: str = "<dict>", sha256: str = "") -> PlantModel:
    """A model from a parsed model document (the YAML of docs/formats.md as Python objects).

    Raises ModelError naming the field at fault (``.where``, e.g. "A.theta1[0][2]")."""
    if not isinstance(doc, dict):
        raise ModelError("a model file must be a YAML mapping", source)
    fmt = doc.get("format", MODEL_FORMAT)
    if fmt != MODEL_FORMAT:
        raise ModelError(f"unsupported format {quote(fmt)}, expected {MODEL_FORMAT!r}", "format")
    known = {"format", "name", "description", "constants", "parameters", "labels", "E", "C", "H", "A", "B", "F", "R",
             "nominal"}
    unknown = sorted(set(map(str, doc)) - known)
    if unknown:
        raise ModelError(f"unknown field (known fields: {sorted(known)})", quote(unknown[0]).strip("'"))

    # named constants, each a number or an expression over the ones before it
    constants: dict[str, float] = {}
    raw_constants = doc.get("constants") or {}
    if not isinstance(raw_constants, dict):
        raise ModelError("expected a mapping name: value", "constants")
    for key, val in raw_constants.items():
        if not isinstance(key, str) or not key.isidentifier():
            raise ModelError(f"constant name {quote(key)} is not an identifier", "constants")
        constants[key] = _scalar(val, constants, f"constants.{key}")

    # parameters θ and their box (3)
    raw_params = doc.get("parameters")
    if raw_params is None:
        raw_params = []
    if not isinstance(raw_params, list):
        raise ModelError("expected a list of {name, min, max}", "parameters")
    if len(raw_params) > MAX_PARAMETERS:
        raise ModelError(f"{len(raw_params)} parameters, at most {MAX_PARAMETERS} (2^l vertices; docs/formats.md, "
                         "size limits)", "parameters")
    params = []
    for j, rp in enumerate(raw_params):
        where = f"parameters[{j}]"
        if not isinstance(rp, dict) or not {"name", "min", "max"} <= set(rp):
            raise ModelError("expected a mapping with name, min and max", where)
        name = rp["name"]
        if not isinstance(name, str) or not name.isidentifier() or name == "constant":
            raise ModelError(f"parameter name {quote(name)} must be an identifier other than 'constant'", f"{where}.name")
        lo = _scalar(rp["min"], constants, f"{where}.min")
        hi = _scalar(rp["max"], constants, f"{where}.max")
        if not lo < hi:
            raise ModelError(f"min ({lo}) must be below max ({hi})", where)
        params.append(Parameter(name, lo, hi))
    names = [p.name for p in params]
    if len(set(names)) != len(names):
        raise ModelError("parameter names must be distinct", "parameters")

    E = _matrix(doc.get("E"), (None, None), constants, "E")
    n = E.shape[0]
    if E.shape != (n, n) or n == 0:
        raise ModelError(f"E must be square and non-empty, got {E.shape[0]}x{E.shape[1]}", "E")
    too_large = size_refusal(n, 2 ** len(params))
    if too_large:
        raise ModelError(f"model too large: {too_large} (docs/formats.md, size limits)", "E")
    C = _matrix(doc.get("C"), (None, n), constants, "C")
    m = C.shape[0]
    if m == 0:
        raise ModelError("C has no rows", "C")
    if doc.get("H") is None:
        H = np.zeros((m, 0))
    else:
        H = _matrix(doc["H"], (m, None), constants, "H")
    q = H.shape[1]
    A = _affine(doc.get("A"), (n, n), names, constants, "A")
    B = _affine(doc.get("B"), (n, None), names, constants, "B")
    p = B.shape[1]
    if p == 0:
        raise ModelError("B has no columns (no actuators)", "B")
    raw_labels = doc.get("labels")
    if raw_labels is not None and not isinstance(raw_labels, dict):
        raise ModelError("expected a mapping", "labels")
    inputs = _labels(raw_labels, "inputs", p, "u")
    faults = _fault_labels(raw_labels, inputs)
    if doc.get("F") is None:  # faults enter where their inputs do: F = the columns of B they name
        idx = [inputs.index(lab) for lab in faults] if faults is not None else list(range(p))
        F = AffineMatrix(B.terms[:, :, idx])
    else:
        F = _affine(doc["F"], (n, None), names, constants, "F")
        pf = F.shape[1]
        if faults is None and pf != p:
            raise ModelError(f"F has {pf} columns and B has {p}: name the fault channels with labels.faults "
                             f"(one input label per column of F, e.g. faults: {list(inputs[:pf])})", "F")
        if faults is not None and len(faults) != pf:
            raise ModelError(f"has {len(faults)} names, F has {pf} columns", "labels.faults")
        if pf == 0:
            raise ModelError("F has no columns (no fault channel)", "F")
    if faults is None:
        faults = inputs
    if doc.get("R") is None:
        if q:
            raise ModelError(f"missing (H has {q} disturbance columns, R must be {n}x{q})", "R")
        R = AffineMatrix(np.zeros((len(params) + 1, n, 0)))
    else:
        R = _affine(doc["R"], (n, q), names, constants, "R")

    if raw_labels is not None:
        extra = sorted(set(map(str, raw_labels)) - {"states", "inputs", "outputs", "disturbances", "faults", "units"})
        if extra:
            raise ModelError("unknown field (labels are states, inputs, outputs, disturbances, faults, units)",
                             f"labels.{extra[0]}")
    labels = Labels(
        states=_labels(raw_labels, "states", n, "x"),
        inputs=inputs,
        outputs=_labels(raw_labels, "outputs", m, "y"),
        disturbances=_labels(raw_labels, "disturbances", q, "d"),
        faults=tuple(faults),
    )
    named = set(labels.states) | set(labels.inputs) | set(labels.outputs) | set(labels.disturbances)
    units = (raw_labels or {}).get("units") or {}
    if not isinstance(units, dict) or not all(isinstance(k, str) and isinstance(v, str) and len(v) <= 32
                                              for k, v in units.items()):
        raise ModelError("expected a mapping label: unit text (at most 32 characters), e.g. {i: A, w_m: rad/s}",
                         "labels.units")
    unknown = sorted(set(units) - named)
    if unknown:
        raise ModelError(f"{quote(unknown[0])} is not a state, input, output or disturbance label", "labels.units")
    labels = Labels(labels.states, labels.inputs, labels.outputs, labels.disturbances, labels.faults, dict(units))
    nominal = doc.get("nominal") or {}
    if not isinstance(nominal, dict):
        raise ModelError("expected a mapping input label: typical amplitude, e.g. {delta: 0.05}", "nominal")
    for k, v in nominal.items():
        if k not in labels.inputs:
            raise ModelError(f"{quote(k)} is not an input label {list(labels.inputs)}", "nominal")
        val = _scalar(v, constants, f"nominal.{k}")
        if not val > 0:
            raise ModelError(f"must be positive, got {val}", f"nominal.{k}")
        nominal[k] = val
    name = doc.get("name", Path(source).stem)
    if not isinstance(name, str):
        raise ModelError("expected a string", "name")
    description = doc.get("description", "")
    if not isinstance(description, str):
        raise ModelError("expected a string", "description")
    return PlantModel(
        name=name, E=E, C=C, H=H, A=A, B=B, F=F, R=R, parameters=tuple(params), labels=labels,
        source=source, sha256=sha256, description=description, nominal=dict(nominal),
    )


def load_model(path: str | Path) -> PlantModel:
    """Load a plant model file (YAML, format ``apo_ros/model/1``, docs/formats.md).

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    PlantModel
        E (n, n), C (m, n), H (m, q) and the affine A(θ), B(θ), F(θ), R(θ); ``.polytope()``
        the 2^l vertices in the paper's ρ order, ``.rho(θ)`` their weights; dims n, m, p
        (inputs), p_f (fault channels), q, l, h; labels; ``.digest`` of its content.

    Raises
    ------
    ModelError
        Naming the file and the field at fault.
    """
    doc = load_yaml(path, ModelError)
    try:
        return model_from_dict(doc, source=str(path), sha256=file_sha256(path))
    except ModelError as exc:
        raise ModelError(exc.message, f"{path}: {exc.where}" if exc.where else str(path)) from None
