# A series-elastic arm joint (examples/models/motor_flex.yaml: a DC motor, a flexible shaft, the
# link) on a ros2_control robot: where each signal of the model comes from on the robot's own
# topics. docs/nodes.md "Your robot's topics" walks through it.
#
#   apo_ros design examples/models/motor_flex.yaml -o elbow_apo.yaml --rate 1000
#   apo_ros observer --ros-args --params-file elbow_apo.yaml -r __ns:=/elbow \
#       -p sources_file:=config/examples/arm_sources.yaml
format: apo_ros/sources/1
signals:
  # inputs: the voltage command of a forward_command_controller (std_msgs/Float64MultiArray, no
  # header: timed by its receive time), one entry per joint of the controller, elbow second
  V:   {topic: /elbow_voltage_controller/commands, type: std_msgs/msg/Float64MultiArray, field: "data[1]"}
  # the load torque the wrist's force-torque sensor sees about the joint axis
  T_l: {topic: /wrist_ft_sensor/wrench, type: geometry_msgs/msg/WrenchStamped, field: wrench.torque.z}
  # outputs: joint_state_broadcaster's /joint_states, the motor and the link as two joints
  # (any order of name[]); effort is the motor torque Kt*i, so i = effort / Kt (Kt = 0.05 N m/A)
  i_meas:   {topic: /joint_states, type: sensor_msgs/msg/JointState, field: "effort[elbow_motor]", scale: 20.0}
  w_m_meas: {topic: /joint_states, type: sensor_msgs/msg/JointState, field: "velocity[elbow_motor]"}
  w_l_meas: {topic: /joint_states, type: sensor_msgs/msg/JointState, field: "velocity[elbow]"}
  # the spring's deflection and torque from the series-elastic actuator's own driver, stamped
  phi_meas: {topic: /elbow/sea_state, type: sensor_msgs/msg/JointState, field: "position[deflection]"}
  tau_meas: {topic: /elbow/sea_state, type: sensor_msgs/msg/JointState, field: "effort[deflection]"}
  # the scheduling parameter: the shaft stiffness, from the winding temperature at 10 Hz
  # (k = 60 - 0.4 (T - 25) N m/rad between 25 and 75 degC: scale -0.4, offset 70)
  k_shaft:  {topic: /elbow/motor_temperature, type: sensor_msgs/msg/Temperature, field: temperature,
             scale: -0.4, offset: 70.0}
timing:
  tolerance: 0.0002            # s: /joint_states and /elbow/sea_state stamps this close are one sample
  hold: {inputs: 0.01, parameters: 0.5}   # s: a command older than 10 ms, a temperature older than 0.5 s skips
