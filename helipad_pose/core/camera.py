"""Pinhole camera with lens distortion, built from a ROS CameraInfo or a camera_info YAML file.

Frames and units: the camera optical frame (REP 103: x right, y down, z forward), metres; pixel
coordinates (u, v) with the origin at the centre of the top-left pixel, as in ROS and OpenCV.
"Normalized" coordinates are the undistorted ray (x/z, y/z); "ideal pixels" are normalized
coordinates mapped through K alone (what an undistorted image of the same camera would show).

No ROS import: :meth:`Camera.from_camera_info` duck-types any object with the CameraInfo fields
(rclpy messages and rosbags dataclasses alike).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from .errors import CalibrationError, DegenerateGeometryError
from .yamlfile import YamlFileError, load_yaml_file

#: Distortion models and the coefficient counts each accepts (an empty list means no distortion).
DISTORTION_MODELS: dict[str, tuple[int, ...]] = {
    'plumb_bob': (0, 5),
    'rational_polynomial': (0, 8),
    'equidistant': (0, 4),
}

_UNDISTORT_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-12)


def _as_matrix(values: Any, shape: tuple[int, int], name: str) -> np.ndarray:
    try:
        arr = np.asarray(values, dtype=float)
    except (TypeError, ValueError) as err:
        raise CalibrationError(f'{name} is not numeric') from err
    if arr.size != shape[0] * shape[1]:
        raise CalibrationError(f'{name} must have {shape[0] * shape[1]} entries, got {arr.size}')
    arr = arr.reshape(shape)
    if not np.all(np.isfinite(arr)):
        raise CalibrationError(f'{name} contains NaN or inf')
    return arr


@dataclass(frozen=True)
class Camera:
    """A calibrated monocular camera.

    Attributes:
        K: (3, 3) intrinsic matrix, pixels.
        D: distortion coefficients in the ROS order of ``distortion_model``.
        distortion_model: ``plumb_bob``, ``rational_polynomial`` or ``equidistant``.
        width, height: image size the calibration belongs to, pixels.
    """

    K: np.ndarray
    D: np.ndarray = field(default_factory=lambda: np.zeros(0))
    distortion_model: str = 'plumb_bob'
    width: int = 0
    height: int = 0

    def __post_init__(self) -> None:
        K = _as_matrix(self.K, (3, 3), 'camera matrix K')
        fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
        if not (fx > 0 and fy > 0):
            raise CalibrationError(f'focal lengths must be > 0, got fx={fx}, fy={fy}')
        if K[1, 0] != 0 or K[2, 0] != 0 or K[2, 1] != 0 or K[2, 2] != 1:
            raise CalibrationError(f'K must be upper triangular with K[2,2] = 1, got {K.tolist()}')
        if self.distortion_model not in DISTORTION_MODELS:
            raise CalibrationError(
                f'unknown distortion model {self.distortion_model!r}; supported: '
                f'{", ".join(DISTORTION_MODELS)}')
        try:
            D = np.asarray(self.D, dtype=float).ravel()
        except (TypeError, ValueError) as err:
            raise CalibrationError('distortion coefficients are not numeric') from err
        if D.size not in DISTORTION_MODELS[self.distortion_model]:
            raise CalibrationError(
                f'{self.distortion_model} takes '
                f'{" or ".join(map(str, DISTORTION_MODELS[self.distortion_model]))} distortion '
                f'coefficients, got {D.size}')
        if not np.all(np.isfinite(D)):
            raise CalibrationError('distortion coefficients contain NaN or inf')
        width, height = int(self.width), int(self.height)
        if width < 0 or height < 0:
            raise CalibrationError(f'image size must be >= 0, got {width}x{height}')
        if width and height and not (0 <= cx <= width and 0 <= cy <= height):
            raise CalibrationError(
                f'principal point ({cx:.1f}, {cy:.1f}) outside the {width}x{height} image')
        K.setflags(write=False)
        D.setflags(write=False)
        object.__setattr__(self, 'K', K)
        object.__setattr__(self, 'D', D)
        object.__setattr__(self, 'width', width)
        object.__setattr__(self, 'height', height)

    # Construction ---------------------------------------------------------------------------

    @classmethod
    def from_intrinsics(cls, fx: float, fy: float, cx: float, cy: float, width: int = 0,
                        height: int = 0, D: Any = (), distortion_model: str = 'plumb_bob',
                        ) -> 'Camera':
        """Camera from focal lengths and principal point (pixels)."""
        K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
        return cls(K=K, D=np.asarray(D, dtype=float), distortion_model=distortion_model,
                   width=width, height=height)

    @classmethod
    def from_fov(cls, width: int, height: int, hfov_deg: float, **kwargs: Any) -> 'Camera':
        """Camera with square pixels, the principal point at the centre and a horizontal FOV."""
        f = (width / 2) / np.tan(np.radians(hfov_deg) / 2)
        return cls.from_intrinsics(f, f, (width - 1) / 2, (height - 1) / 2, width, height,
                                   **kwargs)

    @classmethod
    def from_camera_info(cls, msg: Any) -> 'Camera':
        """Camera from a ``sensor_msgs/CameraInfo`` (rclpy message or rosbags dataclass).

        Raises:
            CalibrationError: on a zero/NaN K, wrong array sizes or an unknown model.
        """
        try:
            k, d, model = msg.k, msg.d, msg.distortion_model
            width, height = msg.width, msg.height
        except AttributeError as err:
            raise CalibrationError(f'not a CameraInfo: {err}') from err
        return cls(K=np.asarray(k, dtype=float), D=np.asarray(d, dtype=float),
                   distortion_model=str(model) or 'plumb_bob', width=int(width),
                   height=int(height))

    @classmethod
    def from_dict(cls, data: dict) -> 'Camera':
        """Camera from the camera_calibration YAML layout (already parsed)."""
        try:
            km = data['camera_matrix']
            K = _as_matrix(km['data'], (int(km['rows']), int(km['cols'])), 'camera_matrix')
            dm = data.get('distortion_coefficients') or {'data': []}
            D = np.asarray(dm.get('data') or [], dtype=float)
            model = data.get('distortion_model', 'plumb_bob')
            width, height = int(data['image_width']), int(data['image_height'])
            for key, shape in (('rectification_matrix', (3, 3)), ('projection_matrix', (3, 4))):
                if key in data and data[key] is not None:
                    _as_matrix(data[key]['data'], shape, key)
        except (KeyError, TypeError) as err:
            raise CalibrationError(f'camera_info is missing or malformed field: {err}') from err
        except ValueError as err:
            if isinstance(err, CalibrationError):
                raise
            raise CalibrationError(f'camera_info has a malformed value: {err}') from err
        return cls(K=K, D=D, distortion_model=model, width=width, height=height)

    @classmethod
    def from_yaml(cls, path: str | Path) -> 'Camera':
        """Camera from a camera_info YAML file as written by camera_calibration."""
        try:
            data = load_yaml_file(path)
        except YamlFileError as err:
            raise CalibrationError(f'camera file: {err}') from None
        if not isinstance(data, dict):
            raise CalibrationError(f'{path} does not hold a camera_info mapping')
        try:
            return cls.from_dict(data)
        except CalibrationError as err:
            raise CalibrationError(f'{path}: {err}') from err

    def to_dict(self, name: str = 'camera') -> dict:
        """The camera_calibration YAML layout of this camera (monocular: R = I, P = [K | 0])."""
        P = np.hstack([self.K, np.zeros((3, 1))])
        return {
            'image_width': self.width, 'image_height': self.height, 'camera_name': name,
            'camera_matrix': {'rows': 3, 'cols': 3, 'data': self.K.ravel().tolist()},
            'distortion_model': self.distortion_model,
            'distortion_coefficients': {'rows': 1, 'cols': int(self.D.size),
                                        'data': self.D.tolist()},
            'rectification_matrix': {'rows': 3, 'cols': 3, 'data': np.eye(3).ravel().tolist()},
            'projection_matrix': {'rows': 3, 'cols': 4, 'data': P.ravel().tolist()},
        }

    # Properties -----------------------------------------------------------------------------

    @property
    def fx(self) -> float:
        """Horizontal focal length, pixels."""
        return float(self.K[0, 0])

    @property
    def fy(self) -> float:
        """Vertical focal length, pixels."""
        return float(self.K[1, 1])

    @property
    def has_distortion(self) -> bool:
        """True when any distortion coefficient is non-zero."""
        return bool(np.any(self.D != 0))

    def without_distortion(self) -> 'Camera':
        """The same intrinsics with zero distortion (the camera of an undistorted image)."""
        return Camera(K=self.K, D=np.zeros(0), distortion_model='plumb_bob', width=self.width,
                      height=self.height)

    def with_size(self, width: int, height: int) -> 'Camera':
        """This calibration rescaled to another image size (binning, decimation)."""
        if width <= 0 or height <= 0 or not self.width or not self.height:
            raise CalibrationError('cannot rescale a camera without a known size')
        sx, sy = width / self.width, height / self.height
        K = self.K.copy()
        K[0, :] *= sx
        K[1, :] *= sy
        # Pixel centres: (u + 0.5) scales, so correct the principal point for the half-pixel.
        K[0, 2] += 0.5 * sx - 0.5
        K[1, 2] += 0.5 * sy - 0.5
        return Camera(K=K, D=self.D, distortion_model=self.distortion_model, width=width,
                      height=height)

    # Point mappings -------------------------------------------------------------------------

    def normalized_to_ideal(self, xy: np.ndarray) -> np.ndarray:
        """(N, 2) normalized coordinates -> (N, 2) ideal (undistorted) pixels."""
        xy = np.asarray(xy, dtype=float)
        K = self.K
        return np.stack([K[0, 0] * xy[:, 0] + K[0, 1] * xy[:, 1] + K[0, 2],
                         K[1, 1] * xy[:, 1] + K[1, 2]], axis=1)

    def ideal_to_normalized(self, uv: np.ndarray) -> np.ndarray:
        """(N, 2) ideal (undistorted) pixels -> (N, 2) normalized coordinates."""
        uv = np.asarray(uv, dtype=float)
        K = self.K
        y = (uv[:, 1] - K[1, 2]) / K[1, 1]
        x = (uv[:, 0] - K[0, 2] - K[0, 1] * y) / K[0, 0]
        return np.stack([x, y], axis=1)

    def distort(self, xy: np.ndarray) -> np.ndarray:
        """(N, 2) normalized coordinates -> (N, 2) distorted normalized coordinates."""
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        if not self.has_distortion:
            return xy.copy()
        x, y = xy[:, 0], xy[:, 1]
        r2 = x * x + y * y
        d = self.D
        if self.distortion_model == 'equidistant':
            r = np.sqrt(r2)
            theta = np.arctan(r)
            t2 = theta * theta
            theta_d = theta * (1 + t2 * (d[0] + t2 * (d[1] + t2 * (d[2] + t2 * d[3]))))
            scale = np.where(r > 1e-12, theta_d / np.maximum(r, 1e-300), 1.0)
            return xy * scale[:, None]
        k1, k2, p1, p2, k3 = d[:5]
        radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
        if self.distortion_model == 'rational_polynomial':
            k4, k5, k6 = d[5:8]
            radial = radial / (1 + r2 * (k4 + r2 * (k5 + r2 * k6)))
        xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
        yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
        return np.stack([xd, yd], axis=1)

    def normalized_to_pixels(self, xy: np.ndarray) -> np.ndarray:
        """(N, 2) normalized coordinates -> (N, 2) pixels of the raw (distorted) image."""
        return self.normalized_to_ideal(self.distort(xy))

    def pixels_to_normalized(self, uv: np.ndarray) -> np.ndarray:
        """(N, 2) raw-image pixels -> (N, 2) undistorted normalized coordinates."""
        uv = np.asarray(uv, dtype=float).reshape(-1, 2)
        if not self.has_distortion:
            return self.ideal_to_normalized(uv)
        src = uv.reshape(-1, 1, 2)
        if self.distortion_model == 'equidistant':
            out = cv2.fisheye.undistortPoints(src, self.K, self.D, criteria=_UNDISTORT_CRITERIA)
        else:
            out = cv2.undistortPoints(src, self.K, self.D, criteria=_UNDISTORT_CRITERIA)
        return out.reshape(-1, 2)

    def pixels_to_ideal(self, uv: np.ndarray) -> np.ndarray:
        """(N, 2) raw-image pixels -> (N, 2) ideal (undistorted) pixels."""
        return self.normalized_to_ideal(self.pixels_to_normalized(uv))

    def ideal_to_pixels(self, uv: np.ndarray) -> np.ndarray:
        """(N, 2) ideal (undistorted) pixels -> (N, 2) raw-image pixels."""
        return self.normalized_to_pixels(self.ideal_to_normalized(uv))

    def project(self, points: np.ndarray) -> np.ndarray:
        """(N, 3) points in the camera optical frame (metres) -> (N, 2) raw-image pixels.

        Raises:
            DegenerateGeometryError: if a point is not in front of the camera (z <= 0).
        """
        p = np.asarray(points, dtype=float).reshape(-1, 3)
        if np.any(p[:, 2] <= 0):
            raise DegenerateGeometryError('cannot project points at or behind the camera (z <= 0)')
        return self.normalized_to_pixels(p[:, :2] / p[:, 2:3])
