"""`helipad-pose detect` end to end on files."""

import json
import shutil
import subprocess
import sys
from importlib import metadata
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

from helipad_pose.tools.render import Imaging, Scene, look_at_pose, render


def _cli(*args):
    return subprocess.run([sys.executable, '-m', 'helipad_pose.tools.cli', *args], capture_output=True,
                          text=True, timeout=120)


@pytest.fixture
def files(tmp_path, distorted_camera):
    cam_file = tmp_path / 'camera.yaml'
    cam_file.write_text(yaml.safe_dump(distorted_camera.to_dict()))
    R, t = look_at_pose(14.0, 30.0, 20.0)
    good = render(distorted_camera, R, t, Scene(), Imaging(noise_sigma=2, colour=True), seed=1)
    cv2.imwrite(str(tmp_path / 'a.png'), good.image)
    empty = render(distorted_camera, R, t, Scene(show_h=False), Imaging(noise_sigma=2), seed=2)
    cv2.imwrite(str(tmp_path / 'b.png'), empty.image)
    (tmp_path / 'broken.png').write_bytes(b'not a png')
    return tmp_path, cam_file, t


def test_json_lines_in_input_order(files):
    d, cam, t = files
    p = _cli('detect', str(d / 'a.png'), str(d / 'b.png'), '--camera-info', str(cam), '--json',
             '--annotate', str(d / 'out'))
    assert p.returncode == 0, p.stderr
    lines = [json.loads(x) for x in p.stdout.splitlines()]
    assert [x['image'] for x in lines] == [str(d / 'a.png'), str(d / 'b.png')]
    a, b = lines
    assert a['detected'] is True
    assert np.linalg.norm(np.array(a['position']) - t) < 0.05
    assert len(a['orientation']) == 4 and len(a['corners']) == 12
    assert a['reprojection_rms_px'] < 1.0 and a['elapsed_ms'] > 0
    assert b == {'image': str(d / 'b.png'), 'detected': False, 'position': None,
                 'orientation': None, 'reprojection_rms_px': None, 'corners': None,
                 'elapsed_ms': b['elapsed_ms']}
    annotated = cv2.imread(str(d / 'out' / 'a.png'))
    assert annotated.shape == (480, 640, 3)
    assert np.abs(annotated.astype(int) - cv2.imread(str(d / 'a.png')).astype(int)).max() > 100


def test_bad_image_reported_others_processed(files):
    d, cam, _ = files
    p = _cli('detect', str(d / 'broken.png'), str(d / 'a.png'), '--camera-info', str(cam))
    assert p.returncode == 1
    assert 'cannot read image' in p.stderr and 'broken.png' in p.stderr
    assert 'yes' in p.stdout  # the table row of a.png


def test_bad_camera_file(files, tmp_path):
    d, _, _ = files
    bad = tmp_path / 'bad.yaml'
    bad.write_text('image_width: 640\nimage_height: 480\n')
    p = _cli('detect', str(d / 'a.png'), '--camera-info', str(bad))
    assert p.returncode == 2 and 'camera_matrix' in p.stderr


def test_marker_and_method_options(files):
    d, cam, _ = files
    p = _cli('detect', str(d / 'a.png'), '--camera-info', str(cam), '--json', '--method', 'paper')
    assert json.loads(p.stdout)['detected'] is True
    # The helideck H is not what is in the image: rejected, not mis-measured.
    p = _cli('detect', str(d / 'a.png'), '--camera-info', str(cam), '--json',
             '--marker-height', '4.0', '--marker-width', '3.0', '--marker-stroke', '0.75',
             '--marker-crossbar', '0.75')
    assert json.loads(p.stdout)['detected'] is False
    p = _cli('detect', str(d / 'a.png'), '--camera-info', str(cam), '--marker-stroke', '5')
    assert p.returncode == 2 and 'stroke' in p.stderr


def test_console_script_is_installed():
    try:
        eps = metadata.entry_points(group='console_scripts')
    except Exception:  # pragma: no cover
        pytest.skip('no package metadata')
    names = {e.name: e.value for e in eps if e.value.startswith('helipad_pose')}
    if not names:
        pytest.skip('helipad_pose is not installed in this environment (source checkout only)')
    assert names['helipad-pose'] == 'helipad_pose.tools.cli:main'
    script = Path(sys.executable).parent / 'helipad-pose'
    assert script.exists() or shutil.which('helipad-pose') is not None
