# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""Smoke tests of the benchmark scripts (tiny sizes): they run and report real numbers."""

import importlib
from pathlib import Path
import sys

import pytest


ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / 'bench'))

compare = importlib.import_module('compare')
detector_benchmark = importlib.import_module('detector_benchmark')
tags = importlib.import_module('tags')


@pytest.mark.slow
def test_compare_quick(tmp_path):
    assert compare.main(['--quick', '--out', str(tmp_path)]) == 0
    text = (tmp_path / 'BENCHMARKS_quick.md').read_text()
    for ground in compare.GROUNDS:
        assert f'| 1 | 640x480 | {ground} | helipad_pose |' in text
        assert f'| 1 | 640x480 | {ground} | aruco |' in text
    import json
    res = json.loads((tmp_path / 'results.json').read_text())
    speed = {(r['threads'], r['ground'], r['detector']): r for r in res['speed']}
    for ground in compare.GROUNDS:
        h = speed[('1', ground, 'helipad_pose')]
        assert h['detected'] and speed[('1', ground, 'aruco')]['detected']
        assert h['median_ms'] > 0
        # The cost split by stage adds up to most of the same calls' time (the rest: image
        # conversion and bookkeeping).
        assert 0.5 * h['stages_call_ms'] < sum(h['stages_ms'].values()) <= h['stages_call_ms']
        if compare.pupil_apriltags is not None:
            assert speed[('1', ground, 'apriltag')]['detected']
    found = [r for r in res['accuracy'] if r['found']]
    assert len(found) >= 4
    assert max(r['robust_pos'] for r in found) < 0.05


@pytest.mark.skipif(tags.pupil_apriltags is None, reason='bench extra not installed')
def test_apriltag_detector_is_freed_before_its_families():
    """The C detector's destroy reads its families: they must still be alive then.

    pupil-apriltags' own order (families first) is a use-after-free that corrupted the heap
    of the full benchmark run.
    """
    det = tags.AprilTagDetector(families='tag36h11')
    real = det.libc
    calls = []

    class Recorder:

        def __getattr__(self, name):
            fn = getattr(real, name)
            fn.restype = None

            def call(*args):
                calls.append(name)
                return fn(*args)
            return call

    det.libc = Recorder()
    del det
    assert calls == ['apriltag_detector_destroy', 'tag36h11_destroy']


@pytest.mark.slow
def test_detector_benchmark_quick(capsys):
    out = detector_benchmark.run(4, 2)
    rows = out['results']['robust']
    assert len(rows) == 4 and out['negatives']['robust'] == 0
    assert sum(r['found'] for r in rows) >= 3
    detector_benchmark.report(out)
    assert 'method robust' in capsys.readouterr().out


@pytest.mark.parametrize('size', ['640x480', '1920x1080'])
def test_scenes_have_the_same_marker_size(size):
    """Check that the H and the tag cover the same pixels (a fair speed comparison).

    Measured on the images, the H's leg length and the tag's side agree with each other and
    with MARKER_PX (both foreshortened alike by the same tilt).
    """
    from helipad_pose import Estimator
    import numpy as np

    img_h, cam = compare.h_scene(size, 0)
    img_t, _, _, _ = compare.tag_scene(size, 0, compare.cv2.aruco.DICT_4X4_50)
    assert img_h.shape[:2] == img_t.shape[:2] == (cam.height, cam.width)
    det = Estimator(cam).process(img_h)
    assert det is not None
    g = det.grid
    h_px = np.mean([np.linalg.norm(g[0, j] - g[3, j]) for j in (0, 3)])  # the two outer legs
    aruco = compare.cv2.aruco.ArucoDetector(
        compare.cv2.aruco.getPredefinedDictionary(compare.cv2.aruco.DICT_4X4_50),
        compare.cv2.aruco.DetectorParameters())
    corners, ids, _ = aruco.detectMarkers(img_t)
    assert ids is not None and len(corners) == 1
    q = corners[0].reshape(4, 2)
    tag_px = np.mean([np.linalg.norm(q[i] - q[(i + 1) % 4]) for i in range(4)])
    assert abs(h_px - tag_px) < 0.1 * tag_px, (h_px, tag_px)
    for px in (h_px, tag_px):
        assert 0.8 * compare.MARKER_PX < px <= 1.05 * compare.MARKER_PX, px
