# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""A gimballed camera's orientation over time, and the extrinsics of each image from it.

A gimbal turns the camera relative to the vehicle: its driver reports the camera's attitude,
here as the optical frame's orientation in the vehicle frame (REP 103 FLU body), stamped with
the time it held. Each image is then paired with the orientation at its own stamp, and the
pose is carried into the vehicle frame by that rotation (the mounting's translation stays the
configured one: the gimbal's centre, its few centimetres of lever arm neglected).

An image stamp between two reports gets the rotation along the turn between them (when they
are at most :attr:`OrientationHistory.max_gap_s` apart); otherwise the nearest report within
``max_offset_s`` of the stamp; otherwise none: the image has no pose rather than one carried
by a stale attitude.

No ROS import: the node adapts ``geometry_msgs/QuaternionStamped`` to these calls.
"""

from __future__ import annotations

from bisect import bisect_left
import threading

import numpy as np

from .errors import CalibrationError
from .frames import exp_so3, Extrinsics, log_so3, matrix_from_quaternion


class OrientationHistory:
    """The last reports of a camera's orientation in the vehicle frame, by stamp.

    Thread-safe: a ROS callback adds while the worker looks up.

    Args:
        max_offset_s: the farthest an image stamp may be from the nearest report, seconds.
        max_gap_s: two reports at most this far apart are interpolated between, seconds.
        size: how many reports are kept (the oldest go first).
    """

    def __init__(self, max_offset_s: float = 0.05, max_gap_s: float = 0.2,
                 size: int = 256) -> None:
        if not (max_offset_s >= 0 and max_gap_s >= 0 and size >= 2):
            raise ValueError('max_offset_s and max_gap_s must be >= 0, size >= 2')
        self.max_offset_s = max_offset_s
        self.max_gap_ns = int(round(max_gap_s * 1e9))
        self.size = size
        self._lock = threading.Lock()
        self._stamps: list[int] = []
        self._rotations: list[np.ndarray] = []

    def add(self, stamp_ns: int, quaternion: tuple[float, float, float, float]) -> None:
        """Record the optical frame's (x, y, z, w) orientation in the vehicle frame.

        A report of a stamp already held replaces it; reports may come out of order.

        Raises:
            CalibrationError: a zero or non-finite quaternion.
        """
        R = matrix_from_quaternion(quaternion)
        with self._lock:
            k = bisect_left(self._stamps, stamp_ns)
            if k < len(self._stamps) and self._stamps[k] == stamp_ns:
                self._rotations[k] = R
                return
            self._stamps.insert(k, stamp_ns)
            self._rotations.insert(k, R)
            if len(self._stamps) > self.size:
                del self._stamps[0], self._rotations[0]

    def at(self, stamp_ns: int) -> np.ndarray | None:
        """Return ``vehicle_R_optical`` at an image stamp, or None (see the module docstring)."""
        with self._lock:
            stamps, rotations = self._stamps, self._rotations
            k = bisect_left(stamps, stamp_ns)
            if k < len(stamps) and stamps[k] == stamp_ns:
                return rotations[k]
            if 0 < k < len(stamps) and stamps[k] - stamps[k - 1] <= self.max_gap_ns:
                s = (stamp_ns - stamps[k - 1]) / (stamps[k] - stamps[k - 1])
                Ra, Rb = rotations[k - 1], rotations[k]
                return Ra @ exp_so3(s * log_so3(Ra.T @ Rb))
            max_offset_ns = self.max_offset_s * 1e9
            near = [j for j in (k - 1, k) if 0 <= j < len(stamps)
                    and abs(stamps[j] - stamp_ns) <= max_offset_ns]
            if not near:
                return None
            return rotations[min(near, key=lambda j: abs(stamps[j] - stamp_ns))]

    def extrinsics(self, stamp_ns: int, translation: np.ndarray) -> Extrinsics:
        """Return the image's extrinsics: the orientation at its stamp, the given translation.

        Raises:
            CalibrationError: no orientation report near enough the stamp.
        """
        R = self.at(stamp_ns)
        if R is None:
            with self._lock:
                span = (f'reports {self._stamps[0] * 1e-9:.3f}..{self._stamps[-1] * 1e-9:.3f} s'
                        if self._stamps else 'no report yet')
            raise CalibrationError(f'no camera orientation within '
                                   f'{self.max_offset_s:g} s of the image stamp '
                                   f'{stamp_ns * 1e-9:.3f} s ({span})')
        return Extrinsics(R, translation)
