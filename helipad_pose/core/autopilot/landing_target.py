# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""MAVLink ``LANDING_TARGET`` (id 149) fields from the landing site's pose, per autopilot.

No ROS import and no link here: the values are computed from a pose in the vehicle body frame
(REP 103 FLU, metres) and, for PX4's local-frame profile, the vehicle's own position and
attitude. :mod:`helipad_pose.ros.bridge` sends them.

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

import numpy as np

from .vehicle_state import VehicleSample
from ..frames import FLU_TO_FRD, matrix_from_quaternion, quaternion_from_matrix


PROFILES = ('ardupilot_body_frd', 'ardupilot_angles', 'px4_local_ned', 'px4_angles')

# MAVLink enum values (common.xml), kept here so this module needs no pymavlink import.
MAV_FRAME_LOCAL_NED = 1
MAV_FRAME_BODY_FRD = 12
LANDING_TARGET_TYPE_VISION_FIDUCIAL = 2


#: The largest finite float32: LANDING_TARGET carries float32, anything larger would be inf.
F32_MAX = float(np.finfo(np.float32).max)


def _f32(v: float) -> float:
    """``v`` as the float32 the message carries; ValueError if it would not be finite."""
    if not abs(v) <= F32_MAX:   # also false for NaN
        raise ValueError(f'{v} is not a finite float32')
    return float(np.float32(v))


def _wxyz(R: np.ndarray) -> list[float]:
    x, y, z, w = quaternion_from_matrix(R)
    return [_f32(w), _f32(x), _f32(y), _f32(z)]


def landing_target_fields(profile: str, position_flu: np.ndarray, quaternion_flu,
                          stamp_us: int, marker_size: tuple[float, float] = (1.8, 3.0),
                          target_num: int = 0, vehicle: VehicleSample | None = None) -> dict:
    """Return the LANDING_TARGET fields for one pose, as the chosen autopilot reads them.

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
        ValueError: for an unknown profile, a non-finite pose, a field that would not be finite
            in float32, a time that is not a uint64, a target that is not below the vehicle's
            horizon for an angle profile, or a missing vehicle state for ``px4_local_ned``.
    """
    if profile not in PROFILES:
        raise ValueError(f'unknown profile {profile!r}; one of {", ".join(PROFILES)}')
    if not 0 <= int(stamp_us) < 2**64:
        raise ValueError(f'time_usec {stamp_us} is not a uint64 time')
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
    fields = {'time_usec': int(stamp_us), 'target_num': int(target_num),
              'frame': MAV_FRAME_BODY_FRD, 'distance': distance, 'size_x': size_x,
              'size_y': size_y, 'type': LANDING_TARGET_TYPE_VISION_FIDUCIAL}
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
    _check_finite(fields)
    return fields


def _check_finite(fields: dict) -> None:
    """Refuse a message that would carry a non-finite number.

    Every float field went through :func:`_f32`; this is the last guard over the whole message,
    so that no field added later can slip through unconverted.
    """
    for name, value in fields.items():
        for v in (value if isinstance(value, list) else [value]):
            if isinstance(v, float) and not abs(v) <= F32_MAX:
                raise ValueError(f'LANDING_TARGET {name} would not be finite in float32 ({v})')
