# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""The edges of the 12 outline sides, measured across the sides a predicted pose places.

Profiles across each side's image, read in one lookup of the raw image; the edge on each is
where it crosses halfway between the H's level and the background's (sub-pixel). Points in
ideal pixels (undistorted, through K alone).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np

from ..camera import Camera
from ..marker import HMarker


#: Outline sides (HMarker.corners order) by kind: the leg ends, the cross arm's two sides, the
#: legs' inner sides (facing a bay) and their outer sides.
_LEG_ENDS, _CROSS_ARM, _INNER, _OUTER = (0, 4, 6, 10), (2, 8), (1, 3, 7, 9), (5, 11)
_N_PROFILE = 21


def _side_reach(marker: HMarker) -> tuple[np.ndarray, np.ndarray]:
    """Return how far each side's profiles may reach into and out of the H, metres.

    In the marker plane, before they could meet another edge of the H: under half of the
    stroke, cross arm, bay or leg they cross; outside the H only under half a stroke (other
    markings may be near).
    """
    bay_w = marker.width - 2 * marker.stroke
    bay_d = 0.5 * (marker.height - marker.crossbar)
    r_in, r_out = np.empty(12), np.empty(12)
    for k in range(12):
        if k in _LEG_ENDS:
            r_in[k], r_out[k] = bay_d, marker.stroke
        elif k in _CROSS_ARM:
            r_in[k], r_out[k] = marker.crossbar, bay_d
        elif k in _INNER:
            r_in[k], r_out[k] = marker.stroke, bay_w
        else:
            r_in[k], r_out[k] = marker.stroke, marker.stroke
    return 0.45 * r_in, 0.45 * r_out


@dataclass
class SideEdges:
    """Edge points measured along the 12 predicted outline sides.

    Attributes:
        points: (N, 2) edge points, ideal pixels, ordered by side.
        side: (N,) the outline side (0-11) of each.
        steps: (N,) their H-to-background steps, grey levels.
        in_view: (12,) number of each side's profiles that lie inside the image.
        found: (12,) how many of those found the edge.
    """

    points: np.ndarray
    side: np.ndarray
    steps: np.ndarray
    in_view: np.ndarray
    found: np.ndarray


@lru_cache(maxsize=8)
def _outline_geometry(marker: HMarker) -> tuple[np.ndarray, ...]:
    """Return, per outline side: start corner, side vector, outward normal, reaches (metres).

    All in the marker plane; the reaches are :func:`_side_reach`'s.
    """
    corners = marker.corners
    seg = np.roll(corners, -1, axis=0) - corners
    tangent = seg / np.linalg.norm(seg, axis=1, keepdims=True)
    # Counter-clockwise outline seen from +z: the outward normal is the tangent turned by -90°.
    normal = np.stack([tangent[:, 1], -tangent[:, 0], np.zeros(12)], axis=1)
    return (corners, seg, normal, *_side_reach(marker))


def measure_sides(gray: np.ndarray, camera: Camera, marker: HMarker, rotation: np.ndarray,
                  translation: np.ndarray, polarity: str, min_contrast: float,
                  capture_px: float) -> SideEdges:
    """Measure sub-pixel edges across the 12 outline sides where a pose places them.

    ``rotation`` and ``translation`` place the sides in ``gray`` (the raw image).

    Each profile runs along the image of the side's normal in the marker plane (so a leg end is
    read along the leg, as in perspective it should be), from inside the H to outside, within
    the reach of :func:`_side_reach` and at most ``capture_px``. The edge is where the profile
    crosses halfway between its inside and outside levels, next to its steepest change of the
    H's polarity (bright inside for ``light``); it counts only with a step of at least
    ``min_contrast`` and no change of the opposite sign half as steep in the profile (which
    would mean another edge within reach).
    """
    Rt = rotation.T
    whole, any_vis, s_lo, s_hi, len_px = _sides_in_view(camera, marker, Rt, translation,
                                                        gray.shape)
    # np.minimum/np.maximum rather than np.clip here and below: the same values, without
    # np.clip's dispatch (a tracked frame is mostly such per-call costs).
    n_side = np.where(any_vis, np.minimum(np.maximum((len_px / 1.5).astype(int), 4), 24), 0)
    if whole:
        # Profile counts change little from frame to frame: their layout is cached.
        side, base, nrm_m, rin_s, rout_s = _whole_layout(marker, n_side.tobytes())
    else:
        side, base, nrm_m, rin_s, rout_s = _profile_layout(marker, n_side, s_lo, s_hi)
    P = len(side)
    if P == 0:
        return _no_edges(np.zeros(12, int))
    front, e_in, span = _profile_ends(camera, base, nrm_m, rin_s, rout_s, Rt, translation,
                                      capture_px)
    vals = _read_profiles(gray, camera, e_in, span)
    # (A sum is NaN exactly when a sample is: the grey levels are finite.)
    inside = front & np.isfinite(vals.sum(axis=1))
    in_view = np.bincount(side[inside], minlength=12)
    if not inside.any():
        return _no_edges(in_view)
    # Profiles signed so that the H's side is the bright one (all in view: no copy to select).
    if inside.all():
        sel, pv = np.arange(P), vals
    else:
        sel = np.flatnonzero(inside)
        pv = vals[sel]
    if polarity != 'light':
        pv = -pv
    good, pos, step = _edge_positions(pv, min_contrast)
    # The edge point, on the profile's line in ideal pixels.
    gi = sel[good]
    edge = e_in[gi] + pos[:, None] * span[gi]
    sides = side[gi]
    return SideEdges(edge, sides, step[good], in_view, np.bincount(sides, minlength=12))


def _sides_in_view(camera: Camera, marker: HMarker, Rt: np.ndarray, translation: np.ndarray,
                   shape: tuple[int, int],
                   ) -> tuple[bool, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Return where the pose places the outline sides in view, for spreading the profiles.

    Returns:
        whole: whether the whole outline is in view; then per side (12,): whether any of it is
        in view, the stretch in view as fractions of its length (lowest, highest) and that
        stretch's image length, pixels.
    """
    corners, seg = _outline_geometry(marker)[:2]
    h, w = shape
    m = 3.0
    cc = corners @ Rt + translation
    if cc[:, 2].min() > 1e-3:
        cpx = camera.normalized_to_pixels(cc[:, :2] / cc[:, 2:3])
        whole = bool(((cpx >= m) & (cpx <= (w - 1 - m, h - 1 - m))).all())
    else:
        whole = False
    if whole:
        # The whole outline in view (the usual case): every side over its full length.
        d = cpx[_NEXT12] - cpx
        return True, _ALL_SIDES, _S_LO, _S_HI, 0.84 * np.sqrt(np.einsum('ij,ij->i', d, d))
    # Where each side is in view: a coarse pass over its base points. Profiles are then
    # spread over the part in view only (in the final metres most of a side is outside).
    nc = 33
    s_coarse = np.linspace(0.08, 0.92, nc)
    cb = (corners[:, None, :] + s_coarse[None, :, None] * seg[:, None, :]) @ Rt + translation
    zc = cb[..., 2]
    front_c = zc > 1e-3
    cpx = camera.normalized_to_pixels((cb[..., :2] / np.where(front_c, zc, 1.0)[..., None])
                                      .reshape(-1, 2)).reshape(12, nc, 2)
    vis = front_c & (cpx[..., 0] >= m) & (cpx[..., 0] <= w - 1 - m) \
        & (cpx[..., 1] >= m) & (cpx[..., 1] <= h - 1 - m)
    first = np.argmax(vis, axis=1)
    last = nc - 1 - np.argmax(vis[:, ::-1], axis=1)
    k12 = np.arange(12)
    return (False, vis.any(axis=1), s_coarse[np.maximum(first - 1, 0)],
            s_coarse[np.minimum(last + 1, nc - 1)],
            np.hypot(*(cpx[k12, last] - cpx[k12, first]).T))


def _profile_ends(camera: Camera, base: np.ndarray, nrm_m: np.ndarray, rin_s: np.ndarray,
                  rout_s: np.ndarray, Rt: np.ndarray, translation: np.ndarray,
                  capture_px: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Return the profiles' ends: (P,) in front of the camera, (P, 2) inner end, (P, 2) span.

    Ideal pixels. Each profile crosses its base point (marker frame) along the imaged normal,
    its reaches (``rin_s`` into the H, ``rout_s`` out of it, metres) bounded to 2.5 px ..
    ``capture_px`` in the image.
    """
    K = camera.K
    fx, fy = K[0, 0], K[1, 1]
    P = len(base)
    # Profiles in the camera frame: base point + offset along the imaged normal.
    bc = base @ Rt + translation                                            # (P, 3)
    nrm_c = nrm_m @ Rt                                                      # (P, 3)
    front = bc[:, 2] > 1e-3
    bz = np.where(front, bc[:, 2], 1.0)
    # Local scale (ideal px per metre along the normal) bounds the reach in pixels.
    dx = fx * (nrm_c[:, 0] - bc[:, 0] / bz * nrm_c[:, 2]) / bz
    dy = fy * (nrm_c[:, 1] - bc[:, 1] / bz * nrm_c[:, 2]) / bz
    scale = np.maximum(np.hypot(dx, dy), 1e-9)
    hi_px = max(float(capture_px), 2.5)
    reach_in = np.minimum(np.maximum(rin_s * scale, 2.5), hi_px) / scale
    reach_out = np.minimum(np.maximum(rout_s * scale, 2.5), hi_px) / scale
    # The profile's two ends, imaged; a line in the plane images to a line, so the samples
    # are spread evenly between the ends in ideal pixels (then distorted for the lookup).
    ec = np.concatenate([bc - reach_in[:, None] * nrm_c, bc + reach_out[:, None] * nrm_c])
    ez = ec[:, 2]
    front &= (ez[:P] > 1e-3) & (ez[P:] > 1e-3)
    ez_safe = np.where(np.concatenate([front, front]), ez, 1.0)
    ends = camera.normalized_to_ideal(ec[:, :2] / ez_safe[:, None])
    return front, ends[:P], ends[P:] - ends[:P]


def _read_profiles(gray: np.ndarray, camera: Camera, e_in: np.ndarray, span: np.ndarray,
                   ) -> np.ndarray:
    """Return the (P, 21) grey levels along the profiles (NaN outside the image)."""
    P = len(e_in)
    map_x = e_in[:, :1] + _U * span[:, :1]                                  # (P, n)
    map_y = e_in[:, 1:] + _U * span[:, 1:]
    if camera.has_distortion:
        raw = camera.ideal_to_pixels(np.stack([map_x.ravel(), map_y.ravel()], axis=1))
        map_x, map_y = raw[:, 0].reshape(P, _N_PROFILE), raw[:, 1].reshape(P, _N_PROFILE)
    # One lookup for all profiles; a profile leaving the image reads NaN and is not in view.
    return cv2.remap(gray, map_x.astype(np.float32), map_y.astype(np.float32), cv2.INTER_LINEAR,
                     borderMode=cv2.BORDER_CONSTANT, borderValue=np.nan)


def _edge_positions(pv: np.ndarray, min_contrast: float,
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Return where profiles signed bright inside cross their edge.

    Returns:
        (N,) whether each has its edge, the edges' positions along theirs (0 inner end .. 1
        outer end, one per True), and (N,) each profile's inside-to-outside step.
    """
    # Brightness drop from inside to outside (positive at the H's edge), lightly smoothed.
    g = pv[:, :-1] - pv[:, 1:]
    gs = g.copy()
    gs[:, 1:-1] = 0.25 * g[:, :-2] + 0.5 * g[:, 1:-1] + 0.25 * g[:, 2:]
    k = gs[:, 1:-1].argmax(axis=1) + 1
    rr = np.arange(len(pv))
    g1 = gs[rr, k]
    # Means of three written out (float32, the same sums as mean's).
    m_in = (pv[:, 0] + pv[:, 1] + pv[:, 2]) / 3
    m_out = (pv[:, -3] + pv[:, -2] + pv[:, -1]) / 3
    step = m_in - m_out
    good = (step >= min_contrast) & (g1 > 0) & (gs.min(axis=1) > -0.5 * g1)
    # The edge: where the profile crosses halfway between the two sides' levels, searched in
    # the steepest stretch around the gradient peak (sub-pixel by linear interpolation).
    level = 0.5 * (m_in + m_out)
    above = pv > level[:, None]                               # the inside's side of the level
    # The last inside-like sample before the first outside-like one within reach of the peak
    # (samples j and j + 1 both within 3.5 of the peak's middle k + 0.5: |j - k| <= 2).
    cross = (above[:, :-1] > above[:, 1:]) & _NEAR_PEAK[k]
    good &= cross.any(axis=1)
    i = cross.argmax(axis=1)[good]
    vg = pv[good]
    lg = level[good]
    rr = rr[:len(i)]
    v0, v1 = vg[rr, i], vg[rr, i + 1]
    pos = (i + np.minimum(np.maximum((v0 - lg) / np.maximum(v0 - v1, 1e-9), 0.0), 1.0)) \
        / (_N_PROFILE - 1)
    return good, pos, step


def _profile_layout(marker: HMarker, n_side: np.ndarray, s_lo: np.ndarray, s_hi: np.ndarray,
                    ) -> tuple[np.ndarray, ...]:
    """Return the profiles' sides, base points and normals (marker frame) and their reaches.

    ``n_side`` profiles spread evenly over the stretch ``s_lo`` .. ``s_hi`` (fractions of its
    length) of each side.
    """
    corners, seg, normal, r_in, r_out = _outline_geometry(marker)
    side = np.arange(12).repeat(n_side)
    P = len(side)
    start = np.cumsum(n_side) - n_side
    frac = (np.arange(P) - start[side]) / np.maximum(n_side[side] - 1, 1)
    s = s_lo[side] + frac * (s_hi - s_lo)[side]
    return side, corners[side] + s[:, None] * seg[side], normal[side], r_in[side], r_out[side]


@lru_cache(maxsize=32)
def _whole_layout(marker: HMarker, n_side: bytes) -> tuple[np.ndarray, ...]:
    """:func:`_profile_layout` over the full length of every side (read-only arrays)."""
    out = _profile_layout(marker, np.frombuffer(n_side, dtype=int), _S_LO, _S_HI)
    for a in out:
        a.setflags(write=False)
    return out


def _no_edges(in_view: np.ndarray) -> SideEdges:
    """Return the measurement of no edge, ``in_view`` profiles per side in view."""
    return SideEdges(np.zeros((0, 2)), np.zeros(0, int), np.zeros(0), in_view,
                     np.zeros(12, int))


_U = np.linspace(0.0, 1.0, _N_PROFILE)[None, :]
#: Per gradient peak k: the samples j with |j - k| <= 2.
_NEAR_PEAK = np.abs(np.arange(_N_PROFILE - 1)[None, :] - np.arange(_N_PROFILE)[:, None]) <= 2
_NEXT12 = (np.arange(12) + 1) % 12
_ALL_SIDES = np.ones(12, bool)
_S_LO, _S_HI = np.full(12, 0.08), np.full(12, 0.92)
