# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""Yang & Tsai (1998) as published, with the reading notes' corrections.

Candidate vanishing points from every pair of lines in a set, averaged (Sect. 3.2); directions
by Eq. (5) with K⁻¹; orientation angles by Eqs. (6)-(11); the position of each of the eight
collinear sets by the closed-form QR least squares of Eqs. (12)-(17); the landing site as the
mean of the inner vertices p22, p23, p32, p33 from both families (Sect. 5.1).
"""

from __future__ import annotations

import numpy as np

from .model import (check_grid, covariance, jacobian_px, orthogonality_defect_deg, PoseEstimate,
                    residuals_px)
from ..errors import DegenerateGeometryError
from ..lines import lines_from_grid, normalise_lines
from ..marker import HMarker


def vanishing_point_paper(lines: np.ndarray) -> np.ndarray:
    """Return the paper's vanishing point: the mean of the pairwise intersections, (u, v).

    Raises:
        DegenerateGeometryError: if a pair of lines is parallel in the image (a candidate at
            infinity cannot be averaged; this is what happens in a straight-down view).
    """
    L = normalise_lines(lines)
    candidates = []
    for i in range(len(L)):
        for j in range(i + 1, len(L)):
            h = np.cross(L[i], L[j])
            if abs(h[2]) <= 1e-12 * np.linalg.norm(h[:2]):
                raise DegenerateGeometryError(
                    'paper method: lines %d and %d of a set are parallel in the image (vanishing '
                    'point at infinity, e.g. a straight-down view); use method "robust"' % (i, j))
            candidates.append(h[:2] / h[2])
    return np.mean(candidates, axis=0)


def collinear_points_paper(m: np.ndarray, deltas: np.ndarray, d: np.ndarray,
                           f: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Eqs. (12)-(17): the first of N collinear points from their images and spacings.

    Args:
        m: (N, 2) image points (u_n, v_n), principal point at the origin, focal ``f``.
        deltas: (N,) distances δ_n of each point from the first along ``d`` (δ_0 = 0), metres.
        d: (3,) unit line direction in the camera frame.
        f: focal length in the units of ``m`` (1 for normalized coordinates).

    Returns:
        (p, d): the first point (camera frame, metres), and the direction with its sign fixed so
        that p lies in front of the camera (Eq. (17)'s negation).
    """
    u, v = m[:, 0], m[:, 1]
    N = len(u)
    U, V = u.sum(), v.sum()
    SU, SV = (u * u).sum(), (v * v).sum()
    q = np.sqrt(max(SU + SV - U * U / N - V * V / N, 0.0))
    if q < 1e-15:
        raise DegenerateGeometryError('collinear points coincide in the image')
    bu = deltas * (u * d[2] - f * d[0])
    bv = deltas * (v * d[2] - f * d[1])  # errata: the scan prints u_n and d2 here
    sqn = np.sqrt(N)
    q1 = bu.sum() / sqn  # errata: 1/√N, not 1/N
    q2 = bv.sum() / sqn
    q3 = (np.sum(bu * (-u + U / N)) + np.sum(bv * (-v + V / N))) / q
    p = np.array([q1 / (sqn * f) + U * q3 / (N * f * q),
                  q2 / (sqn * f) + V * q3 / (N * f * q),
                  q3 / q])
    if p[2] < 0:
        return -p, -d
    return p, d


def paper_orientation_angles(directions: np.ndarray, d_normal: np.ndarray,
                             d_lateral: np.ndarray, d_long: np.ndarray,
                             ) -> tuple[float, float, float]:
    """Eqs. (9)-(11): the angles (radians) between the vehicle axes and the marker axes.

    Args:
        directions: (3, 3) columns d_A (paper d_y'), d_B (d_z'), d_A × d_B (d_x'), camera frame.
        d_normal, d_lateral, d_long: the vehicle's normal, lateral and longitudinal axes in the
            camera frame.

    Returns:
        (α_m, β_m, γ_m): angle(d_x', d_normal), angle(d_y', d_lateral), angle(d_z', d_long).
    """
    def angle(a, b):
        return float(np.arccos(np.clip(a @ b / (np.linalg.norm(a) * np.linalg.norm(b)), -1, 1)))

    d_y, d_z, d_x = directions[:, 0], directions[:, 1], directions[:, 2]
    return angle(d_x, d_normal), angle(d_y, d_lateral), angle(d_z, d_long)


def paper_pose(grid: np.ndarray, marker: HMarker, lines_a: np.ndarray | None = None,
               lines_b: np.ndarray | None = None,
               focal: tuple[float, float] = (1.0, 1.0),
               sigma_floor_px: float = 0.1) -> PoseEstimate:
    """Return the paper's estimator (see the module docstring).

    Args:
        grid: (4, 4, 2) normalized image coordinates of ``A_i ∩ B_j``.
        marker: the marking's dimensions.
        lines_a, lines_b: (4, 3) homogeneous lines (normalized coordinates); fitted through the
            grid points when omitted.
        focal: (fx, fy) in pixels, only to express residuals and covariance in pixels.
        sigma_floor_px: lower bound of the image noise assumed by the covariance.

    Raises:
        DegenerateGeometryError: parallel lines within a set (vanishing point at infinity), or no
            consistent solution in front of the camera.
    """
    g = check_grid(grid)
    if lines_a is None or lines_b is None:
        lines_a, lines_b = lines_from_grid(g)
    # Sect. 3.2: average the pairwise intersections; Eq. (5) with K⁻¹ (normalized coordinates).
    ua = vanishing_point_paper(lines_a)
    ub = vanishing_point_paper(lines_b)
    d_a = np.append(ua, 1.0) / np.linalg.norm(np.append(ua, 1.0))   # Eq. (7): d_y'
    d_b = np.append(ub, 1.0) / np.linalg.norm(np.append(ub, 1.0))   # Eq. (8): d_z'
    directions = np.column_stack([d_a, d_b, np.cross(d_a, d_b)])     # Eq. (6): d_x'
    defect = orthogonality_defect_deg(d_a, d_b)

    X = marker.grid
    # Sect. 4.2: H_i along A_i (direction d_A, first point p_i1), V_j along B_j (first p_1j).
    pts_h = np.zeros((4, 4, 3))
    signs_a = []
    for i in range(4):
        deltas = X[i, :, 0] - X[i, 0, 0]
        p, d = collinear_points_paper(g[i, :], deltas, d_a)
        pts_h[i] = p + deltas[:, None] * d
        signs_a.append(np.sign(d @ d_a))
    pts_v = np.zeros((4, 4, 3))
    signs_b = []
    for j in range(4):
        deltas = X[0, j, 1] - X[:, j, 1]
        p, d = collinear_points_paper(g[:, j], deltas, d_b)
        pts_v[:, j] = p + deltas[:, None] * d
        signs_b.append(np.sign(d @ d_b))
    inner = (slice(1, 3), slice(1, 3))
    centre = 0.5 * (pts_h[inner].reshape(-1, 3).mean(axis=0)
                    + pts_v[inner].reshape(-1, 3).mean(axis=0))
    if centre[2] <= 0:
        raise DegenerateGeometryError('paper method: landing site behind the camera')

    # Marker +x is the sign-fixed A direction; the V sets run toward -y.
    x_axis = d_a * (1.0 if sum(signs_a) >= 0 else -1.0)
    y_axis = -d_b * (1.0 if sum(signs_b) >= 0 else -1.0)
    # The paper keeps the raw directions; a rotation needs an orthonormal frame, so keep d_A
    # and orthogonalise the rest (Gram-Schmidt), adding nothing the paper does not measure.
    z_axis = np.cross(x_axis, y_axis)
    z_axis /= np.linalg.norm(z_axis)
    R = np.column_stack([x_axis, np.cross(z_axis, x_axis), z_axis])
    if R[:, 2] @ centre > 0:
        raise DegenerateGeometryError('paper method: the marker faces away from the camera')

    Xf = X.reshape(16, 3)
    mf = g.reshape(16, 2)
    fvec = np.asarray(focal, dtype=float)
    res = residuals_px(R, centre, Xf, mf, fvec)
    J = jacobian_px(R, centre, Xf, fvec)
    cov = covariance(J, res, np.ones_like(res), sigma_floor_px)
    rms = float(np.sqrt(np.mean(res.reshape(-1, 2) ** 2) * 2))
    return PoseEstimate(R, centre, cov, rms, 'paper', defect, directions, res, 0)
