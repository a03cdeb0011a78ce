# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""Camera model: YAML/CameraInfo loading, validation, distortion round trips."""

from types import SimpleNamespace

from helipad_pose import CalibrationError, Camera, DegenerateGeometryError
import numpy as np
import pytest
import yaml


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


def _info(cam, P=None, binning=(0, 0), roi=(0, 0, 0, 0)):
    """Build a duck-typed CameraInfo of ``cam`` (full sensor), optional P, binning, roi."""
    P = np.hstack([cam.K, np.zeros((3, 1))]) if P is None else np.asarray(P)
    return SimpleNamespace(
        width=cam.width, height=cam.height, k=cam.K.ravel().tolist(), d=cam.D.tolist(),
        distortion_model=cam.distortion_model, p=P.ravel().tolist(),
        binning_x=binning[0], binning_y=binning[1],
        roi=SimpleNamespace(x_offset=roi[0], y_offset=roi[1], width=roi[2], height=roi[3]))


RAW = Camera.from_intrinsics(900.0, 905.0, 641.0, 479.0, 1280, 960,
                             D=[-0.25, 0.08, 0.0005, -0.0004, 0.0])
POINTS = np.array([[0.4, -0.3, 3.0], [-0.6, 0.5, 4.0], [0.05, 0.02, 2.0], [1.0, 0.7, 5.0]])


def test_rectified_input_uses_P_without_distortion():
    P = np.array([[850.0, 0, 630.0, 0], [0, 850.0, 470.0, 0], [0, 0, 1, 0]])
    raw = Camera.from_camera_info(_info(RAW, P))
    assert raw.has_distortion and raw.fx == 900.0            # image_raw: K and D
    rect = Camera.from_camera_info(_info(RAW, P), rectified=True)
    assert not rect.has_distortion
    np.testing.assert_array_equal(rect.K, P[:, :3])
    # A stereo right camera's P carries the baseline in its fourth column: the pose stays in
    # this camera's own rectified frame, so the 3x3 part is all that is used.
    P_right = P.copy()
    P_right[0, 3] = -850.0 * 0.12
    np.testing.assert_array_equal(Camera.from_camera_info(_info(RAW, P_right), True).K, P[:, :3])
    with pytest.raises(CalibrationError, match='P = 0'):
        Camera.from_camera_info(_info(RAW, np.zeros((3, 4))), rectified=True)


@pytest.mark.parametrize('binning, roi', [
    ((2, 2), (0, 0, 0, 0)), ((1, 1), (200, 120, 640, 480)), ((2, 2), (200, 120, 640, 480)),
    ((4, 2), (0, 0, 1280, 960)), ((0, 0), (0, 0, 0, 0))],
    ids=['binning2', 'roi', 'roi+binning2', 'binning4x2', 'none'])
def test_binning_and_roi_follow_the_camera_info_conventions(binning, roi):
    """Map delivered pixels to windows of sensor pixels.

    Binned pixel u covers sensor pixels roi_x + b*u ... roi_x + b*u + b - 1 (centres at
    integer coordinates).
    """
    cam = Camera.from_camera_info(_info(RAW, binning=binning, roi=roi))
    bx, by = max(binning[0], 1), max(binning[1], 1)
    rw, rh = (roi[2], roi[3]) if roi[2] else (RAW.width, RAW.height)
    assert (cam.width, cam.height) == (rw // bx, rh // by)
    full = RAW.project(POINTS)
    expected = np.column_stack([(full[:, 0] - roi[0] - (bx - 1) / 2) / bx,
                                (full[:, 1] - roi[1] - (by - 1) / 2) / by])
    np.testing.assert_allclose(cam.project(POINTS), expected, atol=1e-9)
    np.testing.assert_allclose(cam.pixels_to_normalized(expected),
                               POINTS[:, :2] / POINTS[:, 2:], atol=1e-9)


def test_roi_may_put_the_principal_point_outside_the_crop():
    cam = Camera.from_camera_info(_info(RAW, roi=(700, 520, 400, 300)))
    assert cam.K[0, 2] < 0 and cam.K[1, 2] < 0       # a corner crop: legitimate


@pytest.mark.parametrize('binning, roi, message', [
    ((-1, 1), (0, 0, 0, 0), 'binning'),
    ((1, 1), (1000, 0, 640, 480), 'not inside'),
    ((1, 1), (0, 0, 0, 480), 'not inside'),
    ((2000, 1), (0, 0, 0, 0), 'empty'),
])
def test_invalid_binning_and_roi(binning, roi, message):
    with pytest.raises(CalibrationError, match=message):
        Camera.from_camera_info(_info(RAW, binning=binning, roi=roi))
