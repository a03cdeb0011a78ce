# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""Rotations, extrinsics and frame conventions."""

from helipad_pose import CalibrationError, Extrinsics
from helipad_pose.core.frames import (ENU_TO_NED, exp_so3, FLU_TO_FRD, flu_to_frd, log_so3,
                                      matrix_from_quaternion, matrix_from_rpy,
                                      pan_tilt_swing_matrix, quaternion_from_matrix,
                                      rpy_from_matrix)
import numpy as np
import pytest


def _random_rotation(rng):
    q = rng.normal(size=4)
    return matrix_from_quaternion(q / np.linalg.norm(q))


def test_quaternion_round_trip(rng):
    for _ in range(50):
        R = _random_rotation(rng)
        q = quaternion_from_matrix(R)
        assert q[3] >= 0 and np.linalg.norm(q) == pytest.approx(1.0)
        np.testing.assert_allclose(matrix_from_quaternion(q), R, atol=1e-12)


def test_rpy_round_trip_and_convention(rng):
    for _ in range(50):
        rpy = rng.uniform([-3, -1.5, -3], [3, 1.5, 3])
        np.testing.assert_allclose(rpy_from_matrix(matrix_from_rpy(*rpy)), rpy, atol=1e-10)
    # Positive yaw turns x toward y (REP 103).
    np.testing.assert_allclose(matrix_from_rpy(0, 0, np.pi / 2) @ [1, 0, 0], [0, 1, 0],
                               atol=1e-12)


def test_so3_exp_log(rng):
    for _ in range(20):
        w = rng.normal(size=3)
        w *= rng.uniform(0, 3.0) / np.linalg.norm(w)
        np.testing.assert_allclose(log_so3(exp_so3(w)), w, atol=1e-9)


@pytest.mark.parametrize('rotvec', [[np.inf, 0.0, 0.0], [0.0, -np.inf, 1.0], [1e200, 0.0, 0.0],
                                    [np.nan, 0.0, 0.0]])
def test_so3_exp_of_a_non_finite_angle_is_nan(rotvec):
    # As numpy's sin and cos give it; math.sin(inf) raises ValueError, which no caller expects
    # (a diverged Gauss-Newton step, a prediction from corrupt poses).
    assert np.isnan(exp_so3(rotvec)).all()


def test_down_looking_camera_from_rpy():
    ext = Extrinsics.from_rpy([0.1, 0.0, -0.05], 0.0, np.pi / 2, 0.0)
    # Optical axis (z) points down, image top (-y optical) toward the nose, image right = right.
    np.testing.assert_allclose(ext.rotation @ [0, 0, 1], [0, 0, -1], atol=1e-12)
    np.testing.assert_allclose(ext.rotation @ [0, -1, 0], [1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(ext.rotation @ [1, 0, 0], [0, -1, 0], atol=1e-12)
    # A point 10 m below the camera is 10 m below the camera's mount in the vehicle frame.
    np.testing.assert_allclose(ext.point_to_vehicle([0, 0, 10.0]), [0.1, 0.0, -10.05])


def test_quaternion_and_rpy_forms_agree():
    a = Extrinsics.from_rpy([0.2, 0.0, 0.1], 0.1, 0.7, -0.3)
    b = Extrinsics.from_quaternion([0.2, 0.0, 0.1], quaternion_from_matrix(a.rotation))
    np.testing.assert_allclose(a.rotation, b.rotation, atol=1e-12)


def _look_direction(pan, tilt, swing):
    """Independent construction: optical axis from the angles, image axes by cross products."""
    f = np.array([np.cos(tilt) * np.cos(pan), -np.cos(tilt) * np.sin(pan), -np.sin(tilt)])
    right = np.cross(f, [0, 0, 1.0])
    right /= np.linalg.norm(right)
    down = np.cross(f, right)
    c, s = np.cos(swing), np.sin(swing)
    return np.column_stack([c * right + s * down, -s * right + c * down, f])


@pytest.mark.parametrize('pan, tilt, swing', [
    (0, 0, 0), (0.3, 0, 0), (0, 0.5, 0), (0, 0, 0.4), (-1.1, 0.9, 0.2), (2.5, -0.3, -1.0),
    (0.7, 1.2, 3.0)])
def test_pan_tilt_swing_against_independent_construction(pan, tilt, swing):
    np.testing.assert_allclose(pan_tilt_swing_matrix(pan, tilt, swing),
                               _look_direction(pan, tilt, swing), atol=1e-12)


def test_paper_eq1_form_is_the_same_transform(rng):
    ext = Extrinsics.from_pan_tilt_swing([0.3, -0.1, -0.2], 0.4, 0.8, -0.2)
    R, d = ext.paper_eq1()
    pts = rng.normal(size=(10, 3))
    np.testing.assert_allclose((pts - d) @ R, ext.point_to_vehicle(pts), atol=1e-12)


def test_pose_and_covariance_to_vehicle(rng):
    ext = Extrinsics.from_rpy([0.1, 0.2, -0.3], 0.05, 1.2, 0.4)
    R_cm = _random_rotation(rng)
    t_cm = np.array([1.0, -2.0, 15.0])
    R_vm, t_vm = ext.pose_to_vehicle(R_cm, t_cm)
    X = rng.normal(size=(5, 3))
    np.testing.assert_allclose(X @ R_vm.T + t_vm, ext.point_to_vehicle(X @ R_cm.T + t_cm),
                               atol=1e-12)
    A = rng.normal(size=(6, 6))
    cov = A @ A.T
    cov_v = ext.covariance_to_vehicle(cov)
    # Position variance along a camera direction equals that along its vehicle image.
    d = np.array([0.0, 0.0, 1.0])
    dv = ext.rotation @ d
    assert dv @ cov_v[:3, :3] @ dv == pytest.approx(d @ cov[:3, :3] @ d)
    assert np.trace(cov_v) == pytest.approx(np.trace(cov))


def test_flu_frd_and_enu_ned():
    np.testing.assert_array_equal(flu_to_frd([1.0, 2.0, 3.0]), [1.0, -2.0, -3.0])
    np.testing.assert_array_equal(FLU_TO_FRD @ FLU_TO_FRD, np.eye(3))
    np.testing.assert_array_equal(ENU_TO_NED @ [1.0, 2.0, 3.0], [2.0, 1.0, -3.0])


@pytest.mark.parametrize('bad', [
    lambda: Extrinsics.from_quaternion([0, 0, 0], [0, 0, 0, 0]),
    lambda: Extrinsics.from_quaternion([0, 0, float('nan')], [0, 0, 0, 1]),
    lambda: Extrinsics.from_rpy([0, 0], 0, 0, 0),
    lambda: Extrinsics(np.diag([1.0, 1.0, -1.0]), np.zeros(3)),
])
def test_invalid_extrinsics(bad):
    with pytest.raises(CalibrationError):
        bad()
