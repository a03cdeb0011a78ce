# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""The node's counters for diagnostics: rates, latency, drops, and frames lost upstream.

Frames lost before the callback (in DDS, or overwritten in a depth-1 queue) never reach the
node, so they are inferred from the image stream itself: a camera stamps its frames at a
steady rate, so a gap of n frame periods between two consecutive stamps means n - 1 frames
are missing. The period is ``expected_rate_hz`` when given, else estimated from the stamps.

Two more things the stream itself tells: how late its frames arrive (the *stamp lag*: the
node's clock at receipt minus the image's stamp, whose least value over the window is the
camera's clock offset plus the fastest transport), and which frames repeat an earlier picture
(a frozen driver; :mod:`helipad_pose.core.repeats`).

Threads: the executor thread adds inputs and drops, the worker adds results and rejections,
the diagnostics timer reads snapshots: every field is read and written under ``self.lock``.
"""

from __future__ import annotations

from collections import deque
import math
import threading
import time

import numpy as np


#: A stamp gap longer than this is a pause of the stream (or a restart), not lost frames.
PAUSE_NS = 1_000_000_000
#: The camera's clock is judged on the lags of at least this many frames (the window's, or
#: the last ones received when the window holds fewer: a slow camera, a pause).
MIN_LAG_FRAMES = 5
#: A frame stamped this far after its receipt (the node's clock) means the camera's clock is
#: ahead: its age cannot be known (the bridge would take it for that much younger), so it is
#: not measured. The bridge refuses poses stamped so far in the future, too.
STAMP_AHEAD_S = 0.05


def clock_refusal(median_lag_s: float, ahead_s: float, max_lag_s: float) -> tuple[str, bool]:
    """Return why a frame's age is unknown ('' when it is known), and whether that is a fault.

    Args:
        median_lag_s: :meth:`NodeStats.median_lag_s`, seconds (NaN: not judged yet).
        ahead_s: the frame's (corrected) stamp minus the node's clock at its receipt, s.
        max_lag_s: the node's ``max_stamp_lag_s``, seconds.
    """
    # The node's clock at receipt lags at times (a /clock message waiting behind an image in
    # the executor, a simulator's clock published in steps at a speed-up): a frame ahead of it
    # is refused only while the median lag says the camera's clock is ahead, not for a late
    # clock (refusing every frame 50 ms ahead took a moving-pad flight's poses every 0.3-0.5 s,
    # and it landed 121 m off). Once the median says the camera's clock is ahead, no frame's
    # age is known, however near the node's clock happens to be to its stamp. Before it says
    # anything (the stream's first frames) a frame that looks fresh may be a late one of a
    # clock ahead (a camera 0.2 s ahead had its first frame, late, sent 0.33 s old); one
    # stamped further back cannot pass for fresh.
    if math.isnan(median_lag_s):
        if -ahead_s < max_lag_s:
            return (f"one of the stream's first {MIN_LAG_FRAMES} frames, stamped "
                    f'{-ahead_s:.3f} s before it arrived: its age is known once the '
                    "camera's clock is; not measured"), False
        return '', False
    if median_lag_s < -STAMP_AHEAD_S or (ahead_s > STAMP_AHEAD_S and median_lag_s < 0.0):
        return (f"stamped {ahead_s:.3f} s after it arrived (the camera's clock ahead of the "
                f"node's? median lag {median_lag_s:.3f} s): its age is unknown; not measured"
                ), True
    return '', False


#: Longest 'last rejection' kept for diagnostics, characters (one line, whatever the cause).
MAX_REASON = 160


def _short(reason: str) -> str:
    line = ' '.join(str(reason).split())
    return line if len(line) <= MAX_REASON else line[:MAX_REASON - 3] + '...'


class StampGaps:
    """Frames missing from a stream, inferred from the gaps between consecutive header stamps.

    Args:
        expected_period_ns: the frame period, integer nanoseconds; None to estimate it from
            the stamps (the median gap, each divided by its whole number of periods, over
            the last ``history`` gaps; needs ``min_gaps`` of them).
    """

    def __init__(self, expected_period_ns: int | None = None, history: int = 64,
                 min_gaps: int = 8) -> None:
        self.expected_period_ns = expected_period_ns
        self.min_gaps = min_gaps
        self._gaps: deque[int] = deque(maxlen=history)
        self._last: int | None = None
        # The estimate for the gaps as they are (None: not made since the last gap). Every
        # diagnostics snapshot asks it once per gap in its window: made afresh each time, the
        # 150 estimates of a 30 Hz stream held the statistics' lock for 10-20 ms once a
        # second, and the frame behind it made the soak's latency tail.
        self._estimate: tuple[float | None] | None = None

    def add(self, stamp_ns: int) -> int | None:
        """Record one frame's stamp; return the gap to the previous one (ns).

        None when the gap does not count: the first frame, a repeated or earlier stamp, a
        pause.
        """
        last, self._last = self._last, stamp_ns
        if last is None or stamp_ns <= last:
            # An earlier stamp: a bag looped or a clock was reset; start again from it.
            self._last = stamp_ns if last is None or stamp_ns < last else last
            return None
        gap = stamp_ns - last
        if gap > PAUSE_NS:
            return None
        self._gaps.append(gap)
        self._estimate = None
        return gap

    def period_ns(self) -> float | None:
        """Return the frame period in force, ns (None while too few gaps are known)."""
        if self.expected_period_ns:
            return float(self.expected_period_ns)
        if self._estimate is None:
            self._estimate = (self._estimated(),)
        return self._estimate[0]

    def _estimated(self) -> float | None:
        if len(self._gaps) < self.min_gaps:
            return None
        gaps = np.asarray(self._gaps, float)
        base = np.percentile(gaps, 10)      # most gaps are one period even with heavy loss
        return float(np.median(gaps / np.maximum(np.rint(gaps / base), 1.0)))

    def missing(self, gap_ns: int) -> int:
        """Frames missing in one gap, with the period in force (0 while it is unknown)."""
        period = self.period_ns()
        return max(0, int(round(gap_ns / period)) - 1) if period else 0


class NodeStats:
    """Counters for diagnostics over a sliding window (seconds of wall time)."""

    def __init__(self, window: float = 5.0, expected_rate_hz: float = 0.0) -> None:
        self.window = window
        self.lock = threading.Lock()
        self.inputs: deque[float] = deque()
        self.processed: deque[tuple[float, bool, float]] = deque()  # (t, detected, latency ms)
        self.gaps: deque[tuple[float, int]] = deque()                # (t, stamp gap ns)
        self.lags: deque[tuple[float, float]] = deque()              # (t, stamp lag s)
        self.last_lags: deque[float] = deque(maxlen=MIN_LAG_FRAMES)  # whatever their age
        self.repeats: deque[float] = deque()                         # t of each repeat
        self.repeated = 0            # frames that repeated an earlier picture
        self.last_repeat = ''
        self.stamps = StampGaps(int(1e9 / expected_rate_hz) if expected_rate_hz > 0 else None)
        self.received = 0
        self.lost_settled = 0        # frames missing in gaps that have left the window
        self.lost_in_dds = 0         # reported by the middleware (message_lost events)
        self.dropped = 0
        self.rejected = 0
        self.last_rejection = ''
        #: What the last rejection was about: 'calibration', 'image' or 'detection'.
        self.last_rejection_kind = ''
        #: How the last processed frame went through the pipeline (diagnostics name -> value).
        self.tracking: dict[str, str] = {}
        self.last_detection_wall: float | None = None
        self.started = time.monotonic()

    def _trim(self, now: float) -> None:
        while self.inputs and now - self.inputs[0] > self.window:
            self.inputs.popleft()
        while self.processed and now - self.processed[0][0] > self.window:
            self.processed.popleft()
        while self.gaps and now - self.gaps[0][0] > self.window:
            self.lost_settled += self.stamps.missing(self.gaps.popleft()[1])
        while self.lags and now - self.lags[0][0] > self.window:
            self.lags.popleft()
        while self.repeats and now - self.repeats[0] > self.window:
            self.repeats.popleft()

    def add_input(self, stamp_ns: int, lag_s: float | None = None) -> None:
        """Record one image received, with its header stamp (integer nanoseconds).

        ``lag_s``: the node's clock at receipt minus the (corrected) stamp, seconds; None
        when the clock has not started (``use_sim_time`` before the first ``/clock``).
        """
        with self.lock:
            now = time.monotonic()
            self.inputs.append(now)
            self.received += 1
            gap = self.stamps.add(stamp_ns)
            if gap is not None:
                self.gaps.append((now, gap))
            if lag_s is not None:
                self.lags.append((now, float(lag_s)))
                self.last_lags.append(float(lag_s))
            self._trim(now)

    def median_lag_s(self) -> float:
        """Return the median stamp lag of at least ``MIN_LAG_FRAMES`` frames, seconds.

        Over the window, or over the last frames received when it holds fewer; NaN until
        that many frames came with a lag (the first frames of a stream: one frame's lag
        cannot tell a camera clock ahead from a slow delivery).
        """
        with self.lock:
            if len(self.lags) >= MIN_LAG_FRAMES:
                return float(np.median([lag for _, lag in self.lags]))
            if len(self.last_lags) == MIN_LAG_FRAMES:
                return float(np.median(self.last_lags))
            return math.nan

    def add_repeat(self, stamp_ns: int, first_ns: int) -> None:
        """Count one frame whose picture is that of the earlier frame stamped ``first_ns``."""
        with self.lock:
            self.repeated += 1
            self.repeats.append(time.monotonic())
            self.last_repeat = (f'stamp {stamp_ns * 1e-9:.3f} s repeats the picture of '
                                f'{first_ns * 1e-9:.3f} s ({(stamp_ns - first_ns) * 1e-9:+.3f} s)')

    def add_drop(self) -> None:
        """Count one frame replaced in the mailbox before the worker took it."""
        with self.lock:
            self.dropped += 1

    def add_lost_in_dds(self, count: int) -> None:
        """Count samples the middleware reports lost (message_lost event)."""
        with self.lock:
            self.lost_in_dds += count

    def add_rejection(self, reason: str, kind: str = 'image') -> None:
        """Count one rejected frame or camera_info and keep its reason (one short line).

        ``kind`` is 'calibration' (no usable camera_info for it) or 'image'.
        """
        with self.lock:
            self.rejected += 1
            self.last_rejection = _short(reason)
            self.last_rejection_kind = kind

    def add_result(self, detected: bool, latency_ms: float, rejection: str = '',
                   tracking: dict[str, str] | None = None) -> None:
        """Record one processed frame.

        Detected or not (and why not), its latency (ms) and how the pipeline processed it
        (diagnostics name -> value).
        """
        with self.lock:
            now = time.monotonic()
            self.processed.append((now, detected, latency_ms))
            if tracking is not None:
                self.tracking = dict(tracking)
            if detected:
                self.last_detection_wall = now
            else:
                self.last_rejection = _short(rejection)
                self.last_rejection_kind = 'detection'

    def snapshot(self) -> dict:
        with self.lock:
            now = time.monotonic()
            self._trim(now)
            span = min(self.window, max(now - self.started, 1e-3))
            lat = [p[2] for p in self.processed]
            det = [p[1] for p in self.processed]
            lost_window = sum(self.stamps.missing(g) for _, g in self.gaps)
            period = self.stamps.period_ns()
            lags = [lag for _, lag in self.lags]
            return {
                'lag_count': len(lags),
                'lag_min_s': min(lags) if lags else float('nan'),
                'lag_median_s': float(np.median(lags)) if lags else float('nan'),
                'repeated': self.repeated, 'repeated_window': len(self.repeats),
                'last_repeat': self.last_repeat,
                'input_hz': len(self.inputs) / span,
                'processed_hz': len(self.processed) / span,
                'detection_ratio': (sum(det) / len(det)) if det else 0.0,
                'latency_ms_median': float(np.median(lat)) if lat else float('nan'),
                'latency_ms_max': float(np.max(lat)) if lat else float('nan'),
                'received_window': len(self.inputs),
                'expected_window': len(self.inputs) + lost_window,
                'received': self.received,
                'lost_upstream': self.lost_settled + lost_window,
                'lost_in_dds': self.lost_in_dds,
                'frame_period_ms': period / 1e6 if period else float('nan'),
                'dropped': self.dropped, 'rejected': self.rejected,
                'last_rejection': self.last_rejection,
                'last_rejection_kind': self.last_rejection_kind,
                'tracking': dict(self.tracking),
                'since_detection_s': (now - self.last_detection_wall)
                if self.last_detection_wall is not None else float('inf'),
                'uptime_s': now - self.started,
            }
