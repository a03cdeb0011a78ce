# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""Frames lost before the node, from the gaps in the header stamps; the stamps' lag."""

from helipad_pose.ros.stats import clock_refusal, MIN_LAG_FRAMES, NodeStats, StampGaps
import numpy as np
import pytest


PERIOD = round(1e9 / 30)


def _lost(stamps, gaps=None):
    gaps = gaps or StampGaps()
    counted = [g for g in (gaps.add(s) for s in stamps) if g is not None]
    return sum(gaps.missing(g) for g in counted), gaps


@pytest.mark.parametrize('keep', [0.9, 0.5, 0.3])
def test_random_loss_is_counted_from_the_estimated_period(keep):
    rng = np.random.default_rng(7)
    frames = np.flatnonzero(rng.random(600) < keep)
    jitter = rng.normal(0, 0.5e6, frames.size).astype(int)        # 0.5 ms stamp jitter
    lost, gaps = _lost(10**12 + frames * PERIOD + jitter)
    assert gaps.period_ns() == pytest.approx(PERIOD, rel=0.01)
    assert lost == frames[-1] - frames[0] + 1 - frames.size


def test_the_estimated_period_follows_a_rate_change():
    # The estimate is kept between gaps (every snapshot asks it once per gap in its window),
    # never past a new gap: a camera switched from 30 to 10 Hz is counted at 10 Hz once its
    # gaps are most of the history, with nothing lost.
    gaps = StampGaps()
    stamps = [10**12 + k * PERIOD for k in range(40)]
    stamps += [stamps[-1] + k * 3 * PERIOD for k in range(1, 60)]
    seen = []
    for stamp in stamps:
        if gaps.add(stamp) is not None:
            seen.append(gaps.period_ns())
            assert gaps.period_ns() == seen[-1]             # asked again: the same
    assert seen[20] == pytest.approx(PERIOD, rel=0.01)
    assert seen[-1] == pytest.approx(3 * PERIOD, rel=0.01)
    assert gaps.missing(3 * PERIOD) == 0


def test_expected_rate_pause_and_earlier_stamps():
    gaps = StampGaps(expected_period_ns=PERIOD)
    assert gaps.period_ns() == PERIOD
    stamps = [0, PERIOD, 3 * PERIOD]                               # one lost
    stamps += [3 * PERIOD + 2 * 10**9]                             # a 2 s pause: not lost
    stamps += [10 * PERIOD]                                        # earlier: a restart
    stamps += [11 * PERIOD, 11 * PERIOD, 14 * PERIOD]              # a repeat; two lost
    lost, _ = _lost(stamps, gaps)
    assert lost == 3


def test_too_few_gaps_count_nothing_until_the_period_is_known():
    gaps = StampGaps()
    assert gaps.period_ns() is None and gaps.missing(5 * PERIOD) == 0


def test_window_and_totals():
    stats = NodeStats(window=60.0, expected_rate_hz=30.0)
    for i in [0, 1, 2, 5, 6, 9]:
        stats.add_input(i * PERIOD)
    stats.add_drop()
    stats.add_lost_in_dds(2)
    s = stats.snapshot()
    assert (s['received_window'], s['expected_window'], s['lost_upstream']) == (6, 10, 4)
    assert (s['received'], s['dropped'], s['lost_in_dds']) == (6, 1, 2)
    assert s['frame_period_ms'] == pytest.approx(1000 / 30, rel=1e-6)


def test_rejection_reasons_are_one_short_line():
    stats = NodeStats()
    stats.add_rejection('internal error: ' + 'x' * 5000 + '\nsecond line')
    s = stats.snapshot()
    assert len(s['last_rejection']) <= 160 and '\n' not in s['last_rejection']
    stats.add_result(False, 1.0, 'no H-shaped outline')
    assert stats.snapshot()['last_rejection'] == 'no H-shaped outline'


def test_the_lag_is_judged_on_the_last_frames_when_the_window_holds_too_few():
    stats = NodeStats(window=5.0)
    for k in range(MIN_LAG_FRAMES - 1):
        stats.add_input(10**12 + k * PERIOD, -0.2)
        assert np.isnan(stats.median_lag_s())
    stats.add_input(10**12 + 4 * PERIOD, 0.1)
    assert stats.median_lag_s() == pytest.approx(-0.2)
    stats.lags.clear()        # the window emptied (a pause): the last frames still tell
    assert stats.median_lag_s() == pytest.approx(-0.2)


@pytest.mark.parametrize('median, ahead, measured, fault', [
    (float('nan'), -0.02, False, False),   # the first frames: fresh-looking, unknown clock
    (float('nan'), 0.3, False, False),
    (float('nan'), -0.5, True, False),     # 0.5 s old already: cannot pass for fresh
    (0.03, -0.03, True, False),
    (0.03, 0.2, True, False),              # a late node clock (a simulator's steps)
    (-0.02, 0.2, False, True),             # ... not when the median says ahead at all
    (-0.16, -0.02, False, True),           # the clock ahead: not even a frame that looks old
])
def test_a_frame_is_measured_only_when_its_age_is_known(median, ahead, measured, fault):
    why, is_fault = clock_refusal(median, ahead, 0.15)
    assert (why == '') == measured and is_fault == fault
