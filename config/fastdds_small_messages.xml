<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS profile for a process that exchanges only small messages (poses, diagnostics):
  mavlink_bridge loads it by itself when no profile of the user's is set (the README,
  "Transport"). UDP only, no shared memory; participants announce themselves every 100 ms,
  as in fastdds_large_images.xml.

  Why no shared memory: a subscriber killed (SIGKILL) and started again, with shared memory
  on both sides, first heard a 10 Hz pose publisher 0.6-2.2 s after its start, and then as
  a burst of the writer's last 8 samples, 0.9 s old (5 restarts of 6; 0.08-0.29 s and no
  burst with UDP alone, 9 restarts; a subscriber that exited normally: 0.09-0.18 s either
  way). A pose is a few hundred bytes: UDP on the loopback costs it nothing measurable.
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>udp</transport_id>
        <type>UDPv4</type>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="helipad_pose_small_messages" is_default_profile="true">
      <rtps>
        <builtin>
          <discovery_config>
            <leaseAnnouncement>
              <sec>0</sec>
              <nanosec>100000000</nanosec>
            </leaseAnnouncement>
          </discovery_config>
        </builtin>
        <userTransports>
          <transport_id>udp</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
      </rtps>
    </participant>
  </profiles>
</dds>
