# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""The H's pose fitted to its edge points directly, robustly: which edges belong to the H.

Each measured edge point lies on one of the 12 outline sides; for a pose, its residual is its
distance (ideal pixels) to the image of that side's marker line. A leg, a glint or a shadow
across the H gives edge points that lie on their own edge (the shadow's, the leg's), not on
the H's: as long as most points are the H's, a rigid marker cannot bend to them, and an
iteratively reweighted fit (Huber first, then Tukey's biweight, scale from the median absolute
residual) gives them no weight. Their indices are what the caller needs: the lines refitted
without them are the H's own.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import DegenerateGeometryError
from ..frames import exp_so3
from ..marker import HMarker, OUTLINE_SIDE_LINE
from ..small_solvers import solve


@dataclass(frozen=True)
class EdgePoseFit:
    """A pose fitted to edge points (camera optical frame).

    Attributes:
        rotation: (3, 3) camera_R_marker. translation: (3,) metres.
        weights: (N,) final robust weight of each point (0: not the H's edge).
        inlier: (N,) the points within the biweight's cut-off.
        scale_px: robust standard deviation of the inliers' residuals, ideal pixels.
        residuals: (N,) signed distances to their sides' lines, ideal pixels.
    """

    rotation: np.ndarray
    translation: np.ndarray
    weights: np.ndarray
    inlier: np.ndarray
    scale_px: float
    residuals: np.ndarray


def _plane_lines(marker: HMarker) -> np.ndarray:
    """Return each outline side's marker line (12, 3): a x + b y + c = 0 on the plane, metres."""
    out = np.empty((12, 3))
    for k, (s, i) in enumerate(OUTLINE_SIDE_LINE):
        out[k] = (0.0, 1.0, -marker.line_y[i]) if s == 'A' else (1.0, 0.0, -marker.line_x[i])
    return out


def side_lines(rotation: np.ndarray, translation: np.ndarray, K: np.ndarray,
               plane_lines: np.ndarray) -> np.ndarray:
    """Return the image lines (ideal pixels, unit normals) of marker-plane lines under a pose.

    The plane maps to the image by H = K [r1 r2 t]; a line L maps to H^-T L.
    """
    H = K @ np.column_stack([rotation[:, 0], rotation[:, 1], translation])
    try:
        Hi = np.linalg.inv(H)
    except np.linalg.LinAlgError as err:
        raise DegenerateGeometryError('the marker plane is seen edge-on') from err
    ln = plane_lines @ Hi              # rows: (H^-T L)ᵀ = Lᵀ H^-1
    n = np.sqrt(ln[:, 0] ** 2 + ln[:, 1] ** 2)
    if (n < 1e-300).any():
        raise DegenerateGeometryError('a side of the marker images to no line')
    return ln / n[:, None]


def fit_pose_to_edges(points: np.ndarray, sides: np.ndarray, marker: HMarker, K: np.ndarray,
                      rotation: np.ndarray, translation: np.ndarray, iterations: int = 10,
                      floor_px: float = 0.1) -> EdgePoseFit:
    """Fit the pose to edge points on the outline's sides, robustly (see the module docstring).

    Args:
        points: (N, 2) edge points, ideal pixels. sides: (N,) the side (0-11) of each.
        marker: the marking's dimensions. K: the camera matrix.
        rotation, translation: the starting pose (camera_R_marker, camera_t_marker, metres).
        iterations: Gauss-Newton steps (the first three Huber-weighted, the rest biweight).
        floor_px: least robust scale, ideal pixels.

    Raises:
        DegenerateGeometryError: fewer than 6 points, a singular fit, or the marker behind the
            camera.
    """
    if len(points) < 6:
        raise DegenerateGeometryError('fewer than 6 edge points to fit a pose to')
    plane = _plane_lines(marker)
    R = np.asarray(rotation, dtype=float)
    t = np.asarray(translation, dtype=float)
    ph = np.column_stack([points, np.ones(len(points))])

    def residuals(R_: np.ndarray, t_: np.ndarray) -> np.ndarray:
        ln = side_lines(R_, t_, K, plane)
        return np.einsum('ij,ij->i', ln[sides], ph)

    eps_t = 1e-6 * max(float(np.linalg.norm(t)), 1e-3)
    eps_r = 1e-6
    r = residuals(R, t)
    w = np.ones(len(points))
    scale = floor_px
    for it in range(iterations):
        scale = max(1.4826 * float(np.median(np.abs(r))), floor_px)
        a = np.abs(r)
        if it < 3:
            k = 1.345 * scale
            w = np.minimum(1.0, k / np.maximum(a, 1e-300))
        else:
            c = 4.685 * scale
            w = np.where(a < c, (1.0 - (a / c) ** 2) ** 2, 0.0)
        if np.count_nonzero(w) < 6:
            raise DegenerateGeometryError('too few edge points agree on a pose')
        # Numerical Jacobian: six small pose changes, the 12 lines each (cheap) and every point.
        J = np.empty((len(points), 6))
        for j in range(3):
            dt = np.zeros(3)
            dt[j] = eps_t
            J[:, j] = (residuals(R, t + dt) - r) / eps_t
            dw = np.zeros(3)
            dw[j] = eps_r
            J[:, 3 + j] = (residuals(exp_so3(dw) @ R, t) - r) / eps_r
        JtW = J.T * w
        A = JtW @ J
        A.ravel()[::7] += 1e-9 * (np.trace(A) / 6 + 1e-300)
        step = solve(A, -(JtW @ r))
        if step is None or not np.all(np.isfinite(step)):
            raise DegenerateGeometryError('the edge fit is singular')
        R = exp_so3(step[3:]) @ R
        t = t + step[:3]
        if t[2] <= 0:
            raise DegenerateGeometryError('the marker moved behind the camera')
        r = residuals(R, t)
        if np.abs(J @ step).max() < 1e-3:
            break
    c = 4.685 * scale
    inlier = np.abs(r) < c
    return EdgePoseFit(R, t, w, inlier, scale, r)
