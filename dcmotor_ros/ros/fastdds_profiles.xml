<?xml version="1.0" encoding="UTF-8" ?>
<!-- Fast DDS defaults of the dcmotor_ros node processes (dcmotor_ros/ros/qos.py says why).
     Loaded through FASTRTPS_DEFAULT_PROFILES_FILE unless the environment names another file;
     the ROS QoS of each endpoint (reliability, durability, history, depth) still applies. -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <data_writer profile_name="dcmotor_ros_writer" is_default_profile="true">
    <times>
      <!-- HEARTBEAT_PERIOD_MS in qos.py (Fast DDS's default is 3 s) -->
      <heartbeatPeriod>
        <sec>0</sec>
        <nanosec>50000000</nanosec>
      </heartbeatPeriod>
    </times>
  </data_writer>
</profiles>
