# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""Raw image buffers to arrays: row padding, byte order, encodings, truncation."""

from helipad_pose import ImageFormatError
from helipad_pose.core.image import from_buffer, to_gray
import numpy as np
import pytest


def _padded(arr, pad):
    rows = arr.reshape(arr.shape[0], -1).view(np.uint8)
    out = np.zeros((rows.shape[0], rows.shape[1] + pad), np.uint8)
    out[:, :rows.shape[1]] = rows
    return out.tobytes(), rows.shape[1] + pad


@pytest.mark.parametrize('encoding, dtype, channels', [
    ('mono8', np.uint8, 1), ('mono16', np.uint16, 1), ('bgr8', np.uint8, 3),
    ('rgba8', np.uint8, 4), ('32FC1', np.float32, 1)])
def test_padded_rows_round_trip(encoding, dtype, channels, rng):
    shape = (7, 5) if channels == 1 else (7, 5, channels)
    arr = (rng.random(shape) * 200).astype(dtype)
    data, step = _padded(arr, pad=6)
    out = from_buffer(data, 5, 7, encoding, step)
    np.testing.assert_array_equal(out, arr)


def test_big_endian_mono16():
    arr = np.arange(12, dtype=np.uint16).reshape(3, 4) * 1000
    data = arr.astype('>u2').tobytes()
    np.testing.assert_array_equal(from_buffer(data, 4, 3, 'mono16', 8, is_bigendian=True), arr)
    assert not np.array_equal(from_buffer(data, 4, 3, 'mono16', 8, is_bigendian=False), arr)


@pytest.mark.parametrize('kwargs, message', [
    ({'data': b'\0' * 10, 'width': 4, 'height': 3, 'encoding': 'mono8', 'step': 4}, 'truncated'),
    ({'data': b'\0' * 12, 'width': 4, 'height': 3, 'encoding': 'mono8', 'step': 3}, 'step'),
    ({'data': b'', 'width': 0, 'height': 0, 'encoding': 'mono8', 'step': 0}, 'zero size'),
    ({'data': b'\0' * 12, 'width': 4, 'height': 3, 'encoding': 'jpeg', 'step': 4}, 'unsupported'),
])
def test_bad_buffers(kwargs, message):
    with pytest.raises(ImageFormatError, match=message):
        from_buffer(**kwargs)


def test_yuv422_and_bayer_to_gray():
    y = np.tile(np.arange(16, dtype=np.uint8) * 10, (8, 1))
    uyvy = np.stack([np.full_like(y, 128), y], axis=2)
    np.testing.assert_array_equal(to_gray(uyvy, 'uyvy'), y.astype(np.float32))
    yuyv = np.stack([y, np.full_like(y, 128)], axis=2)
    np.testing.assert_array_equal(to_gray(yuyv, 'yuyv'), y.astype(np.float32))
    bayer = np.full((16, 16), 100, np.uint8)
    assert np.allclose(to_gray(bayer, 'bayer_rggb8')[2:-2, 2:-2], 100, atol=1)


def test_mono16_is_stretched_from_its_actual_range():
    twelve_bit = (np.linspace(0, 4095, 64 * 64).reshape(64, 64)).astype(np.uint16)
    g = to_gray(twelve_bit)
    assert g.min() <= 2 and g.max() >= 253


def test_message_adapter_rclpy_and_rosbags_forms():
    import array
    from types import SimpleNamespace

    import cv2
    from helipad_pose.core.image import message_to_array
    img = (np.arange(48, dtype=np.uint8).reshape(6, 8) * 5)
    data, step = _padded(img, pad=3)
    for d in (data, array.array('B', data), np.frombuffer(data, np.uint8)):
        msg = SimpleNamespace(data=d, width=8, height=6, encoding='mono8', step=step,
                              is_bigendian=0)
        out, enc = message_to_array(msg)
        np.testing.assert_array_equal(out, img)
        assert enc == 'mono8'
    png = cv2.imencode('.png', img)[1].tobytes()
    for d in (png, np.frombuffer(png, np.uint8)):
        out, enc = message_to_array(SimpleNamespace(data=d, format='png'))
        np.testing.assert_array_equal(out, img)
        assert enc is None
    with pytest.raises(ImageFormatError, match='decode'):
        message_to_array(SimpleNamespace(data=b'junk', format='jpeg'))


def _png_declaring(width, height):
    """Return a well-formed PNG whose IHDR declares ``width`` x ``height`` (the data is a stub)."""
    import struct
    import zlib

    def chunk(kind, body):
        return (struct.pack('>I', len(body)) + kind + body
                + struct.pack('>I', zlib.crc32(kind + body)))
    ihdr = struct.pack('>IIBBBBB', width, height, 8, 0, 0, 0, 0)
    return (b'\x89PNG\r\n\x1a\n' + chunk(b'IHDR', ihdr)
            + chunk(b'IDAT', zlib.compress(b'\0' * 4096)) + chunk(b'IEND', b''))


def _jpeg_declaring(width, height):
    """Return a real JPEG with its frame header rewritten to declare ``width`` x ``height``."""
    import cv2
    data = bytearray(cv2.imencode('.jpg', np.zeros((16, 24), np.uint8))[1].tobytes())
    i = data.index(b'\xff\xc0')
    data[i + 5:i + 9] = height.to_bytes(2, 'big') + width.to_bytes(2, 'big')
    return bytes(data)


@pytest.mark.parametrize('flags', [[], [__import__('cv2').IMWRITE_JPEG_PROGRESSIVE, 1]],
                         ids=['baseline', 'progressive'])
def test_encoded_header_is_read_without_decoding(flags):
    import cv2
    from helipad_pose.core.image import read_encoded_header
    img = np.zeros((37, 53, 3), np.uint8)
    head = read_encoded_header(cv2.imencode('.jpg', img, flags)[1].tobytes())
    assert (head.codec, head.width, head.height, head.complete) == ('jpeg', 53, 37, True)
    png = cv2.imencode('.png', img)[1]
    head = read_encoded_header(png)          # numpy buffers too
    assert (head.codec, head.width, head.height, head.complete) == ('png', 53, 37, True)
    assert read_encoded_header(_png_declaring(40000, 40000)).width == 40000
    assert read_encoded_header(_jpeg_declaring(40000, 30000)).height == 30000


@pytest.mark.parametrize('data, message', [
    (_png_declaring(40000, 40000), 'declares 40000x40000 png'),
    (_jpeg_declaring(40000, 40000), 'declares 40000x40000 jpeg'),
    (_png_declaring(0, 480), 'declares 0x480'),
    (b'GIF89a' + b'\0' * 40, 'not PNG or JPEG'),
    (b'\x89PNG\r\n\x1a\n' + b'\0' * 8, 'no IHDR'),
    (b'\xff\xd8\xff\xda' + b'\0' * 20, 'no frame header'),
], ids=['png-40000', 'jpeg-40000', 'zero', 'gif', 'png-no-ihdr', 'jpeg-no-sof'])
def test_compressed_images_refused_from_the_header(data, message):
    """Check the declared size before anything is decoded (issue 10 case 10).

    No OpenCV assertion text, no multi-gigabyte allocation.
    """
    from types import SimpleNamespace

    from helipad_pose.core.image import message_to_array
    with pytest.raises(ImageFormatError, match=message) as info:
        message_to_array(SimpleNamespace(data=data, format='png'))
    text = str(info.value)
    assert '\n' not in text and 'OpenCV' not in text and len(text) < 160


@pytest.mark.parametrize('ext', ['.jpg', '.png'])
def test_truncated_compressed_image_is_refused(ext):
    from types import SimpleNamespace

    import cv2
    from helipad_pose.core.image import message_to_array
    rng = np.random.default_rng(2)
    img = (rng.random((120, 160, 3)) * 255).astype(np.uint8)
    data = cv2.imencode(ext, img)[1].tobytes()
    with pytest.raises(ImageFormatError, match='truncated'):
        message_to_array(SimpleNamespace(data=data[:int(0.8 * len(data))], format=ext[1:]))
    out, _ = message_to_array(SimpleNamespace(data=data + b'\0' * 3, format=ext[1:]))
    assert out.shape == img.shape
