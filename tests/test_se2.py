"""geometry.se2: pose algebra, the one odometry noise model (reverse motion included) and its interval
counterpart (bounded increments, propagation of a pose set)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from shapely.geometry import Point, Polygon

from hybridloc_cli.datasets import carmen
from hybridloc_cli.geometry import se2
from hybridloc_cli.geometry.angles import Arc
from hybridloc_cli.methods import motion

ALPHAS = (0.05, 0.002, 0.02, 0.002)


def _poses(rng, n):
    return np.c_[rng.uniform(-100, 100, (n, 2)), rng.uniform(-np.pi, np.pi, n)]


def test_wrap_angle_range_and_single_definition():
    a = np.array([-np.pi, np.pi, 3 * np.pi, -3 * np.pi, 0.0, 7.0])
    w = se2.wrap_angle(a)
    assert np.all((w > -np.pi) & (w <= np.pi))
    assert w[0] == pytest.approx(np.pi) and w[1] == pytest.approx(np.pi)
    from hybridloc_cli import types
    from hybridloc_cli.geometry import angles

    assert types.wrap_angle is se2.wrap_angle and angles.wrap_pi is se2.wrap_angle
    assert motion.compose is se2.compose and carmen.relative_motion is se2.between


def test_compose_inverse_between_are_consistent():
    rng = np.random.default_rng(0)
    a, b = _poses(rng, 50), _poses(rng, 50)
    np.testing.assert_allclose(se2.compose(a, se2.inverse(a)), 0.0, atol=1e-12)
    d = se2.between(a, b)
    back = se2.compose(a, d)
    np.testing.assert_allclose(back[:, :2], b[:, :2], atol=1e-9)
    np.testing.assert_allclose(se2.wrap_angle(back[:, 2] - b[:, 2]), 0.0, atol=1e-12)
    # between = inverse(a) ⊕ b, and associativity
    np.testing.assert_allclose(se2.compose(se2.inverse(a), b), d, atol=1e-9)
    c = _poses(rng, 50)
    lhs, rhs = se2.compose(se2.compose(a, b), c), se2.compose(a, se2.compose(b, c))
    np.testing.assert_allclose(lhs[:, :2], rhs[:, :2], atol=1e-9)
    # a car driving backwards 1 m: the increment is (−1, 0, 0) in its own frame
    p0 = np.array([10.0, 5.0, np.pi / 2])
    p1 = np.array([10.0, 4.0, np.pi / 2])
    np.testing.assert_allclose(se2.between(p0, p1), [-1.0, 0.0, 0.0], atol=1e-12)


@pytest.mark.parametrize("delta", [(1.0, 0.0, 0.05), (0.8, 0.3, 0.2)])
def test_reverse_motion_has_the_noise_of_the_forward_motion(delta):
    """One behaviour for reverse motion: the backward step gets the same noise as the forward one (not a
    half turn of rotation noise), in the filters' sampler, the KITTI and the CARMEN odometry alike."""
    fwd = np.array(delta)
    back = np.array([-delta[0], -delta[1], delta[2]])
    uf, ub = se2.odometry_controls(fwd, ALPHAS), se2.odometry_controls(back, ALPHAS)
    assert ub.trans == pytest.approx(uf.trans)
    assert ub.var_rot1 == pytest.approx(uf.var_rot1) and ub.var_rot2 == pytest.approx(uf.var_rot2)
    assert ub.var_trans == pytest.approx(uf.var_trans)
    assert abs(abs(se2.wrap_angle(ub.rot1 - uf.rot1)) - np.pi) < 1e-12
    # mean of the perturbed backward increment is the backward increment
    rng = np.random.default_rng(1)
    z = rng.standard_normal((40_000, 3))
    pb = se2.perturb_odometry(back, ALPHAS, z)
    pf = se2.perturb_odometry(fwd, ALPHAS, z)
    assert np.std(pb[:, 2]) == pytest.approx(np.std(pf[:, 2]), rel=1e-9)
    assert np.mean(pb[:, 0]) == pytest.approx(back[0], abs=0.02)
    # the three users draw from the same model: the same normals give the same increments
    rng_a, rng_b = np.random.default_rng(5), np.random.default_rng(5)
    c = carmen.noisy_odometry(back, ALPHAS, rng_a)
    np.testing.assert_allclose(c, se2.perturb_odometry(back, ALPHAS, -rng_b.standard_normal(3)))
    moved = motion.sample_odometry(np.zeros((1, 3)), back, ALPHAS, np.random.default_rng(9))[0]
    zz = -np.random.default_rng(9).standard_normal((3, 1))[:, 0]
    np.testing.assert_allclose(moved, se2.perturb_odometry(back, ALPHAS, zz), atol=1e-12)


def test_tiny_translation_has_no_direction():
    u = se2.odometry_controls(np.array([1e-5, -1e-5, 0.3]), ALPHAS)
    assert u.rot1 == 0.0 and u.rot2 == pytest.approx(0.3)


def test_nan_increments_stay_nan():
    out = se2.perturb_odometry(np.array([[np.nan] * 3, [1.0, 0.0, 0.0]]), ALPHAS, np.zeros((2, 3)))
    assert np.isnan(out[0]).all() and np.allclose(out[1], [1.0, 0.0, 0.0])


# ------------------------------------------------------------------------------------------------------
# interval counterpart
# ------------------------------------------------------------------------------------------------------
def test_bounds_validation():
    with pytest.raises(ValueError, match="trans_m"):
        se2.OdometryBounds(0.02, -0.1, 0.001)
    with pytest.raises(ValueError, match="trans_frac"):
        se2.OdometryBounds(0.8, 0.1, 0.001)


def _errors_within(rng, true_d, bounds, frac=1.0):
    e = bounds.translation_bound(true_d) * frac
    yaw = rng.uniform(-1, 1, len(true_d)) * bounds.yaw_bound(true_d) * frac
    return np.c_[rng.uniform(-1, 1, (len(true_d), 2)) * e[:, None], yaw]


def test_increment_box_encloses_the_true_increment_at_the_bound():
    rng = np.random.default_rng(2)
    b = se2.OdometryBounds(0.05, 0.02, np.deg2rad(0.2))
    true_d = np.c_[rng.uniform(-3, 3, (2000, 2)), rng.uniform(-0.3, 0.3, 2000)]
    # errors exactly at the bound (corners), the hardest case
    e = b.translation_bound(true_d)[:, None] * np.sign(rng.uniform(-1, 1, (2000, 2)))
    meas = true_d + np.c_[e, np.sign(rng.uniform(-1, 1, 2000)) * b.yaw_rad]
    bx, by, bth = b.increment_box(meas)
    assert bx.contains(true_d[:, 0]).all() and by.contains(true_d[:, 1]).all()
    assert bth.contains(true_d[:, 2]).all()


def test_increment_box_encloses_the_true_increment_with_turn_and_distance_terms():
    """The yaw bound ``DEG + f·|dyaw| + k·‖d‖`` is stated for the *true* increment; from the measured one the
    box must still enclose it, errors at the bound (corners), in-place turns and long steps included."""
    rng = np.random.default_rng(4)
    b = se2.OdometryBounds(0.05, 0.02, np.deg2rad(0.1), yaw_frac=0.05, yaw_per_m=np.deg2rad(1.0))
    true_d = np.c_[rng.uniform(-3, 3, (4000, 2)) * (rng.uniform(size=(4000, 1)) > 0.3),
                   rng.uniform(-1.5, 1.5, 4000)]
    e = b.translation_bound(true_d)[:, None] * np.sign(rng.uniform(-1, 1, (4000, 2)))
    meas = true_d + np.c_[e, np.sign(rng.uniform(-1, 1, 4000)) * b.yaw_bound(true_d)]
    bx, by, bth = b.increment_box(meas)
    assert bx.contains(true_d[:, 0]).all() and by.contains(true_d[:, 1]).all()
    assert bth.contains(true_d[:, 2]).all()
    # and not much wider than needed: (1 + f) / (1 − f) of the true bound plus the distance's own slack
    assert np.all(0.5 * bth.width <= 1.25 * b.yaw_bound(true_d) + 1e-2)
    # the fixed-bound form is unchanged
    assert se2.OdometryBounds(0.0, 0.0, 0.01).measured_yaw_bound(meas[:3]) == pytest.approx(0.01)
    with pytest.raises(ValueError, match="yaw_frac"):
        se2.OdometryBounds(0.0, 0.0, 0.0, yaw_frac=1.0)


def test_compose_box_encloses_point_compositions():
    rng = np.random.default_rng(3)
    from hybridloc_cli.geometry.interval import Interval

    x, y, th = Interval(-1.0, 2.0), Interval(3.0, 3.5), Interval(0.2, 0.4)
    dx, dy, dth = Interval(0.9, 1.1), Interval(-0.1, 0.1), Interval(-0.01, 0.02)
    p = np.c_[rng.uniform(-1, 2, 500), rng.uniform(3, 3.5, 500), rng.uniform(0.2, 0.4, 500)]
    d = np.c_[rng.uniform(0.9, 1.1, 500), rng.uniform(-0.1, 0.1, 500), rng.uniform(-0.01, 0.02, 500)]
    q = se2.compose(p, d)
    ox, oy, oth = se2.compose_box(x, y, th, dx, dy, dth)
    assert ox.contains(q[:, 0]).all() and oy.contains(q[:, 1]).all() and oth.contains(q[:, 2]).all()


def _random_convex(rng, n, centre, size):
    pts = centre + rng.normal(0, size, (n, 2))
    hull = Polygon(pts).convex_hull
    if hull.geom_type != "Polygon":
        hull = Point(centre).buffer(size, 3)
    return np.asarray(hull.exterior.coords)[:-1][::-1] if hull.exterior.is_ccw is False else np.asarray(
        hull.exterior.coords)[:-1]


@settings(max_examples=150, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    theta_lo=st.floats(-4.0, 4.0),
    theta_width=st.floats(0.0, 0.6),
    dist=st.floats(0.0, 3.0),
    heading=st.floats(-np.pi, np.pi),
    dyaw=st.floats(-0.2, 0.2),
    frac=st.floats(0.0, 0.1),
    m=st.floats(0.0, 0.1),
    yaw_deg=st.floats(0.0, 1.0),
    yaw_frac=st.sampled_from([0.0, 0.0, 0.03, 0.1]),
    yaw_deg_per_m=st.sampled_from([0.0, 0.0, 0.5, 2.0]),
)
def test_propagated_set_encloses_the_exactly_moved_pose(seed, theta_lo, theta_width, dist, heading, dyaw, frac, m,
                                                         yaw_deg, yaw_frac, yaw_deg_per_m):
    """For random sets, increments and errors within the bounds, every pose of the set moved by the true
    increment lies in the propagated set (position polygon and orientation arc)."""
    rng = np.random.default_rng(seed)
    bounds = se2.OdometryBounds(frac, m, np.deg2rad(yaw_deg), yaw_frac, np.deg2rad(yaw_deg_per_m))
    poly = _random_convex(rng, 8, np.array([455_000.0, 5_430_000.0]) * rng.integers(0, 2), rng.uniform(0.01, 3.0))
    true_d = np.array([dist * np.cos(heading), dist * np.sin(heading), dyaw])
    # a pose of the set: a convex combination of vertices, a yaw in the arc (ends included)
    k = 64
    w = rng.dirichlet(np.ones(len(poly)), k)
    w[0] = np.eye(len(poly))[0]  # a vertex
    t = w @ poly
    th = theta_lo + theta_width * np.r_[0.0, 1.0, rng.uniform(0, 1, k - 2)]
    err = _errors_within(rng, np.tile(true_d, (k, 1)), bounds)
    err[0] = np.r_[bounds.translation_bound(true_d) * np.array([1.0, -1.0]), bounds.yaw_bound(true_d)]  # at the bound
    measured = true_d + err  # one measured increment per sample: check each against its own propagation
    for i in range(0, k, 16):
        out, lo, width = se2.propagate_set(poly, theta_lo, theta_width, measured[i], bounds)
        moved = se2.compose(np.c_[t, th], true_d)
        region = Polygon(out)
        assert region.is_valid
        inside = np.array([region.covers(Point(p)) for p in moved[:, :2]])
        assert inside.all(), f"moved pose outside the propagated polygon: {moved[~inside][:2]}"
        assert Arc(lo, width).contains(moved[:, 2]).all()


def test_propagated_set_is_not_much_larger_than_needed():
    """Tightness: a 1 m square moved straight by 1 m with 2 % + 2 cm, 0.1° bounds and a ±1° arc grows by
    about the error box and the sweep, not more."""
    poly = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    b = se2.OdometryBounds(0.02, 0.02, np.deg2rad(0.1))
    out, lo, width = se2.propagate_set(poly, -np.deg2rad(1), np.deg2rad(2), np.array([1.0, 0.0, 0.0]), b)
    xmin, ymin = out.min(axis=0)
    xmax, ymax = out.max(axis=0)
    e = b.measured_translation_bound(np.array([1.0, 0.0, 0.0]))
    assert xmax == pytest.approx(2.0 + e, abs=2e-3) and xmin == pytest.approx(1.0 - e, abs=2e-3)
    # sideways: ± (sin 1° · 1 m + e)
    assert ymax - 1.0 == pytest.approx(np.sin(np.deg2rad(1.0)) * (1 + e) + e, abs=2e-3)
    assert width == pytest.approx(np.deg2rad(2.2), abs=1e-9)


def test_sweep_over_a_wide_arc_keeps_the_arc_inside():
    """A point moved 3 m over a 0.6 rad arc traces a circular arc: its bulge between sub-arc ends (≈ 0.5 mm
    at 2° steps) must be enclosed, not cut by the chords."""
    poly = np.array([[0.0, 0.0], [1e-6, 0.0], [0.0, 1e-6]])
    b = se2.OdometryBounds(0.0, 0.0, 0.0)
    out, lo, width = se2.propagate_set(poly, 0.0, 0.6, np.array([3.0, 0.0, 0.0]), b)
    th = np.linspace(0.0, 0.6, 4001)
    moved = se2.compose(np.c_[np.zeros((len(th), 2)), th], np.array([3.0, 0.0, 0.0]))
    region = Polygon(out)
    assert all(region.covers(Point(p)) for p in moved[:, :2])
    assert region.area < 3.0 * 3.0 * 0.3 * 1.001  # not much more than the circular segment's fan
