# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""PX4 SITL with SIH (the vehicle model inside PX4) started and driven from Python.

PX4 is an external program, like a user's own install: it is found through an option, the
``HELIPAD_PX4`` environment variable, or ``../shared/px4`` next to the repository, and never
copied. A run lives in a scratch folder (parameters, dataman, ``log/``, our ``px4.log``).

Ports shift with PX4's instance number ``-i N`` (its start-up scripts add N):

- onboard link (the companion): PX4 listens on 14580+N and sends to 14540+N; a companion
  should listen there (``udpin:127.0.0.1:14540+N``) because PX4 locks each link onto the first
  peer it hears. In a flight the relay holds that port and hands the bridge its own;
- GCS link: PX4 listens on 18570+N and sends to 14550 (not shifted);
- SIH display link: PX4 sends HIL_STATE_QUATERNION (ground truth, 25 Hz) and
  HIL_ACTUATOR_CONTROLS from 19450+N to 19410+N (:mod:`.px4_truth` listens there).

The client commands (``px4-param``, ``px4-commander``, ``px4-listener``...) reach the daemon of
the same instance (``--instance N``). The install's ``bin/px4-*`` entries may be plain files
naming ``px4`` rather than symbolic links (an archive that dropped links): a run makes its own
links to ``bin/px4`` in the scratch folder, so both kinds work.
"""

from __future__ import annotations

import os
from pathlib import Path
import re
import signal
import subprocess
import time
from typing import Any, Callable

from ..processes import port_free, start_process, stop_process
from ...core.errors import HelipadError


ENV_VAR = 'HELIPAD_PX4'
AIRFRAME_SIH_QUAD = 10040
#: ``vehicle_status`` values read here (PX4's uORB message definitions).
ARMING_STATE_ARMED, NAV_STATE_AUTO_LOITER = 2, 4
_REPO = Path(__file__).resolve().parents[3]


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

        Arming is retried while the estimator settles (PX4 refuses with a reason in its log),
        and the take-off is asked again if PX4 disarms meanwhile: just after a landing the
        vehicle is still armed, and ``COM_DISARM_LAND`` may disarm it as the take-off starts.
        The take-off is done when PX4 says so (its navigation state turns to loiter) and the
        vehicle holds there, 80 % of ``altitude`` up or more: a second take-off, from where a
        precision landing ended, held at a local height of 11.13 m for 12 m asked, which a
        0.5 m tolerance kept waiting for until its 120 s ran out.

        Raises:
            Px4Error: not at ``altitude`` within ``timeout`` seconds, with PX4's last state.
        """
        self.param_set('MIS_TAKEOFF_ALT', float(altitude))
        end = time.monotonic() + timeout
        last: dict = {}

        def armed() -> bool:
            st = self.listen('vehicle_status')
            return bool(st) and st.get('arming_state') == ARMING_STATE_ARMED

        def up_or_disarmed() -> str:
            lp = self.listen('vehicle_local_position')
            if lp:
                last.update(z=lp['z'], vz=lp['vz'])
            st = self.listen('vehicle_status') or {}
            if st and st.get('arming_state') != ARMING_STATE_ARMED:
                return 'disarmed'
            holding = lp and -lp['z'] > 0.8 * altitude and abs(lp['vz']) < 0.3
            return 'up' if holding and st.get('nav_state') == NAV_STATE_AUTO_LOITER else ''

        while True:
            while not armed():
                if time.monotonic() > end:
                    raise Px4Error(f'PX4 would not arm: {self.refusals()[-5:]}')
                self.command('commander', 'arm', check=False)
                time.sleep(1.0)
            self.command('commander', 'takeoff')
            try:
                if self.wait_for(up_or_disarmed, max(5.0, end - time.monotonic()),
                                 'take-off altitude', poll=0.5) == 'up':
                    return
            except Px4Error as err:
                st = self.listen('vehicle_status') or {}
                raise Px4Error(f'{err}\nlast local position {last or "never read"}, nav_state '
                               f'{st.get("nav_state")}, arming_state {st.get("arming_state")}'
                               ) from err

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
