"""Shared by the entry points: exit codes and error reporting."""
from __future__ import annotations

import sys
from typing import Callable

from ..errors import ApoError, error_line, exit_code


def run_main(fn: Callable[[list[str] | None], int], argv: list[str] | None = None, interrupted: int = 130) -> int:
    """Run an entry point; a project error prints one clear line and sets the exit code; Ctrl-C
    exits with ``interrupted`` (130 by convention; 0 for the long-running demo)."""
    try:
        return fn(argv)
    except ApoError as exc:
        print(error_line(exc), file=sys.stderr)
        return exit_code(exc)
    except KeyboardInterrupt:
        return interrupted
