"""The design workflow behind the ``design`` command: model file -> checks -> design ->
verification -> (calibrated thresholds) -> gains file with provenance, plus its printed report."""
from __future__ import annotations

import datetime
import platform
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import __version__
from .errors import ApoError
from .design import ApoOptions, DesignResult, design_apo
from .observer_gains import bandwidth, error_dynamics, fault_response
from .evaluator import DetectionSettings
from .gains import GainsFile, RuntimeSettings, write_gains
from .model import PlantModel, load_model
from .pipo import PipoOptions, design_pipo
from .scenario import load_scenario
from .simulation import CALIBRATION_SEED_OFFSET, calibrate_thresholds


@dataclass
class Calibration:
    scenario: str | None = None  # None: the paper scenario
    noise_std: float = 0.01
    duration: float = 40.0
    safety: float = 1.5
    floor: float = 0.01


@dataclass
class DesignRun:
    model: PlantModel
    result: DesignResult
    gains_file: GainsFile
    report: str


def _fmt_vec(v) -> str:
    return "[" + ", ".join(f"{x:.4g}" for x in np.ravel(v)) + "]"


def tuning_summary(res: DesignResult, omega: float | None = None) -> str:
    """How fast the fault estimate is: poles of the (e, e_f) dynamics, bandwidth, response at ω."""
    g = res.gains
    lines = []
    slow = max(float(np.max(np.linalg.eigvals(error_dynamics(g, i)).real)) for i in range(g.h))
    fast = min(float(np.min(np.linalg.eigvals(error_dynamics(g, i)).real)) for i in range(g.h))
    if g.kind == "apo":
        lines.append(f"  fault law (50): Gamma = {_fmt_vec(np.diag(g.Gamma))} (gain_scale {res.options['gain_scale']:g}), sigma = {g.sigma:g}")
    else:
        lines.append(f"  PI fault law: decay rate {res.options['decay_rate']:g} 1/s")
    lines.append(f"  (e, e_f) error poles over the vertices: real parts from {fast:.4g} to {slow:.4g} 1/s")
    bws = np.array([bandwidth(g, i) for i in range(g.h)])
    lines.append(f"  f_hat/f bandwidth (-3 dB, worst vertex) per actuator: {_fmt_vec(bws.min(axis=0))} rad/s")
    if omega:
        resp = np.array([fault_response(g, i, omega) for i in range(g.h)])
        worst = np.argmax(np.abs(1 - resp), axis=0)
        parts = [f"{abs(resp[worst[j], j]):.3f} / {np.degrees(np.angle(resp[worst[j], j])):+.1f} deg" for j in range(g.p)]
        lines.append(f"  f_hat/f at {omega:g} rad/s (gain / phase, worst vertex): " + ", ".join(parts))
    return "\n".join(lines)


def run_design(model_path: str | Path, kind: str = "apo", apo: ApoOptions = ApoOptions(),
               pipo: PipoOptions = PipoOptions(), calibration: Calibration | None = None,
               runtime: RuntimeSettings = RuntimeSettings(), command: str = "", omega: float | None = 2.5) -> DesignRun:
    """Design from a model file; raises ModelError / AssumptionError / DesignError. Writes nothing."""
    model = load_model(model_path)
    try:
        res = design_apo(model, apo) if kind == "apo" else design_pipo(model, pipo)
        res.verification.raise_if_failed(f"{kind.upper()} design")
    except ApoError as exc:  # name the model file too
        raise type(exc)(exc.message, f"{model_path}: {exc.where}" if exc.where else str(model_path)) from None
    detection = None
    cal_text = "  none (set detection.threshold, or design with --calibrate)"
    if calibration is not None:
        sc = load_scenario(calibration.scenario, model).with_(noise_std=calibration.noise_std)
        th = calibrate_thresholds(model, res.gains, sc, runtime.discretization, safety=calibration.safety,
                                  floor=calibration.floor, duration=calibration.duration)
        detection = DetectionSettings(threshold=th)
        cal_text = (f"  {_fmt_vec(th)} = max({calibration.safety:g} x peak |eps| of a {calibration.duration:g} s fault-free run, "
                    f"{calibration.floor:g}); scenario {calibration.scenario or 'paper'}, noise std {calibration.noise_std:g}, "
                    f"seed {sc.seed + CALIBRATION_SEED_OFFSET}")
    prov = {
        "tool": f"apo_ros {__version__}",
        "command": command,
        "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "python": platform.python_version(),
        "model_file": str(model_path),
        "model_sha256": model.sha256,
        "model_name": model.name,
        "t1_method": res.decoupling.t1_method,
        "solver": res.solver,
        "options": res.options,
        "margins": res.gains.record["margins"],
    }
    if calibration is not None:
        prov["calibration"] = {"scenario": calibration.scenario or "paper", "noise_std": calibration.noise_std,
                               "duration": calibration.duration, "safety": calibration.safety, "floor": calibration.floor}
    rec = res.gains.record
    prov["Q" if kind == "apo" else "P"] = rec["Q" if kind == "apo" else "P"]
    gf = GainsFile(res.gains, detection, runtime, prov)
    s = res.solver
    report = "\n".join([
        f"model {model_path}: {model.name}, n={model.n} m={model.m} p={model.p} q={model.q} l={model.l} h={model.h}",
        "checks:", res.checks.text(),
        f"T1 ({res.decoupling.t1_method}): max_i |T1 F_i - F_i| / |F_i| = {res.decoupling.t1f_residual:.2e}",
        f"LMI ({'Theorem 1' if kind == 'apo' else 'PIPO decay rate'}): {s['name']} {s['status']} in {s['seconds']:.3f} s",
        "verification (independent of the solver):", res.verification.text(),
        "margins: " + ", ".join(f"{k} = {v:.4g}" for k, v in rec["margins"].items()),
        "tuning:", tuning_summary(res, omega),
        "detection thresholds:", cal_text,
    ])
    return DesignRun(model, res, gf, report)


def header_for(run: DesignRun) -> str:
    p = run.gains_file.provenance
    return (f"apo_ros observer gains ({run.result.gains.kind.upper()}) for model '{run.model.name}'.\n"
            f"Written by {p['tool']} on {p['date']}; regenerate with:\n  {p['command']}\n"
            f"Model file {p['model_file']} sha256 {p['model_sha256']}.\n"
            "Matrices: {shape: [...], data: [...] row-major}; vertex-indexed ones are (h, rows, cols) in rho order.\n"
            "Use: ros2 run apo_ros observer --ros-args --params-file <this file>")


def write_design(run: DesignRun, out: str | Path) -> None:
    write_gains(out, run.gains_file, header_for(run))
