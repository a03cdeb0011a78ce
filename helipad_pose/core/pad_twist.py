# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""The landing pad's velocity relative to the vehicle, from the stream of its poses.

The twist of the marker frame relative to the vehicle frame, expressed in the vehicle frame:
``linear`` is the rate of change of the H centre's position in the vehicle frame (m/s),
``angular`` the marker frame's angular velocity relative to the vehicle frame (rad/s; a deck
rolling under a level vehicle, or a vehicle pitching over a still one). Both are what the
poses themselves say; no vehicle state enters. So a vehicle turning at ``w`` sees a pad ``r``
away move at ``-w x r`` even when neither moves over the ground: the pad's velocity over the
ground relative to the vehicle's, in the vehicle frame, is ``linear + w x r`` with the
vehicle's angular velocity ``w`` (its gyros) and ``r`` the pose's position.

The estimate is a least-squares polynomial in time through the poses of a short window of
image time, differentiated at the newest pose's stamp (so the twist is stamped like that
image). Degree 2 (the default) has no lag while the acceleration is constant; degree 1 is less
noisy but lags by about half the window while the velocity changes (on the moving-deck bag,
0.4 s: a straight line 0.16 s behind and 0.14 m/s off in the median, the quadratic 0.026 m/s
and no lag). The twist is a fixed linear combination of the window's poses, so its covariance
is the same combination of the poses' covariances (frames taken as independent).

No ROS import: the node (:mod:`helipad_pose.ros.node`) and replay adapt messages to it.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Any, Mapping

import numpy as np

from .errors import HelipadError
from .frames import log_so3
from .marker import HALF_TURN
from .params import checked_values, NODE_PARAMS


@dataclass(frozen=True)
class TwistConfig:
    """Settings of the estimate.

    Attributes:
        window_s: poses older than this before the newest are not used, seconds.
        order: degree of the polynomial in time (1 or 2).
        max_jump_m: a pose farther than this (plus ``max_jump_ratio`` of its range) from
            where the window's fit puts it is another track (a re-acquired or a wrong H): the
            window starts afresh from it, metres.
        max_jump_ratio: the range-proportional part of that distance.
    """

    window_s: float = 0.4
    order: int = 2
    max_jump_m: float = 0.5
    max_jump_ratio: float = 0.1

    def __post_init__(self) -> None:
        if not (math.isfinite(self.window_s) and self.window_s > 0):
            raise ValueError(f'window_s must be finite and > 0, got {self.window_s}')
        if self.order not in (1, 2):
            raise ValueError(f'order must be 1 or 2, got {self.order}')
        for name in ('max_jump_m', 'max_jump_ratio'):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f'{name} must be finite and >= 0, got {v}')

    @classmethod
    def from_values(cls, values: Mapping[str, Any]) -> 'TwistConfig':
        """Build the settings from the node's parameters (``twist.*``; others default).

        Raises:
            ValueError: with the reason, for a value of the wrong type or out of range.
        """
        v = checked_values(NODE_PARAMS, values)
        return cls(window_s=float(v['twist.window_s']), order=int(v['twist.order']))

    @property
    def min_poses(self) -> int:
        """Fewest poses that give a twist: one more than the polynomial has coefficients."""
        return self.order + 2


@dataclass(frozen=True)
class PadTwist:
    """The pad's velocity relative to the vehicle at one instant (vehicle frame).

    Attributes:
        stamp: the newest pose's image time, seconds.
        linear: (3,) m/s.
        angular: (3,) rad/s.
        covariance: (6, 6) of [vx vy vz wx wy wz]; NaN where the poses had none.
        poses: how many poses the fit used.
        span_s: the time they span, seconds.
    """

    stamp: float
    linear: np.ndarray
    angular: np.ndarray
    covariance: np.ndarray
    poses: int
    span_s: float


@dataclass(frozen=True)
class _Pose:
    stamp: float
    position: np.ndarray
    rotation: np.ndarray
    covariance: np.ndarray


def derivative_weights(times: np.ndarray, order: int) -> np.ndarray:
    """Return ``k`` with ``sum(k_i y_i)`` the fitted polynomial's slope at time 0.

    Args:
        times: (N,) sample times relative to the instant of the derivative, seconds.
        order: the polynomial's degree; N must exceed it.
    """
    A = np.vander(np.asarray(times, float), order + 1, increasing=True)
    return np.linalg.pinv(A)[1]


class PadTwistEstimator:
    """The twist of one stream of pad poses (one camera, one pad); see the module docstring.

    Feed every accepted pose in image-time order with :meth:`add`; a stream that stops (no
    detection) simply ages its window out, a pose older than the last one starts afresh.
    """

    def __init__(self, config: TwistConfig | None = None) -> None:
        self.config = config or TwistConfig()
        self._window: list[_Pose] = []
        #: Times the window started afresh because a pose jumped away from the fit.
        self.jumps = 0

    def reset(self) -> None:
        """Forget every pose (the next ones start a new window)."""
        self._window = []

    def add(self, stamp: float, position: np.ndarray, rotation: np.ndarray,
            covariance: np.ndarray | None = None) -> PadTwist | None:
        """Add the pad's pose at image time ``stamp``; the twist then, or None.

        Args:
            stamp: image time, seconds.
            position: (3,) the H centre in the vehicle frame, metres.
            rotation: (3, 3) vehicle_R_marker (either of the H's two symmetric answers).
            covariance: (6, 6) of [x y z rx ry rz] in the vehicle frame, or None.

        Returns:
            None until the window holds :attr:`TwistConfig.min_poses` poses, and for a pose
            not newer than the last one (it is not used).

        Raises:
            HelipadError: a non-finite stamp or position, or a rotation that is not one.
        """
        pose = _checked(stamp, position, rotation, covariance)
        window = self._window
        if window and pose.stamp <= window[-1].stamp:
            if pose.stamp == window[-1].stamp:
                return None              # the same image twice: nothing new
            window = []                  # time went backwards (a bag looped): start afresh
        cfg = self.config
        # (a nanosecond of slack: stamps a whole number of frame periods apart)
        window = [p for p in window if pose.stamp - p.stamp <= cfg.window_s + 1e-9]
        if window and self._jumped(window, pose):
            self.jumps += 1
            window = []
        # The H's half turn: the rotation nearest the window's newest, for a continuous fit.
        if window:
            pose = _nearest_turn(pose, window[-1].rotation)
        window.append(pose)
        self._window = window
        if len(window) < cfg.min_poses:
            return None
        return _fit(window, cfg.order)

    def _jumped(self, window: list[_Pose], pose: _Pose) -> bool:
        cfg = self.config
        times = np.array([p.stamp - pose.stamp for p in window])
        positions = np.array([p.position for p in window])
        if len(window) >= 2:
            order = min(cfg.order, len(window) - 1)
            A = np.vander(times, order + 1, increasing=True)
            coefficients = np.linalg.lstsq(A, positions, rcond=None)[0]
            predicted = coefficients[0]          # the fit at the new pose's time (0)
        else:
            predicted = positions[-1]
        gate = cfg.max_jump_m + cfg.max_jump_ratio * float(np.linalg.norm(pose.position))
        return float(np.linalg.norm(pose.position - predicted)) > gate


def _checked(stamp: float, position: np.ndarray, rotation: np.ndarray,
             covariance: np.ndarray | None) -> _Pose:
    p = np.asarray(position, float).reshape(3)
    R = np.asarray(rotation, float).reshape(3, 3)
    if not (math.isfinite(stamp) and np.all(np.isfinite(p))):
        raise HelipadError(f'pad twist: pose at {stamp} s is not finite ({p.tolist()})')
    if not (np.all(np.isfinite(R)) and np.allclose(R @ R.T, np.eye(3), atol=1e-6)
            and np.linalg.det(R) > 0):
        raise HelipadError(f'pad twist: the rotation at {stamp} s is not a rotation')
    C = np.full((6, 6), math.nan) if covariance is None \
        else np.asarray(covariance, float).reshape(6, 6)
    return _Pose(float(stamp), p, R, C)


def _nearest_turn(pose: _Pose, reference: np.ndarray) -> _Pose:
    """``pose`` with whichever of R and R * HALF_TURN is nearer ``reference``."""
    turned = pose.rotation @ HALF_TURN
    if np.trace(reference.T @ turned) > np.trace(reference.T @ pose.rotation):
        return _Pose(pose.stamp, pose.position, turned, pose.covariance)
    return pose


def _fit(window: list[_Pose], order: int) -> PadTwist:
    newest = window[-1]
    times = np.array([p.stamp - newest.stamp for p in window])
    k = derivative_weights(times, order)
    # Rotations as small turns from the newest one, vehicle frame: R_i R_n^T = exp(w t_i).
    turns = np.array([log_so3(p.rotation @ newest.rotation.T) for p in window])
    positions = np.array([p.position for p in window])
    covariance = np.einsum('i,ijk->jk', k * k, np.array([p.covariance for p in window]))
    return PadTwist(newest.stamp, k @ positions, k @ turns, covariance, len(window),
                    float(-times[0]))
