"""Image buffers to the greyscale array the detector works on.

One place for every conversion: numpy arrays of the supported encodings, and raw ROS image
buffers (``data``, ``step``, ``is_bigendian``) from either rclpy messages or rosbags dataclasses,
with row padding honoured (rosbags-image ignores ``step``; cv_bridge does not, nor do we).
No ROS import here.
"""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np

from .errors import ImageFormatError

#: encoding -> (channels, numpy dtype)
ENCODINGS: dict[str, tuple[int, np.dtype]] = {
    'mono8': (1, np.dtype(np.uint8)),
    '8UC1': (1, np.dtype(np.uint8)),
    'mono16': (1, np.dtype(np.uint16)),
    '16UC1': (1, np.dtype(np.uint16)),
    'bgr8': (3, np.dtype(np.uint8)),
    'rgb8': (3, np.dtype(np.uint8)),
    'bgra8': (4, np.dtype(np.uint8)),
    'rgba8': (4, np.dtype(np.uint8)),
    'bayer_rggb8': (1, np.dtype(np.uint8)),
    'bayer_bggr8': (1, np.dtype(np.uint8)),
    'bayer_gbrg8': (1, np.dtype(np.uint8)),
    'bayer_grbg8': (1, np.dtype(np.uint8)),
    'uyvy': (2, np.dtype(np.uint8)),
    'yuv422': (2, np.dtype(np.uint8)),
    'yuyv': (2, np.dtype(np.uint8)),
    'yuv422_yuy2': (2, np.dtype(np.uint8)),
    '32FC1': (1, np.dtype(np.float32)),
}

# OpenCV names a Bayer pattern by the second row's first two pixels; ROS by the first row's.
_BAYER_TO_GRAY = {
    'bayer_rggb8': cv2.COLOR_BayerBG2GRAY,
    'bayer_bggr8': cv2.COLOR_BayerRG2GRAY,
    'bayer_gbrg8': cv2.COLOR_BayerGR2GRAY,
    'bayer_grbg8': cv2.COLOR_BayerGB2GRAY,
}

MAX_PIXELS = 8192 * 8192


def to_gray(image: np.ndarray, encoding: str | None = None) -> np.ndarray:
    """Greyscale float32 image (H, W) from a numpy image of a supported encoding.

    Args:
        image: (H, W) mono8/mono16/float, (H, W, 3) bgr8/rgb8, (H, W, 4) bgra8/rgba8, or (H, W)
            Bayer / (H, W, 2) YUV422 when ``encoding`` says so.
        encoding: a ROS encoding name; by default inferred (3 channels = bgr8, 4 = bgra8).

    Returns:
        float32 grey levels. 8-bit data keeps its 0-255 scale; 16-bit and float data are
        stretched to 0-255 between their 0.5th and 99.5th percentiles (a 12-bit sensor in a
        mono16 container works as well as a 16-bit one).

    Raises:
        ImageFormatError: empty, too small or huge images, unsupported dtype/shape/encoding, NaN.
    """
    if not isinstance(image, np.ndarray):
        raise ImageFormatError(f'expected a numpy array, got {type(image).__name__}')
    if image.ndim not in (2, 3) or image.shape[0] < 8 or image.shape[1] < 8:
        raise ImageFormatError(f'image must be at least 8x8 pixels, got shape {image.shape}')
    if image.shape[0] * image.shape[1] > MAX_PIXELS:
        raise ImageFormatError(f'image of {image.shape[1]}x{image.shape[0]} pixels is too large')
    channels = 1 if image.ndim == 2 else image.shape[2]
    if encoding is None:
        encoding = {1: 'mono8', 3: 'bgr8', 4: 'bgra8'}.get(channels)
        if encoding is None:
            raise ImageFormatError(f'cannot infer the encoding of a {channels}-channel image')
        if channels == 1 and image.dtype == np.uint16:
            encoding = 'mono16'
        elif channels == 1 and image.dtype.kind == 'f':
            encoding = '32FC1'
    if encoding not in ENCODINGS:
        raise ImageFormatError(f'unsupported encoding {encoding!r}')
    want_ch, _ = ENCODINGS[encoding]
    if channels != want_ch:
        raise ImageFormatError(f'{encoding} needs {want_ch} channel(s), got {channels}')
    if image.dtype.kind not in 'uif' or image.dtype.itemsize > 8:
        raise ImageFormatError(f'unsupported pixel type {image.dtype}')
    img = image.reshape(image.shape[0], image.shape[1]) if channels == 1 else image

    if encoding in _BAYER_TO_GRAY:
        return cv2.cvtColor(np.ascontiguousarray(img, dtype=np.uint8),
                            _BAYER_TO_GRAY[encoding]).astype(np.float32)
    if encoding in ('uyvy', 'yuv422'):
        return np.ascontiguousarray(img[:, :, 1], dtype=np.float32)
    if encoding in ('yuyv', 'yuv422_yuy2'):
        return np.ascontiguousarray(img[:, :, 0], dtype=np.float32)
    if channels == 1:
        if img.dtype == np.uint8:
            return img.astype(np.float32)
        return _stretch(img.astype(np.float32))
    if img.dtype != np.uint8:
        img = np.clip(_stretch(img.astype(np.float32)), 0, 255).astype(np.uint8)
    code = {'bgr8': cv2.COLOR_BGR2GRAY, 'rgb8': cv2.COLOR_RGB2GRAY,
            'bgra8': cv2.COLOR_BGRA2GRAY, 'rgba8': cv2.COLOR_RGBA2GRAY}[encoding]
    return cv2.cvtColor(np.ascontiguousarray(img), code).astype(np.float32)


def _stretch(img: np.ndarray) -> np.ndarray:
    if not np.all(np.isfinite(img)):
        raise ImageFormatError('image contains NaN or inf')
    sample = img[::max(1, img.shape[0] // 64), ::max(1, img.shape[1] // 64)]
    lo, hi = np.percentile(sample, (0.5, 99.5))
    if hi <= lo:
        return np.zeros(img.shape[:2], np.float32)
    return ((img - lo) * (255.0 / (hi - lo))).astype(np.float32)


def from_buffer(data: Any, width: int, height: int, encoding: str, step: int,
                is_bigendian: bool = False) -> np.ndarray:
    """A numpy view/copy of a raw ROS image buffer, honouring row padding and byte order.

    Args:
        data: the message's ``data`` (bytes, array.array, memoryview or numpy uint8 array).
        width, height: pixels. encoding: ROS encoding. step: bytes per row (>= width × pixel
        size). is_bigendian: byte order of multi-byte pixels.

    Returns:
        (H, W) or (H, W, C) array of the encoding's dtype, native byte order.

    Raises:
        ImageFormatError: unknown encoding, zero size, ``step`` too small, truncated ``data``.
    """
    if encoding not in ENCODINGS:
        raise ImageFormatError(f'unsupported encoding {encoding!r}')
    channels, dtype = ENCODINGS[encoding]
    width, height, step = int(width), int(height), int(step)
    if width <= 0 or height <= 0:
        raise ImageFormatError(f'image has zero size ({width}x{height})')
    row_bytes = width * channels * dtype.itemsize
    if step < row_bytes:
        raise ImageFormatError(f'step {step} is smaller than a row of {row_bytes} bytes '
                               f'({width} px of {encoding})')
    buf = np.frombuffer(memoryview(data).cast('B') if not isinstance(data, np.ndarray)
                        else data.view(np.uint8).ravel(), dtype=np.uint8)
    need = step * (height - 1) + row_bytes
    if buf.size < need:
        raise ImageFormatError(f'image data truncated: {buf.size} bytes for {need} needed')
    rows = np.lib.stride_tricks.as_strided(buf, shape=(height, row_bytes), strides=(step, 1))
    dt = dtype.newbyteorder('>' if is_bigendian else '<') if dtype.itemsize > 1 else dtype
    arr = np.ascontiguousarray(rows).view(dt).astype(dtype, copy=False)
    shape = (height, width) if channels == 1 else (height, width, channels)
    return arr.reshape(shape)


def message_to_array(msg: Any) -> tuple[np.ndarray, str | None]:
    """A ``sensor_msgs/Image`` or ``CompressedImage`` as a numpy array and its encoding.

    The one adapter for rclpy messages and rosbags dataclasses alike (``data`` as bytes,
    array.array or a numpy array); honours ``step`` and ``is_bigendian``. The encoding is None
    for a decoded compressed image (BGR or mono, as OpenCV decodes it).

    Raises:
        ImageFormatError: malformed or undecodable data.
    """
    if hasattr(msg, 'format') and not hasattr(msg, 'encoding'):
        data = msg.data
        buf = data.astype(np.uint8, copy=False).ravel() if isinstance(data, np.ndarray) \
            else np.frombuffer(memoryview(data).cast('B'), np.uint8)
        img = cv2.imdecode(buf, cv2.IMREAD_UNCHANGED) if buf.size else None
        if img is None:
            raise ImageFormatError(f'cannot decode compressed image ({msg.format!r})')
        return img, None
    return (from_buffer(msg.data, msg.width, msg.height, msg.encoding, msg.step,
                        bool(msg.is_bigendian)), msg.encoding)
