# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""Stage 2, shape: whether a traced region is an H, and where its 12 corners are.

Each outline is checked cheaply first (solidity, the two deep bays of an H facing each other
across the cross arm, a quadrilateral hull), reduced to 12 vertices, labelled by its pattern of
convex and re-entrant corners, and replaced by the marker outline mapped onto it by one
homography. Small regions are traced again on an upsampled crop.
"""

from __future__ import annotations

from typing import Iterator

import cv2
import numpy as np

from .config import DetectorConfig
from .results import Region
from ..camera import Camera
from ..marker import OUTLINE_CONVEX, OUTLINE_GRID_INDEX


_PATTERN = ''.join('C' if c else 'X' for c in OUTLINE_CONVEX)
_IDX12 = np.arange(12)
_PREV12, _NEXT12 = (_IDX12 - 1) % 12, (_IDX12 + 1) % 12
#: Thresholds of the fine retrace, as fractions of the way from the surroundings' level to the
#: marking's extreme: the first, then the others while a cut's outline fails at its edges or lines.
RETRACE_CUTS = (0.35, 0.25, 0.5)


def grid_to_corners(grid: np.ndarray) -> np.ndarray:
    """(12, 2) outline corners from a (4, 4, 2) grid, in :data:`OUTLINE_GRID_INDEX` order."""
    return np.array([grid[i, j] for i, j in OUTLINE_GRID_INDEX])


def _signed_area(p: np.ndarray) -> float:
    x, y = p[:, 0], p[:, 1]
    return 0.5 * float(x[:-1] @ y[1:] - x[1:] @ y[:-1] + x[-1] * y[0] - x[0] * y[-1])


def _reduce_to(poly: np.ndarray, n: int) -> np.ndarray:
    """Drop the least significant vertex until ``n`` remain.

    The least significant makes the smallest triangle with its neighbours; after each drop only
    the two neighbours' areas change.
    """
    p = np.asarray(poly, dtype=np.float64)
    m = len(p)
    if m <= n:
        return p
    alive = np.ones(m, bool)
    idx = np.arange(m)
    prev, nxt = (idx - 1) % m, (idx + 1) % m

    def area(k: int) -> float:
        a, b, c = p[prev[k]], p[k], p[nxt[k]]
        return abs((b[0] - a[0]) * (c[1] - a[1]) - (c[0] - a[0]) * (b[1] - a[1]))

    q, r = p[prev], p[nxt]
    areas = np.abs((p[:, 0] - q[:, 0]) * (r[:, 1] - q[:, 1])
                   - (r[:, 0] - q[:, 0]) * (p[:, 1] - q[:, 1]))
    for _ in range(m - n):
        k = int(np.argmin(np.where(alive, areas, np.inf)))
        alive[k] = False
        a, c = prev[k], nxt[k]
        nxt[a], prev[c] = c, a
        areas[a], areas[c] = area(a), area(c)
    return p[alive]


def retrace(gray: np.ndarray, contour: np.ndarray, sign: int,
            cut: float = RETRACE_CUTS[0]) -> np.ndarray | None:
    """Return the same region traced again on an upsampled full-resolution crop.

    Thresholded between the region and its surroundings: a smooth, sub-pixel outline for small
    markers whose strokes are only a few pixels wide. Full-image pixels in and out. ``cut``:
    where the threshold lies between the surroundings' level (0) and the marking's extreme (1).
    """
    x, y, bw, bh = cv2.boundingRect(np.round(contour).astype(np.int32).reshape(-1, 1, 2))
    span = max(bw, bh)
    m = max(3, int(0.25 * span))
    x0, y0 = max(x - m, 0), max(y - m, 0)
    x1, y1 = min(x + bw + m, gray.shape[1]), min(y + bh + m, gray.shape[0])
    # About 360 traced pixels across the H: 4× for the smallest, less for larger ones.
    k = int(np.clip(np.ceil(360.0 / max(span, 1)), 2, 4))
    crop = cv2.resize(gray[y0:y1, x0:x1], None, fx=k, fy=k, interpolation=cv2.INTER_CUBIC)
    crop = crop if sign > 0 else -crop
    # The surroundings fill most of the crop (median); thin, blurred strokes never reach the
    # marking's full level, so the first cut lies about a third of the way to the extreme.
    sample = crop[::3, ::3].ravel()
    part = np.partition(sample, (len(sample) // 2, int(0.99 * (len(sample) - 1))))
    bg, fg = part[len(sample) // 2], part[int(0.99 * (len(sample) - 1))]
    binary = (crop > bg + cut * (fg - bg)).astype(np.uint8)
    contours, _ = cv2.findContours(binary, cv2.RETR_LIST, cv2.CHAIN_APPROX_SIMPLE)
    if not contours:
        return None
    centre = (contour.mean(axis=0) - [x0, y0] + 0.5) * k - 0.5
    # The region's own outline: around its centre, and of about its area (not a ring or pad
    # edge around it that the crop also holds, nor a speck).
    expected = abs(cv2.contourArea(contour.astype(np.float32).reshape(-1, 1, 2))) * k * k
    best, best_score = None, np.inf
    for c in contours:
        area = cv2.contourArea(c)
        if area < 0.3 * expected or area > 3.0 * expected:
            continue
        if cv2.pointPolygonTest(c, tuple(map(float, centre)), True) > -k * m:
            score = abs(np.log(area / expected))
            if score < best_score:
                best, best_score = c, score
    if best is None:
        return None
    return (best.reshape(-1, 2).astype(np.float64) + 0.5) / k - 0.5 + [x0, y0]


def _looks_like_h(contour: np.ndarray, cfg: DetectorConfig) -> bool | None:
    """Cheap tests on a closed outline (pixels): solidity, two facing bays, a 4-6 sided hull.

    Returns None when the trace intersects itself (thin, blurred strokes) and cannot be
    judged: a finer trace may still be an H.
    """
    ci = np.round(contour).astype(np.int32).reshape(-1, 1, 2)
    area = abs(cv2.contourArea(ci))
    if area < 20:
        return False
    hull_idx = cv2.convexHull(ci, returnPoints=False)
    hull = ci[hull_idx.ravel()]
    solidity = area / max(cv2.contourArea(hull), 1e-9)
    if not cfg.min_solidity <= solidity <= cfg.max_solidity:
        return False
    try:
        # An H has exactly two deep bays in its convex hull (the gaps between the legs).
        defects = cv2.convexityDefects(ci, hull_idx)
    except cv2.error:  # a self-intersecting trace
        return None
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
               cfg: DetectorConfig, fine: bool = False) -> Iterator[np.ndarray]:
    """Return the 12-vertex H outlines of a region, if it is H-shaped.

    Ideal pixels, in :data:`OUTLINE_GRID_INDEX` order.

    One of the two symmetric starts is returned; the caller resolves the 180° ambiguity.

    Args:
        region: a traced outline (stage 1).
        camera: to undistort the outline, so that the H's edges are straight.
        model: (12, 2) the marker's outline in its plane (:meth:`HMarker.polygon`).
        gray: the full image, for retracing (None: no retrace).
        cfg: detector settings.
        fine: False: the outline as traced. True: the region traced again on an upsampled
            full-resolution crop, for regions small *at the scale they were traced at* (a
            90 px H in a halved 1280×720 frame was traced at 45 px) and for traces that
            intersect themselves; nothing for the others.
    """
    verdict = _looks_like_h(region.points, cfg)
    if verdict is False:
        return
    if not fine:
        if verdict:
            out = _outline_from_trace(region.points, camera, model, cfg)
            if out is not None:
                yield out
        return
    if gray is None or (verdict and region.traced_span_px >= cfg.retrace_below_px):
        return
    # The retrace's cut between surroundings and marking is a guess; on strokes of 2-3 px a
    # pixel's shift of the traced corners between cuts decides whether the edge profiles find
    # a thin cross arm (a real 25 px H: every edge lost at one cut, found at the others). The
    # caller refines the outlines in order while their edges or lines fail.
    seen: list[np.ndarray] = []
    for cut in RETRACE_CUTS:
        finer = retrace(gray, region.points, region.sign, cut)
        # A trace that could not be judged must pass the shape test retraced.
        if finer is None or not (verdict or _looks_like_h(finer, cfg)):
            continue
        out = _outline_from_trace(finer, camera, model, cfg)
        if out is not None and not any(np.abs(out - o).max() < 0.25 for o in seen):
            seen.append(out)
            yield out


def _outline_from_trace(trace: np.ndarray, camera: Camera, model: np.ndarray,
                        cfg: DetectorConfig) -> np.ndarray | None:
    """Return the best homography-fitted 12-gon of one trace (pixels), ideal pixels, or None."""
    lo, hi = trace.min(axis=0), trace.max(axis=0)
    span = float(np.max(hi - lo))
    c32 = trace.astype(np.float32).reshape(-1, 1, 2)
    # Simplify in raw pixels (cheap), then undistort only the vertices: the sub-pixel stage
    # re-measures every edge, so the vertices need only be close. Noise and blur make the right
    # tolerance uncertain, so several are tried; each labelled 12-gon is scored by how well one
    # homography maps the marker's outline onto it, and is replaced by that projected outline.
    base_eps = max(1.0, 0.01 * span)
    limit = max(cfg.outline_fit_px, cfg.outline_fit_fraction * span)
    best, best_err = None, limit
    seen = set()
    for factor in (1.0, 2.0, 0.6, 3.0, 1.5, 0.4, 0.25):
        poly = cv2.approxPolyDP(c32, base_eps * factor, True)
        if not 12 <= len(poly) <= 32 or len(poly) in seen:
            continue
        seen.add(len(poly))
        ordered = label_outline(_reduce_to(camera.pixels_to_ideal(poly.reshape(-1, 2)), 12))
        if ordered is None:
            continue
        fitted, err = fit_outline(model, ordered)
        if fitted is not None and err < best_err:
            best, best_err = fitted, err
            # This close, the edges stage (which re-measures every edge) ends the same.
            if err < 0.25 * limit:
                break
    return best


def fit_outline(model: np.ndarray, poly: np.ndarray) -> tuple[np.ndarray | None, float]:
    """Return the marker outline mapped onto a labelled 12-gon, and the RMS distance (px).

    The map is a least-squares homography (DLT on normalised points, closed form).
    """
    H = homography_dlt(model, poly)
    if H is None:
        return None, np.inf
    hp = np.column_stack([model, np.ones(len(model))]) @ H.T
    if np.any(np.abs(hp[:, 2]) < 1e-12):
        return None, np.inf
    proj = hp[:, :2] / hp[:, 2:3]
    return proj, float(np.sqrt(np.mean(np.sum((proj - poly) ** 2, axis=1))))


def _normaliser(p: np.ndarray) -> np.ndarray:
    c = p.mean(axis=0)
    s = np.sqrt(2.0) / max(float(np.sqrt(np.mean(np.sum((p - c) ** 2, axis=1)))), 1e-12)
    return np.array([[s, 0.0, -s * c[0]], [0.0, s, -s * c[1]], [0.0, 0.0, 1.0]])


def homography_dlt(src: np.ndarray, dst: np.ndarray) -> np.ndarray | None:
    """Return the homography (3, 3) mapping (N, 2) ``src`` onto ``dst`` (N >= 4).

    In the algebraic least-squares sense, Hartley-normalised; None if degenerate.
    """
    Ts, Td = _normaliser(src), _normaliser(dst)
    a = src @ Ts[:2, :2].T + Ts[:2, 2]
    b = dst @ Td[:2, :2].T + Td[:2, 2]
    n = len(a)
    A = np.zeros((2 * n, 9))
    A[0::2, 0:2], A[0::2, 2] = a, 1.0
    A[0::2, 6:8], A[0::2, 8] = -b[:, :1] * a, -b[:, 0]
    A[1::2, 3:5], A[1::2, 5] = a, 1.0
    A[1::2, 6:8], A[1::2, 8] = -b[:, 1:] * a, -b[:, 1]
    _, sv, vt = np.linalg.svd(A, full_matrices=False)
    if sv[-2] < 1e-12 * sv[0]:
        return None
    Hn = vt[-1].reshape(3, 3)
    H = np.linalg.solve(Td, Hn @ Ts)
    return H / H[2, 2] if abs(H[2, 2]) > 1e-15 else None


def label_outline(poly: np.ndarray) -> np.ndarray | None:
    """Return a 12-gon in OUTLINE order if its convex/re-entrant pattern is an H's, else None."""
    # A front-facing H, in OUTLINE order, runs counter-clockwise on screen (negative signed
    # area with y down); a loop traced the other way round is reversed.
    if _signed_area(poly) > 0:
        poly = poly[::-1]
    prev, nxt = poly[_PREV12], poly[_NEXT12]
    cross = ((poly[:, 0] - prev[:, 0]) * (nxt[:, 1] - poly[:, 1])
             - (poly[:, 1] - prev[:, 1]) * (nxt[:, 0] - poly[:, 0]))
    pattern = ''.join('C' if c < 0 else 'X' for c in cross.tolist())
    shift = (pattern * 2).find(_PATTERN)
    if shift < 0:
        return None
    return poly[(_IDX12 + shift) % 12]
