# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""The moving, rolling deck bag replayed: the pose, the twist and their timeliness."""

import json
from pathlib import Path

from helipad_pose.core.frames import exp_so3, Extrinsics
from helipad_pose.core.pad_twist import PadTwist
from helipad_pose.ros import bags
from helipad_pose.tools.deck_recording import deck_twist, deck_view, DURATION_S
from helipad_pose.tools.recordings import recordings, TRUTH_TWIST_TOPIC
from helipad_pose.tools.replay import load_params_file, replay_offline
from helipad_pose.tools.replay_motion import motion_summary
from helipad_pose.tools.replay_outputs import TWIST_COV_TOPIC, TWIST_TOPIC
from helipad_pose.tools.replay_results import Estimate, FrameResult, Truth
import numpy as np
import pytest


ROOT = Path(__file__).resolve().parents[1]
DECK = ROOT / 'bags' / 'deck'
HELIDECK = ROOT / 'config' / 'helideck.yaml'


@pytest.fixture(scope='module')
def deck(tmp_path_factory):
    out = tmp_path_factory.mktemp('deck')
    return replay_offline(DECK, out, load_params_file(HELIDECK), progress=False), out


@pytest.mark.slow
def test_the_deck_bag_is_what_it_says():
    rec = next(r for r in recordings() if r.name == 'deck')
    assert (rec.frames, rec.rate_hz) == (161, 10.0)
    ranges = [np.linalg.norm(deck_view(t)[1]) for t in np.linspace(0.0, DURATION_S, 161)]
    assert ranges[0] == pytest.approx(30.9, abs=0.1) and min(ranges) < 2.1
    # The deck's speed over the ground is 1.5 m/s; relative to the camera it starts near it.
    speeds = [np.linalg.norm(deck_twist(t)[0][:2]) for t in np.linspace(0.0, 3.0, 7)]
    assert max(speeds) > 1.4
    with bags.open_reader(DECK) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
    assert counts[TRUTH_TWIST_TOPIC] == 161


@pytest.mark.slow
def test_deck_attitude_is_accurate_and_without_lag(deck):
    result, _ = deck
    s = result.summary()
    assert s['detection_ratio'] == 1.0
    assert s['orientation_error_deg_median'] <= 0.3       # measured 0.078 deg
    assert s['orientation_error_deg_p95'] <= 1.0          # measured 0.47 deg
    motion = motion_summary(result.frames, Extrinsics.from_rpy((0, 0, 0), 0.0, np.pi / 2, 0.0))
    # The estimate lines up with the truth of its own stamp: measured 0.000 s (within the
    # search's 5 ms step; +0.005 s with the detector before, the same median error: noise).
    assert abs(motion['attitude_lag_s']) <= 0.01


@pytest.mark.slow
def test_pad_twist_on_the_deck_bag(deck):
    result, out = deck
    s = json.loads((out / 'summary.json').read_text())
    assert s['twist_frames'] >= 155                       # all but the window's first poses
    assert s['twist_true_speed_m_s_median'] == pytest.approx(1.5, abs=0.1)
    assert s['twist_linear_error_m_s_median'] <= 0.1      # measured 0.026 m/s
    assert abs(s['twist_lag_s']) <= 0.2                   # measured 0.0 s
    assert 'twist error, median / p95' in (out / 'summary.txt').read_text()
    # The output bag carries the node's twist topics, one per twist, stamped like the images.
    with bags.open_reader(out / 'replay_bag') as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
    assert counts[TWIST_TOPIC] == counts[TWIST_COV_TOPIC] == s['twist_frames']


@pytest.mark.slow
def test_the_deck_bag_accuracy_report(deck):
    """The replay's report of the deck bag, the figures bags/README.md quotes."""
    _, out = deck
    s = json.loads((out / 'summary.json').read_text())
    assert s['detections'] == s['frames'] == 161
    assert s['position_error_pct_median'] <= 0.1          # measured 0.040 % of the range
    assert s['position_error_pct_p95'] <= 0.3             # measured 0.124 %
    assert abs(s['attitude_error_deg_median_at_lag'] - s['orientation_error_deg_median']) \
        <= 0.01                                           # no lag: the same error there
    text = (out / 'summary.txt').read_text()
    for row in ('position error, median / p95', 'orientation error, median / p95',
                'twist error, median / p95', 'twist lag', 'attitude lag'):
        assert row in text, row
    rows = (out / 'frames.csv').read_text().splitlines()
    assert len(rows) == 1 + 161
    for name in ('position_error_vs_range.png', 'orientation_error_vs_tilt.png',
                 'trajectory.png'):
        assert (out / name).stat().st_size > 1000, name


def _frame(t, R, twist, truth_twist):
    est = Estimate(np.zeros(3), R, np.zeros(3), np.eye(3), np.eye(6), 0.1)
    f = FrameResult(int(round(t * 1e9)), estimate=est, truth=Truth(np.zeros(3), R))
    f.twist, f.truth_twist = twist, truth_twist
    return f


def test_the_lag_search_finds_a_known_delay():
    """Estimates showing the truth of 120 ms (twist) and 50 ms (attitude) earlier."""
    def v(t):
        return np.array([np.sin(t), 0.5 * np.cos(2 * t), 0.1 * t])

    def R(t):
        return exp_so3([0.3 * np.sin(t), 0.2 * np.cos(1.3 * t), 0.5 * t])

    frames = []
    for t in np.arange(0.0, 10.0, 0.1):
        twist = PadTwist(t, v(t - 0.12), np.zeros(3), np.eye(6), 5, 0.4)
        f = _frame(t, R(t - 0.05), twist, (v(t), np.zeros(3)))
        f.truth = Truth(np.zeros(3), R(t))
        frames.append(f)
    s = motion_summary(frames, Extrinsics.from_quaternion((0, 0, 0), (0, 0, 0, 1)))
    assert s['twist_lag_s'] == pytest.approx(0.12, abs=0.006)
    assert s['attitude_lag_s'] == pytest.approx(0.05, abs=0.006)
    assert s['twist_linear_error_m_s_median_at_lag'] < 0.01 < s['twist_linear_error_m_s_median']
