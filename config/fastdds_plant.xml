<?xml version="1.0" encoding="UTF-8"?>
<!-- Fast DDS settings of the plant node (apo_ros/ros/plant_node.py loads this file when
     FASTRTPS_DEFAULT_PROFILES_FILE is not set): its writers send a heartbeat every 100 ms
     instead of Fast DDS's 3 s. A reliable reader asks for a sample the transport dropped (a
     full shared-memory queue while a burst of large messages keeps the machine busy) only
     after a heartbeat: at 3 s the repair comes seconds late, or never once the sample has left
     the writer's history (qos.depth), and the observer's pairing window gives up on it. The
     resource limits let that history be qos.depth deep (at most 100000): with Fast DDS's
     defaults a writer keeps at most 5000 samples whatever the depth. Every other setting is
     rmw_fastrtps's (this file names no QoS rmw sets). -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <data_writer profile_name="apo_ros_plant_writer" is_default_profile="true">
    <topic>
      <resourceLimitsQos>
        <max_samples>100000</max_samples>
        <max_instances>1</max_instances>
        <max_samples_per_instance>100000</max_samples_per_instance>
        <allocated_samples>100</allocated_samples>
      </resourceLimitsQos>
    </topic>
    <times>
      <heartbeatPeriod>
        <sec>0</sec>
        <nanosec>100000000</nanosec>
      </heartbeatPeriod>
    </times>
  </data_writer>
</profiles>
