# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""A simulated downward camera for closed-loop flights: true vehicle pose in, Image out.

Autopilot-independent: whatever simulator is flying (ArduPilot SITL, PX4 SIH) hands
:class:`SimCamera` the vehicle's true pose as a :class:`VehiclePose` (a world NED frame, the body
FRD frame, the simulator's clock), and the camera renders what a body-fixed camera sees of the
pad with the project's renderer and publishes ``sensor_msgs/Image`` + ``CameraInfo`` stamped
with the ROS time at which that pose was true. Frames are due on the *simulator's* clock, so a
sped-up simulation asks for more frames per wall second; when rendering cannot keep up, due
frames are skipped (and counted), never queued.

Frames: world NED (north, east, down; metres) with the pad on the ground; body FRD; the
camera's mounting is :class:`helipad_pose.core.frames.Extrinsics` (optical frame in body FLU),
as the node is configured.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import threading
import time
from typing import Any, Callable

import numpy as np

from .render import Imaging, render, Scene
from ..core.camera import Camera
from ..core.frames import Extrinsics, FLU_TO_FRD, rot_z
from ..ros.stamps import ns_to_stamp, stamp_to_ns


IMAGE_TOPIC = '/camera/image_raw'
INFO_TOPIC = '/camera/camera_info'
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
class VehiclePose:
    """The vehicle's true state at one instant.

    Attributes:
        time_s: simulator time, seconds (any origin; it paces the frames).
        position_ned: body origin in the world NED frame, metres.
        rotation_ned_frd: body FRD -> world NED.
        stamp_ns: ROS time (nanoseconds) at which this state was true, for the image stamp.
    """

    time_s: float
    position_ned: np.ndarray
    rotation_ned_frd: np.ndarray
    stamp_ns: int


@dataclass(frozen=True)
class Pad:
    """Where the H lies: its centre in the world NED frame and its heading.

    ``yaw`` (radians) is the heading of the marker's +y axis (along the legs), clockwise from
    north seen from above; the marker's +z points up.
    """

    north: float = 0.0
    east: float = 0.0
    down: float = 0.0
    yaw: float = 0.0

    @property
    def position_ned(self) -> np.ndarray:
        return np.array([self.north, self.east, self.down])

    @property
    def rotation_ned_marker(self) -> np.ndarray:
        """Marker frame -> world NED (yaw 0: marker x = east, y = north, z = up)."""
        base = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
        return rot_z(self.yaw) @ base


def camera_view(vehicle: VehiclePose, pad: Pad,
                extrinsics: Extrinsics) -> tuple[np.ndarray, np.ndarray]:
    """``(camera_R_marker, camera_t_marker)`` of the pad seen from the vehicle's camera."""
    body_R_ned = FLU_TO_FRD @ vehicle.rotation_ned_frd.T          # world NED -> body FLU
    optical_R_body = extrinsics.rotation.T
    R = optical_R_body @ body_R_ned @ pad.rotation_ned_marker
    pad_body = body_R_ned @ (pad.position_ned - vehicle.position_ned)
    t = optical_R_body @ (pad_body - extrinsics.translation)
    return R, t


def pad_in_body_frd(vehicle: VehiclePose, pad: Pad) -> np.ndarray:
    """Return the pad centre from the vehicle origin in body FRD, metres (the ideal target)."""
    return vehicle.rotation_ned_frd.T @ (pad.position_ned - vehicle.position_ned)


@dataclass
class FrameRecord:
    """One published frame."""

    time_s: float           # simulator time of the pose rendered
    stamp_ns: int           # image stamp
    position_ned: np.ndarray
    hidden: bool            # the H was not drawn
    in_view: bool           # every corner of the H inside the image
    span_px: float
    render_ms: float        # wall time to render and publish


@dataclass
class CameraStats:
    """What the camera did, for the flight report."""

    frames: list[FrameRecord] = field(default_factory=list)
    skipped: int = 0        # frames that were due but could not be rendered in time
    detections: dict[int, Any] = field(default_factory=dict)   # image stamp -> PoseStamped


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


def _stamp(header: Any, stamp_ns: int, frame_id: str) -> None:
    header.stamp.sec, header.stamp.nanosec = ns_to_stamp(stamp_ns)
    header.frame_id = frame_id


class SimCamera:
    """Renders and publishes the camera on a ROS node, paced by the simulator's clock.

    Args:
        node: an rclpy node to publish on (and to hear ``landing_pad/pose`` on, to count
            detections by image stamp); the caller spins it.
        pad: where the H lies.
        camera: intrinsics and image size (default :func:`wide_camera`).
        extrinsics: the camera's mounting (default :func:`down_extrinsics`); give the node the
            same values.
        rate_hz: frames per simulated second.
        scene, imaging: passed to the renderer (``scene.show_h`` is turned off while hidden).
        hidden: ``hidden(pose) -> bool``: frames for which the H is not drawn (an occlusion).
        seed: the renderer's seed: the ground texture, the same in every frame (it is the
            world; only the view moves).
        pose_topic: the node's output, for counting detections (None: do not count).
    """

    def __init__(self, node: Any, pad: Pad, camera: Camera | None = None,
                 extrinsics: Extrinsics | None = None, rate_hz: float = 15.0,
                 scene: Scene = Scene(), imaging: Imaging = Imaging(),
                 hidden: Callable[[VehiclePose], bool] | None = None,
                 image_topic: str = IMAGE_TOPIC, info_topic: str = INFO_TOPIC,
                 frame_id: str = OPTICAL_FRAME,
                 pose_topic: str | None = 'landing_pad/pose', seed: int = 0) -> None:
        from geometry_msgs.msg import PoseStamped
        from rclpy.qos import qos_profile_sensor_data
        from sensor_msgs.msg import CameraInfo, Image

        if not rate_hz > 0:
            raise ValueError('rate_hz must be > 0')
        self.node = node
        self.pad = pad
        self.camera = camera or wide_camera()
        self.extrinsics = extrinsics or down_extrinsics()
        self.period_s = 1.0 / rate_hz
        self.scene = scene
        self.hidden_scene = Scene(**{**scene.__dict__, 'show_h': False})
        self.imaging = imaging
        self.hidden = hidden or (lambda pose: False)
        self.frame_id = frame_id
        self.seed = seed
        self.stats = CameraStats()
        self._lock = threading.Lock()
        self._next_due: float | None = None
        self._Image = Image
        self.image_pub = node.create_publisher(Image, image_topic, qos_profile_sensor_data)
        self.info_pub = node.create_publisher(CameraInfo, info_topic, qos_profile_sensor_data)
        if pose_topic:
            node.create_subscription(PoseStamped, pose_topic, self._on_pose, 50)

    def _on_pose(self, msg: Any) -> None:
        stamp = stamp_to_ns(msg.header.stamp)
        with self._lock:
            self.stats.detections[stamp] = msg

    def due(self, pose: VehiclePose) -> bool:
        """Tell whether a frame is due at the pose's simulator time."""
        # (a microsecond of slack: simulator times are sums of float steps)
        return self._next_due is None or pose.time_s >= self._next_due - 1e-6

    def step(self, pose: VehiclePose) -> FrameRecord | None:
        """Render and publish a frame if one is due at ``pose.time_s``; else do nothing."""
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
        hidden = bool(self.hidden(pose))
        R, t = camera_view(pose, self.pad, self.extrinsics)
        rendered = render(self.camera, R, t, self.hidden_scene if hidden else self.scene,
                          self.imaging, seed=self.seed)
        img = np.ascontiguousarray(rendered.image)
        msg = self._Image()
        _stamp(msg.header, pose.stamp_ns, self.frame_id)
        msg.height, msg.width = img.shape[:2]
        msg.encoding = 'mono8' if img.ndim == 2 else 'bgr8'
        msg.step = img.shape[1] * (1 if img.ndim == 2 else 3)
        msg.data = img.tobytes()
        # CameraInfo first: the node pairs an image with the calibration of its size.
        self.info_pub.publish(camera_info_message(self.camera, self.frame_id, pose.stamp_ns))
        self.image_pub.publish(msg)
        in_view = bool(rendered.visible and t[2] > 0)
        record = FrameRecord(pose.time_s, pose.stamp_ns, np.array(pose.position_ned), hidden,
                             in_view, rendered.span_px if in_view else float('nan'),
                             (time.perf_counter() - t0) * 1e3)
        with self._lock:
            self.stats.frames.append(record)
        return record

    def run(self, source: Callable[[], VehiclePose | None], stop: threading.Event,
            poll_s: float = 0.002) -> None:
        """Loop until ``stop``: take the newest pose from ``source`` and publish due frames."""
        while not stop.is_set():
            pose = source()
            if pose is None or self.step(pose) is None:
                time.sleep(poll_s)

    def detected(self, stamp_ns: int) -> bool:
        """Tell whether the node published a pose for the frame stamped ``stamp_ns``."""
        with self._lock:
            return stamp_ns in self.stats.detections
