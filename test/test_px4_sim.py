# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""PX4 orchestration pieces that need no PX4: listener parsing, projection, ports, lookup."""

from __future__ import annotations

import socket

from helipad_pose.tools.sim import px4_sitl
from helipad_pose.tools.sim.px4_sitl import find_px4, instance_ports, parse_listener
from helipad_pose.tools.sim.px4_truth import _project, _unproject
import numpy as np
import pytest


# What px4-listener prints (PX4 main, 2025), trimmed.
LISTENER_LANDING_TARGET = """
TOPIC: landing_target_pose
 landing_target_pose
    timestamp: 24216000 (0.004000 seconds ago)
    vx_rel: 0.00000
    x_abs: 4.02312
    y_abs: -3.01800
    z_abs: 0.49100
    cov_x_rel: nan
    rel_pos_valid: False
    abs_pos_valid: True
    q: [-1.00000, 0.00000, 0.00000, 0.00000] (Roll: 0.0 deg, Pitch: -0.0 deg, Yaw: -0.0 deg)
"""


def test_parse_listener_numbers_flags_lists_and_age():
    f = parse_listener(LISTENER_LANDING_TARGET)
    assert f['timestamp'] == 24216000.0
    assert f['timestamp_age_s'] == pytest.approx(0.004)
    assert (f['x_abs'], f['y_abs'], f['z_abs']) == (4.02312, -3.018, 0.491)
    assert f['abs_pos_valid'] is True and f['rel_pos_valid'] is False
    assert np.isnan(f['cov_x_rel'])
    assert f['q'] == [-1.0, 0.0, 0.0, 0.0]


def test_parse_listener_never_published_is_none():
    assert parse_listener('never published\n') is None
    assert parse_listener('') is None


@pytest.mark.parametrize('north, east', [(0.0, 0.0), (6.0, -4.0), (-120.0, 350.0)])
def test_projection_round_trip(north, east):
    lat0, lon0 = 47.397743, 8.545594
    lat, lon = _unproject(lat0, lon0, north, east)
    n, e = _project(lat0, lon0, lat, lon)
    assert (n, e) == pytest.approx((north, east), abs=1e-6)
    # One degree of latitude is about 111.2 km on PX4's sphere.
    assert _project(lat0, lon0, lat0 + 1e-3, lon0)[0] == pytest.approx(111.19, abs=0.01)


def test_instance_ports_shift_by_the_instance():
    p0, p3 = instance_ports(0), instance_ports(3)
    assert (p0['onboard_local'], p0['onboard_remote'], p0['sih_remote']) == (14580, 14540, 19410)
    assert all(p3[k] == p0[k] + 3 for k in p0)


def test_free_instance_skips_a_busy_port():
    first = px4_sitl.free_instance()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(('127.0.0.1', instance_ports(first)['sih_remote']))
        assert px4_sitl.free_instance() > first


def test_find_px4_takes_an_explicit_path_or_the_environment(tmp_path, monkeypatch):
    fake = tmp_path / 'px4'
    (fake / 'bin').mkdir(parents=True)
    (fake / 'etc' / 'init.d-posix').mkdir(parents=True)
    (fake / 'bin' / 'px4').write_text('')
    (fake / 'etc' / 'init.d-posix' / 'rcS').write_text('')
    assert find_px4(fake) == fake.resolve()
    monkeypatch.setenv(px4_sitl.ENV_VAR, str(fake))
    assert find_px4() == fake.resolve()
    # An explicit wrong path or variable is not silently replaced by another.
    assert find_px4(tmp_path / 'nowhere') is None
    monkeypatch.setenv(px4_sitl.ENV_VAR, str(tmp_path / 'nowhere'))
    assert find_px4() is None
    assert 'nowhere' in px4_sitl.missing_reason() and 'HELIPAD_PX4' in px4_sitl.missing_reason()
