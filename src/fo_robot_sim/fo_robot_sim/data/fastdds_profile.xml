<?xml version="1.0" encoding="UTF-8" ?>
<!-- fo-ros's Fast DDS profile (fo_robot_sim.dds): reliable writers send a heartbeat every
     100 ms instead of Fast DDS's 3 s, so that a message lost on the way to a slower reader (a
     recorder behind a lockstep graph) is resent within ~0.1 s, not at the next 3 s heartbeat;
     and readers have no resource limit of their own, so that a subscription keeps as many
     samples as its ROS history depth asks for (Fast DDS's default max_samples, 5000, capped the
     recorder's depth of 20000: what came past 5000 was rejected, and lost unless the writer
     still held it). Reliable writers also suppress NACKs for 10 ms after a send (Fast DDS's
     default is 0): the writer's NACK-suppression timer, restarted on every sample it sends to a
     reader in another process, then fires at most every 10 ms instead of once a sample, which
     woke Fast DDS's event thread ~7,000 times a sim second of a recorded lockstep episode; a
     lost sample is still repaired at the reader's next ACKNACK, within a heartbeat and 10 ms
     (benchmarks/bench_record.py). Every other setting is Fast DDS's default; ROS QoS (history,
     reliability, durability...) still comes from each publisher and subscription. Used unless
     FASTRTPS_DEFAULT_PROFILES_FILE or FASTDDS_DEFAULT_PROFILES_FILE is already set, or
     FO_FASTDDS_PROFILE=0. -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <data_writer profile_name="fo_ros_reliable_writer" is_default_profile="true">
    <times>
      <heartbeatPeriod>
        <sec>0</sec>
        <nanosec>100000000</nanosec>
      </heartbeatPeriod>
      <nackSupressionDuration>
        <sec>0</sec>
        <nanosec>10000000</nanosec>
      </nackSupressionDuration>
    </times>
  </data_writer>
  <data_reader profile_name="fo_ros_reader" is_default_profile="true">
    <topic>
      <resourceLimitsQos>
        <max_samples>0</max_samples>
        <max_instances>0</max_instances>
        <max_samples_per_instance>0</max_samples_per_instance>
      </resourceLimitsQos>
    </topic>
  </data_reader>
</profiles>
