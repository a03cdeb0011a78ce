# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""Which pixels a photometric fit reads, their normalized coordinates, and the image's noise.

The fit reads a band of raw-image pixels around the projected H edges (never the whole frame),
subsampled on a regular lattice when the H is large, only pixels in view, the clipped ones
flagged (:func:`select_band`). Each pixel is undistorted once: a lattice of exactly undistorted
points per camera (every :data:`LATTICE_STEP_PX` pixels), bilinear interpolation between them,
then a Newton step on the forward distortion, which also gives the distortion's derivative at
the pixel (the model's ``J_n``).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
import math

import cv2
import numpy as np

from .model import DILATION_SIGN, HModel, Pixels
from .results import PhotometricError
from ..camera import Camera
from ..marker import HMarker


#: Spacing of the exactly undistorted lattice the per-pixel undistortion starts from, pixels.
LATTICE_STEP_PX = 8

#: The pixels in a ring this wide beyond the band are kept for the noise (at most
#: _QUIET_MAX of them): the 5x5 boxes of :func:`noise_sigma` around them miss the band's
#: edges ...
QUIET_RING_PX = 3.0
_QUIET_MAX = 2000
#: ... when the band is expected to hold fewer pixels than this (a small H).
_QUIET_BELOW = 1500

#: The noise is measured as each pixel's deviation from the mean of the 5x5 pixels around it.
_NOISE_BOX = 5

#: The 20th percentile of |z| for a standard normal z.
_Q20_HALF_NORMAL = 0.2533


class Undistorter:
    """Raw pixels -> normalized coordinates and their derivative, for one camera."""

    def __init__(self, camera: Camera) -> None:
        self.camera = camera
        self._Kinv = np.linalg.inv(camera.K)
        #: (1, 2, 2) d(x, y)/d(u, v) without the lens distortion.
        self.linear_jacobian = self._Kinv[None, :2, :2].copy()
        self._lattice = None
        w, h = max(camera.width, 1), max(camera.height, 1)
        border = np.array([[0, 0], [w - 1, 0], [0, h - 1], [w - 1, h - 1], [w / 2, 0],
                           [w / 2, h - 1], [0, h / 2], [w - 1, h / 2]], dtype=float)
        if camera.has_distortion:
            step = LATTICE_STEP_PX
            self._us = np.arange(0, w + step, step, dtype=float)
            self._vs = np.arange(0, h + step, step, dtype=float)
            uu, vv = np.meshgrid(self._us, self._vs)
            xy = camera.pixels_to_normalized(np.column_stack([uu.ravel(), vv.ravel()]))
            self._lattice = xy.reshape(len(self._vs), len(self._us), 2)
            seen = xy
        else:
            seen = self._linear(border)
        # Normalized points beyond this box (the image's, widened by a quarter) cannot be in
        # view: a lens model is only trusted there.
        lo, hi = seen.min(axis=0), seen.max(axis=0)
        self.domain = (lo - 0.25 * (hi - lo), hi + 0.25 * (hi - lo))

    def approximate(self, uv: np.ndarray) -> np.ndarray:
        """(N, 2) normalized coordinates to about 0.01 px (enough to choose pixels)."""
        if self._lattice is None:
            return self._linear(uv)
        step = LATTICE_STEP_PX
        fu = np.clip(uv[:, 0] / step, 0, len(self._us) - 1.000001)
        fv = np.clip(uv[:, 1] / step, 0, len(self._vs) - 1.000001)
        iu, iv = fu.astype(int), fv.astype(int)
        au, av = (fu - iu)[:, None], (fv - iv)[:, None]
        lat = self._lattice
        top = lat[iv, iu] * (1 - au) + lat[iv, iu + 1] * au
        bottom = lat[iv + 1, iu] * (1 - au) + lat[iv + 1, iu + 1] * au
        return top * (1 - av) + bottom * av

    def exact(self, uv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Return (N, 2) normalized coordinates and (N|1, 2, 2) d(x, y)/d(u, v) at ``uv``."""
        Kinv = self._Kinv
        if self._lattice is None:
            return self._linear(uv), Kinv[None, :2, :2].copy()
        target = uv @ Kinv[:2, :2].T + Kinv[:2, 2]          # distorted normalized coordinates
        xy = self.approximate(uv)
        # One Newton step from within 0.01 px leaves 1e-8 px (the error squares); the same
        # derivative, 0.01 px away, is exact to 1e-5 relative for the model's J_n.
        jd_inv = _inverse_2x2(self._distortion_jacobian(xy))
        xy = xy - np.einsum('nij,nj->ni', jd_inv, self.camera.distort(xy) - target)
        # d(x, y)/d(u, v) = (d distort / d xy)⁻¹ K⁻¹ (the 2x2 block of K⁻¹).
        return xy, jd_inv @ Kinv[:2, :2]

    def _linear(self, uv: np.ndarray) -> np.ndarray:
        Kinv = self._Kinv
        return uv @ Kinv[:2, :2].T + Kinv[:2, 2]

    def _distortion_jacobian(self, xy: np.ndarray) -> np.ndarray:
        """(N, 2, 2) d distort / d(x, y) by central differences (the model is a polynomial)."""
        h = 1e-6
        out = np.empty((len(xy), 2, 2))
        for j in range(2):
            d = np.zeros(2)
            d[j] = h
            out[:, :, j] = (self.camera.distort(xy + d) - self.camera.distort(xy - d)) / (2 * h)
        return out


def _inverse_2x2(m: np.ndarray) -> np.ndarray:
    """(N, 2, 2) inverses of (N, 2, 2) matrices, in closed form."""
    det = m[:, 0, 0] * m[:, 1, 1] - m[:, 0, 1] * m[:, 1, 0]
    out = np.empty_like(m)
    out[:, 0, 0] = m[:, 1, 1]
    out[:, 0, 1] = -m[:, 0, 1]
    out[:, 1, 0] = -m[:, 1, 0]
    out[:, 1, 1] = m[:, 0, 0]
    return out / det[:, None, None]


@dataclass(frozen=True)
class Band:
    """The pixels a fit reads and where they came from.

    Attributes:
        pixels: the band's pixels in view (clipped ones flagged, or left out).
        stride: the lattice spacing they were read on, pixels.
        clipped_fraction: fraction of the band's pixels in view that are clipped.
        centre, extent: their mean position and the diagonal of their bounding box, pixels.
        quiet_uv: (M, 2) lattice pixels beyond the band (the H's interior and a ring around
            it), for the noise.
        reach_px, core_px: how far it reaches (inside, outside) from the edges it was read
            around, and its densely read core's half width, pixels.
        outline_px: the length of the H outline in view it was read around, pixels.
        ring: (N,) the blurred ring around the H at its pixels, where the fit models one:
            taken once per phase (the ring's gain is fitted, not its place).
    """

    pixels: Pixels
    stride: int
    clipped_fraction: float
    centre: np.ndarray
    extent: float
    quiet_uv: np.ndarray
    reach_px: np.ndarray
    core_px: float
    outline_px: float
    ring: np.ndarray | None = None

    def every(self, k: int) -> 'Band':
        """Return the band with every ``k``-th of its pixels (itself for k <= 1)."""
        if k <= 1:
            return self
        return replace(self, pixels=self.pixels.subset(slice(0, None, k)))


def select_band(model: HModel, undistorter: Undistorter, image: np.ndarray,
                rotation: np.ndarray, translation: np.ndarray, extent_px: np.ndarray,
                core_px: float, final_extent_px: np.ndarray, final_core_px: float,
                max_pixels: int, clip_levels: tuple[float, float], min_pixels: int,
                censor: bool = True, tone_curve: str = 'linear') -> Band:
    """Return the pixels within ``extent_px`` (inside, outside) of the projected H edges.

    In view; those at or beyond ``clip_levels`` = (black, saturation) flagged as clipped
    (``censor``) or left out. Within ``core_px`` of an edge, where a blurred edge's slope
    (and nearly all the pose's information) is, every pixel of a lattice is read; beyond
    it, every other one in both directions. The lattice's stride keeps a band
    ``final_extent_px`` wide with a core of ``final_core_px`` under ``max_pixels`` pixels.
    The projected outline drawn thick on the lattice picks the pixels to classify exactly
    (:func:`_classify`), so the cost follows the band, not the H's box.

    Raises:
        PhotometricError: no band pixel in view, or fewer than ``min_pixels`` unclipped.
    """
    h, w = image.shape
    sides = outline_sides(model.marker, undistorter, rotation, translation)
    in_view = _length_in_view(sides, w, h)
    if not in_view > 0:
        raise PhotometricError('out_of_view', 'no part of the H outline is in the image')
    stride, expected = band_stride(in_view, final_extent_px, final_core_px, max_pixels)
    # A small H's band has too few flat pixels for the noise: read a ring beyond it too.
    reach = float(extent_px.max()) + 1.0 + (QUIET_RING_PX if expected < _QUIET_BELOW else 0.0)
    grid = _near_outline(sides, stride, reach, w, h)
    in_band, quiet, line_px = _classify(model, undistorter, rotation, translation, grid,
                                        extent_px)
    uv = grid[in_band & ((line_px <= core_px) | _sparse(grid, stride))]
    if len(uv) == 0:
        raise PhotometricError('too_few_pixels', 'no pixel near the H edges (an H too small)')
    values = image[uv[:, 1].astype(int), uv[:, 0].astype(int)]
    clip = np.where(values >= clip_levels[1], 1, np.where(values <= clip_levels[0], -1, 0))
    clipped = clip != 0
    if np.count_nonzero(~clipped) < min_pixels:
        raise PhotometricError('too_few_pixels', f'{np.count_nonzero(~clipped)} unclipped '
                               f'pixels near the H edges in view (need {min_pixels})')
    if not censor:
        uv, clip = uv[~clipped], clip[~clipped]
    quiet_uv = grid[quiet]
    if len(quiet_uv) > _QUIET_MAX:
        quiet_uv = quiet_uv[np.linspace(0, len(quiet_uv) - 1, _QUIET_MAX).astype(int)]
    return Band(read_pixels(image, uv, undistorter, clip.astype(np.int8), tone_curve), stride,
                float(clipped.mean()), uv.mean(axis=0),
                float(np.hypot(*np.ptp(uv, axis=0))) or 1.0, quiet_uv,
                np.asarray(extent_px, dtype=float), float(core_px), in_view)


def _length_in_view(sides: list[np.ndarray], width: int, height: int) -> float:
    """Return the length of the polylines inside the image, pixels (to an eighth of a segment).

    Each segment cut in eight; the pieces with both ends in the image count.
    """
    if not sides:
        return 0.0
    a = np.concatenate([p[:-1] for p in sides])
    b = np.concatenate([p[1:] for p in sides])
    f = np.linspace(0.0, 1.0, 9)[None, :, None]
    pts = a[:, None, :] + f * (b - a)[:, None, :]                     # (S, 9, 2)
    inside = (pts[..., 0] >= 0) & (pts[..., 0] <= width - 1) & (pts[..., 1] >= 0) \
        & (pts[..., 1] <= height - 1)
    piece = np.hypot(*(b - a).T) / 8.0
    return float(((inside[:, 1:] & inside[:, :-1]).sum(axis=1) * piece).sum())


def band_stride(outline_px: float, extent_px: np.ndarray, core_px: float, max_pixels: int
                ) -> tuple[int, float]:
    """Return the lattice stride that keeps a band under ``max_pixels``, and its pixels.

    For an outline ``outline_px`` long, a band reaching ``extent_px`` (inside, outside) with a
    core of ``core_px`` read densely and the rest on every other lattice point both ways.
    """
    core = 2.0 * core_px
    expected = outline_px * (core + (float(np.sum(extent_px)) - core) / 4.0)
    return max(1, math.ceil(math.sqrt(expected / max_pixels))), expected


def _sparse(uv: np.ndarray, stride: int) -> np.ndarray:
    """Tell the lattice points read beyond the core: every other one in both directions."""
    return ((uv[:, 0] // stride) % 2 == 0) & ((uv[:, 1] // stride) % 2 == 0)


def narrow_band(model: HModel, undistorter: Undistorter, band: Band, rotation: np.ndarray,
                translation: np.ndarray, extent_px: np.ndarray, core_px: float,
                min_pixels: int) -> Band:
    """Return the pixels of ``band`` that :func:`select_band` would read around a new pose.

    The same pixels as a fresh read when the new band lies inside ``band`` (the caller's
    check: its edges moved less than ``band`` reaches beyond the new one) on the same
    lattice; its ``quiet_uv`` stay ``band``'s (beyond the wider band).

    Raises:
        PhotometricError: fewer than ``min_pixels`` unclipped pixels.
    """
    px = band.pixels
    in_band, _, line_px = _classify(model, undistorter, rotation, translation, px.uv,
                                    extent_px, px.xy)
    keep = np.flatnonzero(in_band & ((line_px <= core_px) | _sparse(px.uv, band.stride)))
    sub = px.subset(keep)
    clipped = np.zeros(len(keep), bool) if sub.clip is None else sub.clip != 0
    if len(keep) == 0 or np.count_nonzero(~clipped) < min_pixels:
        raise PhotometricError('too_few_pixels', f'{np.count_nonzero(~clipped)} unclipped '
                               f'pixels near the H edges in view (need {min_pixels})')
    uv = sub.uv
    # Clipped pixels flagged: their share here; left out (not censored): the wider band's.
    share = float(clipped.mean()) if clipped.any() else band.clipped_fraction * (
        np.count_nonzero(px.clip) == 0 if px.clip is not None else 1.0)
    return replace(band, pixels=sub, clipped_fraction=share, ring=None,
                   centre=uv.mean(axis=0), extent=float(np.hypot(*np.ptp(uv, axis=0))) or 1.0,
                   reach_px=np.asarray(extent_px, dtype=float), core_px=float(core_px))


def outline_sides(marker: HMarker, undistorter: Undistorter, rotation: np.ndarray,
                  translation: np.ndarray, samples: int = 64) -> list[np.ndarray]:
    """Return the projected H outline as polylines of raw pixels, one per visible run.

    Each of the 12 sides sampled at ``samples`` points; a point behind the camera or beyond
    the lens model's domain (:attr:`Undistorter.domain`) ends a run (the final metres:
    parts of the H behind the camera or far out of view). Without lens distortion a side
    whose ends both lie in the domain is straight: its two ends are the polyline.
    """
    c = marker.corners
    if not undistorter.camera.has_distortion:
        ends = _in_domain(c @ rotation.T + translation, undistorter)
        if ends is not None:
            return [undistorter.camera.normalized_to_pixels(ends[[k, (k + 1) % 12]])
                    for k in range(12)]
    s = np.linspace(0.0, 1.0, samples)[:, None]
    pts = (c[:, None, :] + s[None] * (np.roll(c, -1, axis=0) - c)[:, None, :]).reshape(-1, 3)
    P = pts @ rotation.T + translation
    z = P[:, 2]
    ok = z > 1e-6
    xy = np.full((len(P), 2), np.inf)
    xy[ok] = P[ok, :2] / z[ok, None]
    lo, hi = undistorter.domain
    ok &= np.all((xy >= lo) & (xy <= hi), axis=1)
    uv = np.full_like(xy, np.nan)
    uv[ok] = undistorter.camera.normalized_to_pixels(xy[ok])
    runs = []
    for k in range(12):
        side = slice(k * samples, (k + 1) * samples)
        good = np.flatnonzero(ok[side])
        if len(good) < 2:
            continue
        # Consecutive samples form a run.
        for run in np.split(good, np.flatnonzero(np.diff(good) > 1) + 1):
            if len(run) >= 2:
                runs.append(uv[side][run])
    return runs


def _in_domain(P: np.ndarray, undistorter: Undistorter) -> np.ndarray | None:
    """Return camera points' normalized coordinates if all are in front and in the domain."""
    if not np.all(P[:, 2] > 1e-6):
        return None
    xy = P[:, :2] / P[:, 2:3]
    lo, hi = undistorter.domain
    return xy if np.all((xy >= lo) & (xy <= hi)) else None


def _near_outline(sides: list[np.ndarray], stride: int, reach_px: float, width: int,
                  height: int) -> np.ndarray:
    """(N, 2) the pixels of the ``stride`` lattice within about ``reach_px`` of the polylines.

    The polylines drawn ``2 reach`` thick on a mask of the lattice over their box.
    """
    allp = np.vstack(sides)
    lo = np.maximum(np.floor((allp.min(axis=0) - reach_px) / stride), 0).astype(int)
    hi = np.minimum(np.ceil((allp.max(axis=0) + reach_px) / stride),
                    [(width - 1) // stride, (height - 1) // stride]).astype(int)
    if np.any(hi < lo):
        return np.zeros((0, 2))
    mask = np.zeros((hi[1] - lo[1] + 1, hi[0] - lo[0] + 1), np.uint8)
    scale = 16.0 / stride        # cv2 draws with 4 fractional bits
    lines = [np.round((p - lo * stride) * scale).astype(np.int32) for p in sides]
    thickness = 2 * math.ceil(reach_px / stride) + 1
    cv2.polylines(mask, lines, False, 1, thickness=thickness, lineType=cv2.LINE_8, shift=4)
    vv, uu = np.nonzero(mask)
    return np.column_stack([(uu + lo[0]) * stride, (vv + lo[1]) * stride]).astype(float)


def _classify(model: HModel, undistorter: Undistorter, rotation: np.ndarray,
              translation: np.ndarray, uv: np.ndarray, extent_px: np.ndarray,
              xy: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Tell which pixels are near an H edge, which beyond, and how far from a line each is.

    Near: within ``extent_px`` (inside, outside) of an edge; beyond: on the marker plane in
    front of the camera but further; the distance to the nearest of the eight lines, pixels
    (approximate geometry). ``xy``: the pixels' normalized coordinates, when known.

    The H dilated by (outside - inside) / 2, its edges ramps (inside + outside) / 2 wide on
    each side (:meth:`HModel.near_edges`).
    """
    if len(uv) == 0:
        return np.zeros(0, bool), np.zeros(0, bool), np.zeros(0)
    if xy is None:
        xy = undistorter.approximate(uv)
    shift = 0.5 * (extent_px[1] - extent_px[0])
    near, in_front, d = model.near_edges(rotation, translation, xy,
                                         undistorter.linear_jacobian,
                                         0.5 * float(extent_px.sum()), shift)
    line_px = np.abs(d - shift * DILATION_SIGN).min(axis=1)
    return near, in_front & ~near, line_px


def read_pixels(image: np.ndarray, uv: np.ndarray, undistorter: Undistorter,
                clip: np.ndarray | None = None, tone_curve: str = 'linear') -> Pixels:
    """Return the pixels at integer positions ``uv`` with their light and geometry.

    ``tone_curve``: the camera's (:data:`~helipad_pose.core.tone.TONE_CURVES`).
    """
    xy, jac = undistorter.exact(uv)
    ui, vi = uv[:, 0].astype(int), uv[:, 1].astype(int)
    return Pixels(uv, xy, jac, image[vi, ui].astype(float), clip, tone_curve)


def clipped_share(image: np.ndarray, uv: np.ndarray, saturation: float) -> float:
    """Return the share of the pixels at or above ``saturation`` in the box around ``uv``.

    ``uv``: (N, 2) raw pixels (e.g. the H's grid projected; those not finite are left out);
    0 for a box out of the image.
    """
    uv = uv[np.all(np.isfinite(uv), axis=1)]
    if len(uv) == 0:
        return 0.0
    h, w = image.shape
    lo = np.clip(np.floor(uv.min(axis=0)).astype(int), 0, [w, h])
    hi = np.clip(np.ceil(uv.max(axis=0)).astype(int) + 1, 0, [w, h])
    box = image[lo[1]:hi[1], lo[0]:hi[0]]
    return float(np.count_nonzero(box >= saturation)) / box.size if box.size else 0.0


def noise_sigma(image: np.ndarray, uv: np.ndarray) -> float:
    """Return the image noise's standard deviation at pixels ``uv``, grey levels.

    Each pixel's deviation from the mean of the 5x5 pixels around it (pixels nearer the image
    border are skipped); the noise is the 20th percentile of their sizes over the one white
    noise would give (0.2533 √(1 - 1/25) σ). Edges, texture and occluders among the pixels
    only make deviations larger, so a low quantile ignores them while they are under about
    three quarters of the pixels (a median would need half). Unlike a finer high-pass
    (Immerkær's 3x3 mask) it still sees noise that JPEG has smoothed (blur 1.5 px, noise 6,
    JPEG 85: 5.6 for 5.7 measured against the noise-free render, where the 3x3 mask says
    2.5). NaN for fewer than 16 pixels.
    """
    h, w = image.shape
    r = _NOISE_BOX // 2
    ui, vi = uv[:, 0].astype(int), uv[:, 1].astype(int)
    keep = (ui >= r) & (ui < w - r) & (vi >= r) & (vi < h - r)
    ui, vi = ui[keep], vi[keep]
    if len(ui) < 16:
        return math.nan
    total = np.zeros(len(ui))
    for dv in range(-r, r + 1):
        for du in range(-r, r + 1):
            total += image[vi + dv, ui + du]
    n = _NOISE_BOX * _NOISE_BOX
    dev = np.abs(image[vi, ui] - total / n)
    return float(np.percentile(dev, 20) / (_Q20_HALF_NORMAL * math.sqrt(1.0 - 1.0 / n)))
