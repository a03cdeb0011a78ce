# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""Evaluation of an estimate against ground truth: the one place the errors are defined.

Used by the replay report, the tests and the benchmarks, so that "position error" and
"orientation error" mean the same everywhere. Poses are the H centre (metres) and the marker
frame's rotation (marker -> camera), both in the same frame (normally the camera optical frame).
"""

from __future__ import annotations

import math
from typing import Iterable

import numpy as np

from .frames import rotation_angle
from .marker import HALF_TURN


def position_error(estimate: np.ndarray, truth: np.ndarray) -> float:
    """|estimate - truth|, metres."""
    return float(np.linalg.norm(np.asarray(estimate, float) - np.asarray(truth, float)))


def relative_position_error(estimate: np.ndarray, truth: np.ndarray) -> float:
    """|estimate - truth| / |truth| (a fraction of the range; NaN for a truth at the origin)."""
    rng = float(np.linalg.norm(truth))
    return position_error(estimate, truth) / rng if rng > 0 else math.nan


def orientation_error_deg(estimate: np.ndarray, truth: np.ndarray,
                          symmetric: bool = True) -> float:
    """Angle between two rotations, degrees; modulo the H's 180° symmetry unless told not."""
    R, T = np.asarray(estimate, float), np.asarray(truth, float)
    angle = rotation_angle(R.T @ T)
    if symmetric:
        angle = min(angle, rotation_angle((R @ HALF_TURN).T @ T))
    return math.degrees(angle)


def view_tilt_deg(rotation: np.ndarray) -> float:
    """Return the angle between the optical axis and the pad's downward normal, degrees.

    0 is looking straight down at the pad; ``rotation`` is marker -> camera.
    """
    return math.degrees(math.acos(max(-1.0, min(1.0, -float(np.asarray(rotation)[2, 2])))))


def percentile(values: Iterable[float], q: float) -> float:
    """Return the ``q``-th percentile of the finite values; NaN when there are none."""
    a = np.asarray(list(values), float)
    a = a[np.isfinite(a)]
    return float(np.percentile(a, q)) if a.size else math.nan
