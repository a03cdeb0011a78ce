# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""Our clock as a line of the autopilot's boot clock, fitted to when its samples arrive.

The autopilot stamps its messages with its boot time, whose clock need not tick at our rate
(PX4's SIH simulator ran at 0.88x wall time), and a link delays them by varying amounts or
holds them back and delivers them in a burst. The fit takes the least-delayed samples (the
lower envelope of receipt - boot), so that what a link held back changes nothing, and starts
again when our clock jumps (sim time restarted, a bag looped, the wall clock was set).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ClockFit:
    """Our clock as a line of the autopilot's boot clock: ``ours = offset_s + rate * boot``.

    ``rate`` is our seconds per autopilot second (1/0.88 for an autopilot running at 0.88x
    wall time); ``offset_s`` includes the smallest transport delay seen.
    """

    offset_s: float
    rate: float

    def to_boot(self, ours_s: float) -> float:
        """Our time (seconds) -> the autopilot's boot time (seconds)."""
        return (ours_s - self.offset_s) / self.rate


#: Rates (our seconds per autopilot second) outside this are not a clock, they are a fault.
RATE_LIMITS = (0.5, 2.0)
#: A step of (receipt - boot time) between consecutive samples beyond this (seconds, plus what
#: the largest allowed rate explains over their boot-time gap) means our clock jumped: sim time
#: restarted, a bag looped, the wall clock was set. The clock fit starts again. A step back is
#: a jump at once (no delay makes a sample arrive early); a step forward is also what a link
#: that held samples back and delivers them in a burst looks like, see CLOCK_JUMP_CONFIRM_S.
CLOCK_JUMP_S = 1.0
#: A step forward is a jump of our clock only when the samples of the following this many
#: seconds (our clock) all arrive more than CLOCK_JUMP_S later than the clock fit from before
#: it says. A burst of held-back samples drains sooner and is followed by samples on time:
#: restarting the fit from the burst's delayed samples cost seconds of vehicle state.
CLOCK_JUMP_CONFIRM_S = 0.5
#: ... and only if over those seconds the samples arrived at least this fraction of the clock
#: fit's pace: a backlog drains faster (a 57600-baud radio emptying its buffer: about half).
#: The clock fit tells a backlog's run of samples from the clock's by the same pace.
JUMP_PACE = 0.8
#: After a step forward, samples are on time again when they arrive within this (seconds) of
#: the clock fit from before it.
ON_TIME_S = 0.1


class ClockHistory:
    """The (boot, receipt) times of the last ``clock_window_s`` of samples, and their fit.

    Not thread-safe: :class:`~.vehicle_state.VehicleState` calls it under its lock.

    Args:
        clock_window_s: how much history the fit uses, autopilot seconds.
        min_rate_span_s: the history needed before the rate is estimated, autopilot seconds
            (the rate is 1 until then).
    """

    def __init__(self, clock_window_s: float, min_rate_span_s: float) -> None:
        self.clock_window_s = clock_window_s
        self.min_rate_span_s = min_rate_span_s
        self._clock: deque[tuple[float, float]] = deque()  # (boot, receipt), seconds
        self._fit: ClockFit | None = None
        self._fit_stale = True
        # A step forward not yet judged: (our clock fit before it, receipt and boot time of its
        # first sample).
        self._ahead: tuple[ClockFit, float, float] | None = None

    def clear(self) -> None:
        """Forget every sample (the autopilot rebooted: its boot clock starts again)."""
        self._clock.clear()
        self._ahead = None
        self._fit_stale = True

    def add(self, t: float, receipt_s: float) -> None:
        """Add a sample stamped ``t`` (boot time) received at ``receipt_s`` (ours), seconds."""
        self._judge_clock_step(t, receipt_s)
        self._clock.append((t, receipt_s))
        while self._clock and t - self._clock[0][0] > self.clock_window_s:
            self._clock.popleft()
        self._fit_stale = True

    @property
    def judging(self) -> bool:
        """Tell whether a step forward of the receipts is being judged (a backlog or a jump)."""
        return self._ahead is not None

    def fit(self) -> ClockFit | None:
        """Return the fit of our clock against the autopilot's (None before any sample)."""
        if self._fit_stale:
            self._fit = _fit_clock(self._clock, self.min_rate_span_s)
            self._fit_stale = False
        return self._fit

    def _judge_clock_step(self, t: float, receipt_s: float) -> None:
        """Forget the clock history before a jump of our clock (see ``CLOCK_JUMP_S``).

        A line through pairs from both sides of a jump would map image times to the wrong
        vehicle state; the state itself (boot time) holds.
        """
        if not self._clock:
            return
        if self._ahead is not None:
            before, since, since_boot = self._ahead
            late = receipt_s - (before.offset_s + before.rate * t)
            if late > ON_TIME_S:
                # Samples arriving faster than the autopilot takes them are a backlog draining,
                # however long it lasts; after a jump of our clock they come at its rate.
                paced = receipt_s - since >= JUMP_PACE * before.rate * (t - since_boot)
                if late > CLOCK_JUMP_S and receipt_s - since > CLOCK_JUMP_CONFIRM_S and paced:
                    # Ahead all along: our clock went forward at the step.
                    self._clock = deque(c for c in self._clock if c[1] >= since)
                    self._ahead = None
                return
            # On time again: the step was samples held back, not a jump (or our clock has
            # since gone back behind the old fit, a jump after all). Not before: the last
            # second of a backlog would fill the clock window with samples late by up to it.
            self._ahead = None
            if late < -CLOCK_JUMP_S:
                self._clock.clear()
            return
        last_boot, last_receipt = self._clock[-1]
        gap = t - last_boot
        step = receipt_s - last_receipt - gap
        allowed = CLOCK_JUMP_S + (RATE_LIMITS[1] - 1.0) * abs(gap)
        if step < -allowed:
            self._clock.clear()
        elif step > allowed:
            before = _fit_clock(self._clock, self.min_rate_span_s) or \
                ClockFit(last_receipt - last_boot, 1.0)
            self._ahead = (before, receipt_s, t)


def _fit_clock(samples: deque, min_rate_span_s: float, bin_s: float = 0.25) -> ClockFit | None:
    """Fit ``receipt = offset + rate * boot`` under every sample (the least-delayed ones).

    The line is an edge of the lower convex hull of each bin's least-delayed sample, the one
    of the clock (``_supporting_rate``): samples a link held back and delivers in a burst move
    neither rate nor offset, so a query while they arrive maps to the boot time its image was
    taken at, past the newest sample, and is not answered rather than answered with an
    earlier moment's state.
    """
    if not samples:
        return None
    data = np.array(samples)
    boot, receipt = data[:, 0], data[:, 1]
    # Work relative to the newest sample: receipts are ~1.7e9 s, boot times small.
    b0, r0 = boot.max(), receipt.max()
    x, y = boot - b0, receipt - r0
    keep = _lowest_per_bin(np.floor(x / bin_s).astype(int), y - x)
    xk, yk = x[keep], y[keep]
    rate = 1.0
    if xk.max() - xk.min() >= min_rate_span_s:
        rate = _supporting_rate(xk, yk, max(2, int(min_rate_span_s / bin_s)))
        if rate is None:
            return None
    offset = float(np.min(y - rate * x))
    return ClockFit(offset_s=float(r0 + offset - rate * b0), rate=float(rate))


#: How far above a candidate clock line (seconds) a bin's least-delayed sample still counts
#: as on it: the jitter of the smallest delay within a bin.
SUPPORT_TOL_S = 0.02


def _supporting_rate(x: np.ndarray, y: np.ndarray, min_support: int) -> float | None:
    """Return the slope of the clock's edge of the lower hull of (x, y), None if none is one.

    Candidates: hull edges whose slope is a clock (``RATE_LIMITS``) and that at least
    ``min_support`` points lie on (within ``SUPPORT_TOL_S``). The best supported is taken,
    unless a well-supported edge is steeper by more than ``1 / JUMP_PACE``: a backlog drains
    slower in our clock than the autopilot's clock ticks, so of two straight runs of samples
    the steeper is the clock.
    """
    hull: list[tuple[float, float]] = []
    for px, py in sorted(zip(x.tolist(), y.tolist())):
        while len(hull) >= 2:
            (ax, ay), (bx, by) = hull[-2], hull[-1]
            if (bx - ax) * (py - ay) - (by - ay) * (px - ax) > 0.0:
                break               # a left turn: b stays on the lower hull
            hull.pop()
        hull.append((px, py))
    candidates = []                 # (support, slope)
    for (ax, ay), (bx, by) in zip(hull, hull[1:]):
        slope = (by - ay) / (bx - ax)
        if RATE_LIMITS[0] <= slope <= RATE_LIMITS[1]:
            on = int(np.count_nonzero(y - (ay + slope * (x - ax)) <= SUPPORT_TOL_S))
            if on >= min_support:
                candidates.append((on, slope))
    if not candidates:
        return None
    best = max(candidates)
    while True:
        steeper = [c for c in candidates if c[1] * JUMP_PACE > best[1]]
        if not steeper:
            return best[1]
        best = max(steeper)


def _lowest_per_bin(bins: np.ndarray, residual: np.ndarray) -> np.ndarray:
    """Return the indices of the smallest residual in each bin."""
    order = np.lexsort((residual, bins))
    first = np.ones(len(order), dtype=bool)
    first[1:] = bins[order][1:] != bins[order][:-1]
    return order[first]
