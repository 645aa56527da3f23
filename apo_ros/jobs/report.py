"""``report``: a bag's Figures 2-5 as PNG and, where the true f is in the bag, the metrics table,
streaming: memory does not grow with the bag's length.

Per observer namespace, the samples are the stamps that f_hat, residual (and f, when the bag has
the true f) share, aligned by stamp as the bag is read (io/chunks.py, a block at a time). Two
passes: the first finds the first stamp (t = 0), the number of samples and, from the true f,
the fault windows (``fault_windows_from_truth``); the second computes the metrics in running
sums (``MetricsAccumulator``, the rule ``simulate`` and the demo use) and what the figures need:
every sample up to ``RAW_LIMIT`` samples, beyond that a min/max envelope of ``ENVELOPE_BINS``
bins per curve (the figure then looks as a plot of every sample would at its resolution). The
flags are the observer's fault_state (effort[] per sample) when the bag has it, else the state
its /diagnostics reported (a step function of their stamps).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..core.pipeline import DIVERGED_ABSOLUTE, first_divergence
from ..errors import BagError, DesignError, ParameterError
from ..io.bag import BagReader
from ..io.cdr import CdrError, decode_joint_state, decode_joint_states
from ..sim.metrics import MetricsAccumulator, RunMetrics, WindowFinder, metrics_table
from ..sim.plots import paper_figures
from ..sim.simulation import channel_names

RAW_LIMIT = 100_000  # samples per namespace up to which the figures plot every sample
ENVELOPE_BINS = 2_000  # min/max bins per curve beyond that
MAX_PENDING = 1_000_000  # samples one topic may run ahead of another before they are aligned without it
BLOCK = 200_000  # messages read at a time


@dataclass
class Report:
    """What ``make_report`` wrote and found: the PNG files, the metrics per namespace (where the
    bag has the true f), the table, the damage found in the bag, samples per namespace, stamps
    that came after later ones had been aligned (left out) and whether the figures are envelopes."""

    files: list[Path]
    metrics: dict[str, RunMetrics]
    table: str
    damage: str
    samples: dict[str, int] = field(default_factory=dict)
    late: int = 0
    envelope: bool = False


def decode_rows(block, rows: np.ndarray, fields: tuple[str, ...] = ("position",)):
    """The JointState messages ``rows`` of a read block, decoded: (stamps (K,), one (K, n) array
    per field, names of the first); messages that do not decode, or whose arrays differ in length
    from the first decoded one, are left out (K <= len(rows)), in their order otherwise."""
    n = len(rows)
    keep = np.zeros(n, bool)
    stamps = np.zeros(n, np.int64)
    arrays: list[np.ndarray] | None = None
    names: list[str] | None = None
    sizes = block.size[rows]
    for size in np.unique(sizes):
        grp = np.flatnonzero(sizes == size)
        try:
            st, *vals, nm, same = decode_joint_states(block.rows_equal_size(rows[grp]), fields)
        except CdrError:
            st, vals, nm, same = None, None, None, np.zeros(len(grp), bool)
        if same.any():
            if arrays is None:
                arrays = [np.zeros((n, v.shape[1])) for v in vals]
                names = nm
            if all(v.shape[1] == a.shape[1] for v, a in zip(vals, arrays)):
                sel = grp[same]
                stamps[sel] = st[same]
                for a, v in zip(arrays, vals):
                    a[sel] = v[same]
                keep[sel] = True
        if fields == ("position",):  # the rest one by one (effort etc. only in the common layout)
            for k in grp[~same]:
                try:
                    s, v, nm1 = decode_joint_state(block.data(int(rows[k])))
                except CdrError:
                    continue
                if arrays is None:
                    arrays, names = [np.zeros((n, len(v)))], nm1
                if len(v) == arrays[0].shape[1]:
                    stamps[k], arrays[0][k], keep[k] = s, v, True
    if arrays is None:
        return np.zeros(0, np.int64), [np.zeros((0, 0)) for _ in fields], None
    return stamps[keep], [a[keep] for a in arrays], names


def _last_unique(stamps: np.ndarray, values: list[np.ndarray]):
    """Sorted unique stamps, each with the values of its last message."""
    order = np.lexsort((np.arange(len(stamps)), stamps))
    s = stamps[order]
    last = np.ones(len(s), bool)
    last[:-1] = s[1:] != s[:-1]
    pick = order[last]
    return stamps[pick], [v[pick] for v in values]


class StampAligner:
    """Samples of several topics aligned by stamp as they are read: a stamp is a sample when
    every ``required`` topic has it (the last message of a stamp counts); ``optional`` topics'
    values come along where they have the stamp (a mask says where). A stamp is final once every
    required topic has gone past it (or a topic ran ``MAX_PENDING`` ahead); a message with a
    stamp at or before one already final is ``late`` and left out."""

    def __init__(self, required: list[str], optional: list[str] = ()):
        self.required, self.optional = list(required), list(optional)
        self.pending: dict[str, list] = {t: [] for t in self.required + self.optional}
        self.newest = {t: None for t in self.required}
        self.done_until: int | None = None  # every stamp below this is final
        self.late = 0

    def add(self, topic: str, stamps: np.ndarray, values: list[np.ndarray]) -> None:
        if not len(stamps):
            return
        if self.done_until is not None:
            ok = stamps >= self.done_until
            self.late += int((~ok).sum())
            stamps, values = stamps[ok], [v[ok] for v in values]
            if not len(stamps):
                return
        self.pending[topic].append((stamps, values))
        if topic in self.newest:
            top = int(stamps.max())
            self.newest[topic] = top if self.newest[topic] is None else max(self.newest[topic], top)

    def _take(self, topic: str, until: int | None):
        parts = self.pending[topic]
        if not parts:
            return np.zeros(0, np.int64), None
        stamps = np.concatenate([p[0] for p in parts])
        values = [np.concatenate([p[1][i] for p in parts]) for i in range(len(parts[0][1]))]
        if until is None:
            self.pending[topic] = []
        else:
            now = stamps < until
            self.pending[topic] = [(stamps[~now], [v[~now] for v in values])] if (~now).any() else []
            stamps, values = stamps[now], [v[now] for v in values]
        return _last_unique(stamps, values) if len(stamps) else (stamps, None)

    def emit(self, final: bool = False):
        """(stamps (K,), {topic: values list}, {optional topic: mask (K,)}) of the samples now
        final, in stamp order; None when there are none."""
        if final:
            until = None
        else:
            if any(v is None for v in self.newest.values()):
                return None
            until = min(self.newest.values())  # every required topic has reached it
            longest = max(sum(len(p[0]) for p in self.pending[t]) for t in self.required)
            if longest > MAX_PENDING:  # one topic far behind: align without waiting for it
                t = max(self.required, key=lambda t: sum(len(p[0]) for p in self.pending[t]))
                s = np.sort(np.concatenate([p[0] for p in self.pending[t]]))
                until = max(until, int(s[-MAX_PENDING // 2]))
            if self.done_until is not None and until <= self.done_until:
                return None
        taken = {t: self._take(t, until) for t in self.required + self.optional}
        if until is not None:
            self.done_until = until
        keys = None
        for t in self.required:
            s = taken[t][0]
            keys = s if keys is None else np.intersect1d(keys, s, assume_unique=True)
        if keys is None or not len(keys):
            return None
        out, masks = {}, {}
        for t in self.required + self.optional:
            s, vals = taken[t]
            if vals is None:
                out[t], masks[t] = None, np.zeros(len(keys), bool)
                continue
            pos = np.searchsorted(s, keys)
            pos_c = np.minimum(pos, len(s) - 1)
            have = s[pos_c] == keys
            out[t] = [v[pos_c] for v in vals]
            masks[t] = have
        return keys, out, masks


class _Namespace:
    """One observer namespace's topics and what the passes gather."""

    def __init__(self, ns: str, topics: set[str]):
        self.ns = ns
        self.name = ns or "/"
        self.has = {k: f"{ns}/{k}" in topics for k in ("f", "x", "x_hat", "fault_state")}
        self.topic = {k: f"{ns}/{k}" for k in ("f_hat", "residual", "f", "x", "x_hat", "fault_state")}
        self.labels: list[str] | None = None
        self.f_decoded = 0
        self.n = 0
        self.t0: int | None = None
        self.diag: list[tuple[int, dict]] = []
        self.with_f = False
        self.windows: list[tuple[int, float, float]] = []
        self.t_last: int | None = None

    def aligner(self, with_f: bool, optional: bool) -> StampAligner:
        req = [self.topic["f_hat"], self.topic["residual"]] + ([self.topic["f"]] if with_f else [])
        opt = [self.topic[k] for k in ("x", "x_hat", "fault_state") if optional and self.has[k]]
        return StampAligner(req, opt)


def _diagnostics(block, rows, namespaces: dict[str, _Namespace]) -> None:
    """The fault flags in this block's /diagnostics, per namespace (ROS's deserializer: they are
    a few per second)."""
    try:
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.serialization import deserialize_message
    except ImportError:
        return
    for i in rows:
        try:
            arr = deserialize_message(block.data(int(i)), DiagnosticArray)
        except Exception:  # a damaged message: skip it
            continue
        stamp = arr.header.stamp.sec * 1_000_000_000 + arr.header.stamp.nanosec
        for st in arr.status:
            for nsd in namespaces.values():
                if st.name.endswith(f": {nsd.ns or '/'}"):
                    nsd.diag.append((stamp, {kv.key: kv.value for kv in st.values}))


def _passes(reader: BagReader, topics: list[str], handle, progress, done: int, total: int) -> int:
    """One pass over ``topics``: ``handle(block, topic_of_channel, rows_of_topic)`` per block."""
    for block, topic_of in reader.blocks(topics, max_messages=BLOCK, read_ahead=2):
        names = np.array(topic_of + [""], dtype=object)
        ch = names[np.where(block.channel >= 0, block.channel, len(topic_of))]
        rows: dict[str, np.ndarray] = {}
        for t in set(ch.tolist()):
            rows[t] = np.flatnonzero(ch == t)
        handle(block, rows)
        done += len(block)
        if progress is not None:
            progress(min(done, total), total)
    return done


class _Figures:
    """What one namespace's figures need: every sample (up to RAW_LIMIT) or min/max envelopes."""

    def __init__(self, raw: bool, t_end: float, p: int, m: int, with_f: bool, with_flags: bool):
        self.raw = raw
        self.parts: dict[str, list] = {"t": [], "r": [], "f_hat": [], "f": [], "flags": []}
        if not raw:
            self.w = max(t_end, 1e-9) / ENVELOPE_BINS
            self.lo = {k: np.full((ENVELOPE_BINS, c), np.inf) for k, c in (("r", m), ("f_hat", p), ("f", p))}
            self.hi = {k: np.full((ENVELOPE_BINS, c), -np.inf) for k, c in (("r", m), ("f_hat", p), ("f", p))}
            self.flag = np.zeros((ENVELOPE_BINS, p), bool)
        self.with_f, self.with_flags = with_f, with_flags

    def add(self, t, r, f_hat, f, flags) -> None:
        if self.raw:
            for k, v in (("t", t), ("r", r), ("f_hat", f_hat), ("f", f), ("flags", flags)):
                if v is not None:
                    self.parts[k].append(v)
            return
        b = np.minimum((t / self.w).astype(np.int64), ENVELOPE_BINS - 1)
        u, first = np.unique(b, return_index=True)
        for k, v in (("r", r), ("f_hat", f_hat), ("f", f)):
            if v is None:
                continue
            self.lo[k][u] = np.fmin(self.lo[k][u], np.minimum.reduceat(v, first, axis=0))
            self.hi[k][u] = np.fmax(self.hi[k][u], np.maximum.reduceat(v, first, axis=0))
        if flags is not None:
            self.flag[u] |= np.logical_or.reduceat(flags, first, axis=0)

    def series(self, n: int | None = None) -> tuple[np.ndarray, dict]:
        """(t, {"r", "f_hat", "f", "flags"}) for paper_figures; raw ones cut to ``n`` samples."""
        if self.raw:
            cat = {k: (np.concatenate(v)[:n] if v else None) for k, v in self.parts.items()}
            return cat["t"], cat
        lo = np.arange(ENVELOPE_BINS) * self.w
        t = np.column_stack([lo, lo + 0.5 * self.w]).ravel()  # two points per bin: its min, then its max

        def env(k):
            a, b = self.lo[k], self.hi[k]
            y = np.stack([a, b], axis=1).reshape(2 * ENVELOPE_BINS, -1)
            y[~np.isfinite(y)] = np.nan  # an empty bin: a break in the curve
            return y
        out = {"r": env("r"), "f_hat": env("f_hat"), "f": env("f") if self.with_f else None,
               "flags": np.repeat(self.flag, 2, axis=0) if self.with_flags else None}
        return t, out


def make_report(bag: str | Path, out_dir: str | Path, namespaces: list[str] | None = None,
                progress=None, raw_limit: int = RAW_LIMIT) -> Report:
    """Figures 2-5 (PNG, one column per observer namespace) and, where the true f was recorded,
    the metrics table, from a bag with f_hat and residual topics, in memory bounded
    independently of the bag's length.

    Parameters
    ----------
    bag : str or Path
        The bag folder.
    out_dir : str or Path
        Folder for the PNG files (made if missing).
    namespaces : list of str, optional
        Observer namespaces (default: every one with an f_hat topic).
    progress : callable(done, total), optional
        Called as messages are read (both passes).
    raw_limit : int
        Samples per namespace up to which the figures plot every sample (beyond: envelopes).

    Returns
    -------
    Report
    """
    reader = BagReader(bag)
    found = sorted({t.rsplit("/", 1)[0] for t in reader.topics if t.endswith("/f_hat")})
    namespaces = [n.rstrip("/") for n in namespaces] if namespaces else found
    if not namespaces:
        raise BagError("no */f_hat topic: nothing to report (run `offline` on it first?)", str(bag))
    spaces: dict[str, _Namespace] = {}
    for ns in namespaces:
        for t in ("f_hat", "residual"):
            if f"{ns}/{t}" not in reader.topics:
                raise BagError(f"missing topic {ns}/{t}", str(bag))
        spaces[ns] = _Namespace(ns, set(reader.topics))
    reader.check_types([t for n in spaces.values() for k, t in n.topic.items() if n.has.get(k, True)])
    counts = {t: info.count for t, info in reader.topics.items()}

    # pass 1: first stamp, sample count and the fault windows, per namespace; the diagnostics
    p1 = {ns: (n.aligner(False, False), n.aligner(True, False) if n.has["f"] else None) for ns, n in spaces.items()}
    finders: dict[str, WindowFinder] = {}
    first = {ns: [None, None] for ns in spaces}
    sizes = {ns: [0, 0] for ns in spaces}
    lasts = {ns: [None, None] for ns in spaces}

    def take1(ns, k, got):
        if got is None:
            return
        keys, vals, _ = got
        n = spaces[ns]
        if first[ns][k] is None:
            first[ns][k] = int(keys[0])
        sizes[ns][k] += len(keys)
        lasts[ns][k] = int(keys[-1])
        if k == 1:
            f = vals[n.topic["f"]][0]
            if ns not in finders:
                finders[ns] = WindowFinder(f.shape[1])
            finders[ns].add((keys - first[ns][1]) / 1e9, f)

    def pass1(block, rows):
        if "/diagnostics" in rows:
            _diagnostics(block, rows["/diagnostics"], spaces)
        for ns, n in spaces.items():
            for key in ("f_hat", "residual", "f"):
                t = n.topic[key]
                if t not in rows or (key == "f" and not n.has["f"]):
                    continue
                st, vals, names = decode_rows(block, rows[t])
                if key == "f_hat" and names is not None and n.labels is None:
                    n.labels = names
                if key == "f":
                    n.f_decoded += len(st)
                for k, al in enumerate(p1[ns]):
                    if al is not None and t in al.pending:
                        al.add(t, st, vals)
            for k, al in enumerate(p1[ns]):
                if al is not None:
                    take1(ns, k, al.emit())

    topics1 = sorted({t for n in spaces.values() for k in ("f_hat", "residual", "f") for t in [n.topic[k]]
                      if t in reader.topics} | ({"/diagnostics"} if "/diagnostics" in reader.topics else set()))
    topics2 = sorted({t for n in spaces.values() for k, t in n.topic.items() if t in reader.topics})
    total = sum(counts.get(t, 0) for t in topics1) + sum(counts.get(t, 0) for t in topics2)
    done = _passes(reader, topics1, pass1, progress, 0, total)
    for ns in spaces:
        for k, al in enumerate(p1[ns]):
            if al is not None:
                take1(ns, k, al.emit(final=True))
    for ns, n in spaces.items():
        n.with_f = n.has["f"] and n.f_decoded > 0
        k = 1 if n.with_f else 0
        n.t0, n.n, n.t_last = first[ns][k], sizes[ns][k], lasts[ns][k]
        if not n.n:
            raise BagError(f"{n.name}: no stamps shared by f_hat and residual" + (" and f" if n.with_f else ""),
                           str(bag))
        n.windows = finders[ns].windows() if n.with_f and ns in finders else []
        n.diag.sort(key=lambda r: r[0])
    duration = max((n.t_last - n.t0) / 1e9 for n in spaces.values())  # the envelopes' common time axis

    # pass 2: metrics and figures
    raw = all(n.n <= raw_limit for n in spaces.values())
    p2 = {ns: n.aligner(n.with_f, True) for ns, n in spaces.items()}
    accs: dict[str, MetricsAccumulator] = {}
    figs: dict[str, _Figures] = {}
    late1 = sum(al.late for pair in p1.values() for al in pair if al is not None)

    def flags_for(n: _Namespace, keys, vals, masks, p):
        fs = n.topic["fault_state"]
        if n.has["fault_state"]:
            if vals.get(fs) is None:
                return np.zeros((len(keys), p), bool)
            eff = vals[fs][0]
            return (eff[:, :p] > 0.5) & masks[fs][:, None] if eff.shape[1] >= p else np.zeros((len(keys), p), bool)
        if not n.diag:
            return None
        stamps = np.array([d[0] for d in n.diag])
        idx = np.searchsorted(stamps, keys, side="right") - 1
        flags = np.zeros((len(keys), p), bool)
        for j, lab in enumerate(n.labels or []):
            v = np.array([d[1].get(f"fault.{lab}") == "true" for d in n.diag])
            ok = idx >= 0
            flags[ok, j] = v[idx[ok]]
        return flags

    def take2(ns, got):
        if got is None:
            return
        keys, vals, masks = got
        n = spaces[ns]
        f_hat, r = vals[n.topic["f_hat"]][0], vals[n.topic["residual"]][0]
        p, m = f_hat.shape[1], r.shape[1]
        if n.labels is None:
            n.labels = [f"u{j + 1}" for j in range(p)]
        t = (keys - n.t0) / 1e9
        k = first_divergence(f_hat, None, np.full(p, DIVERGED_ABSOLUTE))
        if k is not None:  # a diverged estimate is never a metric
            raise DesignError(f"{n.name}: f_hat at {t[k]:.6f} s is {f_hat[k].tolist()}: the estimate diverged in this "
                              "run (non-finite, or beyond 1e12); no figures or metrics are made of it", str(bag))
        f = vals[n.topic["f"]][0] if n.with_f else None
        flags = flags_for(n, keys, vals, masks, p)
        xs = []
        for k in ("x", "x_hat"):
            tk = n.topic[k]
            xs.append(vals[tk][0] if n.has[k] and vals.get(tk) is not None and masks[tk].all() else None)
        if ns not in figs:
            figs[ns] = _Figures(raw, duration, p, m, n.with_f, flags is not None)
            if n.with_f:
                accs[ns] = MetricsAccumulator(n.windows, p, channel_names(n.labels))
        if n.with_f:
            accs[ns].add(t, f, f_hat, flags, xs[0], xs[1], r)
        figs[ns].add(t, r, f_hat, f, flags)

    def pass2(block, rows):
        for ns, n in spaces.items():
            al = p2[ns]
            for key in ("f_hat", "residual", "f", "x", "x_hat", "fault_state"):
                t = n.topic[key]
                if t not in rows or t not in al.pending:
                    continue
                fields = ("position", "velocity", "effort") if key == "fault_state" else ("position",)
                st, vals, _ = decode_rows(block, rows[t], fields)
                if key == "fault_state":
                    vals = vals[2:]
                al.add(t, st, vals)
            take2(ns, al.emit())

    _passes(reader, topics2, pass2, progress, done, total)
    for ns in spaces:
        take2(ns, p2[ns].emit(final=True))
    late = max(late1, sum(al.late for al in p2.values()))

    cut = min(n.n for n in spaces.values()) if raw else None  # side by side on one time axis
    runs, t_ref, f_true, windows = {}, None, None, []
    for ns, n in spaces.items():
        t, ser = figs[ns].series(cut)
        runs[n.name] = {"r": ser["r"], "f_hat": ser["f_hat"], "flags": ser["flags"]}
        if t_ref is None:
            t_ref = t
        if n.with_f:
            if f_true is None:
                f_true = ser["f"]
            windows = n.windows
    try:
        files = paper_figures(out_dir, t_ref, runs, f_true, windows, title=Path(bag).name)
    except OSError as exc:  # each figure is written to a temporary name, then renamed: none is half-written
        raise ParameterError(f"cannot write the figures ({exc.strerror or exc})", f"--out {out_dir}") from None
    mets = {spaces[ns].name: a.result() for ns, a in accs.items()}
    table = metrics_table(mets) if mets else "(no true f in the bag: no metrics)"
    return Report(files, mets, table, reader.damage, {n.name: n.n for n in spaces.values()}, late, not raw)
