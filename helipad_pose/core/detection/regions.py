# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""Stage 1, regions: bright and dark regions against a local mean, and their outlines.

No fixed global threshold: the image (or a half-size copy, for large frames) is compared with
its local mean over a window that scales with the image, once for bright and once for dark
regions, and the outer boundaries of the connected regions are traced.
"""

from __future__ import annotations

import cv2
import numpy as np

from .config import DetectorConfig
from .results import Region

Roi = tuple[int, int, int, int]


def clip_roi(roi: Roi | None, shape: tuple[int, ...]) -> Roi:
    """``roi`` (x0, y0, x1, y1; full-image pixels, x1/y1 exclusive) clipped to the image, or
    the whole image for None."""
    h, w = shape[:2]
    if roi is None:
        return 0, 0, w, h
    x0, y0, x1, y1 = (int(round(v)) for v in roi)
    x0, y0 = min(max(x0, 0), w), min(max(y0, 0), h)
    x1, y1 = min(max(x1, x0), w), min(max(y1, y0), h)
    return x0, y0, x1, y1


def find_regions(gray: np.ndarray, cfg: DetectorConfig, roi: Roi | None = None,
                 window_px: int | None = None) -> list[Region]:
    """Traced region outlines that could be an H, largest first.

    Args:
        gray: (H, W) float32 grey levels, the full image.
        cfg: detector settings.
        roi: search only this window (x0, y0, x1, y1), full-image pixels; outlines are still
            returned in full-image pixels.
        window_px: local-mean window in full-image pixels (default: ``window_fraction`` of the
            smaller side of the searched area).
    """
    x0, y0, x1, y1 = clip_roi(roi, gray.shape)
    if x1 - x0 < 8 or y1 - y0 < 8:
        return []
    scale = 1.0
    search = gray[y0:y1, x0:x1]
    while max(search.shape) > cfg.max_trace_px:
        search = cv2.pyrDown(search)
        scale *= 2.0
    sh, sw = search.shape
    if window_px is None:
        k = int(cfg.window_fraction * min(sh, sw)) | 1
    else:
        k = int(window_px / scale) | 1
    k = max(k, 15)
    # A light smoothing keeps sensor noise from breaking the threshold into speckle (which
    # also costs the contour tracer dearly); edges are measured on the unsmoothed image later.
    smooth = cv2.GaussianBlur(search, (5, 5), 1.0)
    mean = cv2.blur(smooth, (k, k), borderType=cv2.BORDER_REFLECT)
    diff = smooth - mean
    # Raise the offset on busy ground: the H stands far above its local mean, texture does not.
    # Clutter is measured at small scale, where large uniform areas (a pad) do not count.
    fine = smooth[::2, ::2] - cv2.blur(smooth[::2, ::2], (9, 9))
    sigma = 1.4826 * float(np.median(np.abs(fine[::3, ::3])))
    offset = max(cfg.threshold_offset, 1.5 * sigma)
    binaries = []
    if cfg.polarity in ('auto', 'light'):
        binaries.append(((diff > offset).astype(np.uint8), 1))
    if cfg.polarity in ('auto', 'dark'):
        binaries.append(((diff < -offset).astype(np.uint8), -1))
    min_span = cfg.min_size_px / scale
    peak = max(2.5 * offset, cfg.min_contrast)
    # Edge strength, grey levels per pixel; an H's outline is a step of at least min_contrast
    # spread by blur over a few pixels.
    grad = cv2.magnitude(cv2.Sobel(smooth, cv2.CV_32F, 1, 0, ksize=3),
                         cv2.Sobel(smooth, cv2.CV_32F, 0, 1, ksize=3)) / 8.0
    min_grad = max(0.12 * cfg.min_contrast,
                   3.0 * float(np.median(grad[::4, ::4])))
    out = []
    origin = np.array([x0, y0], dtype=np.float64)
    for b, sign in binaries:
        # The H is a region of one of the two masks (bright H: the bright mask), possibly
        # inside a hole of another (a ring around it): outer boundaries at every depth.
        contours, hierarchy = cv2.findContours(b, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_SIMPLE)
        if hierarchy is None:
            continue
        outer = hierarchy[0][:, 3] < 0
        for c, is_outer in zip(contours, outer):
            if not is_outer or len(c) < 10:
                continue
            x, y, bw, bh = cv2.boundingRect(c)
            if max(bw, bh) < min_span or bw >= sw - 1 or bh >= sh - 1:
                continue
            # A marking stands well clear of the threshold, and its outline is a sharp step
            # all round; texture that merely crosses the threshold has neither.
            if np.abs(diff[y:y + bh, x:x + bw]).max() < peak:
                continue
            pts_i = c.reshape(-1, 2)
            if float(grad[pts_i[:, 1], pts_i[:, 0]].mean()) < min_grad:
                continue
            pts = pts_i.astype(np.float64)
            # Pyramid pixel i covers full-resolution pixels 2i .. 2i+1 (centre 2i + 0.5).
            out.append(Region(pts * scale + (scale - 1) / 2.0 + origin, sign, scale,
                              max(bw, bh) * scale))
    out.sort(key=lambda r: -len(r.points))
    return out
