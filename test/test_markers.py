# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""The RViz markers (``landing_pad/markers``): the H's outline and the landing point.

The geometry is checked against the pose the node publishes on ``landing_pad/pose`` for the
same image (and that against the rendered truth), in-process with a real rclpy executor.
"""

import math

from builtin_interfaces.msg import Time
from helipad_pose.core.frames import Extrinsics, matrix_from_quaternion, rot_z
from helipad_pose.core.marker import HMarker
from helipad_pose.ros.markers import landing_markers, LIFETIME_S
import numpy as np
import pytest
from rclpy.parameter import Parameter
from test_node import FRAME, Harness, image_msg, R_TRUE, T_TRUE
from visualization_msgs.msg import Marker, MarkerArray


pytestmark = pytest.mark.ros


def _stamp_ns(stamp):
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def _outline_in_parent(m: Marker) -> np.ndarray:
    """Return the outline's points in the header frame, through the marker's own pose."""
    o, p = m.pose.orientation, m.pose.position
    R = matrix_from_quaternion([o.x, o.y, o.z, o.w])
    pts = np.array([[q.x, q.y, q.z] for q in m.points])
    return pts @ R.T + np.array([p.x, p.y, p.z])


def test_the_markers_of_one_detection():
    marker = HMarker.helideck()
    R = rot_z(0.7) @ np.diag([1.0, -1.0, -1.0])      # a pad below a level vehicle
    t = np.array([3.0, -1.0, -12.0])
    arr = landing_markers(Time(sec=42, nanosec=123_456_789), 'base_link', R, t, marker)
    outline, point = arr.markers
    for m in arr.markers:
        assert (m.header.stamp.sec, m.header.stamp.nanosec) == (42, 123_456_789)
        assert m.header.frame_id == 'base_link' and m.action == Marker.ADD
        assert m.lifetime.sec + m.lifetime.nanosec * 1e-9 == pytest.approx(LIFETIME_S)
    assert (outline.type, point.type) == (Marker.LINE_STRIP, Marker.SPHERE)
    assert outline.id != point.id and outline.ns == point.ns
    # A closed strip through the 12 corners, on the pad plane, where the pose puts them.
    got = _outline_in_parent(outline)
    assert len(got) == 13
    np.testing.assert_allclose(got[0], got[-1])
    np.testing.assert_allclose(got[:12], marker.corners @ R.T + t, atol=1e-9)
    p = point.pose.position
    np.testing.assert_allclose([p.x, p.y, p.z], t, atol=1e-12)
    assert point.scale.x == point.scale.y == point.scale.z == pytest.approx(marker.stroke)
    assert 0 < outline.scale.x < marker.stroke


class _MarkerHarness(Harness):

    def __init__(self, overrides=()):
        super().__init__(overrides)
        self.markers = []
        self.peer.create_subscription(MarkerArray, 'landing_pad/markers', self.markers.append,
                                      10)

    def detect(self, stamp):
        """Send FRAME stamped ``stamp``; wait for its pose (and return it)."""
        self.send(image_msg(FRAME.image, 'bgr8', stamp=stamp))
        want = stamp[0] * 1_000_000_000 + stamp[1]
        assert self.spin_until(lambda: any(_stamp_ns(p.header.stamp) == want
                                           for p in self.poses))
        return next(p for p in self.poses if _stamp_ns(p.header.stamp) == want)


def test_the_node_draws_the_pose_it_publishes():
    h = _MarkerHarness([Parameter('vehicle_frame', value='fmu_body')])
    try:
        h.connect()
        assert h.spin_until(lambda: h.node.markers_pub.get_subscription_count() > 0)
        pose = h.detect((100, 250_000_000))
        assert h.spin_until(lambda: h.markers)
    finally:
        h.close()
    outline, point = h.markers[-1].markers
    for m in (outline, point):
        assert m.header.stamp == pose.header.stamp and m.header.frame_id == 'fmu_body'
    # The outline is the H in the published pose: its corners through that pose, exactly.
    o, p = pose.pose.orientation, pose.pose.position
    R = matrix_from_quaternion([o.x, o.y, o.z, o.w])
    t = np.array([p.x, p.y, p.z])
    corners = HMarker().corners @ R.T + t
    np.testing.assert_allclose(_outline_in_parent(outline)[:12], corners, atol=1e-9)
    q = point.pose.position
    np.testing.assert_allclose([q.x, q.y, q.z], t, atol=1e-12)
    # ... and the published pose is the rendered truth (the default mounting looks down).
    ext = Extrinsics.from_rpy([0.0, 0.0, 0.0], 0.0, math.pi / 2, 0.0)
    R_v, t_v = ext.pose_to_vehicle(R_TRUE, T_TRUE)
    truth = HMarker().corners @ R_v.T + t_v
    assert np.abs(_outline_in_parent(outline)[:12] - truth).max() < 0.01 * np.linalg.norm(T_TRUE)


def test_publish_markers_false_publishes_none_and_true_again_at_runtime():
    h = _MarkerHarness([Parameter('publish_markers', value=False)])
    try:
        h.connect()
        assert h.spin_until(lambda: h.node.markers_pub.get_subscription_count() > 0)
        off = h.detect((200, 0))
        assert h.node.set_parameters([Parameter('publish_markers', value=True)])[0].successful
        on = h.detect((201, 0))
        # One writer delivers in order: the second image's markers came, so the first one's
        # would have come before them.
        assert h.spin_until(lambda: any(a.markers[0].header.stamp == on.header.stamp
                                        for a in h.markers))
    finally:
        h.close()
    assert not [a for a in h.markers if a.markers[0].header.stamp == off.header.stamp]
