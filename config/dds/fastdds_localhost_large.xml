<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS participant profile for high event rates on one computer (docs/nodes.md, "DDS
  transport for large event packets"). Fast DDS's built-in shared-memory transport has 512 KB
  segments: an EventPacket larger than a segment's free space goes over UDP in 64 KB fragments,
  and at 50 Mev/s (145 MB/s) a best-effort subscriber then loses 8-16 % of the packets of 5 or
  10 ms even with nothing decoding them (scripts/bench_nodes.py sink mode). A 32 MB segment per
  participant carries them whole. Use it with

      export FASTRTPS_DEFAULT_PROFILES_FILE=$PWD/config/dds/fastdds_localhost_large.xml

  (Fast DDS 2.14, ROS 2 Jazzy's rmw_fastrtps_cpp; the variable's name is Fast RTPS's). Every
  process that sets it maps 32 MB of /dev/shm. UDP is limited to 127.0.0.1, so no traffic
  leaves the host: on a fleet whose robots share topics over the network (/step, /radio),
  remove the interfaceWhiteList so that UDP reaches the other robots.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>evlc_shm_large</transport_id>
      <type>SHM</type>
      <segment_size>33554432</segment_size>
    </transport_descriptor>
    <transport_descriptor>
      <transport_id>evlc_udp_localhost</transport_id>
      <type>UDPv4</type>
      <interfaceWhiteList>
        <address>127.0.0.1</address>
      </interfaceWhiteList>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="evlc_large_packets" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>evlc_shm_large</transport_id>
        <transport_id>evlc_udp_localhost</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
</profiles>
