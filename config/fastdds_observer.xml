<?xml version="1.0" encoding="UTF-8"?>
<!-- Fast DDS settings of the observer node (apo_ros/ros/observer_node.py loads this file when
     FASTRTPS_DEFAULT_PROFILES_FILE is not set): input messages are held in memory allocated per
     sample and freed when the sample is taken (DYNAMIC), so a burst of large messages leaves no
     grown buffers behind; data sharing off, as rmw_fastrtps sets it. The writers (x_hat, residual,
     f_hat, fault_state, /diagnostics) keep Fast DDS's own defaults (with
     RMW_FASTRTPS_USE_QOS_FROM_XML=1 rmw leaves them alone too) but for a heartbeat every 100 ms
     instead of 3 s, so that an estimate the transport dropped while the observer caught up
     after a burst is asked for again at once (as the plant's writers: fastdds_plant.xml).
     Depth, reliability and durability still come from the node's QoS profiles
     (RMW_FASTRTPS_USE_QOS_FROM_XML=1 only keeps rmw from overriding the memory policy). The
     resource limits let that depth be what it says (qos.depth, at most 100000): with Fast DDS's
     defaults every reader and writer keeps at most 5000 samples whatever the depth (measured: a
     reader that took nothing while 12000 were sent got 5000 of them; 12000 with these limits).
     They count samples, not bytes: a reader may hold up to qos.depth samples of whatever size
     arrives (docs/nodes.md, oversized messages; bench/burst_memory.py). -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <data_reader profile_name="apo_ros_observer_reader" is_default_profile="true">
    <topic>
      <resourceLimitsQos>
        <max_samples>100000</max_samples>
        <max_instances>1</max_instances>
        <max_samples_per_instance>100000</max_samples_per_instance>
        <allocated_samples>100</allocated_samples>
      </resourceLimitsQos>
    </topic>
    <historyMemoryPolicy>DYNAMIC</historyMemoryPolicy>
    <qos>
      <data_sharing>
        <kind>OFF</kind>
      </data_sharing>
    </qos>
  </data_reader>
  <data_writer profile_name="apo_ros_observer_writer" is_default_profile="true">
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
