"""Camera model: YAML/CameraInfo loading, validation, distortion round trips."""

from types import SimpleNamespace

import numpy as np
import pytest
import yaml

from helipad_pose import CalibrationError, Camera, DegenerateGeometryError


def _write(tmp_path, data):
    p = tmp_path / 'cam.yaml'
    p.write_text(yaml.safe_dump(data))
    return p


def test_yaml_round_trip(tmp_path, distorted_camera):
    p = _write(tmp_path, distorted_camera.to_dict())
    cam = Camera.from_yaml(p)
    np.testing.assert_array_equal(cam.K, distorted_camera.K)
    np.testing.assert_array_equal(cam.D, distorted_camera.D)
    assert (cam.width, cam.height, cam.distortion_model) == (640, 480, 'plumb_bob')


def test_from_camera_info_duck_typed():
    msg = SimpleNamespace(k=[500.0, 0, 320, 0, 500, 240, 0, 0, 1], d=[], width=640, height=480,
                          distortion_model='')
    cam = Camera.from_camera_info(msg)
    assert cam.fx == 500 and not cam.has_distortion


@pytest.mark.parametrize('change, message', [
    (lambda d: d['camera_matrix'].update(data=[0, 0, 320, 0, 500, 240, 0, 0, 1]), 'focal'),
    (lambda d: d['camera_matrix'].update(data=[-5, 0, 320, 0, 500, 240, 0, 0, 1]), 'focal'),
    (lambda d: d['camera_matrix'].update(data=[float('nan')] + [0] * 8), 'NaN'),
    (lambda d: d['camera_matrix'].update(data=[500, 0, 320, 0, 500, 240]), 'entries'),
    (lambda d: d['distortion_coefficients'].update(data=[0.1, 0.2, 0.3]), 'coefficients'),
    (lambda d: d.update(distortion_model='fancy_lens'), 'unknown distortion model'),
    (lambda d: d['projection_matrix'].update(data=[1, 2, 3]), 'projection_matrix'),
    (lambda d: d.pop('camera_matrix'), 'missing'),
])
def test_invalid_calibrations_raise_clear_errors(tmp_path, camera, change, message):
    data = camera.to_dict()
    data['distortion_coefficients']['data'] = [0.0] * 5
    change(data)
    with pytest.raises(CalibrationError, match=message):
        Camera.from_yaml(_write(tmp_path, data))


def test_unreadable_and_non_yaml_files(tmp_path):
    with pytest.raises(CalibrationError, match='cannot read'):
        Camera.from_yaml(tmp_path / 'missing.yaml')
    bad = tmp_path / 'bad.yaml'
    bad.write_text('just a string')
    with pytest.raises(CalibrationError, match='mapping'):
        Camera.from_yaml(bad)


@pytest.mark.parametrize('model, D', [
    ('plumb_bob', [-0.3, 0.12, 0.001, -0.002, -0.02]),
    ('rational_polynomial', [0.2, -0.05, 0.001, 0.001, 0.01, 0.5, -0.02, 0.03]),
    ('equidistant', [0.05, -0.01, 0.003, -0.001]),
])
def test_distortion_round_trip(model, D):
    cam = Camera.from_intrinsics(600, 602, 330, 245, 640, 480, D=D, distortion_model=model)
    u, v = np.meshgrid(np.linspace(5, 635, 12), np.linspace(5, 475, 9))
    px = np.column_stack([u.ravel(), v.ravel()])
    xy = cam.pixels_to_normalized(px)
    np.testing.assert_allclose(cam.normalized_to_pixels(xy), px, atol=1e-6)
    assert np.abs(cam.pixels_to_ideal(px) - px).max() > 1.0  # the distortion is real


def test_plumb_bob_matches_opencv_projection():
    import cv2
    cam = Camera.from_intrinsics(600, 600, 320, 240, 640, 480, D=[-0.3, 0.1, 0.001, -0.001, 0.01])
    pts = np.array([[0.3, -0.2, 2.0], [-0.5, 0.4, 3.0], [0.0, 0.0, 1.0]])
    ref, _ = cv2.projectPoints(pts, np.zeros(3), np.zeros(3), cam.K, cam.D)
    np.testing.assert_allclose(cam.project(pts), ref.reshape(-1, 2), atol=1e-9)


def test_project_rejects_points_behind(camera):
    with pytest.raises(DegenerateGeometryError):
        camera.project(np.array([[0.0, 0.0, -1.0]]))


def test_rescaled_camera_keeps_geometry(camera):
    half = camera.with_size(320, 240)
    p = np.array([[0.2, 0.1, 5.0]])
    full_px = camera.project(p)[0]
    np.testing.assert_allclose(half.project(p)[0], (full_px + 0.5) / 2 - 0.5, atol=1e-9)
