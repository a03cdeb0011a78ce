# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""Small PNG plots drawn with OpenCV (no plotting library needed at run time)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Sequence

import cv2
import numpy as np


_COLOURS = [(200, 90, 20), (30, 120, 230), (40, 160, 40), (20, 20, 200), (150, 150, 150)]


def _nice_ticks(lo: float, hi: float, n: int = 5) -> np.ndarray:
    if not math.isfinite(lo) or not math.isfinite(hi) or hi <= lo:
        hi = lo + 1.0
    step = 10 ** math.floor(math.log10((hi - lo) / n))
    for m in (1, 2, 5, 10):
        if (hi - lo) / (step * m) <= n:
            step *= m
            break
    return np.arange(math.ceil(lo / step) * step, hi + 1e-9 * step, step)


def plot(path: str | Path, series: Sequence[tuple],
         title: str, xlabel: str, ylabel: str, size: tuple[int, int] = (720, 440),
         equal_aspect: bool = False) -> Path:
    """Write a PNG plot.

    Args:
        path: the PNG file to write.
        series: (label, x, y, style[, colour index]) with style 'o' (points) or '-' (line).
        title: the title above the plot.
        xlabel: the x axis label, with its unit.
        ylabel: the y axis label, with its unit.
        size: (width, height) of the image, pixels.
        equal_aspect: one metre is as long on both axes (maps, top views).
    """
    W, H = size
    left, right, top, bottom = 80, 20, 40, 60
    img = np.full((H, W, 3), 255, np.uint8)
    xs = np.concatenate([np.asarray(s[1], float) for s in series]) if series else np.zeros(1)
    ys = np.concatenate([np.asarray(s[2], float) for s in series]) if series else np.zeros(1)
    ok = np.isfinite(xs) & np.isfinite(ys)
    xs, ys = (xs[ok], ys[ok]) if ok.any() else (np.zeros(1), np.zeros(1))
    x0, x1 = float(xs.min()), float(xs.max())
    y0, y1 = min(0.0, float(ys.min())), float(ys.max())
    if x1 <= x0:
        x1 = x0 + 1
    if y1 <= y0:
        y1 = y0 + 1
    y1 += 0.05 * (y1 - y0)
    if equal_aspect:  # widen the narrower range about its centre
        sx = (x1 - x0) / (W - left - right)
        sy = (y1 - y0) / (H - top - bottom)
        if sx < sy:
            c, half = 0.5 * (x0 + x1), 0.5 * sy * (W - left - right)
            x0, x1 = c - half, c + half
        else:
            c, half = 0.5 * (y0 + y1), 0.5 * sx * (H - top - bottom)
            y0, y1 = c - half, c + half

    def px(x, y):
        return (int(left + (x - x0) / (x1 - x0) * (W - left - right)),
                int(H - bottom - (y - y0) / (y1 - y0) * (H - top - bottom)))

    font = cv2.FONT_HERSHEY_SIMPLEX
    for t in _nice_ticks(x0, x1):
        p = px(t, y0)
        cv2.line(img, (p[0], top), (p[0], H - bottom), (235, 235, 235), 1)
        cv2.putText(img, f'{t:g}', (p[0] - 12, H - bottom + 18), font, 0.4, (60, 60, 60), 1,
                    cv2.LINE_AA)
    for t in _nice_ticks(y0, y1):
        p = px(x0, t)
        cv2.line(img, (left, p[1]), (W - right, p[1]), (235, 235, 235), 1)
        cv2.putText(img, f'{t:g}', (8, p[1] + 4), font, 0.4, (60, 60, 60), 1, cv2.LINE_AA)
    cv2.rectangle(img, (left, top), (W - right, H - bottom), (120, 120, 120), 1)
    for k, (label, x, y, style, *ci) in enumerate(series):
        colour = _COLOURS[(ci[0] if ci else k) % len(_COLOURS)]
        x, y = np.asarray(x, float), np.asarray(y, float)
        keep = np.isfinite(x) & np.isfinite(y)
        pts = [px(a, b) for a, b in zip(x[keep], y[keep])]
        if style == '-' and len(pts) > 1:
            cv2.polylines(img, [np.array(pts, np.int32).reshape(-1, 1, 2)], False, colour, 2,
                          cv2.LINE_AA)
        else:
            for p in pts:
                cv2.circle(img, p, 3, colour, -1, cv2.LINE_AA)
        cv2.putText(img, label, (W - right - 230, top + 18 + 18 * k), font, 0.45, colour, 1,
                    cv2.LINE_AA)
    cv2.putText(img, title, (left, 26), font, 0.6, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(img, xlabel, (W // 2 - 60, H - 16), font, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(img, ylabel, (8, top - 10), font, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
    path = Path(path)
    cv2.imwrite(str(path), img)
    return path
