# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""Rows shifted across the H (a rolling shutter's wobble): a nuisance the fit can measure.

A rolling shutter reads each row later; a vibrating camera has moved meanwhile, and the
image's rows are shifted by ``du(v)``, ``dv(v)``: the H seen is the model at ``(u - du(v),
v - dv(v))``. A constant shift is a translation of the pose; a linear one (a shear) a
tilt, which a small H's weak perspective cannot tell from one: fitted rigidly, the H comes
out 5-13° off with χ²/dof 4-7 and a covariance of 0.5-1°. The nuisance here: ``du`` a cubic
and ``dv`` a quadratic in ``ṽ = (v - v_c) / (half the band's extent)``, without their
constants (the pose's translation), parameters the shifts at the band's edge in pixels.
The constants cannot be fitted (they are the translation): their share is added to the
position's covariance afterwards (:func:`constant_shift_covariance`), with the shifts the
pixels show as their scale, and not to the grid's σ the fit's consistency is judged by
(there a prior of the wobble's amplitude, 2 px, refused the four frames in 48 without a
rolling shutter whose rows the test took to have moved). Without it the mean shift over the
H (1-3 px, up to 2 % of the range on the rendered frames) left the position's 3 σ covering
none of the 26 wobbled frames the estimator published.

At the rigid fit's minimum, the score test (one linearized Gauss-Newton step with the shifts
free as well, at no cost but the derivatives) says how much better they explain the pixels
(Δχ² in independent residuals). Where that is more than the configuration's
``row_shift_evidence``, the pose is taken from that
step and its covariance from the joint normal matrix, the shifts marginalized: as uncertain
as the rows' wobble leaves it. Elsewhere nothing changes: a shear the pixels do not show
(no curvature, no misfit) is not assumed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


#: The terms: (axis, power of ṽ): du by ṽ, ṽ², ṽ³; dv by ṽ, ṽ².
TERMS = ((0, 1), (0, 2), (0, 3), (1, 1), (1, 2))


@dataclass(frozen=True)
class RowShifts:
    """The rows' shifts the pixels show.

    Attributes:
        shifts: (5,) the shifts at the band's edge (:data:`TERMS`), pixels, linearized.
        delta_chi2: how much better they explain the pixels (Δχ², independent residuals).
        applied: more than the evidence asked: the pose and its covariance include them.
    """

    shifts: np.ndarray
    delta_chi2: float
    applied: bool


def row_jacobian(uv: np.ndarray, centre: np.ndarray, extent: float, d_uv: np.ndarray,
                 gain: np.ndarray) -> np.ndarray:
    """(N, 5) the predicted grey levels' derivatives by the shifts (:data:`TERMS`).

    Args:
        uv: (N, 2) the pixels.
        centre: the band's centre, pixels.
        extent: the band's diagonal, pixels.
        d_uv: (N, 2) dh/d(u, v) there (:meth:`.model.HModel.local_jacobian`).
        gain: (N,) the H's contrast at each pixel.
    """
    v = (uv[:, 1] - centre[1]) / (0.5 * max(extent, 1.0))
    # The image at (u, v) is the model at (u - du, v - dv).
    return np.column_stack([-gain * d_uv[:, axis] * v ** power for axis, power in TERMS])


def measure_rows(J: np.ndarray, A: np.ndarray, J_rows: np.ndarray, w: np.ndarray,
                 r: np.ndarray, variance: float, evidence: float
                 ) -> tuple[RowShifts, np.ndarray | None, np.ndarray | None]:
    """Return the rows' shifts, and where applied the fit's step and joint normal matrix.

    Args:
        J: (N, P) the fit's Jacobian at its minimum.
        A: (P, P) its normal matrix (with the priors).
        J_rows: (N, 5) :func:`row_jacobian`.
        w: (N,) the fit's final weights.
        r: (N,) its residuals, grey levels.
        variance: the residuals' variance times their correlation area, grey levels².
        evidence: the Δχ² beyond which the shifts are applied.

    Returns:
        (the shifts; the (P,) step of the fit's parameters with them free, and the
        (P + 5, P + 5) joint normal matrix, or None, None where not applied).
    """
    WJr = J_rows * w[:, None]
    A_pr = J.T @ WJr
    joint = np.block([[A, A_pr], [A_pr.T, J_rows.T @ WJr]])
    b = np.concatenate([J.T @ (w * r), WJr.T @ r])
    try:
        step = np.linalg.solve(joint, b)
        rigid = np.linalg.solve(A, b[:len(A)])
    except np.linalg.LinAlgError:
        return RowShifts(np.zeros(len(TERMS)), 0.0, False), None, None
    # The Δχ² the shifts add: the joint step's predicted decrease over the rigid one's.
    gain = float(step @ b - rigid @ b[:len(A)]) / max(variance, 1e-12)
    shifts = RowShifts(step[len(A):], gain, bool(gain > evidence))
    if not shifts.applied:
        return shifts, None, None
    return shifts, step[:len(A)], joint


def constant_shift_covariance(rows: RowShifts, translation: np.ndarray,
                              focal: tuple[float, float]) -> np.ndarray:
    """(6, 6) the pose covariance the rows' unfitted constant shifts add, camera frame.

    A constant shift (du, dv) of every row moves the H's image as a whole: its position by
    range · (du / fx, dv / fy) across the line of sight. The constants are taken as large as
    the shifts the pixels show (the sum of squares of du's terms and of dv's), a wobble's
    mean over the H being of the order of its bends.
    """
    du = rows.shifts[[k for k, (axis, _) in enumerate(TERMS) if axis == 0]]
    dv = rows.shifts[[k for k, (axis, _) in enumerate(TERMS) if axis == 1]]
    z = float(translation[2])
    cov = np.zeros((6, 6))
    cov[0, 0] = (z / focal[0]) ** 2 * float(du @ du)
    cov[1, 1] = (z / focal[1]) ** 2 * float(dv @ dv)
    return cov
