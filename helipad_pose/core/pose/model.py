# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""What both pose methods share.

The estimate, projection, its Jacobian, the covariance, and the H's 180° symmetry.

Normalized image coordinates in, ``camera_R_marker`` / ``camera_t_marker`` (camera optical
frame, metres) out; residuals and uncertainty in (ideal) pixels through the focal lengths.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import math

import numpy as np

from ..errors import DegenerateGeometryError
from ..marker import HALF_TURN, HMarker
from ..small_solvers import inv, lstsq


#: Camera-frame direction the marker +y axis should take when nothing else resolves the H's 180°
#: symmetry: the top of the image (-y optical).
DEFAULT_HEADING_HINT = (0.0, -1.0, 0.0)


@dataclass
class PoseEstimate:
    """A marker pose and what it rests on.

    Attributes:
        rotation: (3, 3) ``camera_R_marker``.
        translation: (3,) H centre in the camera optical frame, metres.
        covariance: (6, 6) of [x y z rx ry rz] in the camera frame (metres, radians; rotation as a
            small rotation vector applied on the camera side).
        reprojection_rms: RMS distance of the 16 reprojected grid points, ideal pixels.
        method: ``robust`` or ``paper``.
        orthogonality_defect_deg: |90° - angle between the two recovered line directions| before
            any orthogonalisation (the paper's Table 1 measure).
        directions: (3, 3) the raw recovered directions [d_A, d_B, d_A × d_B] as columns, camera
            frame (the paper's d_y', d_z', d_x').
        iterations: refinement iterations used (0 for ``paper``).
    """

    rotation: np.ndarray
    translation: np.ndarray
    covariance: np.ndarray
    reprojection_rms: float
    method: str
    orthogonality_defect_deg: float
    directions: np.ndarray
    residuals: np.ndarray = field(repr=False, default_factory=lambda: np.zeros(0))
    iterations: int = 0
    #: The planar pose ambiguity's other minimum (rotation, translation), where the fit found
    #: it in front of the camera and distinct from this one; None otherwise.
    twin: tuple[np.ndarray, np.ndarray] | None = field(repr=False, default=None)


def check_grid(grid: np.ndarray) -> np.ndarray:
    """Return the grid as a (4, 4, 2) float array; raises DegenerateGeometryError otherwise."""
    g = np.asarray(grid, dtype=float)
    if g.shape != (4, 4, 2):
        raise DegenerateGeometryError(f'expected a (4, 4, 2) grid of points, got {g.shape}')
    if not np.isfinite(g).all():
        raise DegenerateGeometryError('grid points contain NaN or inf')
    return g


def project(R: np.ndarray, t: np.ndarray, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    Xc = X @ R.T + t
    if Xc[:, 2].min() <= 1e-9:
        raise DegenerateGeometryError('marker behind the camera for this pose')
    return Xc[:, :2] / Xc[:, 2:3], Xc


def residuals_px(R, t, X, m, focal) -> np.ndarray:
    proj, _ = project(R, t, X)
    return ((proj - m) * focal).ravel()


def residuals_from_camera_points(Xc: np.ndarray, m: np.ndarray, focal) -> np.ndarray:
    """:func:`residuals_px` from the points already in the camera frame (in front of it)."""
    return ((Xc[:, :2] / Xc[:, 2:3] - m) * focal).ravel()


def jacobian_px(R, t, X, focal) -> np.ndarray:
    """d(residuals in px)/d[t, ω] for the left perturbation R <- exp(ω) R."""
    return jacobian_from_camera_points(X @ R.T + t, t, focal)


def jacobian_from_camera_points(Xc: np.ndarray, t: np.ndarray, focal) -> np.ndarray:
    """:func:`jacobian_px` from the points already in the camera frame (``Xc = R X + t``).

    Per point, with (u, v) = (x, y) / z and (a, b, c) = R X: the u row is
    fx/z [1, 0, -u, -u b, c + u a, -b], the v row fy/z [0, 1, -v, -c - v b, v a, a]
    (d(exp(ω) R X)/dω = -[R X]×): linear in the features [1, u, v, a, b, c, ua, ub, va, vb],
    so one product with a constant matrix builds all rows (the pose fits call this every
    iteration on 16 points, where the count of array operations is the cost).
    """
    n = len(Xc)
    iz = 1.0 / Xc[:, 2:3]
    uv = Xc[:, :2] * iz
    RX = Xc - t
    F = np.empty((n, 10))
    F[:, 0] = 1.0
    F[:, 1:3] = uv
    F[:, 3:6] = RX
    F[:, 6:10] = (uv[:, :, None] * RX[:, None, :2]).reshape(n, 4)
    J = (F @ _JACOBIAN_BASIS).reshape(n, 2, 6)
    J *= (iz * np.asarray(focal, dtype=float))[:, :, None]
    return J.reshape(2 * n, 6)


def _jacobian_basis() -> np.ndarray:
    """(10, 12) map from [1, u, v, a, b, c, ua, ub, va, vb] to the z-scaled u and v rows."""
    C = np.zeros((10, 12))
    one, u, v, a, b, c, ua, ub, va, vb = range(10)
    for row, col, val in ((one, 0, 1), (u, 2, -1), (ub, 3, -1), (c, 4, 1), (ua, 4, 1),
                          (b, 5, -1),
                          (one, 7, 1), (v, 8, -1), (c, 9, -1), (vb, 9, -1), (va, 10, 1),
                          (a, 11, 1)):
        C[row, col] = val
    return C


_JACOBIAN_BASIS = _jacobian_basis()


def covariance(J: np.ndarray, residuals: np.ndarray, weights: np.ndarray,
               sigma_floor_px: float) -> np.ndarray:
    """First-order covariance σ² (Jᵀ W J)⁻¹, σ² from the residuals with a floor (pixels²)."""
    dof = max(int(np.count_nonzero(weights)) - 6, 1)
    sigma2 = max(float((weights * residuals ** 2).sum()) / dof, sigma_floor_px ** 2)
    JtJ = J.T @ (J * weights[:, None])
    JtJ_inv = inv(JtJ)
    if JtJ_inv is None:
        raise DegenerateGeometryError('pose is not determined by the points (singular)')
    return sigma2 * JtJ_inv


def marker_lines(marker: HMarker, rotation: np.ndarray, translation: np.ndarray,
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Return the 8 marker lines imaged by a pose, normalized coordinates (4, 3) each.

    Sets A and B, in the marker's order, a² + b² = 1. The image of the marker line through
    point P with direction d is the normal of the plane through the camera centre and the
    line: (R P + t) × (R d).
    """
    ex, ey = rotation[:, 0], rotation[:, 1]
    la = _cross_rows(marker.line_y[:, None] * ey + translation, ex)
    lb = _cross_rows(marker.line_x[:, None] * ex + translation, ey)
    la /= np.sqrt(la[:, 0] ** 2 + la[:, 1] ** 2)[:, None]
    lb /= np.sqrt(lb[:, 0] ** 2 + lb[:, 1] ** 2)[:, None]
    return la, lb


def _cross_rows(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Return the cross products of the rows of (N, 3) ``a`` with the 3-vector ``b``.

    Written out: np.cross's axis handling costs more than the products on 4 rows.
    """
    out = np.empty_like(a)
    out[:, 0] = a[:, 1] * b[2] - a[:, 2] * b[1]
    out[:, 1] = a[:, 2] * b[0] - a[:, 0] * b[2]
    out[:, 2] = a[:, 0] * b[1] - a[:, 1] * b[0]
    return out


def translation_lsq(R: np.ndarray, X: np.ndarray, m: np.ndarray) -> np.ndarray:
    """Least-squares t with the rotation fixed: m × (R X + t) = 0 for every point."""
    RX = X @ R.T
    n = len(X)
    A = np.zeros((2 * n, 3))
    b = np.zeros(2 * n)
    A[0::2, 0] = 1.0
    A[0::2, 2] = -m[:, 0]
    A[1::2, 1] = 1.0
    A[1::2, 2] = -m[:, 1]
    b[0::2] = -(RX[:, 0] - m[:, 0] * RX[:, 2])
    b[1::2] = -(RX[:, 1] - m[:, 1] * RX[:, 2])
    return lstsq(A, b)


def cross3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Return the cross product of two 3-vectors (np.cross costs ~20 µs a call on these)."""
    a0, a1, a2 = a.tolist()
    b0, b1, b2 = b.tolist()
    return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])


def orthogonality_defect_deg(da: np.ndarray, db: np.ndarray) -> float:
    """Return |90° - the angle between two directions|, degrees (the paper's Table 1)."""
    cosang = abs(float(da @ db)) / math.sqrt(float(da @ da) * float(db @ db))
    return math.degrees(math.asin(min(1.0, cosang)))


def flip_symmetric(estimate: PoseEstimate) -> PoseEstimate:
    """Return the equivalent answer under the H's 180° symmetry about the marker z axis.

    Position and covariance are unchanged; the marker x and y axes change sign.
    """
    dirs = estimate.directions @ HALF_TURN
    return PoseEstimate(estimate.rotation @ HALF_TURN, estimate.translation.copy(),
                        estimate.covariance.copy(), estimate.reprojection_rms, estimate.method,
                        estimate.orthogonality_defect_deg, dirs, estimate.residuals,
                        estimate.iterations)


def prefers_flip(rotation: np.ndarray, reference: np.ndarray | None = None,
                 hint: np.ndarray | tuple = DEFAULT_HEADING_HINT) -> bool:
    """Tell whether the 180°-turned answer should be reported instead of ``rotation``.

    With a ``reference`` rotation (e.g. the previous estimate), the answer closer to it wins.
    Otherwise the one whose marker +y axis points more along ``hint`` (camera frame; default the
    image's up direction, -y optical) wins.
    """
    if reference is not None:
        # trace(Rᵀ R_ref) is larger for the closer rotation; the flip negates columns 0 and 1.
        M = rotation.T @ reference
        return (M[0, 0] + M[1, 1]) < 0
    return float(rotation[:, 1] @ np.asarray(hint, dtype=float)) < 0
