# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""The detector's settings: every threshold it uses, named and documented once."""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from ..marker import POLARITIES


@dataclass(frozen=True)
class DetectorConfig:
    """Detector settings; the defaults suit 640×480 to 4K cameras.

    Regions (stage 1):
        polarity: ``auto``, ``light`` (bright H on a darker pad, ICAO) or ``dark`` (dark H).
        min_size_px: smallest H outline extent considered, pixels.
        max_trace_px: frames larger than this (longer side, pixels) are traced on a half-size
            copy (repeatedly); the edges are still measured at full resolution. The wide
            pass looks for the H's that trace well coarsely (640x480 frames are traced at
            320x240, 1280x720 at 320x180, 1920x1080 at 480x270: about half the time of a
            full-resolution trace, and fewer outlines of clutter to test); when it finds
            none, the fine pass traces the frame again at up to ``small_max_trace_px``
            (wide and narrow windows) and retraces the outlines small at their traced
            scale: frames without an H cost more (about a quarter, measured).
        window_fraction: local-mean window as a fraction of the smaller traced image side.
        threshold_offset: grey levels above/below the local mean that count as H (raised on
            busy ground to 1.5 × the fine-scale noise).
        clutter_trace_px: the fine-scale noise is measured on the frame at the size it would
            be traced at with this ``max_trace_px``, halved: over the same ground whatever
            the scale the regions are traced at.
        min_contrast: smallest H-to-background step at the edges, grey levels.
        min_compactness: smallest perimeter² / area of a traced outline (an H's is about 60,
            above 40 even at 65° tilt; a square's 16, a 5:1 bar's 29): clutter is dropped
            in bulk before any per-outline work.
        small_window_px: a second, fine pass thresholds against the mean over this window
            (full-image pixels): small H's whose local mean over the wide window is dominated
            by a white sheet or a pad around them (thin strokes that do not stand out).
        small_max_px: regions of the fine pass larger than this are left to the wide pass.
        small_max_trace_px: the fine pass traces areas up to this size (longer side, pixels)
            at full resolution, larger ones on half-size copies (never coarser than the wide
            pass): a 24 px H in a halved 1280×720 frame is traced at 12 px, with strokes of
            1.5 px, and lost.
            It doubles the time of a 1280×720 frame without an H (measured: 15 -> 30 ms);
            1920×1080 frames stay halved (31 -> 76 ms at full resolution).

    Shape (stage 2):
        retrace_below_px: outlines smaller than this *at the scale they were traced at* are
            traced again on an upsampled crop (thin strokes lose their corners in a coarse
            trace).
        min_solidity, max_solidity: area over convex-hull area of an H outline.
        outline_fit_px, outline_fit_fraction: the largest RMS distance (px, or fraction of the
            outline's extent, whichever is larger) between a traced 12-gon and the marker
            outline mapped onto it by one homography.

    Hypotheses from edge segments (for H's no threshold leaves as one region):
        stroke_parallel_deg: largest angle between the two sides of a stroke (leg, cross arm).
        arm_perpendicular_deg: least angle between a leg's and the cross arm's axes.
        min_stroke_px: narrowest stroke considered, ideal pixels.
        min_stroke_side_px: shortest segment taken as a side of a stroke, ideal pixels.
        min_outline_coverage: least fraction of the outline's length its segments must cover.
        max_seeds: seeds refitted at most (best first, by a first look at their coverage).
        outline_fit_passes: assignments and refits of the outline to the segments.

    Edges and lines (stage 3):
        min_edge_support: fraction of edge samples per candidate that must find a clean edge.
        refine_iterations: re-sampling passes around the fitted corners (at most; they stop
            when the corners move less than 0.05 px). Outlines traced halved start further
            off: with three, small far H's (45-65 px) ended less accurate (orientation error
            p95 3.9 -> 4.0 deg, mean 1.07 -> 1.21 deg beyond 25 m); four give 3.3 and 0.92.

    Checks (stage 4):
        edge_bias_px: least systematic edge displacement (ink spread, threshold) the
            cross-ratio test allows for, pixels.
        edge_bias_per_width: the allowed edge displacement grows with the measured edge width
            (blur, motion blur, defocus): bias = max(edge_bias_px, this × width), width being
            the 10-90 % rise distance of the edge profiles, pixels, per line set (motion blur
            widens only the edges across its direction; the points along A lines follow the
            B lines' edges and the other way round). A camera's tone curve (gamma 2.2) moves
            the halfway crossing of a blurred edge by 0.2-0.35 of that width, widening bright
            strokes and thinning dark ones: motion-blurred frames whose lines fit well were
            rejected with a fixed allowance. 0.15 passes 9 px motion blur through gamma 2.2,
            real motion-blurred frames of a printed H need 0.16-0.18; 0.22 let the helideck H
            pass for an ICAO H once in the bundled 'harder' bag until the photometric fit
            checked the marking's proportions; with that check, 0.4 finds 33 of 48 motion-
            blurred condition frames (15 with 0.2), none wrong, and the 'harder' bag's
            helideck H is still refused as an ICAO one in all 100 frames.
        clipped_bias_per_width: the same where the H's paint is clipped at the sensor's
            white level (overexposure): the halfway crossing of a clipped, blurred edge lies
            further out, by about 0.45 of the edge width for paint 4x over the white level.
        max_candidates: stop after this many shape candidates per image (bounds the time).
    """

    polarity: str = 'auto'
    min_size_px: float = 16.0
    max_trace_px: int = 600
    window_fraction: float = 0.25
    threshold_offset: float = 6.0
    clutter_trace_px: int = 1000
    min_contrast: float = 12.0
    min_compactness: float = 30.0
    small_window_px: float = 41.0
    small_max_px: float = 120.0
    small_max_trace_px: int = 1280
    retrace_below_px: float = 90.0
    min_solidity: float = 0.12
    max_solidity: float = 0.85
    outline_fit_px: float = 2.0
    outline_fit_fraction: float = 0.04
    stroke_parallel_deg: float = 20.0
    arm_perpendicular_deg: float = 35.0
    min_stroke_px: float = 1.5
    min_stroke_side_px: float = 6.0
    min_outline_coverage: float = 0.55
    max_seeds: int = 24
    outline_fit_passes: int = 5
    min_edge_support: float = 0.5
    refine_iterations: int = 4
    edge_bias_px: float = 0.5
    edge_bias_per_width: float = 0.4
    clipped_bias_per_width: float = 0.6
    max_candidates: int = 40

    def __post_init__(self) -> None:
        if self.polarity not in POLARITIES:
            raise ValueError(f'polarity must be one of {POLARITIES}, got {self.polarity!r}')
        for f in fields(self):
            if f.name == 'polarity':
                continue
            v = getattr(self, f.name)
            if not (np.isfinite(v) and v >= 0):
                raise ValueError(f'{f.name} must be finite and >= 0, got {v}')
        if not 0 < self.window_fraction <= 1:
            raise ValueError('window_fraction must be in (0, 1]')
        if not 0 < self.min_solidity < self.max_solidity <= 1:
            raise ValueError('need 0 < min_solidity < max_solidity <= 1')
        if (min(self.max_trace_px, self.small_max_trace_px, self.clutter_trace_px) < 64
                or self.refine_iterations < 1 or self.max_candidates < 1):
            raise ValueError('max_trace_px, small_max_trace_px and clutter_trace_px >= 64, '
                             'refine_iterations >= 1 and max_candidates >= 1 are required')


@dataclass(frozen=True)
class StreamSearch:
    """How a frame of a stream (a track's) is searched, where the next frame is another chance.

    With it, an H the pixels measured but refused as too uncertain (reason 'uncertain') ends
    the search before the edge segments, as a found one does: they would trace it again (an
    acquisition at 20 m spent 320 ms refusing one H six times, 50 ms where it passed, and a
    flight's poses stopped for 2.6 s). In a single image they can start a fit that passes
    (1 of 48 motion-blurred frames, 3.9 degrees off), so a search without one keeps them.

    Attributes:
        fine_pass: the fine pass even where the coarse one found an H (an acquisition: it finds
            the H's the coarse pass misses beside another; a tenth of the edge segments' time).
        edge_segments: the edge segments where the passes before found nothing. They cost
            4-5x the rest of a search of a frame without an H (180-250 ms at 640x480): a
            tracker runs them only now and then (see ``TrackingConfig.edge_interval_s``).
        tone_curve: the tone curve the stream's photometric fits told, or None (with
            ``tone_curve='auto'``, the fit is then made in that curve alone).
    """

    fine_pass: bool = False
    edge_segments: bool = True
    tone_curve: str | None = None
