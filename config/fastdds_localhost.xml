<?xml version="1.0" encoding="UTF-8"?>
<!-- Keeps all DDS traffic on this machine: UDP only on 127.0.0.1, plus shared memory
     with segments big enough for 640x480 images at 30 Hz. This limits where traffic
     goes; it is not security (the wheels have no DDS Security). -->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>lapcam_udp_localhost</transport_id>
        <type>UDPv4</type>
        <interfaceWhiteList><address>127.0.0.1</address></interfaceWhiteList>
      </transport_descriptor>
      <transport_descriptor>
        <transport_id>lapcam_shm</transport_id>
        <type>SHM</type>
        <segment_size>16777216</segment_size>
        <maxMessageSize>4194304</maxMessageSize>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="lapcam_localhost" is_default_profile="true">
      <rtps>
        <userTransports>
          <transport_id>lapcam_udp_localhost</transport_id>
          <transport_id>lapcam_shm</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
      </rtps>
    </participant>
  </profiles>
</dds>
