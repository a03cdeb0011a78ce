# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""ArduCopter SITL's control link (SERIAL0, TCP) and the simulator's true state from it."""

from __future__ import annotations

import math
import threading
import time
from typing import Any, Callable

import numpy as np

from .autopilot import SimError
from .report import TrackPoint
from .world import VehiclePose
from ...core.frames import matrix_from_quaternion


#: Metres per 1e-7 degree of latitude (ArduPilot's LATLON_TO_M).
LATLON_TO_M = 0.011131884502145034


class GroundStation:
    """The control link on SITL's SERIAL0 and the simulator's true state from it.

    A reader thread keeps the newest SIM_STATE (as a :class:`VehiclePose` in the take-off NED
    frame, stamped with simulator time), the simulator clock (``time_boot_ms`` of SYSTEM_TIME,
    handed to ``on_clock`` in nanoseconds), heartbeats and STATUSTEXT.

    After an autopilot reboot, a new link continues the flight clock: ``epoch_ns`` is added to
    the new boot's ``time_boot_ms``, and ``history`` (the link before) hands over its track
    and texts.
    """

    def __init__(self, port: int, home: tuple[float, float, float], deadline: float,
                 on_clock: Callable[[int], None] | None = None, epoch_ns: int = 0,
                 history: 'GroundStation | None' = None):
        from pymavlink import mavutil

        self.mavutil = mavutil
        self.home = home
        self.conn = None
        while self.conn is None:
            try:
                self.conn = mavutil.mavlink_connection(f'tcp:127.0.0.1:{port}',
                                                       source_system=255, source_component=190,
                                                       dialect='ardupilotmega',
                                                       autoreconnect=False)
            except OSError:
                if time.monotonic() > deadline:
                    raise SimError(f'cannot connect to SITL on TCP port {port}') from None
                time.sleep(0.2)
        self.lock = threading.Lock()
        self.on_clock = on_clock
        self.epoch_ns = int(epoch_ns)
        self.sim_time_s = self.epoch_ns * 1e-9
        self.sim_time_ns = self.epoch_ns
        self._clock_wall = time.monotonic()
        self.speedup = 1.0      # the speed-up in force, to interpolate the clock
        self.pose: VehiclePose | None = None
        self.track: list[TrackPoint] = list(history.track) if history is not None else []
        # (sim time, height, text)
        self.texts: list[tuple[float, float, str]] = list(history.texts) if history else []
        self.armed = False
        self.mode = -1
        self.heartbeat = threading.Event()
        self.gps_fix = 0
        self.params: dict[str, float] = {}
        self._running = True
        self._lat0 = int(round(home[0] * 1e7))
        self._lon0 = int(round(home[1] * 1e7))
        self._coslat = math.cos(math.radians(home[0]))
        self._thread = threading.Thread(target=self._run, name='ground_station', daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while self._running:
            try:
                msg = self.conn.recv_match(blocking=True, timeout=0.2)
            except (OSError, ValueError):
                if not self._running:
                    return
                time.sleep(0.05)
                continue
            if msg is None:
                continue
            kind = msg.get_type()
            if kind == 'SIM_STATE':
                self._on_sim_state(msg)
            elif kind == 'SYSTEM_TIME':
                now_ns = self.epoch_ns + msg.time_boot_ms * 1_000_000
                with self.lock:
                    if now_ns <= self.sim_time_ns:
                        continue
                    self.sim_time_s = now_ns * 1e-9
                    self.sim_time_ns = now_ns
                    self._clock_wall = time.monotonic()
                if self.on_clock is not None:
                    self.on_clock(now_ns)
            elif kind == 'HEARTBEAT' and msg.get_srcComponent() == 1:
                with self.lock:
                    self.armed = bool(msg.base_mode
                                      & self.mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
                    self.mode = msg.custom_mode
                self.heartbeat.set()
            elif kind == 'STATUSTEXT':
                with self.lock:
                    h = self.track[-1].height if self.track else math.nan
                    self.texts.append((self.sim_time_s, h, msg.text))
            elif kind == 'GPS_RAW_INT':
                self.gps_fix = msg.fix_type
            elif kind == 'PARAM_VALUE':
                with self.lock:
                    self.params[msg.param_id] = msg.param_value

    def _on_sim_state(self, msg: Any) -> None:
        north = (msg.lat_int - self._lat0) * LATLON_TO_M
        east = (msg.lon_int - self._lon0) * LATLON_TO_M * self._coslat
        height = msg.alt - self.home[2]
        R = matrix_from_quaternion([msg.q2, msg.q3, msg.q4, msg.q1])   # FRD -> NED
        with self.lock:
            t = self.sim_time_s
            self.pose = VehiclePose(t, np.array([north, east, -height]), R, self.sim_time_ns)
            if not self.track or t > self.track[-1].time_s:
                self.track.append(TrackPoint(t, north, east, height))

    def sim_now_ns(self) -> int:
        """Return the simulator's clock now, nanoseconds.

        The last SYSTEM_TIME, advanced at the speed-up by at most one 20 ms stream period.
        """
        with self.lock:
            ahead = min((time.monotonic() - self._clock_wall) * self.speedup, 0.02)
            return int((self.sim_time_s + ahead) * 1e9)

    def latest(self) -> VehiclePose | None:
        with self.lock:
            return self.pose

    def height(self) -> float:
        with self.lock:
            return self.track[-1].height if self.track else math.nan

    def texts_since(self, k: int) -> list[str]:
        with self.lock:
            return [t for _, _, t in self.texts[k:]]

    # Commands --------------------------------------------------------------------------------

    def command(self, cmd: int, *params: float) -> None:
        p = list(params) + [0.0] * (7 - len(params))
        self.conn.mav.command_long_send(1, 1, cmd, 0, *p)

    def message_interval(self, msg_id: int, hz: float) -> None:
        self.command(self.mavutil.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 1e6 / hz)

    def set_mode(self, mode: int) -> None:
        self.command(self.mavutil.mavlink.MAV_CMD_DO_SET_MODE,
                     self.mavutil.mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mode)

    def set_param(self, name: str, value: float) -> None:
        self.conn.mav.param_set_send(1, 1, name.encode(), float(value),
                                     self.mavutil.mavlink.MAV_PARAM_TYPE_REAL32)

    def close(self) -> None:
        self._running = False
        self._thread.join(timeout=2.0)
        try:
            self.conn.close()
        except OSError:
            pass
