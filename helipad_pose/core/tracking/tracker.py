# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""The tracker: per stream, which frames are tracked, searched or re-verified, and its state.

With several H in view, every full search (acquisition, recovery; a re-verification searches
the window around the track) keeps to the pad locked onto (:class:`~.lock.PadLock`); frames
tracked from the prediction follow that pad by construction.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from .config import TrackingConfig
from .frame import track_frame
from .lock import PadLock
from .prediction import fits_frame, predict_pose, same_pose, TrackState
from .window import window_detections, window_roi, window_search
from ..detection import StreamSearch
from ..estimator import Detection, Estimator


@dataclass(frozen=True)
class TrackOutcome:
    """What one frame of a track gave.

    Attributes:
        detection: the H, or None.
        rejection: why there is none ('' with a detection).
        mode: how the frame was processed: 'full search', 're-verification', 'tracked',
            'tracked (partial)' or 'window search'.
    """

    detection: Detection | None
    rejection: str
    mode: str


@dataclass
class Tracker:
    """Tracking state of one image stream (one camera), and the per-frame policy.

    Use :meth:`process` for every frame of the stream, in order; it falls back to the
    estimator's full search whenever there is nothing to track or tracking fails.
    """

    config: TrackingConfig = field(default_factory=TrackingConfig)
    #: Locks dropped by a re-verification that contradicted them (since construction).
    locks_dropped: int = 0
    _history: list[TrackState] = field(default_factory=list, init=False, repr=False)
    _verified_stamp: float = field(default=-np.inf, init=False, repr=False)
    _polarity: str = field(default='light', init=False, repr=False)
    #: The last detection's edge width and growth (see Detection), for the tracked frames.
    _look: tuple[float, tuple[float, float]] = field(default=(0.0, (0.0, 0.0)), init=False,
                                                     repr=False)
    #: The tone curve the last photometric fit told (``tone_curve`` auto): the camera's, for
    #: the fits of the frames a track follows (one curve, not both); a full search (an
    #: acquisition) fits both again.
    _tone: str | None = field(default=None, init=False, repr=False)
    #: The pad followed among several in view; it outlives the track (see :mod:`.lock`).
    lock: PadLock = field(init=False, repr=False)
    #: Image time of the last full search that ran the edge segments; it outlives the track.
    _edges_stamp: float = field(default=-np.inf, init=False, repr=False)

    def __post_init__(self) -> None:
        self.lock = PadLock(self.config.lock_timeout_s)

    def reset(self) -> None:
        """Forget the track (the next frame is searched in full); the pad lock stays."""
        self._history.clear()
        self._verified_stamp = -np.inf

    def predict(self, stamp: float) -> tuple[np.ndarray, np.ndarray] | None:
        """Predict the pose at image time ``stamp``, or None without a recent enough prior.

        Constant velocity over the last two estimates, or the last one alone
        (:func:`~.prediction.predict_pose`).
        """
        return predict_pose(self._history, stamp, self.config.max_prior_age_s)

    def start(self, rotation: np.ndarray, translation: np.ndarray, stamp: float,
              polarity: str = 'light') -> None:
        """Start a track from a known pose at image time ``stamp`` (e.g. from another sensor).

        The next frames are tracked from it, and the re-verification interval counts from
        ``stamp``: a wrong start is refused by the per-frame checks or dropped by the first
        full search.
        """
        self.reset()
        self._history = [TrackState(stamp, np.asarray(rotation, float),
                                    np.asarray(translation, float))]
        self._polarity = polarity
        self._verified_stamp = stamp

    def _accept(self, det: Detection, stamp: float, mode: str, verified: bool) -> TrackOutcome:
        self._history = (self._history + [TrackState(stamp, det.rotation, det.position)])[-2:]
        self._polarity = det.polarity
        self._look = (det.edge_width_px, det.growth_px)
        if det.photometric is not None:
            self._tone = det.photometric.tone_curve
        self.lock.seen(det, stamp)
        if verified:
            self._verified_stamp = stamp
        return TrackOutcome(det, '', mode)

    def _lost(self, rejection: str, mode: str) -> TrackOutcome:
        """Forget the track: nothing in this frame, and why."""
        self.reset()
        return TrackOutcome(None, rejection, mode)

    def process(self, estimator: Estimator, gray: np.ndarray, stamp: float,
                reference: np.ndarray | None = None) -> TrackOutcome:
        """Detect the H in one frame (``gray`` from :meth:`Estimator.prepare`).

        Args:
            estimator: the :class:`~helipad_pose.core.estimator.Estimator` of this camera.
            gray: the frame, float32 grey levels.
            stamp: its acquisition time, seconds (orders frames and ages the prior).
            reference: rotation that resolves the 180° symmetry of a full search.
        """
        cfg = self.config
        if self._history and stamp < self._history[-1].stamp:
            self.reset()            # time went backwards (a bag restarted): start afresh
        prediction = self.predict(stamp)
        if prediction is None:
            self.reset()
            return self._full_search(estimator, gray, stamp, reference, 'full search')
        R_p, t_p = prediction
        whole = fits_frame(estimator.camera, estimator.marker, R_p, t_p, gray.shape)
        searched = None
        if stamp - self._verified_stamp >= cfg.reverify_interval_s:
            searched = self._reverify(estimator, gray, stamp, R_p, t_p)
            if searched.detection is not None:
                if not same_pose(searched.detection, R_p, t_p, estimator.marker):
                    self.locks_dropped += 1
                return searched
            if whole:
                # The whole H should be in view and a full search does not see it: whatever
                # the track follows, it is not trusted any longer.
                self.locks_dropped += 1
                return self._lost('re-verification: no H where the track predicts one '
                                  f'({searched.rejection}); lock dropped', searched.mode)
            # The H is larger than the frame: the full search cannot confirm it. Try again
            # after another interval; until then the per-frame checks decide.
            self._verified_stamp = stamp
        elif self.lock.settling(stamp):
            # While the pad lock settles, each frame is also searched whole for a pad nearer
            # the vertical that the first search missed (see .lock); a miss changes nothing.
            nearer = self.lock.nearer_pad(estimator.search_gray(
                gray, R_p, exhaustive=False, stream=StreamSearch(tone_curve=self._tone)
            ).detections, stamp)
            if nearer is not None:
                return self._accept(nearer, stamp, 'full search (pad lock settling)', True)
        det = track_frame(estimator, gray, R_p, t_p, self._polarity, cfg, *self._look,
                          self._tone)
        if isinstance(det, str) and not whole:
            # Part of the H: no full search can take over, so look once more with twice the
            # capture range (a jolt between frames), the same checks.
            det = track_frame(estimator, gray, R_p, t_p, self._polarity,
                              replace(cfg, capture_px=2 * cfg.capture_px), *self._look,
                              self._tone)
        if not isinstance(det, str):
            return self._accept(det, stamp, 'tracked (partial)' if det.partial else 'tracked',
                                verified=False)
        reason = det
        if whole:
            found = window_search(estimator, gray, R_p, t_p, cfg, self._tone)
            if found is not None:
                return self._accept(found, stamp, 'window search', verified=False)
        if searched is None:
            searched = self._full_search(estimator, gray, stamp, R_p, 'full search')
            if searched.detection is not None:
                return searched
        # (A frame re-verified above is not searched twice: that search found nothing.)
        return self._lost(f'{reason}; full search: {searched.rejection}', searched.mode)

    def _reverify(self, estimator: Estimator, gray: np.ndarray, stamp: float,
                  R_p: np.ndarray, t_p: np.ndarray) -> TrackOutcome:
        # The full search, independent of the track, on the window around the predicted H
        # (the whole frame where that is most of it): the pad locked onto is all it may
        # confirm, and the whole frame's search cost the soak's re-verified frames 2.6x a
        # tracked one's, its latency p99 2.4x the median.
        roi = window_roi(estimator, gray.shape, R_p, t_p, self.config)
        if roi is None:
            return self._full_search(estimator, gray, stamp, R_p, 're-verification')
        found = window_detections(estimator, gray, roi, R_p, self._tone)
        return self._chosen(found, 'no H in the window around the track', stamp,
                            're-verification')

    def _full_search(self, estimator: Estimator, gray: np.ndarray, stamp: float,
                     reference: np.ndarray | None, mode: str) -> TrackOutcome:
        # The search of a single frame (Estimator.process): the fine pass (retraces, the
        # narrow-window regions) only when the coarse pass found no H. Searching every
        # retrace of every region as well cost the re-verified frames of a replay 3-5x more.
        # Acquisition takes the H nearest the vertical, so its search has the fine pass too:
        # a coarse pass found only the farther of two pads in 8 of 40 frames of a hover
        # between them (with the fine pass 40 of 40 both), and the lock took that one and
        # steered to it before it settled on the other. (The edge segments as well would
        # cost 15-30x a coarse pass, 200 ms, for nothing more there.) The edge segments run at
        # most every edge_interval_s: on every frame without an H (the pad out of view as the
        # vehicle pitched to chase it) they took a loaded node to 3-4 frames a second, and it
        # lost the pad for good when it came back into view.
        edges = not 0.0 <= stamp - self._edges_stamp < self.config.edge_interval_s
        found = estimator.search_gray(gray, reference, exhaustive=False, stream=StreamSearch(
            fine_pass=not self.lock.held(stamp), edge_segments=edges))
        if found.times.ms['hypotheses'] > 0:
            self._edges_stamp = stamp
        return self._chosen(found.detections, found.rejection, stamp, mode)

    def _chosen(self, detections: list[Detection], rejection: str, stamp: float,
                mode: str) -> TrackOutcome:
        """Accept the locked pad's detection among ``detections``, or say why there is none."""
        det = self.lock.choose(detections, stamp)
        if det is None:
            if detections:
                return TrackOutcome(None, f'{len(detections)} H in view, none of them '
                                    'the pad locked onto: ignored', mode)
            return TrackOutcome(None, rejection, mode)
        return self._accept(det, stamp, mode, verified=True)
