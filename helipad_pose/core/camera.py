# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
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
from .yamlfile import load_yaml_file, YamlFileError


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
        fx, fy = K[0, 0], K[1, 1]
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
        K.setflags(write=False)
        D.setflags(write=False)
        object.__setattr__(self, 'K', K)
        object.__setattr__(self, 'D', D)
        object.__setattr__(self, 'width', width)
        object.__setattr__(self, 'height', height)
        # Asked on every point mapping (several times a tracked frame): decided once.
        object.__setattr__(self, '_distorted', bool(np.any(D != 0)))

    def _check_principal_point(self) -> 'Camera':
        # A full-sensor calibration has its principal point on the sensor; a region of it (an
        # ROI crop) need not, so only the constructors of full calibrations check this.
        cx, cy, w, h = self.K[0, 2], self.K[1, 2], self.width, self.height
        if w and h and not (0 <= cx <= w and 0 <= cy <= h):
            raise CalibrationError(f'principal point ({cx:.1f}, {cy:.1f}) outside the {w}x{h} '
                                   'image')
        return self

    # Construction ---------------------------------------------------------------------------

    @classmethod
    def from_intrinsics(cls, fx: float, fy: float, cx: float, cy: float, width: int = 0,
                        height: int = 0, D: Any = (), distortion_model: str = 'plumb_bob',
                        ) -> 'Camera':
        """Camera from focal lengths and principal point (pixels)."""
        K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
        return cls(K=K, D=np.asarray(D, dtype=float), distortion_model=distortion_model,
                   width=width, height=height)._check_principal_point()

    @classmethod
    def from_fov(cls, width: int, height: int, hfov_deg: float, **kwargs: Any) -> 'Camera':
        """Camera with square pixels, the principal point at the centre and a horizontal FOV."""
        f = (width / 2) / np.tan(np.radians(hfov_deg) / 2)
        return cls.from_intrinsics(f, f, (width - 1) / 2, (height - 1) / 2, width, height,
                                   **kwargs)

    @classmethod
    def from_camera_info(cls, msg: Any, rectified: bool = False) -> 'Camera':
        """Build the camera of the images that come with a ``sensor_msgs/CameraInfo``.

        Duck-typed: rclpy messages and rosbags dataclasses alike. Follows the CameraInfo
        conventions (and image_geometry's PinholeCameraModel):

        * ``rectified=False`` (``image_raw``): K and the distortion D.
        * ``rectified=True`` (``image_rect``, image_proc's output): the left 3x3 of the
          projection matrix P and no distortion: the image is already undistorted, and P is
          the camera matrix of the rectified image (it may differ from K). P's fourth column
          (a stereo baseline) is not used: the pose is in this camera's own rectified optical
          frame, which is the image's ``frame_id`` by ROS convention; the rectification
          rotation R (identity for a monocular camera) is not applied.
        * K, D and P are for the full sensor; ``roi`` (a window of it, in full-resolution
          pixels, all zero = the full sensor) and ``binning_x/y`` (0 or 1 = none) say which
          part of it the image shows and how subsampled. The returned camera is that of the
          delivered image, ``roi.width // binning_x`` x ``roi.height // binning_y`` pixels.

        Raises:
            CalibrationError: a zero/NaN matrix, wrong array sizes, an unknown model, no P for
                a rectified image, an ROI outside the sensor or an invalid binning.
        """
        try:
            width, height = int(msg.width), int(msg.height)
            k, d, model = msg.k, msg.d, str(msg.distortion_model) or 'plumb_bob'
            P = _as_matrix(msg.p, (3, 4), 'projection matrix P') if rectified else None
            bx, by = int(getattr(msg, 'binning_x', 0)), int(getattr(msg, 'binning_y', 0))
            roi = getattr(msg, 'roi', None)
            x0, y0, rw, rh = ((0, 0, 0, 0) if roi is None else
                              (int(roi.x_offset), int(roi.y_offset), int(roi.width),
                               int(roi.height)))
        except AttributeError as err:
            raise CalibrationError(f'not a CameraInfo: {err}') from err
        except (TypeError, ValueError) as err:
            raise CalibrationError(f'camera_info has a malformed field: {err}') from err
        if rectified:
            if not np.any(P[:, :3]):
                raise CalibrationError('rectified input needs the projection matrix P, but '
                                       'the camera_info has P = 0 (not calibrated)')
            full = cls(K=P[:, :3], width=width, height=height)
        else:
            full = cls(K=np.asarray(k, dtype=float), D=np.asarray(d, dtype=float),
                       distortion_model=model, width=width, height=height)
        full._check_principal_point()
        if bx < 0 or by < 0:
            raise CalibrationError(f'binning must be >= 0, got {bx}x{by}')
        if (x0, y0, rw, rh) == (0, 0, 0, 0):
            rw, rh = width, height
        if rw <= 0 or rh <= 0 or x0 < 0 or y0 < 0 or (width and x0 + rw > width) \
                or (height and y0 + rh > height):
            raise CalibrationError(f'roi {rw}x{rh}+{x0}+{y0} is not inside the {width}x{height} '
                                   'sensor')
        return full.region(x0, y0, rw, rh, max(bx, 1), max(by, 1))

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
        return cls(K=K, D=D, distortion_model=model, width=width,
                   height=height)._check_principal_point()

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
        """Return the camera_calibration YAML layout (monocular: R = I, P = [K | 0])."""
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
        return self._distorted

    def without_distortion(self) -> 'Camera':
        """Return the same intrinsics with zero distortion (the camera of an undistorted image)."""
        return Camera(K=self.K, D=np.zeros(0), distortion_model='plumb_bob', width=self.width,
                      height=self.height)

    def with_size(self, width: int, height: int) -> 'Camera':
        """Return this calibration rescaled to another image size (binning, decimation)."""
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

    def region(self, x_offset: int, y_offset: int, width: int, height: int,
               binning_x: int = 1, binning_y: int = 1) -> 'Camera':
        """Return the camera of a window of this camera's image, optionally binned.

        Args:
            x_offset, y_offset, width, height: the window in this camera's pixels.
            binning_x, binning_y: each output pixel averages this many pixels (>= 1).

        Returns:
            A camera of ``width // binning_x`` x ``height // binning_y`` pixels. Pixel centres
            are at integer coordinates, so binned pixel u covers full pixels
            ``b*u .. b*u + b - 1`` and its centre is at ``b*u + (b - 1) / 2``.

        Raises:
            CalibrationError: binning < 1 or an empty result.
        """
        if binning_x < 1 or binning_y < 1:
            raise CalibrationError(f'binning must be >= 1, got {binning_x}x{binning_y}')
        out_w, out_h = width // binning_x, height // binning_y
        if out_w <= 0 or out_h <= 0:
            raise CalibrationError(f'a {width}x{height} window binned {binning_x}x{binning_y} '
                                   'is empty')
        if (x_offset, y_offset, binning_x, binning_y) == (0, 0, 1, 1) \
                and (width, height) == (self.width, self.height):
            return self
        K = self.K.copy()
        K[0, 2] -= x_offset
        K[1, 2] -= y_offset
        for row, b in ((0, binning_x), (1, binning_y)):
            K[row, :] /= b
            K[row, 2] -= 0.5 * (b - 1) / b
        return Camera(K=K, D=self.D, distortion_model=self.distortion_model, width=out_w,
                      height=out_h)

    # Point mappings -------------------------------------------------------------------------

    def normalized_to_ideal(self, xy: np.ndarray) -> np.ndarray:
        """(N, 2) normalized coordinates -> (N, 2) ideal (undistorted) pixels."""
        xy = np.asarray(xy, dtype=float)
        K = self.K
        x, y = xy[:, 0], xy[:, 1]
        # Columns written into one buffer (np.stack's checks cost more than the arithmetic).
        out = np.empty((len(xy), 2))
        np.add(K[0, 0] * x + K[0, 1] * y, K[0, 2], out=out[:, 0])
        np.add(K[1, 1] * y, K[1, 2], out=out[:, 1])
        return out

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
        if self._distorted:
            return self.normalized_to_ideal(self.distort(xy))
        # Without distortion straight through (distort would return a copy).
        return self.normalized_to_ideal(np.asarray(xy, dtype=float).reshape(-1, 2))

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
        if (p[:, 2] <= 0).any():       # the method: np.any's dispatch costs more (hot path)
            raise DegenerateGeometryError('cannot project points at or behind the camera (z <= 0)')
        return self.normalized_to_pixels(p[:, :2] / p[:, 2:3])
