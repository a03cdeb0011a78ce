# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""The photometric fit's inputs: their checks, the start's twin and its grid points."""

from __future__ import annotations

import math

import numpy as np

from .results import PhotometricError
from ..camera import Camera
from ..errors import ImageFormatError
from ..marker import HALF_TURN, HMarker
from ..pose.model import jacobian_px


def check_image(image: np.ndarray, camera: Camera) -> np.ndarray:
    """Return ``image`` if it is a 2-D numeric image of the calibration's size.

    Raises:
        ImageFormatError: otherwise.
    """
    if not isinstance(image, np.ndarray) or image.ndim != 2 or image.dtype.kind not in 'uif':
        raise ImageFormatError('the photometric fit needs a 2-D grey image (e.g. '
                               'Estimator.prepare), got '
                               f'{getattr(image, "shape", type(image).__name__)}')
    if camera.width and camera.height and image.shape != (camera.height, camera.width):
        raise ImageFormatError(f'image is {image.shape[1]}x{image.shape[0]} but the camera '
                               f'calibration is for {camera.width}x{camera.height}')
    return image


def check_start(rotation: np.ndarray, translation: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray]:
    """Return the start pose as arrays, or raise PhotometricError for one the fit cannot use."""
    R = np.asarray(rotation, dtype=float)
    t = np.asarray(translation, dtype=float).reshape(-1)
    finite = bool(np.all(np.isfinite(R)) and np.all(np.isfinite(t))) \
        if R.shape == (3, 3) and t.shape == (3,) else False
    if not finite:
        raise PhotometricError('bad_start', 'start pose is not a finite (3, 3) rotation and '
                               '3-vector')
    if np.abs(R.T @ R - np.eye(3)).max() > 1e-6 or np.linalg.det(R) < 0:
        raise PhotometricError('bad_start', 'start rotation is not a rotation matrix')
    if t[2] <= 0:
        raise PhotometricError('behind_camera', f'the H centre is not in front of the camera '
                               f'(z = {t[2]:.3g} m)')
    return R, t


def twin(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Return the planar pose ambiguity's other rotation: the marker half turned about the ray.

    In an orthographic view along the ray v the turn (2 v vᵀ - I) maps the marker's image to
    itself turned half about its centre, which the H's own half turn undoes: a small, far H
    looks nearly the same in both poses, tilted oppositely about the image's axes.
    """
    v = t / np.linalg.norm(t)
    return (2.0 * np.outer(v, v) - np.eye(3)) @ R @ HALF_TURN


def grid_ideal(marker: HMarker, camera: Camera, R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Return (16, 2) the grid points in ideal pixels (NaN for those behind the camera)."""
    Xc = marker.grid_points @ R.T + t
    out = np.full((16, 2), np.nan)
    front = Xc[:, 2] > 1e-9
    out[front] = camera.normalized_to_ideal(Xc[front, :2] / Xc[front, 2:3])
    return out


def moved_px(grid: np.ndarray, start_grid: np.ndarray) -> float:
    """Return the RMS distance between two (16, 2) grids' points both in view, pixels."""
    d = grid - start_grid
    d = d[np.all(np.isfinite(d), axis=1)]
    return float(np.sqrt(np.mean(np.sum(d * d, axis=1)))) if len(d) else math.inf


def grid_jacobian(marker: HMarker, focal: tuple[float, float], R: np.ndarray, t: np.ndarray
                  ) -> np.ndarray | None:
    """Return (2k, 6) d(ideal px)/d[δt, ω] of the grid points in front of the camera."""
    X = marker.grid_points
    front = (X @ R.T + t)[:, 2] > 1e-9
    return jacobian_px(R, t, X[front], focal) if front.any() else None
