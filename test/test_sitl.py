# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""Closed loop with a real autopilot: ArduCopter SITL lands from our camera, node and bridge.

``helipad-pose sim``. Skipped without the SITL binary (``HELIPAD_SITL`` or ``../shared/sitl``);
run alone with ``pytest -m sitl``.

Four flights, each checked by several tests: one per ArduPilot LANDING_TARGET form (the first
also hides the H for 3 s mid-descent), one in 5 m/s wind, and the baseline without camera and
bridge. Every flight starts with the pad more than 6 m off the vertical.
"""

from helipad_pose.tools.processes import executable, ProcessError
from helipad_pose.tools.sim.ardupilot import find_sitl
from helipad_pose.tools.sim.autopilot import SimError
from helipad_pose.tools.sim.fly_ardupilot import run_flight, SimOptions
import pytest


pytestmark = [pytest.mark.sitl, pytest.mark.slow, pytest.mark.ros]

#: 10 Hz camera: the low end of a real one, and the automatic speed-up is then the fastest.
RATE_HZ = 10.0


@pytest.fixture(scope='module')
def sitl():
    try:
        return find_sitl()
    except SimError as err:
        pytest.skip(str(err))


@pytest.fixture(scope='module')
def executables():
    for name in ('helipad_pose_node', 'mavlink_bridge'):
        try:
            executable(name)
        except ProcessError as err:
            pytest.skip(str(err))


_FLIGHTS = {
    'body_frd_hidden': SimOptions(profile='ardupilot_body_frd', pad_offset=(6.0, 3.0),
                                  pad_yaw_deg=30.0, rate_hz=RATE_HZ, hide_at=10.0, hide_for=3.0),
    # Nose 120 deg from north: body and world axes differ (a frame mix-up cannot land here).
    'angles': SimOptions(profile='ardupilot_angles', pad_offset=(-4.5, -5.0), pad_yaw_deg=-75.0,
                         heading_deg=120.0, rate_hz=RATE_HZ),
    'wind': SimOptions(profile='ardupilot_body_frd', pad_offset=(-5.0, 4.0), pad_yaw_deg=-60.0,
                       wind_speed=5.0, wind_dir_deg=45.0, rate_hz=RATE_HZ),
    'baseline': SimOptions(profile=None, pad_offset=(6.0, 3.0)),
}


@pytest.fixture(scope='module')
def flights(sitl, executables, tmp_path_factory, private_ros_domain):
    """Each flight flown once, on first use, and shared by the tests that read it."""
    done = {}

    def get(name):
        if name not in done:
            out = tmp_path_factory.mktemp(name)
            done[name] = run_flight(_FLIGHTS[name], out, sitl)
            done[name].out = out
        return done[name]
    return get


def _offset(r):
    return r.land_start['horizontal_offset_m']


@pytest.mark.parametrize('name', ['body_frd_hidden', 'angles'])
def test_each_ardupilot_profile_lands_on_the_pad(flights, name):
    r = flights(name)
    assert _offset(r) >= 6.0
    assert r.land_start['height'] >= 19.0
    assert r.touchdown['error_m'] < 0.3, r.touchdown
    # The loop was closed by our messages: the autopilot acquired the target from them.
    texts = [t for _, _, t in r.statustexts]
    assert 'PrecLand: Init Complete' in texts
    assert r.targets_sent > 100 and r.detections >= r.targets_sent
    assert r.extras['precland']['acquired_messages'] > 100
    # The camera held its rate in simulated time.
    assert r.frame_rate_hz >= 0.9 * RATE_HZ
    assert r.frames_skipped <= 0.1 * r.frames
    for f in ('report.json', 'summary.txt', 'track.png', 'altitude.png'):
        assert (r.out / f).stat().st_size > 0


def test_the_baseline_without_bridge_lands_metres_away(flights):
    r = flights('baseline')
    assert r.targets_sent == 0 and r.frames == 0
    assert r.touchdown['error_m'] > 0.7 * _offset(r) > 4.0
    assert 'PrecLand: Target Found' not in [t for _, _, t in r.statustexts]


def test_in_5_m_s_wind_it_lands_within_half_a_metre(flights):
    r = flights('wind')
    assert r.options['wind_speed'] == 5.0
    assert _offset(r) >= 6.0
    assert r.touchdown['error_m'] < 0.5, r.touchdown


def test_a_hidden_pad_sends_nothing_and_the_landing_recovers(flights):
    r = flights('body_frd_hidden')
    h = r.hidden
    assert h['end_s'] - h['start_s'] == pytest.approx(3.0, abs=0.05)
    assert h['hidden_frames'] >= 0.9 * 3.0 * RATE_HZ
    # Nothing detected, nothing sent from the frames without the H ...
    assert h['detections_in_hidden_frames'] == 0
    assert h['targets_from_hidden_frames'] == 0
    # ... and targets again within half a second of simulated time once it reappears.
    assert h['first_target_after_s'] is not None and h['first_target_after_s'] < 0.5
    # The autopilot lost the target (2 s without a measurement) and found it again.
    events = [(t, s) for t, _, s in r.statustexts if s.startswith('PrecLand')]
    lost = [t for t, s in events if s == 'PrecLand: Target Lost' and h['start_s'] < t < h['end_s']]
    assert lost, events
    assert any(s == 'PrecLand: Init Complete' and t > lost[0] for t, s in events), events
    # It landed on the pad anyway (checked with the profile above).
    assert r.touchdown['error_m'] < 0.3


def test_the_loop_delay_and_the_height_the_target_is_lost_are_measured(flights):
    r = flights('angles')
    lat = r.latency_ms
    assert 0.0 < lat['median'] <= lat['p90'] <= lat['max']
    # The bridge never sends a pose older than its max_age_s (0.3 s, simulated time).
    assert lat['max'] < 300.0 + 25.0
    # The whole H (3 m) stops fitting the 100 x 84 degree view below about 2 m (tracking on
    # partial views goes lower); the autopilot says "Target Lost" 2 s after the last
    # LANDING_TARGET, lower still, unless it touched down first.
    assert 0.0 < r.last_detection_height < 3.0
    # Every LANDING_TARGET comes from a detection, so the last one is from the last detected
    # frame or one before it: the bridge refuses a pose within 50 ms of the one it sent last
    # (max_rate_hz), and on a loaded machine the node's poses can come that close (a flight
    # at load 6: its last detection at 0.52 m, its last target from 0.54 m, one frame before).
    assert r.last_detection_height - 1e-9 <= r.last_target_height \
        <= r.last_detection_height + 0.1
    lost = r.extras['target_lost_height']
    if lost is not None:
        assert lost < r.last_detection_height
