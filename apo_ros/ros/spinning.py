"""What every node main shares: one lifecycle (init, build, run, clean shutdown, error line and
exit code) and the spin loop that keeps SIGINT/SIGTERM working under the EventsExecutor."""
from __future__ import annotations

import sys
from typing import Callable

import rclpy
from rclpy.exceptions import InvalidParameterTypeException
from rclpy.executors import ExternalShutdownException

from ..errors import ApoError, ParameterError, error_line, exit_code


def spin_events(node, keep_going: Callable[[], bool] = lambda: True, period: float = 0.1) -> None:
    """Spin until the context shuts down (SIGINT/SIGTERM) or ``keep_going()`` is False (rclpy 7.1:
    the EventsExecutor ignores signals inside ``spin()``, so we call ``spin_once`` and check the
    context ourselves). A shutdown that lands while a callback runs makes that callback fail
    (its publisher's context is gone): that ends the loop like any shutdown instead of escaping
    as an error."""
    from rclpy.experimental import EventsExecutor

    ex = EventsExecutor(context=node.context)
    ex.add_node(node)
    try:
        while rclpy.ok(context=node.context) and keep_going():
            try:
                ex.spin_once(timeout_sec=period)
            except Exception:
                if rclpy.ok(context=node.context):
                    raise
                break
    finally:
        ex.shutdown()


def run_node(ros_args: list[str], make: Callable[[], object], run: Callable[[object], int | None],
             finish: Callable[[object], None] | None = None) -> int:
    """The lifecycle of every node main: ``rclpy.init(ros_args)`` (arguments that do not parse:
    exit 2), ``node = make()``, ``run(node)`` (its return value is the exit code), then
    ``finish(node)`` (whatever happened), the node destroyed and rclpy shut down. A project
    error prints the project's error line and exits with its documented code; SIGINT, SIGTERM
    and a shutdown that interrupts a callback end it cleanly (exit 0)."""
    try:
        rclpy.init(args=ros_args)
    except Exception as exc:  # e.g. a params file or a -p override that does not parse
        print(error_line(ParameterError(f"cannot start: {' '.join(str(exc).split())[:300]}", "--ros-args")),
              file=sys.stderr)
        return 2
    node = None
    code = 0
    try:
        node = make()
        code = run(node) or 0
    except ApoError as exc:
        print(error_line(exc), file=sys.stderr)
        code = exit_code(exc)
    except InvalidParameterTypeException as exc:
        print(error_line(ParameterError(f"{exc} (write floats with a decimal point, e.g. 4.0)", "parameter")),
              file=sys.stderr)
        code = 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception:
        if rclpy.ok():
            raise  # a real bug: let it show
        # otherwise SIGINT/SIGTERM shut the context down in the middle of a call: a shutdown
    finally:
        try:
            if finish is not None and node is not None:
                finish(node)
        finally:
            if node is not None:
                node.destroy_node()
            if rclpy.ok():
                rclpy.shutdown()
    return code
