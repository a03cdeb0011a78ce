# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""Image messages read from their serialised bytes, the pixels left where they are.

A subscription that takes ``sensor_msgs/Image`` as a Python message copies the pixels three
times on the executor thread: from the middleware's sample into a C message, into a bytes
object, into an ``array.array`` (0.4 ms for a 640x480 bgr8 frame, in the latency of every
frame). Taken raw (``create_subscription(..., raw=True)``), the callback gets the serialised
message in one buffer; :func:`read_image` reads the fields from it and ``data`` stays a view
into it.

The format is plain CDR (XCDR1), what Fast DDS and Cyclone DDS send for ROS 2 messages: a
4-byte encapsulation header (``00 01`` little endian, ``00 00`` big endian), then the fields in
order, each primitive aligned to its size counted from the byte after that header; a string is
a uint32 length (its terminating NUL included) and the bytes; a sequence is a uint32 count and
the elements. Lengths that run past the end are refused (``ValueError``); any other
encapsulation goes to rclpy's own deserialiser, which reads the message or says why it cannot.
"""

from __future__ import annotations

from dataclasses import dataclass
import struct
from typing import Any

from builtin_interfaces.msg import Time
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import CompressedImage, Image
from std_msgs.msg import Header


_PLAIN_CDR = {b'\x00\x00': '>', b'\x00\x01': '<'}
_ORIGIN = 4    # alignment counts from the end of the encapsulation header


@dataclass
class RawImage:
    """The fields of a ``sensor_msgs/Image``; ``data`` is a view into the serialised message."""

    header: Header
    height: int
    width: int
    encoding: str
    is_bigendian: int
    step: int
    data: memoryview


@dataclass
class RawCompressedImage:
    """The fields of a ``sensor_msgs/CompressedImage``; ``data`` is a view, as for RawImage."""

    header: Header
    format: str  # noqa: A003 - the field of sensor_msgs/CompressedImage
    data: memoryview


class _Truncated(Exception):
    pass


class _Reader:
    """Reads plain CDR fields in order from a buffer."""

    def __init__(self, raw: bytes | memoryview) -> None:
        self.view = memoryview(raw).cast('B')
        self.order = _PLAIN_CDR.get(bytes(self.view[:2]))
        self.pos = _ORIGIN

    def _take(self, fmt: str, size: int) -> int:
        pos = self.pos + (-(self.pos - _ORIGIN) % size)
        if pos + size > len(self.view):
            raise _Truncated
        self.pos = pos + size
        return struct.unpack_from(self.order + fmt, self.view, pos)[0]

    def uint32(self) -> int:
        return self._take('I', 4)

    def int32(self) -> int:
        return self._take('i', 4)

    def uint8(self) -> int:
        return self._take('B', 1)

    def octets(self) -> memoryview:
        n = self.uint32()
        if self.pos + n > len(self.view):
            raise _Truncated
        out = self.view[self.pos:self.pos + n]
        self.pos += n
        return out

    def string(self) -> str:
        text = bytes(self.octets())
        # The length counts the terminating NUL. The text ends at the first NUL, as rclpy
        # reads it (a C string): bytes a C++ sender left after an embedded NUL are not text.
        end = text.find(0)
        return (text if end < 0 else text[:end]).decode()

    def header(self) -> Header:
        sec, nanosec = self.int32(), self.uint32()
        return Header(stamp=Time(sec=sec, nanosec=nanosec), frame_id=self.string())


def read_image(raw: bytes | memoryview, compressed: bool = False) -> Any:
    """Return a serialised ``Image`` (or ``CompressedImage``) message's fields, pixels not copied.

    Returns:
        A :class:`RawImage` or :class:`RawCompressedImage` from plain CDR; otherwise the
        message as rclpy deserialises it.

    Raises:
        ValueError: plain CDR whose lengths run past the end.
        Exception: whatever rclpy's deserialiser raises for other data that is not such a
            message.
    """
    r = _Reader(raw)
    if r.order is not None:
        try:
            header = r.header()
            if compressed:
                return RawCompressedImage(header, r.string(), r.octets())
            height, width, encoding = r.uint32(), r.uint32(), r.string()
            is_bigendian, step = r.uint8(), r.uint32()
            return RawImage(header, height, width, encoding, is_bigendian, step, r.octets())
        except _Truncated:
            # rclpy would refuse it too, and its C deserialiser prints to the console each
            # time, past the node's throttled warning: a stream of such messages floods it.
            raise ValueError('image message cut short: its lengths run past the end (not '
                             'deserializable)') from None
        except UnicodeDecodeError:
            pass
    return deserialize_message(bytes(raw), CompressedImage if compressed else Image)
