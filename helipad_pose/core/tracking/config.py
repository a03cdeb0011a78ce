# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""Settings of the tracker, and the names of the marker lines it measures."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


#: Names of the 8 marker lines (README numbering, 1-based): A1..A4, B1..B4.
LINE_NAMES: tuple[str, ...] = tuple(f'{s}{i + 1}' for s in 'AB' for i in range(4))


@dataclass(frozen=True)
class TrackingConfig:
    """Settings of the tracker.

    Attributes:
        reverify_interval_s: a full-frame search runs at least this often (image time) while
            tracking, seconds; it bounds how long a wrong lock could last.
        max_prior_age_s: a prior older than this (image time) is not used, seconds.
        capture_px: the largest distance between a predicted and a measured edge, pixels (the
            profiles reach this far at most, and less than half a stroke).
        min_side_support: fraction of a predicted in-view side's profiles that must find its
            edge with the right polarity.
        min_profiles_in_view: a side with fewer profiles inside the image is not in view.
        min_line_extent_px: a line counts as measured when its edge points span this, pixels.
        window_margin: the window searched around the predicted H, as a fraction of its size
            on each side. 1.0: the detector's local-mean threshold scales with the window, and
            in a tighter one its coarse pass lost a 50-60 px H (0.3: 3 of 24 found, 0.6: 19;
            the fine pass then took 20 ms, more than the whole frame's 15); 3.7 ms at 1.0.
        lock_timeout_s: with several H in view, the pad locked onto is kept until it has not
            been seen for this long (image time), seconds (:mod:`.lock`).
        edge_interval_s: a full search runs the detector's edge segments (the H's no
            threshold leaves as one region; 4-5x the rest of a search without an H) at most
            this often (image time), seconds; 0: on every frame that needs them.
    """

    reverify_interval_s: float = 0.5
    max_prior_age_s: float = 0.5
    capture_px: float = 12.0
    min_side_support: float = 0.6
    min_profiles_in_view: int = 4
    min_line_extent_px: float = 10.0
    window_margin: float = 1.0
    lock_timeout_s: float = 10.0
    edge_interval_s: float = 0.5

    def __post_init__(self) -> None:
        for name in ('reverify_interval_s', 'max_prior_age_s', 'capture_px',
                     'min_line_extent_px', 'window_margin', 'lock_timeout_s', 'edge_interval_s'):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise ValueError(f'{name} must be finite and >= 0, got {v}')
        if not 0 < self.min_side_support <= 1:
            raise ValueError('min_side_support must be in (0, 1]')
