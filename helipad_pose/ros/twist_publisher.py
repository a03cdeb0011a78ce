# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""The node's ``landing_pad/twist``: the pad's velocity relative to the vehicle, published.

A thin layer over :class:`helipad_pose.core.pad_twist.PadTwistEstimator`: each accepted pose
goes in, and once the window holds enough poses the twist goes out, stamped with that image's
stamp and in the vehicle frame, as ``geometry_msgs/TwistStamped`` and
``TwistWithCovarianceStamped``. Nothing is published for a frame without a pose.
"""

from __future__ import annotations

import threading
from typing import Any

from geometry_msgs.msg import TwistStamped, TwistWithCovarianceStamped
import numpy as np
from rclpy.node import Node

from .stamps import stamp_to_ns
from ..core.pad_twist import PadTwist, PadTwistEstimator, TwistConfig
from ..core.pipeline import Result


TWIST_TOPIC = 'landing_pad/twist'
TWIST_COV_TOPIC = 'landing_pad/twist_with_covariance'


class TwistPublisher:
    """The twist's estimator and its two publishers on ``node``.

    :meth:`add` is called from the node's worker thread, :meth:`configure` from the
    parameter callback: the estimator is swapped under a lock.
    """

    def __init__(self, node: Node, config: TwistConfig) -> None:
        self._lock = threading.Lock()
        self._estimator = PadTwistEstimator(config)
        self.pub = node.create_publisher(TwistStamped, TWIST_TOPIC, 10)
        self.cov_pub = node.create_publisher(TwistWithCovarianceStamped, TWIST_COV_TOPIC, 10)

    def configure(self, config: TwistConfig) -> None:
        """Use new settings (or a new vehicle frame): the window starts afresh."""
        with self._lock:
            self._estimator = PadTwistEstimator(config)

    def add(self, header: Any, result: Result, frame_id: str) -> PadTwist | None:
        """Add one frame's pose; publish and return the twist when there is one."""
        with self._lock:
            twist = self._estimator.add(stamp_to_ns(header.stamp) * 1e-9,
                                        result.vehicle_position, result.vehicle_rotation,
                                        result.vehicle_covariance)
        if twist is None:
            return None
        msg = TwistStamped()
        msg.header.stamp = header.stamp
        msg.header.frame_id = frame_id
        (msg.twist.linear.x, msg.twist.linear.y, msg.twist.linear.z) = \
            (float(v) for v in twist.linear)
        (msg.twist.angular.x, msg.twist.angular.y, msg.twist.angular.z) = \
            (float(v) for v in twist.angular)
        with_cov = TwistWithCovarianceStamped()
        with_cov.header = msg.header
        with_cov.twist.twist = msg.twist
        with_cov.twist.covariance = np.array(twist.covariance, np.float64).ravel()
        self.pub.publish(msg)
        self.cov_pub.publish(with_cov)
        return twist
