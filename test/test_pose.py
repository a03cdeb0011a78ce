# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""Pose core: the paper's method and the robust default, against exact synthetic truth."""

from helipad_pose import DegenerateGeometryError, estimate_pose, HMarker
from helipad_pose.core.frames import log_so3, rotation_angle
from helipad_pose.core.pose import (collinear_points_paper, flip_symmetric, line_through,
                                    paper_orientation_angles, prefers_flip, vanishing_point_lsq)
from helipad_pose.tools.render import look_at_pose
import numpy as np
import pytest


F = 800.0  # focal length of the synthetic camera, pixels


def _observe(marker, R, t, rng=None, sigma_px=0.0):
    Xc = marker.grid_points @ R.T + t
    px = Xc[:, :2] / Xc[:, 2:3] * F
    if rng is not None and sigma_px > 0:
        px = px + rng.normal(0, sigma_px, px.shape)
    return (px / F).reshape(4, 4, 2)


def _rot_err_deg(R_est, R_true):
    return float(np.degrees(rotation_angle(R_est.T @ R_true)))


@pytest.mark.parametrize('method', ['robust', 'paper'])
@pytest.mark.parametrize('tilt', [5.0, 12.0, 30.0, 50.0, 65.0])
@pytest.mark.parametrize('marker', [HMarker(), HMarker.helideck()], ids=['icao', 'helideck'])
def test_noise_free_inputs_are_exact(method, tilt, marker):
    for az, dist in ((17.0, 8.0), (-120.0, 45.0)):
        R, t = look_at_pose(dist, tilt, az, roll_deg=7.0, offset=(0.05, -0.03))
        est = estimate_pose(_observe(marker, R, t), marker, method, focal=(F, F))
        assert np.linalg.norm(est.translation - t) / np.linalg.norm(t) <= 1e-9
        assert np.abs(est.rotation - R).max() <= 1e-9
        assert est.reprojection_rms < 1e-6
        assert est.orthogonality_defect_deg < 1e-6


def test_robust_is_exact_straight_down_and_paper_says_why_it_cannot():
    marker = HMarker()
    for az in (0.0, 33.0, 90.0):
        R, t = look_at_pose(12.0, 0.0, az)
        grid = _observe(marker, R, t)
        est = estimate_pose(grid, marker, 'robust', focal=(F, F))
        assert np.linalg.norm(est.translation - t) / np.linalg.norm(t) <= 1e-9
        assert np.abs(est.rotation - R).max() <= 1e-9
        # The vanishing points are at infinity: the homogeneous estimate says so (w = 0).
        assert abs(vanishing_point_lsq(est_lines(grid)[0])[2]) < 1e-9
        with pytest.raises(DegenerateGeometryError, match='vanishing point at infinity'):
            estimate_pose(grid, marker, 'paper', focal=(F, F))


def est_lines(grid):
    return (np.array([line_through(grid[i, :]) for i in range(4)]),
            np.array([line_through(grid[:, j]) for j in range(4)]))


def test_collinear_closed_form_equals_least_squares(rng):
    d = rng.normal(size=3)
    d /= np.linalg.norm(d)
    p = np.array([0.3, -0.4, 9.0])
    deltas = np.array([0.0, 0.4, 1.4, 1.8])
    P = p + deltas[:, None] * d
    m = P[:, :2] / P[:, 2:3] + rng.normal(0, 1e-3, (4, 2))
    p_paper, d_out = collinear_points_paper(m, deltas, d)
    # Eq. (13) solved by a generic least-squares routine.
    A = np.zeros((8, 3))
    b = np.zeros(8)
    A[:4, 0], A[:4, 2] = 1.0, -m[:, 0]
    A[4:, 1], A[4:, 2] = 1.0, -m[:, 1]
    b[:4] = deltas * (m[:, 0] * d[2] - d[0])
    b[4:] = deltas * (m[:, 1] * d[2] - d[1])
    ref, *_ = np.linalg.lstsq(A, b, rcond=None)
    if ref[2] < 0:
        ref = -ref
    np.testing.assert_allclose(p_paper, ref, rtol=1e-10)
    # With the opposite direction the point comes out behind the camera and is negated.
    p_neg, d_neg = collinear_points_paper(m, deltas, -d)
    np.testing.assert_allclose(p_neg, ref, rtol=1e-10)
    np.testing.assert_allclose(d_neg, d)


def test_paper_orientation_angles_eq9_11():
    marker = HMarker()
    R, t = look_at_pose(20.0, 35.0, 10.0)
    est = estimate_pose(_observe(marker, R, t), marker, 'paper', focal=(F, F))
    # Camera = vehicle (the paper's simulation): normal, lateral, longitudinal = camera axes.
    axes = np.eye(3)
    alpha, beta, gamma = paper_orientation_angles(est.directions, axes[2], axes[0], axes[1])
    d_a, d_b = est.directions[:, 0], est.directions[:, 1]
    assert np.cos(beta) == pytest.approx(d_a[0] / np.linalg.norm(d_a))
    assert np.cos(gamma) == pytest.approx(d_b[1] / np.linalg.norm(d_b))
    assert 0 <= alpha <= np.pi


def _sweep(seed, sigma=0.5):
    rng = np.random.default_rng(seed)
    marker = HMarker()
    rows = []
    for tilt in range(0, 66, 5):
        for dist in (3.0, 6.0, 12.0, 25.0, 40.0, 60.0):
            for _ in range(4):
                # Ideal corner observations (no image bounds: at 3 m the H would overflow a
                # real 640x480 view, which is not what this compares).
                R, t = look_at_pose(dist, float(tilt), rng.uniform(-180, 180),
                                    rng.uniform(-20, 20))
                grid = _observe(marker, R, t, rng, sigma)
                row = [tilt, dist]
                for method in ('robust', 'paper'):
                    try:
                        est = estimate_pose(grid, marker, method, focal=(F, F))
                        row.append(_rot_err_deg(est.rotation, R))
                        row.append(np.linalg.norm(est.translation - t) / dist)
                    except DegenerateGeometryError:
                        row += [np.nan, np.nan]
                rows.append(row)
    return np.array(rows)


@pytest.mark.slow
@pytest.mark.parametrize('seed', [7, 11, 23, 101])
def test_noisy_corners_robust_beats_paper_in_orientation(seed):
    a = _sweep(seed)
    robust_rot, paper_rot = a[:, 2], a[:, 4]
    # Robust never gives up, even straight down, or small and steep (seed 101 has a 65°, 60 m
    # view whose vanishing-point start lies behind the camera: the homography start saves it).
    assert np.isfinite(robust_rot).all()
    # Measured over these seeds: robust median 0.50-0.61°, paper median 6.9-9.0° (and it fails
    # outright in some near-vertical views).
    assert np.nanmedian(robust_rot) < 0.7
    assert np.nanmedian(paper_rot) > 3.0
    assert np.nanmedian(robust_rot) < 0.2 * np.nanmedian(paper_rot)
    # Wherever both answer, robust is better in most views, in every tilt band.
    for lo, hi in ((0, 15), (15, 40), (40, 66)):
        band = (a[:, 0] >= lo) & (a[:, 0] < hi) & np.isfinite(paper_rot)
        assert np.mean(robust_rot[band] < paper_rot[band]) > 0.75
    # Position: median within 0.3 % of range for robust.
    assert np.median(a[:, 3]) < 0.003


@pytest.mark.parametrize('seed', [3, 7, 11])
def test_covariance_is_honest(seed):
    """Normalised squared errors average about 6 (χ² with 6 dof) at moderate range."""
    rng = np.random.default_rng(seed)
    marker = HMarker()
    m2 = []
    for _ in range(200):
        R, t = look_at_pose(rng.uniform(6, 15), rng.uniform(10, 60), rng.uniform(-180, 180))
        est = estimate_pose(_observe(marker, R, t, rng, 0.5), marker, 'robust', focal=(F, F),
                            sigma_floor_px=0.0)
        err = np.concatenate([est.translation - t, log_so3(est.rotation @ R.T)])
        m2.append(err @ np.linalg.solve(est.covariance, err))
    assert 4.0 < np.mean(m2) < 9.0


def test_symmetric_flip_and_choice():
    marker = HMarker()
    R, t = look_at_pose(15.0, 30.0, 0.0)
    est = estimate_pose(_observe(marker, R, t), marker, focal=(F, F))
    flipped = flip_symmetric(est)
    np.testing.assert_allclose(flipped.translation, est.translation)
    assert rotation_angle(flipped.rotation.T @ est.rotation) == pytest.approx(np.pi)
    # The flipped pose explains the same image: the grid reversed in both indices.
    Xc = marker.grid @ flipped.rotation.T + flipped.translation
    np.testing.assert_allclose((Xc[..., :2] / Xc[..., 2:])[::-1, ::-1],
                               _observe(marker, R, t), atol=1e-12)
    # Default hint: marker +y toward the image top. This view has it so already.
    assert not prefers_flip(est.rotation)
    assert prefers_flip(flipped.rotation)
    # A reference rotation wins over the hint.
    assert prefers_flip(est.rotation, reference=flipped.rotation)


@pytest.mark.parametrize('method', ['robust', 'paper'])
def test_degenerate_geometry_raises(method):
    marker = HMarker()
    R, t = look_at_pose(10.0, 30.0)
    grid = _observe(marker, R, t)
    collinear = grid.copy()
    collinear[..., 1] = 0.0  # every point on one image line
    with pytest.raises(DegenerateGeometryError):
        estimate_pose(collinear, marker, method, focal=(F, F))
    with pytest.raises(DegenerateGeometryError):
        estimate_pose(grid[:, ::-1], marker, method, focal=(F, F))  # mirrored labelling
    nan = grid.copy()
    nan[0, 0, 0] = np.nan
    with pytest.raises(DegenerateGeometryError):
        estimate_pose(nan, marker, method, focal=(F, F))
    with pytest.raises(DegenerateGeometryError):
        estimate_pose(grid[:3], marker, method, focal=(F, F))


@pytest.mark.parametrize('method', ['robust', 'paper'])
def test_marker_partly_behind_camera_raises(method):
    """A camera 1 m from the centre at 80° tilt: the near leg ends are behind the camera."""
    marker = HMarker()
    R, t = look_at_pose(1.0, 80.0)
    Xc = marker.grid_points @ R.T + t
    assert (Xc[:, 2] < 0).any()
    grid = (Xc[:, :2] / Xc[:, 2:3]).reshape(4, 4, 2)
    with pytest.raises(DegenerateGeometryError):
        estimate_pose(grid, marker, method, focal=(F, F))


def test_homography_start_recovers_a_pose_in_front():
    from helipad_pose.core.pose.robust import homography_pose
    marker = HMarker()
    R, t = look_at_pose(20.0, 50.0, 30.0)
    Rh, th = homography_pose(marker.grid_points, _observe(marker, R, t).reshape(16, 2))
    # Exact data: exact up to the conditioning of the (unnormalised) linear system.
    assert rotation_angle(Rh.T @ R) < 1e-6
    np.testing.assert_allclose(th, t, atol=1e-6 * np.linalg.norm(t))


def _edge_points(rng, bend_px=0.0, noise_px=0.1):
    """Return edge points on the 8 lines of an upright H 200 px tall (ideal pixels).

    Every row shifted by bend_px * ṽ³ along u (ṽ: the row over the H's half height).
    """
    from helipad_pose.core.pose.model import marker_lines
    marker = HMarker()
    K = np.array([[500.0, 0, 320], [0, 500.0, 240], [0, 0, 1]])
    R, t = np.eye(3), np.array([0.0, 0.0, 500.0 * marker.height / 200.0])
    la, lb = marker_lines(marker, R, t)
    lines = np.concatenate([la, lb]) @ np.linalg.inv(K)
    lines /= np.hypot(lines[:, 0], lines[:, 1])[:, None]
    corners = (marker.corners @ R.T + t) @ K.T
    corners = corners[:, :2] / corners[:, 2:]
    lo, hi = corners.min(axis=0), corners.max(axis=0)
    pts, labels = [], []
    for k, (a, b, c) in enumerate(lines):
        s = np.linspace(-1.0, 1.0, 60)
        if abs(b) > abs(a):      # a row-like line: along u
            u = 0.5 * (lo[0] + hi[0]) + 0.4 * (hi[0] - lo[0]) * s
            v = -(a * u + c) / b
        else:
            v = 0.5 * (lo[1] + hi[1]) + 0.4 * (hi[1] - lo[1]) * s
            u = -(b * v + c) / a
        pts.append(np.column_stack([u, v]))
        labels.append(np.full(len(s), k))
    p = np.concatenate(pts)
    vt = (p[:, 1] - 0.5 * (lo[1] + hi[1])) / (0.5 * (hi[1] - lo[1]))
    p[:, 0] += bend_px * vt ** 3
    p += rng.normal(0.0, noise_px, p.shape)
    return lines, p, np.concatenate(labels)


def test_row_bend_test_sees_rows_shifted_alike_not_straight_lines():
    from helipad_pose.core.pose.uncertainty import evidence_from_points, row_bend_chi2
    rng = np.random.default_rng(5)
    chi2 = {}
    for bend in (0.0, 2.0):
        lines, p, lab = _edge_points(rng, bend)
        chi2[bend] = row_bend_chi2(evidence_from_points(lines, p, lab, 1.5, np.full(8, 0.05)))
    # Straight: a χ² of 3 degrees of freedom; rows shifted by 2 px · ṽ³ (1 px where the
    # points end) under 0.1 px noise: beyond the estimator's 100.
    assert chi2[0.0] < 15.0
    assert chi2[2.0] > 200.0
