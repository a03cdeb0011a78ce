# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""ament_python package setup for helipad_pose (also a plain pip-installable package)."""

from glob import glob

from setuptools import find_packages, setup


package_name = 'helipad_pose'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml') + glob('config/*.xml')),
        ('share/' + package_name + '/launch', glob('launch/*.launch.py')),
    ],
    # What the code imports beyond the standard library and ROS itself (rclpy and the message
    # packages come from the ROS install, or the ros-jazzy-* wheels in requirements.txt).
    install_requires=['setuptools', 'numpy', 'opencv-python-headless', 'PyYAML', 'pymavlink',
                      'rosbags', 'matplotlib',
                      'pyserial'],  # serial MAVLink links (pymavlink imports it lazily)
    extras_require={'bench': ['pupil-apriltags']},
    zip_safe=True,
    maintainer='helipad_pose developers',
    maintainer_email='helipad_pose@users.noreply.github.com',
    description='Single-image pose of a helipad H marking, published for landing.',
    license='Apache-2.0',
    python_requires='>=3.10',
    entry_points={
        'console_scripts': [
            'helipad-pose = helipad_pose.tools.cli:main',
            'helipad_pose_node = helipad_pose.ros.node:main',
            'mavlink_bridge = helipad_pose.ros.bridge:main',
        ],
    },
)
