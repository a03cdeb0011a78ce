# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""``helipad-pose replay BAG``: run a recorded bag through the node's pipeline, offline.

Reads the bag (:mod:`.bags`: MCAP or sqlite3, rosbag2 versions 8 and 9, or a bare ``.mcap``),
processes every image with the same :class:`~helipad_pose.core.pipeline.Pipeline` and
parameters as the node, and writes an output bag (the input plus the node's pose topics), a CSV
of per-frame results, and, when the bag has a ground-truth topic, an evaluation report with
plots (:mod:`helipad_pose.core.evaluation`).

One bad message is one row (an image that does not decode, declares 40000x40000 pixels, has no
calibration, ...) or one skipped message (a camera_info or ground truth that cannot be used),
never the end of the replay. Only what makes the whole replay impossible raises
:class:`ReplayError` (or :class:`~.bags.BagError`). Publishing a bag onto the ROS graph with its
recorded timing is :mod:`helipad_pose.ros.player`.
"""

from __future__ import annotations

import contextlib
import csv
from dataclasses import dataclass, field
import json
import math
from pathlib import Path
import shutil
import sys
import time
from typing import Any, Iterator

import numpy as np

from .decoding import decode_checked
from ..core.camera import Camera
from ..core.camera_info import CameraInfoStore
from ..core.errors import HelipadError, ImageFormatError
from ..core.evaluation import (orientation_error_deg, percentile, position_error,
                               relative_position_error, view_tilt_deg)
from ..core.frames import matrix_from_quaternion, PoseFields, quaternion_from_matrix
from ..core.image import message_to_array
from ..core.params import NODE_PARAMS, unknown_names
from ..core.pipeline import Pipeline, PipelineConfig, Result
from ..core.yamlfile import load_yaml_file, YamlFileError
from ..ros import bags
from ..ros.stamps import stamp_to_ns


COMPRESSED_TYPE = 'sensor_msgs/msg/CompressedImage'
IMAGE_TYPES = ('sensor_msgs/msg/Image', COMPRESSED_TYPE)
INFO_TYPE = 'sensor_msgs/msg/CameraInfo'
TRUTH_TYPE = 'geometry_msgs/msg/PoseStamped'
POSE_TOPIC = '/landing_pad/pose'
POSE_COV_TOPIC = '/landing_pad/pose_with_covariance'
CAMERA_POSE_TOPIC = '/landing_pad/camera_pose'
OUTPUT_TOPICS = (POSE_TOPIC, POSE_COV_TOPIC, CAMERA_POSE_TOPIC)


class ReplayError(HelipadError):
    """A replay cannot be done (bad parameters, output folder, missing topics or calibration)."""


# Parameters -----------------------------------------------------------------------------------

def load_params_file(path: str | Path | None, node_name: str = 'helipad_pose_node') -> dict:
    """Read the node's parameters from a ROS 2 ``--params-file`` YAML.

    The ``/**`` section, then the node's own (``helipad_pose_node`` or ``/helipad_pose_node``),
    as ``ros2 run`` applies them.

    Nested mappings are dotted names (``marker: {height: 4.0}`` is ``marker.height``), as in
    ROS 2. A ``/**`` section may also hold the bridge's parameters (one file for both
    executables): those are skipped here; a name neither executable declares is an error.

    Raises:
        ReplayError: an unreadable or binary file, invalid YAML, a layout that is not
            ``{node: {ros__parameters: {name: value}}}``, or unknown names.
    """
    if path is None:
        return {}
    try:
        data = load_yaml_file(path)
    except YamlFileError as err:
        raise ReplayError(f'parameters file: {err}') from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ReplayError(f'parameters file {path}: expected node names mapping to '
                          f'ros__parameters, got a {type(data).__name__}')
    out: dict = {}
    for key in ('/**', node_name, '/' + node_name):
        if key not in data:
            continue
        section = data[key]
        params = section.get('ros__parameters') if isinstance(section, dict) else None
        if not isinstance(params, dict):
            raise ReplayError(f'parameters file {path}: {key}: ros__parameters must map names '
                              f'to values, got {type(params).__name__}')
        out.update(_flatten(params))
    unknown = unknown_names(out)
    if unknown:
        raise ReplayError(f'{path}: unknown parameters {", ".join(unknown)}')
    return {k: v for k, v in out.items() if k in NODE_PARAMS}


def _flatten(params: dict, prefix: str = '') -> dict:
    out: dict = {}
    for name, value in params.items():
        if isinstance(value, dict):
            out.update(_flatten(value, f'{prefix}{name}.'))
        else:
            out[f'{prefix}{name}'] = value
    return out


# Results --------------------------------------------------------------------------------------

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


# The replay -------------------------------------------------------------------------------

@dataclass(frozen=True)
class _Topics:
    image: str
    info: str | None
    truth: str | None


def replay_offline(bag: str | Path, out_dir: str | Path, params: dict | None = None,
                   camera_info: str | Path | None = None, image_topic: str | None = None,
                   truth_topic: str | None = None, progress: bool = True,
                   write_bag: bool = True) -> ReplayResult:
    """Process every image of ``bag`` and write the outputs into ``out_dir``.

    Raises:
        ReplayError, BagError: bad parameters or output folder, a missing/damaged bag, missing
            topics, no calibration at all.
    """
    bag = Path(bag)
    try:
        config = PipelineConfig.from_values(params or {})
    except ValueError as err:
        raise ReplayError(f'invalid parameters: {err}') from None
    fallback = Camera.from_yaml(camera_info) if camera_info else None
    out_dir = _output_dir(Path(out_dir))
    with bags.open_reader(bag) as reader:
        topics = _pick_topics(reader, bag, image_topic, truth_topic, fallback is not None)
        with _output_bag(out_dir / 'replay_bag', reader, write_bag) as writer:
            result = _replay(reader, topics, Pipeline(config), fallback, writer, progress)
    result.out_dir = out_dir
    _write_csv(result, out_dir / 'frames.csv')
    if topics.truth is not None:
        write_report(result, out_dir)
    return result


def _output_dir(path: Path) -> Path:
    if path.exists() and not path.is_dir():
        raise ReplayError(f'--out {path}: exists and is not a folder')
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise ReplayError(f'--out {path}: cannot create it ({err.strerror})') from None
    return path


def _pick_topics(reader: Any, bag: Path, image_topic: str | None, truth_topic: str | None,
                 have_fallback: bool) -> _Topics:
    topics = {c.topic: c.msgtype for c in reader.connections}

    def pick(wanted: str | None, types: tuple[str, ...], what: str) -> str | None:
        if wanted:
            if wanted not in topics:
                raise ReplayError(f'{what} topic {wanted} not in the bag '
                                  f'(has {", ".join(topics) or "no topics"})')
            if topics[wanted] not in types:
                raise ReplayError(f'{what} topic {wanted} is {topics[wanted]}, not '
                                  f'{" or ".join(types)}')
            return wanted
        found = [t for t, ty in topics.items() if ty in types and t not in OUTPUT_TOPICS]
        return found[0] if found else None

    image = pick(image_topic, IMAGE_TYPES, 'image')
    if image is None:
        raise ReplayError(f'{bag} has no sensor_msgs/Image or CompressedImage topic')
    info = pick(None, (INFO_TYPE,), 'camera_info')
    if info is None and not have_fallback:
        raise ReplayError(f'{bag} has no camera_info topic; pass --camera-info CAMERA.yaml')
    # An earlier replay's output is not ground truth (pick() skips OUTPUT_TOPICS).
    return _Topics(image, info, pick(truth_topic, (TRUTH_TYPE,), 'truth'))


@contextlib.contextmanager
def _output_bag(path: Path, reader: Any, enabled: bool) -> Iterator['_OutputBag | None']:
    if not enabled:
        yield None
        return
    out = _OutputBag(path, reader)
    try:
        yield out
    finally:
        out.close()


def _replay(reader: Any, topics: _Topics, pipeline: Pipeline, fallback: Camera | None,
            writer: '_OutputBag | None', progress: bool) -> ReplayResult:
    """Return every message in time order: copied, and images processed as they come."""
    result = ReplayResult(image_topic=topics.image, truth_topic=topics.truth)
    truths: dict[int, Truth | Rejection] = {}
    # The node's pairing: the camera_info of the image's stamp, else the latest of its size
    # (roi, binning and the rectified switch honoured alike).
    cameras = CameraInfoStore(rectified=pipeline.config.rectified)
    n_images = sum(c.msgcount for c in reader.connections if c.topic == topics.image)
    t_start = time.monotonic()
    for conn, timestamp, raw in bags.messages(reader):
        if writer is not None:
            writer.copy(conn, timestamp, raw)
        if conn.topic == topics.truth:
            _read_truth(reader, conn, raw, truths, result.skipped)
        elif conn.topic == topics.info:
            _read_camera_info(reader, conn, raw, cameras, result.skipped)
        elif conn.topic == topics.image:
            frame, msg = _process_image(reader, conn, timestamp, raw, pipeline, cameras,
                                        fallback)
            if frame.estimate is not None and writer is not None:
                writer.poses(timestamp, msg.header, frame.estimate, pipeline.config)
            result.frames.append(frame)
            if progress:
                _progress(len(result.frames), n_images, t_start)
    for frame in result.frames:
        truth = truths.get(frame.stamp_ns)
        if isinstance(truth, Truth):
            frame.truth = truth
        elif truth is not None:
            frame.truth_rejection = truth
    return result


def _deserialize(reader: Any, conn: Any, raw: bytes) -> Any:
    try:
        return reader.deserialize(raw, conn.msgtype)
    except Exception as err:  # rosbags raises struct/index/value errors for damaged CDR
        raise _Undecodable(f'{conn.topic}: {conn.msgtype} data does not deserialise '
                           f'({type(err).__name__})') from None


class _Undecodable(HelipadError):
    pass


def _read_truth(reader: Any, conn: Any, raw: bytes, truths: dict, skipped: list) -> None:
    try:
        m = _deserialize(reader, conn, raw)
    except _Undecodable as err:
        skipped.append(Rejection('truth', str(err)))
        return
    stamp = stamp_to_ns(m.header.stamp)
    p, o = m.pose.position, m.pose.orientation
    position = np.array([p.x, p.y, p.z], float)
    try:
        if not np.all(np.isfinite(position)):
            raise HelipadError(f'position {tuple(position)} is not finite')
        truths[stamp] = Truth(position, matrix_from_quaternion([o.x, o.y, o.z, o.w]))
    except HelipadError as err:
        truths[stamp] = Rejection('truth', f'{conn.topic} at {stamp} ns: {err}')


def _read_camera_info(reader: Any, conn: Any, raw: bytes, cameras: CameraInfoStore,
                      skipped: list) -> None:
    try:
        m = _deserialize(reader, conn, raw)
    except _Undecodable as err:
        skipped.append(Rejection('camera_info', str(err)))
        return
    calibration, _ = cameras.add(m, stamp_to_ns(m.header.stamp))
    if calibration.problem:
        # The frames it would have calibrated are rejected for want of a calibration.
        skipped.append(Rejection('camera_info', calibration.problem))


def _process_image(reader: Any, conn: Any, timestamp: int, raw: bytes, pipeline: Pipeline,
                   cameras: CameraInfoStore, fallback: Camera | None,
                   ) -> tuple[FrameResult, Any]:
    """Return one image message -> its row (and the message, for the output poses' header)."""
    try:
        msg = _deserialize(reader, conn, raw)
    except _Undecodable as err:  # no header: the row carries the bag's receive time
        return FrameResult(timestamp, rejection=Rejection('message', str(err))), None
    frame = FrameResult(stamp_to_ns(msg.header.stamp))
    try:
        if conn.msgtype == COMPRESSED_TYPE:
            image, encoding = decode_checked(lambda: message_to_array(msg), 'image')
        else:
            # A raw image is a view of the message's buffer: no C decoder runs, so there is
            # nothing on fd 2 to capture (a temporary file and four dup2 calls a frame).
            image, encoding = message_to_array(msg)
    except ImageFormatError as err:
        frame.rejection = Rejection('image', str(err))
        return frame, msg
    try:
        camera = cameras.lookup(frame.stamp_ns, image.shape[1], image.shape[0])
    except ImageFormatError as err:
        if fallback is None:
            frame.rejection = Rejection('calibration', str(err))
            return frame, msg
        camera = fallback
    try:
        outcome = pipeline.process(image, camera, frame.stamp_ns * 1e-9, encoding)
    except HelipadError as err:
        frame.rejection = Rejection('detection', str(err))
        return frame, msg
    frame.elapsed_ms = outcome.elapsed_ms
    if outcome.result is None:
        frame.rejection = Rejection('detection', outcome.rejection)
    else:
        frame.estimate = Estimate.from_result(outcome.result)
    return frame, msg


def _progress(done: int, total: int, t0: float) -> None:
    if done % 10 and done != total:
        return
    width = 30
    frac = done / max(total, 1)
    bar = '#' * int(frac * width) + '-' * (width - int(frac * width))
    rate = done / max(time.monotonic() - t0, 1e-9)
    end = '\n' if done >= total else ''
    print(f'\r  [{bar}] {done}/{total} frames  {rate:5.1f} fps', end=end, file=sys.stderr,
          flush=True)


class _OutputBag:
    """The input bag's messages plus the node's pose topics (MCAP, rosbag2 version 9)."""

    def __init__(self, path: Path, reader: Any) -> None:
        if path.is_dir():
            shutil.rmtree(path)
        elif path.exists():
            raise ReplayError(f'{path} exists and is not a bag folder')
        self.bag = bags.BagWriter(path)
        try:
            self.conns = {c.id: self.bag.add_like(c, reader) for c in reader.connections
                          if c.topic not in OUTPUT_TOPICS}
            T = 'geometry_msgs/msg/'
            self.pose = self.bag.add(POSE_TOPIC, T + 'PoseStamped')
            self.cov = self.bag.add(POSE_COV_TOPIC, T + 'PoseWithCovarianceStamped')
            self.cam = self.bag.add(CAMERA_POSE_TOPIC, T + 'PoseStamped')
        except Exception:
            self.bag.close()
            raise

    def copy(self, conn: Any, timestamp: int, raw: bytes) -> None:
        out = self.conns.get(conn.id)
        if out is not None:
            self.bag.write_raw(out, timestamp, raw)

    def poses(self, timestamp: int, header: Any, est: Estimate, config: PipelineConfig) -> None:
        """Write the node's three pose messages for one frame, stamped like its image."""
        stamp = stamp_to_ns(header.stamp)
        vehicle = bags.header(stamp, config.vehicle_frame)
        fields = PoseFields.from_matrix(est.vehicle_rotation, est.vehicle_position)
        self.bag.write(self.pose, timestamp, bags.pose_stamped(vehicle, fields))
        self.bag.write(self.cov, timestamp, bags.pose_with_covariance_stamped(
            vehicle, fields, est.vehicle_covariance))
        self.bag.write(self.cam, timestamp, bags.pose_stamped(
            bags.header(stamp, header.frame_id),
            PoseFields.from_matrix(est.camera_rotation, est.camera_position)))

    def close(self) -> None:
        self.bag.close()


# Reporting ------------------------------------------------------------------------------------

CSV_COLUMNS = ['stamp_ns', 'detected', 'elapsed_ms', 'rms_px', 'cam_x', 'cam_y', 'cam_z',
               'veh_x', 'veh_y', 'veh_z', 'veh_qx', 'veh_qy', 'veh_qz', 'veh_qw', 'true_x',
               'true_y', 'true_z', 'position_error_m', 'orientation_error_deg', 'rejection',
               'truth_rejection']


def _write_csv(result: ReplayResult, path: Path) -> None:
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
