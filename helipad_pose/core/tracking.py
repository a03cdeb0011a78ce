# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""Frame-to-frame tracking of the H, and poses from a partly visible H in the final metres.

With the previous frame's pose as a prior, the H is not searched for again: its pose is
predicted for the new frame (constant velocity over the last two estimates), the 12 outline
sides are projected with it, and each side's edge is measured to sub-pixel precision on
intensity profiles across the predicted side (one image lookup for all profiles). The lines the
edges lie on are re-fitted and the pose re-estimated from their intersections. Lines are
identified by the prediction alone, never by their appearance, so the same step keeps working
when the H is larger than the frame or partly out of view: whatever lines of sets A and B are in
view (at least two of each, e.g. only the cross arm and the inner edges of both legs) give the
pose, reported as *partial* with the covariance of the evidence actually used.

A wrong association must not give a pose. Every predicted side in view must show its edge, with
the H's polarity on the predicted side (inside vs outside), on most of its profiles; the fitted
pose must reproject the measured grid points within the estimator's limit; and it must stay
within the capture range of the prediction. Anything else falls back to a search of a window
around the predicted H, then to the full-frame search. A full search also runs at least every
``reverify_interval_s`` of image time (a bounded interval) even while tracking succeeds: if it
finds the H, its answer replaces the track; if it finds nothing although the whole H should be
in view, the lock is dropped. (A full search cannot see an H larger than the frame; partial
poses rest on the per-frame checks above.)

Frames: poses are ``camera_R_marker`` / ``camera_t_marker`` as everywhere; pixels are raw
(distorted) image pixels unless named ideal (undistorted, through K alone).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from functools import lru_cache
import math

import cv2
import numpy as np

from .camera import Camera
from .detection import Candidate, find_candidates, Rejection
from .detection.checks import grid_cross_ratios, grid_weights
from .detection.edges import median
from .detection.lines import ideal_lines_to_normalized, SIDE_TO_LINE
from .errors import DegenerateGeometryError
from .estimator import Detection, Estimator
from .frames import exp_so3, log_so3
from .lines import (fit_labelled_lines, fit_through_vanishing_point, grid_from_lines,
                    grouped_scatter, normalise_lines, vanishing_point_lsq)
from .marker import grid_to_corners, HALF_TURN, HMarker
from .pose import refine_pose
from .pose.model import orthogonality_defect_deg


#: Names of the 8 marker lines (README numbering, 1-based): A1..A4, B1..B4.
LINE_NAMES: tuple[str, ...] = tuple(f'{s}{i + 1}' for s in 'AB' for i in range(4))


@dataclass(frozen=True)
class TrackingConfig:
    """Settings of the tracker.

    Attributes:
        reverify_interval_s: a full-frame search runs at least this often (image time) while
            tracking, seconds; it bounds how long a wrong lock could last.
        max_prior_age_s: a prior older than this (image time) is not used, seconds.
        capture_px: the largest distance between a predicted and a measured edge, pixels (the
            profiles reach this far at most, and less than half a stroke).
        min_side_support: fraction of a predicted in-view side's profiles that must find its
            edge with the right polarity.
        min_profiles_in_view: a side with fewer profiles inside the image is not in view.
        min_line_extent_px: a line counts as measured when its edge points span this, pixels.
        window_margin: the window searched around the predicted H, as a fraction of its size.
    """

    reverify_interval_s: float = 0.5
    max_prior_age_s: float = 0.5
    capture_px: float = 12.0
    min_side_support: float = 0.6
    min_profiles_in_view: int = 4
    min_line_extent_px: float = 10.0
    window_margin: float = 0.3

    def __post_init__(self) -> None:
        for name in ('reverify_interval_s', 'max_prior_age_s', 'capture_px',
                     'min_line_extent_px', 'window_margin'):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise ValueError(f'{name} must be finite and >= 0, got {v}')
        if not 0 < self.min_side_support <= 1:
            raise ValueError('min_side_support must be in (0, 1]')


# Edge measurement along the predicted outline ------------------------------------------------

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
    corners, seg = _outline_geometry(marker)[:2]
    K = camera.K
    fx, fy = K[0, 0], K[1, 1]
    h, w = gray.shape
    Rt = rotation.T
    m = 3.0
    cc = corners @ Rt + translation
    if cc[:, 2].min() > 1e-3:
        cpx = camera.normalized_to_pixels(cc[:, :2] / cc[:, 2:3])
        whole = bool(((cpx >= m) & (cpx <= (w - 1 - m, h - 1 - m))).all())
    else:
        whole = False
    if whole:
        # The whole outline in view (the usual case): every side over its full length.
        any_vis = _ALL_SIDES
        s_lo, s_hi = _S_LO, _S_HI
        d = cpx[_NEXT12] - cpx
        len_px = 0.84 * np.sqrt(np.einsum('ij,ij->i', d, d))
    else:
        # Where each side is in view: a coarse pass over its base points. Profiles are then
        # spread over the part in view only (in the final metres most of a side is outside).
        nc = 33
        s_coarse = np.linspace(0.08, 0.92, nc)
        cb = (corners[:, None, :] + s_coarse[None, :, None] * seg[:, None, :]) @ Rt \
            + translation
        zc = cb[..., 2]
        front_c = zc > 1e-3
        cpx = camera.normalized_to_pixels((cb[..., :2] / np.where(front_c, zc, 1.0)[..., None])
                                          .reshape(-1, 2)).reshape(12, nc, 2)
        vis = front_c & (cpx[..., 0] >= m) & (cpx[..., 0] <= w - 1 - m) \
            & (cpx[..., 1] >= m) & (cpx[..., 1] <= h - 1 - m)
        any_vis = vis.any(axis=1)
        first = np.argmax(vis, axis=1)
        last = nc - 1 - np.argmax(vis[:, ::-1], axis=1)
        s_lo = s_coarse[np.maximum(first - 1, 0)]
        s_hi = s_coarse[np.minimum(last + 1, nc - 1)]
        k12 = np.arange(12)
        len_px = np.hypot(*(cpx[k12, last] - cpx[k12, first]).T)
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
    e_in, span = ends[:P], ends[P:] - ends[:P]
    map_x = e_in[:, :1] + _U * span[:, :1]                                  # (P, n)
    map_y = e_in[:, 1:] + _U * span[:, 1:]
    if camera.has_distortion:
        raw = camera.ideal_to_pixels(np.stack([map_x.ravel(), map_y.ravel()], axis=1))
        map_x, map_y = raw[:, 0].reshape(P, _N_PROFILE), raw[:, 1].reshape(P, _N_PROFILE)
    # One lookup for all profiles; a profile leaving the image reads NaN and is not in view.
    vals = cv2.remap(gray, map_x.astype(np.float32), map_y.astype(np.float32), cv2.INTER_LINEAR,
                     borderMode=cv2.BORDER_CONSTANT, borderValue=np.nan)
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
    # Brightness drop from inside to outside (positive at the H's edge), lightly smoothed.
    g = pv[:, :-1] - pv[:, 1:]
    gs = g.copy()
    gs[:, 1:-1] = 0.25 * g[:, :-2] + 0.5 * g[:, 1:-1] + 0.25 * g[:, 2:]
    k = gs[:, 1:-1].argmax(axis=1) + 1
    rr = np.arange(len(sel))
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
    # The edge point, on the profile's line in ideal pixels.
    gi = sel[good]
    edge = e_in[gi] + pos[:, None] * span[gi]
    sides = side[gi]
    return SideEdges(edge, sides, step[good], in_view, np.bincount(sides, minlength=12))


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


# Pose from the measured lines ------------------------------------------------------------------

@dataclass
class TrackedCandidate:
    """The lines measured around a prediction, ready for the pose step.

    ``candidate`` uses the detector's conventions (normalized coordinates); for a partial view
    its unmeasured lines are the predicted ones and carry no weight. ``measured`` says which of
    the 8 lines (A1..A4, B1..B4) were measured; ``span_px`` is the extent of the measured edge
    points.

    The candidate's free lines are its lines (each whole set in view fitted through its
    vanishing point), not per-line fits: from the 4-24 profiles of a side, a leg end's own fit
    is too poor for the paper method's pairwise vanishing points (measured on straight-down
    views at 2.8-6 m: up to 14° orientation error with per-line fits, 0.18° with these).
    """

    candidate: Candidate
    measured: np.ndarray
    partial: bool
    span_px: float
    #: (16, 2) the candidate's grid points, raw pixels.
    grid_px: np.ndarray


def _predicted_lines(marker: HMarker, rotation: np.ndarray, translation: np.ndarray,
                     ) -> tuple[np.ndarray, np.ndarray]:
    """Return the 8 marker lines imaged by a pose, normalized coordinates (4, 3) each.

    The image of the marker line through point P with direction d is the normal of the plane
    through the camera centre and the line: (R P + t) × (R d).
    """
    ex, ey = rotation[:, 0], rotation[:, 1]
    la = np.cross(marker.line_y[:, None] * ey + translation, ex)
    lb = np.cross(marker.line_x[:, None] * ex + translation, ey)
    la /= np.linalg.norm(la[:, :2], axis=1, keepdims=True)
    lb /= np.linalg.norm(lb[:, :2], axis=1, keepdims=True)
    return la, lb


def lines_from_prediction(gray: np.ndarray, camera: Camera, marker: HMarker,
                          rotation: np.ndarray, translation: np.ndarray, polarity: str,
                          min_contrast: float, cfg: TrackingConfig,
                          ) -> TrackedCandidate | str:
    """Measure the H's lines around a predicted pose; the candidate, or why it failed."""
    edges = measure_sides(gray, camera, marker, rotation, translation, polarity, min_contrast,
                          cfg.capture_px)
    visible = edges.in_view >= cfg.min_profiles_in_view
    if not visible.any():
        return 'tracking: the predicted H is out of view'
    support = edges.found[visible] / edges.in_view[visible]
    if support.min() < cfg.min_side_support:
        worst = int(np.flatnonzero(visible)[np.argmin(support)])
        return (f'tracking: predicted side {worst} shows its edge on {support.min():.0%} of '
                f'its profiles (wrong or lost association)')
    # Edge points of the sides in view, labelled by their marker line (0-3: A, 4-7: B).
    all_visible = bool(visible.all())
    if all_visible:
        keep = slice(None)
    else:
        keep = visible[edges.side]
    pts = edges.points[keep]
    lab = SIDE_TO_LINE[edges.side[keep]]
    # Per-line sums of all the points, shared by the free fits and the concurrent ones.
    scatter = grouped_scatter(pts, lab, 8)
    fitted, rms, count, extent = fit_labelled_lines(pts, lab, 8, scatter=scatter)
    measured = (count >= 5) & (extent >= cfg.min_line_extent_px)
    if measured[:4].sum() < 2 or measured[4:].sum() < 2:
        return (f'tracking: too few lines in view to fix the pose '
                f'({" ".join(n for n, m in zip(LINE_NAMES, measured) if m) or "none"})')
    all_measured = bool(measured.all())
    pu = pts if all_measured else pts[measured[lab]]
    span = float((pu.max(axis=0) - pu.min(axis=0)).max())
    contrast = median(edges.steps[keep])
    K = camera.K
    partial = not (all_measured and all_visible)
    # Lines not measured (partial view) stay as predicted and carry no weight.
    lines = np.empty((8, 3))
    if partial:
        lines[:4], lines[4:] = _predicted_lines(marker, rotation, translation)
    if all_measured:
        # Both sets in view: each set's lines through its vanishing point.
        fitted, rms = fit_through_vanishing_point(pts, lab, fitted, count, extent, K, scatter)
    for k0 in (0, 4) if not all_measured else ():
        if measured[k0:k0 + 4].all():
            # A whole set in view: its lines through one vanishing point.
            in_set = (lab >= k0) & (lab < k0 + 4)
            fitted[k0:k0 + 4], rms[k0:k0 + 4] = fit_through_vanishing_point(
                pts[in_set], lab[in_set] - k0, fitted[k0:k0 + 4], count[k0:k0 + 4],
                extent[k0:k0 + 4], K, tuple(x[k0:k0 + 4] for x in scatter))
    if all_measured:
        lines = ideal_lines_to_normalized(fitted, K)
    else:
        lines[measured] = ideal_lines_to_normalized(fitted[measured], K)
    lines_a, lines_b = lines[:4], lines[4:]
    try:
        grid = grid_from_lines(lines_a, lines_b)
    except ArithmeticError:
        return 'tracking: fitted lines do not intersect'
    # As in the full search (the 4 non-corner points re-use the cross-arm lines), unless part
    # of the H is out of view.
    weights = grid_weights(rms[:4], rms[4:], measured[:4], measured[4:], corners_only=not partial)
    # Cross ratios only from a whole grid (partial: NaN, some lines are only predicted).
    cr = grid_cross_ratios(grid, rms[:4], rms[4:]) if not partial else (np.nan, np.nan)
    # The grid in raw pixels once (the outline corners are 12 of its points).
    grid_px = camera.normalized_to_pixels(grid.reshape(16, 2))
    cand = Candidate(lines_a, lines_b, grid, weights, polarity, contrast,
                     float(edges.found[visible].sum() / edges.in_view[visible].sum()), cr,
                     grid_to_corners(grid_px), lines_a, lines_b)
    return TrackedCandidate(cand, measured, partial, span, grid_px)


# The tracker ----------------------------------------------------------------------------------

@dataclass
class _State:
    stamp: float
    rotation: np.ndarray
    translation: np.ndarray


@dataclass(frozen=True)
class TrackOutcome:
    """What one frame of a track gave.

    Attributes:
        detection: the H, or None.
        rejection: why there is none ('' with a detection).
        mode: how the frame was processed: 'full search', 're-verification', 'tracked',
            'tracked (partial)' or 'window search'.
    """

    detection: Detection | None
    rejection: str
    mode: str


@dataclass
class Tracker:
    """Tracking state of one image stream (one camera), and the per-frame policy.

    Use :meth:`process` for every frame of the stream, in order; it falls back to the
    estimator's full search whenever there is nothing to track or tracking fails.
    """

    config: TrackingConfig = field(default_factory=TrackingConfig)
    #: Locks dropped by a re-verification that contradicted them (since construction).
    locks_dropped: int = 0
    _history: list[_State] = field(default_factory=list, init=False, repr=False)
    _verified_stamp: float = field(default=-np.inf, init=False, repr=False)
    _polarity: str = field(default='light', init=False, repr=False)

    def reset(self) -> None:
        """Forget the track (the next frame is searched in full)."""
        self._history.clear()
        self._verified_stamp = -np.inf

    def predict(self, stamp: float) -> tuple[np.ndarray, np.ndarray] | None:
        """Predict the pose at image time ``stamp``, or None without a recent enough prior.

        Constant velocity over the last two estimates, or the last one alone.
        """
        if not self._history:
            return None
        last = self._history[-1]
        dt = stamp - last.stamp
        if not 0.0 <= dt <= self.config.max_prior_age_s:
            return None
        if len(self._history) < 2:
            return last.rotation, last.translation
        prev = self._history[-2]
        dt_prev = last.stamp - prev.stamp
        if dt_prev <= 1e-6 or dt_prev > self.config.max_prior_age_s:
            return last.rotation, last.translation
        a = min(dt / dt_prev, 2.0)
        t = last.translation + a * (last.translation - prev.translation)
        R = exp_so3(a * log_so3(last.rotation @ prev.rotation.T)) @ last.rotation
        if t[2] <= 0:
            return last.rotation, last.translation
        return R, t

    def start(self, rotation: np.ndarray, translation: np.ndarray, stamp: float,
              polarity: str = 'light') -> None:
        """Start a track from a known pose at image time ``stamp`` (e.g. from another sensor).

        The next frames are tracked from it, and the re-verification interval counts from
        ``stamp``: a wrong start is refused by the per-frame checks or dropped by the first
        full search.
        """
        self.reset()
        self._history = [_State(stamp, np.asarray(rotation, float),
                                np.asarray(translation, float))]
        self._polarity = polarity
        self._verified_stamp = stamp

    def _accept(self, det: Detection, stamp: float, mode: str, verified: bool) -> TrackOutcome:
        self._history = (self._history + [_State(stamp, det.rotation, det.position)])[-2:]
        self._polarity = det.polarity
        if verified:
            self._verified_stamp = stamp
        return TrackOutcome(det, '', mode)

    def _lost(self, rejection: str, mode: str) -> TrackOutcome:
        """Forget the track: nothing in this frame, and why."""
        self.reset()
        return TrackOutcome(None, rejection, mode)

    def process(self, estimator: Estimator, gray: np.ndarray, stamp: float,
                reference: np.ndarray | None = None) -> TrackOutcome:
        """Detect the H in one frame (``gray`` from :meth:`Estimator.prepare`).

        Args:
            estimator: the :class:`~helipad_pose.core.estimator.Estimator` of this camera.
            gray: the frame, float32 grey levels.
            stamp: its acquisition time, seconds (orders frames and ages the prior).
            reference: rotation that resolves the 180° symmetry of a full search.
        """
        cfg = self.config
        if self._history and stamp < self._history[-1].stamp:
            self.reset()            # time went backwards (a bag restarted): start afresh
        prediction = self.predict(stamp)
        if prediction is None:
            self.reset()
            return self._full_search(estimator, gray, stamp, reference, 'full search')
        R_p, t_p = prediction
        whole = _fits_frame(estimator.camera, estimator.marker, R_p, t_p, gray.shape)
        searched = None
        if stamp - self._verified_stamp >= cfg.reverify_interval_s:
            searched = self._full_search(estimator, gray, stamp, R_p, 're-verification')
            if searched.detection is not None:
                if not _same_pose(searched.detection, R_p, t_p, estimator.marker):
                    self.locks_dropped += 1
                return searched
            if whole:
                # The whole H should be in view and a full search does not see it: whatever
                # the track follows, it is not trusted any longer.
                self.locks_dropped += 1
                return self._lost('re-verification: no H where the track predicts one '
                                  f'({searched.rejection}); lock dropped', searched.mode)
            # The H is larger than the frame: the full search cannot confirm it. Try again
            # after another interval; until then the per-frame checks decide.
            self._verified_stamp = stamp
        det = track_frame(estimator, gray, R_p, t_p, self._polarity, cfg)
        if isinstance(det, str) and not whole:
            # Part of the H: no full search can take over, so look once more with twice the
            # capture range (a jolt between frames), the same checks.
            det = track_frame(estimator, gray, R_p, t_p, self._polarity,
                              replace(cfg, capture_px=2 * cfg.capture_px))
        if not isinstance(det, str):
            return self._accept(det, stamp, 'tracked (partial)' if det.partial else 'tracked',
                                verified=False)
        reason = det
        if whole:
            found = window_search(estimator, gray, R_p, t_p, cfg)
            if found is not None:
                return self._accept(found, stamp, 'window search', verified=False)
        if searched is None:
            searched = self._full_search(estimator, gray, stamp, R_p, 'full search')
            if searched.detection is not None:
                return searched
        # (A frame re-verified above is not searched twice: that search found nothing.)
        return self._lost(f'{reason}; full search: {searched.rejection}', searched.mode)

    def _full_search(self, estimator: Estimator, gray: np.ndarray, stamp: float,
                     reference: np.ndarray | None, mode: str) -> TrackOutcome:
        # The search of a single frame (Estimator.process): the fine pass (retraces, the
        # narrow-window regions) only when the coarse pass found no H. Searching every
        # retrace of every region as well cost the re-verified frames of a replay 3-5x more.
        found = estimator.search_gray(gray, reference, exhaustive=False)
        if found.best is None:
            return TrackOutcome(None, found.rejection, mode)
        return self._accept(found.best, stamp, mode, verified=True)


def _fits_frame(camera: Camera, marker: HMarker, R: np.ndarray, t: np.ndarray,
                shape: tuple[int, int], margin_px: float = 2.0) -> bool:
    """Tell whether the whole outline of the H, at this pose, lies inside the image."""
    pc = marker.corners @ R.T + t
    if pc[:, 2].min() <= 1e-6:
        return False
    px = camera.project(pc)
    h, w = shape
    return bool(((px >= margin_px) & (px <= (w - 1 - margin_px, h - 1 - margin_px))).all())


def _same_pose(det, R: np.ndarray, t: np.ndarray, marker: HMarker) -> bool:
    """Tell whether a detection is the predicted H (its grid within half a stroke of it).

    Either way round (the 180° symmetry).
    """
    X = marker.grid_points
    a = X @ det.rotation.T + det.position
    b = X @ R.T + t
    tol = 0.5 * min(marker.stroke, marker.crossbar)
    c = X @ HALF_TURN @ R.T + t
    return bool(min(np.abs(a - b).max(), np.abs(a - c).max()) < tol)


def track_frame(estimator, gray: np.ndarray, rotation: np.ndarray, translation: np.ndarray,
                polarity: str, cfg: TrackingConfig):
    """Detect the H around a predicted pose; the detection, or why there is none (a string).

    The pose is refined from the prediction to the measured lines' intersections (the grid
    points of the lines in view); it must reproject them within the estimator's limit and land
    within the capture range of the prediction. When it moved more than half that range, the
    edges are measured again around it (edges near the end of a profile are read from a
    clipped plateau). With the ``paper`` method and the whole H in view, the paper's estimator
    on the candidate's lines (see :class:`TrackedCandidate`) gives the reported pose; a partial
    view always uses the robust fit (the paper's needs all 8 lines).
    """
    out = _track_once(estimator, gray, rotation, translation, polarity, cfg)
    if isinstance(out, str):
        return out
    det, moved = out
    if moved > 0.5 * cfg.capture_px:
        again = _track_once(estimator, gray, det.rotation, det.position, polarity, cfg)
        if not isinstance(again, str):
            det = again[0]
    return det


def _track_once(estimator, gray, rotation, translation, polarity, cfg):
    """Run one pass of :func:`track_frame`: (detection, image motion px) or a reason."""
    cam, marker = estimator.camera, estimator.marker
    tc = lines_from_prediction(gray, cam, marker, rotation, translation, polarity,
                               estimator.config.min_contrast, cfg)
    if isinstance(tc, str):
        return tc
    cand = tc.candidate
    try:
        # From a prediction this close Gauss-Newton converges in two steps (its error squared
        # after the first: 1 % off -> 0.01 %, below the measurement noise).
        est = refine_pose(cand.grid, marker, rotation, translation, (cam.fx, cam.fy),
                          cand.weights, max_iterations=2)
    except DegenerateGeometryError as err:
        return f'tracking: pose: {err}'
    limit = estimator.reprojection_limit(tc.span_px)
    if est.reprojection_rms > limit:
        return (f'tracking: reprojection RMS {est.reprojection_rms:.2f} px > {limit:.2f} px '
                '(wrong or lost association)')
    est.orthogonality_defect_deg = _defect_deg(cand, tc.measured)
    Xc = marker.grid_points @ est.rotation.T + est.translation
    if Xc[:, 2].min() <= 1e-6:
        return 'tracking: part of the H behind the camera'
    if tc.partial:
        grid_px = cam.project(Xc).reshape(4, 4, 2)
    else:
        grid_px = tc.grid_px.reshape(4, 4, 2)
    if not tc.partial:
        # The refined fit passed the estimator's check; the configured method gives the pose
        # (``paper``: its estimator on the candidate's lines, see TrackedCandidate).
        est = estimator.reported_pose(est, cand)
        if isinstance(est, Rejection):
            return f'tracking: {est}'
    det = estimator.make_detection(est, cand, grid_px, tc.span_px, rotation)
    # The answer must be the predicted H, moved by no more than the profiles could see.
    moved = _image_motion(cam, marker, rotation, translation, det.rotation, det.position,
                          gray.shape)
    if moved > 1.5 * cfg.capture_px:
        return f'tracking: the fitted H moved {moved:.1f} px from the prediction'
    det.partial = tc.partial
    det.visible_lines = tuple(n for n, m in zip(LINE_NAMES, tc.measured) if m)
    det.tracked = True
    return det, moved


def _defect_deg(cand: Candidate, measured: np.ndarray) -> float:
    """Orthogonality defect (degrees) of the vanishing directions of the measured lines."""
    # Both sets' lines normalised in one pass (row by row, as vanishing_point_lsq would).
    n_a = int(measured[:4].sum())
    try:
        L = normalise_lines(np.concatenate([cand.lines_a, cand.lines_b])[measured])
        va = vanishing_point_lsq(L[:n_a], normalised=True)
        vb = vanishing_point_lsq(L[n_a:], normalised=True)
    except DegenerateGeometryError:
        return float('nan')
    return orthogonality_defect_deg(va, vb)


def _image_motion(camera: Camera, marker: HMarker, R0, t0, R1, t1, shape) -> float:
    """Return the largest image motion (ideal px) of the grid points in view between poses.

    Either way round (the 180° symmetry).
    """
    X = marker.grid_points
    a = X @ R0.T + t0
    if a[:, 2].min() <= 1e-6:
        return np.inf
    pa = camera.normalized_to_ideal(a[:, :2] / a[:, 2:3])
    h, w = shape
    vis = ((pa >= 0) & (pa < (w, h))).all(axis=1)
    if vis.all() or not vis.any():
        Xv, pav = X, pa
    else:
        Xv, pav = X[vis], pa[vis]
    out = np.inf
    for R in (R1, R1 @ HALF_TURN):      # and the turned answer
        b = Xv @ R.T + t1
        if b[:, 2].min() <= 1e-6:
            continue
        d = pav - camera.normalized_to_ideal(b[:, :2] / b[:, 2:3])
        out = min(out, math.sqrt(float(np.einsum('ij,ij->i', d, d).max())))
    return out


def window_search(estimator, gray: np.ndarray, rotation: np.ndarray, translation: np.ndarray,
                  cfg: TrackingConfig):
    """Run the full search on a window around the predicted H only; the detection or None."""
    cam = estimator.camera
    px = cam.project(estimator.marker.corners @ rotation.T + translation)
    lo, hi = px.min(axis=0), px.max(axis=0)
    m = cfg.window_margin * float(np.max(hi - lo)) + 8.0
    h, w = gray.shape
    x0, y0 = int(max(lo[0] - m, 0)), int(max(lo[1] - m, 0))
    x1, y1 = int(min(hi[0] + m + 1, w)), int(min(hi[1] + m + 1, h))
    if (x1 - x0) * (y1 - y0) > 0.6 * w * h:
        return None                     # as costly as the full search, which follows
    found = find_candidates(gray, cam, estimator.marker, estimator.config, None,
                            lambda c: estimator.verify(c, rotation), roi=(x0, y0, x1, y1))
    if not found:
        return None
    found.sort(key=lambda d: -d.score)
    return found[0]
