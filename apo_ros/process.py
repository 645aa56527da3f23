"""How every entry point runs (the floor below core, io, ros, view and cli: the nodes' mains
and the commands share it): SIGINT that stops a process even when it was inherited ignored,
one clear error line and the documented exit code for a project error, quiet on a closed pipe."""
from __future__ import annotations

import os
import signal
import sys
from typing import Callable

from .errors import EXIT_BROKEN_PIPE, EXIT_INTERRUPTED, ApoError, error_line, exit_code

__all__ = ["stoppable_by_sigint", "run_main"]


def stoppable_by_sigint() -> None:
    """Make SIGINT raise KeyboardInterrupt here even when this process inherited it ignored or
    blocked: a non-interactive shell starts every ``cmd &`` with SIGINT ignored, and Python then
    leaves it ignored, so ``apo_ros view BAG &`` from a script (or CI) could not be stopped with
    SIGINT at all - measured: the bag view ran on until SIGKILL. The ROS nodes install their own
    handler (ros/spinning.py); this is the same promise for every other command."""
    if hasattr(signal, "pthread_sigmask"):
        signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT, signal.SIGTERM})
    if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)


def run_main(fn: Callable[[list[str] | None], int], argv: list[str] | None = None, interrupted: int = EXIT_INTERRUPTED) -> int:
    """Run an entry point; a project error prints one clear line and sets the exit code; Ctrl-C
    (SIGINT, even if inherited ignored: ``stoppable_by_sigint``) exits with ``interrupted`` (130
    by convention; 0 for the long-running demo)."""
    stoppable_by_sigint()
    try:
        code = fn(argv)
        sys.stdout.flush()  # here, not at exit: a closed stdout is then the case below
        return code
    except ApoError as exc:
        print(error_line(exc), file=sys.stderr)
        return exit_code(exc)
    except KeyboardInterrupt:
        return interrupted
    except BrokenPipeError:  # stdout closed by its reader (``apo_ros ... | head -1``): nothing more to say
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # no second error at exit
        return EXIT_BROKEN_PIPE
