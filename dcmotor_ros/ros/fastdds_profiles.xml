<?xml version="1.0" encoding="UTF-8" ?>
<!-- Fast DDS defaults of the dcmotor_ros node processes (dcmotor_ros/ros/qos.py says why).
     Loaded through FASTRTPS_DEFAULT_PROFILES_FILE unless the environment names another file;
     the ROS QoS of each endpoint (reliability, durability, history, depth) still applies. -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="dcmotor_ros_participant" is_default_profile="true">
    <rtps>
      <builtin>
        <discovery_config>
          <!-- LEASE_DURATION_S in qos.py (Fast DDS's default is 20 s): how long the others
               keep a participant that went silent, a killed node's readers included -->
          <leaseDuration>
            <sec>5</sec>
            <nanosec>0</nanosec>
          </leaseDuration>
          <!-- LEASE_ANNOUNCEMENT_S in qos.py (default 3 s) -->
          <leaseAnnouncement>
            <sec>1</sec>
            <nanosec>0</nanosec>
          </leaseAnnouncement>
        </discovery_config>
      </builtin>
    </rtps>
  </participant>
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
