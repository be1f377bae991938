"""The simulator's world and ray caster: exact first hits (cross-checked by brute force), hits on the
primitive's own surface, triangulation of footprints with holes."""

from __future__ import annotations

import numpy as np
import pytest
import shapely

from hybridloc_cli.simulation.world import (
    CAR,
    GROUND,
    MOVING,
    WALL,
    OrientedBox,
    Prism,
    RayCaster,
    build_world,
    distance_to_primitives,
    prism_triangles,
    ray_box,
)

E0, N0 = 456000.0, 5427000.0  # UTM magnitudes: float32 alone would be off by decimetres here


def _world():
    court = shapely.Polygon(
        [(E0 + 10, N0 + 10), (E0 + 40, N0 + 10), (E0 + 40, N0 + 35), (E0 + 10, N0 + 35)],
        [[(E0 + 18, N0 + 18), (E0 + 30, N0 + 18), (E0 + 30, N0 + 27), (E0 + 18, N0 + 27)]],
    )
    ell = shapely.Polygon(
        [
            (E0 - 30, N0 - 5),
            (E0 - 12, N0 - 5),
            (E0 - 12, N0 + 4),
            (E0 - 20, N0 + 4),
            (E0 - 20, N0 + 15),
            (E0 - 30, N0 + 15),
        ]
    )
    car = shapely.box(E0 + 2, N0 - 12, E0 + 6.4, N0 - 10.2)
    prisms = [
        Prism(court, 99.0, 112.0, WALL, 0, top=True),
        Prism(ell, 99.0, 118.5, WALL, 1, top=True),
        Prism(car, 100.3, 101.1, CAR, -1, bottom=True, top=True),
    ]
    return build_world(prisms, [], 100.0, (E0 - 80, N0 - 80, E0 + 80, N0 + 80))


def _brute_force(tris, o, d):
    """Möller–Trumbore against every triangle, float64 (N rays × T triangles)."""
    v0, v1, v2 = tris[:, 0], tris[:, 1], tris[:, 2]
    e1, e2 = v1 - v0, v2 - v0
    p = np.cross(d[:, None, :], e2[None])
    det = np.einsum("tk,ntk->nt", e1, p)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / det
        s = o[:, None, :] - v0[None]
        u = np.einsum("ntk,ntk->nt", s, p) * inv
        q = np.cross(s, e1[None])
        v = np.einsum("nk,ntk->nt", d, q) * inv
        t = np.einsum("tk,ntk->nt", e2, q) * inv
    ok = (np.abs(det) > 1e-12) & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 1e-9)
    t = np.where(ok, t, np.inf)
    j = np.argmin(t, axis=1)
    return t[np.arange(len(o)), j], j


def test_first_hits_match_brute_force_in_float64():
    world = _world()
    caster = RayCaster(world)
    rng = np.random.default_rng(3)
    n = 3000
    o = np.column_stack([E0 + rng.uniform(-5, 5, n), N0 + rng.uniform(-8, 2, n), np.full(n, 101.73)])
    az, el = rng.uniform(-np.pi, np.pi, n), rng.uniform(-0.43, 0.2, n)
    d = np.column_stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    t, label, prim, cos_inc = caster.cast(o, d)
    t_ref, j = _brute_force(world.triangles, o, d)
    hit = np.isfinite(t_ref)
    assert hit.mean() > 0.6  # rays upwards past the roofs escape
    assert np.array_equal(np.isfinite(t), hit)
    np.testing.assert_allclose(t[hit], t_ref[hit], rtol=0, atol=1e-6)
    # the label is the one of the triangle brute force found, except on shared edges (equal t)
    same = label[hit] == world.labels[j[hit]]
    assert same.mean() > 0.999
    assert np.all((cos_inc[hit] > 0) & (cos_inc[hit] <= 1))


def test_hits_lie_on_the_claimed_primitive():
    world = _world()
    caster = RayCaster(world)
    rng = np.random.default_rng(5)
    n = 20000
    o = np.tile([E0, N0, 101.73], (n, 1))
    az, el = rng.uniform(-np.pi, np.pi, n), rng.uniform(-0.43, 0.3, n)
    d = np.column_stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    t, label, prim, _ = caster.cast(o, d)
    ok = np.isfinite(t)
    pts = o[ok] + t[ok, None] * d[ok]
    dist = distance_to_primitives(pts, world, prim[ok])
    assert dist.max() < 1e-6
    assert {GROUND, WALL, CAR} <= set(np.unique(label[ok]).tolist())
    assert np.allclose(pts[label[ok] == GROUND, 2], 100.0, atol=1e-9)


def test_courtyard_caps_cover_the_polygon_not_the_hole():
    poly = shapely.Polygon([(0, 0), (30, 0), (30, 20), (0, 20)], [[(10, 5), (20, 5), (20, 15), (10, 15)]])
    tris, labels, prim = prism_triangles([Prism(poly, 0.0, 10.0, WALL, 0, top=True)])
    top = tris[np.all(np.isclose(tris[:, :, 2], 10.0), axis=1)]
    u, v = top[:, 1, :2] - top[:, 0, :2], top[:, 2, :2] - top[:, 0, :2]
    a = 0.5 * np.abs(u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0])
    assert a.sum() == pytest.approx(poly.area, rel=1e-12)
    walls = tris[~np.all(np.isclose(tris[:, :, 2], 10.0), axis=1)]
    assert len(walls) == 2 * 8  # 4 outer + 4 inner quads


def test_moving_box_hit_analytically():
    box = OrientedBox(np.array([10.0, 0.0, 1.0]), 0.3, np.array([2.25, 0.9, 0.7]))
    o = np.zeros((3, 3)) + [0.0, 0.0, 1.0]
    d = np.array([[1.0, 0.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    t, c = ray_box(o, d, box)
    assert np.isfinite(t[0]) and np.isinf(t[1]) and np.isinf(t[2])
    p = o[0] + t[0] * d[0]
    # the hit is on the box's surface: in box coordinates one |coordinate| equals its half extent
    rot = np.array([[np.cos(0.3), np.sin(0.3)], [-np.sin(0.3), np.cos(0.3)]])
    q = rot @ (p[:2] - box.centre[:2])
    assert min(abs(abs(q[0]) - 2.25), abs(abs(q[1]) - 0.9)) < 1e-9
    world = _world()
    caster = RayCaster(world)
    oo = np.array([[E0, N0 - 20, 101.0]])
    dd = np.array([[0.0, 1.0, 0.0]])
    far = OrientedBox(np.array([E0, N0 - 15, 101.0]), 0.0, np.array([2.25, 0.9, 0.7]))
    t2, lab, prim, _ = caster.cast(oo, dd, (far,))
    assert lab[0] == MOVING and prim[0] == -2 and t2[0] == pytest.approx(5.0 - 0.9)
