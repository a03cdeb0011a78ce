# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""A second helipad in the picture: two pads on one roof or field, for the pad lock.

The renderer draws one marking at the marker frame's origin. A second pad is the same scene
rendered from the camera's pose relative to that pad, and its pad square (with the H, circle
and perimeter painted on it) pasted into the first picture: the square covers the ground it
stands on, so nothing else of the second render shows.
"""

from __future__ import annotations

import cv2
import numpy as np

from .render import Imaging, pad_half_size, render, Scene
from ..core.camera import Camera


def pad_square(scene: Scene, per_side: int = 16) -> np.ndarray:
    """Return the pad square's outline in its marker plane, (4 * per_side, 3) metres."""
    h = pad_half_size(scene)
    s = np.linspace(-h, h, per_side, endpoint=False)
    sides = [np.column_stack([s, np.full_like(s, -h)]),
             np.column_stack([np.full_like(s, h), s]),
             np.column_stack([-s, np.full_like(s, h)]),
             np.column_stack([np.full_like(s, -h), -s])]
    xy = np.vstack(sides)
    return np.column_stack([xy, np.zeros(len(xy))])


def square_mask(camera: Camera, R: np.ndarray, t: np.ndarray, scene: Scene) -> np.ndarray | None:
    """Return where the pad square at (R, t) covers the image (bool (H, W)), or None.

    None when the square is not in the picture at all (or not in front of the camera).
    """
    pts = pad_square(scene) @ np.asarray(R).T + np.asarray(t)
    pts = pts[pts[:, 2] > 1e-3]
    if len(pts) < 3:
        return None
    px = camera.project(pts)
    w, h = camera.width, camera.height
    if px[:, 0].max() < 0 or px[:, 1].max() < 0 or px[:, 0].min() > w or px[:, 1].min() > h:
        return None
    mask = np.zeros((h, w), np.uint8)
    hull = cv2.convexHull(np.round(np.clip(px, -4 * w, 4 * w) * 16).astype(np.int32))
    cv2.fillConvexPoly(mask, hull, 1, lineType=cv2.LINE_8, shift=4)
    return mask.astype(bool) if mask.any() else None


def with_second_pad(image: np.ndarray, camera: Camera, R: np.ndarray, t: np.ndarray,
                    scene: Scene = Scene(), imaging: Imaging = Imaging(),
                    seed: int = 0) -> np.ndarray:
    """Return ``image`` with a second pad seen at ``camera_R_marker`` R and centre t (m).

    The same scene (H, circle, perimeter, pad colour) as the first, rendered with the same
    imaging; a picture it does not reach is returned unchanged (the same array).
    """
    mask = square_mask(camera, R, t, scene)
    if mask is None:
        return image
    other = render(camera, R, t, scene, imaging, seed=seed).image
    out = image.copy()
    out[mask] = other[mask]
    return out
