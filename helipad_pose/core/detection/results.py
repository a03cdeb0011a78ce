# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""What the detector's stages hand each other: small dataclasses instead of tuples."""

from __future__ import annotations

from contextlib import contextmanager
from dataclasses import dataclass, field
import time
from typing import Any, Iterator

import numpy as np


@dataclass(frozen=True)
class Region:
    """A traced region outline (stage 1).

    Attributes:
        points: (N, 2) closed outline, raw full-image pixels.
        sign: +1 for a region brighter than its surroundings, -1 for a darker one.
        scale: full-image pixels per pixel of the image it was traced on (1, 2, 4 ...).
        span_px: largest extent of the bounding box, full-image pixels.
    """

    points: np.ndarray
    sign: int
    scale: float
    span_px: float

    @property
    def traced_span_px(self) -> float:
        """Extent in the pixels it was traced at (what decides whether to retrace)."""
        return self.span_px / self.scale


@dataclass(frozen=True)
class EdgeSamples:
    """Sub-pixel edge points around a 12-vertex outline (stage 3).

    Attributes:
        points: (N, 2) edge points, ideal pixels.
        side: (N,) the outline side (0-11, OUTLINE order) each point lies on.
        contrast: (N,) the step across each edge point, grey levels.
        support: fraction of all profiles that found a clean edge.
        sign: +1 when the H is brighter than its surroundings, -1 when darker.
        width_px: (A, B) median 10-90 % rise distance (blur) of the edges on the A lines (leg
            ends, cross-arm sides) and on the B lines (leg sides), pixels: motion blur widens
            the edges across its direction only. From these profiles, which show at most a
            blur of about a stroke; the detector widens it with :func:`edges.blur_width`.
    """

    points: np.ndarray
    side: np.ndarray
    contrast: np.ndarray
    support: float
    sign: float
    width_px: tuple[float, float]


@dataclass(frozen=True)
class MarkerLines:
    """The 8 marker lines fitted to the edge points (stage 3).

    Lines are homogeneous (a, b, c), normalized camera coordinates; ``lines_*`` each fitted
    through one vanishing point, ``free_*`` one by one.
    """

    lines_a: np.ndarray
    lines_b: np.ndarray
    free_a: np.ndarray
    free_b: np.ndarray
    grid: np.ndarray          # (4, 4, 2) normalized, A_i ∩ B_j
    rms_a: np.ndarray         # (4,) RMS edge-point distance to each A line, ideal pixels
    rms_b: np.ndarray
    edges: EdgeSamples
    thin: bool = False        # a line rests on two edge points only

    @property
    def contrast(self) -> float:
        """Median edge step, grey levels."""
        c = self.edges.contrast
        n = len(c)
        part = np.partition(c, ((n - 1) // 2, n // 2))     # numpy's median, without its overhead
        return float(0.5 * (part[(n - 1) // 2] + part[n // 2]))


@dataclass(frozen=True)
class Hypothesis:
    """An H outline fitted to edge segments.

    Attributes:
        outline: (12, 2) projected marker corners, ideal pixels, OUTLINE order.
        homography: (3, 3) marker plane (metres) -> ideal pixels.
        coverage: fraction of the outline's length (image) along which segments were found.
        sign: +1 light marking, -1 dark.
    """

    outline: np.ndarray
    homography: np.ndarray
    coverage: float
    sign: int


@dataclass(frozen=True)
class Rejection:
    """Why a candidate was dropped.

    Attributes:
        stage: 'edges', 'lines', 'checks', 'pose' or 'verify'.
        reason: a short key ('edge_support', 'cross_ratio', 'reprojection' ...; 'uncertain':
            the pixels measured the H, its covariance too large to publish).
        message: what a person reads (diagnostics, ``SearchOutcome.rejection``).
    """

    stage: str
    reason: str
    message: str

    def __str__(self) -> str:
        return self.message


@dataclass
class Candidate:
    """An H found in the image, before pose.

    Coordinates are *normalized* (undistorted rays) unless named ``_px`` (raw-image pixels).
    Grid and lines follow the marker numbering: ``grid[i, j] = A_i ∩ B_j``. ``lines_a`` and
    ``lines_b`` are fitted per set through one vanishing point each (the lines are parallel on
    the ground).
    """

    lines_a: np.ndarray          # (4, 3) homogeneous, normalized coordinates
    lines_b: np.ndarray          # (4, 3)
    grid: np.ndarray             # (4, 4, 2) normalized
    weights: np.ndarray          # (4, 4) relative confidence of each grid point
    polarity: str                # 'light' or 'dark': the H is brighter / darker
    contrast: float              # median edge step, grey levels
    edge_support: float          # fraction of edge samples that found an edge
    cross_ratios: tuple[float, float]   # measured (A, B)
    outline_px: np.ndarray       # (12, 2) the coarse outline it came from, raw pixels
    #: The same lines fitted one by one, without the common vanishing point (what the paper's
    #: method, which averages pairwise intersections, is fed).
    free_lines_a: np.ndarray | None = None
    free_lines_b: np.ndarray | None = None
    #: Median 10-90 % edge rise distance (blur) of the more blurred line set, pixels.
    edge_width_px: float = 0.0
    #: How far every edge of the H was found moved out of its paint (A lines, B lines), ideal
    #: pixels (blur through a tone curve, clipping, ink spread); ``lines_*`` and ``grid`` are
    #: corrected for it.
    growth_px: tuple[float, float] = (0.0, 0.0)
    #: What each of the 8 lines rests on (:class:`~helipad_pose.core.pose.uncertainty.
    #: LineEvidence`): the pose's χ² and covariance come from it.
    evidence: Any = None
    #: Why the lines alone do not vouch for the marking ('' when they do), and the pose is
    #: published only where the photometric fit confirms it: a line rests on two edge points
    #: (its set's cross ratio barely tested), or a clipped light H grew beyond what its blur
    #: explains (bloom).
    unconfirmed: str = ''


STAGES = ('regions', 'shape', 'hypotheses', 'edges', 'lines', 'checks', 'verify')


@dataclass
class StageTimes:
    """Wall time spent per detector stage (milliseconds) and what each stage passed on."""

    ms: dict[str, float] = field(default_factory=lambda: dict.fromkeys(STAGES, 0.0))
    regions: int = 0          # traced outlines kept for the shape test
    shapes: int = 0           # H-shaped outlines (candidates refined)
    accepted: int = 0

    @contextmanager
    def stage(self, name: str) -> Iterator[None]:
        t0 = time.perf_counter()
        try:
            yield
        finally:
            self.ms[name] += (time.perf_counter() - t0) * 1e3

    def add(self, other: StageTimes) -> None:
        for k, v in other.ms.items():
            self.ms[k] = self.ms.get(k, 0.0) + v
        self.regions += other.regions
        self.shapes += other.shapes
        self.accepted += other.accepted
