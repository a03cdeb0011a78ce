# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""Stage 3a, edges: sub-pixel edge points across the 12 sides of an H outline.

Intensity profiles across each side are read from the raw image at their distorted positions
(one remap for all profiles of a candidate); the edge is where a profile crosses halfway
between its inside and outside levels.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from .results import EdgeSamples
from ..camera import Camera


#: Outline sides (OUTLINE order) that are leg ends, and for each other side the leg ends whose
#: length is the stroke it borders; the cross arm's two sides border the cross-arm thickness.
LEG_ENDS = (0, 4, 6, 10)
_SIDE_STROKE = {1: (0, 10), 9: (0, 10), 11: (0, 10), 3: (4, 6), 5: (4, 6), 7: (4, 6)}
#: Shortest reach of a profile on either side of the edge, pixels: a blurred edge needs about
#: this much to show both plateaus (thin strokes of small H's would otherwise give none).
MIN_REACH_PX = 1.5
#: Samples per profile (odd: the middle one lies on the outline).
N_PROFILE = 33


def profile_reach(outline: np.ndarray, length: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Tell how far (ideal px) each side's profiles may reach into the H and out of it.

    As far as they can without meeting another edge: under half a stroke across a leg or the
    cross arm, further along a leg from its end. A profile that meets another edge is dropped,
    not bent.
    """
    # Twelve values: plain floats, not twelve small-array operations.
    ln = length.tolist()
    mid2 = outline[2] + outline[3]
    mid8 = outline[8] + outline[9]
    crossbar = 0.5 * math.hypot(*(mid2 - mid8).tolist())
    reach_in, reach_out = [0.0] * 12, [0.0] * 12
    for k in range(12):
        if k in LEG_ENDS:
            # Inside, the profile runs along the leg (up to its inner edge's length, which
            # ends at the cross arm); outside, other markings (the circle) may be close.
            reach_in[k] = 0.8 * max(ln[k], min(ln[k - 1], ln[(k + 1) % 12]))
            reach_out[k] = 0.4 * ln[k]
        elif k in (2, 8):
            reach_in[k] = reach_out[k] = 0.4 * crossbar
        else:
            reach_in[k] = reach_out[k] = 0.4 * min(ln[j] for j in _SIDE_STROKE[k])
    return (np.clip(reach_in, MIN_REACH_PX, 10.0), np.clip(reach_out, MIN_REACH_PX, 10.0))


def _profile_layout(outline: np.ndarray, spacing_px: float
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Return the profiles across the 12 sides of an outline (ideal pixels, OUTLINE order).

    (side of each profile, its base point on the side, its direction (out of the H), its
    sample offsets along that direction, its inward and outward reach).
    """
    seg = outline[_NEXT12] - outline
    length = np.sqrt(np.einsum('ij,ij->i', seg, seg))
    reach_in, reach_out = profile_reach(outline, length)
    tangents = seg / np.maximum(length[:, None], 1e-9)
    # Profile directions. For a loop with negative signed area (y down), (-ty, tx) points out
    # of the H.
    normals = np.stack([-tangents[:, 1], tangents[:, 0]], axis=1)
    # Leg ends are read along the leg, not across the end: in perspective the two are not
    # perpendicular, and a profile across the end would leave the leg through its side. The
    # crossing is still a point of the edge whatever the profile's direction.
    along = tangents[_LEG_PREV] - tangents[_LEG_NEXT]
    n_along = np.sqrt(np.einsum('ij,ij->i', along, along))
    use = (n_along > 1e-9) & (np.einsum('ij,ij->i', along, normals[_LEG_ENDS]) > 0.3 * n_along)
    if use.any():
        normals[_LEG_ENDS[use]] = along[use] / n_along[use, None]
    # Profiles spread evenly over the middle 70 % of each side (corners are rounded by blur).
    n_s = np.clip(length / spacing_px, 3, 60).astype(np.int64)
    side = np.repeat(_SIDES, n_s)
    first = np.repeat(np.cumsum(n_s) - n_s, n_s)
    s = 0.15 + 0.7 * (np.arange(len(side)) - first) / np.maximum(n_s[side] - 1, 1)
    base = outline[side] + s[:, None] * seg[side]
    # Offsets along each profile: the inner half scaled by its side's inward reach, the outer
    # half by the outward one (one product; one of the two terms is always zero).
    reach = np.stack([reach_in[side], reach_out[side]], axis=1)
    return side, base, normals[side], reach @ _UNIT_SPLIT, reach


def edge_points(gray: np.ndarray, camera: Camera, outline: np.ndarray,
                spacing_px: float = 1.5) -> EdgeSamples | None:
    """Sub-pixel edge points (ideal pixels) along each of the 12 sides of ``outline``.

    All profiles of the candidate are built, read (one remap) and analysed as one array.

    Args:
        gray: (H, W) float32, the full raw image.
        camera: its calibration (profiles are read at their distorted positions).
        outline: (12, 2) ideal pixels, OUTLINE order.
        spacing_px: distance between neighbouring profiles along a side (at least 3, at most
            60 per side).

    Returns:
        The edge samples, or None when the profiles show no consistent polarity.
    """
    n_prof = N_PROFILE
    side, base, nrm, offs, reach = _profile_layout(outline, spacing_px)
    map_x = base[:, :1] + offs * nrm[:, :1]
    map_y = base[:, 1:] + offs * nrm[:, 1:]
    if camera.has_distortion:
        raw = camera.ideal_to_pixels(np.stack([map_x.ravel(), map_y.ravel()], axis=1))
        map_x, map_y = raw[:, 0].reshape(-1, n_prof), raw[:, 1].reshape(-1, n_prof)
    vals = cv2.remap(gray, map_x.astype(np.float32), map_y.astype(np.float32), cv2.INTER_LINEAR,
                     borderMode=cv2.BORDER_CONSTANT, borderValue=np.nan)
    finite = np.isfinite(vals).all(axis=1)
    # Plateau levels as medians of each half's outer part: robust to another marking (the
    # circle) entering the far end of a profile.
    q = n_prof // 3
    inside = np.partition(vals[:, :q], q // 2, axis=1)[:, q // 2]   # interior side
    outside = np.partition(vals[:, -q:], q // 2, axis=1)[:, q // 2]
    step = outside - inside
    if not finite.any():
        return None
    sign = -float(np.sign(median(step[finite])))
    if sign == 0 or not math.isfinite(sign):
        return None
    level = 0.5 * (inside + outside)
    # Work on profiles that rise from inside to outside: flip the bright-H case.
    v = (vals - level[:, None]) * (-sign)
    ok = finite & (step * sign < 0)
    ok &= ~_locally_clipped(inside, outside, ok)
    # The first crossing of zero from the inside (v < 0 -> v >= 0).
    neg = v < 0
    cross_idx = np.argmax(~neg, axis=1)
    ok &= (cross_idx > 0) & neg[:, 0]
    # Reject profiles that cross back (another edge within the window): every sample before
    # the first crossing is below zero, so any other one below means a crossing back.
    ok &= np.count_nonzero(neg, axis=1) == cross_idx
    ci = np.maximum(cross_idx, 1)
    r = np.arange(len(v))
    v0, v1 = v[r, ci - 1], v[r, ci]
    with np.errstate(divide='ignore', invalid='ignore'):
        frac = np.where(np.abs(v1 - v0) > 1e-9, -v0 / (v1 - v0), 0.5)
    o0 = offs[r, ci - 1]
    off = o0 + frac * (offs[r, ci] - o0)
    step = np.abs(step)
    # Edge width: the distance over which a clean profile stays within the middle 80 % of its
    # step (the 10-90 % rise), summed over the samples' spacing.
    # (The inner samples are spaced by the inward reach, the outer ones by the outward one.)
    mid = np.abs(v) < 0.4 * step[:, None]
    width = _DU * (reach[:, 0] * np.count_nonzero(mid[:, :_N_INNER], axis=1)
                   + reach[:, 1] * np.count_nonzero(mid[:, _N_INNER:], axis=1))
    # Per line set (even sides lie on A lines, odd ones on B lines): motion blur widens the
    # edges across its direction only. These profiles reach less than half a stroke out of the
    # H, so a blur wider than that shows no plateau in them: see :func:`blur_width`.
    on_a = side % 2 == 0
    width_px = tuple(median(width[m]) if m.any() else 0.0 for m in (ok & on_a, ok & ~on_a))
    edge = base + off[:, None] * nrm
    support = float(ok.mean()) if len(ok) else 0.0
    return EdgeSamples(edge[ok], side[ok], step[ok], support, sign, width_px)


#: Grey levels at or beyond which a plateau counts as clipped: the sensor's white, its black.
_WHITE, _BLACK = 250.0, 5.0
#: Profiles with a clipped plateau are left out where fewer than this share of them are.
_LOCAL_CLIP_SHARE = 0.6


def _locally_clipped(inside: np.ndarray, outside: np.ndarray, ok: np.ndarray) -> np.ndarray:
    """Tell which profiles have a clipped plateau where most do not (a glint on part of the H).

    A clipped edge's halfway crossing lies further out than its blur explains, by how much
    depends on how far over the sensor's range the light was: where only part of the H is
    clipped, those edges would bend its lines. Where most of it is (overexposure), they are
    all there is, and the checks allow for the clipping instead.
    """
    clipped = (np.maximum(inside, outside) >= _WHITE) | (np.minimum(inside, outside) <= _BLACK)
    share = np.count_nonzero(clipped & ok) / max(np.count_nonzero(ok), 1)
    return clipped if share < _LOCAL_CLIP_SHARE else np.zeros_like(clipped)


def median(values: np.ndarray) -> float:
    """Return the median of a 1-D array (not empty), as numpy's, without its overhead."""
    n = len(values)
    lo, hi = (n - 1) // 2, n // 2
    part = np.partition(values, (lo, hi))
    return float(0.5 * (part[lo] + part[hi]))


#: Outline sides facing a bay between the legs (OUTLINE order), each with the two sides whose
#: distance or length bounds how far a profile can reach into the bay: the inner leg sides
#: face each other across it; the cross arm's sides face along it, as deep as the inner sides
#: are long.
_BAY_SIDES = {1: ('across', 3), 3: ('across', 1), 7: ('across', 9), 9: ('across', 7),
              2: ('along', (1, 3)), 8: ('along', (7, 9))}
#: Profiles per bay side for the blur measurement.
_N_BLUR = 8


def blur_width(gray: np.ndarray, camera: Camera, outline: np.ndarray,
               sign: float) -> tuple[float, float]:
    """Return the median 10-90 % rise distance (blur) of the edges on A and on B lines, pixels.

    Measured across the sides that face a bay between the legs (the cross arm's on A lines, the
    legs' inner sides on B lines), from the stroke's middle (the marking's extreme: blurred thin
    strokes never reach their full level) out to 0.4 of the bay's width or depth, so that a
    blur of several pixels shows the background's plateau. 0 for a set not measured.

    Args:
        gray: (H, W) float32, the full raw image.
        camera: its calibration.
        outline: (12, 2) ideal pixels, OUTLINE order.
        sign: +1 for a bright H, -1 for a dark one.
    """
    seg = outline[_NEXT12] - outline
    length = np.sqrt(np.einsum('ij,ij->i', seg, seg))
    mid = (outline + 0.5 * seg).tolist()
    ln = length.tolist()

    def dist(i: int, j: int) -> float:
        return math.hypot(mid[i][0] - mid[j][0], mid[i][1] - mid[j][1])
    # Six sides: plain floats, not small-array operations.
    r_in, r_out = [], []
    for k, (how, other) in _BAY_SIDES.items():
        if how == 'across':
            r_in.append(0.5 * min(ln[j] for j in _SIDE_STROKE[k]))
            r_out.append(0.4 * dist(other, k))
        else:
            r_in.append(0.5 * dist(2, 8))
            r_out.append(0.4 * min(ln[j] for j in other))
    r_in = np.clip(r_in, MIN_REACH_PX, 12.0)
    r_out = np.clip(r_out, MIN_REACH_PX, 12.0)
    sides = _BAY_SIDE_INDEX
    tangents = seg[sides] / np.maximum(length[sides, None], 1e-9)
    normals = np.stack([-tangents[:, 1], tangents[:, 0]], axis=1)
    base = outline[sides][:, None, :] + _BLUR_S[None, :, None] * seg[sides][:, None, :]
    reach = np.stack([r_in, r_out], axis=1)
    offs = reach @ _UNIT_SPLIT                                          # (sides, N_PROFILE)
    pts = base[:, :, None, :] + offs[:, None, :, None] * normals[:, None, None, :]
    map_x, map_y = pts[..., 0].reshape(-1, N_PROFILE), pts[..., 1].reshape(-1, N_PROFILE)
    if camera.has_distortion:
        raw = camera.ideal_to_pixels(pts.reshape(-1, 2))
        map_x, map_y = raw[:, 0].reshape(-1, N_PROFILE), raw[:, 1].reshape(-1, N_PROFILE)
    vals = cv2.remap(gray, map_x.astype(np.float32), map_y.astype(np.float32), cv2.INTER_LINEAR,
                     borderMode=cv2.BORDER_CONSTANT, borderValue=np.nan)
    r_in_p, r_out_p = np.repeat(r_in, _N_BLUR), np.repeat(r_out, _N_BLUR)   # per profile
    on_a = _BLUR_ON_A
    v = -sign * vals                                    # rising from the H to the background
    q = N_PROFILE // 3
    lo = v[:, :3].mean(axis=1)                          # the stroke's middle
    hi = np.partition(v[:, -q:], q // 2, axis=1)[:, q // 2]
    step = hi - lo
    with np.errstate(invalid='ignore'):
        rel = (v - lo[:, None]) / np.where(step > 0, step, np.inf)[:, None]
        # A clean profile rises once: below 10 % on the inside, above 90 % on the outside
        # (NaN, off the image, is neither).
        clean = (step > 0) & (rel[:, :3].max(axis=1) < 0.1) & (rel[:, -q:].min(axis=1) > 0.9)
        rise = (rel > 0.1) & (rel < 0.9)
        width = _DU * (r_in_p * np.count_nonzero(rise[:, :_N_INNER], axis=1)
                       + r_out_p * np.count_nonzero(rise[:, _N_INNER:], axis=1))
    return tuple(median(width[m]) if m.sum() >= 3 else 0.0
                 for m in (clean & on_a, clean & ~on_a))


_UNIT = np.linspace(-1.0, 1.0, N_PROFILE)
_DU = 2.0 / (N_PROFILE - 1)
_N_INNER = int(np.count_nonzero(_UNIT < 0))
#: Rows: the profile's inner samples (unit offset < 0) and outer ones, as multiples of each
#: reach.
_UNIT_SPLIT = np.stack([np.minimum(_UNIT, 0.0), np.maximum(_UNIT, 0.0)])
_SIDES = np.arange(12)
_NEXT12 = (_SIDES + 1) % 12
_LEG_ENDS = np.array(LEG_ENDS)
_LEG_PREV, _LEG_NEXT = _LEG_ENDS - 1, (_LEG_ENDS + 1) % 12
_BAY_SIDE_INDEX = np.array(list(_BAY_SIDES))
_BLUR_S = np.linspace(0.2, 0.8, _N_BLUR)
_BLUR_ON_A = np.repeat(_BAY_SIDE_INDEX % 2 == 0, _N_BLUR)
