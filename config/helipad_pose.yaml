# Parameters of helipad_pose_node, with their defaults. Load with
#   ros2 run helipad_pose helipad_pose_node --ros-args --params-file config/helipad_pose.yaml
# (a test checks that these values are the node's declared defaults).
helipad_pose_node:
  ros__parameters:
    # The marking (metres): ICAO H. The offshore helideck H is 4.0 x 3.0 with 0.75 strokes.
    marker.height: 3.0
    marker.width: 1.8
    marker.stroke: 0.4
    marker.crossbar: 0.4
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
    min_marker_px: 16.0        # smallest H considered, pixels
    max_reprojection_px: 1.5   # acceptance limit, pixels RMS
    heading_hint: [0.0, -1.0, 0.0]   # marker +y toward the image top unless a recent estimate
    reference_timeout_s: 1.0
    no_detection_warn_s: 2.0
    qos_depth: 1               # read-only
    subscribe_compressed: false  # read-only
