# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""Pairing each image with its calibration, from the CameraInfo messages received.

A camera driver publishes every image with a CameraInfo of the same stamp; crop and decimate
nodes change the image size (and say so in ``roi`` / ``binning``); a driver may switch modes.
:class:`CameraInfoStore` keeps what is needed to pair an image with the right calibration:

* the CameraInfo of the image's own stamp, when one has arrived (the last
  ``max_stamps`` stamps are kept);
* otherwise the latest one whose delivered image size matches (the last ``max_sizes`` sizes).

Both are bounded (a peer cycling through thousands of sizes costs nothing) and the texts it
produces are short. No ROS import: messages are duck-typed (rclpy and rosbags alike).

Threads: the executor thread adds messages while the node's worker looks them up, so every
access to the two tables holds ``self._lock``; a lookup copies what it needs under the lock
and builds any message text from that copy.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass
import threading
from typing import Any

import numpy as np

from .camera import Camera
from .errors import CalibrationError, ImageFormatError


@dataclass(frozen=True)
class Calibration:
    """One CameraInfo as understood: the camera of the images it describes, or why not.

    Attributes:
        camera: the camera of the delivered images (after roi and binning), or None.
        problem: why the message is unusable ('' when ``camera`` is set).
        size: (width, height) of the images it describes, pixels.
        stamp_ns: the message's header stamp, integer nanoseconds.
    """

    camera: Camera | None
    problem: str
    size: tuple[int, int]
    stamp_ns: int


def _fingerprint(msg: Any) -> tuple:
    # Everything from_camera_info reads: two messages with equal fingerprints give one camera.
    roi = getattr(msg, 'roi', None)
    roi_t = None if roi is None else (roi.x_offset, roi.y_offset, roi.width, roi.height)
    # The numbers as bytes, not floats: NaN != NaN would make a broken calibration look new on
    # every message (parsed, refused and logged again at the camera's rate).
    return (int(msg.width), int(msg.height), str(msg.distortion_model),
            np.asarray(msg.k, float).tobytes(), np.asarray(msg.d, float).tobytes(),
            np.asarray(getattr(msg, 'p', ()), float).tobytes(), getattr(msg, 'binning_x', 0),
            getattr(msg, 'binning_y', 0), roi_t)


def _delivered_size(msg: Any) -> tuple[int, int]:
    """Return the image size a CameraInfo describes, even when it is otherwise invalid."""
    width, height = int(msg.width), int(msg.height)
    roi = getattr(msg, 'roi', None)
    if roi is not None and int(roi.width) > 0 and int(roi.height) > 0:
        width, height = int(roi.width), int(roi.height)
    bx = max(int(getattr(msg, 'binning_x', 0)), 1)
    by = max(int(getattr(msg, 'binning_y', 0)), 1)
    return width // bx, height // by


def sizes_text(sizes: list[tuple[int, int]], limit: int = 4) -> str:
    """'640x480, 320x240 and 3 more': a short list of image sizes."""
    text = ', '.join(f'{w}x{h}' for w, h in sizes[:limit])
    return text + (f' and {len(sizes) - limit} more' if len(sizes) > limit else '')


@dataclass(frozen=True)
class _Entry:
    key: tuple          # the message's fingerprint
    msg: Any            # kept to re-read it when the input switches raw <-> rectified
    calibration: Calibration


class CameraInfoStore:
    """The calibrations received, for pairing with images (thread-safe; see the module doc).

    Args:
        rectified: images are rectified (``image_rect``): use P and no distortion.
        max_sizes: image sizes remembered (the latest CameraInfo of each).
        max_stamps: stamps remembered for same-stamp pairing (about 2 s at 30 Hz).
    """

    def __init__(self, rectified: bool = False, max_sizes: int = 8, max_stamps: int = 64) -> None:
        self._lock = threading.Lock()
        self._rectified = rectified
        self._max_sizes, self._max_stamps = max_sizes, max_stamps
        self._by_size: OrderedDict[tuple[int, int], _Entry] = OrderedDict()
        self._by_stamp: OrderedDict[int, Calibration] = OrderedDict()

    def _parse(self, msg: Any, size: tuple[int, int], stamp_ns: int) -> Calibration:
        try:
            camera = Camera.from_camera_info(msg, rectified=self._rectified)
        except CalibrationError as err:
            return Calibration(None, f'invalid camera_info: {err}', size, stamp_ns)
        return Calibration(camera, '', size, stamp_ns)

    def add(self, msg: Any, stamp_ns: int) -> tuple[Calibration, bool]:
        """Store one CameraInfo (stamp in integer nanoseconds).

        Returns:
            How it was read, and whether it differs from the last one of its image size.
        """
        try:
            key, size = _fingerprint(msg), _delivered_size(msg)
        except (AttributeError, TypeError, ValueError) as err:
            return Calibration(None, f'invalid camera_info: {err}', (0, 0), stamp_ns), True
        with self._lock:
            prev = self._by_size.pop(size, None)
            new = prev is None or prev.key != key
            if not new:                                 # unchanged: no need to read it again
                old = prev.calibration
                cal = Calibration(old.camera, old.problem, size, stamp_ns)
            else:
                cal = self._parse(msg, size, stamp_ns)
            self._by_size[size] = _Entry(key, msg, cal)
            while len(self._by_size) > self._max_sizes:
                self._by_size.popitem(last=False)
            self._by_stamp.pop(stamp_ns, None)
            self._by_stamp[stamp_ns] = cal
            while len(self._by_stamp) > self._max_stamps:
                self._by_stamp.popitem(last=False)
        return cal, new

    def has(self, msg: Any) -> bool:
        """Tell whether this calibration is the latest one stored for its image size."""
        try:
            key, size = _fingerprint(msg), _delivered_size(msg)
        except (AttributeError, TypeError, ValueError):
            return False
        with self._lock:
            entry = self._by_size.get(size)
            return entry is not None and entry.key == key

    def set_rectified(self, rectified: bool) -> None:
        """Switch between raw (K, D) and rectified (P) input; re-reads what is stored."""
        with self._lock:
            if rectified == self._rectified:
                return
            self._rectified = rectified
            self._by_stamp.clear()
            for size, e in self._by_size.items():
                self._by_size[size] = _Entry(e.key, e.msg,
                                             self._parse(e.msg, size, e.calibration.stamp_ns))

    def lookup(self, stamp_ns: int, width: int, height: int) -> Camera:
        """Return the camera for an image, by stamp first, then by size.

        The CameraInfo of the image's own stamp if it arrived (and is of the image's size),
        else the latest one of its size.

        Raises:
            ImageFormatError: no CameraInfo for this size (a short message), or the one paired
                is invalid (its reason).
        """
        with self._lock:
            cal = self._by_stamp.get(stamp_ns)
            if cal is None or cal.size != (width, height):
                entry = self._by_size.get((width, height))
                cal = None if entry is None else entry.calibration
            sizes = list(self._by_size) if cal is None else []
        if cal is None:
            if sizes:
                raise ImageFormatError(f'no camera_info for a {width}x{height} image (have '
                                       f'{sizes_text(sizes)})')
            raise ImageFormatError('no camera_info received yet')
        if cal.camera is None:
            raise ImageFormatError(cal.problem)
        return cal.camera

    def status(self) -> tuple[int, bool]:
        """(image sizes known, whether any of their calibrations is valid)."""
        with self._lock:
            return len(self._by_size), any(e.calibration.camera is not None
                                           for e in self._by_size.values())

    def clear(self) -> None:
        """Forget everything received."""
        with self._lock:
            self._by_size.clear()
            self._by_stamp.clear()
