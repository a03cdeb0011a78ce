"""MAVLink ``LANDING_TARGET`` (id 149) fields from the landing site's pose, per autopilot.

No ROS import and no link here: the values are computed from a pose in the vehicle body frame
(REP 103 FLU, metres) and, for PX4's local-frame profile, the vehicle's own position and
attitude. :mod:`helipad_pose.bridge` sends them.

What each autopilot reads (from their sources):

- ArduPilot ``AC_PrecLand_MAVLink::handle_msg``: the frame must be ``MAV_FRAME_BODY_FRD`` or
  ``MAV_FRAME_LOCAL_FRD`` or the message is dropped. With ``position_valid = 1`` it takes
  ``(x, y, z) / distance`` as the unit line of sight, without renormalising, so ``distance``
  must be > 0 and equal ``|(x, y, z)|``. With ``position_valid = 0`` it builds the line of
  sight as ``(-tan(angle_y), tan(angle_x), 1)`` normalised: ``angle_x`` positive to the right,
  ``angle_y`` positive aft, radians. ``AC_PrecLand::retrieve_los_meas`` rotates that vector
  only when ``PLND_ORIENT`` is not its down-facing default, so keep the default: the vector
  sent here is already in the body frame.
- PX4 ``MavlinkReceiver::handle_message_landing_target``: ``position_valid = 1`` is accepted
  only with ``MAV_FRAME_LOCAL_NED``, and x, y, z are then the target's absolute position in
  PX4's local NED frame (``landing_target_pose.x_abs``...), stamped through TIMESYNC from
  ``time_usec``. With ``position_valid = 0`` the message becomes an ``irlock_report`` whose
  ``pos_x``/``pos_y`` are ``angle_x``/``angle_y``, read by the landing target estimator as
  tangents of a ray (tan_x, tan_y, 1) in the sensor frame, which ``LTEST_SENS_ROT`` turns into
  the body frame; its default, 2 (yaw 90°), makes sensor x = body right and sensor y = aft.
"""

from __future__ import annotations

import math
from bisect import bisect_left
from collections import deque
from dataclasses import dataclass

import numpy as np

from .frames import FLU_TO_FRD, matrix_from_quaternion, matrix_from_rpy, quaternion_from_matrix

PROFILES = ('ardupilot_body_frd', 'ardupilot_angles', 'px4_local_ned', 'px4_angles')

# MAVLink enum values (common.xml), kept here so this module needs no pymavlink import.
MAV_FRAME_LOCAL_NED = 1
MAV_FRAME_BODY_FRD = 12
LANDING_TARGET_TYPE_VISION_FIDUCIAL = 2


def _f32(v: float) -> float:
    return float(np.float32(v))


def _wxyz(R: np.ndarray) -> list[float]:
    x, y, z, w = quaternion_from_matrix(R)
    return [_f32(w), _f32(x), _f32(y), _f32(z)]


@dataclass
class VehicleSample:
    """The vehicle's local NED position and attitude at one instant."""

    position_ned: np.ndarray     # metres
    rotation_ned_frd: np.ndarray  # body FRD -> local NED


class VehicleState:
    """Recent ``LOCAL_POSITION_NED`` and attitude samples, queried at an image's time.

    The autopilot stamps them with its boot time; the offset to our clock is estimated as the
    smallest (receipt time − boot time) seen recently, i.e. the sample that came through with
    the least delay. Queries interpolate position linearly and attitude by slerp.

    Args:
        horizon_s: how much history is kept, seconds.
        max_extrapolation_s: how far past the newest sample a query may reach.
    """

    def __init__(self, horizon_s: float = 5.0, max_extrapolation_s: float = 0.05) -> None:
        self.horizon_s = horizon_s
        self.max_extrapolation_s = max_extrapolation_s
        self._pos: deque[tuple[float, np.ndarray]] = deque()
        self._att: deque[tuple[float, np.ndarray]] = deque()
        self._offsets: deque[tuple[float, float]] = deque()  # (receipt, receipt - boot)

    def _note_offset(self, boot_s: float, receipt_s: float) -> None:
        self._offsets.append((receipt_s, receipt_s - boot_s))
        while self._offsets and receipt_s - self._offsets[0][0] > 10.0:
            self._offsets.popleft()

    @property
    def offset_s(self) -> float | None:
        """Our clock minus the autopilot's boot clock, seconds (None before any sample)."""
        return min(o for _, o in self._offsets) if self._offsets else None

    def _push(self, buf: deque, t: float, value: np.ndarray) -> None:
        if buf and t < buf[-1][0]:
            buf.clear()  # the autopilot rebooted (its clock went back)
        buf.append((t, value))
        while buf and t - buf[0][0] > self.horizon_s:
            buf.popleft()

    def add_local_position(self, time_boot_ms: int, x: float, y: float, z: float,
                           receipt_s: float) -> None:
        """A LOCAL_POSITION_NED sample."""
        t = time_boot_ms / 1000.0
        self._note_offset(t, receipt_s)
        self._push(self._pos, t, np.array([x, y, z], dtype=float))

    def add_attitude_quaternion(self, time_boot_ms: int, q_wxyz: list[float],
                                receipt_s: float) -> None:
        """An ATTITUDE_QUATERNION sample (q1..q4 = w, x, y, z; FRD body to NED)."""
        t = time_boot_ms / 1000.0
        self._note_offset(t, receipt_s)
        w, x, y, z = q_wxyz
        self._push(self._att, t, np.array([x, y, z, w], dtype=float))

    def add_attitude(self, time_boot_ms: int, roll: float, pitch: float, yaw: float,
                     receipt_s: float) -> None:
        """An ATTITUDE sample (radians, FRD body to NED, ZYX Euler)."""
        t = time_boot_ms / 1000.0
        self._note_offset(t, receipt_s)
        q = quaternion_from_matrix(matrix_from_rpy(roll, pitch, yaw))
        self._push(self._att, t, np.array(q, dtype=float))

    def at(self, time_s: float) -> VehicleSample | None:
        """The vehicle's state at ``time_s`` (our clock), or None if it is not known then."""
        offset = self.offset_s
        if offset is None or not self._pos or not self._att:
            return None
        t = time_s - offset
        p = self._interp(self._pos, t, lambda a, b, s: a + s * (b - a))
        q = self._interp(self._att, t, _slerp)
        if p is None or q is None:
            return None
        return VehicleSample(p, matrix_from_quaternion(q))

    def _interp(self, buf: deque, t: float, mix):
        times = [s[0] for s in buf]
        if t < times[0] - 1e-3 or t > times[-1] + self.max_extrapolation_s:
            return None
        if t >= times[-1]:
            return buf[-1][1]
        k = bisect_left(times, t)
        if k == 0:
            return buf[0][1]
        (t0, a), (t1, b) = buf[k - 1], buf[k]
        s = (t - t0) / (t1 - t0) if t1 > t0 else 0.0
        return mix(a, b, s)


def _slerp(q0: np.ndarray, q1: np.ndarray, s: float) -> np.ndarray:
    d = float(q0 @ q1)
    if d < 0:
        q1, d = -q1, -d
    if d > 0.9995:
        q = q0 + s * (q1 - q0)
    else:
        th = math.acos(d)
        q = (math.sin((1 - s) * th) * q0 + math.sin(s * th) * q1) / math.sin(th)
    return q / np.linalg.norm(q)


def landing_target_fields(profile: str, position_flu: np.ndarray, quaternion_flu,
                          stamp_us: int, marker_size: tuple[float, float] = (1.8, 3.0),
                          target_num: int = 0, vehicle: VehicleSample | None = None) -> dict:
    """The LANDING_TARGET fields for one pose, as the chosen autopilot reads them.

    Args:
        profile: one of :data:`PROFILES`.
        position_flu: H centre relative to the vehicle, body FLU, metres.
        quaternion_flu: (x, y, z, w) marker frame -> body FLU.
        stamp_us: image acquisition time, microseconds (our clock).
        marker_size: (width, height) of the H, metres: ``size_x`` / ``size_y`` are its angular
            width and height seen from ``distance``.
        target_num: the target id.
        vehicle: the vehicle's state at ``stamp_us`` (``px4_local_ned`` only).

    Returns:
        Keyword arguments of ``landing_target_send`` (q in MAVLink's w, x, y, z order).

    Raises:
        ValueError: for an unknown profile, a non-finite pose, a target that is not below the
            vehicle's horizon for an angle profile, or a missing vehicle state for
            ``px4_local_ned``.
    """
    if profile not in PROFILES:
        raise ValueError(f'unknown profile {profile!r}; one of {", ".join(PROFILES)}')
    p_flu = np.asarray(position_flu, dtype=float)
    if p_flu.shape != (3,) or not np.all(np.isfinite(p_flu)):
        raise ValueError('target position must be 3 finite numbers')
    R_flu = matrix_from_quaternion(quaternion_flu)
    # The one FLU -> FRD conversion (frames.FLU_TO_FRD): the marker frame itself is unchanged.
    p = FLU_TO_FRD @ p_flu
    R_frd = FLU_TO_FRD @ R_flu
    x, y, z = (_f32(v) for v in p)
    # ArduPilot divides (x, y, z) by distance without renormalising: make them agree exactly
    # in the single precision the message carries.
    distance = _f32(math.sqrt(x * x + y * y + z * z))
    if distance <= 0:
        raise ValueError('target at the vehicle origin: no line of sight')
    width, height = marker_size
    size_x = _f32(2.0 * math.atan2(0.5 * width, distance))
    size_y = _f32(2.0 * math.atan2(0.5 * height, distance))
    fields = dict(time_usec=int(stamp_us), target_num=int(target_num),
                  frame=MAV_FRAME_BODY_FRD, distance=distance, size_x=size_x, size_y=size_y,
                  type=LANDING_TARGET_TYPE_VISION_FIDUCIAL)
    below = z > 1e-6
    if profile in ('ardupilot_angles', 'px4_angles') and not below:
        raise ValueError('target is not below the vehicle: no angles to send')
    if not below:
        angle_x = angle_y = 0.0
    elif profile.startswith('px4'):
        # Tangents in the IRLock sensor frame with LTEST_SENS_ROT = 2 (yaw 90°): sensor x =
        # body right, sensor y = body aft.
        angle_x, angle_y = _f32(y / z), _f32(-x / z)
    else:
        # ArduPilot: line of sight = (-tan(angle_y), tan(angle_x), 1) in body FRD.
        angle_x, angle_y = _f32(math.atan2(y, z)), _f32(math.atan2(-x, z))
    fields.update(angle_x=angle_x, angle_y=angle_y)
    if profile == 'px4_local_ned':
        if vehicle is None:
            raise ValueError('px4_local_ned needs the vehicle position and attitude at the '
                             'image time (LOCAL_POSITION_NED and ATTITUDE_QUATERNION)')
        p_ned = vehicle.position_ned + vehicle.rotation_ned_frd @ p
        fields.update(frame=MAV_FRAME_LOCAL_NED, x=_f32(p_ned[0]), y=_f32(p_ned[1]),
                      z=_f32(p_ned[2]), q=_wxyz(vehicle.rotation_ned_frd @ R_frd),
                      position_valid=1)
    else:
        fields.update(x=x, y=y, z=z, q=_wxyz(R_frd),
                      position_valid=1 if profile == 'ardupilot_body_frd' else 0)
    return fields
