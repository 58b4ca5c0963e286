<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS profile of the recorder of a vtolft_ros run (`vtolft run`, the bench, and launch/sim.launch.py with
  ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST; vtolft_ros.orchestrate.recorder_env, unless a profile is set already).

  The recorder takes everything over UDP on the loopback interface, never over Fast DDS's shared-memory
  transport. A recorder stopped (SIGSTOP, Ctrl-Z, a debugger, a starved CPU) while the loop's writers were
  delivering to it over shared memory could lose whole writers for the rest of the run: after it was
  continued, some writers never delivered to it again (the bag lacked them; the nodes' drains ran out).
  Measured with scripts/repro_recorder_early_stop.py (the recorder stopped for 5 s at the plant's start):
  5 of 28 runs over shared memory, 0 of 20 over UDP (docs/what_happens_when.md, "the recorder is stopped").
  Fast DDS checks a shared-memory port's listener when a writer opens it and rebuilds a port whose
  listener does not answer: the likely cause (not proven here).

  rmw_fastrtps gives every participant the builtin transports (shared memory and UDP) when
  ROS_AUTOMATIC_DISCOVERY_RANGE is LOCALHOST, whatever the profile says; so the recorder runs with
  SYSTEM_DEFAULT and this profile makes it as local as LOCALHOST: sockets on 127.0.0.1 only, discovery by
  unicast to 127.0.0.1 (the loop's nodes, on LOCALHOST, announce themselves there too), no multicast.
  The writers' heartbeat period is the same as in fastdds_profiles.xml (the recorder's own status writer).
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>vtolft_udp_loopback</transport_id>
      <type>UDPv4</type>
      <interfaceWhiteList><address>127.0.0.1</address></interfaceWhiteList>
      <!-- announce to the first 32 participants' ports on 127.0.0.1 (Fast DDS's default is 4): the loop's
           nodes announce only to theirs, so the recorder finds them whatever the order they started in -->
      <maxInitialPeersRange>32</maxInitialPeersRange>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="vtolft_recorder_participant" is_default_profile="true">
    <rtps>
      <builtin>
        <metatrafficUnicastLocatorList>
          <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
        </metatrafficUnicastLocatorList>
        <initialPeersList>
          <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
        </initialPeersList>
      </builtin>
      <userTransports><transport_id>vtolft_udp_loopback</transport_id></userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
  <publisher profile_name="vtolft_writer" is_default_profile="true">
    <times>
      <heartbeatPeriod><sec>0</sec><nanosec>50000000</nanosec></heartbeatPeriod>
    </times>
  </publisher>
</profiles>
