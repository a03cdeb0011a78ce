# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""``helipad-pose sim-px4``: a closed-loop precision landing with PX4 SITL (SIH).

The common flight (:mod:`.flight`) with the PX4 driver (:mod:`.px4`): a 480x360 camera with a
120° lens (it sees the whole 3 m H down to about 1.4 m, where ``PLD_FAPPR_ALT`` takes over) on
a flat ground, which keeps the renderer near the frame period on two cores, and a bridge
``max_age_s`` that allows for the renderer's latency.
"""

from __future__ import annotations

import argparse
from dataclasses import asdict, dataclass, field
import math
import os
from pathlib import Path
from typing import Callable

from .camera import down_extrinsics, wide_camera
from .deck import pad_motion
from .flight import FlightPlan, fly, run_command
from .px4 import Px4, PX4_PROFILES
from .px4_sitl import find_px4, flight_params, missing_reason, Px4Error
from .report import FlightResult
from .world import Pad, World
from ..render import Scene


@dataclass
class FlightOptions:
    """A PX4 precision-landing flight on the rendered camera (``helipad-pose sim-px4``)."""

    pad_north: float = 4.5        # pad centre from the take-off point, metres
    pad_east: float = 4.0
    pad_yaw_deg: float = 30.0     # heading of the H's legs, degrees clockwise from north
    altitude: float = 12.0        # take-off height, metres
    profile: str = 'px4_local_ned'
    width: int = 480
    height: int = 360
    hfov_deg: float = 120.0
    rate_hz: float = 10.0
    texture: str = 'flat'
    final_approach_alt: float = 1.2   # PLD_FAPPR_ALT
    max_age_s: float = 0.6            # the bridge's; allows for the renderer's latency
    instance: int | None = None
    px4_params: dict = field(default_factory=dict)  # more PX4 parameters, name -> value
    timeout_s: float = 600.0          # whole flight, wall seconds
    pad_velocity: tuple[float, float] | None = None  # the pad drives (N, E) m/s from precland

    def plan(self) -> FlightPlan:
        """Return the common flight these options describe."""
        pad = pad_motion(Pad(self.pad_north, self.pad_east, 0.0, math.radians(self.pad_yaw_deg)),
                         self.pad_velocity)
        return FlightPlan(World(pad, Scene(texture=self.texture)),
                          wide_camera(self.width, self.height, self.hfov_deg), down_extrinsics(),
                          self.rate_hz, self.altitude, self.profile,
                          {'max_age_s': self.max_age_s}, timeout_s=self.timeout_s)

    def px4(self) -> dict:
        """Return the PX4 parameters of the flight, name -> value.

        A moving pad through the landing target estimator: ``LTEST_MODE`` 0 (moving target).
        """
        moving = {'LTEST_MODE': 0} if self.pad_velocity and self.profile == 'px4_angles' else {}
        return {**flight_params(self.altitude), 'PLD_FAPPR_ALT': self.final_approach_alt,
                **moving, **self.px4_params}


def fly_px4(options: FlightOptions, out: Path, px4: str | os.PathLike | None = None,
            progress: Callable[[str], None] = lambda s: None) -> FlightResult:
    """Take off and precision-land PX4 on the rendered camera, node and bridge.

    Raises:
        Px4Error: PX4 missing, refusing, or a phase not reached in time.
    """
    px4_dir = find_px4(px4)
    if px4_dir is None:
        raise Px4Error(missing_reason(px4))
    driver = Px4(px4_dir, options.profile, options.px4(), options.instance, progress=progress)
    return fly(driver, options.plan(), out, asdict(options), progress)


def _px4_param(text: str) -> tuple[str, float]:
    name, sep, value = text.partition('=')
    try:
        if not sep or not name.strip():
            raise ValueError
        return name.strip(), float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f'{text!r} is not NAME=NUMBER') from None


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Add the options of ``helipad-pose sim-px4`` to an argparse parser."""
    d = FlightOptions()
    p.add_argument('--px4', help='PX4 SITL folder (bin/px4, etc/); default $HELIPAD_PX4, then '
                                 '../shared/px4 beside the repository')
    p.add_argument('--out', default='out/sim-px4', help='output folder (default %(default)s)')
    p.add_argument('--pad-offset', type=float, nargs=2, default=(d.pad_north, d.pad_east),
                   metavar=('NORTH', 'EAST'), help='pad centre from the take-off point, m')
    p.add_argument('--pad-yaw', type=float, default=d.pad_yaw_deg, metavar='DEG',
                   help='heading of the H legs, degrees from north')
    p.add_argument('--altitude', type=float, default=d.altitude, help='take-off height, m')
    p.add_argument('--profile', choices=PX4_PROFILES, default=d.profile)
    p.add_argument('--rate', type=float, default=d.rate_hz, help='camera frames per second')
    p.add_argument('--final-approach-alt', type=float, default=d.final_approach_alt,
                   help='PLD_FAPPR_ALT, m: about where the H stops fitting the frame')
    p.add_argument('--instance', type=int, help='PX4 instance (ports shift by it); default: '
                                                'the lowest with free ports')
    p.add_argument('--pad-velocity', type=float, nargs=2, metavar=('VN', 'VE'),
                   help='the pad drives at this velocity (m/s north, east) from the switch to '
                        'precision landing (px4_angles: LTEST_MODE 0)')
    p.add_argument('--param', action='append', default=[], type=_px4_param,
                   metavar='NAME=VALUE', help='a PX4 parameter for the flight (repeatable)')


def options_from_args(args: argparse.Namespace) -> FlightOptions:
    """Build the flight's options from parsed ``helipad-pose sim-px4`` arguments."""
    return FlightOptions(pad_north=args.pad_offset[0], pad_east=args.pad_offset[1],
                         pad_yaw_deg=args.pad_yaw, altitude=args.altitude,
                         profile=args.profile, rate_hz=args.rate,
                         final_approach_alt=args.final_approach_alt, instance=args.instance,
                         px4_params=dict(args.param),
                         pad_velocity=tuple(args.pad_velocity) if args.pad_velocity else None)


def cmd_sim_px4(args: argparse.Namespace) -> int:
    """Fly once (``helipad-pose sim-px4``) and print the summary; report and plots in --out."""
    options = options_from_args(args)
    return run_command('sim-px4', args.out, lambda progress: fly_px4(
        options, Path(args.out), args.px4, progress), 'px4/px4.log, *.log')
