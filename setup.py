"""ament_python package apo_ros. colcon installs the executables into lib/apo_ros (setup.cfg),
so `ros2 run apo_ros <exe>` finds them; `pip install .` puts the same entry points in the venv."""
import glob
import os

from setuptools import find_packages, setup

PACKAGE = "apo_ros"


def tree(src):
    """data_files entries for every file under ``src``, kept in the same layout under share/."""
    out = {}
    for path in glob.glob(os.path.join(src, "**", "*"), recursive=True):
        if os.path.isfile(path):
            out.setdefault(os.path.join("share", PACKAGE, os.path.dirname(path)), []).append(path)
    return sorted(out.items())


setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test", "test.*", "bench", "bench.*"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + PACKAGE]),
        ("share/" + PACKAGE, ["package.xml"]),
    ] + tree("config") + tree("bags"),
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="apo_ros developers",
    maintainer_email="apo_ros@example.org",
    description="Adaptive Polytopic Observer for actuator-fault estimation (ROS 2 Jazzy)",
    license="Apache-2.0",
    tests_require=["pytest"],
    entry_points={
        "console_scripts": [
            "design = apo_ros.cli.design:entry",
            "simulate = apo_ros.cli.simulate:entry",
            "plant = apo_ros.ros.plant_node:main",
            "observer = apo_ros.ros.observer_node:main",
            "demo = apo_ros.cli.demo:entry",
            "record = apo_ros.ros.recorder:main",
            "play = apo_ros.ros.player:main",
            "offline = apo_ros.cli.bags:offline_entry",
            "report = apo_ros.cli.bags:report_entry",
            "recover = apo_ros.cli.bags:recover_entry",
        ],
    },
)
