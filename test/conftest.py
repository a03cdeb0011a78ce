# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""Shared fixtures: cameras and rendered views with exact ground truth."""

import os


# MAVLink 2 framing for every pymavlink import in the tests (pymavlink reads this on import;
# the bridge sets it too, before its own import).
os.environ.setdefault('MAVLINK20', '1')

from helipad_pose import Camera  # noqa: E402, I100
import numpy as np  # noqa: E402
import pytest  # noqa: E402


@pytest.fixture
def camera():
    """Return a 640×480 pinhole camera, 60° horizontal field of view."""
    return Camera.from_fov(640, 480, 60.0)


@pytest.fixture
def distorted_camera():
    """Return a 640×480 camera with noticeable barrel distortion (plumb_bob)."""
    return Camera.from_intrinsics(560.0, 558.0, 322.0, 238.0, 640, 480,
                                  D=[-0.28, 0.09, 0.0008, -0.0006, 0.0])


@pytest.fixture
def rng():
    return np.random.default_rng(12345)
