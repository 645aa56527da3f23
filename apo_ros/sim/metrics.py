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
    detection_delay: float | None  # s from start to the first flag (None: missed, or the flag was already up)
    recovery: float | None  # s after the end until |f_hat| stays below 5 % of the amplitude (None: not within 5 s)
    flag_up_at_onset: bool = False  # the channel's flag was up at the last sample before the window: no delay to tell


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


class WindowFinder:
    """``fault_windows_from_truth`` over a run given block by block (samples in time order).

    Parameters
    ----------
    p : int
        Number of fault channels.
    min_gap : float
        [s] nonzero stretches of one channel closer than this are one window.
    """

    def __init__(self, p: int, min_gap: float = 0.5):
        self.min_gap = min_gap
        self.start: list[float | None] = [None] * p
        self.last: list[float | None] = [None] * p
        self.closed: list[list[tuple[float, float]]] = [[] for _ in range(p)]

    def add(self, t: np.ndarray, f: np.ndarray) -> None:
        """``t`` (K,) [s], ascending and after every earlier block's; ``f`` (K, p) the true faults."""
        for j in range(f.shape[1]):
            tn = t[f[:, j] != 0]
            if not tn.size:
                continue
            if self.last[j] is None:
                self.start[j] = tn[0]
            elif tn[0] - self.last[j] > self.min_gap:
                self.closed[j].append((self.start[j], self.last[j]))
                self.start[j] = tn[0]
            for k in np.flatnonzero(tn[1:] - tn[:-1] > self.min_gap):
                self.closed[j].append((self.start[j], tn[k]))
                self.start[j] = tn[k + 1]
            self.last[j] = tn[-1]

    def windows(self) -> list[tuple[int, float, float]]:
        """(channel, start, end) [s], by channel, then by time."""
        out = []
        for j, closed in enumerate(self.closed):
            spans = closed + ([(self.start[j], self.last[j])] if self.last[j] is not None else [])
            out += [(j, float(a), float(b)) for a, b in spans]
        return out


def fault_windows_from_truth(t: np.ndarray, f: np.ndarray, min_gap: float = 0.5) -> list[tuple[int, float, float]]:
    """(channel, start, end) of the intervals where the true f_j is nonzero (for bags): nonzero
    stretches closer than ``min_gap`` [s] are one window; ``t`` (N,) [s], ``f`` (N, p_f)."""
    w = WindowFinder(f.shape[1], min_gap)
    w.add(np.asarray(t, float), np.asarray(f))
    return w.windows()


def seconds_from_start(t_ns: np.ndarray) -> np.ndarray:
    """Stamps (integer ns) as seconds from the first one, exactly rounded, so that a sample at a
    window's end (t = 15 s) compares equal to it (k * 1e-9 would give 15.000000000000002)."""
    t_ns = np.asarray(t_ns, dtype=np.int64)
    return (t_ns - t_ns[0]) / 1e9 if t_ns.size else np.zeros(0)


class MetricsAccumulator:
    """``compute_metrics`` over a run given block by block, in bounded memory: running sums,
    extrema and first/last times, so that a bag of any length gets exact metrics (``report``).
    ``compute_metrics`` is this with one block, so both follow one rule.

    Parameters
    ----------
    windows : list of (channel, start, end)
        [s] the fault windows, on the time axis of ``add`` (a window no sample falls in is left out).
    p : int
        Number of fault channels.
    labels, settle, grace, start_settle :
        As for ``compute_metrics``.
    """

    def __init__(self, windows: list[tuple[int, float, float]], p: int, labels: list[str] | None = None,
                 settle: float = 1.0, grace: float = 1.0, start_settle: float = 2.0):
        self.windows = list(windows)
        self.p = p
        self.labels = labels or [f"f{j + 1}" for j in range(p)]
        self.settle, self.grace, self.start_settle = settle, grace, start_settle
        W = len(self.windows)
        self.seen = np.zeros(W, bool)  # a sample inside [a, b]
        self.amp = np.zeros(W)
        self.n_settled = np.zeros(W, np.int64)
        self.sum_err2 = np.zeros(W)
        self.sum_f2 = np.zeros(W)
        self.max_err = np.full(W, -np.inf)
        self.first_flag = np.full(W, np.nan)  # [s] first flag of the window's channel in [a, b + grace]
        self.up_before = np.zeros(W, bool)  # the channel's flag at the last sample before the window
        self.last_above = np.full(W, np.nan)  # [s] last time in (b, b + 5] with |f_hat| >= 5 % of amp
        self.last_after = np.full(W, np.nan)  # [s] last sample in (b, b + 5]
        self.n_free = 0
        self.sum_free2 = np.zeros(p)
        self.max_free = np.zeros(p)
        self.max_r = -np.inf
        self.prev_flags = np.zeros(p, bool)
        self.with_flags = None
        self.false_alarms = np.zeros(p, np.int64)
        self.isolation = np.zeros(p, np.int64)
        self.n_state = 0
        self.sum_state2 = None
        self.states_ok: bool | None = None
        self.t_last = 0.0
        self.n = 0

    def add(self, t: np.ndarray, f: np.ndarray, f_hat: np.ndarray, flags: np.ndarray | None = None,
            x: np.ndarray | None = None, x_hat: np.ndarray | None = None, r: np.ndarray | None = None) -> None:
        """One block: ``t`` (K,) [s] ascending, after every earlier block's; the others as for
        ``compute_metrics``, K rows each (``flags``, ``x``/``x_hat`` and ``r`` given for every
        block or for none: a block without x or x_hat leaves the state RMSE out)."""
        if not len(t):
            return
        self.n += len(t)
        self.t_last = float(t[-1])
        if self.with_flags is None:
            self.with_flags = flags is not None
        absf = np.abs(f)
        for k, (j, a, b) in enumerate(self.windows):  # first every inside sample: amp is final for "after"
            inside = (t >= a) & (t <= b)
            if inside.any():
                self.seen[k] = True
                self.amp[k] = np.maximum(self.amp[k], absf[inside, j].max())  # NaN stays NaN, as in max()
                settled = inside & (t >= a + self.settle)
                if settled.any():
                    err = f_hat[settled, j] - f[settled, j]
                    self.n_settled[k] += err.size
                    self.sum_err2[k] += float(np.sum(err ** 2))
                    self.sum_f2[k] += float(np.sum(f[settled, j] ** 2))
                    self.max_err[k] = np.maximum(self.max_err[k], np.abs(err).max())
        any_fault = np.zeros(len(t), bool)
        own = np.zeros((len(t), self.p), bool)
        for k, (j, a, b) in enumerate(self.windows):
            if not self.seen[k]:  # no sample inside (yet: and none later can be before this block's)
                if flags is not None:
                    before = np.flatnonzero(t < a)
                    if before.size:
                        self.up_before[k] = bool(flags[before[-1], j])
                continue
            near = (t >= a) & (t <= b + self.grace)
            any_fault |= near
            own[:, j] |= near
            if flags is not None:
                before = np.flatnonzero(t < a)
                if before.size:
                    self.up_before[k] = bool(flags[before[-1], j])
            if flags is not None and np.isnan(self.first_flag[k]):
                hit = np.flatnonzero(flags[:, j] & near)
                if hit.size:
                    self.first_flag[k] = float(t[hit[0]])
            after = np.flatnonzero((t > b) & (t <= b + 5.0))
            if after.size:
                self.last_after[k] = float(t[after[-1]])
                above = after[np.abs(f_hat[after, j]) >= 0.05 * self.amp[k]]
                if above.size:
                    self.last_above[k] = float(t[above[-1]])
        free = (t >= self.start_settle) & ~any_fault
        if free.any():
            self.n_free += int(free.sum())
            self.sum_free2 += np.sum(f_hat[free] ** 2, axis=0)
            self.max_free = np.maximum(self.max_free, np.abs(f_hat[free]).max(axis=0))
            if r is not None:
                self.max_r = float(np.maximum(self.max_r, np.abs(r[free]).max()))
        if flags is not None:
            ext = np.vstack([self.prev_flags[None, :], flags]).astype(np.int8)
            rising = np.diff(ext, axis=0) == 1  # (K, p): a flag's rising edge at each sample
            rising &= (t >= self.start_settle)[:, None]
            self.false_alarms += np.sum(rising & ~any_fault[:, None], axis=0)
            self.isolation += np.sum(rising & any_fault[:, None] & ~own, axis=0)
            self.prev_flags = flags[-1].astype(bool)
        if x is None or x_hat is None:
            self.states_ok = False
        elif self.states_ok is not False:
            self.states_ok = True
            sel = t >= self.start_settle
            d2 = np.sum((x[sel] - x_hat[sel]) ** 2, axis=0)
            self.sum_state2 = d2 if self.sum_state2 is None else self.sum_state2 + d2
            self.n_state += int(sel.sum())

    def result(self) -> RunMetrics:
        """The metrics of every block so far."""
        p = self.p
        faults = []
        for k, (j, a, b) in enumerate(self.windows):
            if not self.seen[k]:
                continue
            n = self.n_settled[k]
            rmse = float(np.sqrt(self.sum_err2[k] / n)) if n else np.nan
            frms = float(np.sqrt(self.sum_f2[k] / n)) if n else np.nan
            delay = None
            up = bool(self.with_flags and self.up_before[k])
            if self.with_flags and not up:
                delay = None if np.isnan(self.first_flag[k]) else float(self.first_flag[k] - a)
            if np.isnan(self.last_above[k]):
                recovery = 0.0
            elif self.last_above[k] == self.last_after[k]:
                recovery = None  # still above at the end of the look-ahead (or of the record)
            else:
                recovery = float(self.last_above[k] - b)
            faults.append(FaultMetrics(j, self.labels[j], a, b, float(self.amp[k]), frms, rmse,
                                       float(self.max_err[k]) if n else np.nan, delay, recovery, up))
        if self.n_free:
            ff_rms, ff_max = np.sqrt(self.sum_free2 / self.n_free), self.max_free.copy()
        else:
            ff_rms, ff_max = np.full(p, np.nan), np.full(p, np.nan)
        srmse = np.full(0, np.nan)
        if self.states_ok and self.sum_state2 is not None:
            srmse = np.sqrt(self.sum_state2 / self.n_state) if self.n_state else np.full(len(self.sum_state2), np.nan)
        return RunMetrics(faults, ff_rms, ff_max, self.max_r if (self.n_free and self.max_r > -np.inf or np.isnan(self.max_r)) else np.nan, self.false_alarms.copy(),
                          self.isolation.copy(), srmse, dict(channels=self.labels), self.t_last)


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
    t = np.asarray(t, float)
    acc = MetricsAccumulator(windows, f.shape[1], labels, settle, grace, start_settle)
    acc.add(t - t[0], f, f_hat, flags, x, x_hat, r)
    return acc.result()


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
                     ["flag already up" if runs[nm].faults[k].flag_up_at_onset else
                      _fmt(None if runs[nm].faults[k].detection_delay is None else runs[nm].faults[k].detection_delay * 1e3, ".1f")
                      for nm in names]))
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
