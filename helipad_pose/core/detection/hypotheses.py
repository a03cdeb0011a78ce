# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""H hypotheses from edge segments: seeds from strokes, the outline fitted to the segments.

The regions stage keeps an outline only when the whole H is one clean region; these
hypotheses need only most of its edges (see :mod:`.strokes` and :mod:`.outline_fit`). Each is
an outline for the edges stage, like a traced 12-gon. Ideal pixels.
"""

from __future__ import annotations

import numpy as np

from .config import DetectorConfig
from .outline_fit import assign_segments, fit_outline_to_segments, near_segments
from .results import Hypothesis
from .segments import merge_collinear, Segments
from .strokes import find_strokes, seed_homographies
from ..marker import HMarker


def hypotheses(seg: Segments, marker: HMarker,
               cfg: DetectorConfig) -> list[Hypothesis]:
    """Return the H outlines the segments support, best first (one per marking)."""
    # Strokes from whole lines (pieces of one side merged), the fit to the pieces themselves.
    merged = merge_collinear(seg)
    st = find_strokes(merged, cfg)
    seeds = seed_homographies(merged, st, marker, cfg)
    if not seeds:
        return []
    # A first look at every seed (one loose assignment), then the best refitted.
    scored = []
    mid = seg.midpoint
    for H, width in seeds:
        cover = assign_segments(near_segments(seg, mid, H, marker), H, marker, max(3.0, width))[2]
        scored.append((cover, H, width))
    scored.sort(key=lambda x: -x[0])
    found: list[Hypothesis] = []
    for cover, H, width in scored[:cfg.max_seeds]:
        if cover < 0.5 * cfg.min_outline_coverage:
            break
        hyp = fit_outline_to_segments(seg, H, marker, cfg, max(width, 2.0))
        if hyp is None:
            continue
        centre = hyp.outline.mean(axis=0)
        span = float(np.ptp(hyp.outline, axis=0).max())
        if any(np.linalg.norm(centre - h.outline.mean(axis=0)) < 0.2 * span for h in found):
            continue
        found.append(hyp)
    found.sort(key=lambda h: -h.coverage)
    return found
