# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""The simulated camera of the closed-loop flights: true vehicle pose in, Image out.

Autopilot-independent: whatever simulator is flying hands :class:`SimCamera` the vehicle's true
pose (:class:`~.world.VehiclePose`), and the camera publishes ``sensor_msgs/Image`` +
``CameraInfo`` stamped with the ROS time at which that pose was true. Frames are due on the
*flight clock*, so a sped-up simulation asks for more frames per wall second; when rendering
cannot keep up, due frames are skipped (and counted), never queued.

What a frame shows comes from its **frame source**, a callable ``source(pose) -> Frame`` with
the source's ``camera`` (intrinsics and size, for CameraInfo). :class:`RenderedView` renders the
world with the project's renderer; a source that wraps it can change what the node is given
(repeat the last frame, draw a second pad, blank the picture) without touching the pacing,
stamping, publishing and bookkeeping here. A source may also drop a frame (return None: the
driver lost it, nothing is published), stamp it with a clock of its own (``stamp_offset_ns``)
or change the calibration (``Frame.camera``, published with it).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field, replace
import threading
import time
from typing import Any, Callable, Protocol

import numpy as np

from .world import camera_view, gimbal_extrinsics, pad_in_body_frd, VehiclePose, World
from ..render import Imaging, render
from ...core.camera import Camera
from ...core.frames import Extrinsics, FLU_TO_FRD, quaternion_from_matrix
from ...ros.stamps import ns_to_stamp, stamp_to_ns


IMAGE_TOPIC = '/camera/image_raw'
INFO_TOPIC = '/camera/camera_info'
ORIENTATION_TOPIC = '/camera/orientation'
OPTICAL_FRAME = 'camera_optical_frame'


def wide_camera(width: int = 640, height: int = 480, hfov_deg: float = 100.0) -> Camera:
    """Make the default simulated camera: 640x480, 100° horizontal view, no distortion.

    (A pinhole: the renderer's lens distortion costs ~5x the render time per frame, which the
    closed loop cannot afford at 10-20 Hz on two cores.)
    """
    return Camera.from_fov(width, height, hfov_deg)


def down_extrinsics(translation: tuple[float, float, float] = (0.0, 0.0, 0.0),
                    yaw: float = 0.0) -> Extrinsics:
    """Mount a camera looking straight down, image top to the nose (yaw turns it, radians)."""
    return Extrinsics.from_rpy(translation, 0.0, np.pi / 2, yaw)


@dataclass(frozen=True)
class Frame:
    """One picture from a frame source.

    Attributes:
        image: mono8 (H, W) or bgr8 (H, W, 3).
        hidden: the H was left out of the picture (an occlusion).
        in_view: every corner of the H lies inside the picture, in front of the camera.
        span_px: the H's size in the picture (NaN when not in view), pixels.
        orientation: a gimballed camera's ``vehicle_R_optical`` for this picture (published
            on :data:`ORIENTATION_TOPIC` with its stamp), None for a body-fixed one.
        taken_ns: the stamp of the instant the picture was taken, when it is an earlier
            frame's sent again (a frozen driver); None for a new picture.
        stamp_offset_ns: added to the true instant in the image's stamp (a driver stamping
            with a clock of its own; negative: behind), nanoseconds.
        camera: the calibration the picture was taken with (None: the source's ``camera``).
    """

    image: np.ndarray
    hidden: bool
    in_view: bool
    span_px: float
    orientation: np.ndarray | None = None
    taken_ns: int | None = None
    stamp_offset_ns: int = 0
    camera: Camera | None = None


class FrameSource(Protocol):
    """What a camera shows: a picture for a true vehicle pose."""

    camera: Camera

    def __call__(self, pose: VehiclePose) -> Frame | None:
        """Return the picture taken from ``pose`` (None: the frame is lost, none is sent)."""


class RenderedView:
    """The world rendered from the vehicle's camera, the pad where it is at the pose's time.

    Args:
        world: the pad's motion and the scene (``scene.show_h`` is turned off while hidden).
        camera: intrinsics and image size (default :func:`wide_camera`).
        extrinsics: the camera's mounting (default :func:`down_extrinsics`); give the node
            the same values.
        imaging: passed to the renderer.
        hidden: ``hidden(pose) -> bool``: poses whose picture leaves the H out (an occlusion).
        seed: the renderer's seed: the ground texture, the same in every frame (it is the
            world; only the view moves).
        gimbal: the camera hangs in a gimbal that holds it level, looking straight down
            (:func:`~.world.gimbal_extrinsics`; ``extrinsics`` gives only its centre), and each
            frame carries its orientation.
        noise_sigma: the sensor's noise, grey levels, drawn afresh for every frame. A real
            sensor's: without it the H's edges are fitted to the renderer's anti-aliasing
            instead (a 50 px H's photometric fit refused for it, a moving-pad flight's poses
            lost for 2 s at 15 m), and a vehicle holding still takes the same picture twice.
    """

    def __init__(self, world: World, camera: Camera | None = None,
                 extrinsics: Extrinsics | None = None, imaging: Imaging = Imaging(),
                 hidden: Callable[[VehiclePose], bool] | None = None, seed: int = 0,
                 gimbal: bool = False, noise_sigma: float = 1.5) -> None:
        self.world = world
        self.camera = camera or wide_camera()
        self.extrinsics = extrinsics or down_extrinsics()
        self.imaging = imaging
        self.hidden = hidden or (lambda pose: False)
        self.seed = seed
        self.gimbal = gimbal
        self.noise_sigma = float(noise_sigma)
        self._hidden_scene = replace(world.scene, show_h=False)

    def __call__(self, pose: VehiclePose) -> Frame:
        hidden = bool(self.hidden(pose))
        mounting = gimbal_extrinsics(pose, self.extrinsics.translation) if self.gimbal \
            else self.extrinsics
        R, t = camera_view(pose, self.world.pad_at(pose.time_s), mounting)
        rendered = render(self.camera, R, t, self._hidden_scene if hidden else self.world.scene,
                          self.imaging, seed=self.seed)
        in_view = bool(rendered.visible and t[2] > 0)
        image = rendered.image
        if self.noise_sigma > 0:
            # The renderer's noise is the texture's seed's, the same in every frame.
            rng = np.random.default_rng([self.seed, abs(pose.stamp_ns)])
            noise = rng.standard_normal(image.shape, dtype=np.float32) * self.noise_sigma
            image = np.clip(np.round(image + noise), 0, 255).astype(np.uint8)
        return Frame(np.ascontiguousarray(image), hidden, in_view,
                     rendered.span_px if in_view else float('nan'),
                     mounting.rotation if self.gimbal else None)


@dataclass
class FrameRecord:
    """One published frame: the true pose at the instant it claims, and what it showed.

    ``output_stamp_ns`` is the stamp the node's pose of this frame carries: the published
    stamp (the true instant plus the driver's offset) plus the node's own correction.
    """

    pose: VehiclePose
    hidden: bool            # the H was not drawn
    in_view: bool           # every corner of the H inside the image
    span_px: float
    render_ms: float        # wall time to make and publish the frame
    taken_stamp_ns: int | None = None    # an earlier frame's picture sent again: its instant
    output_stamp_ns: int | None = None   # None: the true instant's stamp
    size: tuple[int, int] | None = None  # (width, height) of the picture

    @property
    def time_s(self) -> float:
        return self.pose.time_s

    @property
    def stamp_ns(self) -> int:
        return self.pose.stamp_ns

    @property
    def repeated(self) -> bool:
        """Tell whether the picture is an earlier frame's, sent again."""
        return self.taken_stamp_ns is not None

    @property
    def taken_ns(self) -> int:
        """Return the stamp of the instant the picture was taken, nanoseconds."""
        return self.pose.stamp_ns if self.taken_stamp_ns is None else self.taken_stamp_ns

    @property
    def output_ns(self) -> int:
        """Return the stamp the node's pose of this frame carries, nanoseconds."""
        return self.pose.stamp_ns if self.output_stamp_ns is None else self.output_stamp_ns

    @property
    def height(self) -> float:
        return self.pose.height


@dataclass
class CameraStats:
    """What the camera did, for the flight report."""

    frames: list[FrameRecord] = field(default_factory=list)
    skipped: int = 0        # frames that were due but could not be rendered in time
    lost: int = 0           # frames the source dropped (a driver losing frames)
    detections: dict[int, Any] = field(default_factory=dict)   # true stamp -> PoseStamped
    #: Wall time from the start of a frame's rendering to the node's pose of it, ms (last 50).
    pose_wall_ms: deque[float] = field(default_factory=lambda: deque(maxlen=50))

    def render_ms(self, last: int = 10, percentile: float = 50.0) -> float:
        """Return the wall time to make and publish the last frames, ms (100 before any).

        The median of the last ``last`` frames by default, or another percentile of them.
        """
        frames = self.frames[-last:]
        return float(np.percentile([f.render_ms for f in frames], percentile)) \
            if frames else 100.0

    def pose_ms(self, last: int = 20) -> float | None:
        """Return the median wall time from rendering to the node's pose, last poses, ms.

        None before 5 poses came back.
        """
        times = list(self.pose_wall_ms)[-last:]
        return float(np.median(times)) if len(times) >= 5 else None


def camera_info_message(camera: Camera, frame_id: str, stamp_ns: int) -> Any:
    """``sensor_msgs/CameraInfo`` of a camera."""
    from sensor_msgs.msg import CameraInfo

    msg = CameraInfo()
    _stamp(msg.header, stamp_ns, frame_id)
    msg.width, msg.height = camera.width, camera.height
    msg.distortion_model = camera.distortion_model
    msg.d = [float(v) for v in camera.D] if camera.D.size else [0.0] * 5
    msg.k = [float(v) for v in camera.K.ravel()]
    msg.r = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
    msg.p = [float(v) for v in np.hstack([camera.K, np.zeros((3, 1))]).ravel()]
    return msg


def image_message(image: np.ndarray, frame_id: str, stamp_ns: int) -> Any:
    """``sensor_msgs/Image`` of a mono8 or bgr8 array."""
    from sensor_msgs.msg import Image

    msg = Image()
    _stamp(msg.header, stamp_ns, frame_id)
    msg.height, msg.width = image.shape[:2]
    msg.encoding = 'mono8' if image.ndim == 2 else 'bgr8'
    msg.step = image.shape[1] * (1 if image.ndim == 2 else 3)
    msg.data = image.tobytes()
    return msg


def orientation_message(vehicle_R_optical: np.ndarray, stamp_ns: int,
                        frame_id: str = 'base_link') -> Any:
    """``geometry_msgs/QuaternionStamped``: a gimballed camera's attitude in the body frame."""
    from geometry_msgs.msg import QuaternionStamped

    msg = QuaternionStamped()
    _stamp(msg.header, stamp_ns, frame_id)
    q = msg.quaternion
    q.x, q.y, q.z, q.w = quaternion_from_matrix(vehicle_R_optical)
    return msg


def _stamp(header: Any, stamp_ns: int, frame_id: str) -> None:
    header.stamp.sec, header.stamp.nanosec = ns_to_stamp(stamp_ns)
    header.frame_id = frame_id


class SimCamera:
    """Publishes a frame source's pictures on a ROS node, paced by the flight clock.

    Args:
        node: an rclpy node to publish on (and to hear ``landing_pad/pose`` on, to count
            detections by image stamp); the caller spins it.
        source: what the frames show (a :class:`RenderedView`, or a source wrapping one).
        rate_hz: frames per second of the flight clock.
        pose_topic: the node's output, for counting detections (None: do not count).

    Attributes:
        node_correction_ns: what the node adds to an image's stamp (its ``stamp_offset_s``),
            nanoseconds: its poses are matched to frames by the stamp they then carry.
    """

    def __init__(self, node: Any, source: FrameSource, rate_hz: float = 15.0,
                 image_topic: str = IMAGE_TOPIC, info_topic: str = INFO_TOPIC,
                 frame_id: str = OPTICAL_FRAME,
                 pose_topic: str | None = 'landing_pad/pose') -> None:
        from geometry_msgs.msg import PoseStamped, QuaternionStamped
        from rclpy.qos import qos_profile_sensor_data
        from sensor_msgs.msg import CameraInfo, Image

        if not rate_hz > 0:
            raise ValueError('rate_hz must be > 0')
        self.node = node
        self.source = source
        self.period_s = 1.0 / rate_hz
        self.frame_id = frame_id
        self.stats = CameraStats()
        self.node_correction_ns = 0
        # The node's pose stamp -> the true stamp, and perf_counter when its rendering began.
        self._by_output: dict[int, tuple[int, float]] = {}
        self._lock = threading.Lock()
        self._next_due: float | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.image_pub = node.create_publisher(Image, image_topic, qos_profile_sensor_data)
        self.info_pub = node.create_publisher(CameraInfo, info_topic, qos_profile_sensor_data)
        self.orientation_pub = node.create_publisher(QuaternionStamped, ORIENTATION_TOPIC, 50)
        if pose_topic:
            node.create_subscription(PoseStamped, pose_topic, self._on_pose, 50)

    @property
    def camera(self) -> Camera:
        return self.source.camera

    def _on_pose(self, msg: Any) -> None:
        stamp = stamp_to_ns(msg.header.stamp)
        with self._lock:
            true, started = self._by_output.get(stamp, (stamp, None))
            if started is not None and true not in self.stats.detections:
                self.stats.pose_wall_ms.append((time.perf_counter() - started) * 1e3)
            self.stats.detections[true] = msg

    def due(self, pose: VehiclePose) -> bool:
        """Tell whether a frame is due at the pose's time."""
        # (a microsecond of slack: simulator times are sums of float steps)
        return self._next_due is None or pose.time_s >= self._next_due - 1e-6

    def step(self, pose: VehiclePose) -> FrameRecord | None:
        """Make and publish a frame if one is due at ``pose.time_s``; else do nothing."""
        if not self.due(pose):
            return None
        if self._next_due is None:
            self._next_due = pose.time_s
        missed = int((pose.time_s - self._next_due + 1e-6) // self.period_s)
        if missed > 0:  # rendering fell behind the simulator: skip, never queue
            self.stats.skipped += missed
            self._next_due += missed * self.period_s
        self._next_due += self.period_s
        t0 = time.perf_counter()
        frame = self.source(pose)
        if frame is None:
            with self._lock:
                self.stats.lost += 1
            return None
        camera = frame.camera or self.camera
        stamp = pose.stamp_ns + frame.stamp_offset_ns
        output = stamp + self.node_correction_ns
        with self._lock:   # before publishing: the node's answer may come back at once
            self._by_output[output] = (pose.stamp_ns, t0)
        # CameraInfo (and a gimbal's attitude, on the true clock) first: the node pairs an
        # image with both.
        if frame.orientation is not None:
            self.orientation_pub.publish(orientation_message(frame.orientation, pose.stamp_ns))
        self.info_pub.publish(camera_info_message(camera, self.frame_id, stamp))
        self.image_pub.publish(image_message(frame.image, self.frame_id, stamp))
        record = FrameRecord(pose, frame.hidden, frame.in_view, frame.span_px,
                             (time.perf_counter() - t0) * 1e3, frame.taken_ns,
                             None if output == pose.stamp_ns else output,
                             (camera.width, camera.height))
        with self._lock:
            self.stats.frames.append(record)
        return record

    def run(self, source: Callable[[], VehiclePose | None], stop: threading.Event,
            poll_s: float = 0.002) -> None:
        """Loop until ``stop``: take the newest pose from ``source`` and publish due frames."""
        last = None
        while not stop.is_set():
            pose = source()
            if pose is None or pose is last or self.step(pose) is None:
                time.sleep(poll_s)
            last = pose

    def start(self, source: Callable[[], VehiclePose | None]) -> None:
        """Run :meth:`run` in a thread of its own until :meth:`stop`."""
        self._thread = threading.Thread(target=self.run, args=(source, self._stop),
                                        name='sim_camera', daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)

    def frames(self) -> list[FrameRecord]:
        with self._lock:
            return list(self.stats.frames)

    def detections(self) -> dict[int, Any]:
        """Return the node's poses by image stamp (a copy)."""
        with self._lock:
            return dict(self.stats.detections)


def detection_errors(frames: list[FrameRecord], detections: dict[int, Any],
                     world: World) -> list[tuple[float, float]]:
    """Return (true height m, |node's pose - true pad position| m) per detected frame.

    Body frame: the camera-and-node error alone, before any autopilot state enters; the pad
    where it was at the frame's time.
    """
    out = []
    for f in frames:
        msg = detections.get(f.stamp_ns)
        if msg is None:
            continue
        want = FLU_TO_FRD @ pad_in_body_frd(f.pose, world.pad_at(f.time_s))
        p = msg.pose.position
        out.append((f.height, float(np.linalg.norm(np.array([p.x, p.y, p.z]) - want))))
    return out
