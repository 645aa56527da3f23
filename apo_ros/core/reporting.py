"""How often a status may go out (no ROS): the rule the observer node applies to /diagnostics.

A changed status is published at once, unless it is WARN or ERROR and a status of that level or
higher went out less than ``period`` seconds ago: then it is held back and counted, and the next
publication (the periodic one at the latest, which always goes out) carries the count as
``repeated``. So a burst of bad messages gives one ERROR per ``diagnostics.period``, each saying
how many changes it stands for, instead of one message per rejected input.
"""
from __future__ import annotations

import time

from .pipeline import ERROR, OK, STALE, WARN


class StatusLimiter:
    """``allow(level, forced)``: whether to publish a status now; ``repeated``: the held-back
    changes the publication that was just allowed stands for.

    Parameters
    ----------
    period : float
        [s] at most one WARN/ERROR change of the same level per period (diagnostics.period).
    clock : callable
        Monotonic seconds.
    """

    def __init__(self, period: float, clock=time.monotonic):
        self.period = period
        self.clock = clock
        self.held = 0  # changes held back since the last publication
        self.repeated = 0  # what the last allowed publication stands for
        self._bad_level = OK  # level and time of the last WARN/ERROR that went out
        self._bad_time = -1e18

    def allow(self, level: int, forced: bool = False) -> bool:
        now = self.clock()
        if not forced and level in (WARN, ERROR) and level <= self._bad_level and now - self._bad_time < self.period:
            self.held += 1
            return False
        if level in (WARN, ERROR):
            self._bad_level, self._bad_time = level, now
        elif level in (OK, STALE) and now - self._bad_time >= self.period:
            self._bad_level = OK
        self.repeated, self.held = self.held, 0
        return True
