# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""Edge segments: the straight pieces of every traced region boundary, with their polarity.

The regions stage keeps a traced outline only when the whole H is one clean region. Real light
breaks that silhouette (a clipped pad merging with the white H, a leg or a shadow cutting it)
but leaves most of its edges: every boundary of the local-mean masks is split into straight
pieces here, each knowing on which side the marking (the mask) lies, for the hypotheses stage
(:mod:`.hypotheses`) to group into the H's lines.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from ..camera import Camera


@dataclass(frozen=True)
class Segments:
    """Straight pieces of region boundaries, ideal pixels.

    Attributes:
        p0, p1: (N, 2) end points.
        normal: (N, 2) unit normals pointing into the marking's side (the mask traced).
        length: (N,) lengths, ideal pixels.
        sign: +1 for boundaries of bright regions (a light marking), -1 for dark ones.
    """

    p0: np.ndarray
    p1: np.ndarray
    normal: np.ndarray
    length: np.ndarray
    sign: int

    @property
    def direction(self) -> np.ndarray:
        """(N, 2) unit directions p0 -> p1."""
        return (self.p1 - self.p0) / np.maximum(self.length[:, None], 1e-12)

    @property
    def midpoint(self) -> np.ndarray:
        """(N, 2) midpoints."""
        return 0.5 * (self.p0 + self.p1)

    def __len__(self) -> int:
        return len(self.length)

    def take(self, index: np.ndarray) -> 'Segments':
        """Return the segments at ``index`` (an index array or a mask)."""
        return Segments(self.p0[index], self.p1[index], self.normal[index],
                        self.length[index], self.sign)


def boundary_segments(binary: np.ndarray, sign: int, scale: float, origin: np.ndarray,
                      camera: Camera, min_points: int = 24, tolerance_px: float = 1.0,
                      min_length_px: float = 3.0) -> Segments:
    """Return the straight pieces of a mask's region boundaries (outer borders and holes).

    Args:
        binary: (h, w) uint8 mask of the marking's polarity, traced image.
        sign: +1 when the mask holds bright regions, -1 dark ones.
        scale: full-image pixels per traced pixel.
        origin: (2,) the traced window's corner, full-image pixels.
        camera: undistorts the end points (the H's edges are straight in ideal pixels).
        min_points: boundaries with fewer traced pixels are speckle and left out.
        tolerance_px: largest distance of the boundary from its simplification, traced pixels.
        min_length_px: shorter pieces are left out, traced pixels.
    """
    contours, hierarchy = cv2.findContours(binary, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_NONE)
    if hierarchy is None:
        return _empty(sign)
    hole = hierarchy[0][:, 3] >= 0
    starts, ends, normals = [], [], []
    for c, is_hole in zip(contours, hole.tolist()):
        if len(c) < min_points:
            continue
        poly = cv2.approxPolyDP(c, tolerance_px, True).reshape(-1, 2).astype(np.float64)
        if len(poly) < 3:
            continue
        nxt = np.roll(poly, -1, axis=0)
        d = nxt - poly
        x, y = poly[:, 0], poly[:, 1]
        area = 0.5 * float(x @ nxt[:, 1] - nxt[:, 0] @ y)
        # A loop of positive (shoelace) area has its interior on the left, (-dy, dx); the
        # mask is inside an outer border and outside a hole.
        inward = 1.0 if (area > 0) != is_hole else -1.0
        normals.append(inward * np.stack([-d[:, 1], d[:, 0]], axis=1))
        starts.append(poly)
        ends.append(nxt)
    if not starts:
        return _empty(sign)
    p0 = np.concatenate(starts)
    p1 = np.concatenate(ends)
    n = np.concatenate(normals)
    traced_len = np.sqrt(np.einsum('ij,ij->i', n, n))
    keep = traced_len >= min_length_px
    # Traced pixel i covers full-resolution pixels scale*i .. scale*i + scale - 1.
    shift = (scale - 1) / 2.0 + origin
    p0 = camera.pixels_to_ideal(p0[keep] * scale + shift)
    p1 = camera.pixels_to_ideal(p1[keep] * scale + shift)
    d = p1 - p0
    length = np.sqrt(np.einsum('ij,ij->i', d, d))
    ok = length > 1e-9
    # The normal again from the undistorted ends (the same side of the segment).
    nn = np.stack([-d[:, 1], d[:, 0]], axis=1)
    side = np.sign(np.einsum('ij,ij->i', nn, n[keep]))
    nn *= (side / np.maximum(length, 1e-12))[:, None]
    return Segments(p0[ok], p1[ok], nn[ok], length[ok], sign)


def merge_collinear(seg: Segments, angle_deg: float = 4.0, offset_px: float = 1.5,
                    max_gap: float = 1.0) -> Segments:
    """Return the segments with collinear neighbours merged into one (same polarity side).

    A side of the H interrupted by a clipped patch, a glint or a leg, or an inner leg side cut
    by the cross arm, is still one line: pieces whose normals agree within ``angle_deg``, whose
    lines pass within ``offset_px`` of each other's middle and whose gap along the line is at
    most ``max_gap`` times the longer piece become one segment spanning all of them.
    """
    n = len(seg)
    if n < 2:
        return seg
    normal, mid, length = seg.normal, seg.midpoint, seg.length
    ang = np.arctan2(normal[:, 1], normal[:, 0])
    order = np.argsort(ang)
    a = ang[order]
    a2 = np.concatenate([a, a + 2 * np.pi])
    tol = np.radians(angle_deg)
    hi = np.searchsorted(a2, a + tol, side='right')
    count = hi - np.arange(n) - 1
    first = np.repeat(np.arange(n), count)
    offs = np.arange(count.sum()) - np.repeat(np.cumsum(count) - count, count)
    second = (first + 1 + offs) % n
    i, j = order[first], order[second]
    keep = i != j
    i, j = i[keep], j[keep]
    gap = mid[j] - mid[i]
    off_i = np.abs(np.einsum('ij,ij->i', gap, normal[i]))
    off_j = np.abs(np.einsum('ij,ij->i', gap, normal[j]))
    d = seg.direction[i]
    along = np.abs(np.einsum('ij,ij->i', gap, d)) - 0.5 * (length[i] + length[j])
    ok = (off_i < offset_px) & (off_j < offset_px) \
        & (along < max_gap * np.maximum(length[i], length[j]))
    parent = list(range(n))

    def root(x: int) -> int:
        while parent[x] != x:
            parent[x] = parent[parent[x]]
            x = parent[x]
        return x
    for p, q in zip(i[ok].tolist(), j[ok].tolist()):
        rp, rq = root(p), root(q)
        if rp != rq:
            parent[rq] = rp
    labels = np.array([root(x) for x in range(n)])
    uniq, lab = np.unique(labels, return_inverse=True)
    if len(uniq) == n:
        return seg
    m = len(uniq)
    w = length
    # The merged line: length-weighted normal and offset; its ends the pieces' extremes.
    nrm = np.stack([np.bincount(lab, w * normal[:, 0], m), np.bincount(lab, w * normal[:, 1], m)],
                   axis=1)
    nrm /= np.maximum(np.linalg.norm(nrm, axis=1, keepdims=True), 1e-12)
    c = np.bincount(lab, w * np.einsum('ij,ij->i', mid, nrm[lab]), m) / np.bincount(lab, w, m)
    dirs = np.stack([nrm[:, 1], -nrm[:, 0]], axis=1)
    t0 = np.einsum('ij,ij->i', seg.p0, dirs[lab])
    t1 = np.einsum('ij,ij->i', seg.p1, dirs[lab])
    lo = np.full(m, np.inf)
    hi_t = np.full(m, -np.inf)
    np.minimum.at(lo, lab, np.minimum(t0, t1))
    np.maximum.at(hi_t, lab, np.maximum(t0, t1))
    base = c[:, None] * nrm
    p0 = base + lo[:, None] * dirs
    p1 = base + hi_t[:, None] * dirs
    return Segments(p0, p1, nrm, hi_t - lo, seg.sign)


def _empty(sign: int) -> Segments:
    z = np.zeros((0, 2))
    return Segments(z, z, z, np.zeros(0), sign)
