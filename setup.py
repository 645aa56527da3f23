"""ament_python package apo_ros, and a plain Python package.

* colcon (a ROS 2 install): the executables go into lib/apo_ros (setup.cfg), so that
  `ros2 run apo_ros <exe>` finds them; package.xml, config/, launch/ and the reference bag go to
  share/apo_ros; dependencies come from rosdep (package.xml).
* pip (`pip install .` or `pip install -e .`): `import apo_ros` from anywhere and the `apo_ros`
  command (every subcommand) on the environment's PATH; with `pip install .` the data files go
  under <prefix>/share/apo_ros as well. The ROS 2 wheels are the `ros` extra (ros-jazzy-*).
"""
import glob
import os
import re

from setuptools import find_packages, setup

PACKAGE = "apo_ros"
HERE = os.path.dirname(os.path.abspath(__file__))
VERSION = re.search(r'^__version__ = "([^"]+)"', open(os.path.join(HERE, PACKAGE, "__init__.py")).read(), re.M).group(1)


def tree(src):
    """data_files entries for every file under ``src``, kept in the same layout under share/."""
    out = {}
    for path in glob.glob(os.path.join(src, "**", "*"), recursive=True):
        if os.path.isfile(path) and "__pycache__" not in path:
            out.setdefault(os.path.join("share", PACKAGE, os.path.dirname(path)), []).append(path)
    return sorted(out.items())


_TABLE: dict = {}
exec(open(os.path.join(HERE, PACKAGE, "cli", "commands.py")).read(), _TABLE)  # plain data, no import of apo_ros
COMMANDS = {name: f"{module}:{function}" for name, (module, function, _) in _TABLE["COMMANDS"].items()}

setup(
    name=PACKAGE,
    version=VERSION,
    packages=find_packages(exclude=["test", "test.*", "bench", "bench.*", "examples"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + PACKAGE]),
        ("share/" + PACKAGE, ["package.xml"]),
    ] + tree("config") + tree("launch") + tree("bags"),
    python_requires=">=3.11",
    install_requires=[
        "setuptools",
        "numpy>=2.0", "scipy>=1.13", "cvxpy>=1.5", "clarabel>=0.9", "mcap>=1.2", "zstandard>=0.22", "lz4>=4.0", "tqdm>=4.60", "PyYAML>=6.0",
        "matplotlib>=3.8", "foxglove-sdk>=0.30",
        "ray>=2.40", "pyarrow>=15",
    ],
    extras_require={
        "ros": ["ros-jazzy-rclpy[fastrtps]", "ros-jazzy-std-msgs", "ros-jazzy-sensor-msgs", "ros-jazzy-geometry-msgs",
                "ros-jazzy-nav-msgs",
                "ros-jazzy-diagnostic-msgs", "ros-jazzy-rosgraph-msgs", "ros-jazzy-rcl-interfaces",
                "ros-jazzy-lifecycle-msgs", "ros-jazzy-std-srvs"],
        "test": ["pytest", "hypothesis", "rosbags", "ruff"],
    },
    zip_safe=False,
    maintainer="Aporos maintainers",  # as in package.xml (a test keeps them equal)
    maintainer_email="maintainers@users.noreply.aporos.example",
    description="Adaptive Polytopic Observer for actuator-fault estimation in LPV descriptor systems (ROS 2 Jazzy)",
    license="Apache-2.0",
    entry_points={"console_scripts": [f"{exe} = {target}" for exe, target in COMMANDS.items()]
                  + ["apo_ros = apo_ros.__main__:main"]},
)
