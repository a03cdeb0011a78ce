# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""helipad_pose_node in-process: real rclpy executors, rendered images with exact truth."""

import math
from pathlib import Path
import resource
import time

import cv2
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PoseStamped, PoseWithCovarianceStamped
from helipad_pose import Camera, Extrinsics, HelipadError
from helipad_pose.core.evaluation import orientation_error_deg
from helipad_pose.core.frames import matrix_from_quaternion
from helipad_pose.ros.node import HelipadPoseNode
from helipad_pose.tools.render import Imaging, look_at_pose, render, Scene
import numpy as np
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.qos import qos_profile_sensor_data, ReliabilityPolicy
from sensor_msgs.msg import CameraInfo, CompressedImage, Image


pytestmark = pytest.mark.ros

CAMERA = Camera.from_intrinsics(520.0, 520.0, 319.5, 239.5, 640, 480)
R_TRUE, T_TRUE = look_at_pose(14.0, 25.0, 15.0, roll_deg=5.0, offset=(0.05, 0.02))
FRAME = render(CAMERA, R_TRUE, T_TRUE, Scene(),
               Imaging(blur_sigma=0.7, noise_sigma=2, colour=True), seed=3)
EMPTY = render(CAMERA, R_TRUE, T_TRUE, Scene(show_h=False), Imaging(noise_sigma=2), seed=4)


def info_msg(camera=CAMERA, frame_id='camera_optical', stamp=(0, 0)):
    m = CameraInfo()
    m.header.frame_id = frame_id
    m.header.stamp.sec, m.header.stamp.nanosec = stamp
    m.width, m.height = camera.width, camera.height
    m.k = [float(v) for v in camera.K.ravel()]
    m.d = [float(v) for v in camera.D]
    m.distortion_model = camera.distortion_model
    m.r = [1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0]
    m.p = [float(v) for v in np.hstack([camera.K, np.zeros((3, 1))]).ravel()]
    return m


def image_msg(array, encoding, stamp=(100, 250_000_000), pad=0, big_endian=False,
              frame_id='camera_optical'):
    m = Image()
    m.header.frame_id = frame_id
    m.header.stamp.sec, m.header.stamp.nanosec = stamp
    m.height, m.width = array.shape[:2]
    m.encoding = encoding
    arr = array.astype(array.dtype.newbyteorder('>')) if big_endian else array
    rows = np.ascontiguousarray(arr).reshape(m.height, -1).view(np.uint8)
    step = rows.shape[1] + pad
    buf = np.zeros((m.height, step), np.uint8)
    buf[:, :rows.shape[1]] = rows
    # A real sensor's pictures differ (noise); the node refuses a picture it has already seen
    # as a frozen driver's repeat. The stamp in the corner makes each message a new picture.
    buf[0, :8] = np.frombuffer((stamp[0] * 1_000_000_000 + stamp[1]).to_bytes(8, 'little'),
                               np.uint8)
    m.step = step
    m.is_bigendian = int(big_endian)
    m.data = buf.tobytes()
    return m


class Harness:
    """The node under test plus a peer node that publishes and records, in one context."""

    def __init__(self, overrides=()):
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx)
        self.node = HelipadPoseNode(context=self.ctx, parameter_overrides=list(overrides))
        self.peer = rclpy.create_node('peer', context=self.ctx)
        self.img_pub = self.peer.create_publisher(Image, 'image', qos_profile_sensor_data)
        self.info_pub = self.peer.create_publisher(CameraInfo, 'camera_info',
                                                   qos_profile_sensor_data)
        self.poses, self.covs, self.cam_poses, self.diags, self.debug = [], [], [], [], []
        self.peer.create_subscription(PoseStamped, 'landing_pad/pose', self.poses.append, 10)
        self.peer.create_subscription(PoseWithCovarianceStamped,
                                      'landing_pad/pose_with_covariance', self.covs.append, 10)
        self.peer.create_subscription(PoseStamped, 'landing_pad/camera_pose',
                                      self.cam_poses.append, 10)
        self.peer.create_subscription(DiagnosticArray, '/diagnostics', self.diags.append, 10)
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        self.executor.add_node(self.peer)

    def spin_until(self, cond, timeout=20.0):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.02)
            if cond():
                return True
        return False

    def connect(self):
        assert self.spin_until(lambda: self.img_pub.get_subscription_count() > 0
                               and self.node.pose_pub.get_subscription_count() > 0, 15.0)

    def send(self, image, info=True):
        if info:
            self.send_info(info if isinstance(info, CameraInfo) else info_msg())
        self.img_pub.publish(image)

    def send_info(self, msg):
        """Publish a calibration until the node has it (best-effort delivery)."""
        deadline = time.monotonic() + 20.0
        while time.monotonic() < deadline:
            self.info_pub.publish(msg)
            if self.spin_until(lambda: self.node._infos.has(msg), 0.2):
                return
        raise AssertionError('the node did not receive the camera_info')

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()
        self.peer.destroy_node()
        rclpy.shutdown(context=self.ctx)


@pytest.fixture
def harness(request):
    h = Harness(getattr(request, 'param', ()))
    h.connect()
    yield h
    h.close()


def _check_vehicle_pose(msg, ext, R_true=R_TRUE, t_true=T_TRUE, tol=0.01):
    R_v, t_v = ext.pose_to_vehicle(R_true, t_true)
    p = msg.pose.position
    got = np.array([p.x, p.y, p.z])
    assert np.linalg.norm(got - t_v) < tol * np.linalg.norm(t_true)
    o = msg.pose.orientation
    R = matrix_from_quaternion([o.x, o.y, o.z, o.w])
    assert orientation_error_deg(R, R_v) < 0.7


@pytest.mark.parametrize('rpy, translation', [
    ((0.0, math.pi / 2, 0.0), (0.12, -0.03, -0.08)),     # down-looking, under the nose
    ((0.05, 0.6, -0.2), (0.30, 0.05, 0.10)),             # forward, tilted 34° down
], ids=['down-looking', 'forward-tilted'])
def test_pose_in_vehicle_frame(rpy, translation):
    h = Harness([Parameter('camera.rpy', value=list(rpy)),
                 Parameter('camera.translation', value=list(translation)),
                 Parameter('vehicle_frame', value='base_link')])
    try:
        h.connect()
        h.send(image_msg(FRAME.image, 'bgr8', stamp=(1234, 500)))
        assert h.spin_until(lambda: h.poses and h.covs and h.cam_poses)
        ext = Extrinsics.from_rpy(translation, *rpy)
        pose = h.poses[0]
        assert pose.header.frame_id == 'base_link'
        assert (pose.header.stamp.sec, pose.header.stamp.nanosec) == (1234, 500)
        _check_vehicle_pose(pose, ext)
        cam = h.cam_poses[0]
        assert cam.header.frame_id == 'camera_optical'
        _check_vehicle_pose(cam, Extrinsics.identity())
        cov = np.array(h.covs[0].pose.covariance).reshape(6, 6)
        assert h.covs[0].header.stamp == pose.header.stamp
        assert np.allclose(cov, cov.T) and np.all(np.linalg.eigvalsh(cov) > 0)
        # Depth along the optical axis is the least certain direction; in the vehicle frame it
        # lies along the camera's optical axis.
        axis = ext.rotation[:, 2]
        assert axis @ cov[:3, :3] @ axis > 0.5 * np.max(np.linalg.eigvalsh(cov[:3, :3]))
    finally:
        h.close()


def test_a_printed_h_of_4_9_cm_by_its_parameters(small_h_views):
    """Give the pose of a 4.9 cm H (45-125 px, 0.2-0.6 m away) once the marker is set to it.

    Set one by one at runtime, strokes first: each step is a consistent H.
    """
    marker, camera, views = small_h_views
    h = Harness()
    try:
        for name in ('stroke', 'crossbar', 'width', 'height'):
            res = h.node.set_parameters([Parameter(f'marker.{name}',
                                                   value=float(getattr(marker, name)))])
            assert res[0].successful, (name, res[0].reason)
        h.connect()
        h.send_info(info_msg(camera))
        for k, view in enumerate(views):
            # A second apart: each frame searched afresh, not tracked from the one before.
            h.send(image_msg(view.image, 'bgr8', stamp=(100 + k, 0)), info=False)
            assert h.spin_until(lambda: len(h.cam_poses) > k), h.node.stats.last_rejection
            _check_vehicle_pose(h.cam_poses[k], Extrinsics.identity(), view.rotation,
                                view.translation, tol=0.005)
    finally:
        h.close()


def _encoded(encoding):
    bgr = FRAME.image
    gray = cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY)
    return {
        'mono8': gray, 'mono16': gray.astype(np.uint16) * 257, 'bgr8': bgr,
        'rgb8': bgr[..., ::-1].copy(), 'bgra8': cv2.cvtColor(bgr, cv2.COLOR_BGR2BGRA),
        'rgba8': cv2.cvtColor(bgr, cv2.COLOR_BGR2RGBA),
        'bayer_rggb8': _bayer(bgr, 'rggb'), 'bayer_bggr8': _bayer(bgr, 'bggr'),
        'uyvy': np.stack([np.full_like(gray, 128), gray], axis=2),
        'yuyv': np.stack([gray, np.full_like(gray, 128)], axis=2),
    }[encoding]


def _bayer(bgr, pattern):
    b, g, r = bgr[..., 0], bgr[..., 1], bgr[..., 2]
    chan = {'r': r, 'g': g, 'b': b}
    out = np.empty(bgr.shape[:2], np.uint8)
    for k, (dy, dx) in enumerate(((0, 0), (0, 1), (1, 0), (1, 1))):
        out[dy::2, dx::2] = chan[pattern[k]][dy::2, dx::2]
    return out


@pytest.mark.parametrize('encoding, pad, big_endian', [
    ('mono8', 0, False), ('mono8', 7, False), ('mono16', 0, False), ('mono16', 4, True),
    ('bgr8', 5, False), ('rgb8', 0, False), ('bgra8', 0, False), ('rgba8', 12, False),
    ('bayer_rggb8', 0, False), ('bayer_bggr8', 3, False), ('uyvy', 0, False),
    ('yuyv', 2, False)])
def test_every_encoding_and_padding(harness, encoding, pad, big_endian):
    harness.send(image_msg(_encoded(encoding), encoding, pad=pad, big_endian=big_endian))
    assert harness.spin_until(lambda: harness.poses and harness.cam_poses), \
        harness.node.stats.last_rejection
    _check_vehicle_pose(harness.cam_poses[0], Extrinsics.identity())


def _diag(h):
    assert h.spin_until(lambda: h.diags, 15.0)
    st = h.diags[-1].status[0]
    return st, {kv.key: kv.value for kv in st.values}


def test_bad_input_is_rejected_and_the_node_survives(harness):
    h = harness

    def stamp_of(m):
        return m.header.stamp.sec

    # Each phase's frames have their own stamps (seconds 1, 2, 3, 10.., 20), and the checks
    # are on the stamps of the poses: on a busy machine a frame of one phase may still be in
    # the worker when the next phase starts (its late pose is not a bad frame's pose).
    # No camera_info yet.
    h.send(image_msg(FRAME.image, 'bgr8', stamp=(1, 0)), info=False)
    assert h.spin_until(lambda: h.node.stats.rejected >= 1, 30.0)
    assert 'no camera_info' in h.node.stats.last_rejection
    h.diags.clear()
    st, _ = _diag(h)
    assert st.level == DiagnosticStatus.ERROR
    # A zero focal length.
    bad_info = info_msg()
    bad_info.k = [0.0] * 9
    h.send(image_msg(FRAME.image, 'bgr8', stamp=(2, 0)), info=bad_info)
    # Three verdicts by now: the first image, the bad camera_info (on receipt), and the image
    # paired with it; waiting for two let that image be judged with the next calibration.
    assert h.spin_until(lambda: 'camera_info' in h.node.stats.last_rejection
                        and h.node.stats.rejected >= 3, 30.0)
    h.node._infos.clear()
    # Valid calibration again: a pose, before the bad frames.
    h.send(image_msg(FRAME.image, 'bgr8', stamp=(3, 0)), info=info_msg())
    assert h.spin_until(lambda: 3 in map(stamp_of, h.poses), 30.0)
    broken = []
    m = image_msg(FRAME.image, 'bgr8')
    m.data = m.data[:1000]                                     # truncated
    broken.append((m, 'truncated'))
    m = image_msg(FRAME.image, 'bgr8')
    m.step = 100                                               # step too small
    broken.append((m, 'step'))
    broken.append((image_msg(FRAME.image, 'hsv8'), 'unsupported'))
    m = image_msg(FRAME.image, 'bgr8')
    m.width = m.height = 0
    m.step = 0
    m.data = b''
    broken.append((m, 'zero size'))
    small = image_msg(cv2.resize(FRAME.image, (320, 240)), 'bgr8')
    broken.append((small, 'no camera_info for a 320x240'))
    for k, (msg, reason) in enumerate(broken):
        msg.header.stamp.sec = 10 + k
        before = h.node.stats.rejected
        h.img_pub.publish(msg)
        assert h.spin_until(lambda: h.node.stats.rejected > before, 30.0), reason
        assert reason in h.node.stats.last_rejection
    # Still alive: a good frame gives a pose; none of the bad ones gave one.
    h.img_pub.publish(image_msg(FRAME.image, 'bgr8', stamp=(20, 0)))
    assert h.spin_until(lambda: 20 in map(stamp_of, h.poses), 30.0)
    assert not {stamp_of(p) for p in h.poses} & set(range(10, 10 + len(broken)))
    h.diags.clear()
    _, values = _diag(h)
    assert int(values['rejected frames']) >= len(broken) + 2
    # Tracking state of the last frame (a whole H in view: not partial).
    assert values['tracking'] in ('full search', 'tracked', 're-verification')
    assert values['partial view'] == 'no' and values['locks dropped'] == '0'


def test_no_marker_publishes_nothing_and_diagnostics_say_so():
    h = Harness([Parameter('no_detection_warn_s', value=0.5)])
    try:
        h.connect()
        for k in range(3):
            before = len(h.node.stats.processed)
            h.send(image_msg(EMPTY.image, 'mono8', stamp=(10 + k, 0)))
            assert h.spin_until(lambda: len(h.node.stats.processed) > before, 30.0)
        assert not h.poses and not h.covs and not h.cam_poses
        # A report after no_detection_warn_s without a detection says so.
        h.diags.clear()
        assert h.spin_until(lambda: h.diags and h.diags[-1].status[0].level
                            == DiagnosticStatus.WARN, 10.0)
        st, values = _diag(h)
        assert st.level == DiagnosticStatus.WARN
        assert 'no detection' in st.message
        assert float(values['detection ratio']) == 0.0
        assert values['last rejection']
    finally:
        h.close()


def test_parameter_updates_at_runtime(harness):
    h = harness
    node = h.node
    res = node.set_parameters([Parameter('vehicle_frame', value='fmu_body'),
                               Parameter('camera.translation', value=[0.0, 0.0, -1.0])])
    assert all(r.successful for r in res)
    h.send(image_msg(FRAME.image, 'bgr8'))
    assert h.spin_until(lambda: h.poses)
    assert h.poses[0].header.frame_id == 'fmu_body'
    # Cross-parameter constraint: strokes wider than the H.
    res = node.set_parameters([Parameter('marker.stroke', value=1.2)])
    assert not res[0].successful and 'stroke' in res[0].reason
    res = node.set_parameters([Parameter('method', value='magic')])
    assert not res[0].successful and 'method' in res[0].reason
    res = node.set_parameters([Parameter('camera.quaternion', value=[0.0, 0.0, 0.0]),
                               Parameter('camera.rotation_format', value='quaternion')])
    assert not res[0].successful
    res = node.set_parameters([Parameter('qos_depth', value=3)])
    assert not res[0].successful                                   # read-only
    res = node.set_parameters([Parameter('max_reprojection_px', value=-1.0)])
    assert not res[0].successful
    assert node.get_parameter('marker.stroke').value == 0.4
    # Not ours: accepted.
    assert node.set_parameters([Parameter('use_sim_time', value=False)])[0].successful
    # A different marker takes effect on the next frame: the ICAO H is not a helideck H.
    res = node.set_parameters([Parameter('marker.height', value=4.0),
                               Parameter('marker.width', value=3.0),
                               Parameter('marker.stroke', value=0.75),
                               Parameter('marker.crossbar', value=0.75)])
    assert all(r.successful for r in res)
    n = len(h.poses)
    before = len(h.node.stats.processed)
    h.send(image_msg(FRAME.image, 'bgr8', stamp=(101, 0)))
    assert h.spin_until(lambda: len(h.node.stats.processed) > before, 30.0)
    h.spin_until(lambda: len(h.poses) > n, 0.3)   # a pose would be published before that
    assert len(h.poses) == n


@pytest.mark.slow
def test_sustained_60hz_load_keeps_latency_bounded():
    """Keep latency bounded and memory flat under 60 Hz of 640x480 for 10 s.

    The node keeps up or drops old frames.
    """
    h = Harness()
    try:
        h.connect()
        h.send(image_msg(FRAME.image, 'bgr8'))
        assert h.spin_until(lambda: h.poses)
        rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        t0 = time.monotonic()
        sent = 0
        while time.monotonic() - t0 < 10.0:
            sent += 1
            h.img_pub.publish(image_msg(FRAME.image, 'bgr8', stamp=(200 + sent, 0)))
            h.spin_until(lambda: False, 1 / 60)
        duration = time.monotonic() - t0
        st = h.node.stats
        # Every frame that reached the node is accounted for: processed (a pose) or dropped.
        assert h.spin_until(lambda: len(h.poses) + st.dropped >= st.received, 30.0)
        s = st.snapshot()
        processed = len(h.poses)
        assert processed >= 20                        # it did real work
        # No backlog: a frame waits at most for the one in progress, so the worst latency is
        # a few frames' processing time (measured in this run: the worker was busy all along),
        # not the seconds a queue would grow to over 10 s.
        per_frame_ms = 1e3 * duration / processed
        assert s['latency_ms_max'] < max(500.0, 6 * per_frame_ms), (s, per_frame_ms)
        rss1 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        assert (rss1 - rss0) < 150_000                # KiB: flat, no per-frame growth
        assert st.received + s['lost_in_dds'] + 5 >= sent * 0.5
    finally:
        h.close()


# ROS conventions (issue 12) -----------------------------------------------------------------

def _cam_pose_error(h, n=1):
    """(relative position error, orientation error deg) of the n-th camera-frame pose."""
    assert h.spin_until(lambda: len(h.cam_poses) >= n), h.node.stats.last_rejection
    msg = h.cam_poses[n - 1]
    p, o = msg.pose.position, msg.pose.orientation
    err = np.linalg.norm(np.array([p.x, p.y, p.z]) - T_TRUE) / np.linalg.norm(T_TRUE)
    return err, orientation_error_deg(matrix_from_quaternion([o.x, o.y, o.z, o.w]), R_TRUE)


def test_rectified_input_uses_P_and_no_distortion():
    """Use P and no distortion for image_rect when ``rectified`` is set.

    The camera_info has K and D of the raw lens and P of the rectified image: with
    ``rectified`` the pose is right; read as raw it is not.
    """
    lens = Camera.from_intrinsics(560.0, 558.0, 322.0, 238.0, 640, 480,
                                  D=[-0.28, 0.09, 0.0008, -0.0006, 0.0])
    info = info_msg(lens)
    info.p = [float(v) for v in np.hstack([CAMERA.K, np.zeros((3, 1))]).ravel()]  # P != K
    h = Harness([Parameter('rectified', value=True)])
    try:
        h.connect()
        h.send(image_msg(FRAME.image, 'bgr8', stamp=(50, 0)), info=info)
        err, rot = _cam_pose_error(h)
        assert err < 0.01 and rot < 0.7
        # The same image read as raw (K and D): the distortion is applied a second time.
        assert h.node.set_parameters([Parameter('rectified', value=False)])[0].successful
        before = len(h.node.stats.processed)
        h.send(image_msg(FRAME.image, 'bgr8', stamp=(51, 0)), info=info)
        assert h.spin_until(lambda: len(h.node.stats.processed) > before)
        h.spin_until(lambda: len(h.cam_poses) > 1, 0.5)
        assert len(h.cam_poses) == 1 or _cam_pose_error(h, 2)[0] > 0.03   # none, or wrong
    finally:
        h.close()


FULL = Camera.from_intrinsics(1040.0, 1040.0, 639.5, 479.5, 1280, 960)
FULL_DISTORTED = Camera.from_intrinsics(1040.0, 1036.0, 645.0, 470.0, 1280, 960,
                                        D=[-0.2, 0.05, 0.0005, -0.0004, 0.0])


def _full_resolution_view(camera):
    """Return the scene of FRAME rendered on the full 1280x960 sensor."""
    return render(camera, R_TRUE, T_TRUE, Scene(), Imaging(blur_sigma=1.2, noise_sigma=2,
                                                           colour=True), seed=3).image


@pytest.mark.parametrize('case', ['binning2', 'roi', 'roi-distorted'])
def test_binning_and_roi_give_the_right_pose(case):
    """Give the right pose for binned and cropped images.

    CameraInfo K/D/P describe the full sensor; a decimated or cropped image (what
    image_proc's crop_decimate sends) carries binning_x/y and roi.
    """
    camera = FULL_DISTORTED if case == 'roi-distorted' else FULL
    full = _full_resolution_view(camera)
    info = info_msg(camera)
    if case == 'binning2':
        image = cv2.resize(full, (640, 480), interpolation=cv2.INTER_AREA)   # 2x2 means
        info.binning_x = info.binning_y = 2
    else:
        square = np.array([[-2.0, -2.0], [2.0, -2.0], [2.0, 2.0], [-2.0, 2.0]])   # metres
        corners = camera.project((R_TRUE[:, :2] @ square.T).T + T_TRUE)
        x0, y0 = (np.maximum(corners.min(axis=0) - 60, 0)).astype(int)
        w, h_ = 720, 560
        assert x0 + w <= 1280 and y0 + h_ <= 960 and corners.max(axis=0)[0] < x0 + w
        image = np.ascontiguousarray(full[y0:y0 + h_, x0:x0 + w])
        info.roi.x_offset, info.roi.y_offset = int(x0), int(y0)
        info.roi.width, info.roi.height = w, h_
    h = Harness()
    try:
        h.connect()
        h.send(image_msg(image, 'bgr8', stamp=(60, 0)), info=info)
        err, rot = _cam_pose_error(h)
        assert err < 0.01 and rot < 0.7
    finally:
        h.close()


def test_image_is_paired_with_the_camera_info_of_its_stamp(harness):
    """Pair an image with the camera_info of its stamp, else the latest of its size.

    Two calibrations of one size: the image takes the one with its own stamp, not the
    latest; an image whose stamp has none takes the latest.
    """
    h = harness
    zoomed = Camera.from_intrinsics(572.0, 572.0, 319.5, 239.5, 640, 480)   # 10 % longer
    h.send_info(info_msg(CAMERA, stamp=(70, 0)))
    h.send_info(info_msg(zoomed, stamp=(71, 0)))                     # now the latest
    h.img_pub.publish(image_msg(FRAME.image, 'bgr8', stamp=(70, 0)))
    err, _ = _cam_pose_error(h)
    assert err < 0.01
    h.img_pub.publish(image_msg(FRAME.image, 'bgr8', stamp=(72, 0)))  # no info of its stamp
    assert h.spin_until(lambda: len(h.cam_poses) >= 2), h.node.stats.last_rejection
    z = h.cam_poses[1].pose.position.z
    assert z == pytest.approx(1.1 * T_TRUE[2], rel=0.01)              # the latest, zoomed


def test_camera_info_qos_can_be_overridden():
    name = 'qos_overrides./camera_info.subscription.reliability'
    h = Harness([Parameter(name, value='reliable')])
    try:
        infos = [i for i in h.node.get_subscriptions_info_by_topic('/camera_info')
                 if i.node_name == 'helipad_pose_node']
        assert len(infos) == 1
        assert infos[0].qos_profile.reliability == ReliabilityPolicy.RELIABLE
    finally:
        h.close()


# Hostile input (issue 10) -------------------------------------------------------------------

def test_compressed_image_declaring_40000x40000_is_refused_in_one_line():
    """Case 10: the declared size is read from the header before decoding; one line."""
    from test_image import _png_declaring
    h = Harness([Parameter('subscribe_compressed', value=True)])
    try:
        pub = h.peer.create_publisher(CompressedImage, 'image/compressed',
                                      qos_profile_sensor_data)
        assert h.spin_until(lambda: pub.get_subscription_count() > 0, 15.0)
        h.send_info(info_msg())
        msg = CompressedImage(format='png', data=_png_declaring(40000, 40000))
        msg.header.stamp.sec = 80
        before = h.node.stats.rejected
        pub.publish(msg)
        assert h.spin_until(lambda: h.node.stats.rejected > before, 15.0)
        reason = h.node.stats.last_rejection
        assert '40000x40000' in reason and 'internal error' not in reason
        assert '\n' not in reason and len(reason) < 160
        good = CompressedImage(format='png', data=cv2.imencode('.png', FRAME.image)[1].tobytes())
        good.header.stamp.sec = 81
        pub.publish(good)
        err, _ = _cam_pose_error(h)
        assert err < 0.01
    finally:
        h.close()


def test_camera_info_cache_is_bounded_and_messages_short(harness):
    """Bound the camera_info cache and keep texts short (issue 10 case 11).

    A peer cycling through 3000 image sizes costs little memory, and the rejection and
    diagnostics texts stay short.
    """
    import tracemalloc
    h = harness
    tracemalloc.start()
    try:
        base = tracemalloc.get_traced_memory()[0]
        for n in range(3000):
            cam = Camera.from_intrinsics(500.0, 500.0, 100.0, 80.0, 200 + n, 160 + n)
            h.node._on_camera_info(info_msg(cam))        # what the executor calls
        grown = tracemalloc.get_traced_memory()[0] - base
    finally:
        tracemalloc.stop()
    assert grown < 1_000_000, f'{grown} bytes for 3000 camera_info sizes'
    before = h.node.stats.rejected
    h.img_pub.publish(image_msg(FRAME.image, 'bgr8'))
    assert h.spin_until(lambda: h.node.stats.rejected > before, 15.0)
    assert 'no camera_info for a 640x480' in h.node.stats.last_rejection
    assert len(h.node.stats.last_rejection) < 160
    h.diags.clear()
    _, values = _diag(h)
    assert max(len(v) for v in values.values()) < 160


# Stamps in the past (their own 30 Hz clock), allowed by max_stamp_lag_s: the loss is judged.
@pytest.mark.parametrize('harness', [[Parameter('max_stamp_lag_s', value=60.0)]], indirect=True)
def test_frames_lost_before_the_node_are_counted(harness):
    """Count frames lost before the node (issue 10 case 12).

    Frames that never reach the callback show as gaps in the header stamps of a 30 Hz
    camera: diagnostics say received vs expected.
    """
    h = harness
    h.send_info(info_msg())
    sent = [i for i in range(44) if i % 3 != 2]          # every third frame lost upstream
    start = time.time_ns() - 30 * 10**9                  # 30 s ago, on the node's clock
    for i in sent:
        before = h.node.stats.received
        stamp = divmod(start + round(i * 1e9 / 30), 10**9)
        for _ in range(20):                              # best effort: until it arrives
            h.img_pub.publish(image_msg(FRAME.image, 'bgr8', stamp=stamp))
            if h.spin_until(lambda: h.node.stats.received > before, 0.25):
                break
    s = h.node.stats.snapshot()
    assert s['received'] == len(sent) == 30
    assert s['lost_upstream'] == 44 - 30
    assert s['frame_period_ms'] == pytest.approx(1000 / 30, rel=1e-6)
    assert (s['received_window'], s['expected_window']) == (30, 44)
    h.diags.clear()
    st, values = _diag(h)
    assert values['frames lost before the node (from stamp gaps)'] == '14'
    received, expected = (int(v) for v in
                          values['frames received / expected (last 5 s)'].split(' / '))
    assert expected - received == 14
    assert st.level == DiagnosticStatus.WARN and 'lost before the node' in st.message


def test_camera_info_inserts_race_with_the_worker(harness):
    """Store camera_info safely while the worker reads it (issue 10 case 18).

    The executor thread stores camera_info while the worker pairs an image with it. Before,
    the worker iterated the dict being inserted into ('dictionary changed size during
    iteration', reported as an internal error).
    """
    import sys
    import threading

    from helipad_pose.ros import node as node_module
    h = harness
    odd = image_msg(np.zeros((48, 64), np.uint8), 'mono8')            # a size never calibrated
    stop, errors = threading.Event(), []

    def insert():
        n = 0
        while not stop.is_set():
            h.node._on_camera_info(info_msg(Camera.from_intrinsics(
                500.0, 500.0, 100.0, 80.0, 200 + n % 4000, 160)))
            n += 1

    old = sys.getswitchinterval()
    sys.setswitchinterval(1e-5)
    th = threading.Thread(target=insert)
    th.start()
    try:
        deadline = time.monotonic() + 3.0
        while time.monotonic() < deadline and not errors:
            try:
                h.node._process(node_module._Frame(odd, time.monotonic(), 0))
            except HelipadError:
                pass
            except Exception as err:  # noqa: BLE001 - what the test looks for
                errors.append(err)
    finally:
        stop.set()
        th.join()
        sys.setswitchinterval(old)
    assert not errors, errors[0]


@pytest.mark.slow
def test_large_images_across_processes_are_delivered():
    """Deliver large images across processes (issue 10 case 13).

    With the shipped Fast DDS profile and the default qos_depth, 640x480 bgr8 at 30 Hz from
    another process reaches the node (the Jazzy defaults lost most of them). Both sides run
    as their own processes, since Fast DDS reads the profile once per process.
    """
    import importlib
    import sys
    import xml.etree.ElementTree as ET
    root = Path(__file__).resolve().parents[1]
    profile = root / 'config' / 'fastdds_large_images.xml'
    segment = ET.parse(profile).getroot().find('.//{*}segment_size')
    assert int(segment.text) >= 32 * 2**20
    sys.path.insert(0, str(root / 'bench'))
    try:
        bench = importlib.import_module('node_benchmark')
    finally:
        sys.path.remove(str(root / 'bench'))
    from helipad_pose.core.params import NODE_PARAMS
    assert bench.SETUPS[bench.RECOMMENDED] == (profile, NODE_PARAMS['qos_depth'].default)
    r = bench.cross_process((640, 480), 30.0, 3.0, bench.RECOMMENDED)
    assert r['sent'] >= 60
    assert r['node_received'] >= 0.8 * r['sent'], r
