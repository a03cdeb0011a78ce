# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""Image lines: the one fitter the detector and the pose methods share, and intersections."""

from helipad_pose import DegenerateGeometryError
from helipad_pose.core.lines import (fit_line, grid_from_lines, line_through, lines_from_grid,
                                     vanishing_point_lsq)
import numpy as np
import pytest


def _points_on(line_angle: float, offset: float, n: int, rng, sigma: float) -> np.ndarray:
    d = np.array([np.cos(line_angle), np.sin(line_angle)])
    normal = np.array([-d[1], d[0]])
    s = np.linspace(-50, 50, n)
    return s[:, None] * d + offset * normal + rng.normal(0, sigma, (n, 1)) * normal


@pytest.mark.parametrize('angle', [0.0, 0.3, np.pi / 2, 2.5])
def test_line_through_exact_points(angle, rng):
    pts = _points_on(angle, 7.0, 20, rng, 0.0)
    line = line_through(pts)
    assert np.hypot(*line[:2]) == pytest.approx(1.0)
    assert np.abs(pts @ line[:2] + line[2]).max() < 1e-9


def test_fit_line_drops_outliers(rng):
    pts = _points_on(0.4, -3.0, 60, rng, 0.2)
    bad = pts[:6] + np.array([[4.0, -5.0]])    # a neighbouring edge leaking in
    fit = fit_line(np.vstack([pts, bad]))
    assert fit is not None
    line, rms, kept = fit
    # Fitted to the inliers: the true line's normal and offset within the noise.
    truth = line_through(_points_on(0.4, -3.0, 60, rng, 0.0))
    sign = np.sign(line[:2] @ truth[:2])
    assert np.degrees(np.arccos(min(1.0, abs(line[:2] @ truth[:2])))) < 0.5
    assert sign * line[2] == pytest.approx(truth[2], abs=0.2)
    assert rms < 0.5 and len(kept) <= 62
    assert fit_line(pts[:2]) is None


def test_grid_from_lines_and_back(rng):
    xs, ys = np.array([-0.9, -0.5, 0.5, 0.9]), np.array([1.5, 0.2, -0.2, -1.5])
    grid = np.stack(np.meshgrid(xs, ys), axis=-1)          # grid[i, j] = (x_j, y_i)
    lines_a, lines_b = lines_from_grid(grid)
    assert np.allclose(grid_from_lines(lines_a, lines_b), grid)
    vp = vanishing_point_lsq(lines_a)                       # parallel lines: vp at infinity
    assert abs(vp[2]) < 1e-9
    with pytest.raises(DegenerateGeometryError):
        grid_from_lines(lines_a, lines_a)


def test_vanishing_point_of_two_lines_lies_on_both():
    """A partial view measures two lines of a set: their meeting point, not a row vector."""
    lines = np.array([[1.0, 0.0, -10.0], [0.0, 1.0, -20.0]])
    v = vanishing_point_lsq(lines)
    assert v[:2] / v[2] == pytest.approx([10.0, 20.0], abs=1e-9)
