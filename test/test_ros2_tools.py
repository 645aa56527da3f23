"""apo_ros run with the real ROS 2 tools (issue 26): `ros2 launch` of both launch files, `ros2
param set/load/dump/describe`, `ros2 lifecycle`, Ctrl-C to the process group of `ros2 launch`.

The tools are not on PyPI: tools/ros2_tools.sh builds them from their jazzy sources into
.ros2tools/ (or $APO_ROS2_TOOLS); without it every test here is skipped, saying so. apo_ros is
built from this checkout into a temporary colcon workspace (what `ros2 run` and `ros2 launch`
find), on top of the tools' environment. Every command runs inside the suite's private network
namespace, in a ROS domain of its own, with a kill timeout."""
from __future__ import annotations

import os
import re
import signal
import subprocess
import time
from contextlib import contextmanager
from pathlib import Path

import pytest

from apo_ros.ros.launch import shm_clean
from conftest import ROOT
from rosharness import require_network_rule, ros_test

TOOLS = Path(os.environ.get("APO_ROS2_TOOLS") or ROOT / ".ros2tools")
TRACEBACK = re.compile(r"Traceback|KeyboardInterrupt|FATAL|Exception in")

pytestmark = pytest.mark.skipif(
    not (TOOLS / "setup.bash").is_file() or not (TOOLS / "venv" / "bin" / "ros2").is_file(),
    reason=f"the real ROS 2 tools are not set up in {TOOLS}: tools/ros2_tools.sh SOURCES "
           "(docs/nodes.md#the-real-ros-2-tools)")


@pytest.fixture(scope="module")
def tools(tmp_path_factory):
    """The environment of a shell that sourced the tools and a workspace with apo_ros built from
    this checkout (colcon, as a ROS user builds it)."""
    require_network_rule()
    ws = tmp_path_factory.mktemp("ros2ws")
    (ws / "src").mkdir()
    (ws / "src" / "apo_ros").symlink_to(ROOT, target_is_directory=True)
    base = {k: v for k, v in os.environ.items()
            if k not in ("_ROS_WHEELS_BOOTSTRAP_COMPLETE", "LD_LIBRARY_PATH", "PYTHONPATH", "VIRTUAL_ENV",
                         "AMENT_PREFIX_PATH", "CMAKE_PREFIX_PATH", "COLCON_PREFIX_PATH")}
    build = subprocess.run(["bash", "-c", f"source '{TOOLS}/setup.bash' && colcon build --base-paths src "
                            "--packages-select apo_ros"], cwd=ws, env=base, capture_output=True, text=True, timeout=300)
    assert build.returncode == 0, build.stdout[-3000:] + build.stderr[-3000:]
    out = subprocess.run(["bash", "-c", f"source '{TOOLS}/setup.bash' && source install/local_setup.bash && env -0"],
                         cwd=ws, env=base, capture_output=True, timeout=60)
    assert out.returncode == 0, out.stderr
    env = dict(item.split("=", 1) for item in out.stdout.decode().split("\0") if "=" in item)
    prefix = subprocess.run(["bash", "-c", "ros2 pkg prefix apo_ros"], env=env, capture_output=True, text=True,
                            timeout=60).stdout.strip()
    assert prefix == str(ws / "install" / "apo_ros"), prefix  # this checkout's build, not the tools' own
    return env, ws / "install" / "apo_ros" / "share" / "apo_ros"


def _env(tools_env: dict, rt) -> dict:
    return dict(tools_env, ROS_DOMAIN_ID=str(rt.domain), ROS_LOG_DIR=str(rt.tmp / "roslog"),
                ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", PYTHONUNBUFFERED="1")


def ros2(env: dict, *args, timeout: float = 60.0) -> subprocess.CompletedProcess:
    """One `ros2` command, as a user types it (through the daemon, see ``daemon``), killed after
    ``timeout``; run again while it says "Node not found" (the daemon's graph lags a node's start
    by 1-3 s), 15 s at most."""
    end = time.monotonic() + 15.0
    while True:
        t = time.monotonic()
        p = subprocess.run(["ros2", *map(str, args)], env=env, capture_output=True, text=True, timeout=timeout,
                           stdin=subprocess.DEVNULL)
        TIMES.append((" ".join(map(str, args[:2])), round(time.monotonic() - t, 2)))
        if "Node not found" not in p.stdout + p.stderr or time.monotonic() > end:
            return p
        time.sleep(0.5)


@contextmanager
def daemon(env: dict):
    """The ros2 daemon of this test's domain (what `ros2 param`, `ros2 lifecycle` ask for the
    graph: without it each command discovers it itself, 4-6 s here), stopped afterwards."""
    subprocess.run(["ros2", "daemon", "start"], env=env, capture_output=True, timeout=60, stdin=subprocess.DEVNULL)
    try:
        yield
    finally:
        subprocess.run(["ros2", "daemon", "stop"], env=env, capture_output=True, timeout=60, stdin=subprocess.DEVNULL)


TIMES: list = []  # (command, seconds) of every ros2 command: printed by the tests


def _out(p: subprocess.CompletedProcess) -> str:
    return (p.stdout.strip() + " " + p.stderr.strip()).strip()


class Launch:
    """`ros2 launch apo_ros FILE ARGS` in a session of its own: Ctrl-C in its terminal is SIGINT to
    its process group (launch, and every node it started)."""

    def __init__(self, env: dict, log: Path, *args, timeout: float = 120.0):
        self.log = log
        self.started = time.monotonic()
        with open(log, "w") as fh:
            self.proc = subprocess.Popen(["ros2", "launch", "apo_ros", *map(str, args)], env=env, stdout=fh,
                                         stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, start_new_session=True)
        self.deadline = time.monotonic() + timeout

    def text(self) -> str:
        return self.log.read_text()

    def wait_for(self, *texts: str, timeout: float = 60.0, spin=None) -> None:
        end = time.monotonic() + timeout
        while not all(t in self.text() for t in texts):
            assert self.proc.poll() is None, f"ros2 launch ended ({self.proc.returncode}):\n{self.text()[-3000:]}"
            assert time.monotonic() < min(end, self.deadline), f"waited for {texts}:\n{self.text()[-3000:]}"
            spin(0.05) if spin else time.sleep(0.05)

    def ctrl_c(self, timeout: float = 30.0) -> int:
        """SIGINT to the process group; SIGKILL to it if it is still there after ``timeout``."""
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGINT)
        try:
            return self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            self.kill()
            return -9

    def kill(self) -> None:
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait()
            shm_clean()

    def processes(self) -> dict[str, str]:
        """Each process launch started, and how it ended ('clean', 'exit code N', or 'running')."""
        text = self.text()
        out = {}
        for name in re.findall(r"\[INFO\] \[([\w-]+)\]: process started with pid", text):
            if re.search(rf"\[INFO\] \[{re.escape(name)}\]: process has finished cleanly", text):
                out[name] = "clean"
            else:
                m = re.search(rf"\[ERROR\] \[{re.escape(name)}\]: process has died \[pid \d+, exit code (-?\d+)", text)
                out[name] = f"exit code {m.group(1)}" if m else "running"
        return out

    def assert_clean(self, code: int, names: set[str]) -> None:
        text = self.text()
        procs = self.processes()
        assert code == 0 and set(procs) == names and set(procs.values()) == {"clean"}, (code, procs, text[-4000:])
        assert not TRACEBACK.search(text), text[-4000:]


class Diagnostics:
    """The observer's /diagnostics statuses of one namespace, in the test's own context."""

    def __init__(self, rt, ns: str):
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.node import Node

        from apo_ros.ros.messages import DIAGNOSTICS_QOS

        self.rt, self.statuses = rt, []
        node = rt.add(Node("watch", context=rt.context))

        def on(msg):
            for st in msg.status:
                if st.name.endswith(f": {ns}"):
                    self.statuses.append((st.message, {kv.key: kv.value for kv in st.values}))
        node.create_subscription(DiagnosticArray, "/diagnostics", on, DIAGNOSTICS_QOS)

    def last(self) -> dict:
        return self.statuses[-1][1] if self.statuses else {}


def test_ros2_launch_demo_runs_the_scenario_and_estimates_every_sample(tools, tmp_path):
    """`ros2 launch apo_ros demo.launch.py`: the paper scenario, 40 s at 1 kHz; every sample the
    plant sent is estimated (the observer's own counts on /diagnostics); then Ctrl-C."""
    env, _ = tools
    with ros_test(tmp_path) as rt:
        diag = Diagnostics(rt, "/demo")
        launch = Launch(_env(env, rt), tmp_path / "demo.log", "demo.launch.py", "namespace:=/demo", timeout=180)
        try:
            launch.wait_for("done: 40000 samples", "[plant-2]: process has finished cleanly", timeout=120,
                            spin=rt.spin_for)
            t_done = time.monotonic()
            rt.spin_until(lambda: int(diag.last().get("samples", 0)) + int(diag.last().get("missing", 0)) >= 40000,
                          60, "the observer's counts to reach the plant's 40000 samples", poll=0.2)
            caught_up = time.monotonic() - t_done
            counts = {k: diag.last()[k] for k in ("samples", "missing", "rejected", "gaps", "resets", "oversized")}
            code = launch.ctrl_c()
        finally:
            launch.kill()
    done = re.search(r"done: \d+ samples", launch.text()).group(0)
    print(f"\nros2 launch apo_ros demo.launch.py: {launch.text().count('process started')} processes; plant: "
          f"{done} in 40 s of plant time; the observer's counts "
          f"{counts} ({caught_up:.1f} s after the plant's end); exit {code}, {launch.processes()}")
    assert "1000 Hz, 40 s" in launch.text()  # the scenario's own rate and length
    assert counts["samples"] == "40000" and counts["missing"] == "0" and counts["rejected"] == "0", counts
    launch.assert_clean(code, {"observer-1", "plant-2"})


def test_ros2_launch_demo_at_rate_500_integer_and_a_duration(tools, tmp_path):
    """`rate:=500` (an integer on the command line) and `duration:=4` reach the plant as doubles."""
    env, _ = tools
    with ros_test(tmp_path) as rt:
        diag = Diagnostics(rt, "/d500")
        launch = Launch(_env(env, rt), tmp_path / "demo500.log", "demo.launch.py", "namespace:=/d500", "rate:=500",
                        "duration:=4")
        try:
            launch.wait_for("done: 2000 samples", timeout=90, spin=rt.spin_for)
            rt.spin_until(lambda: diag.last().get("samples") == "2000", 30, "2000 samples estimated", poll=0.2)
            code = launch.ctrl_c()
        finally:
            launch.kill()
    scenario = re.search(r"scenario .*", launch.text()).group(0)
    print(f"\nros2 launch apo_ros demo.launch.py rate:=500 duration:=4: {scenario}; estimated "
          f"{diag.last()['samples']}, exit {code}")
    assert "500 Hz, 4 s" in launch.text()
    launch.assert_clean(code, {"observer-1", "plant-2"})


def test_ctrl_c_to_the_process_group_of_ros2_launch_20_times(tools, tmp_path):
    """Ctrl-C in the terminal of `ros2 launch apo_ros demo.launch.py`, 20 times, at different
    moments while the plant publishes: SIGINT reaches the whole process group, and launch (not
    attached to a terminal) sends each node another one. Every process exits 0, nothing on the
    output matches Traceback|KeyboardInterrupt|FATAL|Exception in, launch exits 0. Two launches
    at a time (namespaces of their own), so that the 20 stops take half as long."""
    env, _ = tools
    stops, results = 20, []
    with ros_test(tmp_path) as rt:
        e = _env(env, rt)
        for k in range(0, stops, 2):
            launches = [Launch(e, tmp_path / f"cc{j}.log", "demo.launch.py", f"namespace:=/cc{j}", "rate:=500.0",
                               "duration:=-1.0", timeout=90) for j in (k, k + 1)]
            try:
                for la in launches:
                    la.wait_for("observer ready", "first sample stamp", timeout=60)
                time.sleep((k // 2 % 5) * 0.1)  # from the plant's first sample to 0.4 s into the run
                for j, la in zip((k, k + 1), launches):
                    t = time.monotonic()
                    code = la.ctrl_c()
                    results.append((j, code, la.processes(), bool(TRACEBACK.search(la.text())),
                                    round(time.monotonic() - t, 2)))
            finally:
                for la in launches:
                    la.kill()
    bad = [r for r in results if r[1] != 0 or set(r[2].values()) != {"clean"} or len(r[2]) != 2 or r[3]]
    print(f"\nCtrl-C to the process group of ros2 launch demo.launch.py, {stops} times: {stops - len(bad)} with "
          f"launch and both nodes exiting 0 and no traceback; each stop took "
          f"{min(r[4] for r in results):.2f}-{max(r[4] for r in results):.2f} s")
    assert not bad, [(r, (tmp_path / f"cc{r[0]}.log").read_text()[-2000:]) for r in bad[:2]]


def test_lifecycle_launch_deactivate_stays_inactive_and_activate_works(tools, tmp_path):
    """`observer.launch.py lifecycle:=true` configures and activates the observer once; `ros2
    lifecycle set deactivate` then stays inactive (it says so on /diagnostics), `activate` works."""
    from apo_ros.ros.observer_node import INACTIVE

    env, _ = tools
    with ros_test(tmp_path) as rt:
        e = _env(env, rt)
        diag = Diagnostics(rt, "/lc")
        with daemon(e):
            launch = Launch(e, tmp_path / "lc.log", "observer.launch.py", "namespace:=/lc", "lifecycle:=true")
            try:
                launch.wait_for("active: estimating", timeout=60, spin=rt.spin_for)
                steps = {"start": _out(ros2(e, "lifecycle", "get", "/lc/observer"))}
                steps["deactivate"] = _out(ros2(e, "lifecycle", "set", "/lc/observer", "deactivate"))
                rt.spin_for(1.5)  # autostart used to activate it again within 4 ms
                steps["1.5 s later"] = _out(ros2(e, "lifecycle", "get", "/lc/observer"))
                said_inactive = [m for m, _ in diag.statuses if m == INACTIVE]
                steps["activate"] = _out(ros2(e, "lifecycle", "set", "/lc/observer", "activate"))
                steps["then"] = _out(ros2(e, "lifecycle", "get", "/lc/observer"))
                code = launch.ctrl_c()
            finally:
                launch.kill()
    print("\n" + "\n".join(f"ros2 lifecycle ({k}): {v}" for k, v in steps.items())
          + f"\n/diagnostics while inactive: {len(said_inactive)} x '{INACTIVE}'\nros2 commands (s): {TIMES}")
    assert steps["start"].startswith("active"), steps
    assert steps["deactivate"] == "Transitioning successful" and steps["1.5 s later"].startswith("inactive"), steps
    assert len(said_inactive) >= 2, diag.statuses[-5:]  # at once, and at the period (0.5 s)
    assert steps["activate"] == "Transitioning successful" and steps["then"].startswith("active"), steps
    launch.assert_clean(code, {"observer-1"})


def test_ros2_param_load_dump_set_describe(tools, tmp_path):
    """On the observer of `observer.launch.py`: `ros2 param load` of the shipped gains file and of
    the node's own `param dump` set every value and refuse none (unchanged values are accepted);
    `param set` of a live value works, of a fixed one is refused with the reason; `param
    describe` shows the meaning, unit, range and read-only flag."""
    env, share = tools
    with ros_test(tmp_path) as rt:
        e = _env(env, rt)
        with daemon(e):
            launch = Launch(e, tmp_path / "params.log", "observer.launch.py", "namespace:=/pl")
            try:
                launch.wait_for("observer ready", timeout=60)
                load = ros2(e, "param", "load", "/pl/observer", share / "config" / "circuit_apo.yaml")
                dump = ros2(e, "param", "dump", "/pl/observer")
                (tmp_path / "dump.yaml").write_text(dump.stdout)
                reload = ros2(e, "param", "load", "/pl/observer", tmp_path / "dump.yaml")
                live = ros2(e, "param", "set", "/pl/observer", "detection.warmup", "2.0")
                got = ros2(e, "param", "get", "/pl/observer", "detection.warmup")
                fixed = ros2(e, "param", "set", "/pl/observer", "qos.depth", "10")
                described = ros2(e, "param", "describe", "/pl/observer", "qos.depth", "detection.warmup", "T1.data")
                code = launch.ctrl_c()
            finally:
                launch.kill()
    leaves = len(re.findall(r"Set parameter \S+ successful", load.stdout))
    n_dump = len(re.findall(r"Set parameter \S+ successful", reload.stdout))
    print(f"\nros2 param load circuit_apo.yaml: exit {load.returncode}, {leaves} successful, "
          f"{load.stderr.count('failed')} failed"
          f"\nros2 param dump | ros2 param load: exit {reload.returncode}, {n_dump} successful, "
          f"{reload.stderr.count('failed')} failed"
          f"\nros2 param set detection.warmup 2.0: {_out(live)}; get: {_out(got)}"
          f"\nros2 param set qos.depth 10: {_out(fixed)}"
          f"\nros2 param describe qos.depth detection.warmup T1.data:\n{described.stdout}ros2 commands (s): {TIMES}")
    from rclpy.parameter import parameter_dict_from_yaml_file

    in_file = len(parameter_dict_from_yaml_file(str(share / "config" / "circuit_apo.yaml"), use_wildcard=True))
    assert load.returncode == 0 and load.stderr == "" and leaves == in_file, (in_file, load.stdout + load.stderr)
    assert dump.returncode == 0 and "design:" in dump.stdout and "qos:" in dump.stdout, dump.stderr
    assert reload.returncode == 0 and reload.stderr == "" and n_dump > in_file, reload.stdout + reload.stderr
    assert _out(live) == "Set parameter successful" and _out(got) == "Double value is: 2.0", (live, got)
    assert "cannot change on a running node" in _out(fixed), fixed
    d = described.stdout
    assert d.count("Description:") == 3 and "KEEP_LAST depth" in d and "from the gains file: decoupling matrix T1" in d
    assert "Additional constraints: unit: messages; 1 to 100000; read-only" in d and "Min value: 1" in d, d
    assert "Max value: 100000" in d and d.count("Read only: true") == 2, d
    assert "unit: s; >= 0.0; live: acts from the next sample" in d, d
    launch.assert_clean(code, {"observer-1"})
