# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""Judging detections against the truth: errors, wrong poses, the covariance's honesty.

The benchmarks' one definition of each number the issue's targets are stated in:

- position error: |t - t_true| / |t_true| (a share of the range); orientation error: the angle
  between the rotations, modulo the H's half turn (``core.evaluation``);
- a *wrong* pose: position error > 5 % of the range or orientation error > 5°;
- covariance coverage: the pose error as the covariance's parameters (camera frame,
  [x y z rx ry rz], the rotation a small rotation vector on the camera side, against the truth
  of the half turn nearer the estimate): every component within 3 sigma, and the 6-D squared
  Mahalanobis distance within the chi-square 99.73 % quantile (6 degrees of freedom).
"""

from __future__ import annotations

import math
from typing import Iterable

from helipad_pose.core.evaluation import (HALF_TURN, orientation_error_deg, percentile,
                                          relative_position_error)
from helipad_pose.core.frames import log_so3
import numpy as np


WRONG_RANGE_SHARE = 0.05
WRONG_DEG = 5.0
COVERAGE = 0.9973           # the share a 3-sigma interval holds for a normal variable
COVERAGE_TARGET = 0.99      # issue 17: 3 sigma covers >= 99 % of the poses


def chi2_quantile(p: float, dof: int) -> float:
    """Return the ``p`` quantile of the chi-square distribution with an even ``dof``.

    For even degrees of freedom the CDF is 1 - exp(-x/2) sum_{i < dof/2} (x/2)^i / i!; the
    quantile is found by bisection.
    """
    if dof <= 0 or dof % 2 or not 0 < p < 1:
        raise ValueError('dof must be even and positive, p in (0, 1)')

    def cdf(x: float) -> float:
        h = x / 2
        return 1.0 - math.exp(-h) * sum(h ** i / math.factorial(i) for i in range(dof // 2))
    lo, hi = 0.0, 10.0 * dof + 100.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if cdf(mid) < p else (lo, mid)
    return 0.5 * (lo + hi)


CHI2_6 = chi2_quantile(COVERAGE, 6)


def pose_error(rotation: np.ndarray, translation: np.ndarray, true_rotation: np.ndarray,
               true_translation: np.ndarray) -> np.ndarray:
    """Return the (6,) error [dx dy dz drx dry drz] of an estimate, in its covariance's terms.

    Against the truth's half turn nearer the estimate (the H looks the same after it).
    """
    R, T = np.asarray(rotation, float), np.asarray(true_rotation, float)
    options = [T, T @ HALF_TURN]
    deltas = [log_so3(R @ o.T) for o in options]
    drot = min(deltas, key=lambda d: float(np.linalg.norm(d)))
    return np.concatenate([np.asarray(translation, float) - np.asarray(true_translation, float),
                           drot])


def score(det, true_rotation: np.ndarray, true_translation: np.ndarray) -> dict:
    """Return the errors of a Detection (or None: not found) against the truth."""
    if det is None:
        return {'found': False}
    pos = relative_position_error(det.position, true_translation)
    rot = orientation_error_deg(det.rotation, true_rotation)
    row = {'found': True, 'pos': pos, 'rot': rot,
           'wrong': bool(pos > WRONG_RANGE_SHARE or rot > WRONG_DEG),
           'rms_px': float(det.reprojection_rms)}
    cov = np.asarray(det.covariance, float)
    e = pose_error(det.rotation, det.position, true_rotation, true_translation)
    sigma = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    row['within_3sigma'] = bool(np.all(np.abs(e) <= 3 * sigma))
    try:
        row['mahalanobis2'] = float(e @ np.linalg.solve(cov, e))
    except np.linalg.LinAlgError:
        row['mahalanobis2'] = math.inf
    row['within_chi2'] = bool(row['mahalanobis2'] <= CHI2_6)
    return row


def summary(rows: Iterable[dict]) -> dict:
    """Return found, wrong, median errors and covariance coverage of scored rows."""
    rows = list(rows)
    found = [r for r in rows if r['found']]
    out = {'n': len(rows), 'found': len(found), 'wrong': sum(r['wrong'] for r in found),
           'pos_median': percentile((r['pos'] for r in found), 50),
           'rot_median': percentile((r['rot'] for r in found), 50),
           'ms_median': percentile((r['ms'] for r in rows if 'ms' in r), 50)}
    if found:
        out['within_3sigma'] = sum(r['within_3sigma'] for r in found) / len(found)
        out['within_chi2'] = sum(r['within_chi2'] for r in found) / len(found)
    return out


def coverage_line(rows: Iterable[dict]) -> str:
    """Return the sentence on the covariance's 3-sigma coverage of all found poses."""
    found = [r for r in rows if r.get('found')]
    if not found:
        return 'No pose found: no covariance to judge.'
    inside = sum(r['within_3sigma'] for r in found)
    chi2 = sum(r['within_chi2'] for r in found)
    met = inside >= COVERAGE_TARGET * len(found)
    return (f'Covariance: 3σ covers {pct(inside, len(found))} of all {len(found)} found poses '
            f'in every component, the χ² bound {pct(chi2, len(found))} (target >= '
            f'{100 * COVERAGE_TARGET:.0f} %: {"met" if met else "**not met**"}).')


def pct(part: float, whole: float) -> str:
    """Return ``part`` as a percentage of ``whole`` ('-' when there is nothing)."""
    return f'{100.0 * part / whole:.0f} %' if whole else '-'
