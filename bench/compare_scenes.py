# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""The frames compare.py measures on: the H and the square tags, the same pixel size.

Rendered at 640x480, 1280x720 and 1920x1080 on a textured or a cluttered ground, with the same
sensor noise.
"""

from __future__ import annotations

import cv2
from helipad_pose import Camera, HMarker
from helipad_pose.tools.render import Imaging, look_at_pose, render, Scene
import numpy as np


SIZES = {'640x480': (640, 480), '1280x720': (1280, 720), '1920x1080': (1920, 1080)}
MARKER_PX = 160          # the marker's extent in every frame, pixels
TAG_SIZE = 1.0           # metres, ArUco / AprilTag black square


def camera_for(size: str) -> Camera:
    w, h = SIZES[size]
    return Camera.from_fov(w, h, 60.0)


GROUNDS = ('textured', 'cluttered')


def _ground(cam: Camera, seed: int) -> np.ndarray:
    R, t = look_at_pose(30.0, 20.0)
    return render(cam, R, t, Scene(show_h=False, circle=False, perimeter=False,
                                   texture='asphalt'), Imaging(noise_sigma=0), seed=seed).image


def _add_clutter(img: np.ndarray, centre: np.ndarray, seed: int) -> np.ndarray:
    """Add busy ground: 200 sharp-edged blocks, bars and blobs of random grey.

    Litter, stones, tools, markings: everywhere but on the marker's own area around ``centre``.
    """
    rng = np.random.default_rng(10_000 + seed)
    out = img.astype(np.float32)
    h, w = out.shape[:2]
    placed = 0
    while placed < 200:
        x, y = rng.uniform(0, w), rng.uniform(0, h)
        if np.hypot(x - centre[0], y - centre[1]) < 0.9 * MARKER_PX * w / 640:
            continue
        size = rng.uniform(3, 40, 2) * w / 640
        box = cv2.boxPoints(((x, y), (float(size[0]), float(size[1])), rng.uniform(0, 180)))
        if rng.random() < 0.3:
            cv2.ellipse(out, ((x, y), (float(size[0]), float(size[1])), rng.uniform(0, 180)),
                        float(rng.uniform(0, 255)), -1)
        else:
            cv2.fillPoly(out, [np.round(box).astype(np.int32)], float(rng.uniform(0, 255)))
        placed += 1
    return out


def _sensor(img: np.ndarray, seed: int) -> np.ndarray:
    """Apply the benchmark's optics and sensor: 0.8 px blur, noise 3."""
    img = cv2.GaussianBlur(img.astype(np.float32), (0, 0), 0.8)
    img += np.random.default_rng(seed).normal(0, 3, img.shape)
    return np.clip(img, 0, 255).astype(np.uint8)


def h_scene(size: str, seed: int, tilt: float = 25.0,
            ground: str = 'textured') -> tuple[np.ndarray, Camera]:
    """Return the H on its pad, ``MARKER_PX`` across; ``ground='cluttered'``: busy ground."""
    cam = camera_for(size)
    dist = HMarker().size * cam.fx / MARKER_PX
    R, t = look_at_pose(dist, tilt, 20.0 + seed, 0.0, (0.03, 0.02))
    if ground == 'textured':
        r = render(cam, R, t, Scene(), Imaging(blur_sigma=0.8, noise_sigma=3), seed=seed)
        return r.image, cam
    r = render(cam, R, t, Scene(texture='asphalt', letters=True), Imaging(), seed=seed)
    return _sensor(_add_clutter(r.image, cam.project(t[None])[0], seed), seed), cam


def tag_scene(size: str, seed: int, family: int, tilt: float = 25.0,
              ground: str = 'textured'):
    """Return a printed square tag on the same ground, the same pixel size as the H."""
    cam = camera_for(size)
    dictionary = cv2.aruco.getPredefinedDictionary(family)
    side = 400
    border = 60
    tag = cv2.aruco.generateImageMarker(dictionary, 3, side)
    sheet = np.full((side + 2 * border, side + 2 * border), 255, np.uint8)
    sheet[border:border + side, border:border + side] = tag
    full = TAG_SIZE * (side + 2 * border) / side
    dist = TAG_SIZE * cam.fx / MARKER_PX
    R, t = look_at_pose(dist, tilt, 20.0 + seed, 0.0, (0.03, 0.02))
    # Sheet pixel -> marker plane (metres, centred) -> image.
    s = full / sheet.shape[1]
    A = np.array([[s, 0, -full / 2], [0, -s, full / 2], [0, 0, 1.0]])
    Hm = cam.K @ np.column_stack([R[:, 0], R[:, 1], t]) @ A
    img = _ground(cam, seed).astype(np.float32)
    if ground == 'cluttered':
        img = _add_clutter(img, cam.project(t[None])[0], seed)
    mask = cv2.warpPerspective(np.ones_like(sheet, np.float32), Hm, (cam.width, cam.height))
    warped = cv2.warpPerspective(sheet.astype(np.float32), Hm, (cam.width, cam.height))
    img = img * (1 - mask) + warped * mask
    return _sensor(img, seed), cam, R, t
