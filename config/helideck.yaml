# The offshore helideck H (4.0 x 3.0 m, 0.75 m strokes), e.g. for bags/harder:
#   helipad-pose replay bags/harder --params-file config/helideck.yaml
helipad_pose_node:
  ros__parameters:
    marker.height: 4.0
    marker.width: 3.0
    marker.stroke: 0.75
    marker.crossbar: 0.75
