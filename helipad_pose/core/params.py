# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""The one table of settings: every default, unit, range and choice, stated once.

The node and the bridge declare their ROS parameters from these tables (descriptors, ranges,
choices), ``helipad-pose replay --params-file`` and the command line read the same names and
defaults, and ``config/helipad_pose.yaml`` repeats them for users (a test checks the file against
the table). The marker's geometry is one group shared by both executables, so one parameter file
with a ``/**:`` section configures the node and the bridge alike.

No ROS import: the rclpy layers turn a :class:`Param` into a ``ParameterDescriptor``.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Any, Iterable, Mapping

from .autopilot import PROFILES
from .marker import HMarker, POLARITIES
from .pose import DEFAULT_HEADING_HINT, METHODS
from .pose.uncertainty import PHOTOMETRIC_MODES
from .tone import TONE_CHOICES


ROTATION_FORMATS = ('rpy', 'quaternion', 'pan_tilt_swing')


@dataclass(frozen=True)
class Param:
    """One setting and the values it may take.

    Its name, default (which fixes its type), description with units, and an inclusive
    numeric range, a set of choices, or an array length.
    """

    name: str
    default: Any
    description: str
    bounds: tuple[float, float] | None = None
    choices: tuple[str, ...] | None = None
    length: int | None = None
    read_only: bool = False

    def check(self, value: Any) -> Any:
        """Return the value, normalised (lists of floats, ints, ...).

        Raises:
            ValueError: saying which parameter and why, for a value of the wrong type, outside
                the range or the choices, non-finite, or an array of the wrong length.
        """
        name, default = self.name, self.default
        if isinstance(default, bool):
            if not isinstance(value, bool):
                raise ValueError(f'{name} must be true or false, got {value!r}')
            return value
        if isinstance(default, str):
            if not isinstance(value, str):
                raise ValueError(f'{name} must be a string, got {value!r}')
            if self.choices is not None and value not in self.choices:
                raise ValueError(f'{name} must be one of {", ".join(self.choices)}, '
                                 f'got {value!r}')
            return value
        if isinstance(default, list):
            try:
                arr = [float(x) for x in value]
            except (TypeError, ValueError) as err:
                raise ValueError(f'{name} must be a list of numbers, got {value!r}') from err
            if len(arr) != self.length or not all(math.isfinite(x) for x in arr):
                raise ValueError(f'{name} must be {self.length} finite numbers, got {value!r}')
            return arr
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError(f'{name} must be a number, got {value!r}')
        if isinstance(default, int) and not isinstance(value, int):
            raise ValueError(f'{name} must be an integer, got {value!r}')
        lo, hi = self.bounds if self.bounds is not None else (-math.inf, math.inf)
        if not (math.isfinite(value) and lo <= value <= hi):
            raise ValueError(f'{name} must be in [{lo:g}, {hi:g}], got {value!r}')
        return value


def _table(*params: Param) -> dict[str, Param]:
    return {p.name: p for p in params}


_ICAO = HMarker()

#: The marking's geometry, metres; declared by the node and the bridge alike. Any H from a
#: printed one (a 1 cm ICAO H is 6 mm wide) to 100 m: nothing is measured in metres but the
#: pose, whose scale the H sets. The strokes' floor is a tenth of the smallest H; what bounds
#: them is the H's own geometry (two leg strokes narrower than the width, the cross arm
#: thinner than the height), which :class:`~helipad_pose.core.marker.HMarker` checks.
MARKER_PARAMS = _table(
    Param('marker.height', _ICAO.height, 'H height (leg length), metres', (0.005, 100.0)),
    Param('marker.width', _ICAO.width, 'H width, metres', (0.005, 100.0)),
    Param('marker.stroke', _ICAO.stroke,
          'leg stroke width, metres (two strokes narrower than the width)', (0.0005, 50.0)),
    Param('marker.crossbar', _ICAO.crossbar,
          'cross-arm thickness, metres (less than the height)', (0.0005, 50.0)),
)

#: ``helipad_pose_node`` (and offline replay, which runs the node's pipeline).
NODE_PARAMS = MARKER_PARAMS | _table(
    Param('method', METHODS[0], 'pose method: robust (default) or paper (Yang & Tsai 1998)',
          choices=METHODS),
    Param('polarity', POLARITIES[0],
          'auto, light (bright H, ICAO) or dark (dark H on a light pad)', choices=POLARITIES),
    Param('vehicle_frame', 'base_link', 'frame_id of the vehicle-frame outputs (REP 103 FLU '
          'body)'),
    Param('camera.translation', [0.0, 0.0, 0.0],
          'camera optical centre in the vehicle frame [x, y, z], metres', length=3),
    Param('camera.rotation_format', ROTATION_FORMATS[0],
          'which of camera.rpy / camera.quaternion / camera.pan_tilt_swing gives the camera '
          'orientation', choices=ROTATION_FORMATS),
    Param('camera.rpy', [0.0, math.pi / 2, 0.0],
          'camera link roll, pitch, yaw in the vehicle frame, radians (pitch +pi/2 = looking '
          'straight down, image top toward the nose)', length=3),
    Param('camera.quaternion', [0.0, 0.0, 0.0, 1.0],
          'camera optical frame orientation in the vehicle frame [x, y, z, w]', length=4),
    Param('camera.pan_tilt_swing', [0.0, math.pi / 2, 0.0],
          'paper form: pan (right +), tilt (down +), swing about the optical axis, radians',
          length=3),
    Param('camera.gimbal', False, "a gimballed camera: each image's orientation comes from "
          'camera_orientation (geometry_msgs/QuaternionStamped: the optical frame in the '
          'vehicle frame at its stamp) instead of camera.rpy/quaternion/pan_tilt_swing',
          read_only=True),
    Param('camera.gimbal_max_offset_s', 0.05, 'an image without a camera_orientation report '
          'this near its stamp (or two around it) gets no pose, seconds', (0.0, 1.0)),
    Param('min_marker_px', 16.0, 'smallest H outline extent considered, pixels',
          (8.0, 10000.0)),
    Param('max_reprojection_px', 1.5, 'largest RMS reprojection error of an accepted H, pixels',
          (0.05, 50.0)),
    Param('photometric', PHOTOMETRIC_MODES[0], 'refine the pose by fitting the H model to the '
          'pixels: auto (H smaller than photometric_below_px, and wherever the lines alone are '
          'refused), always or off', choices=PHOTOMETRIC_MODES),
    Param('photometric_below_px', 100.0, 'auto refines H whose image extent is under this, '
          'pixels', (0.0, 100000.0)),
    Param('tone_curve', 'auto', "the camera's tone curve, through which the "
          "photometric fit's blurred light meets the pixels: srgb (8-bit cameras), linear "
          '(raw, linear machine-vision output) or auto (the fit made in both, the '
          'better-fitting kept, or the other where only it passes)', choices=TONE_CHOICES),
    Param('max_orientation_sigma_deg', 5.0 / 3.0, 'publish a pose only when its 1-sigma '
          'orientation uncertainty is under this, degrees (3 sigma: 5 degrees)', (0.01, 180.0)),
    Param('max_position_sigma_pct', 5.0 / 3.0, 'publish a pose only when its 1-sigma position '
          'uncertainty is under this, percent of the range (3 sigma: 5 %)', (0.01, 100.0)),
    Param('heading_hint', list(DEFAULT_HEADING_HINT),
          'camera-frame direction the marker +y axis should take (resolves the H 180 degree '
          'symmetry when there is no recent estimate)', length=3),
    Param('reference_timeout_s', 1.0, 'a previous estimate younger than this (image time) '
          'resolves the 180 degree symmetry, seconds', (0.0, 60.0)),
    Param('no_detection_warn_s', 2.0, 'diagnostics warn after this long without a detection, '
          'seconds', (0.1, 3600.0)),
    Param('rectified', False, 'the images are rectified (image_rect): use the camera_info '
          'projection matrix P and no distortion, instead of K and D'),
    Param('expected_rate_hz', 0.0, 'the camera frame rate, Hz, to count frames lost before '
          'the node from gaps in the header stamps; 0 = estimate it from the stamps',
          (0.0, 10000.0), read_only=True),
    Param('tracking', True, 'follow the H from frame to frame (refine from the lines the '
          'previous pose predicts; keeps estimating when the H is larger than the frame)'),
    Param('reverify_interval_s', 0.5, 'while tracking, search the whole frame at least this '
          'often (image time), so that a wrong lock cannot persist, seconds', (0.0, 10.0)),
    Param('twist.window_s', 0.4, 'landing_pad/twist: the poses of this much image time fit '
          "the pad's velocity relative to the vehicle (a straight line lags by about half "
          'of it while the velocity changes), seconds', (0.05, 5.0)),
    Param('twist.order', 2, 'landing_pad/twist: degree of the fit in time, 2 (no lag at '
          'constant acceleration) or 1 (a straight line: less noise, lags while the velocity '
          'changes)', (1, 2)),
    Param('stamp_offset_s', 0.0, 'added to every image stamp before it is used, seconds: a '
          'camera that stamps with a clock of its own (the stamp lag diagnostics measure '
          'it); the poses carry the corrected stamp', (-60.0, 60.0)),
    Param('max_stamp_lag_s', 0.15, 'diagnostics ERROR when even the least lag of recent '
          'images (receipt on the node clock minus the corrected stamp) exceeds this, '
          'seconds (a camera clock offset, or a late transport); of the first 5 frames of a '
          'stream (its clock not yet judged) those with a lesser lag are not measured',
          (0.01, 60.0)),
    Param('reject_repeated_frames', True, 'a frame with the very pixels of one of the last '
          '8 (a frozen driver re-sending its last picture under new stamps) is no new '
          'measurement: it is not processed and no pose is published for it'),
    Param('pad_lock_timeout_s', 10.0, 'with two or more H in view the node keeps the one it '
          'locked onto (at acquisition the one nearest the vertical below the camera) and '
          'ignores the others; it forgets the lock after this long without seeing its pad '
          '(image time), seconds', (0.0, 3600.0)),
    Param('qos_depth', 5, 'image and camera_info subscription depth (sensor-data QoS); a '
          'few frames, so one late take does not lose a frame (the worker still processes '
          'only the newest)', (1, 100), read_only=True),
    Param('subscribe_compressed', False, 'also subscribe image/compressed', read_only=True),
    Param('publish_markers', True, 'publish the H outline and the landing point as '
          'visualization_msgs/MarkerArray on landing_pad/markers (vehicle frame, for RViz) '
          'while something subscribes; false: never'),
)

#: ``mavlink_bridge``.
BRIDGE_PARAMS = MARKER_PARAMS | _table(
    Param('connection', 'udpout:127.0.0.1:14550', 'pymavlink connection string: '
          'udpout:HOST:PORT, udpin:HOST:PORT, tcp:HOST:PORT or a serial device path'),
    Param('baud', 57600, 'serial baud rate', (1200, 4000000)),
    Param('profile', PROFILES[0], 'how LANDING_TARGET is filled', choices=PROFILES),
    Param('source_system', 1, "our MAVLink system id (the vehicle's, for a companion computer)",
          (1, 255)),
    Param('source_component', 191, 'our component id (191 = MAV_COMP_ID_ONBOARD_COMPUTER)',
          (1, 255)),
    Param('target_system', 0, 'autopilot system id to listen to (0 = the first one heard)',
          (0, 255)),
    Param('max_age_s', 0.3, 'never send a pose older than this (image stamp to now), seconds',
          (0.01, 5.0)),
    Param('max_rate_hz', 20.0, 'at most this many LANDING_TARGET per second', (0.5, 200.0)),
    Param('heartbeat_timeout_s', 3.0, 'the link counts as lost after this long without an '
          'autopilot heartbeat, seconds', (0.5, 60.0)),
    Param('target_num', 0, 'LANDING_TARGET target_num', (0, 255)),
    Param('signing.key', '', 'MAVLink 2 signing secret: 64 hex digits, or a passphrase hashed '
          'with SHA-256 (empty = no signing); never logged'),
    Param('signing.key_file', '', 'file holding the signing secret (32 raw bytes or the text '
          'form)'),
    Param('signing.link_id', 0, 'signing link id', (0, 255)),
    Param('timesync', True, "answer the autopilot's TIMESYNC requests with the node's clock, "
          'the one time_usec is on (/clock under use_sim_time); PX4 maps time_usec with them'),
    Param('request_vehicle_state_hz', 50.0, 'px4_local_ned: request LOCAL_POSITION_NED and '
          'ATTITUDE_QUATERNION at this rate', (1.0, 200.0)),
    Param('request_link_stream_hz', 5.0, 'request SYSTEM_TIME from the autopilot at this '
          'rate (0: none): a restarted bridge then finds it within 1/rate instead of its next '
          'heartbeat, and its sequence numbers and boot time show loss and reboots',
          (0.0, 50.0)),
)


def default_values(table: Mapping[str, Param]) -> dict[str, Any]:
    """Return name -> default value (fresh lists)."""
    return {n: (list(p.default) if isinstance(p.default, list) else p.default)
            for n, p in table.items()}


def checked_values(table: Mapping[str, Param], values: Mapping[str, Any]) -> dict[str, Any]:
    """Return every setting of ``table``: the defaults updated with ``values``, each checked.

    Names not in the table are ignored (they belong to someone else, e.g. ``use_sim_time``).

    Raises:
        ValueError: the first bad value, with its name and the reason.
    """
    out = default_values(table)
    out.update({k: v for k, v in values.items() if k in table})
    return {n: table[n].check(v) for n, v in out.items()}


def marker_from_values(values: Mapping[str, Any]) -> HMarker:
    """Return the H from the ``marker.*`` settings (defaults for missing ones).

    Raises:
        ValueError: for a bad value; MarkerError (a ValueError) for an inconsistent H
            (strokes wider than the H, ...).
    """
    v = checked_values(MARKER_PARAMS, values)
    return HMarker(height=v['marker.height'], width=v['marker.width'],
                   stroke=v['marker.stroke'], crossbar=v['marker.crossbar'])


def unknown_names(values: Iterable[str]) -> list[str]:
    """Return the names that neither executable declares (typos in a parameter file)."""
    return sorted(set(values) - set(NODE_PARAMS) - set(BRIDGE_PARAMS) - {'use_sim_time'})
