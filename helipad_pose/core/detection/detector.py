# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""The detector's stages put together: image -> H candidates (before pose)."""

from __future__ import annotations

from typing import Any, Callable

import numpy as np

from ..camera import Camera
from ..marker import HMarker
from .checks import check_candidate
from .config import DetectorConfig
from .lines import fit_marker_lines
from .regions import Roi, find_regions
from .results import Candidate, MarkerLines, Rejection, StageTimes
from .shape import grid_to_corners, h_outlines


def refine_candidate(gray: np.ndarray, camera: Camera, outline: np.ndarray,
                     marker: HMarker, cfg: DetectorConfig,
                     times: StageTimes | None = None) -> Candidate | Rejection:
    """Edges, lines and checks for one 12-vertex outline (ideal pixels, OUTLINE order).

    The traced outline's vertices can be a few pixels off (rounded, blurred corners); the
    corners of the fitted lines are much better, so the edges are sampled again around those
    (up to ``cfg.refine_iterations`` passes).
    """
    times = times or StageTimes()
    outline_px = camera.ideal_to_pixels(outline)
    fit: MarkerLines | None = None
    poly = outline
    with times.stage('lines'):
        for _ in range(cfg.refine_iterations):
            new = fit_marker_lines(gray, camera, poly, cfg)
            if isinstance(new, Rejection):
                if fit is None:
                    return new
                break
            fit = new
            corners = camera.normalized_to_ideal(grid_to_corners(fit.grid))
            moved = float(np.abs(corners - poly).max())
            poly = corners
            if moved < 0.05:
                break
    with times.stage('checks'):
        return check_candidate(fit, camera, marker, cfg, outline_px)


def find_candidates(gray: np.ndarray, camera: Camera, marker: HMarker,
                    config: DetectorConfig = DetectorConfig(),
                    rejections: list[Rejection] | None = None,
                    accept: Callable[[Candidate], Any] | None = None,
                    roi: Roi | None = None, times: StageTimes | None = None) -> list[Any]:
    """All H candidates in a greyscale image that pass the shape, edge and cross-ratio checks.

    Args:
        gray: (H, W) float32 grey levels (see :func:`helipad_pose.image.to_gray`).
        camera: the calibration of this image (raw, distorted images are fine).
        marker: the configured marking; its cross ratios must match.
        config: detector settings.
        rejections: if given, receives why each H-shaped outline was rejected.
        accept: a further check of each candidate, returning a :class:`Rejection` or what to
            keep for it. When one tracing of a region fails it, the next is tried.
        roi: search only this window (x0, y0, x1, y1), full-image pixels.
        times: if given, accumulates the time per stage.

    Returns:
        What ``accept`` kept (by default the candidates), largest region first; a region is
        reported once.
    """
    times = times if times is not None else StageTimes()
    found: list[Any] = []
    model = marker.polygon()
    with times.stage('regions'):
        regions = find_regions(gray, config, roi)
    times.regions += len(regions)
    tried = 0
    centres: list[np.ndarray] = []
    for region in regions:
        outlines = h_outlines(region, camera, model, gray, config)
        while True:
            with times.stage('shape'):
                poly = next(outlines, None)
            if poly is None:
                break
            centre = poly.mean(axis=0)
            span = float(np.max(np.ptp(poly, axis=0)))
            if any(np.linalg.norm(centre - c) < 0.1 * span for c in centres):
                break
            tried += 1
            if tried > config.max_candidates:
                return found
            times.shapes += 1
            result = refine_candidate(gray, camera, poly, marker, config, times)
            if not isinstance(result, Rejection) and accept is not None:
                with times.stage('verify'):
                    result = accept(result)
            if isinstance(result, Rejection):
                if rejections is not None:
                    rejections.append(result)
                continue
            centres.append(centre)
            found.append(result)
            times.accepted += 1
            break
    return found
