# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""mavlink_bridge against a real pymavlink peer acting as the autopilot, over UDP loopback."""

import math
import os
import socket
import sys
import time
import tty
import types

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PoseStamped
from helipad_pose.core.frames import matrix_from_rpy, quaternion_from_matrix
from helipad_pose.ros.bridge import load_signing_key, MavlinkBridge
from helipad_pose.tools.processes import free_udp_port as free_port
import numpy as np
from pymavlink import mavutil
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock


mavlink = mavutil.mavlink
pytestmark = pytest.mark.ros


class Autopilot:
    """A pymavlink peer playing the autopilot: heartbeats, optional vehicle state.

    ``connection`` is its side of the link (udpin by default: it answers once it has heard the
    bridge; a udpout autopilot speaks first, as PX4 and ArduPilot SITL do). ``clock_rate``
    is how fast its boot clock runs against ours (PX4 SIH ran at 0.88x).
    """

    def __init__(self, port, key=None, system=1, connection=None, clock_rate=1.0):
        self.conn = mavutil.mavlink_connection(connection or f'udpin:127.0.0.1:{port}',
                                               source_system=system, source_component=1,
                                               dialect='common')
        self.speaks_first = connection is not None and connection.startswith('udpout:')
        if key is not None:
            self.conn.setup_signing(key, sign_outgoing=True)
        self.received = []
        self.boot = time.monotonic()
        self.clock_rate = clock_rate

    def time_boot_ms(self):
        return int((time.monotonic() - self.boot) * self.clock_rate * 1000)

    def heartbeat(self):
        self.conn.mav.heartbeat_send(mavlink.MAV_TYPE_QUADROTOR,
                                     mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 0,
                                     mavlink.MAV_STATE_ACTIVE)

    def state(self, pos, rpy):
        t = self.time_boot_ms()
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

    def __init__(self, overrides, autopilot=True, key=None, connection=None, clock_rate=1.0):
        self.port = free_port()
        self.ap = Autopilot(self.port, key, clock_rate=clock_rate) if autopilot else None
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx)
        params = [Parameter('connection', value=connection or f'udpout:127.0.0.1:{self.port}')]
        params += [Parameter(k, value=v) for k, v in overrides.items()]
        self.bridge = MavlinkBridge(context=self.ctx, parameter_overrides=params)
        self.peer = rclpy.create_node('pose_source', context=self.ctx)
        self.pub = self.peer.create_publisher(PoseStamped, 'landing_pad/pose', 10)
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.bridge)
        self.ex.add_node(self.peer)
        self.each_spin = None      # optional extra peer behaviour, called every loop

    def spin(self, seconds, until=None, state=None):
        end = time.monotonic() + seconds
        next_hb = 0.0
        while time.monotonic() < end:
            self.ex.spin_once(timeout_sec=0.01)
            if self.ap is not None:
                self.ap.poll()
                if time.monotonic() > next_hb and (self.ap.speaks_first
                                                   or self.ap.of_type('HEARTBEAT')):
                    self.ap.heartbeat()   # udpin can answer once it has heard the bridge
                    if state is not None:
                        self.ap.state(*state)
                    next_hb = time.monotonic() + (0.02 if state is not None else 0.5)
            if self.each_spin is not None:
                self.each_spin()
            if until is not None and until():
                return True
        return False

    def targets_from_poses(self, n, p_flu=None, age=0.0, state=None, attempts=None):
        """Publish poses one at a time until ``n`` LANDING_TARGETs have arrived; returns them.

        Each pose waits (bounded) for its target rather than for a fixed time, and the next
        is at least 60 ms later (the default 20 Hz rate limit). On a busy machine a pose can
        age past ``max_age_s`` before it is handled: it is dropped (counted) and another is
        sent, up to ``attempts`` (3 n) poses in all.
        """
        targets = lambda: self.ap.of_type('LANDING_TARGET')  # noqa: E731
        for _ in range(attempts or 3 * n):
            if len(targets()) >= n:
                break
            before, sent_at = len(targets()), time.monotonic()
            self.pose(P_FLU if p_flu is None else p_flu, age=age)
            self.spin(10.0, until=lambda: len(targets()) > before, state=state)
            self.spin(max(0.0, 0.06 - (time.monotonic() - sent_at)), state=state)
        return targets()

    def linked(self, state=None):
        assert self.spin(10.0, until=self.bridge.link_up, state=state), \
            'bridge never heard the autopilot'

    def bridge_address(self):
        """Return the bridge's UDP source address, as the autopilot (udpin) saw it."""
        assert self.spin(10.0, until=lambda: bool(self.ap.conn.clients))
        return next(iter(self.ap.conn.clients))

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

    def diagnostics(self):
        """Start collecting /diagnostics; returns the list they are appended to."""
        got = []
        self.peer.create_subscription(DiagnosticArray, '/diagnostics', got.append, 10)
        return got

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
    assert rig.spin(10.0, until=lambda: len(rig.ap.of_type('LANDING_TARGET')) >= n, state=state)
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


STATE = ((20.0, 5.0, -9.0), (0.0, 0.0, math.pi / 2))   # 9 m up, facing east
#: P_FLU seen from STATE: 6 m ahead (east), 1.5 m right (south), 9 m below: on the ground.
P_NED = (20.0 - 1.5, 5.0 + 6.0, 0.0)


@pytest.mark.slow
@pytest.mark.parametrize('clock_rate', [1.0, 0.88, 1.02])
def test_px4_local_ned_composes_the_vehicle_state(clock_rate):
    """Compose with the vehicle state, also with the autopilot's clock at 0.88x and 1.02x.

    Case 19: min-offset alignment put every query past the newest sample at 0.88x (PX4 SIH):
    all poses were dropped.
    """
    rig = Rig({'profile': 'px4_local_ned'}, clock_rate=clock_rate)
    try:
        rig.linked(state=STATE)

        # The bridge asked for the two streams it needs, and SYSTEM_TIME for the link's health
        # (on hearing the autopilot: the requests may still be on their way when the link is
        # up).
        def requests():
            return sorted(int(c.param1) for c in rig.ap.of_type('COMMAND_LONG')
                          if c.command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL)
        assert rig.spin(10.0, until=lambda: len(requests()) >= 3, state=STATE)
        assert requests() == [2, 31, 32]

        # Enough history for the rate to be fitted: a condition, bounded (a loaded machine
        # delays samples, and the fit needs a few least-delayed ones).
        def fitted():
            fit = rig.bridge.vehicle.clock
            return fit is not None and abs(fit.rate * clock_rate - 1.0) < 0.02
        assert rig.spin(60.0, until=fitted, state=STATE), rig.bridge.vehicle.clock
        # Images 100 ms old, as from a real pipeline.
        targets = rig.targets_from_poses(10, age=0.1, state=STATE, attempts=40)
        assert len(targets) >= 10, rig.bridge.counts
        for m in targets:
            assert m.frame == mavlink.MAV_FRAME_LOCAL_NED and m.position_valid == 1
            assert (m.x, m.y, m.z) == pytest.approx(P_NED, abs=1e-3)
        if clock_rate != 1.0:
            assert rig.bridge.vehicle.clock.rate == pytest.approx(1 / clock_rate, rel=0.02)
    finally:
        rig.close()


def _interval_requests(rig, interval_us):
    """Return the message ids the bridge asked for at ``interval_us``, sorted."""
    return sorted(int(c.param1) for c in rig.ap.of_type('COMMAND_LONG')
                  if c.command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL
                  and c.param2 == interval_us)


def test_vehicle_state_streams_are_requested_again_when_their_rate_changes():
    """Request the streams again after a change of profile or of request_vehicle_state_hz.

    A rate changed at run time was never requested: the autopilot kept streaming at the old
    one. (The flag was also written by both threads, so a reset could be overwritten.)
    """
    rig = Rig({'profile': 'ardupilot_body_frd'})
    try:
        rig.linked(state=STATE)
        assert rig.bridge.set_parameters([Parameter('profile', value='px4_local_ned')])[0] \
            .successful
        assert rig.spin(10.0, until=lambda: _interval_requests(rig, 20000) == [31, 32],
                        state=STATE), rig.ap.of_type('COMMAND_LONG')
        assert rig.bridge.set_parameters(
            [Parameter('request_vehicle_state_hz', value=10.0)])[0].successful
        assert rig.spin(10.0, until=lambda: _interval_requests(rig, 100000) == [31, 32],
                        state=STATE), rig.ap.of_type('COMMAND_LONG')
    finally:
        rig.close()


def test_px4_local_ned_on_sim_time():
    """With use_sim_time, vehicle state, ages, queries and TIMESYNC are all on /clock.

    Vehicle-state receipts were stamped with the wall clock and TIMESYNC answered with it,
    while poses are stamped (and aged, and queried) on the node's clock: under use_sim_time
    (as the README and sim run the bridge) every pose was dropped as no_vehicle_state.
    """
    rig = Rig({'profile': 'px4_local_ned', 'use_sim_time': True})
    clock_pub = rig.peer.create_publisher(Clock, '/clock', 10)
    start, sim_start_ns = time.monotonic(), 1000 * 10**9   # /clock far from the wall clock

    def tick():
        msg = Clock()
        now_ns = sim_start_ns + int((time.monotonic() - start) * 1e9)
        msg.clock.sec, msg.clock.nanosec = divmod(now_ns, 1_000_000_000)
        clock_pub.publish(msg)
    rig.each_spin = tick
    try:
        assert rig.spin(10.0, until=lambda: rig.bridge.get_clock().now().nanoseconds
                        >= sim_start_ns)
        rig.linked(state=STATE)

        def state_at_image_time():
            now_s = rig.bridge.get_clock().now().nanoseconds * 1e-9
            return rig.bridge.vehicle.at(now_s - 0.1) is not None
        assert rig.spin(20.0, until=state_at_image_time, state=STATE), rig.bridge.vehicle.clock
        targets = rig.targets_from_poses(5, age=0.1, state=STATE)
        assert len(targets) >= 5, rig.bridge.counts
        for m in targets:
            assert m.frame == mavlink.MAV_FRAME_LOCAL_NED
            assert (m.x, m.y, m.z) == pytest.approx(P_NED, abs=1e-3)
            assert sim_start_ns // 1000 <= m.time_usec < sim_start_ns // 1000 + 600 * 10**6
        # TIMESYNC is answered on the same clock: PX4 maps time_usec through it.
        before = rig.bridge.get_clock().now().nanoseconds
        rig.ap.conn.mav.timesync_send(0, 123456789)

        def answers():
            return [m for m in rig.ap.of_type('TIMESYNC') if m.ts1 == 123456789 and m.tc1]
        assert rig.spin(10.0, until=answers, state=STATE)
        after = rig.bridge.get_clock().now().nanoseconds
        assert before <= answers()[0].tc1 <= after
    finally:
        rig.close()


def _bad_state_sender(rig, kind):
    """Return every loop, one malformed vehicle-state message of ``kind`` from the autopilot."""
    nan = float('nan')

    def send():
        mav, t = rig.ap.conn.mav, rig.ap.time_boot_ms()
        if kind == 'quaternion nan':
            mav.attitude_quaternion_send(t, nan, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0)
        elif kind == 'quaternion zero':
            mav.attitude_quaternion_send(t, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        elif kind == 'attitude nan roll':
            mav.attitude_send(t, nan, 0.0, math.pi / 2, 0.0, 0.0, 0.0)
        elif kind == 'position nan x':
            mav.local_position_ned_send(t, nan, 5.0, -9.0, 0.0, 0.0, 0.0)
    return send


@pytest.mark.parametrize('kind', ['quaternion nan', 'quaternion zero', 'attitude nan roll',
                                  'position nan x'])
def test_px4_local_ned_refuses_non_finite_vehicle_state(kind):
    """Cases 1 and 2: a NaN or zero quaternion, a NaN roll, a NaN position from the autopilot.

    The bridge exited on the next pose (the quaternion check raised outside the error
    handling), or stored x = NaN and sent it in every LANDING_TARGET. Now each sample is
    refused and counted, and the bridge keeps sending targets from the good samples.
    """
    rig = Rig({'profile': 'px4_local_ned'})
    try:
        rig.linked(state=STATE)
        rig.each_spin = _bad_state_sender(rig, kind)
        assert rig.spin(10.0, until=lambda: rig.bridge.counts['bad_vehicle_state'] >= 5,
                        state=STATE)
        targets = rig.targets_from_poses(3, age=0.05, state=STATE)
        assert len(targets) >= 3, rig.bridge.counts
        for m in targets:
            assert all(math.isfinite(v) for v in (m.x, m.y, m.z, *m.q))
            assert (m.x, m.y, m.z) == pytest.approx(P_NED, abs=1e-3)
        assert rig.bridge.counts['bad_vehicle_state'] >= 5
        diags = rig.diagnostics()
        assert rig.spin(10.0, until=lambda: bool(diags), state=STATE)
        values = {kv.key: kv.value for kv in diags[-1].status[0].values}
        assert int(values['vehicle-state samples refused']) >= 5
    finally:
        rig.close()


@pytest.mark.parametrize('big', [1e39, -3.5e38, 1e200])
def test_huge_positions_are_refused_not_sent_as_inf(rig, big):
    """Case 3: a finite pose beyond float32's range went out as inf."""
    rig.linked()
    rig.pose((big, 0.0, -9.0))
    assert rig.spin(10.0, until=lambda: rig.bridge.counts['rejected'] == 1)
    assert 'float32' in rig.bridge.last_drop
    rig.pose(P_FLU)             # the next good pose goes out
    m = _wait_target(rig)
    assert len(rig.ap.of_type('LANDING_TARGET')) == 1
    assert (m.x, m.y, m.z) == pytest.approx((6.0, 1.5, 9.0), abs=1e-5)


# max_age_s 5 s: on a busy machine no fresh pose ages out before it is handled, so a drop can
# only be the bug (fresh poses refused as "not newer" than the future one).
@pytest.mark.parametrize('rig', [{'max_age_s': 5.0}], indirect=True)
def test_a_pose_from_the_future_does_not_block_fresh_ones(rig):
    """Case 7: refuse a pose from the future, and send the fresh ones after it.

    A pose stamped 0.45 s ahead was sent, then fresh poses were dropped as 'not newer than the
    last one sent' for 0.45 s.
    """
    rig.linked()
    future = rig.pose(P_FLU, age=-0.45)
    assert rig.spin(10.0, until=lambda: rig.bridge.counts['future'] == 1)
    stamps = []
    for k in range(5):               # each pose awaits its target (or its drop)
        sent_at = time.monotonic()
        stamps.append(rig.pose(P_FLU))
        rig.spin(10.0, until=lambda: len(rig.ap.of_type('LANDING_TARGET'))
                 + rig.bridge.counts['stale'] > k)
        rig.spin(max(0.0, 0.06 - (time.monotonic() - sent_at)))   # the 20 Hz rate limit
    sent = [m.time_usec for m in rig.ap.of_type('LANDING_TARGET')]
    assert future // 1000 not in sent
    assert sent == [s // 1000 for s in stamps]     # exact integer microseconds, in order
    assert rig.bridge.counts['stale'] == 0 and rig.bridge.counts['future'] == 1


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


def _signed_heartbeat(key, timestamp, system=1, link_id=0):
    """Return a HEARTBEAT packet signed with ``key`` at ``timestamp`` (10 µs units)."""
    mav = mavlink.MAVLink(None, srcSystem=system, srcComponent=1)
    mav.signing.secret_key = key
    mav.signing.sign_outgoing = True
    mav.signing.link_id = link_id
    mav.signing.timestamp = timestamp
    return bytes(mav.heartbeat_encode(mavlink.MAV_TYPE_QUADROTOR,
                                      mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 0,
                                      mavlink.MAV_STATE_ACTIVE).pack(mav))


def test_a_forged_future_timestamp_does_not_lock_the_autopilot_out():
    """Case 4: a forged packet changes nothing; replays and unsigned packets stay refused.

    pymavlink 2.4.50 stored a stream's timestamp before verifying the signature, so one packet
    with a wrong key and a timestamp far ahead, on the autopilot's link id, system and
    component, made every genuine packet after it look like a replay.
    """
    key = load_signing_key('correct horse battery staple', '')
    rig = Rig({'signing.key': 'correct horse battery staple', 'heartbeat_timeout_s': 1.0},
              key=key)
    try:
        rig.linked()
        bridge_addr = rig.bridge_address()
        signing = rig.bridge.link.conn.mav.signing
        streams_before = dict(signing.stream_timestamps)
        refused = signing.reject_count
        far_ahead = signing.timestamp + 100 * 24 * 3600 * 100_000     # 100 days
        link_id = rig.ap.conn.mav.signing.link_id           # the autopilot's stream
        assert (link_id, 1, 1) in streams_before
        # From the autopilot's own address: a forger on the link can spoof it, and on udpout
        # the bridge hears that address only.
        s = rig.ap.conn.port
        s.sendto(_signed_heartbeat(b'\x00' * 32, far_ahead, link_id=link_id), bridge_addr)
        assert rig.spin(10.0, until=lambda: signing.reject_count > refused)
        # Nothing of the forged packet was kept.
        assert all(signing.stream_timestamps[k] < far_ahead for k in streams_before)
        assert signing.timestamp < far_ahead
        # The genuine autopilot is still heard, well past the heartbeat timeout.
        rig.spin(2.5)
        assert rig.bridge.link_up()
        rig.pose(P_FLU)
        assert _wait_target(rig)._signed
        # A replayed genuine packet and an unsigned one stay refused.
        replay = _signed_heartbeat(key, signing.stream_timestamps[(link_id, 1, 1)] - 10,
                                   link_id=link_id)
        refused = signing.reject_count
        s.sendto(replay, bridge_addr)
        unsigned = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        s.sendto(bytes(unsigned.heartbeat_encode(
            mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 0,
            mavlink.MAV_STATE_ACTIVE).pack(unsigned)), bridge_addr)
        assert rig.spin(10.0, until=lambda: signing.reject_count >= refused + 2)
    finally:
        rig.close()


def _other_autopilot(rig, address):
    """System 2 on the same link: heartbeats and a vehicle state far from system 1's.

    Sent from the autopilot's address, as a router that merges several vehicles' links does.
    """
    mav = mavlink.MAVLink(None, srcSystem=2, srcComponent=1)
    sock = rig.ap.conn.port
    q = quaternion_from_matrix(matrix_from_rpy(0.0, 0.0, 0.0))

    def send():
        t = rig.ap.time_boot_ms()
        for msg in (mav.heartbeat_encode(mavlink.MAV_TYPE_QUADROTOR,
                                         mavlink.MAV_AUTOPILOT_PX4, 0, 0,
                                         mavlink.MAV_STATE_ACTIVE),
                    mav.local_position_ned_encode(t, 500.0, 500.0, -30.0, 0.0, 0.0, 0.0),
                    mav.attitude_quaternion_encode(t, q[3], q[0], q[1], q[2], 0.0, 0.0, 0.0)):
            sock.sendto(bytes(msg.pack(mav)), address)
    return send


def test_target_system_0_locks_onto_the_first_autopilot():
    """Case 5: with target_system 0, lock onto the first autopilot and ignore the others.

    The bridge followed whichever system sent the last heartbeat, and composed poses with the
    other vehicle's position.
    """
    rig = Rig({'profile': 'px4_local_ned', 'target_system': 0})
    try:
        rig.linked(state=STATE)
        rig.each_spin = _other_autopilot(rig, rig.bridge_address())
        assert rig.spin(10.0, until=lambda: rig.bridge.counts['other_autopilots'] > 10,
                        state=STATE)
        targets = rig.targets_from_poses(3, age=0.05, state=STATE)
        assert rig.bridge.autopilot == (1, 1)
        assert len(targets) >= 3, rig.bridge.counts
        for m in targets:
            assert (m.x, m.y, m.z) == pytest.approx(P_NED, abs=1e-3)
    finally:
        rig.close()


def _decoded(system, encode):
    """Return a message from ``system`` (component 1) as the bridge's parser hands it over."""
    mav = mavlink.MAVLink(None, srcSystem=system, srcComponent=1)
    return mavlink.MAVLink(None).decode(bytearray(encode(mav).pack(mav)))


def _heartbeat_from(system):
    return _decoded(system, lambda mav: mav.heartbeat_encode(
        mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, 0, 0, mavlink.MAV_STATE_ACTIVE))


def _before_each_line(code, action):
    """Return a sys.settrace tracer that calls ``action()`` before each line of ``code``."""
    def local(frame, event, arg):
        if event == 'line':
            action(frame.f_lineno)
        return local
    return lambda frame, event, arg: local if frame.f_code is code else None


def test_a_target_system_change_never_locks_onto_the_old_autopilot():
    """Relock on a target_system change, wherever the old autopilot's heartbeat falls.

    The parameter callback cleared the lock before the new target_system was in force: a
    heartbeat of the old system handled by the link thread in between locked onto the old
    system again, and every heartbeat of the new target was counted as another autopilot's.
    The test plays the link thread (the bridge's own is stopped): it handles a heartbeat of
    the old system before each line of the parameter callback in turn, then one of the new.
    """
    rig = Rig({'target_system': 1}, autopilot=False)
    bridge = rig.bridge
    try:
        bridge._running = False
        bridge._thread.join(timeout=10.0)
        assert not bridge._thread.is_alive()
        bridge._handle_inbound(_heartbeat_from(1), None, None)
        assert bridge.autopilot == (1, 1)
        code = MavlinkBridge._on_set_parameters.__code__
        lines, old_trace = [], sys.gettrace()
        sys.settrace(_before_each_line(code, lines.append))
        try:
            bridge.set_parameters([Parameter('target_system', value=2)])
        finally:
            sys.settrace(old_trace)
        bridge._handle_inbound(_heartbeat_from(2), None, None)
        assert bridge.autopilot == (2, 1)
        assert len(lines) > 5
        old, new = 2, 1
        for line in lines:
            injected = []

            def old_heartbeat(at, line=line, old=old):
                if at == line and not injected:
                    injected.append(at)
                    bridge._handle_inbound(_heartbeat_from(old), None, None)
            sys.settrace(_before_each_line(code, old_heartbeat))
            try:
                assert bridge.set_parameters([Parameter('target_system', value=new)])[0] \
                    .successful
            finally:
                sys.settrace(old_trace)
            assert injected == [line]
            ignored = bridge.counts['other_autopilots']
            bridge._handle_inbound(_heartbeat_from(new), None, None)
            assert bridge.autopilot == (new, 1), f'locked onto the old system (line {line})'
            assert bridge.counts['other_autopilots'] == ignored
            old, new = new, old
    finally:
        rig.close()


def _quiet_socket():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(('127.0.0.1', 0))
    s.setblocking(False)
    return s


def _drain(sock):
    got = []
    while True:
        try:
            got.append(sock.recvfrom(65535)[0])
        except BlockingIOError:
            return got


@pytest.mark.slow
def test_udpin_answers_the_autopilot_only():
    """Case 6: on udpin, answer the autopilot's address only.

    Every socket that ever sent one byte received all LANDING_TARGET and HEARTBEAT traffic
    afterwards. Now only the tracked autopilot's address is answered; after
    the autopilot restarts from a new port (and the old one is silent), the new one is.
    """
    port = free_port()
    rig = Rig({'heartbeat_timeout_s': 1.0}, autopilot=False,
              connection=f'udpin:127.0.0.1:{port}')
    intruder = _quiet_socket()
    try:
        intruder.sendto(b'\x00', ('127.0.0.1', port))      # before the autopilot
        rig.ap = Autopilot(None, connection=f'udpout:127.0.0.1:{port}')
        rig.linked()
        # A lone start byte from anyone must not swallow the autopilot's next datagrams.
        intruder.sendto(b'\xfd', ('127.0.0.1', port))
        sent_at = time.monotonic()
        assert rig.spin(10.0, until=lambda: rig.bridge.last_heartbeat > sent_at + 0.1)
        assert len(rig.targets_from_poses(3)) >= 3
        heartbeats = len(rig.ap.of_type('HEARTBEAT'))   # at least one more from the bridge
        assert rig.spin(10.0, until=lambda: len(rig.ap.of_type('HEARTBEAT')) > heartbeats)
        assert _drain(intruder) == []
        # The autopilot restarts: a new source port. Once the old address has been silent
        # for heartbeat_timeout_s, the new one is answered.
        rig.ap.close()
        rig.ap = Autopilot(None, connection=f'udpout:127.0.0.1:{port}')
        assert rig.spin(6.0, until=lambda: bool(rig.ap.of_type('HEARTBEAT')))
        rig.pose(P_FLU)
        _wait_target(rig)
        assert _drain(intruder) == []
    finally:
        intruder.close()
        rig.close()


@pytest.mark.slow
def test_udpout_hears_the_autopilot_only():
    """On udpout, datagrams from any address but the autopilot's never reach the parser.

    Anyone who learns the bridge's source port could otherwise speak for the autopilot, and a
    lone start byte would swallow the autopilot's next datagram.
    """
    rig = Rig({'heartbeat_timeout_s': 1.0})
    intruder = _quiet_socket()
    forger = mavlink.MAVLink(None, srcSystem=7, srcComponent=1)
    try:
        rig.linked()
        address = rig.bridge_address()
        intruder.sendto(b'\xfd', address)
        intruder.sendto(forger.heartbeat_encode(
            mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 0,
            mavlink.MAV_STATE_ACTIVE).pack(forger), address)
        sent_at = time.monotonic()
        # The autopilot's later heartbeats queue behind the intruder's datagrams.
        assert rig.spin(10.0, until=lambda: rig.bridge.last_heartbeat > sent_at + 0.1)
        assert rig.bridge.counts['other_autopilots'] == 0
        assert rig.bridge.counts['bad_inbound'] == 0
        assert rig.bridge.autopilot == (1, 1)
        assert len(rig.targets_from_poses(3)) >= 3
    finally:
        intruder.close()
        rig.close()


def test_sending_but_no_heartbeat_is_an_error():
    """Case 20: sending but hearing no heartbeat is an ERROR in diagnostics, not a WARN.

    PX4 locks a UDP link onto the first address it heard; a bridge restarted on udpout: keeps
    sending and hears nothing.
    """
    rig = Rig({'heartbeat_timeout_s': 0.5}, autopilot=False)
    try:
        diags = rig.diagnostics()

        def error_seen():
            return any(d.status[0].level == DiagnosticStatus.ERROR for d in diags)
        assert rig.spin(8.0, until=error_seen)
        st = next(d.status[0] for d in diags if d.status[0].level == DiagnosticStatus.ERROR)
        assert st.message.startswith('sending but nothing heard from the autopilot'), \
            st.message
        assert 'udpin:' in st.message
        assert rig.bridge.link.conn is not None     # the link is open: it is sending
    finally:
        rig.close()
    # On udpin with nobody heard, it says so: listening, nothing to send to.
    rig = Rig({'heartbeat_timeout_s': 0.5}, autopilot=False,
              connection=f'udpin:127.0.0.1:{free_port()}')
    try:
        diags = rig.diagnostics()
        assert rig.spin(8.0, until=lambda: any(
            d.status[0].level == DiagnosticStatus.ERROR for d in diags))
        st = next(d.status[0] for d in diags if d.status[0].level == DiagnosticStatus.ERROR)
        assert st.message.startswith('listening, nothing heard from an autopilot'), st.message
    finally:
        rig.close()


@pytest.mark.parametrize('rig', [{'max_age_s': 0.2, 'max_rate_hz': 5.0}], indirect=True)
def test_stale_poses_and_rate_limit(rig):
    rig.linked()
    rig.pose(P_FLU, age=1.0)                 # too old
    assert rig.spin(10.0, until=lambda: rig.bridge.counts['stale'] == 1)
    # 100 fresh poses as fast as this machine publishes them (50 Hz when idle): whatever the
    # load, the bridge never sends two within 1 / max_rate_hz, and drops the rest as such.
    for _ in range(100):
        rig.pose(P_FLU)
        rig.spin(0.02)

    def all_handled():
        c = rig.bridge.counts
        return (c['sent'] + c['rate_limited'] + c['stale'] == 101
                and len(rig.ap.of_type('LANDING_TARGET')) == c['sent'])
    assert rig.spin(10.0, until=all_handled), rig.bridge.counts
    counts = rig.bridge.counts
    assert counts['sent'] >= 3 and counts['rate_limited'] >= 50
    gaps = np.diff(list(rig.bridge._sent_times))
    assert gaps.min() >= 1.0 / 5.0
    # No detections: heartbeats go on, targets stop.
    n = len(rig.ap.of_type('LANDING_TARGET'))
    heartbeats = len(rig.ap.of_type('HEARTBEAT'))
    assert rig.spin(10.0, until=lambda: len(rig.ap.of_type('HEARTBEAT')) >= heartbeats + 2)
    assert len(rig.ap.of_type('LANDING_TARGET')) == n


def test_peer_disappears_and_comes_back(rig):
    rig.linked()
    rig.ap.close()
    rig.ap = None
    assert rig.spin(15.0, until=lambda: not rig.bridge.link_up())
    rig.ap = Autopilot(rig.port)
    assert rig.spin(6.0, until=rig.bridge.link_up)
    rig.pose(P_FLU)
    _wait_target(rig)


def test_garbage_inbound_is_ignored(rig):
    rig.linked()
    # Find the bridge's source port from a heartbeat, then spray bytes at it from the
    # autopilot's address (a noisy link; other addresses are not heard on udpout).
    addr = rig.bridge_address()
    rng = np.random.default_rng(0)
    for _ in range(50):
        rig.ap.conn.port.sendto(rng.integers(0, 256, 64).astype(np.uint8).tobytes(), addr)
    assert rig.spin(10.0, until=lambda: rig.bridge.counts['bad_inbound'] > 0)
    rig.pose(P_FLU)
    _wait_target(rig)


class PtyAutopilot(Autopilot):
    """The autopilot at the far end of a serial line: the master side of a pty pair.

    The bridge reaches it through a stable symlink (as /dev/serial/by-id/... is).
    """

    def __init__(self, link_path):
        self.link_path = link_path
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)                  # no echo before the bridge opens it
        os.set_blocking(self.master, False)
        link_path.symlink_to(os.ttyname(self.slave))
        master = self.master

        class _Port:

            def write(self, buf):
                os.write(master, bytes(buf))
        self.mav = mavlink.MAVLink(_Port(), srcSystem=1, srcComponent=1)
        self.conn = types.SimpleNamespace(mav=self.mav)
        self.speaks_first = False
        self.received = []
        self.boot = time.monotonic()
        self.clock_rate = 1.0

    def poll(self):
        while True:
            try:
                data = os.read(self.master, 4096)
            except (BlockingIOError, OSError):   # EIO while nobody holds the slave open
                return
            if not data:
                return
            for m in self.mav.parse_buffer(data) or []:
                if m.get_type() != 'BAD_DATA':
                    self.received.append(m)

    def close(self):
        """Return the device vanishes: both ends closed, the symlink gone."""
        self.link_path.unlink()
        os.close(self.master)
        os.close(self.slave)


@pytest.mark.slow
def test_serial_link_over_a_pty_vanishes_and_comes_back(tmp_path):
    """Case 8: a serial link over a pty pair, unplugged and plugged in again.

    pyserial was not installed, so every serial link failed with "No module named 'serial'".
    A serial link end to end over a pty pair: heartbeats both ways, a target, the
    device unplugged (the link goes down, the node stays up), plugged in again (it relinks).
    """
    device = tmp_path / 'ttyFC'
    ap = PtyAutopilot(device)
    rig = Rig({}, autopilot=False, connection=str(device))
    rig.ap = ap
    try:
        rig.linked()
        assert rig.ap.of_type('HEARTBEAT')[0].get_srcComponent() == 191
        rig.pose(P_FLU)
        m = _wait_target(rig)
        assert (m.x, m.y, m.z) == pytest.approx((6.0, 1.5, 9.0), abs=1e-5)
        errors = rig.bridge.counts['link_errors']
        rig.ap.close()                                   # unplugged
        rig.ap = None
        assert rig.spin(10.0, until=lambda: rig.bridge.link.conn is None
                        and rig.bridge.counts['link_errors'] > errors)
        assert not rig.bridge.link_up()
        rig.ap = PtyAutopilot(device)                    # plugged in again
        assert rig.spin(15.0, until=rig.bridge.link_up)
        rig.pose(P_FLU)
        _wait_target(rig)
        assert rig.bridge.link.reconnects >= 2
    finally:
        rig.close()


def test_unopenable_serial_device_keeps_the_node_up():
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = MavlinkBridge(context=ctx, parameter_overrides=[
        Parameter('connection', value='/dev/ttyDOES_NOT_EXIST0'),
        Parameter('baud', value=921600)])
    try:
        diags = []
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
    """Check the chain: rendered image -> node -> bridge -> autopilot.

    The autopilot decodes a target within tolerance of the ground truth.
    """
    from helipad_pose import Extrinsics
    from helipad_pose.ros.node import HelipadPoseNode
    from rclpy.qos import qos_profile_sensor_data
    from sensor_msgs.msg import CameraInfo, Image
    from test_node import FRAME, image_msg, info_msg, R_TRUE, T_TRUE

    rpy, trans = (0.0, math.pi / 2, 0.0), (0.1, 0.0, -0.1)
    # Geometry, not latency: a busy machine may take longer than the default 0.3 s per image.
    rig = Rig({'profile': 'ardupilot_body_frd', 'max_age_s': 5.0})
    node = HelipadPoseNode(context=rig.ctx, parameter_overrides=[
        Parameter('camera.rpy', value=list(rpy)),
        Parameter('camera.translation', value=list(trans))])
    rig.ex.add_node(node)
    img_pub = rig.peer.create_publisher(Image, 'image', qos_profile_sensor_data)
    info_pub = rig.peer.create_publisher(CameraInfo, 'camera_info', qos_profile_sensor_data)
    try:
        rig.linked()
        end = time.monotonic() + 30.0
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


def test_the_bridge_takes_its_own_shipped_dds_profile():
    # Poses and diagnostics only: UDP, no shared memory (over it, a subscriber SIGKILLed and
    # started again heard its publisher up to 2.2 s late: test_restarts). In place of the
    # node's shipped profile too (a shell that exported it for the camera driver), never of
    # a user's own.
    import xml.etree.ElementTree as ET
    from helipad_pose.ros.common import (BRIDGE_PROFILE_NAME, shipped_dds_profile,
                                         use_shipped_dds_profile)
    var = 'FASTRTPS_DEFAULT_PROFILES_FILE'
    node_profile, bridge_profile = shipped_dds_profile(), shipped_dds_profile(BRIDGE_PROFILE_NAME)
    assert node_profile is not None and bridge_profile is not None
    for env in ({}, {var: str(node_profile)},
                {var: str(node_profile), 'FASTDDS_DEFAULT_PROFILES_FILE': str(node_profile)}):
        assert use_shipped_dds_profile(env, BRIDGE_PROFILE_NAME) == str(bridge_profile)
        assert set(env.values()) == {str(bridge_profile)}
    mine = {var: '/etc/my_profile.xml'}
    assert use_shipped_dds_profile(mine, BRIDGE_PROFILE_NAME) is None
    assert mine == {var: '/etc/my_profile.xml'}
    cyclone = {'RMW_IMPLEMENTATION': 'rmw_cyclonedds_cpp'}
    assert use_shipped_dds_profile(cyclone, BRIDGE_PROFILE_NAME) is None and var not in cyclone
    root = ET.parse(bridge_profile).getroot()
    assert [t.text for t in root.findall('.//{*}transport_descriptor/{*}type')] == ['UDPv4']
    assert root.find('.//{*}useBuiltinTransports').text == 'false'
    assert int(root.find('.//{*}leaseAnnouncement/{*}nanosec').text) == 100_000_000
