# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""The bundled rosbag2 recordings: rendered approaches written through the real message types.

``helipad-pose make-bags OUT_DIR`` regenerates ``bags/`` deterministically. Each bag holds
``/camera/image_raw`` (sensor_msgs/Image, mono8), ``/camera/camera_info`` and
``/ground_truth/landing_pad`` (geometry_msgs/PoseStamped: the H centre and marker frame in the
camera optical frame, same stamp as the image; the H's 180° symmetry makes the truth one of two
equivalent orientations, see ``bags/README.md``). ``two_pads`` has a second pad in view
(``/ground_truth/second_pad``): the truth is the pad the node must keep to.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from pathlib import Path
from typing import Iterator

import numpy as np

from .deck_recording import deck_imaging, deck_twist, deck_view, DURATION_S as DECK_DURATION_S
from .render import Imaging, look_at_pose, render, Scene
from .second_pad import with_second_pad
from ..core.camera import Camera
from ..core.frames import PoseFields
from ..core.marker import HMarker
from ..ros import bags


IMAGE_TOPIC = '/camera/image_raw'
INFO_TOPIC = '/camera/camera_info'
TRUTH_TOPIC = '/ground_truth/landing_pad'
TRUTH_TWIST_TOPIC = '/ground_truth/landing_pad_twist'
SECOND_TRUTH_TOPIC = '/ground_truth/second_pad'
OPTICAL_FRAME = 'camera_optical_frame'
T0_NS = 1_700_000_000 * 1_000_000_000


@dataclass(frozen=True)
class Recording:
    """How one bundled bag is made."""

    name: str
    camera: Camera
    scene: Scene
    rate_hz: float
    frames: int
    seed: int
    #: A second pad: its centre x, y (m) and yaw (rad) in the first pad's marker frame.
    second_pad: tuple[float, float, float] | None = None

    def second(self, R: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Return the second pad's (camera_R_marker, camera_t_marker) for the first's (R, t)."""
        x, y, yaw = self.second_pad
        c, s = math.cos(yaw), math.sin(yaw)
        return R @ np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]), R @ [x, y, 0.0] + t

    def poses(self) -> Iterator[tuple[int, np.ndarray, np.ndarray, Imaging]]:
        """(frame index, camera_R_marker, camera_t_marker, imaging) for every frame."""
        rng = np.random.default_rng(self.seed)
        for k in range(self.frames):
            s = k / max(self.frames - 1, 1)
            yield (k, *self._pose(s, rng), self._imaging(k, s, rng))

    def _pose(self, s: float, rng) -> tuple[np.ndarray, np.ndarray]:
        if self.name == 'descent':
            # 40 m out at 55° tilt down to 1.5 m straight above, drifting and turning.
            dist = 40.0 * (1.5 / 40.0) ** s
            tilt = 55.0 * (1 - s) ** 1.3
            az = 15.0 + 25.0 * s + 4.0 * math.sin(9 * s)
            roll = 6.0 * math.sin(5 * s)
            off = (0.04 * math.sin(7 * s) * (1 - s), 0.05 * math.cos(5 * s) * (1 - s))
            return look_at_pose(dist, tilt, az, roll, off)
        if self.name == 'deck':
            return deck_view(s * DECK_DURATION_S)
        if self.name == 'two_pads':
            # Down from 24 m to 4 m onto the first pad, starting 4 m off it toward the second
            # (12 m away, which stays in view down to about 12 m), looking ahead of the
            # vertical and turning: re-verifications see both H's, the second at times the
            # larger.
            centre = np.array([4.0 * (1 - s), 1.5 * math.sin(4 * s), 24.0 - 20.0 * s])
            goal = np.array([3.0 * (1 - s), 0.0, 0.0])
            return _look_from(centre, goal, math.radians(40.0 * s))
        if self.name == 'final':
            # The final metres straight down: 6 m to 1 m above the H, which stops fitting the
            # frame below about 2.5 m; a slow drift and turn, a small attitude wobble.
            h = 6.0 * (1.0 / 6.0) ** s
            R, _ = look_at_pose(h, 0.0, 30.0 + 20.0 * s)
            centre = np.array([0.3 * math.sin(2.5 * s) * (1 - s) + 0.05 * math.sin(9 * s),
                               0.15 * math.cos(3 * s) * (1 - s), h])   # camera, marker frame
            wobble = _rot_y(math.radians(1.5 * math.sin(11 * s)))
            return wobble @ R, wobble @ (-R @ centre)
        # 'harder': a shaky 30 -> 8 m approach over the helideck; the camera pans off the pad
        # (marking partly out of view, then absent) and back.
        dist = 30.0 * (8.0 / 30.0) ** s
        tilt = 40.0 - 25.0 * s + 3.0 * math.sin(13 * s)
        az = -30.0 + 40.0 * s + 5.0 * math.sin(11 * s)
        roll = 8.0 * math.sin(7 * s) + rng.normal(0, 0.5)
        pan = 0.0
        if 0.45 <= s <= 0.62:          # swing away and back
            pan = 0.9 * math.sin(math.pi * (s - 0.45) / 0.17)
        R, t = look_at_pose(dist, tilt, az, roll, (0.02 * math.sin(9 * s), 0.02))
        # Turning the camera about its own y axis moves the pad sideways out of the image.
        Rp = _rot_y(pan)
        return Rp @ R, Rp @ t

    def twist(self, k: int) -> tuple[np.ndarray, np.ndarray] | None:
        """Return the true twist of frame ``k`` (camera optical frame: m/s, rad/s), or None."""
        if self.name != 'deck':
            return None
        return deck_twist(k / max(self.frames - 1, 1) * DECK_DURATION_S)

    def _imaging(self, k: int, s: float, rng) -> Imaging:
        if self.name == 'deck':
            return deck_imaging(k)
        if self.name in ('descent', 'final', 'two_pads'):
            return Imaging(blur_sigma=0.7, noise_sigma=0.8, gain=1.0 + 0.05 * math.sin(3 * s))
        motion = 6.0 if k % 17 in (5, 6) else 0.0        # a few motion-blurred frames
        return Imaging(blur_sigma=0.8, noise_sigma=1.0, motion_blur=motion,
                       motion_angle=float(rng.uniform(0, math.pi)))


def _look_from(centre: np.ndarray, goal: np.ndarray, turn: float) -> tuple[np.ndarray, np.ndarray]:
    """Return (camera_R_marker, camera_t_marker) of a camera at ``centre`` looking at ``goal``.

    Marker-frame points (m); the image's top toward marker +y turned by ``turn`` (rad) about z.
    """
    z = (goal - centre) / np.linalg.norm(goal - centre)
    up = np.array([-math.sin(turn), math.cos(turn), 0.0])
    y = -(up - (up @ z) * z)
    y /= np.linalg.norm(y)
    R = np.vstack([np.cross(y, z), y, z])
    return R, -R @ centre


def _rot_y(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def recordings() -> list[Recording]:
    """Return the bundled recordings."""
    descent_cam = Camera.from_intrinsics(580.0, 580.0, 239.5, 179.5, 480, 360)
    final_cam = Camera.from_intrinsics(400.0, 400.0, 319.5, 239.5, 640, 480)
    wide_cam = Camera.from_intrinsics(240.0, 240.0, 239.5, 179.5, 480, 360)   # 90° across
    harder_cam = Camera.from_intrinsics(470.0, 468.0, 242.0, 178.0, 480, 360,
                                        D=[-0.24, 0.07, 0.0006, -0.0004, 0.0])
    deck_cam = Camera.from_intrinsics(320.0, 320.0, 239.5, 179.5, 480, 360)
    return [
        Recording('descent', descent_cam, Scene(texture='smooth'), 15.0, 160, 11),
        Recording('harder', harder_cam,
                  Scene(marker=HMarker.helideck(), texture='grass', letters=True), 20.0, 100,
                  12),
        Recording('final', final_cam, Scene(texture='smooth'), 15.0, 90, 13),
        Recording('deck', deck_cam, Scene(marker=HMarker.helideck(), texture='smooth'), 10.0,
                  161, 14),
        Recording('two_pads', wide_cam, Scene(texture='smooth'), 15.0, 90, 14,
                  second_pad=(12.0, 0.0, 0.4)),
    ]


def _messages(rec: Recording) -> Iterator[tuple[str, int, object]]:
    T = bags.typestore().types
    cam = rec.camera
    for k, R, t, imaging in rec.poses():
        stamp_ns = T0_NS + int(round(k * 1e9 / rec.rate_hz))
        header = bags.header(stamp_ns, OPTICAL_FRAME)
        r = render(cam, R, t, rec.scene, imaging, seed=rec.seed * 1000 + k)
        image = r.image
        if rec.second_pad is not None:
            R2, t2 = rec.second(R, t)
            image = with_second_pad(image, cam, R2, t2, rec.scene, imaging,
                                    seed=rec.seed * 1000 + k + 500)
        img = T['sensor_msgs/msg/Image'](
            header=header, height=cam.height, width=cam.width, encoding='mono8',
            is_bigendian=0, step=cam.width, data=np.ascontiguousarray(image).ravel())
        d = list(cam.D) if cam.D.size else [0.0] * 5
        P = np.hstack([cam.K, np.zeros((3, 1))])
        info = T['sensor_msgs/msg/CameraInfo'](
            header=header, height=cam.height, width=cam.width, distortion_model='plumb_bob',
            d=np.array(d, dtype=np.float64), k=cam.K.ravel().astype(np.float64),
            r=np.eye(3).ravel(), p=P.ravel().astype(np.float64), binning_x=0, binning_y=0,
            roi=T['sensor_msgs/msg/RegionOfInterest'](x_offset=0, y_offset=0, height=0,
                                                      width=0, do_rectify=False))
        yield INFO_TOPIC, stamp_ns, info
        yield IMAGE_TOPIC, stamp_ns, img
        yield TRUTH_TOPIC, stamp_ns, bags.pose_stamped(header, PoseFields.from_matrix(R, t))
        twist = rec.twist(k)
        if twist is not None:
            yield TRUTH_TWIST_TOPIC, stamp_ns, bags.twist_stamped(header, *twist)
        if rec.second_pad is not None:
            yield SECOND_TRUTH_TOPIC, stamp_ns, bags.pose_stamped(
                header, PoseFields.from_matrix(*rec.second(R, t)))


def write_bag(rec: Recording, path: Path, storage: str = 'mcap', version: int = 9) -> Path:
    """Render ``rec`` and write it as a rosbag2.

    ``storage`` is 'mcap' or 'sqlite3', the bag format ``version`` 8 or 9.
    """
    types = {IMAGE_TOPIC: 'sensor_msgs/msg/Image', INFO_TOPIC: 'sensor_msgs/msg/CameraInfo',
             TRUTH_TOPIC: 'geometry_msgs/msg/PoseStamped'}
    if rec.twist(0) is not None:
        types[TRUTH_TWIST_TOPIC] = 'geometry_msgs/msg/TwistStamped'
    if rec.second_pad is not None:
        types[SECOND_TRUTH_TOPIC] = 'geometry_msgs/msg/PoseStamped'
    with bags.BagWriter(path, storage, version, compress=True) as writer:
        conns = {topic: writer.add(topic, msgtype) for topic, msgtype in types.items()}
        for topic, stamp, msg in _messages(rec):
            writer.write(conns[topic], stamp, msg)
    return path


def make_bags(out_dir: Path) -> list[Path]:
    """Write every bundled recording into ``out_dir`` (descent also as sqlite3)."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    for rec in recordings():
        for storage in (('mcap', 'sqlite3') if rec.name == 'descent' else ('mcap',)):
            path = out_dir / (rec.name if storage == 'mcap' else f'{rec.name}_sqlite3')
            if path.exists():
                import shutil
                shutil.rmtree(path)
            written.append(write_bag(rec, path, storage))
    return written
