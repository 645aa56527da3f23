"""The paper scenario live: the plant simulator and the observer on one namespace.

    ros2 launch apo_ros demo.launch.py [namespace:=/apo] [model:=<model.yaml>] [scenario:=<scenario.yaml>]
        [params_file:=<gains.yaml>] [rate:=0.0] [duration:=0.0] [noise_std:=-1.0]

The plant waits until the observer listens on u, y and theta (wait_for_subscribers), runs the
scenario (default: the paper's, 40 s at 1 kHz; rate:=500 or 500.0 for another rate, duration:=-1
to run until stopped) and exits; the observer keeps running until Ctrl-C. The gains must be
designed for the model (the package's circuit and circuit_apo.yaml by default).
"""
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue
from launch_ros.substitutions import FindPackageShare

PACKAGE = "apo_ros"


def _double(name: str) -> ParameterValue:
    return ParameterValue(LaunchConfiguration(name), value_type=float)


def generate_launch_description():
    share = FindPackageShare(PACKAGE)
    ns = LaunchConfiguration("namespace")
    return LaunchDescription([
        DeclareLaunchArgument("namespace", default_value="/apo", description="plant namespace"),
        DeclareLaunchArgument("model", default_value=PathJoinSubstitution([share, "config", "circuit.yaml"]),
                              description="plant model file"),
        DeclareLaunchArgument("scenario", default_value="", description="scenario file ('' = the paper scenario)"),
        DeclareLaunchArgument("params_file", default_value=PathJoinSubstitution([share, "config", "circuit_apo.yaml"]),
                              description="gains file for the observer, designed for the model"),
        DeclareLaunchArgument("node_params", default_value=PathJoinSubstitution([share, "config", "observer_node.yaml"]),
                              description="the observer's own parameters"),
        DeclareLaunchArgument("rate", default_value="0.0", description="sample rate [Hz] (0 = the scenario's)"),
        DeclareLaunchArgument("duration", default_value="0.0",
                              description="[s] (0 = the scenario's, < 0 = run until stopped)"),
        DeclareLaunchArgument("noise_std", default_value="-1.0", description="sensor noise std (< 0 = the scenario's)"),
        Node(package=PACKAGE, executable="observer", name="observer", namespace=ns, output="screen",
             parameters=[LaunchConfiguration("params_file"), LaunchConfiguration("node_params")]),
        # the doubles typed here, so that rate:=500 is 500.0 (launch_ros reads a bare 500 as an
        # integer); wait_topics keeps its default (u, y, theta: what the observer subscribes to) -
        # a list ["y"] would reach the plant as [True] (launch_ros writes it as `- y`, which rcl's
        # YAML parser reads as a boolean)
        Node(package=PACKAGE, executable="plant", name="plant", namespace=ns, output="screen",
             parameters=[{"model": LaunchConfiguration("model"), "scenario": LaunchConfiguration("scenario"),
                          "rate": _double("rate"), "duration": _double("duration"),
                          "noise_std": _double("noise_std"), "wait_for_subscribers": 1}]),
    ])
