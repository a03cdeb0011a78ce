# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""Frame-to-frame tracking of the H, and poses from a partly visible H in the final metres.

With the previous frame's pose as a prior, the H is not searched for again: its pose is
predicted for the new frame (constant velocity over the last two estimates), the 12 outline
sides are projected with it, and each side's edge is measured to sub-pixel precision on
intensity profiles across the predicted side (one image lookup for all profiles). The lines the
edges lie on are re-fitted and the pose re-estimated from their intersections. Lines are
identified by the prediction alone, never by their appearance, so the same step keeps working
when the H is larger than the frame or partly out of view: whatever lines of sets A and B are in
view (at least two of each, e.g. only the cross arm and the inner edges of both legs) give the
pose, reported as *partial* with the covariance of the evidence actually used.

A wrong association must not give a pose. Every predicted side in view must show its edge, with
the H's polarity on the predicted side (inside vs outside), on most of its profiles; the fitted
pose must reproject the measured grid points within the estimator's limit; and it must stay
within the capture range of the prediction. Anything else falls back to a search of a window
around the predicted H, then to the full-frame search. A full search also runs at least every
``reverify_interval_s`` of image time (a bounded interval) even while tracking succeeds: if it
finds the H, its answer replaces the track; if it finds nothing although the whole H should be
in view, the lock is dropped. (A full search cannot see an H larger than the frame; partial
poses rest on the per-frame checks above.)

One module per stage:

1. :mod:`.prediction`: the pose predicted for the frame (constant velocity), whether the H it
   places lies wholly in view, and whether a search found that H.
2. :mod:`.sides`: the edges measured across the 12 outline sides the prediction places.
3. :mod:`.frame`: the lines fitted to them and the pose refined from their intersections, with
   the checks that refuse a wrong association (:func:`track_frame`).
4. :mod:`.window`: the full search on a window around the predicted H, when that failed.

:mod:`.tracker` holds a stream's track and decides per frame which of them run (and when the
whole frame is searched); settings: :class:`TrackingConfig`.

Frames: poses are ``camera_R_marker`` / ``camera_t_marker`` as everywhere; pixels are raw
(distorted) image pixels unless named ideal (undistorted, through K alone).
"""

from .config import LINE_NAMES, TrackingConfig
from .frame import lines_from_prediction, track_frame, TrackedCandidate
from .prediction import predict_pose, TrackState
from .sides import measure_sides, SideEdges
from .tracker import Tracker, TrackOutcome
from .window import window_search


__all__ = ['LINE_NAMES', 'SideEdges', 'TrackedCandidate', 'Tracker', 'TrackingConfig',
           'TrackOutcome', 'TrackState', 'lines_from_prediction', 'measure_sides',
           'predict_pose', 'track_frame', 'window_search']
