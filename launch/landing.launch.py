# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""Start helipad_pose_node and mavlink_bridge with the package's parameter file.

For example ``ros2 launch helipad_pose landing.launch.py image:=/camera/image_raw
camera_info:=/camera/camera_info connection:=/dev/ttyAMA0``. Both executables read one file
(``params_file``, the installed config/helipad_pose.yaml by default: every setting in a single
``/**`` section, so the marker is stated once); the camera topics are remapped onto the node's
``image``, ``image/compressed`` and ``camera_info``, and ``connection`` is the bridge's
pymavlink connection string (given after the file, so it wins over the file's).
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node


def generate_launch_description() -> LaunchDescription:
    """Return the node, the bridge and their launch arguments."""
    share = get_package_share_directory('helipad_pose')
    params_file = LaunchConfiguration('params_file')
    image = LaunchConfiguration('image')
    use_sim_time = LaunchConfiguration('use_sim_time')
    arguments = [
        DeclareLaunchArgument(
            'image', default_value='/camera/image_raw',
            description='sensor_msgs/Image topic of the camera (its image/compressed '
                        'beside it when subscribe_compressed is true)'),
        DeclareLaunchArgument(
            'camera_info', default_value='/camera/camera_info',
            description='sensor_msgs/CameraInfo topic of the camera'),
        DeclareLaunchArgument(
            'connection', default_value='udpout:127.0.0.1:14550',
            description='the autopilot link: udpout:HOST:PORT, udpin:HOST:PORT, '
                        'tcp:HOST:PORT or a serial device (with baud in params_file)'),
        DeclareLaunchArgument(
            'params_file', default_value=os.path.join(share, 'config', 'helipad_pose.yaml'),
            description='parameter file of both executables (a /** section)'),
        DeclareLaunchArgument(
            'use_sim_time', default_value='false',
            description='follow /clock (a simulator or a bag replayed with --clock)'),
    ]
    node = Node(
        package='helipad_pose', executable='helipad_pose_node', name='helipad_pose_node',
        output='screen',
        parameters=[params_file, {'use_sim_time': use_sim_time}],
        remappings=[('image', image), ('image/compressed', [image, '/compressed']),
                    ('camera_info', LaunchConfiguration('camera_info'))])
    bridge = Node(
        package='helipad_pose', executable='mavlink_bridge', name='mavlink_bridge',
        output='screen',
        parameters=[params_file, {'connection': LaunchConfiguration('connection'),
                                  'use_sim_time': use_sim_time}])
    return LaunchDescription([*arguments, node, bridge])
