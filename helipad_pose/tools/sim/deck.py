# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""Pads that move: a vehicle driving straight, one on a circle, and a ship's deck motion.

Each is a :class:`~.world.PadMotion`: ``at(t)`` is the pad's pose ``t`` seconds after its
motion started (the flight starts it at the LAND switch, as a vehicle that drives off when the
drone begins its descent). At ``t <= 0`` every motion rests at its start pose, so the hover
before LAND sees the pad where the plan put it.

Frames as in :mod:`.world`: world NED, metres; the pad's heading is that of the marker's +y
axis (along the legs), clockwise from north. The deck's roll is about that axis (the deck's
fore-aft line), its pitch about the marker's x axis (athwartships), both right-handed in the
marker frame; heave is up. ArduCopter and PX4 SITL fly over flat, fixed ground: the deck's
heave, roll and pitch move only what the camera sees, the vehicle touches down on the
simulator's ground.
"""

from __future__ import annotations

from dataclasses import dataclass
import math

import numpy as np

from .world import Pad, PadMotion, PadPose, World
from ...core.frames import rot_x, rot_y, rot_z


@dataclass(frozen=True)
class Straight:
    """A pad driving at a constant velocity from its start.

    Attributes:
        start: where it is (and its heading) at ``t <= 0``.
        velocity_ne: north and east velocity, m/s; the heading stays the start's.
    """

    start: Pad
    velocity_ne: tuple[float, float]

    def at(self, time_s: float) -> PadPose:
        s = max(time_s, 0.0)
        vn, ve = self.velocity_ne
        return PadPose(self.start.position_ned + np.array([vn * s, ve * s, 0.0]),
                       self.start.rotation_ned_marker)


@dataclass(frozen=True)
class Circle:
    """A pad driving on a circle at a constant speed, its heading turning with its course.

    Attributes:
        start: where it is (and its heading) at ``t <= 0``.
        radius: of the circle, metres; > 0 turns right (clockwise seen from above), < 0 left.
        speed: along the circle, m/s.
        course_deg: its direction of travel at the start, degrees clockwise from north.
    """

    start: Pad
    radius: float
    speed: float
    course_deg: float = 0.0

    def __post_init__(self) -> None:
        if not abs(self.radius) > 0.0:
            raise ValueError('a circle needs a radius other than 0')

    def at(self, time_s: float) -> PadPose:
        s = max(time_s, 0.0)
        c0 = math.radians(self.course_deg)
        turned = self.speed * s / self.radius          # radians, clockwise from above
        c = c0 + turned
        # The integral of speed * (cos c, sin c) over the turn, north and east.
        d = self.radius * np.array([math.sin(c) - math.sin(c0), math.cos(c0) - math.cos(c),
                                    0.0])
        return PadPose(self.start.position_ned + d,
                       rot_z(turned) @ self.start.rotation_ned_marker)


@dataclass(frozen=True)
class Oscillation:
    """A sinusoid ``amplitude * sin(2 pi t / period)`` (units of the amplitude)."""

    amplitude: float = 0.0
    period_s: float = 1.0

    def __post_init__(self) -> None:
        if not self.period_s > 0.0:
            raise ValueError('an oscillation needs a period > 0')

    def value(self, time_s: float) -> float:
        return self.amplitude * math.sin(2.0 * math.pi * time_s / self.period_s)


@dataclass(frozen=True)
class DeckMotion:
    """A pad on a ship's deck: a motion (or a pad at rest) with heave, roll and pitch on it.

    Attributes:
        base: where the deck is going (a :class:`Straight`, a :class:`Circle`, a static Pad).
        heave: up, metres.
        roll: about the marker's y axis (the pad's heading), degrees.
        pitch: about the marker's x axis, degrees.
    """

    base: PadMotion
    heave: Oscillation = Oscillation()
    roll: Oscillation = Oscillation()
    pitch: Oscillation = Oscillation()

    def at(self, time_s: float) -> PadPose:
        pose = self.base.at(time_s)
        s = max(time_s, 0.0)
        tilt = rot_y(math.radians(self.roll.value(s))) @ rot_x(math.radians(self.pitch.value(s)))
        up = np.array([0.0, 0.0, -self.heave.value(s)])
        return PadPose(pose.position_ned + up, pose.rotation_ned_marker @ tilt)


def pad_velocity(world: World, time_s: float, dt: float = 1e-3) -> np.ndarray:
    """Return the pad's velocity at an instant of the flight clock (world NED, m/s).

    A central difference of its positions (the deck's heave included); one-sided at the start
    of its motion, where it rests before.
    """
    a, b = world.pad_at(time_s - dt), world.pad_at(time_s + dt)
    return (b.position_ned - a.position_ned) / (2.0 * dt)


def moves(motion: PadMotion) -> bool:
    """Tell whether a pad's motion is anything but a pad at rest."""
    return not isinstance(motion, Pad)


def pad_motion(start: Pad, velocity_ne: tuple[float, float] | None = None,
               circle: tuple[float, float] | None = None, course_deg: float = 0.0,
               heave: tuple[float, float] | None = None,
               roll: tuple[float, float] | None = None,
               pitch: tuple[float, float] | None = None) -> PadMotion:
    """Build the pad's motion from the command line's options.

    Args:
        start: the pad at rest (where it is when LAND starts).
        velocity_ne: drive straight at (north, east) m/s.
        circle: drive on a circle (radius m, > 0 turning right; speed m/s), starting on
            ``course_deg``. Not with ``velocity_ne``.
        heave, roll, pitch: the deck's motion, (amplitude, period s); metres for heave,
            degrees for roll and pitch.

    Raises:
        ValueError: both a velocity and a circle, or a period or radius that cannot be.
    """
    if velocity_ne is not None and circle is not None:
        raise ValueError('a pad drives straight or on a circle, not both')
    motion: PadMotion = start
    if velocity_ne is not None:
        motion = Straight(start, (float(velocity_ne[0]), float(velocity_ne[1])))
    elif circle is not None:
        motion = Circle(start, float(circle[0]), float(circle[1]), course_deg)
    if heave is None and roll is None and pitch is None:
        return motion
    return DeckMotion(motion, *(Oscillation(*(v or (0.0, 1.0))) for v in (heave, roll, pitch)))


def describe(motion: PadMotion) -> str:
    """Say in a few words how a pad moves ('' for a pad at rest)."""
    if isinstance(motion, DeckMotion):
        parts = [describe(motion.base)]
        for name, osc, unit in (('heave', motion.heave, 'm'), ('roll', motion.roll, 'deg'),
                                ('pitch', motion.pitch, 'deg')):
            if osc.amplitude:
                parts.append(f'{name} {osc.amplitude:g} {unit} / {osc.period_s:g} s')
        return ', '.join(p for p in parts if p)
    if isinstance(motion, Straight):
        vn, ve = motion.velocity_ne
        return f'driving {math.hypot(vn, ve):g} m/s (N {vn:g}, E {ve:g})'
    if isinstance(motion, Circle):
        side = 'right' if motion.radius > 0 else 'left'
        return (f'on a {abs(motion.radius):g} m circle at {motion.speed:g} m/s (turning {side}, '
                f'from course {motion.course_deg:g} deg)')
    return '' if isinstance(motion, Pad) else type(motion).__name__
