# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""The normal distribution's functions the blurred H is made of, vectorized without scipy."""

from __future__ import annotations

import numpy as np


_SQRT_HALF = np.sqrt(0.5)
_INV_SQRT_2PI = 1.0 / np.sqrt(2.0 * np.pi)

#: Gauss-Legendre nodes for the corner integral: 4 give it to 2e-5 for |ρ| <= 0.9.
_GL_NODES, _GL_WEIGHTS = np.polynomial.legendre.leggauss(4)


def corner_nodes(rho: np.ndarray) -> tuple[np.ndarray, ...]:
    """Return what :func:`corner_term` needs of the correlations ``rho`` alone.

    (asin ρ, the quadrature's sin θ (K, 4), 1 / (2 cos² θ) there, √(1 - ρ²)).
    """
    top = np.arcsin(rho)
    s = np.sin(0.5 * top[:, None] * (1.0 + _GL_NODES[None, :]))
    return top, s, 0.5 / (1.0 - s * s), np.sqrt(1.0 - rho * rho)


def corner_term(x: np.ndarray, y: np.ndarray, rho: np.ndarray,
                cdf_x: np.ndarray | None = None, cdf_y: np.ndarray | None = None,
                pdf_x: np.ndarray | None = None, pdf_y: np.ndarray | None = None,
                nodes: tuple[np.ndarray, ...] | None = None
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Return T = Φ2(x, y; ρ) - Φ(x) Φ(y) and its derivatives by x and y.

    T = (1/2π) ∫_0^asin ρ exp(-(x² + y² - 2 x y sin θ) / (2 cos² θ)) dθ (Sheppard), by
    4-point Gauss-Legendre; ∂Φ2/∂x = φ(x) Φ((y - ρ x) / √(1 - ρ²)). ``cdf_x``, ``cdf_y``,
    ``pdf_x``, ``pdf_y``: Φ and φ of x and y when already known; ``nodes``:
    :func:`corner_nodes` of ``rho``, when known.
    """
    top, s, half_inv, c = corner_nodes(rho) if nodes is None else nodes
    xy, r2 = (x * y)[:, None], (x * x + y * y)[:, None]
    quad = np.exp((2.0 * xy * s - r2) * half_inv)
    T = (0.25 / np.pi) * top * (quad @ _GL_WEIGHTS)
    cdf_x = normal_cdf(x) if cdf_x is None else cdf_x
    cdf_y = normal_cdf(y) if cdf_y is None else cdf_y
    pdf_x = normal_pdf(x) if pdf_x is None else pdf_x
    pdf_y = normal_pdf(y) if pdf_y is None else pdf_y
    cond = normal_cdf(np.concatenate([(y - rho * x) / c, (x - rho * y) / c]))
    K = len(x)
    return T, pdf_x * (cond[:K] - cdf_y), pdf_y * (cond[K:] - cdf_x)


def normal_cdf(z: np.ndarray) -> np.ndarray:
    """Φ(z), the standard normal CDF, to 1.5e-7 (Abramowitz & Stegun 7.1.26 for erf)."""
    a = np.abs(z) * _SQRT_HALF
    k = 1.0 / (1.0 + 0.3275911 * a)
    poly = k * (0.254829592 + k * (-0.284496736 + k * (1.421413741 + k * (-1.453152027
                                                                          + k * 1.061405429))))
    half_tail = 0.5 * poly * np.exp(-a * a)          # 0.5 (1 - erf(|z| / √2))
    return np.where(z >= 0, 1.0 - half_tail, half_tail)


def normal_cdf_pdf(z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Return Φ(z) (as :func:`normal_cdf`) and φ(z), which share their exponential."""
    a = np.abs(z) * _SQRT_HALF
    k = 1.0 / (1.0 + 0.3275911 * a)
    poly = k * (0.254829592 + k * (-0.284496736 + k * (1.421413741 + k * (-1.453152027
                                                                          + k * 1.061405429))))
    gauss = np.exp(-a * a)                            # exp(-z² / 2)
    half_tail = 0.5 * poly * gauss
    return np.where(z >= 0, 1.0 - half_tail, half_tail), _INV_SQRT_2PI * gauss


def normal_pdf(z: np.ndarray) -> np.ndarray:
    """φ(z), the standard normal density."""
    return _INV_SQRT_2PI * np.exp(-0.5 * z * z)
