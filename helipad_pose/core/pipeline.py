"""The per-frame pipeline shared by the node and bag replay, and its validated settings.

Image + calibration in, the landing site in the vehicle frame out. No ROS import: the node
(:mod:`helipad_pose.node`) and replay adapt messages to these calls.

Every setting and its default is stated once, in :data:`DEFAULTS` (the node declares its ROS
parameters from it; ``config/helipad_pose.yaml`` repeats it for ``--params-file`` and a test
checks the two agree).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Mapping

import numpy as np

from .camera import Camera
from .detect import POLARITIES, DetectorConfig
from .errors import HelipadError, MarkerError
from .estimator import Detection, Estimator
from .frames import Extrinsics
from .marker import HMarker
from .pose import METHODS

ROTATION_FORMATS = ('rpy', 'quaternion', 'pan_tilt_swing')

#: name -> (default, description with units). Numbers are float unless the default is int.
DEFAULTS: dict[str, tuple[Any, str]] = {
    'marker.height': (3.0, 'H height (leg length), metres'),
    'marker.width': (1.8, 'H width, metres'),
    'marker.stroke': (0.4, 'leg stroke width, metres'),
    'marker.crossbar': (0.4, 'cross-arm thickness, metres'),
    'method': ('robust', 'pose method: robust (default) or paper (Yang & Tsai 1998)'),
    'polarity': ('auto', 'auto, light (bright H, ICAO) or dark (dark H on a light pad)'),
    'vehicle_frame': ('base_link', 'frame_id of the vehicle-frame outputs (REP 103 FLU body)'),
    'camera.translation': ([0.0, 0.0, 0.0],
                           'camera optical centre in the vehicle frame [x, y, z], metres'),
    'camera.rotation_format': ('rpy', 'which of camera.rpy / camera.quaternion / '
                                      'camera.pan_tilt_swing gives the camera orientation'),
    'camera.rpy': ([0.0, math.pi / 2, 0.0],
                   'camera link roll, pitch, yaw in the vehicle frame, radians '
                   '(pitch +pi/2 = looking straight down, image top toward the nose)'),
    'camera.quaternion': ([0.0, 0.0, 0.0, 1.0],
                          'camera optical frame orientation in the vehicle frame [x, y, z, w]'),
    'camera.pan_tilt_swing': ([0.0, math.pi / 2, 0.0],
                              'paper form: pan (right +), tilt (down +), swing about the optical '
                              'axis, radians'),
    'min_marker_px': (16.0, 'smallest H outline extent considered, pixels'),
    'max_reprojection_px': (1.5, 'largest RMS reprojection error of an accepted H, pixels'),
    'heading_hint': ([0.0, -1.0, 0.0], 'camera-frame direction the marker +y axis should take '
                                       '(resolves the H 180 degree symmetry when there is no '
                                       'recent estimate)'),
    'reference_timeout_s': (1.0, 'a previous estimate younger than this (image time) resolves '
                                 'the 180 degree symmetry, seconds'),
    'no_detection_warn_s': (2.0, 'diagnostics warn after this long without a detection, '
                                 'seconds'),
    'qos_depth': (1, 'image and camera_info subscription depth (sensor-data QoS)'),
    'subscribe_compressed': (False, 'also subscribe image/compressed'),
}

#: Numeric ranges (inclusive) checked on every update.
RANGES: dict[str, tuple[float, float]] = {
    'marker.height': (0.05, 100.0), 'marker.width': (0.05, 100.0),
    'marker.stroke': (0.005, 50.0), 'marker.crossbar': (0.005, 50.0),
    'min_marker_px': (8.0, 10000.0), 'max_reprojection_px': (0.05, 50.0),
    'reference_timeout_s': (0.0, 60.0), 'no_detection_warn_s': (0.1, 3600.0),
    'qos_depth': (1, 100),
}

#: Enumerated values.
CHOICES: dict[str, tuple[str, ...]] = {
    'method': METHODS, 'polarity': POLARITIES, 'camera.rotation_format': ROTATION_FORMATS,
}

#: Array lengths.
LENGTHS = {'camera.translation': 3, 'camera.rpy': 3, 'camera.quaternion': 4,
           'camera.pan_tilt_swing': 3, 'heading_hint': 3}


def default_values() -> dict[str, Any]:
    """name -> default value."""
    return {k: (list(v) if isinstance(v, list) else v) for k, (v, _) in DEFAULTS.items()}


@dataclass(frozen=True)
class PipelineConfig:
    """Validated, immutable settings of the pipeline (swap the whole object to change them)."""

    marker: HMarker = field(default_factory=HMarker)
    method: str = 'robust'
    polarity: str = 'auto'
    vehicle_frame: str = 'base_link'
    extrinsics: Extrinsics = field(
        default_factory=lambda: Extrinsics.from_rpy([0, 0, 0], 0.0, math.pi / 2, 0.0))
    min_marker_px: float = 16.0
    max_reprojection_px: float = 1.5
    heading_hint: tuple[float, float, float] = (0.0, -1.0, 0.0)
    reference_timeout_s: float = 1.0
    no_detection_warn_s: float = 2.0

    @classmethod
    def from_values(cls, values: Mapping[str, Any]) -> 'PipelineConfig':
        """Settings from parameter values (names of :data:`DEFAULTS`; missing ones default).

        Raises:
            ValueError: with the reason, for a value of the wrong type, out of range, or
                inconsistent with the others (e.g. strokes wider than the H).
        """
        v = default_values()
        v.update(values)
        for name, value in v.items():
            _check_value(name, value)
        try:
            marker = HMarker(height=v['marker.height'], width=v['marker.width'],
                             stroke=v['marker.stroke'], crossbar=v['marker.crossbar'])
        except MarkerError as err:
            raise ValueError(str(err)) from err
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
                   max_reprojection_px=float(v['max_reprojection_px']), heading_hint=hint,
                   reference_timeout_s=float(v['reference_timeout_s']),
                   no_detection_warn_s=float(v['no_detection_warn_s']))


def _check_value(name: str, value: Any) -> None:
    if name not in DEFAULTS:
        return
    default = DEFAULTS[name][0]
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise ValueError(f'{name} must be a bool, got {value!r}')
        return
    if isinstance(default, str):
        if not isinstance(value, str):
            raise ValueError(f'{name} must be a string, got {value!r}')
        if name in CHOICES and value not in CHOICES[name]:
            raise ValueError(f'{name} must be one of {", ".join(CHOICES[name])}, got {value!r}')
        return
    if isinstance(default, list):
        try:
            arr = [float(x) for x in value]
        except (TypeError, ValueError) as err:
            raise ValueError(f'{name} must be a list of numbers, got {value!r}') from err
        if len(arr) != LENGTHS[name] or not all(math.isfinite(x) for x in arr):
            raise ValueError(f'{name} must be {LENGTHS[name]} finite numbers, got {value!r}')
        return
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f'{name} must be a number, got {value!r}')
    if isinstance(default, int) and not isinstance(value, int):
        raise ValueError(f'{name} must be an integer, got {value!r}')
    lo, hi = RANGES.get(name, (-math.inf, math.inf))
    if not (math.isfinite(value) and lo <= value <= hi):
        raise ValueError(f'{name} must be in [{lo}, {hi}], got {value!r}')


@dataclass
class Result:
    """One frame's answer: the detection (camera frame) and the landing site in the vehicle
    frame, with its covariance carried through the extrinsics."""

    detection: Detection
    vehicle_rotation: np.ndarray      # vehicle_R_marker
    vehicle_position: np.ndarray      # H centre in the vehicle frame, metres
    vehicle_covariance: np.ndarray    # (6, 6) [x y z rx ry rz], vehicle frame


class Pipeline:
    """Detection and pose for a stream of frames with one configuration.

    Keeps the last estimate to resolve the H's 180° symmetry consistently from frame to frame
    (for ``reference_timeout_s`` of image time), and one estimator per calibration.
    """

    def __init__(self, config: PipelineConfig) -> None:
        self.config = config
        self._estimators: dict[tuple, Estimator] = {}
        self._last_rotation: np.ndarray | None = None
        self._last_stamp: float | None = None
        #: Why the last frame gave nothing, or '' after a detection.
        self.last_rejection = ''
        self.last_elapsed_ms = 0.0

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
                            heading_hint=cfg.heading_hint)
            self._estimators[key] = est
        return est

    def process(self, image: np.ndarray, camera: Camera, stamp: float,
                encoding: str | None = None) -> Result | None:
        """Process one frame.

        Args:
            image: the image array (see :func:`helipad_pose.image.to_gray` for encodings).
            camera: its calibration.
            stamp: its acquisition time, seconds (used only to age the previous estimate).
            encoding: the ROS encoding, if not inferable from the array.

        Raises:
            ImageFormatError: for an image that cannot be interpreted or does not match the
                calibration's size.
        """
        est = self._estimator(camera)
        ref = None
        if (self._last_rotation is not None and self._last_stamp is not None
                and 0.0 <= stamp - self._last_stamp <= self.config.reference_timeout_s):
            ref = self._last_rotation
        try:
            det = est.process(image, encoding=encoding, reference_rotation=ref)
        finally:
            self.last_elapsed_ms = est.last_elapsed_ms
        if det is None:
            self.last_rejection = est.last_rejection
            return None
        self.last_rejection = ''
        self._last_rotation, self._last_stamp = det.rotation, stamp
        ext = self.config.extrinsics
        R_v, t_v = ext.pose_to_vehicle(det.rotation, det.position)
        return Result(det, R_v, t_v, ext.covariance_to_vehicle(det.covariance))
