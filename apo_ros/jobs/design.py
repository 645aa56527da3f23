"""The design workflow behind the ``design`` command: model file -> checks -> design ->
verification -> (calibrated thresholds) -> gains file with provenance, plus its printed report."""
from __future__ import annotations

import datetime
import platform
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from .. import __version__
from ..errors import ApoError
from ..core.design import ApoOptions, DesignResult, Specification, design_apo
from ..core.detectability import Detectability, analyse_detectability, noise_statistics, threshold_for_rate
from ..core.observer_gains import error_dynamics
from ..core.tuning import dc_gain, response_at
from ..core.evaluator import DetectionSettings
from ..io.gains import GainsFile, ModelIdentity, RuntimeSettings, write_gains
from ..core.limits import design_estimate
from ..core.model import PlantModel, load_model
from ..core.pipo import PipoOptions, design_pipo
from ..sim.scenario import load_scenario
from ..sim.simulation import CALIBRATION_SEED_OFFSET, calibrate_thresholds


@dataclass
class Calibration:
    """How ``design --calibrate`` derives the thresholds: a fault-free run of ``scenario`` (None:
    the default scenario of the model) at the design's sample rate, with the scenario's own
    sensor noise when it states one, else ``noise_std`` (one value or one per output)."""

    scenario: str | None = None  # None: scenario.default_scenario (the paper's for the circuit)
    noise_std: float | tuple[float, ...] = 0.01
    duration: float = 40.0
    safety: float = 1.5
    floor: float = 0.01  # [input units] no threshold below this (--threshold-floor)


@dataclass
class DesignRun:
    model: PlantModel
    result: DesignResult
    gains_file: GainsFile
    report: str
    detectability: Detectability | None = None  # what the flags can tell (core.detectability)
    detectability_text: str = ""  # its report, also in the gains file's header


def _fmt_vec(v) -> str:
    return "[" + ", ".join(f"{x:.4g}" for x in np.ravel(v)) + "]"


def _noise_text(std) -> str:
    v = np.atleast_1d(np.asarray(std, dtype=float))
    return f"{v[0]:g}" if np.ptp(v) == 0 else _fmt_vec(v)


def tuning_summary(res: DesignResult, omega: float | None = None, sensor_noise=None, model: PlantModel | None = None) -> str:
    """What the fault estimate does: per fault channel the -3 dB bandwidth, the band where f̂
    follows f within 10 %, the fault-free noise at the stated sensor noise, what limited the
    speed; the crosstalk between channels; the (e, e_f) poles; the response at ω. Then the same
    at the sample rate, for the discrete observer that runs (``rate_summary``)."""
    g, tu = res.gains, res.tuning
    faults = g.labels["faults"]
    lines = []
    if g.kind == "apo":
        if tu.mode == "raw":
            lines.append(f"  fault law (50), raw knobs (in balanced units): Gamma = {_fmt_vec(np.diag(g.Gamma))} "
                         f"(gain_scale {res.options['gain_scale'] or 10:g}), sigma = {_fmt_vec(g.sigma)}")
        else:
            lines.append(f"  {tu.mode} fault loops: f_hat_j/f_j = c_j (s + sigma_j) / (s^2 + 2 zeta w_j s + w_j^2), "
                         f"zeta = {res.options['damping']:g}"
                         if tu.mode == "decoupled" else
                         f"  classic: the paper's LMI at sigma = {_fmt_vec(tu.sigma)}, Gamma = D (F^T Q F)^-1 D fitted to "
                         "the bandwidths")
    else:
        lines.append(f"  PI fault law: decay rate {res.options['decay_rate']:g} 1/s")
    if tu.note:
        lines.append(f"  ({'not decoupled: ' if 'decoupled' in tu.note and g.kind == 'apo' else ''}{tu.note})")
    w = max(len(f) for f in faults)
    for j, lab in enumerate(faults):
        parts = [f"bandwidth {tu.bandwidth[j]:7.3g} rad/s"]
        if tu.tracking is not None:
            parts.append(f"within 10 % up to {tu.tracking[j]:.3g} rad/s")
        if tu.limited_by:
            lim = np.broadcast_to(np.asarray(res.options['noise_limit'], dtype=float), (g.pf,))[j]
            why = {"noise_limit": f"limited by the noise limit {lim:g}",
                   "max_bandwidth": f"at the maximum {res.options['max_bandwidth']:g} rad/s",
                   "bandwidth": "as asked", "track_band": "as fast as --track-band needs",
                   "detect": "as fast as --detect needs"}[tu.limited_by[j]]
            parts.append(why)
        if tu.loops is not None:
            parts.append(f"kappa {tu.loops.proportional[j]:.3g}, sigma {tu.loops.sigma[j]:.4g}, "
                         f"alpha {tu.loops.alpha[j]:.4g}")
        lines.append(f"  {lab:<{w}}  " + ", ".join(parts))
    dc = dc_gain(g)
    for j in np.flatnonzero(np.abs(dc - 1) > 0.02):
        lines.append(f"  WARNING {faults[j]}: a constant fault converges to f_hat = {dc[j]:.3g} x f "
                     "(this channel cannot be estimated without bias)")
    lines.append(f"  crosstalk max |f_hat_j / f_k| (j != k, any frequency, continuous time): {tu.crosstalk:.2g}"
                 + ("" if g.pf > 1 else " (one channel)"))
    slow = max(float(np.max(np.linalg.eigvals(error_dynamics(g, i)).real)) for i in range(g.h))
    fast = min(float(np.min(np.linalg.eigvals(error_dynamics(g, i)).real)) for i in range(g.h))
    lines.append(f"  (e, e_f) error poles over the vertices: real parts from {fast:.4g} to {slow:.4g} 1/s")
    if omega:
        resp = response_at(g, omega)
        worst = np.argmax(np.abs(1 - resp), axis=0)
        parts = [f"{abs(resp[worst[j], j]):.3f} / {np.degrees(np.angle(resp[worst[j], j])):+.1f} deg" for j in range(g.pf)]
        lines.append(f"  f_hat/f at {omega:g} rad/s (gain / phase, worst vertex, continuous time): " + ", ".join(parts))
    return "\n".join(lines)


def rate_summary(res: DesignResult, blending: np.ndarray | None = None, model: PlantModel | None = None,
                 thresholds=None, sensor_noise=None) -> str:
    """The observer as it runs at the design's rate (core.discrete): stability, the lowest rate,
    per channel the discrete bandwidth and 10 % band, the crosstalk at DC and at the band edges,
    and the vertex scheme's blending error (``blending``: max |f_hat| per channel of a noise-free,
    fault-free run), with a recommendation where it matters."""
    tu, g = res.tuning, res.gains
    faults = g.labels["faults"]
    units = _units(model, faults)
    scheme = res.options.get("discretization", "vertex")
    noise = tu.noise() if sensor_noise is None else tu.noise(sensor_noise)
    std_text = _noise_text(res.options.get("sensor_noise", 0.01) if sensor_noise is None else sensor_noise)
    lines = [f"at the sample rate ({tu.rate:g} Hz, {scheme} scheme) - what the run shows:"]
    if tu.stability is not None:
        low = f"; certified down to {tu.lowest_rate:.4g} Hz" if tu.lowest_rate is not None else ""
        lines.append(f"  {tu.stability.text()}{low}")
    d = tu.discrete
    if d is not None:
        w = max(len(f) for f in faults)
        nyq = np.pi * tu.rate
        for j, lab in enumerate(faults):
            bw = f"{d.bandwidth[j]:.3g} rad/s" if np.isfinite(d.bandwidth[j]) else f"above {nyq:.3g} rad/s (Nyquist)"
            trk = f"{d.tracking[j]:.3g} rad/s" if np.isfinite(d.tracking[j]) else "Nyquist"
            lines.append(f"  {lab:<{w}}  bandwidth {bw}, within 10 % up to {trk}, "
                         f"fault-free noise {noise[j]:.3g}{units[j]} RMS at sensor noise {std_text}")
        if g.pf > 1:
            pairs = []
            for j in range(g.pf):
                for k in range(g.pf):
                    if j != k:
                        pairs.append(f"{faults[k]} -> {faults[j]}: DC {abs(d.dc[j, k]):.2g}, band edge "
                                     f"{d.crosstalk_edge[j, k]:.2g}")
            lines.append(f"  crosstalk |f_hat_j / f_k| (a fault on k seen on j): max {d.crosstalk:.2g}; " + "; ".join(pairs))
    if blending is not None:
        if scheme == "exact":
            lines.append("  blending error: none (exact scheme)")
        else:
            big = [faults[j] for j in range(g.pf) if blending[j] > _matters(tu, thresholds, j)]
            lines.append("  blending error of the vertex scheme (noise-free, fault-free run): max |f_hat| "
                         + ", ".join(f"{b:.2g}{u}" for b, u in zip(blending, units))
                         + (f" - WARNING: comparable with the noise{' and thresholds' if thresholds is not None else ''} "
                            f"on {', '.join(big)}: use --discretization exact (no blending error, about 4x the cost "
                            "per sample)" if big else ""))
    return "\n".join(lines)


def _matters(tu, thresholds, j: int) -> float:
    """How large a blending error may be before it matters: a tenth of the threshold, or a third of
    the fault-free noise RMS when there are no thresholds."""
    if thresholds is not None:
        return 0.1 * float(thresholds[j])
    return max(1e-300, float(tu.noise()[j]) / 3)


def _units(model: PlantModel | None, labels) -> list[str]:
    units = model.labels.units if model is not None else {}
    return [f" {units[lab]}" if lab in units else "" for lab in labels]


def _with_checks(exc: ApoError, where: str, res: DesignResult | None = None) -> ApoError:
    """``exc`` naming ``where`` too, carrying the report of what was checked (``.checks``,
    ``.verification``) so that the command prints every check, also when one failed."""
    new = type(exc)(exc.message, f"{where}: {exc.where}" if exc.where else where)
    new.checks = getattr(exc, "checks", None) or (res.checks if res is not None else None)
    new.verification = getattr(exc, "verification", None) or (res.verification if res is not None else None)
    new.details = getattr(exc, "details", "")
    return new


def run_checks_only(model_path: str | Path, t1_method: str = "fault-preserving") -> tuple[PlantModel, str, bool]:
    """Every check of ``design`` without the LMI: (model, the report, all passed)."""
    from ..core.checks import run_checks
    from ..core.decoupling import compute_decoupling
    from ..errors import AssumptionError

    model = load_model(model_path)
    try:
        dec = compute_decoupling(model, t1_method)
    except AssumptionError:
        dec = None
    rep = run_checks(model, dec)
    head = f"model {model_path}: {model.name}, n={model.n} m={model.m} p={model.p} q={model.q} l={model.l} h={model.h}"
    return model, head + "\nchecks:\n" + rep.text(), rep


def run_design(model_path: str | Path, kind: str = "apo", apo: ApoOptions = ApoOptions(),
               pipo: PipoOptions = PipoOptions(), calibration: Calibration | None = None,
               runtime: RuntimeSettings = RuntimeSettings(), command: str = "", omega: float | None = 2.5,
               notify=None, threshold_floor: float = 0.01) -> DesignRun:
    """Design from a model file; raises ModelError / AssumptionError / DesignError (carrying
    ``.checks`` and ``.verification``, the reports of what was checked). Writes nothing.
    ``notify(text)`` gets the estimate of the design's time and memory once the model is loaded
    (``core.limits.design_estimate``; the model's size was checked against the limits then).

    The detection thresholds are those of ``apo.spec``'s false-alarm rate (1 per hour without a
    specification) from the noise statistics of ε at ``apo.sensor_noise`` and the rate
    (core.detectability), at least ``threshold_floor``; ``calibration`` adds a simulated
    fault-free run as a cross-check of them."""
    model = load_model(model_path)
    if notify is not None:
        notify(f"model {model_path}: n={model.n}, h={model.h}; {design_estimate(model.n, model.h).text()}")
    res = None
    rate = apo.rate if kind == "apo" else pipo.rate
    if apo.spec is not None:
        apo.spec.validate(model.pf, rate)
    try:
        res = design_apo(model, apo) if kind == "apo" else design_pipo(model, pipo)
        res.verification.raise_if_failed(f"{kind.upper()} design")
    except ApoError as exc:  # name the model file too
        raise _with_checks(exc, str(model_path), res) from None
    blending = None
    if res.tuning.stability is not None and res.tuning.stability.certified:
        from ..sim.simulation import blending_error

        blending = blending_error(model, res.gains, rate, runtime.discretization)
    spec = apo.spec if apo.spec is not None else Specification()
    det = analyse_detectability(model, res.gains, rate, apo.noise_std(model.m), spec.per_channel("false_alarm_rate", model.pf),
                                spec.window, DetectionSettings.filter_tau, runtime.discretization,
                                bias=blending if blending is not None else 0.0, figures=res.tuning.discrete,
                                decoupling=res.decoupling, floor=threshold_floor)
    detection = DetectionSettings(threshold=det.thresholds)
    th_text = (f"  {_fmt_vec(det.thresholds)} for {_rates_text(spec)} false alarm(s) per hour: the level the fault-free "
               f"eps crosses that often (Rice's formula for the sampled eps at {rate:g} Hz, sensor noise "
               f"{_noise_text(apo.sensor_noise)}, worst vertex" + (", plus the blending error" if blending is not None
                                                                   and np.any(blending > 0) else "")
               + f"; at least the floor {threshold_floor:g})")
    floored = [c.label for c in det.channels if c.threshold <= threshold_floor * (1 + 1e-12) and threshold_floor > 0]
    if floored:
        th_text += (f"\n  ({', '.join(floored)}: at the floor {threshold_floor:g} - fewer false alarms than asked; "
                    "set --threshold-floor to the smallest fault worth a flag)")
    cal_lines = []
    if calibration is not None:
        sc = load_scenario(calibration.scenario, model)
        std = sc.noise_std if calibration.scenario is not None and np.any(np.asarray(sc.noise_std) > 0) \
            else calibration.noise_std
        sc = sc.with_(noise_std=std, rate=rate)
        peak = np.asarray(calibrate_thresholds(model, res.gains, sc, runtime.discretization, safety=1.0, floor=0.0,
                                               duration=calibration.duration))
        counted = max(calibration.duration - 2.0, 1e-3)  # calibrate_thresholds skips the first 2 s

        st = noise_statistics(res.gains, rate, np.broadcast_to(np.asarray(std, float), (model.m,)),
                              DetectionSettings.filter_tau)
        once = threshold_for_rate(3600.0 / counted, st)
        cal_lines.append(
            f"  calibration cross-check: a {calibration.duration:g} s fault-free run at {rate:g} Hz (scenario {sc.name}, noise std "
            f"{_noise_text(std)}{' (the scenario' + chr(39) + 's)' if std is sc.noise_std and calibration.scenario else ''}"
            f", seed {sc.seed + CALIBRATION_SEED_OFFSET}) peaks at |eps| {_fmt_vec(peak)}; the analytic level crossed "
            f"once in {counted:g} s is {_fmt_vec(once)} (measured / analytic {_fmt_vec(peak / np.maximum(once, 1e-300))})")
        cal_lines.append(f"  ({calibration.safety:g} x the peaks, the thresholds of the first releases, would be "
                         f"{_fmt_vec(np.maximum(calibration.safety * peak, calibration.floor))})")
        if not calibration.scenario and sc.name == "generic":
            cal_lines.append("  (generic calibration inputs: " + ", ".join(
                f"{u} {a:g}" for u, a in zip(model.labels.inputs, sc.input_amplitudes()))
                + "; state typical amplitudes with nominal: in the model file, or give --calibration-scenario)")
    det_text = detectability_text(det, spec, model, apo.sensor_noise)
    unmet = spec_unmet(det, spec)
    if unmet:  # the tuning judged the same figures; the blending error added to the thresholds can tip one
        from ..core.design import SpecificationError

        exc = SpecificationError(f"the design does not meet the specification: {'; '.join(unmet)} (the "
                                 "thresholds with the vertex scheme's blending error added)", "--track-band/--detect")
        exc.details = "specification not met:\n" + det_text
        raise _with_checks(exc, str(model_path), res)
    prov = {
        "tool": f"apo_ros {__version__}",
        "command": command,
        # not ISO 8601's 2026-12-15T19:58:49+00:00: ROS tools (ros2 param load) read every value back
        # through YAML, which makes that a datetime no parameter can hold
        "date": datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M:%S UTC"),
        "python": platform.python_version(),
        "model_file": str(model_path),
        "model_sha256": model.sha256,
        "model_name": model.name,
        "t1_method": res.decoupling.t1_method,
        "solver": res.solver,
        "options": res.options,
        "margins": res.gains.record["margins"],
        "tuning": _tuning_record(res),
    }
    if calibration is not None:
        prov["calibration"] = {"scenario": calibration.scenario or sc.name, "noise_std": std, "rate": rate,
                               "duration": calibration.duration, "safety": calibration.safety, "floor": calibration.floor,
                               "peak": [float(x) for x in peak]}
    prov["detectability"] = _detectability_record(det, apo.noise_std(model.m), threshold_floor)
    if apo.spec is not None:
        prov["spec"] = _spec_record(apo.spec)
    rec = res.gains.record
    prov["Q" if kind == "apo" else "P"] = rec["Q" if kind == "apo" else "P"]
    low = res.tuning.lowest_rate
    runtime = replace(runtime, verified_rate=float(rate), min_rate=float(low) if low is not None else float(rate))
    gf = GainsFile(res.gains, detection, runtime, prov, ModelIdentity(model.name, model.digest))
    s = res.solver
    report = "\n".join([
        f"model {model_path}: {model.name}, n={model.n} m={model.m} p={model.p} q={model.q} l={model.l} h={model.h}",
        "checks:", res.checks.text(),
        f"T1 ({res.decoupling.t1_method}): {res.decoupling.choice}",
        f"LMI ({'Theorem 1' if kind == 'apo' else 'PIPO decay rate'}, in balanced units): {s['name']} {s['status']} in "
        f"{s['seconds']:.3f} s" + (f" ({s['solves']} solves for the tuning)" if s.get("solves", 1) > 1 else ""),
        "verification (independent of the solver):", res.verification.text(),
        "margins: " + ", ".join(f"{k} = {v:.4g}" for k, v in rec["margins"].items()),
        "tuning (continuous time):", tuning_summary(res, omega, None if kind == "apo" else 0.01, model),
        rate_summary(res, blending, model, detection.threshold, None if kind == "apo" else 0.01),
        "detection thresholds:", th_text, *cal_lines,
        det_text,
    ])
    return DesignRun(model, res, gf, report, det, det_text)


def _rates_text(spec: Specification) -> str:
    v = np.atleast_1d(np.asarray(spec.false_alarm_rate, float))
    return f"{v[0]:g}" if np.ptp(v) == 0 else _fmt_vec(v)


def _size(x: float) -> str:
    return f"{x:.3g}" if np.isfinite(x) else "none"


def detectability_text(det: Detectability, spec: Specification, model: PlantModel, sensor_noise) -> str:
    """The detectability and isolability report ``design`` prints and writes into the gains file's
    header: per channel the threshold, the fault-free ε, the smallest detectable constant fault
    and the detection time of twice it, the tracking band, the fault-to-noise ratio and how far
    faults are isolated; the crosstalk matrix at DC and at the band edges; the visibility of the
    fault directions (the rank of S C F); and, with a specification, whether it is met."""
    ch = det.channels
    labels = [c.label for c in ch]
    units = _units(model, labels)
    w = max(len(x) for x in labels)
    lines = [f"detectability and isolability (sensor noise {_noise_text(sensor_noise)}, {det.rate:g} Hz; eps = f_hat "
             f"low-passed as the evaluator does; a fault counts as detected when flagged within {det.window:g} s "
             f"with probability {det.probability:g}; core.detectability):"]
    for c, u in zip(ch, units):
        trk = f"{c.tracking:.3g} rad/s" if np.isfinite(c.tracking) else "Nyquist"
        t2 = f"{c.detection_time * 1e3:.0f} ms" if np.isfinite(c.detection_time) else "never"
        iso = ("any size" if not np.isfinite(c.isolated_up_to) else
               f"up to {c.isolated_up_to:.3g}{u} (then {c.wrong_flag} too)" if c.isolable else
               f"NOT ISOLABLE: a fault of that size raises {c.wrong_flag} too")
        lines.append(f"  {c.label:<{w}}  threshold {c.threshold:.3g}{u} (eps noise std {c.noise_std:.3g}, "
                     f"{c.alarm_rate:.3g} crossings/h), smallest detectable constant fault {_size(c.smallest_detectable)}"
                     f"{u}, twice it flagged within {t2}; tracks within 10 % to {trk}; fault-to-noise "
                     f"{c.fault_to_noise:.3g} per {u.strip() or 'unit'}; isolated: {iso}")
    if len(ch) > 1:
        pairs = [f"{labels[l]} -> {labels[j]}: {abs(det.crosstalk_dc[j, l]):.2g} / {det.crosstalk_edge[j, l]:.2g}"
                 for l in range(len(ch)) for j in range(len(ch)) if j != l]
        lines.append("  crosstalk |eps_j / f_l| (a fault on l seen by flag j; DC / at l's band edge): " + "; ".join(pairs))
        iso_ok = [c.label for c in ch if c.isolable]
        iso_no = [c.label for c in ch if not c.isolable]
        lines.append(f"  isolable (a fault of the detectable size raises its own flag alone): {', '.join(iso_ok) or 'none'}"
                     + (f"; not isolable: {', '.join(iso_no)}" if iso_no else ""))
    vis = det.visibility
    smin = float(vis[:, -1].min())
    rk = int(np.sum(vis.min(axis=0) > 1e-9 * max(1.0, float(vis.max()))))
    combo = " ".join(f"{'+' if k and x >= 0 else ('-' if x < 0 else '')}{' ' if k else ''}{abs(x):.2g} {lab}"
                     for k, (x, lab) in enumerate(zip(det.weakest, labels)) if abs(x) >= 0.01)
    lines.append(f"  fault directions: rank S C F = {rk} of {len(ch)} at every vertex (balanced units; smallest "
                 f"singular value {smin:.3g}, along {combo})"
                 + (": no fault combination is hidden from the outputs" if rk == len(ch) else
                    ": STRUCTURALLY BLIND to that combination"))
    if spec.designs:
        TB, Ds = spec.per_channel("track_band", len(ch)), spec.per_channel("detect", len(ch))
        parts, met = [], True
        for j, c in enumerate(ch):
            items = []
            if TB[j] > 0:
                ok = c.tracking >= TB[j] * (1 - 1e-3)
                met &= ok
                items.append(f"tracks to {c.tracking:.3g} {'>=' if ok else '<'} {TB[j]:g} rad/s")
            if np.isfinite(Ds[j]):
                ok = c.smallest_detectable <= Ds[j] * (1 + 1e-3)
                met &= ok
                items.append(f"detects {_size(c.smallest_detectable)} {'<=' if ok else '>'} {Ds[j]:g}")
            parts.append(f"{c.label} " + ", ".join(items))
        lines.append(f"  specification {'met' if met else 'NOT MET'} on every channel: " + "; ".join(parts)
                     if met else "  specification NOT MET: " + "; ".join(parts))
    return "\n".join(lines)


def spec_unmet(det: Detectability, spec: Specification) -> list[str]:
    """What of ``spec`` the analysed design does not meet, one text per channel and item."""
    if not spec.designs:
        return []
    pf = len(det.channels)
    TB, Ds = spec.per_channel("track_band", pf), spec.per_channel("detect", pf)
    out = []
    for j, c in enumerate(det.channels):
        if TB[j] > 0 and not c.tracking >= TB[j] * (1 - 1e-3):
            out.append(f"{c.label} tracks to {c.tracking:.3g} < {TB[j]:g} rad/s")
        if np.isfinite(Ds[j]) and not c.smallest_detectable <= Ds[j] * (1 + 1e-3):
            out.append(f"{c.label} detects {_size(c.smallest_detectable)} > {Ds[j]:g}")
    return out


def _finite(v) -> list[float]:
    return [float(x) if np.isfinite(x) else -1.0 for x in np.ravel(v)]


def _detectability_record(det: Detectability, sensor_noise, floor: float) -> dict:
    """The analysis as plain values for the provenance (design.detectability.*; -1: none/infinite)."""
    ch = det.channels
    return {"window": det.window, "probability": det.probability, "sensor_noise": [float(x) for x in sensor_noise],
            "floor": float(floor), "false_alarm_rate": [c.false_alarm_rate for c in ch],
            "threshold": [c.threshold for c in ch], "alarm_rate": [c.alarm_rate for c in ch],
            "eps_noise_std": [c.noise_std for c in ch], "smallest_detectable": _finite([c.smallest_detectable for c in ch]),
            "detection_time": _finite([c.detection_time for c in ch]), "tracking_10pct": _finite([c.tracking for c in ch]),
            "fault_to_noise": _finite([c.fault_to_noise for c in ch]),
            "isolated_up_to": _finite([c.isolated_up_to for c in ch])}


def _spec_record(spec: Specification) -> dict:
    out = {"false_alarm_rate": [float(x) for x in np.atleast_1d(spec.false_alarm_rate)], "window": float(spec.window)}
    if spec.track_band is not None:
        out["track_band"] = [float(x) for x in spec.track_band]
    if spec.detect is not None:
        out["detect"] = [float(x) for x in spec.detect]
    return out


def _tuning_record(res: DesignResult) -> dict:
    """The tuning's figures as plain values for the gains file's provenance (design.tuning.*)."""
    tu = res.tuning
    out = {"mode": tu.mode, "bandwidth": tu.bandwidth.tolist(), "noise_gain": tu.noise_gain.tolist(),
           "noise_rms": tu.noise().tolist(), "crosstalk": float(tu.crosstalk), "rate": float(tu.rate)}
    if tu.discrete is not None:
        d = tu.discrete
        out["discrete"] = {"bandwidth": [float(x) if np.isfinite(x) else -1.0 for x in d.bandwidth],
                           "tracking_10pct": [float(x) if np.isfinite(x) else -1.0 for x in d.tracking],
                           "crosstalk": float(d.crosstalk)}
    if tu.stability is not None:
        out["stability"] = {"growth": float(tu.stability.growth) if np.isfinite(tu.stability.growth) else -1.0,
                            "radius": float(np.max(tu.stability.radius)), "method": tu.stability.method}
    if tu.tracking is not None:
        out["tracking_10pct"] = tu.tracking.tolist()
    if tu.limited_by:
        out["limited_by"] = list(tu.limited_by)
    if tu.note:
        out["note"] = tu.note
    return out


def header_for(run: DesignRun) -> str:
    p = run.gains_file.provenance
    head = (f"apo_ros observer gains ({run.result.gains.kind.upper()}) for model '{run.model.name}'.\n"
            f"Written by {p['tool']} on {p['date']}; regenerate with:\n  {p['command']}\n"
            f"Model file {p['model_file']} sha256 {p['model_sha256']}.\n"
            "Matrices: {shape: [...], data: [...] row-major}; vertex-indexed ones are (h, rows, cols) in rho order.\n"
            "Use: ros2 run apo_ros observer --ros-args --params-file <this file>")
    return head + ("\n\n" + run.detectability_text if run.detectability_text else "")


def write_design(run: DesignRun, out: str | Path) -> None:
    write_gains(out, run.gains_file, header_for(run))


def tradeoff_table(run: DesignRun, apo: ApoOptions, plot: str | Path | None = None, points: int = 9) -> str:
    """The bandwidth-noise curve of the plant for the design's loop shape: the tuned APO swept in
    bandwidth (each channel's κ kept), the raw APO in gain_scale, the PIPO in decay rate; one
    design per point. The design's own point is marked '*'. With ``plot``, a PNG of noise
    against bandwidth per channel."""
    res, model = run.result, run.model
    g, tu = res.gains, res.tuning
    faults = g.labels["faults"]
    noise_std = None if g.kind == "apo" else 0.01
    rows = []  # (knob text, bandwidth (p_f,), noise (p_f,), chosen)
    if g.kind == "pipo":
        base = res.options["decay_rate"]
        knobs = [("decay_rate", base * f) for f in np.geomspace(0.25, 4.0, points)]
    elif tu.mode == "raw":
        base = res.options["gain_scale"] or 10.0
        knobs = [("gain_scale", base * f) for f in np.geomspace(0.1, 10.0, points)]
    else:
        top = float(np.max(tu.bandwidth))
        knobs = [("bandwidth", top * f) for f in np.geomspace(0.1, 2.0, points)]
    for name, value in knobs:
        try:
            if g.kind == "pipo":
                r = design_pipo(model, replace(PipoOptions(**{k: v for k, v in res.options.items()
                                                              if k in PipoOptions.__dataclass_fields__}),
                                               decay_rate=value))
            elif name == "gain_scale":
                r = design_apo(model, replace(apo, gain_scale=value))
            else:
                kappa = tuple(tu.loops.proportional) if tu.loops is not None else None
                r = design_apo(model, replace(apo, bandwidth=(value,), proportional=kappa,
                                              structure="classic" if tu.mode == "classic" else apo.structure))
        except ApoError as exc:
            rows.append((f"{name} {value:.4g}", None, None, False, exc.message[:60]))
            continue
        rows.append((f"{name} {value:.4g}", r.tuning.bandwidth, r.tuning.noise(noise_std), False, ""))
    rows.append(("this design", tu.bandwidth, tu.noise(noise_std), True, ""))
    rows.sort(key=lambda r: -1 if r[1] is None else float(np.max(r[1])))
    head = ["knob"] + [f"{lab}: bandwidth / noise RMS" for lab in faults]
    lines = [" | ".join(head)]
    for text, bw, nz, chosen, err in rows:
        if bw is None:
            lines.append(f"{text} | infeasible ({err})")
            continue
        cells = [f"{b:.3g} rad/s / {x:.3g}" for b, x in zip(bw, nz)]
        lines.append(("* " if chosen else "  ") + text + " | " + " | ".join(cells))
    lines.append(f"  (noise RMS of the fault-free f_hat at sensor noise std {_noise_text(apo.sensor_noise)}, {tu.rate:g} Hz)")
    if plot:
        from ..sim.plots import tradeoff_figure

        tradeoff_figure(plot, faults, [(r[1], r[2], r[3]) for r in rows if r[1] is not None], _noise_text(apo.sensor_noise),
                        title=f"{model.name}: bandwidth against fault-free noise")
        lines.append(f"  figure: {plot}")
    return "\n".join(lines)
