# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""The shapes painted on the ground around the H: pad, ring, letters, decoy markings.

Polygons in the marker plane (metres, marker frame), each convex or simple, for the renderer.
"""

from __future__ import annotations

import numpy as np

from ..core.marker import HMarker


def rect(x0: float, y0: float, x1: float, y1: float) -> np.ndarray:
    """Return the axis-aligned rectangle [x0, x1] x [y0, y1] as a polygon."""
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=float)


def ring(radius_in: float, radius_out: float, n: int = 180) -> list[np.ndarray]:
    """Return an annulus as quadrilateral segments (each a convex polygon)."""
    a = np.linspace(0, 2 * np.pi, n + 1)
    polys = []
    for k in range(n):
        c0, s0, c1, s1 = np.cos(a[k]), np.sin(a[k]), np.cos(a[k + 1]), np.sin(a[k + 1])
        polys.append(np.array([[radius_in * c0, radius_in * s0],
                               [radius_out * c0, radius_out * s0],
                               [radius_out * c1, radius_out * s1],
                               [radius_in * c1, radius_in * s1]]))
    return polys


def letters(marker: HMarker, pad: float, rng: np.random.Generator) -> list[np.ndarray]:
    """Distractor strokes beside the pad: an 'E', an 'L', a 'T' and a few parallel bars."""
    s = marker.size / 3.0
    w = 0.12 * marker.size
    polys = []
    x0 = pad + 0.6 * s
    y0 = rng.uniform(-pad / 2, pad / 2)
    # E
    polys += [rect(x0, y0, x0 + w, y0 + 2 * s), rect(x0, y0, x0 + s, y0 + w),
              rect(x0, y0 + s - w / 2, x0 + 0.8 * s, y0 + s + w / 2),
              rect(x0, y0 + 2 * s - w, x0 + s, y0 + 2 * s)]
    # L
    x1 = -pad - 1.6 * s
    polys += [rect(x1, y0, x1 + w, y0 + 2 * s), rect(x1, y0, x1 + s, y0 + w)]
    # T
    y2 = pad + 0.6 * s
    polys += [rect(-s / 2, y2 + 2 * s - w, s / 2, y2 + 2 * s),
              rect(-w / 2, y2, w / 2, y2 + 2 * s)]
    # parallel bars (like a runway threshold)
    for k in range(4):
        xb = -1.5 * s + k * 0.8 * s
        polys.append(rect(xb, -pad - 2.2 * s, xb + w * 1.5, -pad - 0.6 * s))
    return polys


def x_polygon(marker: HMarker) -> np.ndarray:
    """Return an X of two bars along the H's box diagonals, H strokes, as one outline (m).

    The union of two crossing bars is star-shaped about the centre: its 8 end corners and 4
    inner corners in the order of their angle are its outline.
    """
    h, w, s = marker.height, marker.width, marker.stroke
    a = 0.5 * np.hypot(h, w) - 0.5 * s
    pts = []
    bars = [np.array([w, h]) / np.hypot(w, h), np.array([-w, h]) / np.hypot(w, h)]
    normals = [np.array([-d[1], d[0]]) for d in bars]
    for d, n in zip(bars, normals):
        pts += [e * a * d + side * s / 2 * n for e in (-1, 1) for side in (-1, 1)]
    A = np.array(normals)
    pts += [np.linalg.solve(A, [p * s / 2, q * s / 2]) for p in (-1, 1) for q in (-1, 1)]
    pts = np.array(pts)
    return pts[np.argsort(np.arctan2(pts[:, 1], pts[:, 0]))]


def t_polygon(marker: HMarker) -> np.ndarray:
    """Return a T: the H's width across its top, one leg stroke down its middle (metres)."""
    h, w, s, c = marker.height / 2, marker.width / 2, marker.stroke / 2, marker.crossbar
    return np.array([[-s, -h], [s, -h], [s, h - c], [w, h - c], [w, h], [-w, h],
                     [-w, h - c], [-s, h - c]])


def tag_layers(cells: tuple[tuple[int, ...], ...], side: float,
               quiet_cells: float = 2.0) -> list[tuple[str, list[np.ndarray]]]:
    """Return a square fiducial (ArUco, AprilTag) as layers: sheet, ink, paper cells by row.

    ``cells`` is the tag's grid including its black border (1 = ink), row 0 at marker +y and
    column 0 at -x (the tag image seen from above); ``side`` the black square's side, metres,
    centred on the marker origin; ``quiet_cells`` the white margin of the sheet around it.
    The black square is inked whole and the white cells painted over it in runs along each
    row (runs in a row never touch, so each row is one layer without shared edges).
    """
    n = len(cells)
    if n < 3 or any(len(row) != n for row in cells):
        raise ValueError('tag cells must be a square grid of at least 3 x 3')
    c = side / n
    h = side / 2
    m = h + quiet_cells * c
    layers = [('sheet', [rect(-m, -m, m, m)]), ('ink', [rect(-h, -h, h, h)])]
    for i, row in enumerate(cells):
        y1 = h - i * c
        runs, j = [], 0
        while j < n:
            if row[j]:
                j += 1
                continue
            k = j
            while k < n and not row[k]:
                k += 1
            runs.append(rect(-h + j * c, y1 - c, -h + k * c, y1))
            j = k
        if runs:
            layers.append(('paper', runs))
    return layers
