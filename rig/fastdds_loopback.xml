<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Loopback-only Fast DDS profile for every participant the rig starts.
  One UDPv4 transport whitelisted to 127.0.0.1, builtin transports (shared memory, default UDP) off,
  no multicast locators: discovery goes by unicast to initial peers on 127.0.0.1, trying up to 32
  participant ports per domain. Nothing is sent on any other interface.
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>rig_udp_loopback</transport_id>
        <type>UDPv4</type>
        <maxInitialPeersRange>32</maxInitialPeersRange>
        <interfaceWhiteList>
          <address>127.0.0.1</address>
        </interfaceWhiteList>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="rig_loopback_participant" is_default_profile="true">
      <rtps>
        <userTransports>
          <transport_id>rig_udp_loopback</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
        <defaultUnicastLocatorList>
          <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
        </defaultUnicastLocatorList>
        <builtin>
          <metatrafficUnicastLocatorList>
            <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
          </metatrafficUnicastLocatorList>
          <initialPeersList>
            <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
          </initialPeersList>
        </builtin>
      </rtps>
    </participant>
  </profiles>
</dds>
