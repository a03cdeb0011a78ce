# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""Whether the H in the image has the configured marking's proportions.

A fit of the wrong marking can look right: a helideck H (4.0 x 3.0 m, 0.75 m strokes) seen
at 45-70 px under blur fits the ICAO H's model (3.0 x 1.8 m, 0.4 m strokes) at χ²/dof 3 once
the model's dilation widens its strokes, with the range 37 % short. A dilation (a tone curve's
or clipping's shift of blurred edges, bloom, ink spread) moves every side of the H by the
same pixels, and the range scales them all: neither changes a ratio of *differences* of its
sizes, ``(width - stroke) / (height - crossbar)`` and ``(stroke - crossbar) / (height -
crossbar)`` (each difference of two image lengths cancels the dilation, the ratio the range).
The fit measures them (:func:`measure_proportions`): one Gauss-Newton step from its minimum
with the width, stroke and cross-arm thickness free as well (the height fixed; the direction
that only trades them for a dilation and a range, which the image cannot tell, left out),
linearized, at no cost but the derivatives. The step finds a third to two thirds of a wrong
marking's difference (a fit at free proportions, tried, wandered: the step is large and the
sizes couple with the pose, the blur and the photometry), so the verdict
(:meth:`ProportionCheck.mismatch`) asks for a change of the ratios that is material, with a
linearized Δχ² that is significant. ICAO: 0.538 and 0; helideck: 0.692 and 0.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..marker import HMarker


#: d(line coordinates)/d(width, stroke, crossbar) at a fixed height: B1..B4 = (-w/2,
#: -w/2 + s, w/2 - s, w/2), A1..A4 = (-h/2, -c/2, c/2, h/2).
LINES_BY_SHAPE = np.array([[-0.5, 0, 0], [-0.5, 1, 0], [0.5, -1, 0], [0.5, 0, 0],
                           [0, 0, 0], [0, 0, -0.5], [0, 0, 0.5], [0, 0, 0]])

#: A wrong marking moves the ratios by more than this, with a Δχ² of more than SIGNIFICANT
#: (see :meth:`ProportionCheck.mismatch`).
MATERIAL = 0.045
SIGNIFICANT = 30.0

#: The normal matrix's eigenvalues under this share of its largest are the directions the
#: image cannot tell (a dilation for a change of sizes and range).
_UNSEEN = 1e-6


@dataclass(frozen=True)
class ProportionCheck:
    """The marking's measured proportions against the configured ones.

    Attributes:
        ratios: (2,) the measured (width - stroke) / (height - crossbar) and (stroke -
            crossbar) / (height - crossbar).
        expected: (2,) the configured marking's.
        sigma: (2,) their standard deviations (calibrated as the pose covariance).
        delta_chi2: how much better (Δχ², in independent residuals) the free proportions
            explain the pixels, linearized from the configured ones' minimum.
    """

    ratios: np.ndarray
    expected: np.ndarray
    sigma: np.ndarray
    delta_chi2: float

    def mismatch(self, material: float = MATERIAL, delta_chi2: float = SIGNIFICANT) -> bool:
        """Tell whether the ratios moved by more than ``material`` for more than ``delta_chi2``.

        The move is the length of the two ratios' change; the defaults from renders
        (bench/photometric_checks.py): the right marking (48 renders at 40-80 px, blur
        0.8-1.5; 177 condition frames without, with motion blur, overexposed, in low light;
        30 frames of bags/harder) moved them 0-0.068, 8 of them more than 0.03 (with Δχ² of
        2-52), none more than 0.045 with a Δχ² over 30; the wrong one (ICAO for a helideck
        H and the other way, the same 48 renders) 0.013-0.175 with Δχ² of 1-169, 46 of 48
        beyond both.
        """
        move = float(np.hypot(*(self.ratios - self.expected)))
        return move > material and self.delta_chi2 > delta_chi2


def shape_ratios(width: np.ndarray, stroke: np.ndarray, crossbar: np.ndarray,
                 height: float) -> np.ndarray:
    """Return the dilation- and range-free ratios of an H's sizes (see the module docstring)."""
    return np.array([(width - stroke) / (height - crossbar),
                     (stroke - crossbar) / (height - crossbar)])


def measure_proportions(marker: HMarker, d_lines: np.ndarray, J: np.ndarray, A: np.ndarray,
                        w: np.ndarray, r: np.ndarray, variance: float, inflation: float
                        ) -> ProportionCheck | None:
    """Return the marking's proportions at the fit's minimum (see the module docstring).

    Args:
        marker: the configured marking.
        d_lines: (N, 8) the predicted grey levels' derivatives by the lines' marker
            coordinates there (:meth:`.model.HModel.local_jacobian` times the contrast).
        J: (N, P) the fit's Jacobian there.
        A: (P, P) its normal matrix (with the priors).
        w: (N,) the fit's final weights.
        r: (N,) its residuals, grey levels.
        variance: the residuals' variance times their correlation area, grey levels².
        inflation: the pose covariance's calibration factor, applied here alike.

    None where the normal matrix is singular.
    """
    return _linearized(marker, J, A, d_lines @ LINES_BY_SHAPE, w, r, variance, inflation)


def _linearized(marker: HMarker, J: np.ndarray, A: np.ndarray, J_shape: np.ndarray,
                w: np.ndarray, r: np.ndarray, variance: float, inflation: float
                ) -> ProportionCheck | None:
    """Return the proportions one Gauss-Newton step with them free finds, or None."""
    WJs = J_shape * w[:, None]
    A_ps = J.T @ WJs
    try:
        A_inv = np.linalg.inv(A)
    except np.linalg.LinAlgError:
        return None
    info = J_shape.T @ WJs - A_ps.T @ A_inv @ A_ps        # the shape's, the rest fitted too
    grad = WJs.T @ r - A_ps.T @ (A_inv @ (J.T @ (w * r)))
    vals, vecs = np.linalg.eigh(0.5 * (info + info.T))
    if not np.all(np.isfinite(vals)) or vals[-1] <= 0:
        return None
    keep = vals > _UNSEEN * vals[-1]
    pinv = (vecs[:, keep] / vals[keep]) @ vecs[:, keep].T
    step = pinv @ grad
    sizes = np.array([marker.width, marker.stroke, marker.crossbar]) + step
    ratios, sigma = _ratios(sizes, marker.height, inflation * variance * pinv)
    return ProportionCheck(ratios, shape_ratios(marker.width, marker.stroke, marker.crossbar,
                                                marker.height), sigma,
                           float(step @ grad) / max(variance, 1e-12))


def _ratios(sizes: np.ndarray, height: float, cov: np.ndarray
            ) -> tuple[np.ndarray, np.ndarray]:
    """Return the ratios of (width, stroke, crossbar) ``sizes`` and their σ from ``cov``."""
    width, stroke, crossbar = sizes
    span = height - crossbar
    # d(ratios)/d(width, stroke, crossbar).
    D = np.array([[1.0, -1.0, (width - stroke) / span],
                  [0.0, 1.0, (stroke - height) / span]]) / span
    return (shape_ratios(width, stroke, crossbar, height),
            np.sqrt(np.clip(np.einsum('ij,jk,ik->i', D, cov, D), 0.0, None)))
