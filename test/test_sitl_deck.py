# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""ArduCopter SITL lands on a moving pad: a car at 18 km/h, and a ship's rolling deck.

``helipad-pose sim`` with the pad 6 m ahead at the LAND switch, the vehicle having flown along
with it for 10 s (the approach a moving landing takes), PLND_OPTIONS 5 applied by the flight.
Two flights, each checked by the tests below; the others of issue 19 (1.5 and 3 m/s, the
circle, without the moving-target option, the pad driving off under a hovering vehicle, PX4)
are flown by ``scripts/deck_flights.py``, whose last results are in the README. Skipped with
the reason without the SITL binary; ``pytest -m sitl`` runs them with the other flights.
"""

from helipad_pose.tools.processes import executable, ProcessError
from helipad_pose.tools.sim.ardupilot import find_sitl
from helipad_pose.tools.sim.autopilot import SimError
from helipad_pose.tools.sim.fly_ardupilot import run_flight, SimOptions
import pytest


pytestmark = [pytest.mark.sitl, pytest.mark.slow, pytest.mark.ros]

RATE_HZ = 10.0
_AHEAD = {'pad_offset': (6.0, 0.0), 'pad_yaw_deg': 30.0, 'rate_hz': RATE_HZ, 'follow_s': 10.0}
_FLIGHTS = {
    # The car's in a gimbal: to catch a pad 6 m ahead at 5 m/s ArduPilot leans up to 29 deg,
    # which swung a body-fixed camera's view off the pad in 1 of 6 flights (the chase's, not
    # the node's: it landed 135 m behind, "Target Lost" at 17.6 m); the ship's stays fixed.
    'car': SimOptions(pad_velocity=(5.0, 0.0), gimbal=True, **_AHEAD),
    'ship': SimOptions(pad_velocity=(1.5, 0.0), deck_heave=(0.5, 8.0), deck_roll=(5.0, 10.0),
                       deck_pitch=(3.0, 7.0), **_AHEAD),
}


@pytest.fixture(scope='module')
def sitl():
    try:
        return find_sitl()
    except SimError as err:
        pytest.skip(str(err))


@pytest.fixture(scope='module')
def flights(sitl, tmp_path_factory):
    for name in ('helipad_pose_node', 'mavlink_bridge'):
        try:
            executable(name)
        except ProcessError as err:
            pytest.skip(str(err))
    done = {}

    def get(name):
        if name not in done:
            out = tmp_path_factory.mktemp(name)
            done[name] = run_flight(_FLIGHTS[name], out, sitl)
            done[name].out = out
        return done[name]
    return get


@pytest.mark.parametrize('name, limit', [('car', 0.5), ('ship', 0.3)])
def test_it_lands_on_the_moving_pad(flights, name, limit):
    r = flights(name)
    assert 5.5 <= r.land_start['horizontal_offset_m'] <= 6.5
    assert r.touchdown['landed'] and r.touchdown['error_m'] <= limit, r.touchdown
    # The pad drove on: where the vehicle rests is metres from it.
    assert r.touchdown['resting_error_m'] > 1.0
    # ArduPilot was told the pad moves, and followed it from our messages alone.
    assert r.options['extra_params'] == {} and _boot_params(r)['PLND_OPTIONS'] == 5
    assert r.extras['precland']['acquired_messages'] > 100
    assert r.frame_rate_hz >= 0.9 * RATE_HZ and r.frames_skipped <= 0.1 * r.frames
    # The H seen to the last half metre or so (tracked in part), the node within centimetres.
    assert r.last_detection_height < 1.0
    assert all(v < 0.05 for v in r.node_error_m.values()), r.node_error_m
    assert (r.out / 'pad_frame.png').stat().st_size > 0


def test_the_car_is_followed_at_its_speed(flights):
    r = flights('car')
    # 10 s along with it and the descent: the vehicle came down 150 m or more from home.
    assert r.touchdown['north'] > 150.0
    track_on_pad = r.track_on_pad
    low = [(x, y) for _, x, y, h in track_on_pad if h < 2.0]
    assert low and max(abs(x) + abs(y) for x, y in low) < 0.6


def _boot_params(r) -> dict[str, float]:
    """Return the parameters SITL booted with, from the defaults file the flight wrote."""
    rows = (line.split() for line in (r.out / 'sitl' / 'helipad.parm').read_text().splitlines())
    return {name: float(value) for name, value in rows}
