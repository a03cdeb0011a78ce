# rosdep keys helipad_pose needs that rosdistro does not define. Use with
#   echo "yaml file://$PWD/rosdep/helipad_pose.yaml" | \
#       sudo tee /etc/ros/rosdep/sources.list.d/50-helipad_pose.list && rosdep update
python3-rosbags-pip:
  debian:
    pip:
      packages: [rosbags]
  ubuntu:
    pip:
      packages: [rosbags]
