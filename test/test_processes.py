# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""The simulations' companion processes: executables, ports, the stop escalation, commands."""

from __future__ import annotations

import os
from pathlib import Path
import signal
import socket
import sys
import time

from helipad_pose.core.frames import Extrinsics, matrix_from_quaternion
from helipad_pose.core.marker import HMarker
from helipad_pose.tools import processes
from helipad_pose.tools.processes import (bridge_command, node_command, port_free, ProcessError,
                                          Processes, start_process, stop_process)
import numpy as np
import pytest

#: A child that says which signals it got, ignores those in IGNORE, exits 0 on the others.
CHILD = """
import signal, sys, time
ignore = {int(s) for s in sys.argv[1:]}
def on(sig, frame):
    print('got', sig, flush=True)
    if sig not in ignore:
        sys.exit(0)
for sig in (signal.SIGINT, signal.SIGTERM):
    signal.signal(sig, on)
print('ready', flush=True)
while True:
    time.sleep(0.05)
"""


def _tool(folder: Path, name: str) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / name
    path.write_text('#!/bin/sh\n')
    path.chmod(0o755)
    return path


def test_executable_beside_the_running_python_before_path(tmp_path, monkeypatch):
    venv, other = tmp_path / 'venv' / 'bin', tmp_path / 'other'
    mine, theirs = _tool(venv, 'mavlink_bridge'), _tool(other, 'mavlink_bridge')
    monkeypatch.setenv('PATH', str(other))
    monkeypatch.setattr(sys, 'executable', str(venv / 'python'))
    assert processes.executable('mavlink_bridge') == str(mine)
    mine.unlink()
    assert processes.executable('mavlink_bridge') == str(theirs)
    theirs.unlink()
    with pytest.raises(ProcessError, match='mavlink_bridge is not installed'):
        processes.executable('mavlink_bridge')


@pytest.mark.parametrize('kind', [socket.SOCK_DGRAM, socket.SOCK_STREAM])
def test_port_free(kind):
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(('127.0.0.1', 0))
        port = s.getsockname()[1]
        assert not port_free(port, kind)
    assert port_free(port, kind)


def test_free_udp_ports_are_outside_the_ephemeral_range_and_bindable():
    low = int(Path('/proc/sys/net/ipv4/ip_local_port_range').read_text().split()[0])
    ports = {processes.free_udp_port() for _ in range(50)}
    assert len(ports) > 40                      # drawn at random, not one port for everyone
    for port in ports:
        # Not where a socket bound to port 0 could take it, nor a DDS multicast port.
        assert 1024 <= port < low and (port - 7400) % 250 >= 2
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.bind(('127.0.0.1', port))


def _start(tmp_path: Path, *ignore: int, name: str = 'child'):
    log = tmp_path / f'{name}.log'
    proc = start_process([sys.executable, '-c', CHILD, *map(str, ignore)], log)
    end = time.monotonic() + 20.0   # the handlers are in place once it says so
    while 'ready' not in log.read_text():
        assert proc.poll() is None and time.monotonic() < end, log.read_text()
        time.sleep(0.02)
    return proc, log


def _got(log: Path) -> list[int]:
    return [int(ln.split()[1]) for ln in log.read_text().splitlines() if ln.startswith('got')]


def test_stop_sigint_first(tmp_path):
    proc, log = _start(tmp_path)
    assert stop_process(proc)
    assert proc.returncode == 0
    assert _got(log) == [signal.SIGINT]


def test_stop_escalates_to_sigterm_then_sigkill(tmp_path):
    proc, log = _start(tmp_path, signal.SIGINT)
    assert stop_process(proc, grace_s=0.2)
    assert proc.returncode == 0 and _got(log) == [signal.SIGINT, signal.SIGTERM]

    proc, log = _start(tmp_path, signal.SIGINT, signal.SIGTERM)
    t0 = time.monotonic()
    assert stop_process(proc, grace_s=0.2)
    assert proc.returncode == -signal.SIGKILL
    assert _got(log) == [signal.SIGINT, signal.SIGTERM]
    assert time.monotonic() - t0 < 0.2 + processes.ESCALATION[1][1] + 2.0


def test_stop_from_sigterm_skips_sigint(tmp_path):
    proc, log = _start(tmp_path)
    assert stop_process(proc, first=signal.SIGTERM)
    assert proc.returncode == 0 and _got(log) == [signal.SIGTERM]
    assert stop_process(proc) and stop_process(None)   # stopped already, or never started
    with pytest.raises(ValueError):
        stop_process(proc, first=signal.SIGHUP)


def test_processes_check_and_stop_in_reverse(tmp_path):
    procs = Processes()
    first, _ = _start(tmp_path, name='first')
    procs.procs.append(('first', first))
    quick = procs.start('quick', [sys.executable, '-c', 'raise SystemExit(3)'],
                        tmp_path / 'quick.log')
    quick.wait(timeout=20.0)
    with pytest.raises(ProcessError, match='quick exited early with status 3'):
        procs.check()
    procs.stop()
    assert first.returncode == 0 and procs.procs == []


def _params(argv: list[str]) -> tuple[dict, dict]:
    assert argv[1] == '--ros-args'
    params, remaps = {}, {}
    for flag, arg in zip(argv[2::2], argv[3::2]):
        key, _, value = arg.partition(':=')
        {'-p': params, '-r': remaps}[flag][key] = value
    return params, remaps


def test_command_lines(monkeypatch):
    monkeypatch.setattr(processes, 'executable', lambda name: f'/opt/bin/{name}')
    argv = bridge_command('udpin:127.0.0.1:14545', 'px4_angles', {'max_age_s': 0.25},
                          use_sim_time=True)
    assert argv[0] == '/opt/bin/mavlink_bridge'
    assert _params(argv) == ({'use_sim_time': 'true', 'connection': 'udpin:127.0.0.1:14545',
                              'profile': 'px4_angles', 'max_age_s': '0.25'}, {})

    ext = Extrinsics.from_rpy((0.1, -0.05, -0.2), 0.1, -0.3, 1.2)
    argv = node_command(ext, 'cam/image', 'cam/info', HMarker())
    assert argv[0] == '/opt/bin/helipad_pose_node'
    params, remaps = _params(argv)
    assert remaps == {'image': 'cam/image', 'camera_info': 'cam/info'}
    assert 'use_sim_time' not in params and params['camera.rotation_format'] == 'quaternion'
    q = [float(v) for v in params['camera.quaternion'].strip('[]').split(',')]
    np.testing.assert_allclose(matrix_from_quaternion(q), ext.rotation, atol=1e-8)
    t = [float(v) for v in params['camera.translation'].strip('[]').split(',')]
    np.testing.assert_allclose(t, ext.translation, atol=1e-6)
    marker = HMarker()
    assert float(params['marker.height']) == marker.height
    assert float(params['marker.crossbar']) == marker.crossbar
    assert 'marker.height' not in _params(node_command(ext, 'i', 'c'))[0]


def test_child_sessions_are_their_own(tmp_path):
    proc, _ = _start(tmp_path)
    try:
        assert os.getpgid(proc.pid) == proc.pid != os.getpgid(0)
    finally:
        stop_process(proc)
