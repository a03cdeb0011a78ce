"""Raw image buffers to arrays: row padding, byte order, encodings, truncation."""

import numpy as np
import pytest

from helipad_pose import ImageFormatError
from helipad_pose.core.image import from_buffer, to_gray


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
    (dict(data=b'\0' * 10, width=4, height=3, encoding='mono8', step=4), 'truncated'),
    (dict(data=b'\0' * 12, width=4, height=3, encoding='mono8', step=3), 'step'),
    (dict(data=b'', width=0, height=0, encoding='mono8', step=0), 'zero size'),
    (dict(data=b'\0' * 12, width=4, height=3, encoding='jpeg', step=4), 'unsupported'),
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
    from types import SimpleNamespace
    import array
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
