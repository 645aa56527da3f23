"""Where the model's signals come from on a real robot, and how samples are made of them (no ROS).

A **sources file** (format ``apo_ros/sources/1``, docs/formats.md#sources-file) maps every input,
output and θ label of the model to one number in one topic's messages: ``{topic, type, field,
scale, offset}`` (value = scale * field + offset). ``sources_from_dict`` checks its structure
against the model's labels; the io layer (io/sources.py) checks the types and field paths against
the message definitions and reads the numbers out of the messages.

The **sample rule** (``Assembler``), the same live and offline:

* Every message has a time: its header stamp when its type has a ``header``, else the time it
  was received (live) or logged (bag).
* A sample is formed when every output topic has a message within ``tolerance`` of one time:
  the first output topic (the one of the first output label) gives the sample its time T, each
  other output topic its message nearest in order (the oldest not yet used; an output message
  with no partner within the tolerance is dropped and counted).
* Each input and θ is the newest value with time <= T + tolerance, held: a sample whose held
  value of some signal is older than that signal's ``hold`` (inputs, parameters), or that has
  none yet, is skipped - counted, and named on /diagnostics and in offline's summary (which
  signal, which topic, since when).
* A complete sample waits for its inputs until every input/θ topic has sent a message newer
  than T + tolerance, or until the next sample's outputs are complete (at most one output
  period); then its inputs are taken from what has arrived. Offline the messages arrive in log
  time order, live in the order they are received.

``Assembler.push`` applies the rule message by message (the live node, and any block offline
that is not regular); ``Assembler.run_block`` applies it to a whole block of messages at once
with numpy when the block is regular (every topic's times increasing, the output topics pairing
one to one, every input used already there when its sample's outputs completed), and otherwise
pushes it message by message: the same samples either way (a test checks it on random streams).
"""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

from ..errors import ApoError, quote

SOURCES_FORMAT = "apo_ros/sources/1"
ROLES = ("input", "output", "parameter")
DEFAULT_TOLERANCE = 0.0002  # s
DEFAULT_HOLD = {"inputs": 0.01, "parameters": 0.1}  # s
MAX_SIGNALS = 256
SPLIT_BELOW = 64  # messages: an irregular block smaller than this goes message by message


class SourcesError(ApoError):
    """A sources file that is malformed or does not fit the model or the messages."""


@dataclass(frozen=True)
class Signal:
    """One model signal and where it comes from."""

    label: str
    role: str  # input, output, parameter
    index: int  # in u, y or theta
    topic: str
    type: str  # pkg/msg/Name
    field: str  # field path (io/msgdef.py)
    scale: float = 1.0
    offset: float = 0.0


@dataclass(frozen=True)
class Timing:
    tolerance_ns: int
    hold_inputs_ns: int
    hold_parameters_ns: int


@dataclass
class TopicPlan:
    """What one topic carries: its type and its signals (the order of the values read from it)."""

    topic: str
    type: str
    signals: list[Signal] = field(default_factory=list)

    @property
    def paths(self) -> list[str]:
        return [s.field for s in self.signals]

    @property
    def is_output(self) -> bool:
        return any(s.role == "output" for s in self.signals)

    @property
    def is_held(self) -> bool:
        return any(s.role != "output" for s in self.signals)


@dataclass
class SourceMap:
    """A checked sources file: the signals by label, the timing, the topics (outputs first, the
    first output label's topic first)."""

    signals: dict[str, Signal]
    timing: Timing
    topics: dict[str, TopicPlan]
    source: str = ""

    @property
    def output_topics(self) -> list[str]:
        return [t for t, p in self.topics.items() if p.is_output]

    @property
    def held_topics(self) -> list[str]:
        return [t for t, p in self.topics.items() if p.is_held]


def _num(v: Any, where: str, positive: bool = False) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v) or (positive and v <= 0) \
            or (not positive and v < 0 and where.endswith(("tolerance", "inputs", "parameters"))):
        want = "a positive number" if positive else "a finite number"
        raise SourcesError(f"must be {want}, got {quote(v)}", where)
    return float(v)


def sources_from_dict(doc: Any, labels: dict[str, Sequence[str]], source: str = "<sources>") -> SourceMap:
    """A sources document for a model with ``labels`` {"inputs": [...], "outputs": [...],
    "parameters": [...]}. SourcesError naming the file, the signal and the culprit: an unknown or
    missing label, a bad entry, a topic mapped with two types, a malformed timing."""
    def w(what: str) -> str:
        return f"{source}: {what}"

    if not isinstance(doc, dict):
        raise SourcesError("a sources file is a YAML mapping", source)
    fmt = doc.get("format")
    if fmt != SOURCES_FORMAT:
        raise SourcesError(f"unsupported format {quote(fmt)}, expected {SOURCES_FORMAT!r}", w("format"))
    extra = sorted(set(map(str, doc)) - {"format", "signals", "timing"})
    if extra:
        raise SourcesError("unknown field (fields: format, signals, timing)", w(extra[0]))
    raw = doc.get("signals")
    if not isinstance(raw, dict) or not raw:
        raise SourcesError("expected a mapping label: {topic, type, field[, scale, offset]}", w("signals"))
    if len(raw) > MAX_SIGNALS:
        raise SourcesError(f"{len(raw)} signals, at most {MAX_SIGNALS}", w("signals"))
    role_of = {}
    for role, key in (("input", "inputs"), ("output", "outputs"), ("parameter", "parameters")):
        for i, lab in enumerate(labels.get(key, ())):
            role_of[lab] = (role, i)
    unknown = [k for k in raw if k not in role_of]
    if unknown:
        raise SourcesError(f"{quote(unknown[0])} is not a label of the model (inputs {list(labels.get('inputs', ()))}, "
                           f"outputs {list(labels.get('outputs', ()))}, parameters {list(labels.get('parameters', ()))})",
                           w(f"signals.{unknown[0]}"))
    missing = [k for k in role_of if k not in raw]
    if missing:
        raise SourcesError(f"no source for {', '.join(map(repr, missing))}: every input, output and parameter of the "
                           "model needs one", w("signals"))
    signals: dict[str, Signal] = {}
    types: dict[str, str] = {}
    for lab, entry in raw.items():
        where = w(f"signals.{lab}")
        if not isinstance(entry, dict):
            raise SourcesError("expected {topic, type, field[, scale, offset]}", where)
        bad = sorted(set(map(str, entry)) - {"topic", "type", "field", "scale", "offset"})
        if bad:
            raise SourcesError(f"unknown key {quote(bad[0])} (keys: topic, type, field, scale, offset)", where)
        for key in ("topic", "type", "field"):
            if not isinstance(entry.get(key), str) or not entry[key].strip():
                raise SourcesError(f"needs {key!r} (a non-empty text)", where)
        topic = entry["topic"].strip()
        if not topic.startswith("/") or any(c.isspace() for c in topic) or "//" in topic or len(topic) > 256:
            raise SourcesError(f"topic {quote(topic)} is not an absolute topic name (e.g. /joint_states)", where)
        tname = entry["type"].strip()
        parts = tname.split("/")
        if len(parts) == 2:
            parts = [parts[0], "msg", parts[1]]
        if len(parts) != 3 or not all(p.isidentifier() for p in parts):
            raise SourcesError(f"type {quote(tname)} is not a message type name (e.g. sensor_msgs/msg/JointState)",
                               where)
        tname = "/".join(parts)
        if types.setdefault(topic, tname) != tname:
            raise SourcesError(f"topic {topic} is mapped with two types: {types[topic]} and {tname}", where)
        scale = _num(entry.get("scale", 1.0), f"{where}.scale")
        offset = _num(entry.get("offset", 0.0), f"{where}.offset")
        if scale == 0:
            raise SourcesError("scale 0 makes the signal a constant", f"{where}.scale")
        role, idx = role_of[lab]
        signals[lab] = Signal(lab, role, idx, topic, tname, entry["field"].strip(), scale, offset)
    timing = doc.get("timing", {}) or {}
    if not isinstance(timing, dict) or set(timing) - {"tolerance", "hold"}:
        raise SourcesError("expected {tolerance, hold: {inputs, parameters}}", w("timing"))
    tol = _num(timing.get("tolerance", DEFAULT_TOLERANCE), w("timing.tolerance"))
    hold = timing.get("hold", {}) or {}
    if not isinstance(hold, dict) or set(hold) - {"inputs", "parameters"}:
        raise SourcesError("expected {inputs, parameters} [s]", w("timing.hold"))
    h_in = _num(hold.get("inputs", DEFAULT_HOLD["inputs"]), w("timing.hold.inputs"), positive=True)
    h_par = _num(hold.get("parameters", DEFAULT_HOLD["parameters"]), w("timing.hold.parameters"), positive=True)
    if tol > 1.0 or h_in > 3600 or h_par > 3600:
        raise SourcesError("a tolerance above 1 s or a hold above an hour is not a timing", w("timing"))
    outs = [lab for lab in labels.get("outputs", ())]
    first = signals[outs[0]].topic if outs else None
    order = ([first] if first else []) + [s.topic for s in signals.values() if s.role == "output" and s.topic != first]
    order += [s.topic for s in signals.values() if s.topic not in order]
    topics: dict[str, TopicPlan] = {}
    for t in dict.fromkeys(order):
        topics[t] = TopicPlan(t, types[t], [s for s in signals.values() if s.topic == t])
    return SourceMap(signals, Timing(int(round(tol * 1e9)), int(round(h_in * 1e9)), int(round(h_par * 1e9))), topics,
                     source)


# ----------------------------------------------------------------------------------------------
# the sample rule


@dataclass
class Assembled:
    """Samples made by the assembler: stamps (K,) [ns], u (K, p), y (K, m), theta (K, l), log (K,)
    (the arrival of the message that finalized each)."""

    t: np.ndarray
    u: np.ndarray
    y: np.ndarray
    theta: np.ndarray
    log: np.ndarray

    def __len__(self) -> int:
        return len(self.t)


@dataclass
class Skip:
    """A sample not made: at its time T the held value of ``label`` (on ``topic``) was from
    ``since`` [ns] (None: none yet), older than its hold."""

    t: int
    label: str
    topic: str
    since: int | None


class Assembler:
    """The sample rule (module docstring) for a ``SourceMap`` and the model's sizes (p, m, l).
    ``push(topic, t_ns, values, arrival)`` one message; ``run_block`` many; ``flush`` at the end
    of a bag. Samples come out as ``Assembled``; skipped samples are counted in ``skipped``
    (per label) and listed in ``skips`` (the last 64); output messages without a partner are
    counted in ``unmatched`` (per topic), messages older than their topic's last in ``late``."""

    def __init__(self, sm: SourceMap, p: int, m: int, l: int):  # noqa: E741 - the paper's l
        self.sm = sm
        self.p, self.m, self.l = p, m, l
        self.tol = sm.timing.tolerance_ns
        self.outs = sm.output_topics
        self.held = sm.held_topics
        self.primary = self.outs[0]
        # per output topic: (its signals' indices in y, their positions in the topic's values)
        self._ymap = {t: [(s.index, k, s.scale, s.offset) for k, s in enumerate(sm.topics[t].signals)
                          if s.role == "output"] for t in self.outs}
        self._hmap = {t: [(s.role, s.index, k, s) for k, s in enumerate(sm.topics[t].signals) if s.role != "output"]
                      for t in self.held}
        self.hold = {"input": sm.timing.hold_inputs_ns, "parameter": sm.timing.hold_parameters_ns}
        self.max_hold = max(self.hold.values())
        self.reset()

    def reset(self, keep_counts: bool = False) -> None:
        """Start afresh: nothing waiting, nothing held; the counts too unless ``keep_counts``."""
        self.pending: dict[str, deque] = {t: deque() for t in self.outs}  # (t, values, arrival)
        self.hist: dict[str, deque] = {t: deque() for t in self.held}  # (t, values, arrival)
        self.ready: deque = deque()  # (T, y, completion arrival)
        self.last: dict[str, int] = {}
        if keep_counts and hasattr(self, "skipped"):
            return
        self.skipped: dict[str, int] = {lab: 0 for lab, s in self.sm.signals.items() if s.role != "output"}
        self.skips: deque[Skip] = deque(maxlen=64)
        self.unmatched: dict[str, int] = {t: 0 for t in self.outs}
        self.late: dict[str, int] = {t: 0 for t in self.sm.topics}
        self.arrivals = 0
        self.changes = 0  # bumped with every skip, unmatched or late message: nothing new to report when equal
        self._none = self._empty()

    # -- message by message ---------------------------------------------------------------------
    def push(self, topic: str, t: int, values, arrival: int | None = None) -> Assembled:
        """One message's values (in the order of its topic's signals) at time ``t`` [ns]."""
        if arrival is None:
            arrival = self.arrivals
        self.arrivals = max(self.arrivals, arrival + 1)
        last = self.last.get(topic)
        if last is not None and t <= last:
            self.late[topic] += 1
            self.changes += 1
            return self._none
        self.last[topic] = t
        entry = (int(t), list(values), int(arrival))
        if topic in self.hist:
            self.hist[topic].append(entry)
        if topic in self.pending:
            self.pending[topic].append(entry)
            self._match()
        return self._finalize(False)

    def flush(self) -> Assembled:
        """At the end of a bag: every complete sample is finalized with what has arrived."""
        return self._finalize(True)

    def _match(self) -> None:
        pend, tol = self.pending, self.tol
        while all(pend[o] for o in self.outs):
            T = pend[self.primary][0][0]
            for o in self.outs[1:]:
                q = pend[o]
                while q and q[0][0] < T - tol:
                    q.popleft()
                    self.unmatched[o] += 1
                    self.changes += 1
            if not all(pend[o] for o in self.outs):
                return
            if any(pend[o][0][0] > T + tol for o in self.outs[1:]):
                pend[self.primary].popleft()
                self.unmatched[self.primary] += 1
                self.changes += 1
                continue
            y = np.zeros(self.m)
            done = 0
            for o in self.outs:
                _, vals, arr = pend[o].popleft()
                done = max(done, arr)
                for i, k, sc, off in self._ymap[o]:
                    y[i] = sc * vals[k] + off
            self.ready.append((T, y, done))

    def _known(self, T: int) -> bool:
        """Every held topic has sent a message newer than T + tolerance."""
        lim = T + self.tol
        return all(self.last.get(h, -1 << 62) > lim for h in self.held)

    def _finalize(self, final: bool) -> Assembled:
        rows = []
        while self.ready:
            T, y, done = self.ready[0]
            if not (final or len(self.ready) > 1 or self._known(T)):
                break
            self.ready.popleft()
            got = self._resolve(T)
            if got is not None:
                rows.append((T, got[0], y, got[1], max(done, self.arrivals - 1)))
            self._prune(T)
        if not rows:
            return self._none
        if len(rows) == 1:  # the live case: one sample per message
            T, u, y, th, log = rows[0]
            return Assembled(np.array([T], np.int64), u.reshape(1, self.p), y.reshape(1, self.m),
                             th.reshape(1, self.l), np.array([log], np.int64))
        return Assembled(np.array([r[0] for r in rows], np.int64), np.array([r[1] for r in rows]).reshape(-1, self.p),
                         np.array([r[2] for r in rows]).reshape(-1, self.m),
                         np.array([r[3] for r in rows]).reshape(-1, self.l), np.array([r[4] for r in rows], np.int64))

    def _resolve(self, T: int):
        u, th = np.zeros(self.p), np.zeros(self.l)
        lim = T + self.tol
        for h in self.held:
            q = self.hist[h]
            entry = None
            for e in reversed(q):
                if e[0] <= lim:
                    entry = e
                    break
            for role, idx, k, s in self._hmap[h]:
                if entry is None or T - entry[0] > self.hold[role]:
                    self._skip(T, s, None if entry is None else entry[0])
                    return None
                v = s.scale * entry[1][k] + s.offset
                if role == "input":
                    u[idx] = v
                else:
                    th[idx] = v
        return u, th

    def _skip(self, T: int, s: Signal, since: int | None) -> None:
        self.skipped[s.label] += 1
        self.changes += 1
        self.skips.append(Skip(int(T), s.label, s.topic, since))

    def _prune(self, T: int) -> None:
        """Drop held values no later sample can use: those older than the newest one at or
        before T + tolerance (samples only get later)."""
        lim = T + self.tol
        for q in self.hist.values():
            while len(q) > 1 and q[1][0] <= lim:
                q.popleft()

    def _empty(self) -> Assembled:
        z = np.zeros(0, np.int64)
        return Assembled(z, np.zeros((0, self.p)), np.zeros((0, self.m)), np.zeros((0, self.l)), z)

    # -- a block at once ------------------------------------------------------------------------
    def run_block(self, t: dict[str, np.ndarray], vals: dict[str, np.ndarray], arrival: dict[str, np.ndarray]
                  ) -> Assembled:
        """Every message of a block, per topic: times (R,) [ns], values (R, k) and arrival
        positions (R,) (unique, increasing in the order the messages came). The same as pushing
        them in arrival order (``push``), computed with numpy where the block is regular."""
        got = self._vectorised(t, vals, arrival)
        if got is not None:
            return got
        n = sum(len(a) for a in arrival.values())
        if n > SPLIT_BELOW:  # not regular as a whole: each half may be (a dropped message spoils one piece)
            cut = int(np.median(np.concatenate([a for a in arrival.values() if len(a)])))
            halves = []
            for upper in (False, True):
                sel = {tp: (a > cut) if upper else (a <= cut) for tp, a in arrival.items()}
                halves.append(self.run_block({tp: t[tp][m] for tp, m in sel.items()},
                                             {tp: np.asarray(vals[tp])[m] for tp, m in sel.items()},
                                             {tp: arrival[tp][m] for tp, m in sel.items()}))
            return _concat(halves, self)
        order = sorted((int(a), topic, k) for topic in t for k, a in enumerate(arrival[topic]))
        parts = [self.push(topic, int(t[topic][k]), vals[topic][k], a) for a, topic, k in order]
        return _concat(parts, self)

    def _vectorised(self, t, vals, arrival) -> Assembled | None:
        """``run_block`` with numpy, or None where the block is not regular (module docstring).
        What the last block left - outputs waiting for a partner, complete samples waiting for
        their inputs, the held values - is taken in as if it were part of this block."""
        for topic in self.sm.topics:
            tt = t.get(topic)
            if tt is None:
                return None
            last = self.last.get(topic)
            if len(tt) and ((last is not None and tt[0] <= last) or np.any(np.diff(tt) <= 0)):
                return None
        tol = self.tol
        cols = {}  # per topic: (t, values, arrival) with what waits from the last block in front
        for topic in self.sm.topics:
            k = len(self.sm.topics[topic].signals)
            old = self.pending.get(topic, ())
            cols[topic] = (np.concatenate([np.array([e[0] for e in old], np.int64), t[topic]]),
                           np.vstack([np.array([e[1] for e in old], dtype=float).reshape(len(old), k),
                                      np.asarray(vals[topic], dtype=float).reshape(len(t[topic]), k)]),
                           np.concatenate([np.array([e[2] for e in old], np.int64), arrival[topic]]))
        P = cols[self.primary][0]
        # outputs, as _match pairs them: per other topic its first message at or after T - tol is the
        # candidate; within T + tol it pairs, beyond it the primary is dropped, none yet: it waits
        # (and every later primary with it); what lies before T - tol is dropped
        n = len(P)
        state = np.zeros(n, np.int8)  # 0 pair, 1 drop, 2 wait
        js = {}
        for o in self.outs[1:]:
            to = cols[o][0]
            j = np.searchsorted(to, P - tol, "left")
            js[o] = j
            cand = to[np.minimum(j, len(to) - 1)] if len(to) else np.zeros(n, np.int64)
            st = np.where(j >= len(to), 2, np.where(cand > P + tol, 1, 0))
            state = np.maximum(state, st)
        waiting = np.flatnonzero(state == 2)
        done_n = int(waiting[0]) if waiting.size else n  # primaries decided: before the first that waits
        pairs = np.flatnonzero(state[:done_n] == 0)
        for o in self.outs[1:]:
            if pairs.size > 1 and np.any(np.diff(js[o][pairs]) <= 0):
                return None  # two primaries on one partner: a tolerance of half a period or more
        K = len(pairs)
        R0 = len(self.ready)
        T = np.concatenate([np.array([r[0] for r in self.ready], np.int64), P[pairs]])
        done = cols[self.primary][2][pairs].copy()
        for o in self.outs[1:]:
            done = np.maximum(done, cols[o][2][js[o][pairs]])
        done = np.concatenate([np.array([r[2] for r in self.ready], np.int64), done])
        # what each output topic consumed (paired, or dropped as older than a decided primary's T - tol)
        used = {self.primary: done_n}
        for o in self.outs[1:]:
            if done_n < n:
                used[o] = int(js[o][done_n])
            elif done_n:
                last = done_n - 1
                used[o] = int(js[o][last]) + (1 if state[last] == 0 else 0)
            else:
                used[o] = 0
        N = len(T)
        if N == 0 and not done_n:
            return None
        # when each complete sample is finalized: every held topic past T + tol, or the next complete
        never = np.iinfo(np.int64).max
        known = np.full(N, -1, np.int64)
        hist = {}
        for h in self.held:
            prev = self.hist[h]
            k = len(self.sm.topics[h].signals)
            new_t, new_v, new_a = cols[h] if h in self.pending else (t[h], np.asarray(vals[h], dtype=float).reshape(
                len(t[h]), k), arrival[h])
            if h in self.pending:  # an output topic that carries held signals too: its waiting outputs are
                n_old = len(self.pending[h])  # already in its history
                new_t, new_v, new_a = new_t[n_old:], new_v[n_old:], new_a[n_old:]
            th_all = np.concatenate([np.array([e[0] for e in prev], np.int64), new_t])
            va_all = np.vstack([np.array([e[1] for e in prev], dtype=float).reshape(len(prev), k), new_v])
            ar_all = np.concatenate([np.array([e[2] for e in prev], np.int64), new_a])
            hist[h] = (th_all, va_all, ar_all, new_t, new_v, new_a)
            q = np.searchsorted(th_all, T + tol, "right")
            arr = np.where(q < len(th_all), ar_all[np.minimum(q, max(len(th_all) - 1, 0))], never) if len(th_all) \
                else np.full(N, never)
            known = np.maximum(known, arr)
        nxt = np.concatenate([done[1:], [never]])
        fin = np.maximum(done, np.minimum(known, nxt))
        n_fin = int(np.sum(fin < never))
        if np.any(fin[:n_fin] == never) or np.any(fin[n_fin:] < never):
            return None
        # inputs: the newest value at or before T + tol, which must have arrived by then
        F = n_fin
        Tf = T[:F]
        u = np.zeros((F, self.p))
        th = np.zeros((F, self.l))
        keep = np.ones(F, bool)
        skips: list[tuple[int, Signal, int | None]] = []
        for h in self.held:
            th_all, va_all, ar_all = hist[h][:3]
            q = np.searchsorted(th_all, Tf + tol, "right") - 1
            have = q >= 0
            qq = np.maximum(q, 0)
            if len(ar_all) and np.any(have & (ar_all[qq] > fin[:F])):
                return None  # an input logged after its sample was finalized: the general path decides
            for role, idx, k, s in self._hmap[h]:
                age_ok = have & (Tf - (th_all[qq] if len(th_all) else 0) <= self.hold[role])
                for i in np.flatnonzero(keep & ~age_ok):
                    skips.append((int(Tf[i]), s, int(th_all[qq[i]]) if have[i] else None))
                keep &= age_ok
                if len(va_all):
                    v = s.scale * va_all[qq, k] + s.offset
                    if role == "input":
                        u[:, idx] = v
                    else:
                        th[:, idx] = v
        y = np.vstack([np.array([r[1] for r in self.ready]).reshape(R0, self.m), self._outputs(cols, pairs, js)])
        # the state, as pushing them would leave it
        for topic in self.sm.topics:
            if len(t[topic]):
                self.last[topic] = int(t[topic][-1])
        self.arrivals = max([self.arrivals] + [int(a[-1]) + 1 for a in arrival.values() if len(a)])
        self.unmatched[self.primary] += done_n - K
        self.changes += 1
        for o in self.outs:
            c = cols[o]
            if o != self.primary:
                self.unmatched[o] += used[o] - K
            self.pending[o] = deque((int(c[0][k]), list(c[1][k]), int(c[2][k])) for k in range(used[o], len(c[0])))
        self.ready = deque((int(T[i]), y[i], int(done[i])) for i in range(F, N))
        for h in self.held:
            th_all, va_all, ar_all, new_t, new_v, new_a = hist[h]
            q = self.hist[h]
            if F:  # what _prune(Tf[-1]) would keep: from the newest value at or before Tf[-1] + tol on
                cut = max(int(np.searchsorted(th_all, int(Tf[-1]) + tol, "right")) - 1, 0)
                q.clear()
                q.extend(zip(th_all[cut:].tolist(), va_all[cut:].tolist(), ar_all[cut:].tolist()))
            else:
                q.extend(zip(new_t.tolist(), new_v.tolist(), new_a.tolist()))
        for T_, s, since in skips:
            self._skip(T_, s, since)
        return Assembled(Tf[keep], u[keep], y[:F][keep], th[keep], fin[:F][keep])

    def _outputs(self, cols, pairs, js) -> np.ndarray:
        y = np.zeros((len(pairs), self.m))
        for o in self.outs:
            rows = pairs if o == self.primary else js[o][pairs]
            v = cols[o][1][rows]
            for i, k, sc, off in self._ymap[o]:
                y[:, i] = sc * v[:, k] + off
        return y


def _concat(parts: list[Assembled], a: Assembler) -> Assembled:
    parts = [p for p in parts if len(p)]
    if not parts:
        return a._empty()
    return Assembled(*(np.concatenate([getattr(p, f) for p in parts]) for f in ("t", "u", "y", "theta", "log")))
