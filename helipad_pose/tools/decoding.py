# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""Decoding in the commands, with what the C decoders print turned into the package's message.

A corrupt PNG makes libpng print ``libpng error: ...`` and libjpeg prints ``Corrupt JPEG data``
straight to file descriptor 2, next to the package's own one-line message. The commands are
single-threaded while they decode, so they can borrow fd 2 for the duration of one decode and
turn what was printed into part of their own message. (The node does not do this: it runs
several threads and must not hide their output.)
"""

from __future__ import annotations

import contextlib
import os
from pathlib import Path
import sys
import tempfile
from typing import Callable, Iterator, TypeVar

import numpy as np

from ..core.errors import ImageFormatError
from ..core.image import decode_image


T = TypeVar('T')


class Captured:
    """What was written to fd 2 inside :func:`captured_native_stderr` (set on exit)."""

    text: str = ''

    @property
    def first_line(self) -> str:
        """Return the first non-empty line printed, '' if none."""
        return next((ln.strip() for ln in self.text.splitlines() if ln.strip()), '')


@contextlib.contextmanager
def captured_native_stderr() -> Iterator[Captured]:
    """Redirect fd 2 to a temporary file while the block runs; the text is kept, not shown."""
    captured = Captured()
    sys.stderr.flush()
    saved = os.dup(2)
    with tempfile.TemporaryFile(mode='w+b') as tmp:
        os.dup2(tmp.fileno(), 2)
        try:
            yield captured
        finally:
            sys.stderr.flush()
            os.dup2(saved, 2)
            os.close(saved)
            tmp.seek(0)
            captured.text = tmp.read().decode('utf-8', 'replace')


def decode_checked(decode: Callable[[], T], what: str) -> T:
    """Run ``decode()`` with fd 2 captured; a decoder complaint becomes part of one message.

    A decode that succeeds while the C decoder reports damage (libjpeg's ``Corrupt JPEG data``,
    which still yields an image) is refused: a landing pose is not computed from damaged data.

    Raises:
        ImageFormatError: the decode's own refusal, or the decoder's complaint, in one line.
    """
    error: ImageFormatError | None = None
    with captured_native_stderr() as said:
        try:
            out = decode()
        except ImageFormatError as err:
            error = err
    if error is not None:
        if said.first_line:
            raise ImageFormatError(f'{error} (decoder: {said.first_line})') from None
        raise error
    if said.first_line:
        raise ImageFormatError(f'refused {what}: damaged data (decoder: {said.first_line})')
    return out


def read_image_file(path: str | Path) -> np.ndarray:
    """Return a PNG or JPEG file as OpenCV decodes it (mono, BGR or BGRA; 8 or 16 bits).

    The declared size is checked from the header before decoding and a file without its end
    marker (a truncated download or copy) is refused, as for compressed image messages
    (:func:`helipad_pose.core.image.decode_image`).

    Raises:
        ImageFormatError: unreadable, not PNG/JPEG, oversized, truncated or damaged.
    """
    try:
        data = Path(path).read_bytes()
    except OSError as err:
        raise ImageFormatError(f'cannot read image {path}: {err.strerror or err}') from None
    if not data:
        raise ImageFormatError(f'cannot read image {path}: empty file')
    what = f'image {path}'
    return decode_checked(lambda: decode_image(data, what), what)
