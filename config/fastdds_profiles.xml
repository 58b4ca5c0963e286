<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS profile of a vtolft_ros run (`vtolft run` and launch/sim.launch.py set FASTRTPS_DEFAULT_PROFILES_FILE
  to this file unless one is set already; ROS 2 QoS still come from the code: rmw_fastrtps overrides history,
  depth, reliability and durability).

  heartbeatPeriod 50 ms (Fast DDS default 3 s): how often a reliable writer with unacknowledged samples asks its
  readers what they miss. A recorder that falls behind (stopped, starved of CPU) gets the samples it missed
  repeated in rounds driven by these heartbeats; with 3 s, a recorder continued after a 10 s stop took 4.5-9 s
  to be repaired at the end of a run (past the nodes' 10 s drain budget under load: the bag lost the tail of the
  plant's topics), with 50 ms 1.3-1.6 s (docs/what_happens_when.md, "the recorder is stopped").
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <publisher profile_name="vtolft_writer" is_default_profile="true">
    <times>
      <heartbeatPeriod><sec>0</sec><nanosec>50000000</nanosec></heartbeatPeriod>
    </times>
  </publisher>
</profiles>
