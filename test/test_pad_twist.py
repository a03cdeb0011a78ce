# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""The pad's velocity relative to the vehicle from its poses (core.pad_twist), without ROS."""

import math

from helipad_pose.core.errors import HelipadError
from helipad_pose.core.frames import exp_so3
from helipad_pose.core.marker import HALF_TURN
from helipad_pose.core.pad_twist import derivative_weights, PadTwistEstimator, TwistConfig
import numpy as np
import pytest


RATE_HZ = 15.0
R0 = exp_so3([0.2, -0.1, 0.4])


def _stream(position, rotation, seconds=2.0, rate=RATE_HZ):
    """(stamp, position(t), rotation(t)) at ``rate`` from t = 10 s."""
    for k in range(int(seconds * rate)):
        t = 10.0 + k / rate
        yield t, position(t - 10.0), rotation(t - 10.0)


def _feed(est, stream, cov=None):
    out = []
    for t, p, R in stream:
        out.append(est.add(t, p, R, cov))
    return out


def test_a_constant_twist_is_exact_with_either_order():
    v, w = np.array([1.5, -0.3, 2.0]), np.array([0.05, -0.1, 0.2])
    for order in (1, 2):
        est = PadTwistEstimator(TwistConfig(order=order))
        out = _feed(est, _stream(lambda t: np.array([3.0, 1.0, -25.0]) + v * t,
                                 lambda t: exp_so3(w * t) @ R0))
        # Nothing until the window holds order + 2 poses, then every frame.
        assert out[:order + 1] == [None] * (order + 1)
        assert all(o is not None for o in out[order + 1:])
        last = out[-1]
        np.testing.assert_allclose(last.linear, v, atol=1e-9)
        np.testing.assert_allclose(last.angular, w, atol=1e-9)
        assert last.stamp == pytest.approx(10.0 + (len(out) - 1) / RATE_HZ)
        # The window: 0.4 s at 15 Hz holds 7 poses spanning 0.4 s.
        assert last.poses == 7 and last.span_s == pytest.approx(0.4)


def test_a_linear_fit_lags_half_its_window_and_a_quadratic_does_not():
    a = 0.8    # m/s^2 along x: the velocity changes by 0.8 m/s each second
    position = lambda t: np.array([0.5 * a * t * t, 0.0, -10.0])   # noqa: E731
    rotation = lambda t: R0                                         # noqa: E731
    lin = _feed(PadTwistEstimator(TwistConfig(order=1)), _stream(position, rotation))[-1]
    quad = _feed(PadTwistEstimator(TwistConfig(order=2)), _stream(position, rotation))[-1]
    t = lin.stamp - 10.0
    # The slope of a straight line through 0.4 s of poses is the velocity 0.2 s earlier.
    assert lin.linear[0] == pytest.approx(a * (t - 0.2), abs=1e-9)
    assert quad.linear[0] == pytest.approx(a * t, abs=1e-9)


def test_the_half_turn_of_the_h_does_not_spin_the_twist():
    w = np.array([0.0, 0.0, 0.3])
    flips = [0, 1, 1, 0, 1, 0, 0, 1, 0, 1, 1, 1, 0, 1, 0, 0, 1, 0, 1, 0]
    stream = [(t, p, R @ (HALF_TURN if flips[k % len(flips)] else np.eye(3)))
              for k, (t, p, R) in enumerate(_stream(lambda t: np.array([0.0, 0.0, -5.0]),
                                                    lambda t: exp_so3(w * t) @ R0))]
    last = _feed(PadTwistEstimator(), stream)[-1]
    np.testing.assert_allclose(last.angular, w, atol=1e-9)


def test_the_covariance_is_the_fits_combination_of_the_poses():
    rng = np.random.default_rng(3)
    sigma = np.array([0.02, 0.02, 0.05, 0.01, 0.01, 0.02])     # m and rad
    cov = np.diag(sigma ** 2)
    truth_v = np.array([1.5, 0.0, 0.5])
    estimates, last = [], None
    for trial in range(300):
        est = PadTwistEstimator(TwistConfig(order=1))
        for t, p, R in _stream(lambda t: truth_v * t, lambda t: R0, seconds=0.5):
            noise = rng.normal(0.0, sigma)
            last = est.add(t, p + noise[:3], exp_so3(noise[3:]) @ R, cov) or last
        estimates.append(np.concatenate([last.linear, last.angular]))
    estimates = np.array(estimates)
    # Equally weighted straight line: var(slope) = sigma^2 / sum((t - mean t)^2).
    times = np.arange(7) / RATE_HZ
    expected = sigma ** 2 / np.sum((times - times.mean()) ** 2)
    np.testing.assert_allclose(np.diag(last.covariance), expected, rtol=1e-9)
    np.testing.assert_allclose(estimates.std(axis=0) ** 2, expected, rtol=0.25)
    np.testing.assert_allclose(estimates[:, :3].mean(axis=0), truth_v,
                               atol=4 * math.sqrt(expected[0] / 300) + 1e-3)


def test_the_quadratic_fits_covariance_is_its_weights_squared():
    sigma = 0.03
    est = PadTwistEstimator()          # degree 2, the default
    last = _feed(est, _stream(lambda t: np.array([t, 0.0, -5.0]), lambda t: R0, seconds=0.5),
                 np.eye(6) * sigma ** 2)[-1]
    k = derivative_weights(np.arange(-6, 1) / RATE_HZ, 2)
    np.testing.assert_allclose(np.diag(last.covariance), sigma ** 2 * np.sum(k * k), rtol=1e-9)
    # Twice a straight line's noise over the same 7 poses, or more: the price of no lag.
    straight = derivative_weights(np.arange(-6, 1) / RATE_HZ, 1)
    assert np.sum(k * k) > 4 * np.sum(straight * straight)


def test_without_covariances_the_twist_has_none():
    last = _feed(PadTwistEstimator(), _stream(lambda t: np.zeros(3) + 1.0, lambda t: R0))[-1]
    assert np.isnan(last.covariance).all()
    np.testing.assert_allclose(last.linear, 0.0, atol=1e-12)


def test_a_gap_longer_than_the_window_starts_it_again():
    est = PadTwistEstimator(TwistConfig(order=1))
    pos = lambda t: np.array([t, 0.0, -8.0])          # noqa: E731
    assert _feed(est, _stream(pos, lambda t: R0, seconds=1.0))[-1] is not None
    # 0.5 s without a pose (no detection), then the stream goes on.
    later = [(t + 1.5, pos(t + 1.5 - 10.0), R0) for t, _, _ in _stream(pos, lambda t: R0)]
    out = _feed(est, later[:4])
    assert out[:2] == [None, None]
    assert out[2].poses == 3
    np.testing.assert_allclose(out[3].linear, [1.0, 0.0, 0.0], atol=1e-9)


def test_a_jump_away_from_the_fit_starts_afresh():
    est = PadTwistEstimator()
    pos = lambda t: np.array([0.5 * t, 0.0, -6.0])    # noqa: E731
    stream = list(_stream(pos, lambda t: R0, seconds=1.0))
    _feed(est, stream[:10])
    assert est.jumps == 0
    # A pose 1.5 m off (another H, or the wrong answer of a partial view): not averaged in.
    t, p, R = stream[10]
    assert est.add(t, p + np.array([1.5, 0.0, 0.0]), R) is None
    assert est.jumps == 1
    # Under the gate (0.5 m + 10 % of the 6 m range): still the same track.
    est2 = PadTwistEstimator()
    _feed(est2, stream[:10])
    assert est2.add(t, p + np.array([0.9, 0.0, 0.0]), R) is not None and est2.jumps == 0


def test_repeated_and_earlier_stamps():
    est = PadTwistEstimator(TwistConfig(order=1))
    stream = list(_stream(lambda t: np.array([t, 0.0, -4.0]), lambda t: R0, seconds=0.5))
    out = _feed(est, stream)
    assert out[-1] is not None
    # The same image again is not a new pose ...
    t, p, R = stream[-1]
    assert est.add(t, p, R) is None
    assert est.add(*stream[-1][:1], p + 0.0, R) is None
    # ... and time going backwards (a bag looped) starts a new window.
    assert est.add(stream[0][0], stream[0][1], R0) is None
    assert _feed(est, stream[1:3])[-1] is not None


@pytest.mark.parametrize('bad', [
    {'stamp': math.nan}, {'position': [0.0, math.inf, 1.0]},
    {'rotation': np.diag([1.0, 1.0, -1.0])}, {'rotation': np.zeros((3, 3))},
    {'rotation': np.full((3, 3), math.nan)}])
def test_bad_poses_are_refused_with_a_reason(bad):
    args = {'stamp': 1.0, 'position': [0.0, 0.0, -3.0], 'rotation': np.eye(3)} | bad
    with pytest.raises(HelipadError, match='pad twist'):
        PadTwistEstimator().add(**args)


@pytest.mark.parametrize('bad', [{'window_s': 0.0}, {'window_s': math.inf}, {'order': 3},
                                 {'order': 0}, {'max_jump_m': -1.0},
                                 {'max_jump_ratio': math.nan}])
def test_settings_that_cannot_be_are_refused(bad):
    with pytest.raises(ValueError):
        TwistConfig(**bad)


def test_derivative_weights_differentiate_polynomials_exactly():
    times = np.array([-0.3, -0.21, -0.1, -0.04, 0.0])
    for order in (1, 2, 3):
        k = derivative_weights(times, order)
        for coefficients in ([1.0, 2.0, 0.0, 0.0], [0.5, -1.0, 3.0, 0.0],
                             [0.0, 0.7, -2.0, 5.0]):
            values = np.polynomial.polynomial.polyval(times, coefficients[:order + 1])
            assert k @ values == pytest.approx(coefficients[1], abs=1e-9)
