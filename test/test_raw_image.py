# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""Image messages read from their serialised bytes agree with rclpy's own deserialiser."""

import struct

from helipad_pose.core.image import message_to_array
from helipad_pose.ros.raw_image import RawCompressedImage, RawImage, read_image
import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import CompressedImage, Image


pytestmark = pytest.mark.ros

FIELDS = ('height', 'width', 'encoding', 'is_bigendian', 'step')


def _image(height, width, encoding, step, big_endian=0, frame_id='camera_optical', size=None,
           stamp=(-5, 999_999_999)):
    m = Image()
    m.header.frame_id = frame_id
    m.header.stamp.sec, m.header.stamp.nanosec = stamp
    m.height, m.width, m.encoding, m.step, m.is_bigendian = height, width, encoding, step, \
        big_endian
    n = step * height if size is None else size
    m.data = np.random.default_rng(n).integers(0, 256, n, dtype=np.uint8).tobytes()
    return m


@pytest.mark.parametrize('msg', [
    _image(480, 640, 'bgr8', 1920),
    _image(3, 5, 'bgr8', 17, frame_id='c'),              # padded rows, odd lengths everywhere
    _image(4, 4, 'mono16', 9, big_endian=1, frame_id=''),
    _image(2, 2, 'mono8', 2, frame_id='abc', size=0),     # empty data
    _image(0, 0, '', 0, frame_id='ab', stamp=(2**31 - 1, 0)),
])
def test_fields_and_pixels_match_rclpy(msg):
    raw = serialize_message(msg)
    ours, theirs = read_image(raw), deserialize_message(raw, Image)
    assert isinstance(ours, RawImage)
    assert ours.header == theirs.header
    assert [getattr(ours, f) for f in FIELDS] == [getattr(theirs, f) for f in FIELDS]
    assert bytes(ours.data) == bytes(theirs.data)


def test_image_array_is_a_view_into_the_message():
    img = np.arange(6 * 8 * 3, dtype=np.uint8).reshape(6, 8, 3)
    msg = Image(height=6, width=8, encoding='bgr8', step=30)
    rows = np.zeros((6, 30), np.uint8)
    rows[:, :24] = img.reshape(6, 24)
    msg.data = rows.tobytes()
    raw = serialize_message(msg)
    arr, encoding = message_to_array(read_image(raw))
    assert encoding == 'bgr8'
    np.testing.assert_array_equal(arr, img)
    assert np.shares_memory(arr, np.frombuffer(raw, np.uint8))


def test_compressed_image_matches_rclpy():
    msg = CompressedImage(format='jpeg', data=b'\xff\xd8 not really a jpeg \xff\xd9')
    msg.header.frame_id = 'camera_optical'
    msg.header.stamp.sec = 12
    raw = serialize_message(msg)
    ours = read_image(raw, compressed=True)
    assert isinstance(ours, RawCompressedImage)
    assert ours.header == msg.header and ours.format == 'jpeg'
    assert bytes(ours.data) == bytes(msg.data)


def test_other_encapsulations_go_to_rclpy():
    raw = serialize_message(_image(4, 4, 'mono8', 4))
    # Cut short: the lengths run past the end; refused without rclpy's deserialiser (which
    # refuses it too).
    with pytest.raises(ValueError, match='cut short'):
        read_image(raw[:30])
    with pytest.raises(Exception, match='deserializ'):
        deserialize_message(raw[:30], Image)
    # Not plain CDR (a made-up encapsulation id): handed to rclpy, which refuses it too.
    with pytest.raises(Exception):
        read_image(b'\x00\x42' + raw[2:])


def _cdr(fields, big_endian=False):
    """Plain CDR by hand: ('i'|'I'|'B', value), ('s', bytes without its NUL), ('o', bytes)."""
    order = '>' if big_endian else '<'
    out = bytearray(b'\x00\x00\x00\x00' if big_endian else b'\x00\x01\x00\x00')
    for kind, value in fields:
        if kind in 'sIio':
            out += bytes(-(len(out) - 4) % 4)      # uint32 lengths and ints: 4-byte aligned
        if kind == 's':
            out += struct.pack(order + 'I', len(value) + 1) + value + b'\x00'
        elif kind == 'o':
            out += struct.pack(order + 'I', len(value)) + value
        else:
            out += struct.pack(order + kind, value)
    return bytes(out)


def _image_fields(frame_id=b'camera_optical', encoding=b'mono8', data=b'abcd'):
    return [('i', -7), ('I', 123), ('s', frame_id), ('I', 2), ('I', 2), ('s', encoding),
            ('B', 1), ('I', 2), ('o', data)]


@pytest.mark.parametrize('frame_id', [b'', b'c', b'ca', b'cam', b'came'])  # every alignment
def test_big_endian_encapsulation_matches_rclpy(frame_id):
    raw = _cdr(_image_fields(frame_id=frame_id), big_endian=True)
    ours, theirs = read_image(raw), deserialize_message(raw, Image)
    assert isinstance(ours, RawImage)
    assert ours.header == theirs.header and ours.header.stamp.sec == -7
    assert [getattr(ours, f) for f in FIELDS] == [getattr(theirs, f) for f in FIELDS]
    assert bytes(ours.data) == bytes(theirs.data) == b'abcd'


def test_strings_end_at_the_first_nul_as_rclpy_reads_them():
    # A C++ sender can put a NUL inside a std::string; rclpy's text stops there.
    raw = _cdr(_image_fields(frame_id=b'cam\x00era', encoding=b'mono8\x00\xff'))
    ours, theirs = read_image(raw), deserialize_message(raw, Image)
    assert (theirs.header.frame_id, theirs.encoding) == ('cam', 'mono8')
    assert isinstance(ours, RawImage)
    assert (ours.header.frame_id, ours.encoding) == ('cam', 'mono8')


def _rclpy_or_error(raw, compressed=False):
    try:
        return deserialize_message(raw, CompressedImage if compressed else Image)
    except Exception as err:  # noqa: BLE001 - rclpy raises several types
        return err


@pytest.mark.parametrize('big_endian', [False, True])
def test_random_messages_and_truncations_read_as_rclpy_reads_them(big_endian):
    """Random field values, strings of any bytes (NUL, invalid UTF-8), every kind of cut."""
    rng = np.random.default_rng(5 + big_endian)

    def text():     # NUL, ASCII, UTF-8 'é' and bytes that are no UTF-8
        return bytes(rng.choice([0, 0x61, 0x62, 0xC3, 0xA9, 0xFF], int(rng.integers(0, 9))))
    for _ in range(300):
        data = rng.integers(0, 256, int(rng.integers(0, 24)), dtype=np.uint8).tobytes()
        raw = _cdr([('i', int(rng.integers(-2**31, 2**31))), ('I', int(rng.integers(0, 2**32))),
                    ('s', text()), ('I', int(rng.integers(0, 2**32))),
                    ('I', int(rng.integers(0, 2**32))), ('s', text()),
                    ('B', int(rng.integers(0, 256))), ('I', int(rng.integers(0, 2**32))),
                    ('o', data)], big_endian)
        for cut in (len(raw), int(rng.integers(0, len(raw)))):
            theirs = _rclpy_or_error(raw[:cut])
            if isinstance(theirs, Exception):
                with pytest.raises(Exception):
                    read_image(raw[:cut])
                continue
            ours = read_image(raw[:cut])
            assert ours.header == theirs.header
            assert [getattr(ours, f) for f in FIELDS] == [getattr(theirs, f) for f in FIELDS]
            assert bytes(ours.data) == bytes(theirs.data)
