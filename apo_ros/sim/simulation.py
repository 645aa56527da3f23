"""Offline simulation: plant over a scenario, observers over its samples, thresholds from a
fault-free run, metrics (no ROS). The ``simulate`` command is a thin wrapper around this."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..core.observer_gains import ObserverGains
from ..core.evaluator import DetectionSettings, ResidualEvaluator, derive_thresholds
from .metrics import RunMetrics, compute_metrics
from ..core.model import PlantModel
from ..core.observer import ObserverCore
from ..core.pipeline import divergence_limits, first_divergence
from ..errors import DesignError
from .scenario import PlantRecord, Scenario, default_scenario, run_plant

CALIBRATION_SEED_OFFSET = 1000  # the fault-free calibration run never reuses the test noise
VALIDATION_SEED_OFFSET = 2000  # nor does the fault-free run that counts false alarms


@dataclass
class ObserverRun:
    name: str
    x_hat: np.ndarray
    r: np.ndarray
    f_hat: np.ndarray
    flags: np.ndarray
    detection: DetectionSettings
    metrics: RunMetrics
    fault_free: RunMetrics | None = None  # the separate fault-free validation run


@dataclass
class SimulationResult:
    scenario: Scenario
    record: PlantRecord
    runs: dict[str, ObserverRun] = field(default_factory=dict)

    @property
    def calibration_seed(self) -> int:
        """Seed of the fault-free run thresholds are calibrated on when the gains have none."""
        return self.scenario.seed + CALIBRATION_SEED_OFFSET


def calibration_record(model: PlantModel, sc: Scenario, duration: float | None = None) -> PlantRecord:
    """The fault-free run thresholds are derived from (other seed, same noise level)."""
    return run_plant(model, sc.without_faults().with_(seed=sc.seed + CALIBRATION_SEED_OFFSET, duration=duration))


def calibrate_thresholds(model: PlantModel, gains: ObserverGains, sc: Scenario, discretization: str = "vertex",
                         safety: float = 1.5, floor: float = 0.01, filter_tau: float | None = None,
                         settle: float = 2.0, duration: float | None = None,
                         record: PlantRecord | None = None, name: str = "calibration") -> tuple[float, ...]:
    """Thresholds from a fault-free run of the scenario: max(safety * peak |eps|, floor)."""
    ff = record if record is not None else calibration_record(model, sc, duration)
    X, _, f_hat = ObserverCore(gains, discretization).run_batch(ff.t_ns, ff.u, ff.y, ff.theta)
    require_finite(name, gains, ff, X, f_hat, None, sc.without_faults().with_(name=f"{sc.name} fault-free calibration"))
    th = derive_thresholds(ff.t_ns, f_hat, settle=settle, safety=safety, filter_tau=filter_tau)
    return tuple(max(t, floor) for t in th)


def blending_error(model: PlantModel, gains: ObserverGains, rate: float, discretization: str = "vertex",
                   duration: float = 10.0, settle: float = 2.0) -> np.ndarray:
    """(p_f,) max |f̂_j| of a noise-free, fault-free run of the model's default scenario at
    ``rate`` Hz after ``settle`` s: the estimate's error from the discretisation alone (the
    vertex scheme's blending between the vertex maps; rounding for the exact scheme), in input
    units - what ``design`` reports at the sample rate."""
    sc = default_scenario(model).without_faults().with_(rate=float(rate), duration=float(duration), noise_std=0.0)
    rec = run_plant(model, sc)
    f_hat = ObserverCore(gains, discretization).run_batch(rec.t_ns, rec.u, rec.y, rec.theta).f_hat
    keep = rec.t_ns >= int(settle * 1e9)
    return np.abs(f_hat[keep]).max(axis=0) if keep.any() else np.zeros(gains.pf)


def require_finite(name: str, gains: ObserverGains, rec: PlantRecord, x_hat: np.ndarray, f_hat: np.ndarray,
                   detection: DetectionSettings | None, sc: Scenario) -> None:
    """A run whose estimate diverged is an error, never a metric: DesignError naming the
    observer, the run, the time and the channel (``pipeline.first_divergence``: non-finite, or
    beyond ``pipeline.divergence_limits`` of the thresholds and the run's largest |u|)."""
    lab = gains.labels
    u_peak = np.abs(rec.u[:, [lab["inputs"].index(f) for f in lab["faults"]]]).max(axis=0) if len(rec.u) else None
    limit = divergence_limits(gains.pf, detection.threshold if detection is not None else None, u_peak)
    k = first_divergence(f_hat, x_hat, limit)
    if k is None:
        return
    j = int(np.argmax(~np.isfinite(f_hat[k]) | (np.abs(f_hat[k]) > limit))) if np.isfinite(x_hat[k]).all() else 0
    lab = gains.labels["faults"][j]
    raise DesignError(f"the observer diverged in the {sc.name} run at t = {rec.t_ns[k] * 1e-9:.4f} s (f_hat[{lab}] = "
                      f"{f_hat[k, j]:.4g}, limit {limit[j]:.4g}) at {sc.rate:g} Hz: its gains are not stable at this "
                      "rate - design them for it (design --rate) or use gains designed for it", name)


def channel_names(faults) -> list[str]:
    """How tables and figures name the fault channels: 'f1 (e1)', 'f2 (e2)', ..."""
    return [f"f{j + 1} ({lab})" for j, lab in enumerate(faults)]


def run_observer(name: str, gains: ObserverGains, rec: PlantRecord, sc: Scenario, detection: DetectionSettings,
                 discretization: str = "vertex") -> ObserverRun:
    X, R, Fh = ObserverCore(gains, discretization).run_batch(rec.t_ns, rec.u, rec.y, rec.theta)
    require_finite(name, gains, rec, X, Fh, detection, sc)
    flags, _ = ResidualEvaluator(detection).run(rec.t_ns, Fh)
    met = compute_metrics(rec.t, rec.f, Fh, sc.windows, flags, rec.x, X, R, channel_names(gains.labels["faults"]))
    return ObserverRun(name, X, R, Fh, flags, detection, met)


def simulate(model: PlantModel, sc: Scenario, observers: dict[str, tuple[ObserverGains, DetectionSettings | None]],
             discretization: str = "vertex", validate: bool = True) -> SimulationResult:
    """Run the plant once and every observer over the same samples.

    Parameters
    ----------
    model : PlantModel
    sc : Scenario
    observers : dict
        name -> (ObserverGains, DetectionSettings or None).
    discretization : {"vertex", "exact"}
    validate : bool

    Returns
    -------
    SimulationResult
        ``.record`` (the PlantRecord), ``.runs[name]`` (ObserverRun: x_hat (N, n), r (N, m),
        f_hat (N, p_f), flags (N, p_f), detection, metrics, fault_free metrics).

    Notes
    -----
    Observers without detection
    settings get thresholds calibrated on a fault-free run; with ``validate`` a third, fault-free
    run (another seed) counts false alarms and measures the fault-free f_hat."""
    rec = run_plant(model, sc)
    res = SimulationResult(sc, rec)
    cal = None
    val_sc = sc.without_faults().with_(seed=sc.seed + VALIDATION_SEED_OFFSET)
    val = run_plant(model, val_sc) if validate else None
    for name, (g, det) in observers.items():
        if det is None:
            if cal is None:
                cal = calibration_record(model, sc)
            det = DetectionSettings(threshold=calibrate_thresholds(model, g, sc, discretization, record=cal, name=name))
        res.runs[name] = run_observer(name, g, rec, sc, det, discretization)
        if val is not None:
            res.runs[name].fault_free = run_observer(name, g, val, val_sc, det, discretization).metrics
    return res
