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
