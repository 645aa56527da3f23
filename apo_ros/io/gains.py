"""Gains file: a ROS 2 parameters YAML for the observer node (``/**: ros__parameters:``).

Every matrix is written as ``{shape: [..] (integers), data: [..] (floats, row-major)}``; every
float is written with a decimal point (``0.0``, ``1.0e-05``) because rclpy never turns a YAML
integer into a double. The same validation serves the YAML file (design, simulate, offline)
and the node's parameters (``gains_from_flat`` takes the dotted parameter names), so an error
always names the parameter. A file is written atomically: a failed design never replaces a good
file.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from ..core.observer_gains import ObserverGains
from ..errors import GainsError, quote
from ..core.evaluator import DetectionSettings
from ..files import atomic_write_text, load_yaml, load_yaml_text

GAINS_FORMAT = "apo_ros/gains/2"
READ_FORMATS = ("apo_ros/gains/1", GAINS_FORMAT)  # 1: before fault channels (p_f = p) and the model digest


@dataclass(frozen=True)
class RuntimeSettings:
    discretization: str = "vertex"  # or "exact"
    reset_after: float = 1.0  # s: a longer gap between samples restarts the observer
    verified_rate: float = 0.0  # [Hz] the sample rate design verified the discrete observer at (0: not recorded)
    min_rate: float = 0.0  # [Hz] the lowest rate it is certified stable from (0: not recorded)


@dataclass(frozen=True)
class ModelIdentity:
    """What a gains file says about the model it was designed for (``model.*`` parameters)."""

    name: str = ""
    digest: str = ""  # PlantModel.digest: sha256 of the model's content ('' in a format-1 file)


@dataclass
class GainsFile:
    gains: ObserverGains
    detection: DetectionSettings | None
    runtime: RuntimeSettings
    provenance: dict
    model: ModelIdentity = ModelIdentity()


# ----------------------------------------------------------------------------------------------
# writing


def _float(x: float) -> str:
    x = float(x)
    if not math.isfinite(x):
        raise GainsError(f"non-finite value {x}", "write")
    s = repr(x)
    if "e" in s or "E" in s:
        mant, exp = s.lower().split("e")
        if "." not in mant:
            mant += ".0"
        if exp[0] not in "+-":
            exp = "+" + exp
        return f"{mant}e{exp}"
    return s if "." in s else s + ".0"


class _Flow(list):
    """A list written in flow style."""


def _represent_flow(dumper, data):
    return dumper.represent_sequence("tag:yaml.org,2002:seq", data, flow_style=True)


class _FloatStr(str):
    """A float already formatted; written plain (unquoted)."""


def _represent_floatstr(dumper, data):
    return dumper.represent_scalar("tag:yaml.org,2002:float", str(data))


class _Dumper(yaml.SafeDumper):
    def ignore_aliases(self, data) -> bool:
        return True  # a parameter file never has anchors or aliases (ROS refuses them, so does load_gains)


_Dumper.add_representer(_Flow, _represent_flow)
_Dumper.add_representer(_FloatStr, _represent_floatstr)


def _mat(a: np.ndarray) -> dict:
    a = np.asarray(a, dtype=float)
    out = {"shape": _Flow(int(s) for s in a.shape)}
    if a.size:
        out["data"] = _Flow(_FloatStr(_float(v)) for v in a.ravel(order="C"))
    return out


def _floats(v) -> _Flow:
    return _Flow(_FloatStr(_float(x)) for x in v)


def _plain(v: Any) -> Any:
    """Provenance values as ROS parameter types: floats with a point, no None, no nesting of lists."""
    if isinstance(v, dict):
        return {str(k): _plain(x) for k, x in v.items() if x is not None}
    if isinstance(v, bool):
        return v
    if isinstance(v, int):
        return v
    if isinstance(v, float):
        return _FloatStr(_float(v))
    if isinstance(v, (list, tuple)):
        if all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v) and v:
            return _floats(v)
        return _Flow(str(x) for x in v) if v else "[]"
    if isinstance(v, np.ndarray):
        return _mat(v)
    return str(v)


def gains_to_params(gf: GainsFile) -> dict:
    g = gf.gains
    P: dict[str, Any] = {
        "format": GAINS_FORMAT,
        "observer_type": g.kind,
        "model": {"name": gf.model.name, "digest": gf.model.digest},
        "dims": {"n": g.n, "m": g.m, "p": g.p, "p_f": g.pf, "l": int(g.theta_lo.size), "h": g.h},
        "labels": {k: _Flow(v) for k, v in g.labels.items() if v},
        "theta": {"min": _floats(g.theta_lo), "max": _floats(g.theta_hi)} if g.theta_lo.size else {},
    }
    if not P["theta"]:
        del P["theta"]
    for name in ("T1", "T2", "S", "C", "K", "N", "L", "G", "F"):
        P[name] = _mat(getattr(g, name))
    if g.kind == "apo":
        P["U"] = _mat(g.U)
        P["Gamma"] = _mat(g.Gamma)
        P["sigma"] = _floats(g.sigma)
    else:
        P["KI"] = _mat(g.KI)
    P["intersample"] = {k: _mat(getattr(g, k)) for k in ("Zp", "CV1", "CV2", "A21", "A22")}
    P["observer"] = {"discretization": gf.runtime.discretization,
                     "reset_after": _FloatStr(_float(gf.runtime.reset_after))}
    if gf.runtime.verified_rate > 0:
        P["observer"]["verified_rate"] = _FloatStr(_float(gf.runtime.verified_rate))
        P["observer"]["min_rate"] = _FloatStr(_float(gf.runtime.min_rate))
    if gf.detection is not None:
        d = gf.detection
        P["detection"] = {"threshold": _floats(d.threshold), "release_ratio": _FloatStr(_float(d.release_ratio)),
                          "hold_time": _FloatStr(_float(d.hold_time)), "filter_tau": _FloatStr(_float(d.filter_tau)),
                          "warmup": _FloatStr(_float(d.warmup))}
    P["design"] = _plain(gf.provenance)
    return P


def gains_to_yaml(gf: GainsFile, header: str = "") -> str:
    doc = {"/**": {"ros__parameters": gains_to_params(gf)}}
    body = yaml.dump(doc, Dumper=_Dumper, sort_keys=False, width=100, default_flow_style=False)
    head = "".join(f"# {line}\n" if line else "#\n" for line in header.splitlines())
    return head + body


def write_gains(path: str | Path, gf: GainsFile, header: str = "") -> None:
    """Write a gains file (a ROS 2 parameter file for the observer node) atomically: readers
    see the old file or the whole new one; what could not be read back is never written.
    ``header`` becomes its leading comment lines."""
    text = gains_to_yaml(gf, header)
    load_gains_text(text, str(path))  # never write what we could not read back
    atomic_write_text(path, text)


# ----------------------------------------------------------------------------------------------
# reading


def _flatten(d: Any, prefix: str = "", _open: tuple = ()) -> dict[str, Any]:
    """The nested ``ros__parameters`` mapping as ROS sees it: {'a.b.c': value}. A mapping met
    twice on one path (a recursive structure) or below 16 levels is refused, and a key is named
    by at most a short prefix; the loaders never hand aliases in (GAINS_YAML refuses them), so
    nothing here expands a shared mapping."""
    out = {}
    if isinstance(d, dict):
        if id(d) in _open or len(_open) >= 16:
            raise GainsError("nested too deep, or a mapping that contains itself", prefix[:80] or "ros__parameters")
        for k, v in d.items():
            key = f"{prefix}.{k}" if prefix else str(k)
            if isinstance(v, dict):
                out.update(_flatten(v, key, _open + (id(d),)))
            else:
                out[key] = v
    return out


class _Params:
    def __init__(self, flat: dict[str, Any], source: str):
        self.flat, self.source = flat, source

    def err(self, msg: str, name: str) -> GainsError:
        return GainsError(msg, f"{self.source}: parameter '{name}'" if self.source else f"parameter '{name}'")

    def has(self, name: str) -> bool:
        return name in self.flat

    def get(self, name: str, default: Any = ...):
        if name not in self.flat:
            if default is ...:
                raise self.err("missing", name)
            return default
        return self.flat[name]

    def string(self, name: str, default: Any = ...) -> str:
        v = self.get(name, default)
        if not isinstance(v, str):
            raise self.err(f"must be a string, got {quote(v)}", name)
        return v

    def integer(self, name: str) -> int:
        v = self.get(name)
        if isinstance(v, bool) or not isinstance(v, int):
            raise self.err(f"must be an integer, got {quote(v)}", name)
        return v

    def real(self, name: str, default: Any = ..., positive: bool = False, nonneg: bool = False) -> float:
        v = self.get(name, default)
        if isinstance(v, bool) or not isinstance(v, float):
            hint = " (write 1.0, not 1)" if isinstance(v, int) and not isinstance(v, bool) else ""
            raise self.err(f"must be a float, got {quote(v)}{hint}", name)
        if not math.isfinite(v):
            raise self.err(f"must be finite, got {v}", name)
        if positive and v <= 0:
            raise self.err(f"must be > 0, got {v}", name)
        if nonneg and v < 0:
            raise self.err(f"must be >= 0, got {v}", name)
        return v

    def floats(self, name: str, length: int | None = None) -> np.ndarray:
        v = self.get(name)
        if not isinstance(v, (list, tuple)) or not all(isinstance(x, float) for x in v):
            ints = isinstance(v, (list, tuple)) and any(isinstance(x, int) and not isinstance(x, bool) for x in v)
            raise self.err("must be a list of floats" + (" (write 0.0, never 0)" if ints else f", got {type(v).__name__}"), name)
        a = np.array(v, dtype=float)
        if not np.all(np.isfinite(a)):
            raise self.err(f"non-finite value at index {int(np.flatnonzero(~np.isfinite(a))[0])}", name)
        if length is not None and a.size != length:
            raise self.err(f"has {a.size} values, expected {length}", name)
        return a

    def strings(self, name: str, length: int) -> list[str]:
        v = self.get(name)
        if not isinstance(v, (list, tuple)) or not all(isinstance(x, str) for x in v) or len(v) != length:
            raise self.err(f"must be a list of {length} strings", name)
        return list(v)

    def matrix(self, name: str, shape: tuple[int, ...]) -> np.ndarray:
        sh = self.get(f"{name}.shape")
        if not isinstance(sh, (list, tuple)) or not all(isinstance(x, int) and not isinstance(x, bool) for x in sh):
            raise self.err("must be a list of integers", f"{name}.shape")
        if tuple(sh) != tuple(shape):
            raise self.err(f"wrong shape {list(sh)}, expected {list(shape)}", f"{name}.shape")
        size = int(np.prod(shape))
        if size == 0:
            if self.has(f"{name}.data") and self.flat[f"{name}.data"]:
                raise self.err("must be empty for a zero-size shape", f"{name}.data")
            return np.zeros(shape)
        return self.floats(f"{name}.data", size).reshape(shape)


def gains_from_flat(flat: dict[str, Any], source: str = "") -> GainsFile:
    """Validate and build gains from dotted parameter names (a node's parameters or a flattened
    file). Raises GainsError naming the parameter at fault."""
    P = _Params(flat, source)
    fmt = P.string("format", GAINS_FORMAT)
    if fmt not in READ_FORMATS:
        raise P.err(f"unsupported format {quote(fmt)}, expected {GAINS_FORMAT!r}", "format")
    kind = P.string("observer_type")
    if kind not in ("apo", "pipo"):
        raise P.err(f"must be 'apo' or 'pipo', got {quote(kind)}", "observer_type")
    n, m, p, l, h = (P.integer(f"dims.{k}") for k in ("n", "m", "p", "l", "h"))
    pf = P.integer("dims.p_f") if fmt == GAINS_FORMAT else p
    for k, v in dict(n=n, m=m, p=p).items():
        if not 1 <= v <= 1024:
            raise P.err(f"must be in 1..1024, got {v}", f"dims.{k}")
    if not 1 <= pf <= p:
        raise P.err(f"must be in 1..p = 1..{p}, got {pf}", "dims.p_f")
    identity = ModelIdentity(P.string("model.name", ""), P.string("model.digest", ""))
    if not 0 <= l <= 10 or h != 2 ** l:
        raise P.err(f"needs h = 2^l with l in 0..10, got l={l}, h={h}", "dims.h")
    lo = P.floats("theta.min", l) if l else np.zeros(0)
    hi = P.floats("theta.max", l) if l else np.zeros(0)
    bad = np.flatnonzero(~(lo < hi))
    if bad.size:
        raise P.err(f"theta.min[{bad[0]}] = {lo[bad[0]]} is not below theta.max[{bad[0]}] = {hi[bad[0]]}", "theta.min")
    labels = {
        "states": P.strings("labels.states", n) if P.has("labels.states") else [f"x{i + 1}" for i in range(n)],
        "inputs": P.strings("labels.inputs", p) if P.has("labels.inputs") else [f"u{i + 1}" for i in range(p)],
        "outputs": P.strings("labels.outputs", m) if P.has("labels.outputs") else [f"y{i + 1}" for i in range(m)],
        "parameters": P.strings("labels.parameters", l) if P.has("labels.parameters") else [f"theta{i + 1}" for i in range(l)],
    }
    if P.has("labels.faults"):
        labels["faults"] = P.strings("labels.faults", pf)
        unknown = [f for f in labels["faults"] if f not in labels["inputs"]]
        if unknown or len(set(labels["faults"])) != pf:
            raise P.err(f"must name {pf} distinct inputs of {labels['inputs']}", "labels.faults")
    elif pf == p:
        labels["faults"] = list(labels["inputs"])
    else:
        raise P.err(f"missing: {pf} fault channels of {p} inputs need their names", "labels.faults")
    shapes = dict(T1=(n, n), T2=(n, m), S=(m, m), C=(m, n), K=(h, n, m), N=(h, n, n), L=(h, n, m), G=(h, n, p), F=(h, n, pf))
    mats = {k: P.matrix(k, sh) for k, sh in shapes.items()}
    zp_shape = P.get("intersample.Zp.shape")
    r = zp_shape[0] if isinstance(zp_shape, (list, tuple)) and zp_shape and isinstance(zp_shape[0], int) else -1
    if not 0 <= r <= n:
        raise P.err(f"must be [r, {n}] with 0 <= r <= {n}", "intersample.Zp.shape")
    inter = dict(Zp=P.matrix("intersample.Zp", (r, n)), CV1=P.matrix("intersample.CV1", (m, r)),
                 CV2=P.matrix("intersample.CV2", (m, n - r)), A21=P.matrix("intersample.A21", (h, n - r, r)),
                 A22=P.matrix("intersample.A22", (h, n - r, n - r)))
    g = ObserverGains(kind=kind, theta_lo=lo, theta_hi=hi, labels=labels, **mats, **inter)
    if kind == "apo":
        g.U = P.matrix("U", (h, pf, m))
        g.Gamma = P.matrix("Gamma", (pf, pf))
        if fmt == GAINS_FORMAT:  # one σ per fault channel
            g.sigma = P.floats("sigma", pf)
            if np.any(g.sigma <= 0):
                raise P.err("must be > 0", "sigma")
        else:
            g.sigma = np.full(pf, P.real("sigma", positive=True))
        ev = np.linalg.eigvalsh((g.Gamma + g.Gamma.T) / 2)
        if not np.allclose(g.Gamma, g.Gamma.T, atol=1e-12 * max(1.0, np.abs(g.Gamma).max())) or ev.min() <= 0:
            raise P.err("must be symmetric positive definite", "Gamma.data")
        if np.ptp(g.sigma) > 0:  # V = e^T Q e + e_f^T (Γ diag(σ))^-1 e_f needs Γ diag(σ) symmetric
            GS = g.Gamma * g.sigma[None, :]
            if not np.allclose(GS, GS.T, atol=1e-12 * max(1.0, np.abs(GS).max())):
                raise P.err("with unequal sigma entries Gamma must be diagonal (Gamma diag(sigma) symmetric)", "Gamma.data")
    else:
        g.KI = P.matrix("KI", (h, pf, m))
    # stability: refuse gains whose error dynamics are not stable at every vertex
    from ..core.observer_gains import error_dynamics

    for i in range(h):
        if kind == "apo":
            worst = float(np.max(np.linalg.eigvals(g.N[i]).real))
            if worst >= 0:
                raise P.err(f"N_{i + 1} = T1 A_{i + 1} + K_{i + 1} C is not Hurwitz (max Re eig {worst:+.4g})", "N.data")
        worst = float(np.max(np.linalg.eigvals(error_dynamics(g, i)).real))
        if worst >= 0:
            raise P.err(f"the (e, e_f) error dynamics at vertex {i + 1} are unstable (max Re eig {worst:+.4g})",
                        "U.data" if kind == "apo" else "KI.data")
    for i in range(h):
        if inter["A22"].size and np.linalg.matrix_rank(inter["A22"][i]) < n - r:
            raise P.err(f"A22 of vertex {i + 1} is singular (the plant would not be index 1)", "intersample.A22.data")
    disc = P.string("observer.discretization", "vertex")
    if disc not in ("exact", "vertex"):
        raise P.err(f"must be 'exact' or 'vertex', got {quote(disc)}", "observer.discretization")
    runtime = RuntimeSettings(disc, P.real("observer.reset_after", RuntimeSettings.reset_after, positive=True),
                              P.real("observer.verified_rate", 0.0, nonneg=True), P.real("observer.min_rate", 0.0, nonneg=True))
    detection = _detection(P, pf, None)
    prov = {k[len("design."):]: v for k, v in flat.items() if k.startswith("design.")}
    return GainsFile(g, detection, runtime, prov, identity)


DETECTION_KEYS = ("detection.threshold", "detection.release_ratio", "detection.hold_time", "detection.filter_tau",
                  "detection.warmup")


def _detection(P: "_Params", pf: int, base: DetectionSettings | None) -> DetectionSettings | None:
    """detection.* from parameters, each missing one from ``base`` (or the defaults); None when
    there is no threshold at all."""
    if not P.has("detection.threshold") and base is None:
        return None
    d0 = base if base is not None else DetectionSettings(threshold=())
    threshold = tuple(P.floats("detection.threshold", pf)) if P.has("detection.threshold") else d0.threshold
    detection = DetectionSettings(
        threshold=threshold,
        release_ratio=P.real("detection.release_ratio", d0.release_ratio, positive=True),
        hold_time=P.real("detection.hold_time", d0.hold_time, nonneg=True),
        filter_tau=P.real("detection.filter_tau", d0.filter_tau, nonneg=True),
        warmup=P.real("detection.warmup", d0.warmup, nonneg=True),
    )
    try:
        detection.validate(pf)
    except GainsError as exc:
        raise P.err(exc.message, exc.where) from None
    return detection


def detection_with(base: DetectionSettings | None, changes: dict[str, Any], pf: int) -> DetectionSettings | None:
    """``base`` with some ``detection.*`` values changed (a running node's parameters), validated
    as a gains file's are; GainsError names the parameter at fault. Other keys are refused."""
    P = _Params(dict(changes), "")
    for name in changes:
        if name not in DETECTION_KEYS:
            raise P.err("not a detection setting", name)
    return _detection(P, pf, base)


def gains_fit(new: GainsFile, old: GainsFile) -> list[str]:
    """Why gains ``new`` cannot replace ``old`` on the same topics (an empty list when they can):
    the same inputs, outputs, parameters and fault channels, in the same order."""
    out = []
    for key in ("inputs", "outputs", "parameters", "faults", "states"):
        a, b = list(old.gains.labels.get(key, [])), list(new.gains.labels.get(key, []))
        if a != b:
            out.append(f"labels.{key} {b} differ from the running {a}")
    return out


def _ros_params(doc: Any, source: str) -> dict:
    if not isinstance(doc, dict) or not doc:
        raise GainsError("a gains file is a mapping '/**: {ros__parameters: {...}}'", source)
    for key in ("/**", *doc.keys()):
        sec = doc.get(key)
        if isinstance(sec, dict) and isinstance(sec.get("ros__parameters"), dict):
            return sec["ros__parameters"]
    raise GainsError("no 'ros__parameters' section (expected '/**: {ros__parameters: {...}}')", source)


def load_gains_text(text: str, source: str = "<gains>") -> GainsFile:
    doc = load_yaml_text(text, source, GainsError)
    return gains_from_flat(_flatten(_ros_params(doc, source)), source)


def load_gains(path: str | Path) -> GainsFile:
    """Load and validate a gains file (format ``apo_ros/gains/2``, or 1).

    Returns
    -------
    GainsFile
        ``.gains`` (ObserverGains), ``.detection`` (DetectionSettings or None without
        thresholds), ``.runtime`` (discretisation, reset_after), ``.provenance`` (the design
        record), ``.model`` (name and digest of the model it was designed for).

    Raises
    ------
    GainsError
        Naming the file and the parameter at fault (wrong shape, integer where a float
        belongs, unstable gains, ...).
    """
    doc = load_yaml(path, GainsError)
    return gains_from_flat(_flatten(_ros_params(doc, str(path))), str(path))


# ----------------------------------------------------------------------------------------------
# gains against a model


def model_mismatch(gf: GainsFile, model) -> list[str]:
    """What differs between the model a gains file was designed for and ``model`` (a
    ``PlantModel``): an empty list when they are the same model. Dims, labels and the θ box are
    compared one by one (so the message says what differs); the digest catches every other
    change (a matrix entry, the order of the vertices' R_i)."""
    g = gf.gains
    out = []
    dims = dict(n=(g.n, model.n), m=(g.m, model.m), p=(g.p, model.p), p_f=(g.pf, model.pf), l=(g.theta_lo.size, model.l))
    out += [f"{k} = {a} in the gains, {b} in the model" for k, (a, b) in dims.items() if a != b]
    lab = model.labels
    for key, theirs in (("states", lab.states), ("inputs", lab.inputs), ("outputs", lab.outputs),
                        ("faults", lab.faults), ("parameters", tuple(q.name for q in model.parameters))):
        ours = tuple(g.labels.get(key, ()))
        if ours != tuple(theirs):
            out.append(f"labels.{key} {list(ours)} in the gains, {list(theirs)} in the model")
    if g.theta_lo.size == model.l and (not np.allclose(g.theta_lo, model.theta_lo, rtol=1e-12, atol=0)
                                       or not np.allclose(g.theta_hi, model.theta_hi, rtol=1e-12, atol=0)):
        out.append(f"theta box [{list(g.theta_lo)}, {list(g.theta_hi)}] in the gains, "
                   f"[{list(model.theta_lo)}, {list(model.theta_hi)}] in the model")
    if not gf.model.digest:
        if not out:
            out.append("the gains file records no model digest (format 1): it cannot show it was designed for this "
                       "model; redesign it, or allow the mismatch")
    elif gf.model.digest != model.digest and not out:
        out.append(f"the model's content differs (digest {gf.model.digest[:12]} in the gains, {model.digest[:12]} in "
                   "the model: a matrix entry, a constant or the order of the vertices)")
    return out


def require_model_match(gf: GainsFile, model, where: str, allow: bool = False, warn=None) -> None:
    """Refuse (GainsError naming ``where``, the gains file) gains designed for another model;
    with ``allow`` only warn (``warn(text)``)."""
    diffs = model_mismatch(gf, model)
    if not diffs:
        return
    name = f" '{gf.model.name}'" if gf.model.name else ""
    text = (f"designed for model{name}, not for {quote(model.source or model.name)}: " + "; ".join(diffs))
    structural = any(" in the gains, " in d and d.split(" = ")[0] in ("n", "m", "p", "p_f", "l") for d in diffs)
    if structural:
        raise GainsError(text + " (the dimensions differ: these gains cannot run against this model)", where)
    if not allow:
        raise GainsError(text + " (--allow-model-mismatch runs it anyway)", where)
    if warn is not None:
        warn(f"warning: {where}: {text}; running anyway (--allow-model-mismatch)")
