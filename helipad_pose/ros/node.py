"""``helipad_pose_node``: Image + CameraInfo in, the landing site's PoseStamped out.

A thin rclpy layer over :class:`helipad_pose.pipeline.Pipeline`. Topic names are relative, so
they remap. Frames arrive in a one-slot mailbox and a worker thread processes the newest one:
when images come faster than they can be processed, older ones are dropped (and counted)
rather than queued, so latency never builds up.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from dataclasses import dataclass
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped, PoseWithCovarianceStamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.qos_overriding_options import QoSOverridingOptions
from sensor_msgs.msg import CameraInfo, CompressedImage, Image

from ..core.annotate import draw_detection
from ..core.camera import Camera
from ..core.errors import HelipadError, ImageFormatError
from ..core.image import message_to_array, to_gray
from ..core.params import NODE_PARAMS
from ..core.pipeline import Pipeline, PipelineConfig, Result
from .common import declare_parameters, pose_msg, spin_node, stamp_to_seconds


@dataclass
class _Frame:
    msg: Any
    received: float   # monotonic time of receipt


class _Stats:
    """Counters for diagnostics over a sliding window (seconds of wall time)."""

    def __init__(self, window: float = 5.0) -> None:
        self.window = window
        self.inputs: deque[float] = deque()
        self.processed: deque[tuple[float, bool, float]] = deque()  # (t, detected, latency ms)
        self.dropped = 0
        self.rejected = 0
        self.last_rejection = ''
        self.last_detection_wall: float | None = None
        self.started = time.monotonic()
        self.lock = threading.Lock()

    def _trim(self, now: float) -> None:
        while self.inputs and now - self.inputs[0] > self.window:
            self.inputs.popleft()
        while self.processed and now - self.processed[0][0] > self.window:
            self.processed.popleft()

    def add_input(self) -> None:
        with self.lock:
            self.inputs.append(time.monotonic())

    def add_result(self, detected: bool, latency_ms: float) -> None:
        with self.lock:
            now = time.monotonic()
            self.processed.append((now, detected, latency_ms))
            if detected:
                self.last_detection_wall = now

    def snapshot(self) -> dict:
        with self.lock:
            now = time.monotonic()
            self._trim(now)
            span = min(self.window, max(now - self.started, 1e-3))
            lat = [p[2] for p in self.processed]
            det = [p[1] for p in self.processed]
            return {
                'input_hz': len(self.inputs) / span,
                'processed_hz': len(self.processed) / span,
                'detection_ratio': (sum(det) / len(det)) if det else 0.0,
                'latency_ms_median': float(np.median(lat)) if lat else float('nan'),
                'latency_ms_max': float(np.max(lat)) if lat else float('nan'),
                'dropped': self.dropped, 'rejected': self.rejected,
                'last_rejection': self.last_rejection,
                'since_detection_s': (now - self.last_detection_wall)
                if self.last_detection_wall is not None else float('inf'),
                'uptime_s': now - self.started,
            }


class HelipadPoseNode(Node):
    """The landing-pad detector node (see the module docstring and the README)."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('helipad_pose_node', **kwargs)
        values = declare_parameters(self, NODE_PARAMS)
        try:
            config = PipelineConfig.from_values(values)
        except ValueError as err:
            raise HelipadError(f'invalid parameters: {err}') from err
        self._lock = threading.Lock()
        self._pipeline = Pipeline(config)
        self.add_on_set_parameters_callback(self._on_set_parameters)

        depth = int(values['qos_depth'])
        sensor_qos = QoSProfile(reliability=ReliabilityPolicy.BEST_EFFORT,
                                history=HistoryPolicy.KEEP_LAST, depth=depth)
        overrides = QoSOverridingOptions.with_default_policies()
        self._info: dict[tuple[int, int], tuple[Any, Camera | None, str]] = {}
        self.create_subscription(Image, 'image', self._on_image, sensor_qos,
                                 qos_overriding_options=overrides)
        self.create_subscription(CameraInfo, 'camera_info', self._on_camera_info, sensor_qos)
        if values['subscribe_compressed']:
            self.create_subscription(CompressedImage, 'image/compressed', self._on_image,
                                     sensor_qos)
        self.pose_pub = self.create_publisher(PoseStamped, 'landing_pad/pose', 10)
        self.pose_cov_pub = self.create_publisher(PoseWithCovarianceStamped,
                                                  'landing_pad/pose_with_covariance', 10)
        self.camera_pose_pub = self.create_publisher(PoseStamped, 'landing_pad/camera_pose', 10)
        self.debug_pub = self.create_publisher(Image, '~/debug_image', sensor_qos)
        self.diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.create_timer(1.0, self._publish_diagnostics)

        self.stats = _Stats()
        self._mailbox: _Frame | None = None
        self._cv = threading.Condition()
        self._running = True
        self._worker = threading.Thread(target=self._work, name='helipad_pose_worker',
                                        daemon=True)
        self._worker.start()

    # Parameters -----------------------------------------------------------------------------

    def _on_set_parameters(self, params: list) -> SetParametersResult:
        ours = [p for p in params if p.name in NODE_PARAMS]
        if not ours:
            return SetParametersResult(successful=True)  # e.g. use_sim_time: not ours
        values = {name: self.get_parameter(name).value for name in NODE_PARAMS}
        for p in ours:
            values[p.name] = p.value
        try:
            config = PipelineConfig.from_values(values)
        except ValueError as err:
            return SetParametersResult(successful=False, reason=str(err))
        with self._lock:
            self._pipeline = Pipeline(config)
        return SetParametersResult(successful=True)

    @property
    def config(self) -> PipelineConfig:
        """The configuration in force."""
        with self._lock:
            return self._pipeline.config

    # Input ----------------------------------------------------------------------------------

    def _on_camera_info(self, msg: CameraInfo) -> None:
        key = (int(msg.width), int(msg.height))
        prev = self._info.get(key)
        if prev is not None and _same_info(prev[0], msg):
            return
        try:
            self._info[key] = (msg, Camera.from_camera_info(msg), '')
        except HelipadError as err:
            self._info[key] = (msg, None, f'invalid camera_info: {err}')
            self._reject(f'invalid camera_info: {err}')

    def _on_image(self, msg: Any) -> None:
        self.stats.add_input()
        with self._cv:
            if self._mailbox is not None:
                self.stats.dropped += 1
            self._mailbox = _Frame(msg, time.monotonic())
            self._cv.notify()

    def _reject(self, reason: str) -> None:
        with self.stats.lock:
            self.stats.rejected += 1
            self.stats.last_rejection = reason
        self.get_logger().warning(f'frame rejected: {reason}', throttle_duration_sec=2.0)

    # Processing -----------------------------------------------------------------------------

    def _work(self) -> None:
        while True:
            with self._cv:
                while self._running and self._mailbox is None:
                    self._cv.wait(timeout=0.5)
                if not self._running:
                    return
                frame, self._mailbox = self._mailbox, None
            try:
                self._process(frame)
            except HelipadError as err:
                self._reject(str(err))
            except Exception as err:  # noqa: BLE001 - a bad frame must not kill the worker
                self._reject(f'internal error: {type(err).__name__}: {err}')
                self.get_logger().error(f'unexpected error on a frame: {err!r}',
                                        throttle_duration_sec=5.0)

    def _process(self, frame: _Frame) -> None:
        msg = frame.msg
        image, encoding = message_to_array(msg)
        size = (int(image.shape[1]), int(image.shape[0]))
        entry = self._info.get(size)
        if entry is None:
            if self._info:
                sizes = ', '.join(f'{w}x{h}' for w, h in self._info)
                raise ImageFormatError(f'no camera_info for a {size[0]}x{size[1]} image '
                                       f'(have {sizes})')
            raise ImageFormatError('no camera_info received yet')
        _, camera, problem = entry
        if camera is None:
            raise ImageFormatError(problem)
        with self._lock:
            pipeline = self._pipeline
        stamp = stamp_to_seconds(msg.header.stamp)
        result = pipeline.process(image, camera, stamp, encoding)
        latency_ms = (time.monotonic() - frame.received) * 1e3
        if result is None:
            with self.stats.lock:
                self.stats.last_rejection = pipeline.last_rejection
            self.stats.add_result(False, latency_ms)
            return
        self._publish(msg.header, result, pipeline.config)
        self.stats.add_result(True, (time.monotonic() - frame.received) * 1e3)
        if self.debug_pub.get_subscription_count() > 0:
            self._publish_debug(msg.header, image, encoding, result, camera, pipeline.config)

    def _publish(self, header: Any, result: Result, config: PipelineConfig) -> None:
        det = result.detection
        vehicle = PoseStamped()
        vehicle.header.stamp = header.stamp
        vehicle.header.frame_id = config.vehicle_frame
        vehicle.pose = pose_msg(result.vehicle_rotation, result.vehicle_position)
        with_cov = PoseWithCovarianceStamped()
        with_cov.header = vehicle.header
        with_cov.pose.pose = vehicle.pose
        with_cov.pose.covariance = [float(v) for v in result.vehicle_covariance.ravel()]
        cam = PoseStamped()
        cam.header.stamp = header.stamp
        cam.header.frame_id = header.frame_id
        cam.pose = pose_msg(det.rotation, det.position)
        self.pose_pub.publish(vehicle)
        self.pose_cov_pub.publish(with_cov)
        self.camera_pose_pub.publish(cam)

    def _publish_debug(self, header, image, encoding, result, camera, config) -> None:
        if encoding in ('bgr8', None) and image.ndim == 3 and image.shape[2] == 3:
            base = image
        else:
            base = np.clip(to_gray(image, encoding), 0, 255).astype(np.uint8)
        out = draw_detection(base, result.detection, camera, config.marker)
        msg = Image()
        msg.header = header
        msg.height, msg.width = out.shape[:2]
        msg.encoding = 'bgr8'
        msg.step = out.shape[1] * 3
        msg.data = np.ascontiguousarray(out).tobytes()
        self.debug_pub.publish(msg)

    # Diagnostics ----------------------------------------------------------------------------

    def _publish_diagnostics(self) -> None:
        s = self.stats.snapshot()
        config = self.config
        status = DiagnosticStatus()
        status.name = f'{self.get_name()}: landing pad detector'
        status.hardware_id = 'camera'
        level, message = DiagnosticStatus.OK, 'detecting'
        infos = list(self._info.values())
        if s['input_hz'] == 0:
            level, message = DiagnosticStatus.WARN, 'no images received'
        elif not infos:
            level, message = DiagnosticStatus.ERROR, 'no camera_info received'
        elif not any(c for _, c, _ in infos):
            level, message = DiagnosticStatus.ERROR, 'camera_info invalid'
        elif 'camera_info' in s['last_rejection'] and s['processed_hz'] == 0:
            level, message = DiagnosticStatus.ERROR, s['last_rejection']
        elif s['since_detection_s'] > config.no_detection_warn_s:
            level = DiagnosticStatus.WARN
            message = (f'no detection for {s["since_detection_s"]:.1f} s'
                       if np.isfinite(s['since_detection_s']) else 'no detection yet')
        status.level = level
        status.message = message
        status.values = [KeyValue(key=k, value=v) for k, v in (
            ('input rate (Hz)', f'{s["input_hz"]:.2f}'),
            ('processed rate (Hz)', f'{s["processed_hz"]:.2f}'),
            ('detection ratio', f'{s["detection_ratio"]:.3f}'),
            ('processing latency median (ms)', f'{s["latency_ms_median"]:.2f}'),
            ('processing latency max (ms)', f'{s["latency_ms_max"]:.2f}'),
            ('dropped frames', str(s['dropped'])),
            ('rejected frames', str(s['rejected'])),
            ('last rejection', s['last_rejection']),
            ('time since detection (s)', f'{s["since_detection_s"]:.2f}'),
            ('method', config.method),
            ('vehicle frame', config.vehicle_frame),
        )]
        arr = DiagnosticArray()
        arr.header.stamp = self.get_clock().now().to_msg()
        arr.status = [status]
        self.diag_pub.publish(arr)

    def destroy_node(self) -> None:
        with self._cv:
            self._running = False
            self._cv.notify_all()
        if self._worker.is_alive():
            self._worker.join(timeout=2.0)
        super().destroy_node()


def _same_info(a: Any, b: Any) -> bool:
    return (list(a.k) == list(b.k) and list(a.d) == list(b.d)
            and a.distortion_model == b.distortion_model)


def main(args: list[str] | None = None) -> None:
    """Entry point of ``ros2 run helipad_pose helipad_pose_node``."""
    spin_node(HelipadPoseNode, 'helipad_pose_node', args)


if __name__ == '__main__':
    main()
