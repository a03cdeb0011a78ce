"""Shared fixtures: cameras and rendered views with exact ground truth."""

import numpy as np
import pytest

from helipad_pose import Camera


@pytest.fixture
def camera():
    """A 640×480 pinhole camera, 60° horizontal field of view."""
    return Camera.from_fov(640, 480, 60.0)


@pytest.fixture
def distorted_camera():
    """A 640×480 camera with noticeable barrel distortion (plumb_bob)."""
    return Camera.from_intrinsics(560.0, 558.0, 322.0, 238.0, 640, 480,
                                  D=[-0.28, 0.09, 0.0008, -0.0006, 0.0])


@pytest.fixture
def rng():
    return np.random.default_rng(12345)
