"""Starting nodes as separate processes, without the (unavailable) launch system, under the
network rule: private network namespace, ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST, a
ROS_DOMAIN_ID, ROS_LOG_DIR in a temp dir, a kill timeout on every process, and
`fastdds shm clean` after a process had to be killed."""
from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

from ..errors import ApoError
from ..io.paths import SOURCE_ROOT



def network_is_private() -> bool:
    """True inside a network namespace that has no interface but loopback."""
    import socket

    try:  # the interfaces of this process's own network namespace (/sys/class/net may be the host's)
        return [name for _, name in socket.if_nameindex()] == ["lo"]
    except OSError:
        return False


def require_private_network() -> None:
    if not network_is_private():
        raise ApoError("refusing to start DDS on a real network interface: run this through tools/netns.sh "
                       "(private network namespace + ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST)", "network")


def ros_env(domain_id: int | None = None, log_dir: str | None = None) -> dict:
    env = dict(os.environ)
    env.pop("_ROS_WHEELS_BOOTSTRAP_COMPLETE", None)  # an inherited marker breaks the rclpy import
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    if domain_id is not None:
        env["ROS_DOMAIN_ID"] = str(domain_id)
    env["ROS_LOG_DIR"] = log_dir or env.get("ROS_LOG_DIR") or tempfile.mkdtemp(prefix="apo_roslog_")
    env["PYTHONPATH"] = os.pathsep.join([str(SOURCE_ROOT)] + [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p])
    env.setdefault("PYTHONUNBUFFERED", "1")
    return env


class NodeProcess:
    """A node in its own process; killed after ``timeout`` seconds whatever happens."""

    def __init__(self, module: str, ros_args: list[str], env: dict, timeout: float, log: Path | None = None,
                 python: str = sys.executable, args: list[str] | None = None):
        self.cmd = [python, "-m", module, *(args or []), *(["--ros-args", *ros_args] if ros_args else [])]
        self.log_path = log
        out = open(log, "w") if log else subprocess.DEVNULL
        self.proc = subprocess.Popen(self.cmd, env=env, stdout=out, stderr=subprocess.STDOUT if log else subprocess.DEVNULL)
        self.killed = False
        self.why_killed = ""  # the harness's reason, when it sent SIGKILL
        self.timeout = timeout
        self._deadline = time.monotonic() + timeout
        self._watchdog = threading.Thread(target=self._watch, daemon=True)
        self._watchdog.start()

    def _watch(self) -> None:
        while self.proc.poll() is None:
            if time.monotonic() > self._deadline:
                self.kill(f"ran past its {self.timeout:g} s limit")
                return
            time.sleep(0.05)

    def kill(self, why: str = "killed") -> None:
        if self.proc.poll() is None:
            self.killed = True
            self.why_killed = why
            self.proc.kill()
            self.proc.wait()
            shm_clean()

    def stop(self, timeout: float = 10.0) -> int:
        """SIGINT, then SIGKILL if it does not exit in time."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                self.kill(f"did not exit within {timeout:g} s of SIGINT")
        return self.proc.returncode

    def wait(self, timeout: float | None = None) -> int:
        try:
            return self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            self.kill(f"did not exit within {timeout:g} s")
            return self.proc.returncode

    def running(self) -> bool:
        return self.proc.poll() is None

    def output(self) -> str:
        """What the process printed, and the harness's SIGKILL, if it sent one, with why."""
        text = self.log_path.read_text() if self.log_path and self.log_path.exists() else ""
        return text + (f"\n[SIGKILL by the harness: {self.why_killed}]" if self.why_killed else "")


def shm_clean() -> None:
    """Remove the shared-memory segments a killed Fast DDS participant leaves in /dev/shm."""
    exe = shutil.which("fastdds") or str(Path(sys.executable).with_name("fastdds"))
    if Path(exe).exists():
        subprocess.run([exe, "shm", "clean"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, timeout=30)
