"""cvxpy, imported on first use: ``design`` refuses a bad model file before paying cvxpy's
import (2-4 s on a slow 2-core machine, most of a hostile input's time bound)."""
from __future__ import annotations

import importlib

__all__ = ["cvxpy"]


class _Lazy:
    def __init__(self, name: str):
        self._name = name

    def __getattr__(self, attr):
        return getattr(importlib.import_module(self._name), attr)


cvxpy = _Lazy("cvxpy")
