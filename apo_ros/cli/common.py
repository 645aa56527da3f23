"""Shared by the entry points: exit codes and error reporting."""
from __future__ import annotations

import sys
from typing import Callable

from ..errors import ApoError, AssumptionError, DesignError, error_line

EXIT_OK = 0
EXIT_BAD_INPUT = 2  # a file, field, parameter or argument is wrong
EXIT_ASSUMPTION = 3  # the model violates an assumption of the paper
EXIT_DESIGN = 4  # infeasible LMI, solver failure, or the result did not verify


def exit_code(exc: ApoError) -> int:
    if isinstance(exc, AssumptionError):
        return EXIT_ASSUMPTION
    if isinstance(exc, DesignError):
        return EXIT_DESIGN
    return EXIT_BAD_INPUT


def run_main(fn: Callable[[list[str] | None], int], argv: list[str] | None = None) -> int:
    """Run an entry point; a project error prints one clear line and sets the exit code."""
    try:
        return fn(argv)
    except ApoError as exc:
        print(error_line(exc), file=sys.stderr)
        return exit_code(exc)
    except KeyboardInterrupt:
        return 130
