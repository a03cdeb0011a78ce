# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""helipad_pose_node on a moving deck: landing_pad/twist, and a gimballed camera's images."""

from geometry_msgs.msg import QuaternionStamped, TwistStamped, TwistWithCovarianceStamped
from helipad_pose.core.frames import (Extrinsics, matrix_from_quaternion,
                                      quaternion_from_matrix, rot_y, rot_z)
from helipad_pose.tools.render import Imaging, look_at_pose, render, Scene
import numpy as np
import pytest
from rclpy.parameter import Parameter
from test_node import CAMERA, Harness, image_msg, info_msg


pytestmark = pytest.mark.ros

RATE_HZ = 15.0
#: The pad's velocity in the camera optical frame (m/s) and its turn about its own z (rad/s).
V_CAMERA = np.array([1.2, -0.6, -1.0])
YAW_RATE = 0.25


def _frames(n):
    R0, t0 = look_at_pose(12.0, 10.0, 20.0)
    for k in range(n):
        t = k / RATE_HZ
        R = R0 @ rot_z(YAW_RATE * t)
        yield k, R, t0 + V_CAMERA * t, render(CAMERA, R, t0 + V_CAMERA * t, Scene(),
                                              Imaging(blur_sigma=0.7, noise_sigma=1.0),
                                              seed=k)


def test_the_twist_is_the_pads_velocity_in_the_vehicle_frame():
    rpy = (0.0, np.pi / 2, 0.0)     # straight down, image top to the nose
    h = Harness([Parameter('camera.rpy', value=list(rpy)),
                 Parameter('vehicle_frame', value='base_link')])
    twists, covs = [], []
    h.peer.create_subscription(TwistStamped, 'landing_pad/twist', twists.append, 10)
    h.peer.create_subscription(TwistWithCovarianceStamped, 'landing_pad/twist_with_covariance',
                               covs.append, 10)
    try:
        h.connect()
        h.send_info(info_msg())
        stamps = []
        for k, R, t, frame in _frames(12):
            stamp = (200, int(k * 1e9 / RATE_HZ))
            stamps.append(stamp)
            n = len(h.poses)
            h.send(image_msg(frame.image, 'mono8', stamp=stamp), info=False)
            assert h.spin_until(lambda: len(h.poses) > n, 20.0), f'no pose for frame {k}'
        # The default quadratic needs four poses: the fourth frame's is the first twist.
        assert h.spin_until(lambda: len(twists) >= 9 and len(covs) >= 9, 10.0)
        assert len(twists) == 9
        last = twists[-1]
        assert (last.header.stamp.sec, last.header.stamp.nanosec) == stamps[-1]
        assert last.header.frame_id == 'base_link'
        vehicle_R_camera = Extrinsics.from_rpy((0.0, 0.0, 0.0), *rpy).rotation
        want_v = vehicle_R_camera @ V_CAMERA
        # The marker turns about its own z, which is the camera's -z seen from above.
        R_last = next(R for k, R, _, _ in _frames(12) if k == 11)
        want_w = vehicle_R_camera @ R_last @ np.array([0.0, 0.0, YAW_RATE])
        v = np.array([last.twist.linear.x, last.twist.linear.y, last.twist.linear.z])
        w = np.array([last.twist.angular.x, last.twist.angular.y, last.twist.angular.z])
        np.testing.assert_allclose(v, want_v, atol=0.05)
        np.testing.assert_allclose(w, want_w, atol=0.02)
        cov = np.array(covs[-1].twist.covariance).reshape(6, 6)
        assert np.all(np.diag(cov) > 0) and np.allclose(cov, cov.T)
        # The errors lie within the covariance's reach (4 sigma), per axis.
        assert np.all(np.abs(v - want_v) < 4 * np.sqrt(np.diag(cov)[:3]) + 0.01)
        # A new parameter starts the window afresh: no twist from the next two frames.
        h.node.set_parameters([Parameter('twist.window_s', value=0.6)])
        before = len(twists)
        for k, R, t, frame in _frames(14):
            if k < 12:
                continue
            n = len(h.poses)
            h.send(image_msg(frame.image, 'mono8', stamp=(200, int(k * 1e9 / RATE_HZ))),
                   info=False)
            assert h.spin_until(lambda: len(h.poses) > n, 20.0)
        h.spin_until(lambda: False, 0.3)
        assert len(twists) == before
    finally:
        h.close()


def test_twist_parameters_are_checked():
    h = Harness()
    try:
        result = h.node.set_parameters([Parameter('twist.order', value=3)])[0]
        assert not result.successful
        assert h.node.set_parameters([Parameter('twist.order', value=2)])[0].successful
    finally:
        h.close()


def test_a_gimballed_cameras_pose_comes_from_its_orientation_at_the_image_stamp():
    """The camera pitched 25 deg back by its gimbal: the pose follows the reported attitude."""
    R, t = look_at_pose(10.0, 20.0, 30.0)
    frame = render(CAMERA, R, t, Scene(), Imaging(blur_sigma=0.7, noise_sigma=1.0), seed=1)
    # The configured mounting says straight down; the gimbal has it 25 deg toward the tail.
    turned = Extrinsics(rot_y(np.radians(-25.0)) @ Extrinsics.from_rpy(
        (0.0, 0.0, 0.0), 0.0, np.pi / 2, 0.0).rotation, np.array([0.1, 0.0, -0.2]))
    h = Harness([Parameter('camera.gimbal', value=True),
                 Parameter('camera.translation', value=[0.1, 0.0, -0.2])])
    orientation = h.peer.create_publisher(QuaternionStamped, 'camera_orientation', 50)
    try:
        h.connect()
        h.send_info(info_msg())
        # No report yet: no pose, and the diagnostics say why.
        h.send(image_msg(frame.image, 'mono8', stamp=(300, 0)), info=False)
        assert h.spin_until(lambda: h.node.stats.snapshot()['rejected'] >= 1, 10.0)
        assert 'camera orientation' in h.node.stats.snapshot()['last_rejection']
        assert not h.poses
        # A report 10 ms before the next image's stamp: that image is measured with it.
        msg = QuaternionStamped()
        msg.header.stamp.sec, msg.header.stamp.nanosec = 300, 90_000_000
        (msg.quaternion.x, msg.quaternion.y, msg.quaternion.z,
         msg.quaternion.w) = quaternion_from_matrix(turned.rotation)
        assert h.spin_until(lambda: orientation.get_subscription_count() > 0, 10.0)
        orientation.publish(msg)
        assert h.spin_until(lambda: h.node._orientations.at(300 * 10**9 + 90_000_000)
                            is not None, 10.0)
        h.send(image_msg(frame.image, 'mono8', stamp=(300, 100_000_000)), info=False)
        assert h.spin_until(lambda: len(h.poses) == 1, 20.0)
        p = h.poses[0].pose
        want_R, want_t = turned.pose_to_vehicle(R, t)
        got_t = np.array([p.position.x, p.position.y, p.position.z])
        np.testing.assert_allclose(got_t, want_t, atol=0.05 * np.linalg.norm(t))
        got_R = matrix_from_quaternion([p.orientation.x, p.orientation.y, p.orientation.z,
                                        p.orientation.w])
        # The H's half turn aside, the orientation is the gimbal's, not the configured one.
        angle = min(np.degrees(np.arccos(np.clip((np.trace(got_R.T @ want_R @ F) - 1) / 2,
                                                 -1, 1)))
                    for F in (np.eye(3), np.diag([-1.0, -1.0, 1.0])))
        assert angle < 1.0
    finally:
        h.close()
