# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""The search of a window around the predicted H, when tracking it failed."""

from __future__ import annotations

import numpy as np

from .config import TrackingConfig
from ..detection import find_candidates
from ..estimator import Detection, Estimator


def window_search(estimator: Estimator, gray: np.ndarray, rotation: np.ndarray,
                  translation: np.ndarray, cfg: TrackingConfig) -> Detection | None:
    """Run the full search on a window around the predicted H only; the detection or None."""
    cam = estimator.camera
    px = cam.project(estimator.marker.corners @ rotation.T + translation)
    lo, hi = px.min(axis=0), px.max(axis=0)
    m = cfg.window_margin * float(np.max(hi - lo)) + 8.0
    h, w = gray.shape
    x0, y0 = int(max(lo[0] - m, 0)), int(max(lo[1] - m, 0))
    x1, y1 = int(min(hi[0] + m + 1, w)), int(min(hi[1] + m + 1, h))
    if (x1 - x0) * (y1 - y0) > 0.6 * w * h:
        return None                     # as costly as the full search, which follows
    found = find_candidates(gray, cam, estimator.marker, estimator.config, None,
                            lambda c: estimator.verify(c, rotation), roi=(x0, y0, x1, y1))
    if not found:
        return None
    found.sort(key=lambda d: -d.score)
    return found[0]
