"""helipad_pose_node in-process: real rclpy executors, rendered images with exact truth."""

import math
import resource
import time
from pathlib import Path

import cv2
import numpy as np
import pytest
import rclpy
import yaml
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PoseStamped, PoseWithCovarianceStamped
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import CameraInfo, Image

from helipad_pose import Camera, Extrinsics
from helipad_pose.core.evaluation import orientation_error_deg
from helipad_pose.core.frames import matrix_from_quaternion
from helipad_pose.ros.node import HelipadPoseNode
from helipad_pose.tools.render import Imaging, Scene, look_at_pose, render

CAMERA = Camera.from_intrinsics(520.0, 520.0, 319.5, 239.5, 640, 480)
R_TRUE, T_TRUE = look_at_pose(14.0, 25.0, 15.0, roll_deg=5.0, offset=(0.05, 0.02))
FRAME = render(CAMERA, R_TRUE, T_TRUE, Scene(), Imaging(blur_sigma=0.7, noise_sigma=2,
                                                       colour=True), seed=3)
EMPTY = render(CAMERA, R_TRUE, T_TRUE, Scene(show_h=False), Imaging(noise_sigma=2), seed=4)


def info_msg(camera=CAMERA, frame_id='camera_optical'):
    m = CameraInfo()
    m.header.frame_id = frame_id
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

    def spin_until(self, cond, timeout=10.0):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.02)
            if cond():
                return True
        return False

    def connect(self):
        assert self.spin_until(lambda: self.img_pub.get_subscription_count() > 0
                               and self.node.pose_pub.get_subscription_count() > 0, 5.0)

    def send(self, image, info=True):
        if info:
            msg = info if isinstance(info, CameraInfo) else info_msg()
            key = (msg.width, msg.height)
            deadline = time.monotonic() + 5.0
            # Best-effort delivery: repeat the calibration until the node has it.
            while time.monotonic() < deadline:
                self.info_pub.publish(msg)
                if self.spin_until(lambda: key in self.node._info
                                   and list(self.node._info[key][0].k) == list(msg.k), 0.2):
                    break
        self.img_pub.publish(image)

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
    assert h.spin_until(lambda: h.diags, 3.0)
    st = h.diags[-1].status[0]
    return st, {kv.key: kv.value for kv in st.values}


def test_bad_input_is_rejected_and_the_node_survives(harness):
    h = harness
    good = image_msg(FRAME.image, 'bgr8')
    # No camera_info yet.
    h.send(good, info=False)
    h.spin_until(lambda: h.node.stats.rejected >= 1, 3.0)
    assert 'no camera_info' in h.node.stats.last_rejection
    h.diags.clear()
    st, _ = _diag(h)
    assert st.level == DiagnosticStatus.ERROR
    # A zero focal length.
    bad_info = info_msg()
    bad_info.k = [0.0] * 9
    h.send(good, info=bad_info)
    h.spin_until(lambda: 'camera_info' in h.node.stats.last_rejection
                 and h.node.stats.rejected >= 2, 3.0)
    h.node._info.clear()
    h.send(good, info=info_msg())   # valid calibration again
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
    for msg, reason in broken:
        before = h.node.stats.rejected
        h.img_pub.publish(msg)
        assert h.spin_until(lambda: h.node.stats.rejected > before, 3.0), reason
        assert reason in h.node.stats.last_rejection
    assert not h.poses
    # Still alive: a good frame gives a pose.
    h.img_pub.publish(good)
    assert h.spin_until(lambda: h.poses)
    h.diags.clear()
    _, values = _diag(h)
    assert int(values['rejected frames']) >= len(broken) + 2


def test_no_marker_publishes_nothing_and_diagnostics_say_so():
    h = Harness([Parameter('no_detection_warn_s', value=0.5)])
    try:
        h.connect()
        for k in range(3):
            h.send(image_msg(EMPTY.image, 'mono8', stamp=(10 + k, 0)))
            h.spin_until(lambda: False, 0.3)
        assert h.spin_until(lambda: len(h.node.stats.processed) >= 1, 3.0)
        h.spin_until(lambda: False, 0.6)
        assert not h.poses and not h.covs and not h.cam_poses
        h.diags.clear()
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
    h.send(image_msg(FRAME.image, 'bgr8', stamp=(101, 0)))
    h.spin_until(lambda: len(h.node.stats.processed) >= 2, 3.0)
    h.spin_until(lambda: False, 0.3)
    assert len(h.poses) == n


def test_sustained_60hz_load_keeps_latency_bounded():
    """60 Hz of 640x480 for 10 s: the node keeps up or drops old frames; latency stays
    bounded and memory flat."""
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
        h.spin_until(lambda: False, 0.5)
        s = h.node.stats.snapshot()
        processed = len(h.poses)
        assert processed > 60                         # it did real work
        assert s['latency_ms_max'] < 500.0            # no backlog
        rss1 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        assert (rss1 - rss0) < 150_000                # KiB: flat, no per-frame growth
        assert processed + h.node.stats.dropped + 5 >= sent * 0.5
    finally:
        h.close()
