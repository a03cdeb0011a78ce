# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""The detectors compare.py times, each a callable doing detection and pose on one frame.

helipad_pose (a full search, and one tracked frame), OpenCV ArUco and AprilTag 3.
"""

from __future__ import annotations

from compare_scenes import camera_for, h_scene, tag_scene, TAG_SIZE
import cv2
from helipad_pose import Camera, Estimator
from helipad_pose.core.frames import exp_so3
from helipad_pose.core.tracking import Tracker
import numpy as np
from tags import AprilTagDetector, pupil_apriltags


def make_runner(name: str, size: str, seed: int = 0, ground: str = 'textured'):
    """(callable that detects + estimates pose on its frame, frame) for one detector."""
    if name.startswith('apriltag') and pupil_apriltags is None:
        return None, None
    if name.startswith('helipad_pose'):
        img, _ = h_scene(size, seed, ground=ground)
    else:
        family = cv2.aruco.DICT_4X4_50 if name == 'aruco' else cv2.aruco.DICT_APRILTAG_36h11
        img = tag_scene(size, seed, family, ground=ground)[0]
    return detector_on(name, size, img), img


def detector_on(name: str, size: str, img: np.ndarray):
    """Return a callable running detector ``name`` (detection + pose) on ``img``.

    For helipad_pose it carries ``search``, the same call returning its outcome (per-stage
    times).
    """
    cam = camera_for(size)
    if name == 'helipad_pose':
        est = Estimator(cam)

        def run_h():
            return est.process(img)
        run_h.search = lambda: est.search(img, exhaustive=False)
        return run_h
    if name == 'helipad_pose_tracking':
        return tracking_on(cam, img)
    if name == 'aruco':
        det = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50),
                                      cv2.aruco.DetectorParameters())
        obj = np.array([[-0.5, 0.5, 0], [0.5, 0.5, 0], [0.5, -0.5, 0], [-0.5, -0.5, 0]],
                       np.float64) * TAG_SIZE

        def run():
            corners, ids, _ = det.detectMarkers(img)
            if ids is None:
                return None
            return cv2.solvePnP(obj, corners[0].reshape(4, 2).astype(np.float64), cam.K, None,
                                flags=cv2.SOLVEPNP_IPPE_SQUARE)
        return run
    if name.startswith('apriltag'):
        decimate = 2.0 if name.endswith('decimate2') else 1.0
        det = AprilTagDetector(families='tag36h11', nthreads=1, quad_decimate=decimate)
        params = (cam.fx, cam.fy, cam.K[0, 2], cam.K[1, 2])
        return lambda: det.detect(img, estimate_tag_pose=True, camera_params=params,
                                  tag_size=TAG_SIZE) or None
    raise ValueError(name)


def tracking_on(cam: Camera, img: np.ndarray):
    """Return a callable tracking the H in ``img`` from the previous frame's pose.

    One tracked frame of a 30 Hz stream: the prior is this frame's pose moved by 0.3°, 1 % in
    range and 2 cm.
    """
    est = Estimator(cam)
    det = est.process(img)
    if det is None:
        return lambda: None
    R0 = exp_so3(np.radians([0.2, -0.1, 0.2])) @ det.rotation
    t0 = det.position * 1.01 + [0.02, -0.01, 0.0]
    tracker = Tracker()

    def run():
        tracker.start(R0, t0, 0.0, det.polarity)
        out = tracker.process(est, est.prepare(img), 1 / 30)
        return out.detection if out.mode == 'tracked' else None
    return run


DETECTORS = ('helipad_pose', 'helipad_pose_tracking', 'aruco', 'apriltag', 'apriltag_decimate2')
