# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""PX4 SIH's ground truth (its display link), PX4's own estimate, and PX4's local projection.

SIH sends HIL_STATE_QUATERNION (the simulator's true state, 25 Hz) from 19450+N to 19410+N on
instance N; :class:`TruthLink` listens there, so reading the true state needs no link of its
own and disturbs nobody.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
import math
import threading
import time
from typing import Any

import numpy as np

from .px4_sitl import Px4Error
from ...core.frames import matrix_from_quaternion, quaternion_from_matrix


EARTH_RADIUS_M = 6371000.0  # the radius PX4's local projection uses


@dataclass
class TruthSample:
    """The vehicle's true state (SIH) at one instant."""

    receipt_s: float         # our wall clock when it arrived (SIH leaves time_usec at 0)
    position_ned: np.ndarray  # metres, from the reference point (the start position)
    ned_R_frd: np.ndarray    # body FRD -> NED
    velocity_ned: np.ndarray  # m/s


def _bracket(samples: list, t: float) -> tuple | None:
    """Return the ((t0, v0), (t1, v1)) samples around ``t`` (sorted by time), or None."""
    for k in range(len(samples) - 1, 0, -1):  # the queries are recent: search from the end
        (t0, _, v0), (t1, _, v1) = samples[k - 1], samples[k]
        if t0 <= t <= t1:
            return (t0, v0), (t1, v1)
        if t1 < t:
            return None
    return None


def _matrix_wxyz(q: Any) -> np.ndarray:
    """Rotation matrix of a MAVLink (w, x, y, z) quaternion."""
    w, x, y, z = (float(v) for v in q)
    return matrix_from_quaternion((x, y, z, w))


class TruthLink:
    """Listens to PX4's SIH display link for HIL_STATE_QUATERNION: the simulator's true state.

    Positions are local NED from the first sample (the vehicle at rest where it started), by
    the same azimuthal-equidistant projection PX4 uses. Also keeps PX4's LOCAL_POSITION_NED /
    ATTITUDE_QUATERNION (its estimate) when asked for them with :meth:`request_estimate`, and the
    clock offset (our wall clock − PX4 boot time, least-delay sample).
    """

    def __init__(self, port: int, history: int = 4000) -> None:
        from pymavlink import mavutil
        self.conn = mavutil.mavlink_connection(f'udpin:127.0.0.1:{port}', source_system=245,
                                               source_component=190, dialect='common')
        self.samples: deque[TruthSample] = deque(maxlen=history)
        self.estimates: deque[tuple[float, float, np.ndarray]] = deque(maxlen=history)
        self.attitudes: deque[tuple[float, float, np.ndarray]] = deque(maxlen=history)
        self.statustexts: list[tuple[float, str]] = []
        self.ref: tuple[float, float, float] | None = None
        self._offsets: deque[float] = deque(maxlen=500)
        self._lock = threading.Lock()
        self._running = True
        self.system: int | None = None
        self._thread = threading.Thread(target=self._run, name='px4_truth', daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while self._running:
            try:
                msg = self.conn.recv_match(blocking=True, timeout=0.1)
            except OSError:
                continue
            if msg is None:
                continue
            kind = msg.get_type()
            now = time.time()
            if kind == 'HIL_STATE_QUATERNION':
                self.system = msg.get_srcSystem()
                self._on_truth(msg, now)
            elif kind == 'LOCAL_POSITION_NED':
                with self._lock:
                    self._offsets.append(now - msg.time_boot_ms / 1e3)
                    self.estimates.append((msg.time_boot_ms / 1e3, now,
                                           np.array([msg.x, msg.y, msg.z])))
            elif kind == 'ATTITUDE_QUATERNION':
                with self._lock:
                    self.attitudes.append((msg.time_boot_ms / 1e3, now, _matrix_wxyz(
                        [msg.q1, msg.q2, msg.q3, msg.q4])))
            elif kind == 'STATUSTEXT':
                self.statustexts.append((now, msg.text))

    def _on_truth(self, msg: Any, now: float) -> None:
        lat, lon, alt = msg.lat * 1e-7, msg.lon * 1e-7, msg.alt * 1e-3
        if self.ref is None:
            self.ref = (lat, lon, alt)
        lat0, lon0, alt0 = self.ref
        pos = np.array([*_project(lat0, lon0, lat, lon), -(alt - alt0)])
        with self._lock:
            self.samples.append(TruthSample(
                now, pos, _matrix_wxyz(msg.attitude_quaternion),
                np.array([msg.vx, msg.vy, msg.vz]) * 1e-2))

    def clock_rate(self) -> float | None:
        """Return PX4's clock rate relative to our wall clock (None before 50 samples).

        A least-squares fit over the LOCAL_POSITION_NED samples kept.
        """
        with self._lock:
            est = list(self.estimates)
        if len(est) < 50:
            return None
        px4_t = np.array([e[0] for e in est])
        wall = np.array([e[1] for e in est])
        return float(np.polyfit(wall - wall[0], px4_t - px4_t[0], 1)[0])

    @property
    def offset_s(self) -> float | None:
        """Our wall clock minus PX4's boot clock (seconds), from the least-delayed sample."""
        with self._lock:
            return min(self._offsets) if self._offsets else None

    def history(self) -> list[TruthSample]:
        """Return the true states kept (the last 160 s at 25 Hz), oldest first."""
        with self._lock:
            return list(self.samples)

    def latest(self) -> TruthSample | None:
        with self._lock:
            return self.samples[-1] if self.samples else None

    def steady(self, seconds: float, max_speed: float = 0.3) -> bool:
        """Return whether the true speed has stayed below ``max_speed`` (m/s) for ``seconds``.

        Over the samples of the last ``seconds`` of our clock, which must span that long.
        """
        with self._lock:
            samples = list(self.samples)
        if not samples or time.time() - samples[-1].receipt_s > 0.5:   # no fresh truth
            return False
        since = samples[-1].receipt_s - seconds
        if samples[0].receipt_s > since:
            return False
        return all(float(np.linalg.norm(s.velocity_ned)) < max_speed
                   for s in samples if s.receipt_s >= since)

    def wait(self, timeout: float = 20.0) -> TruthSample:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            s = self.latest()
            if s is not None:
                return s
            time.sleep(0.05)
        raise Px4Error('no HIL_STATE_QUATERNION from PX4 (SIH display link)')

    def request_estimate(self, rate_hz: float = 50.0) -> None:
        """Ask PX4 for LOCAL_POSITION_NED and ATTITUDE_QUATERNION on this link."""
        from pymavlink import mavutil
        sysid = self.system or 1
        for msg_id in (32, 31):
            self.conn.mav.command_long_send(sysid, 1, mavutil.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
                                            0, msg_id, 1e6 / rate_hz, 0, 0, 0, 0, 0)

    def estimate_at(self, px4_time_s: float) -> tuple[np.ndarray, np.ndarray] | None:
        """Return PX4's estimate (position NED, ned_R_frd) at a PX4 time, or None.

        Interpolated between the samples either side (position linearly, attitude by
        normalised quaternion blend: 20 ms apart, a slerp is not needed); None outside them.
        """
        with self._lock:
            pos = list(self.estimates)
            att = list(self.attitudes)
        p = _bracket(pos, px4_time_s)
        a = _bracket(att, px4_time_s)
        if p is None or a is None:
            return None
        (t0, p0), (t1, p1) = p
        (u0, R0), (u1, R1) = a
        sp = (px4_time_s - t0) / (t1 - t0) if t1 > t0 else 0.0
        sa = (px4_time_s - u0) / (u1 - u0) if u1 > u0 else 0.0
        q0, q1 = np.array(quaternion_from_matrix(R0)), np.array(quaternion_from_matrix(R1))
        if q0 @ q1 < 0:
            q1 = -q1
        return p0 + sp * (p1 - p0), matrix_from_quaternion(q0 + sa * (q1 - q0))

    def reposition(self, north: float, east: float, height: float,
                   speed: float = -1.0) -> None:
        """Fly to (north, east) metres from the start point, ``height`` m above it.

        MAV_CMD_DO_REPOSITION, which switches PX4 to hold mode there; ``speed`` m/s, -1 = the
        default.
        """
        from pymavlink import mavutil
        if self.ref is None:
            raise Px4Error('no ground truth yet: the start point is unknown')
        lat0, lon0, alt0 = self.ref
        lat, lon = _unproject(lat0, lon0, north, east)
        self.conn.mav.command_int_send(
            self.system or 1, 1, mavutil.mavlink.MAV_FRAME_GLOBAL, 192, 0, 0, speed,
            1, 0, math.nan, int(round(lat * 1e7)), int(round(lon * 1e7)), alt0 + height)

    def close(self) -> None:
        self._running = False
        self._thread.join(timeout=2.0)
        self.conn.close()


def _project(lat0: float, lon0: float, lat: float, lon: float) -> tuple[float, float]:
    """(north, east) metres of (lat, lon) from (lat0, lon0): azimuthal equidistant, as PX4."""
    la0, lo0, la, lo = map(math.radians, (lat0, lon0, lat, lon))
    cos_c = math.sin(la0) * math.sin(la) + math.cos(la0) * math.cos(la) * math.cos(lo - lo0)
    cos_c = max(-1.0, min(1.0, cos_c))
    c = math.acos(cos_c)
    k = c / math.sin(c) if c > 1e-12 else 1.0
    north = k * (math.cos(la0) * math.sin(la) - math.sin(la0) * math.cos(la) * math.cos(lo - lo0))
    east = k * math.cos(la) * math.sin(lo - lo0)
    return north * EARTH_RADIUS_M, east * EARTH_RADIUS_M


def _unproject(lat0: float, lon0: float, north: float, east: float) -> tuple[float, float]:
    """Inverse of :func:`_project`: (lat, lon) degrees of a point (north, east) metres away."""
    x, y = north / EARTH_RADIUS_M, east / EARTH_RADIUS_M
    la0, lo0 = math.radians(lat0), math.radians(lon0)
    c = math.hypot(x, y)
    if c < 1e-15:
        return lat0, lon0
    sin_c, cos_c = math.sin(c), math.cos(c)
    lat = math.asin(cos_c * math.sin(la0) + x * sin_c * math.cos(la0) / c)
    lon = lo0 + math.atan2(y * sin_c, c * math.cos(la0) * cos_c - x * math.sin(la0) * sin_c)
    return math.degrees(lat), math.degrees(lon)
