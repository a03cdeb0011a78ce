# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""The ArduCopter SITL driver: boot with precision landing on, GUIDED take-off, LAND.

ArduCopter SITL (an external program: its path comes from ``--sitl`` or ``HELIPAD_SITL``) runs
in a scratch folder with precision landing on from boot (``PLND_ENABLED 1``, ``PLND_TYPE 1`` in
an extra defaults file). This process is its ground station on SERIAL0 (TCP,
:class:`~.ardupilot_link.GroundStation`): it streams the simulator's *true* state
(``SIM_STATE``) and clock (``SYSTEM_TIME``: the flight clock, and ``/clock`` for the node and the
bridge, which run with ``use_sim_time``), arms, takes off, switches to LAND and reads
STATUSTEXT. SERIAL1 carries the companion link to the flight's relay.

SITL does not wait for the camera: rendering and the node cost wall time, which the simulator
turns into camera delay at its speed-up. ``speedup=None`` (auto) measures both in the hover and
picks the speed-up at which the frame rate holds and the delay stays within ``PLND_LAG`` (below
1 on a slow or busy machine), and follows the load during the descent. After touchdown the
dataflash log's ``PL`` messages are read into the report.
"""

from __future__ import annotations

import bisect
import math
import os
from pathlib import Path
import shutil
import socket
import threading
import time
from typing import Any, Callable

import numpy as np

from .ardupilot_link import GroundStation
from .autopilot import Autopilot, Check, SimError, wait_until
from .deck import pad_velocity
from .relay import LandingTargetTap
from .report import FlightResult, TrackPoint
from .world import VehiclePose, World
from ..processes import port_free


#: ArduCopter flight modes used here.
MODE_GUIDED, MODE_LAND = 4, 9
HOME = (-35.363261, 149.165230, 584.0)   # lat, lon (deg), ground altitude (m AMSL)
ARDUPILOT_PROFILES = ('ardupilot_body_frd', 'ardupilot_angles')
#: Simulated seconds at rest on the ground that end a flight ArduCopter did not disarm.
REST_S = 5.0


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
                      Path(__file__).resolve().parents[4] / 'shared' / 'sitl']
    for c in candidates:
        binary = c / 'arducopter' if c.is_dir() else c
        if binary.is_file() and os.access(binary, os.X_OK):
            return binary.resolve()
    where = ', '.join(str(c) for c in candidates)
    raise SimError(f'ArduCopter SITL not found (looked at {where}); give --sitl PATH or set '
                   'HELIPAD_SITL to the folder holding the arducopter binary')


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


class ArduCopter(Autopilot):
    """ArduCopter SITL, flown from its ground-station link.

    Args:
        binary: the ``arducopter`` executable (:func:`find_sitl`).
        heading_deg: the vehicle's yaw at take-off (SITL's home heading).
        wind: ``SIM_WIND_SPD`` (m/s), ``SIM_WIND_DIR`` (where it blows from, deg),
            ``SIM_WIND_TURB`` (m/s).
        plnd_lag: ``PLND_LAG``, seconds.
        params: more parameters in effect at boot, name -> value.
        speedup: SITL's speed-up while the camera runs; None: automatic (see the module).
        max_speedup: cap of the automatic speed-up.
        boot_speedup: while the EKF settles and during the climb (and the baseline's descent).
        instance: SITL ``-I`` (None: the first free from 3).
        progress: told each step in a few words.
    """

    name = 'ArduCopter SITL'
    sim_time = True

    def __init__(self, binary: Path, heading_deg: float = 0.0,
                 wind: tuple[float, float, float] = (0.0, 0.0, 0.0), plnd_lag: float = 0.1,
                 params: dict[str, float] | None = None, speedup: float | None = None,
                 max_speedup: float = 2.0, boot_speedup: float = 5.0,
                 instance: int | None = None,
                 progress: Callable[[str], None] = lambda s: None) -> None:
        self.binary = Path(binary)
        self.heading_deg = heading_deg
        self.wind = wind
        self.plnd_lag = plnd_lag
        self.params = dict(params or {})
        self.speedup, self.max_speedup, self.boot_speedup = speedup, max_speedup, boot_speedup
        self.instance = instance
        self.progress = progress
        self._picked = False
        self._with_camera = False
        self.scratch: Path | None = None
        self.gcs: GroundStation | None = None
        self.camera: Any = None
        self.speedups: list[float] = []
        self._next_adapt = 0.0
        self._rested = False
        self._held = False       # the automatic speed-up no longer follows the load
        self._on_clock: Callable[[int], None] | None = None
        self.reboots: list[tuple[float, float]] = []   # (killed, EKF again), flight clock

    # Start and links ------------------------------------------------------------------------

    def start(self, out: Path, procs: Any, relay: LandingTargetTap | None) -> None:
        self.scratch = out / 'sitl'
        if self.scratch.exists():
            shutil.rmtree(self.scratch)   # parameters must come from the defaults files at boot
        self.scratch.mkdir()
        if self.instance is None:
            self.instance, self._picked = _pick_instance(), True
        wind_speed, wind_dir, turbulence = self.wind
        params = {'PLND_ENABLED': 1, 'PLND_TYPE': 1, 'PLND_LAG': self.plnd_lag,
                  'SERIAL1_PROTOCOL': 2, 'SIM_WIND_SPD': wind_speed, 'SIM_WIND_DIR': wind_dir,
                  'SIM_WIND_TURB': turbulence, 'LOG_DISARMED': 0, **self.params}
        (self.scratch / 'helipad.parm').write_text(
            ''.join(f'{k} {v}\n' for k, v in params.items()))
        defaults = f'{self.binary.parent / "copter.parm"},helipad.parm' \
            if (self.binary.parent / 'copter.parm').exists() else 'helipad.parm'
        home = ','.join(str(v) for v in (*HOME, self.heading_deg))
        argv = [str(self.binary), '--model', '+', '--speedup', str(self.boot_speedup),
                '--defaults', defaults, '--home', home, '-I', str(self.instance),
                '--serial0', 'tcp:0']
        if relay is not None:
            argv += ['--serial1', f'udpclient:127.0.0.1:{relay.sitl_port}']
        self._with_camera = relay is not None
        procs.start('sitl', argv, out / 'sitl.log', cwd=self.scratch)
        self.progress(f'SITL instance {self.instance} started in {self.scratch}')

    def connect(self, on_clock: Callable[[int], None] | None, check: Check) -> None:
        """Connect the ground station on SERIAL0 (SITL waits for it); wait for the EKF's GPS."""
        self._on_clock = on_clock
        self._connect(check)

    def _connect(self, check: Check, before: GroundStation | None = None) -> None:
        """Open the ground station (continuing the flight clock of ``before``); the EKF."""
        gcs = self.gcs = GroundStation(
            5760 + 10 * self.instance, HOME, time.monotonic() + 120.0, on_clock=self._on_clock,
            epoch_ns=before.sim_time_ns if before is not None else 0, history=before)
        gcs.speedup = self.boot_speedup
        wait_until(gcs.heartbeat.is_set, 'the autopilot heartbeat', 60, check)
        mav = gcs.mavutil.mavlink
        gcs.message_interval(mav.MAVLINK_MSG_ID_SIM_STATE, 50)
        gcs.message_interval(mav.MAVLINK_MSG_ID_SYSTEM_TIME, 50)
        gcs.message_interval(mav.MAVLINK_MSG_ID_GPS_RAW_INT, 2)
        wait_until(lambda: gcs.latest() is not None, 'SIM_STATE', 30, check,
                   every=lambda: gcs.message_interval(mav.MAVLINK_MSG_ID_SIM_STATE, 50))
        texts = len(gcs.texts)
        wait_until(lambda: any('using GPS' in t for t in gcs.texts_since(texts))
                   and gcs.gps_fix >= 3, 'the EKF to use GPS', 180, check)
        self.progress('EKF using GPS; arming')

    def reboot(self, procs: Any, check: Check) -> float:
        """Reboot the autopilot in flight, as a watchdog reset or a brown-out does.

        SITL is killed (SIGKILL) and started again from its scratch folder (its eeprom: the
        same parameters); the simulated vehicle starts again on the ground at home, with a new
        boot clock. The ground station reconnects and waits for the EKF; the flight clock
        continues from the moment of the kill. Returns that moment (flight clock, s).
        """
        before = self.gcs
        killed = before.sim_time_s
        before.close()          # first: its reader would report the closed socket over and over
        procs.kill('sitl')
        procs.restart('sitl')
        self.progress(f'SITL killed at {killed:.1f} s and started again')
        self._connect(check, before)
        self.reboots.append((killed, self.gcs.sim_time_s))
        return killed

    def hold_speedup(self) -> None:
        """Keep the speed-up in force from now on, whatever the load does (a starved CPU)."""
        self._held = True

    def truth(self) -> VehiclePose | None:
        return self.gcs.latest() if self.gcs is not None else None

    def now_ns(self) -> int:
        return self.gcs.sim_now_ns()

    # The flight -------------------------------------------------------------------------------

    def take_off(self, altitude: float, check: Check) -> None:
        gcs, mav = self.gcs, self.gcs.mavutil.mavlink
        gcs.set_mode(MODE_GUIDED)
        wait_until(lambda: gcs.mode == MODE_GUIDED, 'GUIDED', 30, check,
                   every=lambda: gcs.set_mode(MODE_GUIDED))
        wait_until(lambda: gcs.armed, 'arming', 120, check,
                   every=lambda: gcs.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1))
        gcs.command(mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, altitude)
        wait_until(lambda: gcs.height() >= altitude - 0.3, f'the climb to {altitude:g} m', 180,
                   check)
        self.progress(f'at {gcs.height():.1f} m')
        # The baseline: nothing has to keep up with the simulator.
        self._set_speedup((self.speedup or 1.0) if self._with_camera
                          else (self.speedup or self.boot_speedup), check)

    def prepare_descent(self, camera: Any | None, check: Check) -> None:
        """Settle in the hover for 2 simulated seconds; then the automatic speed-up."""
        gcs = self.gcs
        t_hover = gcs.sim_time_s
        wait_until(lambda: gcs.sim_time_s - t_hover >= 2.0, 'the hover', 60, check)
        if camera is not None and self.speedup is None:
            self.camera = camera
            self._set_speedup(self._auto_speedup(), check)
            self.progress(f'render {camera.stats.render_ms():.0f} ms/frame (median): speed-up '
                          f'{gcs.speedup:.2f}')

    def follow(self, world: World, seconds: float, check: Check) -> None:
        """Fly along with the pad for ``seconds`` (simulated), keeping the offset to it.

        GUIDED position and velocity set-points at 10 Hz of simulated time: where the pad is
        now, less the offset at the start, and the pad's velocity; the height and the heading
        held. The pad's motion must have started (``world.epoch_s`` set).
        """
        gcs, mav = self.gcs, self.gcs.mavutil.mavlink
        start = gcs.latest()
        offset = world.pad_at(start.time_s).position_ned[:2] - start.position_ned[:2]
        mask = (mav.POSITION_TARGET_TYPEMASK_AX_IGNORE | mav.POSITION_TARGET_TYPEMASK_AY_IGNORE
                | mav.POSITION_TARGET_TYPEMASK_AZ_IGNORE
                | mav.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE)
        yaw = math.radians(self.heading_deg)
        state = {'sent': -math.inf}

        def send() -> None:
            now = gcs.sim_time_s
            if now - state['sent'] < 0.1:
                return
            state['sent'] = now
            north, east = world.pad_at(now).position_ned[:2] - offset
            vn, ve, _ = pad_velocity(world, now)
            gcs.conn.mav.set_position_target_local_ned_send(
                int(now * 1e3), 1, 1, mav.MAV_FRAME_LOCAL_NED, mask, north, east,
                start.position_ned[2], vn, ve, 0.0, 0.0, 0.0, 0.0, yaw, 0.0)
            self.while_descending(self.camera)

        t0 = start.time_s
        wait_until(lambda: gcs.sim_time_s - t0 >= seconds, f'{seconds:g} s along with the pad',
                   60.0 + 20.0 * seconds / max(gcs.speedup, 0.05), check, every=send,
                   every_s=0.0)

    def land(self, check: Check) -> None:
        gcs = self.gcs
        gcs.set_mode(MODE_LAND)
        wait_until(lambda: gcs.mode == MODE_LAND, 'LAND', 30, check,
                   every=lambda: gcs.set_mode(MODE_LAND))

    def landed(self) -> bool:
        """Disarmed, or at rest on the ground for :data:`REST_S` without disarming.

        ArduCopter disarms once its land detector has held for a second; after touching
        down on a pad that drove on, it was seen to stay armed on the ground for minutes (its
        throttle mix not at its minimum). The touchdown is then over all the same.
        """
        if not self.gcs.armed:
            return True
        with self.gcs.lock:
            track = self.gcs.track
            end = track[-1].time_s if track else -math.inf
            # Polled while the track grows: only its last REST_S seconds are read.
            rest = track[bisect.bisect_left(track, end - REST_S, key=lambda s: s.time_s):]
        if not rest or rest[-1].time_s - rest[0].time_s < 0.95 * REST_S:
            return False
        heights = [s.height for s in rest]
        spread = max(math.hypot(s.north - rest[-1].north, s.east - rest[-1].east) for s in rest)
        self._rested = (max(heights) < 0.5 and max(heights) - min(heights) < 0.02
                        and spread < 0.02)
        return self._rested

    def while_descending(self, camera: Any | None) -> None:
        """Follow the machine's load with the automatic speed-up, every 2 s of wall time."""
        if self.camera is None or self._held or time.monotonic() < self._next_adapt:
            return
        self._next_adapt = time.monotonic() + 2.0
        gcs, value = self.gcs, self._auto_speedup()
        if abs(value - gcs.speedup) > 0.15 * gcs.speedup:
            gcs.set_param('SIM_SPEEDUP', value)
            gcs.speedup = value
            self.speedups.append(value)

    def _auto_speedup(self) -> float:
        """Choose the speed-up at which frames keep their rate and the node its delay.

        The rate: 9 frames in 10 render in 80 % of a frame period (simulated time; the node
        runs alongside, on the other core). The 90th percentile of the last 20 frames, not
        their median: on a loaded machine render times vary twofold within seconds, and at the
        median's speed-up 4-21 % of the frames were skipped (load 5-8 on two cores).

        The delay: the wall time from rendering to the node's pose (median of the last 20),
        times the speed-up, is the camera's delay on the flight clock; it is kept within
        ``PLND_LAG`` (at least 50 ms), the delay ArduPilot is told to expect. Bound by the
        render alone, a 4x faster render let the speed-up rise to 1.7-2: the delay on the
        flight clock grew to 145-160 ms (PLND_LAG 0.1 s) and the car-deck flight, chasing
        the pad, lost it (131 m off in 2 flights of 2).
        """
        stats = self.camera.stats
        value = 0.8 * 1e3 * self.camera.period_s / max(stats.render_ms(20, 90.0), 1.0)
        pose_ms = stats.pose_ms(last=20)
        if pose_ms is not None:
            value = min(value, 1e3 * max(self.plnd_lag, 0.05) / max(pose_ms, 1.0))
        return round(float(np.clip(value, 0.05, self.max_speedup)), 2)

    def _set_speedup(self, value: float, check: Check) -> None:
        gcs, value = self.gcs, round(value, 2)
        gcs.set_param('SIM_SPEEDUP', value)
        wait_until(lambda: abs(gcs.params.get('SIM_SPEEDUP', -1) - value) < 1e-3,
                   'SIM_SPEEDUP', 20, check, every=lambda: gcs.set_param('SIM_SPEEDUP', value))
        gcs.speedup = value

    # The record -------------------------------------------------------------------------------

    def track(self) -> list[TrackPoint]:
        with self.gcs.lock:
            return list(self.gcs.track)

    def messages(self) -> list[tuple[float, float, str]]:
        with self.gcs.lock:
            return list(self.gcs.texts)

    def setup(self) -> str:
        speed, direction, turbulence = self.wind
        return (f'vehicle heading {self.heading_deg:g} deg; wind {speed:g} m/s from '
                f'{direction:g} deg (turbulence {turbulence:g} m/s); PLND_LAG {self.plnd_lag:g} s')

    def finish(self, result: FlightResult, world: World, land_t0: float) -> None:
        """Add the dataflash log's PL messages and the precision-landing STATUSTEXTs."""
        result.speedups = list(self.speedups)
        log_file, precland = read_dataflash(self.scratch, land_t0)
        lost = [h for _, h, s in result.statustexts if 'Target Lost' in s]
        result.extras = {'precland': precland, 'log_file': log_file,
                         'target_lost_height': round(lost[-1], 2) if lost else None,
                         'disarmed': not self._rested}
        result.notes = [f'"Target Lost" at {result.extras["target_lost_height"]} m; PL log '
                        f'messages: {precland.get("messages", 0)} '
                        f'({precland.get("acquired_messages", 0)} with the target acquired)']
        result.notes += [f'  {t:7.2f} s  {h:6.2f} m  {s}' for t, h, s in result.statustexts
                         if 'PrecLand' in s or 'Land' in s or 'Disarm' in s]
        if self._rested:
            result.notes.append(f'not disarmed: at rest on the ground for {REST_S:g} s')

    def disconnect(self) -> None:
        if self.gcs is not None:
            self.gcs.close()

    def close(self) -> None:
        """Give the instance back (SITL itself is one of the flight's processes)."""
        if self._picked:
            with _instance_lock:
                _instances_taken.discard(self.instance)


def read_dataflash(scratch: Path, land_t0: float) -> tuple[str, dict]:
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
            summary['first_acquired_s'] = round(acquired[0]['TimeUS'] / 1e6 - land_t0, 2)
            last = acquired[-1]
            summary['last_acquired_s'] = round(last['TimeUS'] / 1e6 - land_t0, 2)
            summary['last_estimate_xy'] = [round(last.get('pX', math.nan), 3),
                                           round(last.get('pY', math.nan), 3)]
    return str(logs[-1]), summary
