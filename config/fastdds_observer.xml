<?xml version="1.0" encoding="UTF-8"?>
<!-- Fast DDS settings of the observer node (apo_ros/ros/observer_node.py loads this file when
     FASTRTPS_DEFAULT_PROFILES_FILE is not set): input messages are held in memory allocated per
     sample and freed when the sample is taken (DYNAMIC), so a burst of large messages leaves no
     grown buffers behind; writers keep rmw_fastrtps's defaults (asynchronous publication,
     preallocated history that may grow). Depth, reliability and durability still come from
     the node's QoS profiles. -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <data_reader profile_name="apo_ros_observer_reader" is_default_profile="true">
    <historyMemoryPolicy>DYNAMIC</historyMemoryPolicy>
  </data_reader>
  <data_writer profile_name="apo_ros_observer_writer" is_default_profile="true">
    <historyMemoryPolicy>PREALLOCATED_WITH_REALLOC</historyMemoryPolicy>
    <qos>
      <publishMode>
        <kind>ASYNCHRONOUS</kind>
      </publishMode>
    </qos>
  </data_writer>
</profiles>
