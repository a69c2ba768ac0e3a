<?xml version="1.0" encoding="UTF-8"?>
<!--
  satqnet's default Fast DDS profile: every ROS 2 participant of the twin
  talks over shared memory and UDP on 127.0.0.1 only, so no socket binds a
  non-loopback address and nothing on the network can reach the nodes.

  Use it with ROS_AUTOMATIC_DISCOVERY_RANGE=SYSTEM_DEFAULT (satqnet sets both,
  see README "DDS: loopback by default"). Do not combine it with LOCALHOST:
  for LOCALHOST rmw_fastrtps (Jazzy) appends its own SHM and UDPv4 transports
  to the ones below, and that UDPv4 transport has no interface allow-list: its
  output channel binds one 0.0.0.0 and one <interface address> ephemeral UDP
  socket per participant. This profile does what LOCALHOST means itself:
  no multicast locators, unicast discovery to 127.0.0.1 peers.

  Multi-host use: SATQNET_DDS=multihost (then this file is not used) or
  FASTRTPS_DEFAULT_PROFILES_FILE=<your profile>; authenticate with SROS2.
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>satqnet_shm</transport_id>
        <type>SHM</type>
      </transport_descriptor>
      <transport_descriptor>
        <transport_id>satqnet_udp_loopback</transport_id>
        <type>UDPv4</type>
        <interfaceWhiteList>
          <address>127.0.0.1</address>
        </interfaceWhiteList>
        <!-- participant ids probed on each initial peer: one per ROS
             process (context) on this host, as rmw_fastrtps's LOCALHOST mode -->
        <maxInitialPeersRange>32</maxInitialPeersRange>
      </transport_descriptor>
    </transport_descriptors>

    <participant profile_name="satqnet_loopback" is_default_profile="true">
      <rtps>
        <useBuiltinTransports>false</useBuiltinTransports>
        <userTransports>
          <transport_id>satqnet_shm</transport_id>
          <transport_id>satqnet_udp_loopback</transport_id>
        </userTransports>
        <builtin>
          <!-- a unicast metatraffic locator and no multicast one: Fast DDS
               then creates no multicast (239.255.0.1) receiver -->
          <metatrafficUnicastLocatorList>
            <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
          </metatrafficUnicastLocatorList>
          <initialPeersList>
            <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
          </initialPeersList>
        </builtin>
        <defaultUnicastLocatorList>
          <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
        </defaultUnicastLocatorList>
      </rtps>
    </participant>
  </profiles>
</dds>
