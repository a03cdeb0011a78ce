# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""The pose a track predicts for the next frame, and how it compares with what is seen."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..camera import Camera
from ..estimator import Detection
from ..frames import exp_so3, log_so3
from ..marker import HALF_TURN, HMarker


@dataclass
class TrackState:
    """One estimate of the track: its image time (seconds) and camera_R_marker, camera_t_marker."""

    stamp: float
    rotation: np.ndarray
    translation: np.ndarray


def predict_pose(history: list[TrackState], stamp: float, max_prior_age_s: float,
                 ) -> tuple[np.ndarray, np.ndarray] | None:
    """Predict the pose at image time ``stamp``, or None without a recent enough estimate.

    Constant velocity over the last two estimates of ``history`` (oldest first), or the last
    one alone (one estimate, or the two too close together or too far apart in time).
    """
    if not history:
        return None
    last = history[-1]
    dt = stamp - last.stamp
    if not 0.0 <= dt <= max_prior_age_s:
        return None
    if len(history) < 2:
        return last.rotation, last.translation
    prev = history[-2]
    dt_prev = last.stamp - prev.stamp
    if dt_prev <= 1e-6 or dt_prev > max_prior_age_s:
        return last.rotation, last.translation
    a = min(dt / dt_prev, 2.0)
    t = last.translation + a * (last.translation - prev.translation)
    R = exp_so3(a * log_so3(last.rotation @ prev.rotation.T)) @ last.rotation
    if t[2] <= 0:
        return last.rotation, last.translation
    return R, t


def fits_frame(camera: Camera, marker: HMarker, R: np.ndarray, t: np.ndarray,
               shape: tuple[int, int], margin_px: float = 2.0) -> bool:
    """Tell whether the whole outline of the H, at this pose, lies inside the image."""
    pc = marker.corners @ R.T + t
    if pc[:, 2].min() <= 1e-6:
        return False
    px = camera.project(pc)
    h, w = shape
    return bool(((px >= margin_px) & (px <= (w - 1 - margin_px, h - 1 - margin_px))).all())


def same_pose(det: Detection, R: np.ndarray, t: np.ndarray, marker: HMarker) -> bool:
    """Tell whether a detection is the predicted H (its grid within half a stroke of it).

    Either way round (the 180° symmetry).
    """
    X = marker.grid_points
    a = X @ det.rotation.T + det.position
    b = X @ R.T + t
    tol = 0.5 * min(marker.stroke, marker.crossbar)
    c = X @ HALF_TURN @ R.T + t
    return bool(min(np.abs(a - b).max(), np.abs(a - c).max()) < tol)
