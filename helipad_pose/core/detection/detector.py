# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""The detector's stages put together: image -> H candidates (before pose)."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any, Callable

import numpy as np

from .checks import check_candidate
from .config import DetectorConfig, StreamSearch
from .edges import blur_width, edge_points
from .hypotheses import hypotheses
from .lines import lines_from_edges
from .regions import (find_regions, marking_masks, prepare_search, Roi, SearchImage,
                      trace_scale)
from .results import Candidate, MarkerLines, Region, Rejection, StageTimes
from .segments import boundary_segments
from .shape import h_outlines
from ..camera import Camera
from ..errors import DegenerateGeometryError
from ..marker import grid_to_corners, HMarker
from ..pose.edge_fit import fit_pose_to_edges
from ..pose.robust import robust_pose


def measure_outline(gray: np.ndarray, camera: Camera, outline: np.ndarray,
                    cfg: DetectorConfig, times: StageTimes | None = None,
                    ) -> MarkerLines | Rejection:
    """Edges and lines around one 12-vertex outline (ideal pixels, OUTLINE order).

    The traced outline's vertices can be a few pixels off (rounded, blurred corners); the
    corners of the fitted lines are much better, so the edges are sampled again around those
    (up to ``cfg.refine_iterations`` passes).
    """
    times = times or StageTimes()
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
    return _with_blur(gray, camera, fit, poly, times)


def _with_blur(gray: np.ndarray, camera: Camera, fit: MarkerLines, poly: np.ndarray,
               times: StageTimes) -> MarkerLines:
    """Return the fit with its edge widths widened by :func:`blur_width` around ``poly``."""
    with times.stage('edges'):
        # The edge profiles show at most a blur of about a stroke: a wider one is measured
        # once, around the final corners, where profiles can reach further out.
        wide = blur_width(gray, camera, poly, fit.edges.sign)
        widths = tuple(max(a, b) for a, b in zip(fit.edges.width_px, wide))
        return replace(fit, edges=replace(fit.edges, width_px=widths))


#: Rejections that edges of something else (a leg, a shadow, a glint across the H) can cause:
#: the fit is tried again without the edge points that a rigid H does not explain. Not the
#: cross ratios: dropping the points a rigid H of the configured proportions does not explain
#: would make a marking of other proportions pass for it.
RESCUABLE = {'reprojection', 'degenerate'}
#: At most this share of the edge points may be dropped as another object's.
MAX_FOREIGN_FRACTION = 0.25


def refine_candidate(gray: np.ndarray, camera: Camera, outline: np.ndarray,
                     marker: HMarker, cfg: DetectorConfig, times: StageTimes | None = None,
                     accept: Callable[[Candidate], Any] | None = None) -> Any:
    """Edges, lines and checks for one 12-vertex outline (ideal pixels, OUTLINE order).

    Returns the candidate, or what ``accept`` makes of it (a further check returning a
    :class:`Rejection` or what to keep), or why it was rejected. When the checks fail in a way
    that foreign edges explain (:data:`RESCUABLE`), the edges are measured once more around
    the pose a robust fit to the edge points gives, and the lines refitted without the points
    that pose does not explain (:func:`~helipad_pose.core.pose.edge_fit.fit_pose_to_edges`).
    """
    times = times or StageTimes()
    outline_px = camera.ideal_to_pixels(outline)
    fit = measure_outline(gray, camera, outline, cfg, times)
    if isinstance(fit, Rejection):
        return fit
    result = _checked(gray, camera, marker, cfg, fit, outline_px, times, accept)
    if isinstance(result, Rejection) and result.reason in RESCUABLE:
        with times.stage('lines'):
            rescued = _without_foreign_edges(gray, camera, marker, cfg, fit, times)
        if rescued is not None:
            again = _checked(gray, camera, marker, cfg, rescued, outline_px, times, accept)
            if not isinstance(again, Rejection):
                return again
    return result


def _checked(gray, camera, marker, cfg, fit, outline_px, times, accept):
    """Run the checks (and ``accept``) on a fit."""
    with times.stage('checks'):
        paint, pad = clipping(gray, camera, fit.grid, fit.edges.sign)
        cand = check_candidate(fit, camera, marker, cfg, outline_px, paint or pad, paint)
    if isinstance(cand, Rejection) or accept is None:
        return cand
    with times.stage('verify'):
        return accept(cand)


def _without_foreign_edges(gray: np.ndarray, camera: Camera, marker: HMarker,
                           cfg: DetectorConfig, fit: MarkerLines,
                           times: StageTimes) -> MarkerLines | None:
    """Return the lines refitted to the edge points a rigid H explains, or None.

    A robust pose fit to the edge points (the H's own outweigh the foreign ones), the edges
    measured again around the outline that pose projects, the same fit once more, and the
    lines through its inliers alone.
    """
    K = camera.K
    try:
        start = robust_pose(fit.grid, marker, fit.lines_a, fit.lines_b,
                            focal=(camera.fx, camera.fy))
        ef = fit_pose_to_edges(fit.edges.points, fit.edges.side, marker, K,
                               start.rotation, start.translation)
        poly = _project_outline(camera, marker, ef.rotation, ef.translation)
        edges = edge_points(gray, camera, poly, 1.5)
        if edges is None or edges.support < cfg.min_edge_support:
            return None
        ef = fit_pose_to_edges(edges.points, edges.side, marker, K, ef.rotation,
                               ef.translation)
    except DegenerateGeometryError:
        return None
    keep = ef.inlier
    if keep.mean() < 1.0 - MAX_FOREIGN_FRACTION:
        return None
    kept = replace(edges, points=edges.points[keep], side=edges.side[keep],
                   contrast=edges.contrast[keep])
    new = lines_from_edges(kept, camera)
    if isinstance(new, Rejection):
        return None
    return _with_blur(gray, camera, new, camera.normalized_to_ideal(grid_to_corners(new.grid)),
                      times)


def _project_outline(camera: Camera, marker: HMarker, R: np.ndarray, t: np.ndarray,
                     ) -> np.ndarray:
    """Return the marker's 12 corners under a pose, ideal pixels."""
    pc = marker.corners @ R.T + t
    if pc[:, 2].min() <= 1e-9:
        raise DegenerateGeometryError('the outline is behind the camera')
    return camera.normalized_to_ideal(pc[:, :2] / pc[:, 2:3])


#: Sensor levels (grey) at or beyond which paint counts as clipped: white, black.
CLIP_LEVELS = (250.0, 5.0)


def clipping(gray: np.ndarray, camera: Camera, grid: np.ndarray, sign: float,
             ) -> tuple[bool, bool]:
    """Tell whether the H's paint, and whether the pad between its legs, is clipped.

    Either moves the halfway crossings of the H's blurred edges (a light H against its clipped
    white looks wider, a dark H on a clipped white pad thinner); only clipped paint blooms.
    Read at seven points inside the paint (three along the middle of each leg, the cross
    arm's centre) and at the middle of the two bays between the legs, against the sensor's
    limit on the paint's side (white for a light H) and on the pad's. ``grid``: (4, 4, 2)
    normalized coordinates.

    Returns:
        (the paint clipped, the pad clipped).
    """
    g = grid.reshape(4, 4, 2)
    legs = np.concatenate([0.5 * (g[:, 0] + g[:, 1]), 0.5 * (g[:, 2] + g[:, 3])])   # (8, 2)
    # Halfway between successive rows (the rows themselves lie on edges).
    paint = np.concatenate([0.5 * (legs[[0, 1, 2, 4, 5, 6]] + legs[[1, 2, 3, 5, 6, 7]]),
                            g[1:3, 1:3].reshape(1, 4, 2).mean(axis=1)])
    bays = np.stack([g[0:2, 1:3].reshape(4, 2).mean(axis=0),
                     g[2:4, 1:3].reshape(4, 2).mean(axis=0)])
    px = camera.normalized_to_pixels(np.concatenate([paint, bays]))
    h, w = gray.shape
    x = np.clip(np.rint(px[:, 0]).astype(int), 0, w - 1)
    y = np.clip(np.rint(px[:, 1]).astype(int), 0, h - 1)
    level = gray[y, x]
    paint_level, pad_level = float(np.median(level[:7])), level[7:]
    white, black = CLIP_LEVELS
    if sign > 0:
        return paint_level >= white, bool((pad_level <= black).any())
    return paint_level <= black, bool((pad_level >= white).any())


def find_candidates(gray: np.ndarray, camera: Camera, marker: HMarker,
                    config: DetectorConfig = DetectorConfig(),
                    rejections: list[Rejection] | None = None,
                    accept: Callable[[Candidate], Any] | None = None,
                    roi: Roi | None = None, times: StageTimes | None = None,
                    exhaustive: bool = True, stream: StreamSearch | None = None) -> list[Any]:
    """All H candidates in a greyscale image that pass the shape, edge and cross-ratio checks.

    Coarse to fine: every region as traced first; then, only when that found nothing or when
    every H is wanted, retraces (small or self-intersecting traces), the regions of the wide
    window traced finer where the first trace was coarser (an H 3 px from the ring around it
    at 65° tilt merges with the ring when halved), and the small regions a narrow local-mean
    window brings out (thin strokes on a white sheet); last, the H's that no threshold leaves
    as one clean region, from the edge segments (:func:`edge_outlines`).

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
            self-intersecting outlines) and the edge segments are skipped once an H is found.
        stream: with ``exhaustive`` False, a frame of a stream: :class:`StreamSearch` (None:
            a single image).

    Returns:
        What ``accept`` kept (by default the candidates), largest region first; a region is
        reported once.
    """
    run = _Search(gray, camera, marker, config, accept, rejections,
                  times if times is not None else StageTimes(), stream=stream is not None)
    with run.times.stage('regions'):
        search = prepare_search(gray, config, roi)
        regions = find_regions(gray, config, roi, search=search)
    run.times.regions += len(regions)
    verdicts: dict[int, bool | None] = {}
    if not run.regions([(r, False) for r in regions], verdicts):
        return run.found
    if run.found and not (exhaustive or (stream is not None and stream.fine_pass)):
        return run.found
    if not run.regions(_fine_pass(gray, config, roi, search, regions, run.times), verdicts):
        return run.found
    if not exhaustive and (run.found or run.measured
                           or (stream is not None and not stream.edge_segments)):
        return run.found
    with run.times.stage('hypotheses'):
        outlines = edge_outlines(gray, camera, marker, config, roi)
    for poly in outlines:
        if run.evaluate(poly) is _STOP:
            break
    return run.found


def _fine_pass(gray: np.ndarray, config: DetectorConfig, roi: Roi | None,
               search: SearchImage | None, regions: list[Region],
               times: StageTimes) -> list[tuple[Region, bool]]:
    """Return the fine pass's (region, retrace) list (see :func:`find_candidates`)."""
    with times.stage('regions'):
        # Small H's at full resolution where the frame allows (halved, a 24 px H is traced at
        # 12 px with strokes of 1.5 px), and never coarser than the wide pass traced.
        wide = None
        if search is not None and search.scale > trace_scale(
                max(search.roi[2] - search.roi[0], search.roi[3] - search.roi[1]),
                config.small_max_trace_px):
            search = prepare_search(gray, config, roi, config.small_max_trace_px)
            wide = find_regions(gray, config, roi, search=search)
        small = [r for r in find_regions(gray, config, roi, config.small_window_px, search)
                 if r.span_px <= config.small_max_px and not _seen(r, wide or regions)]
    if wide is None:
        todo = [(r, True) for r in regions]
    else:
        # The finer trace's regions are retraced themselves (the same crops): the coarse ones
        # need not be.
        times.regions += len(wide)
        todo = [(r, f) for r in wide for f in (False, True)]
    times.regions += len(small)
    return todo + [(r, f) for r in small for f in (False, True)]


#: What :meth:`_Search.evaluate` returns once ``max_candidates`` outlines were tried.
_STOP = object()


@dataclass
class _Search:
    """One search's running state: what it found where, and how many outlines it tried."""

    gray: np.ndarray
    camera: Camera
    marker: HMarker
    config: DetectorConfig
    accept: Callable[[Candidate], Any] | None
    rejections: list[Rejection] | None
    times: StageTimes
    found: list[Any] = field(default_factory=list)
    centres: list[np.ndarray] = field(default_factory=list)
    #: In a stream (see find_candidates), the centres of the outlines refused as 'uncertain':
    #: H's the pixels measured, too uncertain to publish; they are not traced again.
    stream: bool = False
    measured: list[np.ndarray] = field(default_factory=list)
    tried: int = 0

    def regions(self, todo: list[tuple[Region, bool]], verdicts: dict[int, bool | None],
                ) -> bool:
        """Try the outlines of every (region, retrace); False once too many were tried."""
        model = self.marker.polygon()
        for region, retrace in todo:
            # Lazily: a region's later outlines (other retrace cuts) are made only when the
            # earlier ones were rejected before the checks.
            outlines = h_outlines(region, self.camera, model, self.gray, self.config, retrace,
                                  verdicts)
            while True:
                with self.times.stage('shape'):
                    poly = next(outlines, None)
                if poly is None:
                    break
                result = self.evaluate(poly)
                if result is _STOP:
                    return False
                # Another tracing can mend an outline whose edges or lines failed; a measured
                # marking that failed the checks is another marking, and more tracings would
                # only give it more chances to pass for this one.
                if not (isinstance(result, Rejection) and result.stage in ('edges', 'lines')):
                    break
        return True

    def evaluate(self, poly: np.ndarray) -> Any:
        """Refine and accept one outline; what it gave, a repeat's None, or _STOP."""
        centre = poly.mean(axis=0)
        span = float(np.max(np.ptp(poly, axis=0)))
        if any(np.linalg.norm(centre - c) < 0.1 * span for c in self.centres + self.measured):
            return None
        self.tried += 1
        if self.tried > self.config.max_candidates:
            return _STOP
        self.times.shapes += 1
        result = refine_candidate(self.gray, self.camera, poly, self.marker, self.config,
                                  self.times, self.accept)
        if isinstance(result, Rejection):
            if self.rejections is not None:
                self.rejections.append(result)
            if self.stream and result.reason == 'uncertain':
                self.measured.append(centre)
            return result
        self.centres.append(centre)
        self.found.append(result)
        self.times.accepted += 1
        return result


def edge_outlines(gray: np.ndarray, camera: Camera, marker: HMarker, cfg: DetectorConfig,
                  roi: Roi | None = None) -> list[np.ndarray]:
    """Return H outlines (12, 2) fitted to the edge segments of the marking masks, best first.

    For H's that are not one clean region (clipped into a bright pad, cut by a leg or a
    shadow): see :mod:`.hypotheses`. Ideal pixels, OUTLINE order.
    """
    # Traced as finely as the fine pass traces: the strokes of H's under 80 px are a few
    # pixels wide, too few for straight pieces when halved.
    search, masks = marking_masks(gray, cfg, roi, cfg.small_max_trace_px)
    if search is None:
        return []
    origin = np.array(search.roi[:2], dtype=np.float64)
    found = []
    for sign, mask in masks:
        seg = boundary_segments(mask, sign, search.scale, origin, camera)
        found += hypotheses(seg, marker, cfg)
    found.sort(key=lambda h: -h.coverage)
    return [h.outline for h in found
            if float(np.max(np.ptp(h.outline, axis=0))) >= cfg.min_size_px]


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
