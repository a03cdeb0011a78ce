# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""Detector + estimator on rendered images with exact ground truth, negatives and bad input."""

from concurrent.futures import ThreadPoolExecutor
import zlib

from helipad_pose import Camera, Estimator, HMarker, ImageFormatError
from helipad_pose.core.detection import DetectorConfig
from helipad_pose.core.evaluation import orientation_error_deg, relative_position_error
from helipad_pose.core.frames import rotation_angle
from helipad_pose.core.marker import OUTLINE_GRID_INDEX
from helipad_pose.tools.render import Imaging, look_at_pose, render, Scene
import numpy as np
import pytest


def _errors(det, r):
    """Relative position error and orientation error (degrees, modulo the H's symmetry)."""
    return (relative_position_error(det.position, r.translation),
            orientation_error_deg(det.rotation, r.rotation))


CONDITIONS = [
    # id, camera, distance, tilt, azimuth, scene, imaging, pos tol, rot tol (deg)
    ('near-oblique', 'vga', 12.0, 35.0, 20.0, Scene(), Imaging(blur_sigma=0.7, noise_sigma=3),
     0.004, 0.5),
    ('straight-down', 'vga', 10.0, 0.0, 50.0, Scene(), Imaging(blur_sigma=0.7, noise_sigma=3),
     0.004, 0.5),
    ('steep-65', 'vga', 15.0, 65.0, -30.0, Scene(), Imaging(blur_sigma=0.7, noise_sigma=3),
     0.01, 1.0),
    ('far-50m', 'vga', 50.0, 30.0, 10.0, Scene(), Imaging(blur_sigma=0.8, noise_sigma=4),
     0.02, 3.0),
    ('blur-noise-jpeg', 'vga', 20.0, 25.0, 70.0, Scene(texture='asphalt'),
     Imaging(blur_sigma=1.5, noise_sigma=8, jpeg_quality=80), 0.01, 1.5),
    ('distorted-raw', 'distorted', 10.0, 20.0, -60.0, Scene(),
     Imaging(blur_sigma=0.7, noise_sigma=3), 0.004, 0.5),
    ('helideck', 'vga', 18.0, 40.0, 5.0, Scene(marker=HMarker.helideck(), letters=True),
     Imaging(blur_sigma=0.8, noise_sigma=3, colour=True), 0.006, 0.8),
    ('dark-on-light', 'vga', 12.0, 30.0, 100.0, Scene(polarity='dark'),
     Imaging(blur_sigma=0.8, noise_sigma=3), 0.004, 0.5),
    ('full-hd', 'hd', 40.0, 45.0, 15.0, Scene(letters=True),
     Imaging(blur_sigma=1.0, noise_sigma=4, colour=True, jpeg_quality=90), 0.005, 0.6),
    ('motion-blur', 'vga', 15.0, 20.0, 0.0, Scene(),
     Imaging(motion_blur=4.0, motion_angle=0.5, noise_sigma=3), 0.006, 1.0),
]


def _camera(kind, distorted_camera):
    if kind == 'vga':
        return Camera.from_fov(640, 480, 60.0)
    if kind == 'hd':
        return Camera.from_fov(1920, 1080, 70.0)
    return distorted_camera


@pytest.mark.parametrize('name, cam, dist, tilt, az, scene, imaging, pos_tol, rot_tol',
                         CONDITIONS, ids=[c[0] for c in CONDITIONS])
def test_detects_with_accuracy(name, cam, dist, tilt, az, scene, imaging, pos_tol, rot_tol,
                               distorted_camera):
    camera = _camera(cam, distorted_camera)
    R, t = look_at_pose(dist, tilt, az, roll_deg=5.0, offset=(0.05, -0.04))
    # The seed follows the condition's name, not its place in the list: adding or reordering
    # conditions does not change the images the others are tested on.
    r = render(camera, R, t, scene, imaging, seed=zlib.crc32(name.encode()))
    assert r.visible
    det = Estimator(camera, scene.marker).process(r.image)
    assert det is not None, name
    pos, rot = _errors(det, r)
    assert pos <= pos_tol and rot <= rot_tol, (pos, rot)
    assert det.reprojection_rms < 1.0
    assert det.polarity == scene.polarity
    # Corners are reported in the input (raw) image, in the marker's corner order.
    flipped = np.array([r.grid[3 - i, 3 - j] for i, j in OUTLINE_GRID_INDEX])
    assert min(np.abs(det.corners - r.corners).max(), np.abs(det.corners - flipped).max()) < 1.0
    # Covariance is a proper covariance and admits the actual error.
    assert np.all(np.linalg.eigvalsh(det.covariance) > 0)
    sd = np.sqrt(np.diag(det.covariance)[:3])
    assert np.all(np.abs(det.position - r.translation) < 6 * sd + 1e-3 * dist)


def test_raw_distorted_is_as_accurate_as_rectified(distorted_camera):
    """Check a distorting lens against an ideal one.

    The same view, detected on the raw image with the distortion model, is as accurate as
    through an ideal lens.
    """
    R, t = look_at_pose(14.0, 30.0, 40.0, offset=(0.25, 0.2))  # off-centre: strong distortion
    ideal = distorted_camera.without_distortion()
    errs = {}
    for name, cam in (('raw', distorted_camera), ('rectified', ideal)):
        r = render(cam, R, t, Scene(), Imaging(blur_sigma=0.7, noise_sigma=2), seed=5)
        det = Estimator(cam).process(r.image)
        assert det is not None
        errs[name] = _errors(det, r)
    assert errs['raw'][0] < 0.004 and errs['raw'][1] < 0.5
    assert errs['raw'][0] < 2 * errs['rectified'][0] + 1e-3
    # Ignoring the distortion instead is clearly worse.
    r = render(distorted_camera, R, t, Scene(), Imaging(blur_sigma=0.7, noise_sigma=2), seed=5)
    naive = Estimator(ideal).process(r.image)
    assert naive is None or _errors(naive, r)[0] > 3 * errs['raw'][0]


def test_paper_method_through_the_detector(camera):
    R, t = look_at_pose(15.0, 40.0, 30.0)
    r = render(camera, R, t, Scene(), Imaging(blur_sigma=0.7, noise_sigma=2), seed=3)
    det = Estimator(camera, method='paper').process(r.image)
    assert det is not None and det.method == 'paper'
    assert _errors(det, r)[0] < 0.05
    # Straight down the paper's vanishing points are (nearly) at infinity: on exact corners it
    # raises (test_pose); on a real image it must either refuse, saying why, or still be
    # accurate -- never a wrong answer.
    R, t = look_at_pose(10.0, 0.0, 0.0)
    r = render(camera, R, t, Scene(), Imaging(blur_sigma=0.7), seed=3)
    found = Estimator(camera, method='paper').search(r.image, exhaustive=False)
    det = found.best
    if det is None:
        assert 'paper' in found.rejection
    else:
        pos, rot = _errors(det, r)
        assert pos < 0.01 and rot < 1.0, (pos, rot)


@pytest.mark.parametrize('scene', [
    Scene(show_h=False),
    Scene(show_h=False, letters=True),
    Scene(show_h=False, texture='asphalt', letters=True),
    Scene(show_h=False, polarity='dark', letters=True),
], ids=['circle+perimeter', 'letters', 'asphalt', 'dark-pad'])
def test_no_detection_without_an_h(scene, camera):
    rng = np.random.default_rng(11)
    for k in range(4):
        R, t = look_at_pose(rng.uniform(6, 40), rng.uniform(0, 60), rng.uniform(-180, 180))
        r = render(camera, R, t, scene, Imaging(blur_sigma=0.8, noise_sigma=4), seed=k)
        found = Estimator(camera, scene.marker).search(r.image)
        assert found.detections == () and found.best is None
        assert found.rejection


def test_other_marker_proportions_are_rejected(camera):
    """A helideck H is not an ICAO H (its range would come out wrong), and vice versa."""
    for real, configured in ((HMarker.helideck(), HMarker()), (HMarker(), HMarker.helideck())):
        for k, (dist, tilt) in enumerate(((20.0, 20.0), (30.0, 45.0), (45.0, 10.0))):
            R, t = look_at_pose(dist * real.size / 3.0, tilt, 25.0 * k)
            r = render(camera, R, t, Scene(marker=real), Imaging(blur_sigma=0.8, noise_sigma=3),
                       seed=k)
            assert Estimator(camera, real).process(r.image) is not None
            assert Estimator(camera, configured).process(r.image) is None


def test_several_markers_best_first(camera):
    R, t = look_at_pose(20.0, 20.0, 0.0, offset=(-0.2, 0.0))
    left = render(camera, R, t, Scene(), Imaging(noise_sigma=2), seed=1).image
    R2, t2 = look_at_pose(35.0, 20.0, 0.0, offset=(0.2, 0.0))
    right = render(camera, R2, t2, Scene(), Imaging(noise_sigma=2), seed=2).image
    both = left.copy()
    both[:, 320:] = right[:, 320:]
    found = Estimator(camera).search(both).detections
    assert len(found) == 2
    assert found[0].score >= found[1].score
    assert found[0].distance == pytest.approx(np.linalg.norm(t), rel=0.01)
    assert found[1].distance == pytest.approx(np.linalg.norm(t2), rel=0.02)


def test_symmetry_choice_is_consistent(camera):
    """Marker +y toward the image top by default; a reference rotation overrides the hint."""
    R, t = look_at_pose(15.0, 25.0, 170.0)  # marker +y points down the image
    r = render(camera, R, t, Scene(), Imaging(noise_sigma=2), seed=4)
    est = Estimator(camera)
    det = est.process(r.image)
    assert det.rotation[1, 1] < 0  # marker +y has a component toward image up (-y optical)
    det_ref = est.process(r.image, reference_rotation=R)
    assert rotation_angle(det_ref.rotation.T @ R) < np.radians(1.0)


def test_one_estimator_serves_several_threads(camera):
    """Give each thread its own outcome: the same numbers as one call after another.

    Two threads search a mix of images with and without an H through one estimator (OpenCV
    releases the GIL, so their searches overlap); every outcome must be the one a single
    thread gets for that image.
    """
    images = []
    for k, (dist, tilt, az) in enumerate([(12.0, 30.0, 20.0), (25.0, 45.0, -70.0),
                                          (8.0, 0.0, 140.0)]):
        R, t = look_at_pose(dist, tilt, az)
        images.append(render(camera, R, t, Scene(), Imaging(noise_sigma=2), seed=k).image)
        images.append(render(camera, R, t, Scene(show_h=False, letters=True),
                             Imaging(noise_sigma=2), seed=k).image)
    est = Estimator(camera)
    alone = [est.search(img, exhaustive=False) for img in images]
    assert [o.best is not None for o in alone] == [True, False] * 3
    with ThreadPoolExecutor(max_workers=2) as pool:
        shared = list(pool.map(lambda img: est.search(img, exhaustive=False), images * 3))
    for k, out in enumerate(shared):
        ref = alone[k % len(images)]
        assert out.rejection == ref.rejection
        assert len(out.detections) == len(ref.detections)
        for d, d_ref in zip(out.detections, ref.detections):
            np.testing.assert_array_equal(d.position, d_ref.position)
            np.testing.assert_array_equal(d.corners, d_ref.corners)
        assert out.times.accepted == len(out.detections) and out.elapsed_ms > 0


ENCODINGS = ['mono8', 'mono16', 'bgr8', 'rgb8', 'bgra8', 'rgba8']


@pytest.mark.parametrize('encoding', ENCODINGS)
def test_all_encodings_agree(encoding, camera):
    import cv2
    R, t = look_at_pose(15.0, 30.0, 20.0)
    r = render(camera, R, t, Scene(), Imaging(noise_sigma=2, colour=True), seed=6)
    bgr = r.image
    img = {
        'mono8': cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY),
        'mono16': cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY).astype(np.uint16) * 257,
        'bgr8': bgr,
        'rgb8': bgr[..., ::-1].copy(),
        'bgra8': cv2.cvtColor(bgr, cv2.COLOR_BGR2BGRA),
        'rgba8': cv2.cvtColor(bgr, cv2.COLOR_BGR2RGBA),
    }[encoding]
    det = Estimator(camera).process(img, encoding=encoding)
    assert det is not None
    assert np.linalg.norm(det.position - t) / np.linalg.norm(t) < 0.004


@pytest.mark.parametrize('image, encoding', [
    (np.zeros((0, 0), np.uint8), None),
    (np.zeros((1, 1), np.uint8), None),
    (np.zeros((480, 640), np.complex64), None),
    (np.zeros((480, 640), bool), None),
    (np.zeros((480, 640, 2), np.uint8), None),
    (np.zeros((480, 640, 3), np.uint8), 'mono8'),
    (np.zeros((480, 640), np.uint8), 'fancy'),
    (np.full((480, 640), np.nan, np.float32), None),
    (np.zeros((100000, 100000), np.uint8)[:1, :1].repeat(9000, 0).repeat(9000, 1), None),
    (np.zeros((240, 320), np.uint8), None),  # wrong size for the calibration
    ('not an image', None),
])
def test_garbage_input_is_a_clear_error(image, encoding, camera):
    with pytest.raises(ImageFormatError):
        Estimator(camera).process(image, encoding=encoding)


@pytest.mark.parametrize('image', [
    np.zeros((480, 640), np.uint8),
    np.full((480, 640), 255, np.uint8),
    np.random.default_rng(0).integers(0, 256, (480, 640)).astype(np.uint8),
    np.random.default_rng(1).normal(0.5, 0.3, (480, 640)).astype(np.float32),
])
def test_featureless_or_random_images_give_none(image, camera):
    assert Estimator(camera).process(image) is None


def test_config_validation():
    with pytest.raises(ValueError):
        DetectorConfig(polarity='purple')
    with pytest.raises(ValueError):
        DetectorConfig(min_contrast=float('nan'))
    with pytest.raises(ValueError):
        Estimator(Camera.from_fov(640, 480, 60.0), method='magic')


def test_polarity_option(camera):
    R, t = look_at_pose(12.0, 30.0, 0.0)
    r = render(camera, R, t, Scene(polarity='dark'), Imaging(noise_sigma=2), seed=8)
    assert Estimator(camera, config=DetectorConfig(polarity='dark')).process(r.image) is not None
    assert Estimator(camera, config=DetectorConfig(polarity='light')).process(r.image) is None
