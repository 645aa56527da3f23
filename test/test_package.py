"""The package around the code: it installs (wheel into a fresh venv), its ROS metadata
resolves and matches what the code imports, the tables users read are generated, and the
linter is clean."""
import ast
import os
import re
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from conftest import ROOT

PY = sys.executable
VENV = Path(sys.executable).parent.parent

# import name -> (rosdep key, pip requirement); None: part of the standard library or of the package
IMPORTS = {
    "rclpy": ("rclpy", "ros-jazzy-rclpy"), "std_msgs": ("std_msgs", "ros-jazzy-std-msgs"),
    "sensor_msgs": ("sensor_msgs", "ros-jazzy-sensor-msgs"), "diagnostic_msgs": ("diagnostic_msgs", "ros-jazzy-diagnostic-msgs"),
    "rosgraph_msgs": ("rosgraph_msgs", "ros-jazzy-rosgraph-msgs"), "builtin_interfaces": ("builtin_interfaces", "ros-jazzy-rclpy"),
    "rcl_interfaces": ("rcl_interfaces", "ros-jazzy-rcl-interfaces"),
    "ament_index_python": ("ament_index_python", "ros-jazzy-rclpy"),
    "launch": ("launch", None), "launch_ros": ("launch_ros", None),  # not on PyPI: the colcon path only
    "lifecycle_msgs": ("lifecycle_msgs", "ros-jazzy-lifecycle-msgs"), "std_srvs": ("std_srvs", "ros-jazzy-std-srvs"),
    "numpy": ("python3-numpy", "numpy"), "scipy": ("python3-scipy", "scipy"), "yaml": ("python3-yaml", "PyYAML"),
    "matplotlib": ("python3-matplotlib", "matplotlib"), "cvxpy": ("python3-cvxpy-pip", "cvxpy"),
    "mcap": ("mcap-ros2-support", "mcap"), "zstandard": ("mcap-ros2-support", "zstandard"),
    "lz4": ("mcap-ros2-support", "lz4"), "tqdm": ("python3-tqdm", "tqdm"),
    "foxglove": (None, "foxglove-sdk"),  # no rosdep key: from pip only (a comment in package.xml says so)
    "ray": (None, "ray"), "pyarrow": (None, "pyarrow"),  # no rosdep keys either: from pip only
}
TEST_IMPORTS = {"pytest": ("python3-pytest", "pytest"), "hypothesis": ("python3-hypothesis", "hypothesis"),
                "rosbags": ("python3-rosbags-pip", "rosbags"), "catkin_pkg": ("python3-catkin-pkg", "catkin-pkg")}
TOOLS = {"ruff": ("python3-ruff-pip", "ruff")}  # run by the suite, not imported
# read, not imported: the bag writer builds JointState's schema from std_msgs/msg/Header.msg; geometry_msgs and
# nav_msgs are the common types a sources file names, imported by name (ros/messages.py message_class)
NOT_IMPORTED = {"std_msgs", "geometry_msgs", "nav_msgs"}


def _imports(paths) -> set[str]:
    out = set()
    for path in paths:
        for node in ast.walk(ast.parse(Path(path).read_text())):
            if isinstance(node, ast.Import):
                out |= {a.name.split(".")[0] for a in node.names}
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                out.add(node.module.split(".")[0])
    return out


def _third_party(names: set[str]) -> set[str]:
    local = {"apo_ros", "bench"} | {p.stem for p in (ROOT / "test").glob("*.py")} | {p.stem for p in (ROOT / "bench").glob("*.py")} \
        | {p.stem for p in (ROOT / "tools").glob("*.py")}
    return {n for n in names if n not in sys.stdlib_module_names and n not in local and n != "__future__"}


def _package_xml():
    root = ET.parse(ROOT / "package.xml").getroot()
    deps = {tag: {e.text.strip() for e in root.findall(tag)} for tag in ("exec_depend", "test_depend", "depend",
                                                                          "build_depend")}
    return root, deps


def test_package_xml_dependencies_match_the_imports_and_the_pip_requirements():
    root, deps = _package_xml()
    code = _third_party(_imports(list((ROOT / "apo_ros").rglob("*.py")) + list((ROOT / "launch").glob("*.py"))))
    tests = _third_party(_imports((ROOT / "test").glob("*.py"))) - code
    unknown = (code | tests) - set(IMPORTS) - set(TEST_IMPORTS)
    assert not unknown, f"imports without a rosdep key in this table: {unknown}"
    need_exec = {IMPORTS[n][0] for n in code if IMPORTS[n][0]} | NOT_IMPORTED
    pip_only = {IMPORTS[n][1] for n in code if not IMPORTS[n][0]}
    xml_text = (ROOT / "package.xml").read_text()
    assert all(f"{p} " in xml_text and "from pip" in xml_text for p in pip_only), \
        f"{pip_only}: no rosdep key, so package.xml must say in a comment that they come from pip"
    need_test = {TEST_IMPORTS[n][0] for n in tests if n in TEST_IMPORTS} | {k for k, _ in TOOLS.values()}
    assert need_exec - deps["exec_depend"] == set(), "imported but not an exec_depend"
    assert deps["exec_depend"] - need_exec == set(), "exec_depend that nothing imports"
    assert need_test - deps["test_depend"] == set(), "used by the tests but not a test_depend"
    # every key is one rosdistro knows (looked up in rosdep/python.yaml and jazzy/distribution.yaml)
    ros_packages = {k for k, _ in IMPORTS.values() if k and not k.startswith("python3-") and k != "mcap-ros2-support"} \
        | NOT_IMPORTED
    assert deps["exec_depend"] - ros_packages <= {"python3-numpy", "python3-scipy", "python3-yaml", "python3-matplotlib",
                                                  "python3-cvxpy-pip", "mcap-ros2-support", "python3-tqdm"}
    assert "python3-cvxpy" not in deps["exec_depend"]  # not a rosdep key
    # the pip path installs all of it
    req = {re.split(r"[=<>\[ ]", line.strip())[0].lower()
           for line in (ROOT / "requirements.txt").read_text().splitlines() if line.strip() and not line.startswith("#")}
    for name, (_, pip_name) in {**IMPORTS, **TEST_IMPORTS, **TOOLS}.items():
        if pip_name and (name in code | tests or name in TOOLS):
            assert pip_name.lower() in req, f"{name}: {pip_name} missing from requirements.txt"
    for name in NOT_IMPORTED:
        assert f"ros-jazzy-{name.replace('_', '-')}" in req, f"{name}: missing from requirements.txt"


def test_versions_maintainer_license_and_changelog_agree():
    root, _ = _package_xml()
    import apo_ros

    version = root.find("version").text.strip()
    assert version == apo_ros.__version__
    p = subprocess.run([PY, "setup.py", "--version", "--maintainer", "--maintainer-email"], cwd=ROOT,
                       capture_output=True, text=True, timeout=60)
    assert p.returncode == 0, p.stderr
    v, name, email = p.stdout.split("\n")[-4:-1]
    m = root.find("maintainer")
    assert (v, name, email) == (version, m.text.strip(), m.get("email"))
    assert "example.org" not in email and "developers" not in name
    lic = (ROOT / "LICENSE").read_text()
    assert root.find("license").text.strip() == "Apache-2.0"
    assert "Apache License" in lic and "Version 2.0, January 2004" in lic and "END OF TERMS AND CONDITIONS" in lic
    from catkin_pkg.changelog import get_changelog_from_path

    log = get_changelog_from_path(str(ROOT / "CHANGELOG.rst"), "apo_ros")
    assert version in [str(v) for v, _, _ in log.foreach_version()]


def test_one_table_of_commands():
    """`apo_ros --help`, the installed executables and setup.py come from cli/commands.py."""
    from apo_ros.cli.commands import COMMANDS

    p = subprocess.run([PY, "setup.py", "--entry-points"], cwd=ROOT, capture_output=True, text=True, timeout=60)
    p = subprocess.run([PY, "-c", "import runpy, setuptools, sys\n"
                        "captured = {}\nsetuptools.setup = lambda **kw: captured.update(kw)\n"
                        "sys.argv = ['setup.py']\nrunpy.run_path('setup.py')\n"
                        "print('\\n'.join(captured['entry_points']['console_scripts']))"],
                       cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert p.returncode == 0, p.stderr
    scripts = dict(line.split(" = ") for line in p.stdout.split("\n") if line)
    assert scripts.pop("apo_ros") == "apo_ros.__main__:main"
    assert scripts == {name: f"{m}:{f}" for name, (m, f, _) in COMMANDS.items()}
    for name, (module, function, _) in COMMANDS.items():
        __import__(module, fromlist=[function])
        assert callable(getattr(sys.modules[module], function)), name


def test_observer_node_params_file_is_generated_from_the_table():
    from apo_ros.ros.params import OBSERVER_PARAMS, observer_node_yaml

    text = (ROOT / "config" / "observer_node.yaml").read_text()
    assert text == observer_node_yaml(), "regenerate: python -m apo_ros.ros.params --write"
    import yaml

    params = yaml.safe_load(text)["/**"]["ros__parameters"]

    def get(name):
        d = params
        for part in name.split("."):
            d = d[part]
        return d
    for p in OBSERVER_PARAMS:
        assert get(p.name) == p.default and type(get(p.name)) is p.type, p.name


def test_ruff_is_clean():
    p = subprocess.run([str(VENV / "bin" / "ruff"), "check", "."], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stdout + p.stderr


@pytest.fixture(scope="module")
def fresh_install(tmp_path_factory):
    """A wheel of apo_ros installed into a new venv with its dependencies (pinned by
    constraints.txt), nothing else: no ROS, no source tree on the path."""
    tmp = tmp_path_factory.mktemp("wheel")
    p = subprocess.run([PY, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w", str(tmp / "dist"),
                        str(ROOT)], capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    wheel = next((tmp / "dist").glob("apo_ros-*.whl"))
    venv = tmp / "venv"
    subprocess.run([sys.base_prefix + "/bin/python3", "-m", "venv", str(venv)], check=True, timeout=120)
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    wheelhouse = VENV / "wheelhouse"  # tools/setup.sh downloads apo_ros's dependencies there
    p = subprocess.run([str(venv / "bin" / "pip"), "install", "-q", "--disable-pip-version-check", "--no-index",
                        "--find-links", str(wheelhouse), str(wheel), "-c", str(ROOT / "constraints.txt")],
                       capture_output=True, text=True, timeout=900, env=env)
    assert p.returncode == 0, p.stderr[-3000:]
    run_dir = tmp / "elsewhere"
    run_dir.mkdir()
    return venv, run_dir, env


def test_wheel_installs_and_runs_from_any_folder(fresh_install):
    venv, run_dir, env = fresh_install
    exe = venv / "bin" / "apo_ros"
    p = subprocess.run([str(exe), "--help"], cwd=run_dir, capture_output=True, text=True, timeout=60, env=env)
    assert p.returncode == 0 and "design" in p.stdout
    model = venv / "share" / "apo_ros" / "config" / "circuit.yaml"
    p = subprocess.run([str(exe), "design", str(model), "-o", "g.yaml"], cwd=run_dir, capture_output=True, text=True,
                       timeout=300, env=env)
    assert p.returncode == 0, p.stderr
    assert (run_dir / "g.yaml").is_file()
    p = subprocess.run([str(exe), "simulate", "--no-plots", "--duration", "12"], cwd=run_dir, capture_output=True,
                       text=True, timeout=300, env=env)
    assert p.returncode == 0, p.stderr
    assert "f_hat RMSE" in p.stdout
    p = subprocess.run([str(venv / "bin" / "python"), "-c", "import apo_ros; print(apo_ros.__file__)"], cwd=run_dir,
                       capture_output=True, text=True, timeout=60, env=env)
    assert str(venv) in p.stdout and str(ROOT) not in p.stdout


def test_every_floor_imports_only_the_floors_below_it():
    """errors, files, process < core < io < sim < jobs < view < ros < cli (docs/layout.md): no
    module imports one of a higher floor, at the top or inside a function."""
    import re

    order = {"errors": 0, "files": 0, "process": 0, "core": 1, "io": 2, "sim": 3, "jobs": 4, "view": 5, "ros": 6,
             "cli": 7}
    root = Path(__file__).resolve().parents[1] / "apo_ros"
    up = []
    for path in root.rglob("*.py"):
        rel = path.relative_to(root).parts
        me = rel[0] if len(rel) > 1 else rel[0][:-3]
        if me not in order:
            continue
        depth = len(rel) - 1
        for i, line in enumerate(path.read_text().splitlines(), 1):
            m = re.match(r"\s*from (\.+)(\w+)", line)
            if m and len(m.group(1)) == depth + 1 and m.group(2) in order and order[m.group(2)] > order[me]:
                up.append(f"apo_ros/{'/'.join(rel)}:{i}: {line.strip()}")
    assert not up, up
