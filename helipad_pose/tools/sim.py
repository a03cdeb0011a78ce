# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""``helipad-pose sim``: a closed-loop precision landing with ArduCopter SITL.

ArduCopter SITL (an external program: its path comes from ``--sitl`` or ``HELIPAD_SITL``) runs
in a scratch folder with precision landing on from boot (``PLND_ENABLED 1``, ``PLND_TYPE 1`` in
an extra defaults file). The installed ``helipad_pose_node`` and ``mavlink_bridge`` run as
separate processes, as ``ros2 run`` starts them. This process is the rest of the world:

- the ground station on SITL's SERIAL0 (TCP): streams the simulator's *true* state
  (``SIM_STATE``), arms, takes off, switches to LAND, reads STATUSTEXT;
- the ROS clock: ``/clock`` follows the simulator (``SYSTEM_TIME``), and the node and the bridge
  run with ``use_sim_time``, so ages, rates and stamps are simulated time whatever the
  speed-up;
- the camera (:mod:`helipad_pose.tools.sim_camera`): renders the pad from the true pose at
  ``rate_hz`` of simulated time and publishes Image + CameraInfo stamped with the time the
  pose was true;
- a transparent UDP tap between SITL's SERIAL1 and the bridge, which times every
  LANDING_TARGET on its way to the autopilot (the whole camera-to-autopilot delay).

The pad is placed ``pad_offset`` metres from the take-off point, so at the start of the
descent it is that far off the vertical. SITL does not wait for the camera: rendering costs
wall time, which the simulator turns into camera delay at its speed-up. ``speedup=None``
(auto) measures the render time in the hover and picks the speed-up at which the frame rate
holds (below 1 on a slow or busy machine). After touchdown the report compares the touchdown
point with the pad centre (true positions), and reads the dataflash log's ``PL`` messages.
"""

from __future__ import annotations

import argparse
from dataclasses import asdict, dataclass, field
import json
import math
import os
from pathlib import Path
import select
import shutil
import socket
import sys
import threading
import time
from typing import Any, Callable

import numpy as np


os.environ.setdefault('MAVLINK20', '1')  # before pymavlink is imported

from .processes import (bridge_command, node_command, port_free,  # noqa: E402
                        Processes)
from .sim_camera import (IMAGE_TOPIC, INFO_TOPIC, Pad, pad_in_body_frd,  # noqa: E402
                         VehiclePose, wide_camera)
from ..core.errors import HelipadError  # noqa: E402
from ..core.frames import Extrinsics, matrix_from_quaternion  # noqa: E402
from ..ros.stamps import ns_to_stamp  # noqa: E402


#: ArduCopter flight modes used here.
MODE_GUIDED, MODE_LAND = 4, 9
#: Metres per 1e-7 degree of latitude (ArduPilot's LATLON_TO_M).
LATLON_TO_M = 0.011131884502145034
HOME = (-35.363261, 149.165230, 584.0)   # lat, lon (deg), ground altitude (m AMSL)
ARDUPILOT_PROFILES = ('ardupilot_body_frd', 'ardupilot_angles')


class SimError(HelipadError):
    """The simulation could not be run or did not complete (the reason says which step)."""


def find_sitl(explicit: str | os.PathLike | None = None) -> Path:
    """Find the ``arducopter`` SITL binary.

    ``explicit``, else ``$HELIPAD_SITL``, else ``../shared/sitl`` next to the current directory
    or to this source tree. Each may name the binary or the folder holding it.

    Raises:
        SimError: when none of them holds an executable ``arducopter`` (the reason lists where
            it looked).
    """
    if explicit:
        candidates = [Path(explicit)]
    elif os.environ.get('HELIPAD_SITL'):
        candidates = [Path(os.environ['HELIPAD_SITL'])]
    else:
        candidates = [Path.cwd().parent / 'shared' / 'sitl',
                      Path(__file__).resolve().parents[3] / 'shared' / 'sitl']
    for c in candidates:
        binary = c / 'arducopter' if c.is_dir() else c
        if binary.is_file() and os.access(binary, os.X_OK):
            return binary.resolve()
    where = ', '.join(str(c) for c in candidates)
    raise SimError(f'ArduCopter SITL not found (looked at {where}); give --sitl PATH or set '
                   'HELIPAD_SITL to the folder holding the arducopter binary')


@dataclass
class SimOptions:
    """One flight. Distances in metres, angles in degrees, NED/FRD frames.

    ``profile`` None flies the baseline: the same flight without camera, node or bridge.
    """

    profile: str | None = 'ardupilot_body_frd'
    pad_offset: tuple[float, float] = (6.0, 3.0)    # pad north, east of the take-off point
    pad_yaw_deg: float = 30.0                      # heading of the H's legs, from north
    altitude: float = 20.0                         # take-off height above the pad
    heading_deg: float = 0.0                       # the vehicle's yaw at take-off (SITL home)
    wind_speed: float = 0.0                        # SIM_WIND_SPD, m/s
    wind_dir_deg: float = 0.0                      # SIM_WIND_DIR: where it blows from
    wind_turbulence: float = 0.0                   # SIM_WIND_TURB, m/s
    camera_translation: tuple[float, float, float] = (0.0, 0.0, 0.0)   # body FLU
    camera_rpy: tuple[float, float, float] = (0.0, 90.0, 0.0)          # camera link, body FLU
    rate_hz: float = 15.0                          # camera frames per simulated second
    speedup: float | None = None                   # SITL speed-up while the camera matters;
    #                                                None: the fastest at which frames hold
    max_speedup: float = 2.0                       # cap for the automatic speed-up
    boot_speedup: float = 5.0                      # while the EKF settles and during the climb
    plnd_lag: float = 0.1                          # PLND_LAG, seconds
    hide_at: float | None = None                   # hide the H when descending through this
    hide_for: float = 3.0                          # ... for this long (simulated seconds)
    timeout_s: float = 600.0                       # whole flight, wall seconds
    instance: int | None = None                    # SITL -I (None: the first free from 3)
    extra_params: dict[str, float] = field(default_factory=dict)

    def check(self) -> None:
        """Raise SimError for options that cannot make a flight."""
        if self.profile is not None and self.profile not in ARDUPILOT_PROFILES:
            raise SimError(f'profile must be one of {", ".join(ARDUPILOT_PROFILES)} '
                           f'(or none for the baseline), got {self.profile!r}')
        if not 3.0 <= self.altitude <= 100.0:
            raise SimError('altitude must be within 3..100 m')
        if not 1.0 <= self.rate_hz <= 50.0:
            raise SimError('rate_hz must be within 1..50')
        speedups = (self.speedup or 1.0, self.boot_speedup, self.max_speedup)
        if not all(0.05 <= v <= 20 for v in speedups):
            raise SimError('speed-ups must be within 0.05..20')
        if self.wind_speed < 0 or self.wind_turbulence < 0:
            raise SimError('wind speed and turbulence must be >= 0')
        if not 0.0 <= self.plnd_lag <= 0.25:
            raise SimError("PLND_LAG must be within 0..0.25 s (ArduPilot's range)")

    @property
    def extrinsics(self) -> Extrinsics:
        r, p, y = (math.radians(v) for v in self.camera_rpy)
        return Extrinsics.from_rpy(self.camera_translation, r, p, y)

    @property
    def pad(self) -> Pad:
        return Pad(self.pad_offset[0], self.pad_offset[1], 0.0, math.radians(self.pad_yaw_deg))


# SITL instances ------------------------------------------------------------------------------

_instance_lock = threading.Lock()
_instances_taken: set[int] = set()


def _pick_instance(first: int = 3, last: int = 60) -> int:
    """Pick the first SITL instance from ``first`` whose ports (5760 + 10 N ...) are free."""
    with _instance_lock:
        for n in range(first, last):
            base = 5760 + 10 * n
            if n in _instances_taken:
                continue
            if all(port_free(base + k, socket.SOCK_STREAM) for k in range(0, 4)) and \
                    port_free(9005 + 10 * n, socket.SOCK_DGRAM):
                _instances_taken.add(n)
                return n
    raise SimError(f'no free SITL instance between {first} and {last}')


class LandingTargetTap:
    """A transparent UDP relay between SITL's SERIAL1 and the bridge that times LANDING_TARGET.

    SITL sends to ``sitl_port`` (``--serial1 udpclient:127.0.0.1:sitl_port``); the relay
    forwards to the bridge's ``udpin:127.0.0.1:bridge_port`` and the bridge's answers back to
    SITL. Each LANDING_TARGET from the bridge is recorded with its arrival time on ``clock``
    (nanoseconds; the simulator's clock once the flight sets it) before it is passed on.
    """

    def __init__(self) -> None:
        from pymavlink.dialects.v20 import common as mavlink2

        self.sitl_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sitl_sock.bind(('127.0.0.1', 0))
        self.sitl_port = self.sitl_sock.getsockname()[1]
        self.bridge_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.bridge_sock.bind(('127.0.0.1', 0))
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.bind(('127.0.0.1', 0))
            self.bridge_port = s.getsockname()[1]
        self._parser = mavlink2.MAVLink(None)
        self._parser.robust_parsing = True
        self.targets: list[tuple[int, Any]] = []   # (arrival ns on clock, LANDING_TARGET)
        self.clock: Callable[[], int] = time.time_ns
        self._sitl_addr = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name='landing_target_tap', daemon=True)
        self._thread.start()

    def _run(self) -> None:
        bridge_addr = ('127.0.0.1', self.bridge_port)
        while not self._stop.is_set():
            ready, _, _ = select.select([self.sitl_sock, self.bridge_sock], [], [], 0.1)
            for sock in ready:
                try:
                    data, addr = sock.recvfrom(65535)
                except OSError:
                    continue
                if sock is self.sitl_sock:
                    self._sitl_addr = addr
                    try:
                        self.bridge_sock.sendto(data, bridge_addr)
                    except OSError:
                        pass  # the bridge is not listening yet
                    continue
                now = self.clock()
                try:
                    msgs = self._parser.parse_buffer(data) or []
                except Exception:  # noqa: BLE001 - a bad datagram is passed on unparsed
                    msgs = []
                for m in msgs:
                    if m.get_type() == 'LANDING_TARGET':
                        self.targets.append((now, m))
                if self._sitl_addr is not None:
                    self.sitl_sock.sendto(data, self._sitl_addr)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self.sitl_sock.close()
        self.bridge_sock.close()


# The ground-station link --------------------------------------------------------------------

@dataclass
class TrackSample:
    time_s: float          # simulator time since boot
    north: float
    east: float
    height: float          # body origin above the ground, metres
    roll: float
    pitch: float
    yaw: float


class GroundStation:
    """The control link on SITL's SERIAL0 and the simulator's true state from it.

    A reader thread keeps the newest SIM_STATE (as a :class:`VehiclePose` in the take-off NED
    frame, stamped with simulator time), the simulator clock (``time_boot_ms`` of SYSTEM_TIME,
    handed to ``on_clock`` in nanoseconds), heartbeats and STATUSTEXT.
    """

    def __init__(self, port: int, home: tuple[float, float, float], deadline: float,
                 on_clock: Callable[[int], None] | None = None):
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
        self.sim_time_s = 0.0
        self.sim_time_ns = 0
        self._clock_wall = time.monotonic()
        self.speedup = 1.0      # the speed-up in force, to interpolate the clock
        self.pose: VehiclePose | None = None
        self.track: list[TrackSample] = []
        self.texts: list[tuple[float, float, str]] = []   # (sim time, height, text)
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
                with self.lock:
                    if msg.time_boot_ms / 1000.0 <= self.sim_time_s:
                        continue
                    self.sim_time_s = msg.time_boot_ms / 1000.0
                    self.sim_time_ns = msg.time_boot_ms * 1_000_000
                    self._clock_wall = time.monotonic()
                if self.on_clock is not None:
                    self.on_clock(msg.time_boot_ms * 1_000_000)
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
                self.track.append(TrackSample(t, north, east, height, msg.roll, msg.pitch,
                                              msg.yaw))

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


def _wait(cond: Callable[[], bool], what: str, timeout_s: float, check: Callable[[], None],
          every: Callable[[], None] | None = None, every_s: float = 2.0) -> None:
    """Wait (bounded) for ``cond``; ``every`` is re-sent every ``every_s`` seconds."""
    end = time.monotonic() + timeout_s
    next_send = 0.0
    while not cond():
        now = time.monotonic()
        if now > end:
            raise SimError(f'timed out after {timeout_s:.0f} s waiting for {what}')
        check()
        if every is not None and now >= next_send:
            every()
            next_send = now + every_s
        time.sleep(0.02)


# The flight -----------------------------------------------------------------------------------

@dataclass
class FlightResult:
    """What one flight measured (JSON-serialisable through :meth:`to_dict`)."""

    options: dict
    land_start: dict = field(default_factory=dict)   # sim time, position, offset to the pad
    touchdown: dict = field(default_factory=dict)    # position, error to the pad centre
    time_to_land_s: float = math.nan                 # LAND switch -> touchdown, sim seconds
    frames: int = 0
    frames_skipped: int = 0
    frame_rate_hz: float = math.nan                  # per simulated second, during LAND
    detections: int = 0
    targets_sent: int = 0
    latency_ms: dict = field(default_factory=dict)   # camera (true pose) -> autopilot socket
    speedup_measured: float = math.nan               # simulated / wall time during LAND
    speedups: list = field(default_factory=list)     # automatic changes during LAND
    statustexts: list = field(default_factory=list)  # [sim time since LAND, height, text]
    precland: dict = field(default_factory=dict)     # from the dataflash PL messages
    hidden: dict = field(default_factory=dict)
    target_lost_height: float | None = None
    last_detection_height: float | None = None
    last_target_height: float | None = None          # of the last LANDING_TARGET's image
    track: list = field(default_factory=list)        # [t, north, east, height]
    phases: list = field(default_factory=list)       # [t, height, detected, hidden]
    log_file: str = ''

    def to_dict(self) -> dict:
        return asdict(self)


def run_flight(options: SimOptions, out: Path, sitl: str | os.PathLike | None = None,
               progress: Callable[[str], None] = lambda s: None) -> FlightResult:
    """Fly once (see the module docstring); writes logs, ``report.json`` and plots to ``out``.

    Raises:
        SimError: when SITL is missing or a step times out.
        ProcessError: when a process is missing, dies, or does not stop.
    """
    options.check()
    binary = find_sitl(sitl)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    scratch = out / 'sitl'
    if scratch.exists():
        shutil.rmtree(scratch)   # parameters must come from the defaults files at boot
    scratch.mkdir()
    deadline = time.monotonic() + options.timeout_s
    instance = options.instance if options.instance is not None else _pick_instance()
    procs = Processes()
    tap = LandingTargetTap() if options.profile else None
    gcs = None
    camera = None
    ros = None
    result = FlightResult(options=asdict(options))
    try:
        params = {'PLND_ENABLED': 1, 'PLND_TYPE': 1, 'PLND_LAG': options.plnd_lag,
                  'SERIAL1_PROTOCOL': 2, 'SIM_WIND_SPD': options.wind_speed,
                  'SIM_WIND_DIR': options.wind_dir_deg, 'SIM_WIND_TURB': options.wind_turbulence,
                  'LOG_DISARMED': 0, **options.extra_params}
        (scratch / 'helipad.parm').write_text(''.join(f'{k} {v}\n' for k, v in params.items()))
        defaults = f'{binary.parent / "copter.parm"},helipad.parm' \
            if (binary.parent / 'copter.parm').exists() else 'helipad.parm'
        home = ','.join(str(v) for v in (*HOME, options.heading_deg))
        argv = [str(binary), '--model', '+', '--speedup', str(options.boot_speedup),
                '--defaults', defaults, '--home', home, '-I', str(instance),
                '--serial0', 'tcp:0']
        if tap is not None:
            argv += ['--serial1', f'udpclient:127.0.0.1:{tap.sitl_port}']
        procs.start('sitl', argv, out / 'sitl.log', cwd=scratch)
        progress(f'SITL instance {instance} started in {scratch}')

        if options.profile is not None:
            ros = _start_ros_side(options, out, procs, tap)
        gcs = GroundStation(5760 + 10 * instance, HOME, deadline,
                            on_clock=ros.publish_clock if ros is not None else None)
        gcs.speedup = options.boot_speedup
        if tap is not None:
            tap.clock = gcs.sim_now_ns

        def check() -> None:
            procs.check()
            if time.monotonic() > deadline:
                raise SimError(f'flight timed out after {options.timeout_s:.0f} s')

        _wait(gcs.heartbeat.is_set, 'the autopilot heartbeat', 60, check)
        mav = gcs.mavutil.mavlink
        gcs.message_interval(mav.MAVLINK_MSG_ID_SIM_STATE, 50)
        gcs.message_interval(mav.MAVLINK_MSG_ID_SYSTEM_TIME, 50)
        gcs.message_interval(mav.MAVLINK_MSG_ID_GPS_RAW_INT, 2)
        _wait(lambda: gcs.latest() is not None, 'SIM_STATE', 30, check,
              every=lambda: gcs.message_interval(mav.MAVLINK_MSG_ID_SIM_STATE, 50))
        _wait(lambda: any('using GPS' in t for t in gcs.texts_since(0)) and gcs.gps_fix >= 3,
              'the EKF to use GPS', 180, check)
        progress('EKF using GPS; arming')
        gcs.set_mode(MODE_GUIDED)
        _wait(lambda: gcs.mode == MODE_GUIDED, 'GUIDED', 30, check,
              every=lambda: gcs.set_mode(MODE_GUIDED))
        _wait(lambda: gcs.armed, 'arming', 120, check,
              every=lambda: gcs.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1))
        gcs.command(mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, options.altitude)
        _wait(lambda: gcs.height() >= options.altitude - 0.3, f'the climb to '
              f'{options.altitude:g} m', 180, check)
        progress(f'at {gcs.height():.1f} m')

        if ros is None:   # the baseline: nothing has to keep up with the simulator
            _set_speedup(gcs, options.speedup or options.boot_speedup, check)
        else:
            _set_speedup(gcs, options.speedup or 1.0, check)
            camera = _start_camera(options, ros, gcs)
        # Settle in the hover, a couple of simulated seconds (the camera is running).
        t_hover = gcs.sim_time_s
        _wait(lambda: gcs.sim_time_s - t_hover >= 2.0, 'the hover', 60, check)
        adapt: Callable[[], None] | None = None
        if camera is not None and options.speedup is None:
            _set_speedup(gcs, _auto_speedup(camera, options), check)
            progress(f'render {camera.render_ms():.0f} ms/frame: speed-up {gcs.speedup:.2f}')

            def follow_load() -> None:   # the machine's load changes: follow it in the descent
                value = _auto_speedup(camera, options)
                if abs(value - gcs.speedup) > 0.15 * gcs.speedup:
                    gcs.set_param('SIM_SPEEDUP', value)
                    gcs.speedup = value
                    result.speedups.append(value)
            adapt = follow_load

        start = gcs.latest()
        result.land_start = _land_start(start, options.pad)
        land_t0 = start.time_s
        n_texts = len(gcs.texts)
        wall0 = time.monotonic()
        gcs.set_mode(MODE_LAND)
        _wait(lambda: gcs.mode == MODE_LAND, 'LAND', 30, check,
              every=lambda: gcs.set_mode(MODE_LAND))
        progress(f'LAND from {start.position_ned.round(2).tolist()}, pad '
                 f'{result.land_start["horizontal_offset_m"]:.2f} m off the vertical')
        if camera is not None and options.hide_at is not None:
            camera.arm_hiding(options.hide_at, options.hide_for, land_t0)
        _wait(lambda: not gcs.armed, 'touchdown and disarm', max(60.0, deadline -
              time.monotonic()), check, every=adapt, every_s=2.0)
        wall1 = time.monotonic()
        end = gcs.latest()
        progress('disarmed')
        result.speedup_measured = (end.time_s - land_t0) / max(wall1 - wall0, 1e-9)
        _touchdown(result, gcs, options.pad, land_t0)
        result.statustexts = [[round(t - land_t0, 3), round(h, 3), s]
                              for t, h, s in gcs.texts[n_texts:]]
        with gcs.lock:
            result.track = [[round(s.time_s - land_t0, 3), round(s.north, 3), round(s.east, 3),
                             round(s.height, 3)] for s in gcs.track if s.time_s >= land_t0 - 2]
        lost = [h for _, h, s in result.statustexts if 'Target Lost' in s]
        result.target_lost_height = round(lost[-1], 2) if lost else None
        if camera is not None:
            _camera_report(result, camera, tap, land_t0)
    finally:
        if camera is not None:
            camera.stop()
        if gcs is not None:
            gcs.close()   # before the ROS side: its thread publishes /clock
        if ros is not None:
            ros.close()
        procs.stop()
        if tap is not None:
            tap.close()
        if options.instance is None:
            with _instance_lock:
                _instances_taken.discard(instance)
    result.log_file, result.precland = _read_dataflash(scratch, land_t0)
    write_report(result, out)
    return result


def _auto_speedup(camera: '_Camera', options: SimOptions) -> float:
    """Choose the speed-up at which one frame renders in 80 % of a frame period.

    The period is simulated time; the node runs alongside, on the other core.
    """
    value = 0.8 * 1e3 * camera.cam.period_s / max(camera.render_ms(), 1.0)
    return round(float(np.clip(value, 0.05, options.max_speedup)), 2)


def _set_speedup(gcs: GroundStation, value: float, check: Callable[[], None]) -> None:
    value = round(value, 2)
    gcs.set_param('SIM_SPEEDUP', value)
    _wait(lambda: abs(gcs.params.get('SIM_SPEEDUP', -1) - value) < 1e-3, 'SIM_SPEEDUP', 20,
          check, every=lambda: gcs.set_param('SIM_SPEEDUP', value))
    gcs.speedup = value


def _land_start(pose: VehiclePose, pad: Pad) -> dict:
    d = pad.position_ned - pose.position_ned
    return {'north': round(float(pose.position_ned[0]), 3),
            'east': round(float(pose.position_ned[1]), 3),
            'height': round(float(-pose.position_ned[2]), 3),
            'horizontal_offset_m': round(float(math.hypot(d[0], d[1])), 3),
            'pad_in_body_frd': [round(float(v), 3) for v in pad_in_body_frd(pose, pad)]}


def _touchdown(result: FlightResult, gcs: GroundStation, pad: Pad, land_t0: float) -> None:
    with gcs.lock:
        track = [s for s in gcs.track if s.time_s >= land_t0]
    if not track:
        raise SimError('no SIM_STATE during the descent')
    ground = min(s.height for s in track)
    # Touchdown: the first sample within 5 cm of the resting height (the body origin sits a
    # few centimetres above the ground on the landing gear).
    first = next(s for s in track if s.height <= ground + 0.05)
    last = track[-1]
    err_n, err_e = last.north - pad.north, last.east - pad.east
    result.touchdown = {'north': round(last.north, 3), 'east': round(last.east, 3),
                        'error_north_m': round(err_n, 3), 'error_east_m': round(err_e, 3),
                        'error_m': round(math.hypot(err_n, err_e), 3),
                        'resting_height_m': round(ground, 3)}
    result.time_to_land_s = round(first.time_s - land_t0, 2)


# ROS side -----------------------------------------------------------------------------------

class _RosSide:
    """This process's rclpy context: the camera's node, spun in a thread, and ``/clock``."""

    def __init__(self) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rosgraph_msgs.msg import Clock

        self.rclpy = rclpy
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node('helipad_pose_sim_camera', context=self.context)
        self._Clock = Clock
        self.clock_pub = self.node.create_publisher(Clock, '/clock', 10)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._spin, name='sim_ros', daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        while not self._stop.is_set():
            self.executor.spin_once(timeout_sec=0.05)

    def publish_clock(self, sim_ns: int) -> None:
        msg = self._Clock()
        msg.clock.sec, msg.clock.nanosec = ns_to_stamp(sim_ns)
        self.clock_pub.publish(msg)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self.executor.shutdown()
        self.node.destroy_node()
        self.rclpy.try_shutdown(context=self.context)


def _start_ros_side(options: SimOptions, out: Path, procs: Processes,
                    tap: LandingTargetTap) -> _RosSide:
    node_args = node_command(options.extrinsics, IMAGE_TOPIC, INFO_TOPIC, use_sim_time=True)
    bridge_args = bridge_command(f'udpin:127.0.0.1:{tap.bridge_port}', options.profile,
                                 use_sim_time=True)
    env = dict(os.environ, PYTHONUNBUFFERED='1')
    procs.start('node', node_args, out / 'node.log', env=env)
    procs.start('bridge', bridge_args, out / 'bridge.log', env=env)
    return _RosSide()


class _Camera:
    """The camera thread of a flight, with the occlusion window."""

    def __init__(self, sim_camera: Any) -> None:
        self.cam = sim_camera
        self.hide_window: tuple[float, float] | None = None   # sim times
        self._hide: tuple[float, float, float] | None = None  # (height, duration, land_t0)
        self.stop_event = threading.Event()
        self.thread: threading.Thread | None = None

    def arm_hiding(self, height: float, duration: float, land_t0: float) -> None:
        self._hide = (height, duration, land_t0)

    def hidden(self, pose: VehiclePose) -> bool:
        if self.hide_window is None and self._hide is not None:
            height, duration, land_t0 = self._hide
            if pose.time_s > land_t0 and -pose.position_ned[2] <= height:
                self.hide_window = (pose.time_s, pose.time_s + duration)
        w = self.hide_window
        return w is not None and w[0] <= pose.time_s < w[1]

    def render_ms(self, last: int = 10) -> float:
        """Median wall time to render and publish one of the last frames, ms."""
        frames = self.cam.stats.frames[-last:]
        return float(np.median([f.render_ms for f in frames])) if frames else 100.0

    def stop(self) -> None:
        self.stop_event.set()
        if self.thread is not None:
            self.thread.join(timeout=5.0)


def _start_camera(options: SimOptions, ros: _RosSide, gcs: GroundStation) -> _Camera:
    from .sim_camera import SimCamera

    holder = _Camera(None)
    holder.cam = SimCamera(ros.node, options.pad, wide_camera(), options.extrinsics,
                           options.rate_hz, hidden=holder.hidden)
    holder.thread = threading.Thread(target=holder.cam.run, args=(gcs.latest, holder.stop_event),
                                     name='sim_camera', daemon=True)
    holder.thread.start()
    return holder


def _camera_report(result: FlightResult, camera: _Camera, tap: LandingTargetTap,
                   land_t0: float) -> None:
    stats = camera.cam.stats
    frames = list(stats.frames)
    detected = set(stats.detections)
    result.frames = len(frames)
    result.frames_skipped = stats.skipped
    result.detections = len(detected)
    landing = [f for f in frames if f.time_s >= land_t0]
    if len(landing) > 1:
        result.frame_rate_hz = round((len(landing) - 1) / (landing[-1].time_s - landing[0].time_s),
                                     2)
    result.phases = [[round(f.time_s - land_t0, 3), round(-f.position_ned[2], 3),
                      f.stamp_ns in detected, f.hidden] for f in frames if f.time_s >= land_t0 - 2]
    seen = [f for f in landing if f.stamp_ns in detected]
    result.last_detection_height = round(-seen[-1].position_ned[2], 2) if seen else None
    # Camera-to-autopilot delay, simulated time: from the instant the rendered pose was true
    # (the image stamp) to the LANDING_TARGET's arrival at the autopilot's socket.
    targets = list(tap.targets)
    result.targets_sent = len(targets)
    by_stamp = {f.stamp_ns: f for f in frames}
    sent = [by_stamp[m.time_usec * 1000] for _, m in targets if m.time_usec * 1000 in by_stamp]
    if sent:
        result.last_target_height = round(-sent[-1].position_ned[2], 2)
    delays = np.array([(arrival - m.time_usec * 1000) / 1e6 for arrival, m in targets])
    if delays.size:
        result.latency_ms = {
            'median': round(float(np.median(delays)), 1),
            'p90': round(float(np.percentile(delays, 90)), 1),
            'max': round(float(delays.max()), 1),
            'render_wall_median': round(float(np.median([f.render_ms for f in frames])), 1)}
    if camera.hide_window is not None:
        h0, h1 = camera.hide_window
        hidden_stamps = {f.stamp_ns for f in frames if f.hidden}
        sent_hidden = [m for _, m in targets if m.time_usec * 1000 in hidden_stamps]
        after = [f.time_s for f in sent if f.time_s >= h1]
        result.hidden = {'start_s': round(h0 - land_t0, 3), 'end_s': round(h1 - land_t0, 3),
                         'hidden_frames': len(hidden_stamps),
                         'targets_from_hidden_frames': len(sent_hidden),
                         'detections_in_hidden_frames': len(hidden_stamps & detected),
                         'first_target_after_s': round(after[0] - h1, 3) if after else None}


# Dataflash ------------------------------------------------------------------------------------

def _read_dataflash(scratch: Path, land_t0: float) -> tuple[str, dict]:
    """Summarise the newest dataflash log's PL messages (times: sim seconds since LAND)."""
    logs = sorted((scratch / 'logs').glob('*.BIN'), key=lambda p: p.stat().st_mtime)
    if not logs:
        return '', {'messages': 0}
    from pymavlink import DFReader

    log = DFReader.DFReader_binary(str(logs[-1]), zero_time_base=True)
    rows = []
    while True:
        m = log.recv_match(type=['PL'])
        if m is None:
            break
        rows.append(m.to_dict())
    summary: dict = {'messages': len(rows)}
    if rows:
        summary['fields'] = sorted(k for k in rows[0] if k != 'mavpackettype')
        acquired = [r for r in rows if r.get('TAcq')]
        summary['acquired_messages'] = len(acquired)
        if acquired:
            t0 = acquired[0]['TimeUS'] / 1e6 - land_t0
            summary['first_acquired_s'] = round(t0, 2)
            last = acquired[-1]
            summary['last_acquired_s'] = round(last['TimeUS'] / 1e6 - land_t0, 2)
            summary['last_estimate_xy'] = [round(last.get('pX', math.nan), 3),
                                           round(last.get('pY', math.nan), 3)]
    return str(logs[-1]), summary


# Report and plots -----------------------------------------------------------------------------

def format_result(r: FlightResult) -> str:
    """Summarise a flight in a few human-readable lines."""
    o = r.options
    lines = [f'profile: {o["profile"] or "baseline (no camera, no bridge)"}; pad at '
             f'{tuple(o["pad_offset"])} m N/E, yaw {o["pad_yaw_deg"]:g} deg; vehicle heading '
             f'{o.get("heading_deg", 0.0):g} deg; wind '
             f'{o["wind_speed"]:g} m/s from {o["wind_dir_deg"]:g} deg',
             f'LAND from {r.land_start.get("height", math.nan):.1f} m, pad '
             f'{r.land_start.get("horizontal_offset_m", math.nan):.2f} m off the vertical',
             f'touchdown error {r.touchdown.get("error_m", math.nan):.3f} m '
             f'(N {r.touchdown.get("error_north_m", math.nan):+.3f}, '
             f'E {r.touchdown.get("error_east_m", math.nan):+.3f}); time to land '
             f'{r.time_to_land_s:.1f} s (sim); speed-up measured {r.speedup_measured:.2f}'
             + (f' (automatic: {len(r.speedups)} changes within {min(r.speedups):g}..'
                f'{max(r.speedups):g} as the load changed)' if r.speedups else '')]
    if o['profile']:
        lat = r.latency_ms
        lines += [f'frames {r.frames} ({r.frame_rate_hz} Hz sim during LAND, {r.frames_skipped} '
                  f'skipped), detections {r.detections}, LANDING_TARGET sent {r.targets_sent}',
                  f'camera-to-autopilot delay (simulated time): median {lat.get("median")} ms '
                  f'(p90 {lat.get("p90")}, max {lat.get("max")}); render '
                  f'{lat.get("render_wall_median")} ms wall per frame',
                  f'last detection at {r.last_detection_height} m, last LANDING_TARGET from '
                  f'{r.last_target_height} m; "Target Lost" at {r.target_lost_height} m']
        if r.hidden:
            lines.append(f'pad hidden {r.hidden["start_s"]:.1f}..{r.hidden["end_s"]:.1f} s: '
                         f'{r.hidden["targets_from_hidden_frames"]} targets from '
                         f'{r.hidden["hidden_frames"]} hidden frames; first target '
                         f'{r.hidden["first_target_after_s"]} s after it reappeared')
    lines.append(f'PL log messages: {r.precland.get("messages", 0)} '
                 f'({r.precland.get("acquired_messages", 0)} with the target acquired)')
    for t, h, s in r.statustexts:
        if 'PrecLand' in s or 'Land' in s or 'Disarm' in s:
            lines.append(f'  {t:7.2f} s  {h:6.2f} m  {s}')
    return '\n'.join(lines) + '\n'


def write_report(r: FlightResult, out: Path) -> None:
    """``report.json``, ``summary.txt``, ``track.png`` and ``altitude.png`` in ``out``."""
    (out / 'report.json').write_text(json.dumps(r.to_dict(), indent=1, default=float))
    (out / 'summary.txt').write_text(format_result(r))
    if r.track:
        plot_track(r, out / 'track.png')
        plot_altitude(r, out / 'altitude.png')


def plot_track(r: FlightResult, path: Path) -> Path:
    """Top view (east right, north up) of the track, the H outline and the touchdown point."""
    from .plots import plot
    from ..core.marker import HMarker

    o = r.options
    pad = Pad(o['pad_offset'][0], o['pad_offset'][1], 0.0, math.radians(o['pad_yaw_deg']))
    outline = HMarker().polygon()
    outline = np.vstack([outline, outline[:1]])
    ned = np.column_stack([outline, np.zeros(len(outline))]) @ pad.rotation_ned_marker.T \
        + pad.position_ned
    tr = np.array(r.track)
    series = [('track', tr[:, 2], tr[:, 1], '-', 0),
              ('pad (H)', ned[:, 1], ned[:, 0], '-', 2),
              ('touchdown', [r.touchdown['east']], [r.touchdown['north']], 'o', 3),
              ('LAND start', [r.land_start['east']], [r.land_start['north']], 'o', 1)]
    return plot(path, series, f'top view: touchdown {r.touchdown["error_m"]:.2f} m from the '
                f'pad centre', 'east (m)', 'north (m)', size=(640, 640), equal_aspect=True)


def plot_altitude(r: FlightResult, path: Path) -> Path:
    """Height over time since LAND, frames marked detected / not detected / hidden."""
    from .plots import plot

    tr = np.array(r.track)
    series = [('height', tr[:, 0], tr[:, 3], '-', 0)]
    if r.phases:
        ph = np.array(r.phases, dtype=float)
        det, hid = ph[:, 2] > 0, ph[:, 3] > 0
        series += [('frame: detected', ph[det, 0], ph[det, 1], 'o', 2),
                   ('frame: no detection', ph[~det & ~hid, 0], ph[~det & ~hid, 1], 'o', 3),
                   ('frame: H hidden', ph[hid, 0], ph[hid, 1], 'o', 1)]
    events = [(t, h, s) for t, h, s in r.statustexts if s.startswith('PrecLand')]
    for k, (t, h, s) in enumerate(events):   # grey lines, one legend row for all
        label = 'PrecLand events' if k == 0 else ''
        series.append((label, [t, t], [0, max(tr[:, 3])], '-', 4))
    return plot(path, series, 'descent: height and detection phases', 'time since LAND (s)',
                'height (m)', size=(800, 480))


# Command line ---------------------------------------------------------------------------------

def add_arguments(p: argparse.ArgumentParser) -> None:
    """Add the options of ``helipad-pose sim`` to a parser."""
    d = SimOptions()
    p.add_argument('--sitl', help='arducopter binary or its folder (default: $HELIPAD_SITL, '
                                  'then ../shared/sitl)')
    p.add_argument('--out', default='out/sim', help='output folder (default %(default)s)')
    p.add_argument('--profile', default=d.profile,
                   choices=ARDUPILOT_PROFILES + ('baseline',),
                   help='LANDING_TARGET form, or baseline: no camera, node or bridge')
    p.add_argument('--pad-offset', type=float, nargs=2, default=d.pad_offset,
                   metavar=('NORTH', 'EAST'), help='pad centre from the take-off point, m')
    p.add_argument('--pad-yaw', type=float, default=d.pad_yaw_deg, metavar='DEG',
                   help='heading of the H legs, degrees from north')
    p.add_argument('--altitude', type=float, default=d.altitude, help='start height, m')
    p.add_argument('--heading', type=float, default=d.heading_deg, metavar='DEG',
                   help='vehicle yaw at take-off, degrees from north')
    p.add_argument('--wind', type=float, nargs=2, default=(d.wind_speed, d.wind_dir_deg),
                   metavar=('SPEED', 'FROM_DEG'), help='SIM_WIND_SPD (m/s), SIM_WIND_DIR')
    p.add_argument('--turbulence', type=float, default=d.wind_turbulence,
                   help='SIM_WIND_TURB, m/s')
    p.add_argument('--camera-translation', type=float, nargs=3, default=d.camera_translation,
                   metavar=('X', 'Y', 'Z'), help='camera in the body frame (FLU), m')
    p.add_argument('--camera-rpy', type=float, nargs=3, default=d.camera_rpy,
                   metavar=('ROLL', 'PITCH', 'YAW'),
                   help='camera link roll/pitch/yaw in the body frame (FLU), degrees; '
                        '0 90 0 looks straight down')
    p.add_argument('--rate', type=float, default=d.rate_hz, help='camera Hz (simulated time)')
    p.add_argument('--speedup', default='auto', metavar='X|auto',
                   help='SITL speed-up during the descent; auto (default): the fastest at '
                        'which the camera holds its frame rate, measured in the hover')
    p.add_argument('--max-speedup', type=float, default=d.max_speedup,
                   help='cap of the automatic speed-up')
    p.add_argument('--boot-speedup', type=float, default=d.boot_speedup,
                   help='SITL speed-up while the EKF settles and during the climb')
    p.add_argument('--plnd-lag', type=float, default=d.plnd_lag, help='PLND_LAG, s')
    p.add_argument('--hide-at', type=float, metavar='HEIGHT',
                   help='hide the H when descending through HEIGHT m ...')
    p.add_argument('--hide-for', type=float, default=d.hide_for, metavar='S',
                   help='... for S simulated seconds')
    p.add_argument('--param', action='append', default=[], metavar='NAME=VALUE',
                   help='more ArduPilot parameters in effect at boot (repeatable)')
    p.add_argument('--instance', type=int, help='SITL instance -I (default: first free from 3)')
    p.add_argument('--timeout', type=float, default=d.timeout_s, help='wall seconds')


def options_from_args(args: argparse.Namespace) -> SimOptions:
    """Build the flight's options from parsed ``helipad-pose sim`` arguments."""
    extra = {}
    for item in args.param:
        name, sep, value = item.partition('=')
        try:
            extra[name.strip()] = float(value)
        except ValueError:
            sep = ''
        if not sep or not name.strip():
            raise SimError(f'--param wants NAME=VALUE with a number, got {item!r}')
    try:
        speedup = None if args.speedup == 'auto' else float(args.speedup)
    except ValueError:
        raise SimError(f'--speedup wants a number or auto, got {args.speedup!r}') from None
    return SimOptions(
        profile=None if args.profile == 'baseline' else args.profile,
        pad_offset=tuple(args.pad_offset), pad_yaw_deg=args.pad_yaw, altitude=args.altitude,
        heading_deg=args.heading,
        wind_speed=args.wind[0], wind_dir_deg=args.wind[1], wind_turbulence=args.turbulence,
        camera_translation=tuple(args.camera_translation), camera_rpy=tuple(args.camera_rpy),
        rate_hz=args.rate, speedup=speedup, max_speedup=args.max_speedup,
        boot_speedup=args.boot_speedup,
        plnd_lag=args.plnd_lag, hide_at=args.hide_at, hide_for=args.hide_for,
        timeout_s=args.timeout, instance=args.instance, extra_params=extra)


def cmd_sim(args: argparse.Namespace) -> int:
    """``helipad-pose sim``: fly once, print the summary; the report and plots go to --out."""
    try:
        options = options_from_args(args)
        result = run_flight(options, Path(args.out), args.sitl,
                            progress=lambda s: print(f'[sim] {s}', flush=True))
    except HelipadError as err:
        print(f'helipad-pose: error: {err}', file=sys.stderr)
        return 2
    print(format_result(result), end='')
    print(f'report and plots: {args.out}/ (summary.txt, report.json, track.png, altitude.png, '
          'sitl/logs, *.log)')
    return 0
