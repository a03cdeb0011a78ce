# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""The per-frame pipeline shared by the node and bag replay, and its validated settings.

Image + calibration in, the landing site in the vehicle frame out. No ROS import: the node
(:mod:`helipad_pose.ros.node`) and replay adapt messages to these calls.

Its settings are :data:`helipad_pose.core.params.NODE_PARAMS` (the node declares its ROS
parameters from that table; ``config/helipad_pose.yaml`` repeats it for ``--params-file`` and a
test checks the two agree).
"""

from __future__ import annotations

from dataclasses import dataclass
import math
import time
from typing import Any, Mapping

import numpy as np

from .camera import Camera
from .detection import DetectorConfig
from .errors import HelipadError
from .estimator import Detection, Estimator
from .frames import Extrinsics
from .marker import HMarker
from .params import checked_values, marker_from_values, NODE_PARAMS
from .pose.uncertainty import PoseGate
from .tracking import Tracker, TrackingConfig


@dataclass(frozen=True)
class PipelineConfig:
    """Validated, immutable settings of the pipeline (swap the whole object to change them)."""

    marker: HMarker
    method: str
    polarity: str
    vehicle_frame: str
    extrinsics: Extrinsics
    min_marker_px: float
    max_reprojection_px: float
    photometric: str
    photometric_below_px: float
    tone_curve: str
    gate: PoseGate
    heading_hint: tuple[float, float, float]
    reference_timeout_s: float
    no_detection_warn_s: float
    rectified: bool
    tracking: bool
    reverify_interval_s: float
    pad_lock_timeout_s: float

    @classmethod
    def default(cls) -> 'PipelineConfig':
        """Return the settings with every default of the table."""
        return cls.from_values({})

    @classmethod
    def from_values(cls, values: Mapping[str, Any]) -> 'PipelineConfig':
        """Build the settings from parameter values (``NODE_PARAMS`` names; others default).

        Raises:
            ValueError: with the reason, for a value of the wrong type, out of range, or
                inconsistent with the others (e.g. strokes wider than the H).
        """
        v = checked_values(NODE_PARAMS, values)
        marker = marker_from_values(v)
        fmt = v['camera.rotation_format']
        try:
            if fmt == 'rpy':
                ext = Extrinsics.from_rpy(v['camera.translation'], *v['camera.rpy'])
            elif fmt == 'quaternion':
                ext = Extrinsics.from_quaternion(v['camera.translation'], v['camera.quaternion'])
            else:
                ext = Extrinsics.from_pan_tilt_swing(v['camera.translation'],
                                                     *v['camera.pan_tilt_swing'])
        except HelipadError as err:
            raise ValueError(f'camera extrinsics: {err}') from err
        hint = tuple(float(x) for x in v['heading_hint'])
        if math.hypot(*hint) < 1e-9:
            raise ValueError('heading_hint must not be the zero vector')
        if not str(v['vehicle_frame']).strip():
            raise ValueError('vehicle_frame must not be empty')
        return cls(marker=marker, method=v['method'], polarity=v['polarity'],
                   vehicle_frame=str(v['vehicle_frame']), extrinsics=ext,
                   min_marker_px=float(v['min_marker_px']),
                   max_reprojection_px=float(v['max_reprojection_px']),
                   photometric=v['photometric'],
                   photometric_below_px=float(v['photometric_below_px']),
                   tone_curve=v['tone_curve'],
                   gate=PoseGate(max_orientation_sigma_deg=float(v['max_orientation_sigma_deg']),
                                 max_position_sigma=float(v['max_position_sigma_pct']) / 100.0),
                   heading_hint=hint,
                   reference_timeout_s=float(v['reference_timeout_s']),
                   no_detection_warn_s=float(v['no_detection_warn_s']),
                   rectified=bool(v['rectified']),
                   tracking=bool(v['tracking']),
                   reverify_interval_s=float(v['reverify_interval_s']),
                   pad_lock_timeout_s=float(v['pad_lock_timeout_s']))


@dataclass
class Result:
    """One frame's answer.

    The detection (camera frame) and the landing site in the vehicle frame, with its
    covariance carried through the extrinsics.
    """

    detection: Detection
    vehicle_rotation: np.ndarray      # vehicle_R_marker
    vehicle_position: np.ndarray      # H centre in the vehicle frame, metres
    vehicle_covariance: np.ndarray    # (6, 6) [x y z rx ry rz], vehicle frame


@dataclass(frozen=True)
class FrameOutcome:
    """What one frame gave: the landing site, or why there is none, and how it was processed.

    Attributes:
        result: the detection and the landing site in the vehicle frame; None when nothing
            was accepted.
        rejection: why nothing was accepted ('' when ``result`` is set).
        mode: how the frame was processed: 'full search', 'tracked', 'tracked (partial)',
            'window search', ...
        elapsed_ms: processing time of the frame, milliseconds.
        locks_dropped: tracks dropped by re-verification so far (a running count).
        pads_ignored: detections of other pads than the one locked onto, so far (a running
            count; two H in view, see :mod:`helipad_pose.core.tracking.lock`).
    """

    result: Result | None
    rejection: str
    mode: str
    elapsed_ms: float
    locks_dropped: int = 0
    pads_ignored: int = 0

    @property
    def partial(self) -> bool:
        """Tell whether the pose rests on a partly visible H."""
        return self.result is not None and self.result.detection.partial

    def status(self) -> dict[str, str]:
        """Return how the frame was processed, for diagnostics (name -> value)."""
        det = self.result.detection if self.result is not None else None
        return {'tracking': self.mode or 'idle',
                'partial view': ('yes' if det.partial else 'no') if det is not None else '',
                'lines in view': ' '.join(det.visible_lines) if det is not None else '',
                'locks dropped': str(self.locks_dropped),
                'other pads ignored': str(self.pads_ignored)}


class Pipeline:
    """Detection and pose for a stream of frames with one configuration.

    Keeps the last estimate to resolve the H's 180° symmetry consistently from frame to frame
    (for ``reference_timeout_s`` of image time), and one estimator per calibration. With
    ``tracking`` (the default) frames are tracked (:class:`~helipad_pose.core.tracking.Tracker`):
    each is refined from the lines the previous pose predicts, with a full search when that
    fails and at least every ``reverify_interval_s``; frames must then come in time order.
    """

    def __init__(self, config: PipelineConfig) -> None:
        self.config = config
        self._estimators: dict[tuple, Estimator] = {}
        self._last_rotation: np.ndarray | None = None
        self._last_stamp: float | None = None
        self._tracker = Tracker(TrackingConfig(reverify_interval_s=config.reverify_interval_s,
                                               lock_timeout_s=config.pad_lock_timeout_s))
        self._tracked_estimator: Estimator | None = None

    def _estimator(self, camera: Camera) -> Estimator:
        key = (camera.K.tobytes(), camera.D.tobytes(), camera.distortion_model, camera.width,
               camera.height)
        est = self._estimators.get(key)
        if est is None:
            cfg = self.config
            if len(self._estimators) > 8:
                self._estimators.clear()
            est = Estimator(camera, cfg.marker, method=cfg.method,
                            config=DetectorConfig(polarity=cfg.polarity,
                                                  min_size_px=cfg.min_marker_px),
                            max_reprojection_px=cfg.max_reprojection_px,
                            heading_hint=cfg.heading_hint, gate=cfg.gate,
                            photometric=cfg.photometric,
                            photometric_below_px=cfg.photometric_below_px,
                            tone_curve=cfg.tone_curve)
            self._estimators[key] = est
        return est

    def process(self, image: np.ndarray, camera: Camera, stamp: float,
                encoding: str | None = None,
                extrinsics: Extrinsics | None = None) -> FrameOutcome:
        """Process one frame.

        Args:
            image: the image array (see :func:`helipad_pose.image.to_gray` for encodings).
            camera: its calibration.
            stamp: its acquisition time, seconds (orders the frames of a track and ages the
                previous estimate).
            encoding: the ROS encoding, if not inferable from the array.
            extrinsics: this frame's camera mounting (a gimbal's attitude at its stamp);
                the configured one when None.

        Returns:
            The landing site or why there is none, and how the frame was processed.

        Raises:
            ImageFormatError: for an image that cannot be interpreted or does not match the
                calibration's size.
        """
        est = self._estimator(camera)
        ref = None
        if (self._last_rotation is not None and self._last_stamp is not None
                and 0.0 <= stamp - self._last_stamp <= self.config.reference_timeout_s):
            ref = self._last_rotation
        t0 = time.perf_counter()
        if self.config.tracking:
            if est is not self._tracked_estimator:     # a new calibration: a new track
                self._tracker.reset()
                self._tracked_estimator = est
            tracked = self._tracker.process(est, est.prepare(image, encoding), stamp, ref)
            det, rejection, mode = tracked.detection, tracked.rejection, tracked.mode
        else:
            found = est.search(image, encoding, ref, exhaustive=False)
            lock = self._tracker.lock      # several H in view: the same pad as with tracking
            det = lock.choose(found.detections, stamp)
            if det is not None:
                lock.seen(det, stamp)
            rejection, mode = found.rejection, 'full search'
            if det is None and found.detections:
                rejection = 'no H in view is the pad locked onto: ignored'
        elapsed_ms = (time.perf_counter() - t0) * 1e3
        result = None
        if det is not None:
            rejection = ''
            self._last_rotation, self._last_stamp = det.rotation, stamp
            ext = extrinsics if extrinsics is not None else self.config.extrinsics
            R_v, t_v = ext.pose_to_vehicle(det.rotation, det.position)
            result = Result(det, R_v, t_v, ext.covariance_to_vehicle(det.covariance))
        return FrameOutcome(result, rejection, mode, elapsed_ms, self._tracker.locks_dropped,
                            self._tracker.lock.ignored)
