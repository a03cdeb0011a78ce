# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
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

from bisect import bisect_left
from collections import deque
from dataclasses import dataclass
import math
import threading

import numpy as np

from .frames import FLU_TO_FRD, matrix_from_quaternion, matrix_from_rpy, quaternion_from_matrix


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


@dataclass
class VehicleSample:
    """The vehicle's local NED position and attitude at one instant."""

    position_ned: np.ndarray     # metres
    rotation_ned_frd: np.ndarray  # body FRD -> local NED


@dataclass(frozen=True)
class ClockFit:
    """Our clock as a line of the autopilot's boot clock: ``ours = offset_s + rate * boot``.

    ``rate`` is our seconds per autopilot second (1/0.88 for an autopilot running at 0.88x
    wall time); ``offset_s`` includes the smallest transport delay seen.
    """

    offset_s: float
    rate: float

    def to_boot(self, ours_s: float) -> float:
        """Our time (seconds) -> the autopilot's boot time (seconds)."""
        return (ours_s - self.offset_s) / self.rate


#: A vehicle-state sample more than this far behind the newest one means the autopilot
#: rebooted (its boot clock went back); a smaller step back is a reordered packet, dropped.
REBOOT_STEP_S = 1.0
#: Rates (our seconds per autopilot second) outside this are not a clock, they are a fault.
RATE_LIMITS = (0.5, 2.0)
#: A step of (receipt - boot time) between consecutive samples beyond this (seconds, plus what
#: the largest allowed rate explains over their boot-time gap) means our clock jumped: sim time
#: restarted, a bag looped, the wall clock was set. The clock fit starts again. A step back is
#: a jump at once (no delay makes a sample arrive early); a step forward is also what a link
#: that held samples back and delivers them in a burst looks like, see CLOCK_JUMP_CONFIRM_S.
CLOCK_JUMP_S = 1.0
#: A step forward is a jump of our clock only when the samples of the following this many
#: seconds (our clock) all arrive more than CLOCK_JUMP_S later than the clock fit from before
#: it says. A burst of held-back samples drains sooner and is followed by samples on time:
#: restarting the fit from the burst's delayed samples cost seconds of vehicle state.
CLOCK_JUMP_CONFIRM_S = 0.5
#: ... and only if over those seconds the samples arrived at least this fraction of the clock
#: fit's pace: a backlog drains faster (a 57600-baud radio emptying its buffer: about half).
#: The clock fit tells a backlog's run of samples from the clock's by the same pace.
JUMP_PACE = 0.8
#: After a step forward, samples are on time again when they arrive within this (seconds) of
#: the clock fit from before it.
ON_TIME_S = 0.1
#: |LOCAL_POSITION_NED| beyond this (metres) is not a local position.
MAX_LOCAL_POSITION_M = 1e7


class VehicleState:
    """Recent ``LOCAL_POSITION_NED`` and attitude samples, queried at an image's time.

    The autopilot stamps them with its boot time, whose clock need not tick at our rate (PX4's
    SIH simulator ran at 0.88x wall time). Our clock is fitted as a line of it, ``ours = offset
    + rate * boot``, over the last ``clock_window_s``: the samples are binned by boot time, the
    least-delayed one of each bin (the lower envelope of receipt − boot) is kept, and the line
    is the edge of their lower convex hull that is the clock (see ``_supporting_rate``), so
    samples a link held back change nothing and a query while they arrive is not answered.
    With less than ``min_rate_span_s`` of history the rate is taken as 1. Queries map an image
    time to boot time through the fit, interpolate position linearly and attitude by slerp,
    and reach at most ``max_extrapolation_s`` (autopilot seconds) past the newest sample.

    When our clock jumps (``CLOCK_JUMP_S``), the clock history before the jump is forgotten:
    at once for a step back, after ``CLOCK_JUMP_CONFIRM_S`` for a step forward (samples that
    the link held back and delivers in a burst look the same at first, and are no jump). While
    a step forward is judged, no query is answered. Known limit: a backlog that drains at
    ``JUMP_PACE`` or more of the autopilot's pace is taken for a jump of our clock.

    Every sample must be finite (and a quaternion of unit length): an ``add_*`` call raises
    ``ValueError`` for one that is not, and stores nothing.

    Thread safety: the link thread adds samples while the pose callback queries them. One lock
    guards every deque and the cached fit; each public method holds it for its whole body, so a
    query never iterates a deque that is being appended to.

    Args:
        horizon_s: how much history is kept for interpolation, autopilot seconds.
        max_extrapolation_s: how far past the newest sample a query may reach.
        clock_window_s: how much history the clock fit uses, autopilot seconds.
        min_rate_span_s: the history needed before the rate is estimated, autopilot seconds.
    """

    def __init__(self, horizon_s: float = 5.0, max_extrapolation_s: float = 0.05,
                 clock_window_s: float = 10.0, min_rate_span_s: float = 2.0) -> None:
        self.horizon_s = horizon_s
        self.max_extrapolation_s = max_extrapolation_s
        self.clock_window_s = clock_window_s
        self.min_rate_span_s = min_rate_span_s
        self._lock = threading.Lock()
        self._pos: deque[tuple[float, np.ndarray]] = deque()
        self._att: deque[tuple[float, np.ndarray]] = deque()
        self._clock: deque[tuple[float, float]] = deque()  # (boot, receipt), seconds
        self._fit: ClockFit | None = None
        self._fit_stale = True
        # A step forward not yet judged: (our clock fit before it, receipt and boot time of its
        # first sample).
        self._ahead: tuple[ClockFit, float, float] | None = None

    # Samples --------------------------------------------------------------------------------

    def add_local_position(self, time_boot_ms: int, x: float, y: float, z: float,
                           receipt_s: float) -> None:
        """Add a LOCAL_POSITION_NED sample (metres, local NED); ValueError if not finite."""
        p = np.array([x, y, z], dtype=float)
        if not np.all(np.isfinite(p)) or np.max(np.abs(p)) > MAX_LOCAL_POSITION_M:
            raise ValueError(f'LOCAL_POSITION_NED ({x}, {y}, {z}) is not a finite local '
                             'position')
        self._add(self._pos, time_boot_ms, receipt_s, p)

    def add_attitude_quaternion(self, time_boot_ms: int, q_wxyz: list[float],
                                receipt_s: float) -> None:
        """Add an ATTITUDE_QUATERNION sample (q1..q4 = w, x, y, z; FRD body to NED)."""
        w, x, y, z = (float(v) for v in q_wxyz)
        q = np.array([x, y, z, w])
        n = math.hypot(x, y, z, w)
        # The autopilot sends a unit quaternion (float32); anything far from it is corrupt.
        if not math.isfinite(n) or abs(n - 1.0) > 0.05:
            raise ValueError(f'ATTITUDE_QUATERNION {tuple(q_wxyz)} is not a unit quaternion')
        self._add(self._att, time_boot_ms, receipt_s, q / n)

    def add_attitude(self, time_boot_ms: int, roll: float, pitch: float, yaw: float,
                     receipt_s: float) -> None:
        """Add an ATTITUDE sample (radians, FRD body to NED, ZYX Euler)."""
        angles = np.array([roll, pitch, yaw], dtype=float)
        if not np.all(np.isfinite(angles)) or np.max(np.abs(angles)) > 4 * math.pi:
            raise ValueError(f'ATTITUDE ({roll}, {pitch}, {yaw}) is not finite radians')
        q = quaternion_from_matrix(matrix_from_rpy(*angles))
        self._add(self._att, time_boot_ms, receipt_s, np.array(q, dtype=float))

    def _add(self, buf: deque, time_boot_ms: int, receipt_s: float, value: np.ndarray) -> None:
        t = float(time_boot_ms) / 1000.0
        if not (math.isfinite(t) and t >= 0.0 and math.isfinite(receipt_s)):
            raise ValueError(f'vehicle-state time {time_boot_ms} ms / receipt {receipt_s} s '
                             'is not a time')
        with self._lock:
            if buf and t < buf[-1][0]:
                if buf[-1][0] - t <= REBOOT_STEP_S:
                    return                  # reordered on the way: older than what we have
                # The autopilot rebooted: its clock and its state start again.
                self._pos.clear()
                self._att.clear()
                self._clock.clear()
                self._ahead = None
            buf.append((t, value))
            while buf and t - buf[0][0] > self.horizon_s:
                buf.popleft()
            receipt_s = float(receipt_s)
            self._judge_clock_step(t, receipt_s)
            self._clock.append((t, receipt_s))
            while self._clock and t - self._clock[0][0] > self.clock_window_s:
                self._clock.popleft()
            self._fit_stale = True

    def _judge_clock_step(self, t: float, receipt_s: float) -> None:
        """Forget the clock history before a jump of our clock (see ``CLOCK_JUMP_S``).

        A line through pairs from both sides of a jump would map image times to the wrong
        vehicle state; the state itself (boot time) holds.
        """
        if not self._clock:
            return
        if self._ahead is not None:
            before, since, since_boot = self._ahead
            late = receipt_s - (before.offset_s + before.rate * t)
            if late > ON_TIME_S:
                # Samples arriving faster than the autopilot takes them are a backlog draining,
                # however long it lasts; after a jump of our clock they come at its rate.
                paced = receipt_s - since >= JUMP_PACE * before.rate * (t - since_boot)
                if late > CLOCK_JUMP_S and receipt_s - since > CLOCK_JUMP_CONFIRM_S and paced:
                    # Ahead all along: our clock went forward at the step.
                    self._clock = deque(c for c in self._clock if c[1] >= since)
                    self._ahead = None
                return
            # On time again: the step was samples held back, not a jump (or our clock has
            # since gone back behind the old fit, a jump after all). Not before: the last
            # second of a backlog would fill the clock window with samples late by up to it.
            self._ahead = None
            if late < -CLOCK_JUMP_S:
                self._clock.clear()
            return
        last_boot, last_receipt = self._clock[-1]
        gap = t - last_boot
        step = receipt_s - last_receipt - gap
        allowed = CLOCK_JUMP_S + (RATE_LIMITS[1] - 1.0) * abs(gap)
        if step < -allowed:
            self._clock.clear()
        elif step > allowed:
            before = _fit_clock(self._clock, self.min_rate_span_s) or \
                ClockFit(last_receipt - last_boot, 1.0)
            self._ahead = (before, receipt_s, t)

    # Clock ----------------------------------------------------------------------------------

    @property
    def clock(self) -> ClockFit | None:
        """Return the current fit of our clock against the autopilot's (None before any sample)."""
        with self._lock:
            return self._clock_fit()

    def _clock_fit(self) -> ClockFit | None:
        if self._fit_stale:
            self._fit = _fit_clock(self._clock, self.min_rate_span_s)
            self._fit_stale = False
        return self._fit

    # Queries --------------------------------------------------------------------------------

    def at(self, time_s: float) -> VehicleSample | None:
        """Return the vehicle's state at ``time_s`` (our clock), or None if not known then."""
        with self._lock:
            fit = self._clock_fit()
            # While a step forward is judged, the newest samples are late (a backlog) or our
            # clock jumped: either way the fit does not say which moment an image shows.
            if (fit is None or self._ahead is not None or not self._pos or not self._att
                    or not math.isfinite(time_s)):
                return None
            t = fit.to_boot(time_s)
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


def _fit_clock(samples: deque, min_rate_span_s: float, bin_s: float = 0.25) -> ClockFit | None:
    """Fit ``receipt = offset + rate * boot`` under every sample (the least-delayed ones).

    The line is an edge of the lower convex hull of each bin's least-delayed sample, the one
    of the clock (``_supporting_rate``): samples a link held back and delivers in a burst move
    neither rate nor offset, so a query while they arrive maps to the boot time its image was
    taken at, past the newest sample, and is not answered rather than answered with an
    earlier moment's state.
    """
    if not samples:
        return None
    data = np.array(samples)
    boot, receipt = data[:, 0], data[:, 1]
    # Work relative to the newest sample: receipts are ~1.7e9 s, boot times small.
    b0, r0 = boot.max(), receipt.max()
    x, y = boot - b0, receipt - r0
    keep = _lowest_per_bin(np.floor(x / bin_s).astype(int), y - x)
    xk, yk = x[keep], y[keep]
    rate = 1.0
    if xk.max() - xk.min() >= min_rate_span_s:
        rate = _supporting_rate(xk, yk, max(2, int(min_rate_span_s / bin_s)))
        if rate is None:
            return None
    offset = float(np.min(y - rate * x))
    return ClockFit(offset_s=float(r0 + offset - rate * b0), rate=float(rate))


#: How far above a candidate clock line (seconds) a bin's least-delayed sample still counts
#: as on it: the jitter of the smallest delay within a bin.
SUPPORT_TOL_S = 0.02


def _supporting_rate(x: np.ndarray, y: np.ndarray, min_support: int) -> float | None:
    """Return the slope of the clock's edge of the lower hull of (x, y), None if none is one.

    Candidates: hull edges whose slope is a clock (``RATE_LIMITS``) and that at least
    ``min_support`` points lie on (within ``SUPPORT_TOL_S``). The best supported is taken,
    unless a well-supported edge is steeper by more than ``1 / JUMP_PACE``: a backlog drains
    slower in our clock than the autopilot's clock ticks, so of two straight runs of samples
    the steeper is the clock.
    """
    hull: list[tuple[float, float]] = []
    for px, py in sorted(zip(x.tolist(), y.tolist())):
        while len(hull) >= 2:
            (ax, ay), (bx, by) = hull[-2], hull[-1]
            if (bx - ax) * (py - ay) - (by - ay) * (px - ax) > 0.0:
                break               # a left turn: b stays on the lower hull
            hull.pop()
        hull.append((px, py))
    candidates = []                 # (support, slope)
    for (ax, ay), (bx, by) in zip(hull, hull[1:]):
        slope = (by - ay) / (bx - ax)
        if RATE_LIMITS[0] <= slope <= RATE_LIMITS[1]:
            on = int(np.count_nonzero(y - (ay + slope * (x - ax)) <= SUPPORT_TOL_S))
            if on >= min_support:
                candidates.append((on, slope))
    if not candidates:
        return None
    best = max(candidates)
    while True:
        steeper = [c for c in candidates if c[1] * JUMP_PACE > best[1]]
        if not steeper:
            return best[1]
        best = max(steeper)


def _lowest_per_bin(bins: np.ndarray, residual: np.ndarray) -> np.ndarray:
    """Return the indices of the smallest residual in each bin."""
    order = np.lexsort((residual, bins))
    first = np.ones(len(order), dtype=bool)
    first[1:] = bins[order][1:] != bins[order][:-1]
    return order[first]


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
