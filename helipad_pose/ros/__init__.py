# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""The rclpy layers over the core: the node and the MAVLink bridge."""
