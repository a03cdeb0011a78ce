# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""The default estimator: robust, exact looking straight down, refined, with a covariance.

Homogeneous least-squares vanishing points (valid at infinity), the nearest rotation to the two
recovered directions (the symmetric bisector), the translation by linear least squares over the
16 grid points, then Huber-weighted Gauss-Newton on the pixel reprojection error from both
minima of the planar-pose ambiguity, and a first-order 6×6 covariance.
"""

from __future__ import annotations

import math

import numpy as np

from .model import (check_grid, covariance, cross3, jacobian_from_camera_points, jacobian_px,
                    orthogonality_defect_deg, PoseEstimate, residuals_from_camera_points,
                    translation_lsq)
from ..errors import DegenerateGeometryError
from ..frames import exp_so3, rotation_angle
from ..lines import lines_from_grid, vanishing_point_lsq
from ..marker import HMarker
from ..small_solvers import solve, svd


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
    da = da / math.sqrt(da @ da)
    db = db / math.sqrt(db @ db)
    a = da + db
    b = da - db
    na, nb = math.sqrt(a @ a), math.sqrt(b @ b)
    if na < 1e-9 or nb < 1e-9:
        raise DegenerateGeometryError('the two line directions are parallel')
    a, b = a / na, b / nb
    x = (a + b) / math.sqrt(2.0)
    y = (a - b) / math.sqrt(2.0)
    return np.column_stack([x, y, cross3(x, y)])


def _refine(R, t, X, m, fvec, w_prior, huber_px, max_iterations, abandon_above=np.inf):
    """Huber-weighted Gauss-Newton on the pixel reprojection error; returns the final state.

    Stops when a step would raise the weighted cost, or moves the points by less than
    ``_CONVERGED_PX`` (Gauss-Newton converges quadratically here: the next step would be far
    below any measurement noise). A start whose cost is still above ``abandon_above`` after
    ``_ABANDON_AFTER`` steps is given up (cost inf).
    """
    Xc = X @ R.T + t
    if Xc[:, 2].min() <= 1e-9:
        raise DegenerateGeometryError('marker behind the camera for this pose')
    res = residuals_from_camera_points(Xc, m, fvec)
    w = w_prior
    w_pt = w_prior[0::2]
    it = 0
    for it in range(1, max_iterations + 1):
        # Huber weights on the per-point distance (both coordinates share a weight).
        r2 = res.reshape(-1, 2)
        dist = np.sqrt(np.einsum('ij,ij->i', r2, r2))
        w_pt = w_prior[0::2] * np.minimum(1.0, huber_px / np.maximum(dist, 1e-300))
        w = w_pt.repeat(2)
        J = jacobian_from_camera_points(Xc, t, fvec)
        JtW = J.T * w
        A = JtW @ J
        A.ravel()[::7] += 1e-12            # the diagonal (A is contiguous: a view)
        step = solve(A, -(JtW @ res))
        if step is None:
            raise DegenerateGeometryError('pose refinement is singular')
        t_new = t + step[:3]
        R_new = exp_so3(step[3:]) @ R
        Xc_new = X @ R_new.T + t_new
        if Xc_new[:, 2].min() <= 1e-9:
            break
        res_new = residuals_from_camera_points(Xc_new, m, fvec)
        if w @ (res_new * res_new) > (w @ (res * res)) * (1 + 1e-12):
            break
        R, t, res, Xc = R_new, t_new, res_new, Xc_new
        # (The last step, before any abandon test could apply, ends the loop anyway.)
        if (it == max_iterations and it < _ABANDON_AFTER) \
                or np.abs(J @ step).max() < _CONVERGED_PX:
            break
        if it >= _ABANDON_AFTER and w @ (res * res) > abandon_above:
            return R, t, res, w, it, np.inf
    cost = float(w @ (res * res))
    return R, t, res, w, it, cost


#: A refinement step that moves every point by less than this (pixels) ends it.
_CONVERGED_PX = 1e-4
#: The second start of :func:`robust_pose` (the mirrored minimum) is given up when, after this
#: many steps, its weighted cost is still above _ABANDON_RATIO × the first's + _ABANDON_FLOOR
#: (px²): it could then only win by a fall no later Gauss-Newton step makes. Where the two
#: minima are a real ambiguity (small, head-on markers) their costs are alike and both are
#: refined to the end. Measured: the mirrored start ends 1000× worse on the benchmark views and
#: took 17 of the 20 steps at 1280×720.
_ABANDON_AFTER = 3
_ABANDON_RATIO = 10.0
_ABANDON_FLOOR = 1.0


def _orthonormal(R: np.ndarray) -> np.ndarray:
    """Return the rotation nearest to ``R`` (re-orthonormalised after exponential updates)."""
    U, _, Vt = svd(R)
    return U @ Vt


def _reflect_normal_about_sight(R: np.ndarray, t: np.ndarray) -> np.ndarray | None:
    """R turned so that the marker normal is mirrored about the line of sight to its centre."""
    v = t / math.sqrt(t @ t)
    n = R[:, 2]
    n_alt = 2.0 * (n @ v) * v - n
    axis = cross3(n, n_alt)
    s = math.sqrt(axis @ axis)
    if s < 1e-9:  # looking straight along the normal: both minima coincide
        return None
    angle = np.arctan2(s, n @ n_alt)
    return exp_so3(axis / s * angle) @ R


def homography_pose(X: np.ndarray, m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Return a pose (R, t) from the homography of planar points (z = 0) to normalized images.

    Args:
        X: (N, 3) marker points with z = 0, metres; N >= 4, not collinear.
        m: (N, 2) their normalized image coordinates.

    Raises:
        DegenerateGeometryError: when the points do not determine a homography in front of the
            camera.
    """
    A = np.zeros((2 * len(X), 9))
    for k, ((x, y, _), (u, v)) in enumerate(zip(X, m)):
        A[2 * k] = [x, y, 1, 0, 0, 0, -u * x, -u * y, -u]
        A[2 * k + 1] = [0, 0, 0, x, y, 1, -v * x, -v * y, -v]
    _, s, vt = np.linalg.svd(A)
    if s[-2] < 1e-12 * s[0]:
        raise DegenerateGeometryError('the points do not determine a homography')
    H = vt[-1].reshape(3, 3)
    scale = 2.0 / (np.linalg.norm(H[:, 0]) + np.linalg.norm(H[:, 1]))
    H = H * (scale if H[2, 2] > 0 else -scale)   # in front: t_z > 0
    if H[2, 2] <= 0:
        raise DegenerateGeometryError('marker behind the camera')
    r1, r2 = H[:, 0], H[:, 1]
    U, _, Vt = np.linalg.svd(np.column_stack([r1, r2, np.cross(r1, r2)]))
    R = U @ np.diag([1.0, 1.0, np.linalg.det(U @ Vt)]) @ Vt
    return R, H[:, 2]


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
    g = check_grid(grid)
    if lines_a is None or lines_b is None:
        lines_a, lines_b = lines_from_grid(g)
    va = vanishing_point_lsq(lines_a)
    vb = vanishing_point_lsq(lines_b)
    d_a = _orient(va / math.sqrt(va @ va), g[:, 0], g[:, 3])        # toward +x
    d_b = _orient(vb / math.sqrt(vb @ vb), g[3, :], g[0, :])        # toward +y
    directions = np.column_stack([d_a, d_b, cross3(d_a, d_b)])
    defect = orthogonality_defect_deg(d_a, d_b)
    R = symmetric_bisector_rotation(d_a, d_b)

    X = marker.grid_points
    m = g.reshape(16, 2)
    t = translation_lsq(R, X, m)
    if t[2] <= 0:
        # Small and steep (e.g. 40 px at 65° tilt), noisy vanishing points can give a rotation
        # whose best translation lies behind the camera; the plane-to-image homography of the
        # 16 points does not depend on them and gives a start in front.
        R, t = homography_pose(X, m)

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
    best = other = None
    for R0 in starts:
        give_up = np.inf if best is None else _ABANDON_RATIO * best[5] + _ABANDON_FLOOR
        cand = _refine(R0, t, X, m, fvec, w_prior, huber_px, max_iterations, give_up)
        if cand[0][:, 2] @ cand[1] < 0 and cand[1][2] > 0 and np.isfinite(cand[5]):
            if best is None or cand[5] < best[5]:
                best, other = cand, best
            else:
                other = cand
    if best is None:
        raise DegenerateGeometryError('the marker is seen from behind (mirrored labelling)')
    R, t, res, w, it, _ = best
    R = _orthonormal(R)
    J = jacobian_px(R, t, X, fvec)
    cov = covariance(J, res, w, sigma_floor_px)
    rms = float(np.sqrt(np.mean(res.reshape(-1, 2) ** 2) * 2))
    # The other minimum, where it is a distinct pose: what tells how sure the choice is.
    twin = None
    if other is not None and rotation_angle(other[0].T @ R) > _TWIN_MIN_RAD:
        twin = (_orthonormal(other[0]), other[1])
    return PoseEstimate(R, t, cov, rms, 'robust', defect, directions, res, it, twin)


#: The planar ambiguity's second minimum counts as a distinct pose beyond this angle, radians.
_TWIN_MIN_RAD = math.radians(0.5)


def refine_pose(grid: np.ndarray, marker: HMarker, rotation: np.ndarray,
                translation: np.ndarray, focal: tuple[float, float] = (1.0, 1.0),
                weights: np.ndarray | None = None, sigma_floor_px: float = 0.1,
                huber_px: float = 1.5, max_iterations: int = 10) -> PoseEstimate:
    """Refine a given pose (e.g. the one tracking predicts) with the robust refinement alone.

    Unlike :func:`robust_pose` it starts from one pose instead of the vanishing points and the
    planar ambiguity's two minima, so it needs a start in the right basin; grid points of zero
    weight (lines not seen) take no part in the fit, the covariance or ``reprojection_rms``.

    Args:
        grid: (4, 4, 2) normalized image coordinates of ``A_i ∩ B_j`` (finite).
        marker: the marking's dimensions.
        rotation: the starting ``camera_R_marker``.
        translation: the starting ``camera_t_marker``, metres.
        focal: (fx, fy) pixels: residuals are minimised in (ideal) pixels.
        weights: optional (4, 4) relative confidence of each grid point; 0 leaves it out.
        sigma_floor_px: lower bound of the image noise assumed by the covariance.
        huber_px: Huber threshold of the refinement, pixels.
        max_iterations: Gauss-Newton iteration limit.

    Raises:
        DegenerateGeometryError: fewer than 4 weighted points, the marker behind the camera or
            seen from behind.
    """
    g = check_grid(grid)
    w_pts = np.ones(16) if weights is None else np.asarray(weights, dtype=float).reshape(16)
    used = w_pts > 0
    if used.sum() < 4:
        raise DegenerateGeometryError('fewer than 4 grid points to refine the pose from')
    X = marker.grid_points[used]
    m = g.reshape(16, 2)[used]
    fvec = np.asarray(focal, dtype=float)
    R, t, res, w, it, _ = _refine(np.asarray(rotation, dtype=float),
                                  np.asarray(translation, dtype=float), X, m, fvec,
                                  w_pts[used].repeat(2), huber_px, max_iterations)
    if not (R[:, 2] @ t < 0 and t[2] > 0):
        raise DegenerateGeometryError('the marker is seen from behind')
    R = _orthonormal(R)
    cov = covariance(jacobian_px(R, t, X, fvec), res, w, sigma_floor_px)
    # The RMS per point of np.mean over the (n, 2) residuals: the same sum, without np.mean.
    rms = math.sqrt(float((res * res).sum()) / res.size * 2)
    return PoseEstimate(R, t, cov, rms, 'robust', 0.0, R.copy(), res, it)
