# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""Companion processes of the simulated flights (``sim`` with ArduCopter, ``sim-px4`` with PX4).

One place for what both need: finding an installed executable, checking that a port is free,
starting a process in its own session with its output in a file, stopping it with one bounded
escalation (SIGINT, then SIGTERM, then SIGKILL), and the ``helipad_pose_node`` and
``mavlink_bridge`` command lines as ``ros2 run`` would start them.
"""

from __future__ import annotations

import os
from pathlib import Path
import random
import shutil
import signal
import socket
import subprocess
import sys
from typing import Any, Mapping, Sequence

from ..core.errors import HelipadError

#: The stop escalation: each signal, then how long (s) to wait for the exit before the next.
#: SIGINT lets a ROS node (rclpy) and SITL shut down cleanly; SIGTERM and SIGKILL follow.
ESCALATION = ((signal.SIGINT, 5.0), (signal.SIGTERM, 3.0), (signal.SIGKILL, 3.0))


class ProcessError(HelipadError):
    """A companion executable is missing, exited early, or did not stop."""


def executable(name: str) -> str:
    """Return the path of an installed console script: beside this Python first, then PATH.

    Beside the running interpreter first, so a venv's own install wins over another one on
    PATH (the one whose code this process imported).

    Raises:
        ProcessError: ``name`` is in neither place.
    """
    here = Path(sys.executable).parent / name
    if here.is_file() and os.access(here, os.X_OK):
        return str(here)
    found = shutil.which(name)
    if found is None:
        raise ProcessError(f'{name} is not installed (pip install the package first)')
    return found


def port_free(port: int, kind: int = socket.SOCK_DGRAM) -> bool:
    """Return whether ``port`` on 127.0.0.1 can be bound now (UDP by default, or SOCK_STREAM)."""
    with socket.socket(socket.AF_INET, kind) as s:
        try:
            s.bind(('127.0.0.1', port))
        except OSError:
            return False
    return True


def free_udp_port() -> int:
    """Return a UDP port on 127.0.0.1 that nothing is bound to now, for another process.

    Below the kernel's ephemeral range: a port released there may be handed to any socket
    bound to port 0 before its user binds it (every DDS participant opens several), and a
    flight's bridge once found its port taken for the whole flight. Here only explicit binds
    compete; DDS's multicast ports (7400 + 250 x domain, +1) are left out, its unicast ones it
    moves off by itself.
    """
    try:
        low = int(Path('/proc/sys/net/ipv4/ip_local_port_range').read_text().split()[0])
    except (OSError, ValueError, IndexError):
        low = 32768
    rng = random.Random()
    for _ in range(100):
        port = rng.randrange(max(1024, low - 12000), max(1025, low))
        if not (port >= 7400 and (port - 7400) % 250 < 2) and port_free(port):
            return port
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


def start_process(argv: Sequence[str], log_path: Path, cwd: Path | None = None,
                  env: Mapping[str, str] | None = None) -> subprocess.Popen:
    """Start ``argv`` in its own session with stdout and stderr into ``log_path``.

    Its own session: stopping it signals it (and its children) alone.
    """
    with open(log_path, 'wb') as log:   # the child keeps its own copy of the descriptor
        return subprocess.Popen(list(argv), cwd=cwd, env=None if env is None else dict(env),
                                stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                start_new_session=True)


def stop_process(proc: subprocess.Popen | None, first: int = signal.SIGINT,
                 grace_s: float | None = None) -> bool:
    """Stop a process started by :func:`start_process`: :data:`ESCALATION` from ``first`` on.

    Each signal goes to the process's session; ``grace_s`` replaces the wait after the first
    one (seconds). Returns whether it has exited (True for None or an exited process).
    """
    if proc is None:
        return True
    signals = [sig for sig, _ in ESCALATION]
    if first not in signals:
        raise ValueError(f'first must be one of {signals}, not {first!r}')
    steps = ESCALATION[signals.index(first):]
    for k, (sig, wait_s) in enumerate(steps):
        if proc.poll() is not None:
            return True
        try:
            os.killpg(proc.pid, sig)
        except ProcessLookupError:   # the session is gone: reap the process, if still ours
            break
        try:
            proc.wait(timeout=grace_s if k == 0 and grace_s is not None else wait_s)
            return True
        except subprocess.TimeoutExpired:
            continue
    try:
        proc.wait(timeout=0.5)
    except subprocess.TimeoutExpired:
        return False
    return True


class Processes:
    """Named companion processes of one flight, stopped in reverse order of start.

    A process can be killed on purpose (:meth:`kill`, a fault) and started again the same way
    (:meth:`restart`, its output into a new log beside the first).
    """

    def __init__(self) -> None:
        self.procs: list[tuple[str, subprocess.Popen]] = []
        self._launch: dict[str, tuple[list[str], Path, Path | None, dict | None]] = {}
        self._starts: dict[str, int] = {}

    def start(self, name: str, argv: Sequence[str], log_path: Path, cwd: Path | None = None,
              env: Mapping[str, str] | None = None) -> subprocess.Popen:
        """Start ``argv`` as ``name`` (:func:`start_process`); the process."""
        proc = start_process(argv, log_path, cwd=cwd, env=env)
        self.procs.append((name, proc))
        self._launch.setdefault(name, (list(argv), Path(log_path), cwd,
                                       None if env is None else dict(env)))
        self._starts[name] = self._starts.get(name, 0) + 1
        return proc

    def get(self, name: str) -> subprocess.Popen | None:
        """Return the running process ``name`` (None when there is none)."""
        return next((proc for n, proc in self.procs if n == name), None)

    def kill(self, name: str, sig: int = signal.SIGKILL) -> None:
        """Kill ``name`` with ``sig`` (SIGKILL: no clean-up, as a crash) and wait for its exit.

        Raises:
            ProcessError: there is no such process, or it did not exit within 5 s.
        """
        proc = self.get(name)
        if proc is None:
            raise ProcessError(f'no process {name} to kill')
        try:
            os.killpg(proc.pid, sig)
        except ProcessLookupError:
            pass
        try:
            proc.wait(timeout=5.0)
        except subprocess.TimeoutExpired:
            raise ProcessError(f'{name} did not exit on signal {sig}') from None
        self.procs = [(n, p) for n, p in self.procs if p is not proc]

    def restart(self, name: str) -> subprocess.Popen:
        """Start ``name`` again as it was first started; its output into ``NAME.K.log``."""
        if self.get(name) is not None:
            raise ProcessError(f'{name} is still running')
        argv, log, cwd, env = self._launch[name]
        k = self._starts[name] + 1
        return self.start(name, argv, log.with_name(f'{log.stem}.{k}{log.suffix}'), cwd, env)

    def check(self) -> None:
        """Raise ProcessError when one of them has exited (a flight needs them all)."""
        for name, proc in self.procs:
            if proc.poll() is not None:
                raise ProcessError(f'{name} exited early with status {proc.returncode} '
                                   f'(see {name}.log)')

    def stop(self) -> None:
        """Stop them all, last started first.

        Raises:
            ProcessError: one survived SIGKILL (after all the others were stopped).
        """
        alive = [name for name, proc in reversed(self.procs) if not stop_process(proc)]
        self.procs.clear()
        if alive:
            raise ProcessError(f'still running after SIGKILL: {", ".join(alive)}')


def _ros_args(params: Mapping[str, Any], remaps: Mapping[str, str] | None = None) -> list[str]:
    args = ['--ros-args']
    for src, dst in (remaps or {}).items():
        args += ['-r', f'{src}:={dst}']
    for k, v in params.items():
        args += ['-p', f'{k}:={v}']
    return args


def bridge_command(connection: str, profile: str, extra: Mapping[str, Any] | None = None,
                   use_sim_time: bool = False) -> list[str]:
    """Return ``mavlink_bridge`` (the installed executable) as ``ros2 run`` starts it.

    Args:
        connection: the pymavlink connection string (``udpin:127.0.0.1:PORT``...).
        profile: the bridge's MAVLink profile.
        extra: more parameters, name -> value.
        use_sim_time: follow ``/clock`` (a simulator's time) rather than the wall clock.
    """
    params: dict[str, Any] = {'use_sim_time': 'true'} if use_sim_time else {}
    params.update({'connection': connection, 'profile': profile, **(extra or {})})
    return [executable('mavlink_bridge'), *_ros_args(params)]


def node_command(extrinsics: Any, image_topic: str, info_topic: str, marker: Any = None,
                 use_sim_time: bool = False, orientation_topic: str | None = None,
                 extra: Mapping[str, Any] | None = None) -> list[str]:
    """Return ``helipad_pose_node`` (the installed executable) as ``ros2 run`` starts it.

    Args:
        extrinsics: the camera mounting (``core.frames.Extrinsics``): passed as the optical
            frame's quaternion (x, y, z, w) and translation (m) in body FLU.
        image_topic: where the camera publishes Image.
        info_topic: where the camera publishes CameraInfo.
        marker: the H's dimensions (``core.marker.HMarker``, m); None keeps the node's default.
        use_sim_time: follow ``/clock`` (a simulator's time) rather than the wall clock.
        orientation_topic: a gimballed camera's attitude (``camera.gimbal``); the mounting's
            rotation is then only the node's default until the first report.
        extra: more parameters, name -> value.
    """
    from ..core.frames import quaternion_from_matrix
    q = quaternion_from_matrix(extrinsics.rotation)
    t = extrinsics.translation
    params: dict[str, Any] = {'use_sim_time': 'true'} if use_sim_time else {}
    params.update({'camera.rotation_format': 'quaternion',
                   'camera.quaternion': f'[{", ".join(f"{float(v):.9f}" for v in q)}]',
                   'camera.translation': f'[{", ".join(f"{float(v):.6f}" for v in t)}]'})
    if marker is not None:
        params.update({'marker.height': marker.height, 'marker.width': marker.width,
                       'marker.stroke': marker.stroke, 'marker.crossbar': marker.crossbar})
    remaps = {'image': image_topic, 'camera_info': info_topic}
    if orientation_topic is not None:
        params['camera.gimbal'] = 'true'
        remaps['camera_orientation'] = orientation_topic
    params.update(extra or {})
    return [executable('helipad_pose_node'), *_ros_args(params, remaps)]
