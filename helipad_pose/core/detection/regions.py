# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""Stage 1, regions: bright and dark regions against a local mean, and their outlines.

No fixed global threshold: the image (or a copy halved once or more) is compared with
its local mean over a window that scales with the image, once for bright and once for dark
regions, and the outer boundaries of the connected regions are traced.
"""

from __future__ import annotations

from dataclasses import dataclass
import threading

import cv2
import numpy as np

from .config import DetectorConfig
from .results import Region


Roi = tuple[int, int, int, int]


def clip_roi(roi: Roi | None, shape: tuple[int, ...]) -> Roi:
    """Return ``roi`` clipped to the image, or the whole image for None.

    ``roi`` is (x0, y0, x1, y1) in full-image pixels, x1/y1 exclusive.
    """
    h, w = shape[:2]
    if roi is None:
        return 0, 0, w, h
    x0, y0, x1, y1 = (int(round(v)) for v in roi)
    x0, y0 = min(max(x0, 0), w), min(max(y0, 0), h)
    x1, y1 = min(max(x1, x0), w), min(max(y1, y0), h)
    return x0, y0, x1, y1


@dataclass(frozen=True)
class SearchImage:
    """The searched window, prepared once for any local-mean window (stage 1).

    Attributes:
        smooth: the window, downscaled ``scale`` times and lightly smoothed: a scratch array
            of this thread, valid until the next :func:`prepare_search` in the thread.
        roi: the window (x0, y0, x1, y1), full-image pixels.
        scale: full-image pixels per pixel of ``smooth``.
        offset: grey levels above/below the local mean that count as marking.
        min_grad: least mean edge strength of an outline, grey levels per pixel.
        generation: which preparation of this thread's scratch arrays it is.
    """

    smooth: np.ndarray
    roi: Roi
    scale: float
    offset: float
    min_grad: float
    generation: int


def prepare_search(gray: np.ndarray, cfg: DetectorConfig, roi: Roi | None = None,
                   max_trace_px: int | None = None) -> SearchImage | None:
    """Downscale, smooth and measure the searched window; None if it is under 8 pixels.

    Under 8 pixels on either side, before or after the downscaling.

    Args:
        gray: (H, W) float32 grey levels, the full image.
        cfg: detector settings.
        roi: the window (x0, y0, x1, y1), full-image pixels (None: the whole image).
        max_trace_px: windows larger than this (longer side, pixels) are halved, repeatedly
            (default: ``cfg.max_trace_px``).
    """
    roi = clip_roi(roi, gray.shape)
    x0, y0, x1, y1 = roi
    if x1 - x0 < 8 or y1 - y0 < 8:
        return None
    work = _workspace()
    work.generation += 1
    scale = 1.0
    search = gray[y0:y1, x0:x1]
    limit = cfg.max_trace_px if max_trace_px is None else max_trace_px
    while max(search.shape) > limit:   # as in trace_scale
        # A 2×2 mean (the smoothing below does the rest of the anti-aliasing): pixel i covers
        # full-resolution pixels 2i .. 2i+1, centre 2i + 0.5, as outlines are mapped back. A
        # trailing odd row or column is left out.
        h, w = search.shape[0] // 2, search.shape[1] // 2
        if min(h, w) < 8:
            return None      # a sliver of a frame (e.g. 8 x 8000) halved below any H
        level = work.get(f'level{scale:.0f}', (h, w))
        search = cv2.resize(search[:2 * h, :2 * w], (w, h), dst=level,
                            interpolation=cv2.INTER_AREA)
        scale *= 2.0
    sh, sw = search.shape
    if min(sh, sw) < 8:
        return None          # a sliver of a frame (e.g. 12 x 2100) halved below any H
    # A light smoothing keeps sensor noise from breaking the threshold into speckle (which
    # also costs the contour tracer dearly); edges are measured on the unsmoothed image later.
    smooth = cv2.GaussianBlur(search, (5, 5), 1.0, dst=work.get('smooth', (sh, sw)))
    # Raise the offset on busy ground: the H stands far above its local mean, texture does not.
    # Clutter is measured at small scale, where large uniform areas (a pad) do not count: on
    # the window traced at clutter_trace_px and halved (9×9 means of 18 px in frames up to
    # that size), whatever the scale the regions are traced at (the offset measured on a
    # 640×480 frame traced at half size was up to 1.8 times that at full size, and lost
    # H's on cluttered ground).
    step = max(1, int(2.0 * trace_scale(max(x1 - x0, y1 - y0), cfg.clutter_trace_px) / scale))
    half = work.get('half', (-(-sh // step), -(-sw // step)))
    np.copyto(half, smooth[::step, ::step])
    half_mean = cv2.blur(half, (9, 9), dst=work.get('half_mean', half.shape))
    fine = np.abs(half[::3, ::3] - half_mean[::3, ::3]).ravel()
    sigma = 1.4826 * float(np.partition(fine, len(fine) // 2)[len(fine) // 2])
    offset = max(cfg.threshold_offset, 1.5 * sigma)
    # Edge strength, grey levels per pixel (Sobel / 8), read only where it is needed: an H's
    # outline is a step of at least min_contrast spread by blur over a few pixels, well above
    # the typical gradient of the ground.
    grid = _sobel_magnitude_grid(smooth, 4).ravel()
    min_grad = max(0.12 * cfg.min_contrast,
                   3.0 * float(np.partition(grid, len(grid) // 2)[len(grid) // 2]))
    return SearchImage(smooth, roi, scale, offset, min_grad, work.generation)


def trace_scale(extent_px: int, limit: int) -> float:
    """Return the scale :func:`prepare_search` traces a window at: full-image pixels per pixel.

    ``extent_px``: the window's longer side, pixels; it is halved while over ``limit``.
    """
    scale = 1.0
    while extent_px > limit:
        extent_px //= 2
        scale *= 2.0
    return scale


def find_regions(gray: np.ndarray, cfg: DetectorConfig, roi: Roi | None = None,
                 window_px: int | None = None,
                 search: SearchImage | None = None) -> list[Region]:
    """Traced region outlines that could be an H, largest first.

    Args:
        gray: (H, W) float32 grey levels, the full image.
        cfg: detector settings.
        roi: search only this window (x0, y0, x1, y1), full-image pixels; outlines are still
            returned in full-image pixels.
        window_px: local-mean window in full-image pixels (default: ``window_fraction`` of the
            smaller side of the searched area).
        search: ``prepare_search(gray, cfg, roi)`` made for an earlier call with another
            window (one preparation for both windows); made here when None or outdated.
    """
    work = _workspace()
    if search is None or search.generation != work.generation \
            or search.roi != clip_roi(roi, gray.shape):
        search = prepare_search(gray, cfg, roi)
        if search is None:
            return []
    smooth, scale, offset, min_grad = search.smooth, search.scale, search.offset, search.min_grad
    x0, y0 = search.roi[:2]
    sh, sw = smooth.shape
    if window_px is None:
        k = int(cfg.window_fraction * min(sh, sw)) | 1
    else:
        k = int(window_px / scale) | 1
    k = max(k, 15)
    diff = cv2.subtract(smooth, local_mean(smooth, k, work.get('diff', (sh, sw))),
                        dst=work.get('diff', (sh, sw)))
    min_span = cfg.min_size_px / scale
    peak = max(2.5 * offset, cfg.min_contrast)
    out = []
    origin = np.array([x0, y0], dtype=np.float64)
    binary = work.get('binary', (sh, sw), np.uint8)
    for sign, cmp in ((1, cv2.CMP_GT), (-1, cv2.CMP_LT)):
        if cfg.polarity == ('dark' if sign > 0 else 'light'):
            continue
        cv2.compare(diff, sign * offset, cmp, dst=binary)
        # The H is a region of one of the two masks (bright H: the bright mask), possibly
        # inside a hole of another (a ring around it): outer boundaries at every depth.
        contours, hierarchy = cv2.findContours(binary, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_SIMPLE)
        if hierarchy is None:
            continue
        outlines = _outlines(contours, hierarchy[0], min_span, smooth, min_grad,
                             cfg.min_compactness)
        for pts_i, span, (bx, by, bw, bh) in outlines:
            # A marking stands well clear of the threshold; texture that merely crosses the
            # threshold does not.
            lo, hi, _, _ = cv2.minMaxLoc(diff[by:by + bh, bx:bx + bw])
            if max(-lo, hi) < peak:
                continue
            pts = pts_i.astype(np.float64)
            # Traced pixel i covers full-resolution pixels 2i .. 2i+1 (centre 2i + 0.5).
            out.append(Region(pts * scale + (scale - 1) / 2.0 + origin, sign, scale,
                              span * scale))
    out.sort(key=lambda r: -len(r.points))
    return out


def marking_masks(gray: np.ndarray, cfg: DetectorConfig, roi: Roi | None = None,
                  max_trace_px: int | None = None,
                  ) -> tuple[SearchImage | None, list[tuple[int, np.ndarray]]]:
    """Return the searched window and its masks of bright and of dark marking (new arrays).

    The same threshold as :func:`find_regions` with its default (wide) window: for the edge
    segments of regions that are not one clean silhouette. Masks of the traced image, one per
    polarity the configuration allows: (sign, uint8 mask). ``max_trace_px`` as for
    :func:`prepare_search`.
    """
    search = prepare_search(gray, cfg, roi, max_trace_px)
    if search is None:
        return None, []
    smooth = search.smooth
    sh, sw = smooth.shape
    k = max(int(cfg.window_fraction * min(sh, sw)) | 1, 15)
    diff = cv2.subtract(smooth, local_mean(smooth, k))
    masks = []
    for sign, cmp in ((1, cv2.CMP_GT), (-1, cv2.CMP_LT)):
        if cfg.polarity != ('dark' if sign > 0 else 'light'):
            masks.append((sign, cv2.compare(diff, sign * search.offset, cmp)))
    return search, masks


class _Workspace:
    """Image-sized scratch arrays of one thread, kept from frame to frame.

    Every fresh page of a new array costs a page fault when first written (about 4 µs each
    in a virtual machine: 300 for one 640×480 float32 image, more than the filtering itself),
    and the allocator hands freed image-sized blocks back to the system, so new temporaries
    fault again on every frame. Each name keeps one flat block that only grows.
    """

    def __init__(self) -> None:
        self._blocks: dict[str, np.ndarray] = {}
        #: Incremented by each :func:`prepare_search`: tells a current SearchImage from one
        #: whose ``smooth`` array has been overwritten since.
        self.generation = 0

    def get(self, name: str, shape: tuple[int, int], dtype=np.float32) -> np.ndarray:
        """Return a contiguous (h, w) array of ``dtype`` (contents undefined), reused."""
        n = shape[0] * shape[1]
        block = self._blocks.get(name)
        if block is None or block.dtype != dtype or block.size < n:
            block = self._blocks[name] = np.empty(n, dtype)
        return block[:n].reshape(shape)


_THREAD = threading.local()


def _workspace() -> _Workspace:
    """Return this thread's workspace (the detector may run in several threads)."""
    work = getattr(_THREAD, 'work', None)
    if work is None:
        work = _THREAD.work = _Workspace()
    return work


def local_mean(img: np.ndarray, k: int, out: np.ndarray | None = None) -> np.ndarray:
    """Return the mean over a k×k window (reflected borders), in ``out`` if given.

    Large windows are averaged on a 4× smaller copy and interpolated back: the mean of a wide
    window is smooth, and this costs a tenth.
    """
    f = 4 if k >= 48 and min(img.shape) >= 64 else 1
    if f == 1:
        return cv2.blur(img, (k, k), dst=out, borderType=cv2.BORDER_REFLECT)
    h, w = img.shape
    small = cv2.resize(img, (w // f, h // f), interpolation=cv2.INTER_AREA)
    kk = max(3, k // f) | 1
    mean = cv2.blur(small, (kk, kk), borderType=cv2.BORDER_REFLECT)
    return cv2.resize(mean, (w, h), dst=out, interpolation=cv2.INTER_LINEAR)


def sobel_magnitude_at(img: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Return |Sobel gradient| / 8 (grey levels per pixel) of ``img`` at integer pixels (x, y).

    The pixels must lie at least one pixel inside the image.
    """
    w = img.shape[1]
    flat = img.ravel()
    i = y * w + x
    a, b, c = flat.take(i - w - 1), flat.take(i - w), flat.take(i - w + 1)
    d, f = flat.take(i - 1), flat.take(i + 1)
    g, k, m = flat.take(i + w - 1), flat.take(i + w), flat.take(i + w + 1)
    gx = (c + 2 * f + m) - (a + 2 * d + g)
    gy = (g + 2 * k + m) - (a + 2 * b + c)
    return np.sqrt(gx * gx + gy * gy) / 8.0


def _sobel_magnitude_grid(img: np.ndarray, step: int) -> np.ndarray:
    """Return |Sobel gradient| / 8 on every ``step``-th pixel of every ``step``-th row.

    Computed with slices, no gather.
    """
    def at(dy: int, dx: int) -> np.ndarray:
        h, w = img.shape
        return img[1 + dy:h - 1 + dy:step, 1 + dx:w - 1 + dx:step]
    gx = (at(-1, 1) + 2 * at(0, 1) + at(1, 1)) - (at(-1, -1) + 2 * at(0, -1) + at(1, -1))
    gy = (at(1, -1) + 2 * at(1, 0) + at(1, 1)) - (at(-1, -1) + 2 * at(-1, 0) + at(-1, 1))
    return np.sqrt(gx * gx + gy * gy) / 8.0


def _outlines(contours, hierarchy, min_span: float, smooth: np.ndarray, min_grad: float,
              min_compactness: float) -> list[tuple[np.ndarray, int, tuple[int, int, int, int]]]:
    """Return (points (N, 2) int, span, bounding box) of the outer contours that could be an H.

    Those that are large enough, do not fill the frame, are long for their area and have a
    sharp edge all round; tested in bulk on one array of all outer outlines' points, before
    any per-outline work.
    """
    height, width = smooth.shape
    lengths = np.fromiter(map(len, contours), dtype=np.intp, count=len(contours))
    keep = np.flatnonzero((hierarchy[:, 3] < 0) & (lengths >= 10))
    if not len(keep):
        return []
    n = lengths[keep]
    pts = np.concatenate([contours[i] for i in keep]).reshape(-1, 2)
    ends = np.cumsum(n)
    starts = ends - n
    lo = np.minimum.reduceat(pts, starts, axis=0)
    size = np.maximum.reduceat(pts, starts, axis=0) - lo + 1
    span = size.max(axis=1)
    ok = (span >= min_span) & (size[:, 0] < width - 1) & (size[:, 1] < height - 1)
    if not ok.any():
        return []
    # Compactness (perimeter² / area, shoelace area) of every outline at once: an H's outline
    # is long for its area (about 60 for the ICAO H, still above 40 at 65° tilt); blocks,
    # blobs and bars of clutter are not (16 for a square, 29 for a 5:1 bar).
    ptsf = pts.astype(np.float64)
    nxt = np.empty_like(ptsf)
    nxt[:-1] = ptsf[1:]
    nxt[ends - 1] = ptsf[starts]
    x, y = ptsf[:, 0], ptsf[:, 1]
    area = 0.5 * np.abs(np.add.reduceat(x * nxt[:, 1] - nxt[:, 0] * y, starts))
    dx, dy = nxt[:, 0] - x, nxt[:, 1] - y
    perimeter = np.add.reduceat(np.sqrt(dx * dx + dy * dy), starts)
    ok &= perimeter ** 2 >= min_compactness * np.maximum(area, 1.0)
    if not ok.any():
        return []
    # Mean edge strength along each outline, read at all points at once (the most selective
    # test on textured ground). Contour pixels on the image border have no full
    # neighbourhood: read one pixel in.
    grad = sobel_magnitude_at(smooth, np.clip(pts[:, 0], 1, width - 2),
                              np.clip(pts[:, 1], 1, height - 2))
    ok &= np.add.reduceat(grad, starts) / n >= min_grad
    return [(pts[starts[k]:ends[k]], int(span[k]),
             (int(lo[k, 0]), int(lo[k, 1]), int(size[k, 0]), int(size[k, 1])))
            for k in np.flatnonzero(ok).tolist()]
