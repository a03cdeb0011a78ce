# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""The simulated camera of the closed-loop flights.

Geometry from a true vehicle pose, pacing by the simulator's clock, and the published
Image/CameraInfo as the node reads them.
"""

import math
import time

from helipad_pose.core.camera import Camera
from helipad_pose.core.estimator import Estimator
from helipad_pose.core.frames import Extrinsics, FLU_TO_FRD, matrix_from_rpy
from helipad_pose.core.image import message_to_array
from helipad_pose.core.marker import HMarker
from helipad_pose.tools.render import render
from helipad_pose.tools.sim.camera import (down_extrinsics, IMAGE_TOPIC, INFO_TOPIC,
                                           RenderedView, SimCamera, wide_camera)
from helipad_pose.tools.sim.world import camera_view, Pad, pad_in_body_frd, VehiclePose, World
import numpy as np
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import CameraInfo, Image


def pose(north=0.0, east=0.0, height=20.0, roll=0.0, pitch=0.0, yaw=0.0, t=0.0, stamp_ns=0):
    return VehiclePose(t, np.array([north, east, -height]), matrix_from_rpy(roll, pitch, yaw),
                       stamp_ns)


def test_straight_down_over_the_pad():
    R, t = camera_view(pose(), Pad(), down_extrinsics())
    np.testing.assert_allclose(t, [0.0, 0.0, 20.0], atol=1e-12)
    # Pad yaw 0: marker +y (legs) = north = the nose = image up (optical -y).
    np.testing.assert_allclose(R @ [0.0, 1.0, 0.0], [0.0, -1.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(R @ [0.0, 0.0, 1.0], [0.0, 0.0, -1.0], atol=1e-12)


def test_pad_north_of_a_vehicle_facing_east_is_left_in_the_image():
    v = pose(yaw=math.pi / 2)
    _, t = camera_view(v, Pad(north=5.0), down_extrinsics())
    np.testing.assert_allclose(t, [-5.0, 0.0, 20.0], atol=1e-12)
    np.testing.assert_allclose(pad_in_body_frd(v, Pad(north=5.0)), [0.0, -5.0, 20.0],
                               atol=1e-12)


def test_pad_yaw_turns_the_legs_clockwise_from_north():
    pad = Pad(yaw=math.radians(30))
    legs = pad.rotation_ned_marker @ [0.0, 1.0, 0.0]
    np.testing.assert_allclose(legs, [math.cos(math.radians(30)), math.sin(math.radians(30)), 0],
                               atol=1e-12)


@pytest.mark.parametrize('seed', range(5))
def test_node_extrinsics_map_the_view_back_to_the_true_target(seed):
    """Map the camera view through the node's extrinsics back to the true target.

    What the node computes (camera pose through the extrinsics, FLU -> FRD) is the true pad
    position in the body frame, for any attitude and mounting.
    """
    rng = np.random.default_rng(seed)
    v = pose(*rng.uniform(-5, 5, 2), rng.uniform(3, 30), *rng.uniform(-0.3, 0.3, 2),
             rng.uniform(-math.pi, math.pi))
    roll, dpitch, yaw = rng.uniform(-0.2, 0.2, 3)
    ext = Extrinsics.from_rpy(rng.uniform(-0.2, 0.2, 3), roll, math.pi / 2 + dpitch, yaw)
    pad = Pad(*rng.uniform(-4, 4, 2), 0.0, rng.uniform(-math.pi, math.pi))
    R, t = camera_view(v, pad, ext)
    np.testing.assert_allclose(FLU_TO_FRD @ ext.point_to_vehicle(t), pad_in_body_frd(v, pad),
                               atol=1e-9)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)


@pytest.mark.parametrize('tone_curve', ['linear', 'auto'])
def test_the_detector_finds_the_pad_where_the_geometry_says(tone_curve):
    # With 'auto', the sRGB fit's own noise estimate fell to 0.3 grey levels (a third of its
    # pixels outliers) where the linear fit's was 8.7: judged each by its own, it won and was
    # refused. Judged on one scale, the linear fit is kept.
    camera = wide_camera()
    v = pose(north=-3.0, east=2.0, height=15.0, roll=0.05, pitch=-0.08, yaw=1.0)
    pad = Pad(yaw=0.4)
    R, t = camera_view(v, pad, down_extrinsics())
    det = Estimator(camera, HMarker(), tone_curve=tone_curve).process(render(camera, R, t).image)
    assert det is not None
    np.testing.assert_allclose(det.position, t, atol=0.02 * np.linalg.norm(t))


class _Listener:

    def __init__(self):
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx)
        self.node = rclpy.create_node('sim_camera_test', context=self.ctx)
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        self.images, self.infos = [], []
        self.node.create_subscription(Image, IMAGE_TOPIC, self.images.append,
                                      qos_profile_sensor_data)
        self.node.create_subscription(CameraInfo, INFO_TOPIC, self.infos.append,
                                      qos_profile_sensor_data)

    def spin_until(self, cond, timeout=10.0):
        end = time.monotonic() + timeout
        while not cond() and time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.05)
        return cond()

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.ctx)


@pytest.mark.ros
def test_each_frame_has_sensor_noise_of_its_own():
    """A vehicle holding still never takes the same picture twice; the texture stays."""
    view = RenderedView(World(Pad()))
    a, b = (view(pose(t=k / 10, stamp_ns=k * 100_000_000)).image.astype(float) for k in (1, 2))
    again = view(pose(t=0.1, stamp_ns=100_000_000)).image
    np.testing.assert_array_equal(again, a)         # the same instant: the same picture
    diff = a - b
    assert np.abs(diff).max() > 0
    assert np.std(diff) == pytest.approx(1.5 * math.sqrt(2), rel=0.1)    # 1.5 grey levels each
    quiet = RenderedView(World(Pad()), noise_sigma=0.0)
    assert np.array_equal(*(quiet(pose(t=k / 10, stamp_ns=k)).image for k in (1, 2)))


def test_frames_are_paced_by_the_simulator_clock_and_stamped_with_the_pose_time():
    ros = _Listener()
    try:
        hidden_from = 0.5
        view = RenderedView(World(Pad()), hidden=lambda p: p.time_s >= hidden_from)
        cam = SimCamera(ros.node, view, rate_hz=10.0, pose_topic=None)
        ros.spin_until(lambda: cam.image_pub.get_subscription_count() > 0, 5.0)
        published = []
        for k in range(51):   # 50 Hz of simulated time for 1 s: 10 frames are due (t = 0..0.9)
            rec = cam.step(pose(t=0.02 * k, stamp_ns=1_000_000_000 + 20_000_000 * k))
            if rec is not None:
                published.append(rec)
        assert [round(r.time_s, 2) for r in published] == \
            [round(0.1 * k, 2) for k in range(11)]
        assert cam.stats.skipped == 0
        assert [r.hidden for r in published] == [r.time_s >= hidden_from for r in published]
        # A jump in simulated time (rendering fell behind) skips the missed frames.
        cam.step(pose(t=1.55, stamp_ns=3_000_000_000))
        assert cam.stats.skipped == 4
        assert ros.spin_until(lambda: len(ros.images) >= 3 and len(ros.infos) >= 3)
        img = ros.images[0]
        stamp = img.header.stamp.sec * 1_000_000_000 + img.header.stamp.nanosec
        assert stamp in {r.stamp_ns for r in published} | {3_000_000_000}
        array, encoding = message_to_array(img)
        assert array.shape == (480, 640) and encoding == 'mono8'
        info = Camera.from_camera_info(ros.infos[0])
        np.testing.assert_allclose(info.K, cam.camera.K)
        assert ros.infos[0].header.frame_id == img.header.frame_id
    finally:
        ros.close()


@pytest.mark.ros
def test_the_node_s_poses_are_timed_from_the_rendering_on_the_wall_clock():
    """Each pose back from the node gives the wall time since its frame's rendering began."""
    from geometry_msgs.msg import PoseStamped
    from helipad_pose.ros.stamps import ns_to_stamp

    ros = _Listener()
    try:
        cam = SimCamera(ros.node, RenderedView(World(Pad())), rate_hz=10.0)
        cam.node_correction_ns = 5_000_000        # the node's stamp_offset_s: 5 ms
        pub = ros.node.create_publisher(PoseStamped, 'landing_pad/pose', 10)
        ros.spin_until(lambda: pub.get_subscription_count() > 0, 5.0)
        records = [cam.step(pose(t=0.1 * k, stamp_ns=1_000_000_000 + 100_000_000 * k))
                   for k in range(6)]
        assert cam.stats.pose_ms() is None
        started = time.perf_counter()
        for rec in records:
            msg = PoseStamped()
            msg.header.stamp.sec, msg.header.stamp.nanosec = ns_to_stamp(rec.output_ns)
            pub.publish(msg)
        assert ros.spin_until(lambda: len(cam.stats.pose_wall_ms) == 6)
        waited_ms = (time.perf_counter() - started) * 1e3
        assert sorted(cam.detections()) == [r.stamp_ns for r in records]
        # From each frame's rendering: at least its own rendering, at most the whole test.
        assert all(r.render_ms <= ms for r, ms in zip(records, cam.stats.pose_wall_ms))
        assert cam.stats.pose_ms() <= sum(r.render_ms for r in records) + waited_ms
    finally:
        ros.close()
