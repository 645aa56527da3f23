"""The apo_ros observer on a plant namespace.

    ros2 launch apo_ros observer.launch.py [namespace:=/apo] [params_file:=<gains.yaml>]
        [node_params:=<observer_node.yaml>] [lifecycle:=false] [autostart:=true]

params_file is a gains file written by `design` (default: the package's circuit_apo.yaml);
node_params the node's own parameters (default: the package's documented observer_node.yaml).
With lifecycle:=true the observer is a managed node: it starts unconfigured, and with
autostart:=true this launch file configures and then activates it.
"""
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, EmitEvent, RegisterEventHandler
from launch.conditions import IfCondition, UnlessCondition
from launch.events import matches_action
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution, PythonExpression
from launch_ros.actions import LifecycleNode, Node
from launch_ros.event_handlers import OnStateTransition
from launch_ros.events.lifecycle import ChangeState
from launch_ros.substitutions import FindPackageShare
from lifecycle_msgs.msg import Transition

PACKAGE = "apo_ros"
EXECUTABLE = "observer"


def generate_launch_description():
    share = FindPackageShare(PACKAGE)
    namespace = LaunchConfiguration("namespace")
    params_file = LaunchConfiguration("params_file")
    node_params = LaunchConfiguration("node_params")
    lifecycle = LaunchConfiguration("lifecycle")
    autostart = LaunchConfiguration("autostart")
    plain = Node(package=PACKAGE, executable=EXECUTABLE, name="observer", namespace=namespace,
                 parameters=[params_file, node_params], output="screen", condition=UnlessCondition(lifecycle))
    managed = LifecycleNode(package=PACKAGE, executable=EXECUTABLE, name="observer", namespace=namespace,
                            parameters=[params_file, node_params, {"lifecycle": True}], output="screen",
                            condition=IfCondition(lifecycle))
    # the launch_ros lifecycle pattern: ask for configure at start, activate once that configure
    # has made it inactive - once: a later deactivate (also inactive) must stay inactive
    both = IfCondition(PythonExpression(["'", lifecycle, "' == 'true' and '", autostart, "' == 'true'"]))
    activate = RegisterEventHandler(OnStateTransition(
        target_lifecycle_node=managed, start_state="configuring", goal_state="inactive", handle_once=True,
        entities=[EmitEvent(event=ChangeState(lifecycle_node_matcher=matches_action(managed),
                                              transition_id=Transition.TRANSITION_ACTIVATE))]), condition=both)
    configure = EmitEvent(event=ChangeState(lifecycle_node_matcher=matches_action(managed),
                                            transition_id=Transition.TRANSITION_CONFIGURE), condition=both)
    return LaunchDescription([
        DeclareLaunchArgument("namespace", default_value="/apo", description="plant namespace (u, y, theta in it)"),
        DeclareLaunchArgument("params_file", default_value=PathJoinSubstitution([share, "config", "circuit_apo.yaml"]),
                              description="gains file written by `design`"),
        DeclareLaunchArgument("node_params", default_value=PathJoinSubstitution([share, "config", "observer_node.yaml"]),
                              description="the node's own parameters (documented in the file)"),
        DeclareLaunchArgument("lifecycle", default_value="false", choices=["true", "false"],
                              description="run the observer as a managed (lifecycle) node"),
        DeclareLaunchArgument("autostart", default_value="true", choices=["true", "false"],
                              description="with lifecycle: configure and activate it at once"),
        activate,
        plain,
        managed,
        configure,
    ])
