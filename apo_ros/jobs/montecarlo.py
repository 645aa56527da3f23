"""``montecarlo``: many randomised runs of a design, judged as FDI engineers judge a detector
(no ROS): per actuator the ROC (detection probability against false alarms per hour as the
threshold varies), detection-delay quantiles, isolation (wrong-actuator) rate, f_hat RMSE
quantiles; figures; and thresholds chosen for a target false-alarm rate.

Run i draws everything from ``SeedSequence([spec.seed, i])``: the θ path (a sine, step or ramp
per parameter, inside the box), whether it has a fault, its actuator, shape (step, ramp, sine of
random frequency), onset, amplitude and duration, the sensor-noise std and the disturbance
amplitude, and the seed of the scenario's own noise and d. So a run is the same whichever
worker runs it, and N runs reproduce exactly with the same spec.

Each run is the vectorised plant (sim/plant.py), the batch observer core and the residual
evaluator. The evaluator's signal ε of the run is kept and the evaluator's rules (hysteresis,
hold time, warm-up: ``ResidualEvaluator``) are applied to it for every threshold of a grid
(ratios of the gains' thresholds), the metrics of each by ``compute_metrics``: the ROC comes
from these stored signals, not from simulating again.
"""
from __future__ import annotations

import hashlib
import json
import math
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import DesignError, GainsError, ScenarioError
from .engine import EngineInfo, TaskFailure, run_tasks

SPEC_FORMAT = "apo_ros/montecarlo/1"
START_SETTLE = 2.0  # [s] compute_metrics' default: flags before this are not counted
CI_LEVEL = 0.95

DEFAULT_SPEC: dict[str, Any] = {
    "format": SPEC_FORMAT,
    "seed": 1,
    "duration": 40.0,
    "rate": 1000.0,
    "fault_free_fraction": 0.3,
    "theta": {"kinds": ["sine", "step", "ramp"], "omega": [0.05, 2.0], "fill": 0.95},
    "faults": {"shapes": ["step", "ramp", "sine"], "onset": [5.0, 25.0], "duration": [3.0, 10.0],
               "amplitude": [0.05, 3.0], "omega": [0.5, 30.0]},
    "noise_std": [0.0, 0.01],
    "disturbance": [0.0, 1.0],
    "thresholds": {"min_ratio": 0.1, "max_ratio": 10.0, "count": 41},
}


# -- the spec -------------------------------------------------------------------------------------
@dataclass
class Spec:
    """A parsed spec file (docs/fleet.md#the-spec-file); ``digest``: sha256 of its canonical JSON."""

    doc: dict
    seed: int
    duration: float
    rate: float
    fault_free_fraction: float
    theta_kinds: list[str]
    theta_omega: tuple[float, float]
    theta_fill: float
    actuators: list[int]
    shapes: list[str]
    onset: tuple[float, float]
    fault_duration: tuple[float, float]
    amplitude: list  # per fault channel: (lo, hi) of |f| (one range for all, or faults.amplitude by label)
    fault_omega: tuple[float, float]
    noise_std: tuple[float, float]
    disturbance: tuple[float, float]
    ratios: np.ndarray
    inputs: Any
    digest: str


def _range(v, where, lo=-math.inf, positive=False) -> tuple[float, float]:
    if isinstance(v, (int, float)) and not isinstance(v, bool):
        v = [v, v]
    if not (isinstance(v, list) and len(v) == 2 and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v)):
        raise ScenarioError(f"expected [min, max] (two numbers) or one number, got {v!r}", where)
    a, b = float(v[0]), float(v[1])
    if not (math.isfinite(a) and math.isfinite(b)) or a > b:
        raise ScenarioError(f"expected finite min <= max, got {v!r}", where)
    if a < lo or (positive and a <= 0):
        raise ScenarioError(f"must be {'> 0' if positive else f'>= {lo}'}, got {v!r}", where)
    return a, b


def _choices(v, allowed, where) -> list[str]:
    if not isinstance(v, list) or not v or any(x not in allowed for x in v):
        raise ScenarioError(f"expected a non-empty list of {sorted(allowed)}, got {v!r}", where)
    return list(v)


def parse_spec(doc: Any, model, source: str = "<spec>") -> Spec:
    """A spec document (format ``apo_ros/montecarlo/1``) for ``model``; missing fields take
    ``DEFAULT_SPEC``'s values. Raises ScenarioError naming the file and field."""
    if doc is None:
        doc = {}
    if not isinstance(doc, dict):
        raise ScenarioError("a spec file is a YAML mapping", source)

    def w(field_name):
        return f"{source}: {field_name}"

    fmt = doc.get("format", SPEC_FORMAT)
    if fmt != SPEC_FORMAT:
        raise ScenarioError(f"unsupported format {fmt!r}, expected {SPEC_FORMAT!r}", w("format"))
    known = set(DEFAULT_SPEC) | {"inputs"}
    extra = sorted(set(map(str, doc)) - known)
    if extra:
        raise ScenarioError(f"unknown field (fields: {sorted(known)})", w(extra[0]))
    full = json.loads(json.dumps(DEFAULT_SPEC))
    for k, v in doc.items():
        if isinstance(v, dict) and isinstance(full.get(k), dict):
            sub_extra = sorted(set(map(str, v)) - set(full[k]) - ({"actuators"} if k == "faults" else set()))
            if sub_extra:
                raise ScenarioError(f"unknown field (fields: {sorted(full[k])})", w(f"{k}.{sub_extra[0]}"))
            full[k].update(v)
        else:
            full[k] = v
    seed = full["seed"]
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ScenarioError(f"expected a non-negative integer, got {seed!r}", w("seed"))
    duration = _range(full["duration"], w("duration"), positive=True)[0]
    rate = _range(full["rate"], w("rate"), positive=True)[0]
    if duration * rate > 1e7:
        raise ScenarioError("more than 1e7 samples per run", w("duration"))
    if duration <= START_SETTLE + 0.5:
        raise ScenarioError(f"a run must be longer than {START_SETTLE + 0.5} s (the first {START_SETTLE} s "
                            "are the observer's start-up and never counted)", w("duration"))
    fff = full["fault_free_fraction"]
    if isinstance(fff, bool) or not isinstance(fff, (int, float)) or not 0 <= fff <= 1:
        raise ScenarioError(f"expected a number in [0, 1], got {fff!r}", w("fault_free_fraction"))
    th, fl = full["theta"], full["faults"]
    if not isinstance(th, dict) or not isinstance(fl, dict):
        raise ScenarioError("expected a mapping", w("theta" if not isinstance(th, dict) else "faults"))
    kinds = _choices(th["kinds"], {"sine", "step", "ramp", "constant"}, w("theta.kinds"))
    fill = _range(th["fill"], w("theta.fill"), positive=True)[0]
    if fill > 1:
        raise ScenarioError(f"must be in (0, 1], got {fill}", w("theta.fill"))
    labels = list(model.labels.faults)
    acts = fl.get("actuators", labels)
    if not isinstance(acts, list) or not acts or any(a not in labels for a in acts):
        raise ScenarioError(f"expected a non-empty list of the model's fault channels {labels}, got {acts!r}",
                            w("faults.actuators"))
    onset = _range(fl["onset"], w("faults.onset"), lo=0.0)
    fdur = _range(fl["duration"], w("faults.duration"), positive=True)
    if onset[1] >= duration:
        raise ScenarioError(f"the latest onset ({onset[1]} s) is not inside a run ({duration} s)", w("faults.onset"))
    thr = full["thresholds"]
    if not isinstance(thr, dict):
        raise ScenarioError("expected {min_ratio, max_ratio, count}", w("thresholds"))
    lo_r, hi_r = _range([thr["min_ratio"], thr["max_ratio"]], w("thresholds.min_ratio"), positive=True)
    count = thr["count"]
    if isinstance(count, bool) or not isinstance(count, int) or not 2 <= count <= 400:
        raise ScenarioError(f"expected an integer in [2, 400], got {count!r}", w("thresholds.count"))
    ratios = np.unique(np.concatenate([np.geomspace(lo_r, hi_r, count), [1.0]]))  # the gains' own always in
    inputs = full.get("inputs")
    digest = hashlib.sha256(json.dumps(full, sort_keys=True).encode()).hexdigest()
    return Spec(full, seed, duration, rate, float(fff), kinds, _range(th["omega"], w("theta.omega"), positive=True),
                fill, [labels.index(a) for a in acts], _choices(fl["shapes"], {"step", "ramp", "sine"}, w("faults.shapes")),
                onset, fdur, _amplitudes(fl["amplitude"], labels, w("faults.amplitude")),
                _range(fl["omega"], w("faults.omega"), positive=True), _range(full["noise_std"], w("noise_std"), lo=0.0),
                _range(full["disturbance"], w("disturbance"), lo=0.0), ratios, inputs, digest)


def _amplitudes(v, labels: list[str], where: str) -> list[tuple[float, float]]:
    """faults.amplitude: one [lo, hi] for every channel, or {label: [lo, hi]} (channels not named
    keep the default range): each channel's faults in its own units."""
    if not isinstance(v, dict):
        return [_range(v, where, positive=True)] * len(labels)
    unknown = [k for k in v if k not in labels]
    if unknown:
        raise ScenarioError(f"{unknown[0]!r} is not a fault channel {labels}", where)
    default = _range(DEFAULT_SPEC["faults"]["amplitude"], where, positive=True)
    return [_range(v[lab], f"{where}.{lab}", positive=True) if lab in v else default for lab in labels]


def load_spec(path: str | Path | None, model) -> Spec:
    """A spec file, or the defaults when ``path`` is None."""
    from ..files import load_yaml

    if path is None:
        return parse_spec({}, model, "<default spec>")
    return parse_spec(load_yaml(path, ScenarioError), model, str(path))


# -- one run --------------------------------------------------------------------------------------
@dataclass
class RunDraw:
    """What run ``index`` drew (``channel`` -1: fault-free)."""

    index: int
    scenario_seed: int
    channel: int
    shape: str
    onset: float
    duration: float
    amplitude: float
    omega: float
    noise_std: float
    d_amplitude: float
    theta: list


def _uniform(rng, r):
    return float(r[0]) if r[0] == r[1] else float(rng.uniform(r[0], r[1]))


def _log_uniform(rng, r):
    return float(r[0]) if r[0] == r[1] else float(np.exp(rng.uniform(np.log(r[0]), np.log(r[1]))))


def draw_run(spec: Spec, model, index: int) -> RunDraw:
    """Run ``index``'s random choices, from ``SeedSequence([spec.seed, index])`` only."""
    rng = np.random.default_rng(np.random.SeedSequence([spec.seed, index]))
    theta = []
    for q in model.parameters:
        mid, half = (q.lo + q.hi) / 2, (q.hi - q.lo) / 2 * spec.theta_fill
        kind = spec.theta_kinds[int(rng.integers(len(spec.theta_kinds)))]
        v0, v1 = (float(x) for x in rng.uniform(mid - half, mid + half, 2))
        if kind == "sine":
            amp = half * float(rng.uniform(0.3, 1.0))
            off = mid + float(rng.uniform(-1, 1)) * (half - amp)
            terms = [{"sine": {"amplitude": amp, "omega": _log_uniform(rng, spec.theta_omega),
                               "phase": float(rng.uniform(0, 2 * np.pi)), "offset": off}}]
        elif kind == "step":
            terms = [{"constant": v0}, {"step": {"time": float(rng.uniform(0, spec.duration)), "value": v1 - v0}}]
        elif kind == "ramp":
            terms = [{"constant": v0}, {"ramp": {"start": 0.0, "slope": (v1 - v0) / spec.duration, "stop": spec.duration}}]
        else:
            terms = [{"constant": v0}]
        theta.append(terms)
    faulty = bool(rng.uniform() >= spec.fault_free_fraction)
    channel = spec.actuators[int(rng.integers(len(spec.actuators)))] if faulty else -1
    shape = spec.shapes[int(rng.integers(len(spec.shapes)))]
    onset = _uniform(rng, spec.onset)
    dur = min(_uniform(rng, spec.fault_duration), spec.duration - onset)
    amp = _log_uniform(rng, spec.amplitude[max(channel, 0)]) * (1.0 if rng.uniform() < 0.5 else -1.0)
    omega = _log_uniform(rng, spec.fault_omega)
    noise = _uniform(rng, spec.noise_std)
    d_amp = _uniform(rng, spec.disturbance)
    sc_seed = int(rng.integers(0, 2**31 - 1))
    if not faulty:
        shape, onset, dur, amp, omega = "none", 0.0, 0.0, 0.0, 0.0
    elif shape != "sine":
        omega = 0.0
    return RunDraw(index, sc_seed, channel, shape, onset, dur, amp, omega, noise, d_amp, theta)


def scenario_document(spec: Spec, model, draw: RunDraw) -> dict:
    """The scenario file (format ``apo_ros/scenario/1``) of a run."""
    from ..sim.scenario import SCENARIO_FORMAT, default_scenario

    lab = model.labels
    doc: dict[str, Any] = {"format": SCENARIO_FORMAT, "name": f"mc{draw.index}", "duration": spec.duration,
                           "rate": spec.rate, "seed": draw.scenario_seed,
                           "theta": {q.name: terms for q, terms in zip(model.parameters, draw.theta)},
                           "disturbance": {"amplitude": draw.d_amplitude}, "noise": {"std": draw.noise_std}}
    if spec.inputs is not None:
        doc["inputs"] = spec.inputs
    else:  # the model's default scenario's inputs
        sc = default_scenario(model)
        doc["inputs"] = {lab.inputs[j]: [{k: dict(v) if k != "constant" else v["value"]} for k, v in s.terms]
                         for j, s in enumerate(sc.inputs)}
    if draw.channel >= 0:
        a, t0, t1 = draw.amplitude, draw.onset, draw.onset + draw.duration
        if draw.shape == "step":
            sig = [{"constant": a}]
        elif draw.shape == "ramp":
            sig = [{"ramp": {"start": t0, "slope": a / max(draw.duration, 1e-9)}}]
        else:
            sig = [{"sine": {"amplitude": a, "omega": draw.omega, "phase": -draw.omega * t0}}]
        doc["faults"] = {lab.faults[draw.channel]: [{"start": t0, "end": t1, "signal": sig}]}
    return doc


@dataclass
class McTask:
    """A chunk of runs for a worker: the model, gains and spec travel with it as text/data."""

    model_doc: dict
    gains_text: str
    spec_doc: dict
    indices: list[int]


def _run_one(spec: Spec, model, gf, draw: RunDraw) -> dict:
    from ..core.evaluator import DetectionSettings, ResidualEvaluator
    from ..core.observer import ObserverCore
    from ..sim.metrics import compute_metrics
    from ..sim.scenario import run_plant, scenario_from_dict
    from ..sim.simulation import channel_names, require_finite

    sc = scenario_from_dict(scenario_document(spec, model, draw), model, f"run {draw.index}")
    rec = run_plant(model, sc)
    g = gf.gains
    x_hat, _, f_hat = ObserverCore(g, gf.runtime.discretization, gf.runtime.reset_after).run_batch(
        rec.t_ns, rec.u, rec.y, rec.theta)
    require_finite(f"run {draw.index}", g, rec, x_hat, f_hat, gf.detection, sc)
    base = np.asarray(gf.detection.threshold, float)
    t = rec.t
    labels = channel_names(g.labels["faults"])
    K, p = len(spec.ratios), g.pf
    detected = np.zeros(K, bool)
    delay = np.full(K, np.nan)
    false = np.zeros((K, p), np.int64)
    iso = np.zeros(K, bool)
    rmse = f_rms = math.nan
    eps = None
    for k, ratio in enumerate(spec.ratios):
        det: DetectionSettings = replace(gf.detection, threshold=tuple(float(x) for x in ratio * base))
        flags, eps = ResidualEvaluator(det).run(rec.t_ns, f_hat)  # ε is the same for every k: the stored signal
        met = compute_metrics(t, rec.f, f_hat, sc.windows, flags, labels=labels)
        false[k] = met.false_alarms
        if met.faults:
            fm = met.faults[0]
            rmse, f_rms = fm.rmse, fm.f_rms
            detected[k] = fm.detection_delay is not None
            delay[k] = fm.detection_delay if fm.detection_delay is not None else np.nan
            iso[k] = bool(np.delete(met.isolation_errors, fm.channel).sum() > 0)
    free = t >= START_SETTLE  # the stretch compute_metrics counts false alarms in, for a fault-free run
    for _, a, b in sc.windows:
        free &= ~((t >= a) & (t <= b + 1.0))
    peak = np.abs(eps[free]).max(axis=0) if free.any() else np.full(p, np.nan)
    return dict(vars(draw), theta=json.dumps(draw.theta), rmse=rmse, f_rms=f_rms, detected=detected, delay=delay,
                false_alarms=false, isolation=iso, free_seconds=float(free.sum()) / spec.rate, eps_peak=peak)


def run_chunk(task: McTask) -> list[dict]:
    """The runs of one task (a worker's job); a run that fails gives ``{"index", "error"}``."""
    from ..core.model import model_from_dict
    from ..errors import ApoError, DesignError
    from ..io.gains import load_gains_text

    model = model_from_dict(task.model_doc, "<model>")
    gf = load_gains_text(task.gains_text, "<gains>")
    spec = parse_spec(task.spec_doc, model, "<spec>")
    out = []
    for i in task.indices:
        try:
            out.append(_run_one(spec, model, gf, draw_run(spec, model, i)))
        except DesignError as exc:  # diverged: no statistic may come of it
            out.append({"index": i, "error": str(exc), "diverged": True})
        except ApoError as exc:
            out.append({"index": i, "error": str(exc)})
    return out


# -- the analysis ---------------------------------------------------------------------------------
def poisson_ci(k: int, exposure: float, level: float = CI_LEVEL) -> tuple[float, float]:
    """Exact (Garwood) confidence interval of a Poisson rate: k events in ``exposure``."""
    from scipy.stats import chi2

    a = 1 - level
    lo = chi2.ppf(a / 2, 2 * k) / 2 / exposure if k > 0 else 0.0
    hi = chi2.ppf(1 - a / 2, 2 * k + 2) / 2 / exposure
    return float(lo), float(hi)


def binomial_ci(k: int, n: int, level: float = CI_LEVEL) -> tuple[float, float]:
    """Clopper-Pearson interval of a proportion k / n."""
    from scipy.stats import beta

    if n == 0:
        return math.nan, math.nan
    a = 1 - level
    lo = beta.ppf(a / 2, k, n - k + 1) if k > 0 else 0.0
    hi = beta.ppf(1 - a / 2, k + 1, n - k) if k < n else 1.0
    return float(lo), float(hi)


@dataclass
class ActuatorSummary:
    """Per actuator: the ROC over the threshold grid (``thresholds`` [input units], detection
    probability ``pd`` with its Clopper-Pearson interval, false alarms per hour ``fa_per_hour``
    with its Poisson interval), and at the gains' threshold the delay quantiles [s], the
    isolation rate and the f_hat RMSE quantiles [input units] of its fault runs."""

    label: str
    fault_runs: int
    thresholds: np.ndarray
    pd: np.ndarray
    pd_ci: np.ndarray  # (K, 2)
    false_alarms: np.ndarray  # (K,) counts over the fault-free runs
    fa_per_hour: np.ndarray
    fa_ci: np.ndarray  # (K, 2)
    delay_quantiles: dict
    isolation_rate: float
    rmse_quantiles: dict


@dataclass
class MonteCarloResult:
    """``runs`` (one dict per run, by index), ``actuators`` (ActuatorSummary each), the fault-free
    hours the false alarms are counted over, the files written, the chosen thresholds (with
    ``target``), how it ran and its wall time [s]."""

    runs: list[dict]
    actuators: list[ActuatorSummary]
    fault_free_hours: float
    files: list[Path]
    spec: Spec
    engine: EngineInfo | None
    seconds: float
    chosen: dict | None = None
    failed: list[dict] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)


QUANTILES = (0.5, 0.9, 0.99)


def _quantiles(x) -> dict:
    x = np.asarray([v for v in x if np.isfinite(v)], float)
    return {f"p{int(q * 100)}": (float(np.quantile(x, q)) if x.size else None) for q in QUANTILES}


def summarise(runs: list[dict], spec: Spec, base: np.ndarray, labels: list[str]) -> tuple[list[ActuatorSummary], float]:
    """Per-actuator ROC and statistics from the runs' outcomes over the threshold grid."""
    k1 = int(np.flatnonzero(spec.ratios == 1.0)[0])
    ff = [r for r in runs if r["channel"] < 0]
    hours = sum(r["free_seconds"] for r in ff) / 3600.0
    out = []
    for j, lab in enumerate(labels):
        fr = [r for r in runs if r["channel"] == j]
        n = len(fr)
        det = np.array([r["detected"] for r in fr]).reshape(n, -1).sum(axis=0) if n else np.zeros(len(spec.ratios))
        pd = det / n if n else np.full(len(spec.ratios), np.nan)
        pd_ci = np.array([binomial_ci(int(k), n) for k in det])
        fa = np.array([r["false_alarms"][:, j] for r in ff]).reshape(len(ff), -1).sum(axis=0) if ff \
            else np.zeros(len(spec.ratios), int)
        rate = fa / hours if hours > 0 else np.full(len(spec.ratios), np.nan)
        fa_ci = np.array([poisson_ci(int(k), hours) if hours > 0 else (math.nan, math.nan) for k in fa])
        delays = [r["delay"][k1] for r in fr]
        iso = float(np.mean([r["isolation"][k1] for r in fr])) if n else math.nan
        out.append(ActuatorSummary(lab, n, spec.ratios * base[j], pd, pd_ci, fa, rate, fa_ci, _quantiles(delays), iso,
                                   _quantiles([r["rmse"] for r in fr])))
    return out, hours


def choose_thresholds(acts: list[ActuatorSummary], target: float) -> list[dict]:
    """Per actuator the lowest grid threshold from which on every higher one keeps the measured
    false-alarm rate at or below ``target`` [1/h], with its rate, interval and detection probability."""
    out = []
    for a in acts:
        ok = a.fa_per_hour <= target
        if not ok[-1]:
            raise GainsError(f"{a.label}: even the highest threshold of the grid ({a.thresholds[-1]:.4g}) gives "
                             f"{a.fa_per_hour[-1]:.3g} false alarms per hour > {target}: raise thresholds.max_ratio",
                             "--target-false-alarms")
        bad = np.flatnonzero(~ok)
        k = int(bad[-1]) + 1 if bad.size else 0
        out.append({"label": a.label, "threshold": float(a.thresholds[k]), "false_alarms": int(a.false_alarms[k]),
                    "fa_per_hour": float(a.fa_per_hour[k]), "fa_ci": [float(x) for x in a.fa_ci[k]],
                    "pd": float(a.pd[k]), "pd_ci": [float(x) for x in a.pd_ci[k]]})
    return out


# -- figures and files ----------------------------------------------------------------------------
def _figures(out: Path, acts: list[ActuatorSummary], runs: list[dict], labels: list[str], chosen) -> list[Path]:
    from ..sim.plots import _mpl, save_figure

    plt = _mpl()
    files = []
    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    for a in acts:  # from the threshold with the most alarms up: below it a flag never falls and counts once
        k = int(np.argmax(a.fa_per_hour))
        x = np.maximum(a.fa_per_hour[k:], 1e-2)
        ax.plot(x, a.pd[k:], ".-", label=f"{a.label} ({a.fault_runs} fault runs)")
    for a, c in zip(acts, chosen or []):
        ax.plot([max(c["fa_per_hour"], 1e-2)], [c["pd"]], "o", color="k")
    ax.set_xscale("log")
    ax.set_xlabel("false alarms per hour (fault-free runs; 0 drawn at 0.01)")
    ax.set_ylabel("detection probability")
    ax.set_title("ROC: detection probability vs false-alarm rate as the threshold varies")
    ax.set_ylim(-0.02, 1.02)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    files.append(out / "roc.png")
    save_figure(plt, fig, files[-1])  # atomically
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    for j, lab in enumerate(labels):
        d = [r["delay_at_gains"] * 1e3 for r in runs if r["channel"] == j and np.isfinite(r["delay_at_gains"])]
        if d:
            ax.hist(d, bins=30, alpha=0.6, label=lab)
    ax.set_xlabel("detection delay at the gains' thresholds [ms]")
    ax.set_ylabel("runs")
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=8)
    fig.tight_layout()
    files.append(out / "delay_hist.png")
    save_figure(plt, fig, files[-1])  # atomically
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    for j, lab in enumerate(labels):
        pts = [(r["omega"], r["rmse"] / abs(r["amplitude"])) for r in runs
               if r["channel"] == j and r["shape"] == "sine" and np.isfinite(r["rmse"])]
        if pts:
            w, e = zip(*pts)
            ax.loglog(w, e, ".", label=lab)
    ax.set_xlabel("sine fault frequency [rad/s]")
    ax.set_ylabel("f_hat RMSE / fault amplitude")
    ax.grid(True, which="both", alpha=0.3)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=8)
    fig.tight_layout()
    files.append(out / "rmse_vs_frequency.png")
    save_figure(plt, fig, files[-1])  # atomically
    return files


RUN_COLUMNS = ["index", "scenario_seed", "channel", "label", "shape", "onset", "duration", "amplitude", "omega",
               "noise_std", "d_amplitude", "rmse", "f_rms", "detected_at_gains", "delay_at_gains",
               "isolation_at_gains", "false_alarms_at_gains", "free_seconds", "eps_peak", "theta"]


def _tables(out: Path, runs: list[dict], acts: list[ActuatorSummary], labels) -> list[Path]:
    import pyarrow as pa
    import pyarrow.csv as pcsv
    import pyarrow.parquet as pq

    from ..files import atomic_write_bytes

    rows = [{c: r[c] for c in RUN_COLUMNS} for r in runs]
    table = pa.Table.from_pylist(rows)
    buf = pa.BufferOutputStream()
    pq.write_table(table, buf)
    atomic_write_bytes(out / "runs.parquet", buf.getvalue().to_pybytes())
    roc = []
    for a in acts:
        for k in range(len(a.thresholds)):
            roc.append({"actuator": a.label, "threshold": float(a.thresholds[k]), "pd": float(a.pd[k]),
                        "pd_ci_lo": float(a.pd_ci[k, 0]), "pd_ci_hi": float(a.pd_ci[k, 1]),
                        "false_alarms": int(a.false_alarms[k]), "fa_per_hour": float(a.fa_per_hour[k]),
                        "fa_ci_lo": float(a.fa_ci[k, 0]), "fa_ci_hi": float(a.fa_ci[k, 1])})
    import io as _io

    sink = _io.BytesIO()
    pcsv.write_csv(pa.Table.from_pylist(roc), sink)
    atomic_write_bytes(out / "roc.csv", sink.getvalue())
    return [out / "runs.parquet", out / "roc.csv"]


def summary_table(res: MonteCarloResult) -> str:
    """The per-actuator table at the gains' thresholds (markdown)."""
    k1 = int(np.flatnonzero(res.spec.ratios == 1.0)[0])
    n_ff = sum(r["channel"] < 0 for r in res.runs)

    def ms(v):
        return "-" if v is None else f"{v * 1e3:.1f}"

    def num(v, spec=".4f"):
        return "-" if v is None or not np.isfinite(v) else format(v, spec)

    lines = [f"{len(res.runs)} runs x {res.spec.duration:g} s at {res.spec.rate:g} Hz ({n_ff} fault-free, "
             f"{res.fault_free_hours:.3f} h counted for false alarms); spec sha256 {res.spec.digest[:12]}", "",
             "| actuator | fault runs | threshold | P(detect) [95 % CI] | false alarms/h [95 % CI] | delay p50/p90/p99 [ms] "
             "| isolation errors | f_hat RMSE p50/p90 |",
             "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    for a in res.actuators:
        d, e = a.delay_quantiles, a.rmse_quantiles
        lines.append(f"| {a.label} | {a.fault_runs} | {a.thresholds[k1]:.4g} | {num(a.pd[k1], '.3f')} "
                     f"[{num(a.pd_ci[k1, 0], '.3f')}, {num(a.pd_ci[k1, 1], '.3f')}] | {num(a.fa_per_hour[k1], '.3g')} "
                     f"[{num(a.fa_ci[k1, 0], '.3g')}, {num(a.fa_ci[k1, 1], '.3g')}] | {ms(d['p50'])}/{ms(d['p90'])}/"
                     f"{ms(d['p99'])} | {num(a.isolation_rate, '.1%')} | {num(e['p50'])}/{num(e['p90'])} |")
    if res.chosen:
        lines += ["", f"Thresholds for at most {res.chosen['target']:g} false alarms per hour:", "",
                  "| actuator | threshold | false alarms/h [95 % CI] | P(detect) [95 % CI] |", "| --- | --- | --- | --- |"]
        for c in res.chosen["actuators"]:
            lines.append(f"| {c['label']} | {c['threshold']:.4g} | {c['fa_per_hour']:.3g} [{c['fa_ci'][0]:.3g}, "
                         f"{c['fa_ci'][1]:.3g}] | {c['pd']:.3f} [{c['pd_ci'][0]:.3f}, {c['pd_ci'][1]:.3f}] |")
    return "\n".join(lines)


def run_montecarlo(model_path: str | Path, gains_path: str | Path, runs: int, out: str | Path,
                   spec_path: str | Path | None = None, target_false_alarms: float | None = None,
                   gains_out: str | Path | None = None, engine: str = "auto", address: str | None = None,
                   workers: int | None = None, chunk: int | None = None, figures: bool = True,
                   progress=None) -> MonteCarloResult:
    """N randomised runs of a design, their ROC and statistics per actuator, into ``out``.

    Parameters
    ----------
    model_path, gains_path : str or Path
        The plant model and the gains file designed for it (with ``detection.threshold``: the
        base of the threshold grid).
    runs : int
        How many runs (indices 0 .. runs - 1).
    out : str or Path
        Folder for ``runs.parquet``, ``roc.csv``, ``summary.md``, ``summary.json`` and the figures.
    spec_path : str or Path, optional
        The spec file (docs/fleet.md#the-spec-file); default ``DEFAULT_SPEC``.
    target_false_alarms : float, optional
        [1/h] choose per actuator the threshold for at most this rate, and write a copy of the
        gains with it (``gains_out``, default ``out/gains_<rate>fa.yaml``), provenance in its header.
    engine, address, workers
        Where the runs go (jobs/engine.py).
    chunk : int, optional
        Runs per task (default: about four tasks per worker).
    figures : bool
        Draw roc.png, delay_hist.png and rmse_vs_frequency.png.
    progress : callable(done, total), optional
        Runs finished so far and in all.

    Returns
    -------
    MonteCarloResult
    """
    from ..core.model import load_model
    from ..errors import ParameterError
    from ..files import atomic_write_text, load_yaml
    from ..io.gains import load_gains, require_model_match, write_gains
    from ..sim.simulation import channel_names

    t0 = time.perf_counter()
    if runs < 1:
        raise ParameterError(f"must be >= 1, got {runs}", "--runs")
    if target_false_alarms is not None and not (math.isfinite(target_false_alarms) and target_false_alarms >= 0):
        raise ParameterError(f"must be a rate >= 0 [1/h], got {target_false_alarms}", "--target-false-alarms")
    model = load_model(model_path)
    gf = load_gains(gains_path)
    require_model_match(gf, model, str(gains_path))
    if gf.detection is None:
        raise GainsError("the gains file has no detection thresholds (the base of the ROC's threshold grid); "
                         "design it with --calibrate", f"{gains_path}: detection.threshold")
    spec = load_spec(spec_path, model)
    model_doc = load_yaml(model_path)
    gains_text = Path(gains_path).read_text(encoding="utf-8")
    from .engine import default_workers

    n_workers = workers or default_workers()
    size = chunk or max(1, min(50, math.ceil(runs / (4 * n_workers))))
    tasks = [McTask(model_doc, gains_text, spec.doc, list(range(a, min(a + size, runs)))) for a in range(0, runs, size)]
    results: dict[int, dict] = {}
    failed = []
    info: list[EngineInfo] = []
    if progress is not None:
        progress(0, runs)
    for i, res in run_tasks(run_chunk, tasks, engine, address, workers, info):
        if isinstance(res, TaskFailure):
            failed += [{"index": k, "error": res.error} for k in tasks[i].indices]
            continue
        for r in res:
            if "error" in r:
                failed.append(r)
            else:
                results[r["index"]] = r
        if progress is not None:
            progress(len(results) + len(failed), runs)
    diverged = [f for f in failed if f.get("diverged")]
    if diverged:  # an estimate that diverged is an error, never a statistic: nothing is written
        raise DesignError(f"the observer diverged in {len(diverged)} of {runs} runs, e.g. {diverged[0]['error']}",
                          f"montecarlo {gains_path}")
    if not results:
        raise ParameterError(f"every run failed, e.g. run {failed[0]['index']}: {failed[0]['error']}", "--runs")
    labels = list(model.labels.faults)
    names = channel_names(labels)
    k1 = int(np.flatnonzero(spec.ratios == 1.0)[0])
    ordered = [results[k] for k in sorted(results)]
    for r in ordered:
        r["label"] = labels[r["channel"]] if r["channel"] >= 0 else ""
        r["detected_at_gains"] = bool(r["detected"][k1])
        r["delay_at_gains"] = float(r["delay"][k1])
        r["isolation_at_gains"] = bool(r["isolation"][k1])
        r["false_alarms_at_gains"] = int(r["false_alarms"][k1].sum())
        r["eps_peak"] = [float(x) for x in r["eps_peak"]]
    base = np.asarray(gf.detection.threshold, float)
    acts, hours = summarise(ordered, spec, base, names)
    outdir = Path(out)
    outdir.mkdir(parents=True, exist_ok=True)
    res = MonteCarloResult(ordered, acts, hours, [], spec, info[0] if info else None, 0.0, None, failed)
    if target_false_alarms is not None:
        if hours <= 0:
            raise ParameterError("no fault-free run to count false alarms on: set fault_free_fraction > 0",
                                 "--target-false-alarms")
        floor = poisson_ci(0, hours)[1]  # what zero false alarms in these hours still allows
        if floor > target_false_alarms:
            need = poisson_ci(0, 1.0)[1] / max(target_false_alarms, 1e-300)
            res.warnings.append(
                f"{hours:.3g} fault-free hours cannot show {target_false_alarms:g} false alarms per hour: with none "
                f"at all the {int(CI_LEVEL * 100)} % interval is still [0, {floor:.3g}]/h - the thresholds chosen "
                f"are not supported by the data; run at least {need:.3g} fault-free hours (more --runs, a longer "
                "duration or a larger fault_free_fraction)")
        chosen = choose_thresholds(acts, target_false_alarms)
        res.chosen = {"target": target_false_alarms, "actuators": chosen}
        path = Path(gains_out) if gains_out else outdir / f"gains_{target_false_alarms:g}fa.yaml"
        new = replace(gf, detection=replace(gf.detection, threshold=tuple(c["threshold"] for c in chosen)))
        header = "\n".join([
            f"apo_ros gains: a copy of {gains_path} with detection.threshold chosen by montecarlo for at most "
            f"{target_false_alarms:g} false alarms per hour (fault-free operation).",
            f"Provenance: {len(ordered)} runs ({sum(r['channel'] < 0 for r in ordered)} fault-free, {hours:.4f} h counted) "
            f"of spec sha256 {spec.digest} (seed {spec.seed}), model {model_path}, gains {gains_path}.",
        ] + [f"{c['label']}: threshold {c['threshold']:.6g}: {c['false_alarms']} false alarms = {c['fa_per_hour']:.4g}/h, "
             f"{int(CI_LEVEL * 100)} % CI [{c['fa_ci'][0]:.4g}, {c['fa_ci'][1]:.4g}]/h (Poisson, exact); detection "
             f"probability {c['pd']:.4f}, CI [{c['pd_ci'][0]:.4f}, {c['pd_ci'][1]:.4f}] (Clopper-Pearson)"
             for c in chosen])
        write_gains(path, new, header)
        res.chosen["gains"] = str(path)
        res.files.append(path)
    res.files += _tables(outdir, ordered, acts, names)
    if figures and ordered:
        res.files += _figures(outdir, acts, ordered, names, res.chosen["actuators"] if res.chosen else None)
    res.seconds = time.perf_counter() - t0
    summary = {"runs": len(ordered), "failed": failed, "warnings": res.warnings, "spec": spec.doc, "spec_sha256": spec.digest,
               "fault_free_hours": hours, "chosen": res.chosen,
               "actuators": [{"label": a.label, "fault_runs": a.fault_runs, "delay_quantiles_s": a.delay_quantiles,
                              "isolation_rate": a.isolation_rate, "rmse_quantiles": a.rmse_quantiles,
                              "threshold_at_gains": float(a.thresholds[k1]), "pd_at_gains": float(a.pd[k1]),
                              "fa_per_hour_at_gains": float(a.fa_per_hour[k1])} for a in acts]}
    atomic_write_text(outdir / "summary.json", json.dumps(summary, indent=1, default=float, allow_nan=True))
    atomic_write_text(outdir / "summary.md", summary_table(res) + "\n")
    res.files += [outdir / "summary.json", outdir / "summary.md"]
    return res


# -- checking a design against its specification ------------------------------------------------------
CHECK_SETTLE = 3.0  # [s] a check run's fault starts here (the start-up's 2 s and the warm-up behind it)


@dataclass
class SizeCheck:
    """Steps of one size on one channel: flagged within the window in ``hits`` of ``runs``, with
    its Clopper-Pearson interval; ``predicted`` the analytic probability (core.detectability),
    least and largest over the vertices; ``wrong`` runs in which another flag rose too."""

    size: float
    what: str
    runs: int
    hits: int
    ci: tuple[float, float]
    predicted: tuple[float, float]
    wrong: int
    target: float | None  # the probability the size must reach (the --detect size), None for a probe

    @property
    def probability(self) -> float:
        return self.hits / self.runs if self.runs else math.nan


@dataclass
class ChannelCheck:
    """One fault channel of ``check_design``: the false alarms counted over the fault-free hours
    (rate and exact Poisson interval) against the rate the thresholds were set for, and the
    detection of steps of the sizes checked."""

    label: str
    threshold: float
    target_rate: float
    false_alarms: int
    hours: float
    rate: float
    rate_ci: tuple[float, float]
    sizes: list

    @property
    def rate_verdict(self) -> str:
        """'within' (the interval holds the target), 'below' (under it by at most 3x: the
        evaluator's hysteresis merges crossings), 'far below', or 'ABOVE'."""
        lo, hi = self.rate_ci
        if lo <= self.target_rate <= hi:
            return "within"
        if hi < self.target_rate:
            return "below" if hi >= self.target_rate / 3 else "far below"
        return "ABOVE"

    def line(self, window: float) -> str:
        lo, hi = self.rate_ci
        parts = [f"{self.label}: {self.false_alarms} false alarms in {self.hours:.3g} h = {self.rate:.3g}/h "
                 f"[{lo:.3g}, {hi:.3g}] (95 %) at threshold {self.threshold:.4g}, set for {self.target_rate:g}/h: "
                 + {"within": "the interval holds it", "below": "below it, by at most 3x",
                    "far below": "FAR BELOW it (more than 3x: the thresholds are conservative)",
                    "ABOVE": "ABOVE it"}[self.rate_verdict]]
        for s in self.sizes:
            verdict = "" if s.target is None else (
                f", spec {s.target:g}: {'met' if s.probability >= s.target else 'NOT MET'}")
            pred = (f"{s.predicted[0]:.2f}" if abs(s.predicted[1] - s.predicted[0]) < 0.005 else
                    f"{s.predicted[0]:.2f}-{s.predicted[1]:.2f} over the vertices")
            parts.append(f"steps of {s.size:.4g} ({s.what}) flagged within {window:g} s in {s.hits}/{s.runs} = "
                         f"{s.probability:.3f} [{s.ci[0]:.3f}, {s.ci[1]:.3f}], predicted {pred}{verdict}"
                         + (f"; another flag too in {s.wrong}" if s.wrong else ""))
        return "; ".join(parts)


@dataclass
class SpecCheckResult:
    """``check_design``: per channel a ChannelCheck; the window and sensor noise checked at, the
    files written and the wall time [s]."""

    channels: list
    window: float
    noise_std: float
    spec_doc: dict
    files: list
    seconds: float
    failed: list = field(default_factory=list)

    @property
    def met(self) -> bool:
        return all(c.rate_verdict in ("within", "below") and all(s.target is None or s.probability >= s.target
                                                                 for s in c.sizes) for c in self.channels)

    def text(self) -> str:
        head = (f"check against the design's specification (sensor noise {self.noise_std:g}, no disturbance, "
                f"theta moving as in the spec file; detection: the channel's own flag within {self.window:g} s "
                "of the step):")
        return "\n".join([head] + ["  " + c.line(self.window) for c in self.channels]
                         + [f"  specification {'met' if self.met else 'NOT MET'}"])


def _check_docs(spec: Spec, hours: float, runs: int, sizes: list[list[float]], labels: list[str], window: float,
                noise: float) -> list[tuple[dict, int, int, float]]:
    """(spec document, runs, channel (-1: fault-free), size) of each batch of check runs."""
    base = json.loads(json.dumps(spec.doc))
    base.update(noise_std=[noise, noise], disturbance=[0.0, 0.0], thresholds={"min_ratio": 1.0, "max_ratio": 1.0,
                                                                             "count": 2})
    free = dict(base, fault_free_fraction=1.0)
    n_free = max(1, math.ceil(hours * 3600.0 / (spec.duration - START_SETTLE)))
    out = [(free, n_free, -1, 0.0)]
    dur = CHECK_SETTLE + window + 1.5
    for j, lab in enumerate(labels):
        for size in sizes[j]:
            doc = dict(base, fault_free_fraction=0.0, duration=dur, seed=spec.seed + 7919 * (1 + len(out)))
            doc["faults"] = dict(base["faults"], actuators=[lab], shapes=["step"], onset=[CHECK_SETTLE, CHECK_SETTLE],
                                 duration=[window + 1.0, window + 1.0], amplitude={lab: [size, size]})
            out.append((doc, runs, j, size))
    return out


def check_design(model_path: str | Path, gains_path: str | Path, out: str | Path, runs: int = 200,
                 hours: float = 1.0, scales=(), spec_path: str | Path | None = None, engine: str = "auto",
                 address: str | None = None, workers: int | None = None, progress=None) -> SpecCheckResult:
    """Check a design against its specification by simulation (``montecarlo --check``).

    The gains file's provenance says what the design promised (``design.detectability``: the
    thresholds' false-alarm rate, the window and the smallest detectable fault per channel;
    ``design.spec``: the --detect size). Fault-free runs of the spec file (``spec_path`` or the
    built-in one; sensor noise that of the design, no disturbance) over ``hours`` count the false
    alarms per channel; per channel ``runs`` runs of a step of the --detect size, and of each
    ``scales`` x the smallest detectable fault, count how often the channel's flag rises within
    the window. Writes ``check.json`` and ``check.md`` into ``out``.

    Returns
    -------
    SpecCheckResult
    """
    from ..core.detectability import analyse_detectability
    from ..core.model import load_model
    from ..errors import ParameterError
    from ..io.files import atomic_write_text, load_yaml
    from ..io.gains import load_gains, require_model_match

    t0 = time.perf_counter()
    if runs < 1:
        raise ParameterError(f"must be >= 1, got {runs}", "--runs")
    if not (math.isfinite(hours) and hours > 0):
        raise ParameterError(f"must be > 0 hours, got {hours}", "--fault-free-hours")
    for s in scales:
        if not (math.isfinite(s) and s > 0):
            raise ParameterError(f"must be > 0, got {s}", "--check-scale")
    model = load_model(model_path)
    gf = load_gains(gains_path)
    require_model_match(gf, model, str(gains_path))
    prov = gf.provenance
    need = ["detectability.threshold", "detectability.window", "detectability.sensor_noise",
            "detectability.false_alarm_rate"]
    if gf.detection is None or any(k not in prov for k in need):
        raise GainsError("the gains file does not say what it was designed for (no design.detectability in its "
                         "provenance): design it again with this version", f"{gains_path}: design.detectability")
    noise = np.asarray(prov["detectability.sensor_noise"], float)
    if np.ptp(noise) > 0:
        raise ParameterError(f"the design states one sensor noise per output ({noise.tolist()}); the check runs one "
                             "std for every output", f"{gains_path}: design.detectability.sensor_noise")
    spec = load_spec(spec_path, model)
    labels = list(model.labels.faults)
    pf = len(labels)
    window = float(prov["detectability.window"])
    if spec.rate != gf.runtime.verified_rate and gf.runtime.verified_rate:
        spec = parse_spec(dict(spec.doc, rate=gf.runtime.verified_rate), model, "<spec at the design's rate>")
    det = analyse_detectability(model, gf.gains, spec.rate, float(noise[0]), prov["detectability.false_alarm_rate"],
                                window, gf.detection.filter_tau, gf.runtime.discretization,
                                thresholds=gf.detection.threshold)
    want = np.broadcast_to(np.asarray(prov.get("spec.detect", [np.inf]), float), (pf,))
    smallest = det.smallest
    sizes, whats, targets = [], [], []
    for j in range(pf):
        s_j, w_j, t_j = [], [], []
        if np.isfinite(want[j]):
            s_j.append(float(want[j]))
            w_j.append("the --detect size")
            t_j.append(det.probability)
        for k in scales:
            if np.isfinite(smallest[j]):
                s_j.append(float(k * smallest[j]))
                w_j.append(f"{k:g} x the smallest detectable {smallest[j]:.4g}")
                t_j.append(None)
        sizes.append(s_j)
        whats.append(w_j)
        targets.append(t_j)
    docs = _check_docs(spec, hours, runs, sizes, labels, window, float(noise[0]))
    model_doc = load_yaml(model_path)
    gains_text = Path(gains_path).read_text(encoding="utf-8")
    from .engine import default_workers

    n_workers = workers or default_workers()
    tasks, owner = [], []
    for b, (doc, n, _, _) in enumerate(docs):
        size = max(1, min(50, math.ceil(n / (4 * n_workers))))
        for a in range(0, n, size):
            tasks.append(McTask(model_doc, gains_text, doc, list(range(a, min(a + size, n)))))
            owner.append(b)
    total = sum(n for _, n, _, _ in docs)
    results: list[list[dict]] = [[] for _ in docs]
    failed: list[dict] = []
    done = 0
    if progress is not None:
        progress(0, total)
    for i, res in run_tasks(run_chunk, tasks, engine, address, workers, []):
        if isinstance(res, TaskFailure):
            failed += [{"index": k, "error": res.error} for k in tasks[i].indices]
        else:
            for r in res:
                (failed if "error" in r else results[owner[i]]).append(r)
        done += len(tasks[i].indices)
        if progress is not None:
            progress(done, total)
    diverged = [f for f in failed if f.get("diverged")]
    if diverged:
        raise DesignError(f"the observer diverged in {len(diverged)} runs, e.g. {diverged[0]['error']}",
                          f"montecarlo --check {gains_path}")
    ff = results[0]
    hrs = sum(r["free_seconds"] for r in ff) / 3600.0
    chans = []
    for j, lab in enumerate(labels):
        fa = int(sum(int(np.asarray(r["false_alarms"])[0, j]) for r in ff))
        checks = []
        for b, (_, n, ch, size) in enumerate(docs):
            if ch != j:
                continue
            rs = results[b]
            hits = sum(1 for r in rs if np.isfinite(r["delay"][0]) and r["delay"][0] <= window + 1e-9)
            wrong = sum(1 for r in rs if bool(r["isolation"][0]))
            k = sizes[j].index(size)
            checks.append(SizeCheck(size, whats[j][k], len(rs), hits, binomial_ci(hits, len(rs)),
                                    det.probability_of(size, j), wrong, targets[j][k]))
        chans.append(ChannelCheck(lab, float(gf.detection.threshold[j]),
                                  float(np.broadcast_to(prov["detectability.false_alarm_rate"], (pf,))[j]), fa, hrs,
                                  fa / hrs if hrs > 0 else math.nan, poisson_ci(fa, hrs) if hrs > 0 else (0.0, math.inf),
                                  checks))
    res = SpecCheckResult(chans, window, float(noise[0]), docs[0][0], [], 0.0, failed)
    outdir = Path(out)
    outdir.mkdir(parents=True, exist_ok=True)
    res.seconds = time.perf_counter() - t0
    rec = {"gains": str(gains_path), "model": str(model_path), "window": window, "noise_std": res.noise_std,
           "fault_free_hours": hrs, "met": res.met, "seconds": res.seconds, "failed": failed,
           "channels": [{"label": c.label, "threshold": c.threshold, "target_rate": c.target_rate,
                         "false_alarms": c.false_alarms, "rate": c.rate, "rate_ci": list(c.rate_ci),
                         "rate_verdict": c.rate_verdict,
                         "sizes": [{"size": s.size, "what": s.what, "runs": s.runs, "hits": s.hits,
                                    "probability": s.probability, "ci": list(s.ci), "predicted": list(s.predicted),
                                    "wrong_flags": s.wrong, "target": s.target} for s in c.sizes]} for c in chans]}
    atomic_write_text(outdir / "check.json", json.dumps(rec, indent=1, default=float, allow_nan=True))
    atomic_write_text(outdir / "check.md", res.text() + "\n")
    res.files = [outdir / "check.json", outdir / "check.md"]
    return res
