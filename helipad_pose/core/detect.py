"""Finding the H marking in an image: its 8 edge lines, 16 grid points and 12 corners.

Pipeline (all adaptive, no fixed global threshold):

1. Candidate regions: the image (or a half-size copy, for large frames) against its local mean
   over a window that scales with the image, once for bright and once for dark regions; the
   outlines of the connected regions are traced.
2. Shape: each outline is undistorted (so edges are straight under lens distortion), reduced to
   12 vertices, and kept only if its pattern of convex and re-entrant corners is that of an H.
3. Sub-pixel edges: intensity profiles across each of the 12 sides are read from the raw image
   at their distorted positions; the edge is where a profile crosses halfway between its inside
   and outside levels. Each marker line (4 in set A, 4 in set B) is a total-least-squares fit to
   the edge points of all sides lying on it, in undistorted coordinates.
4. Sets A and B are told apart by the cross ratios of their intersections (the paper's test),
   which must match the configured marker; contrast and edge support must be sufficient.

Pose and the final check (reprojection of all 16 grid points) are done by
:class:`helipad_pose.estimator.Estimator`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Iterator

import cv2
import numpy as np

from .camera import Camera
from .marker import (OUTLINE_CONVEX, OUTLINE_GRID_INDEX, OUTLINE_SIDE_LINE, POLARITIES, HMarker,
                     cross_ratio)
from .pose import grid_from_lines

_PATTERN = ''.join('C' if c else 'X' for c in OUTLINE_CONVEX)


@dataclass(frozen=True)
class DetectorConfig:
    """Detector settings; the defaults suit 640×480 to 4K cameras.

    Attributes:
        polarity: ``auto``, ``light`` (bright H on a darker pad, ICAO) or ``dark`` (dark H).
        min_size_px: smallest H outline extent considered, pixels.
        window_fraction: local-mean window as a fraction of the smaller image side.
        threshold_offset: grey levels above/below the local mean that count as H.
        min_contrast: smallest H-to-background step at the edges, grey levels.
        cross_ratio_tolerance: allowed relative deviation of the measured cross ratios (widened
            for small markers by the measurement's own uncertainty).
        edge_bias_px: systematic edge displacement (blur, printing) the cross-ratio test allows.
        min_edge_support: fraction of edge samples per line that must find a clean edge.
        max_candidates: stop after this many shape candidates per image (bounds the time).
    """

    polarity: str = 'auto'
    min_size_px: float = 16.0
    window_fraction: float = 0.25
    threshold_offset: float = 6.0
    min_contrast: float = 12.0
    cross_ratio_tolerance: float = 0.15
    edge_bias_px: float = 0.5
    min_edge_support: float = 0.5
    max_candidates: int = 40

    def __post_init__(self) -> None:
        if self.polarity not in POLARITIES:
            raise ValueError(f'polarity must be one of {POLARITIES}, got {self.polarity!r}')
        for name in ('min_size_px', 'window_fraction', 'threshold_offset', 'min_contrast',
                     'cross_ratio_tolerance', 'edge_bias_px', 'min_edge_support'):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise ValueError(f'{name} must be finite and >= 0, got {v}')
        if not 0 < self.window_fraction <= 1:
            raise ValueError('window_fraction must be in (0, 1]')


@dataclass
class Candidate:
    """An H found in the image, before pose.

    Coordinates are *normalized* (undistorted rays) unless named ``_px`` (raw-image pixels).
    Grid and lines follow the marker numbering: ``grid[i, j] = A_i ∩ B_j``. ``lines_a`` and
    ``lines_b`` are fitted per set through one vanishing point each (the lines are parallel on
    the ground).
    """

    lines_a: np.ndarray          # (4, 3) homogeneous, normalized coordinates
    lines_b: np.ndarray          # (4, 3)
    grid: np.ndarray             # (4, 4, 2) normalized
    weights: np.ndarray          # (4, 4) relative confidence of each grid point
    polarity: str                # 'light' or 'dark': the H is brighter / darker
    contrast: float              # median edge step, grey levels
    edge_support: float          # fraction of edge samples that found an edge
    cross_ratios: tuple[float, float]   # measured (A, B)
    outline_px: np.ndarray       # (12, 2) the coarse outline it came from, raw pixels
    #: The same lines fitted one by one, without the common vanishing point (what the paper's
    #: method, which averages pairwise intersections, is fed).
    free_lines_a: np.ndarray | None = None
    free_lines_b: np.ndarray | None = None


# Step 1: candidate outlines ---------------------------------------------------------------------

def _outlines(gray: np.ndarray, cfg: DetectorConfig) -> list[tuple[np.ndarray, int]]:
    """Traced region outlines (raw-image pixel coordinates), each with its sign (+1: a region
    brighter than its surroundings, -1: darker)."""
    scale = 1.0
    search = gray
    while max(search.shape) > 1000:
        search = cv2.pyrDown(search)
        scale *= 2.0
    sh, sw = search.shape
    k = int(cfg.window_fraction * min(sh, sw)) | 1
    k = max(k, 15)
    # A light smoothing keeps sensor noise from breaking the threshold into speckle (which
    # also costs the contour tracer dearly); edges are measured on the unsmoothed image later.
    smooth = cv2.GaussianBlur(search, (5, 5), 1.0)
    mean = cv2.blur(smooth, (k, k), borderType=cv2.BORDER_REFLECT)
    diff = smooth - mean
    # Raise the offset on busy ground: the H stands far above its local mean, texture does not.
    # Clutter is measured at small scale, where large uniform areas (a pad) do not count.
    fine = smooth[::2, ::2] - cv2.blur(smooth[::2, ::2], (9, 9))
    sigma = 1.4826 * float(np.median(np.abs(fine[::3, ::3])))
    offset = max(cfg.threshold_offset, 1.5 * sigma)
    binaries = []
    if cfg.polarity in ('auto', 'light'):
        binaries.append(((diff > offset).astype(np.uint8), 1))
    if cfg.polarity in ('auto', 'dark'):
        binaries.append(((diff < -offset).astype(np.uint8), -1))
    min_span = cfg.min_size_px / scale
    peak = max(2.5 * offset, cfg.min_contrast)
    # Edge strength, grey levels per pixel; an H's outline is a step of at least min_contrast
    # spread by blur over a few pixels.
    grad = cv2.magnitude(cv2.Sobel(smooth, cv2.CV_32F, 1, 0, ksize=3),
                         cv2.Sobel(smooth, cv2.CV_32F, 0, 1, ksize=3)) / 8.0
    min_grad = max(0.12 * cfg.min_contrast,
                   3.0 * float(np.median(grad[::4, ::4])))
    out = []
    for b, sign in binaries:
        # The H is a region of one of the two masks (bright H: the bright mask), possibly
        # inside a hole of another (a ring around it): outer boundaries at every depth.
        contours, hierarchy = cv2.findContours(b, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_SIMPLE)
        if hierarchy is None:
            continue
        outer = hierarchy[0][:, 3] < 0
        for c, is_outer in zip(contours, outer):
            if not is_outer or len(c) < 10:
                continue
            x, y, bw, bh = cv2.boundingRect(c)
            if max(bw, bh) < min_span or bw >= sw - 1 or bh >= sh - 1:
                continue
            # A marking stands well clear of the threshold, and its outline is a sharp step
            # all round; texture that merely crosses the threshold has neither.
            if np.abs(diff[y:y + bh, x:x + bw]).max() < peak:
                continue
            pts_i = c.reshape(-1, 2)
            if float(grad[pts_i[:, 1], pts_i[:, 0]].mean()) < min_grad:
                continue
            pts = pts_i.astype(np.float64)
            # Pyramid pixel i covers full-resolution pixels 2i .. 2i+1 (centre 2i + 0.5).
            out.append((pts * scale + (scale - 1) / 2.0, sign))
    return out


# Step 2: shape -----------------------------------------------------------------------------------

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


_RETRACE_BELOW_PX = 90


def _retrace(gray: np.ndarray, contour: np.ndarray, sign: int) -> np.ndarray | None:
    """The same region traced again on a 4× upsampled crop, thresholded between the region and
    its surroundings: a smooth, sub-pixel outline for small markers whose strokes are only a
    few pixels wide."""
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


def _h_outlines(contour: np.ndarray, camera: Camera, model: np.ndarray,
                gray: np.ndarray | None = None, sign: int = 1) -> Iterator[np.ndarray]:
    """12-vertex H outlines (ideal pixels, :data:`OUTLINE_GRID_INDEX` order) of a region, if it
    is H-shaped: one per tracing (the small-marker retrace first), best guess first.

    One of the two symmetric starts is returned; the caller resolves the 180° ambiguity.

    Args:
        contour: (N, 2) closed outline in raw-image pixels.
        camera: to undistort the outline, so that the H's edges are straight.
        model: (12, 2) the marker's outline in its plane (:meth:`HMarker.polygon`).
        gray: the image, for retracing small markers; sign: +1 for a region brighter than its
            surroundings, -1 for a darker one.
    """
    ci = np.round(contour).astype(np.int32).reshape(-1, 1, 2)
    area = abs(cv2.contourArea(ci))
    if area < 20:
        return
    try:
        hull_idx = cv2.convexHull(ci, returnPoints=False)
        hull = ci[hull_idx.ravel()]
        solidity = area / max(cv2.contourArea(hull), 1e-9)
        if not 0.12 <= solidity <= 0.85:
            return
        # An H has exactly two deep bays in its convex hull (the gaps between the legs).
        defects = cv2.convexityDefects(ci, hull_idx)
    except cv2.error:  # self-intersecting traces of thin regions
        return
    if defects is None or len(defects) < 2:
        return
    d = defects.reshape(-1, 4)
    order = np.argsort(d[:, 3])[::-1]
    depth = d[order, 3] / 256.0
    x, y, bw, bh = cv2.boundingRect(ci)
    span = max(bw, bh)
    if (depth[1] < 0.12 * span or depth[1] < 0.35 * depth[0]
            or (len(depth) > 2 and depth[2] > 0.5 * depth[1])):
        return
    # The two bays face each other across the cross arm: their deepest points are close
    # together compared with the H's size.
    far = contour[d[order[:2], 2]]
    if np.linalg.norm(far[0] - far[1]) > 0.6 * span:
        return
    # The hull is a quadrilateral (the four outer corners), seen in perspective.
    hull_poly = cv2.approxPolyDP(hull, 0.04 * cv2.arcLength(ci, True), True)
    if not 4 <= len(hull_poly) <= 6:
        return
    c32 = contour.astype(np.float32).reshape(-1, 1, 2)
    def traces() -> Iterator[np.ndarray]:
        yield c32
        # Small markers: a finer tracing, made only if the coarse one did not serve.
        if gray is not None and span < _RETRACE_BELOW_PX:
            finer = _retrace(gray, contour, sign)
            if finer is not None:
                yield finer.astype(np.float32).reshape(-1, 1, 2)

    # Simplify in raw pixels (cheap), then undistort only the vertices: the sub-pixel stage
    # re-measures every edge, so the vertices need only be close. Noise and blur make the right
    # tolerance uncertain, so several are tried; each labelled 12-gon is scored by how well one
    # homography maps the marker's outline onto it, and is replaced by that projected outline.
    base_eps = max(1.0, 0.01 * span)
    for trace in traces():
        best, best_err = None, max(1.5, 0.04 * span)
        seen = set()
        for factor in (1.0, 2.0, 0.6, 3.0, 1.5, 0.4):
            poly = cv2.approxPolyDP(trace, base_eps * factor, True)
            if not 12 <= len(poly) <= 24 or len(poly) in seen:
                continue
            seen.add(len(poly))
            ordered = _label_outline(
                _reduce_to(camera.pixels_to_ideal(poly.reshape(-1, 2)), 12))
            if ordered is None:
                continue
            fitted, err = _fit_outline(model, ordered)
            if fitted is not None and err < best_err:
                best, best_err = fitted, err
        if best is not None:
            yield best


def _fit_outline(model: np.ndarray, poly: np.ndarray) -> tuple[np.ndarray | None, float]:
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


def _label_outline(poly: np.ndarray) -> np.ndarray | None:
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


# Step 3: sub-pixel edges -------------------------------------------------------------------------

#: Outline sides (OUTLINE order) that are leg ends, and for each other side the leg ends whose
#: length is the stroke it borders; the cross arm's two sides border the cross-arm thickness.
_LEG_ENDS = (0, 4, 6, 10)
_SIDE_STROKE = {1: (0, 10), 9: (0, 10), 11: (0, 10), 3: (4, 6), 5: (4, 6), 7: (4, 6)}


def _profile_reach(outline: np.ndarray, length: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """How far (ideal px) each side's profiles may reach into the H and out of it without
    meeting another edge: under half a stroke across a leg or the cross arm, further along a
    leg from its end. A profile that meets another edge is dropped, not bent."""
    stroke = {k: length[k] for k in _LEG_ENDS}
    mid = outline + 0.5 * (np.roll(outline, -1, axis=0) - outline)
    crossbar = float(np.linalg.norm(mid[2] - mid[8]))
    reach_in, reach_out = np.empty(12), np.empty(12)
    for k in range(12):
        if k in _LEG_ENDS:
            # Along the leg inside; outside, other markings (the circle) may be close.
            reach_in[k], reach_out[k] = 0.8 * stroke[k], 0.4 * stroke[k]
        elif k in (2, 8):
            reach_in[k] = reach_out[k] = 0.4 * crossbar
        else:
            reach_in[k] = reach_out[k] = 0.4 * min(stroke[j] for j in _SIDE_STROKE[k])
    return np.clip(reach_in, 1.0, 10.0), np.clip(reach_out, 1.0, 10.0)


def _edge_points(gray: np.ndarray, camera: Camera, outline: np.ndarray,
                 ) -> tuple[list[np.ndarray], list[np.ndarray], float, float]:
    """Sub-pixel edge points (ideal pixels) along each of the 12 sides.

    Returns:
        (points per side, contrast per side's samples, overall support fraction, polarity sign
        (+1 when the inside is brighter)).
    """
    nxt = np.roll(outline, -1, axis=0)
    seg = nxt - outline
    length = np.linalg.norm(seg, axis=1)
    reach_in, reach_out = _profile_reach(outline, length)
    n_prof = 33
    unit = np.linspace(-1.0, 1.0, n_prof)
    tangents = seg / np.maximum(length[:, None], 1e-9)
    # Profile directions. For a loop with negative signed area (y down), (-ty, tx) points out
    # of the H.
    normals = np.stack([-tangents[:, 1], tangents[:, 0]], axis=1)
    # Leg ends are read along the leg, not across the end: in perspective the two are not
    # perpendicular, and a profile across the end would leave the leg through its side. The
    # crossing is still a point of the edge whatever the profile's direction.
    for k in _LEG_ENDS:
        along = tangents[k - 1] - tangents[(k + 1) % 12]
        n = np.linalg.norm(along)
        if n > 1e-9 and along @ normals[k] > 0.3 * n:
            normals[k] = along / n
    all_pts, all_idx = [], []
    for k in range(12):
        n_s = int(np.clip(length[k] / 1.5, 3, 60))
        s = np.linspace(0.15, 0.85, n_s)
        base = outline[k] + s[:, None] * seg[k]
        offsets = np.where(unit < 0, unit * reach_in[k], unit * reach_out[k])
        prof = base[:, None, :] + offsets[None, :, None] * normals[k]
        all_pts.append(prof.reshape(-1, 2))
        all_idx.append(np.full(n_s, k))
    pts_ideal = np.vstack(all_pts)
    side = np.concatenate(all_idx)
    raw = camera.ideal_to_pixels(pts_ideal).astype(np.float32)
    vals = cv2.remap(gray, raw[:, 0].reshape(-1, n_prof), raw[:, 1].reshape(-1, n_prof),
                     cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=np.nan)
    # Plateau levels as medians of each half's outer part: robust to another marking (the
    # circle) entering the far end of a profile.
    q = n_prof // 3
    inside = np.median(vals[:, :q], axis=1)     # negative offsets: interior side
    outside = np.median(vals[:, -q:], axis=1)
    step = outside - inside
    sign = -np.sign(np.nanmedian(step))   # +1: the H is brighter than its surroundings
    if sign == 0 or not np.isfinite(sign):
        return [], [], 0.0, 0.0
    level = 0.5 * (inside + outside)
    # Work on profiles that rise from inside to outside: flip the bright-H case.
    v = (vals - level[:, None]) * (-sign)
    ok = np.isfinite(v).all(axis=1) & (np.abs(step) > 0) & (np.sign(step) == -sign)
    # The first crossing of zero from the inside (v < 0 -> v >= 0).
    neg = v < 0
    cross_idx = np.argmax(~neg, axis=1)
    ok &= cross_idx > 0
    ok &= neg[:, :1].ravel()
    # Reject profiles that cross back (another edge within the window).
    after = np.where(np.arange(n_prof)[None, :] >= cross_idx[:, None], neg, False)
    ok &= ~after.any(axis=1)
    ci = np.clip(cross_idx, 1, n_prof - 1)
    r = np.arange(len(v))
    v0, v1 = v[r, ci - 1], v[r, ci]
    with np.errstate(divide='ignore', invalid='ignore'):
        frac = np.where(np.abs(v1 - v0) > 1e-9, -v0 / (v1 - v0), 0.5)
    offs = np.where(unit[None, :] < 0, unit[None, :] * reach_in[side][:, None],
                    unit[None, :] * reach_out[side][:, None])
    off = offs[r, ci - 1] + frac * (offs[r, ci] - offs[r, ci - 1])
    step = np.abs(step)
    base = pts_ideal.reshape(-1, n_prof, 2)[:, n_prof // 2]
    normals_s = normals[side]
    edge = base + off[:, None] * normals_s
    per_side, per_contrast = [], []
    for k in range(12):
        sel = ok & (side == k)
        per_side.append(edge[sel])
        per_contrast.append(step[sel])
    support = float(ok.mean()) if len(ok) else 0.0
    return per_side, per_contrast, support, float(sign)


def _fit_line(points: np.ndarray) -> tuple[np.ndarray, float, np.ndarray] | None:
    """TLS line (a, b, c) through points with a 3-MAD outlier pass; also the RMS distance and
    the points kept."""
    if len(points) < 3:
        return None
    for _ in range(2):
        c = points.mean(axis=0)
        _, _, vt = np.linalg.svd(points - c, full_matrices=False)
        n = vt[-1]
        d = (points - c) @ n
        mad = np.median(np.abs(d)) * 1.4826 + 0.05
        keep = np.abs(d) <= 3 * mad
        if keep.all() or keep.sum() < 3:
            break
        points = points[keep]
    line = np.array([n[0], n[1], -n @ c])
    return line, float(np.sqrt(np.mean(d ** 2))), points


def _fit_concurrent_lines(point_sets: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray] | None:
    """Lines through edge points, constrained to meet in one (vanishing) point.

    The lines of set A (or B) are parallel on the ground, so their images are concurrent
    (or parallel: a vanishing point at infinity, which the homogeneous form handles). Fitting
    them together lets the long, well-measured lines fix the direction of short ones (the leg
    ends). The vanishing point is the weighted least-squares point of the free fits, each
    weighted by the inverse variance of its distance to that point; every line is then the
    total-least-squares line through it.

    Args:
        point_sets: four (N_k, 2) arrays of edge points, ideal pixels.

    Returns:
        ((4, 3) concurrent lines with a² + b² = 1, (4,) their RMS point-line distances (px),
        (4, 3) the unconstrained per-line fits), or None if a line has too few points.
    """
    free, kept = [], []
    for pts in point_sets:
        fit = _fit_line(pts)
        if fit is None:
            return None
        free.append(fit[0])
        kept.append(fit[2])
    # Hartley normalisation keeps the small eigenproblems well conditioned.
    allp = np.vstack(kept)
    c = allp.mean(axis=0)
    scale = np.sqrt(2.0) / max(float(np.sqrt(np.mean(np.sum((allp - c) ** 2, axis=1)))), 1e-9)
    T = np.array([[scale, 0.0, -scale * c[0]], [0.0, scale, -scale * c[1]], [0.0, 0.0, 1.0]])
    Tinv_t = np.linalg.inv(T).T
    P = [np.column_stack([(p - c) * scale, np.ones(len(p))]) for p in kept]
    L = np.array([Tinv_t @ l for l in free])
    L /= np.linalg.norm(L[:, :2], axis=1, keepdims=True)
    cent = np.array([p[:, :2].mean(axis=0) for p in P])
    n_pts = np.array([len(p) for p in P], dtype=float)
    extent = np.array([max(float(np.ptp((p[:, :2] - m) @ np.array([-l[1], l[0]]))), 1e-6)
                       for p, m, l in zip(P, cent, L)])
    w = np.ones(4)
    v = np.zeros(3)
    for _ in range(2):
        _, _, vt = np.linalg.svd(L * np.sqrt(w)[:, None])
        v = vt[-1]
        # var(l·v) = σ²/n (offset) + σ² 12/(n L²) |lever|² (direction), σ common to all lines
        lever = v[None, :2] - cent * v[2]
        along = np.abs(lever[:, 0] * -L[:, 1] + lever[:, 1] * L[:, 0])
        var = v[2] ** 2 / n_pts + 12.0 * along ** 2 / (n_pts * extent ** 2)
        w = 1.0 / np.maximum(var, 1e-18)
    # Lines through v: l = B x with B spanning v's orthogonal complement.
    _, _, vt = np.linalg.svd(v.reshape(1, 3))
    B = vt[1:].T                                          # (3, 2)
    Nrm = B[:2].T @ B[:2]                                  # x^T Nrm x = a² + b²
    lines, rms = [], []
    for p in P:
        q = p @ B                                          # (N, 2)
        M = q.T @ q
        # min xᵀMx subject to xᵀNx = 1: the generalised eigenvector of the smallest value.
        evals, evecs = np.linalg.eig(np.linalg.solve(Nrm, M))
        x = np.real(evecs[:, int(np.argmin(np.real(evals)))])
        ln = B @ x
        ln /= np.linalg.norm(ln[:2])
        lo = T.T @ ln                                      # back to ideal pixels
        lo /= np.linalg.norm(lo[:2])
        lines.append(lo)
        d = p @ ln / scale
        rms.append(float(np.sqrt(np.mean(d ** 2))))
    return np.array(lines), np.array(rms), np.array(free)


def _ideal_line_to_normalized(line: np.ndarray, K: np.ndarray) -> np.ndarray:
    # x_ideal = K x_norm  =>  l_norm = Kᵀ l_ideal
    ln = K.T @ line
    return ln / np.linalg.norm(ln[:2])


# Candidates ---------------------------------------------------------------------------------------

def find_candidates(gray: np.ndarray, camera: Camera, marker: HMarker,
                    config: DetectorConfig = DetectorConfig(),
                    rejections: list[str] | None = None,
                    accept: Callable[[Candidate], Any] | None = None) -> list[Any]:
    """All H candidates in a greyscale image that pass the shape, edge and cross-ratio checks.

    Args:
        gray: (H, W) float32 grey levels (see :func:`helipad_pose.image.to_gray`).
        camera: the calibration of this image (raw, distorted images are fine).
        marker: the configured marking; its cross ratios must match.
        config: detector settings.
        rejections: if given, receives the reason each H-shaped outline was rejected.
        accept: a further check of each candidate, returning a rejection reason (str) or what
            to keep for it. When one tracing of a region fails it, the next is tried.

    Returns:
        What ``accept`` kept (by default the candidates), largest region first; a region is
        reported once.
    """
    found: list[Any] = []
    expected_a, expected_b = marker.cross_ratio_a, marker.cross_ratio_b
    model = marker.polygon()
    outlines = _outlines(gray, config)
    outlines.sort(key=lambda o: -len(o[0]))
    tried = 0
    centres: list[np.ndarray] = []
    for pts, sign in outlines:
        for poly in _h_outlines(pts, camera, model, gray, sign):
            centre = poly.mean(axis=0)
            span = float(np.max(np.ptp(poly, axis=0)))
            if any(np.linalg.norm(centre - c) < 0.1 * span for c in centres):
                break
            tried += 1
            if tried > config.max_candidates:
                return found
            result = _refine_candidate(gray, camera, poly, config, expected_a, expected_b)
            if not isinstance(result, str) and accept is not None:
                result = accept(result)
            if isinstance(result, str):
                if rejections is not None:
                    rejections.append(result)
                continue
            centres.append(centre)
            found.append(result)
            break
    return found


def _fit_marker_lines(gray, camera, poly, cfg):
    """One pass of edge sampling and line fitting around a 12-vertex outline (ideal pixels)."""
    per_side, per_contrast, support, sign = _edge_points(gray, camera, poly)
    if not per_side or support < cfg.min_edge_support:
        return f'edge support {support:.2f} below {cfg.min_edge_support:.2f}'
    groups: dict[tuple[str, int], list[np.ndarray]] = {}
    for k, key in enumerate(OUTLINE_SIDE_LINE):
        groups.setdefault(key, []).append(per_side[k])
    fit_rms = {}
    sets, free = {}, {}
    for name in 'AB':
        fit = _fit_concurrent_lines([np.vstack(groups[(name, i)]) for i in range(4)])
        if fit is None:
            return f'too few edge points on a line of set {name}'
        sets[name] = np.array([_ideal_line_to_normalized(l, camera.K) for l in fit[0]])
        free[name] = np.array([_ideal_line_to_normalized(l, camera.K) for l in fit[2]])
        for i in range(4):
            fit_rms[(name, i)] = float(fit[1][i])
    lines_a, lines_b = sets['A'], sets['B']
    free_lines = (free['A'], free['B'])
    try:
        grid = grid_from_lines(lines_a, lines_b)
    except ArithmeticError:
        return 'fitted lines do not intersect'
    contrast = float(np.median(np.concatenate(per_contrast)))
    return lines_a, lines_b, grid, fit_rms, support, sign, contrast, free_lines


def _refine_candidate(gray, camera, poly, cfg, expected_a, expected_b) -> Candidate | str:
    """The refined candidate, or the reason it was rejected."""
    outline_px = camera.ideal_to_pixels(poly)
    fit = None
    # The traced outline's vertices can be a few pixels off (rounded, blurred corners); the
    # corners of the fitted lines are much better, so sample again around those.
    for _ in range(3):
        new = _fit_marker_lines(gray, camera, poly, cfg)
        if isinstance(new, str):
            if fit is None:
                return new
            break
        fit = new
        corners = camera.normalized_to_ideal(grid_to_corners(fit[2]))
        moved = float(np.abs(corners - poly).max())
        poly = corners
        if moved < 0.05:
            break
    lines_a, lines_b, grid, fit_rms, support, sign, contrast, free_lines = fit
    polarity = 'light' if sign > 0 else 'dark'
    if cfg.polarity != 'auto' and polarity != cfg.polarity:
        return f'{polarity} H, but polarity is {cfg.polarity}'
    if contrast < cfg.min_contrast:
        return f'contrast {contrast:.1f} below {cfg.min_contrast:.1f}'
    # Cross ratios along each line, averaged with weights from how well the line fits its edge
    # points (motion blur smears leg ends; a smeared line must not decide).
    ra = np.array([fit_rms[('A', i)] for i in range(4)])
    rb = np.array([fit_rms[('B', j)] for j in range(4)])
    wa, wb = 1.0 / (0.05 ** 2 + ra ** 2), 1.0 / (0.05 ** 2 + rb ** 2)
    cr_a = float(np.average([cross_ratio(grid[i, :]) for i in range(4)], weights=wa))
    cr_b = float(np.average([cross_ratio(grid[:, j]) for j in range(4)], weights=wb))
    # Small markers measure small cross ratios poorly: allow for the measurement's noise and a
    # small systematic edge bias where that exceeds the relative tolerance.
    grid_px = camera.normalized_to_ideal(grid.reshape(16, 2)).reshape(4, 4, 2)
    # A grid point is the crossing of two lines fitted to many edge points: its noise is well
    # below the edge points' scatter about the line.
    noise = max(0.1, 0.5 * float(np.median(list(fit_rms.values()))))
    allow_a = _log_cross_ratio_allowance([grid_px[i, :] for i in range(4)], noise,
                                         cfg.edge_bias_px, 'A')
    allow_b = _log_cross_ratio_allowance([grid_px[:, j] for j in range(4)], noise,
                                         cfg.edge_bias_px, 'B')
    lim = np.log1p(cfg.cross_ratio_tolerance)
    if (abs(np.log(max(cr_a, 1e-12) / expected_a)) > max(lim, allow_a)
            or abs(np.log(max(cr_b, 1e-12) / expected_b)) > max(lim, allow_b)):
        return (f'cross ratios ({cr_a:.3f}, {cr_b:.3f}) do not match the marker '
                f'({expected_a:.3f}, {expected_b:.3f})')
    # Per-point weight from how well its two lines fit their edge points (pixels). The four
    # grid points that are not corners (outer leg edges at the cross-arm heights) add no
    # measurement of their own: they re-use the cross-arm lines, which would then count double
    # (measured: 40 % more range error with them than with the 12 corners alone).
    weights = 1.0 / (0.05 ** 2 + ra[:, None] ** 2 + rb[None, :] ** 2)
    weights[1:3, 0] = weights[1:3, 3] = 0.0
    weights /= weights[weights > 0].mean()
    return Candidate(lines_a, lines_b, grid, weights, polarity, contrast, support, (cr_a, cr_b),
                     outline_px, *free_lines)


#: How the four points along an A (resp. B) line move when every edge of the H moves outward by
#: one unit (blur, ink spread): (outer, inner, inner, outer) along A; (leg end, cross arm,
#: cross arm, leg end) along B, in the grid's order.
_GROWTH = {'A': np.array([-1.0, 1.0, -1.0, 1.0]), 'B': np.array([-1.0, -1.0, 1.0, 1.0])}


def _log_cross_ratio_allowance(rows: list[np.ndarray], noise_px: float, bias_px: float,
                               line_set: str) -> float:
    """How far the mean log cross ratio of point rows may stray from the truth: three standard
    deviations of random point noise, plus the effect of a systematic growth or shrinkage of
    the H by ``bias_px`` (which changes the stroke widths, so it matters along A lines and
    hardly along B lines).

    Edge errors of one H are alike along all its parallel lines, so the rows are taken as fully
    correlated: no averaging gain.
    """
    out = []
    for p in rows:
        d = np.linalg.norm(p - p[0], axis=1)  # positions along the line
        a, b, c, e = d
        grad = np.array([-1 / (b - a) + 1 / (c - a), 1 / (b - a) + 1 / (e - b),
                         -1 / (e - c) - 1 / (c - a), 1 / (e - c) - 1 / (e - b)])
        out.append(3.0 * noise_px * float(np.linalg.norm(grad))
                   + bias_px * abs(float(grad @ _GROWTH[line_set])))
    return float(np.mean(out))


def grid_to_corners(grid: np.ndarray) -> np.ndarray:
    """(12, 2) outline corners from a (4, 4, 2) grid, in :data:`OUTLINE_GRID_INDEX` order."""
    return np.array([grid[i, j] for i, j in OUTLINE_GRID_INDEX])
