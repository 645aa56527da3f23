"""cvxpy, imported on first use: ``design`` refuses a bad model file before paying cvxpy's
import (2-4 s on a slow 2-core machine, most of a hostile input's time bound). The import
stays a plain ``import cvxpy`` statement, so the dependency is visible to whoever reads the
imports (test_package checks package.xml against them)."""
from __future__ import annotations

__all__ = ["cvxpy"]


class _Cvxpy:
    def __getattr__(self, attr):
        import cvxpy  # on first use

        return getattr(cvxpy, attr)


cvxpy = _Cvxpy()
