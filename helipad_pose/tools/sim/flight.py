# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""The flight script every autopilot flies: start, climb, descend onto the pad, report.

The installed ``helipad_pose_node`` and ``mavlink_bridge`` run as separate processes, as
``ros2 run`` starts them; the bridge's link to the autopilot passes the flight's relay
(:mod:`.relay`). This process is the rest of the world: the autopilot's simulator and its links
(the driver, :mod:`.autopilot`), the camera (:mod:`.camera`) rendering the world (:mod:`.world`)
from the vehicle's true pose, ``/clock`` when the flight runs on the simulator's clock, and the
report (:mod:`.report`). A flight without a profile is the baseline: the same flight with no
camera, node, bridge or relay.

Hooks (:class:`~.events.FlightHooks`) run at the flight's events and at heights on the descent
with the running :class:`Flight` in hand; the plan's ``frame_source`` may wrap the rendered
view the camera publishes; its ``records`` add to the record once the descent is over (what a
fault did, :mod:`.faults`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
import os
from pathlib import Path
import sys
import time
from typing import Callable

from .autopilot import Autopilot, SimError, wait_until
from .camera import (FrameSource, IMAGE_TOPIC, INFO_TOPIC, ORIENTATION_TOPIC, RenderedView,
                     SimCamera)
from .events import FlightHooks, Occlusion
from .relay import LandingTargetTap
from .report import (add_camera, add_node, add_touchdown, FlightResult, format_result,
                     land_start, write_report)
from .ros_side import RosSide
from .world import World
from ..processes import bridge_command, node_command, Processes
from ...core.camera import Camera
from ...core.errors import HelipadError
from ...core.frames import Extrinsics
from ...ros.common import use_shipped_dds_profile


@dataclass
class FlightPlan:
    """What every flight is made of, whichever autopilot flies it. Metres, seconds.

    Attributes:
        world: the pad (its motion) and the scene around the H; the node is given its marker.
        camera: the simulated camera's intrinsics and size.
        extrinsics: its mounting in the body frame (the node is given the same).
        rate_hz: camera frames per second of the flight clock.
        altitude: take-off height above the take-off point.
        profile: the bridge's LANDING_TARGET form; None flies the baseline.
        bridge_params: more bridge parameters, name -> value.
        node_params: more node parameters, name -> value.
        occlusion: the H hidden for a while from a height on the descent.
        hooks: actions at the flight's events and at heights on the descent.
        frame_source: wraps the rendered view into what the camera publishes.
        records: ``record(flight, result, land_t0)`` each, once everything stopped (the
            LAND switch at ``land_t0``, flight clock).
        timeout_s: the whole flight, wall seconds.
        follow_s: fly along with a moving pad this long (flight clock) before LAND, the pad
            driving off at its start; 0: the pad drives off at the LAND switch.
        gimbal: the camera hangs in a gimbal that holds it level, looking down; the node is
            given its attitude per frame (``camera.gimbal``).
    """

    world: World
    camera: Camera
    extrinsics: Extrinsics
    rate_hz: float = 15.0
    altitude: float = 20.0
    profile: str | None = None
    bridge_params: dict = field(default_factory=dict)
    node_params: dict = field(default_factory=dict)
    occlusion: Occlusion | None = None
    hooks: FlightHooks = field(default_factory=FlightHooks)
    frame_source: Callable[[RenderedView], FrameSource] = lambda view: view
    records: list = field(default_factory=list)
    timeout_s: float = 600.0
    follow_s: float = 0.0
    gimbal: bool = False


@dataclass
class Flight:
    """A flight while it runs: what the hooks act on."""

    plan: FlightPlan
    driver: Autopilot
    out: Path
    procs: Processes = field(default_factory=Processes)
    relay: LandingTargetTap | None = None
    ros: RosSide | None = None
    camera: SimCamera | None = None


def fly(driver: Autopilot, plan: FlightPlan, out: Path, options: dict,
        progress: Callable[[str], None] = lambda s: None) -> FlightResult:
    """Fly once: take off, descend onto the pad in the precision-landing mode, report.

    Writes the processes' logs, ``report.json``, ``summary.txt`` and the plots into ``out``.

    Args:
        driver: the autopilot (not yet started).
        plan: the common flight.
        out: the flight's folder (created).
        options: the command's options as given, kept in the report.
        progress: told each step in a few words.

    Raises:
        SimError: when the simulator is missing or a step times out.
        ProcessError: when a process is missing, dies, or does not stop.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    flight = Flight(plan, driver, out)
    deadline = time.monotonic() + plan.timeout_s

    def check() -> None:
        flight.procs.check()
        if time.monotonic() > deadline:
            raise SimError(f'flight timed out after {plan.timeout_s:.0f} s')

    result = FlightResult(options=options, autopilot=driver.name, profile=plan.profile,
                          setup=driver.setup())
    try:
        if plan.profile is not None:
            flight.relay = driver.open_relay()
        driver.start(out, flight.procs, flight.relay)
        if plan.profile is not None:
            _start_companions(flight)
        clock = flight.ros.publish_clock if flight.ros is not None and driver.sim_time else None
        driver.connect(clock, check)
        if flight.relay is not None:
            flight.relay.clock = driver.now_ns
        driver.take_off(plan.altitude, check)
        airborne = driver.truth()
        plan.world.epoch_s = None      # a moving pad rests at its start until LAND
        plan.hooks.fire('airborne', flight, airborne)
        if plan.profile is not None:
            flight.camera = _start_camera(flight)
        driver.prepare_descent(flight.camera, check)
        plan.hooks.fire('hover', flight, driver.truth())
        if plan.follow_s > 0:
            # The pad drives off now and the vehicle flies along with it; LAND comes after.
            plan.world.epoch_s = driver.truth().time_s
            progress(f'along with the pad for {plan.follow_s:g} s')
            driver.follow(plan.world, plan.follow_s, check)
        land_t0 = descend(flight, result, check, deadline - time.monotonic(), progress)
    finally:
        _stop(flight)
    driver.finish(result, plan.world, land_t0)
    for record in plan.records:
        record(flight, result, land_t0)
    write_report(result, out)
    return result


def run_command(label: str, out: str, flight: Callable[[Callable[[str], None]], FlightResult],
                extra_files: str) -> int:
    """Fly once for a command line: progress, then the summary; 2 on a flight's error.

    Args:
        label: the command's name, before each progress line.
        out: the flight's folder, as given.
        flight: ``flight(progress) -> FlightResult``.
        extra_files: what else the folder holds, for the last line.
    """
    try:
        result = flight(lambda s: print(f'[{label}] {s}', flush=True))
    except HelipadError as err:
        print(f'helipad-pose: error: {err}', file=sys.stderr)
        return 2
    print(format_result(result), end='')
    print(f'report and plots: {out}/ (summary.txt, report.json, track.png, altitude.png, '
          f'{extra_files})')
    return 0


def _start_companions(flight: Flight) -> None:
    """Start the node and the bridge as ``ros2 run`` does, and this process's ROS side."""
    plan, sim_time = flight.plan, flight.driver.sim_time
    env = dict(os.environ, PYTHONUNBUFFERED='1')
    flight.procs.start('node', node_command(plan.extrinsics, IMAGE_TOPIC, INFO_TOPIC,
                                            plan.world.scene.marker, use_sim_time=sim_time,
                                            orientation_topic=ORIENTATION_TOPIC
                                            if plan.gimbal else None,
                                            extra=plan.node_params),
                       flight.out / 'node.log', env=env)
    flight.procs.start('bridge', bridge_command(flight.relay.bridge_connection, plan.profile,
                                                plan.bridge_params, use_sim_time=sim_time),
                       flight.out / 'bridge.log', env=env)
    # The camera is a publisher of large images: the shipped profile, as the node's (unless
    # one is set; in a process whose first participant is not this one, it is too late).
    use_shipped_dds_profile()
    flight.ros = RosSide('helipad_pose_sim_camera', clock=sim_time)


def _start_camera(flight: Flight) -> SimCamera:
    plan = flight.plan
    view = RenderedView(plan.world, plan.camera, plan.extrinsics, hidden=plan.occlusion,
                        gimbal=plan.gimbal)
    camera = SimCamera(flight.ros.node, plan.frame_source(view), plan.rate_hz)
    camera.node_correction_ns = int(round(float(plan.node_params.get('stamp_offset_s', 0.0))
                                          * 1e9))
    camera.start(flight.driver.truth)
    return camera


def descend(flight: Flight, result: FlightResult, check: Callable[[], None] = lambda: None,
            timeout_s: float = 300.0,
            progress: Callable[[str], None] = lambda s: None) -> float:
    """From the LAND switch to the vehicle at rest, in the hover with the camera running.

    Fills the descent's share of ``result``; returns the LAND instant (flight clock, s).
    ``timeout_s``: the touchdown's deadline from now, at least 60 s (wall seconds).
    """
    driver, plan = flight.driver, flight.plan
    deadline = time.monotonic() + timeout_s
    start = driver.truth()
    land_t0 = start.time_s
    if plan.world.epoch_s is None:
        plan.world.epoch_s = land_t0  # a moving pad starts moving at the LAND switch
    result.land_start = land_start(start, plan.world)
    n_messages = len(driver.messages())
    wall0 = time.monotonic()
    driver.land(check)
    progress(f'LAND from {start.position_ned.round(2).tolist()}, pad '
             f'{result.land_start["horizontal_offset_m"]:.2f} m off the vertical')
    if plan.occlusion is not None:
        plan.occlusion.trigger.arm(land_t0)
    plan.hooks.fire('land', flight, start)

    def descending() -> None:
        driver.while_descending(flight.camera)
        plan.hooks.poll(flight, driver.truth())

    def over() -> str:
        return 'landed' if driver.landed() else stalled(driver.track(), land_t0)
    ended = wait_until(over, 'touchdown', max(60.0, deadline - time.monotonic()), check,
                       every=descending, every_s=0.0, poll_s=driver.poll_s)
    wall1 = time.monotonic()
    end = driver.truth()
    progress(ended)
    plan.hooks.fire('touchdown', flight, end)
    result.speedup_measured = (end.time_s - land_t0) / max(wall1 - wall0, 1e-9)
    add_touchdown(result, driver.track(), plan.world, land_t0, landed=ended == 'landed')
    result.statustexts = [[round(t - land_t0, 3), round(h, 3), s]
                          for t, h, s in driver.messages()[n_messages:]]
    if flight.camera is not None:
        window = plan.occlusion.window if plan.occlusion is not None else None
        targets = list(flight.relay.targets) if flight.relay is not None else []
        add_camera(result, flight.camera.frames(), flight.camera.detections(), targets,
                   plan.world, land_t0, window)
        result.frames_skipped = flight.camera.stats.skipped
    if flight.ros is not None:
        result.bridge = flight.ros.bridge_status()
        if flight.camera is not None:
            add_node(result, flight.ros.reports('node'), flight.camera.frames(), land_t0)
    return land_t0


#: A descent that has not come this much lower (m) in this long (s, flight clock) has stalled.
STALL_M, STALL_S = 0.5, 60.0


def stalled(track: list, land_t0: float) -> str:
    """Say why the descent is over without a touchdown ('' while it goes on).

    ArduCopter pauses its descent while the target it follows is more than
    ``PLND_XY_DIST_MAX`` away (a moving pad it cannot keep up with): it then hovers, chasing.
    Only the descent counts: the samples from ``land_t0`` (flight clock) on.
    """
    if not track or track[-1].time_s - land_t0 < STALL_S:
        return ''
    now = track[-1]
    before = [p for p in track if p.time_s >= now.time_s - STALL_S]
    if max(p.height for p in before) - now.height >= STALL_M or now.height < 1.0:
        return ''
    return f'stalled: no lower than {now.height:.1f} m for {STALL_S:g} s'


def _stop(flight: Flight) -> None:
    """Stop everything that was started, in order, whatever failed (bounded)."""
    if flight.camera is not None:
        flight.camera.stop()
    flight.driver.disconnect()   # before the ROS side: a link's thread may publish /clock
    if flight.ros is not None:
        flight.ros.close()
    try:
        flight.procs.stop()
    finally:
        if flight.relay is not None:
            flight.relay.close()
        flight.driver.close()
