"""ros2-run correctness: colcon build into a temporary workspace, find the package the way
`ros2 run` does (ament_index get_package_prefix), and run the installed executables."""
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from conftest import ROOT
from rosharness import require_network_rule

VENV = Path(sys.executable).parent.parent
from apo_ros.cli.commands import COMMANDS  # noqa: E402

EXECUTABLES = tuple(COMMANDS)


@pytest.fixture(scope="module")
def workspace(tmp_path_factory):
    ws = tmp_path_factory.mktemp("ws")
    (ws / "src").mkdir()
    (ws / "src" / "apo_ros").symlink_to(ROOT, target_is_directory=True)
    env = dict(os.environ, PATH=f"{VENV / 'bin'}{os.pathsep}{os.environ['PATH']}")
    p = subprocess.run([str(VENV / "bin" / "colcon"), "build", "--base-paths", "src"], cwd=ws, env=env,
                       capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stdout + p.stderr
    return ws


def _installed_env(ws: Path) -> dict:
    """What `source install/setup.bash` gives, plus the venv (where the ros-jazzy wheels are)."""
    prefix = ws / "install" / "apo_ros"
    site = next(prefix.glob("lib/python3*/site-packages"))
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "_ROS_WHEELS_BOOTSTRAP_COMPLETE")}
    env["AMENT_PREFIX_PATH"] = f"{prefix}{os.pathsep}{VENV}"
    env["PYTHONPATH"] = str(site)
    env["ROS_LOG_DIR"] = str(ws / "roslog")
    return env


def test_layout(workspace):
    prefix = workspace / "install" / "apo_ros"
    for exe in EXECUTABLES:
        path = prefix / "lib" / "apo_ros" / exe
        assert path.is_file() and os.access(path, os.X_OK), exe
        assert path.read_text().startswith(f"#!{VENV}")
    assert (prefix / "share" / "apo_ros" / "package.xml").is_file()
    assert (prefix / "share" / "ament_index" / "resource_index" / "packages" / "apo_ros").is_file()
    assert (prefix / "share" / "apo_ros" / "config" / "circuit_apo.yaml").is_file()
    assert (prefix / "share" / "apo_ros" / "config" / "observer_node.yaml").is_file()
    for xml in ("fastdds_observer.xml", "fastdds_plant.xml"):  # the nodes' Fast DDS profiles (config_file)
        assert (prefix / "share" / "apo_ros" / "config" / xml).is_file(), xml


def test_launch_files_are_installed_and_name_only_what_the_install_has(workspace):
    """Without the real tools (test_ros2_tools.py runs the launch files with them), what can be
    checked: each is installed, compiles, and every executable and share file it names exists
    in the install."""
    import ast
    import py_compile

    prefix = workspace / "install" / "apo_ros"
    installed = sorted((prefix / "share" / "apo_ros" / "launch").glob("*.launch.py"))
    assert [p.name for p in installed] == ["demo.launch.py", "observer.launch.py"]
    for path in installed:
        py_compile.compile(str(path), doraise=True)
        tree = ast.parse(path.read_text())
        consts = {n.targets[0].id: n.value.value for n in tree.body
                  if isinstance(n, ast.Assign) and isinstance(n.value, ast.Constant) and isinstance(n.targets[0], ast.Name)}
        exes, files = set(), set()
        for node in ast.walk(tree):
            if isinstance(node, ast.keyword) and node.arg == "executable":
                exes.add(node.value.value if isinstance(node.value, ast.Constant) else consts[node.value.id])
            if isinstance(node, ast.keyword) and node.arg == "package":
                pkg = node.value.value if isinstance(node.value, ast.Constant) else consts[node.value.id]
                assert pkg == "apo_ros", path.name
            if (isinstance(node, ast.Call) and getattr(node.func, "id", "") == "PathJoinSubstitution"
                    and isinstance(node.args[0], ast.List)):
                parts = [e.value for e in node.args[0].elts[1:] if isinstance(e, ast.Constant)]
                files.add("/".join(parts))
        assert exes, path.name
        for exe in exes:
            assert (prefix / "lib" / "apo_ros" / exe).is_file(), (path.name, exe)
        for f in files:
            assert (prefix / "share" / "apo_ros" / f).is_file(), (path.name, f)


def test_found_like_ros2_run_and_imports_the_installed_copy(workspace):
    env = _installed_env(workspace)
    code = ("from ament_index_python.packages import get_package_prefix, get_package_share_directory;"
            "import apo_ros, apo_ros.io.paths;"
            "print(get_package_prefix('apo_ros')); print(apo_ros.__file__); print(apo_ros.io.paths.config_file('circuit.yaml'))")
    p = subprocess.run([sys.executable, "-c", code], env=env, cwd=workspace, capture_output=True, text=True, timeout=60)
    assert p.returncode == 0, p.stderr
    prefix, module, config = p.stdout.split()
    assert Path(prefix) == workspace / "install" / "apo_ros"
    assert str(workspace / "install") in module and str(workspace / "install") in config


def test_installed_observer_runs(workspace):
    require_network_rule()
    env = _installed_env(workspace)
    env["ROS_DOMAIN_ID"] = "77"
    prefix = workspace / "install" / "apo_ros"
    exe = prefix / "lib" / "apo_ros" / "observer"
    gains = prefix / "share" / "apo_ros" / "config" / "circuit_apo.yaml"
    log = workspace / "observer.log"
    with open(log, "w") as fh:
        proc = subprocess.Popen([str(exe), "--ros-args", "--params-file", str(gains)], env=env, cwd=workspace,
                                stdout=fh, stderr=subprocess.STDOUT)
    try:
        end = time.monotonic() + 60
        while "observer ready" not in log.read_text():
            assert proc.poll() is None, log.read_text()
            assert time.monotonic() < end, log.read_text()
            time.sleep(0.1)
        proc.send_signal(2)
        assert proc.wait(20) == 0, log.read_text()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    # and the installed design tool runs from the installed share directory
    p = subprocess.run([str(prefix / "lib" / "apo_ros" / "design"), str(prefix / "share" / "apo_ros" / "config" / "circuit.yaml")],
                       env=env, cwd=workspace, capture_output=True, text=True, timeout=300)
    assert p.returncode == 0 and "verification" in p.stdout, p.stderr
