# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""Repeated frames: a camera driver that sends an earlier picture again under a new stamp.

A frozen driver (a stalled capture thread, a USB hiccup, a buffer handed out twice) keeps
publishing its last picture with fresh stamps. Measured again, such a frame gives the pose of
the moment the picture was taken, stamped as now: a stale relative position that looks fresh,
which steers the vehicle toward where the pad was. A real sensor never delivers the same
pixels twice (its noise alone differs from frame to frame), so a picture whose bytes are those
of a recent frame is no new measurement.

:class:`RepeatedFrames` remembers a fingerprint of the last few pictures (CRC-32 and Adler-32
of the bytes, with the size and encoding: 64 bits, about 0.5 ms for a 640x480 colour image)
and tells when a new one has been seen before.
"""

from __future__ import annotations

from collections import OrderedDict
import zlib


class RepeatedFrames:
    """Fingerprints of the last ``history`` pictures of one stream, and their stamps.

    Args:
        history: how many recent pictures a new one is compared with (a driver may cycle
            through a few buffers).
    """

    def __init__(self, history: int = 8) -> None:
        if history < 1:
            raise ValueError('history must be at least 1')
        self.history = history
        self._seen: OrderedDict[tuple, int] = OrderedDict()   # fingerprint -> first stamp

    @staticmethod
    def fingerprint(data: bytes | bytearray | memoryview, shape: tuple = ()) -> tuple:
        """Return the fingerprint of a picture's bytes and its shape/encoding description."""
        view = memoryview(data).cast('B')
        return (len(view), zlib.crc32(view), zlib.adler32(view), *shape)

    def check(self, data: bytes | bytearray | memoryview, stamp_ns: int,
              shape: tuple = ()) -> int | None:
        """Record one picture; return the stamp of the recent frame it repeats, or None.

        A repeat is not recorded again: the stamp returned is that of the first frame that
        carried the picture, however often it was sent since.
        """
        key = self.fingerprint(data, shape)
        first = self._seen.get(key)
        if first is not None:
            self._seen.move_to_end(key)
            return first
        self._seen[key] = int(stamp_ns)
        while len(self._seen) > self.history:
            self._seen.popitem(last=False)
        return None

    def reset(self) -> None:
        """Forget every picture (a new stream)."""
        self._seen.clear()
