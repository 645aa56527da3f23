"""Scenarios: generators for u, f, d, θ and sensor noise, and the plant run over them (no ROS).

A scenario is a YAML file (format ``apo_ros/scenario/1``) or the built-in paper scenario:
u1 = 12 sin(2.5 t), u2 = 5; f1 = 0.35 u1 on [8, 15] s, f2 = 0.25 u2 on [20, 30] s; d uniform on
[-1, 1] drawn every sample (seeded); θ1 = 0.5 sin(0.7 t), θ2 = cos(0.3 t) (the paper gives no
θ(t); these sweep the whole box, reaching every vertex); no sensor noise.

Signals are sums of terms: ``constant: v``, ``sine: {amplitude, omega [rad/s], phase, offset}``,
``step: {time, value}``, ``ramp: {start, slope, stop}``, ``pulse: {start, end, value}``.
Faults are keyed by fault channel (the model's ``labels.faults``; every input when F = B). A
fault window is ``{start, end, gain}`` (f_j = gain * u_j on [start, end], u_j the input the
channel is named after: a loss of effectiveness as in (2)) or ``{start, end, signal: [terms]}``
(additive). Windows include both ends, exactly: times are kept in integer nanoseconds (sample k
is at k * period_ns) and a window's ends are rounded to the nanosecond.
Sample k is at t_k = k * period, with u, f, d and θ held until t_{k+1}; y_k = C x(t_k) + H d_k
+ noise. Random draws come from two seeded generators (d and noise), one sample at a time, so a
streamed run equals a batch run.
"""
from __future__ import annotations

import copy
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ScenarioError, quote
from ..files import load_yaml
from ..core.model import PlantModel
from .plant import DescriptorPlant

SCENARIO_FORMAT = "apo_ros/scenario/1"

PAPER_SCENARIO: dict[str, Any] = {
    "format": SCENARIO_FORMAT,
    "name": "paper",
    "duration": 40.0,
    "rate": 1000.0,
    "seed": 1,
    "inputs": {
        "e1": [{"sine": {"amplitude": 12.0, "omega": 2.5}}],
        "e2": [{"constant": 5.0}],
    },
    "faults": {
        "e1": [{"start": 8.0, "end": 15.0, "gain": 0.35}],
        "e2": [{"start": 20.0, "end": 30.0, "gain": 0.25}],
    },
    "theta": {
        "theta1": [{"sine": {"amplitude": 0.5, "omega": 0.7}}],
        "theta2": [{"sine": {"amplitude": 1.0, "omega": 0.3, "phase": math.pi / 2}}],
    },
    "disturbance": {"amplitude": 1.0},
    "noise": {"std": 0.0},
}


def _num(v: Any, where: str, positive=False, nonneg=False) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ScenarioError(f"expected a number, got {quote(v)}", where)
    v = float(v)
    if not math.isfinite(v):
        raise ScenarioError(f"must be finite, got {v}", where)
    if positive and v <= 0:
        raise ScenarioError(f"must be > 0, got {v}", where)
    if nonneg and v < 0:
        raise ScenarioError(f"must be >= 0, got {v}", where)
    return v


class Signal:
    """A sum of terms evaluated on a time array."""

    KINDS = {"constant", "sine", "step", "ramp", "pulse"}

    def __init__(self, terms: Any, where: str):
        if not isinstance(terms, list):
            raise ScenarioError("expected a list of terms, e.g. [{sine: {amplitude: 1.0, omega: 2.0}}]", where)
        self.terms = []
        for k, term in enumerate(terms):
            w = f"{where}[{k}]"
            if not isinstance(term, dict) or len(term) != 1:
                raise ScenarioError(f"a term is a mapping with one key of {sorted(self.KINDS)}", w)
            (kind, spec), = term.items()
            if kind not in self.KINDS:
                raise ScenarioError(f"unknown term {quote(kind)}, known: {sorted(self.KINDS)}", w)
            if kind == "constant":
                spec = {"value": spec} if not isinstance(spec, dict) else spec
            if not isinstance(spec, dict):
                raise ScenarioError("expected a mapping of the term's fields", f"{w}.{kind}")
            allowed = {"constant": {"value"}, "sine": {"amplitude", "omega", "phase", "offset"},
                       "step": {"time", "value"}, "ramp": {"start", "slope", "stop"},
                       "pulse": {"start", "end", "value"}}[kind]
            required = {"constant": {"value"}, "sine": {"amplitude", "omega"}, "step": {"time", "value"},
                        "ramp": {"start", "slope"}, "pulse": {"start", "end", "value"}}[kind]
            extra = set(spec) - allowed
            if extra:
                raise ScenarioError(f"unknown field {quote(sorted(extra)[0])} (fields: {sorted(allowed)})", f"{w}.{kind}")
            missing = required - set(spec)
            if missing:
                raise ScenarioError(f"missing field {quote(sorted(missing)[0])}", f"{w}.{kind}")
            vals = {key: _num(val, f"{w}.{kind}.{key}") for key, val in spec.items()}
            self.terms.append((kind, vals))

    def __call__(self, t: np.ndarray) -> np.ndarray:
        out = np.zeros_like(t, dtype=float)
        for kind, v in self.terms:
            if kind == "constant":
                out += v["value"]
            elif kind == "sine":
                out += v.get("offset", 0.0) + v["amplitude"] * np.sin(v["omega"] * t + v.get("phase", 0.0))
            elif kind == "step":
                out += np.where(t >= v["time"], v["value"], 0.0)
            elif kind == "ramp":
                stop = v.get("stop", math.inf)
                out += v["slope"] * (np.clip(t, v["start"], stop) - v["start"])
            elif kind == "pulse":
                out += np.where((t >= v["start"]) & (t <= v["end"]), v["value"], 0.0)
        return out


@dataclass
class FaultWindow:
    channel: int  # fault channel (column of F), 0-based
    start: float  # [s], inclusive
    end: float  # [s], inclusive
    gain: float | None  # f = gain * u of the channel's input
    signal: Signal | None  # or additive

    @property
    def start_ns(self) -> int:
        return int(round(self.start * 1e9))

    @property
    def end_ns(self) -> int:
        return int(round(self.end * 1e9))

    def value(self, t_ns: np.ndarray, u_j: np.ndarray) -> np.ndarray:
        """f of this window at scenario times ``t_ns`` (integer ns from the start), u_j the
        channel's input at those times."""
        inside = (t_ns >= self.start_ns) & (t_ns <= self.end_ns)
        val = self.gain * u_j if self.gain is not None else self.signal(t_ns / 1e9)
        return np.where(inside, val, 0.0)


@dataclass
class Scenario:
    name: str
    duration: float
    rate: float
    seed: int
    inputs: list[Signal]
    faults: list[FaultWindow]
    theta: list[Signal]
    d_amplitude: float
    noise_std: float
    x0: np.ndarray | None

    @property
    def period_ns(self) -> int:
        return int(round(1e9 / self.rate))

    @property
    def n_samples(self) -> int:
        return int(round(self.duration * self.rate))

    def without_faults(self) -> "Scenario":
        s = copy.copy(self)
        s.faults = []
        return s

    def with_(self, **kw) -> "Scenario":
        s = copy.copy(self)
        for k, v in kw.items():
            if v is not None:
                setattr(s, k, v)
        return s

    def input_amplitudes(self) -> list[float]:
        """The largest |u_j| of each input over the run (sampled every 10 ms)."""
        t = np.arange(0.0, self.duration, 0.01)
        return [float(np.max(np.abs(sig(t)))) if t.size else 0.0 for sig in self.inputs]

    @property
    def noise_text(self) -> str:
        """The sensor noise std as printed: one value, or one per output."""
        v = np.atleast_1d(np.asarray(self.noise_std, dtype=float))
        return f"{v[0]:g}" if v.size == 1 or np.ptp(v) == 0 else "[" + ", ".join(f"{x:g}" for x in v) + "]"

    def fault_windows(self, j: int) -> list[tuple[float, float]]:
        return [(w.start, w.end) for w in self.faults if w.channel == j]

    @property
    def windows(self) -> list[tuple[int, float, float]]:
        """(fault channel, start, end) of every fault window, as the metrics take them."""
        return [(w.channel, w.start, w.end) for w in self.faults]


def _by_label(raw: Any, labels: tuple[str, ...], where: str, required: bool) -> dict[int, Any]:
    if raw is None:
        raw = {}
    if not isinstance(raw, dict):
        raise ScenarioError(f"expected a mapping keyed by {list(labels)}", where)
    out = {}
    for key, val in raw.items():
        if key not in labels:
            raise ScenarioError(f"unknown name {quote(key)}; the model's names are {list(labels)}", where)
        out[labels.index(key)] = val
    if required:
        missing = [lab for i, lab in enumerate(labels) if i not in out]
        if missing:
            raise ScenarioError(f"missing {quote(missing[0])}", where)
    return out


def scenario_from_dict(doc: Any, model: PlantModel, source: str = "<scenario>") -> Scenario:
    if not isinstance(doc, dict):
        raise ScenarioError("a scenario file must be a YAML mapping", source)
    fmt = doc.get("format", SCENARIO_FORMAT)
    if fmt != SCENARIO_FORMAT:
        raise ScenarioError(f"unsupported format {quote(fmt)}, expected {SCENARIO_FORMAT!r}", "format")
    known = {"format", "name", "duration", "rate", "seed", "inputs", "faults", "theta", "disturbance", "noise", "initial_state"}
    extra = sorted(set(map(str, doc)) - known)
    if extra:
        raise ScenarioError(f"unknown field (fields: {sorted(known)})", extra[0])
    duration = _num(doc.get("duration", 40.0), "duration", positive=True)
    rate = _num(doc.get("rate", 1000.0), "rate", positive=True)
    if rate > 1e7:
        raise ScenarioError("rate above 10 MHz", "rate")
    if duration * rate > 1e8:
        raise ScenarioError("more than 1e8 samples", "duration")
    seed = doc.get("seed", 1)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ScenarioError(f"expected a non-negative integer, got {quote(seed)}", "seed")
    lab = model.labels
    raw_in = _by_label(doc.get("inputs"), lab.inputs, "inputs", required=False)
    inputs = [Signal(raw_in.get(j, []), f"inputs.{lab.inputs[j]}") for j in range(model.p)]
    faults = []
    raw_faults = doc.get("faults")
    if isinstance(raw_faults, dict):
        unmonitored = [k for k in raw_faults if k in lab.inputs and k not in lab.faults]
        if unmonitored:
            raise ScenarioError(f"input {quote(unmonitored[0])} is not a fault channel of the model (fault channels: "
                                f"{list(lab.faults)}; see labels.faults)", "faults")
    for j, wins in _by_label(raw_faults, lab.faults, "faults", required=False).items():
        if not isinstance(wins, list):
            raise ScenarioError("expected a list of fault windows", f"faults.{lab.faults[j]}")
        for k, w in enumerate(wins):
            wh = f"faults.{lab.faults[j]}[{k}]"
            if not isinstance(w, dict) or not {"start", "end"} <= set(w) or len({"gain", "signal"} & set(w)) != 1:
                raise ScenarioError("a fault window is {start, end, gain} or {start, end, signal}", wh)
            extra = set(w) - {"start", "end", "gain", "signal"}
            if extra:
                raise ScenarioError(f"unknown field {quote(sorted(extra)[0])}", wh)
            start, end = _num(w["start"], f"{wh}.start"), _num(w["end"], f"{wh}.end")
            if end < start:
                raise ScenarioError(f"end ({end}) before start ({start})", wh)
            gain = _num(w["gain"], f"{wh}.gain") if "gain" in w else None
            sig = Signal(w["signal"], f"{wh}.signal") if "signal" in w else None
            faults.append(FaultWindow(j, start, end, gain, sig))
    pnames = tuple(p.name for p in model.parameters)
    raw_th = _by_label(doc.get("theta"), pnames, "theta", required=False)
    theta = [Signal(raw_th.get(j, []), f"theta.{pnames[j]}") for j in range(model.l)]
    dist = doc.get("disturbance", {}) or {}
    if not isinstance(dist, dict) or set(dist) - {"amplitude"}:
        raise ScenarioError("expected {amplitude: a}", "disturbance")
    d_amp = _num(dist.get("amplitude", 0.0), "disturbance.amplitude", nonneg=True)
    noise = doc.get("noise", {}) or {}
    if not isinstance(noise, dict) or set(noise) - {"std"}:
        raise ScenarioError("expected {std: s} (one std for every output, or {output label: std})", "noise")
    raw_std = noise.get("std", 0.0)
    if isinstance(raw_std, dict):  # per output, by label; outputs not named get none
        stds = _by_label(raw_std, model.labels.outputs, "noise.std", required=False)
        noise_std = tuple(_num(stds[i], f"noise.std.{lab}", nonneg=True) if i in stds else 0.0
                          for i, lab in enumerate(model.labels.outputs))
    else:
        noise_std = _num(raw_std, "noise.std", nonneg=True)
    x0 = doc.get("initial_state")
    if x0 is not None:
        if not isinstance(x0, list) or len(x0) != model.n:
            raise ScenarioError(f"expected a list of {model.n} numbers", "initial_state")
        x0 = np.array([_num(v, f"initial_state[{i}]") for i, v in enumerate(x0)])
    name = doc.get("name", Path(source).stem)
    sc = Scenario(str(name), duration, rate, seed, inputs, faults, theta, d_amp, noise_std, x0)
    # θ must stay in its box over the whole run
    t = np.arange(sc.n_samples) / sc.rate
    for j, sig in enumerate(theta):
        vals = sig(t) if t.size else np.zeros(0)
        lo, hi = model.parameters[j].lo, model.parameters[j].hi
        tol = 1e-12 * max(1.0, hi - lo)
        if vals.size and (vals.min() < lo - tol or vals.max() > hi + tol):
            raise ScenarioError(f"leaves the box [{lo}, {hi}] (range {vals.min():.4g} .. {vals.max():.4g})",
                                f"theta.{pnames[j]}")
    return sc


def generic_document(inputs, faults, parameters, amplitude: float = 1.0, sine_omega: float = 1.0,
                     noise_std: float = 0.0, duration: float = 40.0, rate: float = 1000.0, seed: int = 1,
                     nominal: dict | None = None) -> dict:
    """A scenario document for any model (``inputs``, ``faults``: label lists; ``parameters``:
    [{name, min, max}]): every input a sine (amplitude 1.5, its own frequency), θ sweeping 95 %
    of its box; a step of ``amplitude`` on the first fault channel over [8, 15] s and a sine
    (``sine_omega`` rad/s, starting at its crest) on the second over [20, 30] s; d uniform on
    [-1, 1]; white sensor noise of std ``noise_std``. ``nominal`` (input label -> typical
    amplitude, the model file's ``nominal``) scales each input's sine and fault to its own size:
    the sine then has that amplitude and the fault ``amplitude / 1.5`` of it."""
    nominal = nominal or {}
    size = {u: float(nominal.get(u, 1.5)) / 1.5 for u in inputs}
    doc_inputs = {u: [{"sine": {"amplitude": 1.5 * size[u], "omega": 0.6 + 0.45 * k, "phase": 0.3 * k}}]
                  for k, u in enumerate(inputs)}
    doc_faults = {}
    if faults:
        doc_faults[faults[0]] = [{"start": 8.0, "end": 15.0, "signal": [{"constant": float(amplitude) * size[faults[0]]}]}]
    if len(faults) > 1:
        doc_faults[faults[1]] = [{"start": 20.0, "end": 30.0, "signal": [
            {"sine": {"amplitude": float(amplitude) * size[faults[1]], "omega": float(sine_omega),
                      "phase": math.pi / 2 - 20.0 * float(sine_omega)}}]}]
    theta = {}
    for k, prm in enumerate(parameters):
        mid, half = (prm["min"] + prm["max"]) / 2, (prm["max"] - prm["min"]) / 2
        theta[prm["name"]] = [{"sine": {"amplitude": 0.95 * half, "omega": 0.7 / (k + 1), "offset": mid,
                                        "phase": 1.3 * k}}]
    return {"format": SCENARIO_FORMAT, "name": "generic", "duration": duration, "rate": rate, "seed": seed,
            "inputs": doc_inputs, "faults": doc_faults, "theta": theta,
            "disturbance": {"amplitude": 1.0}, "noise": {"std": noise_std}}


def default_scenario(model: PlantModel) -> Scenario:
    """The paper scenario for a model with the paper's names (inputs e1, e2; θ1, θ2: the
    circuit), else the generic one (``generic_document``): what runs when no scenario file is
    given."""
    lab = model.labels
    if lab.inputs == ("e1", "e2") and tuple(q.name for q in model.parameters) == ("theta1", "theta2"):
        return scenario_from_dict(PAPER_SCENARIO, model, "paper")
    doc = generic_document(lab.inputs, lab.faults, [{"name": q.name, "min": q.lo, "max": q.hi} for q in model.parameters],
                           nominal=model.nominal)
    return scenario_from_dict(doc, model, "generic")


def load_scenario(path: str | Path | None, model: PlantModel) -> Scenario:
    """A scenario file (format ``apo_ros/scenario/1``, docs/formats.md) for ``model``, or
    ``default_scenario(model)`` when ``path`` is None. Raises ScenarioError naming the field."""
    if path is None:
        return default_scenario(model)
    doc = load_yaml(path, ScenarioError)
    try:
        return scenario_from_dict(doc, model, str(path))
    except ScenarioError as exc:
        raise ScenarioError(exc.message, f"{path}: {exc.where}" if exc.where else str(path)) from None


@dataclass
class PlantRecord:
    """Every sample of a plant run; t_ns is the stamp of sample k."""

    t_ns: np.ndarray
    u: np.ndarray
    f: np.ndarray
    d: np.ndarray
    theta: np.ndarray
    x: np.ndarray
    y: np.ndarray

    @property
    def t(self) -> np.ndarray:
        """Seconds from the first sample (exactly rounded: a window's end is met exactly)."""
        return (self.t_ns - self.t_ns[0]) / 1e9 if self.t_ns.size else np.zeros(0)


class ScenarioStream:
    """Generates the plant's samples one block at a time (used in batch and by the plant node)."""

    def __init__(self, model: PlantModel, sc: Scenario, t0_ns: int = 0):
        self.model, self.sc = model, sc
        self.plant = DescriptorPlant(model, sc.x0)
        self.k = 0
        self.t0_ns = t0_ns
        ss = np.random.SeedSequence(sc.seed)
        sd, sn = ss.spawn(2)
        self.rng_d = np.random.Generator(np.random.PCG64(sd))
        self.rng_n = np.random.Generator(np.random.PCG64(sn))

    def next_block(self, count: int, vectorised: bool = True) -> PlantRecord:
        """The next ``count`` samples. ``vectorised``: the plant over the block at once
        (``DescriptorPlant.run``, the random draws in one call each: the same numbers as one
        sample at a time); False: sample by sample (``state``/``advance``), the reference."""
        m, sc = self.model, self.sc
        k = np.arange(self.k, self.k + count, dtype=np.int64)
        rel_ns = k * sc.period_ns  # scenario time from the start, integer ns
        t_ns = self.t0_ns + rel_ns
        t = rel_ns / 1e9  # exactly rounded seconds
        u = np.stack([s(t) for s in sc.inputs], axis=1) if m.p else np.zeros((count, 0))
        f = np.zeros((count, m.pf))
        channel_input = m.fault_inputs
        for w in sc.faults:
            f[:, w.channel] += w.value(rel_ns, u[:, channel_input[w.channel]])
        theta = np.stack([s(t) for s in sc.theta], axis=1) if m.l else np.zeros((count, 0))
        theta = m.clip_theta(theta)
        dt = sc.period_ns * 1e-9
        if vectorised:  # a generator's stream does not depend on how the draws are grouped
            d = self.rng_d.uniform(-1.0, 1.0, (count, m.q)) * sc.d_amplitude
            noise = self.rng_n.standard_normal((count, m.m)) * sc.noise_std
            x = self.plant.run(dt, theta, u, f, d)
            y = np.einsum("ij,kj->ki", m.C, x) + np.einsum("ij,kj->ki", m.H, d) + noise
            self.k += count
            return PlantRecord(t_ns, u, f, d, theta, x, y)
        d = np.empty((count, m.q))
        noise = np.empty((count, m.m))
        for i in range(count):  # one draw per sample, in order
            d[i] = self.rng_d.uniform(-1.0, 1.0, m.q) * sc.d_amplitude
            noise[i] = self.rng_n.standard_normal(m.m) * sc.noise_std
        x = np.empty((count, m.n))
        y = np.empty((count, m.m))
        for i in range(count):
            x[i] = self.plant.state(theta[i], u[i], f[i], d[i])
            y[i] = self.plant.output(x[i], d[i]) + noise[i]
            self.plant.advance(dt, theta[i], u[i], f[i], d[i])
        self.k += count
        return PlantRecord(t_ns, u, f, d, theta, x, y)


def run_plant(model: PlantModel, sc: Scenario, vectorised: bool = True) -> PlantRecord:
    """The plant over the whole scenario: a PlantRecord with t_ns (N,) [int ns], u (N, p),
    f (N, p_f), d (N, q), theta (N, l), x (N, n), y (N, m) (y with the sensor noise).
    ``vectorised``: see ``ScenarioStream.next_block``."""
    return ScenarioStream(model, sc).next_block(sc.n_samples, vectorised)
