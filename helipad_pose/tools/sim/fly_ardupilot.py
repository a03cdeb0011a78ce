# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""``helipad-pose sim``: a closed-loop precision landing with ArduCopter SITL.

The common flight (:mod:`.flight`) with the ArduCopter driver (:mod:`.ardupilot`): the pad is
placed ``pad_offset`` metres from the take-off point, so at the start of the descent it is that
far off the vertical; the camera is a 640x480, 100° pinhole mounted as ``camera_*``.
"""

from __future__ import annotations

import argparse
from dataclasses import asdict, dataclass, field
import math
import os
from pathlib import Path
import sys
from typing import Any, Callable

from .ardupilot import ArduCopter, ARDUPILOT_PROFILES, find_sitl
from .autopilot import SimError
from .camera import wide_camera
from .deck import moves, pad_motion
from .events import Occlusion
from .faults import FaultOptions, FAULTS
from .flight import FlightPlan, fly, run_command
from .report import FlightResult
from .world import Pad, PadMotion, World
from ...core.frames import Extrinsics


#: What ArduPilot needs for a pad that moves (applied when it does; ``--param`` overrides):
#: ``PLND_OPTIONS`` bit 0, the moving landing target (the Kalman filter's relative velocity
#: fed forward to the position controller; without it the target's velocity is taken as 0),
#: and bit 2, the final descent at ``LAND_SPEED``: the precision landing otherwise slows to
#: 0.1-0.25 m/s from 2 m down, and the last ~0.5 m, where the H no longer shows, then take
#: long enough for a pad on a curve to drift away from the filter's prediction (30 m circle
#: at 2 m/s: 0.56 m with bit 0 alone, 0.20 m with both).
MOVING_TARGET_PARAMS = {'PLND_OPTIONS': 5}


@dataclass
class SimOptions:
    """One flight. Distances in metres, angles in degrees, NED/FRD frames.

    ``profile`` None flies the baseline: the same flight without camera, node or bridge.
    """

    profile: str | None = 'ardupilot_body_frd'
    pad_offset: tuple[float, float] = (6.0, 3.0)    # pad north, east of the take-off point
    pad_yaw_deg: float = 30.0                      # heading of the H's legs, from north
    altitude: float = 20.0                         # take-off height above the pad
    heading_deg: float = 0.0                       # the vehicle's yaw at take-off (SITL home)
    wind_speed: float = 0.0                        # SIM_WIND_SPD, m/s
    wind_dir_deg: float = 0.0                      # SIM_WIND_DIR: where it blows from
    wind_turbulence: float = 0.0                   # SIM_WIND_TURB, m/s
    camera_translation: tuple[float, float, float] = (0.0, 0.0, 0.0)   # body FLU
    camera_rpy: tuple[float, float, float] = (0.0, 90.0, 0.0)          # camera link, body FLU
    rate_hz: float = 15.0                          # camera frames per simulated second
    speedup: float | None = None                   # SITL speed-up while the camera matters;
    #                                                None: the fastest at which frames hold
    max_speedup: float = 2.0                       # cap for the automatic speed-up
    boot_speedup: float = 5.0                      # while the EKF settles and during the climb
    plnd_lag: float = 0.1                          # PLND_LAG, seconds
    hide_at: float | None = None                   # hide the H when descending through this
    hide_for: float = 3.0                          # ... for this long (simulated seconds)
    pad_velocity: tuple[float, float] | None = None   # the pad drives (north, east) m/s ...
    pad_circle: tuple[float, float] | None = None     # ... or on a circle (radius m, m/s)
    pad_course_deg: float = 0.0                    # the circle's course at the start
    deck_heave: tuple[float, float] | None = None  # (amplitude m, period s)
    deck_roll: tuple[float, float] | None = None   # (amplitude deg, period s)
    deck_pitch: tuple[float, float] | None = None  # (amplitude deg, period s)
    follow_s: float = 0.0                          # fly along with the pad before LAND
    gimbal: bool = False                           # the camera held level, looking down
    hfov_deg: float = 100.0                        # the camera's horizontal field of view
    timeout_s: float = 600.0                       # whole flight, wall seconds
    instance: int | None = None                    # SITL -I (None: the first free from 3)
    extra_params: dict[str, float] = field(default_factory=dict)
    fault: FaultOptions | None = None              # a fault injected in flight (.faults)

    def check(self) -> None:
        """Raise SimError for options that cannot make a flight."""
        if self.profile is not None and self.profile not in ARDUPILOT_PROFILES:
            raise SimError(f'profile must be one of {", ".join(ARDUPILOT_PROFILES)} '
                           f'(or none for the baseline), got {self.profile!r}')
        if not 3.0 <= self.altitude <= 100.0:
            raise SimError('altitude must be within 3..100 m')
        if not 1.0 <= self.rate_hz <= 50.0:
            raise SimError('rate_hz must be within 1..50')
        speedups = (self.speedup or 1.0, self.boot_speedup, self.max_speedup)
        if not all(0.05 <= v <= 20 for v in speedups):
            raise SimError('speed-ups must be within 0.05..20')
        if self.wind_speed < 0 or self.wind_turbulence < 0:
            raise SimError('wind speed and turbulence must be >= 0')
        if not 30.0 <= self.hfov_deg <= 150.0:
            raise SimError('the horizontal field of view must be within 30..150 deg')
        if not 0.0 <= self.follow_s <= 120.0:
            raise SimError('follow must be within 0..120 s')
        if not 0.0 <= self.plnd_lag <= 0.25:
            raise SimError("PLND_LAG must be within 0..0.25 s (ArduPilot's range)")
        try:
            self.pad_motion
        except ValueError as err:
            raise SimError(f'pad motion: {err}') from None
        if self.fault is not None:
            if self.profile is None:
                raise SimError('a fault needs the camera, node and bridge: not the baseline')
            try:
                self.fault.check()
            except ValueError as err:
                raise SimError(str(err)) from None

    @property
    def extrinsics(self) -> Extrinsics:
        r, p, y = (math.radians(v) for v in self.camera_rpy)
        return Extrinsics.from_rpy(self.camera_translation, r, p, y)

    @property
    def pad(self) -> Pad:
        """Return the pad where it rests until LAND."""
        return Pad(self.pad_offset[0], self.pad_offset[1], 0.0, math.radians(self.pad_yaw_deg))

    @property
    def pad_motion(self) -> PadMotion:
        """Return the pad over time: at rest, or driving (and rolling) from the LAND switch."""
        return pad_motion(self.pad, self.pad_velocity, self.pad_circle, self.pad_course_deg,
                          self.deck_heave, self.deck_roll, self.deck_pitch)

    @property
    def autopilot_params(self) -> dict[str, float]:
        """Return ArduPilot's parameters beyond the driver's: a moving pad's, then ``--param``."""
        moving = MOVING_TARGET_PARAMS if moves(self.pad_motion) else {}
        return {**moving, **self.extra_params}

    def plan(self, fault: Any = None) -> FlightPlan:
        """Return the common flight these options describe (with ``fault`` installed).

        ``fault``: a :class:`~.faults.Fault`, by default the one ``fault`` options describe.
        """
        occlusion = Occlusion(self.hide_at, self.hide_for) if self.hide_at is not None else None
        plan = FlightPlan(World(self.pad_motion), wide_camera(hfov_deg=self.hfov_deg),
                          self.extrinsics, self.rate_hz, self.altitude, self.profile,
                          occlusion=occlusion,
                          timeout_s=self.timeout_s, follow_s=self.follow_s,
                          gimbal=self.gimbal)
        if fault is None and self.fault is not None:
            fault = self.fault.make()
        if fault is not None:
            fault.install(plan)
        return plan


def run_flight(options: SimOptions, out: Path, sitl: str | os.PathLike | None = None,
               progress: Callable[[str], None] = lambda s: None) -> FlightResult:
    """Fly once with ArduCopter SITL; logs, ``report.json``, the summary and plots in ``out``.

    Raises:
        SimError: when SITL is missing or a step times out.
        ProcessError: when a process is missing, dies, or does not stop.
    """
    options.check()
    fault = options.fault.make() if options.fault is not None else None
    max_speedup = options.max_speedup
    if fault is not None and fault.max_speedup is not None:
        max_speedup = min(max_speedup, fault.max_speedup)
    driver = ArduCopter(find_sitl(sitl), options.heading_deg,
                        (options.wind_speed, options.wind_dir_deg, options.wind_turbulence),
                        options.plnd_lag, options.autopilot_params, options.speedup,
                        max_speedup, options.boot_speedup, options.instance, progress)
    return fly(driver, options.plan(fault), out, asdict(options), progress)


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Add the options of ``helipad-pose sim`` to a parser."""
    d = SimOptions()
    p.add_argument('--sitl', help='arducopter binary or its folder (default: $HELIPAD_SITL, '
                                  'then ../shared/sitl)')
    p.add_argument('--out', default='out/sim', help='output folder (default %(default)s)')
    p.add_argument('--profile', default=d.profile,
                   choices=ARDUPILOT_PROFILES + ('baseline',),
                   help='LANDING_TARGET form, or baseline: no camera, node or bridge')
    p.add_argument('--pad-offset', type=float, nargs=2, default=d.pad_offset,
                   metavar=('NORTH', 'EAST'), help='pad centre from the take-off point, m')
    p.add_argument('--pad-yaw', type=float, default=d.pad_yaw_deg, metavar='DEG',
                   help='heading of the H legs, degrees from north')
    p.add_argument('--altitude', type=float, default=d.altitude, help='start height, m')
    p.add_argument('--heading', type=float, default=d.heading_deg, metavar='DEG',
                   help='vehicle yaw at take-off, degrees from north')
    p.add_argument('--wind', type=float, nargs=2, default=(d.wind_speed, d.wind_dir_deg),
                   metavar=('SPEED', 'FROM_DEG'), help='SIM_WIND_SPD (m/s), SIM_WIND_DIR')
    p.add_argument('--turbulence', type=float, default=d.wind_turbulence,
                   help='SIM_WIND_TURB, m/s')
    p.add_argument('--camera-translation', type=float, nargs=3, default=d.camera_translation,
                   metavar=('X', 'Y', 'Z'), help='camera in the body frame (FLU), m')
    p.add_argument('--camera-rpy', type=float, nargs=3, default=d.camera_rpy,
                   metavar=('ROLL', 'PITCH', 'YAW'),
                   help='camera link roll/pitch/yaw in the body frame (FLU), degrees; '
                        '0 90 0 looks straight down')
    p.add_argument('--rate', type=float, default=d.rate_hz, help='camera Hz (simulated time)')
    p.add_argument('--speedup', default='auto', metavar='X|auto',
                   help='SITL speed-up during the descent; auto (default): the fastest at '
                        'which the camera holds its frame rate, measured in the hover')
    p.add_argument('--max-speedup', type=float, default=d.max_speedup,
                   help='cap of the automatic speed-up')
    p.add_argument('--boot-speedup', type=float, default=d.boot_speedup,
                   help='SITL speed-up while the EKF settles and during the climb')
    p.add_argument('--plnd-lag', type=float, default=d.plnd_lag, help='PLND_LAG, s')
    p.add_argument('--hide-at', type=float, metavar='HEIGHT',
                   help='hide the H when descending through HEIGHT m ...')
    p.add_argument('--hide-for', type=float, default=d.hide_for, metavar='S',
                   help='... for S simulated seconds')
    p.add_argument('--pad-velocity', type=float, nargs=2, metavar=('VN', 'VE'),
                   help='the pad drives at this velocity (m/s north, east) from the LAND '
                        'switch')
    p.add_argument('--pad-path', nargs=3, metavar=('circle', 'RADIUS', 'SPEED'),
                   help='the pad drives on a circle (RADIUS m, > 0 turning right; SPEED m/s) '
                        'from the LAND switch, starting on --pad-course')
    p.add_argument('--pad-course', type=float, default=d.pad_course_deg, metavar='DEG',
                   help="the circle's direction of travel at the start, degrees from north")
    p.add_argument('--follow', type=float, default=d.follow_s, metavar='S',
                   help='the pad drives off S simulated seconds before LAND and the vehicle '
                        'flies along with it (GUIDED), keeping its offset; 0 (default): the '
                        'pad drives off at the LAND switch, under a hovering vehicle')
    p.add_argument('--gimbal', action='store_true',
                   help='the camera hangs in a gimbal that holds it level, looking straight '
                        'down (--camera-* give its centre); the node gets its attitude per '
                        'frame')
    p.add_argument('--hfov', type=float, default=d.hfov_deg, metavar='DEG',
                   help="the camera's horizontal field of view (640x480), degrees")
    p.add_argument('--deck-heave', type=float, nargs=2, metavar=('M', 'PERIOD'),
                   help='deck heave amplitude (m) and period (s), e.g. 0.5 8')
    p.add_argument('--deck-roll', type=float, nargs=2, metavar=('DEG', 'PERIOD'),
                   help='deck roll amplitude (deg) and period (s), e.g. 5 10')
    p.add_argument('--deck-pitch', type=float, nargs=2, metavar=('DEG', 'PERIOD'),
                   help='deck pitch amplitude (deg) and period (s), e.g. 3 7')
    p.add_argument('--param', action='append', default=[], metavar='NAME=VALUE',
                   help='more ArduPilot parameters in effect at boot (repeatable)')
    p.add_argument('--instance', type=int, help='SITL instance -I (default: first free from 3)')
    p.add_argument('--timeout', type=float, default=d.timeout_s, help='wall seconds')
    add_fault_arguments(p)


def add_fault_arguments(p: argparse.ArgumentParser) -> None:
    """Add the fault options (:mod:`.faults`) of ``helipad-pose sim``."""
    d = FaultOptions(FAULTS[0])
    g = p.add_argument_group('faults', 'one fault injected in flight; its record in the report')
    g.add_argument('--fault', choices=FAULTS, help='the fault (see the README, "Faults")')
    g.add_argument('--fault-at', type=float, default=d.at, metavar='HEIGHT',
                   help='height on the descent of kill-*, calibration-switch (m)')
    g.add_argument('--restart-after', type=float, default=d.restart_after_s, metavar='S',
                   help='kill-*: start the process again S simulated seconds later')
    g.add_argument('--loss', type=float, default=d.loss, help='lossy-link: share lost')
    g.add_argument('--link-delay', type=float, nargs=2, default=d.delay_s,
                   metavar=('LOW', 'HIGH'), help='lossy-link: each datagram held LOW-HIGH s')
    g.add_argument('--drop-ratio', type=float, default=d.drop_ratio,
                   help='camera-freeze: share of the frames the driver loses')
    g.add_argument('--freeze-at', nargs='+', default=list(d.freeze_at), metavar='HEIGHT',
                   help="camera-freeze: heights (m, or 'land') where the camera freezes")
    g.add_argument('--freeze-for', type=float, default=d.freeze_for_s, metavar='S',
                   help='camera-freeze: each freeze lasts S simulated seconds')
    g.add_argument('--clock-offset', type=float, default=d.clock_offset_s, metavar='S',
                   help='clock-offset: camera stamps S off the true instant (< 0: behind)')
    g.add_argument('--stamp-offset', type=float, default=d.stamp_offset_s, metavar='S',
                   help="clock-offset: the node's stamp_offset_s correction")
    g.add_argument('--second-pad', type=float, nargs=3, default=d.second_pad,
                   metavar=('NORTH', 'EAST', 'YAW'), help='second-pad: where, m and degrees')
    g.add_argument('--busy-loops', type=int, default=d.busy_loops,
                   help='starved-cpu: busy processes beside node and bridge')
    g.add_argument('--fault-seed', type=int, default=d.seed, help='of the random faults')


def fault_from_args(args: argparse.Namespace) -> FaultOptions | None:
    """Build the fault's options from parsed arguments (None without ``--fault``)."""
    if args.fault is None:
        return None
    freeze = []
    for h in args.freeze_at:
        try:
            freeze.append(h if h == 'land' else float(h))
        except ValueError:
            raise SimError(f"--freeze-at wants heights or 'land', got {h!r}") from None
    return FaultOptions(args.fault, at=args.fault_at, restart_after_s=args.restart_after,
                        loss=args.loss, delay_s=tuple(args.link_delay),
                        drop_ratio=args.drop_ratio, freeze_at=tuple(freeze),
                        freeze_for_s=args.freeze_for, clock_offset_s=args.clock_offset,
                        stamp_offset_s=args.stamp_offset, second_pad=tuple(args.second_pad),
                        busy_loops=args.busy_loops, seed=args.fault_seed)


def options_from_args(args: argparse.Namespace) -> SimOptions:
    """Build the flight's options from parsed ``helipad-pose sim`` arguments."""
    extra = {}
    for item in args.param:
        name, sep, value = item.partition('=')
        try:
            extra[name.strip()] = float(value)
        except ValueError:
            sep = ''
        if not sep or not name.strip():
            raise SimError(f'--param wants NAME=VALUE with a number, got {item!r}')
    try:
        speedup = None if args.speedup == 'auto' else float(args.speedup)
    except ValueError:
        raise SimError(f'--speedup wants a number or auto, got {args.speedup!r}') from None
    circle = _circle(args.pad_path) if args.pad_path else None
    return SimOptions(
        profile=None if args.profile == 'baseline' else args.profile,
        pad_offset=tuple(args.pad_offset), pad_yaw_deg=args.pad_yaw, altitude=args.altitude,
        heading_deg=args.heading,
        wind_speed=args.wind[0], wind_dir_deg=args.wind[1], wind_turbulence=args.turbulence,
        camera_translation=tuple(args.camera_translation), camera_rpy=tuple(args.camera_rpy),
        rate_hz=args.rate, speedup=speedup, max_speedup=args.max_speedup,
        boot_speedup=args.boot_speedup,
        plnd_lag=args.plnd_lag, hide_at=args.hide_at, hide_for=args.hide_for,
        timeout_s=args.timeout, instance=args.instance, extra_params=extra,
        pad_velocity=_pair(args.pad_velocity), pad_circle=circle,
        pad_course_deg=args.pad_course, deck_heave=_pair(args.deck_heave),
        deck_roll=_pair(args.deck_roll), deck_pitch=_pair(args.deck_pitch),
        follow_s=args.follow, gimbal=args.gimbal, hfov_deg=args.hfov,
        fault=fault_from_args(args))


def _pair(values: list[float] | None) -> tuple[float, float] | None:
    return None if values is None else (float(values[0]), float(values[1]))


def _circle(words: list[str]) -> tuple[float, float]:
    """``circle RADIUS SPEED`` -> (radius, speed)."""
    kind, *numbers = words
    if kind != 'circle':
        raise SimError(f'--pad-path knows circle RADIUS SPEED, got {" ".join(words)!r}')
    try:
        return float(numbers[0]), float(numbers[1])
    except ValueError:
        raise SimError(f'--pad-path circle wants two numbers, got {" ".join(numbers)!r}') \
            from None


def cmd_sim(args: argparse.Namespace) -> int:
    """``helipad-pose sim``: fly once, print the summary; the report and plots go to --out."""
    try:
        options = options_from_args(args)
    except SimError as err:
        print(f'helipad-pose: error: {err}', file=sys.stderr)
        return 2
    return run_command('sim', args.out, lambda progress: run_flight(
        options, Path(args.out), args.sitl, progress), 'sitl/logs, *.log')
