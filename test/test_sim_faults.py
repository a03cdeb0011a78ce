# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""The faults' parts without a simulator: options, frame sources, the late relay, restarts.

The flights themselves are in test_sitl_faults.py.
"""

import math
import sys
import time
from types import SimpleNamespace

from helipad_pose.core.estimator import Estimator
from helipad_pose.tools.cli import build_parser
from helipad_pose.tools.processes import ProcessError, Processes
from helipad_pose.tools.sim.autopilot import SimError
from helipad_pose.tools.sim.camera import FrameRecord, RenderedView
from helipad_pose.tools.sim.camera_faults import (AT_LAND, DropsAndFreezes, OffsetClock,
                                                  ResolutionSwitch, SecondPad)
from helipad_pose.tools.sim.events import FlightHooks
from helipad_pose.tools.sim.faults import FaultOptions, FAULTS
from helipad_pose.tools.sim.fly_ardupilot import options_from_args, SimOptions
from helipad_pose.tools.sim.relay import TO_AUTOPILOT
from helipad_pose.tools.sim.report import add_camera, FlightResult
from helipad_pose.tools.sim.world import Pad, VehiclePose, World
import numpy as np
from pymavlink import mavutil
import pytest
from test_sim import linked_tap


def _pose(t, height=15.0, north=0.0):
    return VehiclePose(t, np.array([north, 0.0, -height]), np.eye(3), int(round(t * 1e9)))


def test_fault_options_from_the_command_line():
    args = build_parser().parse_args(['sim', '--fault', 'camera-freeze', '--freeze-at', 'land',
                                      '12', '--freeze-for', '0.5', '--drop-ratio', '0.3'])
    f = options_from_args(args).fault
    assert (f.name, f.freeze_at, f.freeze_for_s, f.drop_ratio) == \
        ('camera-freeze', ('land', 12.0), 0.5, 0.3)
    args = build_parser().parse_args(['sim', '--fault', 'clock-offset', '--clock-offset',
                                      '-0.2', '--stamp-offset', '0.2'])
    f = options_from_args(args).fault
    assert (f.clock_offset_s, f.stamp_offset_s) == (-0.2, 0.2)
    assert options_from_args(build_parser().parse_args(['sim'])).fault is None
    with pytest.raises(SimError, match='freeze-at'):
        options_from_args(build_parser().parse_args(['sim', '--fault', 'camera-freeze',
                                                     '--freeze-at', 'soon']))


@pytest.mark.parametrize('changes, message', [
    ({'name': 'gremlins'}, 'fault must be one of'), ({'at': 0.1}, 'height'),
    ({'loss': 1.0}, 'loss'), ({'delay_s': (0.2, 0.1)}, 'delay'),
    ({'busy_loops': 0}, 'busy loop'), ({'freeze_at': ('later',)}, 'freeze')])
def test_fault_options_that_cannot_make_a_fault_are_refused(changes, message):
    with pytest.raises(ValueError, match=message):
        FaultOptions(**{'name': 'kill-bridge', **changes}).check()
    with pytest.raises(SimError):
        SimOptions(fault=FaultOptions(**{'name': 'kill-bridge', **changes})).check()


def test_every_fault_installs_into_a_plan():
    for name in FAULTS:
        plan = SimOptions(fault=FaultOptions(name)).plan()
        assert plan.records, name          # it adds its record
    assert SimOptions(fault=FaultOptions('clock-offset', stamp_offset_s=0.5)).plan() \
        .node_params == {'stamp_offset_s': 0.5}
    with pytest.raises(SimError, match='baseline'):
        SimOptions(profile=None, fault=FaultOptions('kill-node')).check()


def test_a_driver_that_drops_and_freezes():
    view = RenderedView(World(Pad()))
    src = DropsAndFreezes(view, drop_ratio=0.5, freezes=((AT_LAND, 0.3), (8.0, 0.2)), seed=1)
    before = [src(_pose(0.1 * k, 20.0)) for k in range(3)]     # not armed: nothing lost
    assert all(f is not None and f.taken_ns is None for f in before)
    src.arm(0.25)
    out = [(t, src(_pose(t, 20.0 - (t - 0.3) * 2.0))) for t in np.arange(0.3, 7.0, 0.1)]
    assert list(src.windows) == [pytest.approx((0.3, 0.6)), pytest.approx((6.3, 6.5))]
    frozen = [(t, f) for t, f in out if any(a <= t < b for a, b in src.windows)]
    assert all(f is not None and f.taken_ns is not None for _, f in frozen)
    first = frozen[0][1]
    assert first.taken_ns == _pose(0.2).stamp_ns        # the last picture before the freeze
    assert all(f.image is first.image for _, f in frozen[:3])     # the very same bytes
    rest = [f for t, f in out if not any(a <= t < b for a, b in src.windows)]
    lost = sum(f is None for f in rest)
    assert 0.3 < lost / len(rest) < 0.7


def test_a_driver_on_a_clock_of_its_own():
    src = OffsetClock(RenderedView(World(Pad())), -0.5)
    assert src(_pose(1.0)).stamp_offset_ns == -500_000_000


def test_a_second_pad_and_a_resolution_switch_in_the_picture():
    view = RenderedView(World(Pad()))
    two = SecondPad(view, Pad(north=6.0))
    pose = _pose(0.0, 15.0, north=3.0)
    found = Estimator(view.camera).search(two(pose).image)
    assert len(found.detections) == 2
    switch = ResolutionSwitch(view, height=10.0)
    switch.arm(0.0)
    high = switch(_pose(0.5, 15.0))
    assert high.image.shape == (720, 1280) and (high.camera.width, switch.camera.width) == \
        (1280, 1280)
    low = switch(_pose(1.0, 9.5))
    assert low.image.shape == (480, 640) and switch.camera.width == 640
    assert switch.switched_at == 1.0


def test_the_relay_holds_datagrams_and_late_ones_arrive_out_of_order():
    clock = {'ns': 0}
    with linked_tap(lambda: clock['ns']) as (tap, autopilot, bridge):
        delays = iter([0.3, 0.1])                       # the first held longer
        tap.delay = lambda direction, data: next(delays) if direction == TO_AUTOPILOT else 0.0
        bridge.mav.landing_target_send(1, 0, 12, 0.1, -0.2, 9.5, 0.1, 0.2)
        bridge.mav.landing_target_send(2, 0, 12, 0.1, -0.2, 9.5, 0.1, 0.2)
        time.sleep(0.2)
        assert not tap.targets                          # held: the flight clock has not moved
        clock['ns'] = 400_000_000
        got = [mavutil.mavlink.MAVLink(None).parse_buffer(autopilot.recvfrom(65535)[0])[0]
               for _ in range(2)]
        assert [m.time_usec for m in got] == [2, 1]
        assert [m.time_usec for _, m in tap.targets] == [2, 1]
        tap.passes = lambda direction, data: direction != TO_AUTOPILOT
        tap.delay = lambda direction, data: 0.0
        bridge.mav.landing_target_send(3, 0, 12, 0.1, -0.2, 9.5, 0.1, 0.2)
        end = time.monotonic() + 5.0
        while not tap.dropped_targets and time.monotonic() < end:
            time.sleep(0.01)
        assert [m.time_usec for _, m in tap.dropped_targets] == [3]


def test_a_process_is_killed_and_started_again_with_a_log_of_its_own(tmp_path):
    procs = Processes()
    procs.start('sleeper', [sys.executable, '-c', 'import time; print("up"); time.sleep(60)'],
                tmp_path / 'sleeper.log')
    try:
        procs.kill('sleeper')
        procs.check()                                   # killed on purpose: not a failure
        assert procs.get('sleeper') is None
        with pytest.raises(ProcessError, match='no process'):
            procs.kill('sleeper')
        again = procs.restart('sleeper')
        assert again.poll() is None and procs.get('sleeper') is again
        with pytest.raises(ProcessError, match='still running'):
            procs.restart('sleeper')
    finally:
        procs.stop()
    assert (tmp_path / 'sleeper.2.log').exists()


def test_hooks_at_a_time_and_in_the_hover():
    hooks, calls = FlightHooks(), []
    hooks.on('hover', lambda flight, pose: calls.append(('hover', pose.time_s)))

    def kill(flight, pose):
        calls.append(('kill', pose.time_s))
        hooks.at_time(pose.time_s + 1.0, lambda f, p: calls.append(('restart', p.time_s)))
    hooks.at_height(8.0, kill)
    hooks.fire('hover', None, _pose(0.5, 20.0))
    hooks.fire('land', None, _pose(1.0, 20.0))
    for t in np.arange(2.0, 16.0, 0.5):
        hooks.poll(None, _pose(float(t), 20.0 - t))
    assert calls == [('hover', 0.5), ('kill', 12.0), ('restart', 13.0)]


def test_the_record_ages_targets_from_the_instant_the_picture_was_taken():
    """A repeated picture, or a camera clock off, does not hide how old a target is."""
    world = World(Pad())
    frames, targets = [], []
    for k in range(10):
        t = 100.0 + 0.1 * k
        pose = _pose(t, 10.0)
        taken = int(round((t - 0.5) * 1e9)) if k == 5 else None      # frame 5: a repeat
        frames.append(FrameRecord(pose, False, True, 100.0, 20.0, taken,
                                  pose.stamp_ns - 200_000_000))      # stamps 0.2 s behind
        targets.append((pose.stamp_ns + 50_000_000, SimpleNamespace(
            time_usec=(pose.stamp_ns - 200_000_000) // 1000)))
    r = FlightResult(options={})
    add_camera(r, frames, {}, targets, world, land_t0=100.0)
    assert r.latency_ms['median'] == pytest.approx(250.0)           # what the stamps claim
    assert r.latency_ms['true_age_max'] == pytest.approx(550.0)     # the repeat's picture
    assert math.isclose(r.last_target_height, 10.0)


def test_a_target_on_its_way_at_the_kill_is_not_one_sent_while_down():
    """The record tells the dead bridge's last datagram from a target sent while it was down."""
    fault = FaultOptions('kill-bridge').make()
    fault.install(SimpleNamespace(hooks=FlightHooks(), records=[]))
    fault.killed, fault.restarted = 15.0, 16.0
    frames = [FrameRecord(_pose(t), False, True, 100.0, 20.0) for t in (14.9, 15.5, 16.1)]
    arrivals = [14.95, 15.004, 15.6, 16.2]           # the second: the 14.9 s picture's, late
    pictures = [0, 0, 1, 2]
    targets = [(int(a * 1e9), SimpleNamespace(time_usec=frames[k].output_ns // 1000))
               for a, k in zip(arrivals, pictures)]
    flight = SimpleNamespace(relay=SimpleNamespace(targets=targets),
                             camera=SimpleNamespace(frames=lambda: frames))
    out = fault.summary(flight, FlightResult(options={}), 0.0)
    assert out['targets_on_their_way_at_the_kill'] == 1 and out['targets_while_down'] == 1
    assert out['first_target_after_restart_s'] == pytest.approx(0.2)
