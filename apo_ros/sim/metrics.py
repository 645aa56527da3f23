"""Metrics of a run against the truth: f_hat per fault window, fault-free noise, detection delay,
false alarms, recovery and state-estimation error (no ROS). One place, used by ``simulate``,
the demo (metrics from topics) and ``report`` (metrics from a bag)."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class FaultMetrics:
    channel: int  # fault channel (entry of f_hat)
    label: str
    start: float
    end: float
    amplitude: float  # max |f| in the window
    f_rms: float  # RMS of f after settling
    rmse: float  # RMS of f_hat - f after settling
    max_err: float  # max |f_hat - f| after settling
    detection_delay: float | None  # s from start to the first flag (None: missed)
    recovery: float | None  # s after the end until |f_hat| stays below 5 % of the amplitude (None: not within 5 s)


@dataclass
class RunMetrics:
    faults: list[FaultMetrics]
    fault_free_rms: np.ndarray  # per fault channel, outside fault windows (+ grace)
    fault_free_max: np.ndarray
    residual_fault_free_max: float
    false_alarms: np.ndarray  # rising flag edges while no fault is active (outside all windows + grace)
    isolation_errors: np.ndarray  # rising flag edges of j while only another actuator is faulty
    state_rmse: np.ndarray  # per state
    labels: dict = field(default_factory=dict)
    duration: float = 0.0


def fault_windows_from_truth(t: np.ndarray, f: np.ndarray, min_gap: float = 0.5) -> list[tuple[int, float, float]]:
    """(channel, start, end) of the intervals where the true f_j is nonzero (for bags)."""
    out = []
    for j in range(f.shape[1]):
        on = f[:, j] != 0
        if not on.any():
            continue
        idx = np.flatnonzero(on)
        starts = [idx[0]]
        ends = []
        for a, b in zip(idx[:-1], idx[1:]):
            if t[b] - t[a] > min_gap:
                ends.append(a)
                starts.append(b)
        ends.append(idx[-1])
        out += [(j, float(t[s]), float(t[e])) for s, e in zip(starts, ends)]
    return out


def seconds_from_start(t_ns: np.ndarray) -> np.ndarray:
    """Stamps (integer ns) as seconds from the first one, exactly rounded, so that a sample at a
    window's end (t = 15 s) compares equal to it (k * 1e-9 would give 15.000000000000002)."""
    t_ns = np.asarray(t_ns, dtype=np.int64)
    return (t_ns - t_ns[0]) / 1e9 if t_ns.size else np.zeros(0)


def compute_metrics(t: np.ndarray, f: np.ndarray, f_hat: np.ndarray, windows: list[tuple[int, float, float]],
                    flags: np.ndarray | None = None, x: np.ndarray | None = None, x_hat: np.ndarray | None = None,
                    r: np.ndarray | None = None, labels: list[str] | None = None, settle: float = 1.0,
                    grace: float = 1.0, start_settle: float = 2.0) -> RunMetrics:
    """A run's metrics against the truth.

    Parameters
    ----------
    t : ndarray, shape (N,)
        [s] sample times (made relative to the first).
    f, f_hat : ndarray, shape (N, p_f)
        True and estimated faults per fault channel.
    windows : list of (channel, start, end)
        [s] the fault windows (``fault_windows_from_truth`` for a bag).
    flags : ndarray of bool, shape (N, p_f), optional
        The evaluator's flags (detection delays, false alarms, wrong-actuator flags).
    x, x_hat : ndarray, shape (N, n), optional
        True and estimated states (state RMSE after ``start_settle``).
    r : ndarray, shape (N, m), optional
        Residuals (max |r| in the fault-free stretches).
    labels : list of str, optional
        Fault-channel names.
    settle, grace, start_settle : float
        [s] skipped at each window's start for the errors; added after each window's end
        before a stretch counts as fault-free; skipped at the start of the run.

    Returns
    -------
    RunMetrics
    """
    t = t - t[0]
    p = f.shape[1]
    labels = labels or [f"f{j + 1}" for j in range(p)]
    faults = []
    windows = [(j, a, b) for j, a, b in windows if np.any((t >= a) & (t <= b))]  # outside the record: no figures
    for j, a, b in windows:
        a_rel, b_rel = a, b
        inside = (t >= a_rel) & (t <= b_rel)
        settled = inside & (t >= a_rel + settle)
        amp = float(np.abs(f[inside, j]).max()) if inside.any() else 0.0
        err = f_hat[settled, j] - f[settled, j]
        rmse = float(np.sqrt(np.mean(err ** 2))) if err.size else np.nan
        frms = float(np.sqrt(np.mean(f[settled, j] ** 2))) if err.size else np.nan
        delay = None
        if flags is not None:
            hit = np.flatnonzero(flags[:, j] & (t >= a_rel) & (t <= b_rel + grace))
            delay = float(t[hit[0]] - a_rel) if hit.size else None
        after = (t > b_rel) & (t <= b_rel + 5.0)
        above = np.flatnonzero(after & (np.abs(f_hat[:, j]) >= 0.05 * amp))
        recovery = float(t[above[-1]] - b_rel) if above.size else 0.0
        if above.size and above[-1] == np.flatnonzero(after)[-1]:
            recovery = None  # still above at the end of the look-ahead (or of the record)
        faults.append(FaultMetrics(j, labels[j], a, b, amp, frms, rmse,
                                   float(np.abs(err).max()) if err.size else np.nan, delay, recovery))
    free = t >= start_settle
    for j, a, b in windows:
        free &= ~((t >= a) & (t <= b + grace))
    ff_rms = np.sqrt(np.mean(f_hat[free] ** 2, axis=0)) if free.any() else np.full(p, np.nan)
    ff_max = np.abs(f_hat[free]).max(axis=0) if free.any() else np.full(p, np.nan)
    r_max = float(np.abs(r[free]).max()) if (r is not None and free.any()) else np.nan
    false = np.zeros(p, dtype=int)
    isolation = np.zeros(p, dtype=int)
    if flags is not None:
        any_fault = np.zeros_like(t, dtype=bool)
        for _, a, b in windows:
            any_fault |= (t >= a) & (t <= b + grace)
        for j in range(p):
            own = np.zeros_like(t, dtype=bool)
            for jj, a, b in windows:
                if jj == j:
                    own |= (t >= a) & (t <= b + grace)
            rising = np.flatnonzero(np.diff(flags[:, j].astype(np.int8)) == 1) + 1
            if flags[0, j]:
                rising = np.concatenate([[0], rising])
            rising = rising[t[rising] >= start_settle]
            false[j] = int(np.sum(~any_fault[rising]))
            isolation[j] = int(np.sum(any_fault[rising] & ~own[rising]))
    srmse = np.full(0, np.nan)
    if x is not None and x_hat is not None:
        sel = t >= start_settle
        srmse = np.sqrt(np.mean((x[sel] - x_hat[sel]) ** 2, axis=0))
    return RunMetrics(faults, ff_rms, ff_max, r_max, false, isolation, srmse, dict(channels=labels), float(t[-1]))


def _fmt(v, spec=".4f") -> str:
    if v is None:
        return "missed"
    if isinstance(v, float) and np.isnan(v):
        return "-"
    return format(v, spec)


def metrics_table(runs: dict[str, RunMetrics], fault_free: dict[str, RunMetrics] | None = None) -> str:
    """One table, one column per observer; ``fault_free``: metrics of a separate fault-free run
    (false alarms and noise are then taken from it)."""
    names = list(runs)
    rows: list[tuple[str, list[str]]] = []
    first = runs[names[0]]
    for k, fm in enumerate(first.faults):
        tag = f"{fm.label} [{fm.start:g}, {fm.end:g}] s"
        rows.append((f"{tag}: f_hat RMSE (after 1 s)", [_fmt(runs[nm].faults[k].rmse) for nm in names]))
        rows.append((f"{tag}: RMSE / RMS(f)", [_fmt(runs[nm].faults[k].rmse / runs[nm].faults[k].f_rms, ".2%") for nm in names]))
        rows.append((f"{tag}: max |error| (after 1 s)", [_fmt(runs[nm].faults[k].max_err) for nm in names]))
        rows.append((f"{tag}: detection delay [ms]",
                     [_fmt(None if runs[nm].faults[k].detection_delay is None else runs[nm].faults[k].detection_delay * 1e3, ".1f") for nm in names]))
        rows.append((f"{tag}: back below 5 % after [s]",
                     [">5 s" if runs[nm].faults[k].recovery is None else _fmt(runs[nm].faults[k].recovery, ".3f") for nm in names]))
    for j, lab in enumerate(first.labels.get("channels", [])):
        rows.append((f"wrong-actuator flags in fault windows, {lab}", [str(int(runs[nm].isolation_errors[j])) for nm in names]))
    src = fault_free if fault_free else runs
    where = f"fault-free run ({src[names[0]].duration:.0f} s)" if fault_free else "fault-free stretches"
    for j, lab in enumerate(first.labels.get("channels", [])):
        rows.append((f"{where}: f_hat RMS, {lab}", [_fmt(float(src[nm].fault_free_rms[j]), ".2e") for nm in names]))
        rows.append((f"{where}: max |f_hat|, {lab}", [_fmt(float(src[nm].fault_free_max[j]), ".2e") for nm in names]))
        rows.append((f"{where}: false alarms, {lab}", [str(int(src[nm].false_alarms[j])) for nm in names]))
    rows.append((f"{where}: max |r|", [_fmt(src[nm].residual_fault_free_max, ".2e") for nm in names]))
    if first.state_rmse.size:
        rows.append(("state RMSE (per state)", [" ".join(f"{v:.2e}" for v in runs[nm].state_rmse) for nm in names]))
    w0 = max(len(r[0]) for r in rows)
    ws = [max(len(nm), *(len(r[1][i]) for r in rows)) for i, nm in enumerate(names)]
    lines = [" " * w0 + "  " + "  ".join(nm.rjust(w) for nm, w in zip(names, ws))]
    lines += [r[0].ljust(w0) + "  " + "  ".join(v.rjust(w) for v, w in zip(r[1], ws)) for r in rows]
    return "\n".join(lines)
