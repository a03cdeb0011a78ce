# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""The photometric refinement on rendered views: convergence, accuracy, uncertainty, failures."""

import math

from helipad_pose import Camera, Estimator, HMarker, ImageFormatError
from helipad_pose.core.evaluation import orientation_error_deg, position_error
from helipad_pose.core.frames import exp_so3, log_so3
from helipad_pose.core.marker import HALF_TURN
from helipad_pose.core.photometric import (PhotometricConfig, PhotometricError,
                                           PhotometricRefiner, pixels, start)
from helipad_pose.core.pose.uncertainty import photometric_covariance, PoseGate
from helipad_pose.tools.render import Imaging, look_at_pose, render, Scene
import numpy as np
import pytest


MARKER = HMarker()
EASY = Imaging(blur_sigma=0.8, noise_sigma=3)
HARD = Imaging(blur_sigma=1.5, noise_sigma=6, jpeg_quality=85)
#: χ²₆'s 99.73 % point: 3 σ in six dimensions.
CHI2_6_3SIGMA = 20.06


def ring(marker=MARKER):
    """Return the radii of the circle the renderer paints around the H."""
    inner = 1.15 * 0.5 * math.hypot(marker.height, marker.width)
    return inner, inner + 0.1 * marker.size


def view(camera, height_px, tilt=25.0, azimuth=30.0, roll=5.0, offset=(0.03, -0.02)):
    """Return a pose with the H about ``height_px`` tall in the image."""
    return look_at_pose(MARKER.height * camera.fx / height_px, tilt, azimuth, roll, offset)


def shot(camera, R, t, imaging=EASY, seed=1, scene=Scene()):
    return render(camera, R, t, scene, imaging, seed=seed).image.astype(np.float32)


def errors(fit, R, t):
    """(position error, fraction of range; orientation error, degrees)."""
    return (position_error(fit.translation, t) / np.linalg.norm(t),
            orientation_error_deg(fit.rotation, R))


def perturbed(R, t, camera, px, deg, seed=0):
    """Return the pose moved by about ``px`` pixels sideways and ``deg`` degrees."""
    rng = np.random.default_rng(seed)
    axis = rng.normal(size=3)
    shift = rng.normal(size=2)
    shift *= px / np.linalg.norm(shift) * t[2] / camera.fx
    return (exp_so3(np.radians(deg) * axis / np.linalg.norm(axis)) @ R,
            t + np.array([shift[0], shift[1], 0.0]))


def error_vector(fit, R, t):
    """[x y z rx ry rz] of the fit minus the truth (the covariance's frame)."""
    if np.trace(fit.rotation.T @ R) < np.trace(fit.rotation.T @ R @ HALF_TURN):
        R = R @ HALF_TURN
    return np.concatenate([fit.translation - t, log_so3(fit.rotation @ R.T)])


@pytest.fixture(scope='module')
def cam():
    return Camera.from_fov(640, 480, 60.0)


@pytest.fixture(scope='module')
def refiner(cam):
    return PhotometricRefiner(cam, config=PhotometricConfig(ring_m=ring()))


@pytest.mark.parametrize('height', [30, 80, 200])
def test_converges_from_perturbed_starts(cam, refiner, height):
    R, t = view(cam, height)
    img = shot(cam, R, t)
    reference = refiner.refine(img, R, t)
    for px, deg in ((1.0, 1.0), (2.0, 2.0), (3.0, 3.0)):
        for seed in range(2):
            fit = refiner.refine(img, *perturbed(R, t, cam, px, deg, seed))
            assert fit.converged
            # The minimum found from the truth: well inside its uncertainty.
            e = np.concatenate([fit.translation - reference.translation,
                                log_so3(fit.rotation @ reference.rotation.T)])
            assert e @ np.linalg.solve(reference.covariance, e) < 1.0, (px, deg, seed)


def test_a_start_too_far_is_refused_not_followed(cam, refiner):
    R, t = view(cam, 30)
    img = shot(cam, R, t)
    for seed in range(3):
        try:
            fit = refiner.refine(img, *perturbed(R, t, cam, 6.0, 3.0, seed))
        except PhotometricError as err:
            assert err.reason in ('diverged', 'no_contrast')
        else:
            # Found its way back, or says it cannot be trusted.
            pos, rot = errors(fit, R, t)
            assert (pos < 0.01 and rot < 5.0) or not fit.is_consistent()


@pytest.mark.parametrize('sigma', [0.8, 1.0, 1.5, 2.5])
def test_measures_the_rendered_blur(cam, refiner, sigma):
    # (Sharper than about 0.7 px the pixel's own box, which the model takes for a
    # Gaussian, makes the measured blur too small: 0.35-0.55 px for 0.6.)
    R, t = view(cam, 90)
    fit = refiner.refine(shot(cam, R, t, Imaging(blur_sigma=sigma, noise_sigma=2)), R, t)
    assert fit.blur_sigma_px == pytest.approx(sigma, abs=0.06)
    # Isotropic blur: the fitted covariance is round.
    axes = np.sqrt(np.linalg.eigvalsh(fit.blur_covariance_px))
    assert axes[1] - axes[0] < 0.1


def test_anisotropic_blur_follows_the_motion(cam, refiner):
    R, t = view(cam, 110, tilt=10.0)
    angle = math.radians(30.0)
    img = shot(cam, R, t, Imaging(blur_sigma=0.6, motion_blur=7.0, motion_angle=angle,
                                  noise_sigma=2))
    fit = refiner.refine(img, R, t, blur_sigma_px=1.5)
    w, v = np.linalg.eigh(fit.blur_covariance_px)
    major = math.degrees(math.atan2(v[1, 1], v[0, 1])) % 180.0
    assert abs(major - 30.0) < 8.0
    # A 7 px box along the motion has a variance of 49/12 px², across it none.
    assert w[1] - w[0] == pytest.approx(49 / 12, rel=0.3)
    pos, rot = errors(fit, R, t)
    assert pos < 2e-3 and rot < 0.5


@pytest.mark.parametrize('imaging, limits', [
    (EASY, {25: (4e-3, 2.5), 60: (1e-3, 0.5), 150: (4e-4, 0.15), 300: (3e-4, 0.1)}),
    (HARD, {25: (1e-2, 6.0), 60: (2e-3, 0.8), 150: (6e-4, 0.25), 300: (4e-4, 0.15)}),
], ids=['blur0.8-noise3', 'blur1.5-noise6-jpeg85'])
def test_accuracy_from_the_line_based_pose(cam, refiner, imaging, limits):
    # The line-based pose alone, whatever its uncertainty: the start the refinement improves.
    est = Estimator(cam, photometric='off', gate=PoseGate(1e9, 90.0, 1.0, 1e-9))
    for height, (pos_max, rot_max) in limits.items():
        pos, rot, line_pos = [], [], []
        for k, (tilt, az) in enumerate(((10.0, 30.0), (30.0, -70.0), (42.0, 150.0))):
            R, t = view(cam, height, tilt, az)
            img = render(cam, R, t, Scene(), imaging, seed=10 + k).image
            det = est.process(img)
            assert det is not None, f'{height} px, tilt {tilt}: no line-based start'
            fit = refiner.refine(est.prepare(img), det.rotation, det.position)
            p, r = errors(fit, R, t)
            pos.append(p)
            rot.append(r)
            line_pos.append(position_error(det.position, t) / np.linalg.norm(t))
        assert np.median(pos) < pos_max, f'{height} px: position {pos}'
        assert np.median(rot) < rot_max, f'{height} px: orientation {rot}'
        assert np.median(pos) < np.median(line_pos), f'{height} px: {pos} vs {line_pos}'


def test_covariance_covers_the_error_over_noise_seeds(cam, refiner):
    # Monte Carlo over the noise at one view, from starts 1.5 px off: 3 σ must cover.
    R, t = view(cam, 60, tilt=30.0)
    d2, z, chi2 = [], [], []
    for seed in range(24):
        img = shot(cam, R, t, HARD, seed=100 + seed)
        fit = refiner.refine(img, *perturbed(R, t, cam, 1.5, 1.0, seed))
        e = error_vector(fit, R, t)
        d2.append(float(e @ np.linalg.solve(fit.covariance, e)))
        z.append(np.abs(e) / np.sqrt(np.diag(fit.covariance)))
        chi2.append(fit.chi2_per_dof)
        assert fit.inlier_fraction > 0.9
    assert np.mean(np.array(d2) <= CHI2_6_3SIGMA) >= 23 / 24
    assert np.mean(np.all(np.array(z) <= 3.0, axis=1)) >= 23 / 24
    # Not uselessly wide either: the errors fill a good part of the ellipsoid.
    assert np.median(d2) > 0.5
    assert 0.5 < np.median(chi2) < 2.0


def test_clipped_pixels_constrain_only_one_way(cam):
    # Overexposed: the white H at 255 inside, its edges' outer half below.
    R, t = view(cam, 90)
    img = shot(cam, R, t, Imaging(blur_sigma=1.0, noise_sigma=2, gain=1.5))
    start = perturbed(R, t, cam, 1.0, 0.5)
    censored = PhotometricRefiner(cam, config=PhotometricConfig(ring_m=ring()))
    left_out = PhotometricRefiner(cam, config=PhotometricConfig(ring_m=ring(),
                                                                censor_clipped=False))
    fit = censored.refine(img, *start)
    assert fit.clipped_fraction > 0.2
    pos, rot = errors(fit, R, t)
    assert pos < 2e-3 and rot < 0.5
    assert fit.gain * 1.0 + fit.offset > 255.0        # the H brighter than it could show
    other = left_out.refine(img, *start)
    assert other.clipped_fraction == pytest.approx(fit.clipped_fraction, rel=0.05)
    assert orientation_error_deg(other.rotation, R) < 1.0


def test_occluders_get_no_weight(cam, refiner):
    R, t = view(cam, 120)
    img = shot(cam, R, t)
    clean = refiner.refine(img, R, t)
    leg = img.copy()
    c = cam.project(MARKER.corners[[5, 6]] @ R.T + t).mean(axis=0).astype(int)
    leg[c[1] - 15:c[1] + 15, c[0] - 12:c[0] + 40] = 20.0      # a dark leg over a leg of the H
    fit = refiner.refine(leg, *perturbed(R, t, cam, 1.0, 0.5))
    assert fit.inlier_fraction < clean.inlier_fraction - 0.03
    assert np.linalg.norm(fit.translation - clean.translation) < 3e-4 * t[2]
    assert orientation_error_deg(fit.rotation, clean.rotation) < 0.1


def test_lens_distortion(distorted_camera):
    R, t = look_at_pose(15.0, 30.0, 40.0, 0.0, (0.25, 0.2))      # off centre: bent edges
    img = shot(distorted_camera, R, t)
    fit = PhotometricRefiner(distorted_camera, config=PhotometricConfig(ring_m=ring())).refine(
        img, *perturbed(R, t, distorted_camera, 1.5, 1.0))
    pos, rot = errors(fit, R, t)
    assert pos < 5e-4 and rot < 0.15
    assert fit.blur_sigma_px == pytest.approx(0.8, abs=0.1)


def test_partial_view_of_the_final_metres(cam, refiner):
    # 3 m above the pad, the H's centre near the image edge: part of it is out of view.
    R, t = look_at_pose(3.0, 5.0, 20.0, 0.0, (0.4, 0.1))
    grid = cam.project(MARKER.grid_points @ R.T + t)
    inside = (grid[:, 0] >= 0) & (grid[:, 0] < 640) & (grid[:, 1] >= 0) & (grid[:, 1] < 480)
    assert 2 <= np.count_nonzero(inside) < 14
    fit = refiner.refine(shot(cam, R, t), *perturbed(R, t, cam, 2.0, 0.5))
    pos, rot = errors(fit, R, t)
    assert pos < 2e-3 and rot < 0.3


def test_a_dark_h_on_a_light_pad(cam):
    R, t = view(cam, 70)
    img = shot(cam, R, t, scene=Scene(polarity='dark', circle=False))
    fit = PhotometricRefiner(cam).refine(img, *perturbed(R, t, cam, 1.0, 1.0))
    assert fit.gain < -100
    pos, rot = errors(fit, R, t)
    assert pos < 1e-3 and rot < 0.3


def test_a_lighting_ramp_across_the_h(cam):
    R, t = view(cam, 120, tilt=15.0)
    img = shot(cam, R, t, Imaging(blur_sigma=1.0, noise_sigma=2))
    u = np.arange(640, dtype=np.float32)
    c = cam.project(t[None])[0]
    lit = img * (1.0 + 0.4 * (u[None, :] - c[0]) / 120.0)        # 40 % brighter per 120 px
    start = perturbed(R, t, cam, 1.0, 0.5)
    ramp = PhotometricRefiner(cam, config=PhotometricConfig(ring_m=ring(), lighting='gradient'))
    fit = ramp.refine(lit, *start)
    # The ramp is relative per band extent along u: 0.4 per 120 px.
    extent_px = fit.lighting[0] / 0.4 * 120.0
    assert 60.0 < extent_px < 300.0
    assert abs(fit.lighting[1]) < 0.1 * abs(fit.lighting[0])
    flat = PhotometricRefiner(cam, config=PhotometricConfig(ring_m=ring(), lighting='constant')
                              ).refine(lit, *start)
    assert fit.residual_sigma < 0.7 * flat.residual_sigma
    pos, rot = errors(fit, R, t)
    # (What the ramp leaves, the rows' test reads as shifted rows, Δχ² 44: with their shifts
    # fitted the pose is 5.3e-4 of the range and 0.154 deg off, rigid 4.3e-4 and 0.143.)
    assert pos < 6e-4 and rot < 0.17


def test_auto_lighting_fits_the_ramp_where_the_image_clips_around_the_h(cam):
    # The light falls off around what saturates (a glint's core, overexposure): 'auto' (the
    # default) fits the ramp there and nowhere else.
    R, t = view(cam, 120, tilt=15.0)
    img = shot(cam, R, t, Imaging(blur_sigma=1.0, noise_sigma=2))
    start = perturbed(R, t, cam, 1.0, 0.5)
    auto = PhotometricRefiner(cam, config=PhotometricConfig(ring_m=ring()))
    assert auto.config.lighting == 'auto'
    assert np.all(auto.refine(img, *start).lighting == 0.0)
    u = np.arange(640, dtype=np.float32)
    c = cam.project(t[None])[0]
    lit = np.minimum(img * (1.0 + 0.4 * (u[None, :] - c[0]) / 120.0), 255.0)
    grid = cam.project(MARKER.grid_points @ R.T + t)
    assert pixels.clipped_share(lit, grid, 255.0) > 0.05
    assert pixels.clipped_share(img, grid, 255.0) == 0.0
    fit = auto.refine(lit, *start)
    assert fit.lighting[0] > 0.1
    assert errors(fit, R, t)[1] < 0.3


def test_a_glint_s_light_is_not_taken_for_the_h_s_tilt():
    # A wet pad, a glint's saturated core on a 48 px H at 25 m: under constant light the fit
    # was published 5.3 degrees and 2.7 % of the range off (1.2 degree sigma); with the ramp
    # 'auto' fits where the image clips, 4.1 degrees and 1.9 %, within its 3 sigmas.
    from helipad_pose.tools.conditions import condition_frame
    r = condition_frame('glint', 6)
    found = Estimator(r.camera).search(r.image, exhaustive=False).best
    if found is not None:
        assert orientation_error_deg(found.rotation, r.rotation) < 5.0
        assert position_error(found.position, r.translation) < 0.05 * np.linalg.norm(r.translation)


def test_the_ring_keeps_a_small_h_from_growing(cam):
    # 25 px tall under blur 1.5 the circle is a few pixels beyond the leg ends: taken for the
    # H's own edge, it makes the H look larger (nearer). Measured against the same views
    # without the circle, the ring in the model removes most of that.
    plain = PhotometricRefiner(cam)
    with_ring = PhotometricRefiner(cam, config=PhotometricConfig(ring_m=ring()))
    depth = {'plain': [], 'ring': [], 'no circle': []}
    for seed in range(5):
        R, t = view(cam, 25, tilt=20.0, azimuth=40.0 * seed)
        blur = Imaging(blur_sigma=1.5, noise_sigma=1)
        for name, ref, scene in (('plain', plain, Scene()), ('ring', with_ring, Scene()),
                                 ('no circle', plain, Scene(circle=False))):
            fit = ref.refine(shot(cam, R, t, blur, seed, scene), R, t)
            depth[name].append(abs((fit.translation - t) @ t) / (t @ t))
    base = np.mean(depth['no circle'])
    assert np.mean(depth['plain']) - base > 2e-3
    assert np.mean(depth['ring']) - base < 0.5 * (np.mean(depth['plain']) - base)


def test_the_planar_ambiguity_twin_is_tried(cam):
    # A small, far H: its twin pose (tilted the other way) is as near as the truth; from
    # the twin the fit finds the truth, or says the orientation is a toss-up.
    R, t = view(cam, 30, tilt=35.0)
    twin = start.twin(R, t)
    assert orientation_error_deg(twin, R) > 20.0
    ref = PhotometricRefiner(cam, config=PhotometricConfig(ring_m=ring()))
    fit = ref.refine(shot(cam, R, t, Imaging(blur_sigma=0.8, noise_sigma=1)), twin, t)
    assert math.isfinite(fit.twin_delta_chi2)
    assert orientation_error_deg(fit.rotation, R) < 3.0 or fit.ambiguous


def test_an_open_twin_is_fitted_however_far_its_grid(cam):
    # A larger H: its twin's grid lies 2 px from the truth's, further than the fit tries a
    # twin on its own; where the lines could not tell the two apart it must be fitted too.
    R, t = view(cam, 130, tilt=10.0)
    twin = start.twin(R, t)
    gap = start.grid_ideal(MARKER, cam, R, t) - start.grid_ideal(MARKER, cam, twin, t)
    assert math.sqrt(np.mean(np.sum(gap ** 2, axis=-1))) > 1.5
    ref = PhotometricRefiner(cam, config=PhotometricConfig(ring_m=ring()))
    img = shot(cam, R, t, Imaging(blur_sigma=0.8, noise_sigma=2))
    assert math.isnan(ref.refine(img, R, t).twin_delta_chi2)
    fit = ref.refine(img, R, t, twin_open=True)
    assert fit.twin_delta_chi2 > 100.0 and not fit.ambiguous
    assert orientation_error_deg(fit.rotation, R) < 0.5


def test_lines_that_leave_the_twin_open_are_not_followed_into_it():
    # Overexposed (bloom), 135 px: the lines fit the planar twin as well; the fit from their
    # pose stayed in the wrong minimum (17.6 degrees off, 1.5 degree sigma) and was
    # published before the twin was fitted too. Now it is refused as a toss-up.
    from helipad_pose.tools.conditions import condition_frame
    r = condition_frame('overexposed', 8)
    found = Estimator(r.camera).search(r.image, exhaustive=False).best
    assert found is None or orientation_error_deg(found.rotation, r.rotation) < 5.0


def test_degenerate_input_is_refused(cam, refiner):
    R, t = view(cam, 80)
    img = shot(cam, R, t)
    cases = {
        'out_of_view': (img, R, t + np.array([3 * t[2], 0.0, 0.0])),
        'behind_camera': (img, R, -t),
        'bad_start': (img, np.full((3, 3), np.nan), t),
        'no_contrast': (np.full_like(img, 90.0), R, t),
        'too_few_pixels': (img, R, t * 60.0),              # 1.3 px tall
    }
    for reason, (image, R0, t0) in cases.items():
        with pytest.raises(PhotometricError) as err:
            refiner.refine(image, R0, t0)
        assert err.value.reason == reason, f'{reason}: {err.value}'
    with pytest.raises(PhotometricError) as err:
        refiner.refine(img, 2.0 * R, t)                     # not a rotation
    assert err.value.reason == 'bad_start'
    with pytest.raises(ImageFormatError):
        refiner.refine(img[:100], R, t)
    with pytest.raises(ImageFormatError):
        refiner.refine(np.dstack([img, img, img]), R, t)
    with pytest.raises(ValueError):
        refiner.refine(img, R, t, blur_sigma_px=-1.0)


def test_config_is_checked():
    for bad in ({'blur': 'square'}, {'lighting': 'flash'}, {'ring_m': (2.0, 1.0)},
                {'max_pixels': 10}, {'dilation_prior_px': 0.0}, {'saturation': -1.0},
                {'converged_px': float('nan')}, {'row_shift_evidence': -1.0}):
        with pytest.raises(ValueError):
            PhotometricConfig(**bad)


@pytest.mark.slow
def test_the_benchmark_runs_and_reports_numbers():
    import importlib
    from pathlib import Path
    import sys
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / 'bench'))
    bench = importlib.import_module('photometric_benchmark')
    bins = importlib.import_module('tag_accuracy').BINS       # the poses' bins, shared
    if bench.pupil_apriltags is None:
        pytest.skip('pupil-apriltags (requirements-bench.txt) is not installed')
    imaging = dict(list(bench.IMAGING.items())[:1])
    results = bench.run(1, imaging)
    rows = [r for bins in results.values() for rs in bins.values() for r in rs]
    assert len(rows) == len(bins)
    fits = [r['photo'] for r in rows if bench._fitted(r)]
    assert len(fits) >= 3 and all(f['pos'] < 0.05 and f['ms'] > 0 for f in fits)
    table = bench.accuracy_table(results)
    assert len(table) == 2 + len(bins)
    assert sum('nan' not in line for line in table[2:]) >= 3      # all four found
    assert len(bench.coverage_table(results)) == 2 + len(bins)


def test_the_benchmark_checks_run_and_report_numbers():
    import importlib
    from pathlib import Path
    import sys
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / 'bench'))
    checks = importlib.import_module('photometric_checks')
    shapes = checks.proportion_rows(1, 1, 0)
    assert len(shapes['renders']) == 32 and len(shapes['conditions']) == 4
    wrong = [r for r in shapes['renders'] if not r['right'] and not r['refused']]
    assert sum(r['flagged'] for r in wrong) >= 0.8 * len(wrong)
    assert all(abs(r['range']) > 0.2 for r in wrong)
    table = checks.proportions_table(shapes)
    assert len(table) == 5 and table[-1] == '| bag | - | - |'
    rows = checks.condition_rows(2, ('none', 'rolling_shutter'))
    assert all(len(modes[m]) == 2 for modes in rows.values() for m in modes)
    assert len(checks.conditions_table(rows)) == 4


@pytest.mark.parametrize('true, configured, height, blur', [
    (HMarker.helideck(), MARKER, 44, 0.8), (HMarker.helideck(), MARKER, 70, 1.5),
    (MARKER, HMarker.helideck(), 55, 0.8), (MARKER, HMarker.helideck(), 75, 1.5)])
def test_the_wrong_marking_is_told_by_its_proportions(cam, true, configured, height, blur):
    # A helideck H taken for an ICAO one (or the other way) fits with a dilation that makes
    # up for its strokes, the range off by a third; the right marking's fit keeps its
    # proportions. The start: the truth scaled to the configured size (the same image).
    R, t = look_at_pose(true.height * cam.fx / height, 12.0, 50.0, 0.0)
    img = shot(cam, R, t, Imaging(blur_sigma=blur, noise_sigma=3), seed=2,
               scene=Scene(marker=true))
    wrong = PhotometricRefiner(cam, configured).refine(img, R, t * configured.height
                                                       / true.height, blur)
    assert abs(np.linalg.norm(wrong.translation) / np.linalg.norm(t) - 1) > 0.2
    assert wrong.proportions is not None and not wrong.proportions_match
    assert not wrong.is_consistent(max_chi2_per_dof=8.0)
    assert wrong.is_consistent(max_chi2_per_dof=100.0, max_grid_sigma_px=10.0,
                               check_proportions=False) or wrong.ambiguous
    right = PhotometricRefiner(cam, true).refine(img, R, t, blur)
    assert right.proportions_match
    np.testing.assert_allclose(right.proportions.ratios, right.proportions.expected, atol=0.03)
    pos, rot = errors(right, R, t)
    assert pos < 5e-3 and rot < 2.0


@pytest.mark.parametrize('condition, k', [('overexposed', 1), ('overexposed', 5),
                                          ('low_light', 0), ('motion_blur', 6)])
def test_a_tone_curve_or_clipping_keeps_the_right_proportions(condition, k):
    # Exposure clipped at 255, the sRGB curve, linear-light motion blur: the strokes grow or
    # thin alike (a dilation), which the proportions' ratios do not see.
    from helipad_pose.tools.conditions import condition_frame, frame
    f = frame(k)
    img = condition_frame(condition, k).image.astype(np.float32)
    fit = PhotometricRefiner(f.camera).refine(img, f.rotation, f.translation,
                                              f.imaging.blur_sigma)
    assert fit.proportions is not None and fit.proportions_match
    assert np.hypot(*(fit.proportions.ratios - fit.proportions.expected)) < 0.04


def _orientation_sigma_deg(fit):
    return math.degrees(math.sqrt(np.linalg.eigvalsh(fit.covariance[3:, 3:]).max()))


@pytest.mark.parametrize('k', [6, 10, 28, 40])
def test_rows_shifted_by_a_rolling_shutter_are_fitted_or_widen_the_covariance(k):
    # Rows shifted 1-3 px along a sine: fitted rigidly, these came out 4.9-13 deg off with a
    # covariance of 0.4-0.8 deg. With the shifts fitted the pose is within 5 deg or its
    # covariance says it is that uncertain (more than 5/3 deg at 1 sigma).
    from helipad_pose.tools.conditions import condition_frame, frame
    f = frame(k)
    img = condition_frame('rolling_shutter', k).image.astype(np.float32)
    fit = PhotometricRefiner(f.camera).refine(img, f.rotation, f.translation,
                                              f.imaging.blur_sigma)
    assert fit.row_shifts.applied and fit.row_shifts.delta_chi2 > 40.0
    assert orientation_error_deg(fit.rotation, f.rotation) < 5.0 \
        or _orientation_sigma_deg(fit) > 5.0 / 3.0
    # The rows' mean shift moves the H as a whole: the position's covariance allows for it
    # (without, the x error was 5-45 sigmas on the wobbled frames the estimator published).
    z = (fit.translation - f.translation) / np.sqrt(np.diag(photometric_covariance(fit))[:3])
    assert np.all(np.abs(z) < 3.0)
    # Rigid, in the tone curve the pixels told: confidently wrong (4.9-13 deg off, 9-21
    # sigmas of its covariance).
    rigid = PhotometricRefiner(f.camera, config=PhotometricConfig(
        row_shift_evidence=math.inf, tone_curve=fit.tone_curve)).refine(
            img, f.rotation, f.translation, f.imaging.blur_sigma)
    assert not rigid.row_shifts.applied
    err, sigma = orientation_error_deg(rigid.rotation, f.rotation), _orientation_sigma_deg(rigid)
    assert err > 4.5 and err > 3.0 * sigma and sigma < 1.0


def test_rows_that_did_not_move_change_nothing(cam, refiner):
    R, t = view(cam, 60, tilt=30.0)
    fit = refiner.refine(shot(cam, R, t, HARD), R, t)
    assert not fit.row_shifts.applied and fit.row_shifts.delta_chi2 < 40.0
    pos, rot = errors(fit, R, t)
    assert pos < 2e-3 and rot < 0.8 and _orientation_sigma_deg(fit) < 0.5


@pytest.mark.parametrize('k', [10, 35, 39, 46])
def test_rows_the_pixels_show_moved_are_not_left_to_the_lines(k):
    # The lines passed these wobbled frames with a 0.7-1.7 deg sigma at 5.0-7.5 deg off:
    # the photometric fit's row shifts said the rows moved (its doubt was ignored, 10, 35,
    # 39) or the H was too large to be refined at all (46, 160 px, whose edges bend).
    from helipad_pose.tools.conditions import condition_frame
    r = condition_frame('rolling_shutter', k)
    oc = Estimator(r.camera).search(r.image, exhaustive=False)
    for d in oc.detections:
        assert orientation_error_deg(d.rotation, r.rotation) < 5.0


def test_the_pixels_are_fitted_as_light_through_the_tone_curve():
    # Motion blur acts on the light, the camera's sRGB curve then makes the grey levels (the
    # conditions' renders): blurred bright strokes look wider across the motion than along
    # it. Fitted in grey levels, the fit takes that for the H's shape and tilt.
    from helipad_pose.tools.conditions import condition_frame, frame
    rot, covered = {'srgb': [], 'linear': []}, {'srgb': 0, 'linear': 0}
    for k in (3, 8, 10, 12, 15, 24):
        f, r = frame(k), condition_frame('motion_blur', k)
        img = r.image.astype(np.float32)
        for curve in rot:
            fit = PhotometricRefiner(f.camera, config=PhotometricConfig(
                tone_curve=curve)).refine(img, f.rotation, f.translation, 1.5)
            rot[curve].append(errors(fit, f.rotation, f.translation)[1])
            e = error_vector(fit, f.rotation, f.translation)
            covered[curve] += float(e @ np.linalg.solve(photometric_covariance(fit), e)) \
                <= CHI2_6_3SIGMA
    # Measured: orientation median 0.30 deg in light, 1.9 in grey levels; 6 and 4 of 6
    # within the covariance's 3 sigma.
    assert np.median(rot['srgb']) < 0.5 * np.median(rot['linear'])
    assert covered['srgb'] >= 5
    assert covered['srgb'] > covered['linear']


def test_auto_tells_the_tone_curve_by_the_pixels():
    # The conditions' effects are blurred in light and encoded in sRGB; the renderer's plain
    # path blurs in grey levels (a linear camera). Fitted in both, the one with the smaller
    # residuals is the camera's, and it is that curve's own fit.
    from helipad_pose.tools.conditions import condition_frame, frame
    for condition, want in (('motion_blur', 'srgb'), ('none', 'linear')):
        for k in (3, 10, 12):
            f, img = frame(k), condition_frame(condition, k).image.astype(np.float32)
            auto = PhotometricRefiner(f.camera, config=PhotometricConfig(tone_curve='auto'))
            fit = auto.refine(img, f.rotation, f.translation, 1.5)
            assert fit.tone_curve == want, (condition, k)
            assert fit.other_curve.tone_curve != want and fit.other_curve.other_curve is None
            alone = PhotometricRefiner(f.camera, config=PhotometricConfig(tone_curve=want))
            np.testing.assert_allclose(
                fit.translation, alone.refine(img, f.rotation, f.translation, 1.5).translation,
                rtol=1e-9)
            # A track names the curve an earlier fit told: that one alone is fitted.
            other = 'linear' if want == 'srgb' else 'srgb'
            assert auto.refine(img, f.rotation, f.translation, 1.5,
                               tone_curve=other).tone_curve == other


def test_auto_publishes_the_other_curves_fit_where_only_it_passes():
    # The better-fitting curve's fit is judged first; refused, the other curve's is judged by
    # the same verdict (on a simulated hover the sRGB fit explained a linear camera's pad
    # better, and was refused: test_pad_lock's acquisition). Both refused: the first's reason.
    from helipad_pose.core.photometric.variants import published_fit
    from helipad_pose.tools.conditions import condition_frame, frame
    f = frame(3)
    fit = PhotometricRefiner(f.camera, config=PhotometricConfig(tone_curve='auto')).refine(
        condition_frame('none', 3).image.astype(np.float32), f.rotation, f.translation, 1.5)
    judged = []

    def refusing(*curves):
        def verdict(p):
            judged.append(p.tone_curve)
            return ('refused ' + p.tone_curve if p.tone_curve in curves else ''), True
        return verdict

    chosen, why, measured = published_fit(fit, refusing('linear'))
    assert chosen is fit.other_curve and why == '' and measured
    assert judged == ['linear', 'srgb']
    chosen, why, _ = published_fit(fit, refusing('linear', 'srgb'))
    assert chosen is fit and why == 'refused linear'
    # A told curve's fit has no other to fall back on.
    chosen, why, _ = published_fit(fit.other_curve, refusing('srgb'))
    assert chosen is fit.other_curve and why == 'refused srgb'
    # Nor is the better fit overruled where it speaks of the scene: another marking's
    # proportions, or the planar twin (here 29 deg away) fitting as well.
    from dataclasses import replace
    from types import SimpleNamespace
    another = replace(fit, proportions=SimpleNamespace(mismatch=lambda: True))
    twin = replace(fit, twin_rotation=exp_so3(np.array([0.5, 0.0, 0.0])) @ fit.rotation,
                   twin_delta_chi2=0.0)
    assert not fit.ambiguous and twin.ambiguous and not another.proportions_match
    for refused in (another, twin):
        chosen, why, _ = published_fit(refused, refusing('linear'))
        assert chosen is refused and why == 'refused linear'


def test_lines_that_barely_beat_their_twin_do_not_stand_for_silent_pixels():
    # A 48 px H under the vehicle's shadow: its lines beat the planar twin by chi2 22.8 (over
    # 16, but the wrong twin: 81 degrees off), and the fit in the twin's basin explains the
    # pixels at chi2/dof 8.05, too poorly to speak against them. Published, before the margin.
    from helipad_pose.tools.conditions import condition_frame
    r = condition_frame('vehicle_shadow', 11)
    for curve in ('srgb', 'linear'):
        out = Estimator(r.camera, tone_curve=curve).search(r.image, exhaustive=False)
        assert [orientation_error_deg(d.rotation, r.rotation) < 5.0 for d in out.detections] \
            in ([], [True]), curve
