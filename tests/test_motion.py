"""Odometry motion model (Thrun et al. 2005, Table 5.6): sampled particles and the EKF linearisation."""

from __future__ import annotations

import numpy as np
import pytest

from hybridloc_cli.config.methods import MotionConfig
from hybridloc_cli.geometry.se2 import between
from hybridloc_cli.methods.motion import (
    compose,
    fuse_yaw_rate,
    increment_covariance,
    odometry_controls,
    propagate_odometry,
    sample_odometry,
)
from hybridloc_cli.types import wrap_angle

ALPHAS = (0.05, 0.002, 0.02, 0.002)
N = 40_000


def _circular_mean(a: np.ndarray) -> float:
    return float(np.arctan2(np.sin(a).mean(), np.cos(a).mean()))


@pytest.mark.parametrize(
    "delta",
    [
        (1.0, 0.0, 0.0),  # straight ahead
        (0.8, 0.3, 0.2),  # arc to the left
        (-0.9, 0.05, -0.03),  # reversing
        (0.0, 0.0, 0.4),  # turning on the spot
    ],
)
def test_sample_mean_matches_commanded_motion(delta):
    """The mean of many samples is the commanded pose ⊕ delta, within 4 standard errors of the sample mean.

    The position's expectation is shortened by the rotation noise, E[cos(ψ + ε)] = cos ψ · exp(−σ²/2) for
    ε ~ N(0, σ²) (independent of the translation noise): that exact expectation is what is compared.
    """
    rng = np.random.default_rng(7)
    start = np.array([455_010.0, 5_428_003.0, 2.9])
    poses = np.tile(start, (N, 1))
    out = sample_odometry(poses, np.array(delta), ALPHAS, rng)
    u = odometry_controls(np.array(delta), ALPHAS)
    shrink = np.exp(-u.var_rot1 / 2)
    heading = start[2] + u.rot1
    want_x = start[0] + u.trans * np.cos(heading) * shrink
    want_y = start[1] + u.trans * np.sin(heading) * shrink
    assert (
        np.hypot(want_x - compose(start, np.array(delta))[0], want_y - compose(start, np.array(delta))[1])
        < 5e-3
    )
    se = out.std(axis=0) / np.sqrt(N)
    assert abs(out[:, 0].mean() - want_x) <= 4 * se[0] + 1e-9
    assert abs(out[:, 1].mean() - want_y) <= 4 * se[1] + 1e-9
    want_yaw = compose(start, np.array(delta))[2]
    assert abs(wrap_angle(_circular_mean(out[:, 2]) - want_yaw)) <= 4 * se[2] + 1e-9


def test_spread_grows_with_alpha_as_the_model_says():
    """α are variances: 4× the α gives 2× the spread, 0 gives the exact motion."""
    rng = np.random.default_rng(1)
    delta = np.array([1.2, 0.2, 0.15])
    start = np.zeros((N, 3))
    base = sample_odometry(start, delta, ALPHAS, rng)
    wide = sample_odometry(start, delta, tuple(4 * a for a in ALPHAS), rng)
    ratio = wide.std(axis=0) / base.std(axis=0)
    np.testing.assert_allclose(ratio, 2.0, rtol=0.05)
    exact = sample_odometry(start[:3], delta, (0, 0, 0, 0), rng)
    np.testing.assert_allclose(exact, np.tile(compose(np.zeros(3), delta), (3, 1)), atol=1e-12)
    # each α drives the variance it names: α3 only the translation
    only_trans = sample_odometry(start, np.array([2.0, 0.0, 0.0]), (0, 0, 0.01, 0), rng)
    assert np.std(only_trans[:, 0]) == pytest.approx(np.sqrt(0.01) * 2.0, rel=0.03)
    assert np.std(only_trans[:, 2]) == 0.0


def test_reversing_is_not_a_half_turn():
    """Backward motion (δrot1 ≈ π) gets the yaw noise of the same forward motion (nav2's convention)."""
    rng = np.random.default_rng(3)
    start = np.zeros((N, 3))
    fwd = sample_odometry(start, np.array([1.0, 0.0, 0.0]), ALPHAS, rng)
    back = sample_odometry(start, np.array([-1.0, 0.0, 0.0]), ALPHAS, rng)
    assert np.std(back[:, 2]) == pytest.approx(np.std(fwd[:, 2]), rel=0.05)
    u = odometry_controls(np.array([-1.0, 0.0, 0.0]), ALPHAS)
    assert abs(abs(u.rot1) - np.pi) < 1e-12
    assert u.var_rot1 == pytest.approx(ALPHAS[1] * 1.0)


def test_same_seed_same_samples():
    delta = np.array([0.7, -0.1, 0.05])
    a = sample_odometry(np.zeros((100, 3)), delta, ALPHAS, np.random.default_rng(5))
    b = sample_odometry(np.zeros((100, 3)), delta, ALPHAS, np.random.default_rng(5))
    c = sample_odometry(np.zeros((100, 3)), delta, ALPHAS, np.random.default_rng(6))
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)


def test_compose_and_relative_are_inverse():
    rng = np.random.default_rng(0)
    a = np.c_[rng.uniform(-50, 50, (20, 2)), rng.uniform(-np.pi, np.pi, 20)]
    b = np.c_[rng.uniform(-50, 50, (20, 2)), rng.uniform(-np.pi, np.pi, 20)]
    d = between(a, b)
    np.testing.assert_allclose(compose(a, d)[:, :2], b[:, :2], atol=1e-9)
    np.testing.assert_allclose(wrap_angle(compose(a, d)[:, 2] - b[:, 2]), 0.0, atol=1e-12)


def test_ekf_propagation_matches_sampled_covariance():
    """The linearised covariance G P Gᵀ + V M Vᵀ equals the covariance of sampled particles (small noise)."""
    rng = np.random.default_rng(11)
    x = np.array([3.0, -2.0, 0.7])
    P = np.diag([0.04, 0.02, 0.001])
    delta = np.array([1.5, 0.2, 0.1])
    alphas = (0.01, 1e-4, 0.005, 1e-4)
    x_new, P_new = propagate_odometry(x, P, delta, alphas)
    np.testing.assert_allclose(x_new, compose(x, delta), atol=1e-12)
    starts = rng.multivariate_normal(x, P, N)
    out = sample_odometry(starts, delta, alphas, rng)
    d = out - x_new
    d[:, 2] = wrap_angle(d[:, 2])
    emp = np.cov(d.T)
    # sampling error of a covariance entry ~ sqrt(Pii Pjj / N): 1 % of the scale here, allow 4 %
    scale = np.sqrt(np.outer(np.diag(P_new), np.diag(P_new)))
    assert np.all(np.abs(emp - P_new) <= 0.04 * scale)


def test_yaw_rate_conditions_only_the_yaw_of_the_increment():
    delta = np.array([0.8, 0.02, 0.05])
    cov = increment_covariance(delta, (0.02, 1e-4, 0.01, 1e-4))
    # a useless gyro changes nothing; a perfect one fixes the yaw increment and keeps the lateral noise
    d_none, c_none = fuse_yaw_rate(delta, cov, 0.0, 1e9)
    np.testing.assert_allclose(d_none, delta, atol=1e-9)
    np.testing.assert_allclose(c_none, cov, atol=1e-12)
    d_exact, c_exact = fuse_yaw_rate(delta, cov, 0.04, 0.0)
    assert d_exact[2] == pytest.approx(0.04)
    assert c_exact[2, 2] == pytest.approx(0.0, abs=1e-15)
    assert c_exact[1, 1] > 0.5 * cov[1, 1] and c_exact[0, 0] == pytest.approx(cov[0, 0], rel=1e-3)
    # equal variances: half way, half the variance
    d_half, c_half = fuse_yaw_rate(delta, cov, 0.07, cov[2, 2])
    assert d_half[2] == pytest.approx(0.06)
    assert c_half[2, 2] == pytest.approx(cov[2, 2] / 2)


def test_outdoor_defaults_are_a_separate_preset():
    assert MotionConfig.outdoor().alphas == (0.02, 1e-4, 0.01, 1e-4)
    assert MotionConfig().alphas == (0.05, 0.01, 0.05, 0.01)
