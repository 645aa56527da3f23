<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>apo_ros</name>
  <version>0.2.0</version>
  <description>
    Adaptive Polytopic Observer (APO) for online actuator-fault estimation in polytopic LPV
    descriptor systems: offline LMI design tool with checks, tuning and verification, plant
    simulator and observer nodes, MCAP record/play, offline runs and reports over bags.
  </description>
  <maintainer email="maintainers@users.noreply.aporos.example">Aporos maintainers</maintainer>
  <license>Apache-2.0</license>

  <!-- ROS 2 -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>lifecycle_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <!-- Python, with rosdep keys from rosdistro's rosdep/python.yaml -->
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- cvxpy from pip; it brings the Clarabel and SCS solvers with it -->
  <exec_depend>python3-cvxpy-pip</exec_depend>
  <!-- the mcap package (no key of its own): the mcap-ros2-support key installs it from pip, and
       with it zstandard and lz4 (no keys either), which io/chunks.py uses for chunks -->
  <exec_depend>mcap-ros2-support</exec_depend>
  <!-- progress bars of the long bag commands -->
  <exec_depend>python3-tqdm</exec_depend>
  <!-- foxglove-sdk (apo_ros view: the Foxglove WebSocket server, playback control, layouts) has no
       rosdep key: it comes from pip (requirements.txt) -->
  <!-- ray (apo_ros batch and montecarlo: the task engine) and pyarrow (their Parquet and CSV
       tables) have no rosdep keys: they come from pip (requirements.txt) -->

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>
  <test_depend>python3-rosbags-pip</test_depend>
  <test_depend>python3-ruff-pip</test_depend>
  <test_depend>python3-catkin-pkg</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
