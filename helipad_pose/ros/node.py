# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""``helipad_pose_node``: Image + CameraInfo in, the landing site's PoseStamped out.

A thin rclpy layer over :class:`helipad_pose.pipeline.Pipeline`. Topic names are relative, so
they remap. Frames arrive in a one-slot mailbox and a worker thread processes the newest one:
when images come faster than they can be processed, older ones are dropped (and counted)
rather than queued, so latency never builds up.

Before a frame enters the mailbox, its stamp is corrected by ``stamp_offset_s`` (a camera on a
clock of its own) and its lag behind the node's clock recorded, and a frame that repeats a
recent picture (a frozen driver) is refused: it is no new measurement.
"""

from __future__ import annotations

from dataclasses import dataclass
import functools
import threading
import time
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped, PoseWithCovarianceStamped, QuaternionStamped
import numpy as np
from rcl_interfaces.msg import SetParametersResult
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.qos_overriding_options import QoSOverridingOptions
from sensor_msgs.msg import CameraInfo, CompressedImage, Image
from visualization_msgs.msg import MarkerArray

from .common import declare_parameters, pose_msg, spin_node, updated_values
from .markers import landing_markers
from .raw_image import read_image
from .stamps import ns_to_stamp, stamp_to_ns
from .stats import clock_refusal, MIN_LAG_FRAMES, NodeStats, STAMP_AHEAD_S
from .twist_publisher import TwistPublisher
from ..core.annotate import draw_detection
from ..core.camera_info import CameraInfoStore
from ..core.camera_orientation import OrientationHistory
from ..core.errors import HelipadError, ImageFormatError
from ..core.image import message_to_array, to_gray
from ..core.pad_twist import TwistConfig
from ..core.params import NODE_PARAMS
from ..core.pipeline import Pipeline, PipelineConfig, Result
from ..core.repeats import RepeatedFrames


#: Diagnostics warn when more than this share of the frames expected from the stamps is lost
#: before the node (over the diagnostics window, once at least 10 frames were expected).
LOSS_WARN_RATIO = 0.2


#: Node parameters that act on a frame before the pipeline (not part of PipelineConfig).
INPUT_PARAMS = ('stamp_offset_s', 'max_stamp_lag_s', 'reject_repeated_frames')


@dataclass
class _Frame:
    msg: Any
    received: float   # monotonic time of receipt
    stamp_ns: int     # the image's stamp, corrected by stamp_offset_s


class HelipadPoseNode(Node):
    """The landing-pad detector node (see the module docstring and the README)."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('helipad_pose_node', **kwargs)
        values = declare_parameters(self, NODE_PARAMS)
        try:
            config = PipelineConfig.from_values(values)
            twist_config = TwistConfig.from_values(values)
        except ValueError as err:
            raise HelipadError(f'invalid parameters: {err}') from err
        self._lock = threading.Lock()
        self._pipeline = Pipeline(config)
        self._publish_markers = bool(values['publish_markers'])
        self._input = {k: values[k] for k in INPUT_PARAMS}   # replaced whole on a change
        self._repeats = RepeatedFrames()
        self.add_on_set_parameters_callback(self._on_set_parameters)

        depth = int(values['qos_depth'])
        sensor_qos = QoSProfile(reliability=ReliabilityPolicy.BEST_EFFORT,
                                history=HistoryPolicy.KEEP_LAST, depth=depth)
        self.stats = NodeStats(expected_rate_hz=float(values['expected_rate_hz']))
        # The store has its own lock: the executor thread adds camera_info messages while the
        # worker pairs images with them (iterating a plain dict there raced with inserts).
        self._infos = CameraInfoStore(rectified=config.rectified)
        # Every subscription's QoS can be overridden (qos_overrides.<topic>.subscription.*),
        # e.g. reliable delivery from a reliable camera driver; see the README.
        # Images are taken serialised and read by ros.raw_image, the pixels left in the buffer.
        events = SubscriptionEventCallbacks(message_lost=self._on_message_lost)
        self.create_subscription(Image, 'image', functools.partial(self._on_serialized, False),
                                 sensor_qos, qos_overriding_options=_overridable(),
                                 event_callbacks=events, raw=True)
        self.create_subscription(CameraInfo, 'camera_info', self._on_camera_info, sensor_qos,
                                 qos_overriding_options=_overridable())
        if values['subscribe_compressed']:
            self.create_subscription(CompressedImage, 'image/compressed',
                                     functools.partial(self._on_serialized, True), sensor_qos,
                                     qos_overriding_options=_overridable(),
                                     event_callbacks=events, raw=True)
        self.pose_pub = self.create_publisher(PoseStamped, 'landing_pad/pose', 10)
        self.pose_cov_pub = self.create_publisher(PoseWithCovarianceStamped,
                                                  'landing_pad/pose_with_covariance', 10)
        self.camera_pose_pub = self.create_publisher(PoseStamped, 'landing_pad/camera_pose', 10)
        self.markers_pub = self.create_publisher(MarkerArray, 'landing_pad/markers', 10)
        self.twist = TwistPublisher(self, twist_config)
        # A gimbal's attitude per image (camera.gimbal): the reports, looked up by image stamp.
        self._orientations: OrientationHistory | None = None
        if values['camera.gimbal']:
            self._orientations = OrientationHistory(float(values['camera.gimbal_max_offset_s']))
            self.create_subscription(QuaternionStamped, 'camera_orientation',
                                     self._on_orientation, 50)
        self.debug_pub = self.create_publisher(Image, '~/debug_image', sensor_qos)
        self.diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.create_timer(1.0, self._publish_diagnostics)

        self._mailbox: _Frame | None = None
        self._cv = threading.Condition()
        self._running = True
        self._worker = threading.Thread(target=self._work, name='helipad_pose_worker',
                                        daemon=True)
        self._worker.start()

    # Parameters -----------------------------------------------------------------------------

    def _on_set_parameters(self, params: list) -> SetParametersResult:
        current = {name: self.get_parameter(name).value for name in NODE_PARAMS}
        values = updated_values(NODE_PARAMS, current, params)
        if values is None:
            return SetParametersResult(successful=True)   # e.g. use_sim_time: not ours
        try:
            config = PipelineConfig.from_values(values)
            twist_config = TwistConfig.from_values(values)
        except ValueError as err:
            return SetParametersResult(successful=False, reason=str(err))
        with self._lock:
            self._pipeline = Pipeline(config)
            self._publish_markers = bool(values['publish_markers'])
        # New extrinsics or a new frame make the window's poses another frame's.
        self.twist.configure(twist_config)
        self._input = {k: values[k] for k in INPUT_PARAMS}
        self._infos.set_rectified(config.rectified)
        if self._orientations is not None:
            self._orientations.max_offset_s = float(values['camera.gimbal_max_offset_s'])
        return SetParametersResult(successful=True)

    @property
    def config(self) -> PipelineConfig:
        """Return the configuration in force."""
        with self._lock:
            return self._pipeline.config

    # Input ----------------------------------------------------------------------------------

    def _on_camera_info(self, msg: CameraInfo) -> None:
        calibration, new = self._infos.add(msg, stamp_to_ns(msg.header.stamp))
        if new and calibration.problem:
            self._reject(calibration.problem, 'calibration')

    def _on_orientation(self, msg: QuaternionStamped) -> None:
        q = msg.quaternion
        try:
            self._orientations.add(stamp_to_ns(msg.header.stamp), (q.x, q.y, q.z, q.w))
        except HelipadError as err:
            self._reject(f'camera_orientation: {err}', 'calibration')

    def _on_serialized(self, compressed: bool, raw: bytes) -> None:
        try:
            msg = read_image(raw, compressed)
        except Exception as err:  # noqa: BLE001 - rclpy's deserialiser raises several types
            text = str(err).strip().splitlines()
            self._reject(f'image message does not deserialise: '
                         f'{text[0] if text else type(err).__name__}')
            return
        self._on_image(msg)

    def _on_image(self, msg: Any) -> None:
        settings = self._input
        raw_ns = stamp_to_ns(msg.header.stamp)
        stamp_ns = raw_ns + int(round(settings['stamp_offset_s'] * 1e9))
        now_ns = self.get_clock().now().nanoseconds
        self.stats.add_input(raw_ns, (now_ns - stamp_ns) * 1e-9 if now_ns > 0 else None)
        if now_ns > 0:
            why, fault = clock_refusal(self.stats.median_lag_s(), (stamp_ns - now_ns) * 1e-9,
                                       settings['max_stamp_lag_s'])
            if why:
                # The first frames of every stream wait for the clock: no fault to warn of.
                (self._reject if fault else self.stats.add_rejection)(why)
                return
        if settings['reject_repeated_frames']:
            shape = (getattr(msg, 'width', 0), getattr(msg, 'height', 0),
                     getattr(msg, 'encoding', getattr(msg, 'format', '')))
            first = self._repeats.check(msg.data, raw_ns, shape)
            if first is not None:
                self.stats.add_repeat(raw_ns, first)
                self._reject(f'repeated image: the pixels of the frame stamped '
                             f'{first * 1e-9:.3f} s again (a frozen camera driver?); not a '
                             'new measurement')
                return
        with self._cv:
            dropped = self._mailbox is not None
            self._mailbox = _Frame(msg, time.monotonic(), stamp_ns)
            self._cv.notify()
        # Counted outside the mailbox lock, under the stats lock like every other counter
        # (the diagnostics timer reads them all in one snapshot under that lock).
        if dropped:
            self.stats.add_drop()

    def _on_message_lost(self, status: Any) -> None:
        self.stats.add_lost_in_dds(int(status.total_count_change))

    def _reject(self, reason: str, kind: str = 'image') -> None:
        self.stats.add_rejection(reason, kind)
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
                if not self.context.ok():
                    return      # shut down under it (SIGINT): nowhere to publish any more
                self._reject(f'internal error: {type(err).__name__}: {err}')
                self.get_logger().error(f'unexpected error on a frame: {err!r}',
                                        throttle_duration_sec=5.0)

    def _process(self, frame: _Frame) -> None:
        msg = frame.msg
        image, encoding = message_to_array(msg)
        try:
            # The driver stamps its camera_info with its own clock, as the image.
            camera = self._infos.lookup(stamp_to_ns(msg.header.stamp), int(image.shape[1]),
                                        int(image.shape[0]))
        except ImageFormatError as err:
            self._reject(str(err), 'calibration')
            return
        with self._lock:
            pipeline = self._pipeline
        extrinsics = None
        if self._orientations is not None:
            try:
                extrinsics = self._orientations.extrinsics(
                    frame.stamp_ns, pipeline.config.extrinsics.translation)
            except HelipadError as err:
                self._reject(str(err), 'calibration')
                return
        outcome = pipeline.process(image, camera, frame.stamp_ns * 1e-9, encoding, extrinsics)
        result = outcome.result
        if result is not None:
            header = type(msg.header)(frame_id=msg.header.frame_id)
            header.stamp.sec, header.stamp.nanosec = ns_to_stamp(frame.stamp_ns)
            self._publish(header, result, pipeline.config)
            self.twist.add(header, result, pipeline.config.vehicle_frame)
        self.stats.add_result(result is not None, (time.monotonic() - frame.received) * 1e3,
                              outcome.rejection, outcome.status())
        if result is not None and self.debug_pub.get_subscription_count() > 0:
            self._publish_debug(header, image, encoding, result, camera, pipeline.config)

    def _publish(self, header: Any, result: Result, config: PipelineConfig) -> None:
        det = result.detection
        vehicle = PoseStamped()
        vehicle.header.stamp = header.stamp
        vehicle.header.frame_id = config.vehicle_frame
        vehicle.pose = pose_msg(result.vehicle_rotation, result.vehicle_position)
        with_cov = PoseWithCovarianceStamped()
        with_cov.header = vehicle.header
        with_cov.pose.pose = vehicle.pose
        # As a float64 array: the message checks its dtype and size, not each of 36 floats.
        with_cov.pose.covariance = np.array(result.vehicle_covariance, np.float64).ravel()
        cam = PoseStamped()
        cam.header.stamp = header.stamp
        cam.header.frame_id = header.frame_id
        cam.pose = pose_msg(det.rotation, det.position)
        self.pose_pub.publish(vehicle)
        self.pose_cov_pub.publish(with_cov)
        self.camera_pose_pub.publish(cam)
        with self._lock:
            markers = self._publish_markers
        if markers and self.markers_pub.get_subscription_count() > 0:
            self.markers_pub.publish(landing_markers(
                header.stamp, config.vehicle_frame, result.vehicle_rotation,
                result.vehicle_position, config.marker))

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

    def _level(self, s: dict, config: PipelineConfig) -> tuple[bytes, str]:
        """Return the diagnostics level and message: the first problem, most serious first."""
        n_sizes, any_valid = self._infos.status()
        if s['input_hz'] == 0:
            return DiagnosticStatus.WARN, 'no images received'
        if not n_sizes:
            return DiagnosticStatus.ERROR, 'no camera_info received'
        if not any_valid:
            return DiagnosticStatus.ERROR, 'camera_info invalid'
        if s['last_rejection_kind'] == 'calibration' and s['processed_hz'] == 0:
            return DiagnosticStatus.ERROR, s['last_rejection']
        stream = self._stream_fault(s)
        if stream is not None:
            return stream
        if s['since_detection_s'] > config.no_detection_warn_s:
            return DiagnosticStatus.WARN, (f'no detection for {s["since_detection_s"]:.1f} s'
                                           if np.isfinite(s['since_detection_s'])
                                           else 'no detection yet')
        expected, received = s['expected_window'], s['received_window']
        if expected >= 10 and expected - received > LOSS_WARN_RATIO * expected:
            # Samples the middleware saw go missing (sequence gaps) are the transport's: with
            # Fast DDS most often the camera driver's shared-memory segment (README: transport).
            where = (f'; {s["lost_in_dds"]} reported lost by the middleware: the camera '
                     "driver's transport (with Fast DDS: run it with the shipped profile)"
                     if s['lost_in_dds'] else '')
            return DiagnosticStatus.WARN, (
                f'{received} of {expected} frames received: {expected - received} lost '
                f'before the node{where} (see the README: transport)')
        return DiagnosticStatus.OK, 'detecting'

    def _stream_fault(self, s: dict) -> tuple[bytes, str] | None:
        """Return what is wrong with the stamps or the pictures of the stream, if anything.

        The least lag of the window is the camera's clock offset plus the fastest delivery,
        so a lag above ``max_stamp_lag_s`` even then is a clock offset (or a transport that
        is always late); a frame stamped after its receipt says the camera's clock is ahead.
        """
        offset = self._input['stamp_offset_s']
        if s['lag_count'] >= MIN_LAG_FRAMES:
            least, median = s['lag_min_s'], s['lag_median_s']
            if least > self._input['max_stamp_lag_s']:
                return DiagnosticStatus.ERROR, (
                    f'image stamps {least:.3f} s behind the clock (the least lag of '
                    f'{s["lag_count"]} frames, median {median:.3f} s; stamp_offset_s '
                    f'{offset:g}): a camera clock offset? set stamp_offset_s to correct it; '
                    'the bridge refuses poses older than its max_age_s')
            if least < -STAMP_AHEAD_S:
                return DiagnosticStatus.ERROR, (
                    f'image stamps at least {-least:.3f} s ahead of the clock (frames arrived '
                    f'before their stamp; median lag {median:.3f} s, stamp_offset_s '
                    f'{offset:g}): a camera clock offset? set stamp_offset_s to correct it')
        repeats = s['repeated_window']
        if repeats:
            # Most of the frames repeated: the camera is frozen, not hiccuping.
            level = DiagnosticStatus.ERROR if 2 * repeats >= s['received_window'] \
                else DiagnosticStatus.WARN
            return level, (f'{repeats} repeated frames in the last {self.stats.window:g} s: the '
                           'same picture under new stamps (a frozen camera driver?), not '
                           'measured')
        return None

    def _publish_diagnostics(self) -> None:
        s = self.stats.snapshot()
        config = self.config
        status = DiagnosticStatus()
        status.name = f'{self.get_name()}: landing pad detector'
        status.hardware_id = 'camera'
        status.level, status.message = self._level(s, config)
        expected, received = s['expected_window'], s['received_window']
        status.values = [KeyValue(key=k, value=v) for k, v in (
            ('input rate (Hz)', f'{s["input_hz"]:.2f}'),
            ('processed rate (Hz)', f'{s["processed_hz"]:.2f}'),
            ('detection ratio', f'{s["detection_ratio"]:.3f}'),
            ('processing latency median (ms)', f'{s["latency_ms_median"]:.2f}'),
            ('processing latency max (ms)', f'{s["latency_ms_max"]:.2f}'),
            ('frames received / expected (last 5 s)', f'{received} / {expected}'),
            ('frames lost before the node (from stamp gaps)', str(s['lost_upstream'])),
            ('frames lost in the middleware (message_lost)', str(s['lost_in_dds'])),
            ('frames received', str(s['received'])),
            ('frame period from stamps (ms)', f'{s["frame_period_ms"]:.2f}'),
            ('image stamp lag, least (s)', f'{s["lag_min_s"]:.3f}'),
            ('image stamp lag, median (s)', f'{s["lag_median_s"]:.3f}'),
            ('stamp offset applied (s)', f'{self._input["stamp_offset_s"]:g}'),
            ('repeated frames', str(s['repeated'])),
            ('last repeated frame', s['last_repeat']),
            ('dropped frames', str(s['dropped'])),
            ('rejected frames', str(s['rejected'])),
            ('last rejection', s['last_rejection']),
            ('time since detection (s)', f'{s["since_detection_s"]:.2f}'),
            ('method', config.method),
            ('vehicle frame', config.vehicle_frame),
        )]
        # Tracking: how the last frame was processed, whether its pose came from part of the H.
        tracking = s['tracking'] or {'tracking': 'idle'}
        status.values += [KeyValue(key=k, value=v) for k, v in tracking.items()]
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


def _overridable() -> QoSOverridingOptions:
    return QoSOverridingOptions.with_default_policies()


def main(args: list[str] | None = None) -> None:
    """Entry point of ``ros2 run helipad_pose helipad_pose_node``."""
    spin_node(HelipadPoseNode, 'helipad_pose_node', args)


if __name__ == '__main__':
    main()
