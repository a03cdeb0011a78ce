# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""Errors against ground truth: the one definition replay, tests and benchmarks share."""

import math

from helipad_pose.core.evaluation import (orientation_error_deg, percentile,
                                          position_error, relative_position_error, view_tilt_deg)
from helipad_pose.core.frames import exp_so3
from helipad_pose.core.marker import HALF_TURN
from helipad_pose.tools.render import look_at_pose
import numpy as np
import pytest


def test_position_errors():
    truth = np.array([3.0, 0.0, 4.0])
    assert position_error(truth + [0.0, 0.3, 0.4], truth) == pytest.approx(0.5)
    assert relative_position_error(truth + [0.0, 0.3, 0.4], truth) == pytest.approx(0.1)
    assert math.isnan(relative_position_error([1.0, 0.0, 0.0], np.zeros(3)))


def test_orientation_error_is_modulo_the_half_turn():
    R, _ = look_at_pose(10.0, 30.0, 20.0)
    small = exp_so3(np.radians([0.0, 0.0, 2.0])) @ R
    assert orientation_error_deg(small, R) == pytest.approx(2.0, abs=1e-9)
    # The H turned by 180° about its normal is the same observation: no error ...
    assert orientation_error_deg(R @ HALF_TURN, R) == pytest.approx(0.0, abs=1e-6)
    assert orientation_error_deg(small @ HALF_TURN, R) == pytest.approx(2.0, abs=1e-6)
    # ... unless the symmetry is not wanted.
    assert orientation_error_deg(R @ HALF_TURN, R, symmetric=False) == pytest.approx(180.0)
    # A half turn about another axis is a real error.
    assert orientation_error_deg(R @ np.diag([1.0, -1.0, -1.0]), R) == pytest.approx(180.0)


def test_view_tilt():
    for tilt in (0.0, 25.0, 60.0):
        R, _ = look_at_pose(10.0, tilt, 40.0, roll_deg=7.0)
        assert view_tilt_deg(R) == pytest.approx(tilt, abs=1e-6)


def test_percentile_ignores_non_finite_and_is_nan_when_empty():
    assert percentile([1.0, 2.0, 3.0, math.nan, math.inf], 50) == 2.0
    assert percentile(iter([4.0, 0.0]), 100) == 4.0
    assert math.isnan(percentile([], 50)) and math.isnan(percentile([math.nan], 95))
