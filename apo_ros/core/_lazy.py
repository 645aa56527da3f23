"""Heavy imports on first use. ``cvxpy``: ``design`` refuses a bad model file before paying
cvxpy's import (2-4 s on a slow 2-core machine, most of a hostile input's time bound).
``scipy_linalg``: ``offline``'s reading thread starts on the bag while the observer core pays
scipy.linalg's import (0.25 s on that machine) at its first block. The imports stay plain
``import`` statements, so the dependencies are visible to whoever reads the imports
(test_package checks package.xml against them). Each name looked up is kept on the accessor,
so later uses are plain attribute lookups (the ``exact`` scheme calls ``expm`` every sample)."""
from __future__ import annotations

__all__ = ["cvxpy", "scipy_linalg"]


class _Cvxpy:
    def __getattr__(self, attr):  # only for names not kept yet
        import cvxpy  # on first use

        value = getattr(cvxpy, attr)
        setattr(self, attr, value)
        return value


class _ScipyLinalg:
    def __getattr__(self, attr):  # only for names not kept yet
        import scipy.linalg  # on first use (with it scipy.linalg.lapack)

        value = getattr(scipy.linalg, attr)
        setattr(self, attr, value)
        return value


cvxpy = _Cvxpy()
scipy_linalg = _ScipyLinalg()
