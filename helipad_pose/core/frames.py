# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""Rotations, frame conventions and the camera-to-vehicle extrinsics.

Conventions:
- Camera optical frame (REP 103): x right, y down, z forward.
- Camera link frame (REP 103 body convention, what a URDF joint to ``camera_link`` uses):
  x forward (along the optical axis), y left, z up.
- Vehicle body frame: FLU (x forward, y left, z up) in ROS; FRD in MAVLink. The one conversion
  between them is :func:`flu_to_frd` / :data:`FLU_TO_FRD`; the one between ENU and NED world frames
  is :data:`ENU_TO_NED`.
- Quaternions are (x, y, z, w), as in ``geometry_msgs``. Roll/pitch/yaw are the ROS fixed-axis
  convention: R = Rz(yaw) · Ry(pitch) · Rx(roll).
- ``a_R_b`` maps vectors expressed in frame b into frame a; ``a_t_b`` is b's origin in a.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Sequence

import numpy as np

from .errors import CalibrationError


#: Orientation of the camera optical frame in the camera link frame: optical z = link x (forward),
#: optical x = -link y (right), optical y = -link z (down).
LINK_R_OPTICAL = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])

#: FLU <-> FRD body frames (its own inverse): y and z change sign.
FLU_TO_FRD = np.diag([1.0, -1.0, -1.0])

#: ENU <-> NED world frames (its own inverse): swap x and y, negate z.
ENU_TO_NED = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])


def rot_x(angle: float) -> np.ndarray:
    """Rotation by ``angle`` (radians) about x."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(angle: float) -> np.ndarray:
    """Rotation by ``angle`` (radians) about y."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(angle: float) -> np.ndarray:
    """Rotation by ``angle`` (radians) about z."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def exp_so3(rotvec: np.ndarray) -> np.ndarray:
    """Rotation matrix of a rotation vector (axis × angle, radians), Rodrigues' formula."""
    # Scalar arithmetic: the pose fits call this every iteration, where a handful of float
    # operations beat a chain of small-array calls.
    x, y, z = np.asarray(rotvec, dtype=float).reshape(3).tolist()
    theta2 = x * x + y * y + z * z
    if theta2 < 1e-16:
        a, b = 1.0, 0.5
    elif not math.isfinite(theta2):
        # An infinite angle (or one whose square overflows) has no rotation: NaN throughout,
        # as numpy's sin and cos give, where math.sin would raise ValueError.
        return np.full((3, 3), math.nan)
    else:
        theta = math.sqrt(theta2)
        a, b = math.sin(theta) / theta, (1.0 - math.cos(theta)) / theta2
    # I + a W + b W², W the cross-product matrix of (x, y, z).
    xx, yy, zz, xy, xz, yz = x * x, y * y, z * z, x * y, x * z, y * z
    return np.array([[1.0 - b * (yy + zz), b * xy - a * z, b * xz + a * y],
                     [b * xy + a * z, 1.0 - b * (xx + zz), b * yz - a * x],
                     [b * xz - a * y, b * yz + a * x, 1.0 - b * (xx + yy)]])


def log_so3(R: np.ndarray) -> np.ndarray:
    """Rotation vector (radians) of a rotation matrix; the inverse of :func:`exp_so3`."""
    q = quaternion_from_matrix(R)
    v, w = np.array(q[:3]), q[3]
    s = math.sqrt(float(v.dot(v)))          # np.linalg.norm's own sum, without its wrapper
    if s < 1e-12:
        return 2.0 * v / max(w, 1e-12)
    return 2.0 * np.arctan2(s, w) * v / s


def rotation_angle(R: np.ndarray) -> float:
    """Angle (radians, 0..π) of a rotation matrix."""
    return float(np.arccos(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0)))


def quaternion_from_matrix(R: np.ndarray) -> tuple[float, float, float, float]:
    """(x, y, z, w) unit quaternion of a rotation matrix, with w >= 0."""
    # In plain floats (the same operations, in the same order, as on numpy scalars: the same
    # results, a third of the time); every published pose computes two of these.
    (m00, m01, m02), (m10, m11, m12), (m20, m21, m22) = \
        np.asarray(R, dtype=float)[:3, :3].tolist()
    tr = m00 + m11 + m22
    if tr > 0:
        s = 2.0 * math.sqrt(tr + 1.0)
        x, y, z, w = (m21 - m12) / s, (m02 - m20) / s, (m10 - m01) / s, 0.25 * s
    elif m00 > m11 and m00 > m22:
        s = 2.0 * math.sqrt(1.0 + m00 - m11 - m22)
        x, y, z, w = 0.25 * s, (m01 + m10) / s, (m02 + m20) / s, (m21 - m12) / s
    elif m11 > m22:
        s = 2.0 * math.sqrt(1.0 + m11 - m00 - m22)
        x, y, z, w = (m01 + m10) / s, 0.25 * s, (m12 + m21) / s, (m02 - m20) / s
    else:
        s = 2.0 * math.sqrt(1.0 + m22 - m00 - m11)
        x, y, z, w = (m02 + m20) / s, (m12 + m21) / s, 0.25 * s, (m10 - m01) / s
    n = math.sqrt(x * x + y * y + z * z + w * w)
    x, y, z, w = x / n, y / n, z / n, w / n
    if w < 0:
        x, y, z, w = -x, -y, -z, -w
    return (x, y, z, w)


def matrix_from_quaternion(q: Sequence[float]) -> np.ndarray:
    """Rotation matrix of an (x, y, z, w) quaternion (normalised first).

    Raises:
        CalibrationError: for a zero-length or non-finite quaternion.
    """
    x, y, z, w = (float(v) for v in q)
    n = np.sqrt(x * x + y * y + z * z + w * w)
    if not np.isfinite(n) or n < 1e-9:
        raise CalibrationError(f'quaternion {tuple(q)} is not a rotation (zero or non-finite)')
    x, y, z, w = x / n, y / n, z / n, w / n
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


@dataclass(frozen=True)
class PoseFields:
    """A pose laid out as ``geometry_msgs/Pose``, in plain floats.

    ``position`` (x, y, z), metres, and ``orientation`` (x, y, z, w). The one source both
    message kinds are filled from: rclpy messages (the node) and rosbags dataclasses (replay's
    bag, the recordings).
    """

    position: tuple[float, float, float]
    orientation: tuple[float, float, float, float]

    @classmethod
    def from_matrix(cls, rotation: np.ndarray, position: np.ndarray) -> 'PoseFields':
        """From a rotation matrix (frame of the pose -> parent frame) and a position."""
        x, y, z = (float(v) for v in np.asarray(position, float).reshape(3))
        return cls((x, y, z), tuple(float(v) for v in quaternion_from_matrix(rotation)))


def matrix_from_rpy(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """R = Rz(yaw) · Ry(pitch) · Rx(roll), radians (ROS fixed-axis roll/pitch/yaw)."""
    return rot_z(yaw) @ rot_y(pitch) @ rot_x(roll)


def rpy_from_matrix(R: np.ndarray) -> tuple[float, float, float]:
    """(roll, pitch, yaw) radians of a rotation matrix; the inverse of :func:`matrix_from_rpy`."""
    pitch = float(np.arcsin(np.clip(-R[2, 0], -1.0, 1.0)))
    if abs(R[2, 0]) < 1 - 1e-12:
        roll = float(np.arctan2(R[2, 1], R[2, 2]))
        yaw = float(np.arctan2(R[1, 0], R[0, 0]))
    else:  # gimbal lock: put everything into yaw
        roll = 0.0
        yaw = float(np.arctan2(-R[0, 1], R[1, 1]))
    return roll, pitch, yaw


def flu_to_frd(v: np.ndarray) -> np.ndarray:
    """Convert a vector (or (N, 3) vectors) between the FLU and FRD body frames."""
    return np.asarray(v, dtype=float) @ FLU_TO_FRD


def pan_tilt_swing_matrix(pan: float, tilt: float, swing: float) -> np.ndarray:
    """Orientation ``vehicle_R_optical`` of a camera given by pan, tilt and swing (radians).

    The reference camera looks forward along the vehicle's x axis, image right = vehicle right,
    image down = vehicle down. Then, in this order: ``swing`` turns the camera about its optical
    axis (positive turns image x toward image y), ``tilt`` turns the optical axis down (positive
    down, about the vehicle's lateral axis), ``pan`` turns it right (positive clockwise seen from
    above, about the vehicle's vertical axis). Vehicle frame FLU. This replaces the paper's
    Eq. (1), whose printed entries are garbled; see :meth:`Extrinsics.paper_eq1` for that form.
    """
    return rot_z(-pan) @ rot_y(tilt) @ LINK_R_OPTICAL @ rot_z(swing)


def _finite_vector(values: Sequence[float], size: int, name: str) -> np.ndarray:
    arr = np.asarray(values, dtype=float).ravel()
    if arr.size != size or not np.all(np.isfinite(arr)):
        raise CalibrationError(f'{name} must be {size} finite numbers, got {values!r}')
    return arr


@dataclass(frozen=True)
class Extrinsics:
    """Pose of the camera optical frame in the vehicle body frame (FLU).

    Attributes:
        rotation: ``vehicle_R_optical`` (3, 3).
        translation: ``vehicle_t_optical``, the camera's optical centre in the vehicle frame, m.
    """

    rotation: np.ndarray
    translation: np.ndarray

    def __post_init__(self) -> None:
        R = np.asarray(self.rotation, dtype=float)
        if R.shape != (3, 3) or not np.all(np.isfinite(R)):
            raise CalibrationError('extrinsic rotation must be a finite 3x3 matrix')
        if np.abs(R @ R.T - np.eye(3)).max() > 1e-6 or np.linalg.det(R) < 0:
            raise CalibrationError('extrinsic rotation is not a proper rotation matrix')
        object.__setattr__(self, 'rotation', R)
        object.__setattr__(self, 'translation',
                           _finite_vector(self.translation, 3, 'extrinsic translation'))

    @classmethod
    def identity(cls) -> 'Extrinsics':
        """Vehicle frame = camera optical frame (the paper's simulations)."""
        return cls(np.eye(3), np.zeros(3))

    @classmethod
    def from_quaternion(cls, translation: Sequence[float],
                        quaternion: Sequence[float]) -> 'Extrinsics':
        """From the optical frame's position and (x, y, z, w) orientation in the vehicle frame.

        This is what ``tf2_echo <vehicle_frame> <camera_optical_frame>`` prints.
        """
        return cls(matrix_from_quaternion(_finite_vector(quaternion, 4, 'quaternion')),
                   np.asarray(translation, dtype=float))

    @classmethod
    def from_rpy(cls, translation: Sequence[float], roll: float, pitch: float,
                 yaw: float) -> 'Extrinsics':
        """From the camera *link* frame's roll/pitch/yaw (radians) in the vehicle frame.

        As in a URDF joint: zero angles = camera looking forward; ``pitch = +π/2`` = looking
        straight down (image top toward the vehicle's nose).
        """
        rpy = _finite_vector((roll, pitch, yaw), 3, 'roll/pitch/yaw')
        return cls(matrix_from_rpy(*rpy) @ LINK_R_OPTICAL, np.asarray(translation, dtype=float))

    @classmethod
    def from_pan_tilt_swing(cls, translation: Sequence[float], pan: float, tilt: float,
                            swing: float) -> 'Extrinsics':
        """From the paper's pan/tilt/swing angles (radians); see :func:`pan_tilt_swing_matrix`."""
        pts = _finite_vector((pan, tilt, swing), 3, 'pan/tilt/swing')
        return cls(pan_tilt_swing_matrix(*pts), np.asarray(translation, dtype=float))

    def paper_eq1(self) -> tuple[np.ndarray, np.ndarray]:
        """Return the paper's Eq. (1) form: (R, d) with ``(x', y', z') = ((x, y, z) - d) · R``.

        (x, y, z) is a point in the camera frame (row vector), (x', y', z') the same point in the
        vehicle frame, d the vehicle origin in the camera frame.
        """
        R = self.rotation.T
        return R, -R @ self.translation

    def point_to_vehicle(self, p_camera: np.ndarray) -> np.ndarray:
        """(3,) or (N, 3) points from the camera optical frame to the vehicle frame, metres."""
        return np.asarray(p_camera, dtype=float) @ self.rotation.T + self.translation

    def pose_to_vehicle(self, rotation: np.ndarray,
                        translation: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``camera_R_marker, camera_t_marker`` -> ``vehicle_R_marker, vehicle_t_marker``."""
        return self.rotation @ rotation, self.point_to_vehicle(translation)

    def covariance_to_vehicle(self, covariance: np.ndarray) -> np.ndarray:
        """Return a 6×6 [x y z rx ry rz] covariance from the camera frame to the vehicle frame.

        Position and the small-angle rotation (expressed in the parent frame) both turn with the
        extrinsic rotation; the fixed lever arm adds no uncertainty.
        """
        G = np.zeros((6, 6))
        G[:3, :3] = self.rotation
        G[3:, 3:] = self.rotation
        return G @ np.asarray(covariance, dtype=float) @ G.T
