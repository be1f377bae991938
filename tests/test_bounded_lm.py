"""The least squares of Eq. 10–11 and the two LM solvers: convergence to the fit, the bounds respected, and no
motion along a direction the residuals do not see (a single facade: the position along it)."""

from __future__ import annotations

import numpy as np
import pytest

from hybridloc_cli.geometry.polygon import HalfPlanes, box_vertices, halfplanes_of_polygon
from hybridloc_cli.methods.hybrid.bounded_lm import Problem, bounded_lm, unbounded_lm


def _one_wall(alpha: float, d: float, truth: np.ndarray, n: int = 200, rng=None) -> Problem:
    """Points of one straight wall (normal angle alpha, n·x = d in the map frame) seen from the pose
    ``truth`` (x, y, yaw), in the sensor frame."""
    rng = rng or np.random.default_rng(0)
    nrm = np.array([np.cos(alpha), np.sin(alpha)])
    along = np.array([-nrm[1], nrm[0]])
    world = d * nrm + rng.uniform(-15.0, 15.0, n)[:, None] * along
    c, s = np.cos(truth[2]), np.sin(truth[2])
    rel = world - truth[:2]
    pts = np.stack([c * rel[:, 0] + s * rel[:, 1], -s * rel[:, 0] + c * rel[:, 1]], axis=1)
    return Problem(pts, np.broadcast_to(nrm, (n, 2)).copy(), np.full(n, d))


@pytest.mark.parametrize("alpha_deg", [0.0, 30.0, 47.0, 120.0, -75.0])
@pytest.mark.parametrize("solver", ["bounded", "unbounded"])
def test_single_facade_moves_only_across_it(alpha_deg, solver):
    alpha = np.deg2rad(alpha_deg)
    truth = np.array([0.3, -0.2, 0.02])
    prob = _one_wall(alpha, 12.0, truth)
    p0 = np.array([1.5, 1.0, 0.0])
    if solver == "bounded":
        region = halfplanes_of_polygon(box_vertices(-5.0, -5.0, 5.0, 5.0))
        res = bounded_lm(prob, p0, region, -0.2, 0.2)
    else:
        res = unbounded_lm(prob, p0)
    nrm = np.array([np.cos(alpha), np.sin(alpha)])
    along = np.array([-nrm[1], nrm[0]])
    assert res.cost < 1e-12  # the wall is fitted exactly (no noise)
    assert abs(float((res.p[:2] - truth[:2]) @ nrm)) < 1e-6 and abs(res.p[2] - truth[2]) < 1e-8
    # the position along the wall is unobservable: the solver must leave it where it started
    assert abs(float((res.p[:2] - p0[:2]) @ along)) < 1e-6


def test_bounded_iterates_stay_in_the_set_and_unbounded_may_leave_it():
    """Two nearly parallel walls with a map error: the least-squares optimum lies far along the street; the
    bounded solver stops at the set's border, the unbounded one goes there."""
    rng = np.random.default_rng(2)
    truth = np.array([0.0, 0.0, 0.0])
    a = _one_wall(np.deg2rad(90.0), 6.0, truth, rng=rng)
    b = _one_wall(np.deg2rad(-88.0), 6.0, truth, rng=rng)
    # the published second wall is off by 0.5 m: the two lines now meet ~ 30 m away along x
    prob = Problem(np.concatenate([a.points, b.points]), np.concatenate([a.normals, b.normals]),
                   np.concatenate([a.offsets, b.offsets + 0.5]))
    region = HalfPlanes.from_stripes(np.array([[1.0, 0.0], [0.0, 1.0]]), np.array([-3.0, -3.0]),
                                     np.array([3.0, 3.0]))
    p0 = np.zeros(3)
    bounded = bounded_lm(prob, p0, region, -0.1, 0.1)
    free = unbounded_lm(prob, p0)
    assert bool(region.contains(bounded.p[None, :2])[0]) and abs(bounded.p[2]) <= 0.1
    assert free.cost <= bounded.cost + 1e-12
    assert abs(free.p[0]) > 3.0  # the unconstrained optimum is outside the set


# ------------------------------------------------------------------------------------------------------
# hybrid.lm_cost: map-error — each facade's offset and direction as unknowns, marginalised
# ------------------------------------------------------------------------------------------------------
def _grouped(rng, sizes=(40, 25, 60)):
    g = np.concatenate([np.full(n, k) for k, n in enumerate(sizes)])
    s = rng.uniform(-12.0, 12.0, len(g))
    return g, s


def test_the_marginal_residual_is_the_minimum_over_each_facades_map_error():
    """|T f|² = min over (δd_i, δα_i) of Σ (f_j − δd_i − δα_i s_j)² + σ_p² Σ (δd_i²/σ_d² + δα_i²/σ_α²),
    solved here as one stacked linear least-squares problem; and T is linear, so T J is the Jacobian of T f."""
    rng = np.random.default_rng(4)
    g, s = _grouped(rng)
    sp, sd, sa = 0.05, 0.5, 0.03
    pb = Problem(rng.normal(size=(len(g), 2)), np.tile([1.0, 0.0], (len(g), 1)), np.zeros(len(g)), g, s,
                 (sp, sd, sa))
    for _ in range(5):
        f = rng.normal(0.0, 0.4, len(g))
        G = g.max() + 1
        A = np.zeros((len(g) + 2 * G, 2 * G))
        A[np.arange(len(g)), 2 * g] = 1.0
        A[np.arange(len(g)), 2 * g + 1] = s
        A[len(g) + np.arange(G), 2 * np.arange(G)] = sp / sd
        A[len(g) + G + np.arange(G), 2 * np.arange(G) + 1] = sp / sa
        b = np.concatenate([f, np.zeros(2 * G)])
        x, *_ = np.linalg.lstsq(A, b, rcond=None)
        best = float(np.sum((A @ x - b) ** 2))
        assert abs(float(np.sum(pb._marginal(f) ** 2)) - best) < 1e-9 * max(best, 1.0)
    p = np.array([0.2, -0.1, 0.03])
    J = pb.jacobian(p)
    for k in range(3):
        e = np.zeros(3)
        e[k] = 1e-6
        fd = (pb.residuals(p + e) - pb.residuals(p - e)) / 2e-6
        assert np.allclose(J[:, k], fd, atol=1e-6)


def _street(rng, angle_error_deg: float):
    """Two walls 6 m either side of the truth (the origin), 200 returns each over ±15 m; the published second
    wall is turned by ``angle_error_deg`` about its middle, 20 m behind the truth (the facade is longer than
    what the scan sees) — inside a map bound of ±3.5°."""
    truth = np.zeros(3)
    a = _one_wall(np.deg2rad(90.0), 6.0, truth, rng=rng)
    b = _one_wall(np.deg2rad(-90.0), 6.0, truth, rng=rng)
    turned = np.deg2rad(-90.0 + angle_error_deg)
    n_pub = np.array([np.cos(turned), np.sin(turned)])
    pts = np.concatenate([a.points, b.points])
    nrm = np.concatenate([a.normals, np.broadcast_to(n_pub, b.normals.shape)])
    off = np.concatenate([a.offsets, np.full(len(b.points), float(n_pub @ np.array([-20.0, -6.0])))])
    g = np.r_[np.zeros(len(a.points), int), np.ones(len(b.points), int)]
    mid = np.array([[0.0, 6.0], [-20.0, -6.0]])[g]
    lever = np.einsum("ij,ij->i", pts - mid, np.stack([-nrm[:, 1], nrm[:, 0]], axis=1))
    return pts, nrm, off, g, lever


@pytest.mark.parametrize("seed", range(4))
def test_with_the_map_error_the_estimate_does_not_slide_along_a_street(seed):
    """Eq. 11 treats each of a facade's returns as independent evidence of the published line: two published
    lines 2° apart then 'meet' ~ 340 m along the street and the optimum runs to the set's border (7 m off).
    With the map error marginalised (σ = bound / 3, the default) and the set (±7 m × ±1 m, ±5°) as a
    moment-matched prior, the position along the street stays near the set's centre (measured: 0.72 m) and
    across it near the truth; without the set prior the nearly flat valley still carries it to the border."""
    rng = np.random.default_rng(seed)
    pts, nrm, off, g, lever = _street(rng, 2.0)
    region = HalfPlanes.from_stripes(np.array([[1.0, 0.0], [0.0, 1.0]]), np.array([-7.0, -1.0]),
                                     np.array([7.0, 1.0]))
    th = np.deg2rad(5.0)
    p0 = np.array([0.0, 0.0, 0.0])
    paper = bounded_lm(Problem(pts, nrm, off), p0, region, -th, th)
    sig = (0.03, 0.9 / 3, np.deg2rad(3.5) / 3)
    cov = np.diag([14.0 ** 2 / 12, 2.0 ** 2 / 12, (2 * th) ** 2 / 12])
    sqrt_info = sig[0] * np.linalg.cholesky(np.linalg.inv(cov)).T
    marg = bounded_lm(Problem(pts, nrm, off, g, lever, sig, p0.copy(), sqrt_info), p0, region, -th, th)
    flat = bounded_lm(Problem(pts, nrm, off, g, lever, sig), p0, region, -th, th)
    assert abs(paper.p[0]) > 6.5 and abs(flat.p[0]) > 6.5  # at the border of the set
    assert abs(marg.p[0]) < 1.0 and abs(marg.p[1]) < 0.15 and abs(marg.p[2]) < np.deg2rad(1.0)
