# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""ROS time stamps as exact integer nanoseconds, the package's one representation of time.

A float of seconds since 1970 keeps only about 0.2 µs. The functions take any object with
``sec`` and ``nanosec`` (rclpy messages and rosbags dataclasses alike) and import no rclpy.
"""

from __future__ import annotations

from typing import Any

NS_PER_S = 1_000_000_000


def stamp_to_ns(stamp: Any) -> int:
    """Convert a builtin_interfaces/Time (``sec``, ``nanosec``) to integer nanoseconds."""
    return int(stamp.sec) * NS_PER_S + int(stamp.nanosec)


def ns_to_stamp(ns: int) -> tuple[int, int]:
    """Split integer nanoseconds into (sec, nanosec) for a builtin_interfaces/Time."""
    return divmod(int(ns), NS_PER_S)
