# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""PX4 SITL with SIH (the vehicle model inside PX4) started and driven from Python.

PX4 is an external program, like a user's own install: it is found through an option, the
``HELIPAD_PX4`` environment variable, or ``../shared/px4`` next to the repository, and never
copied. A run lives in a scratch folder (parameters, dataman, ``log/``, our ``px4.log``).

Ports shift with PX4's instance number ``-i N`` (its start-up scripts add N):

- onboard link (the bridge): PX4 listens on 14580+N and sends to 14540+N; the bridge should use
  ``udpin:127.0.0.1:14540+N`` because PX4 locks each link onto the first peer it hears;
- GCS link: PX4 listens on 18570+N and sends to 14550 (not shifted);
- SIH display link: PX4 sends HIL_STATE_QUATERNION (ground truth, 25 Hz) and
  HIL_ACTUATOR_CONTROLS from 19450+N to 19410+N. :class:`TruthLink` listens there, so reading
  the true state needs no link of its own and disturbs nobody.

The client commands (``px4-param``, ``px4-commander``, ``px4-listener``...) reach the daemon of
the same instance (``--instance N``). The install's ``bin/px4-*`` entries may be plain files
naming ``px4`` rather than symbolic links (an archive that dropped links): a run makes its own
links to ``bin/px4`` in the scratch folder, so both kinds work.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
import math
import os
from pathlib import Path
import re
import signal
import subprocess
import threading
import time
from typing import Any, Callable

import numpy as np


os.environ.setdefault('MAVLINK20', '1')  # before pymavlink is imported

from .processes import (bridge_command, node_command, port_free, Processes,  # noqa: E402
                        start_process, stop_process)
from ..core.errors import HelipadError  # noqa: E402


ENV_VAR = 'HELIPAD_PX4'
AIRFRAME_SIH_QUAD = 10040
EARTH_RADIUS_M = 6371000.0  # the radius PX4's local projection uses
_REPO = Path(__file__).resolve().parents[2]


#: ``landing_target_estimator`` settings for the ``px4_angles`` profile: sensor x = body right,
#: y = aft (yaw 90°), tangents unscaled, a pad that does not move.
LTEST_PARAMS = {'LTEST_SENS_ROT': 2, 'LTEST_SCALE_X': 1.0, 'LTEST_SCALE_Y': 1.0,
                'LTEST_MODE': 1}


class Px4Error(HelipadError):
    """PX4 could not be started, refused a command, or did not reach a state in time."""


def _candidates(path: str | os.PathLike | None) -> list[Path]:
    if path:
        return [Path(path).expanduser()]
    if os.environ.get(ENV_VAR):
        return [Path(os.environ[ENV_VAR]).expanduser()]
    found = [Path.cwd().parent / 'shared' / 'px4', _REPO.parent / 'shared' / 'px4']
    return list(dict.fromkeys(found))  # once each when the two are the same folder


def find_px4(path: str | os.PathLike | None = None) -> Path | None:
    """Return the PX4 SITL install (the folder with ``bin/px4`` and ``etc/``), or None.

    ``path``, else ``$HELIPAD_PX4``, else ``../shared/px4`` beside the current directory or
    this source tree; an explicit path or variable that is wrong is not replaced by a default.
    """
    for p in _candidates(path):
        if (p / 'bin' / 'px4').is_file() and (p / 'etc' / 'init.d-posix' / 'rcS').is_file():
            return p.resolve()
    return None


def missing_reason(path: str | os.PathLike | None = None) -> str:
    """Say why :func:`find_px4` found nothing (for a skip message or an error)."""
    where = ', '.join(str(c) for c in _candidates(path))
    return (f'PX4 SITL not found (looked at {where}): give --px4 DIR or set {ENV_VAR} to a '
            'PX4 SITL build with bin/px4 and etc/init.d-posix/rcS')


def instance_ports(instance: int) -> dict[str, int]:
    """Return the UDP ports PX4's start-up scripts give instance ``instance``."""
    i = instance
    return {'onboard_local': 14580 + i, 'onboard_remote': 14540 + i, 'gcs_local': 18570 + i,
            'payload_local': 14280 + i, 'gimbal_local': 13030 + i, 'sih_local': 19450 + i,
            'sih_remote': 19410 + i}


def free_instance(first: int = 0, last: int = 9) -> int:
    """Return the lowest PX4 instance whose ports are all free (PX4's and ours)."""
    for i in range(first, last + 1):
        if all(port_free(p) for p in instance_ports(i).values()):
            return i
    raise Px4Error(f'no PX4 instance {first}..{last} has its UDP ports free')


def flight_params(takeoff_alt: float = 12.0) -> dict:
    """Return the PX4 parameters a companion-driven SIH flight needs (set at start-up)."""
    return {
        'MIS_TAKEOFF_ALT': takeoff_alt,
        'COM_RC_IN_MODE': 4,     # no RC: SITL has none
        'NAV_DLL_ACT': 0,        # no data-link-loss failsafe (no GCS here)
        'COM_DISARM_LAND': 2.0,  # disarm 2 s after touchdown (the end of a flight)
    }


class Px4Sitl:
    """One PX4 SITL (SIH quadrotor) process in a scratch folder.

    Args:
        px4_dir: the install (see :func:`find_px4`).
        workdir: scratch folder (created); parameters, logs and ``px4.log`` go there.
        instance: PX4 instance (ports shift by it); None = the lowest free one.
        params: ``PX4_PARAM_<name>`` overrides applied by the start-up script.
        speed_factor: ``PX4_SIM_SPEED_FACTOR`` (None = real time).
    """

    def __init__(self, px4_dir: Path, workdir: Path, instance: int | None = None,
                 params: dict | None = None, speed_factor: float | None = None) -> None:
        self.px4_dir = Path(px4_dir)
        self.workdir = Path(workdir)
        self.instance = free_instance() if instance is None else instance
        self.ports = instance_ports(self.instance)
        self.params = dict(params or {})
        self.speed_factor = speed_factor
        self.proc: subprocess.Popen | None = None

    # Process --------------------------------------------------------------------------------

    @property
    def log_path(self) -> Path:
        return self.workdir / 'px4.log'

    @property
    def bridge_connection(self) -> str:
        """Return the bridge's connection string for the onboard link (``udpin:``)."""
        return f'udpin:127.0.0.1:{self.ports["onboard_remote"]}'

    def _link_farm(self) -> Path:
        bin_dir = self.workdir / 'bin'
        bin_dir.mkdir(parents=True, exist_ok=True)
        px4 = self.px4_dir / 'bin' / 'px4'
        for entry in (self.px4_dir / 'bin').iterdir():
            name = entry.name
            if not name.startswith('px4'):
                continue
            link = bin_dir / name
            if link.is_symlink() or link.exists():
                continue
            # px4-alias.sh and other scripts are real files; px4-<module> are clients of px4.
            target = entry if name.endswith('.sh') else px4
            link.symlink_to(target)
        return bin_dir

    def _env(self) -> dict:
        env = dict(os.environ)
        env['PATH'] = f'{self.workdir / "bin"}{os.pathsep}{env.get("PATH", "")}'
        env.update(PX4_SYS_AUTOSTART=str(AIRFRAME_SIH_QUAD), PX4_SIMULATOR='sihsim',
                   PX4_SIM_MODEL='sihsim_quadx')
        if self.speed_factor is not None:
            env['PX4_SIM_SPEED_FACTOR'] = f'{self.speed_factor:g}'
        for k, v in self.params.items():
            env[f'PX4_PARAM_{k}'] = f'{v:g}' if isinstance(v, float) else str(v)
        return env

    def start(self, timeout: float = 60.0) -> None:
        """Start PX4 and wait until it is ready for take-off.

        Raises:
            Px4Error: PX4 exited or did not get ready within ``timeout`` seconds.
        """
        self.workdir.mkdir(parents=True, exist_ok=True)
        bin_dir = self._link_farm()
        # Its own session: stop() signals PX4 and only PX4.
        self.proc = start_process(
            [str(bin_dir / 'px4'), '-d', '-i', str(self.instance), str(self.px4_dir / 'etc')],
            self.log_path, cwd=self.workdir, env=self._env())
        self.wait_log(r'Ready for takeoff', timeout, what='PX4 ready for takeoff')

    def wait_log(self, pattern: str, timeout: float, what: str | None = None,
                 start: int = 0) -> re.Match:
        """Wait for ``pattern`` (regex) in ``px4.log`` from byte ``start`` on."""
        rx = re.compile(pattern)
        end = time.monotonic() + timeout
        while True:
            m = rx.search(self.log_text()[start:])
            if m:
                return m
            if self.proc is not None and self.proc.poll() is not None:
                raise Px4Error(f'PX4 exited ({self.proc.returncode}) waiting for '
                               f'{what or pattern}; log: {self.log_path}\n{self.log_tail()}')
            if time.monotonic() > end:
                raise Px4Error(f'no {what or pattern} within {timeout:.0f} s; '
                               f'log: {self.log_path}\n{self.log_tail()}')
            time.sleep(0.1)

    def log_text(self) -> str:
        try:
            return self.log_path.read_text(errors='replace')
        except OSError:
            return ''

    def log_tail(self, lines: int = 25) -> str:
        return '\n'.join(self.log_text().splitlines()[-lines:])

    def refusals(self) -> list[str]:
        """PX4's WARN / ERROR lines, minus the start-up noise of modules this build leaves out."""
        noise = ('UXRCE_DDS', 'IMU_GYRO_FFT_EN', 'uxrce_dds_client', 'LED: open')
        return [ln.strip() for ln in self.log_text().splitlines()
                if ('WARN' in ln or 'ERROR' in ln) and not any(n in ln for n in noise)]

    def stop(self, timeout: float = 10.0) -> None:
        """Stop PX4: SIGTERM to its session (its clean shutdown), then SIGKILL, bounded."""
        proc, self.proc = self.proc, None
        stop_process(proc, first=signal.SIGTERM, grace_s=timeout)

    # Client commands ------------------------------------------------------------------------

    def command(self, module: str, *args: str, timeout: float = 20.0,
                check: bool = True) -> str:
        """Run ``px4-<module> --instance N args...`` in the run folder; its output.

        Raises:
            Px4Error: non-zero exit (with ``check``) or no answer within ``timeout``.
        """
        cmd = [str(self.workdir / 'bin' / f'px4-{module}'), '--instance', str(self.instance),
               *map(str, args)]
        try:
            res = subprocess.run(cmd, cwd=self.workdir, env=self._env(), capture_output=True,
                                 text=True, timeout=timeout)
        except subprocess.TimeoutExpired as err:
            raise Px4Error(f'px4-{module} {" ".join(args)}: no answer in {timeout} s') from err
        out = res.stdout + res.stderr
        if check and res.returncode != 0:
            raise Px4Error(f'px4-{module} {" ".join(args)} failed ({res.returncode}): '
                           f'{out.strip()}')
        return out

    def param_set(self, name: str, value: float | int) -> None:
        self.command('param', 'set', name, f'{value:g}' if isinstance(value, float) else value)

    def listen(self, topic: str, timeout: float = 10.0) -> dict | None:
        """Return the latest sample of a uORB topic (``px4-listener``), None if unpublished.

        Numbers become floats, ``[a, b]`` lists; ``timestamp_age_s`` is how old the sample was
        when read (PX4 clock).
        """
        out = self.command('listener', topic, '-n', '1', timeout=timeout, check=False)
        return parse_listener(out)

    def wait_for(self, predicate: Callable[[], Any], timeout: float, what: str,
                 poll: float = 0.2) -> Any:
        """Poll ``predicate`` until it returns something true; that value.

        Raises:
            Px4Error: not within ``timeout`` seconds (or PX4 died).
        """
        end = time.monotonic() + timeout
        while True:
            value = predicate()
            if value:
                return value
            if self.proc is not None and self.proc.poll() is not None:
                raise Px4Error(f'PX4 exited waiting for {what}\n{self.log_tail()}')
            if time.monotonic() > end:
                raise Px4Error(f'no {what} within {timeout:.0f} s\n{self.log_tail()}')
            time.sleep(poll)

    # Flight ---------------------------------------------------------------------------------

    def arm_and_take_off(self, altitude: float, timeout: float = 60.0) -> None:
        """Arm, take off to ``altitude`` m (``MIS_TAKEOFF_ALT``) and wait until it holds there.

        Arming is retried while the estimator settles (PX4 refuses with a reason in its log).
        """
        self.param_set('MIS_TAKEOFF_ALT', float(altitude))
        end = time.monotonic() + timeout

        def armed() -> bool:
            st = self.listen('vehicle_status')
            return bool(st) and st.get('arming_state') == 2  # ARMING_STATE_ARMED

        while not armed():
            if time.monotonic() > end:
                raise Px4Error(f'PX4 would not arm: {self.refusals()[-5:]}')
            self.command('commander', 'arm', check=False)
            time.sleep(1.0)
        self.command('commander', 'takeoff')

        def at_altitude() -> bool:
            lp = self.listen('vehicle_local_position')
            return bool(lp) and -lp['z'] > altitude - 0.5 and abs(lp['vz']) < 0.3
        self.wait_for(at_altitude, max(5.0, end - time.monotonic()), 'take-off altitude')

    def landed(self) -> bool:
        """Tell whether PX4's land detector says the vehicle is on the ground."""
        ld = self.listen('vehicle_land_detected')
        return bool(ld) and bool(ld.get('landed'))


_NUM = re.compile(r'^-?(\d+\.?\d*|\.\d+)(e[-+]?\d+)?$|^-?nan$|^-?inf$', re.IGNORECASE)


def _value(text: str) -> Any:
    text = text.strip()
    if text.startswith('['):
        inner = text[1:text.index(']')] if ']' in text else text[1:]
        return [_value(v) for v in inner.split(',') if v.strip()]
    head = text.split()[0] if text.split() else ''
    if head in ('True', 'False'):
        return head == 'True'
    if _NUM.match(head):
        return float(head)
    return text


def parse_listener(output: str) -> dict | None:
    """``px4-listener TOPIC -n 1`` output as a dict (None when nothing was published).

    ``timestamp: 17032000 (0.004000 seconds ago)`` gives ``timestamp`` (µs, PX4 boot time) and
    ``timestamp_age_s``.
    """
    if 'TOPIC:' not in output or 'never published' in output:
        return None
    fields: dict[str, Any] = {}
    for line in output.splitlines():
        if ':' not in line or line.startswith('TOPIC'):
            continue
        key, _, rest = line.strip().partition(':')
        if not key or ' ' in key:
            continue
        fields[key] = _value(rest)
        if key == 'timestamp':
            m = re.search(r'\(([-\d.]+) seconds ago\)', rest)
            if m:
                fields['timestamp_age_s'] = float(m.group(1))
    return fields or None


# Ground truth ------------------------------------------------------------------------------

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
    from ..core.frames import matrix_from_quaternion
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
        from ..core.frames import matrix_from_quaternion, quaternion_from_matrix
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


# Companion processes and the closed loop ---------------------------------------------------

class CameraLoop:
    """Play the camera (:class:`~helipad_pose.tools.sim_camera.SimCamera`) from SIH's truth.

    Each HIL_STATE_QUATERNION becomes a vehicle pose stamped with its arrival time on
    our clock (= ROS time; SIH leaves the message's own time at 0, and its clock runs at the
    wall-clock rate), paced on that clock. The camera also counts the node's detections.

    Args:
        truth: the ground-truth link.
        pad: where the H lies (NED from the start point).
        rate_hz, **camera_args: passed to ``SimCamera`` (camera, extrinsics, scene, hidden...).
    """

    def __init__(self, truth: TruthLink, pad: Any, rate_hz: float = 10.0,
                 **camera_args: Any) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        from .sim_camera import SimCamera
        self.truth = truth
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx)
        self.node = rclpy.create_node('px4_sim_camera', context=self.ctx)
        self.camera = SimCamera(self.node, pad, rate_hz=rate_hz, **camera_args)
        self.bridge_status: dict[str, str] = {}
        from diagnostic_msgs.msg import DiagnosticArray
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diagnostics, 10)
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        self._stop = threading.Event()
        self._last: TruthSample | None = None
        self._threads = [threading.Thread(target=self._spin, daemon=True),
                         threading.Thread(target=self.camera.run,
                                          args=(self._pose, self._stop), daemon=True)]
        for th in self._threads:
            th.start()

    def _on_diagnostics(self, msg: Any) -> None:
        for st in msg.status:
            if 'mavlink_bridge' in st.name:
                self.bridge_status = {kv.key: kv.value for kv in st.values}
                self.bridge_status['message'] = st.message

    def _pose(self) -> Any:
        from .sim_camera import VehiclePose
        s = self.truth.latest()
        if s is None or s is self._last:
            return None
        self._last = s
        return VehiclePose(s.receipt_s, s.position_ned, s.ned_R_frd, int(s.receipt_s * 1e9))

    def _spin(self) -> None:
        while not self._stop.is_set():
            self.executor.spin_once(timeout_sec=0.05)

    @property
    def frames(self) -> list:
        return list(self.camera.stats.frames)

    def detections(self) -> list[tuple[float, float]]:
        """(stamp s, true height m) of every frame the node found the H in, in order."""
        return [(f.stamp_ns * 1e-9, -f.position_ned[2]) for f in self.frames
                if self.camera.detected(f.stamp_ns)]

    def detection_errors(self) -> list[tuple[float, float]]:
        """Return (true height m, |node's pose - true pad position| m) per detection.

        Body frame: the camera-and-node error alone, before any autopilot state enters.
        """
        from .sim_camera import pad_in_body_frd
        from ..core.frames import FLU_TO_FRD
        by_stamp = {int(s.receipt_s * 1e9): s for s in self.truth.history()}
        poses = dict(self.camera.stats.detections)  # one C-level copy: atomic under the GIL
        out = []
        for stamp, msg in sorted(poses.items()):
            s = by_stamp.get(stamp)
            if s is None:
                continue
            from .sim_camera import VehiclePose
            want = FLU_TO_FRD @ pad_in_body_frd(
                VehiclePose(s.receipt_s, s.position_ned, s.ned_R_frd, stamp), self.camera.pad)
            p = msg.pose.position
            out.append((-s.position_ned[2], float(np.linalg.norm(np.array([p.x, p.y, p.z])
                                                                 - want))))
        return out

    def close(self) -> None:
        import rclpy
        self._stop.set()
        for th in self._threads:
            th.join(timeout=5.0)
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.ctx)


@dataclass
class LandingResult:
    """How a precision landing went (true positions, metres, NED from the start point)."""

    touchdown_ned: np.ndarray
    pad_ned: np.ndarray
    time_to_land_s: float
    images: int
    detections: int
    lost_height_m: float        # true height of the last detection before touchdown
    track: list  # [(wall s, true N, E, D, landing_target_pose x_abs, y_abs, PX4's N, E, D)]
    refusals: list[str]

    @property
    def touchdown_error_m(self) -> float:
        return float(np.linalg.norm(self.touchdown_ned[:2] - self.pad_ned[:2]))


def precision_land(sim: Px4Sitl, truth: TruthLink, loop: CameraLoop,
                   acquire_timeout: float = 30.0, land_timeout: float = 120.0) -> LandingResult:
    """Switch an airborne PX4 to ``auto:precland`` once targets arrive; wait for touchdown.

    Touchdown: PX4's land detector says landed and the vehicle is at rest.
    """
    n0 = len(loop.detections())
    sim.wait_for(lambda: len(loop.detections()) > n0 + 5, acquire_timeout,
                 'detections of the pad before precision landing')
    sim.wait_for(lambda: sim.listen('landing_target_pose'), 10.0, 'landing_target_pose')
    log_at = len(sim.log_text())
    t0 = time.monotonic()
    track: list = []
    sim.command('commander', 'mode', 'auto:precland')
    end = t0 + land_timeout
    while True:
        s = truth.latest()
        lt = sim.listen('landing_target_pose') or {}
        est = truth.estimates[-1][2] if truth.estimates else np.full(3, math.nan)
        track.append((s.receipt_s, *s.position_ned, lt.get('x_abs', math.nan),
                      lt.get('y_abs', math.nan), *est))
        if sim.landed() and np.linalg.norm(s.velocity_ned) < 0.1:
            break
        if time.monotonic() > end:
            raise Px4Error(f'no touchdown within {land_timeout:.0f} s of auto:precland; '
                           f'true position {s.position_ned.round(2)}\n{sim.log_tail()}')
        time.sleep(0.2)
    elapsed = time.monotonic() - t0
    s = truth.latest()
    seen = [d for d in loop.detections() if d[0] >= track[0][0]]
    refusals = [ln for ln in sim.log_text()[log_at:].splitlines()
                if 'WARN' in ln or 'ERROR' in ln]
    return LandingResult(s.position_ned.copy(), loop.camera.pad.position_ned,
                         elapsed, len(loop.frames), len(seen),
                         float(seen[-1][1]) if seen else math.nan, track, refusals)


# One flight, for the command line ----------------------------------------------------------

@dataclass
class FlightOptions:
    """A PX4 precision-landing flight on the rendered camera (``helipad-pose sim-px4``)."""

    pad_north: float = 4.5        # pad centre from the take-off point, metres
    pad_east: float = 4.0
    pad_yaw_deg: float = 30.0     # heading of the H's legs, degrees clockwise from north
    altitude: float = 12.0        # take-off height, metres
    profile: str = 'px4_local_ned'
    width: int = 480
    height: int = 360
    hfov_deg: float = 120.0
    rate_hz: float = 10.0
    texture: str = 'flat'
    final_approach_alt: float = 1.2   # PLD_FAPPR_ALT
    max_age_s: float = 0.6            # the bridge's; allows for the renderer's latency
    instance: int | None = None
    px4_params: dict = field(default_factory=dict)  # more PX4 parameters, name -> value


def fly(options: FlightOptions, out: Path, px4: str | os.PathLike | None = None) -> dict:
    """Take off and precision-land PX4 on the rendered camera, node and bridge.

    Starts PX4, the bridge and the node; writes ``summary.json``, ``track.csv``,
    ``top_view.png`` and ``altitude.png`` into ``out``.

    Raises:
        Px4Error: PX4 missing, refusing, or a phase not reached in time.
    """
    import json

    from .plots import plot
    from .render import Scene
    from .sim_camera import down_extrinsics, IMAGE_TOPIC, INFO_TOPIC, Pad, wide_camera
    from ..core.marker import HMarker

    px4_dir = find_px4(px4)
    if px4_dir is None:
        raise Px4Error(missing_reason(px4))
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    params = {**flight_params(options.altitude),
              'PLD_FAPPR_ALT': options.final_approach_alt, **options.px4_params}
    if options.profile == 'px4_angles':
        params.update(LTEST_PARAMS)
    elif options.profile != 'px4_local_ned':
        raise Px4Error(f'profile {options.profile!r} is not a PX4 profile '
                       '(px4_local_ned or px4_angles)')
    sim = Px4Sitl(px4_dir, out / 'px4', instance=options.instance, params=params)
    procs = Processes()
    truth = loop = None
    try:
        sim.start()
        truth = TruthLink(sim.ports['sih_remote'])
        truth.wait()
        truth.request_estimate(20.0)
        if options.profile == 'px4_angles':
            sim.command('landing_target_estimator', 'start')
        extrinsics = down_extrinsics()
        procs.start('bridge', bridge_command(sim.bridge_connection, options.profile,
                                             {'max_age_s': options.max_age_s}),
                    out / 'bridge.log')
        procs.start('node', node_command(extrinsics, IMAGE_TOPIC, INFO_TOPIC, HMarker()),
                    out / 'node.log')
        pad = Pad(options.pad_north, options.pad_east, 0.0, math.radians(options.pad_yaw_deg))
        loop = CameraLoop(truth, pad, options.rate_hz, extrinsics=extrinsics,
                          camera=wide_camera(options.width, options.height, options.hfov_deg),
                          scene=Scene(texture=options.texture))
        t_takeoff = time.time()
        sim.arm_and_take_off(options.altitude, timeout=120.0)
        result = precision_land(sim, truth, loop, acquire_timeout=60.0, land_timeout=180.0)
        bridge_status = dict(loop.bridge_status)
        detections = loop.detections()
        frames = loop.frames
    finally:
        if loop is not None:
            loop.close()
        procs.stop()
        if truth is not None:
            truth.close()
        sim.stop()

    track = np.array(result.track, dtype=float)
    np.savetxt(out / 'track.csv', track, delimiter=',', fmt='%.4f',
               header='wall_s,true_n,true_e,true_d,target_x_abs,target_y_abs,px4_n,px4_e,px4_d')
    summary = {
        'profile': options.profile, 'pad_ned': result.pad_ned.round(3).tolist(),
        'start_offset_m': round(math.hypot(options.pad_north, options.pad_east), 2),
        'touchdown_ned': result.touchdown_ned.round(3).tolist(),
        'touchdown_error_m': round(result.touchdown_error_m, 3),
        'time_to_land_s': round(result.time_to_land_s, 1),
        'images': len(frames), 'images_skipped': loop.camera.stats.skipped,
        'detections': len(detections), 'h_last_seen_at_m': round(result.lost_height_m, 2),
        'bridge': bridge_status, 'px4_warnings': result.refusals,
        'px4_log': str(sim.log_path),
    }
    (out / 'summary.json').write_text(json.dumps(summary, indent=2) + '\n')
    t0 = track[0, 0]
    plot(out / 'top_view.png', [
        ('true track', track[:, 2], track[:, 1], '-', 0),
        ('pad', [result.pad_ned[1]], [result.pad_ned[0]], 'o', 2),
        ('touchdown', [result.touchdown_ned[1]], [result.touchdown_ned[0]], 'o', 3)],
        f'PX4 precision landing, {options.profile}: touchdown {result.touchdown_error_m:.2f} m '
        'from the pad', 'east (m)', 'north (m)', equal_aspect=True)
    heights = np.array([(f.stamp_ns * 1e-9 - t_takeoff, -f.position_ned[2]) for f in frames])
    seen = np.array([(t - t_takeoff, h) for t, h in detections]).reshape(-1, 2)
    plot(out / 'altitude.png', [
        ('true height', heights[:, 0], heights[:, 1], '-', 0),
        ('H detected', seen[:, 0], seen[:, 1], 'o', 2),
        ('precland', [t0 - t_takeoff], [-track[0, 3]], 'o', 3)],
        f'height and detections (H last seen at {result.lost_height_m:.1f} m)',
        'time since take-off (s)', 'true height (m)')
    return summary


# Command line ------------------------------------------------------------------------------

def _px4_param(text: str) -> tuple[str, float]:
    import argparse
    name, sep, value = text.partition('=')
    try:
        if not sep or not name.strip():
            raise ValueError
        return name.strip(), float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f'{text!r} is not NAME=NUMBER') from None


def add_arguments(p: Any) -> None:
    """Add the options of ``helipad-pose sim-px4`` to an argparse parser."""
    d = FlightOptions()
    p.add_argument('--px4', help='PX4 SITL folder (bin/px4, etc/); default $HELIPAD_PX4, then '
                                 '../shared/px4 beside the repository')
    p.add_argument('--out', default='out/sim-px4', help='output folder (default %(default)s)')
    p.add_argument('--pad-offset', type=float, nargs=2, default=(d.pad_north, d.pad_east),
                   metavar=('NORTH', 'EAST'), help='pad centre from the take-off point, m')
    p.add_argument('--pad-yaw', type=float, default=d.pad_yaw_deg, metavar='DEG',
                   help='heading of the H legs, degrees from north')
    p.add_argument('--altitude', type=float, default=d.altitude, help='take-off height, m')
    p.add_argument('--profile', choices=('px4_local_ned', 'px4_angles'), default=d.profile)
    p.add_argument('--rate', type=float, default=d.rate_hz, help='camera frames per second')
    p.add_argument('--final-approach-alt', type=float, default=d.final_approach_alt,
                   help='PLD_FAPPR_ALT, m: about where the H stops fitting the frame')
    p.add_argument('--instance', type=int, help='PX4 instance (ports shift by it); default: '
                                                'the lowest with free ports')
    p.add_argument('--param', action='append', default=[], type=_px4_param,
                   metavar='NAME=VALUE', help='a PX4 parameter for the flight (repeatable)')


def cmd_sim_px4(args: Any) -> int:
    """Fly once (``helipad-pose sim-px4``) and print the summary; report and plots in --out."""
    import sys
    options = FlightOptions(pad_north=args.pad_offset[0], pad_east=args.pad_offset[1],
                            pad_yaw_deg=args.pad_yaw, altitude=args.altitude,
                            profile=args.profile, rate_hz=args.rate,
                            final_approach_alt=args.final_approach_alt, instance=args.instance,
                            px4_params=dict(args.param))
    try:
        summary = fly(options, Path(args.out), args.px4)
    except HelipadError as err:
        print(f'helipad-pose: error: {err}', file=sys.stderr)
        return 2
    for key in ('profile', 'start_offset_m', 'touchdown_error_m', 'time_to_land_s', 'images',
                'detections', 'h_last_seen_at_m'):
        print(f'{key}: {summary[key]}')
    print(f'report and plots: {args.out}/ (summary.json, track.csv, top_view.png, altitude.png)')
    return 0
