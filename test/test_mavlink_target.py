"""LANDING_TARGET fields per profile, checked against independent computations and decoded
through pymavlink (pack -> decode) the way the autopilot receives them."""

import math
import os

import numpy as np
import pytest

os.environ.setdefault('MAVLINK20', '1')
from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

from helipad_pose.core.frames import matrix_from_rpy, quaternion_from_matrix  # noqa: E402
from helipad_pose.core.mavlink_target import (PROFILES, VehicleSample, VehicleState,  # noqa: E402
                                         landing_target_fields)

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
    """What AC_PrecLand_MAVLink::handle_msg makes of a message (independently written)."""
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
    assert vs.offset_s == pytest.approx(1000.005, abs=1e-6)
    s = vs.at(1000.0 + 10.5 + 0.005)          # boot time 10.5 s -> k = 25
    assert s.position_ned[0] == pytest.approx(2.5, abs=1e-6)
    yaw = math.atan2(s.rotation_ned_frd[1, 0], s.rotation_ned_frd[0, 0])
    assert yaw == pytest.approx(0.25, abs=1e-6)
    assert vs.at(1000.0 + 5.0) is None          # before the history
    assert vs.at(1000.0 + 12.0) is None         # too far past the newest sample
