# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""Shared fixtures: cameras and rendered views with exact ground truth."""

import os


# MAVLink 2 framing for every pymavlink import in the tests (pymavlink reads this on import;
# the bridge sets it too, before its own import).
os.environ.setdefault('MAVLINK20', '1')

from helipad_pose.ros.common import use_shipped_dds_profile  # noqa: E402, I100

# The executables load the shipped Fast DDS profile unless one is set; the tests' own
# participants (the peers, the flights' simulated camera) too, before any is made (Fast DDS
# reads the variable once a process).
use_shipped_dds_profile()

from helipad_pose import Camera, HMarker  # noqa: E402, I100
from helipad_pose.tools.render import Imaging, look_at_pose, render, Scene  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402


#: A printed H 4.877 cm tall in the ICAO proportions (0.6 as wide, strokes 2/15 of its height).
SMALL_H = HMarker(height=0.04877, width=0.6 * 0.04877, stroke=0.04877 * 0.4 / 3,
                  crossbar=0.04877 * 0.4 / 3)


@pytest.fixture(scope='module')
def private_ros_domain():
    """Run the module's ROS graph on a domain of its own; return the domain.

    Flights publish /clock and absolute topics: another flight or test on the machine's domain
    would answer for them. A ROS_DOMAIN_ID set by the caller is kept (it is theirs); without
    one, 1-101 from the process id (the DDS ports stay below Linux's ephemeral range).
    """
    domain = int(os.environ.get('ROS_DOMAIN_ID') or 1 + os.getpid() % 101)
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv('ROS_DOMAIN_ID', str(domain))
        yield domain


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


@pytest.fixture
def small_h_views(distorted_camera):
    """Return the 4.9 cm H dark on a light sheet, seen 45, 90 and 125 px tall (0.6-0.2 m away).

    (marker, camera, the three renders): the distorted camera, off the vertical and the image
    centre.
    """
    views = []
    for span, tilt, azimuth, seed in ((45, 20.0, 30.0, 1), (90, 35.0, -60.0, 2),
                                      (125, 10.0, 120.0, 3)):
        R, t = look_at_pose(distorted_camera.fx * SMALL_H.height / span, tilt, azimuth, 0.0,
                            (0.1, -0.05))
        views.append(render(distorted_camera, R, t,
                            Scene(marker=SMALL_H, polarity='dark', perimeter=False,
                                  texture='asphalt'),
                            Imaging(blur_sigma=0.7, noise_sigma=2.0, colour=True), seed=seed))
    assert [40 < v.span_px < 150 for v in views] == [True] * 3, [v.span_px for v in views]
    return SMALL_H, distorted_camera, views
