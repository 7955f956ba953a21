<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Loopback discovery with every socket on 127.0.0.1 (rosenv.apply_network_defaults loads it).

  The same participant as rmw_fastrtps's ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST (shared memory and UDP,
  no multicast, unicast announcements to 127.0.0.1 for up to 32 participants), so it meets every
  LOCALHOST participant of the machine, but its UDP transport is whitelisted to 127.0.0.1: rmw_fastrtps's
  own LOCALHOST transport has no whitelist and binds 0.0.0.0 and an output socket on every interface.

  Loaded with RMW_FASTRTPS_USE_QOS_FROM_XML=1, so the endpoint defaults below are those the rmw would
  otherwise force (synchronous publishing, no data sharing, history memory that grows with the largest
  sample; the same for discovery), with one difference: a reader allocates each sample's memory while it
  holds it and frees it after (DYNAMIC), so a flood of oversized messages pins nothing once it is over.
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>dc_servo_shm</transport_id>
        <type>SHM</type>
      </transport_descriptor>
      <transport_descriptor>
        <transport_id>dc_servo_loopback_udp</transport_id>
        <type>UDPv4</type>
        <interfaceWhiteList>
          <address>127.0.0.1</address>
        </interfaceWhiteList>
        <maxInitialPeersRange>32</maxInitialPeersRange>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="dc_servo_loopback" is_default_profile="true">
      <rtps>
        <builtin>
          <!-- A participant that dies without saying goodbye (SIGKILL, a crash) is dropped by its peers
               after 3 s, not Fast DDS's default 20 s: a restarted controller takes over that soon. -->
          <discovery_config>
            <leaseDuration><sec>3</sec></leaseDuration>
            <leaseAnnouncement><sec>0</sec><nanosec>500000000</nanosec></leaseAnnouncement>
          </discovery_config>
          <readerHistoryMemoryPolicy>PREALLOCATED_WITH_REALLOC</readerHistoryMemoryPolicy>
          <writerHistoryMemoryPolicy>PREALLOCATED_WITH_REALLOC</writerHistoryMemoryPolicy>
          <metatrafficUnicastLocatorList>
            <locator><udpv4/></locator>
          </metatrafficUnicastLocatorList>
          <initialPeersList>
            <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
          </initialPeersList>
        </builtin>
        <userTransports>
          <transport_id>dc_servo_shm</transport_id>
          <transport_id>dc_servo_loopback_udp</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
      </rtps>
    </participant>
    <data_writer profile_name="dc_servo_writer" is_default_profile="true">
      <qos>
        <publishMode><kind>SYNCHRONOUS</kind></publishMode>
        <data_sharing><kind>OFF</kind></data_sharing>
      </qos>
      <historyMemoryPolicy>PREALLOCATED_WITH_REALLOC</historyMemoryPolicy>
    </data_writer>
    <data_reader profile_name="dc_servo_reader" is_default_profile="true">
      <qos>
        <data_sharing><kind>OFF</kind></data_sharing>
      </qos>
      <historyMemoryPolicy>DYNAMIC</historyMemoryPolicy>
    </data_reader>
  </profiles>
</dds>
