# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""The flights' parts without a simulator: SITL lookup, options, the relay, events, the report.

The flights themselves are in test_sitl.py.
"""

import contextlib
from dataclasses import replace
import math
from pathlib import Path
import socket
import stat
import time
from types import SimpleNamespace

from helipad_pose.tools.cli import build_parser
from helipad_pose.tools.sim import fly_px4
from helipad_pose.tools.sim.ardupilot import find_sitl
from helipad_pose.tools.sim.autopilot import SimError
from helipad_pose.tools.sim.camera import FrameRecord
from helipad_pose.tools.sim.events import FlightHooks, HeightTrigger, Occlusion
from helipad_pose.tools.sim.fly_ardupilot import options_from_args, SimOptions
from helipad_pose.tools.sim.relay import LandingTargetTap, TO_AUTOPILOT
from helipad_pose.tools.sim.report import (add_camera, add_node, add_touchdown, FlightResult,
                                           format_result, TrackPoint, write_report)
from helipad_pose.tools.sim.ros_side import Report
from helipad_pose.tools.sim.world import NED_R_MARKER_NORTH, Pad, PadPose, VehiclePose, World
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


@contextlib.contextmanager
def linked_tap(clock):
    """Yield (tap, autopilot socket, bridge link) once the tap knows both ends; close them.

    The autopilot speaks first (as SITL's udpclient does); the tap learns its address.
    """
    tap = LandingTargetTap()
    tap.clock = clock
    autopilot = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    autopilot.bind(('127.0.0.1', 0))
    autopilot.settimeout(5.0)
    bridge = mavutil.mavlink_connection(f'udpin:127.0.0.1:{tap.bridge_port}', source_system=1,
                                        source_component=191)
    try:
        autopilot.sendto(b'\xfd hello', ('127.0.0.1', tap.sitl_port))
        end = time.monotonic() + 5.0
        while not bridge.clients and time.monotonic() < end:   # udpin: a server
            bridge.recv_msg()
            time.sleep(0.01)
        assert bridge.clients
        yield tap, autopilot, bridge
    finally:
        bridge.close()
        autopilot.close()
        tap.close()


def test_the_tap_relays_both_ways_and_times_each_landing_target():
    with linked_tap(lambda: 42) as (tap, autopilot, bridge):
        bridge.mav.landing_target_send(123456, 0, 12, 0.1, -0.2, 9.5, 0.1, 0.2)
        data, _ = autopilot.recvfrom(65535)
        msg = mavutil.mavlink.MAVLink(None).parse_buffer(data)[0]
        assert msg.get_type() == 'LANDING_TARGET' and msg.time_usec == 123456
        end = time.monotonic() + 5.0
        while not tap.targets and time.monotonic() < end:
            time.sleep(0.01)
        (arrival, m), = tap.targets
        assert arrival == 42 and m.distance == pytest.approx(9.5)
        # A relay that drops what goes to the autopilot: the next target neither arrives nor
        # is timed; the one after it, passed again, is the next to arrive.
        dropped = []

        def drop_to_autopilot(direction, datagram):
            if direction == TO_AUTOPILOT:
                dropped.append(datagram)
                return False
            return True
        tap.passes = drop_to_autopilot
        bridge.mav.landing_target_send(2, 0, 12, 0.1, -0.2, 9.5, 0.1, 0.2)
        end = time.monotonic() + 5.0
        while not dropped and time.monotonic() < end:
            time.sleep(0.01)
        assert len(dropped) == 1
        tap.passes = lambda direction, datagram: True
        bridge.mav.landing_target_send(3, 0, 12, 0.1, -0.2, 9.5, 0.1, 0.2)
        data, _ = autopilot.recvfrom(65535)
        assert mavutil.mavlink.MAVLink(None).parse_buffer(data)[0].time_usec == 3
        end = time.monotonic() + 5.0
        while len(tap.targets) < 2 and time.monotonic() < end:
            time.sleep(0.01)
        assert [m.time_usec for _, m in tap.targets] == [123456, 3]


def _descent(pad_north=6.1, pad_east=2.9, seconds=30.0):
    """Return a straight descent from (0, 0, 20 m) onto the given point, at rest from 25 s.

    20 m at 0.8 m/s reaches the resting height (0.09 m) at 24.9 s; the vehicle moves toward the
    point until its gear touches down and then stays there.
    """
    t = np.linspace(0.0, seconds, 61)
    down = 24.8875
    return [TrackPoint(float(ti), pad_north * min(ti / down, 1.0),
                       pad_east * min(ti / down, 1.0), max(20.0 - 0.8 * ti, 0.09)) for ti in t]


def test_touchdown_error_and_time_to_land_from_the_track():
    r = FlightResult(options={})
    add_touchdown(r, _descent(), World(Pad(6.0, 3.0, 0.0, math.radians(30.0))), land_t0=0.0)
    assert r.touchdown['error_north_m'] == pytest.approx(0.1, abs=2e-3)
    assert r.touchdown['error_east_m'] == pytest.approx(-0.1, abs=2e-3)
    assert r.touchdown['error_m'] == pytest.approx(0.141, abs=2e-3)
    assert r.touchdown['resting_error_m'] == pytest.approx(0.141, abs=1e-3)
    # In the pad's frame: its legs (y) 30 deg east of north, its cross arm (x) to their right.
    yaw = math.radians(30.0)
    x, y = r.touchdown['pad_frame_xy_m']
    assert y == pytest.approx(0.1 * math.cos(yaw) - 0.1 * math.sin(yaw), abs=3e-3)
    assert x == pytest.approx(-0.1 * math.sin(yaw) - 0.1 * math.cos(yaw), abs=3e-3)
    assert r.touchdown['resting_height_m'] == pytest.approx(0.09)
    # 20 m at 0.8 m/s reaches the ground at 25 s: the first sample within 5 cm of rest.
    assert r.time_to_land_s == pytest.approx(25.0)
    assert r.touchdown['time_s'] == pytest.approx(25.0)
    assert r.pad['yaw_deg'] == pytest.approx(30.0) and len(r.pad['outline_ne']) == 13
    assert r.track[0] == [0.0, 0.0, 0.0, 20.0]


class _Drifting:
    """A pad moving north at 0.2 m/s from the world's epoch (the seam a moving deck uses)."""

    def at(self, time_s):
        return PadPose(np.array([0.2 * time_s, 0.0, 0.0]), NED_R_MARKER_NORTH)


def test_a_moving_pad_is_scored_where_it_is_at_touchdown():
    world = World(_Drifting(), epoch_s=10.0)
    r = FlightResult(options={})
    # The vehicle follows the pad down and stops on the ground at touchdown (25 s after the
    # epoch, 35 s on the clock); the pad drives on for 5 s more.
    track = [TrackPoint(p.time_s + 10.0, 0.2 * min(p.time_s, 25.0), p.east, p.height)
             for p in _descent(6.0, 0.0)]
    add_touchdown(r, track, world, land_t0=10.0)
    assert r.pad['north'] == pytest.approx(5.0)
    assert r.touchdown['error_m'] == pytest.approx(0.0, abs=1e-9)
    assert r.touchdown['resting_error_m'] == pytest.approx(1.0, abs=1e-6)
    np.testing.assert_allclose(np.array(r.pad['outline_ne'])[:, 0].mean(), 5.0, atol=0.5)


def _pose(t, height):
    return VehiclePose(t, np.array([0.0, 0.0, -height]), np.eye(3), int(t * 1e9))


def _pose_msg(x, y, z):
    return SimpleNamespace(pose=SimpleNamespace(position=SimpleNamespace(x=x, y=y, z=z)))


def test_the_camera_record_matches_targets_to_frames_by_microsecond():
    """Frames stamped with sub-microsecond parts still pair with time_usec (floored)."""
    world = World(Pad(0.0, 0.0))
    frames, detections, targets = [], {}, []
    for k in range(20):                       # 10 Hz from 1 s before LAND, 19 m down to 0.5
        t = 99.0 + 0.1 * k
        pose = VehiclePose(t, np.array([0.0, 0.0, -(19.0 - k)]), np.eye(3),
                           int(t * 1e9) + 123)   # not a whole microsecond
        hidden = 12 <= k < 15
        frames.append(FrameRecord(pose, hidden, True, 100.0, 20.0))
        if not hidden and k < 18:
            # The node's pose (FLU) 1 cm off the truth, (0, 0, height) FRD straight below.
            detections[pose.stamp_ns] = _pose_msg(0.01, 0.0, -(19.0 - k))
            arrival = pose.stamp_ns + 80_000_000   # 80 ms later at the autopilot
            targets.append((arrival, SimpleNamespace(time_usec=pose.stamp_ns // 1000)))
    r = FlightResult(options={})
    add_camera(r, frames, detections, targets, world, land_t0=100.0,
               hide_window=(frames[12].time_s, frames[15].time_s))
    assert (r.frames, r.detections, r.targets_sent) == (20, 15, 15)
    assert r.frame_rate_hz == pytest.approx(10.0)
    assert r.last_detection_height == r.last_target_height == pytest.approx(2.0)
    assert r.latency_ms['median'] == pytest.approx(80.0, abs=0.01)
    assert r.node_error_m == {'0-3 m': pytest.approx(0.01), '3-8 m': pytest.approx(0.01),
                              '8-30 m': pytest.approx(0.01)}
    assert r.hidden['hidden_frames'] == 3 and r.hidden['targets_from_hidden_frames'] == 0
    assert r.hidden['detections_in_hidden_frames'] == 0
    assert r.hidden['first_target_after_s'] == pytest.approx(0.0, abs=1e-6)
    assert r.hidden['end_s'] - r.hidden['start_s'] == pytest.approx(0.3)


def test_the_record_names_the_longest_blind_spell_and_what_the_node_said_then():
    """The H in view 0.5-1.2 s after LAND with no pose: the node's counters and words then."""
    world = World(Pad(0.0, 0.0))
    frames, detections = [], {}
    stamp0 = 5_000_000_000       # the node's clock: the flight clock + 5 s - 100 s
    for k in range(30):          # 10 Hz from 1 s before LAND
        t = 99.0 + 0.1 * k
        pose = VehiclePose(t, np.array([0.0, 0.0, -10.0]), np.eye(3),
                           stamp0 + int(round((t - 100.0) * 1e9)))
        in_view = not 25 <= k < 28               # the pad out of view for a while
        frames.append(FrameRecord(pose, False, in_view, 100.0, 20.0))
        if not (15 <= k < 23 or 25 <= k < 28):   # blind 0.5..1.2 s (8 frames), then out of view
            detections[pose.stamp_ns] = _pose_msg(0.0, 0.0, -10.0)

    def said(t, received, dropped, rejection):
        values = {'frames received': str(received), 'dropped frames': str(dropped),
                  'frames lost before the node (from stamp gaps)': '0',
                  'rejected frames': '0', 'tracking': 'full search',
                  'last rejection': rejection}
        return Report('node', 0.0, stamp0 + int(t * 1e9), 1, 'no detection', values)
    reports = [said(-3.0, 1, 0, ''), said(0.4, 14, 1, ''), said(1.3, 23, 7, 'no H-shaped outline')]
    r = FlightResult(options={})
    add_camera(r, frames, detections, [], world, land_t0=100.0)
    add_node(r, reports, frames, land_t0=100.0)
    assert [row[0] for row in r.node] == [0.4, 1.3]          # from 2 s before LAND
    assert (r.blind['frames'], r.blind['from_s'], r.blind['to_s']) == (8, 0.5, 1.2)
    assert r.blind['node_counts']['frames received'] == 9
    assert r.blind['node_counts']['dropped frames'] == 6
    assert r.blind['node_said'] == ['no detection; full search: no H-shaped outline']
    assert 'longest spell with the H in view and no pose: 8 frames, 0.50..1.20 s' in \
        format_result(replace(r, profile='ardupilot_body_frd'))


def test_the_automatic_speedup_keeps_the_frame_rate_and_the_camera_delay():
    """The speed-up: 9 frames in 10 rendered in 80 % of a period, the delay within PLND_LAG."""
    from helipad_pose.tools.sim.ardupilot import ArduCopter
    from helipad_pose.tools.sim.camera import CameraStats

    sitl = ArduCopter(Path('arducopter'), plnd_lag=0.1, max_speedup=2.0)
    stats = CameraStats()
    sitl.camera = SimpleNamespace(stats=stats, period_s=0.1)     # 10 Hz of the flight clock
    pose = VehiclePose(0.0, np.zeros(3), np.eye(3), 0)
    stats.frames = [FrameRecord(pose, False, True, 50.0, 40.0) for _ in range(20)]
    assert sitl._auto_speedup() == 2.0                  # 80 ms of 40: 2x, the cap
    stats.frames[-3:] = [FrameRecord(pose, False, True, 50.0, 80.0)] * 3
    assert sitl._auto_speedup() == 1.0                  # the 90th percentile: 80 ms
    stats.frames = stats.frames[:-3]
    stats.pose_wall_ms.extend([80.0] * 4)
    assert sitl._auto_speedup() == 2.0                  # 4 poses: the delay is not known yet
    stats.pose_wall_ms.extend([80.0] * 3)
    # 80 ms from rendering to the node's pose: at 1.25x, 100 ms of the flight clock.
    assert sitl._auto_speedup() == 1.25
    sitl.plnd_lag = 0.0                                 # at least 50 ms
    assert sitl._auto_speedup() == pytest.approx(0.62)


def test_a_height_trigger_fires_once_after_it_is_armed():
    trigger = HeightTrigger(10.0)
    assert not trigger.check(_pose(1.0, 5.0))   # not armed: the climb does not count
    trigger.arm(2.0)
    assert not trigger.check(_pose(2.0, 5.0))   # not later than the arming instant
    assert not trigger.check(_pose(3.0, 12.0))
    assert trigger.check(_pose(4.0, 9.9))
    assert not trigger.check(_pose(5.0, 8.0))
    assert trigger.fired.time_s == 4.0


def test_the_occlusion_hides_for_its_duration_from_its_height():
    hide = Occlusion(10.0, 3.0)
    hide.trigger.arm(0.0)
    seen = [hide(_pose(t, 20.0 - t)) for t in np.arange(0.0, 20.0, 0.5)]
    hidden_times = [t for t, h in zip(np.arange(0.0, 20.0, 0.5), seen) if h]
    assert hide.window == (10.0, 13.0)
    assert hidden_times == [10.0, 10.5, 11.0, 11.5, 12.0, 12.5]


def test_flight_hooks_run_at_heights_and_events():
    hooks, calls = FlightHooks(), []
    hooks.at_height(8.0, lambda flight, pose: calls.append(('8 m', pose.time_s)))
    hooks.on('touchdown', lambda flight, pose: calls.append(('touchdown', pose.time_s)))
    with pytest.raises(ValueError, match='event'):
        hooks.on('takeoff', lambda flight, pose: None)
    hooks.poll(None, _pose(0.5, 5.0))           # before LAND: height actions are not armed
    hooks.fire('land', None, _pose(1.0, 20.0))
    for t in range(2, 20):
        hooks.poll(None, _pose(float(t), 20.0 - t))
    hooks.fire('touchdown', None, _pose(21.0, 0.1))
    assert calls == [('8 m', 12.0), ('touchdown', 21.0)]


def test_report_and_plots_from_a_flight_record(tmp_path):
    r = FlightResult(options=vars(SimOptions()).copy(), autopilot='ArduCopter SITL',
                     profile='ardupilot_body_frd')
    add_touchdown(r, _descent(), World(Pad(6.0, 3.0, 0.0, math.radians(30.0))), land_t0=0.0)
    r.land_start = {'north': 0.0, 'east': 0.0, 'height': 20.0, 'horizontal_offset_m': 6.7}
    t = np.linspace(0, 30, 61)
    r.phases = [[ti, 20 - 2 * ti / 3, ti < 27, 10 < ti < 13] for ti in t]
    r.statustexts = [[0.5, 19.7, 'PrecLand: Init Complete'], [29, 0.7, 'PrecLand: Target Lost']]
    r.node_error_m = {'0-3 m': 0.001, '3-8 m': 0.006}
    write_report(r, tmp_path)
    for f in ('report.json', 'summary.txt', 'track.png', 'altitude.png'):
        assert (tmp_path / f).stat().st_size > 0
    text = (tmp_path / 'summary.txt').read_text()
    assert 'touchdown error 0.141 m' in text and 'time to land 25.0 s' in text
    assert '1 mm (0-3 m), 6 mm (3-8 m)' in text
    assert 'baseline' in format_result(FlightResult(options={}))


def test_px4_command_line_options():
    args = build_parser().parse_args([
        'sim-px4', '--pad-offset', '3', '-2', '--pad-yaw', '45', '--profile', 'px4_angles',
        '--final-approach-alt', '1.5', '--param', 'MPC_LAND_SPEED=0.4'])
    o = fly_px4.options_from_args(args)
    assert (o.pad_north, o.pad_east, o.pad_yaw_deg, o.profile) == (3.0, -2.0, 45.0, 'px4_angles')
    assert o.px4()['PLD_FAPPR_ALT'] == 1.5 and o.px4()['MPC_LAND_SPEED'] == 0.4
    plan = o.plan()
    assert plan.bridge_params == {'max_age_s': 0.6} and plan.world.scene.texture == 'flat'
    assert (plan.camera.width, plan.camera.height) == (480, 360)
    with pytest.raises(SystemExit):
        build_parser().parse_args(['sim-px4', '--param', 'MPC_LAND_SPEED'])
