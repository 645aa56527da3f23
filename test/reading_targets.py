"""Generators for test_stream's tests of io/readproc.py: module-level, so that a spawned reading
process can import them by name."""
import os
import time
from pathlib import Path

import numpy as np

from apo_ros.errors import BagError


def counting(n, fail_at, size, pause, log, on_chunk):
    """Items (i, the reading process's pid, an array of ``size``) with a chunk call before each;
    a BagError at ``fail_at``; each item made appended to the file ``log``."""
    for i in range(n):
        if i == fail_at:
            raise BagError("this item is damaged", f"item {i}")
        on_chunk(("chunk", i))
        if log is not None:
            with open(log, "a") as fh:
                fh.write(f"{i}\n")
        yield i, os.getpid(), np.arange(size, dtype=np.float64) * i
        if pause:
            time.sleep(pause)
    return f"made {n}"


def failing_otherwise(on_chunk):
    yield 1
    raise KeyError("not a project error")


def made(log) -> int:
    return len(Path(log).read_text().split()) if Path(log).exists() else 0
