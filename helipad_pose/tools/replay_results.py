# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""What a replay found, frame by frame, and its summary against the ground truth."""

from __future__ import annotations

from dataclasses import dataclass, field
import math
from pathlib import Path

import numpy as np

from ..core.evaluation import (orientation_error_deg, percentile, position_error,
                               relative_position_error)
from ..core.pad_twist import PadTwist
from ..core.pipeline import Result


@dataclass(frozen=True)
class Rejection:
    """Why a message gave no pose (or no ground truth): the stage and a one-line reason.

    Stages: ``message`` (its CDR data does not deserialise), ``image`` (does not decode, too
    large, truncated), ``calibration`` (no usable camera_info), ``detection`` (the pipeline's
    verdict), ``truth`` (a ground-truth pose that is not a pose), ``camera_info``.
    """

    stage: str
    reason: str

    def __str__(self) -> str:
        return f'{self.stage}: {self.reason}'


@dataclass(frozen=True)
class Estimate:
    """One frame's answer: the H in the camera optical frame and in the vehicle frame (FLU)."""

    camera_position: np.ndarray
    camera_rotation: np.ndarray
    vehicle_position: np.ndarray
    vehicle_rotation: np.ndarray
    vehicle_covariance: np.ndarray
    rms_px: float

    @classmethod
    def from_result(cls, result: Result) -> 'Estimate':
        d = result.detection
        return cls(d.position, d.rotation, result.vehicle_position, result.vehicle_rotation,
                   result.vehicle_covariance, float(d.reprojection_rms))


@dataclass(frozen=True)
class Truth:
    """The recorded true pose of the H (camera optical frame), stamped like its image."""

    position: np.ndarray
    rotation: np.ndarray


@dataclass
class FrameResult:
    """One image of the bag: an estimate or the rejection, and the ground truth if any."""

    stamp_ns: int
    elapsed_ms: float = 0.0
    estimate: Estimate | None = None
    rejection: Rejection | None = None
    truth: Truth | None = None
    truth_rejection: Rejection | None = None
    #: The node's twist from this frame's pose (and those before it), or None.
    twist: PadTwist | None = None
    #: The recorded true twist (camera optical frame: m/s, rad/s), where the bag has one.
    truth_twist: tuple[np.ndarray, np.ndarray] | None = None
    # The errors of (estimate, truth), computed once: the summary, the CSV and the plots all
    # read them (four times each), and a frame's truth is attached after its estimate.
    _errors: tuple = field(default=(None, None, ()), init=False, repr=False, compare=False)

    @property
    def detected(self) -> bool:
        return self.estimate is not None

    def _error(self) -> tuple[float, float, float]:
        """(position error m, relative position error, orientation error deg); NaN without both."""
        e, t, errors = self._errors
        if e is self.estimate and t is self.truth and errors:
            return errors
        if self.estimate is None or self.truth is None:
            errors = (math.nan, math.nan, math.nan)
        else:
            est, truth = self.estimate, self.truth
            errors = (position_error(est.camera_position, truth.position),
                      relative_position_error(est.camera_position, truth.position),
                      orientation_error_deg(est.camera_rotation, truth.rotation))
        self._errors = (self.estimate, self.truth, errors)
        return errors

    @property
    def position_error(self) -> float:
        """|estimate - truth|, metres (camera frame); NaN without both."""
        return self._error()[0]

    @property
    def relative_position_error(self) -> float:
        """|estimate - truth| / range; NaN without both."""
        return self._error()[1]

    @property
    def orientation_error_deg(self) -> float:
        """Angle between estimate and truth modulo the H's 180° symmetry, degrees."""
        return self._error()[2]


@dataclass
class ReplayResult:
    frames: list[FrameResult] = field(default_factory=list)
    image_topic: str = ''
    truth_topic: str | None = None
    out_dir: Path | None = None
    #: Messages that could not be used and belong to no frame (a damaged camera_info, a
    #: ground truth without a readable stamp).
    skipped: list[Rejection] = field(default_factory=list)

    def summary(self) -> dict:
        """Return counts and error statistics (errors where truth and estimate both exist)."""
        f = self.frames
        det = [r for r in f if r.detected]
        ms = [r.elapsed_ms for r in f] or [0.0]
        return {
            'frames': len(f), 'detections': len(det),
            'detection_ratio': len(det) / len(f) if f else 0.0,
            'position_error_pct_median': 100 * percentile(
                (r.relative_position_error for r in det), 50),
            'position_error_pct_p95': 100 * percentile(
                (r.relative_position_error for r in det), 95),
            'orientation_error_deg_median': percentile(
                (r.orientation_error_deg for r in det), 50),
            'orientation_error_deg_p95': percentile((r.orientation_error_deg for r in det), 95),
            'ms_per_frame_median': percentile(ms, 50), 'ms_per_frame_p95': percentile(ms, 95),
            'messages_skipped': len(self.skipped) + sum(r.truth_rejection is not None
                                                        for r in f),
        }
