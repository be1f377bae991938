"""The feature EKF: Kalman algebra against closed forms, the corner measurement model (Eq. 10), the robust
state-vector fusion (Eq. 12–14 with the switch), pose sources, and tracking on a fabricated drive."""

from __future__ import annotations

import importlib.util
import math
from pathlib import Path

import numpy as np
import pytest

from hybridloc_cli.methods import METHODS
from hybridloc_cli.methods.ekf import (
    EKFLocalizer,
    GnssPoseSource,
    PoseSource,
    corner_model,
    ekf_update,
    fuse_states,
    iterated_update,
    pose_update,
)
from hybridloc_cli.types import Frame, Prior, Scan


def _load_world():
    spec = importlib.util.spec_from_file_location(
        "filters_world", Path(__file__).parent / "data" / "filters_world.py"
    )
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


W = _load_world()


def _spd(rng, n, scale=1.0):
    A = rng.standard_normal((n, n))
    return scale * (A @ A.T + n * np.eye(n))


# ---- Kalman algebra ----------------------------------------------------------------------------------
@pytest.mark.parametrize("m", [1, 2, 5])
def test_linear_update_equals_the_information_form(m):
    """x⁺ = P⁺(P⁻¹x + HᵀR⁻¹z), P⁺ = (P⁻¹ + HᵀR⁻¹H)⁻¹: an independent closed form of the Kalman update."""
    rng = np.random.default_rng(m)
    x = np.array([2.0, -1.0, 0.3])
    P = _spd(rng, 3, 0.1)
    H = rng.standard_normal((m, 3))
    R = _spd(rng, m, 0.05)
    z = H @ x + rng.standard_normal(m)
    upd = ekf_update(x, P, z - H @ x, H, R)
    Pi, Ri = np.linalg.inv(P), np.linalg.inv(R)
    P_post = np.linalg.inv(Pi + H.T @ Ri @ H)
    x_post = P_post @ (Pi @ x + H.T @ Ri @ z)
    np.testing.assert_allclose(upd.x, x_post, atol=1e-10)
    np.testing.assert_allclose(upd.P, P_post, atol=1e-10)
    # the gain is P Hᵀ S⁻¹
    np.testing.assert_allclose(upd.K, P @ H.T @ np.linalg.inv(H @ P @ H.T + R), atol=1e-10)


def test_iterated_update_of_a_linear_model_is_one_update():
    rng = np.random.default_rng(3)
    x = np.array([0.5, 0.2, -0.1])
    P = _spd(rng, 3, 0.2)
    H = rng.standard_normal((4, 3))
    R = _spd(rng, 4, 0.1)
    z = rng.standard_normal(4)
    one = ekf_update(x, P, z - H @ x, H, R)
    it = iterated_update(x, P, lambda xi: (z - H @ xi, H, R), 5)
    np.testing.assert_allclose(it.x, one.x, atol=1e-10)
    np.testing.assert_allclose(it.P, one.P, atol=1e-10)


def test_pose_update_wraps_the_yaw_innovation():
    x = np.array([0.0, 0.0, np.pi - 0.05])
    upd = pose_update(
        x, np.diag([1.0, 1.0, 0.01]), np.array([0.0, 0.0, -np.pi + 0.05]), np.diag([1.0, 1.0, 0.01])
    )
    assert abs(abs(upd.x[2]) - np.pi) < 1e-9  # half way, across ±π, not through 0


@pytest.mark.parametrize("lever", [0.0, 0.8])
def test_corner_model_jacobian_matches_finite_differences(lever):
    x = np.array([3.0, -2.0, 0.7])
    c = np.array([[15.0, 4.0], [-3.0, 9.0], [8.0, -12.0]])
    beta = np.array([0.3, -2.0, 2.9])
    h, J = corner_model(x, c, beta, lever, True)
    eps = 1e-6
    for k in range(3):
        d = np.zeros(3)
        d[k] = eps
        hp, _ = corner_model(x + d, c, beta, lever, True)
        hm, _ = corner_model(x - d, c, beta, lever, True)
        diff = hp - hm
        diff[:, 1:] = np.angle(np.exp(1j * diff[:, 1:]))
        np.testing.assert_allclose(J[:, :, k], diff / (2 * eps), atol=1e-6)
    # and h inverts Eq. 10: corner = p + r (cos, sin)(θ_L + θ), p = (x, y) + L_h (cos θ, sin θ)
    p = x[:2] + lever * np.array([np.cos(x[2]), np.sin(x[2])])
    back = p + h[:, :1] * np.c_[np.cos(h[:, 1] + x[2]), np.sin(h[:, 1] + x[2])]
    np.testing.assert_allclose(back, c, atol=1e-10)


# ---- robust state-vector fusion ----------------------------------------------------------------------
def test_fusion_weights_are_eq13_for_uncorrelated_estimates():
    x1, x2 = np.array([1.0, 2.0, 0.1]), np.array([1.3, 1.9, 0.2])
    P1, P2 = np.diag([0.01, 0.02, 0.001]), np.diag([0.04, 0.05, 0.004])
    Z = np.zeros((3, 3))
    f = fuse_states((x1, x2), ((P1, Z), (Z, P2)), x1, threshold_m=2.0)
    t1, t2 = np.trace(P1), np.trace(P2)
    a = np.array([1 / t1, 1 / t2]) / (1 / t1 + 1 / t2)  # R⁻¹e / eᵀR⁻¹e with R = diag(tr P1, tr P2)
    np.testing.assert_allclose(f.alpha, a)
    np.testing.assert_allclose(f.x, a[0] * x1 + a[1] * x2)
    np.testing.assert_allclose(f.P, a[0] ** 2 * P1 + a[1] ** 2 * P2)  # Eq. 14
    assert not f.switched and f.distance_m == pytest.approx(np.hypot(0.3, 0.1))


def test_fusion_with_cross_covariance_uses_its_trace():
    x1, x2 = np.zeros(3), np.array([0.1, 0.0, 0.0])
    P1, P2, C = np.eye(3) * 0.02, np.eye(3) * 0.08, np.eye(3) * 0.01
    f = fuse_states((x1, x2), ((P1, C), (C.T, P2)), x1, 1.0)
    Rm = np.array([[0.06, 0.03], [0.03, 0.24]])
    a = np.linalg.solve(Rm, np.ones(2))
    a /= a.sum()
    np.testing.assert_allclose(f.alpha, a)
    np.testing.assert_allclose(f.P, a[0] ** 2 * P1 + a[0] * a[1] * (C + C.T) + a[1] ** 2 * P2)


def test_disagreement_switch_drops_the_estimate_that_moved_away():
    pred = np.array([10.0, 5.0, 0.0])
    lidar = np.array([10.1, 5.0, 0.01])  # close to the prediction
    gnss = np.array([13.0, 6.0, 0.05])  # 3 m away: disagrees beyond D_ther = 2 m
    P = np.eye(3) * 0.1
    Z = np.zeros((3, 3))
    f = fuse_states((lidar, gnss), ((P, Z), (Z, P)), pred, threshold_m=2.0)
    assert f.switched and f.alpha.tolist() == [1.0, 0.0]
    np.testing.assert_allclose(f.x, lidar)
    # the other way round: the LiDAR estimate jumped (a wrong corner match)
    f = fuse_states((gnss, lidar), ((P, Z), (Z, P)), pred, threshold_m=2.0)
    assert f.alpha.tolist() == [0.0, 1.0]
    # below the threshold: weighted, not switched
    f = fuse_states((lidar, gnss), ((P, Z), (Z, P)), pred, threshold_m=5.0)
    assert not f.switched and f.alpha.tolist() == [0.5, 0.5]


def test_fusion_averages_yaw_across_pi():
    P = np.eye(3) * 0.1
    Z = np.zeros((3, 3))
    f = fuse_states(
        (np.array([0, 0, np.pi - 0.1]), np.array([0, 0, -np.pi + 0.1])), ((P, Z), (Z, P)), np.zeros(3), 1.0
    )
    assert abs(abs(f.x[2]) - np.pi) < 1e-12


# ---- pose sources ------------------------------------------------------------------------------------
def test_gnss_pose_source_measures_the_prior_in_the_local_frame():
    src = GnssPoseSource(np.array([1000.0, 2000.0]), sigma_scale=1 / math.sqrt(3))
    prior = Prior(0, 0.0, 1003.0, 1996.0, 0.5, pos_radius_m=6.0, yaw_radius_rad=0.3)
    frame = Frame(0, 0.0, Scan(np.zeros((0, 3)), 0.0), prior=prior)
    z, R = src.measure(frame, np.zeros(3), np.eye(3))
    np.testing.assert_allclose(z, [3.0, -4.0, 0.5])
    np.testing.assert_allclose(np.diag(R), [12.0, 12.0, 0.03])  # (r/√3)²: a uniform error's variance
    assert src.measure(Frame(1, 0.0, Scan(np.zeros((0, 3)), 0.0)), np.zeros(3), np.eye(3)) is None


# ---- the localizer -----------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def drive():
    bmap = W.make_map()
    frames = W.make_frames(W.street_drive(60), bmap, np.random.default_rng(2024))
    return bmap, frames


def test_ekf_is_registered_and_declares_its_inputs():
    assert METHODS["ekf"] is EKFLocalizer
    assert EKFLocalizer.requires == {"scan", "prior", "odometry", "map"}
    assert EKFLocalizer.stateful


def test_ekf_tracks_a_fabricated_drive(drive):
    """Bound: scan corners are fitted to ~2 cm (σ 2 cm ranges, test_corners) and weighted with σ = 0.1 m;
    with 2–6 matched corners per frame the error should stay at a few cm. Measured: mean 0.03 m, worst
    0.08 m, yaw 0.02°; asserted mean < 0.1 m, worst < 0.25 m, yaw < 0.5°, from the first frame on (the
    iterated update converges from the 5 m / 10° prior)."""
    bmap, frames = drive
    loc = EKFLocalizer(W.make_context(bmap), np.random.default_rng(0))
    est = [loc.process(f) for f in frames]
    et, ey = W.errors(est, frames)
    assert et.mean() < 0.1 and et.max() < 0.25
    assert np.rad2deg(ey.mean()) < 0.5
    assert np.mean([e.extra["matched"] for e in est]) >= 2
    e = est[-1]
    assert e.status == "ok" and math.isnan(e.theta_lo) and e.polygon is None
    assert set(e.stages) == set(EKFLocalizer.stages)
    # deterministic: the same frames give the same estimates
    loc2 = EKFLocalizer(W.make_context(bmap), np.random.default_rng(99))
    assert [(a.x, a.y, a.yaw) for a in est[:10]] == [
        (b.x, b.y, b.yaw) for b in map(loc2.process, frames[:10])
    ]


def test_ekf_without_corners_follows_gnss_and_odometry(drive):
    """A map with no building near the drive: only the GNSS pose source corrects; with independent errors
    uniform in ±5 m per frame the filter averages them down (σ of one prior ≈ 2.9 m)."""
    _, frames = drive
    far = W.make_map(offset=W.ORIGIN + np.array([5000.0, 0.0]))
    loc = EKFLocalizer(W.make_context(far), np.random.default_rng(0))
    est = [loc.process(f) for f in frames]
    et, _ = W.errors(est, frames)
    assert all(e.extra["matched"] == 0 for e in est)
    assert all(e.extra["alpha_lidar"] == 0.0 for e in est[1:])  # the GNSS estimate alone
    assert et[20:].mean() < 1.5


def test_ekf_is_not_pulled_by_gnss_outliers(drive):
    bmap, frames = drive
    bad = []
    for f in frames:
        p = f.prior
        if 20 <= f.index < 40:  # 20 frames of a 25 m multipath jump (outside the stated bound)
            p = Prior(p.frame, p.timestamp_s, p.x + 25.0, p.y - 10.0, p.yaw, p.pos_radius_m, p.yaw_radius_rad)
        bad.append(Frame(f.index, f.timestamp_s, f.scan, p, f.truth, f.odometry))
    loc = EKFLocalizer(W.make_context(bmap), np.random.default_rng(0))
    est = [loc.process(f) for f in bad]
    et, _ = W.errors(est, frames)
    assert et[20:40].max() < 0.25


class _TruthSource(PoseSource):
    """A perfect pose source (what a QR-code camera source plugs in as indoors)."""

    name = "truth"

    def __init__(self, origin):
        self.origin = origin

    def measure(self, frame, state, cov):
        t = frame.truth
        return np.array([t.x - self.origin[0], t.y - self.origin[1], t.yaw]), np.diag([1e-6, 1e-6, 1e-8])


def test_pose_sources_are_pluggable(drive):
    _, frames = drive
    far = W.make_map(offset=W.ORIGIN + np.array([5000.0, 0.0]))

    class Plugged(EKFLocalizer):
        def make_pose_sources(self, origin):
            return [_TruthSource(origin)]

    loc = Plugged(W.make_context(far), np.random.default_rng(0))
    est = [loc.process(f) for f in frames]
    et, _ = W.errors(est, frames)
    assert et[1:].max() < 0.01


def test_scalar_wrap_equals_wrap_angle():
    """The filter's scalar wrap (used a few times per iteration) is ``types.wrap_angle`` on floats, (−π, π]."""
    from hybridloc_cli.methods.ekf import _wrap
    from hybridloc_cli.types import wrap_angle

    vals = np.r_[np.linspace(-20, 20, 4001), np.pi * np.arange(-7, 8), -np.pi, np.pi, 0.0, 1e-17, -1e-17]
    got = np.array([_wrap(float(v)) for v in vals])
    np.testing.assert_allclose(got, wrap_angle(vals), atol=1e-12)
    assert _wrap(-np.pi) == np.pi and _wrap(np.pi) == np.pi and np.all((got > -np.pi) & (got <= np.pi))
