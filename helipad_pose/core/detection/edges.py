# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""Stage 3a, edges: sub-pixel edge points across the 12 sides of an H outline.

Intensity profiles across each side are read from the raw image at their distorted positions
(one remap for all profiles of a candidate); the edge is where a profile crosses halfway
between its inside and outside levels.
"""

from __future__ import annotations

import cv2
import numpy as np

from ..camera import Camera
from .results import EdgeSamples

#: Outline sides (OUTLINE order) that are leg ends, and for each other side the leg ends whose
#: length is the stroke it borders; the cross arm's two sides border the cross-arm thickness.
LEG_ENDS = (0, 4, 6, 10)
_SIDE_STROKE = {1: (0, 10), 9: (0, 10), 11: (0, 10), 3: (4, 6), 5: (4, 6), 7: (4, 6)}
#: Samples per profile (odd: the middle one lies on the outline).
N_PROFILE = 33


def profile_reach(outline: np.ndarray, length: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """How far (ideal px) each side's profiles may reach into the H and out of it without
    meeting another edge: under half a stroke across a leg or the cross arm, further along a
    leg from its end. A profile that meets another edge is dropped, not bent."""
    stroke = {k: length[k] for k in LEG_ENDS}
    mid = outline + 0.5 * (np.roll(outline, -1, axis=0) - outline)
    crossbar = float(np.linalg.norm(mid[2] - mid[8]))
    reach_in, reach_out = np.empty(12), np.empty(12)
    for k in range(12):
        if k in LEG_ENDS:
            # Along the leg inside; outside, other markings (the circle) may be close.
            reach_in[k], reach_out[k] = 0.8 * stroke[k], 0.4 * stroke[k]
        elif k in (2, 8):
            reach_in[k] = reach_out[k] = 0.4 * crossbar
        else:
            reach_in[k] = reach_out[k] = 0.4 * min(stroke[j] for j in _SIDE_STROKE[k])
    return np.clip(reach_in, 1.0, 10.0), np.clip(reach_out, 1.0, 10.0)


def edge_points(gray: np.ndarray, camera: Camera, outline: np.ndarray) -> EdgeSamples | None:
    """Sub-pixel edge points (ideal pixels) along each of the 12 sides of ``outline``.

    Args:
        gray: (H, W) float32, the full raw image.
        camera: its calibration (profiles are read at their distorted positions).
        outline: (12, 2) ideal pixels, OUTLINE order.

    Returns:
        The edge samples, or None when the profiles show no consistent polarity.
    """
    n_prof = N_PROFILE
    nxt = np.roll(outline, -1, axis=0)
    seg = nxt - outline
    length = np.linalg.norm(seg, axis=1)
    reach_in, reach_out = profile_reach(outline, length)
    unit = np.linspace(-1.0, 1.0, n_prof)
    tangents = seg / np.maximum(length[:, None], 1e-9)
    # Profile directions. For a loop with negative signed area (y down), (-ty, tx) points out
    # of the H.
    normals = np.stack([-tangents[:, 1], tangents[:, 0]], axis=1)
    # Leg ends are read along the leg, not across the end: in perspective the two are not
    # perpendicular, and a profile across the end would leave the leg through its side. The
    # crossing is still a point of the edge whatever the profile's direction.
    for k in LEG_ENDS:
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
        return None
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
    # Edge width: the distance over which a clean profile stays within the middle 80 % of its
    # step (the 10-90 % rise), summed over the samples' spacing.
    spacing = np.gradient(offs, axis=1)
    band = np.abs(v) < 0.4 * step[:, None]
    width = np.sum(band * spacing, axis=1)
    width_px = float(np.median(width[ok])) if ok.any() else 0.0
    base = pts_ideal.reshape(-1, n_prof, 2)[:, n_prof // 2]
    edge = base + off[:, None] * normals[side]
    per_side, per_contrast = [], []
    for k in range(12):
        sel = ok & (side == k)
        per_side.append(edge[sel])
        per_contrast.append(step[sel])
    support = float(ok.mean()) if len(ok) else 0.0
    return EdgeSamples(per_side, per_contrast, support, float(sign), width_px)
