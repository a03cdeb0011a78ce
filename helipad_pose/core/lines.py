# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""Lines in the image: fits through edge points, intersections and vanishing points.

Homogeneous lines (a, b, c) with a² + b² = 1 in whatever 2D coordinates the points are given
(pixels or normalized image coordinates). One fitter serves the detector (edge points, with
outliers) and the pose methods (grid points).
"""

from __future__ import annotations

import numpy as np

from .errors import DegenerateGeometryError


def line_through(points: np.ndarray) -> np.ndarray:
    """Total-least-squares homogeneous line (a, b, c), a² + b² = 1, through (N, 2) points."""
    p = np.asarray(points, dtype=float)
    c = p.mean(axis=0)
    _, _, vt = np.linalg.svd(p - c)
    n = vt[-1]
    return np.array([n[0], n[1], -n @ c])


def fit_line(points: np.ndarray, outlier_passes: int = 2,
             ) -> tuple[np.ndarray, float, np.ndarray] | None:
    """Fit a total-least-squares line through points, dropping outliers beyond 3 MAD.

    Args:
        points: (N, 2) points.
        outlier_passes: how many fits to make, each dropping the points farther than 3 robust
            standard deviations (MAD, with a 0.05 floor in the points' units) for the next.

    Returns:
        (line, rms distance of the points it was fitted to, the points kept), or None for fewer
        than 3 points.
    """
    points = np.asarray(points, dtype=float)
    if len(points) < 3:
        return None
    for _ in range(max(outlier_passes, 1)):
        line = line_through(points)
        d = points @ line[:2] + line[2]
        mad = np.median(np.abs(d)) * 1.4826 + 0.05
        keep = np.abs(d) <= 3 * mad
        if keep.all() or keep.sum() < 3:
            break
        # The last pass's line stays the answer: the kept points seed the concurrent fit.
        points = points[keep]
    return line, float(np.sqrt(np.mean(d ** 2))), points


def grid_from_lines(lines_a: np.ndarray, lines_b: np.ndarray) -> np.ndarray:
    """(4, 4, 2) intersections ``A_i ∩ B_j`` of the 8 lines (inhomogeneous).

    Raises:
        DegenerateGeometryError: if an A line is parallel to a B line in the image.
    """
    h = np.cross(lines_a[:, None, :], lines_b[None, :, :])
    w = h[..., 2:3]
    scale = np.linalg.norm(h[..., :2], axis=-1, keepdims=True)
    if np.any(np.abs(w) <= 1e-12 * np.maximum(scale, 1e-300)):
        raise DegenerateGeometryError('an A line is parallel to a B line: no intersection')
    return h[..., :2] / w


def lines_from_grid(grid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Return the 4 A lines (grid rows) and 4 B lines (grid columns) fitted through a grid."""
    lines_a = np.array([line_through(grid[i, :]) for i in range(4)])
    lines_b = np.array([line_through(grid[:, j]) for j in range(4)])
    return lines_a, lines_b


def normalise_lines(lines: np.ndarray) -> np.ndarray:
    """Return the lines scaled to unit normals (a² + b² = 1)."""
    lines = np.asarray(lines, dtype=float)
    n = np.linalg.norm(lines[:, :2], axis=1, keepdims=True)
    if np.any(n < 1e-300):
        raise DegenerateGeometryError('a line has a zero normal')
    return lines / n


def vanishing_point_lsq(lines: np.ndarray) -> np.ndarray:
    """Homogeneous least-squares vanishing point of a set of lines (unit 3-vector).

    The null vector of the stacked (normalised) lines: it stays well defined when the image lines
    are parallel (the vanishing point at infinity, third component 0).

    Raises:
        DegenerateGeometryError: when the lines coincide (the point is not determined).
    """
    L = normalise_lines(lines)
    _, s, vt = np.linalg.svd(L)
    if s[1] < 1e-9 * s[0]:
        raise DegenerateGeometryError('the lines of a set coincide: no vanishing point')
    return vt[-1]
