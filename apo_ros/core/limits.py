"""Model size limits and what an accepted model costs to design (no ROS).

Every model is checked against these before any work (``core.model.model_from_dict`` checks
each matrix's size before it evaluates an entry, the parameter count before any matrix, and the
design cost as soon as n and h are known); docs/formats.md "Size limits" lists them.

The cost estimate is an upper envelope of the design benchmark (bench/design_limits.py,
bench/results/design_limits.md: the whole ``design`` workflow with the default tuning, random
models, this machine): the LMI solves grow like n^4 and the vertex count h linearly, and the
tuning repeats them 8-24 times. Measured: n = 32, h = 8 took 353 s and 706 MiB; n = 24, h = 8
22 s and 265 MiB; n = 8, h = 8 3.7 s. The estimate is never below what was measured and at most
5 times above it (n = 24, h = 2).
"""
from __future__ import annotations

from dataclasses import dataclass

MAX_STATES = 64  # n
MAX_SIGNALS = 64  # m, p, q: outputs, inputs, disturbances
MAX_PARAMETERS = 8  # l: h = 2^l <= 256 vertices
MAX_COST = 1 << 26  # n^4 h: n = 32 with h <= 64, n = 45 with h <= 16, n = 64 with h <= 4
TIME_PER_COST = 4.2e-5  # [s] per n^4 h (the upper envelope of bench/results/design_limits.md)
TIME_PER_VERTEX = 0.5  # [s] per vertex: the tuning's checks and verification on small models
MEMORY_BASE = 140.0  # [MiB] a design process with nothing designed yet
MEMORY_PER = 0.2  # [MiB] per n^2 sqrt(h)


@dataclass(frozen=True)
class DesignEstimate:
    seconds: float  # upper estimate of the wall time of `design` (default tuning) on this machine
    mib: float  # upper estimate of its peak resident memory

    def text(self) -> str:
        return (f"design estimate for this size: up to ~{_duration(self.seconds)} and ~{self.mib:.0f} MiB "
                "(bench/results/design_limits.md)")


def _duration(s: float) -> str:
    return f"{s:.0f} s" if s < 120 else f"{s / 60:.0f} min"


def design_cost(n: int, h: int) -> int:
    """The size measure the design time grows with: n^4 h."""
    return n ** 4 * h


def design_estimate(n: int, h: int) -> DesignEstimate:
    """Upper estimates of the time and memory ``design`` needs for n states and h vertices."""
    return DesignEstimate(1.0 + TIME_PER_VERTEX * h + TIME_PER_COST * design_cost(n, h), MEMORY_BASE + MEMORY_PER * n * n * h ** 0.5)


def size_refusal(n: int, h: int) -> str:
    """Why a model of n states and h vertices is too large to design ('' when it is not)."""
    if n > MAX_STATES:
        return f"n = {n} states, at most {MAX_STATES}"
    cost = design_cost(n, h)
    if cost > MAX_COST:
        est = design_estimate(n, h)
        return (f"n = {n} states with h = {h} vertices: n^4 h = {cost:.3g} exceeds {MAX_COST:.3g} (the design would "
                f"need up to ~{_duration(est.seconds)} and ~{est.mib:.0f} MiB); reduce n or the number of parameters")
    return ""
