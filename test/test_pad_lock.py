# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""Two H's in view: the pad lock keeps to one, in the tracker and over a whole bag."""

from pathlib import Path

from helipad_pose.core.estimator import Estimator
from helipad_pose.core.frames import rot_z
from helipad_pose.core.tracking import Tracker
from helipad_pose.core.tracking.lock import camera_in_marker, jump_limit, MIN_JUMP_M, PadLock
from helipad_pose.tools.recordings import recordings
from helipad_pose.tools.render import Imaging, render, Scene
from helipad_pose.tools.replay import replay_offline
from helipad_pose.tools.second_pad import with_second_pad
import numpy as np
import pytest


BAGS = Path(__file__).resolve().parents[1] / 'bags'


class _Seen:
    """A stand-in detection of a pad seen from a camera at ``where`` in its marker frame."""

    def __init__(self, where, yaw=0.0):
        self.rotation = rot_z(yaw)
        self.position = -self.rotation @ np.asarray(where, float)


def test_the_camera_position_in_the_marker_frame():
    det = _Seen([1.0, -2.0, 15.0], yaw=0.7)
    np.testing.assert_allclose(camera_in_marker(det), [1.0, -2.0, 15.0], atol=1e-12)


def test_acquisition_takes_the_pad_nearest_the_vertical_and_keeps_it():
    lock = PadLock(timeout_s=5.0)
    a, b = _Seen([2.0, 1.0, 20.0]), _Seen([-9.0, 4.0, 20.0])    # A 2.2 m, B 9.8 m off
    assert lock.choose([b, a], 0.0) is a and lock.others == 1
    lock.seen(a, 0.0)
    # The vehicle drifts 4 m toward B: B is now nearer the vertical, A is kept.
    a2, b2 = _Seen([-2.0, 1.0, 19.0]), _Seen([-13.0, 4.0, 19.0])
    assert lock.choose([b2, a2], 1.0) is a2
    lock.seen(a2, 1.0)
    # A out of view: B alone is not taken for it (it is nearer where B was).
    assert lock.choose([_Seen([-13.5, 4.0, 18.0])], 2.0) is None
    assert lock.ignored == 3
    # The H's half turn, or a twin's rotation, is the same place (the same translation).
    turned = _Seen([-2.0, 1.0, 18.0])
    turned.rotation = turned.rotation @ rot_z(np.pi)
    assert lock.choose([turned], 3.0) is turned
    # After the timeout unseen, the lock is gone and the next H is acquired afresh.
    assert lock.choose([b2], 9.0) is b2
    lock.seen(b2, 9.0)
    assert lock.distance(b2) == 0.0


def test_the_lock_settles_on_the_pad_nearest_the_vertical_then_keeps_it():
    """A first search that found only the farther pad: the nearer one takes the lock in time."""
    lock = PadLock(settle_s=0.5)
    a, b = _Seen([1.0, 0.5, 24.0]), _Seen([-11.0, 0.5, 24.0])     # A 1.1 m, B 11 m off
    assert lock.choose([b], 0.0) is b and lock.settling(0.0)
    lock.seen(b, 0.0)
    assert lock.choose([b, a], 0.2) is a and lock.others == 1
    lock.seen(a, 0.2)
    assert not lock.settling(0.6)
    # Settled: a pad nearer the vertical than the locked one no longer takes it.
    lock2 = PadLock(settle_s=0.5)
    assert lock2.choose([b], 0.0) is b
    lock2.seen(b, 0.0)
    assert lock2.choose([b, a], 0.6) is b
    # A frame a track follows (no full search): a search beside it moves the settling lock.
    lock3 = PadLock(settle_s=0.5)
    assert lock3.choose([b], 0.0) is b
    lock3.seen(b, 0.0)
    assert lock3.nearer_pad([a], 0.1) is a and lock3.moved == 1 and lock3.others == 1
    lock3.seen(a, 0.1)
    assert lock3.nearer_pad([b], 0.2) is None                  # farther from the vertical
    assert lock3.nearer_pad([_Seen([0.5, 0.5, 24.0])], 0.3) is None   # the same pad
    with pytest.raises(ValueError):
        PadLock(settle_s=-1.0)


def test_a_lone_h_far_from_the_locked_pad_is_another_pad():
    """The search may find only the other pad: it is refused, not taken for the locked one."""
    lock = PadLock()
    lock.seen(_Seen([0.0, 0.0, 30.0]), 0.0)
    near = _Seen([4.0, -2.0, 28.0])        # 4.9 m moved: within 0.4 of the 28 m range
    assert jump_limit(near) == pytest.approx(0.4 * np.linalg.norm(near.position))
    assert lock.choose([near], 0.5) is near and lock.ignored == 0
    lock.seen(near, 0.5)
    far = _Seen([20.0, -2.0, 28.0])        # 16 m from it (the limit: 13.8 m)
    assert lock.choose([far], 1.0) is None and lock.ignored == 1
    # Not remembered as another pad: it may be the locked one after a turn of the vehicle.
    assert lock.others == 0 and lock.locked
    close = _Seen([1.0, 0.0, 1.0])         # low: the jump limit is MIN_JUMP_M
    assert jump_limit(close) == MIN_JUMP_M


def test_a_lone_pad_moved_beyond_the_jump_limit_is_acquired_afresh():
    """One pad lost from a track as the vehicle pitched: refused alone_s, then acquired.

    (A ship's deck, 20 m below: the pad 33 degrees ahead at the last sighting, 15 degrees
    behind when the vehicle, chasing it, pitched up to stop; remembered as another pad it was
    refused for the lock's timeout and drove out of view.)
    """
    lock = PadLock(timeout_s=10.0, alone_s=0.5)
    before = _Seen([0.0, 11.2, 17.3])
    lock.seen(lock.choose([before], 0.0), 0.0)
    after = _Seen([0.0, -5.0, 18.7])       # 16 m from its last place (the limit: 7.7 m)
    assert lock.choose([after], 0.3) is None and lock.others == 0
    assert lock.choose([after], 0.6) is after and lock.settling(0.6)
    lock.seen(after, 0.6)
    assert lock.distance(after) == 0.0 and lock.others == 0
    # With another pad known (two H in one frame) the same jump is refused for the timeout.
    lock = PadLock(timeout_s=10.0, alone_s=0.5)
    other = _Seen([-30.0, 11.2, 17.3])
    lock.seen(lock.choose([before, other], 0.0), 0.0)
    assert lock.others == 1
    assert lock.choose([after], 0.6) is None and lock.choose([after], 9.0) is None
    assert lock.choose([after], 10.5) is after


def test_a_stream_that_goes_back_in_time_forgets_the_lock():
    lock = PadLock()
    a, b = _Seen([1.0, 0.0, 10.0]), _Seen([12.0, 0.0, 10.0])
    lock.choose([a, b], 5.0)
    lock.seen(a, 5.0)
    assert lock.choose([b], 1.0) is b and not lock.others   # acquired afresh


def test_the_tracker_keeps_the_pad_it_locked_onto():
    """Keep to the first of two H's 12 m apart, whichever ranks first in a search.

    Frames and searches stay on the pad nearest the vertical once the lock settled
    (PadLock.settle_s of image time after acquisition; the first search may find only the
    other pad).
    """
    rec = next(r for r in recordings() if r.name == 'two_pads')
    cam, est, tracker = rec.camera, Estimator(rec.camera), Tracker()
    best_other, chosen, settling = 0, [], []
    for k, R, t, imaging in rec.poses():
        if k % 3 or k > 57:        # every third frame while both are in view (0.2 s apart)
            continue
        img = render(cam, R, t, rec.scene, imaging, seed=k).image
        R2, t2 = rec.second(R, t)
        img = with_second_pad(img, cam, R2, t2, rec.scene, imaging, seed=k + 500)
        found = est.search(img)
        best_other += len(found.detections) == 2 and \
            np.linalg.norm(found.best.position - t2) < np.linalg.norm(found.best.position - t)
        out = tracker.process(est, est.prepare(img), k / 15)
        if out.detection is not None:
            error = np.linalg.norm(out.detection.position - t) / np.linalg.norm(t)
            (settling if tracker.lock.settling(k / 15) else chosen).append(error)
    assert best_other >= 5                 # ranked first, the other pad would have been taken
    # Where a search finds only the other pad, nothing is chosen (5 of 20 frames): the
    # detector's recall, which this test does not measure, beyond most frames posed.
    # Measured: the first two frames (0.2 s) on the other pad, every later one on the first.
    assert len(chosen) >= 12 and max(chosen) < 0.01
    assert len(settling) <= 3
    # The other pad was seen, and ignored, by the searches of the whole frame (acquisition,
    # settling, recovery; a re-verification searches the window around the track).
    assert tracker.lock.ignored >= 2


def test_two_pads_bag_the_track_never_jumps(tmp_path):
    """Replay bags/two_pads: once the lock settled, every pose is the first pad's (the truth).

    (Taking the best-ranked H, the track started on the second pad and switched 3 times.) The
    first search may find only the second pad; within PadLock.settle_s the first, nearer the
    vertical, takes the lock, and after it the track never moves.
    """
    rec = next(r for r in recordings() if r.name == 'two_pads')
    result = replay_offline(BAGS / 'two_pads', tmp_path, progress=False, write_bag=False)
    assert len(result.frames) == rec.frames == 90
    detected = [r for r in result.frames if r.detected]
    # 78-83 of 90 (as the detector changes): the rest find only the second pad (refused), or
    # are ambiguous.
    assert len(detected) >= 0.8 * rec.frames
    # The second pad is 12 m from the first: a jump would be an error of metres. Measured:
    # the first pose (frame 0) the second pad's, the other 82 the first's.
    settle_ns = PadLock().settle_s * 1e9
    settled = [r for r in detected if r.stamp_ns - detected[0].stamp_ns > settle_ns]
    assert len(settled) >= len(detected) - 8
    assert max(r.relative_position_error for r in settled) < 0.02
    first = next(i for i, r in enumerate(detected) if r.relative_position_error < 0.02)
    assert first <= 2 and max(r.relative_position_error for r in detected[first:]) < 0.02
    assert result.summary()['position_error_pct_median'] < 0.3


def test_a_second_pad_is_painted_where_it_lies():
    rec = next(r for r in recordings() if r.name == 'two_pads')
    # Frame 24: 18.7 m up, both pads in view (the detector v3 finds both from frame 23 on).
    _, R, t, imaging = next(p for p in rec.poses() if p[0] == 24)
    one = render(rec.camera, R, t, rec.scene, Imaging(), seed=1).image
    R2, t2 = rec.second(R, t)
    two = with_second_pad(one, rec.camera, R2, t2, rec.scene, Imaging(), seed=1)
    found = Estimator(rec.camera).search(two)
    assert len(found.detections) == 2
    errors = sorted(min(np.linalg.norm(d.position - t), np.linalg.norm(d.position - t2))
                    for d in found.detections)
    assert errors[-1] < 0.01 * np.linalg.norm(t2)
    # A pad behind the camera or out of the picture changes nothing.
    assert with_second_pad(one, rec.camera, R2, -t2, rec.scene) is one
    assert with_second_pad(one, rec.camera, R2, t2 + [500.0, 0.0, 0.0], Scene()) is one


def test_acquisition_finds_both_pads_and_takes_the_one_nearest_the_vertical():
    """A hover 20 m over the landing pad, a second pad 12 m away in view (the fault flight's).

    The coarse pass alone found only the second, farther pad in 2 of these 12 frames; to
    acquire the lock, a fresh tracker's search has the fine pass too, and takes the first.
    """
    from helipad_pose.core.frames import rot_x, rot_y
    from helipad_pose.tools.sim.camera import RenderedView
    from helipad_pose.tools.sim.camera_faults import SecondPad
    from helipad_pose.tools.sim.fly_ardupilot import SimOptions
    from helipad_pose.tools.sim.world import Pad, VehiclePose

    plan = SimOptions(pad_offset=(6.0, 3.0), pad_yaw_deg=30.0).plan()
    view = SecondPad(RenderedView(plan.world, plan.camera, plan.extrinsics),
                     Pad(6.0, -9.0, 0.0, np.radians(-20.0)))
    est = Estimator(plan.camera, plan.world.scene.marker)
    rng = np.random.default_rng(1)
    only_second, acquired = 0, []
    for i in range(12):
        R = rot_z(rng.uniform(-0.05, 0.05)) @ rot_y(rng.uniform(-0.06, 0.06)) @ \
            rot_x(rng.uniform(-0.06, 0.06))
        where = [rng.uniform(-0.3, 0.3), rng.uniform(-0.3, 0.3), -20.0 + rng.uniform(-0.3, 0.3)]
        gray = est.prepare(view(VehiclePose(i * 0.1, np.array(where), R,
                                            int(1e9 + i * 1e8))).image)
        first = est.search_gray(gray, None, exhaustive=False).detections
        only_second += bool(first) and min(map(_off_vertical_m, first)) > 8.5
        out = Tracker().process(est, gray, i * 0.1)
        acquired.append(_off_vertical_m(out.detection))
    assert only_second >= 1
    # The landing pad lies 6.7 m from the plumb line, the second pad 10.8 m.
    assert max(acquired) < 8.5


def _off_vertical_m(det) -> float:
    return float(np.hypot(*camera_in_marker(det)[:2]))
