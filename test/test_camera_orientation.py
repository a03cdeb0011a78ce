# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""A gimballed camera's orientation by image stamp (core.camera_orientation), without ROS."""

import math
import threading

from helipad_pose.core.camera_orientation import OrientationHistory
from helipad_pose.core.errors import CalibrationError
from helipad_pose.core.frames import quaternion_from_matrix, rot_x, rot_z, rotation_angle
import numpy as np
import pytest


S = 1_000_000_000          # one second, ns
BASE = rot_x(math.radians(-90.0))


def _q(R):
    return quaternion_from_matrix(R)


def test_exact_interpolated_nearest_and_none():
    h = OrientationHistory(max_offset_s=0.05, max_gap_s=0.2)
    h.add(10 * S, _q(BASE))
    h.add(10 * S + S // 10, _q(rot_z(math.radians(20.0)) @ BASE))
    np.testing.assert_allclose(h.at(10 * S), BASE, atol=1e-12)
    # Half way between two reports 0.1 s apart: half the turn.
    mid = h.at(10 * S + S // 20)
    assert math.degrees(rotation_angle(mid @ BASE.T)) == pytest.approx(10.0)
    # After the last report: the nearest, within 50 ms; beyond, none.
    assert h.at(10 * S + S // 10 + 40_000_000) is not None
    assert h.at(10 * S + S // 10 + 60_000_000) is None
    assert h.at(10 * S - 60_000_000) is None
    # Two reports too far apart are not interpolated across.
    h.add(11 * S, _q(BASE))
    assert h.at(10 * S + S // 2) is None
    np.testing.assert_allclose(h.at(11 * S - 30_000_000), BASE, atol=1e-12)


def test_the_extrinsics_of_an_image_or_why_there_are_none():
    h = OrientationHistory()
    with pytest.raises(CalibrationError, match='no report yet'):
        h.extrinsics(5 * S, np.zeros(3))
    h.add(5 * S, _q(BASE))
    ext = h.extrinsics(5 * S, np.array([0.1, 0.0, -0.05]))
    np.testing.assert_allclose(ext.rotation, BASE, atol=1e-12)
    np.testing.assert_allclose(ext.translation, [0.1, 0.0, -0.05])
    with pytest.raises(CalibrationError, match=r'within 0.05 s of the image stamp 6.000 s'):
        h.extrinsics(6 * S, np.zeros(3))
    h.max_offset_s = 1.5                      # changed at runtime (the node's parameter)
    assert h.extrinsics(6 * S, np.zeros(3)) is not None


def test_out_of_order_replaced_and_bounded():
    h = OrientationHistory(size=4)
    for k in (3, 1, 2, 0):
        h.add(k * S, _q(rot_z(0.1 * k) @ BASE))
    h.add(2 * S, _q(BASE))                     # the same stamp again: replaced
    np.testing.assert_allclose(h.at(2 * S), BASE, atol=1e-12)
    h.add(4 * S, _q(BASE))                     # a fifth report: the oldest goes
    assert h.at(0) is None and h.at(S) is not None


@pytest.mark.parametrize('q', [(0.0, 0.0, 0.0, 0.0), (math.nan, 0.0, 0.0, 1.0)])
def test_a_quaternion_that_is_no_rotation_is_refused(q):
    with pytest.raises(CalibrationError):
        OrientationHistory().add(S, q)


def test_settings_that_cannot_be():
    with pytest.raises(ValueError):
        OrientationHistory(max_offset_s=-1.0)
    with pytest.raises(ValueError):
        OrientationHistory(size=1)


def test_reports_and_lookups_from_two_threads():
    h = OrientationHistory(size=64)
    stop = threading.Event()

    def writer():
        k = 0
        while not stop.is_set():
            h.add(k * S // 100, _q(rot_z(0.001 * k) @ BASE))
            k += 1
    t = threading.Thread(target=writer)
    t.start()
    try:
        found = 0
        for _ in range(2000):
            R = h.at(5 * S // 100)
            found += R is not None
            if R is not None:
                assert abs(np.linalg.det(R) - 1.0) < 1e-9
    finally:
        stop.set()
        t.join()
    assert h.at(0) is None                      # long gone from a 64-report history
