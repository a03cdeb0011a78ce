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
from .lines import SIDE_TO_LINE
from .results import Candidate, MarkerLines, Rejection
from ..camera import Camera
from ..errors import DegenerateGeometryError
from ..lines import grid_from_lines
from ..marker import HMarker
from ..pose.uncertainty import evidence_from_points, systematic_px


#: How the four points along an A (resp. B) line move when every edge of the H moves outward by
#: one unit (blur, ink spread): (outer, inner, inner, outer) along A; (leg end, cross arm,
#: cross arm, leg end) along B, in the grid's order.
_GROWTH = {'A': np.array([-1.0, 1.0, -1.0, 1.0]), 'B': np.array([-1.0, -1.0, 1.0, 1.0])}


def cross_ratio_sensitivity(rows: np.ndarray, line_set: str) -> tuple[float, float]:
    """Return how the mean log cross ratio of point rows responds to point noise and to growth.

    (RMS gradient with respect to the four points' positions along their line, per pixel of
    independent noise; derivative with respect to a growth of the H by one pixel), averaged
    over the rows. ``rows``: (R, 4, 2) points, four along each line.
    """
    p = np.asarray(rows, dtype=float)
    rel = p - p[:, :1]
    d = np.sqrt(np.einsum('rki,rki->rk', rel, rel))        # positions along each line
    a, b, c, e = d.T
    grad = np.stack([-1 / (b - a) + 1 / (c - a), 1 / (b - a) + 1 / (e - b),
                     -1 / (e - c) - 1 / (c - a), 1 / (e - c) - 1 / (e - b)], axis=1)
    return (float(np.sqrt(np.einsum('rk,rk->r', grad, grad)).mean()),
            float((grad @ _GROWTH[line_set]).mean()))


def _cross_ratios(rows: np.ndarray) -> np.ndarray:
    """Cross ratios of (R, 4, 2) point rows, as :func:`~helipad_pose.core.marker.cross_ratio`."""
    # The four distances |01|, |23|, |02|, |13| of every row in one pass.
    dd = rows[:, _CR_TO] - rows[:, _CR_FROM]
    d01, d23, d02, d13 = np.sqrt(np.einsum('rki,rki->kr', dd, dd))
    return d01 * d23 / (d02 * d13)


_CR_FROM, _CR_TO = np.array([0, 2, 0, 1]), np.array([1, 3, 2, 3])


def edge_bias_px(width_px: float, cfg: DetectorConfig, clipped: bool = False) -> float:
    """Return the systematic edge displacement the cross-ratio test allows for, pixels."""
    per_width = cfg.clipped_bias_per_width if clipped else cfg.edge_bias_per_width
    return max(cfg.edge_bias_px, per_width * width_px)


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


#: Which side of each marker line (A1-A4, B1-B4) the paint lies on, seen from the H's centre:
#: +1 toward it, -1 away from it (B2 and B3, the legs' inner edges, face the bays).
_PAINT_TOWARD_CENTRE = np.array([1.0, 1.0, 1.0, 1.0, 1.0, -1.0, -1.0, 1.0])


def shrink_lines(lines: np.ndarray, K: np.ndarray, centre: np.ndarray,
                 growth_a: float, growth_b: float) -> np.ndarray:
    """Return the 8 marker lines moved toward the paint by the H's growth, normalized coords.

    Blur through a camera's tone curve, clipping and bloom, ink spread or a threshold move every
    edge of the H the same way: a bright H looks wider by ``growth`` ideal pixels on each side,
    a dark one narrower (negative growth). ``growth_a`` applies to the A lines (leg ends and
    cross-arm sides), ``growth_b`` to the B lines (leg sides): motion blur widens only the edges
    across it.

    Args:
        lines: (8, 3) A1-A4, B1-B4, normalized coordinates.
        K: the camera matrix (ideal pixels = K · normalized).
        centre: (2,) a point inside the H (its centre), normalized coordinates.
        growth_a: the A lines' growth, ideal pixels.
        growth_b: the B lines' growth, ideal pixels.
    """
    ideal = lines @ np.linalg.inv(K)          # l_ideal = K^-T l (rows)
    ideal = ideal / np.sqrt(np.einsum('ij,ij->i', ideal[:, :2], ideal[:, :2]))[:, None]
    c = K @ np.array([centre[0], centre[1], 1.0])
    toward = np.sign(ideal @ c) * _PAINT_TOWARD_CENTRE     # sign of the paint's side
    shift = np.concatenate([np.full(4, growth_a), np.full(4, growth_b)])
    ideal = ideal.copy()
    ideal[:, 2] -= toward * shift
    out = ideal @ K
    return out / np.sqrt(np.einsum('ij,ij->i', out[:, :2], out[:, :2]))[:, None]


def estimate_growth(cr: tuple[float, float], grid_px: np.ndarray, noise_px: float,
                    marker: HMarker) -> tuple[tuple[float, float], np.ndarray]:
    """Return the H's growth on its A and B lines and its noise, from the cross ratios.

    Ideal pixels. The cross ratio along the A lines (of their crossings with the B lines)
    depends on the B lines alone, and the other way round: each set's growth is the shift of
    its lines that brings the measured cross ratio to the marker's, to first order (the log
    cross ratios are close to linear in a growth of a few pixels; a line's shift moves its
    crossings along the other set's lines by about as much). Its noise is what the grid
    points' (``noise_px``) gives it.

    Args:
        cr: the measured (A, B) cross ratios.
        grid_px: (4, 4, 2) the grid, ideal pixels.
        noise_px: the grid points' noise, ideal pixels.
        marker: the configured marking.

    Returns:
        ((A lines, B lines) growth, (2,) their sigmas).
    """
    n_a, gain_a = cross_ratio_sensitivity(grid_px, 'A')
    n_b, gain_b = cross_ratio_sensitivity(grid_px.transpose(1, 0, 2), 'B')
    gain_a = gain_a if abs(gain_a) > 1e-12 else 1e-12
    gain_b = gain_b if abs(gain_b) > 1e-12 else 1e-12
    # Along A the B lines' growth shows, along B the A lines'.
    g_b = math.log(max(cr[0], 1e-12) / marker.cross_ratio_a) / gain_a
    g_a = math.log(max(cr[1], 1e-12) / marker.cross_ratio_b) / gain_b
    sigma = np.array([noise_px * n_b / abs(gain_b), noise_px * n_a / abs(gain_a)])
    return (g_a, g_b), sigma


#: How far the two sets' growths may differ beside their noise and widths, ideal pixels.
_ALIKE_PX = 0.15
#: How far bloom may move a clipped light H's lines beyond what blur explains, ideal pixels.
_BLOOM_PX = 1.0
#: How far a light H's lines may seem to have moved inward beside their noise, ideal pixels.
_INWARD_PX = 0.3


def check_growth(growth: tuple[float, float], sigma: np.ndarray, widths: tuple[float, float],
                 cfg: DetectorConfig, clipped: bool, light: bool = False,
                 paint_clipped: bool = False) -> tuple[tuple[float, float], str, bool]:
    """Judge the H's growth on its A and B lines.

    Returns (the growth to correct for, '' or why not the marker, whether only the pixels
    can tell).

    The cross ratios are the marker's only when the lines are moved back by a growth that the
    edges' blur explains (a fraction of each set's edge width, more where the paint or the pad
    is clipped) and three sigmas of noise; and both sets must have grown alike unless their
    edge widths differ (motion blur widens only one set). An H whose strokes are not the
    configured ones (a helideck H taken for an ICAO one) needs a growth that its blur does not
    explain, or one set grown three times the other.
    The exception is a light H whose paint is clipped: bloom spills charge from its clipped
    strokes beyond any blur's reach, more on some sides than on others (rendered
    overexposure: growths of 1.5-4.4 px where blur allows 1.4-2.2, the two sets up to 3.4 px
    apart). Its outward growth, up to :data:`_BLOOM_PX` beyond those bounds, is corrected for
    as measured and left for the photometric fit to confirm (its clipped pixels one-sided,
    the marking's proportions tested). The rendered growths passed them by at most 0.7 px,
    but one by 2.8 (A +4.4 px, B +0.9), whose fit came out 10° off with the sRGB tone curve
    (its blur collapsed to nothing). Not a dark H's: a clipped pad thins it as a thinner
    marking would look (an ICAO H searched as the helideck's then passed 3 times in 48
    overexposed or glinting frames); nor a light H whose pad alone is clipped, at black
    (nothing there blooms).
    A light H's lines must not have moved inward: blur through a tone curve,
    clipping and bloom only widen it, so thinner strokes are another marking's (an ICAO H
    searched as the helideck's, motion-blurred: found 29 % of the range too far before). On
    the conditions benchmark's renders every light H found grew (by 0.08 px or more, three
    sigmas down; a dark H shrinks, through the same tone curve, so its sign says nothing).
    A growth not clear of its noise is shrunk toward zero (g² / (g² + (2σ)²)) before it is
    corrected for, so that correcting it does not add more error than it removes.

    Args:
        growth: (A lines, B lines) from :func:`estimate_growth`, ideal pixels.
        sigma: their noise (both from :func:`estimate_growth`).
        widths: the sets' edge widths (10-90 %), pixels.
        cfg: the detector's settings (the allowances per width).
        clipped: whether the paint or the pad is clipped (a larger allowance).
        light: the H is lighter than the pad (its lines may not move inward).
        paint_clipped: whether the paint itself is clipped (a light H's may bloom).
    """
    g = np.array(growth, dtype=float)
    w = np.asarray(widths, dtype=float)
    slack = 3.0 * sigma
    bound = np.array([edge_bias_px(x, cfg, clipped) for x in w]) + slack
    per_width = cfg.clipped_bias_per_width if clipped else cfg.edge_bias_per_width
    alike = per_width * abs(w[0] - w[1]) + _ALIKE_PX + math.sqrt(float(slack @ slack))
    excess = max(float(np.max(np.abs(g) - bound)), float(abs(g[0] - g[1]) - alike))
    bloom = paint_clipped and light and bool((g > 0).all()) and excess <= _BLOOM_PX
    for k, name in enumerate(('A', 'B')):
        if light and g[k] + slack[k] < -_INWARD_PX:
            return (0.0, 0.0), (f"the light H's {name} lines moved inward ({g[k]:+.2f} px): "
                                "thinner strokes than the marker's"), False
        if abs(g[k]) > bound[k] and not bloom:
            return (0.0, 0.0), (f'growth of the {name} lines {g[k]:+.2f} px beyond '
                                f'{bound[k]:.2f} px'), False
    if abs(g[0] - g[1]) > alike and not bloom:
        return (0.0, 0.0), (f'the A and B lines grew unalike ({g[0]:+.2f} and {g[1]:+.2f} px, '
                            f'at most {alike:.2f} px apart)'), False
    unconfirmed = excess > 0
    var = sigma ** 2
    if abs(g[0] - g[1]) <= 3.0 * math.sqrt(var.sum()):
        inv = 1.0 / var
        g[:] = float(g @ inv / inv.sum())
        var[:] = 1.0 / inv.sum()
    g *= g * g / (g * g + 4.0 * var)
    return (float(g[0]), float(g[1])), '', unconfirmed


def check_candidate(fit: MarkerLines, camera: Camera, marker: HMarker, cfg: DetectorConfig,
                    outline_px: np.ndarray, clipped: bool = False, paint_clipped: bool = False,
                    ) -> Candidate | Rejection:
    """Return the candidate a line fit gives, or why it is not the configured marker.

    ``clipped``: the H's paint or the pad is clipped at the sensor's white (or black) level,
    which moves its edges further than blur alone (see
    :attr:`DetectorConfig.clipped_bias_per_width`); ``paint_clipped``: the paint itself (see
    :func:`check_growth`).
    The candidate's lines and grid are corrected for the H's growth measured by its cross
    ratios (:func:`estimate_growth`); its free lines are left as fitted.
    """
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
    K = camera.K
    width_a, width_b = edges.width_px
    raw, sigma = estimate_growth((cr_a, cr_b), grid_px, noise, marker)
    growth, why, bloomed = check_growth(raw, sigma, (width_a, width_b), cfg, clipped,
                                        polarity == 'light', paint_clipped)
    if why:
        return Rejection('checks', 'cross_ratio',
                         f"cross ratios ({cr_a:.3f}, {cr_b:.3f}) are not the marker's "
                         f'({marker.cross_ratio_a:.3f}, {marker.cross_ratio_b:.3f}): {why}')
    lines = shrink_lines(np.concatenate([fit.lines_a, fit.lines_b]), K,
                         grid.reshape(16, 2).mean(axis=0), *growth)
    try:
        grid = grid_from_lines(lines[:4], lines[4:])
    except DegenerateGeometryError:
        return Rejection('checks', 'growth', 'lines corrected for growth do not intersect')
    ideal = lines @ np.linalg.inv(K)
    # The strokes across the A lines (the cross arm) and across the B lines (the legs).
    strokes = (float(np.linalg.norm(grid_px[1, 1:3].mean(axis=0) - grid_px[2, 1:3].mean(axis=0))),
               float(np.linalg.norm(grid_px[1:3, 0].mean(axis=0) - grid_px[1:3, 1].mean(axis=0))))
    evidence = evidence_from_points(ideal, edges.points, SIDE_TO_LINE[edges.side],
                                    max(edges.width_px),
                                    systematic_px(growth, tuple(sigma), edges.width_px, strokes,
                                                  float(np.ptp(grid_px.reshape(16, 2),
                                                               axis=0).max())))
    return Candidate(lines[:4], lines[4:], grid, grid_weights(ra, rb), polarity, contrast,
                     edges.support, (cr_a, cr_b), outline_px, fit.free_a, fit.free_b,
                     max(edges.width_px), growth, evidence,
                     'a line rests on two edge points' if fit.thin else
                     'a clipped H grew beyond its blur' if bloomed else '')
