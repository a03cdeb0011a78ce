# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""One tracked frame: the H's lines measured around a predicted pose, and the pose they give.

Lines are identified by the prediction alone (never by their look), so a partly visible H
gives a pose from whatever lines of both sets are in view.
"""

from __future__ import annotations

from dataclasses import dataclass
import math

import numpy as np

from .config import LINE_NAMES, TrackingConfig
from .sides import measure_sides
from ..camera import Camera
from ..detection import Candidate, Rejection
from ..detection.checks import grid_cross_ratios, grid_weights, shrink_lines
from ..detection.edges import median
from ..detection.lines import ideal_lines_to_normalized, SIDE_TO_LINE
from ..errors import DegenerateGeometryError
from ..estimator import Detection, Estimator
from ..lines import (fit_labelled_lines, fit_through_vanishing_point, grid_from_lines,
                     grouped_scatter, normalise_lines, vanishing_point_lsq)
from ..marker import grid_to_corners, HALF_TURN, HMarker
from ..pose import refine_pose
from ..pose.model import marker_lines, orthogonality_defect_deg
from ..pose.uncertainty import evidence_from_points, systematic_px


#: The edges' blur width assumed when no full detection has measured it, pixels.
DEFAULT_EDGE_WIDTH_PX = 2.5


@dataclass
class TrackedCandidate:
    """The lines measured around a prediction, ready for the pose step.

    ``candidate`` uses the detector's conventions (normalized coordinates); for a partial view
    its unmeasured lines are the predicted ones and carry no weight. ``measured`` says which of
    the 8 lines (A1..A4, B1..B4) were measured; ``span_px`` is the extent of the measured edge
    points.

    The candidate's free lines are its lines (each whole set in view fitted through its
    vanishing point), not per-line fits: from the 4-24 profiles of a side, a leg end's own fit
    is too poor for the paper method's pairwise vanishing points (measured on straight-down
    views at 2.8-6 m: up to 14° orientation error with per-line fits, 0.18° with these).
    """

    candidate: Candidate
    measured: np.ndarray
    partial: bool
    span_px: float
    #: (16, 2) the candidate's grid points, raw pixels.
    grid_px: np.ndarray


def _through_vanishing_points(pts: np.ndarray, lab: np.ndarray, fitted: np.ndarray,
                              rms: np.ndarray, count: np.ndarray, extent: np.ndarray,
                              measured: np.ndarray, K: np.ndarray,
                              scatter: tuple[np.ndarray, ...]) -> tuple[np.ndarray, np.ndarray]:
    """Refit each whole set of measured lines through its vanishing point (ideal pixels).

    Both sets at once when all 8 lines are measured; a set alone when only its four are.
    """
    fitted, rms = fitted.copy(), rms.copy()
    if measured.all():
        return fit_through_vanishing_point(pts, lab, fitted, count, extent, K, scatter)
    for k0 in (0, 4):
        if measured[k0:k0 + 4].all():
            in_set = (lab >= k0) & (lab < k0 + 4)
            fitted[k0:k0 + 4], rms[k0:k0 + 4] = fit_through_vanishing_point(
                pts[in_set], lab[in_set] - k0, fitted[k0:k0 + 4], count[k0:k0 + 4],
                extent[k0:k0 + 4], K, tuple(x[k0:k0 + 4] for x in scatter))
    return fitted, rms


def lines_from_prediction(gray: np.ndarray, camera: Camera, marker: HMarker,
                          rotation: np.ndarray, translation: np.ndarray, polarity: str,
                          min_contrast: float, cfg: TrackingConfig, edge_width_px: float = 0.0,
                          growth_px: tuple[float, float] = (0.0, 0.0),
                          ) -> TrackedCandidate | str:
    """Measure the H's lines around a predicted pose; the candidate, or why it failed.

    ``edge_width_px`` and ``growth_px``: the last full detection's edge width and growth
    (:class:`~helipad_pose.core.estimator.Detection`): the lines are corrected for that growth,
    and their evidence (:attr:`Candidate.evidence`) allows for both.
    """
    edges = measure_sides(gray, camera, marker, rotation, translation, polarity, min_contrast,
                          cfg.capture_px)
    visible = edges.in_view >= cfg.min_profiles_in_view
    if not visible.any():
        return 'tracking: the predicted H is out of view'
    support = edges.found[visible] / edges.in_view[visible]
    if support.min() < cfg.min_side_support:
        worst = int(np.flatnonzero(visible)[np.argmin(support)])
        return (f'tracking: predicted side {worst} shows its edge on {support.min():.0%} of '
                f'its profiles (wrong or lost association)')
    # Edge points of the sides in view, labelled by their marker line (0-3: A, 4-7: B).
    all_visible = bool(visible.all())
    if all_visible:
        keep = slice(None)
    else:
        keep = visible[edges.side]
    pts = edges.points[keep]
    lab = SIDE_TO_LINE[edges.side[keep]]
    # Per-line sums of all the points, shared by the free fits and the concurrent ones.
    scatter = grouped_scatter(pts, lab, 8)
    fitted, rms, count, extent = fit_labelled_lines(pts, lab, 8, scatter=scatter)
    measured = (count >= 5) & (extent >= cfg.min_line_extent_px)
    if measured[:4].sum() < 2 or measured[4:].sum() < 2:
        return (f'tracking: too few lines in view to fix the pose '
                f'({" ".join(n for n, m in zip(LINE_NAMES, measured) if m) or "none"})')
    all_measured = bool(measured.all())
    pu = pts if all_measured else pts[measured[lab]]
    span = float((pu.max(axis=0) - pu.min(axis=0)).max())
    contrast = median(edges.steps[keep])
    K = camera.K
    partial = not (all_measured and all_visible)
    # Lines not measured (partial view) stay as predicted and carry no weight.
    lines = np.empty((8, 3))
    if partial:
        lines[:4], lines[4:] = marker_lines(marker, rotation, translation)
    fitted, rms = _through_vanishing_points(pts, lab, fitted, rms, count, extent, measured, K,
                                            scatter)
    if all_measured:
        lines = ideal_lines_to_normalized(fitted, K)
    else:
        lines[measured] = ideal_lines_to_normalized(fitted[measured], K)
    if growth_px != (0.0, 0.0):
        centre = (marker.grid_points @ rotation.T + translation).mean(axis=0)
        lines[measured] = shrink_lines(lines, K, centre[:2] / centre[2], *growth_px)[measured]
    lines_a, lines_b = lines[:4], lines[4:]
    try:
        grid = grid_from_lines(lines_a, lines_b)
    except ArithmeticError:
        return 'tracking: fitted lines do not intersect'
    # As in the full search (the 4 non-corner points re-use the cross-arm lines), unless part
    # of the H is out of view.
    weights = grid_weights(rms[:4], rms[4:], measured[:4], measured[4:], corners_only=not partial)
    # Cross ratios only from a whole grid (partial: NaN, some lines are only predicted).
    cr = grid_cross_ratios(grid, rms[:4], rms[4:]) if not partial else (np.nan, np.nan)
    # The grid in raw pixels once (the outline corners are 12 of its points).
    grid_px = camera.normalized_to_pixels(grid.reshape(16, 2))
    g = grid_px.reshape(4, 4, 2)
    strokes = (float(np.linalg.norm(g[1, 1:3].mean(axis=0) - g[2, 1:3].mean(axis=0))),
               float(np.linalg.norm(g[1:3, 0].mean(axis=0) - g[1:3, 1].mean(axis=0))))
    width = edge_width_px or DEFAULT_EDGE_WIDTH_PX
    evidence = evidence_from_points(lines @ np.linalg.inv(K), pts, lab, width,
                                    systematic_px(growth_px, (0.0, 0.0), (width, width),
                                                  strokes, span), measured)
    cand = Candidate(lines_a, lines_b, grid, weights, polarity, contrast,
                     float(edges.found[visible].sum() / edges.in_view[visible].sum()), cr,
                     grid_to_corners(grid_px), lines_a, lines_b, width, growth_px, evidence)
    return TrackedCandidate(cand, measured, partial, span, grid_px)


def track_frame(estimator: Estimator, gray: np.ndarray, rotation: np.ndarray,
                translation: np.ndarray, polarity: str, cfg: TrackingConfig,
                edge_width_px: float = 0.0, growth_px: tuple[float, float] = (0.0, 0.0),
                tone_curve: str | None = None) -> Detection | str:
    """Detect the H around a predicted pose; the detection, or why there is none (a string).

    The pose is refined from the prediction to the measured lines' intersections (the grid
    points of the lines in view); it must reproject them within the estimator's limit and land
    within the capture range of the prediction. When it moved more than half that range, the
    edges are measured again around it (edges near the end of a profile are read from a
    clipped plateau). With the ``paper`` method and the whole H in view, the paper's estimator
    on the candidate's lines (see :class:`TrackedCandidate`) gives the reported pose; a partial
    view always uses the robust fit (the paper's needs all 8 lines). ``tone_curve``: the one
    the track's photometric fits told (:meth:`Estimator.finalize`), or None.
    """
    look = (edge_width_px, growth_px)
    out = _track_once(estimator, gray, rotation, translation, polarity, cfg, look, tone_curve)
    if isinstance(out, str):
        return out
    det, moved = out
    if moved > 0.5 * cfg.capture_px:
        again = _track_once(estimator, gray, det.rotation, det.position, polarity, cfg, look,
                            tone_curve)
        if not isinstance(again, str):
            det = again[0]
    return det


def _track_once(estimator: Estimator, gray: np.ndarray, rotation: np.ndarray,
                translation: np.ndarray, polarity: str, cfg: TrackingConfig,
                look: tuple[float, tuple[float, float]], tone_curve: str | None = None,
                ) -> tuple[Detection, float] | str:
    """Run one pass of :func:`track_frame`: (detection, image motion px) or a reason."""
    cam, marker = estimator.camera, estimator.marker
    tc = lines_from_prediction(gray, cam, marker, rotation, translation, polarity,
                               estimator.config.min_contrast, cfg, *look)
    if isinstance(tc, str):
        return tc
    cand = tc.candidate
    try:
        # From a prediction this close Gauss-Newton converges in two steps (its error squared
        # after the first: 1 % off -> 0.01 %, below the measurement noise).
        est = refine_pose(cand.grid, marker, rotation, translation, (cam.fx, cam.fy),
                          cand.weights, max_iterations=2)
    except DegenerateGeometryError as err:
        return f'tracking: pose: {err}'
    limit = estimator.reprojection_limit(tc.span_px)
    if est.reprojection_rms > limit:
        return (f'tracking: reprojection RMS {est.reprojection_rms:.2f} px > {limit:.2f} px '
                '(wrong or lost association)')
    est.orthogonality_defect_deg = _defect_deg(cand, tc.measured)
    Xc = marker.grid_points @ est.rotation.T + est.translation
    if Xc[:, 2].min() <= 1e-6:
        return 'tracking: part of the H behind the camera'
    if tc.partial:
        grid_px = cam.project(Xc).reshape(4, 4, 2)
    else:
        grid_px = tc.grid_px.reshape(4, 4, 2)
    check = est
    if not tc.partial:
        # The refined fit passed the estimator's check; the configured method gives the pose
        # (``paper``: its estimator on the candidate's lines, see TrackedCandidate).
        est = estimator.reported_pose(est, cand)
        if isinstance(est, Rejection):
            return f'tracking: {est}'
    out = estimator.finalize(est, check, cand, gray, tc.span_px, rotation, tone_curve)
    if isinstance(out, Rejection):
        return f'tracking: {out}'
    est, fit, photo = out
    if photo is not None:
        grid_px = cam.project(marker.grid_points @ est.rotation.T
                              + est.translation).reshape(4, 4, 2)
    det = estimator.make_detection(est, cand, grid_px, tc.span_px, rotation)
    det.photometric = photo
    if fit is not None:
        det.chi2, det.dof = fit.chi2, fit.dof
    # The answer must be the predicted H, moved by no more than the profiles could see.
    moved = _image_motion(cam, marker, rotation, translation, det.rotation, det.position,
                          gray.shape)
    if moved > 1.5 * cfg.capture_px:
        return f'tracking: the fitted H moved {moved:.1f} px from the prediction'
    det.partial = tc.partial
    det.visible_lines = tuple(n for n, m in zip(LINE_NAMES, tc.measured) if m)
    det.tracked = True
    return det, moved


def _defect_deg(cand: Candidate, measured: np.ndarray) -> float:
    """Orthogonality defect (degrees) of the vanishing directions of the measured lines."""
    # Both sets' lines normalised in one pass (row by row, as vanishing_point_lsq would).
    n_a = int(measured[:4].sum())
    try:
        L = normalise_lines(np.concatenate([cand.lines_a, cand.lines_b])[measured])
        va = vanishing_point_lsq(L[:n_a], normalised=True)
        vb = vanishing_point_lsq(L[n_a:], normalised=True)
    except DegenerateGeometryError:
        return float('nan')
    return orthogonality_defect_deg(va, vb)


def _image_motion(camera: Camera, marker: HMarker, R0, t0, R1, t1, shape) -> float:
    """Return the largest image motion (ideal px) of the grid points in view between poses.

    Either way round (the 180° symmetry).
    """
    X = marker.grid_points
    a = X @ R0.T + t0
    if a[:, 2].min() <= 1e-6:
        return np.inf
    pa = camera.normalized_to_ideal(a[:, :2] / a[:, 2:3])
    h, w = shape
    vis = ((pa >= 0) & (pa < (w, h))).all(axis=1)
    if vis.all() or not vis.any():
        Xv, pav = X, pa
    else:
        Xv, pav = X[vis], pa[vis]
    out = np.inf
    for R in (R1, R1 @ HALF_TURN):      # and the turned answer
        b = Xv @ R.T + t1
        if b[:, 2].min() <= 1e-6:
            continue
        d = pav - camera.normalized_to_ideal(b[:, :2] / b[:, 2:3])
        out = min(out, math.sqrt(float(np.einsum('ij,ij->i', d, d).max())))
    return out
