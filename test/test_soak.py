# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""The soak benchmark's arithmetic (the run itself is bench/soak_benchmark.py, not a test)."""

import math
from pathlib import Path
import sys

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / 'bench'))
import soak_benchmark as soak  # noqa: E402


def test_memory_growth_is_counted_after_the_warm_up():
    # 10 MB taken in the warm-up, then 1 MB over the run: growth 1 MB, the warm-up not.
    samples = [(t, 100.0 + (10.0 if t >= 60 else 0.0) + max(0.0, t - 60) / 540)
               for t in range(0, 601, 5)]
    after, end, grown = soak.growth(samples, 60.0)
    assert after == pytest.approx(110.03, abs=0.05)
    assert end == pytest.approx(111.0, abs=0.05)
    assert grown == pytest.approx(0.97, abs=0.06)
    assert all(math.isnan(v) for v in soak.growth([], 60.0))


def test_the_summary_judges_the_targets():
    t0 = 1000.0
    latencies = [(t0 + 10 + 0.1 * k, 40.0 + (k % 100 == 0) * 200.0) for k in range(3000)]
    memory = {'node': [(t, 150.0 + t / 100) for t in range(0, 301, 5)],
              'bridge': [(t, 60.0) for t in range(0, 301, 5)]}
    r = soak.summarise(5.0, 0.0, 30.0, 9000, latencies, memory, [], {'node': 0, 'bridge': 0},
                       t0)
    assert r['latency_median_ms'] == 40.0 and r['latency_p99_ms'] <= 240.0
    assert r['node_rss_growth_mb'] == pytest.approx(2.7, abs=0.1)
    assert r['growth_within_5_mb'] and r['bridge_rss_growth_mb'] == 0.0
    spiky = [(t0 + 10 + k, 40.0 + 100.0 * (k % 10 == 0)) for k in range(300)]
    r = soak.summarise(5.0, 0.0, 30.0, 9000, spiky, memory, ['node'], {'node': 1, 'bridge': 0},
                       t0)
    assert not r['p99_within_2x_median'] and r['exceptions'] == 1 and r['died'] == ['node']
    assert '| 5 min (0 warm-up) | 9000 / 300 |' in soak.table(r)
    text = soak.section(r)
    assert '## Soak' in text and soak.table(r) in text
    assert '- latency p99 <= 2x median: **not met**' in text
    assert '- 0 exceptions, no process died: **not met**' in text
