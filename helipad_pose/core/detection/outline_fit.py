# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""The H's outline fitted to edge segments: which lie along which side, and the homography.

Each segment along one of the 12 outline sides, with the marking on the H's side of it, gives
two points on that side's marker line: L · (G p) = 0, linear in G, the inverse homography
(image -> marker plane). The fit is made a few times with the assignment tightened, so that a
seed several pixels off (a leg alone seen, the rest extrapolated) is drawn onto the segments
near it first, and a leg, a glint or a shadow hiding some edges does not matter as long as
most are seen. Ideal pixels (undistorted, through K) and marker-plane metres.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from .config import DetectorConfig
from .results import Hypothesis
from .segments import Segments
from .shape import signed_area
from ..marker import HMarker, OUTLINE_SIDE_LINE


def side_lines_on_plane(marker: HMarker) -> np.ndarray:
    """(12, 3) the marker line (homogeneous, metres) of each outline side."""
    out = np.empty((12, 3))
    for k, (s, i) in enumerate(OUTLINE_SIDE_LINE):
        out[k] = (0.0, 1.0, -marker.line_y[i]) if s == 'A' else (1.0, 0.0, -marker.line_x[i])
    return out


def _normaliser(points: np.ndarray) -> np.ndarray:
    """Hartley normalisation (3, 3) of (N, 2) points: centroid to 0, RMS radius √2."""
    c = points.mean(axis=0)
    r = np.sqrt(((points - c) ** 2).sum(axis=1).mean())
    s = np.sqrt(2.0) / max(r, 1e-12)
    return np.array([[s, 0.0, -s * c[0]], [0.0, s, -s * c[1]], [0.0, 0.0, 1.0]])


def fit_inverse_homography(points: np.ndarray, lines: np.ndarray, weights: np.ndarray,
                           marker_size: float) -> np.ndarray | None:
    """Return G (3, 3), image (ideal px) -> marker plane, with every point on its model line.

    Each (point p, model line L) gives L · (G p) = 0, linear in G: a homogeneous least-squares
    problem (Hartley-normalised). None when the points do not fix G (rank under 8).
    """
    T = _normaliser(points)
    ph = np.concatenate([points, np.ones((len(points), 1))], axis=1) @ T.T
    S = np.diag([1.0 / marker_size, 1.0 / marker_size, 1.0])     # metres -> model units
    Ln = lines @ np.linalg.inv(S)                                   # lines in scaled model
    A = (Ln[:, :, None] * ph[:, None, :]).reshape(len(points), 9) * weights[:, None]
    if len(A) < 8:
        return None
    # The null vector of A from the 9x9 normal matrix (cheaper than A's SVD for many points).
    evals, evecs = np.linalg.eigh(A.T @ A)
    if evals[1] < 1e-12 * evals[-1]:
        return None
    vt = evecs.T
    Gn = vt[0].reshape(3, 3)
    G = np.linalg.inv(S) @ Gn @ T
    return G / np.linalg.norm(G)


def project_plane(H: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Map (N, 2) plane points through H; points at or beyond the horizon come out NaN."""
    q = pts @ H[:, :2].T + H[:, 2]
    w = q[:, 2:3]
    return q[:, :2] / np.where(w > 1e-12 * np.abs(q[:, :2]).max(initial=1.0), w, np.nan)


def front_facing(H: np.ndarray, marker: HMarker) -> bool:
    """Tell whether H images the whole outline in front of the camera, seen from its front."""
    outline = project_plane(H, marker.polygon())
    return bool(np.all(np.isfinite(outline)) and signed_area(outline) < 0)


def inverse_homography(G: np.ndarray | None) -> np.ndarray | None:
    """Return G⁻¹ scaled to H[2, 2] = 1, or None."""
    if G is None:
        return None
    try:
        H = np.linalg.inv(G)
    except np.linalg.LinAlgError:
        return None
    return H / H[2, 2] if abs(H[2, 2]) > 1e-15 else None


def _outline_sides(H: np.ndarray, marker: HMarker):
    """Projected corners (12, 2), side directions, lengths and inward normals (image)."""
    poly, mid_m, probe_m = _outline_probes(marker)
    pts = project_plane(H, np.concatenate([poly, mid_m, probe_m]))
    corners = pts[:12]
    d = corners[_NEXT] - corners
    length = np.sqrt(d[:, 0] ** 2 + d[:, 1] ** 2)
    u = d / np.maximum(length[:, None], 1e-12)
    # Inward in the image: the side a point moved inward in the plane lies on.
    probe = pts[24:] - pts[12:24]
    n = np.empty_like(u)
    n[:, 0], n[:, 1] = -u[:, 1], u[:, 0]
    n *= np.sign(n[:, 0] * probe[:, 0] + n[:, 1] * probe[:, 1])[:, None]
    return corners, u, length, n


_NEXT = (np.arange(12) + 1) % 12


@lru_cache(maxsize=8)
def _outline_probes(marker: HMarker) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Return the outline (12, 2), its sides' middles and those moved inward, plane metres."""
    poly = marker.polygon()
    dm = poly[_NEXT] - poly
    inward = np.stack([-dm[:, 1], dm[:, 0]], axis=1)
    inward /= np.linalg.norm(inward, axis=1, keepdims=True)
    mid = 0.5 * (poly + poly[_NEXT])
    return poly, mid, mid + 1e-3 * marker.size * inward


def assign_segments(seg: Segments, H: np.ndarray, marker: HMarker, tol_px: float,
                    cos_angle: float = np.cos(np.radians(25.0)),
                    ) -> tuple[np.ndarray, np.ndarray, float, np.ndarray]:
    """Assign segments to the outline sides a homography places, and measure the coverage.

    A segment belongs to a side when its marking side faces the H's inside, both its ends lie
    within ``tol_px`` of the side's line and it overlaps the side over half its own length
    (or half the side's). A side's coverage is the length its segments overlap it (capped at
    its length: pieces of one edge seldom overlap each other).

    Returns:
        (segment indices, their side 0-11, the fraction of the outline's image length covered,
        (12,) coverage per side).
    """
    corners, u, length, n = _outline_sides(H, marker)
    if not np.all(np.isfinite(corners)) or len(seg) == 0:
        return np.zeros(0, int), np.zeros(0, int), 0.0, np.zeros(12)
    # Per segment and side: normal agreement, end distances, overlap along the side.
    ok = seg.normal @ n.T > cos_angle                                  # (N, 12)
    c_dot = np.einsum('ij,ij->i', corners, n)
    d0 = seg.p0 @ n.T - c_dot
    d1 = seg.p1 @ n.T - c_dot
    ok &= (np.abs(d0) < tol_px) & (np.abs(d1) < tol_px)
    c_u = np.einsum('ij,ij->i', corners, u)
    t0 = seg.p0 @ u.T - c_u
    t1 = seg.p1 @ u.T - c_u
    ov = np.minimum(np.maximum(t0, t1), length) - np.maximum(np.minimum(t0, t1), 0.0)
    ok &= ov >= 0.5 * np.minimum(seg.length[:, None], length[None, :])
    cost = np.where(ok, np.abs(d0) + np.abs(d1), np.inf)
    best = np.argmin(cost, axis=1)
    rows = np.arange(len(seg))
    has = np.isfinite(cost[rows, best])
    idx = np.flatnonzero(has)
    side = best[has]
    cover = np.minimum(np.bincount(side, ov[idx, side], 12), length)
    total = float(length.sum())
    frac = cover / np.maximum(length, 1e-12)
    return idx, side, (float(cover.sum()) / total if total > 0 else 0.0), frac


#: Assignment tolerance of each fit pass, in stroke widths: a seed several pixels off (a leg
#: alone seen, the rest extrapolated) is drawn in by the sides near it first.
_FIT_TOLERANCES = (1.5, 1.0, 0.6, 0.4, 0.3)


def near_segments(seg: Segments, mid: np.ndarray, H: np.ndarray, marker: HMarker) -> Segments:
    """Return the segments whose midpoints ``mid`` lie near the outline H projects."""
    outline = project_plane(H, marker.polygon())
    lo, hi = outline.min(axis=0), outline.max(axis=0)
    margin = 0.25 * float(np.max(hi - lo)) + 2.0
    return seg.take(np.flatnonzero(((mid >= lo - margin) & (mid <= hi + margin)).all(axis=1)))


def fit_outline_to_segments(seg: Segments, H: np.ndarray, marker: HMarker,
                            cfg: DetectorConfig, stroke_px: float) -> Hypothesis | None:
    """Refit a hypothesis homography to the segments along the outline; None if unsupported."""
    lines12 = side_lines_on_plane(marker)
    # Only segments near the outline can be assigned to it.
    seg = near_segments(seg, seg.midpoint, H, marker)
    coverage, frac = 0.0, np.zeros(12)
    for p in range(cfg.outline_fit_passes):
        tol = max(1.5, _FIT_TOLERANCES[min(p, len(_FIT_TOLERANCES) - 1)] * stroke_px)
        idx, side, coverage, frac = assign_segments(seg, H, marker, tol)
        if len(idx) < 4:
            return None
        pts = np.concatenate([seg.p0[idx], seg.p1[idx], seg.midpoint[idx]])
        lns = np.tile(lines12[side], (3, 1))
        w = np.sqrt(np.tile(seg.length[idx], 3))
        G = fit_inverse_homography(pts, lns, w, marker.size)
        if G is None:
            return None
        try:
            H_new = np.linalg.inv(G)
        except np.linalg.LinAlgError:
            return None
        H = H_new / H_new[2, 2] if abs(H_new[2, 2]) > 1e-15 else H_new
    idx, side, coverage, frac = assign_segments(seg, H, marker, max(1.5, 0.3 * stroke_px))
    # Both families must be seen: sides on A lines and on B lines.
    on_a = np.array([s == 'A' for s, _ in OUTLINE_SIDE_LINE])
    if coverage < cfg.min_outline_coverage or frac[on_a].max() < 0.5 or frac[~on_a].max() < 0.5:
        return None
    outline = project_plane(H, marker.polygon())
    if not np.all(np.isfinite(outline)) or signed_area(outline) >= 0:
        return None
    return Hypothesis(outline, H, coverage, seg.sign)
