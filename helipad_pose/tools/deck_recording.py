# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""The moving-deck recording: a helideck H on a ship that drives and rolls, seen from 30 m to 2 m.

The deck drives north at 1.5 m/s with heave 0.5 m / 8 s, roll 5 deg / 10 s and pitch 3 deg /
7 s (:mod:`.sim.deck`); a quadcopter descends from 30 m to 2 m above it in 16 s with a
body-fixed camera looking straight down (image top to the nose). It hovers while the deck
comes up from 7.5 m behind at 1.5 m/s and then matches the deck's speed, the deck arriving
under it, while it sways up to 1.5 m sideways: the pad's velocity relative to the vehicle
goes from 1.5 m/s to nothing along the track, besides the descent and the heave. The vehicle
leans with its own acceleration (a multicopter tilts to accelerate) and sways a little, so
the camera's attitude changes as a flying one's.

Truth per frame, stamped like the image: the pose (camera optical frame, as every bundled
bag) and the **twist** of the marker frame relative to the camera, in the camera optical
frame: the rate of change of the H centre's position and the marker frame's angular velocity
(rad/s) — what ``landing_pad/twist`` estimates, in the camera frame instead of the vehicle
frame (the two differ by the fixed mounting's rotation).
"""

from __future__ import annotations

import math

import numpy as np

from .render import Imaging
from .sim.camera import down_extrinsics
from .sim.deck import DeckMotion, Oscillation, Straight
from .sim.world import camera_view, Pad, VehiclePose
from ..core.frames import log_so3, matrix_from_rpy


#: The deck: north at 1.5 m/s, the H's legs 20 deg east of north, heave, roll and pitch.
DECK = DeckMotion(Straight(Pad(0.0, 0.0, 0.0, math.radians(20.0)), (1.5, 0.0)),
                  heave=Oscillation(0.5, 8.0), roll=Oscillation(5.0, 10.0),
                  pitch=Oscillation(3.0, 7.0))
DURATION_S = 16.0
#: The deck has been under way this long when the recording starts (its motions start at 0).
UNDER_WAY_S = 20.0
START_HEIGHT, END_HEIGHT = 30.0, 2.0
GRAVITY = 9.81
#: The camera on the vehicle: straight down, image top to the nose (the node's default).
EXTRINSICS = down_extrinsics()


#: The vehicle matches the deck's speed around this time (s), over about this long (s).
CATCH_UP_S, CATCH_UP_WIDTH_S = 5.0, 1.2


def _relative_ne(t: float) -> np.ndarray:
    """Return the deck's centre from the vehicle, north and east, metres, ``t`` s into the run.

    North: the vehicle hovers while the deck comes up from 7.5 m behind at 1.5 m/s, then
    matches its speed (a smooth step about :data:`CATCH_UP_S`), the deck arriving under it;
    the relative velocity is 1.5 (1 - sigmoid) m/s, its integral the softplus below. East: a
    sway of up to 1.5 m, dying out by the end.
    """
    x = -(t - CATCH_UP_S) / CATCH_UP_WIDTH_S
    softplus = CATCH_UP_WIDTH_S * (max(x, 0.0) + math.log1p(math.exp(-abs(x))))
    return np.array([-1.5 * softplus,
                     1.5 * (1.0 - t / DURATION_S) * math.sin(2.0 * math.pi * t / 10.0)])


def _vehicle_position(t: float) -> np.ndarray:
    """Return the vehicle's body origin, world NED, metres, ``t`` seconds into the run."""
    s = t / DURATION_S
    deck = DECK.base.at(UNDER_WAY_S + t).position_ned        # the deck without its heave
    height = END_HEIGHT + (START_HEIGHT - END_HEIGHT) * (1.0 - s) ** 2
    north, east = deck[:2] - _relative_ne(t)
    return np.array([north, east, deck[2] - height])


def vehicle_pose(t: float, stamp_ns: int = 0, dt: float = 1e-3) -> VehiclePose:
    """Return the vehicle's true pose at ``t``: leaning with its acceleration, swaying."""
    a = (_vehicle_position(t + dt) - 2.0 * _vehicle_position(t)
         + _vehicle_position(t - dt)) / (dt * dt)
    yaw = math.radians(10.0 + 6.0 * math.sin(0.35 * t))
    # Level flight needs thrust against gravity; accelerating north (east) pitches the nose
    # down (rolls right). In the heading frame: forward and right accelerations.
    c, s_ = math.cos(yaw), math.sin(yaw)
    forward, right = c * a[0] + s_ * a[1], -s_ * a[0] + c * a[1]
    pitch = -math.atan2(forward, GRAVITY) + math.radians(1.5 * math.sin(2.1 * t))
    roll = math.atan2(right, GRAVITY) + math.radians(1.5 * math.sin(1.7 * t + 1.0))
    return VehiclePose(t, _vehicle_position(t), matrix_from_rpy(roll, pitch, yaw), stamp_ns)


def deck_view(t: float) -> tuple[np.ndarray, np.ndarray]:
    """``(camera_R_marker, camera_t_marker)`` at ``t`` seconds into the run."""
    return camera_view(vehicle_pose(t), DECK.at(UNDER_WAY_S + t), EXTRINSICS)


def deck_twist(t: float, dt: float = 1e-3) -> tuple[np.ndarray, np.ndarray]:
    """Return the marker frame's twist relative to the camera at ``t``, camera optical frame.

    ``(linear m/s, angular rad/s)`` by central differences of :func:`deck_view`.
    """
    (Ra, ta), (Rb, tb) = deck_view(t - dt), deck_view(t + dt)
    return (tb - ta) / (2.0 * dt), log_so3(Rb @ Ra.T) / (2.0 * dt)


def deck_imaging(k: int) -> Imaging:
    """Sensor effects of frame ``k``: the descent bag's, a little noisier (sea glare)."""
    return Imaging(blur_sigma=0.7, noise_sigma=0.8, gain=1.0 + 0.04 * math.sin(0.4 * k))
