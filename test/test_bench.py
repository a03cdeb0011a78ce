# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""Smoke tests of the benchmark scripts (tiny sizes): they run and report real numbers."""

import importlib
from pathlib import Path
import sys

import cv2
import pytest


ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / 'bench'))

compare = importlib.import_module('compare')
compare_scenes = importlib.import_module('compare_scenes')
detector_benchmark = importlib.import_module('detector_benchmark')
tags = importlib.import_module('tags')


@pytest.mark.slow
def test_compare_quick(tmp_path):
    assert compare.main(['--quick', '--out', str(tmp_path)]) == 0
    text = (tmp_path / 'BENCHMARKS_quick.md').read_text()
    for ground in compare_scenes.GROUNDS:
        assert f'| 1 | 640x480 | {ground} | helipad_pose |' in text
        assert f'| 1 | 640x480 | {ground} | aruco |' in text
    import json
    res = json.loads((tmp_path / 'results.json').read_text())
    speed = {(r['threads'], r['ground'], r['detector']): r for r in res['speed']}
    for ground in compare_scenes.GROUNDS:
        h = speed[('1', ground, 'helipad_pose')]
        assert h['detected'] and speed[('1', ground, 'aruco')]['detected']
        assert h['median_ms'] > 0
        # The cost split by stage adds up to most of the same calls' time (the rest: image
        # conversion and bookkeeping).
        assert 0.5 * h['stages_call_ms'] < sum(h['stages_ms'].values()) <= h['stages_call_ms']
        if tags.pupil_apriltags is not None:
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

    img_h, cam = compare_scenes.h_scene(size, 0)
    img_t, _, _, _ = compare_scenes.tag_scene(size, 0, cv2.aruco.DICT_4X4_50)
    assert img_h.shape[:2] == img_t.shape[:2] == (cam.height, cam.width)
    det = Estimator(cam).process(img_h)
    assert det is not None
    g = det.grid
    h_px = np.mean([np.linalg.norm(g[0, j] - g[3, j]) for j in (0, 3)])  # the two outer legs
    aruco = cv2.aruco.ArucoDetector(
        cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50),
        cv2.aruco.DetectorParameters())
    corners, ids, _ = aruco.detectMarkers(img_t)
    assert ids is not None and len(corners) == 1
    q = corners[0].reshape(4, 2)
    tag_px = np.mean([np.linalg.norm(q[i] - q[(i + 1) % 4]) for i in range(4)])
    assert abs(h_px - tag_px) < 0.1 * tag_px, (h_px, tag_px)
    for px in (h_px, tag_px):
        assert 0.8 * compare_scenes.MARKER_PX < px <= 1.05 * compare_scenes.MARKER_PX, px


conditions_benchmark = importlib.import_module('conditions_benchmark')
small_h_benchmark = importlib.import_module('small_h_benchmark')
tag_accuracy = importlib.import_module('tag_accuracy')
scoring = importlib.import_module('scoring')
report = importlib.import_module('report')
diagnose = importlib.import_module('diagnose')


def _section(text, name):
    start, end = f'<!-- bench:{name} -->', f'<!-- /bench:{name} -->'
    assert text.count(start) == 1 and text.count(end) == 1
    return text.split(start)[1].split(end)[0]


def test_conditions_benchmark_quick(tmp_path):
    """The smoke run scores real detections and fills its own section, twice the same."""
    import json
    md = tmp_path / 'B.md'
    md.write_text('# Benchmarks\n\n<!-- bench:compare -->\nspeed\n<!-- /bench:compare -->\n')
    for _ in range(2):
        assert conditions_benchmark.main(['--quick', '--diagnose', '--out', str(md),
                                          '--json', str(tmp_path / 'r.json')]) == 0
    text = md.read_text()
    assert _section(text, 'compare').strip() == 'speed'
    section = _section(text, 'conditions')
    res = json.loads((tmp_path / 'r.json').read_text())
    assert set(res) == {'none', 'legs', 'glint'}
    ref = res['none']['rows']
    assert len(ref) == 2 and all(r['found'] and r['pos'] < 0.01 and r['rot'] < 1 for r in ref)
    assert not any(n['false_positive'] for c in res.values() for n in c['negatives'])
    legs = [r['measured']['legs_h'] for r in res['legs']['rows']]
    assert all(0.009 < v < 0.101 for v in legs), legs
    assert '| none | 2/2 (100 %) | 0 | 0/1 |' in section
    for r in res['glint']['rows']:
        assert r['found'] or r['lost'][0] in diagnose.STAGE_ORDER


def test_small_h_benchmark_quick(tmp_path):
    md = tmp_path / 'B.md'
    assert small_h_benchmark.main(['--quick', '--out', str(md)]) == 0
    section = _section(md.read_text(), 'small_h')
    for lo, hi in small_h_benchmark.BINS:
        assert f'| {lo}-{hi} | ' in section
    import numpy as np
    rows = small_h_benchmark.run(1, False)
    assert [len(v) for v in rows.values()] == [1, 1, 1, 1]
    heights = [v[0]['height'] for v in rows.values()]
    assert all(lo <= h < hi for h, (lo, hi) in zip(heights, small_h_benchmark.BINS))
    assert np.all(np.diff(heights) > 0)


@pytest.mark.skipif(tags.pupil_apriltags is None, reason='bench extra not installed')
def test_tag_accuracy_quick(tmp_path):
    md = tmp_path / 'B.md'
    assert tag_accuracy.main(['--quick', '--out', str(md)]) == 0
    section = _section(md.read_text(), 'tag_accuracy')
    assert section.count('| blur 0.8, noise 3 |') == len(tag_accuracy.BINS)


@pytest.mark.skipif(tags.pupil_apriltags is None, reason='bench extra not installed')
def test_tag_pose_pipeline_is_exact_and_the_tags_corners_are_right():
    """Check the tags' pose pipeline on exact corners and noiseless renders.

    Exact corners give the exact pose; on a noiseless render both tags' corners (AprilTag's
    shifted by its +0.5 pixel convention and reordered) lie within 0.4 px of the truth.
    """
    import numpy as np
    from helipad_pose.tools.render import Imaging, look_at_pose, render, Scene
    pos, rot = tag_accuracy.exact_corner_error(10)
    assert pos < 1e-8 and rot < 1e-4
    cam = tag_accuracy.camera()
    R, t = look_at_pose(14.0, 30.0, 25.0, 5.0, (0.05, 0.03))
    truth = cam.project(tags.tag_object_points(3.0) @ R.T + t)
    for name in tag_accuracy.TAGS:
        scene = Scene(texture='asphalt', show_h=False, circle=False, perimeter=False,
                      pad=False, tag=tags.tag_cells(name), tag_side=3.0)
        corners = tags.TagDetector(name).corners(render(cam, R, t, scene, Imaging()).image)
        assert corners is not None
        err = np.linalg.norm(corners - truth, axis=1)
        assert err.max() < 0.4, (name, err)
        # The mean offset (what a wrong pixel convention would show) is small.
        assert np.linalg.norm((corners - truth).mean(axis=0)) < 0.1, name


def test_chi_square_quantile_and_pose_error():
    import math
    import numpy as np
    from helipad_pose.core.evaluation import HALF_TURN
    from helipad_pose.core.frames import exp_so3
    assert scoring.chi2_quantile(0.9, 2) == pytest.approx(-2 * math.log(0.1), rel=1e-9)
    assert scoring.CHI2_6 == pytest.approx(20.06, abs=0.01)
    R = exp_so3([0.3, -0.2, 0.1])
    t = np.array([1.0, 2.0, 10.0])
    small = exp_so3([1e-3, 0.0, -2e-3])
    e = scoring.pose_error(small @ R @ HALF_TURN, t + [0.01, 0, 0], R, t)
    assert e == pytest.approx([0.01, 0, 0, 1e-3, 0, -2e-3], abs=1e-9)
    with pytest.raises(ValueError):
        scoring.chi2_quantile(0.5, 3)


def test_scores_judge_wrong_poses_and_the_covariance():
    import numpy as np
    from types import SimpleNamespace
    from helipad_pose.core.frames import exp_so3
    R, t = exp_so3([0.1, 0.2, 0.3]), np.array([0.0, 0.0, 20.0])
    cov = np.diag([0.01 ** 2] * 3 + [1e-3 ** 2] * 3)

    def det(dt, drot):
        return SimpleNamespace(position=t + dt, rotation=exp_so3(drot) @ R, covariance=cov,
                               reprojection_rms=0.3)
    good = scoring.score(det([0.02, 0, 0], [0, 0, 1e-3]), R, t)
    assert good['within_3sigma'] and good['within_chi2'] and not good['wrong']
    assert good['mahalanobis2'] == pytest.approx(4 + 1)
    bad = scoring.score(det([0.0, 0, 1.2], [0, 0, 0]), R, t)
    assert bad['wrong'] and not bad['within_3sigma'] and bad['pos'] == pytest.approx(0.06)
    turned = scoring.score(det([0, 0, 0], [0, 0, np.radians(6)]), R, t)
    assert turned['wrong'] and turned['rot'] == pytest.approx(6)
    s = scoring.summary([good, bad, turned, {'found': False}])
    assert (s['n'], s['found'], s['wrong']) == (4, 3, 2)
    assert s['within_3sigma'] == pytest.approx(1 / 3)


def test_write_section_replaces_only_its_own(tmp_path):
    md = tmp_path / 'B.md'
    report.write_section(md, 'a', 'first')
    report.write_section(md, 'b', 'second')
    report.write_section(md, 'a', 'third\nline')
    text = md.read_text()
    assert _section(text, 'a').strip() == 'third\nline'
    assert _section(text, 'b').strip() == 'second'
    assert text.index('bench:a') < text.index('bench:b')


def test_diagnosis_names_the_stage_that_lost_the_h():
    """Check the diagnosis on misses whose cause is known.

    A helideck H searched as the ICAO one fails the cross ratios; a blank frame has no region
    where the H would be.
    """
    from helipad_pose import Camera, Estimator, HMarker
    from helipad_pose.tools.render import Imaging, look_at_pose, render, Scene
    cam = Camera.from_fov(640, 480, 60.0)
    R, t = look_at_pose(20.0, 20.0, 30.0)
    est = Estimator(cam)
    deck = render(cam, R, t, Scene(marker=HMarker.helideck()), Imaging(blur_sigma=0.8))
    assert est.process(deck.image) is None
    assert diagnose.missed(est, deck.image, deck.corners)[0] == 'checks'
    blank = render(cam, R, t, Scene(show_h=False), Imaging(blur_sigma=0.8))
    assert diagnose.missed(est, blank.image, blank.corners)[0] == 'regions'


def test_the_docs_quote_a_run_without_its_files():
    assert report.this_run(['--quick', '--out', 'x.md', '--json=r.json', '--frames', '4']) == \
        '--quick --frames 4'
    assert report.this_run([]) == 'default'
