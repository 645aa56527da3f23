<?xml version="1.0" encoding="UTF-8"?>
<!-- Fast DDS settings of the observer node (apo_ros/ros/observer_node.py loads this file when
     FASTRTPS_DEFAULT_PROFILES_FILE is not set): input messages are held in memory allocated per
     sample and freed when the sample is taken (DYNAMIC), so a burst of large messages leaves no
     grown buffers behind; data sharing off, as rmw_fastrtps sets it. Only readers: the writers get
     Fast DDS's own defaults (with RMW_FASTRTPS_USE_QOS_FROM_XML=1 rmw leaves them alone too).
     Depth, reliability and durability still come from the node's QoS profiles
     (RMW_FASTRTPS_USE_QOS_FROM_XML=1 only keeps rmw from overriding the memory policy). -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <data_reader profile_name="apo_ros_observer_reader" is_default_profile="true">
    <historyMemoryPolicy>DYNAMIC</historyMemoryPolicy>
    <qos>
      <data_sharing>
        <kind>OFF</kind>
      </data_sharing>
    </qos>
  </data_reader>
</profiles>
