# Where the paper circuit's signals come from on a rig (tools/make_rig_bag.py writes such a bag):
# the drivers' own topics and types, each at its own rate, some without a header.
#   offline BAG --sources config/examples/circuit_rig_sources.yaml --gains config/circuit_apo.yaml -o OUT
#   observer --ros-args --params-file config/circuit_apo.yaml -p sources_file:=config/examples/circuit_rig_sources.yaml
format: apo_ros/sources/1
signals:
  e1: {topic: /rig/cmd, type: std_msgs/msg/Float64MultiArray, field: "data[1]"}    # no header: log / receive time
  e2: {topic: /rig/cmd, type: std_msgs/msg/Float64MultiArray, field: "data[0]"}
  y1: {topic: /joint_states, type: sensor_msgs/msg/JointState, field: "position[branch_a]"}
  y2: {topic: /joint_states, type: sensor_msgs/msg/JointState, field: "position[branch_b]"}
  y3: {topic: /rig/probe, type: geometry_msgs/msg/PointStamped, field: point.x}
  theta1: {topic: /rig/temp, type: sensor_msgs/msg/Temperature, field: temperature, scale: 0.05, offset: -1.25}
  theta2: {topic: /rig/odom, type: nav_msgs/msg/Odometry, field: twist.twist.linear.x}
timing:
  tolerance: 0.0002            # s: output stamps this close belong to one sample
  hold: {inputs: 0.01, parameters: 0.1}   # s: the largest age of a held input / theta value
