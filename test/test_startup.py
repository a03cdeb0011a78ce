# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""Both installed executables refuse bad start-up parameters with one FATAL line and exit 2.

The package's own refusals and rclpy's (a value outside its descriptor's range, or of the wrong
type) end the same way: no traceback, a status a launch file or systemd can act on.
"""

import os
import subprocess

from helipad_pose.tools.processes import executable, ProcessError
import pytest


pytestmark = pytest.mark.ros


def _executable(name):
    try:
        return executable(name)   # the venv the tests run in first
    except ProcessError as err:
        pytest.fail(str(err))


CASES = [
    ('mavlink_bridge', 'marker.height:=-1.0', 'marker.height'),
    ('mavlink_bridge', 'max_age_s:=-1.0', 'max_age_s'),
    ('mavlink_bridge', 'max_rate_hz:=.nan', 'max_rate_hz'),
    ('mavlink_bridge', 'baud:=fast', 'baud'),
    ('mavlink_bridge', 'profile:=inav', 'profile'),
    ('helipad_pose_node', 'marker.height:=-1.0', 'marker.height'),
    ('helipad_pose_node', 'marker.height:=tall', 'marker.height'),
]


@pytest.mark.parametrize('exe, param, name', CASES)
def test_bad_startup_parameter_is_one_fatal_line_and_exit_2(exe, param, name):
    env = dict(os.environ, PYTHONUNBUFFERED='1')
    # A refusal comes before any spinning: the timeout only bounds a node that wrongly starts.
    proc = subprocess.run([_executable(exe), '--ros-args', '-p', param, '-p',
                           'connection:=udpout:127.0.0.1:9'],
                          capture_output=True, text=True, timeout=60, env=env)
    out = proc.stdout + proc.stderr
    assert proc.returncode == 2, out
    assert 'Traceback' not in out, out
    lines = [ln for ln in out.splitlines() if ln.strip()]
    fatal = [ln for ln in lines if 'FATAL' in ln]
    assert len(fatal) == 1 and len(lines) == 1, out
    assert name in fatal[0] and 'cannot start' in fatal[0], out
