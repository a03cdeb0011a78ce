# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""The camera's tone curve undone: grey levels to linear light, and back for residuals."""

from helipad_pose.core.tone import from_linear, grey_per_light, srgb_to_linear, to_linear
from helipad_pose.tools.camera_effects import srgb_encode
import numpy as np
import pytest


def test_srgb_round_trip_and_ends():
    v = np.linspace(0.0, 1.0, 1001)
    assert np.allclose(srgb_encode(srgb_to_linear(v)), v, atol=2e-6)
    lin = to_linear(np.array([0.0, 128.0, 255.0, 300.0]), 'srgb')
    assert lin[0] == 0.0 and lin[2] == pytest.approx(255.0) and lin[3] == lin[2]
    # Mid grey is a fifth of the light.
    assert lin[1] == pytest.approx(255.0 * 0.2158605, rel=1e-5)
    levels = np.arange(256.0)
    assert np.allclose(from_linear(to_linear(levels, 'srgb'), 'srgb'), levels, atol=1e-3)
    # Beyond both ends (a model's overshoot) the curve goes on, monotonic.
    over = from_linear(np.array([-5.0, 0.0, 255.0, 300.0]), 'srgb')
    assert np.all(np.diff(over) > 0) and over[1] == 0.0
    same = np.arange(5.0)
    assert np.array_equal(to_linear(same, 'linear'), same)
    assert np.array_equal(from_linear(same, 'linear'), same)
    with pytest.raises(ValueError, match='tone curve'):
        to_linear(same, 'gamma')


def test_grey_per_light_is_the_curve_s_derivative():
    light = np.array([0.5, 3.0, 10.0, 55.0, 128.0, 250.0])
    grey = grey_per_light(light, 'srgb')

    step = (from_linear(light + 0.01, 'srgb') - from_linear(light - 0.01, 'srgb')) / 0.02
    assert np.allclose(grey, step, rtol=2e-3)
    # A grey level's noise is 2.4 times more light at white than at mid grey.
    white, mid = grey_per_light(np.array([255.0, to_linear(np.array([128.0]), 'srgb')[0]]),
                                'srgb')
    assert mid / white == pytest.approx(2.45, rel=0.01)
    assert grey_per_light(light, 'linear') is None
    with pytest.raises(ValueError, match='tone curve'):
        grey_per_light(light, 'gamma')
