# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""``helipad-pose replay BAG``: run recorded bags through the node's pipeline.

Offline (default): reads the bag with rosbags (MCAP or sqlite3, rosbag2 versions 8 and 9),
processes every image with the same :class:`~helipad_pose.pipeline.Pipeline` and parameters
as the node, and writes an output bag (the input plus the node's pose topics), a CSV of
per-frame results, and, when the bag has a ground-truth topic, an evaluation report with plots.

Realtime (``--realtime``): publishes the bag's messages on the ROS graph with their recorded
timing (and ``/clock``), so a running node and bridge process them unmodified.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass, field
import json
import math
from pathlib import Path
import sys
import time
from typing import Any

import numpy as np

from ..core.camera import Camera
from ..core.errors import HelipadError
from ..core.evaluation import (orientation_error_deg, percentile, position_error,
                               relative_position_error, view_tilt_deg)
from ..core.frames import matrix_from_quaternion, quaternion_from_matrix
from ..core.image import message_to_array
from ..core.params import NODE_PARAMS, unknown_names
from ..core.pipeline import Pipeline, PipelineConfig


IMAGE_TYPES = ('sensor_msgs/msg/Image', 'sensor_msgs/msg/CompressedImage')
POSE_TOPIC = '/landing_pad/pose'
POSE_COV_TOPIC = '/landing_pad/pose_with_covariance'
CAMERA_POSE_TOPIC = '/landing_pad/camera_pose'


class ReplayError(HelipadError):
    """A bag cannot be replayed (missing, corrupt, lacking topics or calibration)."""


def load_params_file(path: str | Path | None, node_name: str = 'helipad_pose_node') -> dict:
    """Node parameters from a ROS 2 ``--params-file`` YAML (the node's section or ``/**``).

    A ``/**`` section may also hold the bridge's parameters (one file for both executables):
    those are skipped here; a name that neither executable declares is an error (a typo).
    """
    if path is None:
        return {}
    import yaml
    try:
        data = yaml.safe_load(Path(path).read_text()) or {}
    except (OSError, yaml.YAMLError) as err:
        raise ReplayError(f'cannot read parameters file {path}: {err}') from err
    out: dict = {}
    for key in ('/**', node_name, '/' + node_name):
        section = data.get(key) if isinstance(data, dict) else None
        if isinstance(section, dict):
            out.update(section.get('ros__parameters') or {})
    unknown = unknown_names(out)
    if unknown:
        raise ReplayError(f'{path}: unknown parameters {", ".join(unknown)}')
    return {k: v for k, v in out.items() if k in NODE_PARAMS}


@dataclass
class FrameResult:
    """One processed image."""

    stamp_ns: int
    detected: bool
    elapsed_ms: float
    rejection: str = ''
    camera_position: np.ndarray | None = None
    camera_rotation: np.ndarray | None = None
    vehicle_position: np.ndarray | None = None
    vehicle_rotation: np.ndarray | None = None
    vehicle_covariance: np.ndarray | None = None
    rms_px: float = math.nan
    truth_position: np.ndarray | None = None
    truth_rotation: np.ndarray | None = None
    truth_visible: bool = True

    @property
    def position_error(self) -> float:
        """|estimate - truth|, metres (camera frame)."""
        if self.camera_position is None or self.truth_position is None:
            return math.nan
        return position_error(self.camera_position, self.truth_position)

    @property
    def orientation_error_deg(self) -> float:
        """Angle between estimate and truth modulo the H's 180° symmetry, degrees."""
        if self.camera_rotation is None or self.truth_rotation is None:
            return math.nan
        return orientation_error_deg(self.camera_rotation, self.truth_rotation)


@dataclass
class ReplayResult:
    frames: list[FrameResult] = field(default_factory=list)
    image_topic: str = ''
    truth_topic: str | None = None
    out_dir: Path | None = None

    def summary(self) -> dict:
        """Return counts and error statistics (errors where truth and estimate both exist)."""
        f = self.frames
        det = [r for r in f if r.detected]
        rel = [relative_position_error(r.camera_position, r.truth_position)
               for r in det if r.truth_position is not None]
        rot = [r.orientation_error_deg for r in det if r.truth_rotation is not None]
        ms = [r.elapsed_ms for r in f] or [0.0]
        pct = percentile
        return {
            'frames': len(f), 'detections': len(det),
            'detection_ratio': len(det) / len(f) if f else 0.0,
            'position_error_pct_median': 100 * pct(rel, 50),
            'position_error_pct_p95': 100 * pct(rel, 95),
            'orientation_error_deg_median': pct(rot, 50),
            'orientation_error_deg_p95': pct(rot, 95),
            'ms_per_frame_median': pct(ms, 50), 'ms_per_frame_p95': pct(ms, 95),
        }


def _open_reader(bag: Path):
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import get_typestore, Stores

    if not bag.exists():
        raise ReplayError(f'bag not found: {bag}')
    try:
        reader = AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY))
        reader.open()
    except Exception as err:  # rosbags raises several unrelated types for damaged bags
        raise ReplayError(f'cannot open bag {bag}: {err}') from err
    return reader


def _pick_topic(reader, wanted: str | None, types: tuple[str, ...], what: str) -> str | None:
    topics = {c.topic: c.msgtype for c in reader.connections}
    if wanted:
        if wanted not in topics:
            raise ReplayError(f'{what} topic {wanted} not in the bag (has {", ".join(topics)})')
        return wanted
    found = [t for t, ty in topics.items() if ty in types]
    return found[0] if found else None


def _stamp_ns(header) -> int:
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)


def replay_offline(bag: str | Path, out_dir: str | Path, params: dict | None = None,
                   camera_info: str | Path | None = None, image_topic: str | None = None,
                   truth_topic: str | None = None, progress: bool = True,
                   write_bag: bool = True) -> ReplayResult:
    """Process every image of ``bag`` and write the outputs into ``out_dir``.

    Raises:
        ReplayError: missing/corrupt bag, missing topics, no calibration.
    """
    bag, out_dir = Path(bag), Path(out_dir)
    try:
        config = PipelineConfig.from_values(params or {})
    except ValueError as err:
        raise ReplayError(f'invalid parameters: {err}') from err
    pipeline = Pipeline(config)
    fallback = Camera.from_yaml(camera_info) if camera_info else None
    reader = _open_reader(bag)
    try:
        img_topic = _pick_topic(reader, image_topic, IMAGE_TYPES, 'image')
        if img_topic is None:
            raise ReplayError(f'{bag} has no sensor_msgs/Image topic')
        info_topic = _pick_topic(reader, None, ('sensor_msgs/msg/CameraInfo',), 'camera_info')
        gt_topic = _pick_topic(reader, truth_topic, ('geometry_msgs/msg/PoseStamped',), 'truth')
        if gt_topic is not None and gt_topic.startswith('/landing_pad'):
            gt_topic = None  # an earlier replay's output is not ground truth
        if info_topic is None and fallback is None:
            raise ReplayError(f'{bag} has no camera_info topic; pass --camera-info CAMERA.yaml')
        result = ReplayResult(image_topic=img_topic, truth_topic=gt_topic, out_dir=out_dir)
        out_dir.mkdir(parents=True, exist_ok=True)
        writer = _OutputBag(out_dir / 'replay_bag', reader) if write_bag else None
        truths: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        cameras: dict[tuple[int, int], Camera] = {}
        n_images = sum(c.msgcount for c in reader.connections if c.topic == img_topic)
        done = 0
        t_start = time.monotonic()
        for conn, timestamp, raw in reader.messages():
            if writer is not None:
                writer.copy(conn, timestamp, raw)
            if conn.topic == gt_topic:
                m = reader.deserialize(raw, conn.msgtype)
                p, o = m.pose.position, m.pose.orientation
                truths[_stamp_ns(m.header)] = (np.array([p.x, p.y, p.z]),
                                               matrix_from_quaternion([o.x, o.y, o.z, o.w]))
                continue
            if conn.topic == info_topic:
                m = reader.deserialize(raw, conn.msgtype)
                try:
                    cameras[(int(m.width), int(m.height))] = Camera.from_camera_info(m)
                except HelipadError:
                    pass  # the frames it would have calibrated are rejected below
                continue
            if conn.topic != img_topic:
                continue
            msg = reader.deserialize(raw, conn.msgtype)
            stamp = _stamp_ns(msg.header)
            res = FrameResult(stamp, False, 0.0)
            try:
                image, encoding = message_to_array(msg)
                cam = cameras.get((image.shape[1], image.shape[0]), fallback)
                if cam is None:
                    raise HelipadError('no valid camera_info for this image size')
                out = pipeline.process(image, cam, stamp * 1e-9, encoding)
                res.elapsed_ms = pipeline.last_elapsed_ms
                if out is None:
                    res.rejection = pipeline.last_rejection
                else:
                    d = out.detection
                    res.detected = True
                    res.camera_position, res.camera_rotation = d.position, d.rotation
                    res.vehicle_position = out.vehicle_position
                    res.vehicle_rotation = out.vehicle_rotation
                    res.vehicle_covariance = out.vehicle_covariance
                    res.rms_px = d.reprojection_rms
                    if writer is not None:
                        writer.poses(timestamp, msg.header, out, config)
            except HelipadError as err:
                res.rejection = str(err)
            result.frames.append(res)
            done += 1
            if progress and (done % 10 == 0 or done == n_images):
                _progress(done, n_images, t_start)
        for r in result.frames:
            if r.stamp_ns in truths:
                r.truth_position, r.truth_rotation = truths[r.stamp_ns]
        if writer is not None:
            writer.close()
    finally:
        reader.close()
    _write_csv(result, out_dir / 'frames.csv')
    if gt_topic is not None:
        write_report(result, out_dir)
    return result


def _progress(done: int, total: int, t0: float) -> None:
    width = 30
    frac = done / max(total, 1)
    bar = '#' * int(frac * width) + '-' * (width - int(frac * width))
    rate = done / max(time.monotonic() - t0, 1e-9)
    end = '\n' if done >= total else ''
    print(f'\r  [{bar}] {done}/{total} frames  {rate:5.1f} fps', end=end, file=sys.stderr,
          flush=True)


class _OutputBag:
    """The input bag's messages plus the node's pose topics, same storage format."""

    def __init__(self, path: Path, reader) -> None:
        from rosbags.rosbag2 import StoragePlugin, Writer
        from rosbags.typesys import get_typestore, Stores

        if path.exists():
            import shutil
            shutil.rmtree(path)
        self.typestore = get_typestore(Stores.ROS2_JAZZY)
        self.writer = Writer(path, version=9, storage_plugin=StoragePlugin.MCAP)
        self.writer.open()
        self.conns: dict = {}
        for c in reader.connections:
            if c.topic in (POSE_TOPIC, POSE_COV_TOPIC, CAMERA_POSE_TOPIC):
                continue
            self.conns[c.id] = self.writer.add_connection(
                c.topic, c.msgtype, msgdef=c.msgdef.data if c.msgdef else None,
                rihs01=c.digest if getattr(c, 'digest', '').startswith('RIHS01') else None,
                typestore=None if c.msgdef else self.typestore)
        T = 'geometry_msgs/msg/'
        self.pose = self.writer.add_connection(POSE_TOPIC, T + 'PoseStamped',
                                               typestore=self.typestore)
        self.cov = self.writer.add_connection(POSE_COV_TOPIC, T + 'PoseWithCovarianceStamped',
                                              typestore=self.typestore)
        self.cam = self.writer.add_connection(CAMERA_POSE_TOPIC, T + 'PoseStamped',
                                              typestore=self.typestore)

    def copy(self, conn, timestamp: int, raw: bytes) -> None:
        out = self.conns.get(conn.id)
        if out is not None:
            self.writer.write(out, timestamp, raw)

    def poses(self, timestamp: int, header, result, config: PipelineConfig) -> None:
        T = self.typestore.types
        Header = T['std_msgs/msg/Header']
        vehicle_header = Header(stamp=header.stamp, frame_id=config.vehicle_frame)

        def pose(R, t):
            qx, qy, qz, qw = quaternion_from_matrix(R)
            return T['geometry_msgs/msg/Pose'](
                position=T['geometry_msgs/msg/Point'](x=float(t[0]), y=float(t[1]),
                                                      z=float(t[2])),
                orientation=T['geometry_msgs/msg/Quaternion'](x=qx, y=qy, z=qz, w=qw))
        vp = pose(result.vehicle_rotation, result.vehicle_position)
        msgs = [
            (self.pose, T['geometry_msgs/msg/PoseStamped'](header=vehicle_header, pose=vp),
             'geometry_msgs/msg/PoseStamped'),
            (self.cov, T['geometry_msgs/msg/PoseWithCovarianceStamped'](
                header=vehicle_header, pose=T['geometry_msgs/msg/PoseWithCovariance'](
                    pose=vp, covariance=result.vehicle_covariance.ravel().astype(np.float64))),
             'geometry_msgs/msg/PoseWithCovarianceStamped'),
            (self.cam, T['geometry_msgs/msg/PoseStamped'](
                header=Header(stamp=header.stamp, frame_id=header.frame_id),
                pose=pose(result.detection.rotation, result.detection.position)),
             'geometry_msgs/msg/PoseStamped'),
        ]
        for conn, msg, kind in msgs:
            self.writer.write(conn, timestamp, self.typestore.serialize_cdr(msg, kind))

    def close(self) -> None:
        self.writer.close()


def _write_csv(result: ReplayResult, path: Path) -> None:
    cols = ['stamp_ns', 'detected', 'elapsed_ms', 'rms_px', 'cam_x', 'cam_y', 'cam_z',
            'veh_x', 'veh_y', 'veh_z', 'veh_qx', 'veh_qy', 'veh_qz', 'veh_qw', 'true_x',
            'true_y', 'true_z', 'position_error_m', 'orientation_error_deg', 'rejection']
    with open(path, 'w', newline='') as fh:
        w = csv.writer(fh)
        w.writerow(cols)
        for r in result.frames:
            cam = r.camera_position if r.camera_position is not None else [math.nan] * 3
            veh = r.vehicle_position if r.vehicle_position is not None else [math.nan] * 3
            q = quaternion_from_matrix(r.vehicle_rotation) if r.vehicle_rotation is not None \
                else [math.nan] * 4
            tru = r.truth_position if r.truth_position is not None else [math.nan] * 3
            w.writerow([r.stamp_ns, int(r.detected), f'{r.elapsed_ms:.3f}', f'{r.rms_px:.4f}',
                        *[f'{v:.5f}' for v in (*cam, *veh, *q, *tru)],
                        f'{r.position_error:.5f}', f'{r.orientation_error_deg:.4f}',
                        r.rejection])


def write_report(result: ReplayResult, out_dir: Path) -> dict:
    """Summary JSON, a text table and the three PNG plots."""
    from .plots import plot

    s = result.summary()
    (out_dir / 'summary.json').write_text(json.dumps(s, indent=2))
    (out_dir / 'summary.txt').write_text(format_summary(s))
    det = [r for r in result.frames if r.detected and r.truth_position is not None]
    rng = np.array([np.linalg.norm(r.truth_position) for r in det])
    perr = np.array([100 * relative_position_error(r.camera_position, r.truth_position)
                     for r in det])
    tilt = np.array([view_tilt_deg(r.truth_rotation) for r in det])
    oerr = np.array([r.orientation_error_deg for r in det])
    plot(out_dir / 'position_error_vs_range.png', [('estimate', rng, perr, 'o')],
         'Position error vs range', 'range (m)', 'position error (% of range)')
    plot(out_dir / 'orientation_error_vs_tilt.png', [('estimate', tilt, oerr, 'o')],
         'Orientation error vs tilt (modulo 180 deg)', 'tilt (deg)', 'orientation error (deg)')
    t0 = result.frames[0].stamp_ns if result.frames else 0
    all_truth = [r for r in result.frames if r.truth_position is not None]
    tt = np.array([(r.stamp_ns - t0) * 1e-9 for r in all_truth])
    te = np.array([(r.stamp_ns - t0) * 1e-9 for r in det])
    series = []
    for k, axis in enumerate('xyz'):
        series.append((f'true {axis}', tt, np.array([r.truth_position[k] for r in all_truth]),
                       '-', k))
    for k, axis in enumerate('xyz'):
        series.append((f'estimated {axis}', te, np.array([r.camera_position[k] for r in det]),
                       'o', k))
    plot(out_dir / 'trajectory.png', series, 'Landing site in the camera frame',
         'time (s)', 'position (m)', size=(820, 460))
    return s


def format_summary(s: dict) -> str:
    """Return a readable table of a replay summary."""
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
    w = max(len(k) for k, _ in rows)
    return '\n'.join(f'{k:<{w}}  {v}' for k, v in rows) + '\n'


# Realtime ---------------------------------------------------------------------------------------

def _ros_type(msgtype: str):
    import importlib
    pkg, _, name = msgtype.split('/')
    return getattr(importlib.import_module(f'{pkg}.msg'), name)


def replay_realtime(bag: str | Path, rate: float = 1.0, loop: bool = False,
                    node: Any = None, spin: Any = None, clock: bool = True) -> int:
    """Publish the bag's messages with their recorded timing; returns messages published.

    Args:
        bag: the rosbag2 folder.
        rate: the speed factor (2 = twice as fast as recorded).
        loop: start over at the end, until shutdown.
        node: an rclpy node to publish from (one is made in the default context otherwise).
        spin: called between messages with the time to wait (seconds), e.g. to spin an
            executor in-process; by default the process sleeps.
        clock: also publish ``/clock`` with the recorded time (for ``use_sim_time``).
    """
    from rclpy.qos import qos_profile_sensor_data
    from rclpy.serialization import deserialize_message
    from rosgraph_msgs.msg import Clock

    if rate <= 0:
        raise ReplayError('--rate must be > 0')
    reader = _open_reader(Path(bag))
    pubs = {}
    clock_pub = node.create_publisher(Clock, '/clock', 10) if clock else None
    sent = 0
    try:
        for c in reader.connections:
            qos = qos_profile_sensor_data if c.msgtype.startswith('sensor_msgs') else 10
            pubs[c.id] = (node.create_publisher(_ros_type(c.msgtype), c.topic, qos),
                          _ros_type(c.msgtype))
        wait = spin or time.sleep
        while True:
            first = None
            start = time.monotonic()
            for conn, timestamp, raw in reader.messages():
                if first is None:
                    first = timestamp
                due = start + (timestamp - first) * 1e-9 / rate
                while (delay := due - time.monotonic()) > 0:
                    wait(min(delay, 0.05))
                if clock_pub is not None:
                    msg = Clock()
                    msg.clock.sec, msg.clock.nanosec = divmod(timestamp, 1_000_000_000)
                    clock_pub.publish(msg)
                pub, cls = pubs[conn.id]
                pub.publish(deserialize_message(bytes(raw), cls))
                sent += 1
            if not loop:
                break
    finally:
        reader.close()
        for pub, _ in pubs.values():
            node.destroy_publisher(pub)
        if clock_pub is not None:
            node.destroy_publisher(clock_pub)
    return sent
