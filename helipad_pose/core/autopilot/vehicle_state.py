# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""The vehicle's recent position and attitude, queried at an image's time (our clock)."""

from __future__ import annotations

from bisect import bisect_left
from collections import deque
from dataclasses import dataclass
import math
import threading

import numpy as np

from .clock_fit import ClockFit, ClockHistory
from ..frames import matrix_from_quaternion, matrix_from_rpy, quaternion_from_matrix


@dataclass
class VehicleSample:
    """The vehicle's local NED position and attitude at one instant."""

    position_ned: np.ndarray     # metres
    rotation_ned_frd: np.ndarray  # body FRD -> local NED


#: A vehicle-state sample more than this far behind the newest one means the autopilot
#: rebooted (its boot clock went back); a smaller step back is a reordered packet, dropped.
REBOOT_STEP_S = 1.0
#: |LOCAL_POSITION_NED| beyond this (metres) is not a local position.
MAX_LOCAL_POSITION_M = 1e7


class VehicleState:
    """Recent ``LOCAL_POSITION_NED`` and attitude samples, queried at an image's time.

    The autopilot stamps them with its boot time, whose clock need not tick at our rate (PX4's
    SIH simulator ran at 0.88x wall time). Our clock is fitted as a line of it, ``ours = offset
    + rate * boot``, over the last ``clock_window_s``: the samples are binned by boot time, the
    least-delayed one of each bin (the lower envelope of receipt − boot) is kept, and the line
    is the edge of their lower convex hull that is the clock (:mod:`.clock_fit`), so samples a
    link held back change nothing and a query while they arrive is not answered. With less
    than ``min_rate_span_s`` of history the rate is taken as 1. Queries map an image time to
    boot time through the fit, interpolate position linearly and attitude by slerp, and reach
    at most ``max_extrapolation_s`` (autopilot seconds) past the newest sample.

    When our clock jumps (``clock_fit.CLOCK_JUMP_S``), the clock history before the jump is
    forgotten: at once for a step back, after ``CLOCK_JUMP_CONFIRM_S`` for a step forward
    (samples that the link held back and delivers in a burst look the same at first, and are
    no jump). While a step forward is judged, no query is answered. Known limit: a backlog that
    drains at ``JUMP_PACE`` or more of the autopilot's pace is taken for a jump of our clock.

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
        self._lock = threading.Lock()
        self._pos: deque[tuple[float, np.ndarray]] = deque()
        self._att: deque[tuple[float, np.ndarray]] = deque()
        self._clock = ClockHistory(clock_window_s, min_rate_span_s)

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
            buf.append((t, value))
            while buf and t - buf[0][0] > self.horizon_s:
                buf.popleft()
            self._clock.add(t, float(receipt_s))

    # Clock ----------------------------------------------------------------------------------

    @property
    def clock(self) -> ClockFit | None:
        """Return the current fit of our clock against the autopilot's (None before any sample)."""
        with self._lock:
            return self._clock.fit()

    # Queries --------------------------------------------------------------------------------

    def at(self, time_s: float) -> VehicleSample | None:
        """Return the vehicle's state at ``time_s`` (our clock), or None if not known then."""
        with self._lock:
            fit = self._clock.fit()
            # While a step forward is judged, the newest samples are late (a backlog) or our
            # clock jumped: either way the fit does not say which moment an image shows.
            if (fit is None or self._clock.judging or not self._pos or not self._att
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
