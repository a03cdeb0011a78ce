# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""Marker geometry: grid, corners, cross ratios, validation."""

from helipad_pose import HMarker, MarkerError
from helipad_pose.core.frames import rot_z
from helipad_pose.core.marker import cross_ratio, HALF_TURN, OUTLINE_CONVEX, OUTLINE_SIDE_LINE
import numpy as np
import pytest


def test_icao_cross_ratios_match_the_paper():
    m = HMarker()
    assert round(m.cross_ratio_a, 4) == 0.0816
    assert round(m.cross_ratio_b, 3) == 0.585
    assert m.cross_ratio_a == pytest.approx(0.16 / 1.96, rel=1e-12)
    assert m.cross_ratio_b == pytest.approx(1.69 / 2.89, rel=1e-12)


def test_helideck_marker_is_valid_and_distinct():
    m = HMarker.helideck()
    assert (m.height, m.width, m.stroke, m.crossbar) == (4.0, 3.0, 0.75, 0.75)
    assert m.cross_ratio_a == pytest.approx(0.5625 / 5.0625)
    assert abs(m.cross_ratio_a - HMarker().cross_ratio_a) > 0.02


def test_grid_and_corners_layout():
    m = HMarker(height=3.0, width=1.8, stroke=0.4, crossbar=0.3)
    assert m.grid.shape == (4, 4, 3)
    np.testing.assert_allclose(m.grid[0, 0], [-0.9, 1.5, 0.0])
    np.testing.assert_allclose(m.grid[2, 1], [-0.5, -0.15, 0.0])
    assert m.corners.shape == (12, 3)
    # Four re-entrant corners, at the cross arm's inner ends.
    assert sum(not c for c in OUTLINE_CONVEX) == 4
    # Outline is counter-clockwise seen from +z, and its area is the H's area.
    x, y = m.polygon().T
    area = 0.5 * np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y)
    assert area == pytest.approx(2 * 0.4 * 3.0 + (1.8 - 0.8) * 0.3)
    # 12 sides: 6 on A lines, 6 on B lines, every line used.
    assert sorted(set(OUTLINE_SIDE_LINE)) == [('A', i) for i in range(4)] + \
        [('B', j) for j in range(4)]


def test_half_turn_maps_the_h_onto_itself():
    """Turn every grid point by HALF_TURN: the grid read backwards (the 180° symmetry)."""
    m = HMarker(height=3.0, width=1.8, stroke=0.4, crossbar=0.3)
    np.testing.assert_array_equal(m.grid @ HALF_TURN, m.grid[::-1, ::-1] + 0.0)
    np.testing.assert_allclose(HALF_TURN, rot_z(np.pi), atol=1e-15)
    assert not HALF_TURN.flags.writeable


def test_cross_ratio_is_projective_invariant():
    pts = np.array([[0.0, 0], [0.4, 0], [1.4, 0], [1.8, 0]])
    H = np.array([[1.1, 0.2, 3.0], [0.1, 0.9, -1.0], [0.05, 0.02, 1.0]])
    hp = np.column_stack([pts, np.ones(4)]) @ H.T
    proj = hp[:, :2] / hp[:, 2:]
    assert cross_ratio(proj) == pytest.approx(cross_ratio(pts), rel=1e-12)


@pytest.mark.parametrize('dims', [
    {'height': 0.0}, {'width': -1.0}, {'stroke': float('nan')},
    {'width': 1.0, 'stroke': 0.5}, {'height': 1.0, 'crossbar': 1.0}])
def test_invalid_dimensions_raise(dims):
    with pytest.raises(MarkerError):
        HMarker(**dims)
