# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""Geometry of the helipad identification marking "H".

Marker frame (a fixed contract, metres): origin at the centre of the H (the centre of the cross
arm), +x along the cross arm, +y along the legs, +z out of the pad toward the sky, right-handed.

Line set A holds the four lines parallel to the cross arm (constant y, ordered by decreasing y:
outer top, cross-arm top, cross-arm bottom, outer bottom); line set B the four lines parallel to
the legs (constant x, ordered by increasing x: left outer, left inner, right inner, right outer).
This is the paper's numbering: ``p_ij = A_i ∩ B_j`` (here 0-based, ``grid[i, j]``).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from .errors import MarkerError


#: How the H is painted: ``light`` (a bright H on a darker pad, ICAO), ``dark`` (a dark H on a
#: light pad, e.g. printed), or ``auto`` (either).
POLARITIES = ('auto', 'light', 'dark')

#: The H's symmetry, a half turn about the marker z axis (x and y negated): the marking maps onto
#: itself, so the rotations R and R @ HALF_TURN are the same observation, and the points
#: X @ HALF_TURN (rows, marker frame) are the same points of the H turned.
HALF_TURN: np.ndarray = np.diag([-1.0, -1.0, 1.0])
HALF_TURN.setflags(write=False)

#: Indices (i, j) into the 4×4 grid of the 12 outline corners, counter-clockwise seen from +z,
#: starting at the bottom-left outer corner. The other four grid points, (1, 0), (1, 3), (2, 0),
#: (2, 3), lie on the outer leg edges at the cross-arm heights and are not corners.
OUTLINE_GRID_INDEX: tuple[tuple[int, int], ...] = (
    (3, 0), (3, 1), (2, 1), (2, 2), (3, 2), (3, 3),
    (0, 3), (0, 2), (1, 2), (1, 1), (0, 1), (0, 0),
)

#: The same corners as indices into the 16 grid points in row order (``grid.reshape(16, -1)``):
#: one fancy index picks them all.
OUTLINE_GRID_POINTS: np.ndarray = np.array([4 * i + j for i, j in OUTLINE_GRID_INDEX])
OUTLINE_GRID_POINTS.setflags(write=False)

#: Whether each outline corner is convex (True) or a re-entrant corner of the cross arm (False).
OUTLINE_CONVEX: tuple[bool, ...] = tuple(
    not (i in (1, 2) and j in (1, 2)) for i, j in OUTLINE_GRID_INDEX)

#: For each of the 12 outline sides (corner k to corner k+1): ('A', i) or ('B', j), the marker line
#: it lies on.
OUTLINE_SIDE_LINE: tuple[tuple[str, int], ...] = tuple(
    ('A', a[0]) if a[0] == b[0] else ('B', a[1])
    for a, b in zip(OUTLINE_GRID_INDEX, OUTLINE_GRID_INDEX[1:] + OUTLINE_GRID_INDEX[:1]))


def grid_to_corners(grid: np.ndarray) -> np.ndarray:
    """Return the (12, k) outline corners of a (4, 4, k) or (16, k) grid, grid units.

    In :data:`OUTLINE_GRID_INDEX` order; a copy (one index picks all twelve).
    """
    return np.asarray(grid).reshape(16, -1)[OUTLINE_GRID_POINTS]


def cross_ratio(points: np.ndarray) -> float | np.ndarray:
    """Cross ratio CR(a, b, c, d) = (|ab|·|cd|) / (|ac|·|bd|) of four (nearly) collinear points.

    Args:
        points: (4, D) array, in order along the line (any units; the ratio is unitless), or
            (..., 4, D) for many rows of four at once.

    Returns:
        The cross ratio (a float; an array of shape ``...`` for stacked rows); invariant under
        perspective projection.
    """
    p = np.asarray(points, dtype=float)

    def dist(i: int, j: int) -> np.ndarray:
        return np.linalg.norm(p[..., j, :] - p[..., i, :], axis=-1)

    cr = dist(0, 1) * dist(2, 3) / (dist(0, 2) * dist(1, 3))
    return float(cr) if p.ndim == 2 else cr


@dataclass(frozen=True)
class HMarker:
    """An H marking: overall height (leg length) and width, leg stroke and cross-arm thickness.

    Defaults are the ICAO identification marking: 3.0 m tall, 1.8 m wide, 0.4 m strokes.
    All lengths in metres.
    """

    height: float = 3.0
    width: float = 1.8
    stroke: float = 0.4
    crossbar: float = 0.4

    def __post_init__(self) -> None:
        values = (self.height, self.width, self.stroke, self.crossbar)
        if not all(np.isfinite(v) and v > 0 for v in values):
            raise MarkerError(f'marker dimensions must be finite and > 0, got {values}')
        if 2 * self.stroke >= self.width:
            raise MarkerError(
                f'two leg strokes ({2 * self.stroke} m) must be narrower than the width '
                f'({self.width} m)')
        if self.crossbar >= self.height:
            raise MarkerError(
                f'cross-arm thickness ({self.crossbar} m) must be less than the height '
                f'({self.height} m)')

    @classmethod
    def helideck(cls) -> 'HMarker':
        """Return the offshore helideck H: 4.0 m tall, 3.0 m wide, 0.75 m strokes."""
        return cls(height=4.0, width=3.0, stroke=0.75, crossbar=0.75)

    @cached_property
    def line_x(self) -> np.ndarray:
        """Return the x of the four B lines (increasing), metres."""
        w, s = self.width / 2, self.stroke
        return np.array([-w, -w + s, w - s, w])

    @cached_property
    def line_y(self) -> np.ndarray:
        """Return the y of the four A lines (decreasing, the paper's order), metres."""
        h, c = self.height / 2, self.crossbar / 2
        return np.array([h, c, -c, -h])

    @cached_property
    def grid(self) -> np.ndarray:
        """(4, 4, 3) grid points ``grid[i, j] = A_i ∩ B_j`` in the marker frame (z = 0), metres."""
        g = np.zeros((4, 4, 3))
        g[:, :, 0] = self.line_x[None, :]
        g[:, :, 1] = self.line_y[:, None]
        g.setflags(write=False)
        return g

    @cached_property
    def grid_points(self) -> np.ndarray:
        """(16, 3) grid points in row-major order (index 4 i + j), marker frame, metres."""
        return self.grid.reshape(16, 3)

    @cached_property
    def corners(self) -> np.ndarray:
        """(12, 3) outline corners in :data:`OUTLINE_GRID_INDEX` order, marker frame, metres."""
        c = grid_to_corners(self.grid)
        c.setflags(write=False)
        return c

    @property
    def cross_ratio_a(self) -> float:
        """Cross ratio of the four grid points along an A line (ICAO: 0.0816; paper: 0.082)."""
        return cross_ratio(self.grid[0])

    @property
    def cross_ratio_b(self) -> float:
        """Cross ratio of the four grid points along a B line (ICAO: 0.585)."""
        return cross_ratio(self.grid[:, 0])

    @property
    def size(self) -> float:
        """Return the larger outer dimension, metres."""
        return max(self.height, self.width)

    def polygon(self) -> np.ndarray:
        """(12, 2) outline corners (x, y) in the marker plane, metres, counter-clockwise."""
        return self.corners[:, :2].copy()
