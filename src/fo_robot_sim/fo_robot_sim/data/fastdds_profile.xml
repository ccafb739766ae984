<?xml version="1.0" encoding="UTF-8" ?>
<!-- fo-ros's Fast DDS profile (fo_robot_sim.dds): reliable writers send a heartbeat every
     100 ms instead of Fast DDS's 3 s, so that a message lost on the way to a slower reader (a
     recorder behind a lockstep graph) is resent within ~0.1 s, not at the next 3 s heartbeat.
     Every other setting is Fast DDS's default; ROS QoS (history, reliability, durability...)
     still comes from each publisher. Used unless FASTRTPS_DEFAULT_PROFILES_FILE or
     FASTDDS_DEFAULT_PROFILES_FILE is already set, or FO_FASTDDS_PROFILE=0. -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <data_writer profile_name="fo_ros_reliable_writer" is_default_profile="true">
    <times>
      <heartbeatPeriod>
        <sec>0</sec>
        <nanosec>100000000</nanosec>
      </heartbeatPeriod>
    </times>
  </data_writer>
</profiles>
