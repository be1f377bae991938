"""Circular intersection modulo 2π and the two polygon constructions (half-plane clipping vs the paper's
corner deletion, Fig. 8)."""

from __future__ import annotations

import numpy as np
from hypothesis import example, given, settings
from hypothesis import strategies as st
from shapely.geometry import Point, Polygon

from hybridloc_cli.geometry.angles import Arc, arc_hull, intersect, intersect_many, wrap_pi
from hybridloc_cli.geometry.polygon import (
    HalfPlanes,
    box_vertices,
    clip_halfplanes,
    corner_deletion,
    polygon_area,
)

TWO_PI = 2 * np.pi


def test_intersection_across_pi():
    a = Arc.around(np.pi - 0.05, 0.1)  # [π−0.15, π+0.05]
    b = Arc.around(-np.pi + 0.02, 0.05)  # [−π−0.03, −π+0.07]
    (r,) = intersect(a, b)
    assert r.contains(np.pi) and r.contains(-np.pi + 0.04) and not r.contains(np.pi - 0.1)
    assert abs(r.width - 0.08) < 1e-9


def test_two_piece_intersection():
    a = Arc(0.0, 1.5 * np.pi)
    b = Arc(np.pi, 1.5 * np.pi)  # wraps over 0
    pieces = intersect(a, b)
    assert len(pieces) == 2
    total = sum(p.width for p in pieces)
    assert abs(total - np.pi) < 1e-9
    assert arc_hull(pieces).contains(0.1) and arc_hull(pieces).contains(np.pi + 0.1)


def test_arc_hull_keeps_an_arc_that_ends_past_a_later_one():
    # [0°, 10°] and [2°, 8°]: the hull is [0°, 10°] (it was [0°, 8°]: the gap was measured from the later
    # arc's end, not from the union's)
    hull = arc_hull([Arc(0.0, np.deg2rad(10.0)), Arc(np.deg2rad(2.0), np.deg2rad(6.0))])
    assert hull.contains(np.deg2rad(9.0)) and hull.contains(0.0)
    assert abs(hull.width - np.deg2rad(10.0)) < 1e-9
    # an arc wrapping past 2π covers the first ones beyond their end
    hull = arc_hull([Arc(np.deg2rad(350.0), np.deg2rad(30.0)), Arc(np.deg2rad(10.0), np.deg2rad(5.0))])
    assert hull.contains(np.deg2rad(18.0)) and abs(hull.width - np.deg2rad(30.0)) < 1e-9


@settings(max_examples=300, deadline=None)
@given(st.lists(st.tuples(st.floats(-10.0, 10.0), st.floats(0.0, 7.0)), min_size=1, max_size=6))
def test_arc_hull_contains_every_piece(arcs):
    pieces = [Arc(lo, w) for lo, w in arcs]
    hull = arc_hull(pieces)
    for p in pieces:
        for f in np.linspace(0.0, 1.0, 11):
            assert hull.contains(p.lo + f * min(p.width, TWO_PI))
    if len(pieces) == 1 and pieces[0].width < TWO_PI:
        assert abs(hull.width - pieces[0].width) < 1e-9


def test_disjoint_is_empty():
    assert intersect(Arc.around(0.0, 0.1), Arc.around(1.0, 0.1)) == []
    assert intersect_many([Arc.around(0.0, 0.1), Arc.around(0.15, 0.1), Arc.around(0.3, 0.05)]) == []


@settings(max_examples=500, deadline=None)
@given(st.floats(-10, 10), st.floats(0, 6.3), st.floats(-10, 10), st.floats(0, 6.3), st.floats(-10, 10))
@example(0.0, 6.296875, -1.2993928870940216e-87, 0.0, -1.2993928870940216e-87)  # a full circle ∩ a tiny point
def test_membership_of_intersection_equals_both_memberships(la, wa, lb, wb, psi):
    a, b = Arc(la, wa), Arc(lb, wb)
    pieces = intersect(a, b)
    in_both = a.contains(psi) and b.contains(psi)
    in_result = any(p.contains(psi) for p in pieces)
    if in_both:
        assert in_result  # soundness: nothing of the true intersection is lost
    elif in_result:
        # only rounding slack may add points: psi is within 1e-12 of a or b's boundary
        d = min(abs(wrap_pi(psi - x)) for x in (la, la + wa, lb, lb + wb))
        assert d < 1e-10


def test_wrapped_report():
    r = Arc(3.0, 0.5).normalized()
    assert -np.pi < r.lo <= np.pi and r.hi > np.pi and r.contains(-np.pi + 0.1)


def _random_stripes(rng, k):
    ang = rng.uniform(0, np.pi, k)
    n = np.stack([np.cos(ang), np.sin(ang)], axis=1)
    centre = rng.uniform(-1, 1, 2)
    mid = n @ centre
    w = rng.uniform(0.3, 3.0, k)
    return n, mid - w, mid + w


@settings(max_examples=150, deadline=None)
@given(st.integers(0, 10_000), st.integers(1, 12))
def test_clipping_equals_corner_deletion_and_shapely(seed, k):
    rng = np.random.default_rng(seed)
    n, lo, hi = _random_stripes(rng, k)
    box = (-5.0, -5.0, 5.0, 5.0)
    planes = HalfPlanes.from_stripes(n, lo, hi)
    p1 = clip_halfplanes(box_vertices(*box), planes)
    p2 = corner_deletion(HalfPlanes.from_box(*box) + planes)
    # independent reference: shapely intersection of the stripe polygons
    ref = Polygon(box_vertices(*box))
    for ni, a, b in zip(n, lo, hi, strict=True):
        t = np.array([-ni[1], ni[0]])
        L = 100.0
        ref = ref.intersection(Polygon([ni * a - t * L, ni * b - t * L, ni * b + t * L, ni * a + t * L]))
    if ref.is_empty or ref.area < 1e-9:
        assert len(p1) == 0 or polygon_area(p1) < 1e-6
        return
    P1, P2 = Polygon(p1), Polygon(p2)
    assert abs(P1.area - ref.area) < 1e-6 and abs(P2.area - ref.area) < 1e-6
    assert P1.symmetric_difference(ref).area < 1e-6 and P2.symmetric_difference(ref).area < 1e-6
    assert polygon_area(p1) > 0  # counter-clockwise


@settings(max_examples=100, deadline=None)
@given(st.integers(0, 10_000))
def test_points_of_all_stripes_lie_in_the_polygon(seed):
    rng = np.random.default_rng(seed)
    n, lo, hi = _random_stripes(rng, 6)
    planes = HalfPlanes.from_stripes(n, lo, hi)
    poly = clip_halfplanes(box_vertices(-5, -5, 5, 5), planes)
    pts = rng.uniform(-5, 5, (4000, 2))
    inside = planes.contains(pts)
    if not inside.any():
        return
    P = Polygon(poly)
    assert all(P.distance(Point(p)) <= 1e-9 for p in pts[inside])


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**31 - 1), st.integers(1, 80))
def test_compiled_clipping_equals_its_numpy_reference(seed, k):
    """``clip_halfplanes`` (compiled) gives the vertices of its numpy reference: the same count and the same
    coordinates to 1e-12 m (the two may round a product differently) — stripes through a random point, as
    the position polygons have them, plus random half-planes that may empty the polygon."""
    from hybridloc_cli.geometry.polygon import clip_halfplanes_numpy

    rng = np.random.default_rng(seed)
    centre = rng.uniform(-3.0, 3.0, 2)
    ang = rng.uniform(-np.pi, np.pi, k)
    nrm = np.stack([np.cos(ang), np.sin(ang)], axis=1)
    half = rng.uniform(0.05, 4.0, k)
    planes = HalfPlanes.from_stripes(nrm, nrm @ centre - half, nrm @ centre + half)
    if rng.uniform() < 0.3:
        a = rng.uniform(-np.pi, np.pi, 3)
        extra = np.stack([np.cos(a), np.sin(a)], axis=1)
        planes = HalfPlanes(np.concatenate([planes.normals, extra]), np.r_[planes.offsets, rng.uniform(-6, 6, 3)])
    start = box_vertices(-5.0, -5.0, 5.0, 5.0)
    got, want = clip_halfplanes(start, planes), clip_halfplanes_numpy(start, planes)
    assert got.shape == want.shape
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)
