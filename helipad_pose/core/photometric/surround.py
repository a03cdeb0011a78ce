# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""A ring painted around the H (the ICAO touchdown/positioning circle), blurred, as an image.

A small H's band reaches the circle painted around it: at 25 px tall and 1.5 px of blur the
rendered pad's circle lies 2-4 px beyond the leg ends, and its blurred edge, taken for the H's,
makes the H look larger (1.1 % of range nearer, median). With the ring's radii known the fit
explains those pixels by the ring instead, with a gain of its own.

The ring is the annulus r_in <= √(X² + Y²) <= r_out of the marker plane around the H's
centre; blurred, it is Φ(e_in) - Φ(e_out) with e = (ρ - r) / √(∇ρᵀ Σ ∇ρ), ρ the radius of
the pixel's ray on the plane and ∇ρ its gradient in raw pixels (as for the H's lines, locally
straight over a few blur widths).
"""

from __future__ import annotations

import math

import numpy as np

from .gauss import normal_cdf
from .model import eigenvalues_2x2, Pixels
from .terms import plane_inverse


#: The profile is computed within this many blur widths of the ring (beyond: under 1e-9).
_REACH = 6.0


def ring_profile(rotation: np.ndarray, translation: np.ndarray, blur: np.ndarray,
                 pixels: Pixels, radii_m: tuple[float, float]) -> np.ndarray:
    """(N,) the blurred ring's indicator (0..1) at ``pixels``, 0 where the ray misses the plane.

    Args:
        rotation: ``camera_R_marker``.
        translation: ``camera_t_marker``, metres.
        blur: (2, 2) total blur covariance, raw pixels².
        pixels: where to evaluate.
        radii_m: (inner, outer) radius of the ring, metres.
    """
    G = plane_inverse(rotation, translation)
    q = pixels.xy @ G[:, :2].T + G[:, 2]
    front = q[:, 2] > 0
    w = np.where(front, q[:, 2], 1.0)
    X, Y = q[:, 0] / w, q[:, 1] / w
    rho = np.maximum(np.hypot(X, Y), 1e-12)
    inner, outer = radii_m
    # Only pixels within _REACH blur widths of the ring need the profile: a blur width is at
    # most σ z / (f cos θ) metres there (depth z = 1 / q_2, θ the view's angle to the normal,
    # taken at the H's centre and halved for the rest of the view).
    t = np.asarray(translation, dtype=float)
    cos = max(abs(float(rotation[:, 2] @ t)) / float(np.linalg.norm(t)), 0.05) / 2.0
    per_px = float(np.abs(pixels.jac).max()) * 2.0
    sigma = math.sqrt(max(eigenvalues_2x2(blur)[1], 0.0))
    reach = _REACH * sigma * per_px / (cos * float(w[front].min())) if front.any() else 0.0
    near = front & (np.abs(rho - 0.5 * (inner + outer)) < 0.5 * (outer - inner) + reach)
    value = np.zeros(len(q))
    if not near.any():
        return value
    X, Y, rho, w = X[near], Y[near], rho[near], w[near]
    # d(X, Y)/d(x, y) = (G_row[:2] - (X, Y) G_2[:2]) / q_2; then dρ = (X dX + Y dY) / ρ.
    dX = (G[0, :2][None, :] - X[:, None] * G[2, :2][None, :]) / w[:, None]
    dY = (G[1, :2][None, :] - Y[:, None] * G[2, :2][None, :]) / w[:, None]
    grad = (X[:, None] * dX + Y[:, None] * dY) / rho[:, None]          # normalized coords
    jac = pixels.jac if len(pixels.jac) == 1 else pixels.jac[near]
    g = np.einsum('nij,ni->nj', np.broadcast_to(jac, (len(grad), 2, 2)), grad)
    width = np.sqrt(np.einsum('ni,ij,nj->n', g, blur, g))
    value[near] = normal_cdf((rho - inner) / width) - normal_cdf((rho - outer) / width)
    return value
