# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""The ROS layers over the core.

The node, the MAVLink bridge and the realtime bag player (rclpy), and what speaks ROS data
without rclpy: bags (rosbags) and time stamps.
"""
