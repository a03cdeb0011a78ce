# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""Strokes in edge segments, and the seeds of H hypotheses they give.

A stroke is a pair of facing, nearly parallel segments with the marking between them (a leg,
or the cross arm). Three seeds come from strokes: a stroke taken as the cross arm (its sides'
ends are the H's four inner corners), a long stroke taken as a leg (its outline), and a leg
with the cross arm meeting its inner side at about a right angle (the paper's lines: two of
set B, two of set A, fixing a homography of the marker plane). Ideal pixels.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .config import DetectorConfig
from .outline_fit import fit_inverse_homography, front_facing, inverse_homography
from .segments import Segments
from .shape import homography_dlt
from ..marker import HMarker


@dataclass(frozen=True)
class Strokes:
    """Pairs of facing segments (indices into the segments) and their geometry, ideal px."""

    first: np.ndarray       # (S,) segment index
    second: np.ndarray      # (S,)
    axis: np.ndarray        # (S, 2) unit direction along the stroke
    lo: np.ndarray          # (S,) extent along the axis (coordinates along ``axis``)
    hi: np.ndarray
    width: np.ndarray       # (S,) distance between its two sides


def find_strokes(seg: Segments, cfg: DetectorConfig) -> Strokes:
    """Return every pair of facing, nearly parallel, overlapping segments (a stroke)."""
    n = len(seg)
    if n < 2:
        z = np.zeros(0, int)
        return Strokes(z, z, np.zeros((0, 2)), np.zeros(0), np.zeros(0), np.zeros(0))
    nrm, mid, d, length = seg.normal, seg.midpoint, seg.direction, seg.length
    i, j = _facing_pairs(nrm, length >= cfg.min_stroke_side_px, cfg.stroke_parallel_deg)
    # Each lies on the other's marking side, at a distance of at most about its length.
    gap = mid[j] - mid[i]
    w_i = np.einsum('ij,ij->i', gap, nrm[i])
    w_j = -np.einsum('ij,ij->i', gap, nrm[j])
    width = 0.5 * (w_i + w_j)
    ok = (w_i > cfg.min_stroke_px) & (w_j > cfg.min_stroke_px) \
        & (width < 1.2 * np.maximum(length[i], length[j]))
    i, j, width = i[ok], j[ok], width[ok]
    # The axis: the first's direction; the extents along it must overlap by half the shorter.
    axis = d[i]
    a0 = np.einsum('ij,ij->i', seg.p0[i], axis)
    a1 = np.einsum('ij,ij->i', seg.p1[i], axis)
    b0 = np.einsum('ij,ij->i', seg.p0[j], axis)
    b1 = np.einsum('ij,ij->i', seg.p1[j], axis)
    lo_a, hi_a = np.minimum(a0, a1), np.maximum(a0, a1)
    lo_b, hi_b = np.minimum(b0, b1), np.maximum(b0, b1)
    overlap = np.minimum(hi_a, hi_b) - np.maximum(lo_a, lo_b)
    ok = overlap >= 0.5 * np.minimum(length[i], length[j])
    return Strokes(i[ok], j[ok], axis[ok], np.minimum(lo_a, lo_b)[ok],
                   np.maximum(hi_a, hi_b)[ok], width[ok])


def _facing_pairs(normal: np.ndarray, usable: np.ndarray, max_deg: float,
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Return index pairs (i < j) of usable segments whose normals are opposite within max_deg.

    The normals' angles are sorted once; each segment's partners lie in one window of that
    order (half a turn away), so only those pairs are formed.
    """
    idx = np.flatnonzero(usable)
    if len(idx) < 2:
        z = np.zeros(0, int)
        return z, z
    ang = np.arctan2(normal[idx, 1], normal[idx, 0])
    order = np.argsort(ang)
    a = ang[order]
    # Angles twice round, so that a window may wrap past +pi.
    a2 = np.concatenate([a, a + 2 * np.pi])
    tol = np.radians(max_deg)
    lo = np.searchsorted(a2, a + np.pi - tol)
    hi = np.searchsorted(a2, a + np.pi + tol)
    count = hi - lo
    first = np.repeat(np.arange(len(a)), count)
    offs = np.arange(count.sum()) - np.repeat(np.cumsum(count) - count, count)
    second = (np.repeat(lo, count) + offs) % len(a)
    i, j = idx[order[first]], idx[order[second]]
    keep = i < j
    return i[keep], j[keep]


def _line(seg: Segments, k: np.ndarray) -> np.ndarray:
    """(K, 3) homogeneous lines (a, b, c), a² + b² = 1, of segments ``k``; (a, b) inward."""
    n = seg.normal[k]
    return np.concatenate([n, -np.einsum('ij,ij->i', n, seg.p0[k])[:, None]], axis=1)


def junction_seeds(seg: Segments, st: Strokes, cfg: DetectorConfig,
                   ) -> list[tuple[int, int, int, int]]:
    """Return (leg outer, leg inner, arm side, arm side) segment indices, best first.

    A cross arm is a stroke one end of which meets the inner side of a longer stroke (a leg),
    at about a right angle, within the leg's extent.
    """
    S = len(st.width)
    if S < 2:
        return []
    length = st.hi - st.lo
    centre_along = 0.5 * (st.lo + st.hi)
    normal_axis = np.stack([-st.axis[:, 1], st.axis[:, 0]], axis=1)
    # A point on the stroke's centre line: the first side moved half the width inward.
    base = seg.p0[st.first] + 0.5 * st.width[:, None] * seg.normal[st.first]
    off = np.einsum('ij,ij->i', base, normal_axis)
    legs, arms = np.meshgrid(np.arange(S), np.arange(S), indexing='ij')
    legs, arms = legs.ravel(), arms.ravel()
    ok = (legs != arms) & (length[legs] > 1.5 * length[arms]) \
        & (length[legs] > 3.0 * st.width[legs])
    cos_perp = np.cos(np.radians(90.0 - cfg.arm_perpendicular_deg))
    ok &= np.abs(np.einsum('ij,ij->i', st.axis[legs], st.axis[arms])) < cos_perp
    legs, arms = legs[ok], arms[ok]
    if not len(legs):
        return []
    # The arm's two ends on its centre line.
    ends = []
    for e in (st.lo, st.hi):
        ends.append(e[arms, None] * st.axis[arms] + off[arms, None] * normal_axis[arms])
    seeds = []
    scores = []
    for end in ends:
        for side in (st.first, st.second):
            k = side[legs]
            ln = _line(seg, k)
            dist = np.einsum('ij,ij->i', ln[:, :2], end) + ln[:, 2]
            # The arm lies outside the leg beyond this (inner) side: the end on the line (within
            # half the leg's width), the arm's middle on the side away from the leg.
            arm_mid = (centre_along[arms, None] * st.axis[arms]
                       + off[arms, None] * normal_axis[arms])
            mid_side = np.einsum('ij,ij->i', ln[:, :2], arm_mid) + ln[:, 2]
            along = np.einsum('ij,ij->i', end, st.axis[legs])
            good = (np.abs(dist) < np.maximum(0.6 * st.width[legs], 2.0)) & (mid_side < 0) \
                & (along > st.lo[legs] - st.width[arms]) & (along < st.hi[legs] + st.width[arms])
            for m in np.flatnonzero(good).tolist():
                leg, arm = int(legs[m]), int(arms[m])
                inner = int(k[m])
                outer = int(st.second[leg] if inner == st.first[leg] else st.first[leg])
                seeds.append((outer, inner, int(st.first[arm]), int(st.second[arm])))
                # Long legs and arms of about the leg's width first.
                scores.append(length[leg] * min(st.width[arm], st.width[leg])
                              / max(st.width[arm], st.width[leg]) - abs(dist[m]))
    order = np.argsort(scores)[::-1]
    seen = set()
    out = []
    for k in order.tolist():
        key = seeds[k]
        if key in seen:
            continue
        seen.add(key)
        out.append(key)
        if len(out) >= cfg.max_seeds:
            break
    return out


def seed_homographies(seg: Segments, st: Strokes, marker: HMarker, cfg: DetectorConfig,
                      ) -> list[tuple[np.ndarray, float]]:
    """Return (initial homography, stroke width px) of every seed, front-facing only.

    Two kinds of seed: a stroke taken as the cross arm (its sides' ends are the four inner
    corners of the H), and a leg with the cross arm meeting it (four lines).
    """
    out = []
    x_in, c = marker.line_x[2], marker.line_y[1]
    arm_model = np.array([[-x_in, c], [x_in, c], [-x_in, -c], [x_in, -c]])
    length = st.hi - st.lo
    arms = np.flatnonzero((length > 1.0 * st.width) & (length < 6.0 * st.width))
    for k in arms.tolist():
        i, j = st.first[k], st.second[k]
        ax = st.axis[k]
        ends = []
        for q in (i, j):
            a, b = seg.p0[q], seg.p1[q]
            ends += [a, b] if a @ ax <= b @ ax else [b, a]
        dst = np.array(ends)
        for model in (arm_model, arm_model[[1, 0, 3, 2]]):
            H = homography_dlt(model, dst)
            if H is not None and front_facing(H, marker):
                out.append((H, float(st.width[k])))
                break
    # A stroke taken as a leg: the rectangle of its two sides over its extent is the leg's
    # outline (the outer side either of the two).
    x0, x1, h2 = marker.line_x[0], marker.line_x[1], marker.line_y[0]
    leg_model = np.array([[x0, -h2], [x0, h2], [x1, -h2], [x1, h2]])
    legs = np.flatnonzero(length > 3.0 * st.width)
    for k in legs.tolist():
        rect = _stroke_rectangle(seg, st, k)
        for corners in (rect, rect[[2, 3, 0, 1]]):
            for model in (leg_model, leg_model[[1, 0, 3, 2]]):
                H = homography_dlt(model, corners)
                if H is not None and front_facing(H, marker):
                    out.append((H, float(st.width[k])))
                    break
    x, y = marker.line_x, marker.line_y
    model_lines = np.array([(1.0, 0.0, -x[0]), (1.0, 0.0, -x[1]),
                            (0.0, 1.0, -y[1]), (0.0, 1.0, -y[2])])
    for outer, inner, s1, s2 in junction_seeds(seg, st, cfg):
        pts = np.concatenate([seg.p0[[outer, inner, s1, s2]], seg.p1[[outer, inner, s1, s2]]])
        width = abs(float((seg.midpoint[inner] - seg.p0[outer]) @ seg.normal[outer]))
        # The arm's sides either way round: one of the two is front-facing.
        for lines in (model_lines, model_lines[[0, 1, 3, 2]]):
            G = fit_inverse_homography(pts, np.concatenate([lines, lines]), np.ones(8),
                                       marker.size)
            H = inverse_homography(G)
            if H is not None and front_facing(H, marker):
                out.append((H, width))
                break
    return out


def _stroke_rectangle(seg: Segments, st: Strokes, k: int) -> np.ndarray:
    """Return the (4, 2) corners of stroke ``k``: each side's line at both ends of its extent.

    Order: first side at lo, at hi; second side at lo, at hi (ideal pixels).
    """
    ax = st.axis[k]
    out = []
    for q in (st.first[k], st.second[k]):
        p, d = seg.p0[q], seg.direction[q]
        # The side's line met by the perpendiculars to the axis at lo and hi.
        along = d @ ax
        for e in (st.lo[k], st.hi[k]):
            s = (e - p @ ax) / along if abs(along) > 1e-9 else 0.0
            out.append(p + s * d)
    return np.array(out)
