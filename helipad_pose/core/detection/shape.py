# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""Stage 2, shape: is a traced region an H, and where are its 12 corners?

Each outline is checked cheaply first (solidity, the two deep bays of an H facing each other
across the cross arm, a quadrilateral hull), reduced to 12 vertices, labelled by its pattern of
convex and re-entrant corners, and replaced by the marker outline mapped onto it by one
homography. Small regions are traced again on an upsampled crop.
"""

from __future__ import annotations

from typing import Iterator

import cv2
import numpy as np

from ..camera import Camera
from ..marker import OUTLINE_CONVEX, OUTLINE_GRID_INDEX
from .config import DetectorConfig
from .results import Region

_PATTERN = ''.join('C' if c else 'X' for c in OUTLINE_CONVEX)


def grid_to_corners(grid: np.ndarray) -> np.ndarray:
    """(12, 2) outline corners from a (4, 4, 2) grid, in :data:`OUTLINE_GRID_INDEX` order."""
    return np.array([grid[i, j] for i, j in OUTLINE_GRID_INDEX])


def _signed_area(p: np.ndarray) -> float:
    x, y = p[:, 0], p[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def _reduce_to(poly: np.ndarray, n: int) -> np.ndarray:
    """Drop the least significant vertex (smallest triangle area) until ``n`` remain."""
    p = [tuple(v) for v in poly.tolist()]
    while len(p) > n:
        m = len(p)
        best, best_k = None, 0
        for k in range(m):
            (ax, ay), (bx, by), (cx, cy) = p[k - 1], p[k], p[(k + 1) % m]
            area = abs((bx - ax) * (cy - ay) - (cx - ax) * (by - ay))
            if best is None or area < best:
                best, best_k = area, k
        del p[best_k]
    return np.array(p)


def retrace(gray: np.ndarray, contour: np.ndarray, sign: int) -> np.ndarray | None:
    """The same region traced again on a 4× upsampled crop, thresholded between the region and
    its surroundings: a smooth, sub-pixel outline for small markers whose strokes are only a
    few pixels wide. Full-image pixels in and out."""
    x, y, bw, bh = cv2.boundingRect(contour.astype(np.int32).reshape(-1, 1, 2))
    m = max(3, int(0.25 * max(bw, bh)))
    x0, y0 = max(x - m, 0), max(y - m, 0)
    x1, y1 = min(x + bw + m, gray.shape[1]), min(y + bh + m, gray.shape[0])
    k = 4
    crop = cv2.resize(gray[y0:y1, x0:x1], None, fx=k, fy=k, interpolation=cv2.INTER_CUBIC)
    crop = crop if sign > 0 else -crop
    # The surroundings fill most of the crop (median); thin, blurred strokes never reach the
    # marking's full level, so cut a third of the way from the surroundings to the extreme.
    bg, fg = np.percentile(crop[::3, ::3], (50, 99))
    binary = (crop > bg + 0.35 * (fg - bg)).astype(np.uint8)
    contours, _ = cv2.findContours(binary, cv2.RETR_LIST, cv2.CHAIN_APPROX_SIMPLE)
    if not contours:
        return None
    centre = (contour.mean(axis=0) - [x0, y0] + 0.5) * k - 0.5
    best, best_area = None, 0.0
    for c in contours:
        area = cv2.contourArea(c)
        if area > best_area and cv2.pointPolygonTest(c, tuple(map(float, centre)), True) > -k * m:
            best, best_area = c, area
    if best is None or best_area < 0.3 * cv2.contourArea(
            contour.astype(np.float32).reshape(-1, 1, 2)) * k * k:
        return None
    return (best.reshape(-1, 2).astype(np.float64) + 0.5) / k - 0.5 + [x0, y0]


def _looks_like_h(contour: np.ndarray, cfg: DetectorConfig) -> bool:
    """Cheap tests on a closed outline (pixels): solidity, two facing bays, a 4-6 sided hull."""
    ci = np.round(contour).astype(np.int32).reshape(-1, 1, 2)
    area = abs(cv2.contourArea(ci))
    if area < 20:
        return False
    try:
        hull_idx = cv2.convexHull(ci, returnPoints=False)
        hull = ci[hull_idx.ravel()]
        solidity = area / max(cv2.contourArea(hull), 1e-9)
        if not cfg.min_solidity <= solidity <= cfg.max_solidity:
            return False
        # An H has exactly two deep bays in its convex hull (the gaps between the legs).
        defects = cv2.convexityDefects(ci, hull_idx)
    except cv2.error:  # self-intersecting traces of thin regions
        return False
    if defects is None or len(defects) < 2:
        return False
    d = defects.reshape(-1, 4)
    order = np.argsort(d[:, 3])[::-1]
    depth = d[order, 3] / 256.0
    x, y, bw, bh = cv2.boundingRect(ci)
    span = max(bw, bh)
    if (depth[1] < 0.12 * span or depth[1] < 0.35 * depth[0]
            or (len(depth) > 2 and depth[2] > 0.5 * depth[1])):
        return False
    # The two bays face each other across the cross arm: their deepest points are close
    # together compared with the H's size.
    far = contour[d[order[:2], 2]]
    if np.linalg.norm(far[0] - far[1]) > 0.6 * span:
        return False
    # The hull is a quadrilateral (the four outer corners), seen in perspective.
    hull_poly = cv2.approxPolyDP(hull, 0.04 * cv2.arcLength(ci, True), True)
    return 4 <= len(hull_poly) <= 6


def h_outlines(region: Region, camera: Camera, model: np.ndarray, gray: np.ndarray | None,
               cfg: DetectorConfig) -> Iterator[np.ndarray]:
    """12-vertex H outlines (ideal pixels, :data:`OUTLINE_GRID_INDEX` order) of a region, if it
    is H-shaped: one per tracing (the small-marker retrace after the coarse one), best first.

    One of the two symmetric starts is returned; the caller resolves the 180° ambiguity.

    Args:
        region: a traced outline (stage 1).
        camera: to undistort the outline, so that the H's edges are straight.
        model: (12, 2) the marker's outline in its plane (:meth:`HMarker.polygon`).
        gray: the full image, for retracing small markers (None: no retrace).
        cfg: detector settings.
    """
    contour = region.points
    if not _looks_like_h(contour, cfg):
        return
    x, y, bw, bh = cv2.boundingRect(np.round(contour).astype(np.int32).reshape(-1, 1, 2))
    span = max(bw, bh)
    c32 = contour.astype(np.float32).reshape(-1, 1, 2)

    def traces() -> Iterator[np.ndarray]:
        yield c32
        # Small markers: a finer tracing, made only if the coarse one did not serve.
        if gray is not None and span < cfg.retrace_below_px:
            finer = retrace(gray, contour, region.sign)
            if finer is not None:
                yield finer.astype(np.float32).reshape(-1, 1, 2)

    # Simplify in raw pixels (cheap), then undistort only the vertices: the sub-pixel stage
    # re-measures every edge, so the vertices need only be close. Noise and blur make the right
    # tolerance uncertain, so several are tried; each labelled 12-gon is scored by how well one
    # homography maps the marker's outline onto it, and is replaced by that projected outline.
    base_eps = max(1.0, 0.01 * span)
    for trace in traces():
        best, best_err = None, max(cfg.outline_fit_px, cfg.outline_fit_fraction * span)
        seen = set()
        for factor in (1.0, 2.0, 0.6, 3.0, 1.5, 0.4):
            poly = cv2.approxPolyDP(trace, base_eps * factor, True)
            if not 12 <= len(poly) <= 24 or len(poly) in seen:
                continue
            seen.add(len(poly))
            ordered = label_outline(
                _reduce_to(camera.pixels_to_ideal(poly.reshape(-1, 2)), 12))
            if ordered is None:
                continue
            fitted, err = fit_outline(model, ordered)
            if fitted is not None and err < best_err:
                best, best_err = fitted, err
        if best is not None:
            yield best


def fit_outline(model: np.ndarray, poly: np.ndarray) -> tuple[np.ndarray | None, float]:
    """The marker outline mapped onto a labelled 12-gon by a least-squares homography, and the
    RMS distance (px) between the two."""
    H, _ = cv2.findHomography(model.astype(np.float64), poly.astype(np.float64), 0)
    if H is None:
        return None, np.inf
    hp = np.column_stack([model, np.ones(len(model))]) @ H.T
    if np.any(np.abs(hp[:, 2]) < 1e-12):
        return None, np.inf
    proj = hp[:, :2] / hp[:, 2:3]
    return proj, float(np.sqrt(np.mean(np.sum((proj - poly) ** 2, axis=1))))


def label_outline(poly: np.ndarray) -> np.ndarray | None:
    """A 12-gon in OUTLINE order if its convex/re-entrant pattern is an H's, else None."""
    # A front-facing H, in OUTLINE order, runs counter-clockwise on screen (negative signed
    # area with y down); a loop traced the other way round is reversed.
    if _signed_area(poly) > 0:
        poly = poly[::-1]
    prev, nxt = np.roll(poly, 1, axis=0), np.roll(poly, -1, axis=0)
    cross = ((poly[:, 0] - prev[:, 0]) * (nxt[:, 1] - poly[:, 1])
             - (poly[:, 1] - prev[:, 1]) * (nxt[:, 0] - poly[:, 0]))
    pattern = ''.join('C' if c < 0 else 'X' for c in cross.tolist())
    shift = (pattern * 2).find(_PATTERN)
    if shift < 0:
        return None
    return np.roll(poly, -shift, axis=0)
