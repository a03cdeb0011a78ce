# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""Stage 4, checks: whether a fitted candidate is the configured marker.

Polarity and contrast, then the paper's test: the cross ratios of the four intersections along
each line must match the marker's, within the measurement's own uncertainty (point noise from
the line fits, and a systematic growth or shrinkage of the H's strokes that follows the
measured edge width).
"""

from __future__ import annotations

import math

import numpy as np

from .config import DetectorConfig
from .edges import median
from .results import Candidate, MarkerLines, Rejection
from ..camera import Camera
from ..marker import HMarker


#: How the four points along an A (resp. B) line move when every edge of the H moves outward by
#: one unit (blur, ink spread): (outer, inner, inner, outer) along A; (leg end, cross arm,
#: cross arm, leg end) along B, in the grid's order.
_GROWTH = {'A': np.array([-1.0, 1.0, -1.0, 1.0]), 'B': np.array([-1.0, -1.0, 1.0, 1.0])}


def log_cross_ratio_allowance(rows: np.ndarray | list[np.ndarray], noise_px: float,
                              bias_px: float, line_set: str) -> float:
    """Return how far the mean log cross ratio of point rows may stray from the truth.

    Three standard deviations of random point noise, plus the effect of a systematic growth or
    shrinkage of the H by ``bias_px`` (which changes the stroke widths, so it matters along A
    lines and hardly along B lines).

    Edge errors of one H are alike along all its parallel lines, so the rows are taken as fully
    correlated: no averaging gain. ``rows``: (R, 4, 2) points, four along each line (all rows
    at once).
    """
    p = np.asarray(rows, dtype=float)
    rel = p - p[:, :1]
    d = np.sqrt(np.einsum('rki,rki->rk', rel, rel))        # positions along each line
    a, b, c, e = d.T
    grad = np.stack([-1 / (b - a) + 1 / (c - a), 1 / (b - a) + 1 / (e - b),
                     -1 / (e - c) - 1 / (c - a), 1 / (e - c) - 1 / (e - b)], axis=1)
    out = (3.0 * noise_px * np.sqrt(np.einsum('rk,rk->r', grad, grad))
           + bias_px * np.abs(grad @ _GROWTH[line_set]))
    return float(out.mean())


def _cross_ratios(rows: np.ndarray) -> np.ndarray:
    """Cross ratios of (R, 4, 2) point rows, as :func:`~helipad_pose.core.marker.cross_ratio`."""
    # The four distances |01|, |23|, |02|, |13| of every row in one pass.
    dd = rows[:, _CR_TO] - rows[:, _CR_FROM]
    d01, d23, d02, d13 = np.sqrt(np.einsum('rki,rki->kr', dd, dd))
    return d01 * d23 / (d02 * d13)


_CR_FROM, _CR_TO = np.array([0, 2, 0, 1]), np.array([1, 3, 2, 3])


def edge_bias_px(width_px: float, cfg: DetectorConfig) -> float:
    """Return the systematic edge displacement the cross-ratio test allows for, pixels."""
    return max(cfg.edge_bias_px, cfg.edge_bias_per_width * width_px)


def grid_cross_ratios(grid: np.ndarray, rms_a: np.ndarray, rms_b: np.ndarray,
                      ) -> tuple[float, float]:
    """Return the (A, B) cross ratios of a grid, averaged over its lines by how well each fits.

    Along each A line (grid row) and each B line (grid column), weighted by the inverse
    variance of the line's fit to its edge points (``rms_a``, ``rms_b``, pixels): motion blur
    smears leg ends, and a smeared line must not decide. Any planar units (the ratio is
    invariant under the camera matrix).
    """
    wa, wb = 1.0 / (0.05 ** 2 + rms_a ** 2), 1.0 / (0.05 ** 2 + rms_b ** 2)
    grid = np.asarray(grid, dtype=float)
    cr = _cross_ratios(np.concatenate([grid, grid.transpose(1, 0, 2)]))   # rows, then columns
    return float(cr[:4] @ wa / wa.sum()), float(cr[4:] @ wb / wb.sum())


def grid_weights(rms_a: np.ndarray, rms_b: np.ndarray, measured_a: np.ndarray | None = None,
                 measured_b: np.ndarray | None = None, corners_only: bool = True) -> np.ndarray:
    """Return the (4, 4) relative weights of the grid points for the pose fit, mean 1.

    Each point ``A_i ∩ B_j`` is weighted by the inverse variance of its two lines' fits to
    their edge points (``rms_a``, ``rms_b``, pixels); a point on a line not measured
    (``measured_a``/``measured_b`` False) gets none. With ``corners_only``, the four grid points
    that are not outline corners (outer leg edges at the cross-arm heights) get none either:
    they add no measurement of their own but re-use the cross-arm lines, which would then
    count double (measured: 40 % more range error with them than with the 12 corners alone).
    """
    ra = rms_a if measured_a is None else np.where(measured_a, rms_a, 0.0)
    rb = rms_b if measured_b is None else np.where(measured_b, rms_b, 0.0)
    weights = 1.0 / (0.05 ** 2 + ra[:, None] ** 2 + rb[None, :] ** 2)
    if measured_a is not None:
        weights *= measured_a[:, None]
    if measured_b is not None:
        weights *= measured_b[None, :]
    if corners_only:
        weights[1:3, 0] = weights[1:3, 3] = 0.0
    used = weights[weights > 0]
    return weights / (used.sum() / used.size)          # their mean (np.mean's own sum)


def check_candidate(fit: MarkerLines, camera: Camera, marker: HMarker, cfg: DetectorConfig,
                    outline_px: np.ndarray) -> Candidate | Rejection:
    """Return the candidate a line fit gives, or why it is not the configured marker."""
    edges = fit.edges
    polarity = 'light' if edges.sign > 0 else 'dark'
    if cfg.polarity != 'auto' and polarity != cfg.polarity:
        return Rejection('checks', 'polarity', f'{polarity} H, but polarity is {cfg.polarity}')
    contrast = fit.contrast
    if contrast < cfg.min_contrast:
        return Rejection('checks', 'contrast',
                         f'contrast {contrast:.1f} below {cfg.min_contrast:.1f}')
    grid = fit.grid
    ra, rb = fit.rms_a, fit.rms_b
    cr_a, cr_b = grid_cross_ratios(grid, ra, rb)
    # Small markers measure small cross ratios poorly: allow for the measurement's noise and a
    # systematic edge bias where that exceeds the relative tolerance.
    grid_px = camera.normalized_to_ideal(grid.reshape(16, 2)).reshape(4, 4, 2)
    # A grid point is the crossing of two lines fitted to many edge points: its noise is well
    # below the edge points' scatter about the line.
    noise = max(0.1, 0.5 * median(np.concatenate([ra, rb])))
    # The points along an A line are its crossings with the B lines: their bias follows the
    # blur of the B lines' edges, and the other way round.
    width_a, width_b = edges.width_px
    allow_a = log_cross_ratio_allowance(grid_px, noise, edge_bias_px(width_b, cfg), 'A')
    allow_b = log_cross_ratio_allowance(grid_px.transpose(1, 0, 2), noise,
                                        edge_bias_px(width_a, cfg), 'B')
    lim = math.log1p(cfg.cross_ratio_tolerance)
    expected_a, expected_b = marker.cross_ratio_a, marker.cross_ratio_b
    if (abs(math.log(max(cr_a, 1e-12) / expected_a)) > max(lim, allow_a)
            or abs(math.log(max(cr_b, 1e-12) / expected_b)) > max(lim, allow_b)):
        return Rejection('checks', 'cross_ratio',
                         f'cross ratios ({cr_a:.3f}, {cr_b:.3f}) do not match the marker '
                         f'({expected_a:.3f}, {expected_b:.3f})')
    return Candidate(fit.lines_a, fit.lines_b, grid, grid_weights(ra, rb), polarity, contrast,
                     edges.support,
                     (cr_a, cr_b), outline_px, fit.free_a, fit.free_b, max(edges.width_px))
