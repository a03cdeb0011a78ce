# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""The search of a window around the predicted H, when tracking it failed."""

from __future__ import annotations

import numpy as np

from .config import TrackingConfig
from ..detection import StreamSearch
from ..estimator import Detection, Estimator


def window_roi(estimator: Estimator, shape: tuple[int, int], rotation: np.ndarray,
               translation: np.ndarray, cfg: TrackingConfig
               ) -> tuple[int, int, int, int] | None:
    """Return the window (x0, y0, x1, y1) around the predicted H, full-image pixels.

    None when it is as large as the frame (more than 0.6 of it: as costly as the full search).
    """
    cam = estimator.camera
    px = cam.project(estimator.marker.corners @ rotation.T + translation)
    lo, hi = px.min(axis=0), px.max(axis=0)
    m = cfg.window_margin * float(np.max(hi - lo)) + 8.0
    h, w = shape
    x0, y0 = int(max(lo[0] - m, 0)), int(max(lo[1] - m, 0))
    x1, y1 = int(min(hi[0] + m + 1, w)), int(min(hi[1] + m + 1, h))
    if x1 <= x0 or y1 <= y0 or (x1 - x0) * (y1 - y0) > 0.6 * w * h:
        return None
    return x0, y0, x1, y1


def window_detections(estimator: Estimator, gray: np.ndarray,
                      roi: tuple[int, int, int, int], rotation: np.ndarray,
                      tone_curve: str | None = None) -> list[Detection]:
    """Run a single frame's search (:meth:`Estimator.search_gray`) on ``roi``; best first.

    ``tone_curve``: the one the track's fits told (see :class:`StreamSearch`).
    """
    return list(estimator.search_gray(gray, rotation, exhaustive=False, roi=roi,
                                      stream=StreamSearch(tone_curve=tone_curve)).detections)


def window_search(estimator: Estimator, gray: np.ndarray, rotation: np.ndarray,
                  translation: np.ndarray, cfg: TrackingConfig,
                  tone_curve: str | None = None) -> Detection | None:
    """Run the full search on a window around the predicted H only; the detection or None."""
    roi = window_roi(estimator, gray.shape, rotation, translation, cfg)
    found = [] if roi is None else window_detections(estimator, gray, roi, rotation,
                                                     tone_curve)
    return found[0] if found else None
