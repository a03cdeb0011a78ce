# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""Where the detector lost an H it should have found, or what let a wrong pose through.

For a missed H the stages of :mod:`helipad_pose.core.detection` are run one by one on the
regions and outlines that lie where the H is (the truth of the render says where): the first
stage that has nothing left there is the one that lost it: ``regions`` (no traced region of
about the H's place and size, e.g. merged with a clipped patch), ``shape`` (regions, but no
H-shaped 12-vertex outline), ``edges`` / ``lines`` / ``checks`` (the furthest any outline got,
with the rejection), ``pose`` / ``verify`` (the estimator's), or ``search`` (the stages find
it, the full search did not try it). This follows today's stages: a new detector needs its
own.

A wrong pose passed every check; :func:`wrong_pose` says whether its measured grid or the
pose fitted to it is off the truth.
"""

from __future__ import annotations

from helipad_pose import Estimator
from helipad_pose.core.detection import find_regions, h_outlines, refine_candidate, Rejection
from helipad_pose.core.detection.regions import prepare_search
import numpy as np


STAGE_ORDER = ('regions', 'shape', 'edges', 'lines', 'checks', 'pose', 'verify', 'search')


def _near(points: np.ndarray, centre: np.ndarray, span: float) -> bool:
    """Tell whether points (an outline) lie about where the H is, about its size."""
    c = points.mean(axis=0)
    s = float(np.max(np.ptp(points, axis=0)))
    return bool(np.linalg.norm(c - centre) < 0.3 * span and 0.6 * span < s < 1.6 * span)


def missed(est: Estimator, image: np.ndarray, corners: np.ndarray) -> tuple[str, str]:
    """Return (stage, reason) of the stage that lost the H whose true outline is ``corners``.

    ``corners``: the (12, 2) true outline corners, raw pixels.
    """
    gray = est.prepare(image)
    cfg, cam, marker = est.config, est.camera, est.marker
    centre = corners.mean(axis=0)
    span = float(np.max(np.ptp(corners, axis=0)))
    regions = []
    for trace_px in (cfg.max_trace_px, cfg.small_max_trace_px):
        search = prepare_search(gray, cfg, None, trace_px)
        if search is None:
            continue
        for window in (None, cfg.small_window_px):
            regions += find_regions(gray, cfg, None, window, search)
    here = [r for r in regions if _near(r.points, centre, span)]
    if not here:
        return 'regions', f'{len(regions)} regions, none where the H is and of its size'
    outlines = []
    model = marker.polygon()
    for r in here:
        for fine in (False, True):
            outlines += list(h_outlines(r, cam, model, gray, cfg, fine))
    if not outlines:
        return 'shape', f'{len(here)} regions there, no H-shaped outline'
    best = ('edges', '')
    for poly in outlines:
        result = refine_candidate(gray, cam, poly, marker, cfg)
        if not isinstance(result, Rejection):
            result = est.verify(result, None)
        if not isinstance(result, Rejection):
            return 'search', 'an outline there passes every stage'
        if STAGE_ORDER.index(result.stage) >= STAGE_ORDER.index(best[0]):
            best = (result.stage, result.message)
    return best


def wrong_pose(det, grid: np.ndarray) -> tuple[str, str]:
    """Return (stage, description) of a wrong pose; ``grid`` is the true (4, 4, 2) grid, px.

    The stage that let it through: ``photometric fit`` when the pose is the photometric fit's
    (its grid then is the fitted pose's, compared with the true one); else ``pose`` when the
    truth explains the measured grid better than the reported pose does (the measured grid's
    RMS distance to the true one is below the pose's reprojection RMS: the solver settled
    elsewhere, e.g. the other planar solution of a small, weakly foreshortened H), ``lines``
    when the measured grid itself is off the truth by more (an edge, and so a line, in the
    wrong place).
    """
    err = np.linalg.norm(det.grid - grid, axis=2)
    flipped = np.linalg.norm(det.grid[::-1, ::-1] - grid, axis=2)
    if flipped.mean() < err.mean():      # numbered for the other half turn
        err = flipped
    lines = {f'A{i + 1}': err[i].mean() for i in range(4)}
    lines.update({f'B{j + 1}': err[:, j].mean() for j in range(4)})
    worst = max(lines, key=lines.get)
    truth_rms = float(np.sqrt((err ** 2).mean()))
    photo = getattr(det, 'photometric', None)
    if photo is not None:
        sigma = np.degrees(np.sqrt(np.max(np.linalg.eigvalsh(det.covariance[3:, 3:]))))
        return 'photometric fit', (
            f"the photometric fit's grid {truth_rms:.2f} px RMS from the true one (worst line "
            f'{worst} {lines[worst]:.1f} px), chi2/dof {photo.chi2_per_dof:.2f}, inliers '
            f'{100 * photo.inlier_fraction:.0f} %, blur {photo.blur_sigma_px:.2f} px, '
            f'orientation sigma {sigma:.2f}°')
    stage = 'pose' if truth_rms < det.reprojection_rms else 'lines'
    return stage, (f'measured grid {truth_rms:.2f} px RMS from the true one (worst line '
                   f'{worst} {lines[worst]:.1f} px), the pose reprojects it at '
                   f'{det.reprojection_rms:.2f} px RMS, cross ratios '
                   f'({det.cross_ratios[0]:.3f}, {det.cross_ratios[1]:.3f})')
