"""The observer node with glibc's own allocation policy instead of apo_ros's (bench/burst_memory.py's
``trim`` and ``heap`` variants): large blocks not always mapped (glibc's mmap threshold grows to the
largest block freed, as by default), and with ``--trim`` the heap's free pages given back every
0.5 s (malloc_trim(0)). Everything else is the shipped observer.

    python -m bench.trim_observer [--trim] --ros-args ...
"""
import ctypes
import sys

from rclpy.clock import Clock, ClockType

from apo_ros.ros import observer_node
from apo_ros.ros.messages import use_profiles

LIBC = ctypes.CDLL("libc.so.6")


def _profiles_only() -> None:
    use_profiles("fastdds_observer.xml", qos_from_xml=True)  # the shipped profile; no mallopt


def _with_trim(start):
    def start_timer(self):
        start(self)
        self._timers.append(self.create_timer(0.5, lambda: LIBC.malloc_trim(0),
                                              clock=Clock(clock_type=ClockType.STEADY_TIME)))
    return start_timer


if __name__ == "__main__":
    argv = list(sys.argv)
    observer_node.bounded_memory = _profiles_only
    if "--trim" in argv:
        argv.remove("--trim")
        observer_node._Observer._start_timer = _with_trim(observer_node._Observer._start_timer)
    sys.exit(observer_node.main(argv))
