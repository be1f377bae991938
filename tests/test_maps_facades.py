"""Facades from footprints: outward normals, collinear merging, shared walls, short segments."""

from __future__ import annotations

import time

import numpy as np
import pytest
import shapely
from shapely import affinity
from shapely.geometry import Point, Polygon, box

from hybridloc_cli.maps.facades import build_facades, merge_collinear, ring_segments

DEFAULTS = dict(merge_angle_rad=np.deg2rad(3.0), min_length_m=1.0, shared_tolerance_m=0.05)


def facades(footprints, **kw):
    return build_facades(footprints, **{**DEFAULTS, **kw})


def as_set(f, nd=6):
    """Facades as a set of rounded (x1, y1, x2, y2) tuples."""
    return {tuple(np.round(np.r_[a, b], nd)) for a, b in zip(f.a1, f.a2, strict=True)}


def test_two_buildings_with_a_shared_wall_lose_exactly_that_wall():
    a = box(0, 0, 10, 10)
    b = box(10, 0, 20, 10)
    f = facades([a, b])
    alone = as_set(facades([a])) | as_set(facades([b]))
    assert len(alone) == 8
    # exactly the two copies of the wall x = 10 (one per building, facing each other) are gone
    assert alone - as_set(f) == {(10, 0, 10, 10), (10, 10, 10, 0)}
    assert as_set(f) <= alone
    assert len(f) == 6
    assert np.isclose(f.length.sum(), 60.0)
    assert sorted(f.building.tolist()) == [0, 0, 0, 1, 1, 1]


def test_partly_shared_wall_keeps_the_uncovered_parts():
    a = box(0, 0, 10, 10)
    b = box(10, 2, 15, 6)  # touches a's east wall between y = 2 and y = 6
    f = facades([a, b])
    on_x10 = np.isclose(f.a1[:, 0], 10) & np.isclose(f.a2[:, 0], 10)
    east = list(zip(f.a1[on_x10 & (f.building == 0)], f.a2[on_x10 & (f.building == 0)], strict=True))
    pieces = sorted((min(p[1], q[1]), max(p[1], q[1])) for p, q in east)
    assert np.allclose(pieces, [(0, 2), (6, 10)])
    # b's west wall is covered completely: b keeps its three other walls
    assert not np.any(on_x10 & (f.building == 1))
    assert np.isclose(f.length[f.building == 1].sum(), 5 + 4 + 5)


def test_walls_that_only_nearly_touch_stay():
    a = box(0, 0, 10, 10)
    b = box(10.2, 0, 20, 10)  # 20 cm gap: both walls are visible (e.g. from above / a narrow passage)
    assert len(facades([a, b])) == 8
    # within the tolerance they are one wall
    assert len(facades([a, b], shared_tolerance_m=0.25)) == 6


def test_collinear_neighbours_are_merged():
    # a 20 × 10 rectangle with extra vertices along its edges and a 1° kink in the south wall
    kink = 10 * np.tan(np.deg2rad(1.0))
    ring = [(0, 0), (5, 0), (10, 0), (20, kink), (20, 5), (20, 10), (12, 10), (0, 10)]
    f = facades([Polygon(ring)])
    assert len(f) == 4
    assert np.isclose(f.length.sum(), 60.0, atol=0.2)
    # a threshold below the kink keeps it: the south wall stays two facades (the extra vertex on it merges)
    f_strict = facades([Polygon(ring)], merge_angle_rad=np.deg2rad(0.5))
    assert len(f_strict) == 5


def test_ring_seam_in_the_middle_of_a_wall_is_merged_across():
    # the ring starts (and ends) in the middle of the south wall
    ring = [(5, 0), (10, 0), (10, 10), (0, 10), (0, 0)]
    f = facades([Polygon(ring)])
    assert len(f) == 4
    assert {round(v, 6) for v in f.length} == {10.0}


def test_curved_wall_is_split_not_collapsed():
    # a circle of 360 one-degree turns: merging must not turn it into a few long chords
    r = 20.0
    t = np.deg2rad(np.arange(360))
    circle = Polygon(np.c_[r * np.cos(t), r * np.sin(t)])
    thr = np.deg2rad(3.0)
    f = facades([circle], merge_angle_rad=thr)
    # every facade is a chord of at most ~thr of arc on each side: its sagitta is bounded accordingly
    mid = (f.a1 + f.a2) / 2
    sagitta = r - np.hypot(mid[:, 0], mid[:, 1])
    assert sagitta.max() <= r * (1 - np.cos(2 * thr)) + 1e-9
    assert 360 / 8 <= len(f) <= 360
    assert np.isclose(f.length.sum(), circle.length, rtol=0.01)


@pytest.mark.parametrize("seed", range(5))
def test_outward_normals_point_out_of_the_building(seed):
    rng = np.random.default_rng(seed)
    # an L-shaped building with a courtyard, randomly rotated, given clockwise half the time
    shell = [(0, 0), (40, 0), (40, 15), (15, 15), (15, 40), (0, 40)]
    hole = [(3, 3), (10, 3), (10, 10), (3, 10)]
    poly = Polygon(shell, [hole])
    poly = affinity.rotate(poly, rng.uniform(0, 360), origin=(0, 0))
    poly = affinity.translate(poly, *rng.uniform(-1e3, 1e3, 2))
    if seed % 2:
        poly = shapely.orient_polygons(poly, exterior_cw=True)
    f = facades([poly])
    assert len(f) == 6 + 4
    mid = (f.a1 + f.a2) / 2
    eps = 0.05
    outside = [not poly.contains(Point(p)) for p in mid + eps * f.normal]
    inside = [poly.contains(Point(p)) for p in mid - eps * f.normal]
    assert all(outside) and all(inside)
    # the courtyard's facades face into the courtyard
    court = Polygon(poly.interiors[0])
    in_court = [court.contains(Point(p)) for p in mid + eps * f.normal]
    assert sum(in_court) == 4


def test_short_segments_are_dropped():
    # a 0.5 m jog in the north wall: its 0.5 m step is no facade, the two north parts are
    ring = [(0, 0), (20, 0), (20, 10), (10, 10), (10, 10.5), (0, 10.5)]
    f = facades([Polygon(ring)])
    assert f.length.min() >= 1.0
    assert len(f) == 5
    assert len(facades([Polygon(ring)], min_length_m=0.1)) == 6


def test_multipolygon_parts_keep_their_building_index():
    mp = shapely.MultiPolygon([box(0, 0, 5, 5), box(10, 0, 15, 5)])
    f = facades([box(-20, -20, -10, -10), mp])
    assert np.bincount(f.building).tolist() == [4, 8]


def test_merge_collinear_returns_original_vertices():
    ring = Polygon([(0, 0), (3, 0.01), (6, 0), (6, 6), (0, 6)])
    a1, a2, _, rid = ring_segments([ring])
    m1, m2, _ = merge_collinear(a1, a2, rid, np.deg2rad(3.0))
    verts = {tuple(v) for v in np.r_[a1, a2]}
    assert all(tuple(v) in verts for v in np.r_[m1, m2])


def test_bounds_are_carried():
    f = facades([box(0, 0, 10, 10)], pos_bound_m=0.9, angle_bound_rad=0.05)
    assert f.pos_bound_m == 0.9 and f.angle_bound_rad == 0.05


def test_fifteen_thousand_buildings_are_fast():
    # a city of 15 000 row houses in blocks (many shared walls), like kaiserslautern.osm.gz
    rng = np.random.default_rng(3)
    n_side = 123
    x0, y0 = np.meshgrid(np.arange(n_side) * 12.0, np.arange(n_side) * 15.0)
    x0, y0 = x0.ravel()[:15000], y0.ravel()[:15000]
    w = np.where(np.arange(15000) % 10 == 9, 8.0, 12.0)  # every tenth house leaves a gap
    d = rng.uniform(8, 11, 15000)
    polys = shapely.box(x0, y0, x0 + w, y0 + d)
    t = time.perf_counter()
    f = facades(list(polys))
    dt = time.perf_counter() - t
    assert dt < 5.0, f"build_facades took {dt:.2f} s for 15 000 buildings"
    assert np.bincount(f.building, minlength=15000).min() >= 2
