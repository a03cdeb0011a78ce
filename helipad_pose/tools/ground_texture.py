# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""The renderer's ground: tileable textures (grass, asphalt, smooth, flat) drawn from a seed.

Drawing one costs a quarter of a 640x480 frame, and a flight or a benchmark renders every frame
on the same ground from the same seed: the last few are kept with the generator's state after
them, so a cached texture leaves the generator where drawing it would (the render that follows
draws the same numbers).
"""

from __future__ import annotations

import threading

import cv2
import numpy as np


#: Textures of the last few (kind, size, generator state) asked for, with the state after
#: drawing them: a flight renders every frame on the same ground (a quarter of its time).
_TEXTURE_CACHE: dict[tuple, tuple[np.ndarray, dict]] = {}
_TEXTURE_LOCK = threading.Lock()


def ground_texture(kind: str, rng: np.random.Generator, size: int = 512) -> np.ndarray:
    """Return a tileable grey/colour ground texture (BGR float32, 0-255, read-only).

    ``rng`` ends where drawing the texture leaves it, cached or not.
    """
    if kind == 'flat':
        return np.full((size, size, 3), (70, 110, 80), np.float32)
    key = (kind, size, repr(rng.bit_generator.state))
    with _TEXTURE_LOCK:
        cached = _TEXTURE_CACHE.get(key)
    if cached is not None:
        rng.bit_generator.state = cached[1]
        return cached[0]
    tex = _draw_texture(kind, rng, size)
    tex.setflags(write=False)
    with _TEXTURE_LOCK:
        if len(_TEXTURE_CACHE) >= 4:
            _TEXTURE_CACHE.pop(next(iter(_TEXTURE_CACHE)))
        _TEXTURE_CACHE[key] = (tex, rng.bit_generator.state)
    return tex


def _draw_texture(kind: str, rng: np.random.Generator, size: int) -> np.ndarray:
    """Draw the texture: value noise in three octaves plus grain (BGR float32, 0-255)."""
    base = (60, 120, 70) if kind == 'grass' else (95, 95, 100)
    tex = np.zeros((size, size), np.float32)
    octaves = (((8, 40.0), (32, 22.0), (128, 12.0)) if kind != 'smooth'
               else ((8, 30.0), (32, 10.0)))
    for octave, amp in octaves:
        coarse = rng.normal(0, 1, (octave, octave)).astype(np.float32)
        tiled = np.tile(coarse, (3, 3))
        up = cv2.resize(tiled, (3 * size, 3 * size), interpolation=cv2.INTER_CUBIC)
        tex += amp * up[size:2 * size, size:2 * size]
    if kind != 'smooth':  # fine grain (and a texture that compresses poorly)
        tex += rng.normal(0, 6.0, (size, size)).astype(np.float32)
    out = np.empty((size, size, 3), np.float32)
    for c in range(3):
        out[..., c] = base[c] + tex * (1.0 if kind == 'asphalt' else (0.6 + 0.3 * c))
    return np.clip(out, 0, 255)
