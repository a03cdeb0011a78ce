# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""The photometric H model: intensities, derivatives, pixel geometry and the noise measure."""

import math

import cv2
from helipad_pose import HMarker
from helipad_pose.core.frames import exp_so3
from helipad_pose.core.photometric.gauss import corner_term, normal_cdf
from helipad_pose.core.photometric.model import HModel, Pixels
from helipad_pose.core.photometric.pixels import noise_sigma, outline_sides, Undistorter
from helipad_pose.core.photometric.surround import ring_profile
from helipad_pose.tools.render import look_at_pose
import numpy as np
import pytest


def _pixels_near_edges(camera, R, t, n=400, seed=0):
    """Integer pixels scattered within a few pixels of the projected outline corners."""
    uv = camera.project(HMarker().corners @ R.T + t)
    rng = np.random.default_rng(seed)
    pts = np.round(uv[rng.integers(0, 12, n)] + rng.normal(0, 2.5, (n, 2)))
    xy, jac = Undistorter(camera).exact(pts)
    return Pixels(pts, xy, jac, np.zeros(n))


def test_normal_cdf_matches_erf():
    z = np.linspace(-7, 7, 1401)
    exact = np.array([0.5 * math.erfc(-v / math.sqrt(2)) for v in z])
    assert np.abs(normal_cdf(z) - exact).max() < 2e-7


@pytest.mark.parametrize('rho', [-0.8, -0.3, 0.0, 0.45, 0.85])
def test_corner_term_is_the_bivariate_normal(rho):
    # Φ2(0, 0; ρ) = 1/4 + asin(ρ)/2π exactly; Φ2(x, y) + Φ2(x, -y; -ρ) = Φ(x).
    T, _, _ = corner_term(np.zeros(1), np.zeros(1), np.array([rho]))
    assert T[0] == pytest.approx(math.asin(rho) / (2 * math.pi), abs=3e-5)
    x, y = np.array([0.7, -1.2, 2.0]), np.array([0.4, 0.9, -1.5])
    T1, dx, dy = corner_term(x, y, np.full(3, rho))
    T2, _, _ = corner_term(x, -y, np.full(3, -rho))
    phi2 = normal_cdf(x) * normal_cdf(y) + T1
    phi2_mirror = normal_cdf(x) * normal_cdf(-y) + T2
    assert np.abs(phi2 + phi2_mirror - normal_cdf(x)).max() < 3e-5
    h = 1e-5
    num = (corner_term(x + h, y, np.full(3, rho))[0] - corner_term(x - h, y, np.full(3, rho))[0])
    assert np.abs(num / (2 * h) - dx).max() < 1e-3


@pytest.mark.parametrize('distorted', [False, True], ids=['pinhole', 'plumb_bob'])
def test_derivatives_match_finite_differences(distorted, camera, distorted_camera):
    cam = distorted_camera if distorted else camera
    R, t = look_at_pose(20.0, 35.0, 30.0, 10.0, (0.1, -0.05))
    model = HModel(HMarker())
    px = _pixels_near_edges(cam, R, t)
    blur = np.array([[1.3, 0.2], [0.2, 0.9]])
    ev = model.evaluate(R, t, blur, px, dilation=0.3)
    eps = 1e-6

    def h(R_, t_, blur_=blur, dil=0.3):
        return model.evaluate(R_, t_, blur_, px, False, dil).h
    num = np.empty((len(px), 6))
    for j in range(6):
        d = np.zeros(6)
        d[j] = eps
        num[:, j] = (h(exp_so3(d[3:]) @ R, t + d[:3])
                     - h(exp_so3(-d[3:]) @ R, t - d[:3])) / (2 * eps)
    # Exact without distortion; the corners' correlation is differentiated at the mean J_n.
    tol = 1e-5 if not distorted else 1e-3
    assert np.abs(num - ev.d_pose).max() <= tol * np.abs(ev.d_pose).max()
    for j, (a, b) in enumerate(((0, 0), (0, 1), (1, 1))):
        d = np.zeros((2, 2))
        d[a, b] = d[b, a] = eps
        num_b = (h(R, t, blur + d) - h(R, t, blur - d)) / (2 * eps)
        assert np.abs(num_b - ev.d_blur[:, j]).max() <= tol * np.abs(ev.d_blur).max()
    num_d = (h(R, t, dil=0.3 + eps) - h(R, t, dil=0.3 - eps)) / (2 * eps)
    assert np.abs(num_d - ev.d_dilation).max() <= 1e-5 * np.abs(num_d).max()


def test_blurred_h_matches_a_supersampled_one(camera):
    # The model (strips, corners) against the H painted at 16 samples per pixel and blurred
    # there. The painting's fill rule widens the H by a few hundredths of a pixel: the model
    # is compared at its best dilation, which must be that small.
    R, t = look_at_pose(14.0, 40.0, 25.0, 0.0)
    S, sigma = 16, 1.2
    K = camera.K.copy()
    K[:2] *= S
    K[:2, 2] += (S - 1) / 2
    p = np.column_stack([HMarker().polygon(), np.zeros(12)]) @ R.T + t
    pp = (p @ K.T)[:, :2] / p[:, 2:3]
    img = np.zeros((camera.height * S, camera.width * S), np.uint8)
    cv2.fillPoly(img, [np.round(pp * 16).astype(np.int32)], 255, shift=4)
    fine = cv2.GaussianBlur(img.astype(np.float32) / 255, (0, 0), sigma * S)
    coarse = cv2.resize(fine, (camera.width, camera.height), interpolation=cv2.INTER_AREA)
    px = _pixels_near_edges(camera, R, t, 600, seed=3)
    truth = coarse[px.uv[:, 1].astype(int), px.uv[:, 0].astype(int)]
    total = (sigma ** 2 + 1 / 12) * np.eye(2)
    model = HModel(HMarker())
    rms = {d: float(np.sqrt(np.mean((model.evaluate(R, t, total, px, False, d).h - truth) ** 2)))
           for d in np.arange(-0.02, 0.081, 0.01)}
    best = min(rms, key=rms.get)
    assert abs(best) <= 0.06
    assert rms[best] < 0.003
    err = model.evaluate(R, t, total, px, False, best).h - truth
    assert np.abs(err).max() < 0.015


def test_undistortion_is_exact(distorted_camera):
    und = Undistorter(distorted_camera)
    rng = np.random.default_rng(1)
    uv = rng.uniform([0, 0], [639, 479], (500, 2))
    xy, jac = und.exact(uv)
    assert np.abs(xy - distorted_camera.pixels_to_normalized(uv)).max() * 560 < 1e-6
    h = 1e-3
    du = (distorted_camera.pixels_to_normalized(uv + [h, 0])
          - distorted_camera.pixels_to_normalized(uv - [h, 0])) / (2 * h)
    # The derivative is taken 0.01 px from the pixel (one Newton step before it): 1e-4.
    assert np.abs(du - jac[:, :, 0]).max() < 1e-4 * np.abs(jac).max()


def test_outline_of_a_view_partly_behind_the_camera(camera):
    # Looking along the pad from 1 m up: part of the H is behind the camera; what is drawn
    # stays in front of it and inside the lens model's domain.
    R, t = look_at_pose(1.2, 80.0, 0.0, 0.0)
    sides = outline_sides(HMarker(), Undistorter(camera), R, t)
    assert sides
    pts = np.vstack(sides)
    assert np.all(np.isfinite(pts))
    assert np.abs(pts).max() < 1e5


def test_ring_profile_is_one_on_the_ring_and_zero_off_it(camera):
    R, t = look_at_pose(20.0, 0.0, 0.0, 0.0)
    radii = (2.0, 2.3)
    pts = np.array([[2.15, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 3.5, 0.0]]) @ R.T + t
    uv = np.round(camera.project(pts))
    xy, jac = Undistorter(camera).exact(uv)
    value = ring_profile(R, t, np.eye(2) * 0.5, Pixels(uv, xy, jac, np.zeros(3)), radii)
    assert value[0] > 0.97 and value[1] < 1e-6 and value[2] < 1e-6


@pytest.mark.parametrize('jpeg', [None, 85])
def test_noise_measure_sees_white_and_jpeg_smoothed_noise(jpeg):
    rng = np.random.default_rng(2)
    clean = np.full((120, 160), 90.0)
    clean[:, 80:] = 200.0           # an edge among the pixels must not count
    noisy = np.clip(np.round(clean + rng.normal(0, 5.0, clean.shape)), 0, 255).astype(np.uint8)
    if jpeg:
        noisy = cv2.imdecode(cv2.imencode('.jpg', noisy, [cv2.IMWRITE_JPEG_QUALITY, jpeg])[1],
                             cv2.IMREAD_UNCHANGED)
    truth = np.std((noisy.astype(float) - clean)[:, 5:75])
    vv, uu = np.mgrid[4:116:3, 4:156:3]
    est = noise_sigma(noisy.astype(np.float32), np.column_stack([uu.ravel(), vv.ravel()]))
    assert est == pytest.approx(truth, rel=0.12)
    assert math.isnan(noise_sigma(noisy.astype(np.float32), np.zeros((3, 2))))


def test_local_jacobian_matches_finite_differences(camera):
    # By each line's marker coordinate and by the pixels' raw position (pinhole: exact).
    R, t = look_at_pose(20.0, 35.0, 30.0, 10.0, (0.1, -0.05))
    model = HModel(HMarker())
    px = _pixels_near_edges(camera, R, t)
    blur = np.array([[1.3, 0.2], [0.2, 0.9]])
    ev = model.evaluate(R, t, blur, px, dilation=0.3)
    d_lines, d_uv = model.local_jacobian(R, t, blur, px, ev, 0.3)
    eps = 1e-6
    for k in range(8):
        moved = [HModel(HMarker()) for _ in range(2)]
        moved[0].coords[k] += eps
        moved[1].coords[k] -= eps
        num = (moved[0].evaluate(R, t, blur, px, False, 0.3).h
               - moved[1].evaluate(R, t, blur, px, False, 0.3).h) / (2 * eps)
        # The corners' correlation is held (its change with the line: 4e-4 of the largest).
        assert np.abs(num - d_lines[:, k]).max() <= 1e-3 * np.abs(d_lines).max(), k
    und = Undistorter(camera)
    for j in range(2):
        h = []
        for sign in (1, -1):
            uv = px.uv.copy()
            uv[:, j] += sign * eps
            h.append(model.evaluate(R, t, blur, Pixels(uv, *und.exact(uv), px.values),
                                    False, 0.3).h)
        num = (h[0] - h[1]) / (2 * eps)
        assert np.abs(num - d_uv[:, j]).max() <= 1e-5 * np.abs(d_uv).max(), j
