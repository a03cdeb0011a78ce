# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""Effects in the camera: motion blur, rolling shutter, legs before the lens, the sensor.

They act on the raw (distorted) image in linear light, in the order light takes: the image
moves during the exposure (a line PSF) while the rows are read one after another (rolling
shutter); the vehicle's legs, fixed to the camera, are in front of the lens (defocused, and
neither blurred by the motion nor wobbling); the optics blur; the sensor scales the light by
the exposure, spills charge above full scale into the neighbours, adds shot and read noise
and clips; the tone curve (sRGB) makes the grey levels.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from .effects import Effects, Legs, MotionBlur, RollingShutter, Sensor
from ..core.tone import linear_to_srgb, srgb_to_linear


def srgb_decode(v: np.ndarray) -> np.ndarray:
    """Return linear light from sRGB-encoded values (0-1 scale), float32."""
    return srgb_to_linear(np.asarray(v, np.float32))


def srgb_encode(lin: np.ndarray) -> np.ndarray:
    """Return the sRGB tone curve of linear light (0-1 scale; negatives kept linear), float32."""
    return linear_to_srgb(np.asarray(lin, np.float32))


def line_psf(length_px: float, angle: float) -> np.ndarray:
    """Return the PSF of a uniform motion: a box along a segment, antialiased, sum 1.

    Points every 1/8 pixel along the segment (the midpoints of its eighths) are splatted
    bilinearly; the kernel is square, odd-sized and centred (the blur does not move the image).
    """
    half = 0.5 * length_px
    n = 2 * int(math.ceil(half)) + 3
    c = n // 2
    k = np.zeros((n, n), np.float64)
    m = max(2, int(math.ceil(8 * length_px)))
    s = (np.arange(m) + 0.5) * (length_px / m) - half      # midpoints: the box, not longer
    x, y = c + s * math.cos(angle), c + s * math.sin(angle)
    x0, y0 = np.floor(x).astype(int), np.floor(y).astype(int)
    fx, fy = x - x0, y - y0
    for dx, dy, w in ((0, 0, (1 - fx) * (1 - fy)), (1, 0, fx * (1 - fy)),
                      (0, 1, (1 - fx) * fy), (1, 1, fx * fy)):
        np.add.at(k, (y0 + dy, x0 + dx), w)
    return (k / k.sum()).astype(np.float32)


def motion_blur(img: np.ndarray, motion: MotionBlur) -> np.ndarray:
    """Blur by the line PSF of ``motion`` (borders reflected)."""
    if motion.length_px <= 0:
        return img
    return cv2.filter2D(img, -1, line_psf(motion.length_px, motion.angle),
                        borderType=cv2.BORDER_REFLECT)


def row_shifts(rs: RollingShutter, rows: int) -> tuple[np.ndarray, np.ndarray]:
    """Return the (u, v) image shift of each row, pixels."""
    v = np.arange(rows, dtype=np.float64)
    arg = 2 * np.pi * v / rs.period_rows
    return rs.amplitude_px * np.sin(arg + rs.phase), rs.amplitude_v_px * np.sin(arg + rs.phase_v)


def rolling_shutter(img: np.ndarray, rs: RollingShutter) -> np.ndarray:
    """Shift each row by :func:`row_shifts` (what a row sees is where that point was then)."""
    rows, cols = img.shape[:2]
    du, dv = row_shifts(rs, rows)
    uu, vv = np.meshgrid(np.arange(cols, dtype=np.float32), np.arange(rows, dtype=np.float32))
    return cv2.remap(img, uu - du[:, None].astype(np.float32),
                     vv - dv[:, None].astype(np.float32), cv2.INTER_LINEAR,
                     borderMode=cv2.BORDER_REFLECT)


def pillbox(radius_px: float) -> np.ndarray:
    """Return a defocus disk PSF of ``radius_px`` (antialiased edge), sum 1."""
    r = max(radius_px, 0.5)
    n = 2 * int(math.ceil(r)) + 3
    c = n // 2
    yy, xx = np.mgrid[0:n, 0:n] - c
    k = np.clip(r + 0.5 - np.hypot(xx, yy), 0.0, 1.0)
    return (k / k.sum()).astype(np.float32)


_CORNERS = ((0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0))


def _leg_shape(legs: Legs, size: tuple[int, int], uu: np.ndarray, vv: np.ndarray,
               target: np.ndarray, reach: float) -> tuple[np.ndarray, np.ndarray]:
    """Return (alpha, across) of the legs, sharp: coverage and the position across each leg.

    Evaluated at the pixel positions (``uu``, ``vv``) of an image ``size`` = (rows, cols).
    ``across`` runs -1..1 from one side of a leg to the other (for the metallic shading).
    ``reach`` is each leg's length over its corner's distance to ``target`` (pixels).
    """
    rows, cols = size
    alpha = np.zeros(uu.shape, np.float32)
    across = np.zeros(uu.shape, np.float32)
    for corner, turn in zip(legs.corners, legs.angles):
        start = np.array(_CORNERS[corner]) * [cols - 1, rows - 1]
        to_target = target - start
        base = math.atan2(to_target[1], to_target[0]) + turn
        d = np.array([math.cos(base), math.sin(base)])
        length = reach * float(np.linalg.norm(to_target))
        # From a little outside the frame, so the leg enters it at full width.
        start = start - d * legs.width_px
        length += legs.width_px
        along = (uu - start[0]) * d[0] + (vv - start[1]) * d[1]
        side = -(uu - start[0]) * d[1] + (vv - start[1]) * d[0]
        half = 0.5 * legs.width_px * (1.0 - 0.4 * np.clip(along / max(length, 1e-6), 0, 1))
        inside = np.clip(half - np.abs(side) + 0.5, 0, 1) * np.clip(length - along + 0.5, 0, 1) \
            * (along > -legs.width_px)
        # A rounded end: the tube's cap.
        tip = start + d * length
        cap = np.clip(0.5 * legs.width_px * 0.6 - np.hypot(uu - tip[0], vv - tip[1]) + 0.5,
                      0, 1)
        a = np.maximum(inside, cap)
        across = np.where(a > alpha, np.clip(side / np.maximum(half, 1e-3), -1, 1), across)
        alpha = np.maximum(alpha, a)
    return alpha, across


def add_legs(lin: np.ndarray, legs: Legs, h_mask: np.ndarray,
             target: np.ndarray) -> tuple[np.ndarray, float]:
    """Composite the legs over a linear image; return it and the share of the H they cover.

    The legs' length is solved (bisection) so that, defocused, they cover
    ``legs.h_fraction`` of ``h_mask`` (the H's coverage in this image, 0-1), evaluated on the
    H's bounding box only; the share returned is that of the legs as composited.
    """
    shape = lin.shape[:2]
    psf = pillbox(legs.defocus_px) if legs.defocus_px > 0 else None
    rows, cols = np.nonzero(h_mask > 0)
    pad = psf.shape[0] if psf is not None else 1
    if len(rows):
        r0, r1 = max(rows.min() - pad, 0), min(rows.max() + pad + 1, shape[0])
        c0, c1 = max(cols.min() - pad, 0), min(cols.max() + pad + 1, shape[1])
    else:
        r0, r1, c0, c1 = 0, 1, 0, 1
    cv, cu = np.mgrid[r0:r1, c0:c1].astype(np.float32)
    h_box = h_mask[r0:r1, c0:c1]
    total = max(float(h_box.sum()), 1e-9)

    def cover(reach: float) -> float:
        alpha = _leg_shape(legs, shape, cu, cv, target, reach)[0]
        if psf is not None:
            alpha = cv2.filter2D(alpha, -1, psf, borderType=cv2.BORDER_REPLICATE)
        return float((alpha * h_box).sum()) / total

    lo, hi = 0.0, 2.0
    if legs.h_fraction <= 0:
        hi = 0.0
    elif cover(hi) > legs.h_fraction:
        for _ in range(16):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if cover(mid) < legs.h_fraction else (lo, mid)
    vv, uu = np.mgrid[0:shape[0], 0:shape[1]].astype(np.float32)
    alpha, across = _leg_shape(legs, shape, uu, vv, target, hi)
    total = max(float(h_mask.sum()), 1e-9)
    if legs.style == 'metallic':
        # A lit tube: Lambert across its width and a specular stripe off its axis.
        radiance = legs.radiance * (0.35 + 0.65 * np.sqrt(1 - across ** 2)) \
            + 3.0 * legs.radiance * np.exp(-((across - 0.35) / 0.12) ** 2)
    else:
        radiance = np.full(shape, legs.radiance, np.float32)
    if psf is not None:
        # Premultiplied: the defocused leg is the blur of its radiance times its coverage.
        premult = cv2.filter2D(alpha * radiance, -1, psf, borderType=cv2.BORDER_REPLICATE)
        alpha = cv2.filter2D(alpha, -1, psf, borderType=cv2.BORDER_REPLICATE)
    else:
        premult = alpha * radiance
    out = lin * (1.0 - alpha[..., None] if lin.ndim == 3 else 1.0 - alpha) + (
        premult[..., None] if lin.ndim == 3 else premult)
    return out.astype(np.float32), float((alpha * h_mask).sum()) / total


def expose(lin: np.ndarray, sensor: Sensor, rng: np.random.Generator,
           ) -> tuple[np.ndarray, np.ndarray]:
    """Return the sensor's linear output (0-1) and where it clipped (bool, any channel).

    The exposure scales the light; the charge above full scale spills by a Gaussian of
    ``bloom_sigma_px``; shot noise (Poisson in electrons) and read noise (Gaussian) follow;
    the output clips at full scale.
    """
    x = lin * np.float32(sensor.exposure)
    if sensor.bloom > 0:
        excess = np.maximum(x - 1.0, 0.0)
        spill = cv2.GaussianBlur(excess, (0, 0), sensor.bloom_sigma_px)
        x = np.minimum(x, 1.0) + sensor.bloom * spill
    if sensor.full_well_e is not None:
        e = np.clip(x, 0.0, 1.0) * sensor.full_well_e
        e = rng.poisson(e).astype(np.float32)
        if sensor.read_noise_e > 0:
            e += rng.normal(0.0, sensor.read_noise_e, e.shape).astype(np.float32)
        x = e / np.float32(sensor.full_well_e)
    clipped = x >= 1.0
    return np.clip(x, 0.0, 1.0).astype(np.float32), clipped


def camera_stage(lin: np.ndarray, effects: Effects, blur_sigma: float, h_mask: np.ndarray,
                 h_centre: np.ndarray,
                 rng: np.random.Generator) -> tuple[np.ndarray, dict[str, float]]:
    """Apply the camera's effects to the raw linear image; return it (0-1) and measurements.

    ``h_mask`` is the H's coverage in the raw image (where it is, or would be in a negative),
    ``h_centre`` its centre there, pixels. Measurements: ``legs_h`` (share of the H the legs
    cover), ``h_clipped`` (share of the H's pixels clipped), ``clipped`` (of the whole image).
    """
    measured: dict[str, float] = {}
    if effects.motion is not None:
        lin = motion_blur(lin, effects.motion)
    if effects.rolling_shutter is not None:
        lin = rolling_shutter(lin, effects.rolling_shutter)
    if effects.legs is not None:
        lin, measured['legs_h'] = add_legs(lin, effects.legs, h_mask, h_centre)
    if blur_sigma > 0:
        lin = cv2.GaussianBlur(lin, (0, 0), blur_sigma)
    sensor = effects.sensor or Sensor()
    lin, clipped = expose(lin, sensor, rng)
    white = clipped.all(axis=-1) if clipped.ndim == 3 else clipped
    measured['clipped'] = float(white.mean())
    h = h_mask > 0.5
    measured['h_clipped'] = float(white[h].mean()) if h.any() else 0.0
    return lin, measured
