"""The pipeline between messages and the core: pairing by stamp in any order, checks, health."""
import itertools

import numpy as np
import pytest

from apo_ros.core.pipeline import ERROR, OK, STALE, WARN, EstimatorPipeline, PipelineSettings
from apo_ros.sim.scenario import load_scenario, run_plant


@pytest.fixture(scope="module")
def record(circuit):
    return run_plant(circuit, load_scenario(None, circuit).with_(duration=2.0, rate=200.0))


class FakeClock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


def _pipeline(apo_design, clock=None, **kw):
    from apo_ros.core.evaluator import DetectionSettings

    return EstimatorPipeline(apo_design.gains, DetectionSettings((0.3, 0.3)), settings=PipelineSettings(**kw),
                             clock=clock or FakeClock())


def _feed(p, rec, order_of):
    outs = []
    for k in range(len(rec.t_ns)):
        for topic in order_of(k):
            vals = {"u": rec.u[k], "y": rec.y[k], "theta": rec.theta[k]}[topic]
            outs += p.add(topic, int(rec.t_ns[k]), vals)
    return outs


def test_any_arrival_order_gives_the_same_estimates(apo_design, record):
    ref = _feed(_pipeline(apo_design), record, lambda k: ("u", "y", "theta"))
    perms = list(itertools.permutations(("u", "y", "theta")))
    mixed = _feed(_pipeline(apo_design), record, lambda k: perms[k % len(perms)])
    assert len(ref) == len(mixed) == len(record.t_ns)
    assert all(np.array_equal(a.f_hat, b.f_hat) and a.stamp_ns == b.stamp_ns for a, b in zip(ref, mixed))


def test_interleaved_samples_pair_by_stamp(apo_design, record):
    """u runs two samples ahead of y and theta: still paired correctly."""
    p, ref = _pipeline(apo_design), _pipeline(apo_design)
    expect = _feed(ref, record, lambda k: ("u", "y", "theta"))
    outs, n = [], len(record.t_ns)
    for k in range(n + 2):
        if k < n:
            outs += p.add("u", int(record.t_ns[k]), record.u[k])
        j = k - 2
        if j >= 0:
            outs += p.add("y", int(record.t_ns[j]), record.y[j])
            outs += p.add("theta", int(record.t_ns[j]), record.theta[j])
    assert [o.stamp_ns for o in outs] == [o.stamp_ns for o in expect]
    assert np.array_equal(np.array([o.f_hat for o in outs]), np.array([o.f_hat for o in expect]))


def test_labels_are_used_to_reorder_or_reject(apo_design, record):
    p = _pipeline(apo_design)
    st = int(record.t_ns[0])
    p.add("u", st, record.u[0][::-1], ["e2", "e1"])  # permuted labels: reordered
    p.add("y", st, record.y[0], ["y1", "y2", "y3"])
    out = p.add("theta", st, record.theta[0], ["theta1", "theta2"])
    assert len(out) == 1
    assert p.add("y", st + 5_000_000, record.y[1], ["a", "b", "c"]) == []
    assert p.counters.rejected == 1 and p.health()[0] == ERROR


def test_bounded_buffer_and_stale(apo_design, record):
    clock = FakeClock()
    p = _pipeline(apo_design, clock, max_pending=8, stale_after=0.5, event_hold=1.0)
    assert p.health()[0] == STALE
    for k in range(3):
        for t in ("u", "y", "theta"):
            p.add(t, int(record.t_ns[k]), {"u": record.u[k], "y": record.y[k], "theta": record.theta[k]}[t])
    assert p.health()[0] == OK
    for k in range(3, 40):  # theta falls silent
        p.add("u", int(record.t_ns[k]), record.u[k])
        p.add("y", int(record.t_ns[k]), record.y[k])
    assert len(p.pending) <= 8 and p.counters.missing == 37 - 8
    clock.t = 2.0
    level, msg = p.health()
    assert level == STALE and "silent: theta" in msg


def test_theta_outside_the_box_is_clipped_and_warned(apo_design, record):
    p = _pipeline(apo_design)
    st = int(record.t_ns[0])
    p.add("u", st, record.u[0])
    p.add("y", st, record.y[0])
    out = p.add("theta", st, np.array([0.9, -3.0]))
    assert len(out) == 1 and p.counters.clipped == 1
    level, msg = p.health()
    assert level == WARN and "clipped" in msg


def test_a_failure_inside_never_escapes(apo_design):
    p = _pipeline(apo_design)
    assert p.add("u", "not a stamp", [1.0, 2.0]) == []
    assert p.counters.errors == 1 and p.health()[0] == ERROR
