# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""`helipad-pose detect` end to end on files."""

from importlib import metadata
import json
from pathlib import Path
import shutil
import subprocess
import sys

import cv2
from helipad_pose.tools.render import Imaging, look_at_pose, render, Scene
import numpy as np
import pytest
import yaml


def _one_line(stderr):
    """Return the one line a refusal prints: no traceback, no OpenCV/libpng/libjpeg chatter."""
    lines = stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith('helipad-pose'), stderr
    return lines[0]


def _cli(*args):
    return subprocess.run([sys.executable, '-m', 'helipad_pose.tools.cli', *args],
                          capture_output=True, text=True, timeout=120)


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
    assert _one_line(p.stderr).endswith('broken.png: not PNG or JPEG data')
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
    p = _cli('detect', str(d / 'a.png'), '--camera-info', str(cam), '--json',
             '--tone-curve', 'srgb')
    assert json.loads(p.stdout)['detected'] is True


def test_a_printed_h_of_4_9_cm(small_h_views, tmp_path):
    """Measure a 4.9 cm H, 45-125 px tall, 0.2-0.6 m away, given its size on the command line."""
    marker, camera, views = small_h_views
    cam = tmp_path / 'camera.yaml'
    cam.write_text(yaml.safe_dump(camera.to_dict()))
    paths = []
    for k, view in enumerate(views):
        paths.append(str(tmp_path / f'{k}.png'))
        cv2.imwrite(paths[-1], view.image)
    size = ['--marker-height', repr(marker.height), '--marker-width', repr(marker.width),
            '--marker-stroke', repr(marker.stroke), '--marker-crossbar', repr(marker.crossbar)]
    p = _cli('detect', *paths, '--camera-info', str(cam), '--json', *size)
    assert p.returncode == 0, p.stderr
    for line, view in zip(p.stdout.splitlines(), views):
        rec = json.loads(line)
        assert rec['detected'] is True, (rec, view.span_px)
        error = np.linalg.norm(np.array(rec['position']) - view.translation)
        assert error < 0.005 * np.linalg.norm(view.translation), (error, view.span_px)
        # The corners where they are, numbered for either answer of the H's half turn.
        corners = np.array(rec['corners'])
        assert min(np.abs(c - view.corners).max()
                   for c in (corners, np.roll(corners, 6, axis=0))) < 1.0
    # Its height alone leaves the ICAO strokes (0.4 m) on it: refused, saying why.
    p = _cli('detect', paths[0], '--camera-info', str(cam), '--marker-height', '0.04877')
    assert p.returncode == 2 and 'cross-arm thickness (0.4 m)' in _one_line(p.stderr)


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


# Issue 10 cases 14 and 16: hostile files, each one line on stderr and a non-zero exit.

def _png_declaring(path, width, height):
    """Return a valid greyscale PNG of ``width`` x ``height`` black pixels (it compresses)."""
    import struct
    import zlib

    def chunk(kind, body):
        crc = struct.pack('>I', zlib.crc32(kind + body))
        return struct.pack('>I', len(body)) + kind + body + crc
    z = zlib.compressobj(9)
    row = bytes(width + 1)                      # filter byte + pixels
    idat = b''.join(z.compress(row) for _ in range(height)) + z.flush()
    ihdr = struct.pack('>IIBBBBB', width, height, 8, 0, 0, 0, 0)
    path.write_bytes(b'\x89PNG\r\n\x1a\n' + chunk(b'IHDR', ihdr) + chunk(b'IDAT', idat)
                     + chunk(b'IEND', b''))
    return path


def test_oversized_png_is_refused_from_its_header(files, tmp_path):
    d, cam, _ = files
    huge = _png_declaring(tmp_path / 'huge.png', 40000, 40000)   # OpenCV asserted on this
    p = _cli('detect', str(huge), str(d / 'a.png'), '--camera-info', str(cam))
    assert p.returncode == 1
    assert 'huge.png' in _one_line(p.stderr) and '40000x40000' in p.stderr
    assert 'yes' in p.stdout                                   # the next image still processed


def test_oversized_png_is_not_decoded_before_the_check(tmp_path, files):
    """Check that a 20000x20000 file is refused from its header.

    It is under OpenCV's own limit: it used to be decoded in full (400 MB for grey) before the
    size check. Now the header is read first: the process stays small.
    """
    _, cam, _ = files
    big = _png_declaring(tmp_path / 'big.png', 20000, 20000)
    # VmHWM: this process's own peak (getrusage's ru_maxrss would include the parent's RSS
    # at fork time: Linux keeps it across exec).
    code = ('import sys\n'
            'from helipad_pose.tools.cli import main\n'
            'rc = main(sys.argv[1:])\n'
            'status = open("/proc/self/status").read()\n'
            'print(status.split("VmHWM:")[1].split()[0])\n'
            'sys.exit(rc)\n')
    p = subprocess.run([sys.executable, '-c', code, 'detect', str(big), '--camera-info',
                        str(cam), '--json'], capture_output=True, text=True, timeout=120)
    assert p.returncode == 1 and '20000x20000' in _one_line(p.stderr)
    assert int(p.stdout.split()[-1]) < 300_000, 'kB resident: the image was decoded'


def test_truncated_jpeg_is_refused_not_measured(files, tmp_path):
    d, cam, _ = files
    data = cv2.imencode('.jpg', cv2.imread(str(d / 'a.png')), [cv2.IMWRITE_JPEG_QUALITY, 95])[1]
    whole = tmp_path / 'whole.jpg'
    whole.write_bytes(data.tobytes())
    cut = tmp_path / 'cut.jpg'
    cut.write_bytes(data.tobytes()[:int(0.8 * data.size)])
    p = _cli('detect', str(whole), str(cut), '--camera-info', str(cam), '--json')
    assert p.returncode == 1
    assert 'cut.jpg' in _one_line(p.stderr) and 'truncated' in p.stderr
    rows = [json.loads(x) for x in p.stdout.splitlines()]
    assert [r['image'] for r in rows] == [str(whole)] and rows[0]['detected']


def test_damaged_png_and_missing_file_say_one_line(files, tmp_path):
    """Issue 10 case 16: no `libpng error` or `[ WARN:0@...] findDecoder` lines beside ours."""
    d, cam, _ = files
    data = (d / 'a.png').read_bytes()
    damaged = tmp_path / 'damaged.png'
    damaged.write_bytes(data[:200] + b'x' * (len(data) - 300) + data[-100:])  # IEND kept
    for path, says in ((damaged, 'corrupt'), (tmp_path / 'missing.png', 'No such file')):
        p = _cli('detect', str(path), '--camera-info', str(cam))
        assert p.returncode == 1
        line = _one_line(p.stderr)
        assert path.name in line and says in line


def test_binary_camera_file(files, tmp_path):
    d, _, _ = files
    junk = tmp_path / 'junk.yaml'
    junk.write_bytes(bytes(np.random.default_rng(0).integers(0, 256, 2000, dtype=np.uint8)))
    p = _cli('detect', str(d / 'a.png'), '--camera-info', str(junk))
    assert p.returncode == 2 and 'junk.yaml' in _one_line(p.stderr)
    broken = tmp_path / 'broken.yaml'
    broken.write_text('camera_matrix: [1, 2\nimage_width: 640\n')
    p = _cli('detect', str(d / 'a.png'), '--camera-info', str(broken))
    assert p.returncode == 2 and 'line 2' in _one_line(p.stderr)


def test_annotate_to_a_file_or_an_impossible_folder(files, tmp_path):
    d, cam, _ = files
    a_file = tmp_path / 'a_file'
    a_file.write_text('')
    for target in (a_file, a_file / 'sub', Path('/proc/helipad_pose_nope')):
        p = _cli('detect', str(d / 'a.png'), '--camera-info', str(cam), '--annotate',
                 str(target))
        assert p.returncode == 2 and '--annotate' in _one_line(p.stderr), target
        assert 'yes' not in p.stdout                     # refused before any work


def test_bad_arguments_are_one_line():
    p = _cli('detect', 'x.png', '--camera-info', 'c.yaml', '--method', 'magic')
    assert p.returncode == 2 and 'magic' in _one_line(p.stderr)
    p = _cli('detect', 'x.png', '--camera-info', 'c.yaml', '--tone-curve', 'gamma')
    assert p.returncode == 2 and 'gamma' in _one_line(p.stderr)
