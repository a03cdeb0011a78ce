# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""Tracking: predicted lines, partial views, fallback, re-verification, wrong associations.

Refinement from the lines the previous pose predicts, partial views in the final metres, the
fallback to a full search, re-verification at a bounded interval, and the refusal of wrong
associations.
"""

from helipad_pose import Camera, Estimator, HMarker
from helipad_pose.core.detection import DetectorConfig
from helipad_pose.core.frames import rot_z, rotation_angle
from helipad_pose.core.lines import fit_labelled_lines
from helipad_pose.core.marker import HALF_TURN
from helipad_pose.core.pipeline import Pipeline, PipelineConfig
from helipad_pose.core.tracking import track_frame, Tracker, TrackingConfig
from helipad_pose.core.tracking.window import window_detections, window_roi
from helipad_pose.tools.render import Imaging, look_at_pose, render, Scene
import numpy as np
import pytest


#: The final-descent camera of the issue: 640x480, f = 400 px, straight down.
CAM = Camera.from_intrinsics(400.0, 400.0, 319.5, 239.5, 640, 480)
SCENE = Scene(texture='smooth')
IMAGING = Imaging(blur_sigma=0.7, noise_sigma=1.0)


def _overhead(height: float, offset_x: float = 0.0, yaw_deg: float = 20.0):
    """Camera straight down at ``height`` above the marker point (offset_x, 0): (R, t)."""
    R, _ = look_at_pose(height, 0.0, yaw_deg)
    return R, -R @ np.array([offset_x, 0.0, height])


def _errors(det, R, t):
    """(position error as % of range, orientation error in degrees, modulo the 180° turn)."""
    pos = 100 * np.linalg.norm(det.position - t) / np.linalg.norm(t)
    rot = np.degrees(min(rotation_angle(det.rotation.T @ R),
                         rotation_angle((det.rotation @ HALF_TURN).T @ R)))
    return pos, rot


def _frame(R, t, seed=0, scene=SCENE):
    return render(CAM, R, t, scene, IMAGING, seed=seed)


def test_fit_labelled_lines_closed_form():
    rng = np.random.default_rng(3)
    truth = np.array([[0.6, 0.8, -5.0], [1.0, 0.0, 2.0], [0.0, 1.0, -1.0]])
    pts, lab = [], []
    for k, (a, b, c) in enumerate(truth):
        s = rng.uniform(-40, 40, 30)
        p0 = -c * np.array([a, b])
        p = p0 + s[:, None] * np.array([-b, a]) + rng.normal(0, 0.05, (30, 1)) * [a, b]
        p[0] += 5 * np.array([a, b])                   # one outlier per line
        pts.append(p)
        lab.append(np.full(30, k))
    lines, rms, n, extent = fit_labelled_lines(np.vstack(pts), np.concatenate(lab), 4)
    for k in range(3):
        ln = lines[k] * np.sign(lines[k] @ truth[k])
        assert np.allclose(ln[:2], truth[k, :2], atol=2e-3)
        assert abs(ln[2] - truth[k, 2]) < 0.05
        assert rms[k] < 0.1 and n[k] == 29 and 60 < extent[k] <= 80
    assert np.all(np.isnan(lines[3])) and n[3] == 0


def _descent(offset_x: float, low: float, frames: int):
    """Run a straight-down descent from 6 m to ``low`` through the node's pipeline (15 Hz).

    Returns per frame (height, true R, true t, result, mode).
    """
    pipe = Pipeline(PipelineConfig.from_values({}))
    out = []
    for k in range(frames):
        h = 6.0 * (low / 6.0) ** (k / (frames - 1))
        R, t = _overhead(h, offset_x, yaw_deg=20.0 + 15.0 * k / frames)
        outcome = pipe.process(_frame(R, t, seed=k).image, CAM, k / 15.0)
        out.append((h, R, t, outcome.result, outcome.mode))
    return out


@pytest.mark.slow
@pytest.mark.parametrize('offset_x, low', [(0.0, 1.0), (0.5, 1.5)])
def test_final_descent_keeps_estimating(offset_x, low):
    """Keep estimating down to 1.0 m (1.5 m with the camera 0.5 m sideways): the issue's target.

    Within 2 % of range and 2°, reported partial once the H no longer fits the frame.
    """
    runs = _descent(offset_x, low, 45)
    for h, R, t, res, mode in runs:
        assert res is not None, f'no pose at {h:.2f} m ({mode})'
        pos, rot = _errors(res.detection, R, t)
        assert pos <= 2.0 and rot <= 2.0, (h, pos, rot)
        # Measured: at most 0.35 % and 0.25°.
        assert pos <= 0.6 and rot <= 0.5, (h, pos, rot)
    modes = [m for *_, m in runs]
    assert modes[0] == 'full search'
    assert modes.count('tracked') + modes.count('tracked (partial)') >= 0.75 * len(runs)
    last = runs[-1][3].detection
    assert last.partial and last.tracked
    # Only part of the lines is in view at the bottom, and both sets are represented.
    assert 4 <= len(last.visible_lines) < 8
    assert any(n.startswith('A') for n in last.visible_lines)
    # The full search alone cannot see an H larger than the frame.
    assert Estimator(CAM).process(_frame(runs[-1][1], runs[-1][2]).image) is None


def test_a_printed_h_is_tracked_as_the_icao_h_at_its_scale(small_h_views):
    """Track a 4.9 cm H approached from 45 to 130 px through a pipeline set to its size.

    Nothing but the pose is measured in metres: every frame gives the pose of the 3 m ICAO H
    seen from 61.5 times as far (the same image), scaled, and the same processing.
    """
    marker, cam, _ = small_h_views
    scale = HMarker().height / marker.height
    dims = np.array([marker.height, marker.width, marker.stroke, marker.crossbar])
    np.testing.assert_allclose(scale * dims, [3.0, 1.8, 0.4, 0.4], rtol=1e-12)   # the ICAO H
    small = Pipeline(PipelineConfig.from_values({
        'marker.height': marker.height, 'marker.width': marker.width,
        'marker.stroke': marker.stroke, 'marker.crossbar': marker.crossbar}))
    icao = Pipeline(PipelineConfig.default())
    errors = []
    for k in range(8):
        span = 45 * (130 / 45) ** (k / 7)
        R, t = look_at_pose(cam.fx * marker.height / span, 20.0, 30.0 + 2 * k, 0.0, (0.1, -0.05))
        outcomes = []
        for pipe, m, tk in ((small, marker, t), (icao, HMarker(), scale * t)):
            view = render(cam, R, tk, Scene(marker=m, polarity='dark', perimeter=False,
                                            texture='asphalt'),
                          Imaging(blur_sigma=0.7, noise_sigma=2.0, colour=True), seed=k)
            outcomes.append(pipe.process(view.image, cam, k / 15))
        got, ref = outcomes
        assert got.result is not None, got.rejection
        assert got.mode == ref.mode
        det, det_ref = got.result.detection, ref.result.detection
        np.testing.assert_allclose(scale * det.position, det_ref.position, rtol=1e-6)
        np.testing.assert_allclose(det.rotation, det_ref.rotation, atol=1e-6)
        np.testing.assert_allclose(det.corners, det_ref.corners, atol=1e-4)
        errors.append(_errors(det, R, t))
    pos, rot = np.array(errors).T
    # Measured: 0.009-0.086 % of range and 0.06-0.51°.
    assert pos.max() < 0.5 and rot.max() < 1.5, errors


def test_partial_view_is_flagged_and_less_certain():
    """Flag an H cut by the image border as partial, with a larger covariance.

    At the same range, the covariance (from the evidence used) is larger than the whole H's.
    """
    est = Estimator(CAM)
    cfg = TrackingConfig()
    R, t = _overhead(3.2, yaw_deg=0.0)
    full = track_frame(est, est.prepare(_frame(R, t).image), R, t, 'light', cfg)
    R2, t2 = _overhead(3.2, offset_x=2.0, yaw_deg=0.0)     # the left leg's outer edge cut off
    gray = est.prepare(_frame(R2, t2).image)
    part = track_frame(est, gray, R2, t2, 'light', cfg)
    assert not isinstance(full, str) and not isinstance(part, str), (full, part)
    assert not full.partial and part.partial
    assert 'B1' not in part.visible_lines and 'B4' in part.visible_lines
    assert np.all(np.isnan(part.cross_ratios))
    pos, rot = _errors(part, R2, t2)
    assert pos < 0.5 and rot < 0.5
    assert np.trace(part.covariance[:3, :3]) > 1.5 * np.trace(full.covariance[:3, :3])
    assert np.trace(part.covariance[3:, 3:]) > 1.5 * np.trace(full.covariance[3:, 3:])


WRONG_PRIORS = {
    'a stroke sideways': lambda R, t: (R, t + R @ [0.4, 0, 0]),
    'a bay sideways': lambda R, t: (R, t + R @ [1.0, 0, 0]),
    'legs swapped (1.4 m)': lambda R, t: (R, t + R @ [1.4, 0, 0]),
    'along the legs': lambda R, t: (R, t + R @ [0, 0.4, 0]),
    'a leg length along': lambda R, t: (R, t + R @ [0, 1.3, 0]),
    'turned 90 degrees': lambda R, t: (R @ rot_z(np.pi / 2), t),
    'turned 10 degrees': lambda R, t: (R @ rot_z(np.radians(10)), t),
    'range 30 % long': lambda R, t: (R, 1.3 * t),
    'range 30 % short': lambda R, t: (R, 0.7 * t),
}


@pytest.mark.parametrize('height, offset_x', [(1.0, 0.0), (1.5, 0.5), (2.0, 0.0)])
def test_wrong_prior_never_gives_a_pose(height, offset_x):
    """Refuse every deliberately wrong prior: no pose from it, nor a wrong one from the fallback.

    A wrong association must fail the checks. The fallback's full search may find the H on its
    own (its edge hypotheses see an H partly out of view): then its pose is the true one.
    """
    R, t = _overhead(height, offset_x)
    est = Estimator(CAM)
    gray = est.prepare(_frame(R, t, seed=5).image)
    for name, wrong in WRONG_PRIORS.items():
        Rw, tw = wrong(R, t)
        out = track_frame(est, gray, Rw, tw, 'light', TrackingConfig())
        assert isinstance(out, str), f'{name}: a pose from a wrong prior'
        tracker = Tracker()
        tracker.start(Rw, tw, 0.0)
        out = tracker.process(est, gray, 1 / 15)
        if out.detection is None:
            assert out.rejection, name
        else:
            assert not out.detection.tracked, name
            assert max(_errors(out.detection, R, t)) < 0.5, name
    # The right prior, and the same one turned by 180° (the H's symmetry), do give the pose.
    for Rp in (R, R @ HALF_TURN):
        det = track_frame(est, gray, Rp, t, 'light', TrackingConfig())
        assert not isinstance(det, str), det
        assert max(_errors(det, R, t)) < 0.5


def test_a_jolt_in_the_final_metres_is_followed():
    """Follow a jolt between frames when only part of the H is in view.

    No full search could take over there, so the tracker looks again with twice the capture
    range (the same checks) and re-measures around a fit that moved far.
    """
    R, t = _overhead(1.0)
    est = Estimator(CAM)
    gray = est.prepare(_frame(R, t, seed=2).image)
    for Rp, tp in ((R, t + R @ [0.05, 0, 0]),                       # 20 px sideways
                   (R @ rot_z(np.radians(2.0)), t)):                 # 2° turn
        tracker = Tracker()
        tracker.start(Rp, tp, 0.0)
        out = tracker.process(est, gray, 1 / 15)
        det = out.detection
        assert det is not None and det.partial and out.mode == 'tracked (partial)', out.rejection
        assert max(_errors(det, R, t)) < 0.2


def test_lost_prior_falls_back_to_a_full_search():
    """Find the H by a full search when it is not where the prior predicts (a jump)."""
    R, t = look_at_pose(12.0, 20.0, 30.0, 0.0, (0.05, 0.02))
    est = Estimator(CAM)
    tracker = Tracker()
    first = tracker.process(est, est.prepare(_frame(R, t).image), 0.0)
    assert first.detection is not None and first.mode == 'full search'
    second = tracker.process(est, est.prepare(_frame(R, t, seed=1).image), 1 / 15)
    assert second.detection is not None and second.mode == 'tracked'
    # The camera jumps: the H is now elsewhere in the image, smaller and turned.
    R2, t2 = look_at_pose(16.0, 30.0, 80.0, 10.0, (-0.25, -0.15))
    third = tracker.process(est, est.prepare(_frame(R2, t2, seed=2).image), 2 / 15)
    assert third.detection is not None and third.mode in ('window search', 'full search')
    assert max(_errors(third.detection, R2, t2)) < 0.5
    # Nothing in view: nothing reported, and the track is gone.
    empty = render(CAM, R2, t2, Scene(texture='smooth', show_h=False), IMAGING).image
    lost = tracker.process(est, est.prepare(empty), 3 / 15)
    assert lost.detection is None and 'full search' in lost.rejection
    assert tracker.predict(4 / 15) is None


def test_a_track_fits_in_the_tone_curve_its_first_fit_told(monkeypatch):
    """With ``tone_curve`` auto, the full search fits in both curves, the tracked frames in one.

    The camera's curve does not change from frame to frame: a track need not pay twice.
    """
    import helipad_pose.core.photometric.fit as fit
    both = []
    real = fit.better_fit
    monkeypatch.setattr(fit, 'better_fit', lambda *a: both.append(a) or real(*a))
    est = Estimator(CAM, tone_curve='auto')
    tracker = Tracker()
    outcomes = []
    for k in range(4):
        R, t = _overhead(20.0 - 0.2 * k, 0.3)     # a 60 px H: the photometric fit runs
        outcomes.append(tracker.process(est, est.prepare(_frame(R, t, seed=k).image), k / 15))
        det = outcomes[-1].detection
        assert det is not None and det.photometric is not None, outcomes[-1].rejection
        pos, rot = _errors(det, R, t)
        assert pos < 0.5 and rot < 2.0, (k, pos, rot)
    assert [o.mode for o in outcomes] == ['full search'] + ['tracked'] * 3
    assert len(both) == 1                     # the full search's alone
    assert {o.detection.photometric.tone_curve for o in outcomes} == {'linear'}


def test_frames_without_an_h_run_the_edge_segments_only_every_interval(monkeypatch):
    """The costly edge segments of a full search at most every edge_interval_s of image time.

    The pad out of view (a vehicle pitching to chase it): 12 frames at 10 Hz without an H,
    then the H again, found by the coarse pass whether or not the edge segments are due.
    """
    R, t = look_at_pose(15.0, 10.0, 0.0)
    est = Estimator(CAM)
    searched = est.search_gray
    ran = []

    def spy(*args, **kw):
        out = searched(*args, **kw)
        ran.append(out.times.ms['hypotheses'] > 0)
        return out
    monkeypatch.setattr(est, 'search_gray', spy)
    tracker = Tracker(TrackingConfig(edge_interval_s=0.5))
    for k in range(12):
        empty = render(CAM, R, t, Scene(texture='smooth', show_h=False), IMAGING, seed=k).image
        assert tracker.process(est, est.prepare(empty), 100.0 + 0.1 * k).detection is None
    assert ran == [k % 5 == 0 for k in range(12)]
    back = tracker.process(est, est.prepare(_frame(R, t, seed=12).image), 101.2)
    assert back.detection is not None and back.mode == 'full search'
    assert max(_errors(back.detection, R, t)) < 0.5
    # Time went backwards (a bag restarted): the edge segments are due at once.
    tracker.reset()
    ran.clear()
    empty = render(CAM, R, t, Scene(texture='smooth', show_h=False), IMAGING, seed=0).image
    tracker.process(est, est.prepare(empty), 50.0)
    assert ran == [True]


def test_reverification_drops_an_unconfirmed_lock():
    """Drop a lock that the full search does not confirm, within the re-verification interval.

    While tracking succeeds, a full search still runs every reverify_interval_s; when it does
    not confirm an H that should be wholly in view, the lock is dropped (no pose).
    """
    interval = 0.5
    est = Estimator(CAM)
    tracker = Tracker(TrackingConfig(reverify_interval_s=interval))
    R, t = _overhead(5.0)
    first = tracker.process(est, est.prepare(_frame(R, t).image), 0.0)
    assert first.detection is not None and first.mode == 'full search'
    # From here on the full search no longer sees the H (told to ignore H's under 1000 px),
    # while the tracker, which has the prior, still could.
    blind = Estimator(CAM, config=DetectorConfig(min_size_px=1000.0))
    assert blind.process(_frame(R, t, seed=1).image) is None
    results, modes, reasons = [], [], []
    for k in range(1, 12):
        stamp = k / 15
        out = tracker.process(blind, blind.prepare(_frame(R, t, seed=k).image), stamp)
        results.append((stamp, out.detection))
        modes.append(out.mode)
        reasons.append(out.rejection)
    tracked = [s for s, d in results if d is not None]
    dropped = [s for s, d in results if d is None]
    assert tracked and tracked[0] == 1 / 15            # the tracker alone would follow it
    # ... but not past the first frame at or after the interval (15 Hz frames)
    assert dropped and dropped[0] <= interval + 1 / 15 + 1e-9
    assert all(d is None for s, d in results if s >= dropped[0])
    first_drop = [s for s, _ in results].index(dropped[0])
    assert 'lock dropped' in reasons[first_drop], reasons
    assert tracker.locks_dropped >= 1
    assert 're-verification' in modes


def test_reverification_confirms_a_good_lock():
    """Keep the track when the full search finds the tracked H (no dropped lock)."""
    est = Estimator(CAM)
    tracker = Tracker(TrackingConfig(reverify_interval_s=0.2))
    modes = []
    for k in range(8):
        R, t = _overhead(5.0 - 0.05 * k)
        out = tracker.process(est, est.prepare(_frame(R, t, seed=k).image), k / 15)
        assert out.detection is not None and out.rejection == '', out.rejection
        modes.append(out.mode)
    assert modes.count('re-verification') >= 2 and modes.count('tracked') >= 3
    assert tracker.locks_dropped == 0


def test_a_window_is_searched_as_the_whole_frame_with_the_photometric_fit():
    """A re-verification's window verifies candidates as the whole frame does.

    A 45 px H under blur 2 and noise 8 whose lines alone are too uncertain (the photometric
    fit measures it): the window around it finds it too. Verified by the lines alone,
    the windows of a moving-pad flight dropped their lock every re-verification at 20 m.
    """
    R, t = look_at_pose(28.0, 25.0, 34.0)
    image = render(CAM, R, t, SCENE, Imaging(blur_sigma=2.0, noise_sigma=8.0), seed=2).image
    assert Estimator(CAM, photometric='off').process(image) is None
    est = Estimator(CAM)
    whole = est.process(image)
    assert whole is not None and whole.photometric is not None
    gray = est.prepare(image)
    roi = window_roi(est, gray.shape, R, t, TrackingConfig())
    assert roi is not None and (roi[2] - roi[0]) * (roi[3] - roi[1]) < 0.1 * gray.size
    found = window_detections(est, gray, roi, R)
    assert found and found[0].photometric is not None
    assert max(_errors(found[0], R, t)) < 3.0


def test_pipeline_tracks_by_default_and_can_search_every_frame():
    R, t = _overhead(5.0)
    frames = [_frame(R, t, seed=k).image for k in range(3)]
    on = Pipeline(PipelineConfig.from_values({}))
    off = Pipeline(PipelineConfig.from_values({'tracking': False}))
    for k, img in enumerate(frames):
        a, b = on.process(img, CAM, k / 15), off.process(img, CAM, k / 15)
        assert a.result is not None and b.result is not None and not a.rejection
        assert np.linalg.norm(a.result.vehicle_position - b.result.vehicle_position) < 0.01
    assert a.mode == 'tracked' and b.mode == 'full search' and a.elapsed_ms > 0
    assert a.status()['tracking'] == 'tracked' and a.status()['partial view'] == 'no'
    with pytest.raises(ValueError):
        PipelineConfig.from_values({'reverify_interval_s': -1.0})
