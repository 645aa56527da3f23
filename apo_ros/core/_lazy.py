"""Heavy imports on first use. ``cvxpy``: ``design`` refuses a bad model file before paying
cvxpy's import (2-4 s on a slow 2-core machine, most of a hostile input's time bound).
``scipy_linalg``: ``offline`` forks its reading process and starts reading before the observer
core pays scipy.linalg's import (0.25 s on that machine; the reading process never needs it).
The imports stay plain ``import`` statements, so the dependencies are visible to whoever reads
the imports (test_package checks package.xml against them)."""
from __future__ import annotations

__all__ = ["cvxpy", "scipy_linalg"]


class _Cvxpy:
    def __getattr__(self, attr):
        import cvxpy  # on first use

        return getattr(cvxpy, attr)


class _ScipyLinalg:
    def __getattr__(self, attr):
        import scipy.linalg  # on first use (with it scipy.linalg.lapack)

        return getattr(scipy.linalg, attr)


cvxpy = _Cvxpy()
scipy_linalg = _ScipyLinalg()
