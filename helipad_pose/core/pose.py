# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""Pose of the H marking from the images of its two sets of four parallel lines.

Inputs are in *normalized* image coordinates (undistorted rays (x/z, y/z)), so lens distortion
and the principal point are already removed; pixel units are recovered with the camera's focal
lengths for residuals and uncertainty. Outputs are ``camera_R_marker`` (marker frame -> camera
optical frame) and ``camera_t_marker`` (the H centre in the camera optical frame, metres).

Two methods:

``paper``
    Yang & Tsai (1998) as published, with the reading notes' corrections: candidate vanishing
    points from every pair of lines in a set, averaged (Sect. 3.2); directions by Eq. (5) with
    K⁻¹; orientation angles by Eqs. (6)-(11); the position of each of the eight collinear sets by
    the closed-form QR least squares of Eqs. (12)-(17); the landing site as the mean of the inner
    vertices p22, p23, p32, p33 from both families (Sect. 5.1). Near a straight-down view the
    candidate vanishing points run off to infinity and their average is meaningless; at exactly
    0° tilt they are at infinity and the method raises :class:`DegenerateGeometryError`.

``robust`` (default)
    Homogeneous least-squares vanishing points (the null vector of the stacked lines, valid at
    infinity), the nearest rotation to the two recovered directions, the translation by linear
    least squares over all 16 grid points, then Gauss-Newton refinement of the reprojection
    error of all 16 points (Huber-weighted) and a 6×6 first-order covariance.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .errors import DegenerateGeometryError
from .frames import exp_so3
from .marker import HMarker


METHODS = ('robust', 'paper')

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


# Lines and vanishing points ---------------------------------------------------------------------

def line_through(points: np.ndarray) -> np.ndarray:
    """Total-least-squares homogeneous line (a, b, c), a² + b² = 1, through (N, 2) points."""
    p = np.asarray(points, dtype=float)
    c = p.mean(axis=0)
    _, _, vt = np.linalg.svd(p - c)
    n = vt[-1]
    return np.array([n[0], n[1], -n @ c])


def grid_from_lines(lines_a: np.ndarray, lines_b: np.ndarray) -> np.ndarray:
    """(4, 4, 2) intersections ``A_i ∩ B_j`` of the 8 lines (inhomogeneous).

    Raises:
        DegenerateGeometryError: if an A line is parallel to a B line in the image.
    """
    h = np.cross(lines_a[:, None, :], lines_b[None, :, :])
    w = h[..., 2:3]
    scale = np.linalg.norm(h[..., :2], axis=-1, keepdims=True)
    if np.any(np.abs(w) <= 1e-12 * np.maximum(scale, 1e-300)):
        raise DegenerateGeometryError('an A line is parallel to a B line: no intersection')
    return h[..., :2] / w


def _normalise_lines(lines: np.ndarray) -> np.ndarray:
    lines = np.asarray(lines, dtype=float)
    n = np.linalg.norm(lines[:, :2], axis=1, keepdims=True)
    if np.any(n < 1e-300):
        raise DegenerateGeometryError('a line has a zero normal')
    return lines / n


def vanishing_point_lsq(lines: np.ndarray) -> np.ndarray:
    """Homogeneous least-squares vanishing point of a set of lines (unit 3-vector).

    The null vector of the stacked (normalised) lines: it stays well defined when the image lines
    are parallel (the vanishing point at infinity, third component 0).

    Raises:
        DegenerateGeometryError: when the lines coincide (the point is not determined).
    """
    L = _normalise_lines(lines)
    _, s, vt = np.linalg.svd(L)
    if s[1] < 1e-9 * s[0]:
        raise DegenerateGeometryError('the lines of a set coincide: no vanishing point')
    return vt[-1]


def vanishing_point_paper(lines: np.ndarray) -> np.ndarray:
    """Return the paper's vanishing point: the mean of the pairwise intersections, (u, v).

    Raises:
        DegenerateGeometryError: if a pair of lines is parallel in the image (a candidate at
            infinity cannot be averaged; this is what happens in a straight-down view).
    """
    L = _normalise_lines(lines)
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


def _orthogonality_defect(da: np.ndarray, db: np.ndarray) -> float:
    cosang = abs(float(da @ db)) / (np.linalg.norm(da) * np.linalg.norm(db))
    return float(np.degrees(np.arcsin(min(1.0, cosang))))


def _orient(d: np.ndarray, start: np.ndarray, end: np.ndarray) -> np.ndarray:
    """Sign of a 3D direction so that it moves the image points from ``start`` toward ``end``.

    A point at normalized position m moving along d has image velocity ∝ (d1 - mx d3, d2 - my d3)
    (for positive depth), so the sign is fixed by the observed order of the points.
    """
    vel = d[None, :2] - start * d[2]
    s = np.sum(vel * (end - start))
    return d if s >= 0 else -d


def symmetric_bisector_rotation(da: np.ndarray, db: np.ndarray) -> np.ndarray:
    """Return the rotation whose x and y axes are nearest to unit vectors ``da`` and ``db``.

    With a = unit(da + db) and b = unit(da - db) (orthogonal for unit inputs), x = (a + b)/√2 and
    y = (a - b)/√2 split the orthogonality defect evenly, which is the least-squares answer.
    """
    da = da / np.linalg.norm(da)
    db = db / np.linalg.norm(db)
    a = da + db
    b = da - db
    na, nb = np.linalg.norm(a), np.linalg.norm(b)
    if na < 1e-9 or nb < 1e-9:
        raise DegenerateGeometryError('the two line directions are parallel')
    a, b = a / na, b / nb
    x = (a + b) / np.sqrt(2.0)
    y = (a - b) / np.sqrt(2.0)
    return np.column_stack([x, y, np.cross(x, y)])


# Shared pieces ----------------------------------------------------------------------------------

def _project(R: np.ndarray, t: np.ndarray, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    Xc = X @ R.T + t
    if np.any(Xc[:, 2] <= 1e-9):
        raise DegenerateGeometryError('marker behind the camera for this pose')
    return Xc[:, :2] / Xc[:, 2:3], Xc


def _residuals_px(R, t, X, m, focal) -> np.ndarray:
    proj, _ = _project(R, t, X)
    return ((proj - m) * focal).ravel()


def _jacobian_px(R, t, X, focal) -> np.ndarray:
    """d(residuals in px)/d[t, ω] for the left perturbation R <- exp(ω) R."""
    Xc = X @ R.T + t
    x, y, z = Xc[:, 0], Xc[:, 1], Xc[:, 2]
    n = len(X)
    dproj = np.zeros((n, 2, 3))
    dproj[:, 0, 0] = focal[0] / z
    dproj[:, 0, 2] = -focal[0] * x / z ** 2
    dproj[:, 1, 1] = focal[1] / z
    dproj[:, 1, 2] = -focal[1] * y / z ** 2
    RX = Xc - t
    # d(exp(ω) R X)/dω at 0 = -[R X]x
    dXdw = np.zeros((n, 3, 3))
    dXdw[:, 0, 1], dXdw[:, 0, 2] = RX[:, 2], -RX[:, 1]
    dXdw[:, 1, 0], dXdw[:, 1, 2] = -RX[:, 2], RX[:, 0]
    dXdw[:, 2, 0], dXdw[:, 2, 1] = RX[:, 1], -RX[:, 0]
    J = np.zeros((n, 2, 6))
    J[:, :, :3] = dproj
    J[:, :, 3:] = dproj @ dXdw
    return J.reshape(2 * n, 6)


def _covariance(J: np.ndarray, residuals: np.ndarray, weights: np.ndarray,
                sigma_floor_px: float) -> np.ndarray:
    """First-order covariance σ² (Jᵀ W J)⁻¹, σ² from the residuals with a floor (pixels²)."""
    dof = max(int(np.count_nonzero(weights)) - 6, 1)
    sigma2 = max(float(np.sum(weights * residuals ** 2)) / dof, sigma_floor_px ** 2)
    JtJ = J.T @ (J * weights[:, None])
    try:
        return sigma2 * np.linalg.inv(JtJ)
    except np.linalg.LinAlgError as err:
        raise DegenerateGeometryError('pose is not determined by the points (singular)') from err


def _translation_lsq(R: np.ndarray, X: np.ndarray, m: np.ndarray) -> np.ndarray:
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
    t, *_ = np.linalg.lstsq(A, b, rcond=None)
    return t


def _check_inputs(grid: np.ndarray) -> np.ndarray:
    g = np.asarray(grid, dtype=float)
    if g.shape != (4, 4, 2):
        raise DegenerateGeometryError(f'expected a (4, 4, 2) grid of points, got {g.shape}')
    if not np.all(np.isfinite(g)):
        raise DegenerateGeometryError('grid points contain NaN or inf')
    return g


def _lines_from_grid(grid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    lines_a = np.array([line_through(grid[i, :]) for i in range(4)])
    lines_b = np.array([line_through(grid[:, j]) for j in range(4)])
    return lines_a, lines_b


# The paper's method ------------------------------------------------------------------------------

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
    g = _check_inputs(grid)
    if lines_a is None or lines_b is None:
        lines_a, lines_b = _lines_from_grid(g)
    # Sect. 3.2: average the pairwise intersections; Eq. (5) with K⁻¹ (normalized coordinates).
    ua = vanishing_point_paper(lines_a)
    ub = vanishing_point_paper(lines_b)
    d_a = np.append(ua, 1.0) / np.linalg.norm(np.append(ua, 1.0))   # Eq. (7): d_y'
    d_b = np.append(ub, 1.0) / np.linalg.norm(np.append(ub, 1.0))   # Eq. (8): d_z'
    directions = np.column_stack([d_a, d_b, np.cross(d_a, d_b)])     # Eq. (6): d_x'
    defect = _orthogonality_defect(d_a, d_b)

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
    res = _residuals_px(R, centre, Xf, mf, fvec)
    J = _jacobian_px(R, centre, Xf, fvec)
    cov = _covariance(J, res, np.ones_like(res), sigma_floor_px)
    rms = float(np.sqrt(np.mean(res.reshape(-1, 2) ** 2) * 2))
    return PoseEstimate(R, centre, cov, rms, 'paper', defect, directions, res, 0)


# The robust method -------------------------------------------------------------------------------


def _refine(R, t, X, m, fvec, w_prior, huber_px, max_iterations):
    """Huber-weighted Gauss-Newton on the pixel reprojection error; returns the final state."""
    res = _residuals_px(R, t, X, m, fvec)
    w = w_prior
    it = 0
    for it in range(1, max_iterations + 1):
        # Huber weights on the per-point distance (both coordinates share a weight).
        dist = np.repeat(np.hypot(res[0::2], res[1::2]), 2)
        w = w_prior * np.where(dist <= huber_px, 1.0, huber_px / np.maximum(dist, 1e-300))
        J = _jacobian_px(R, t, X, fvec)
        JtW = J.T * w
        try:
            step = -np.linalg.solve(JtW @ J + 1e-12 * np.eye(6), JtW @ res)
        except np.linalg.LinAlgError as err:
            raise DegenerateGeometryError('pose refinement is singular') from err
        t_new = t + step[:3]
        R_new = exp_so3(step[3:]) @ R
        try:
            res_new = _residuals_px(R_new, t_new, X, m, fvec)
        except DegenerateGeometryError:
            break
        if np.sum(w * res_new ** 2) > np.sum(w * res ** 2) * (1 + 1e-12):
            break
        R, t, res = R_new, t_new, res_new
        if np.linalg.norm(step[:3]) < 1e-12 * np.linalg.norm(t) and \
                np.linalg.norm(step[3:]) < 1e-12:
            break
    cost = float(np.sum(w * res ** 2))
    return R, t, res, w, it, cost


def _reflect_normal_about_sight(R: np.ndarray, t: np.ndarray) -> np.ndarray | None:
    """R turned so that the marker normal is mirrored about the line of sight to its centre."""
    v = t / np.linalg.norm(t)
    n = R[:, 2]
    n_alt = 2.0 * (n @ v) * v - n
    axis = np.cross(n, n_alt)
    s = np.linalg.norm(axis)
    if s < 1e-9:  # looking straight along the normal: both minima coincide
        return None
    angle = np.arctan2(s, n @ n_alt)
    return exp_so3(axis / s * angle) @ R


def robust_pose(grid: np.ndarray, marker: HMarker, lines_a: np.ndarray | None = None,
                lines_b: np.ndarray | None = None,
                focal: tuple[float, float] = (1.0, 1.0), weights: np.ndarray | None = None,
                sigma_floor_px: float = 0.1, huber_px: float = 1.5,
                max_iterations: int = 20) -> PoseEstimate:
    """Return the default estimator (see the module docstring).

    Args:
        grid: (4, 4, 2) normalized image coordinates of ``A_i ∩ B_j``.
        marker: the marking's dimensions.
        lines_a, lines_b: (4, 3) homogeneous lines (normalized coordinates); fitted through the
            grid points when omitted.
        focal: (fx, fy) pixels: residuals are minimised in (ideal) pixels.
        weights: optional (4, 4) relative confidence of each grid point.
        sigma_floor_px: lower bound of the image noise assumed by the covariance.
        huber_px: Huber threshold of the refinement, pixels.
        max_iterations: Gauss-Newton iteration limit.

    Raises:
        DegenerateGeometryError: coincident or mutually parallel line sets, a marker seen from
            behind, or behind the camera.
    """
    g = _check_inputs(grid)
    if lines_a is None or lines_b is None:
        lines_a, lines_b = _lines_from_grid(g)
    va = vanishing_point_lsq(lines_a)
    vb = vanishing_point_lsq(lines_b)
    d_a = _orient(va / np.linalg.norm(va), g[:, 0], g[:, 3])        # toward +x
    d_b = _orient(vb / np.linalg.norm(vb), g[3, :], g[0, :])        # toward +y
    directions = np.column_stack([d_a, d_b, np.cross(d_a, d_b)])
    defect = _orthogonality_defect(d_a, d_b)
    R = symmetric_bisector_rotation(d_a, d_b)

    X = marker.grid_points
    m = g.reshape(16, 2)
    t = _translation_lsq(R, X, m)
    if t[2] <= 0:
        raise DegenerateGeometryError('marker behind the camera')

    fvec = np.asarray(focal, dtype=float)
    w_prior = np.ones(32) if weights is None else np.repeat(
        np.asarray(weights, dtype=float).reshape(16), 2)
    # A plane seen small or nearly head-on has a second, mirror-like minimum (the normal
    # reflected about the line of sight); refine from both and keep the better one that shows
    # the marker's front (+z) to the camera.
    starts = [R]
    alt_R = _reflect_normal_about_sight(R, t)
    if alt_R is not None:
        starts.append(alt_R)
    best = None
    for R0 in starts:
        cand = _refine(R0, t, X, m, fvec, w_prior, huber_px, max_iterations)
        if cand[0][:, 2] @ cand[1] < 0 and cand[1][2] > 0 and (best is None or cand[5] < best[5]):
            best = cand
    if best is None:
        raise DegenerateGeometryError('the marker is seen from behind (mirrored labelling)')
    R, t, res, w, it, _ = best
    U, _, Vt = np.linalg.svd(R)  # re-orthonormalise after the exponential updates
    R = U @ Vt
    J = _jacobian_px(R, t, X, fvec)
    cov = _covariance(J, res, w, sigma_floor_px)
    rms = float(np.sqrt(np.mean(res.reshape(-1, 2) ** 2) * 2))
    return PoseEstimate(R, t, cov, rms, 'robust', defect, directions, res, it)


def estimate_pose(grid: np.ndarray, marker: HMarker, method: str = 'robust',
                  **kwargs) -> PoseEstimate:
    """Dispatch to :func:`robust_pose` or :func:`paper_pose`."""
    if method == 'robust':
        return robust_pose(grid, marker, **kwargs)
    if method == 'paper':
        kwargs.pop('weights', None)
        kwargs.pop('huber_px', None)
        kwargs.pop('max_iterations', None)
        return paper_pose(grid, marker, **kwargs)
    raise ValueError(f'unknown method {method!r}; choose one of {METHODS}')


def flip_symmetric(estimate: PoseEstimate) -> PoseEstimate:
    """Return the equivalent answer under the H's 180° symmetry about the marker z axis.

    Position and covariance are unchanged; the marker x and y axes change sign.
    """
    Rz = np.diag([-1.0, -1.0, 1.0])
    dirs = estimate.directions @ Rz
    return PoseEstimate(estimate.rotation @ Rz, estimate.translation.copy(),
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
