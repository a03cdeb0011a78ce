# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""Image buffers to the greyscale array the detector works on.

One place for every conversion: numpy arrays of the supported encodings, and raw ROS image
buffers (``data``, ``step``, ``is_bigendian``) from either rclpy messages or rosbags dataclasses,
with row padding honoured (rosbags-image ignores ``step``; cv_bridge does not, nor do we).
No ROS import here.
"""

from __future__ import annotations

from dataclasses import dataclass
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

#: The largest image accepted, pixels (a 64-megapixel frame; BGR, 200 MB decoded).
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
    return cv2.cvtColor(img, code).astype(np.float32)     # padded rows need no copy first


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
    """Return a numpy view of a raw ROS image buffer, honouring row padding and byte order.

    A view for 8-bit encodings, padded rows included; 16-bit and float pixels are copied when
    rows are padded or the byte order is not the machine's.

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
    if dtype.itemsize == 1:
        # 8-bit pixels: a view of the buffer, padded rows too (numpy and OpenCV take the row
        # stride as it is; only the pixels of one row must be contiguous).
        arr = rows
    else:
        dt = dtype.newbyteorder('>' if is_bigendian else '<')
        arr = np.ascontiguousarray(rows).view(dt).astype(dtype, copy=False)
    shape = (height, width) if channels == 1 else (height, width, channels)
    return arr.reshape(shape)


@dataclass(frozen=True)
class EncodedHeader:
    """What a PNG or JPEG byte string declares about itself, read without decoding it.

    Attributes:
        codec: ``png`` or ``jpeg``.
        width, height: the declared size, pixels.
        complete: whether the data ends as a whole file does (PNG: an IEND chunk; JPEG: an
            end-of-image marker). A truncated JPEG decodes "successfully" with grey rows.
    """

    codec: str
    width: int
    height: int
    complete: bool


_PNG_SIGNATURE = b'\x89PNG\r\n\x1a\n'
_PNG_IEND = b'\x00\x00\x00\x00IEND\xaeB`\x82'
# JPEG start-of-frame markers (baseline, progressive, lossless, arithmetic ...): C0-CF except
# DHT (C4), JPG (C8) and DAC (CC), which share the range but carry no frame header.
_JPEG_SOF = frozenset(range(0xC0, 0xD0)) - {0xC4, 0xC8, 0xCC}


def read_encoded_header(data: bytes | memoryview | np.ndarray) -> EncodedHeader:
    """Return the format and declared size of PNG or JPEG data, from its header alone.

    OpenCV offers no cheap way to ask: ``cv2.imdecode`` allocates the declared size first (a
    header claiming 40000x40000 asks for 4.8 GB) and only then fails with an assertion. This
    reads the PNG IHDR chunk or the JPEG start-of-frame segment instead.

    Raises:
        ImageFormatError: data that is neither PNG nor JPEG, or whose header is malformed.
    """
    raw = _bytes_view(data)
    head = bytes(raw[:8])
    if head.startswith(_PNG_SIGNATURE):
        # Signature, then the IHDR chunk: length (4), type (4), width (4), height (4), ...
        if len(raw) < 24 or bytes(raw[12:16]) != b'IHDR':
            raise ImageFormatError('malformed PNG: no IHDR chunk after the signature')
        width, height = int.from_bytes(raw[16:20], 'big'), int.from_bytes(raw[20:24], 'big')
        return EncodedHeader('png', width, height, _ends_with(raw, _PNG_IEND))
    if head.startswith(b'\xff\xd8'):
        return _jpeg_header(raw)
    raise ImageFormatError('not PNG or JPEG data')


def _bytes_view(data: bytes | memoryview | np.ndarray) -> memoryview:
    if isinstance(data, np.ndarray):
        data = np.ascontiguousarray(data).view(np.uint8).ravel()
    return memoryview(data).cast('B')


def _ends_with(raw: memoryview, tail: bytes) -> bool:
    # Tolerates zero padding after the end marker (some transports round buffers up).
    return bytes(raw[-len(tail) - 64:]).rstrip(b'\0').endswith(tail)


def _jpeg_header(raw: memoryview) -> EncodedHeader:
    i = 2
    while i + 4 <= len(raw):
        if raw[i] != 0xFF:
            raise ImageFormatError(f'malformed JPEG: no marker at byte {i}')
        marker = raw[i + 1]
        if marker == 0xFF:                     # fill byte before a marker
            i += 1
            continue
        if marker == 0x01 or 0xD0 <= marker <= 0xD8:    # markers without a length
            i += 2
            continue
        if marker in (0xD9, 0xDA):             # end of image / start of scan before a frame
            break
        length = int.from_bytes(raw[i + 2:i + 4], 'big')
        if length < 2:
            raise ImageFormatError(f'malformed JPEG: segment length {length} at byte {i}')
        if marker in _JPEG_SOF:
            if i + 9 > len(raw):
                break
            height = int.from_bytes(raw[i + 5:i + 7], 'big')
            width = int.from_bytes(raw[i + 7:i + 9], 'big')
            if height == 0:
                raise ImageFormatError('JPEG with its height deferred to a DNL marker is not '
                                       'supported')
            return EncodedHeader('jpeg', width, height, _ends_with(raw, b'\xff\xd9'))
        i += 2 + length
    raise ImageFormatError('malformed JPEG: no frame header (SOF) before the image data')


def decode_image(data: bytes | memoryview | np.ndarray, what: str = 'compressed image',
                 ) -> np.ndarray:
    """Decode PNG or JPEG data, after checking its declared size and that it is whole.

    Returns:
        The decoded array as OpenCV gives it with ``IMREAD_UNCHANGED`` (mono, BGR or BGRA;
        8 or 16 bits), of exactly the declared size.

    Raises:
        ImageFormatError: not PNG/JPEG, a declared size of zero or over :data:`MAX_PIXELS`,
            truncated data, or data that does not decode.
    """
    try:
        head = read_encoded_header(data)
    except ImageFormatError as err:
        raise ImageFormatError(f'cannot decode {what}: {err}') from err
    size = f'{head.width}x{head.height} {head.codec}'
    if head.width == 0 or head.height == 0:
        raise ImageFormatError(f'cannot decode {what}: its header declares {size}')
    if head.width * head.height > MAX_PIXELS:
        raise ImageFormatError(f'refused {what}: its header declares {size}, more than the '
                               f'{MAX_PIXELS // 1_000_000} megapixels accepted')
    if not head.complete:
        raise ImageFormatError(f'refused {what}: truncated {size} data (no end marker)')
    img = cv2.imdecode(np.frombuffer(_bytes_view(data), np.uint8), cv2.IMREAD_UNCHANGED)
    if img is None or img.shape[1] != head.width or img.shape[0] != head.height:
        raise ImageFormatError(f'cannot decode {what}: the {size} data is corrupt')
    return img


def message_to_array(msg: Any) -> tuple[np.ndarray, str | None]:
    """Return a ``sensor_msgs/Image`` or ``CompressedImage`` as a numpy array and its encoding.

    The one adapter for rclpy messages and rosbags dataclasses alike (``data`` as bytes,
    array.array or a numpy array); honours ``step`` and ``is_bigendian``. The encoding is None
    for a decoded compressed image (BGR or mono, as OpenCV decodes it). Compressed data must
    be PNG or JPEG (what image_transport's ``compressed`` plugin sends), its declared size is
    checked before anything is decoded, and truncated data is refused.

    Raises:
        ImageFormatError: malformed, oversized, truncated or undecodable data.
    """
    if hasattr(msg, 'format') and not hasattr(msg, 'encoding'):
        data = msg.data
        if isinstance(data, np.ndarray):
            data = data.astype(np.uint8, copy=False)
        what = f'compressed image ({msg.format!r})'
        if not len(data):
            raise ImageFormatError(f'cannot decode {what}: no data')
        return decode_image(data, what), None
    return (from_buffer(msg.data, msg.width, msg.height, msg.encoding, msg.step,
                        bool(msg.is_bigendian)), msg.encoding)
