# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""What a replay writes: the output bag, frames.csv and the report.

The output bag is the input plus the node's pose topics; the report (summary and plots) is
written when the bag has a ground truth.
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path
import shutil
from typing import Any

import numpy as np

from .replay_results import Estimate, ReplayResult
from ..core.evaluation import view_tilt_deg
from ..core.frames import PoseFields, quaternion_from_matrix
from ..core.pad_twist import PadTwist
from ..core.pipeline import PipelineConfig
from ..ros import bags
from ..ros.stamps import stamp_to_ns


#: The node's pose topics, written beside the input's messages.
POSE_TOPIC = '/landing_pad/pose'
POSE_COV_TOPIC = '/landing_pad/pose_with_covariance'
CAMERA_POSE_TOPIC = '/landing_pad/camera_pose'
TWIST_TOPIC = '/landing_pad/twist'
TWIST_COV_TOPIC = '/landing_pad/twist_with_covariance'
OUTPUT_TOPICS = (POSE_TOPIC, POSE_COV_TOPIC, CAMERA_POSE_TOPIC, TWIST_TOPIC, TWIST_COV_TOPIC)


class OutputBag:
    """The input bag's messages plus the node's pose topics (MCAP, rosbag2 version 9)."""

    def __init__(self, path: Path, reader: Any) -> None:
        if path.is_dir():
            shutil.rmtree(path)
        self.bag = bags.BagWriter(path)
        try:
            self.conns = {c.id: self.bag.add_like(c, reader) for c in reader.connections
                          if c.topic not in OUTPUT_TOPICS}
            T = 'geometry_msgs/msg/'
            self.pose = self.bag.add(POSE_TOPIC, T + 'PoseStamped')
            self.cov = self.bag.add(POSE_COV_TOPIC, T + 'PoseWithCovarianceStamped')
            self.cam = self.bag.add(CAMERA_POSE_TOPIC, T + 'PoseStamped')
            self.twist = self.bag.add(TWIST_TOPIC, T + 'TwistStamped')
            self.twist_cov = self.bag.add(TWIST_COV_TOPIC, T + 'TwistWithCovarianceStamped')
        except Exception:
            self.bag.close()
            raise

    def copy(self, conn: Any, timestamp: int, raw: bytes) -> None:
        out = self.conns.get(conn.id)
        if out is not None:
            self.bag.write_raw(out, timestamp, raw)

    def poses(self, timestamp: int, header: Any, est: Estimate, config: PipelineConfig,
              twist: PadTwist | None = None) -> None:
        """Write the node's pose messages (and twist) for one frame, stamped like its image."""
        stamp = stamp_to_ns(header.stamp)
        vehicle = bags.header(stamp, config.vehicle_frame)
        fields = PoseFields.from_matrix(est.vehicle_rotation, est.vehicle_position)
        self.bag.write(self.pose, timestamp, bags.pose_stamped(vehicle, fields))
        self.bag.write(self.cov, timestamp, bags.pose_with_covariance_stamped(
            vehicle, fields, est.vehicle_covariance))
        self.bag.write(self.cam, timestamp, bags.pose_stamped(
            bags.header(stamp, header.frame_id),
            PoseFields.from_matrix(est.camera_rotation, est.camera_position)))
        if twist is not None:
            self.bag.write(self.twist, timestamp,
                           bags.twist_stamped(vehicle, twist.linear, twist.angular))
            self.bag.write(self.twist_cov, timestamp, bags.twist_with_covariance_stamped(
                vehicle, twist.linear, twist.angular, twist.covariance))

    def close(self) -> None:
        self.bag.close()


CSV_COLUMNS = ['stamp_ns', 'detected', 'elapsed_ms', 'rms_px', 'cam_x', 'cam_y', 'cam_z',
               'veh_x', 'veh_y', 'veh_z', 'veh_qx', 'veh_qy', 'veh_qz', 'veh_qw', 'true_x',
               'true_y', 'true_z', 'position_error_m', 'orientation_error_deg', 'rejection',
               'truth_rejection']


def write_csv(result: ReplayResult, path: Path) -> None:
    nan3, nan4 = [math.nan] * 3, [math.nan] * 4
    with open(path, 'w', newline='') as fh:
        w = csv.writer(fh)
        w.writerow(CSV_COLUMNS)
        for r in result.frames:
            e = r.estimate
            cam = e.camera_position if e is not None else nan3
            veh = e.vehicle_position if e is not None else nan3
            q = quaternion_from_matrix(e.vehicle_rotation) if e is not None else nan4
            tru = r.truth.position if r.truth is not None else nan3
            rms = e.rms_px if e is not None else math.nan
            w.writerow([r.stamp_ns, int(r.detected), f'{r.elapsed_ms:.3f}', f'{rms:.4f}',
                        *[f'{v:.5f}' for v in (*cam, *veh, *q, *tru)],
                        f'{r.position_error:.5f}', f'{r.orientation_error_deg:.4f}',
                        str(r.rejection or ''), str(r.truth_rejection or '')])


def write_report(result: ReplayResult, out_dir: Path) -> dict:
    """Summary JSON, a text table and the three PNG plots."""
    from .plots import plot

    s = result.summary()
    (out_dir / 'summary.json').write_text(json.dumps(s, indent=2))
    (out_dir / 'summary.txt').write_text(format_summary(s))
    det = [r for r in result.frames if r.detected and r.truth is not None]
    rng = np.array([np.linalg.norm(r.truth.position) for r in det])
    perr = np.array([100 * r.relative_position_error for r in det])
    tilt = np.array([view_tilt_deg(r.truth.rotation) for r in det])
    oerr = np.array([r.orientation_error_deg for r in det])
    plot(out_dir / 'position_error_vs_range.png', [('estimate', rng, perr, 'o')],
         'Position error vs range', 'range (m)', 'position error (% of range)')
    plot(out_dir / 'orientation_error_vs_tilt.png', [('estimate', tilt, oerr, 'o')],
         'Orientation error vs tilt (modulo 180 deg)', 'tilt (deg)', 'orientation error (deg)')
    t0 = result.frames[0].stamp_ns if result.frames else 0
    all_truth = [r for r in result.frames if r.truth is not None]
    tt = np.array([(r.stamp_ns - t0) * 1e-9 for r in all_truth])
    te = np.array([(r.stamp_ns - t0) * 1e-9 for r in det])
    series = []
    for k, axis in enumerate('xyz'):
        series.append((f'true {axis}', tt, np.array([r.truth.position[k] for r in all_truth]),
                       '-', k))
    for k, axis in enumerate('xyz'):
        series.append((f'estimated {axis}', te,
                       np.array([r.estimate.camera_position[k] for r in det]), 'o', k))
    plot(out_dir / 'trajectory.png', series, 'Landing site in the camera frame',
         'time (s)', 'position (m)', size=(820, 460))
    return s


def format_summary(s: dict) -> str:
    """Format a replay summary as a readable table."""
    rows = [
        ('frames', f'{s["frames"]}'),
        ('detections', f'{s["detections"]} ({100 * s["detection_ratio"]:.1f} %)'),
        ('position error, median / p95', f'{s["position_error_pct_median"]:.3f} % / '
                                         f'{s["position_error_pct_p95"]:.3f} % of range'),
        ('orientation error, median / p95', f'{s["orientation_error_deg_median"]:.3f} / '
                                            f'{s["orientation_error_deg_p95"]:.3f} deg'),
        ('time per frame, median / p95', f'{s["ms_per_frame_median"]:.1f} / '
                                         f'{s["ms_per_frame_p95"]:.1f} ms'),
    ]
    if s.get('messages_skipped'):
        rows.append(('messages skipped', f'{s["messages_skipped"]} (see frames.csv)'))
    w = max(len(k) for k, _ in rows)
    return '\n'.join(f'{k:<{w}}  {v}' for k, v in rows) + '\n'
