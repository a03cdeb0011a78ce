# The offshore helideck H (4.0 x 3.0 m, 0.75 m strokes), for the node and the bridge alike
# (the /** section applies to every node), e.g.:
#   helipad-pose replay bags/harder --params-file config/helideck.yaml
#   ros2 run helipad_pose helipad_pose_node --ros-args --params-file config/helideck.yaml
#   ros2 run helipad_pose mavlink_bridge --ros-args --params-file config/helideck.yaml
/**:
  ros__parameters:
    marker.height: 4.0
    marker.width: 3.0
    marker.stroke: 0.75
    marker.crossbar: 0.75
