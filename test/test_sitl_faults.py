# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""Faults in the closed loop with ArduCopter SITL: ``helipad-pose sim --fault NAME``.

Three fly in the CI suite (marked ``sitl``: a killed bridge, a lossy late link, a camera that
drops and freezes); the rest are the fault campaign, ``pytest -m faults``. Each flight's
record is ``FlightResult.fault`` (see ``helipad_pose.tools.sim.faults``); the pad starts
6.7 m off the vertical at 20 m, the camera at 10 Hz, and every flight runs on a ROS domain of
its own.
"""

import math

from helipad_pose.tools.sim.faults import FaultOptions
from helipad_pose.tools.sim.fly_ardupilot import run_flight, SimOptions
import pytest
from test_sitl import executables, sitl  # noqa: F401 - fixtures


pytestmark = [pytest.mark.slow, pytest.mark.ros]

RATE_HZ = 10.0
#: The bridge's max_age_s (s), and what the link between bridge and autopilot adds (ms).
MAX_AGE_MS, LINK_MS = 300.0, 25.0


def _options(fault, **settings):
    return SimOptions(profile='ardupilot_body_frd', pad_offset=(6.0, 3.0), pad_yaw_deg=30.0,
                      rate_hz=RATE_HZ, fault=FaultOptions(fault, **settings))


_FLIGHTS = {
    'kill-bridge': _options('kill-bridge'),
    'lossy-link': _options('lossy-link'),
    'camera-freeze': _options('camera-freeze'),
    'kill-node': _options('kill-node'),
    'clock-behind': _options('clock-offset', clock_offset_s=-0.5),
    'clock-corrected': _options('clock-offset', clock_offset_s=-0.5, stamp_offset_s=0.5),
    'clock-ahead': _options('clock-offset', clock_offset_s=0.2),
    'second-pad': _options('second-pad'),
    'calibration-switch': _options('calibration-switch'),
    'starved-cpu': _options('starved-cpu'),
    'autopilot-reboot': _options('autopilot-reboot'),
}


@pytest.fixture(scope='module')
def flights(sitl, executables, tmp_path_factory, private_ros_domain):  # noqa: F811
    """Each flight flown once, on first use, and shared by the tests that read it."""
    done = {}

    def get(name):
        if name not in done:
            done[name] = run_flight(_FLIGHTS[name], tmp_path_factory.mktemp(name), sitl)
        return done[name]
    return get


def _landed_on_the_pad(r, limit=0.3):
    assert r.land_start['horizontal_offset_m'] >= 6.0
    assert r.touchdown['error_m'] <= limit, r.touchdown


def _never_stale(r):
    """No LANDING_TARGET reached the autopilot later than max_age_s after its picture.

    The bridge judges the age on the flight clock when it sends; the link's own time after
    that (the relay's process, starved beside busy loops) runs on the flight clock too, as
    many times faster as the simulator's speed-up (2.0 held there: 333 ms arrived, 16 ms of
    wall time past the check).
    """
    link_ms = LINK_MS * max(1.0, r.speedup_measured)
    assert r.latency_ms['true_age_max'] <= MAX_AGE_MS + link_ms, (r.latency_ms,
                                                                  r.speedup_measured)


@pytest.mark.sitl
def test_a_killed_bridge_sends_again_soon_after_its_restart(flights):
    r = flights('kill-bridge')
    f = r.fault
    assert f['down_s'] == pytest.approx(1.0, abs=0.1)
    assert f['targets_while_down'] == 0
    # The issue asks for 1 s: 0.52-0.65 s in 4 flights on an idle machine, 0.56-0.73 s in 2
    # beside two busy loops, since the bridge's DDS profile is UDP only (0.54-1.94 s before:
    # over shared memory its first pose came 0.5-1.5 s after the link opened, often as a
    # burst of stale ones). The margin is for a CI machine loaded harder still.
    assert 0.0 < f['first_target_after_restart_s'] < 1.5, f
    _landed_on_the_pad(r)
    _never_stale(r)


@pytest.mark.sitl
def test_a_lossy_late_link_still_lands_and_is_named_lossy(flights):
    r = flights('lossy-link')
    f = r.fault
    sent, lost = f['targets_sent_by_the_bridge'], f['targets_lost_on_the_link']
    assert 0.1 <= lost / sent <= 0.3, f                  # 20 % dropped
    assert f['targets_reaching_the_autopilot'] == sent - lost
    # Held 50-150 ms: the camera-to-autopilot delay grows by about 100 ms.
    assert r.latency_ms['median'] > 100.0
    # What the bridge said: loss, never the ERROR that blamed PX4's address lock.
    assert not any('PX4' in m or m.startswith('ERROR') for m in f['bridge_warnings']), f
    _landed_on_the_pad(r)


@pytest.mark.sitl
def test_a_camera_that_drops_and_freezes_sends_no_repeat_as_a_measurement(flights):
    r = flights('camera-freeze')
    f = r.fault
    # Two freezes of 1 s at 10 Hz: at the LAND switch (pitching toward the pad) and at 8 m.
    assert f['repeated_frames_published'] >= 15
    assert f['poses_from_repeated_frames'] == 0 and f['targets_from_repeated_frames'] == 0
    assert f['node_repeats_counted'] >= f['repeated_frames_published']
    assert any('repeated frames' in m for m in f['node_warnings']), f
    lost = f['frames_lost_by_the_driver']
    assert 0.35 <= lost / (lost + f['frames_published']) <= 0.65, f   # 50 % lost
    assert f['target_error_max_m'] < 0.3
    _landed_on_the_pad(r)
    _never_stale(r)


@pytest.mark.faults
def test_a_killed_node_is_started_again_and_gets_every_frame(flights):
    r = flights('kill-node')
    f = r.fault
    assert f['first_pose_after_restart_s'] is not None and f['first_pose_after_restart_s'] < 5
    # The bridge sent nothing stale from the old node's last poses, and nothing meanwhile.
    assert f['their_max_age_s'] is None or f['their_max_age_s'] <= MAX_AGE_MS / 1e3 + 0.025
    assert f['restarted_node_delivery'] >= 0.95, f
    _landed_on_the_pad(r)


@pytest.mark.faults
def test_a_camera_clock_behind_is_measured_and_nothing_stale_is_sent(flights):
    r = flights('clock-behind')
    f = r.fault
    assert 0.5 <= f['node_least_lag_median_s'] <= 0.6, f
    assert any(m.startswith('ERROR: image stamps 0.5') for m in f['node_warnings']), f
    assert f['targets_sent'] == 0 and int(f['bridge_dropped_stale']) > 100
    assert any('too old' in m for m in f['bridge_warnings']), f


@pytest.mark.faults
def test_the_stamp_offset_parameter_corrects_a_camera_clock(flights):
    r = flights('clock-corrected')
    f = r.fault
    assert f['node_least_lag_median_s'] < 0.15 and not f['node_warnings'], f
    _landed_on_the_pad(r)
    _never_stale(r)


@pytest.mark.faults
def test_a_camera_clock_ahead_sends_nothing(flights):
    r = flights('clock-ahead')
    f = r.fault
    assert any('ahead of the clock' in m for m in f['node_warnings']), f
    assert f['targets_sent'] == 0, f


@pytest.mark.faults
def test_a_second_pad_in_view_is_ignored_and_the_first_is_landed_on(flights):
    r = flights('second-pad')
    f = r.fault
    assert f['node_other_pads_ignored'] >= 1              # it was seen
    assert f['targets_at_the_second_pad'] == 0 and f['switches'] == 0, f
    assert f['touchdown_to_the_second_m'] > 10.0
    _landed_on_the_pad(r)


@pytest.mark.faults
def test_a_calibration_switch_mid_flight_gives_poses_within_a_second(flights):
    r = flights('calibration-switch')
    f = r.fault
    assert f['poses_before'] >= 0.8 * f['frames_before']
    assert f['first_pose_after_switch_s'] is not None and f['first_pose_after_switch_s'] <= 1.0
    _landed_on_the_pad(r)


@pytest.mark.faults
def test_a_starved_cpu_sends_nothing_stale_and_still_lands(flights):
    r = flights('starved-cpu')
    f = r.fault
    assert f['per_s_descent']['targets'] > 1.0
    _never_stale(r)
    _landed_on_the_pad(r, limit=0.5)


@pytest.mark.faults
def test_an_autopilot_reboot_is_found_and_the_landing_goes_on(flights):
    r = flights('autopilot-reboot')
    f = r.fault
    assert f['bridge_autopilot_reboots_seen'] == '1', f
    assert math.isfinite(f['down_s'])
    _landed_on_the_pad(r)
    _never_stale(r)
