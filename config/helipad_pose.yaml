# Parameters of helipad_pose_node and mavlink_bridge, with their defaults (a test checks that
# these are the declared defaults). One file for both executables:
#   ros2 run helipad_pose helipad_pose_node --ros-args --params-file config/helipad_pose.yaml
#   ros2 run helipad_pose mavlink_bridge --ros-args --params-file config/helipad_pose.yaml
#   helipad-pose replay BAG --params-file config/helipad_pose.yaml
# Everything is in one /** section, which applies to every node: each executable takes the
# names it declares, the marking's geometry is stated once (the node measures and the bridge
# reports, size_x/size_y, the same H), and -p after --params-file still overrides (rclpy lets a
# node-name section win over -p, so this file has none).
/**:
  ros__parameters:
    # The marking (metres), both executables: ICAO H. The offshore helideck H:
    # config/helideck.yaml.
    marker.height: 3.0
    marker.width: 1.8
    marker.stroke: 0.4
    marker.crossbar: 0.4

    # helipad_pose_node
    method: robust            # robust | paper
    polarity: auto            # auto | light | dark
    vehicle_frame: base_link  # frame_id of landing_pad/pose (REP 103 FLU)
    # Camera optical centre in the vehicle frame (metres) and its orientation, given by
    # camera.rotation_format: rpy (camera link roll/pitch/yaw, radians), quaternion (optical
    # frame, x y z w) or pan_tilt_swing (the paper's form, radians).
    camera.translation: [0.0, 0.0, 0.0]
    camera.rotation_format: rpy
    camera.rpy: [0.0, 1.5707963267948966, 0.0]         # looking straight down
    camera.quaternion: [0.0, 0.0, 0.0, 1.0]
    camera.pan_tilt_swing: [0.0, 1.5707963267948966, 0.0]
    camera.gimbal: false       # read-only; true: orientation per image from camera_orientation
    camera.gimbal_max_offset_s: 0.05   # nearest camera_orientation report to an image, seconds
    min_marker_px: 16.0        # smallest H considered, pixels
    max_reprojection_px: 1.5   # acceptance limit, pixels RMS
    photometric: auto          # refine from the pixels: auto (small H, refused lines), always, off
    photometric_below_px: 100.0
    tone_curve: auto           # the camera's: auto (told by the pixels), linear or srgb
    max_orientation_sigma_deg: 1.6666666666666667   # publish only with 3 sigma within 5 deg
    max_position_sigma_pct: 1.6666666666666667      # ... and within 5 % of the range
    heading_hint: [0.0, -1.0, 0.0]   # marker +y toward the image top unless a recent estimate
    reference_timeout_s: 1.0
    no_detection_warn_s: 2.0
    rectified: false           # true for image_rect input: P and no distortion
    expected_rate_hz: 0.0      # camera rate to count lost frames; 0 = from the stamps; read-only
    tracking: true             # refine each frame from the previous pose (false: search each)
    reverify_interval_s: 0.5   # full-frame search at least this often while tracking
    twist.window_s: 0.4        # landing_pad/twist: poses fitted over this much image time
    twist.order: 2             # 2: quadratic (no lag at constant acceleration), 1: straight line
    stamp_offset_s: 0.0        # added to image stamps (a camera on a clock of its own)
    max_stamp_lag_s: 0.15      # diagnostics ERROR when images arrive later than this
    reject_repeated_frames: true  # a re-sent picture (frozen driver) is no measurement
    pad_lock_timeout_s: 10.0   # keep the locked pad this long out of sight (two H in view)
    qos_depth: 5               # read-only; frames queued before the callback
    subscribe_compressed: false  # read-only
    publish_markers: true      # landing_pad/markers for RViz, while subscribed

    # mavlink_bridge
    connection: udpout:127.0.0.1:14550   # udpin:HOST:PORT, tcp:HOST:PORT, or a serial device
    baud: 57600                # serial only
    profile: ardupilot_body_frd  # ardupilot_body_frd | ardupilot_angles | px4_local_ned | px4_angles
    source_system: 1
    source_component: 191      # MAV_COMP_ID_ONBOARD_COMPUTER
    target_system: 0           # 0: lock onto the first autopilot heard
    max_age_s: 0.3             # never send a pose older than this, seconds
    max_rate_hz: 20.0
    heartbeat_timeout_s: 3.0
    target_num: 0
    signing.key: ''            # 64 hex digits or a passphrase; prefer signing.key_file
    signing.key_file: ''
    signing.link_id: 0
    timesync: true
    request_vehicle_state_hz: 50.0   # px4_local_ned only
    request_link_stream_hz: 5.0      # SYSTEM_TIME: a restarted bridge finds the autopilot fast
