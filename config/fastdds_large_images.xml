<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS profile for large images between processes on one machine, and for processes that
  restart (see the README, "Transport"). helipad_pose_node loads it by itself when no profile
  is set (mavlink_bridge its own, fastdds_small_messages.xml); give it to the camera driver
  too (the publisher: its segment holds the images it sends), e.g. in the same launch or shell:

    export FASTRTPS_DEFAULT_PROFILES_FILE=$PWD/config/fastdds_large_images.xml

  (Fast DDS 2.x, ROS 2 Jazzy; Fast DDS 3 reads FASTDDS_DEFAULT_PROFILES_FILE.)

  The default shared-memory segment is 512 KB, smaller than one 640x480 bgr8 image (900 KB),
  so such images fall back to fragmented UDP, where best-effort delivery loses most of them.
  A 640x480 mono8 image (300 KB) fits, but only one: after a subscriber was killed (SIGKILL)
  and started again, the publisher lost 47-90 % of the frames to it in 7 restarts of 12 (for
  good: 45 s and counting; Fast DDS issues 5053 and 5469), none in 12 with this segment. A 64 MB
  segment holds ten 1920x1080 bgr8 images in flight; /dev/shm pages are only used as they are
  written. UDP stays for discovery and for peers on other machines.

  Participants announce themselves every 100 ms instead of every 3 s: a participant that
  starts may miss the answer to its first announcement (it can come before the newcomer
  listens), and then waits for the others' next periodic one; a restarted node was heard
  after up to 2.4 s (0.51 s at most in 15 restarts with 100 ms). Each announcement is one
  datagram of a few hundred bytes per participant.
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>shm_large_images</transport_id>
        <type>SHM</type>
        <segment_size>67108864</segment_size>
      </transport_descriptor>
      <transport_descriptor>
        <transport_id>udp</transport_id>
        <type>UDPv4</type>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="helipad_pose_large_images" is_default_profile="true">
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
          <transport_id>shm_large_images</transport_id>
          <transport_id>udp</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
      </rtps>
    </participant>
  </profiles>
</dds>
