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
from dataclasses import dataclass
from pathlib import Path
import sys
import time
from typing import Any, Iterator

import numpy as np

from .decoding import decode_checked
from .replay_motion import write_motion_report
from .replay_outputs import OUTPUT_TOPICS, OutputBag, write_csv, write_report
from .replay_results import Estimate, FrameResult, Rejection, ReplayResult, Truth
from ..core.camera import Camera
from ..core.camera_info import CameraInfoStore
from ..core.errors import HelipadError, ImageFormatError
from ..core.frames import matrix_from_quaternion
from ..core.image import message_to_array
from ..core.pad_twist import PadTwistEstimator, TwistConfig
from ..core.params import NODE_PARAMS, unknown_names
from ..core.pipeline import Pipeline, PipelineConfig
from ..core.yamlfile import load_yaml_file, YamlFileError
from ..ros import bags
from ..ros.stamps import stamp_to_ns


COMPRESSED_TYPE = 'sensor_msgs/msg/CompressedImage'
IMAGE_TYPES = ('sensor_msgs/msg/Image', COMPRESSED_TYPE)
INFO_TYPE = 'sensor_msgs/msg/CameraInfo'
TRUTH_TYPE = 'geometry_msgs/msg/PoseStamped'
TWIST_TYPE = 'geometry_msgs/msg/TwistStamped'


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


# The replay -------------------------------------------------------------------------------

@dataclass(frozen=True)
class _Topics:
    image: str
    info: str | None
    truth: str | None
    twist: str | None = None      # the true twist (TwistStamped), where a bag has one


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
        twist = PadTwistEstimator(TwistConfig.from_values(params or {}))
    except ValueError as err:
        raise ReplayError(f'invalid parameters: {err}') from None
    fallback = Camera.from_yaml(camera_info) if camera_info else None
    out_dir = _output_dir(Path(out_dir))
    with bags.open_reader(bag) as reader:
        topics = _pick_topics(reader, bag, image_topic, truth_topic, fallback is not None)
        with _output_bag(out_dir / 'replay_bag', reader, write_bag) as writer:
            result = _replay(reader, topics, Pipeline(config), twist, fallback, writer,
                             progress)
    result.out_dir = out_dir
    write_csv(result, out_dir / 'frames.csv')
    if topics.truth is not None:
        write_report(result, out_dir)
        if topics.twist is not None:
            write_motion_report(result, config.extrinsics, out_dir)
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
    return _Topics(image, info, pick(truth_topic, (TRUTH_TYPE,), 'truth'),
                   pick(None, (TWIST_TYPE,), 'truth twist'))


@contextlib.contextmanager
def _output_bag(path: Path, reader: Any, enabled: bool) -> Iterator['OutputBag | None']:
    if not enabled:
        yield None
        return
    if path.exists() and not path.is_dir():
        raise ReplayError(f'{path} exists and is not a bag folder')
    out = OutputBag(path, reader)
    try:
        yield out
    finally:
        out.close()


def _replay(reader: Any, topics: _Topics, pipeline: Pipeline, twist: PadTwistEstimator,
            fallback: Camera | None, writer: 'OutputBag | None',
            progress: bool) -> ReplayResult:
    """Return every message in time order: copied, and images processed as they come.

    Each pose also goes to ``twist``, as the node's go to its ``landing_pad/twist``.
    """
    result = ReplayResult(image_topic=topics.image, truth_topic=topics.truth)
    truths: dict[int, Truth | Rejection] = {}
    true_twists: dict[int, tuple[np.ndarray, np.ndarray]] = {}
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
        elif conn.topic == topics.twist:
            _read_truth_twist(reader, conn, raw, true_twists, result.skipped)
        elif conn.topic == topics.info:
            _read_camera_info(reader, conn, raw, cameras, result.skipped)
        elif conn.topic == topics.image:
            frame, msg = _process_image(reader, conn, timestamp, raw, pipeline, cameras,
                                        fallback)
            if frame.estimate is not None:
                e = frame.estimate
                frame.twist = twist.add(frame.stamp_ns * 1e-9, e.vehicle_position,
                                        e.vehicle_rotation, e.vehicle_covariance)
                if writer is not None:
                    writer.poses(timestamp, msg.header, e, pipeline.config, frame.twist)
            result.frames.append(frame)
            if progress:
                _progress(len(result.frames), n_images, t_start)
    for frame in result.frames:
        truth = truths.get(frame.stamp_ns)
        if isinstance(truth, Truth):
            frame.truth = truth
        elif truth is not None:
            frame.truth_rejection = truth
        frame.truth_twist = true_twists.get(frame.stamp_ns)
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


def _read_truth_twist(reader: Any, conn: Any, raw: bytes, twists: dict, skipped: list) -> None:
    try:
        m = _deserialize(reader, conn, raw)
    except _Undecodable as err:
        skipped.append(Rejection('truth', str(err)))
        return
    v, w = m.twist.linear, m.twist.angular
    values = np.array([v.x, v.y, v.z, w.x, w.y, w.z], float)
    if np.all(np.isfinite(values)):
        twists[stamp_to_ns(m.header.stamp)] = (values[:3], values[3:])
    else:
        skipped.append(Rejection('truth', f'{conn.topic}: a twist that is not finite'))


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
