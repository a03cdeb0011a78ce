# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""The detector's stages put together: image -> H candidates (before pose)."""

from __future__ import annotations

from dataclasses import replace
from typing import Any, Callable

import numpy as np

from .checks import check_candidate
from .config import DetectorConfig
from .edges import blur_width, edge_points
from .lines import lines_from_edges
from .regions import find_regions, prepare_search, Roi, trace_scale
from .results import Candidate, MarkerLines, Region, Rejection, StageTimes
from .shape import h_outlines
from ..camera import Camera
from ..marker import grid_to_corners, HMarker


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
    for it in range(cfg.refine_iterations):
        # The first pass only has to correct the traced corners: half the profiles do.
        with times.stage('edges'):
            edges = edge_points(gray, camera, poly, 3.0 if it == 0 else 1.5)
        if edges is None or edges.support < cfg.min_edge_support:
            if fit is not None:
                break
            support = 0.0 if edges is None else edges.support
            return Rejection('edges', 'edge_support',
                             f'edge support {support:.2f} below {cfg.min_edge_support:.2f}')
        with times.stage('lines'):
            new = lines_from_edges(edges, camera)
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
    with times.stage('edges'):
        # The edge profiles show at most a blur of about a stroke: a wider one is measured
        # once, around the final corners, where profiles can reach further out.
        wide = blur_width(gray, camera, poly, fit.edges.sign)
        widths = tuple(max(a, b) for a, b in zip(fit.edges.width_px, wide))
        fit = replace(fit, edges=replace(fit.edges, width_px=widths))
    with times.stage('checks'):
        return check_candidate(fit, camera, marker, cfg, outline_px)


def find_candidates(gray: np.ndarray, camera: Camera, marker: HMarker,
                    config: DetectorConfig = DetectorConfig(),
                    rejections: list[Rejection] | None = None,
                    accept: Callable[[Candidate], Any] | None = None,
                    roi: Roi | None = None, times: StageTimes | None = None,
                    exhaustive: bool = True) -> list[Any]:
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
        exhaustive: look for every H. When False, the fine pass (retracing small and
            self-intersecting outlines) is skipped once the coarse pass has found an H.

    Returns:
        What ``accept`` kept (by default the candidates), largest region first; a region is
        reported once.
    """
    times = times if times is not None else StageTimes()
    found: list[Any] = []
    model = marker.polygon()
    with times.stage('regions'):
        search = prepare_search(gray, config, roi)
        regions = find_regions(gray, config, roi, search=search)
    times.regions += len(regions)
    tried = 0
    centres: list[np.ndarray] = []
    verdicts: dict[int, bool | None] = {}
    # Coarse to fine: every region as traced first; then, only when that found nothing or
    # when every H is wanted, retraces (small or self-intersecting traces), the regions of
    # the wide window traced finer where the first trace was coarser (an H 3 px from the ring
    # around it at 65° tilt merges with the ring when halved), and the small regions a narrow
    # local-mean window brings out (thin strokes on a white sheet).
    for fine in (False, True):
        if fine and found and not exhaustive:
            break
        if fine:
            with times.stage('regions'):
                # Small H's at full resolution where the frame allows (halved, a 24 px H is
                # traced at 12 px with strokes of 1.5 px), and never coarser than the wide
                # pass traced.
                wide = None
                if search is not None and search.scale > trace_scale(
                        max(search.roi[2] - search.roi[0], search.roi[3] - search.roi[1]),
                        config.small_max_trace_px):
                    search = prepare_search(gray, config, roi, config.small_max_trace_px)
                    wide = find_regions(gray, config, roi, search=search)
                small = [r for r in find_regions(gray, config, roi, config.small_window_px,
                                                 search)
                         if r.span_px <= config.small_max_px and not _seen(r, wide or regions)]
            if wide is None:
                todo = [(r, True) for r in regions]
            else:
                # The finer trace's regions are retraced themselves (the same crops): the
                # coarse ones need not be.
                times.regions += len(wide)
                todo = [(r, f) for r in wide for f in (False, True)]
            times.regions += len(small)
            todo += [(r, f) for r in small for f in (False, True)]
        else:
            todo = [(r, False) for r in regions]
        for region, retrace in todo:
            # Lazily: a region's later outlines (other retrace cuts) are made only when the
            # earlier ones were rejected before the checks.
            outlines = h_outlines(region, camera, model, gray, config, retrace, verdicts)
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
                    # Another tracing can mend an outline whose edges or lines failed; a
                    # measured marking that failed the checks is another marking, and more
                    # tracings would only give it more chances to pass for this one.
                    if result.stage in ('edges', 'lines'):
                        continue
                    break
                centres.append(centre)
                found.append(result)
                times.accepted += 1
                break
    return found


def _seen(region: Region, others: list[Region]) -> bool:
    """Tell whether ``others`` holds the same trace (same points to a pixel).

    Tracing it again would only repeat its verdict. A slightly different trace of the same
    marking is not the same.
    """
    for o in others:
        if len(o.points) == len(region.points) and \
                np.abs(o.points - region.points).max() <= 1.0:
            return True
    return False
