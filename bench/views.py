# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""Views of the marker at a chosen size in the image (the small-H and tag benchmarks).

A marker's *image height* is the mean image length of the H's two outer leg edges (for a tag
of side = the H's height at the same pose, about its sides' length).
"""

from __future__ import annotations

from helipad_pose import Camera, HMarker
from helipad_pose.tools.render import look_at_pose
import numpy as np


def image_height_px(grid: np.ndarray) -> float:
    """Return the mean image length of the outer legs' edges B1 and B4 (grid (4, 4, 2), px)."""
    return float(np.mean([np.linalg.norm(grid[0, j] - grid[3, j]) for j in (0, 3)]))


def points_in_view(camera: Camera, points: np.ndarray, R: np.ndarray, t: np.ndarray,
                   margin: float = 3.0) -> bool:
    """Tell whether marker-plane points (N, 3) are all in the image, ``margin`` px inside."""
    Xc = np.asarray(points, float) @ R.T + t
    if np.any(Xc[:, 2] <= 0.2):
        return False
    px = camera.project(Xc)
    return bool(px.min() >= margin and px[:, 0].max() <= camera.width - 1 - margin
                and px[:, 1].max() <= camera.height - 1 - margin)


def view_with_height(rng: np.random.Generator, camera: Camera, marker: HMarker,
                     height_px: float, tilt_deg: tuple[float, float] = (0.0, 45.0),
                     keep_in_view: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Return a random view (camera_R_marker, camera_t_marker) of an H ``height_px`` tall.

    Tilt in ``tilt_deg``, any heading, roll within 20°, the H anywhere in the image with its
    whole outline (and the marker-plane points ``keep_in_view``, (N, 3)) inside; the range is
    solved for the height (to 0.5 %).
    """
    must = marker.grid_points if keep_in_view is None else np.vstack(
        [marker.grid_points, keep_in_view])
    for _ in range(200):
        tilt = rng.uniform(*tilt_deg)
        az, roll = rng.uniform(-180, 180), rng.uniform(-20, 20)
        off = (rng.uniform(-0.35, 0.35) * camera.width / camera.fx,
               rng.uniform(-0.35, 0.35) * camera.height / camera.fy)
        d = camera.fx * marker.height / height_px
        for _ in range(6):
            R, t = look_at_pose(d, tilt, az, roll, off)
            Xc = marker.grid_points @ R.T + t
            if np.any(Xc[:, 2] <= 0):
                break
            h = image_height_px(camera.project(Xc).reshape(4, 4, 2))
            if abs(h / height_px - 1) < 0.005:
                break
            d *= h / height_px
        if points_in_view(camera, must, R, t):
            return R, t
    raise RuntimeError(f'no view of an H {height_px:.0f} px tall in view')
