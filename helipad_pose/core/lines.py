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
from .small_solvers import svd


def line_through(points: np.ndarray) -> np.ndarray:
    """Total-least-squares homogeneous line (a, b, c), a² + b² = 1, through (N, 2) points."""
    p = np.asarray(points, dtype=float)
    c = p.mean(axis=0)
    _, _, vt = svd(p - c)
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


def grouped_scatter(points: np.ndarray, labels: np.ndarray, n: int,
                    weights: np.ndarray | None = None) -> tuple[np.ndarray, ...]:
    """Return per-group point counts, centroids and scatter sums, in one pass each.

    Args:
        points: (N, 2) points.
        labels: (N,) group of each point, 0 .. n-1.
        n: the number of groups.
        weights: optionally (N,) weight of each point (e.g. 0 for a point left out).

    Returns:
        (count, cx, cy, sxx, sxy, syy), each (n,): weighted sums of the centred products per
        group (an empty group has count 0 and centroid 0).
    """
    x, y = points[:, 0], points[:, 1]
    if weights is None:
        cnt = np.bincount(labels, minlength=n).astype(float)
        wx, wy = x, y
    else:
        cnt = np.bincount(labels, weights, n)
        wx, wy = weights * x, weights * y
    safe = np.maximum(cnt, 1.0)
    cx = np.bincount(labels, wx, n) / safe
    cy = np.bincount(labels, wy, n) / safe
    dx, dy = x - cx[labels], y - cy[labels]
    wdx, wdy = (dx, dy) if weights is None else (weights * dx, weights * dy)
    return (cnt, cx, cy, np.bincount(labels, wdx * dx, n), np.bincount(labels, wdx * dy, n),
            np.bincount(labels, wdy * dy, n))


def group_median(values: np.ndarray, labels: np.ndarray, n: int) -> np.ndarray:
    """Return the median of ``values`` per label 0..n-1 (labels with no values: NaN)."""
    order = np.lexsort((values, labels))
    count = np.bincount(labels, minlength=n)
    start = np.cumsum(count) - count
    v = values[order]
    lo = np.clip(start + (count - 1) // 2, 0, max(len(v) - 1, 0))
    hi = np.clip(start + count // 2, 0, max(len(v) - 1, 0))
    out = 0.5 * (v[lo] + v[hi]) if len(v) else np.full(n, np.nan)
    return np.where(count > 0, out, np.nan)


def grid_from_lines(lines_a: np.ndarray, lines_b: np.ndarray) -> np.ndarray:
    """(4, 4, 2) intersections ``A_i ∩ B_j`` of the 8 lines (inhomogeneous).

    Raises:
        DegenerateGeometryError: if an A line is parallel to a B line in the image.
    """
    a = np.asarray(lines_a, dtype=float)[:, None, :]
    b = np.asarray(lines_b, dtype=float)[None, :, :]
    # The cross products written out (np.cross is slow on small arrays).
    hx = a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1]
    hy = a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2]
    w = a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]
    if (np.abs(w) <= 1e-12 * np.maximum(np.hypot(hx, hy), 1e-300)).any():
        raise DegenerateGeometryError('an A line is parallel to a B line: no intersection')
    out = np.empty(hx.shape + (2,))   # filled in place: np.stack costs more than the divisions
    np.divide(hx, w, out=out[..., 0])
    np.divide(hy, w, out=out[..., 1])
    return out


def lines_from_grid(grid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Return the 4 A lines (grid rows) and 4 B lines (grid columns) fitted through a grid."""
    lines_a = np.array([line_through(grid[i, :]) for i in range(4)])
    lines_b = np.array([line_through(grid[:, j]) for j in range(4)])
    return lines_a, lines_b


def normalise_lines(lines: np.ndarray) -> np.ndarray:
    """Return the lines scaled to unit normals (a² + b² = 1)."""
    lines = np.asarray(lines, dtype=float)
    n = np.sqrt(np.einsum('ij,ij->i', lines[:, :2], lines[:, :2]))[:, None]
    if (n < 1e-300).any():
        raise DegenerateGeometryError('a line has a zero normal')
    return lines / n


def vanishing_point_lsq(lines: np.ndarray, normalised: bool = False) -> np.ndarray:
    """Homogeneous least-squares vanishing point of a set of lines (unit 3-vector).

    The null vector of the stacked (normalised) lines: it stays well defined when the image lines
    are parallel (the vanishing point at infinity, third component 0).

    ``normalised``: the lines come from :func:`normalise_lines` already.

    Raises:
        DegenerateGeometryError: when the lines coincide (the point is not determined).
    """
    L = lines if normalised else normalise_lines(lines)
    _, s, vt = svd(L)
    if s[1] < 1e-9 * s[0]:
        raise DegenerateGeometryError('the lines of a set coincide: no vanishing point')
    return vt[-1]


def fit_labelled_lines(points: np.ndarray, labels: np.ndarray, n_lines: int, passes: int = 2,
                       scatter: tuple[np.ndarray, ...] | None = None,
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Fit total-least-squares lines through labelled points, all lines at once (closed form).

    Each line is the principal axis of its points (the angle of a 2×2 scatter matrix, no
    eigen-solver); points farther than 3 RMS (+ 0.05) from their line are dropped and the line
    re-fitted, ``passes`` times in all.

    Args:
        points: (N, 2) points (any planar units, e.g. ideal pixels).
        labels: (N,) line index of each point, 0 .. n_lines - 1.
        n_lines: number of lines.
        scatter: optionally :func:`grouped_scatter` of all the points (the first pass's sums,
            when the caller has them already).

    Returns:
        (lines (n_lines, 3) with a² + b² = 1, RMS point-line distance (n_lines,), points kept
        (n_lines,), extent of the kept points along the line (n_lines,)); lines with fewer than
        3 points are NaN.
    """
    p = np.asarray(points, dtype=float)
    lab = np.asarray(labels)
    keep = np.ones(len(p), bool)
    rms = np.full(n_lines, np.inf)
    n = np.zeros(n_lines)
    nx = ny = cx = cy = np.full(n_lines, np.nan)
    for k in range(passes):
        w = keep.astype(float)
        # The first pass keeps every point (w = 1): the caller's sums, when it has them.
        n, cx, cy, sxx, sxy, syy = scatter if k == 0 and scatter is not None else \
            grouped_scatter(p, lab, n_lines, w)
        nn = np.maximum(n, 1.0)
        dx, dy = p[:, 0] - cx[lab], p[:, 1] - cy[lab]
        theta = 0.5 * np.arctan2(2 * sxy, sxx - syy)          # direction of the major axis
        nx, ny = -np.sin(theta), np.cos(theta)
        d = dx * nx[lab] + dy * ny[lab]
        rms = np.sqrt(np.bincount(lab, w * d * d, n_lines) / nn)
        keep = np.abs(d) <= 3.0 * rms[lab] + 0.05
    # The last pass's lines (columns filled in place: np.stack costs more than the sums).
    lines = np.empty((n_lines, 3))
    lines[:, 0], lines[:, 1], lines[:, 2] = nx, ny, -(nx * cx + ny * cy)
    along = (p[:, 0] * -lines[lab, 1] + p[:, 1] * lines[lab, 0])
    hi = np.full(n_lines, -np.inf)
    lo = np.full(n_lines, np.inf)
    np.maximum.at(hi, lab[keep], along[keep])
    np.minimum.at(lo, lab[keep], along[keep])
    extent = np.where(n > 0, hi - np.where(n > 0, lo, 0.0), 0.0)
    lines[n < 3] = np.nan
    return lines, rms, n, extent


def fit_through_vanishing_point(points: np.ndarray, labels: np.ndarray, lines: np.ndarray,
                                count: np.ndarray, extent: np.ndarray, K: np.ndarray,
                                scatter: tuple[np.ndarray, ...] | None = None,
                                ) -> tuple[np.ndarray, np.ndarray]:
    """Re-fit the lines of each set of four through their common vanishing point (closed form).

    The lines of set A (or B) are parallel on the ground, so their images meet in one point;
    fitting them through it lets the long, well-measured lines fix the direction of the short
    ones (the leg ends). The point is the least-squares null vector of the free fits, each
    weighted by how well its direction is measured (points × extent², normalized camera
    coordinates); each line is then the total-least-squares line through it: the principal
    axis of its points' scatter about the point (parallel lines when it is at infinity).
    Lines 4k .. 4k + 3 form set k: one set, or A and B in the same array operations.

    Args:
        points: (N, 2) edge points, ideal pixels; labels: (N,) line index 0..len(lines)-1.
        lines: (n, 3) the free fits (ideal pixels), n = 4 or 8; count/extent: their points
            and extent.
        K: the camera matrix.
        scatter: optionally :func:`grouped_scatter` of the points (when the caller has it).

    Returns:
        ((n, 3) concurrent lines, a² + b² = 1, ideal pixels; (n,) RMS point-line distances).
    """
    n = len(lines)
    ln = lines @ K
    ln /= np.hypot(ln[:, 0], ln[:, 1])[:, None]
    w = np.sqrt(count * extent ** 2)
    line_set = np.arange(n) // 4
    wr = w.reshape(-1, 4)                   # each set's weights relative to its largest
    wl = ln * (wr / wr.max(axis=1, keepdims=True)).reshape(n)[:, None]
    v = np.array([K @ svd(wl[k:k + 4])[2][-1]
                  for k in range(0, n, 4)])[line_set]  # vanishing points, ideal px (hom.)
    cnt, cx, cy, sxx, sxy, syy = grouped_scatter(points, labels, n) if scatter is None \
        else scatter
    finite = np.abs(v[:, 2]) > 1e-12 * np.hypot(v[:, 0], v[:, 1])
    vz = np.where(finite, v[:, 2], 1.0)
    # Scatter about the point: S_c + N (c - v)(c - v)ᵀ; at infinity all along its direction.
    ux, uy = cx - v[:, 0] / vz, cy - v[:, 1] / vz
    theta = np.where(finite, 0.5 * np.arctan2(2 * (sxy + cnt * ux * uy),
                                              (sxx + cnt * ux * ux) - (syy + cnt * uy * uy)),
                     np.arctan2(v[:, 1], v[:, 0]))
    nx, ny = -np.sin(theta), np.cos(theta)
    c = np.where(finite, -(nx * v[:, 0] + ny * v[:, 1]) / vz, -(nx * cx + ny * cy))
    d = points[:, 0] * nx[labels] + points[:, 1] * ny[labels] + c[labels]
    rms = np.sqrt(np.bincount(labels, d * d, n) / cnt)
    out = np.empty((n, 3))
    out[:, 0], out[:, 1], out[:, 2] = nx, ny, c
    return out, rms
