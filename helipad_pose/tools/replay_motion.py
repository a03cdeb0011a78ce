# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""A replay's motion report: the pad's twist and the deck's attitude, against the truth, in time.

For a bag with a true twist (``geometry_msgs/TwistStamped`` of the marker frame relative to
the camera, camera optical frame, stamped like each image: the moving-deck bag): the error of
the node's ``landing_pad/twist`` (vehicle frame; the truth turned by the mounting's rotation)
and its **lag**, the delay that best lines the estimates up with the truth; and the lag of the
estimated attitude against the true one, the same way (a smoothed pose would show it).

A lag is found by trying delays: the truth is interpolated at each estimate's stamp less the
delay (linearly for velocities, along the rotation between neighbouring frames for
attitudes), and the delay with the smallest median error wins. Positive: the estimate shows
what was true that long before its stamp.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from .replay_results import FrameResult, ReplayResult
from ..core.evaluation import orientation_error_deg, percentile
from ..core.frames import exp_so3, Extrinsics, log_so3


#: Delays tried, seconds: +-0.3 s in 5 ms steps.
LAGS_S = np.round(np.arange(-0.3, 0.3 + 1e-9, 0.005), 3)


def best_lag(stamps: np.ndarray, error_at: Callable[[np.ndarray], np.ndarray],
             lags: np.ndarray = LAGS_S) -> tuple[float, float]:
    """Return ``(lag s, median error there)``: the delay whose median error is smallest.

    Args:
        stamps: (N,) the estimates' stamps, seconds.
        error_at: ``error_at(times) -> (N,)`` errors of the estimates against the truth at
            ``times`` (NaN where the truth does not reach).
        lags: the delays tried, seconds.
    """
    errors = [error_at(stamps - lag) for lag in lags]
    medians = np.array([np.median(e[np.isfinite(e)]) if np.isfinite(e).any() else math.inf
                        for e in errors])
    k = int(np.argmin(medians))
    if not math.isfinite(medians[k]):
        return math.nan, math.nan            # the truth reaches none of the estimates
    return float(lags[k]), float(medians[k])


def interpolate_vectors(times: np.ndarray, values: np.ndarray, at: np.ndarray) -> np.ndarray:
    """Interpolate (N, 3) ``values`` at ``times`` linearly to ``at``; NaN outside."""
    return np.column_stack([np.interp(at, times, values[:, k], left=math.nan,
                                      right=math.nan) for k in range(values.shape[1])])


def interpolate_rotations(times: np.ndarray, rotations: Sequence[np.ndarray],
                          at: np.ndarray) -> list[np.ndarray | None]:
    """Rotations at ``at``, along the turn between the neighbouring frames; None outside."""
    out: list[np.ndarray | None] = []
    for t in at:
        k = int(np.searchsorted(times, t, side='right')) - 1
        if k < 0 or k >= len(times) - 1:
            out.append(rotations[-1] if k == len(times) - 1 and t == times[-1] else None)
            continue
        s = (t - times[k]) / (times[k + 1] - times[k])
        Ra, Rb = rotations[k], rotations[k + 1]
        out.append(Ra @ exp_so3(s * log_so3(Ra.T @ Rb)))
    return out


def motion_summary(frames: Sequence[FrameResult], extrinsics: Extrinsics) -> dict:
    """Return the twist's and the attitude's accuracy and lag against the truth.

    ``frames`` in image order, with ``twist`` (the node's) and ``truth_twist`` where the bag
    has them; the truth is turned into the vehicle frame by the mounting's rotation.
    """
    out: dict = {}
    truths = [f for f in frames if f.truth_twist is not None]
    if truths:
        out.update(_twist_summary(frames, truths, extrinsics.rotation))
    posed = [f for f in frames if f.truth is not None]
    found = [f for f in frames if f.detected and f.truth is not None]
    if len(posed) > 1 and found:
        t_truth = np.array([f.stamp_ns * 1e-9 for f in posed])
        R_truth = [f.truth.rotation for f in posed]
        stamps = np.array([f.stamp_ns * 1e-9 for f in found])
        estimates = [f.estimate.camera_rotation for f in found]

        def attitude_error(at: np.ndarray) -> np.ndarray:
            return np.array([orientation_error_deg(R, T) if T is not None else math.nan
                             for R, T in zip(estimates, interpolate_rotations(t_truth, R_truth,
                                                                              at))])
        lag, median = best_lag(stamps, attitude_error)
        out['attitude_lag_s'] = lag
        out['attitude_error_deg_median_at_lag'] = median
    return out


def _twist_summary(frames: Sequence[FrameResult], truths: Sequence[FrameResult],
                   vehicle_R_camera: np.ndarray) -> dict:
    t_truth = np.array([f.stamp_ns * 1e-9 for f in truths])
    v_truth = np.array([vehicle_R_camera @ f.truth_twist[0] for f in truths])
    w_truth = np.array([vehicle_R_camera @ f.truth_twist[1] for f in truths])
    est = [f for f in frames if f.twist is not None]
    out = {'twist_frames': len(est), 'twist_truth_frames': len(truths)}
    if not est:
        return out
    stamps = np.array([f.stamp_ns * 1e-9 for f in est])
    v = np.array([f.twist.linear for f in est])
    w = np.array([f.twist.angular for f in est])

    def linear_error(at: np.ndarray) -> np.ndarray:
        return np.linalg.norm(v - interpolate_vectors(t_truth, v_truth, at), axis=1)

    errors = linear_error(stamps)
    angular = np.degrees(np.linalg.norm(w - interpolate_vectors(t_truth, w_truth, stamps),
                                        axis=1))
    lag, at_lag = best_lag(stamps, linear_error)
    speed = np.linalg.norm(interpolate_vectors(t_truth, v_truth, stamps), axis=1)
    out.update({
        'twist_linear_error_m_s_median': percentile(errors, 50),
        'twist_linear_error_m_s_p95': percentile(errors, 95),
        'twist_angular_error_deg_s_median': percentile(angular, 50),
        'twist_true_speed_m_s_median': percentile(speed, 50),
        'twist_lag_s': lag, 'twist_linear_error_m_s_median_at_lag': at_lag,
    })
    return out


def format_motion(s: dict) -> str:
    """Format a motion summary as rows of the replay's summary table."""
    rows = []
    if 'twist_linear_error_m_s_median' in s:
        rows += [('twist error, median / p95',
                  f'{s["twist_linear_error_m_s_median"]:.3f} / '
                  f'{s["twist_linear_error_m_s_p95"]:.3f} m/s (true speed median '
                  f'{s["twist_true_speed_m_s_median"]:.2f} m/s; '
                  f'{s["twist_frames"]} of {s["twist_truth_frames"]} frames)'),
                 ('twist angular error, median', f'{s["twist_angular_error_deg_s_median"]:.2f} '
                                                 'deg/s'),
                 ('twist lag', f'{s["twist_lag_s"]:+.3f} s (median error there '
                               f'{s["twist_linear_error_m_s_median_at_lag"]:.3f} m/s)')]
    if 'attitude_lag_s' in s:
        rows.append(('attitude lag', f'{s["attitude_lag_s"]:+.3f} s (median error there '
                                     f'{s["attitude_error_deg_median_at_lag"]:.3f} deg)'))
    return ''.join(f'{k:<31}  {v}\n' for k, v in rows)


def write_motion_report(result: ReplayResult, extrinsics: Extrinsics, out_dir: Path) -> dict:
    """Add the motion summary to ``summary.json`` and ``summary.txt`` (when there is one)."""
    s = motion_summary(result.frames, extrinsics)
    if s:
        path = out_dir / 'summary.json'
        path.write_text(json.dumps({**json.loads(path.read_text()), **s}, indent=2))
        with open(out_dir / 'summary.txt', 'a') as fh:
            fh.write(format_motion(s))
    return s
