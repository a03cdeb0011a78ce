# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""``helipad-pose sim`` without a simulator: SITL lookup, options, the tap, the report.

The flights themselves are in test_sitl.py.
"""

import socket
import stat
import time

from helipad_pose.tools.cli import build_parser
from helipad_pose.tools.sim import (find_sitl, FlightResult, LandingTargetTap, options_from_args,
                                    SimError, SimOptions, write_report)
import numpy as np
from pymavlink import mavutil
import pytest


def _fake_sitl(folder):
    binary = folder / 'arducopter'
    binary.write_text('#!/bin/sh\n')
    binary.chmod(binary.stat().st_mode | stat.S_IXUSR)
    return binary


def test_find_sitl_takes_the_option_then_the_environment(tmp_path, monkeypatch):
    a, b = tmp_path / 'a', tmp_path / 'b'
    a.mkdir()
    b.mkdir()
    _fake_sitl(a)
    _fake_sitl(b)
    monkeypatch.setenv('HELIPAD_SITL', str(b))
    assert find_sitl(a) == (a / 'arducopter').resolve()
    assert find_sitl(a / 'arducopter') == (a / 'arducopter').resolve()
    assert find_sitl() == (b / 'arducopter').resolve()


def test_a_missing_sitl_is_a_clear_error(tmp_path, monkeypatch):
    monkeypatch.setenv('HELIPAD_SITL', str(tmp_path / 'nowhere'))
    with pytest.raises(SimError, match='HELIPAD_SITL'):
        find_sitl()
    (tmp_path / 'arducopter').write_text('not executable')
    with pytest.raises(SimError, match='not found'):
        find_sitl(tmp_path)


@pytest.mark.parametrize('changes, message', [
    ({'profile': 'px4_angles'}, 'profile'), ({'altitude': 1.0}, 'altitude'),
    ({'rate_hz': 0.0}, 'rate_hz'), ({'speedup': 100.0}, 'speed-up'),
    ({'wind_speed': -1.0}, 'wind'), ({'plnd_lag': 1.0}, 'PLND_LAG')])
def test_options_that_cannot_fly_are_refused(changes, message):
    with pytest.raises(SimError, match=message):
        SimOptions(**changes).check()


def test_command_line_options():
    args = build_parser().parse_args([
        'sim', '--profile', 'baseline', '--pad-offset', '7', '-2', '--pad-yaw', '45',
        '--heading', '120',
        '--wind', '5', '90', '--speedup', '0.5', '--camera-translation', '0.1', '0', '-0.05',
        '--camera-rpy', '0', '80', '0', '--hide-at', '8', '--param', 'LAND_SPEED=40'])
    o = options_from_args(args)
    assert o.profile is None and o.pad_offset == (7.0, -2.0) and o.pad_yaw_deg == 45.0
    assert o.heading_deg == 120.0
    assert (o.wind_speed, o.wind_dir_deg, o.speedup, o.hide_at) == (5.0, 90.0, 0.5, 8.0)
    assert o.extra_params == {'LAND_SPEED': 40.0}
    np.testing.assert_allclose(o.extrinsics.translation, [0.1, 0.0, -0.05])
    assert options_from_args(build_parser().parse_args(['sim'])).speedup is None   # auto
    with pytest.raises(SimError, match='NAME=VALUE'):
        options_from_args(build_parser().parse_args(['sim', '--param', 'LAND_SPEED']))


def test_the_tap_relays_both_ways_and_times_each_landing_target():
    tap = LandingTargetTap()
    tap.clock = lambda: 42
    autopilot = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    autopilot.bind(('127.0.0.1', 0))
    autopilot.settimeout(5.0)
    bridge = mavutil.mavlink_connection(f'udpin:127.0.0.1:{tap.bridge_port}', source_system=1,
                                        source_component=191)
    try:
        # The autopilot speaks first (as SITL's udpclient does); the tap learns its address.
        autopilot.sendto(b'\xfd hello', ('127.0.0.1', tap.sitl_port))
        end = time.monotonic() + 5.0
        while not bridge.clients and time.monotonic() < end:   # udpin: a server
            bridge.recv_msg()
            time.sleep(0.01)
        assert bridge.clients
        bridge.mav.landing_target_send(123456, 0, 12, 0.1, -0.2, 9.5, 0.1, 0.2)
        data, _ = autopilot.recvfrom(65535)
        msg = mavutil.mavlink.MAVLink(None).parse_buffer(data)[0]
        assert msg.get_type() == 'LANDING_TARGET' and msg.time_usec == 123456
        end = time.monotonic() + 5.0
        while not tap.targets and time.monotonic() < end:
            time.sleep(0.01)
        (arrival, m), = tap.targets
        assert arrival == 42 and m.distance == pytest.approx(9.5)
    finally:
        bridge.close()
        autopilot.close()
        tap.close()


def test_report_and_plots_from_a_flight_record(tmp_path):
    r = FlightResult(options=vars(SimOptions()).copy())
    r.land_start = {'north': 0.0, 'east': 0.0, 'height': 20.0, 'horizontal_offset_m': 6.7}
    r.touchdown = {'north': 6.1, 'east': 2.9, 'error_north_m': 0.1, 'error_east_m': -0.1,
                   'error_m': 0.141, 'resting_height_m': 0.09}
    t = np.linspace(0, 30, 61)
    r.track = [[ti, 6 * ti / 30, 3 * ti / 30, 20 - 2 * ti / 3] for ti in t]
    r.phases = [[ti, 20 - 2 * ti / 3, ti < 27, 10 < ti < 13] for ti in t]
    r.statustexts = [[0.5, 19.7, 'PrecLand: Init Complete'], [29, 0.7, 'PrecLand: Target Lost']]
    write_report(r, tmp_path)
    for f in ('report.json', 'summary.txt', 'track.png', 'altitude.png'):
        assert (tmp_path / f).stat().st_size > 0
    assert 'touchdown error 0.141 m' in (tmp_path / 'summary.txt').read_text()
