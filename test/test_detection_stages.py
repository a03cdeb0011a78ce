# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""The detector's stages one by one, and the real-camera cases of issue 11.

Small H's on a white sheet with motion blur, motion blur through a camera's tone curve (the
cross-ratio allowance follows the measured edge width), the retrace decided at the scale the
outline was traced at, self-intersecting traces, and the stages run on a window of the image.
"""

from helipad_pose import Camera, Estimator, HMarker
from helipad_pose.core.detection import (DetectorConfig, find_candidates, find_regions, h_outlines,
                                         refine_candidate, Region, Rejection, STAGES)
from helipad_pose.core.detection.edges import blur_width, edge_points
from helipad_pose.core.detection.shape import _looks_like_h, homography_dlt, RETRACE_CUTS
from helipad_pose.core.evaluation import relative_position_error
from helipad_pose.core.image import to_gray
from helipad_pose.tools.render import Imaging, look_at_pose, render, Scene
import numpy as np
import pytest


#: A printed pad's H (the proportions of the real photographs' print), 0.2 m tall.
PRINTED = HMarker(height=0.2, width=0.15, stroke=0.0255, crossbar=0.022)


def _region_at(gray, cfg, centre, **kw):
    """Return the traced region whose centre is nearest ``centre``."""
    regions = find_regions(gray, cfg, **kw)
    assert regions
    return min(regions, key=lambda r: np.linalg.norm(r.points.mean(axis=0) - centre))


def test_small_h_on_a_white_sheet_with_motion_blur():
    """Check H's of 20-40 px, dark on a white sheet on asphalt, 3 px motion blur, JPEG.

    The narrow-window pass finds them (the wide local mean takes in the sheet and the thin
    strokes do not stand out against it).
    """
    cam = Camera.from_fov(640, 480, 60.0)
    found, total, small_found = 0, 0, 0
    for span in (20, 24, 28, 32, 36, 40):
        for seed in range(6):
            rng = np.random.default_rng(seed)
            R, t = look_at_pose(PRINTED.size * cam.fx / span, rng.uniform(0, 40),
                                rng.uniform(-180, 180), 0.0,
                                (rng.uniform(-0.2, 0.2), rng.uniform(-0.15, 0.15)))
            scene = Scene(marker=PRINTED, polarity='dark', pad_half_size=0.22, perimeter=False,
                          texture='asphalt')
            r = render(cam, R, t, scene, Imaging(motion_blur=3.0, motion_angle=rng.uniform(0, 3),
                                                 blur_sigma=0.7, noise_sigma=3,
                                                 jpeg_quality=85), seed=seed)
            det = Estimator(cam, PRINTED).process(r.image)
            total += 1
            if det is not None:
                # Found where it is, and measured: range within 10 % at 20-40 px (never a
                # wrong pose: one of 36 was 12 % off before the poses were gated).
                assert np.abs(det.corners.mean(axis=0) - r.corners.mean(axis=0)).max() < 3.0
                assert relative_position_error(det.position, t) < 0.10, (span, seed)
                found += 1
                small_found += span <= 28
    # Measured: 26 of 36 (8 of 18 at 20-28 px); of the H's of 20-24 px, four are not traced
    # and four are refused for their orientation (three a toss-up with the planar pose's
    # mirror, one too uncertain); before the narrow-window pass and the area-matched retrace,
    # 20 of 36.
    assert found >= 25, found
    assert small_found >= 7, small_found


def test_edge_width_is_measured_per_line_set_beyond_thin_strokes():
    """Check the blur measurement on a printed H with motion blur across its legs.

    The edge profiles reach under half a stroke out of the H: a blur wider than that is
    measured in full across the bays' sides, and only on the edges across the motion.
    """
    cam = Camera.from_fov(640, 480, 60.0)
    scene = Scene(marker=PRINTED, polarity='dark', pad_half_size=0.22, perimeter=False,
                  texture='asphalt')
    for span in (60, 90):
        R, t = look_at_pose(PRINTED.size * cam.fx / span, 0.0, 0.0)    # legs down the image
        for blur in (0.0, 8.0):
            r = render(cam, R, t, scene, Imaging(motion_blur=blur, motion_angle=0.0,
                                                 blur_sigma=0.7, noise_sigma=2), seed=1)
            gray, outline = to_gray(r.image), cam.pixels_to_ideal(r.corners)
            width_a, width_b = blur_width(gray, cam, outline, -1.0)
            # The optics alone (sigma 0.7 px, and the pixels' own extent): a rise of 2-2.5 px.
            assert 1.5 < width_a < 3.0
            if blur:
                # Across the motion: an 8 px box (10-90 %: 6.4 px) through the optics.
                # Measured: 6.0 and 7.0 px; the edge profiles alone show 3.3 and 4.9 px.
                assert 5.5 < width_b < 8.0, (span, width_b)
                assert edge_points(gray, cam, outline).width_px[1] < width_b - 1.0
            else:
                assert 1.5 < width_b < 3.0
    # A candidate reports the larger, in pixels.
    cand = refine_candidate(gray, cam, outline, PRINTED, DetectorConfig())
    assert cand.edge_width_px == pytest.approx(width_b, abs=0.3)


def test_small_h_in_a_1280x720_frame_is_traced_at_full_resolution():
    """Check printed H's of 20-32 px in 1280x720 frames (light motion blur, JPEG).

    The wide pass traces such frames on a half-size copy, where a 24 px H is 12 px with
    strokes of 1.5 px; the fine pass traces them at full resolution.
    """
    cam = Camera.from_fov(1280, 720, 60.0)
    scene = Scene(marker=PRINTED, polarity='dark', pad_half_size=0.3, circle=False,
                  perimeter=False, texture='asphalt')
    found = {1000: 0, DetectorConfig().small_max_trace_px: 0}
    for span in (20, 24, 28, 32):
        for seed in range(4):
            rng = np.random.default_rng(seed)
            R, t = look_at_pose(PRINTED.size * cam.fx / span, rng.uniform(0, 40),
                                rng.uniform(-180, 180), 0.0,
                                (rng.uniform(-0.3, 0.3), rng.uniform(-0.2, 0.2)))
            r = render(cam, R, t, scene, Imaging(motion_blur=2.0, motion_angle=rng.uniform(0, 3),
                                                 blur_sigma=0.7, noise_sigma=3,
                                                 jpeg_quality=85), seed=seed)
            for limit in found:
                est = Estimator(cam, PRINTED, config=DetectorConfig(small_max_trace_px=limit))
                det = est.process(r.image)
                if det is not None:
                    assert relative_position_error(det.position, t) < 0.10, (span, seed)
                    found[limit] += 1
    # Measured: 13 of 16 at full resolution (the others refused as orientation-ambiguous:
    # 20-24 px seen nearly straight down); 6 of 16 when the fine pass is halved too.
    assert found[DetectorConfig().small_max_trace_px] >= 11
    assert found[1000] <= 7


def _toned_motion_blur(seed, blur_px, cam):
    """Return a 90-120 px ICAO H at 1280x720, motion-blurred, through a gamma-2.2 tone curve.

    The curve widens the blurred bright strokes, as on the real frames.
    """
    rng = np.random.default_rng(seed)
    R, t = look_at_pose(3.0 * cam.fx / rng.uniform(90, 120), rng.uniform(0, 40),
                        rng.uniform(-180, 180))
    r = render(cam, R, t, Scene(), Imaging(motion_blur=blur_px,
                                           motion_angle=rng.uniform(0, 3.14), blur_sigma=0.8),
               seed=seed)
    img = 255.0 * (r.image / 255.0) ** (1.0 / 2.2)
    img = img + np.random.default_rng(seed).normal(0, 2, img.shape)
    return np.clip(img, 0, 255).astype(np.uint8), t


@pytest.mark.slow
def test_motion_blur_cross_ratio_allowance_follows_the_edge_width():
    cam = Camera.from_fov(1280, 720, 60.0)
    fixed = DetectorConfig(edge_bias_per_width=0.0)      # the old fixed 0.5 px allowance
    found = {'measured': 0, 'fixed': 0}
    widths = []
    for seed in range(8):
        img, t = _toned_motion_blur(seed, 9.0, cam)
        est = Estimator(cam)
        det = est.process(img)
        if det is not None:
            found['measured'] += 1
            assert relative_position_error(det.position, t) < 0.02
        rej = []
        cands = find_candidates(to_gray(img), cam, HMarker(), DetectorConfig(), rej)
        widths += [c.edge_width_px for c in cands]
        found['fixed'] += Estimator(cam, config=fixed).process(img) is not None
    # Measured: 8 of 8 with the allowance from the edge width, 1 of 8 with a fixed one.
    assert found['measured'] >= 7
    assert found['fixed'] <= found['measured'] - 3
    # The measured width is the blur's (9 px motion + 0.8 px optics: a 10-90 % rise of 4-9 px).
    assert 3.0 < np.median(widths) < 10.0


def test_retrace_is_decided_at_the_traced_scale():
    """Check that the retrace is decided at the scale the outline was traced at.

    A 100 px H in a 1280x720 frame traced on the halved image at 50 px (frames over 1000 px
    halved once) is retraced (at full resolution), though its full-resolution extent is over
    retrace_below_px.
    """
    cam = Camera.from_fov(1280, 720, 60.0)
    R, t = look_at_pose(3.0 * cam.fx / 100, 20.0, 30.0)
    r = render(cam, R, t, Scene(), Imaging(blur_sigma=0.8, noise_sigma=2), seed=4)
    gray = to_gray(r.image)
    cfg = DetectorConfig(max_trace_px=1000)
    region = _region_at(gray, cfg, r.corners.mean(axis=0))
    assert region.scale == 2.0
    assert region.traced_span_px < cfg.retrace_below_px < region.span_px
    fine = list(h_outlines(region, cam, HMarker().polygon(), gray, cfg, fine=True))
    # One outline per retrace cut that gives a distinct one; the first is refined first.
    assert 1 <= len(fine) <= len(RETRACE_CUTS)
    # The retraced outline is close to the true corners (either of the two symmetric starts).
    turned = r.corners[[6, 7, 8, 9, 10, 11, 0, 1, 2, 3, 4, 5]]
    err = min(np.abs(fine[0] - c).max() for c in (r.corners, turned))
    assert err < 2.0


def test_a_self_intersecting_trace_is_retraced_not_dropped():
    cam = Camera.from_fov(640, 480, 60.0)
    R, t = look_at_pose(3.0 * cam.fx / 50, 20.0, 30.0)
    r = render(cam, R, t, Scene(), Imaging(blur_sigma=0.8, noise_sigma=2), seed=1)
    gray = to_gray(r.image)
    cfg = DetectorConfig(max_trace_px=1000)       # traced at full resolution
    region = _region_at(gray, cfg, r.corners.mean(axis=0))
    assert _looks_like_h(region.points, cfg) is True
    # Two outline points swapped: the trace crosses itself and OpenCV's convexityDefects
    # raises on it (what thin, blurred strokes produce).
    pts = region.points.copy()
    pts[[41, 43]] = pts[[43, 41]]
    twisted = Region(pts, region.sign, region.scale, region.span_px)
    assert _looks_like_h(twisted.points, cfg) is None            # cannot be judged ...
    model = HMarker().polygon()
    assert list(h_outlines(twisted, cam, model, gray, cfg)) == []
    fine = list(h_outlines(twisted, cam, model, gray, cfg, fine=True))   # ... so retraced
    # One outline per retrace cut that gives a distinct one; the first is refined first.
    assert 1 <= len(fine) <= len(RETRACE_CUTS)
    est = Estimator(cam)
    cand = refine_candidate(gray, cam, fine[0], HMarker(), cfg)
    assert not isinstance(cand, Rejection)
    det = est.verify(cand, None)
    assert not isinstance(det, Rejection)
    assert relative_position_error(det.position, t) < 0.01


def test_stages_work_on_a_window_in_full_image_pixels():
    cam = Camera.from_fov(640, 480, 60.0)
    R, t = look_at_pose(14.0, 25.0, 40.0, offset=(0.2, 0.1))
    r = render(cam, R, t, Scene(letters=True), Imaging(blur_sigma=0.8, noise_sigma=3), seed=2)
    gray = to_gray(r.image)
    centre = r.corners.mean(axis=0)
    lo, hi = r.corners.min(axis=0), r.corners.max(axis=0)
    m = 0.5 * float(np.max(hi - lo))
    roi = (int(lo[0] - m), int(lo[1] - m), int(hi[0] + m), int(hi[1] + m))
    region = _region_at(gray, DetectorConfig(), centre, roi=roi)
    # Full-image coordinates: the traced outline is around the H, not around the window's
    # origin.
    assert np.abs(region.points.mean(axis=0) - centre).max() < 0.1 * m
    assert (region.points[:, 0] >= roi[0]).all() and (region.points[:, 0] < roi[2]).all()
    est = Estimator(cam)
    full = est.process(r.image)
    windowed = find_candidates(gray, cam, HMarker(), DetectorConfig(), None,
                               lambda c: est.verify(c, None), roi=roi)
    assert full is not None and len(windowed) == 1
    assert np.linalg.norm(windowed[0].position - full.position) < 1e-3 * np.linalg.norm(t)
    # Nothing is found in a window without the H.
    empty = (0, 0, 80, 80) if centre[0] > 200 else (560, 400, 640, 480)
    assert find_candidates(gray, cam, HMarker(), DetectorConfig(), roi=empty) == []


def test_stage_times_are_reported():
    cam = Camera.from_fov(640, 480, 60.0)
    R, t = look_at_pose(12.0, 30.0, 10.0)
    r = render(cam, R, t, Scene(), Imaging(blur_sigma=0.8, noise_sigma=3), seed=0)
    found = Estimator(cam).search(r.image, exhaustive=False)
    assert found.best is not None
    times = found.times
    assert set(times.ms) == set(STAGES)
    assert all(v >= 0 for v in times.ms.values())
    assert times.ms['regions'] > 0 and times.ms['edges'] > 0 and times.ms['verify'] > 0
    assert sum(times.ms.values()) <= found.elapsed_ms * 1.05
    assert times.regions >= 1 and times.shapes >= 1 and times.accepted == 1


def test_in_a_stream_an_h_too_uncertain_to_publish_is_not_traced_again():
    """A measured H the gate refuses ends a stream frame's search before the edge segments.

    The gate is set so tight that the photometric fit of this 50 px H is refused for its
    orientation's sigma alone: the pixels measured the H. A single image's search traces it
    again from the edge segments (another outline may start a fit that passes); a stream's
    does not, and says the same.
    """
    from helipad_pose.core.detection import StreamSearch
    from helipad_pose.core.pose.uncertainty import PoseGate
    cam = Camera.from_fov(640, 480, 90.0)
    R, t = look_at_pose(19.0, 8.0, 30.0)
    r = render(cam, R, t, Scene(), Imaging(blur_sigma=0.8, noise_sigma=2), seed=3)
    est = Estimator(cam, gate=PoseGate(max_orientation_sigma_deg=0.01))
    gray = est.prepare(r.image)
    single = est.search_gray(gray, exhaustive=False)
    stream = est.search_gray(gray, exhaustive=False, stream=StreamSearch())
    assert not single.detections and not stream.detections
    assert stream.rejection.startswith('photometric: orientation uncertain')
    assert single.rejection == stream.rejection
    assert single.times.ms['hypotheses'] > 0 and single.times.shapes > stream.times.shapes
    assert stream.times.ms['hypotheses'] == 0 and stream.times.shapes == 1
    # With the gate's own limits the same H is published, in either search.
    assert Estimator(cam).search_gray(gray, exhaustive=False, stream=StreamSearch()).detections


def test_config_rejects_nonsense():
    with pytest.raises(ValueError):
        DetectorConfig(min_solidity=0.9, max_solidity=0.5)
    with pytest.raises(ValueError):
        DetectorConfig(edge_bias_per_width=float('nan'))
    with pytest.raises(ValueError):
        DetectorConfig(max_trace_px=10)


def test_homography_from_four_points_is_exact():
    H = np.array([[2.0, 0.1, 5.0], [0.2, 1.5, 3.0], [0.001, 0.002, 1.0]])
    src = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 8.0], [0.0, 8.0]])
    dst = np.c_[src, np.ones(4)] @ H.T
    dst = dst[:, :2] / dst[:, 2:]
    assert homography_dlt(src, dst) == pytest.approx(H, abs=1e-9)


@pytest.mark.parametrize('shape', [(9, 2100), (20, 4100), (8, 8000)])
def test_a_sliver_of_a_frame_has_no_regions(shape):
    """Halved below 8 pixels across: nothing to trace, and no statistics of an empty sample."""
    gray = np.random.default_rng(0).uniform(0, 255, shape).astype(np.float32)
    assert find_regions(gray, DetectorConfig()) == []


@pytest.mark.parametrize('condition, k', [('glint', 11), ('glint', 23), ('worn', 36)])
def test_a_line_on_two_edge_points_leads_to_the_edges_measured_again(condition, k):
    # A cross-arm side half under a glint, or worn away, kept two edge points: the candidate
    # was refused (too few edge points on a marker line). Fitted through its set's vanishing
    # point, it reaches the checks, whose refusal measures the edges again around the pose
    # the others give: found, within the bounds of a right pose. (Or it reaches the last
    # check and is refused there: glint 23's photometric fit, which models the light around
    # the glint's clipped core as a ramp, finds the planar twin within Δχ² 11 of its right
    # pose, 0.3 degrees off: a toss-up in a single frame.)
    from helipad_pose.core.evaluation import orientation_error_deg
    from helipad_pose.tools.conditions import condition_frame
    r = condition_frame(condition, k)
    out = Estimator(r.camera).search(r.image, exhaustive=False)
    det = out.best
    if (condition, k) == ('glint', 23) and det is None:
        assert 'orientation ambiguous' in out.rejection, out.rejection
        return
    assert det is not None, out.rejection
    assert relative_position_error(det.position, r.translation) < 0.05
    assert orientation_error_deg(det.rotation, r.rotation) < 5.0


@pytest.mark.parametrize('k', [7, 36])
def test_a_bloomed_light_h_is_left_to_the_pixels(k):
    # Overexposed: the white H clipped, bloom grew its lines past what blur explains (7: the
    # B lines +1.54 px beyond 1.46), or the two sets unalike (36: +0.70 and +1.17 px, 0.44
    # allowed). Refused by the lines before; found now, right, and only with the photometric
    # fit: without it the lines alone do not vouch for it.
    from helipad_pose.core.evaluation import orientation_error_deg
    from helipad_pose.tools.conditions import condition_frame
    r = condition_frame('overexposed', k)
    det = Estimator(r.camera).search(r.image, exhaustive=False).best
    assert det is not None and det.photometric is not None
    assert relative_position_error(det.position, r.translation) < 0.05
    assert orientation_error_deg(det.rotation, r.rotation) < 5.0
    off = Estimator(r.camera, photometric='off')
    assert off.search(r.image, exhaustive=False).best is None
    cands = find_candidates(off.prepare(r.image), r.camera, HMarker(), off.config)
    assert 'a clipped H grew beyond its blur' in [c.unconfirmed for c in cands]


def test_only_a_clipped_light_h_may_grow_beyond_its_blur():
    from helipad_pose.core.detection.checks import check_growth
    cfg, sigma, widths = DetectorConfig(), np.array([0.1, 0.1]), (2.0, 2.0)
    # Outward by 2.3 px, where blur allows 1.5: the pixels decide for a clipped light H.
    growth, why, unconfirmed = check_growth((2.3, 2.0), sigma, widths, cfg, True, True, True)
    assert why == '' and unconfirmed and growth[0] > 2.0
    # Not clipped, or dark (a clipped pad thins a dark H, as a thinner marking would look).
    assert 'beyond' in check_growth((3.0, 2.0), sigma, widths, cfg, False, True)[1]
    assert 'beyond' in check_growth((-3.0, -2.0), sigma, widths, cfg, True, False, True)[1]
    # Only its pad clipped (at black): nothing blooms.
    assert 'beyond' in check_growth((2.3, 2.0), sigma, widths, cfg, True, True, False)[1]
    # Bloom moves lines a pixel beyond blur at most: 3 px past it is another marking's.
    assert 'beyond' in check_growth((4.5, 1.0), sigma, widths, cfg, True, True, True)[1]
    # Within its blur: the lines vouch for it.
    assert check_growth((0.8, 0.7), sigma, widths, cfg, True, True, True)[1:] == ('', False)


def test_a_candidate_with_a_line_on_two_points_needs_the_pixels():
    from dataclasses import replace
    from helipad_pose.core.estimator import Detection
    cam = Camera.from_fov(640, 480, 60.0)
    R, t = look_at_pose(12.0, 20.0, 30.0)
    img = render(cam, R, t, Scene(), Imaging(noise_sigma=2.0), seed=3).image
    est = Estimator(cam)
    gray = est.prepare(img)
    cand = find_candidates(gray, cam, HMarker(), est.config)[0]
    assert isinstance(est.verify(cand, None, gray), Detection)
    thin = replace(cand, unconfirmed='a line rests on two edge points')
    det = est.verify(thin, None, gray)
    assert isinstance(det, Detection) and det.photometric is not None   # refined: confirmed
    off = Estimator(cam, photometric='off').verify(thin, None, gray)
    assert not isinstance(off, Detection) and 'two edge points' in off.message


@pytest.mark.parametrize('k', [41, 45])
def test_a_light_h_thinner_than_the_marker_is_another_marking(k):
    # An ICAO H under motion blur searched as the helideck's (thicker strokes): its lines fit
    # the helideck's cross ratios only moved inward by about a pixel, which nothing widening
    # a light H does; it was published 29 % (41) and 30 % (45) of the range too far. The
    # same frame searched as what it is is found.
    from dataclasses import replace
    from helipad_pose.tools.conditions import CONDITIONS, frame, sample_effects
    f = frame(k)
    effects = sample_effects('motion_blur', np.random.default_rng(
        [f.seed, list(CONDITIONS).index('motion_blur')]), f)
    icao = render(f.camera, f.rotation, f.translation, replace(f.scene, marker=HMarker()),
                  f.imaging, f.seed, effects)
    assert f.scene.polarity == 'light'
    out = Estimator(f.camera, HMarker.helideck()).search(icao.image, exhaustive=False)
    assert out.best is None
    assert 'moved inward' in out.rejection, out.rejection
    det = Estimator(f.camera).search(icao.image, exhaustive=False).best
    assert det is not None
    assert relative_position_error(det.position, f.translation) < 0.05
