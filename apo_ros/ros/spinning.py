"""What every node main shares: one lifecycle (init, build, run, clean shutdown, error line and
exit code) and the spin loop that keeps SIGINT/SIGTERM working under the EventsExecutor."""
from __future__ import annotations

import atexit
import faulthandler
import re
import signal
import sys
import time
from typing import Callable

import rclpy
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.executors import ExternalShutdownException

from ..errors import ApoError, ParameterError, error_line, exit_code
from ..process import stoppable_by_sigint


def spin_events(node, keep_going: Callable[[], bool] = lambda: True, period: float = 0.1,
                executor: str = "events") -> None:
    """Spin until the context shuts down (SIGINT/SIGTERM) or ``keep_going()`` is False (rclpy 7.1:
    the EventsExecutor ignores signals inside ``spin()``, so we spin one period at a time -
    ``spin_until_future_complete`` on a future a steady-clock timer or the context's shutdown
    completes: every event of the period in one call - and check the context ourselves;
    ``executor="single"`` uses the SingleThreadedExecutor's ``spin_once`` the same way, and so
    does a node on ``use_sim_time``: there the EventsExecutor's call waits on sim time and missed
    SIGINT in the suite, while one ``spin_once`` per event never did). A
    shutdown that lands while a callback runs makes that callback fail (its publisher's context
    is gone) or raises KeyboardInterrupt in it: that ends the loop like any shutdown instead of
    escaping as an error."""
    if executor == "events":
        from rclpy.experimental import EventsExecutor
        ex = EventsExecutor(context=node.context)
    else:
        from rclpy.executors import SingleThreadedExecutor
        ex = SingleThreadedExecutor(context=node.context)
    ex.add_node(node)
    sim_time = node.has_parameter("use_sim_time") and node.get_parameter("use_sim_time").value is True
    batched = executor == "events" and not sim_time  # under sim time: one event per call, as before
    if batched:  # every event until the period is up: one call per period, not per message
        from rclpy.clock import Clock, ClockType
        from rclpy.task import Future

        def step():
            _current[id(node)] = fut = Future()
            ex.spin_until_future_complete(fut, timeout_sec=period)

        # each call ends after one period of the steady clock, and at once when SIGINT/SIGTERM
        # shut the context down
        tick = node.create_timer(period, lambda: interrupt(node), clock=Clock(clock_type=ClockType.STEADY_TIME))

        def on_shutdown():
            interrupt(node)
            ex.wake()  # the executor's own wake-up ran before this callback: wake it again to see the future
        node.context.on_shutdown(on_shutdown)
    else:
        def step():
            ex.spin_once(timeout_sec=period)
    try:
        while rclpy.ok(context=node.context) and keep_going():
            try:
                step()
            except (KeyboardInterrupt, ExternalShutdownException):
                break
            except Exception:
                if rclpy.ok(context=node.context):
                    raise
                break
    finally:
        _current.pop(id(node), None)
        if batched:
            try:
                node.destroy_timer(tick)
            except Exception:  # the node or its context is already gone
                pass
        ex.shutdown()


_current: dict = {}  # node id -> the future the running spin call waits for


def interrupt(node) -> None:
    """End the running ``spin_events`` call after the current callback: a callback that destroys
    timers or subscriptions calls it, since the EventsExecutor must not go on dispatching in the
    same call after that (the loop enters a new call at once)."""
    fut = _current.get(id(node))
    if fut is not None and not fut.done():
        fut.set_result(None)


def guarded(context, fn: Callable) -> Callable:
    """``fn`` for a timer or subscription: an exception after the context was shut down
    (SIGINT/SIGTERM while it publishes) is the shutdown, not an error - without this the
    executor logs it as FATAL with a traceback."""
    def call(*args):
        try:
            return fn(*args)
        except (KeyboardInterrupt, ExternalShutdownException):
            # rclpy's SIGINT handler shuts the context down and then chains to Python's, which
            # raises KeyboardInterrupt wherever the main thread is - often inside this callback
            return None
        except Exception:
            if rclpy.ok(context=context):
                raise
            return None
    return call


_ros_started = False
_first_sigint: float | None = None  # [s, monotonic] when the first SIGINT after rclpy.init came

SHUTDOWN_GRACE = 5.0  # [s] as ros2 launch's sigterm_timeout: from the stop signal to the node's own finish


def _watch_shutdown() -> None:
    """A stop signal arrived (or the node's finish is done): if the process is still in ROS's
    machinery ``SHUTDOWN_GRACE`` seconds later, print every thread's stack to stderr and exit
    with 1. faulthandler's watchdog is a C thread that needs no GIL, so it fires even when a
    call into rclpy or the middleware never returns; the node's own finish (a recorder
    closing its bag) runs with the watchdog off."""
    faulthandler.dump_traceback_later(SHUTDOWN_GRACE, exit=True, file=sys.__stderr__)


def _unwatch_shutdown() -> None:
    faulthandler.cancel_dump_traceback_later()


def _on_sigint(signum, frame) -> None:
    """Python's half of SIGINT. rclpy's handler shuts the context down and then calls the handler
    that was installed before ``rclpy.init`` - by default Python's, which raises KeyboardInterrupt
    at whatever bytecode the main thread is at (inside a callback, between a check and a
    publish, in ``destroy_node``: a FATAL log, a traceback, exit -2). Once rclpy runs, the
    context shutdown is the stop signal and every loop checks it; a repeated SIGINT within
    ``SHUTDOWN_GRACE`` of the first is the same stop (Ctrl-C in the terminal of ``ros2 launch``
    reaches every process of the group, and launch sends each one its own SIGINT as well), and
    the grace's watchdog bounds the stop anyway. Before rclpy runs, and for a SIGINT later than
    that (a node's own finish, e.g. a recorder rewriting a long bag), it interrupts as usual."""
    global _first_sigint
    if not _ros_started:
        raise KeyboardInterrupt
    now = time.monotonic()
    if _first_sigint is None:
        _first_sigint = now
        _watch_shutdown()
    elif now - _first_sigint > SHUTDOWN_GRACE:
        raise KeyboardInterrupt


_TYPE_MISMATCH = re.compile(r"to '(.*)' of type '(\w+)', expecting type '(?:Type\.)?(\w+)'")


def parameter_error(exc: InvalidParameterTypeException | InvalidParameterValueException) -> ParameterError:
    """rclpy's refusal of a parameter's type or value (its descriptor's range) as the project's
    error, naming the parameter; for a type, with the hint that fits the mismatch: an integer for
    a double (YAML and ``-p`` read ``500`` as an integer), or a boolean for a string (YAML 1.1
    reads an unquoted y, n, yes, no, on, off as a boolean - rcl's parameter file parser does, and
    launch_ros writes a list ``["y"]`` into its parameter file as ``- y``); no hint otherwise."""
    text = " ".join(str(exc).split())
    name = ""
    if ": " in text:
        text, _, name = text.rpartition(": ")
    hint = ""
    m = _TYPE_MISMATCH.search(text)
    if m:
        value, got, want = m.groups()
        if got.startswith("INTEGER") and want.startswith("DOUBLE"):
            example = f"{value}.0" if re.fullmatch(r"-?\d+", value) else "500.0"
            hint = f" (write floats with a decimal point, e.g. {example})"
        elif got.startswith("BOOL") and want.startswith("STRING"):
            hint = " (YAML reads an unquoted y, n, yes, no, on or off as a boolean: quote it, e.g. ['y'])"
    return ParameterError(text + hint, f"parameter '{name}'" if name else "parameter")


def _ignore_sigint_at_exit() -> None:
    """The process is ending with its exit code: a SIGINT now (the one ``ros2 launch`` repeats) is
    ignored. Without this, Python's finalization puts SIGINT back to its default action, and a
    SIGINT in those last milliseconds killed the process (exit -2, nothing printed)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def run_node(ros_args: list[str], make: Callable[[], object], run: Callable[[object], int | None],
             finish: Callable[[object], None] | None = None) -> int:
    """The lifecycle of every node main: ``rclpy.init(ros_args)`` (arguments that do not parse:
    exit 2), ``node = make()``, ``run(node)`` (its return value is the exit code), then
    ``finish(node)`` (whatever happened), the node destroyed and rclpy shut down. A project
    error prints the project's error line and exits with its documented code; SIGINT, SIGTERM
    and a shutdown that interrupts a callback end it cleanly (exit 0)."""
    global _ros_started
    stoppable_by_sigint()  # SIGINT unblocked, even if this process inherited it blocked
    signal.signal(signal.SIGINT, _on_sigint)  # before rclpy.init, so that rclpy chains to it
    atexit.register(_ignore_sigint_at_exit)
    try:
        rclpy.init(args=ros_args)
        _ros_started = True
    except Exception as exc:  # e.g. a params file or a -p override that does not parse
        print(error_line(ParameterError(f"cannot start: {' '.join(str(exc).split())[:300]}", "--ros-args")),
              file=sys.stderr)
        return 2
    node = None
    code = 0
    try:
        rclpy.get_default_context().on_shutdown(_watch_shutdown)
        node = make()
        code = run(node) or 0
    except ApoError as exc:
        print(error_line(exc), file=sys.stderr)
        code = exit_code(exc)
    except (InvalidParameterTypeException, InvalidParameterValueException) as exc:
        print(error_line(parameter_error(exc)), file=sys.stderr)
        code = 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception:
        if rclpy.ok():
            raise  # a real bug: let it show
        # otherwise SIGINT/SIGTERM shut the context down in the middle of a call: a shutdown
    finally:
        try:
            _unwatch_shutdown()
            if finish is not None and node is not None:
                finish(node)
        finally:
            _watch_shutdown()  # destroying the node and shutting rclpy down: bounded as well
            if node is not None:
                node.destroy_node()
            if rclpy.ok():
                rclpy.shutdown()
            _unwatch_shutdown()
    return code
