# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""Stage 2, shape: whether a traced region is an H, and where its 12 corners are.

Each outline is checked cheaply first (solidity, the two deep bays of an H facing each other
across the cross arm, a quadrilateral hull), reduced to 12 vertices, labelled by its pattern of
convex and re-entrant corners, and replaced by the marker outline mapped onto it by one
homography. Small regions are traced again on an upsampled crop.
"""

from __future__ import annotations

import math
from typing import Iterator

import cv2
import numpy as np

from .config import DetectorConfig
from .results import Region
from .. import small_solvers
from ..camera import Camera
from ..marker import OUTLINE_CONVEX


_PATTERN = ''.join('C' if c else 'X' for c in OUTLINE_CONVEX)
_IDX12 = np.arange(12)
_PREV12, _NEXT12 = (_IDX12 - 1) % 12, (_IDX12 + 1) % 12
#: Thresholds of the fine retrace, as fractions of the way from the surroundings' level to the
#: marking's extreme: the first, then the others while a cut's outline fails at its edges or lines.
RETRACE_CUTS = (0.35, 0.25, 0.5)


def signed_area(p: np.ndarray) -> float:
    """Return the shoelace area of a closed polygon (N, 2).

    Positive when it runs counter-clockwise in x, y (clockwise on a screen, y down).
    """
    x, y = p[:, 0], p[:, 1]
    return 0.5 * float(x[:-1] @ y[1:] - x[1:] @ y[:-1] + x[-1] * y[0] - x[0] * y[-1])


def _reduce_to(poly: np.ndarray, n: int) -> np.ndarray:
    """Drop the least significant vertex until ``n`` remain.

    The least significant makes the smallest triangle with its neighbours; after each drop only
    the two neighbours' areas change. In plain Python floats: a few dozen vertices, where
    numpy's per-call cost would dominate.
    """
    p = np.asarray(poly, dtype=np.float64)
    m = len(p)
    if m <= n:
        return p
    xs, ys = p[:, 0].tolist(), p[:, 1].tolist()
    prev = [m - 1] + list(range(m - 1))
    nxt = list(range(1, m)) + [0]

    def area(k: int) -> float:
        a, c = prev[k], nxt[k]
        ax, ay = xs[a], ys[a]
        return abs((xs[k] - ax) * (ys[c] - ay) - (xs[c] - ax) * (ys[k] - ay))

    areas = [area(k) for k in range(m)]
    alive = [True] * m
    for _ in range(m - n):
        # The first of the smallest, as argmin; dropped vertices never come up again.
        k = min(range(m), key=areas.__getitem__)
        alive[k] = False
        areas[k] = np.inf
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
    return _RetraceCrop(gray, contour, sign).trace(cut)


class _RetraceCrop:
    """The upsampled crop around one region and its levels, made once for every cut."""

    def __init__(self, gray: np.ndarray, contour: np.ndarray, sign: int) -> None:
        x, y, bw, bh = cv2.boundingRect(np.round(contour).astype(np.int32).reshape(-1, 1, 2))
        span = max(bw, bh)
        self.m = m = max(3, int(0.25 * span))
        self.x0, self.y0 = x0, y0 = max(x - m, 0), max(y - m, 0)
        x1, y1 = min(x + bw + m, gray.shape[1]), min(y + bh + m, gray.shape[0])
        # About 360 traced pixels across the H: 4× for the smallest, less for larger ones.
        self.k = k = int(np.clip(np.ceil(360.0 / max(span, 1)), 2, 4))
        crop = cv2.resize(gray[y0:y1, x0:x1], None, fx=k, fy=k, interpolation=cv2.INTER_CUBIC)
        self.crop = crop if sign > 0 else -crop
        # The surroundings fill most of the crop (median); thin, blurred strokes never reach
        # the marking's full level, so the first cut lies about a third of the way to the
        # extreme.
        sample = self.crop[::3, ::3].ravel()
        part = np.partition(sample, (len(sample) // 2, int(0.99 * (len(sample) - 1))))
        self.bg, self.fg = part[len(sample) // 2], part[int(0.99 * (len(sample) - 1))]
        self.centre = tuple(map(float, (contour.mean(axis=0) - [x0, y0] + 0.5) * k - 0.5))
        self.expected = abs(cv2.contourArea(contour.astype(np.float32).reshape(-1, 1, 2))) * k * k

    def trace(self, cut: float) -> np.ndarray | None:
        """Return the region's outline at ``cut``, full-image pixels, or None."""
        binary = (self.crop > self.bg + cut * (self.fg - self.bg)).astype(np.uint8)
        contours, _ = cv2.findContours(binary, cv2.RETR_LIST, cv2.CHAIN_APPROX_SIMPLE)
        if not contours:
            return None
        # The region's own outline: around its centre, and of about its area (not a ring or
        # pad edge around it that the crop also holds, nor a speck).
        k, expected = self.k, self.expected
        best, best_score = None, np.inf
        for c in contours:
            area = cv2.contourArea(c)
            if area < 0.3 * expected or area > 3.0 * expected:
                continue
            if cv2.pointPolygonTest(c, self.centre, True) > -k * self.m:
                score = abs(np.log(area / expected))
                if score < best_score:
                    best, best_score = c, score
        if best is None:
            return None
        return (best.reshape(-1, 2).astype(np.float64) + 0.5) / k - 0.5 + [self.x0, self.y0]


def _looks_like_h(contour: np.ndarray, cfg: DetectorConfig) -> bool | None:
    """Cheap tests on a closed outline (pixels): solidity, two facing bays, a 4-6 sided hull.

    Returns None when the trace intersects itself (thin, blurred strokes) and cannot be
    judged: a finer trace may still be an H.
    """
    ci = np.rint(contour).astype(np.int32).reshape(-1, 1, 2)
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
    d = defects.reshape(-1, 4).tolist()
    # The three deepest bays (ties cannot change the verdict: equal second and third depths
    # fail the test below whichever comes first).
    order = sorted(range(len(d)), key=lambda i: d[i][3], reverse=True)[:3]
    depth = [d[i][3] / 256.0 for i in order]
    x, y, bw, bh = cv2.boundingRect(ci)
    span = max(bw, bh)
    if (depth[1] < 0.12 * span or depth[1] < 0.35 * depth[0]
            or (len(depth) > 2 and depth[2] > 0.5 * depth[1])):
        return False
    # The two bays face each other across the cross arm: their deepest points are close
    # together compared with the H's size.
    (ax, ay), (bx, by) = contour[[d[order[0]][2], d[order[1]][2]]].tolist()
    if math.hypot(ax - bx, ay - by) > 0.6 * span:
        return False
    # The hull is a quadrilateral (the four outer corners), seen in perspective.
    hull_poly = cv2.approxPolyDP(hull, 0.04 * cv2.arcLength(ci, True), True)
    return 4 <= len(hull_poly) <= 6


def h_outlines(region: Region, camera: Camera, model: np.ndarray, gray: np.ndarray | None,
               cfg: DetectorConfig, fine: bool = False,
               verdicts: dict[int, bool | None] | None = None) -> Iterator[np.ndarray]:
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
        verdicts: the shape test's verdicts by ``id(region)``, kept by the caller while its
            regions live: the coarse and the fine pass test a region once.
    """
    if verdicts is None:
        verdict = _looks_like_h(region.points, cfg)
    elif id(region) in verdicts:
        verdict = verdicts[id(region)]
    else:
        verdict = verdicts[id(region)] = _looks_like_h(region.points, cfg)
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
    crop = _RetraceCrop(gray, region.points, region.sign)
    for cut in RETRACE_CUTS:
        finer = crop.trace(cut)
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
    fitted_before = set()
    for poly in _simplified(c32, base_eps, camera):
        ordered = label_outline(_reduce_to(poly, 12))
        if ordered is None:
            continue
        # Simplifications at different tolerances often keep the same 12 vertices: the same
        # fit again cannot do better.
        key = ordered.tobytes()
        if key in fitted_before:
            continue
        fitted_before.add(key)
        fitted, err = fit_outline(model, ordered)
        if fitted is not None and err < best_err:
            best, best_err = fitted, err
            # This close, the edges stage (which re-measures every edge) ends the same.
            if err < 0.25 * limit:
                break
    return best


#: Tolerances of the outline simplification tried, in units of the base tolerance, in order.
_SIMPLIFY_FACTORS = (1.0, 2.0, 0.6, 3.0, 1.5, 0.4, 0.25)


def _simplified(c32: np.ndarray, base_eps: float, camera: Camera) -> Iterator[np.ndarray]:
    """Yield the distinct 12-32 vertex simplifications of a trace, ideal pixels.

    The first tolerance usually gives a close fit and ends the search; the others' vertices
    are undistorted in one call.
    """
    seen = set()
    polys = []
    for factor in _SIMPLIFY_FACTORS:
        poly = cv2.approxPolyDP(c32, base_eps * factor, True)
        if 12 <= len(poly) <= 32 and len(poly) not in seen:
            seen.add(len(poly))
            if not polys and factor == _SIMPLIFY_FACTORS[0]:
                yield camera.pixels_to_ideal(poly.reshape(-1, 2))
                continue
            polys.append(poly.reshape(-1, 2))
    if not polys:
        return
    ideal = camera.pixels_to_ideal(np.concatenate(polys))
    start = 0
    for poly in polys:
        yield ideal[start:start + len(poly)]
        start += len(poly)


def fit_outline(model: np.ndarray, poly: np.ndarray) -> tuple[np.ndarray | None, float]:
    """Return the marker outline mapped onto a labelled 12-gon, and the RMS distance (px).

    The map is a least-squares homography (DLT on normalised points, closed form).
    """
    H = homography_dlt(model, poly)
    if H is None:
        return None, np.inf
    hp = model @ H[:, :2].T + H[:, 2]
    w = hp[:, 2:3]
    if np.abs(w).min() < 1e-12:
        return None, np.inf
    proj = hp[:, :2] / w
    d = proj - poly
    return proj, float(np.sqrt(np.einsum('ij,ij->', d, d) / len(d)))


def _normalised(p: np.ndarray) -> tuple[np.ndarray, float, np.ndarray]:
    """Return (centroid, scale, points moved to the centroid and scaled to RMS radius √2)."""
    c = p.mean(axis=0)
    d = p - c
    s = np.sqrt(2.0) / max(float(np.sqrt(np.einsum('ij,ij->', d, d) / len(d))), 1e-12)
    return c, s, d * s


def homography_dlt(src: np.ndarray, dst: np.ndarray) -> np.ndarray | None:
    """Return the homography (3, 3) mapping (N, 2) ``src`` onto ``dst`` (N >= 4).

    In the algebraic least-squares sense, Hartley-normalised; None if degenerate.
    """
    cs, ss, a = _normalised(src)
    cd, sd, b = _normalised(dst)
    n = len(a)
    A = np.zeros((2 * n, 9))
    A[0::2, 0:2], A[0::2, 2] = a, 1.0
    A[0::2, 6:8], A[0::2, 8] = -b[:, :1] * a, -b[:, 0]
    A[1::2, 3:5], A[1::2, 5] = a, 1.0
    A[1::2, 6:8], A[1::2, 8] = -b[:, 1:] * a, -b[:, 1]
    _, sv, vt = small_solvers.svd(A)
    if sv[7] < 1e-12 * sv[0]:      # rank under 8: the points do not fix a homography
        return None
    # H = Td⁻¹ Hn Ts, the normalisations being a scale about a centroid each.
    Ts = np.array([[ss, 0.0, -ss * cs[0]], [0.0, ss, -ss * cs[1]], [0.0, 0.0, 1.0]])
    Td_inv = np.array([[1.0 / sd, 0.0, cd[0]], [0.0, 1.0 / sd, cd[1]], [0.0, 0.0, 1.0]])
    H = Td_inv @ (vt[-1].reshape(3, 3) @ Ts)
    return H / H[2, 2] if abs(H[2, 2]) > 1e-15 else None


def label_outline(poly: np.ndarray) -> np.ndarray | None:
    """Return a 12-gon in OUTLINE order if its convex/re-entrant pattern is an H's, else None."""
    # A front-facing H, in OUTLINE order, runs counter-clockwise on screen (negative signed
    # area with y down); a loop traced the other way round is reversed.
    if signed_area(poly) > 0:
        poly = poly[::-1]
    prev, nxt = poly[_PREV12], poly[_NEXT12]
    cross = ((poly[:, 0] - prev[:, 0]) * (nxt[:, 1] - poly[:, 1])
             - (poly[:, 1] - prev[:, 1]) * (nxt[:, 0] - poly[:, 0]))
    pattern = ''.join('C' if c < 0 else 'X' for c in cross.tolist())
    shift = (pattern * 2).find(_PATTERN)
    if shift < 0:
        return None
    return poly[(_IDX12 + shift) % 12]
