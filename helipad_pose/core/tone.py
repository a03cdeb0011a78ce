# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""The camera's tone curve: grey levels back to the linear light the optics blurred.

Optics and motion blur the scene's radiance, linear light; the camera then encodes it through
its tone curve (8-bit cameras: sRGB or a gamma near 2.2). A blurred edge in the grey levels is
the tone curve of a blurred step, not a blurred step: bright strokes look wider and dark ones
thinner by a share of the blur, and more across a motion blur than along it. A model of
blurred intensities (:mod:`.photometric`) blurs in light and meets the pixels in grey levels,
its light encoded through the curve (:func:`from_linear`). The one sRGB implementation of the
project (the renderer's camera uses it too). Grey levels on the 0-255 scale, or 0-1 where
named.
"""

from __future__ import annotations

import numpy as np


#: ``linear``: grey levels proportional to the light (raw or linear machine-vision output);
#: ``srgb``: the sRGB curve (IEC 61966-2-1), what most 8-bit cameras deliver.
TONE_CURVES = ('linear', 'srgb')
#: What a configuration may name: a curve, or ``auto``, the default (the photometric fit
#: made in each, the better-fitting judged first: the curve told by the pixels).
TONE_CHOICES = ('auto',) + TONE_CURVES


def _floats(v: np.ndarray) -> np.ndarray:
    """Return ``v`` as floats: float32 stays float32 (the renderer's), others float64."""
    v = np.asarray(v)
    return v if v.dtype.kind == 'f' else v.astype(float)


def _check(curve: str) -> None:
    if curve not in TONE_CURVES:
        raise ValueError(f'tone curve must be one of {TONE_CURVES}, got {curve!r}')


def srgb_to_linear(v: np.ndarray) -> np.ndarray:
    """Return the linear light of sRGB-encoded values ``v`` (0-1 scale)."""
    v = _floats(v)
    return np.where(v <= 0.04045, v / 12.92, ((np.maximum(v, 0.04045) + 0.055) / 1.055) ** 2.4)


def linear_to_srgb(lin: np.ndarray) -> np.ndarray:
    """Return the sRGB encoding of linear light (0-1 scale; negatives kept linear)."""
    lin = _floats(lin)
    return np.where(lin <= 0.0031308, 12.92 * lin,
                    1.055 * np.maximum(lin, 0.0031308) ** (1 / 2.4) - 0.055)


def to_linear(gray: np.ndarray, curve: str) -> np.ndarray:
    """Return the linear light of grey levels (0-255, clipped, on the same scale: 0 and 255 stay).

    ``curve``: one of :data:`TONE_CURVES`.
    """
    if curve == 'linear':
        return np.asarray(gray, float)
    _check(curve)
    return 255.0 * srgb_to_linear(np.clip(np.asarray(gray, float) / 255.0, 0.0, 1.0))


def from_linear(light: np.ndarray, curve: str) -> np.ndarray:
    """Return the grey levels (0-255 scale) the camera makes of linear light ``light``.

    The inverse of :func:`to_linear`, continued beyond both ends (a model's light may
    overshoot them).
    """
    if curve == 'linear':
        return np.asarray(light, float)
    _check(curve)
    return 255.0 * linear_to_srgb(np.asarray(light, float) / 255.0)


def grey_per_light(light: np.ndarray, curve: str) -> np.ndarray | None:
    """Return d(grey level)/d(linear light) at linear light ``light`` (0-255), or None (linear).

    :func:`from_linear`'s derivative: the model's light and its Jacobian are fitted to the
    grey levels through it, where the noise (the sensor's after its tone curve, the
    quantization, JPEG's) is about the same at every level (in linear light it is 2.4 times
    larger on white than on mid grey).
    """
    if curve == 'linear':
        return None
    _check(curve)
    x = np.asarray(light, float) / 255.0
    return np.where(x <= 0.0031308, 12.92,
                    (1.055 / 2.4) * np.maximum(x, 0.0031308) ** (1.0 / 2.4 - 1.0))
