"""The estimation pipeline between messages and the core (no ROS): input checks, pairing of u, y
and θ by stamp, the observer step, the evaluator, and the health status the node reports.

The live observer node and the offline bag run both feed messages into ``EstimatorPipeline``;
same messages in, same estimates out.

Pairing: a sample is complete when u, y and θ with the same stamp have arrived, in any order.
Each topic has at most ``max_pending`` stamps waiting for the others (``PAIRING_RULE``): one
more drops that topic's waiting stamp farthest from the newest stamp of the other topics - the
oldest when a topic falls silent, the newest when one topic runs ahead of the rest or a
publisher floods it with stamps nothing else has - so an unpaired flood on one input cannot
push out the samples the others complete. A stamp that only one topic ever sent is counted as
``unpaired`` on that topic (health names it). Each topic arrives in order, so when a sample
completes, older incomplete ones can never complete: they are dropped and counted as missing
(the core integrates over the true dt). A complete sample older than the last one
processed means the source restarted or a bag looped: the observer is reset and continues from
it. A message repeating a stamp on its topic is ignored. A message with a wrong number of
values, non-finite values or unknown labels is rejected; θ outside its box is clipped.
"""
from __future__ import annotations

import functools
import math
import time
from bisect import bisect_left, insort
from collections import deque
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from .observer_gains import ObserverGains
from .evaluator import DetectionSettings, ResidualEvaluator
from .observer import ObserverCore

from .topics import (DIAGNOSTICS, DIAGNOSTICS_TYPE, FAULT_STATE, OUTPUT_TOPICS, PLANT_TOPICS, TOPICS,  # noqa: F401
                     VECTOR_TYPE, expected_type, in_namespace)

THETA_TOL = 1e-9  # relative to the box width: beyond it a theta is clipped and reported
DIVERGED_FACTOR = 1e3  # an |f_hat| beyond this many times both its threshold and its input's largest |u| so far
DIVERGED_ABSOLUTE = 1e12  # ... or beyond this (input units) is no estimate: the observer diverged


def divergence_limits(pf: int, threshold=None, u_peak=None) -> np.ndarray:
    """(p_f,) the largest |f_hat_j| that is still an estimate: DIVERGED_FACTOR x the larger of the
    channel's threshold and the largest |u| its input has had (a fault estimate a thousand times
    any command and any threshold is none), at most DIVERGED_ABSOLUTE."""
    scale = np.zeros(pf)
    if threshold is not None:
        scale = np.maximum(scale, np.asarray(threshold, dtype=float))
    if u_peak is not None:
        scale = np.maximum(scale, np.asarray(u_peak, dtype=float))
    return np.where(scale > 0, np.minimum(DIVERGED_FACTOR * scale, DIVERGED_ABSOLUTE), DIVERGED_ABSOLUTE)


def first_divergence(f_hat: np.ndarray, x_hat: np.ndarray | None, limit: np.ndarray) -> int | None:
    """The first sample (row) whose estimate is not one - a non-finite x_hat or f_hat, or an
    |f_hat_j| above ``limit[j]`` - or None. The one divergence rule of every path that produces
    estimates (the pipeline live and offline, simulate, montecarlo, report)."""
    bad = ~np.isfinite(f_hat).all(axis=1) | (np.abs(f_hat) > limit).any(axis=1)
    if x_hat is not None:
        bad |= ~np.isfinite(x_hat).all(axis=1)
    k = np.flatnonzero(bad)
    return int(k[0]) if k.size else None


def output_labels(gains: ObserverGains) -> dict[str, list[str]]:
    """The labels (``name[]``) of each output topic: x_hat the states, residual r1..rm, f_hat the
    fault channels."""
    lab = gains.labels
    return {"x_hat": list(lab["states"]), "residual": [f"r{i + 1}" for i in range(gains.m)],
            "f_hat": list(lab["faults"])}


def beyond_box(theta: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Where θ (one sample or a stack) lies outside its box by more than rounding."""
    return np.abs(np.clip(theta, lo, hi) - theta) > THETA_TOL * (hi - lo)
OK, WARN, ERROR, STALE = 0, 1, 2, 3  # diagnostic_msgs/DiagnosticStatus levels
LEVEL_NAMES = {OK: "OK", WARN: "WARN", ERROR: "ERROR", STALE: "STALE"}


def status_name(namespace: str) -> str:
    """The observer's DiagnosticStatus name in ``namespace`` (its hardware_id is the model's name)."""
    return f"apo_ros observer: {namespace.rstrip('/') or '/'}"


@dataclass
class Sample:
    stamp_ns: int
    u: np.ndarray
    y: np.ndarray
    theta: np.ndarray


@dataclass
class Output:
    """One sample's outputs: stamp [ns], x_hat (n,), r (m,), f_hat (p_f,), flags (p_f,) and
    eps (p_f,) the evaluation signal (both empty-valued without detection settings)."""

    stamp_ns: int
    x_hat: np.ndarray
    r: np.ndarray
    f_hat: np.ndarray
    flags: np.ndarray
    event: str  # core event: start, ok, reset
    eps: np.ndarray | None = None


@dataclass
class Step:
    """What one message did: the samples it completed (zero or one, flags evaluated) and whether
    the health status should be published now (an event was reported, or the flags changed)."""

    outputs: Sequence[Output]
    report: bool


_NOTHING = Step((), False)


@dataclass
class OutputBlock:
    """The outputs of many samples (an offline run): per sample its stamp and the log time of
    the message that completed it [ns], x_hat (N, n), r (N, m), f_hat (N, p_f), flags (N, p_f)."""

    stamp_ns: np.ndarray
    log_ns: np.ndarray
    x_hat: np.ndarray
    r: np.ndarray
    f_hat: np.ndarray
    flags: np.ndarray
    eps: np.ndarray  # (N, p_f) the evaluation signal (zeros without detection settings)
    batch: bool  # computed by the batch core (the record was clean), not message by message

    def __len__(self) -> int:
        return len(self.stamp_ns)

    @staticmethod
    def empty(g: ObserverGains) -> "OutputBlock":
        z = np.zeros((0, g.pf))
        return OutputBlock(np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, g.n)), np.zeros((0, g.m)),
                           z, z.astype(bool), z, False)

    @staticmethod
    def concat(parts: Sequence["OutputBlock"], g: ObserverGains) -> "OutputBlock":
        parts = [p for p in parts if len(p)]
        if not parts:
            return OutputBlock.empty(g)
        if len(parts) == 1:
            return parts[0]
        return OutputBlock(*(np.concatenate([getattr(p, f) for p in parts])
                             for f in ("stamp_ns", "log_ns", "x_hat", "r", "f_hat", "flags", "eps")),
                           all(p.batch for p in parts))


def _output_block(g: ObserverGains, rows: list[tuple[int, Output]]) -> OutputBlock:
    """(log time, Output) of samples processed one by one, as an OutputBlock."""
    n = len(rows)
    return OutputBlock(np.array([o.stamp_ns for _, o in rows], dtype=np.int64),
                       np.array([lg for lg, _ in rows], dtype=np.int64),
                       np.array([o.x_hat for _, o in rows]).reshape(n, g.n),
                       np.array([o.r for _, o in rows]).reshape(n, g.m),
                       np.array([o.f_hat for _, o in rows]).reshape(n, g.pf),
                       np.array([o.flags for _, o in rows], dtype=bool).reshape(n, g.pf),
                       np.array([o.eps if o.eps is not None else np.zeros(g.pf) for _, o in rows]).reshape(
                           n, g.pf), False)


@dataclass
class InputBlock:
    """Input messages (u, y, θ) in log-time order, as columns: what ``run_block`` takes.

    topic (K,) int: the index in TOPICS (0 u, 1 y, 2 theta); log_ns, stamp_ns (K,) [ns];
    row (K,): the message's vector in ``values[topic]`` (the checker's output: the right size,
    finite, in the model's label order), or -1 when ``raw[k]`` holds (stamp_ns, values, names)
    or the exception that kept it from decoding - messages that go through the per-message
    rules, which reject or reorder them exactly as live.
    """

    topic: np.ndarray
    log_ns: np.ndarray
    stamp_ns: np.ndarray
    row: np.ndarray
    values: tuple  # three (R_t, size_t) arrays
    raw: dict

    def __len__(self) -> int:
        return len(self.topic)

    def take(self, sl: slice) -> "InputBlock":
        a = sl.start or 0
        b = len(self) if sl.stop is None else sl.stop
        raw = {k - a: v for k, v in self.raw.items() if a <= k < b} if self.raw else {}
        return InputBlock(self.topic[sl], self.log_ns[sl], self.stamp_ns[sl], self.row[sl], self.values, raw)

    def complete_prefix(self) -> int:
        """The length of the longest prefix after which every later message belongs to a
        sample newer than the newest one all three topics have reached (the carry)."""
        ok = self.row >= 0
        last = []
        for i in range(len(TOPICS)):
            s = self.stamp_ns[ok & (self.topic == i)]
            if not s.size:
                return len(self)  # a topic is absent: nothing to wait for
            last.append(int(s.max()))
        c = min(last)
        newer = (self.stamp_ns > c) | ~ok
        older = np.flatnonzero(~newer)
        return int(older[-1]) + 1 if older.size else 0

    @staticmethod
    def concat(blocks: Sequence["InputBlock"]) -> "InputBlock":
        blocks = [b for b in blocks if len(b)]
        if len(blocks) == 1:
            return blocks[0]
        values, raw = [], {}
        for i in range(len(TOPICS)):
            values.append(np.concatenate([b.values[i] for b in blocks]))
        rows, shift, koff = [], np.zeros(len(TOPICS), np.int64), 0
        for b in blocks:
            r = b.row.copy()
            ok = r >= 0
            r[ok] += shift[b.topic[ok]]
            rows.append(r)
            shift += [len(v) for v in b.values]
            raw.update({k + koff: v for k, v in b.raw.items()})
            koff += len(b)
        return InputBlock(np.concatenate([b.topic for b in blocks]), np.concatenate([b.log_ns for b in blocks]),
                          np.concatenate([b.stamp_ns for b in blocks]), np.concatenate(rows), tuple(values), raw)

    @staticmethod
    def empty(n_topics: int, sizes: dict) -> "InputBlock":
        z = np.zeros(0, np.int64)
        return InputBlock(z, z, z, z, tuple(np.zeros((0, sizes[t])) for t in TOPICS), {})

    @staticmethod
    def from_messages(decoded: Sequence[tuple], checker: "InputChecker") -> "InputBlock":
        """From (topic, log_ns, stamp_ns, values, names) tuples - or (topic, log_ns, exception) -
        checked one by one (``run_decoded``'s input)."""
        idx = {t: i for i, t in enumerate(TOPICS)}
        K = len(decoded)
        topic = np.empty(K, np.int64)
        log = np.empty(K, np.int64)
        stamp = np.zeros(K, np.int64)
        row = np.full(K, -1, np.int64)
        vals: list[list] = [[] for _ in TOPICS]
        raw = {}
        for k, (name, lg, *msg) in enumerate(decoded):
            i = idx[name]
            topic[k], log[k] = i, lg
            if len(msg) == 1:
                raw[k] = msg[0]
                continue
            stamp[k] = msg[0]
            vec, _ = checker.check(name, msg[1], msg[2])
            if vec is None:
                raw[k] = tuple(msg)
            else:
                row[k] = len(vals[i])
                vals[i].append(vec)
        values = tuple(np.array(v, dtype=float).reshape(len(v), checker.sizes[t]) for v, t in zip(vals, TOPICS))
        return InputBlock(topic, log, stamp, row, values, raw)


@dataclass
class Event:
    level: int
    kind: str  # rejected, duplicate, missing, gap, backwards, clipped, dropped, error
    text: str
    when: float  # monotonic seconds


@dataclass
class Counters:
    samples: int = 0
    rejected: int = 0
    duplicates: int = 0
    missing: int = 0
    gaps: int = 0
    resets: int = 0
    clipped: int = 0
    errors: int = 0
    unpaired: int = 0  # dropped stamps only one topic sent (among missing): a flood, or both others lost
    oversized: int = 0  # messages refused by size before decoding (``too_large``)
    diverged: int = 0  # samples whose estimate was non-finite or absurd (``divergence_limit``): observer restarted
    skipped: int = 0  # sources: samples skipped because a held input or θ was too old (or none yet)
    unmatched_outputs: int = 0  # sources: output messages with no partner within the tolerance
    late: int = 0  # sources: messages not newer than the last of their topic


def _insert(stamps: list[int], stamp: int) -> None:
    """Into a sorted stamp list (the common case, a newer stamp, appends)."""
    if not stamps or stamp > stamps[-1]:
        stamps.append(stamp)
    else:
        insort(stamps, stamp)


def _remove(stamps: list[int], stamp: int) -> None:
    """From a sorted stamp list, if it is there."""
    i = bisect_left(stamps, stamp)
    if i < len(stamps) and stamps[i] == stamp:
        del stamps[i]


PAIRING_RULE = ("each topic keeps at most pairing.max_pending stamps waiting for the other topics; one more "
                "drops its waiting stamp farthest from the newest stamp the other topics sent")


@dataclass(frozen=True)
class PipelineSettings:
    max_pending: int = 16384  # stamps waiting for their other topics (16 s at 1 kHz)
    event_hold: float = 1.0  # s (monotonic) an anomaly keeps the status at WARN/ERROR
    stale_after: float = 0.5  # s (monotonic) without a complete sample -> STALE
    gap_factor: float = 1.5  # dt > gap_factor * nominal period counts as a gap


class InputChecker:
    """Turns one message's values (and optional labels) into a vector, or a reason to reject it."""

    def __init__(self, labels: dict[str, list[str]], sizes: dict[str, int]):
        self.labels = labels
        self.sizes = sizes
        self._perm: dict[tuple, np.ndarray | None] = {}

    def check(self, topic: str, values, names) -> tuple[np.ndarray | None, str]:
        want = self.sizes[topic]
        v = np.asarray(values, dtype=float)
        if v.ndim != 1 or v.size != want:
            return None, f"{topic}: {v.size} values, expected {want}"
        if not np.isfinite(v).all():
            bad = int(np.flatnonzero(~np.isfinite(v))[0])
            return None, f"{topic}: non-finite value {v[bad]} at index {bad}"
        if names:
            key = (topic, tuple(names))
            perm = self._perm.get(key, False)
            if perm is False:
                expect = self.labels[topic]
                if list(names) == list(expect):
                    perm = None
                elif sorted(names) == sorted(expect) and len(set(names)) == len(names):
                    perm = np.array([list(names).index(lab) for lab in expect])
                else:
                    perm = "bad"
                if len(self._perm) < 64:
                    self._perm[key] = perm
            if isinstance(perm, str):
                return None, f"{topic}: labels {list(names)} do not match {self.labels[topic]}"
            if perm is not None:
                v = v[perm]
        return v, ""

    def check_many(self, topic: str, values: np.ndarray, names) -> tuple[np.ndarray, np.ndarray]:
        """``check`` for K messages of one topic with the same ``names`` at once: (the vectors
        (K, size) in the model's label order, which rows pass (K,) bool). A row that fails would
        be rejected by ``check`` (the per-message path says why)."""
        K = len(values)
        v = np.asarray(values, dtype=float).reshape(K, -1)
        want = self.sizes[topic]
        if v.shape[1] != want or K == 0:
            return np.zeros((K, want)), np.zeros(K, bool)
        probe, _ = self.check(topic, np.zeros(want), names)  # the labels' verdict (and order)
        if probe is None:
            return np.zeros((K, want)), np.zeros(K, bool)
        if names and list(names) != list(self.labels[topic]):
            v = v[:, [list(names).index(lab) for lab in self.labels[topic]]]
        ok = np.ones(K, bool)
        for j in range(want):  # column by column: faster than a reduction along short rows
            ok &= np.isfinite(v[:, j])
        return v, ok


class EstimatorPipeline:
    """The observer's run-time rules between messages and the core, shared by the live node and
    the offline run (see the module docstring): input checks, pairing by stamp, the core step,
    the evaluator, counters, events and the health status.

    Parameters
    ----------
    gains : ObserverGains
    detection : DetectionSettings or None
        None: estimate without flags.
    discretization : {"vertex", "exact"}
    reset_after : float
        [s] a longer gap restarts the observer.
    settings : PipelineSettings
    clock : callable
        Monotonic seconds, for the health status.
    """

    def __init__(self, gains: ObserverGains, detection: DetectionSettings | None, discretization: str = "vertex",
                 reset_after: float = 1.0, settings: PipelineSettings = PipelineSettings(), clock=time.monotonic,
                 verified_rate: float = 0.0, min_rate: float = 0.0, sources=None):
        self.g = gains
        self.core = ObserverCore(gains, discretization, reset_after)
        self.detection = detection
        self.evaluator = ResidualEvaluator(detection) if detection is not None else None
        self.s = settings
        self.clock = clock
        lab = gains.labels
        self.checker = InputChecker({"u": lab["inputs"], "y": lab["outputs"], "theta": lab["parameters"]},
                                    {"u": gains.p, "y": gains.m, "theta": gains.theta_lo.size})
        self.output_labels = output_labels(gains)
        self.pending: dict[int, dict] = {}  # stamp -> the parts of that sample received so far
        # sorted stamp lists (O(log n) to find, a memmove to change): every stamp in pending, and
        # per topic the stamps in pending that topic sent - so that max_pending can be large
        self._order: list[int] = []
        self._waiting: dict[str, list[int]] = {t: [] for t in TOPICS}
        self._latest: dict[str, int] = {}  # per topic: the stamp of its last accepted message
        self._others = {t: tuple(o for o in TOPICS if o != t) for t in TOPICS}
        self._unpaired: dict[str, list] = {}  # per topic: [unpaired drops, time of the last one, of its event]
        self.conditions: dict[str, tuple[int, str]] = {}  # set_condition: kind -> (level, text) until cleared
        self.last_stamp: int | None = None
        self.nominal_dt: int | None = None
        self.counters = Counters()
        self.events: deque[Event] = deque(maxlen=64)
        self.event_count = 0  # events so far (the deque keeps the last 64)
        self._no_flags = np.zeros(gains.pf, bool)
        self._flags = self._no_flags  # the evaluator's flags as last copied out
        self.last_output: Output | None = None
        self.first_diverged: str | None = None  # the first divergence, in words (offline reports it at the end)
        self.verified_rate, self.min_rate = float(verified_rate), float(min_rate)  # [Hz] of the gains (0: unknown)
        self.flag_changes: list[str] = []  # flags raised or cleared sample by sample, in words (the node logs them)
        self.raised = np.zeros(gains.pf, np.int64)  # how often each channel's flag rose
        self._fault_in = np.array([lab["inputs"].index(f) for f in lab["faults"]], dtype=np.int64)
        self.u_peak = np.zeros(gains.pf)  # the largest |u| of each fault channel's input so far
        self.last_sample_time: float | None = None
        self._dts: deque[int] = deque(maxlen=16)
        self._carry: InputBlock | None = None  # run_block: messages of samples not yet complete
        self.sources = sources  # a SourceMap (core/sources.py): samples made by its rule, not by pairing
        self.assembler = None
        if sources is not None:
            from .sources import Assembler

            self.assembler = Assembler(sources, gains.p, gains.m, gains.theta_lo.size)
        self._seen_topic: dict[str, float] = {}
        self._reported_changes = 0  # the assembler's change count _report_assembly last saw
        self._skip_event: dict[str, float] = {}

    # -- events -------------------------------------------------------------------------------
    def _event(self, level: int, kind: str, text: str) -> None:
        self.events.append(Event(level, kind, text, self.clock()))
        self.event_count += 1

    # -- input ----------------------------------------------------------------------------------
    def push(self, topic: str, stamp_ns: int, values, names=()) -> Step:
        """One message (``topic`` one of u, y, theta; ``values`` its position[]; ``names`` its
        name[], () when known to be the expected labels). Returns the samples it completed, with
        their fault flags, and whether /diagnostics is due. Never raises: anything unexpected is
        counted as an error and reported."""
        return self._guarded(self._add, topic, stamp_ns, values, names)

    def _guarded(self, take, topic: str, t_ns, *args) -> Step:
        """``take(topic, int(t_ns), *args)`` for one message, as a Step; anything it raises is
        counted as an error and reported naming the topic and the time (never let one message
        take the node down)."""
        events, flags = self.event_count, self._flags
        try:
            outs = take(topic, int(t_ns), *args)
        except Exception as exc:
            self.counters.errors += 1
            self._event(ERROR, "error", f"{topic} @ {t_ns}: {type(exc).__name__}: {exc}")
            outs = []
        if not outs and events == self.event_count:
            return _NOTHING
        return Step(outs, events != self.event_count or self._flags is not flags)

    def add(self, topic: str, stamp_ns: int, values, names=()) -> list[Output]:
        """``push`` for callers that only want the outputs."""
        return self.push(topic, stamp_ns, values, names).outputs

    def reject(self, topic: str, why: str) -> None:
        """A message that could not even be decoded: counted and reported like a bad one."""
        self.counters.rejected += 1
        self._event(ERROR, "rejected", f"rejected {topic}: {why}")

    def _add(self, topic: str, stamp_ns: int, values, names) -> list[Output]:
        vec, why = self.checker.check(topic, values, names)
        if vec is None:
            self.counters.rejected += 1
            self._event(ERROR, "rejected", f"rejected {why} (stamp {stamp_ns * 1e-9:.6f} s)")
            return []
        if stamp_ns == self.last_stamp:
            self.counters.duplicates += 1
            self._event(WARN, "duplicate", f"{topic}: stamp {stamp_ns * 1e-9:.6f} s repeats the last sample; ignored")
            return []
        slot = self.pending.get(stamp_ns)
        if slot is None:
            slot = self.pending[stamp_ns] = {}
            _insert(self._order, stamp_ns)
        elif topic in slot:
            self.counters.duplicates += 1
            self._event(WARN, "duplicate", f"{topic}: second message with stamp {stamp_ns * 1e-9:.6f} s; ignored")
            return []
        slot[topic] = vec
        self._latest[topic] = stamp_ns
        if len(slot) < len(TOPICS):
            waiting = self._waiting[topic]
            _insert(waiting, stamp_ns)
            if len(waiting) > self.s.max_pending:
                self._evict(topic, waiting)
            return []
        self._drop_slot(stamp_ns)
        if self.last_stamp is not None and stamp_ns < self.last_stamp:
            self.counters.resets += 1
            self._event(WARN, "backwards", f"stamps went back {(self.last_stamp - stamp_ns) * 1e-9:.3f} s "
                                           "(source restarted or bag looped): observer reset")
            self.reset(keep_counters=True)
        else:
            order = self._order
            k = bisect_left(order, stamp_ns)
            if k:
                older = order[:k]
                del order[:k]
                for old in older:
                    self._missing(old, self._drop_slot(old), "newer sample complete")
        out = self._process(Sample(stamp_ns, slot["u"], slot["y"], slot["theta"]))
        return [] if out is None else [out]

    def _drop_slot(self, stamp_ns: int) -> dict:
        """Remove a sample from pending and from the sorted stamp lists."""
        parts = self.pending.pop(stamp_ns)
        _remove(self._order, stamp_ns)
        for t in parts:
            _remove(self._waiting[t], stamp_ns)
        return parts

    def _evict(self, topic: str, waiting: list) -> None:
        """``PAIRING_RULE``: ``topic`` has one stamp too many waiting; drop the one farthest from
        the newest stamp of the other topics (the oldest when they have sent nothing yet)."""
        latest = self._latest
        a, b = self._others[topic]
        ref = max(latest[a], latest[b]) if a in latest and b in latest else latest.get(a, latest.get(b))
        lo = waiting[0]
        if ref is None:
            old = lo
        else:
            hi = waiting[-1]
            old = hi if hi - ref > ref - lo else lo
        self._missing(old, self._drop_slot(old), f"more than {self.s.max_pending} {topic} stamps waiting")

    def _missing(self, stamp_ns: int, parts: dict, why: str) -> None:
        self.counters.missing += 1
        if len(parts) == 1:  # a stamp only one topic sent: counted per topic, reported once per event_hold
            (topic,) = parts
            self.counters.unpaired += 1
            now = self.clock()
            rec = self._unpaired.setdefault(topic, [0, now, -1e18])
            rec[0] += 1
            rec[1] = now
            if now - rec[2] > self.s.event_hold:
                rec[2] = now
                others = ", ".join(t for t in TOPICS if t != topic)
                self._event(WARN, "unpaired", f"{topic}: messages whose stamps no {others} message has "
                                              f"(unpaired; {why}): dropped")
            return
        lacking = [t for t in TOPICS if t not in parts]
        self._event(WARN, "missing", f"sample {stamp_ns * 1e-9:.6f} s incomplete (no {', '.join(lacking)}; {why}): dropped")

    def unpaired_topics(self) -> list[str]:
        """The topics that sent stamps no other topic had within the last ``event_hold`` (a
        flood on one input, or its partners lost), most such messages first."""
        now = self.clock()
        recent = [(rec[0], t) for t, rec in self._unpaired.items() if now - rec[1] <= self.s.event_hold]
        return [t for _, t in sorted(recent, reverse=True)]

    def set_condition(self, kind: str, level: int | None, text: str = "") -> None:
        """A condition seen outside the messages (e.g. another node on our output topics) that
        holds the status at ``level`` with ``text`` until it is cleared (``level`` None)."""
        if level is None:
            self.conditions.pop(kind, None)
        elif self.conditions.get(kind) != (level, text):
            self.conditions[kind] = (level, text)
            self._event(level, kind, text)

    def too_large(self, topic: str, nbytes: int, limit: int) -> bool:
        """Whether a message of ``nbytes`` (serialised) on ``topic`` exceeds ``limit``: then it
        is counted (``oversized``) and reported, and must be dropped before it is decoded."""
        if nbytes <= limit:
            return False
        self.counters.oversized += 1
        self._event(ERROR, "oversized", f"{topic}: a message of {nbytes} bytes, more than the {limit} its "
                                        "dimensions allow (messages.max_bytes): dropped before decoding")
        return True

    # -- a whole record, block by block (offline) -----------------------------------------------
    def run_decoded(self, decoded: Sequence[tuple]) -> OutputBlock:
        """Decoded input messages in log-time order - (topic, log_ns, stamp_ns, values, names),
        or (topic, log_ns, exception) for one that did not decode - through the same rules as
        ``push``: ``run_block`` of them as one final block."""
        return self.run_block(InputBlock.from_messages(decoded, self.checker), final=True)

    def run_block(self, block: "InputBlock", final: bool = True) -> OutputBlock:
        """Input messages in log-time order (``InputBlock``) through the same rules as ``push``
        message by message - the same outputs, counters and events - continuing from the
        pipeline's state, so a long record can be fed block by block.

        Where pushing the messages one by one would pair them one to one and report nothing
        (``_clean_block``), the batch core (``ObserverCore.run_batch``) and the vectorised
        evaluator compute the block at once; anything else is pushed message by message. With
        ``final`` False the messages of the last, possibly incomplete samples (a suffix of the
        block) are kept back and processed with the next block, so a block boundary never
        splits a sample."""
        if self._carry is not None:
            block = InputBlock.concat([self._carry, block])
            self._carry = None
        K = len(block)
        if not final and K:
            cut = block.complete_prefix()
            if cut < K:
                self._carry = block.take(slice(cut, K))
                block = block.take(slice(0, cut))
        parts = []
        i = 0
        while self.pending and i < len(block):  # finish what earlier messages left pending first
            parts.append(self._push_rows(block, i, i + 1))
            i += 1
        rest = block.take(slice(i, len(block))) if i else block
        clean = self._clean_block(rest) if len(rest) else None
        if clean is not None:
            parts.append(self._batch(*clean))
        elif len(rest):
            parts.append(self._push_rows(rest, 0, len(rest)))
        return OutputBlock.concat(parts, self.g) if parts else OutputBlock.empty(self.g)

    def _push_rows(self, block: "InputBlock", a: int, b: int) -> OutputBlock:
        rows: list[tuple[int, Output]] = []
        for k in range(a, b):
            topic = TOPICS[int(block.topic[k])]
            r = int(block.row[k])
            if r >= 0:
                msg = (int(block.stamp_ns[k]), block.values[int(block.topic[k])][r], ())
            else:
                msg = block.raw[k]
                if isinstance(msg, Exception):
                    self.reject(topic, f"undecodable message ({msg})")
                    continue
            rows += [(int(block.log_ns[k]), o) for o in self.add(topic, *msg)]
        return _output_block(self.g, rows)

    def _clean_block(self, block: "InputBlock") -> tuple | None:
        """(t_ns, u, y, theta, log_ns) when pushing these messages one by one, from the
        pipeline's current state (nothing pending), would pair them one to one and report
        nothing; else None: every message passed the checker; u, y and θ carry the same
        strictly increasing stamps, after the last sample processed; the arrival order never
        leaves any topic more than ``max_pending`` stamps waiting (``PAIRING_RULE``); no gap by the gap rule (every period
        within ``gap_factor`` of the shortest one, this block's and the recent ones) and none
        beyond ``reset_after``; θ inside its box (within THETA_TOL); the ``vertex`` scheme."""
        if self.core.discretization != "vertex" or self.pending or np.any(block.row < 0):
            return None
        g = self.g
        sel = [np.flatnonzero(block.topic == i) for i in range(len(TOPICS))]
        t = block.stamp_ns[sel[0]]
        if t.size == 0 or any(not np.array_equal(t, block.stamp_ns[s]) for s in sel[1:]):
            return None
        if not self._clean_samples(t):
            return None
        counts = [np.cumsum(block.topic == i) for i in range(len(TOPICS))]  # messages per topic so far
        if int((functools.reduce(np.maximum, counts) - functools.reduce(np.minimum, counts)).max()) > self.s.max_pending:
            return None  # a topic would have more than max_pending stamps waiting: PAIRING_RULE drops some
        u, y, th = (block.values[i][block.row[s]] for i, s in enumerate(sel))
        if th.size and np.any(beyond_box(th, g.theta_lo, g.theta_hi)):
            return None
        log = functools.reduce(np.maximum, [block.log_ns[s] for s in sel])  # the message completing each sample
        return t, u, y, np.clip(th, g.theta_lo, g.theta_hi), log

    def _clean_samples(self, t: np.ndarray) -> bool:
        """Samples at stamps ``t`` that ``_process`` would take without an event: strictly after
        each other and the last sample, no gap by the gap rule, none beyond ``reset_after``."""
        if self.core.discretization != "vertex" or t.size == 0:
            return False
        dt = np.diff(t if self.last_stamp is None else np.concatenate([[self.last_stamp], t]))
        if np.any(dt <= 0):
            return False
        if dt.size:
            shortest = min(int(dt.min()), min(self._dts, default=int(dt.min())))
            if dt.max() > self.s.gap_factor * shortest or dt.max() > self.core.reset_after_ns:
                return False
        return True

    # -- samples from a sources file (core/sources.py) ----------------------------------------------
    def push_source(self, topic: str, t_ns: int, values) -> Step:
        """One message of a source topic: its values (one per signal it carries, in the sources
        file's order) at its time (header stamp, or receive time) [ns]. As ``push``: never raises."""
        return self._guarded(self._source_message, topic, t_ns, values)

    def _source_message(self, topic: str, t_ns: int, values) -> list[Output]:
        v = [float(x) for x in values]
        for k, x in enumerate(v):
            if not math.isfinite(x):
                bad = self.sources.topics[topic].signals[k]
                self.reject(topic, f"non-finite {bad.label} ({bad.field}) at {t_ns * 1e-9:.6f} s")
                return []
        self._seen_topic[topic] = self.clock()
        asm = self.assembler.push(topic, t_ns, v)
        if self.assembler.changes != self._reported_changes:
            self._report_assembly()
        return [o for i in range(len(asm)) if (o := self._process(Sample(int(asm.t[i]), asm.u[i], asm.y[i],
                                                                          asm.theta[i]))) is not None]

    def run_sources(self, t: dict, vals: dict, arrival: dict, log_of, final: bool = False) -> OutputBlock:
        """A block of source messages (per topic: times [ns], values (R, k), arrival positions),
        ``log_of(arrivals)`` their log times: samples by the sources rule, estimated with the
        batch core where they are clean (``_clean_samples``), else one by one - as pushing them
        would. ``final``: the bag ends, every complete sample is finalized."""
        now = self.clock()
        for topic, vv in vals.items():
            vv = np.asarray(vv, dtype=float).reshape(len(t[topic]), len(self.sources.topics[topic].signals))
            ok = np.isfinite(vv).all(axis=1)
            if not ok.all():  # rejected as push_source rejects them
                for k in np.flatnonzero(~ok)[:16]:
                    bad = self.sources.topics[topic].signals[int(np.flatnonzero(~np.isfinite(vv[k]))[0])]
                    self.reject(topic, f"non-finite {bad.label} ({bad.field}) at {t[topic][k] * 1e-9:.6f} s")
                self.counters.rejected += int((~ok).sum()) - min(16, int((~ok).sum()))
                t, vals, arrival = dict(t), dict(vals), dict(arrival)
                t[topic], vals[topic], arrival[topic] = t[topic][ok], vv[ok], arrival[topic][ok]
            if len(t[topic]):
                self._seen_topic[topic] = now
        asm = self.assembler.run_block(t, vals, arrival)
        if final:
            tail = self.assembler.flush()
            asm = type(asm)(*(np.concatenate([getattr(asm, f), getattr(tail, f)]) for f in ("t", "u", "y", "theta",
                                                                                          "log")))
        self._report_assembly()
        return self.run_samples(asm.t, asm.u, asm.y, asm.theta, log_of(asm.log) if len(asm) else asm.log)

    def run_samples(self, t, u, y, th, log) -> OutputBlock:
        """Complete samples (stamps (K,), u, y, θ, log times): the batch core where they are clean,
        else ``_process`` one by one."""
        g = self.g
        if not len(t):
            return OutputBlock.empty(g)
        if self._clean_samples(t) and not (th.size and np.any(beyond_box(th, g.theta_lo, g.theta_hi))):
            return self._batch(t, u, y, np.clip(th, g.theta_lo, g.theta_hi), log)
        rows = [(int(lg), o) for i, lg in enumerate(log)
                if (o := self._process(Sample(int(t[i]), u[i], y[i], th[i]))) is not None]
        return _output_block(g, rows)

    def _report_assembly(self) -> None:
        """The assembler's new skips and drops as counters and events (one event per signal or
        topic per ``event_hold``)."""
        a = self.assembler
        c = self.counters
        self._reported_changes = a.changes
        skipped = sum(a.skipped.values())
        if skipped > c.skipped:
            c.skipped = skipped
            now = self.clock()
            for sk in list(a.skips)[-8:]:
                last = self._skip_event.get(sk.label, -1e18)
                if now - last <= self.s.event_hold:
                    continue
                self._skip_event[sk.label] = now
                hold = self.sources.timing.hold_inputs_ns if self.sources.signals[sk.label].role == "input" else \
                    self.sources.timing.hold_parameters_ns
                since = "no value yet" if sk.since is None else (
                    f"held since {sk.since * 1e-9:.6f} s ({(sk.t - sk.since) * 1e-9:.4g} s old, hold {hold * 1e-9:g} s)")
                self._event(WARN, "skipped", f"sample at {sk.t * 1e-9:.6f} s skipped: {sk.label} on {sk.topic} {since}")
        for key, counter, per_topic, text in (
                ("unmatched", "unmatched_outputs", a.unmatched,
                 f"output messages with no partner within {a.tol * 1e-9:g} s on the other output topics: dropped"),
                ("late", "late", a.late, "messages not newer than the last of their topic: ignored")):
            total = sum(per_topic.values())
            if total > getattr(c, counter):  # reported when the count grows, naming the topic with the most
                setattr(c, counter, total)
                worst = max(per_topic, key=per_topic.get)
                self._event(WARN, key, f"{text} ({worst}: {per_topic[worst]})")

    def _batch(self, t, u, y, th, log) -> OutputBlock:
        X, R, F = self.core.run_batch(t, u, y, th)
        if len(t):
            np.maximum(self.u_peak, np.abs(u[:, self._fault_in]).max(axis=0), out=self.u_peak)
        k = first_divergence(F, X, self.divergence_limit())
        if k is not None:  # the samples before it as a batch; sample k reported (as _process does), the rest
            head = self._batch_done(t[:k], X[:k], R[:k], F[:k], log[:k]) if k else OutputBlock.empty(self.g)
            self.last_stamp = int(t[k])
            self._diverged(Sample(int(t[k]), u[k], y[k], th[k]), F[k])  # run_batch left the core diverged: reset
            tail = [(int(lg), o) for i, lg in zip(range(k + 1, len(t)), log[k + 1:])
                    if (o := self._process(Sample(int(t[i]), u[i], y[i], th[i]))) is not None]
            return OutputBlock.concat([head, _output_block(self.g, tail)], self.g)
        return self._batch_done(t, X, R, F, log)

    def _batch_done(self, t, X, R, F, log) -> OutputBlock:
        if self.evaluator is not None:
            flags, eps = self.evaluator.run(t, F)
        else:
            flags, eps = np.zeros(F.shape, dtype=bool), np.zeros(F.shape)
        self._after_batch(t, X, R, F, flags)
        return OutputBlock(t, log, X, R, F, flags, eps, True)

    def _after_batch(self, t, X, R, F, flags) -> None:
        """Leave the pipeline as pushing the same samples would have: counters, last stamp, the
        recent periods and the nominal period by the same update rule as ``_process``."""
        s0 = self.counters.samples
        if self.last_stamp is not None:
            dts, first = np.diff(np.concatenate([[self.last_stamp], t])), 0
        else:
            dts, first = np.diff(t), 1  # the first sample ever has no period
        if dts.size:
            hist = list(self._dts)
            j = np.arange(dts.size)  # the period of sample first + j
            samples = s0 + first + j  # the counter when that sample is processed
            due = (samples % 64 == 0) | (len(hist) + j + 1 < 16)
            if self.nominal_dt is None:
                due[0] = True
            window = np.concatenate([np.array(hist, dtype=np.int64), dts])
            if np.any(due):
                last = int(np.flatnonzero(due)[-1]) + len(hist)  # in window
                self.nominal_dt = int(np.median(window[max(0, last - 15):last + 1]))
                self._rate_check()
            self._dts.clear()
            self._dts.extend(window[-16:].tolist())
        self.counters.samples += len(t)
        self.last_stamp = int(t[-1])
        self._flags = flags[-1].copy()
        self.last_output = Output(int(t[-1]), X[-1], R[-1], F[-1], self._flags, "ok")
        self.last_sample_time = self.clock()

    # -- processing -----------------------------------------------------------------------------
    def _flag_changed(self, out: Output, old: np.ndarray, new: np.ndarray) -> None:
        eps = self.evaluator.eps
        for j in np.flatnonzero(old != new):
            lab = self.g.labels["faults"][j]
            self.raised[j] += bool(new[j])
            what = "raised" if new[j] else "cleared"
            self.flag_changes.append(f"fault flag {what} on {lab} at {out.stamp_ns * 1e-9:.6f} s (f_hat {out.f_hat[j]:.4g}, "
                                     f"eps {eps[j]:.4g}, threshold {self.detection.threshold[j]:.4g})")
        del self.flag_changes[:-64]

    def rate_note(self) -> str:
        """'' while the samples come at least as fast as the gains were verified for
        (``verified_rate``), else what that means: the figures design printed (bandwidth, noise,
        thresholds) are not those of this rate, and below ``min_rate`` not even stability is."""
        if not self.verified_rate or not self.nominal_dt:
            return ""
        rate = 1e9 / self.nominal_dt
        if rate >= 0.95 * self.verified_rate:
            return ""
        sure = ("NOT certified stable at this rate" if rate < self.min_rate * 0.999 else
                f"certified stable from {self.min_rate:.4g} Hz, the figures differ")
        return (f"samples at {rate:.4g} Hz, below the {self.verified_rate:.4g} Hz the gains were verified for ({sure}; "
                "design --rate for this rate)")

    def _rate_check(self) -> None:
        """A WARN while the samples come slower than the gains are certified stable for
        (``min_rate``); slower than ``verified_rate`` only, the note is a key of /diagnostics
        (``rate_warning``) and the status stays as it is (a WARN that never clears would hold
        back every other WARN - a fault flag - by the diagnostics limiter)."""
        note = self.rate_note()
        if note and self.min_rate and 1e9 / self.nominal_dt < self.min_rate * 0.999:
            self.set_condition("rate", WARN, note)
        else:
            self.set_condition("rate", None)

    def summary(self) -> str:
        """The run in one line (the node logs it at exit)."""
        c = self.counters
        flags = ", ".join(f"{lab} {int(k)}x" for lab, k in zip(self.g.labels["faults"], self.raised) if k)
        return (f"{c.samples} samples estimated; rejected {c.rejected}, missing {c.missing}, gaps {c.gaps}, resets "
                f"{c.resets}, diverged {c.diverged}, clipped {c.clipped}; fault flags raised: {flags or 'none'}"
                + (self._sources_summary() if self.assembler is not None else ""))

    def _sources_summary(self) -> str:
        """The sources rule's share of the summary: samples skipped (by signal), outputs without a
        partner, messages older than their topic's last."""
        a, c = self.assembler, self.counters
        by = ", ".join(f"{lab} {n}" for lab, n in a.skipped.items() if n)
        return (f"; sources: {c.skipped} samples skipped{f' ({by})' if by else ''}, {c.unmatched_outputs} output "
                f"messages without a partner, {c.late} messages older than their topic's last")

    def divergence_limit(self) -> np.ndarray:
        """(p_f,) the largest |f_hat_j| that is still an estimate (``divergence_limits``)."""
        return divergence_limits(self.g.pf, self.detection.threshold if self.detection is not None else None,
                                 self.u_peak)

    def _diverged(self, s: Sample, f_hat: np.ndarray) -> None:
        """A sample whose estimate is not one: counted, an ERROR naming the channel and the value,
        the observer restarted from the next sample (as after a long gap)."""
        self.counters.diverged += 1
        lim = self.divergence_limit()
        bad = ~np.isfinite(f_hat) | (np.abs(f_hat) > lim)
        j = int(np.flatnonzero(bad)[0]) if bad.any() else 0
        lab = self.g.labels["faults"][j]
        text = (f"the observer diverged at {s.stamp_ns * 1e-9:.6f} s: f_hat[{lab}] = {f_hat[j]:.4g} (limit "
                f"{lim[j]:.4g}; sample period {(self.nominal_dt or 0) * 1e-6:.4g} ms): restarted - gains unstable at "
                "this rate? (design --rate states the rate they are verified for)")
        if self.first_diverged is None:
            self.first_diverged = text
        self._event(ERROR, "diverged", text)
        self.core.reset()
        if self.evaluator is not None:
            self.evaluator.reset()

    def _process(self, s: Sample) -> Output | None:
        g = self.g
        th = s.theta
        if th.size and ((th < g.theta_lo).any() or (th > g.theta_hi).any()):
            clipped = np.clip(th, g.theta_lo, g.theta_hi)
            if np.any(beyond_box(th, g.theta_lo, g.theta_hi)):
                self.counters.clipped += 1
                j = int(np.argmax(np.abs(clipped - th)))
                self._event(WARN, "clipped", f"theta[{j}] = {th[j]:.6g} outside [{g.theta_lo[j]:g}, {g.theta_hi[j]:g}]: clipped")
            th = clipped
        if self.last_stamp is not None:
            dt = s.stamp_ns - self.last_stamp
            if self.nominal_dt and dt > self.s.gap_factor * self.nominal_dt:
                self.counters.gaps += 1
                self._event(WARN, "gap", f"gap of {dt * 1e-6:.3f} ms before {s.stamp_ns * 1e-9:.6f} s "
                                         f"(nominal {self.nominal_dt * 1e-6:.3f} ms)")
            self._dts.append(dt)
            if self.nominal_dt is None or len(self._dts) < 16 or self.counters.samples % 64 == 0:
                self.nominal_dt = int(np.median(self._dts))
                self._rate_check()
        res = self.core.step(s.stamp_ns, s.u, s.y, th)
        np.maximum(self.u_peak, np.abs(s.u[self._fault_in]), out=self.u_peak)
        if first_divergence(res.f_hat[None], res.x_hat[None], self.divergence_limit()) is not None:
            self.last_stamp = s.stamp_ns
            self._diverged(s, res.f_hat)
            return None
        if res.event == "reset":
            self.counters.resets += 1
            self._event(WARN, "gap", f"gap longer than {self.core.reset_after_ns * 1e-9:g} s: observer restarted")
            if self.evaluator is not None:
                self.evaluator.reset()
        self.last_stamp = s.stamp_ns
        self.counters.samples += 1
        self.last_sample_time = self.clock()
        out = Output(s.stamp_ns, res.x_hat, res.r, res.f_hat, self._no_flags, res.event)
        self.last_output = out
        if self.evaluator is not None:
            flags = self.evaluator.step(out.stamp_ns, out.f_hat)
            if not np.array_equal(flags, self._flags):
                self._flag_changed(out, self._flags, flags)
                self._flags = flags.copy()  # outputs share one flags array until the flags change
            out.flags = self._flags
            out.eps = self.evaluator.eps.copy()
        return out

    # -- changes on a running pipeline (the node's live parameters, gains swap, reset service) ----
    def set_detection(self, detection: DetectionSettings | None) -> None:
        """New detection settings from the next sample on (the evaluator keeps its state; None
        stops the flags)."""
        if detection is None:
            self.evaluator = None
            self._flags = self._no_flags
        elif self.evaluator is None:
            self.evaluator = ResidualEvaluator(detection)
        else:
            self.evaluator.update(detection)
        self.detection = detection
        self._event(OK, "settings", "detection settings changed")

    def swap_gains(self, gains: ObserverGains, detection: DetectionSettings | None, discretization: str,
                   reset_after: float, verified_rate: float = 0.0, min_rate: float = 0.0) -> None:
        """Other gains for the same topics from the next sample on: the estimator restarts there
        (as after a long gap), the counters, pending messages and events carry over."""
        self.g = gains
        self.verified_rate, self.min_rate = float(verified_rate), float(min_rate)
        self.raised = np.zeros(gains.pf, np.int64)
        self._fault_in = np.array([gains.labels["inputs"].index(f) for f in gains.labels["faults"]], dtype=np.int64)
        self.u_peak = np.zeros(gains.pf)
        self.set_condition("rate", None)
        self.core = ObserverCore(gains, discretization, reset_after)
        self.detection = detection
        self.evaluator = ResidualEvaluator(detection) if detection is not None else None
        self._no_flags = np.zeros(gains.pf, bool)
        self._flags = self._no_flags
        self.last_stamp = None
        self.nominal_dt = None
        self._dts.clear()
        self.counters.resets += 1
        self._event(WARN, "gains", "gains swapped: the observer restarts from the next sample")

    def restart(self, why: str) -> None:
        """Restart the estimator as after a long gap (the reset service); counted and reported."""
        self.reset(keep_counters=True)
        self.counters.resets += 1
        self._event(WARN, "reset", f"observer restarted ({why})")

    def reset(self, keep_counters: bool = False) -> None:
        self.core.reset()
        if self.evaluator is not None:
            self.evaluator.reset()
        self.pending.clear()
        self._order.clear()
        for w in self._waiting.values():
            w.clear()
        self._latest.clear()
        self._carry = None
        if self.assembler is not None:  # the sources rule starts afresh too: no held value crosses a reset
            self.assembler.reset(keep_counts=keep_counters)
            if not keep_counters:
                self._reported_changes = 0
        self.last_stamp = None
        self.nominal_dt = None
        self._dts.clear()
        if not keep_counters:
            self.counters = Counters()

    # -- health ---------------------------------------------------------------------------------
    def health(self) -> tuple[int, str]:
        """(level, message) for /diagnostics: ERROR (a message rejected lately) > STALE (no
        complete sample lately) > WARN (a fault flagged, or an input anomaly lately) > OK."""
        now = self.clock()
        hold = self.s.event_hold
        errors = warns = None
        for e in reversed(self.events):
            if now - e.when > hold:
                break
            if e.level == ERROR and errors is None:
                errors = e
            elif e.level == WARN and warns is None:
                warns = e
        cond = sorted(self.conditions.values(), reverse=True)
        if cond and cond[0][0] == ERROR:
            return ERROR, cond[0][1]
        if errors is not None:
            return ERROR, errors.text
        if self.last_sample_time is None:
            if self.sources is not None:
                quiet = [t for t in self.sources.topics if t not in self._seen_topic]
                return STALE, f"waiting for {', '.join(quiet) or 'a complete sample'}"
            return STALE, "waiting for u, y, theta"
        flooding = self.unpaired_topics()
        if now - self.last_sample_time > self.s.stale_after:
            if self.sources is not None:
                silent = [t for t in self.sources.topics if now - self._seen_topic.get(t, -1e18) > self.s.stale_after]
                seen = len(silent) < len(self.sources.topics)
            else:
                seen = {t for parts in self.pending.values() for t in parts}
                silent = [t for t in TOPICS if t not in seen]
            why = f" (silent: {', '.join(silent)})" if silent and seen else ""
            if flooding:  # what fills pending is the flood, not a sign the others are quiet
                why = f" (unpaired messages on {', '.join(flooding)})"
            return STALE, f"no complete sample for {now - self.last_sample_time:.1f} s{why}"
        parts = []
        out = self.last_output
        if out is not None and out.flags.any():
            parts.append("fault detected: " + ", ".join(lab for j, lab in enumerate(self.g.labels["faults"]) if out.flags[j]))
        if flooding:
            parts.append(f"unpaired messages on {', '.join(flooding)} (stamps the other inputs never sent: another "
                         f"publisher on {flooding[0]}?), dropped")
        parts += [text for level, text in cond if level == WARN]
        if warns is not None and not (flooding and warns.kind == "unpaired"):
            parts.append(warns.text)
        if parts:
            return WARN, "; ".join(parts)
        if self.detection is None:
            return OK, "estimating (no detection thresholds set)"
        return OK, "no fault"

    def key_values(self) -> list[tuple[str, str]]:
        """Residual norm, per-actuator f_hat, threshold and flag, counters, last event."""
        g = self.g
        inputs = g.labels["faults"]  # one entry per fault channel
        kv: list[tuple[str, str]] = []
        out = self.last_output
        flags = out.flags if out is not None else np.zeros(g.pf, bool)
        if out is not None:
            kv.append(("residual_norm", f"{float(np.linalg.norm(out.r)):.6g}"))
            for j, lab in enumerate(inputs):
                kv.append((f"f_hat.{lab}", f"{float(out.f_hat[j]):.6g}"))
        if self.detection is not None:
            for j, lab in enumerate(inputs):
                kv.append((f"threshold.{lab}", f"{self.detection.threshold[j]:.6g}"))
        for j, lab in enumerate(inputs):
            kv.append((f"fault.{lab}", "true" if flags[j] else "false"))
        c = self.counters
        kv += [(k, str(getattr(c, k))) for k in ("samples", "rejected", "duplicates", "missing", "gaps", "resets", "clipped",
                                                 "errors", "unpaired", "oversized", "diverged")]
        if self.assembler is not None:
            a = self.assembler
            kv += [("skipped", str(c.skipped)), ("unmatched_outputs", str(c.unmatched_outputs)), ("late", str(c.late))]
            kv += [(f"skipped.{lab}", str(n)) for lab, n in a.skipped.items() if n]
        kv += [(f"unpaired.{t}", str(rec[0])) for t, rec in sorted(self._unpaired.items())]
        note = self.rate_note()
        if note:
            kv.append(("rate_warning", note))
        if out is not None:
            kv.append(("stamp", f"{out.stamp_ns * 1e-9:.9f}"))
        if self.events:
            kv.append(("last_event", self.events[-1].text))
            now = self.clock()
            recent = [e.text for e in self.events if now - e.when <= self.s.event_hold][-10:]
            if recent:  # every anomaly of the last event_hold seconds, even under a more severe status
                kv.append(("recent_events", " || ".join(recent)))
        return kv
