# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""The photometric fit's residuals and robust loss, its noise and scales, its covariance.

Robust loss: Huber (k = 1.345) and Tukey's biweight (c = 4.685) in residual scales, the scale
being the 25th percentile of |r| over the one Gaussian residuals would give (robust while up to
about three quarters of the pixels are outliers).

Covariance of the pose, [x y z rx ry rz] in the camera frame (metres, radians):
``INFLATION · A · s² (Jᵀ W J)⁻¹`` (its pose block) + ``FLOOR_PX² (J_gᵀ J_g)⁻¹``. s² is the
Tukey-weighted residual variance, W the final weights; A the residuals' correlation area
(:func:`correlation_area`): blur, JPEG and model error make neighbouring residuals alike, so
the read pixels are not independent samples. The floor is a grid-point error of FLOOR_PX in
each image coordinate that no pixel count removes (J_g the 16 grid points' Jacobian): edge
positions the renderer or the paint get wrong by a few hundredths of a pixel. INFLATION and
FLOOR_PX are measured on renders (bench/photometric_benchmark.py) so that 3 σ covers the real
errors.
"""

from __future__ import annotations

import math

import numpy as np

from .model import Evaluation
from .pixels import Band, noise_sigma
from .results import PhotometricError
from ..small_solvers import inv, solve
from ..tone import from_linear, to_linear


#: Huber and Tukey constants (95 % efficiency under Gaussian noise), in residual scales.
HUBER_K = 1.345
TUKEY_C = 4.685

#: Calibration of the covariance (see the module docstring), measured on 160 views under
#: each of the issue's two conditions (H 18-320 px, tilt 0-45°, the fits `is_consistent`
#: keeps): with both at 1 and 0, 3 σ covered 57-93 % of the 6-D errors per H size at 40 px
#: and more, the renderer's edges being 0.02 px off (1/8 px coverage steps); the floor alone
#: made it 98-100 % there, but 82-88 % below 40 px under blur 1.5, noise 6 and JPEG 85, where
#: the residuals are correlated beyond the neighbours A sums (JPEG's 8x8 blocks); a factor
#: of 2 more made it 100 % in every bin (rendered at 8 or 32 samples per pixel).
INFLATION = 2.0
FLOOR_PX = 0.05

#: The 25th percentile of |z| for a standard normal z (the residual scale's estimator).
_Q25_HALF_NORMAL = 0.3186

#: Lattice offsets (in samples) over which the residuals' correlation is summed (half-plane).
_NEIGHBOURS = ((1, 0), (0, 1), (1, 1), (1, -1), (2, 0), (0, 2))


def robust_scale(r: np.ndarray) -> float:
    """Return |r|'s 25th percentile over the normal's, at least 0.3 (a grey level's rounding)."""
    if len(r) == 0:
        return 0.3
    k = (len(r) - 1) // 4
    return max(float(np.partition(np.abs(r), k)[k]) / _Q25_HALF_NORMAL, 0.3)


def loss_weights(u: np.ndarray, loss: str) -> np.ndarray:
    """IRLS weights of residuals ``u`` in residual scales (``huber`` or ``tukey``)."""
    a = np.abs(u)
    if loss == 'huber':
        return np.minimum(1.0, HUBER_K / np.maximum(a, 1e-12))
    z = np.clip(1.0 - (a / TUKEY_C) ** 2, 0.0, None)
    return z * z


def loss_cost(u: np.ndarray, loss: str, valid: np.ndarray) -> float:
    """Robust cost Σ ρ(u) over the valid residuals."""
    a = np.abs(u[valid])
    if loss == 'huber':
        return float(np.where(a <= HUBER_K, 0.5 * a * a, HUBER_K * (a - 0.5 * HUBER_K)).sum())
    z = np.clip(1.0 - (a / TUKEY_C) ** 2, 0.0, None)
    return float((TUKEY_C ** 2 / 6.0 * (1.0 - z ** 3)).sum())


def prior_cost(priors: list[tuple[int, float, float]]) -> float:
    """Return Gaussian priors' cost, in :func:`loss_cost`'s units.

    ``priors``: (parameter index, value, σ) of parameters whose prior mean is 0.
    """
    return sum(0.5 * (value / sigma) ** 2 for _, value, sigma in priors)


def add_priors(priors: list[tuple[int, float, float]], scale: float, A: np.ndarray,
               b: np.ndarray) -> None:
    """Add Gaussian priors (mean 0) to the normal equations A Δ = b, in place.

    In grey levels², as the data's JᵀWJ: a pseudo-residual value / σ in residual scales.
    """
    for k, value, sigma in priors:
        weight = (scale / sigma) ** 2
        A[k, k] += weight
        b[k] -= weight * value


def band_noise(img: np.ndarray, band: Band, ev: Evaluation, r: np.ndarray,
               inliers: np.ndarray) -> float:
    """Return the image noise: the band's flat pixels about their level, else around it.

    Flat: where the blurred H is within 1 % of the background's or the H's level (about
    2.3 blur widths from every edge). Their robust scale when at least 30 are inliers; else
    the smaller of :func:`noise_sigma` on the pixels beyond the band and the inliers'
    residual scale.
    """
    flat = ((ev.h < 0.01) | (ev.h > 0.99)) & inliers
    if np.count_nonzero(flat) >= 30:
        return robust_scale(r[flat])
    # Texture near the H raises the one, model error the other: both bound the noise.
    noise = noise_sigma(img, band.quiet_uv) if len(band.quiet_uv) else math.nan
    return min(noise, robust_scale(r[inliers])) if math.isfinite(noise) \
        else robust_scale(r[inliers])


def pose_covariance(A: np.ndarray, r: np.ndarray, w: np.ndarray, band: Band,
                    grid_jacobian: np.ndarray | None
                    ) -> tuple[np.ndarray, float, float] | None:
    """Return the (6, 6) pose covariance, the correlation area and s², or None (A singular).

    Args:
        A: (P, P) the normal matrix Jᵀ W J (with the priors), pose first.
        r: (N,) the residuals, grey levels.
        w: (N,) their final weights.
        band: the pixels they belong to (positions, lattice stride).
        grid_jacobian: (2k, 6) d(ideal px)/d[δt, ω] of the grid points in view, or None.
    """
    A_inv = inv(A)
    if A_inv is None or not np.all(np.isfinite(A_inv)):
        return None
    s2 = float((w * r * r).sum() / max(w.sum() - len(A), 1.0))
    area = correlation_area(band.pixels.uv, r, w > 0, band.stride)
    cov = INFLATION * area * s2 * A_inv[:6, :6]
    Jg = grid_jacobian
    if FLOOR_PX > 0 and Jg is not None and len(Jg) >= 12:
        floor = inv(Jg.T @ Jg)
        if floor is not None:
            cov = cov + FLOOR_PX ** 2 * floor
    return 0.5 * (cov + cov.T), area, s2


def correlation_area(uv: np.ndarray, r: np.ndarray, inliers: np.ndarray,
                     stride: int) -> float:
    """Return 1 + 2 Σ ρ(δ): samples per independent residual (at least 1).

    ρ(δ) is the correlation of the inlier residuals at lattice offset δ (:data:`_NEIGHBOURS`),
    over the pairs of samples both read (offsets with fewer than 20 pairs are left out).
    """
    ij = np.round(uv / stride).astype(int)
    ij -= ij.min(axis=0) - 2
    index = np.full(tuple(ij.max(axis=0) + 3)[::-1], -1)
    keep = np.flatnonzero(inliers)
    index[ij[keep, 1], ij[keep, 0]] = keep
    total = 0.0
    for du, dv in _NEIGHBOURS:
        other = index[ij[keep, 1] + dv, ij[keep, 0] + du]
        pair = other >= 0
        a, b = r[keep[pair]], r[other[pair]]
        if len(a) < 20:
            continue
        denom = math.sqrt(float(a @ a) * float(b @ b))
        if denom > 0:
            total += float(a @ b) / denom
    return max(1.0 + 2.0 * total, 1.0)


def residuals(band: Band, ev: Evaluation, f: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Return image minus model ``f``, which of them count, and which are plain (unclipped).

    In grey levels: the model's light ``f`` through the camera's tone curve (:class:`.Pixels`).

    A pixel clipped at the saturation (black level) says only that the image is at least
    (at most) that bright there: its residual is one-sided, zero while the model agrees. It
    counts while the model disagrees; a pixel whose ray misses the plane never counts.
    """
    r = band.pixels.values - from_linear(f, band.pixels.tone)
    clip = band.pixels.clip
    if clip is None or not clip.any():
        return r, ev.in_front, ev.in_front
    r = np.where(clip > 0, np.maximum(r, 0.0), np.where(clip < 0, np.minimum(r, 0.0), r))
    plain = ev.in_front & (clip == 0)
    return r, plain | (ev.in_front & (r != 0.0)), plain


def initial_photometry(ev: Evaluation, band: Band) -> np.ndarray:
    """Return [gain, offset] by least squares of the pixels on the start's H model.

    With the ring's gain too where enough pixels see the ring.

    Raises:
        PhotometricError: the band does not see both the H and its background, or the
            pixels are the same on both (no contrast at all).
    """
    use = ev.in_front if band.pixels.clip is None else ev.in_front & (band.pixels.clip == 0)
    h = ev.h[use]
    y = to_linear(band.pixels.values[use], band.pixels.tone)
    columns = [h, np.ones(len(h))]
    if ev.ring is not None and np.count_nonzero(ev.ring[use] > 0.1) >= 10:
        columns.append(ev.ring[use])
    A = np.column_stack(columns)
    sol = solve(A.T @ A, A.T @ y)
    if sol is None or not np.all(np.isfinite(sol)):
        raise PhotometricError('singular', 'the band does not see both the H and its '
                               'background')
    if abs(sol[0]) < 1.0:
        raise PhotometricError('no_contrast', f'H contrast {sol[0]:.2f} grey levels')
    return sol
