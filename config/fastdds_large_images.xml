<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS profile for large images between processes on one machine (see the README,
  "Transport"). Use it for the camera driver (the publisher: its segment holds the images it
  sends) and for helipad_pose_node:

    export FASTRTPS_DEFAULT_PROFILES_FILE=$PWD/config/fastdds_large_images.xml

  (Fast DDS 2.x, ROS 2 Jazzy; Fast DDS 3 reads FASTDDS_DEFAULT_PROFILES_FILE.)

  The default shared-memory segment is 512 KB, smaller than one 640x480 bgr8 image (900 KB),
  so such images fall back to fragmented UDP, where best-effort delivery loses most of them.
  A 64 MB segment holds ten 1920x1080 bgr8 images in flight; /dev/shm pages are only used as
  they are written. UDP stays for discovery and for peers on other machines.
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
        <userTransports>
          <transport_id>shm_large_images</transport_id>
          <transport_id>udp</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
      </rtps>
    </participant>
  </profiles>
</dds>
