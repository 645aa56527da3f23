"""Shared by the commands: the progress bar (how they run, exit codes and error lines: apo_ros/process.py)."""
from __future__ import annotations

import sys

from ..process import run_main, stoppable_by_sigint  # noqa: F401 - the commands import them from here


class Progress:
    """A progress bar (tqdm: rate and ETA) for a long bag command, as a ``progress(done,
    total)`` callback; quiet when stderr is not a terminal. Use as a context manager."""

    def __init__(self, desc: str, unit: str = "msg"):
        self.desc, self.unit = desc, unit
        self.bar = None

    def __call__(self, done: int, total: int) -> None:
        if self.bar is None:
            from tqdm import tqdm

            self.bar = tqdm(total=total, desc=self.desc, unit=self.unit, unit_scale=True, disable=None,
                            file=sys.stderr, dynamic_ncols=True, leave=False)
        if total != self.bar.total:
            self.bar.total = total
            self.bar.refresh()
        self.bar.update(done - self.bar.n)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        if self.bar is not None:
            self.bar.close()
