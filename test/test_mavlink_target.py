# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""LANDING_TARGET fields per profile.

Checked against independent computations and decoded through pymavlink (pack -> decode) the
way the autopilot receives them.
"""

import math

from helipad_pose.core.autopilot import (landing_target_fields, PROFILES, VehicleSample,
                                         VehicleState)
from helipad_pose.core.frames import matrix_from_rpy, quaternion_from_matrix
import numpy as np
from pymavlink.dialects.v20 import common as mavlink
import pytest


# The H 8 m ahead, 2 m to the left, 12 m below the vehicle origin (body FLU), turned 30°.
P_FLU = np.array([8.0, 2.0, -12.0])
Q_FLU = quaternion_from_matrix(matrix_from_rpy(0.0, 0.0, math.radians(30)))
STAMP_US = 1_700_000_000_123_456


def _roundtrip(fields):
    """Pack and decode as a receiving autopilot would."""
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=191)
    msg = mavlink.MAVLink_landing_target_message(**fields)
    buf = msg.pack(mav)
    return mavlink.MAVLink(None).decode(bytearray(buf))


def _ardupilot_los(m):
    """Tell what AC_PrecLand_MAVLink::handle_msg makes of a message (independently written)."""
    if m.frame not in (mavlink.MAV_FRAME_BODY_FRD, mavlink.MAV_FRAME_LOCAL_FRD):
        return None
    if m.position_valid == 1:
        if m.distance <= 0:
            return None
        return np.array([m.x, m.y, m.z]) / m.distance
    v = np.array([-math.tan(m.angle_y), math.tan(m.angle_x), 1.0])
    return v / np.linalg.norm(v)


def test_ardupilot_body_frd_every_field():
    m = _roundtrip(landing_target_fields('ardupilot_body_frd', P_FLU, Q_FLU, STAMP_US,
                                         (1.8, 3.0), target_num=3))
    assert m.get_msgId() == 149
    assert m.time_usec == STAMP_US and m.target_num == 3
    assert m.frame == mavlink.MAV_FRAME_BODY_FRD == 12
    assert m.position_valid == 1
    assert m.type == mavlink.LANDING_TARGET_TYPE_VISION_FIDUCIAL
    # FLU -> FRD: forward stays, left becomes -right, up becomes -down.
    assert (m.x, m.y, m.z) == pytest.approx((8.0, -2.0, 12.0), abs=1e-5)
    # distance is |(x, y, z)| to float precision: ArduPilot divides by it as it is.
    assert m.distance == pytest.approx(math.sqrt(8**2 + 2**2 + 12**2), rel=1e-6)
    los = _ardupilot_los(m)
    assert np.linalg.norm(los) == pytest.approx(1.0, abs=2e-7)
    truth = np.array([8.0, -2.0, 12.0]) / np.linalg.norm([8.0, -2.0, 12.0])
    np.testing.assert_allclose(los, truth, atol=1e-6)
    # Angles are consistent with the same line of sight (radians, not degrees).
    assert m.angle_x == pytest.approx(math.atan2(-2.0, 12.0), abs=1e-6)
    assert m.angle_y == pytest.approx(math.atan2(-8.0, 12.0), abs=1e-6)
    # Angular size of the H from its width and height at that distance.
    d = math.sqrt(8**2 + 2**2 + 12**2)
    assert m.size_x == pytest.approx(2 * math.atan(0.9 / d), rel=1e-5)
    assert m.size_y == pytest.approx(2 * math.atan(1.5 / d), rel=1e-5)
    # q: marker frame -> body FRD, w first. The marker's x axis, yawed 30° left in FLU,
    # points 30° left = -30° toward the right in FRD; its z axis (up) points up = -z FRD.
    w, x, y, z = m.q
    from helipad_pose.core.frames import matrix_from_quaternion
    R = matrix_from_quaternion([x, y, z, w])
    np.testing.assert_allclose(R @ [1, 0, 0], [math.cos(math.radians(30)),
                                               -math.sin(math.radians(30)), 0], atol=1e-6)
    np.testing.assert_allclose(R @ [0, 0, 1], [0, 0, -1], atol=1e-6)


def test_ardupilot_angles_line_of_sight():
    m = _roundtrip(landing_target_fields('ardupilot_angles', P_FLU, Q_FLU, STAMP_US))
    assert m.position_valid == 0 and m.frame == mavlink.MAV_FRAME_BODY_FRD
    truth = np.array([8.0, -2.0, 12.0]) / np.linalg.norm([8.0, -2.0, 12.0])
    np.testing.assert_allclose(_ardupilot_los(m), truth, atol=1e-6)
    # Sign conventions as ArduPilot documents them: angle_x > 0 right, angle_y > 0 aft.
    m2 = _roundtrip(landing_target_fields('ardupilot_angles', [-3.0, -4.0, -10.0], Q_FLU,
                                          STAMP_US))
    assert m2.angle_x > 0 and m2.angle_y > 0   # target to the right and behind
    assert m2.distance == pytest.approx(math.sqrt(9 + 16 + 100), rel=1e-6)


def test_px4_angles_are_tangents_for_the_default_sensor_rotation():
    m = _roundtrip(landing_target_fields('px4_angles', P_FLU, Q_FLU, STAMP_US))
    assert m.position_valid == 0
    # PX4's estimator: ray = Rz(LTEST_SENS_ROT = 90°) (tan_x, tan_y, 1), body FRD.
    Rz90 = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    ray = Rz90 @ np.array([m.angle_x, m.angle_y, 1.0])
    np.testing.assert_allclose(ray / ray[2], np.array([8.0, -2.0, 12.0]) / 12.0, atol=1e-6)
    assert m.angle_x == pytest.approx(-2.0 / 12.0, abs=1e-7)     # tangent, not atan
    assert m.angle_y == pytest.approx(-8.0 / 12.0, abs=1e-7)


def test_px4_local_ned_is_absolute():
    # Vehicle at (100, -50, -20) NED, heading 90° (east), level.
    R_ned_frd = matrix_from_rpy(0.0, 0.0, math.pi / 2)
    vehicle = VehicleSample(np.array([100.0, -50.0, -20.0]), R_ned_frd)
    m = _roundtrip(landing_target_fields('px4_local_ned', P_FLU, Q_FLU, STAMP_US,
                                         vehicle=vehicle))
    assert m.frame == mavlink.MAV_FRAME_LOCAL_NED == 1 and m.position_valid == 1
    # 8 m ahead (= east), 2 m left (= north), 12 m below.
    assert (m.x, m.y, m.z) == pytest.approx((102.0, -42.0, -8.0), abs=1e-4)
    assert m.time_usec == STAMP_US
    with pytest.raises(ValueError, match='vehicle'):
        landing_target_fields('px4_local_ned', P_FLU, Q_FLU, STAMP_US)


@pytest.mark.parametrize('profile', ['ardupilot_angles', 'px4_angles'])
def test_angles_need_a_target_below(profile):
    with pytest.raises(ValueError, match='below'):
        landing_target_fields(profile, [5.0, 0.0, 1.0], Q_FLU, STAMP_US)


@pytest.mark.parametrize('bad', [[0.0, 0.0, 0.0], [float('nan'), 0.0, -3.0], [1.0, 2.0]])
def test_bad_poses_are_refused(bad):
    with pytest.raises(ValueError):
        landing_target_fields('ardupilot_body_frd', bad, Q_FLU, STAMP_US)


def test_unknown_profile():
    with pytest.raises(ValueError, match='profile'):
        landing_target_fields('betaflight', P_FLU, Q_FLU, STAMP_US)
    assert len(PROFILES) == 4


def test_vehicle_state_time_alignment():
    vs = VehicleState()
    # Autopilot boot clock = our clock - 1000 s, delivered with 5..25 ms of latency.
    for k in range(50):
        boot_ms = 10_000 + 20 * k
        ours = 1000.0 + boot_ms / 1000.0
        vs.add_local_position(boot_ms, 0.1 * k, 0.0, -10.0, ours + 0.005 + 0.02 * (k % 2))
        vs.add_attitude(boot_ms, 0.0, 0.0, 0.01 * k, ours + 0.005)
    assert vs.clock.offset_s == pytest.approx(1000.005, abs=1e-6)
    assert vs.clock.rate == 1.0          # under 2 s of history: the rate is not estimated
    s = vs.at(1000.0 + 10.5 + 0.005)          # boot time 10.5 s -> k = 25
    assert s.position_ned[0] == pytest.approx(2.5, abs=1e-6)
    yaw = math.atan2(s.rotation_ned_frd[1, 0], s.rotation_ned_frd[0, 0])
    assert yaw == pytest.approx(0.25, abs=1e-6)
    assert vs.at(1000.0 + 5.0) is None          # before the history
    assert vs.at(1000.0 + 12.0) is None         # too far past the newest sample


def _feed(vs, rng, peer_rate, seconds, hz=50.0, start_wall=1.7e9, boot0=30.0):
    """Return an autopilot whose boot clock runs at ``peer_rate`` x our wall clock.

    It moves north at 2 m/s of its own time; each sample arrives 1..20 ms after it was taken
    (our clock).
    """
    for k in range(int(seconds * hz)):
        wall = start_wall + k / hz
        boot = boot0 + peer_rate * (k / hz)
        receipt = wall + rng.uniform(0.001, 0.020)
        vs.add_local_position(int(boot * 1000), 2.0 * boot, 0.0, -10.0, receipt)
        vs.add_attitude_quaternion(int(boot * 1000), [1.0, 0.0, 0.0, 0.0], receipt)
    return start_wall + (int(seconds * hz) - 1) / hz     # wall time of the newest sample


@pytest.mark.parametrize('peer_rate', [0.88, 1.0, 1.02])
def test_vehicle_state_follows_a_peer_clock_at_another_rate(peer_rate):
    """Case 19: align an autopilot clock running at another rate.

    PX4 SIH ran at 0.88x wall time; min-offset alignment then put every query past the newest
    sample. Offset and rate are fitted, so poses from 30..300 ms ago find their state
    (to the boot time within a few ms), and a query past the newest sample stays bounded.
    """
    rng = np.random.default_rng(19)
    vs = VehicleState()
    newest_wall = _feed(vs, rng, peer_rate, seconds=12.0)
    for latency in (0.03, 0.1, 0.2, 0.3):
        image_wall = newest_wall - latency
        s = vs.at(image_wall)
        assert s is not None, (peer_rate, latency)
        true_boot = 30.0 + peer_rate * (image_wall - 1.7e9)
        # Within the smallest transport delay (1 ms) plus jitter of the envelope: 5 ms of
        # autopilot time = 1 cm at 2 m/s.
        assert s.position_ned[0] == pytest.approx(2.0 * true_boot, abs=0.01)
    # Extrapolation is bounded: 0.2 s past the newest sample is not known.
    assert vs.at(newest_wall + 0.2) is None
    assert vs.clock.rate == pytest.approx(1.0 / peer_rate, rel=2e-3)


def test_vehicle_state_rate_is_estimated_only_with_history_and_refused_when_absurd():
    rng = np.random.default_rng(5)
    vs = VehicleState()
    _feed(vs, rng, 0.88, seconds=1.0)
    assert vs.clock.rate == 1.0                          # too little history for a rate
    for peer_rate, seconds in ((0.2, 15.0), (3.0, 5.0)):   # 5x, 1/3x: not a clock, a fault
        vs = VehicleState()
        newest = _feed(vs, rng, peer_rate, seconds=seconds)
        assert vs.clock is None
        assert vs.at(newest - 0.1) is None


def test_vehicle_state_reboot_and_reordered_samples():
    vs = VehicleState()
    for k in range(20):
        vs.add_local_position(50_000 + 20 * k, 1.0, 2.0, -3.0, 100.0 + 0.02 * k)
        vs.add_attitude(50_000 + 20 * k, 0.0, 0.0, 0.0, 100.0 + 0.02 * k)
    # A packet overtaken on the way (10 ms older than the newest) is dropped, nothing cleared.
    vs.add_local_position(50_370, 99.0, 99.0, 99.0, 100.39)
    assert vs.at(100.2).position_ned == pytest.approx([1.0, 2.0, -3.0])
    # The autopilot rebooted: its clock starts again, the old state is gone.
    vs.add_local_position(200, 7.0, 0.0, 0.0, 101.0)
    assert vs.at(100.2) is None
    vs.add_attitude(200, 0.0, 0.0, 0.0, 101.0)
    assert vs.at(101.0).position_ned == pytest.approx([7.0, 0.0, 0.0])


@pytest.mark.parametrize('jump_s', [-100.0, -3.0, 3.0, 100.0])
def test_vehicle_state_our_clock_jumps(jump_s):
    """Our clock jumps (sim time restarted, a bag looped): the clock fit starts again.

    A line fitted through (boot, receipt) pairs from both sides of the jump maps an image
    time to the vehicle state of another moment.
    """
    rng = np.random.default_rng(7)
    vs = VehicleState()
    newest = _feed(vs, rng, 1.0, seconds=6.0, start_wall=1000.0, boot0=30.0)
    # The autopilot goes on (boot 36 s ...), our clock now reads jump_s more.
    newest = _feed(vs, rng, 1.0, seconds=1.0, start_wall=newest + 0.02 + jump_s, boot0=36.0)
    for latency in (0.05, 0.2):
        image = newest - latency
        true_boot = 36.0 + (image - (1000.0 + 6.0 - 0.02 + 0.02 + jump_s))
        s = vs.at(image)
        assert s is not None, latency
        assert s.position_ned[0] == pytest.approx(2.0 * true_boot, abs=0.05)


@pytest.mark.parametrize('stall_s', [1.5, 4.0])
def test_vehicle_state_after_a_link_stall(stall_s):
    """Samples the link held back, delivered in a burst, are late, not a jump of our clock.

    Restarting the clock fit from the burst's delayed samples fitted a wrong rate and answered
    no query for seconds after a 1.5 s stall.
    """
    rng = np.random.default_rng(3)
    vs = VehicleState()
    hz, rate, stall = 50.0, 0.88, (8.0, 8.0 + stall_s)
    answered = []
    for k in range(int((stall[1] + 4.0) * hz)):
        wall = k / hz
        boot = 30.0 + rate * wall
        receipt = 1000.0 + wall + rng.uniform(0.001, 0.020)
        if stall[0] <= wall < stall[1]:          # held back, then 2 ms apart
            receipt = 1000.0 + stall[1] + 0.002 * (wall - stall[0]) * hz
        vs.add_local_position(int(boot * 1000), 2.0 * boot, 0.0, -10.0, receipt)
        vs.add_attitude_quaternion(int(boot * 1000), [1.0, 0.0, 0.0, 0.0], receipt)
        if wall > stall[1] + 0.2 and k % 5 == 0:
            image = 1000.0 + wall - 0.03
            s = vs.at(image)
            answered.append(s is not None)
            if s is not None:
                true_boot = 30.0 + rate * (wall - 0.03)
                # Within 50 ms of autopilot time (the burst stays in the fit for its window).
                assert s.position_ned[0] == pytest.approx(2.0 * true_boot, abs=0.1), wall
    assert all(answered), f'{answered.count(False)} of {len(answered)} queries unanswered'


@pytest.mark.parametrize('stall_s, drain_s', [(1.5, 0.005), (1.5, 0.015), (4.0, 0.0005),
                                              (4.0, 0.01), (10.0, 0.005), (10.0, 0.015)])
def test_vehicle_state_while_a_backlog_drains_in_order(stall_s, drain_s):
    """A link's backlog delivered in order gives no state of an earlier moment.

    The link stalls, then delivers what it held in order, ``drain_s`` apart where the
    autopilot sent them 20 ms apart (a slow radio emptying its buffer): while the backlog
    arrives, the state of an earlier moment must not be given for an image (a clock offset
    taken from the late samples did, by up to the stall's length: 0.7-9.8 s of autopilot time
    in these cases). Measured: within 0.13 s (the end of a backlog, under ON_TIME_S late, can
    stay in the fit), answered again within 8 s of its end.
    """
    rng = np.random.default_rng(11)
    vs = VehicleState()
    hz, stall = 50.0, (8.0, 8.0 + stall_s)
    events = []
    for k in range(int((stall[1] + 4.0 * stall_s + 12.0) * hz)):
        wall = k / hz
        receipt = wall + rng.uniform(0.001, 0.020)
        if wall >= stall[0]:       # held back from stall[0], then drained in order
            receipt = max(receipt, stall[1] + drain_s * (wall - stall[0]) * hz)
        events.append((receipt, 30.0 + wall))
    drained = max(r for r, b in events if r > b - 30.0 + 0.020)   # the last held back
    query, answered_after = 0.0, []
    for receipt, boot in events:       # in order of arrival, as the link delivers them
        while query <= receipt:        # the images of 20 Hz, 30 ms old when the pose comes
            s = vs.at(1000.0 + query - 0.03)
            if s is not None:          # the vehicle moves 1 m a second of its boot clock
                assert s.position_ned[0] == pytest.approx(query - 0.03 + 30.0, abs=0.15), query
            if query > drained + 8.0:
                answered_after.append(s is not None)
            query += 0.05
        vs.add_local_position(int(boot * 1000), boot, 0.0, -10.0, 1000.0 + receipt)
        vs.add_attitude_quaternion(int(boot * 1000), [1.0, 0.0, 0.0, 0.0], 1000.0 + receipt)
    assert answered_after and all(answered_after), answered_after.count(False)


BAD_SAMPLES = [
    ('add_attitude_quaternion', ([math.nan, 0.0, 0.0, 1.0],)),
    ('add_attitude_quaternion', ([0.0, 0.0, 0.0, 0.0],)),
    ('add_attitude_quaternion', ([2.0, 0.0, 0.0, 0.0],)),
    ('add_attitude_quaternion', ([math.inf, 0.0, 0.0, 0.0],)),
    ('add_attitude', (math.nan, 0.0, 0.0)),
    ('add_attitude', (0.0, math.inf, 0.0)),
    ('add_local_position', (math.nan, 0.0, -5.0)),
    ('add_local_position', (0.0, -math.inf, -5.0)),
    ('add_local_position', (1e30, 0.0, -5.0)),
]


@pytest.mark.parametrize('method, args', BAD_SAMPLES)
def test_vehicle_state_refuses_non_finite_samples(method, args):
    """Cases 1 and 2: refuse non-finite vehicle state on arrival.

    A NaN/zero quaternion, NaN Euler angles or a NaN position from the autopilot is refused
    when it arrives, stores nothing, and the state stays queryable.
    """
    vs = VehicleState()
    for k in range(10):
        vs.add_local_position(1000 + 20 * k, 1.0, 2.0, -3.0, 50.0 + 0.02 * k)
        vs.add_attitude(1000 + 20 * k, 0.0, 0.0, 0.5, 50.0 + 0.02 * k)
    with pytest.raises(ValueError):
        getattr(vs, method)(1200, *args, 50.2)
    s = vs.at(50.18)
    assert s.position_ned == pytest.approx([1.0, 2.0, -3.0])
    np.testing.assert_allclose(s.rotation_ned_frd, matrix_from_rpy(0.0, 0.0, 0.5), atol=1e-9)
    f = landing_target_fields('px4_local_ned', P_FLU, Q_FLU, STAMP_US, vehicle=s)
    assert all(math.isfinite(v) for v in (f['x'], f['y'], f['z'], *f['q']))


def test_vehicle_state_is_safe_across_threads():
    """Case 18: the link thread appends while the pose callback interpolates.

    Unlocked, the query's iteration over a deque raised 'deque mutated during iteration'
    within a second. Each query asks for a time just behind the newest sample fed (unless the
    feeder runs a whole horizon ahead before the query runs): most must return a sample, and
    every sample's x must lie inside the range fed in, on the line it was fed along (x = 0.5
    m/s * boot time).
    """
    import sys
    import threading

    vs = VehicleState(horizon_s=5.0)
    stop, fed = threading.Event(), threading.Event()
    newest = [0.0]           # boot time (s) of the newest sample fed, once both streams have it
    errors = []

    def link():
        k = 0
        while not stop.is_set():
            t = 1000 + 20 * k
            vs.add_local_position(t, 0.01 * k, 0.0, -5.0, 10.0 + t / 1000)
            vs.add_attitude(t, 0.0, 0.0, 0.0, 10.0 + t / 1000)
            newest[0] = t / 1000
            if k:
                fed.set()       # two samples: a query half a sample back is inside them
            k += 1

    old = sys.getswitchinterval()
    sys.setswitchinterval(1e-6)
    thread = threading.Thread(target=link, daemon=True)
    thread.start()
    xs = []                  # (boot time queried, x answered)
    try:
        assert fed.wait(10.0)
        for _ in range(20000):
            boot = newest[0] - 0.01 - 1e-6 * (len(xs) % 9000)   # the last 0.01-0.019 s fed
            try:
                sample = vs.at(10.0 + boot)
            except RuntimeError as err:
                errors.append(err)
                break
            if sample is not None:
                xs.append((boot, sample.position_ned[0]))
    finally:
        stop.set()
        thread.join(timeout=5.0)
        sys.setswitchinterval(old)
    assert not errors, errors[0]
    assert len(xs) > 10000, len(xs)
    fed_max = 0.01 * (newest[0] * 1000 - 1000) / 20
    boots, x = np.array(xs).T
    assert x.min() >= 0.0 and x.max() <= fed_max + 1e-9
    np.testing.assert_allclose(x, 0.5 * (boots - 1.0), atol=1e-6)


@pytest.mark.parametrize('big', [1e39, -3.5e38, 1e200, 3.5e38])
def test_positions_beyond_float32_are_refused(big):
    """Case 3: a finite but huge position became inf after the float32 conversion."""
    for profile in PROFILES:
        for axis in range(3):
            p = [1.0, 0.5, -10.0]
            p[axis] = big
            with pytest.raises(ValueError, match='float32'):
                landing_target_fields(profile, p, Q_FLU, STAMP_US)
    vehicle = VehicleSample(np.array([3e38, 0.0, 0.0]), np.eye(3))
    with pytest.raises(ValueError, match='float32'):   # the composed sum overflows
        landing_target_fields('px4_local_ned', [3e38, 0.0, -10.0], Q_FLU, STAMP_US,
                              vehicle=vehicle)


def _random_number(rng):
    """Mostly ordinary numbers, often huge or tiny ones of either sign, sometimes NaN/inf."""
    r = rng.uniform()
    if r < 0.05:
        return float(rng.choice([math.nan, math.inf, -math.inf]))
    if r < 0.5:
        return float(rng.normal(0.0, 20.0))
    return float(rng.choice([-1.0, 1.0]) * 10.0 ** rng.uniform(-40.0, 300.0))


def test_no_landing_target_ever_carries_a_non_finite_number():
    """Cases 2/3, as a property: no message ever carries a non-finite number.

    Over random poses (positions, quaternions) and random vehicle states fed through
    VehicleState (which may refuse them), every message either is refused with ValueError or
    decodes, as the autopilot reads it, to finite numbers only.
    """
    rng = np.random.default_rng(2026)
    sent = refused = 0
    for trial in range(3000):
        vs = VehicleState()
        for k in range(3):
            t_ms, receipt = 1000 + 20 * k, 100.0 + 0.02 * k
            pos = [_random_number(rng) if rng.uniform() < 0.1 else float(rng.normal(0, 50))
                   for _ in range(3)]
            for add, args in (
                    (vs.add_local_position, pos),
                    (vs.add_attitude_quaternion, [[_random_number(rng) if rng.uniform() < 0.3
                                                   else float(v) for v in
                                                   rng.normal(size=4) / 2.0]]),
                    (vs.add_attitude, [_random_number(rng) if rng.uniform() < 0.3
                                       else float(rng.uniform(-3, 3)) for _ in range(3)])):
                try:
                    add(t_ms, *args, receipt)
                except ValueError:
                    pass
        vehicle = vs.at(100.03)
        position = [_random_number(rng) if rng.uniform() < 0.4 else float(rng.normal(0, 30))
                    for _ in range(3)]
        quaternion = [_random_number(rng) if rng.uniform() < 0.2 else float(v)
                      for v in rng.normal(size=4)]
        profile = PROFILES[trial % len(PROFILES)]
        size = (abs(_random_number(rng)), abs(_random_number(rng)))
        try:
            fields = landing_target_fields(profile, position, quaternion, STAMP_US, size,
                                           vehicle=vehicle)
        except ValueError:
            refused += 1
            continue
        m = _roundtrip(fields)
        values = [m.x, m.y, m.z, m.distance, m.size_x, m.size_y, m.angle_x, m.angle_y, *m.q]
        assert all(math.isfinite(v) for v in values), (profile, position, quaternion, fields)
        sent += 1
    # Both outcomes are exercised, in earnest.
    assert sent > 300 and refused > 300, (sent, refused)


def test_time_usec_must_be_a_uint64():
    for bad in (-1, 2**64):
        with pytest.raises(ValueError, match='time_usec'):
            landing_target_fields('ardupilot_body_frd', P_FLU, Q_FLU, bad)
