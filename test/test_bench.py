"""Smoke tests of the benchmark scripts (tiny sizes): they run and report real numbers."""

import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / 'bench'))

import compare  # noqa: E402
import detector_benchmark  # noqa: E402


def test_compare_quick(tmp_path):
    assert compare.main(['--quick', '--out', str(tmp_path)]) == 0
    text = (tmp_path / 'BENCHMARKS_quick.md').read_text()
    assert '| 1 | 640x480 | helipad_pose |' in text and '| 1 | 640x480 | aruco |' in text
    import json
    res = json.loads((tmp_path / 'results.json').read_text())
    speed = {(r['threads'], r['detector']): r for r in res['speed']}
    assert speed[('1', 'helipad_pose')]['detected'] and speed[('1', 'aruco')]['detected']
    assert speed[('1', 'helipad_pose')]['median_ms'] > 0
    if compare.pupil_apriltags is not None:
        assert speed[('1', 'apriltag')]['detected']
    found = [r for r in res['accuracy'] if r['found']]
    assert len(found) >= 4
    assert max(r['robust_pos'] for r in found) < 0.05


def test_detector_benchmark_quick(capsys):
    out = detector_benchmark.run(4, 2)
    rows = out['results']['robust']
    assert len(rows) == 4 and out['negatives']['robust'] == 0
    assert sum(r['found'] for r in rows) >= 3
    detector_benchmark.report(out)
    assert 'method robust' in capsys.readouterr().out


@pytest.mark.parametrize('size', ['640x480'])
def test_scenes_have_the_same_marker_size(size):
    img_h, cam = compare.h_scene(size, 0)
    img_t, _, _, _ = compare.tag_scene(size, 0, compare.cv2.aruco.DICT_4X4_50)
    assert img_h.shape[:2] == img_t.shape[:2] == (cam.height, cam.width)
