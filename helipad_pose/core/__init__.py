# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""The algorithm, ROS-free: numpy and OpenCV only (no rclpy, no message packages)."""
