# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""The simulated world: the vehicle's true pose, the pad's pose over time, and their geometry.

Frames: world NED (north, east, down; metres) with its origin at the take-off point, on the
ground; body FRD; the marker frame of :mod:`helipad_pose.core.marker` (+z out of the pad). The
camera's mounting is :class:`helipad_pose.core.frames.Extrinsics` (optical frame in body FLU),
as the node is configured.

Time: every pose is taken at one instant of the *flight clock*, the clock the autopilot driver
stamps its true states with (ArduCopter SITL: simulator seconds since boot; PX4 SIH: the wall
clock). A pad answers where it is at such an instant (:meth:`PadMotion.at`), so a pad that
moves (a velocity, a path, a deck's heave, roll and pitch: :mod:`.deck`) is another
:class:`PadMotion`; the camera, the flight script and the report ask for the pad at each
frame's and each sample's own time.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import math
from typing import Protocol

import numpy as np

from ..render import Scene
from ...core.frames import Extrinsics, FLU_TO_FRD, rot_z


#: Marker frame -> world NED for a pad of heading 0: marker x = east, y = north, z = up.
NED_R_MARKER_NORTH = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
NED_R_MARKER_NORTH.setflags(write=False)


@dataclass(frozen=True)
class VehiclePose:
    """The vehicle's true state at one instant.

    Attributes:
        time_s: the flight clock, seconds (any origin; it paces the frames).
        position_ned: body origin in the world NED frame, metres.
        rotation_ned_frd: body FRD -> world NED.
        stamp_ns: ROS time (nanoseconds) at which this state was true, for the image stamp.
    """

    time_s: float
    position_ned: np.ndarray
    rotation_ned_frd: np.ndarray
    stamp_ns: int

    @property
    def height(self) -> float:
        """Height of the body origin above the take-off ground, metres."""
        return float(-self.position_ned[2])


@dataclass(frozen=True)
class PadPose:
    """Where the H is at one instant: its centre (world NED, m) and marker frame -> NED."""

    position_ned: np.ndarray
    rotation_ned_marker: np.ndarray


class PadMotion(Protocol):
    """A pad over time: its pose at an instant of the flight clock (seconds)."""

    def at(self, time_s: float) -> PadPose:
        """Return the pad's pose at ``time_s``."""


@dataclass(frozen=True)
class Pad:
    """A pad that does not move: its centre in the world NED frame and its heading.

    ``yaw`` (radians) is the heading of the marker's +y axis (along the legs), clockwise from
    north seen from above; the marker's +z points up. A static pad is its own pose at every
    instant (:meth:`at`), and can be used wherever a :class:`PadPose` is.
    """

    north: float = 0.0
    east: float = 0.0
    down: float = 0.0
    yaw: float = 0.0

    @property
    def position_ned(self) -> np.ndarray:
        return np.array([self.north, self.east, self.down])

    @property
    def rotation_ned_marker(self) -> np.ndarray:
        """Marker frame -> world NED (yaw 0: marker x = east, y = north, z = up)."""
        return rot_z(self.yaw) @ NED_R_MARKER_NORTH

    def at(self, time_s: float) -> PadPose:
        """Return the pose, the same at every instant."""
        return PadPose(self.position_ned, self.rotation_ned_marker)


@dataclass
class World:
    """What the camera can see: the pad's motion and the scene drawn around the H.

    ``epoch_s`` is the flight-clock instant a moving pad's motion starts from (the flight
    script sets it at the LAND switch); ``pad_at`` hands the pad the time since then, and
    time 0 (its start pose) while ``epoch_s`` is None.
    """

    pad: PadMotion = field(default_factory=Pad)
    scene: Scene = field(default_factory=Scene)
    epoch_s: float | None = 0.0

    def pad_at(self, time_s: float) -> PadPose:
        """Return the pad's pose at an instant of the flight clock."""
        epoch = self.epoch_s
        return self.pad.at(0.0 if epoch is None else time_s - epoch)

    def outline_ned(self, time_s: float) -> np.ndarray:
        """Return the H's closed outline in world NED at ``time_s``, (13, 3) metres."""
        outline = self.scene.marker.polygon()
        outline = np.vstack([outline, outline[:1]])
        pose = self.pad_at(time_s)
        marker = np.column_stack([outline, np.zeros(len(outline))])
        return marker @ pose.rotation_ned_marker.T + pose.position_ned


def camera_view(vehicle: VehiclePose, pad: PadPose | Pad,
                extrinsics: Extrinsics) -> tuple[np.ndarray, np.ndarray]:
    """``(camera_R_marker, camera_t_marker)`` of the pad seen from the vehicle's camera."""
    body_R_ned = FLU_TO_FRD @ vehicle.rotation_ned_frd.T          # world NED -> body FLU
    optical_R_body = extrinsics.rotation.T
    R = optical_R_body @ body_R_ned @ pad.rotation_ned_marker
    pad_body = body_R_ned @ (pad.position_ned - vehicle.position_ned)
    t = optical_R_body @ (pad_body - extrinsics.translation)
    return R, t


#: A level camera looking straight down in world NED, image top to the north: optical x (right)
#: east, optical y (down the image) south, optical z (forward) down.
NED_R_OPTICAL_DOWN = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
NED_R_OPTICAL_DOWN.setflags(write=False)


def gimbal_extrinsics(vehicle: VehiclePose, translation: np.ndarray) -> Extrinsics:
    """Return a gimbal's mounting at ``vehicle``: the camera level, looking straight down.

    The gimbal cancels the vehicle's roll and pitch and follows its heading (image top toward
    the nose's direction over the ground); ``translation`` is its centre in body FLU, m.
    """
    frd_x = vehicle.rotation_ned_frd[:, 0]
    heading = math.atan2(frd_x[1], frd_x[0])
    ned_R_optical = rot_z(heading) @ NED_R_OPTICAL_DOWN
    body_R_ned = FLU_TO_FRD @ vehicle.rotation_ned_frd.T
    return Extrinsics(body_R_ned @ ned_R_optical, translation)


def on_pad(pad: PadPose | Pad, position_ned: np.ndarray) -> tuple[float, float]:
    """Return a point's horizontal offset from the pad centre along the pad's own axes, metres.

    ``(x, y)`` along the marker's x and y axes levelled (y: the pad's heading, x: to its right),
    so the deck's roll and pitch and the height above it do not enter.
    """
    legs = pad.rotation_ned_marker[:, 1]
    heading = math.atan2(legs[1], legs[0])
    d = np.asarray(position_ned, float)[:2] - pad.position_ned[:2]
    return (float(-d[0] * math.sin(heading) + d[1] * math.cos(heading)),
            float(d[0] * math.cos(heading) + d[1] * math.sin(heading)))


def pad_in_body_frd(vehicle: VehiclePose, pad: PadPose | Pad) -> np.ndarray:
    """Return the pad centre from the vehicle origin in body FRD, metres (the ideal target)."""
    return vehicle.rotation_ned_frd.T @ (pad.position_ned - vehicle.position_ned)
