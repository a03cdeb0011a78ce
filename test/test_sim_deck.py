# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""A pad that moves, without a simulator: its motions, the options, the score in its frame."""

import math

from helipad_pose.tools.cli import build_parser
from helipad_pose.tools.sim.autopilot import SimError
from helipad_pose.tools.sim.deck import (Circle, DeckMotion, describe, moves, Oscillation,
                                         pad_motion, pad_velocity, Straight)
from helipad_pose.tools.sim.flight import stalled
from helipad_pose.tools.sim.fly_ardupilot import options_from_args, SimOptions
from helipad_pose.tools.sim.report import (add_touchdown, FlightResult, format_result,
                                           TrackPoint)
from helipad_pose.tools.sim.world import NED_R_MARKER_NORTH, on_pad, Pad, World
import numpy as np
import pytest


START = Pad(6.0, 0.0, 0.0, math.radians(30.0))


def test_a_straight_drive_rests_until_it_starts():
    drive = Straight(START, (1.5, -0.5))
    np.testing.assert_allclose(drive.at(-3.0).position_ned, START.position_ned)
    np.testing.assert_allclose(drive.at(4.0).position_ned, [12.0, -2.0, 0.0])
    np.testing.assert_allclose(drive.at(4.0).rotation_ned_marker, START.rotation_ned_marker)
    world = World(drive, epoch_s=100.0)
    np.testing.assert_allclose(pad_velocity(world, 104.0), [1.5, -0.5, 0.0], atol=1e-9)
    assert moves(drive) and not moves(START)


def test_a_circle_keeps_its_radius_and_turns_the_pad_with_its_course():
    circle = Circle(START, radius=30.0, speed=2.0)
    quarter = math.pi / 2 * 30.0 / 2.0                 # seconds to a quarter turn
    centre = START.position_ned + np.array([0.0, 30.0, 0.0])   # turning right from north
    for t in np.linspace(0.0, 4 * quarter, 9):
        assert np.linalg.norm(circle.at(t).position_ned - centre) == pytest.approx(30.0)
    np.testing.assert_allclose(circle.at(quarter).position_ned, START.position_ned + [30, 30, 0],
                               atol=1e-9)
    # A quarter turn right: the H's legs point 90 deg further clockwise from above.
    legs = circle.at(quarter).rotation_ned_marker[:, 1]
    assert math.degrees(math.atan2(legs[1], legs[0])) == pytest.approx(120.0)
    world = World(circle, epoch_s=0.0)
    assert np.linalg.norm(pad_velocity(world, 10.0)) == pytest.approx(2.0, rel=1e-6)
    left = Circle(START, radius=-30.0, speed=2.0)
    assert left.at(quarter).position_ned[1] == pytest.approx(-30.0)
    with pytest.raises(ValueError, match='radius'):
        Circle(START, 0.0, 2.0)


def test_deck_motion_heaves_rolls_and_pitches_the_pad():
    deck = DeckMotion(Pad(), heave=Oscillation(0.5, 8.0), roll=Oscillation(5.0, 10.0),
                      pitch=Oscillation(3.0, 7.0))
    assert deck.at(2.0).position_ned[2] == pytest.approx(-0.5)           # up at a quarter period
    R = deck.at(2.5).rotation_ned_marker                                  # roll 5 deg (quarter)
    tilt = math.degrees(math.acos(np.clip(-R[2, 2], -1, 1)))             # marker z from up
    pitch = 3.0 * math.sin(2 * math.pi * 2.5 / 7.0)
    assert tilt == pytest.approx(math.degrees(math.acos(
        math.cos(math.radians(5.0)) * math.cos(math.radians(pitch)))), abs=1e-6)
    # Roll is about the legs (the marker's y), which stay level at a pure roll.
    rolled = DeckMotion(Pad(), roll=Oscillation(5.0, 10.0)).at(2.5).rotation_ned_marker
    assert rolled[2, 1] == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_allclose(deck.at(-1.0).rotation_ned_marker, NED_R_MARKER_NORTH)
    with pytest.raises(ValueError, match='period'):
        Oscillation(1.0, 0.0)


def test_the_options_build_the_pads_motion():
    assert pad_motion(START) is START
    assert isinstance(pad_motion(START, velocity_ne=(3.0, 0.0)), Straight)
    m = pad_motion(START, circle=(30.0, 2.0), heave=(0.5, 8.0), roll=(5.0, 10.0))
    assert isinstance(m, DeckMotion) and isinstance(m.base, Circle)
    assert m.pitch.amplitude == 0.0
    assert describe(m) == ('on a 30 m circle at 2 m/s (turning right, from course 0 deg), '
                           'heave 0.5 m / 8 s, roll 5 deg / 10 s')
    with pytest.raises(ValueError, match='not both'):
        pad_motion(START, velocity_ne=(1.0, 0.0), circle=(30.0, 2.0))


def test_command_line_moving_pad_options():
    args = build_parser().parse_args([
        'sim', '--pad-velocity', '5', '0', '--follow', '10', '--deck-heave', '0.5', '8',
        '--deck-roll', '5', '10', '--deck-pitch', '3', '7'])
    o = options_from_args(args)
    assert o.pad_velocity == (5.0, 0.0) and o.follow_s == 10.0
    assert (o.deck_heave, o.deck_roll, o.deck_pitch) == ((0.5, 8.0), (5.0, 10.0), (3.0, 7.0))
    # A moving pad needs ArduPilot's moving-target option, which --param can still undo.
    assert o.autopilot_params == {'PLND_OPTIONS': 5}
    o = options_from_args(build_parser().parse_args(
        ['sim', '--pad-path', 'circle', '30', '2', '--param', 'PLND_OPTIONS=0']))
    assert o.pad_circle == (30.0, 2.0) and o.autopilot_params == {'PLND_OPTIONS': 0.0}
    assert SimOptions().autopilot_params == {}
    for bad in (['--pad-path', 'square', '30', '2'], ['--pad-path', 'circle', 'x', '2']):
        with pytest.raises(SimError, match='pad-path'):
            options_from_args(build_parser().parse_args(['sim', *bad]))
    with pytest.raises(SimError, match='pad motion'):
        SimOptions(pad_velocity=(1.0, 0.0), pad_circle=(30.0, 2.0)).check()
    with pytest.raises(SimError, match='follow'):
        SimOptions(follow_s=-1.0).check()


def test_on_pad_is_along_the_pads_own_axes():
    pad = Pad(10.0, 5.0, 0.0, math.radians(90.0))    # legs (y) east, cross arm (x) south
    x, y = on_pad(pad, np.array([10.0, 6.0, -3.0]))   # 1 m east of the centre, 3 m up
    assert (x, y) == (pytest.approx(0.0, abs=1e-12), pytest.approx(1.0))
    x, y = on_pad(pad, np.array([9.0, 5.0, 0.0]))     # 1 m south
    assert (x, y) == (pytest.approx(1.0), pytest.approx(0.0, abs=1e-12))


def _hover(height, seconds, rate=10.0):
    return [TrackPoint(k / rate, 0.1 * k / rate, 0.0, height) for k in range(int(seconds * rate))]


def test_a_descent_that_stops_above_the_ground_has_stalled():
    assert stalled(_hover(20.0, 30.0), 0.0) == ''            # not long enough to say
    assert stalled(_hover(20.0, 61.0), 0.0).startswith('stalled: no lower than 20.0 m')
    # The hover before LAND does not count: 61 s of track, LAND 10 s in.
    assert stalled(_hover(20.0, 61.0), 10.0) == ''
    falling = [TrackPoint(p.time_s, p.north, p.east, 20.0 - 0.01 * p.time_s)
               for p in _hover(0.0, 61.0)]
    assert stalled(falling, 0.0) == ''                        # 0.6 m lower: still descending
    assert stalled(_hover(0.5, 61.0), 0.0) == ''              # on the ground, not stalled


def test_a_stalled_descent_is_reported_as_not_landed():
    world = World(Straight(Pad(), (5.0, 0.0)), epoch_s=0.0)
    track = [TrackPoint(p.time_s, 5.0 * p.time_s - 10.6, 0.0, 20.1) for p in _hover(0, 61.0)]
    r = FlightResult(options={})
    add_touchdown(r, track, world, 0.0, landed=False)
    assert r.touchdown['landed'] is False and r.touchdown['height_m'] == pytest.approx(20.1)
    assert r.touchdown['error_m'] == pytest.approx(10.6)
    assert 'NOT LANDED (the descent stalled at 20.1 m)' in format_result(r)


def test_a_gimbal_holds_the_camera_level_and_follows_the_heading():
    from helipad_pose.core.frames import matrix_from_rpy
    from helipad_pose.tools.sim.camera import down_extrinsics
    from helipad_pose.tools.sim.world import camera_view, gimbal_extrinsics, VehiclePose
    level = VehiclePose(0.0, np.array([0.0, 0.0, -10.0]), np.eye(3), 0)
    np.testing.assert_allclose(gimbal_extrinsics(level, np.zeros(3)).rotation,
                               down_extrinsics().rotation, atol=1e-12)
    pad = Pad(3.0, -2.0, 0.0, 0.4)
    for roll, pitch in ((0.0, -0.45), (0.3, 0.2)):
        tilted = VehiclePose(0.0, level.position_ned, matrix_from_rpy(roll, pitch, 0.7), 0)
        R, t = camera_view(tilted, pad, gimbal_extrinsics(tilted, np.zeros(3)))
        # Straight down whatever the tilt: the pad 10 m along the optical axis, its z up at
        # the camera; the image top along the heading (the view of a level vehicle at 0.7).
        flat = VehiclePose(0.0, level.position_ned, matrix_from_rpy(0.0, 0.0, 0.7), 0)
        R0, t0 = camera_view(flat, pad, down_extrinsics())
        np.testing.assert_allclose(t, t0, atol=1e-9)
        np.testing.assert_allclose(R, R0, atol=1e-9)
