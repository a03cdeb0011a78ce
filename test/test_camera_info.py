# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""Pairing images with CameraInfo messages.

Same stamp first, else the latest of the size; bounded memory and short messages whatever a
peer sends.
"""

import threading
from types import SimpleNamespace

from helipad_pose import ImageFormatError
from helipad_pose.core.camera_info import CameraInfoStore
import pytest


def _info(fx, width=640, height=480, p_fx=None):
    k = [fx, 0.0, width / 2, 0.0, fx, height / 2, 0.0, 0.0, 1.0]
    pf = fx if p_fx is None else p_fx
    return SimpleNamespace(width=width, height=height, k=k, d=[0.0] * 5,
                           distortion_model='plumb_bob',
                           p=[pf, 0.0, width / 2, 0.0, 0.0, pf, height / 2, 0.0, 0, 0, 1, 0])


def test_same_stamp_first_then_latest_of_the_size():
    store = CameraInfoStore()
    store.add(_info(500.0), 1_000)
    store.add(_info(600.0), 2_000)
    store.add(_info(300.0, 320, 240), 2_000)        # same stamp, another size
    assert store.lookup(1_000, 640, 480).fx == 500.0           # its own stamp
    assert store.lookup(2_000, 640, 480).fx == 600.0
    assert store.lookup(2_000, 320, 240).fx == 300.0
    assert store.lookup(3_000, 640, 480).fx == 600.0           # no such stamp: the latest
    assert store.lookup(1_000, 320, 240).fx == 300.0           # stamp of another size
    with pytest.raises(ImageFormatError, match='no camera_info for a 800x600 image'):
        store.lookup(1_000, 800, 600)
    with pytest.raises(ImageFormatError, match='no camera_info received yet'):
        CameraInfoStore().lookup(0, 640, 480)


def test_repeats_are_not_read_again_and_changes_are_reported():
    store = CameraInfoStore()
    cal, new = store.add(_info(500.0), 1)
    assert new and cal.camera is not None
    cal2, new = store.add(_info(500.0), 2)
    assert not new and cal2.camera is cal.camera and cal2.stamp_ns == 2
    bad = _info(500.0)
    bad.k = [0.0] * 9
    cal, new = store.add(bad, 3)
    assert new and cal.camera is None and 'focal' in cal.problem
    with pytest.raises(ImageFormatError, match='invalid camera_info'):
        store.lookup(3, 640, 480)
    assert store.status() == (1, False)


def test_a_broken_calibration_is_read_and_reported_once():
    # NaN != NaN: compared as numbers, a NaN calibration looked new on every message and was
    # parsed, refused and logged again at the camera's rate.
    store = CameraInfoStore()
    bad = _info(float('nan'))
    cal, new = store.add(bad, 1)
    assert new and cal.camera is None and cal.problem
    _, new = store.add(_info(float('nan')), 2)
    assert not new


def test_rectified_switch_rereads_what_is_stored():
    store = CameraInfoStore()
    store.add(_info(500.0, p_fx=450.0), 1)
    assert store.lookup(1, 640, 480).fx == 500.0
    store.set_rectified(True)
    assert store.lookup(1, 640, 480).fx == 450.0
    store.set_rectified(False)
    assert store.lookup(1, 640, 480).fx == 500.0


def test_bounded_whatever_a_peer_sends():
    """Issue 10 case 11: 3000 image sizes keep a handful, and the message stays short."""
    store = CameraInfoStore(max_sizes=8, max_stamps=64)
    for n in range(3000):
        store.add(_info(500.0, 64 + n, 48 + n), n)
    assert store.status()[0] == 8
    with pytest.raises(ImageFormatError) as err:
        store.lookup(10**9, 20, 20)
    assert len(str(err.value)) < 120 and 'and 4 more' in str(err.value)
    assert store.lookup(2999, 64 + 2999, 48 + 2999).width == 64 + 2999
    with pytest.raises(ImageFormatError):
        store.lookup(0, 64, 48)                         # the oldest size was forgotten


def test_concurrent_adds_and_lookups():
    """Issue 10 case 18: one thread adds (the executor), one looks up (the worker)."""
    store = CameraInfoStore()
    errors, stop = [], threading.Event()

    def add():
        n = 0
        while not stop.is_set():
            store.add(_info(500.0, 64 + n % 50, 48), n)
            n += 1

    th = threading.Thread(target=add)
    th.start()
    try:
        for n in range(20000):
            try:
                store.lookup(n, 1000, 1000)
            except ImageFormatError:
                pass
            except Exception as err:  # noqa: BLE001 - what the test is looking for
                errors.append(err)
    finally:
        stop.set()
        th.join()
    assert not errors
    assert store.status() == (8, True)
