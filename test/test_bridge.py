"""mavlink_bridge against a real pymavlink peer acting as the autopilot, over UDP loopback."""

import math
import os
import socket
import time

import numpy as np
import pytest
import rclpy
from geometry_msgs.msg import PoseStamped
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter

os.environ.setdefault('MAVLINK20', '1')
from pymavlink import mavutil  # noqa: E402

from helipad_pose.ros.bridge import MavlinkBridge, load_signing_key  # noqa: E402
from helipad_pose.core.frames import matrix_from_rpy, quaternion_from_matrix  # noqa: E402

mavlink = mavutil.mavlink


def free_port():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


class Autopilot:
    """A pymavlink peer playing the autopilot: heartbeats, optional vehicle state."""

    def __init__(self, port, key=None):
        self.conn = mavutil.mavlink_connection(f'udpin:127.0.0.1:{port}', source_system=1,
                                               source_component=1, dialect='common')
        if key is not None:
            self.conn.setup_signing(key, sign_outgoing=True)
        self.received = []
        self.boot = time.monotonic()

    def heartbeat(self):
        self.conn.mav.heartbeat_send(mavlink.MAV_TYPE_QUADROTOR,
                                     mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 0,
                                     mavlink.MAV_STATE_ACTIVE)

    def state(self, pos, rpy):
        t = int((time.monotonic() - self.boot) * 1000)
        self.conn.mav.local_position_ned_send(t, *pos, 0.0, 0.0, 0.0)
        x, y, z, w = quaternion_from_matrix(matrix_from_rpy(*rpy))
        self.conn.mav.attitude_quaternion_send(t, w, x, y, z, 0.0, 0.0, 0.0)

    def poll(self):
        while True:
            m = self.conn.recv_match(blocking=False)
            if m is None:
                return
            if m.get_type() != 'BAD_DATA':
                self.received.append(m)

    def of_type(self, kind):
        return [m for m in self.received if m.get_type() == kind]

    def close(self):
        self.conn.close()


class Rig:
    def __init__(self, overrides, autopilot=True, key=None):
        self.port = free_port()
        self.ap = Autopilot(self.port, key) if autopilot else None
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx)
        params = [Parameter('connection', value=f'udpout:127.0.0.1:{self.port}')]
        params += [Parameter(k, value=v) for k, v in overrides.items()]
        self.bridge = MavlinkBridge(context=self.ctx, parameter_overrides=params)
        self.peer = rclpy.create_node('pose_source', context=self.ctx)
        self.pub = self.peer.create_publisher(PoseStamped, 'landing_pad/pose', 10)
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.bridge)
        self.ex.add_node(self.peer)

    def spin(self, seconds, until=None, state=None):
        end = time.monotonic() + seconds
        next_hb = 0.0
        while time.monotonic() < end:
            self.ex.spin_once(timeout_sec=0.01)
            if self.ap is not None:
                self.ap.poll()
                if time.monotonic() > next_hb and self.ap.of_type('HEARTBEAT'):
                    self.ap.heartbeat()   # udpin can answer once it has heard the bridge
                    if state is not None:
                        self.ap.state(*state)
                    next_hb = time.monotonic() + (0.02 if state is not None else 0.5)
            if until is not None and until():
                return True
        return False

    def linked(self):
        assert self.spin(5.0, until=self.bridge.link_up), 'bridge never heard the autopilot'

    def pose(self, p_flu, yaw=0.3, age=0.0):
        m = PoseStamped()
        m.header.frame_id = 'base_link'
        stamp = self.bridge.get_clock().now().nanoseconds - int(age * 1e9)
        m.header.stamp.sec, m.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
        m.pose.position.x, m.pose.position.y, m.pose.position.z = p_flu
        q = quaternion_from_matrix(matrix_from_rpy(0.0, 0.0, yaw))
        (m.pose.orientation.x, m.pose.orientation.y, m.pose.orientation.z,
         m.pose.orientation.w) = q
        self.pub.publish(m)
        return stamp

    def close(self):
        self.ex.shutdown()
        self.bridge.destroy_node()
        self.peer.destroy_node()
        rclpy.shutdown(context=self.ctx)
        if self.ap is not None:
            self.ap.close()


@pytest.fixture
def rig(request):
    r = Rig(getattr(request, 'param', {}))
    yield r
    r.close()


P_FLU = (6.0, -1.5, -9.0)   # ahead, right, below


def _wait_target(rig, n=1, state=None):
    assert rig.spin(5.0, until=lambda: len(rig.ap.of_type('LANDING_TARGET')) >= n, state=state)
    return rig.ap.of_type('LANDING_TARGET')[-1]


@pytest.mark.parametrize('rig', [{'profile': 'ardupilot_body_frd', 'target_num': 2}],
                         indirect=True)
def test_ardupilot_body_frd_over_the_link(rig):
    rig.linked()
    hb = rig.ap.of_type('HEARTBEAT')[0]
    assert hb.type == mavlink.MAV_TYPE_ONBOARD_CONTROLLER
    assert hb.get_srcSystem() == 1 and hb.get_srcComponent() == 191
    stamp = rig.pose(P_FLU)
    m = _wait_target(rig)
    assert m.frame == mavlink.MAV_FRAME_BODY_FRD and m.position_valid == 1
    assert (m.x, m.y, m.z) == pytest.approx((6.0, 1.5, 9.0), abs=1e-5)
    assert m.distance == pytest.approx(math.sqrt(36 + 2.25 + 81), rel=1e-6)
    assert m.time_usec == pytest.approx(stamp / 1000, abs=1)
    assert m.target_num == 2 and m.type == mavlink.LANDING_TARGET_TYPE_VISION_FIDUCIAL
    assert m.angle_x == pytest.approx(math.atan2(1.5, 9.0), abs=1e-6)
    assert m.angle_y == pytest.approx(math.atan2(-6.0, 9.0), abs=1e-6)
    assert m.get_srcComponent() == 191


@pytest.mark.parametrize('rig', [{'profile': 'ardupilot_angles'}], indirect=True)
def test_ardupilot_angles_over_the_link(rig):
    rig.linked()
    rig.pose(P_FLU)
    m = _wait_target(rig)
    assert m.position_valid == 0 and m.frame == mavlink.MAV_FRAME_BODY_FRD
    los = np.array([-math.tan(m.angle_y), math.tan(m.angle_x), 1.0])
    np.testing.assert_allclose(los / np.linalg.norm(los),
                               np.array([6.0, 1.5, 9.0]) / np.linalg.norm([6.0, 1.5, 9.0]),
                               atol=1e-6)


@pytest.mark.parametrize('rig', [{'profile': 'px4_angles'}], indirect=True)
def test_px4_angles_over_the_link(rig):
    rig.linked()
    rig.pose(P_FLU)
    m = _wait_target(rig)
    assert m.position_valid == 0
    assert m.angle_x == pytest.approx(1.5 / 9.0, abs=1e-7)
    assert m.angle_y == pytest.approx(-6.0 / 9.0, abs=1e-7)


@pytest.mark.parametrize('rig', [{'profile': 'px4_local_ned'}], indirect=True)
def test_px4_local_ned_composes_the_vehicle_state(rig):
    state = ((20.0, 5.0, -9.0), (0.0, 0.0, math.pi / 2))   # 9 m up, facing east
    assert rig.spin(5.0, until=rig.bridge.link_up, state=state)
    # The bridge asked for the two streams it needs.
    cmds = [c for c in rig.ap.of_type('COMMAND_LONG')
            if c.command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL]
    assert sorted(int(c.param1) for c in cmds) == [31, 32]
    rig.spin(0.5, state=state)      # some state history
    rig.pose(P_FLU)
    m = _wait_target(rig, state=state)
    assert m.frame == mavlink.MAV_FRAME_LOCAL_NED and m.position_valid == 1
    # 6 m ahead (east), 1.5 m right (south), 9 m below: on the ground.
    assert (m.x, m.y, m.z) == pytest.approx((20.0 - 1.5, 5.0 + 6.0, 0.0), abs=1e-3)


@pytest.mark.parametrize('rig', [{'max_age_s': 0.2, 'max_rate_hz': 5.0}], indirect=True)
def test_stale_poses_and_rate_limit(rig):
    rig.linked()
    rig.pose(P_FLU, age=1.0)                 # too old
    rig.spin(0.5)
    assert not rig.ap.of_type('LANDING_TARGET')
    assert rig.bridge.counts['stale'] == 1
    t0 = time.monotonic()
    while time.monotonic() - t0 < 2.0:       # 50 Hz of fresh poses for 2 s
        rig.pose(P_FLU)
        rig.spin(0.02)
    rig.spin(0.3)
    n = len(rig.ap.of_type('LANDING_TARGET'))
    assert 6 <= n <= 12                      # 5 Hz for 2 s
    assert rig.bridge.counts['rate_limited'] > 50
    # No detections: heartbeats go on, targets stop.
    rig.spin(2.0)
    assert len(rig.ap.of_type('LANDING_TARGET')) == n
    assert len(rig.ap.of_type('HEARTBEAT')) >= 3


def test_signing_on_both_ends():
    key = load_signing_key('correct horse battery staple', '')
    rig = Rig({'signing.key': 'correct horse battery staple'}, key=key)
    try:
        rig.linked()
        rig.pose(P_FLU)
        m = _wait_target(rig)
        assert m._signed
        assert rig.ap.conn.mav.signing.goodsig_count > 0
    finally:
        rig.close()
    # An autopilot that does not sign is not listened to.
    rig = Rig({'signing.key': 'correct horse battery staple'})
    try:
        assert not rig.spin(3.0, until=rig.bridge.link_up)
    finally:
        rig.close()


def test_peer_disappears_and_comes_back(rig):
    rig.linked()
    rig.ap.close()
    rig.ap = None
    rig.spin(4.0)
    assert not rig.bridge.link_up()
    rig.ap = Autopilot(rig.port)
    assert rig.spin(6.0, until=rig.bridge.link_up)
    rig.pose(P_FLU)
    _wait_target(rig)


def test_garbage_inbound_is_ignored(rig):
    rig.linked()
    # Find the bridge's source port from a heartbeat, then spray bytes at it.
    addr = next(iter(rig.ap.conn.clients))
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        rng = np.random.default_rng(0)
        for _ in range(50):
            s.sendto(rng.integers(0, 256, 64).astype(np.uint8).tobytes(), addr)
    rig.spin(1.0)
    assert rig.bridge.counts['bad_inbound'] > 0
    rig.pose(P_FLU)
    _wait_target(rig)


def test_unopenable_serial_device_keeps_the_node_up():
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = MavlinkBridge(context=ctx, parameter_overrides=[
        Parameter('connection', value='/dev/ttyDOES_NOT_EXIST0'),
        Parameter('baud', value=921600)])
    try:
        diags = []
        from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
        peer = rclpy.create_node('diag_listener', context=ctx)
        peer.create_subscription(DiagnosticArray, '/diagnostics', diags.append, 10)
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(node)
        ex.add_node(peer)
        end = time.monotonic() + 3.0
        while time.monotonic() < end and not diags:
            ex.spin_once(timeout_sec=0.05)
        assert node.counts['link_errors'] >= 1
        assert diags and diags[-1].status[0].level == DiagnosticStatus.ERROR
        assert 'link down' in diags[-1].status[0].message
        # Still accepts parameter changes and stays alive.
        assert node.set_parameters([Parameter('max_rate_hz', value=10.0)])[0].successful
        assert not node.set_parameters([Parameter('profile', value='inav')])[0].successful
        ex.shutdown()
        peer.destroy_node()
    finally:
        node.destroy_node()
        rclpy.shutdown(context=ctx)


def test_signing_key_forms(tmp_path):
    hexkey = 'ab' * 32
    assert load_signing_key(hexkey, '') == bytes.fromhex(hexkey)
    assert len(load_signing_key('a passphrase', '')) == 32
    f = tmp_path / 'key.bin'
    f.write_bytes(bytes(range(32)))
    assert load_signing_key('', str(f)) == bytes(range(32))
    assert load_signing_key('', '') is None
    with pytest.raises(ValueError):
        load_signing_key('', str(tmp_path / 'missing'))


def test_whole_chain_image_to_autopilot():
    """Rendered image -> helipad_pose_node -> mavlink_bridge -> the autopilot decodes a target
    within tolerance of the ground truth."""
    from rclpy.qos import qos_profile_sensor_data
    from sensor_msgs.msg import CameraInfo, Image

    from helipad_pose import Extrinsics
    from helipad_pose.ros.node import HelipadPoseNode
    from test_node import FRAME, R_TRUE, T_TRUE, image_msg, info_msg

    rpy, trans = (0.0, math.pi / 2, 0.0), (0.1, 0.0, -0.1)
    rig = Rig({'profile': 'ardupilot_body_frd'})
    node = HelipadPoseNode(context=rig.ctx, parameter_overrides=[
        Parameter('camera.rpy', value=list(rpy)),
        Parameter('camera.translation', value=list(trans))])
    rig.ex.add_node(node)
    img_pub = rig.peer.create_publisher(Image, 'image', qos_profile_sensor_data)
    info_pub = rig.peer.create_publisher(CameraInfo, 'camera_info', qos_profile_sensor_data)
    try:
        rig.linked()
        end = time.monotonic() + 10.0
        while time.monotonic() < end and not rig.ap.of_type('LANDING_TARGET'):
            info_pub.publish(info_msg())
            stamp = rig.bridge.get_clock().now().nanoseconds
            img_pub.publish(image_msg(FRAME.image, 'bgr8', stamp=divmod(stamp, 1_000_000_000)))
            rig.spin(0.2)
        targets = rig.ap.of_type('LANDING_TARGET')
        assert targets, node.stats.last_rejection
        m = targets[0]
        _, t_vehicle = Extrinsics.from_rpy(trans, *rpy).pose_to_vehicle(R_TRUE, T_TRUE)
        truth_frd = t_vehicle * np.array([1.0, -1.0, -1.0])
        got = np.array([m.x, m.y, m.z])
        assert np.linalg.norm(got - truth_frd) < 0.01 * np.linalg.norm(truth_frd)
        assert m.distance == pytest.approx(np.linalg.norm(got), rel=1e-6)
        assert m.z > 0   # the pad is below a down-looking camera
    finally:
        rig.ex.remove_node(node)
        node.destroy_node()
        rig.close()
