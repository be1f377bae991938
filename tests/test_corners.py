"""Corner features: median filter, Adaptive Breakpoint clustering (fusion paper Eq. 5–7), L-shape fitting
(Zhang et al. 2017), corner acceptance, and the corners of a map."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import brentq
from shapely.geometry import Polygon, box
from shapely.geometry.polygon import orient

from hybridloc_cli.features.corners import (
    SEARCH_POINTS,
    Clusters,
    CornerParams,
    adaptive_breakpoints,
    breakpoint_threshold,
    extract_corners,
    fit_lshapes,
    map_corners,
    median_filter_ranges,
    polyline_vertices,
)
from hybridloc_cli.features.scan2d import Beams


def _load_world():
    spec = importlib.util.spec_from_file_location("filters_world", Path(__file__).parent / "data" / "filters_world.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


W = _load_world()
LAM = np.deg2rad(10.0)
SIG = 0.03


def _polar(points: np.ndarray) -> Beams:
    a = np.arctan2(points[:, 1], points[:, 0])
    o = np.argsort(a)
    return Beams(a[o], np.hypot(points[:, 0], points[:, 1])[o], full_circle=False)


# ---- median filter -----------------------------------------------------------------------------------
def test_median_filter_removes_a_spike_and_keeps_a_step():
    r = np.r_[np.full(10, 5.0), np.full(10, 9.0)]
    r[4] = 1.0  # spike
    f = median_filter_ranges(r, 5, wrap=False)
    assert f[4] == 5.0
    np.testing.assert_array_equal(f[:8], 5.0)
    np.testing.assert_array_equal(f[12:], 9.0)  # the depth step stays a step
    assert median_filter_ranges(r, 1).tolist() == r.tolist()


# ---- adaptive breakpoints (Eq. 5–7) ------------------------------------------------------------------
@pytest.mark.parametrize("r0,dtheta_deg", [(10.0, 1.0), (3.0, 0.5), (40.0, 0.25)])
def test_abp_splits_and_joins_exactly_at_eq7(r0, dtheta_deg):
    """Two consecutive returns join iff ‖p_n − p_{n−1}‖ ≤ r_{n−1}·sin Δθ / sin(λ − Δθ) + 3σ_r."""
    dth = np.deg2rad(dtheta_deg)
    d_max = r0 * np.sin(dth) / np.sin(LAM - dth) + 3 * SIG  # Eq. 6 + Eq. 7, by hand
    assert breakpoint_threshold(r0, dth, LAM, SIG) == pytest.approx(d_max, rel=1e-12)
    p0 = np.array([r0, 0.0])

    def gap(r1):
        return np.hypot(r1 * np.cos(dth) - p0[0], r1 * np.sin(dth) - p0[1])

    for target, clusters in ((d_max - 0.005, 1), (d_max + 0.005, 2)):
        r1 = brentq(lambda r, t=target: gap(r) - t, r0 * np.cos(dth), r0 + 10 * d_max)
        beams = Beams(np.array([0.0, dth]), np.array([r0, r1]), full_circle=False)
        cl = adaptive_breakpoints(beams, LAM, SIG)
        assert len(cl) == clusters


def test_abp_keeps_a_far_oblique_wall_and_splits_a_depth_jump():
    # a wall 10 m away seen at 30°…70° incidence (8 → 29 m), then a parallel wall 3 m behind it
    ang = np.deg2rad(np.arange(0.0, 40.0, 0.5))
    normal = np.deg2rad(-30.0)
    r = np.where(np.arange(len(ang)) < 60, 10.0, 13.0) / np.cos(ang - normal)
    cl = adaptive_breakpoints(Beams(ang, r, full_circle=False), LAM, SIG)
    assert cl.counts.tolist() == [60, 20]
    # a fixed threshold of 0.3 m would have cut the far end of the first wall
    steps = np.linalg.norm(np.diff(cl.points[:60], axis=0), axis=1)
    assert steps.max() > 0.3


def test_abp_missing_beams_widen_the_threshold_instead_of_splitting():
    ang = np.deg2rad(np.arange(0.0, 20.0, 0.25))
    r = np.full(len(ang), 6.0)
    r[30:34] = np.inf  # 4 beams without a return on a wall 6 m away (a 1.25° gap)
    cl = adaptive_breakpoints(Beams(ang, r, full_circle=False), LAM, SIG)
    assert cl.counts.tolist() == [len(ang) - 4]


def test_abp_joins_across_the_wrap_of_a_full_circle():
    ang = -np.pi + (np.arange(360) + 0.5) * np.deg2rad(1.0)
    r = np.full(360, 5.0)  # a round room
    r[100:150] = 9.0  # a recess: two breakpoints
    cl = adaptive_breakpoints(Beams(ang, r, full_circle=True), LAM, SIG)
    assert sorted(cl.counts.tolist()) == [50, 310]
    # clusters are contiguous runs after the rotation
    assert cl.starts.tolist() == [0, 50] or cl.starts.tolist() == [0, 310]
    cl2 = adaptive_breakpoints(Beams(ang, r, full_circle=False), LAM, SIG)
    assert sorted(cl2.counts.tolist()) == [50, 100, 210]


# ---- L-shape fitting ---------------------------------------------------------------------------------
def _noisy_l(rng, corner, phi, opening, lengths=(4.0, 6.0), spacing=0.05, sigma=0.01):
    """Points of an L with its corner at ``corner`` and legs at directions phi and phi + opening."""
    legs = []
    for k, L in enumerate(lengths):
        d = np.array([np.cos(phi + k * opening), np.sin(phi + k * opening)])
        n = np.array([-d[1], d[0]])
        t = np.arange(spacing, L, spacing)
        legs.append(corner + t[:, None] * d + sigma * rng.standard_normal(len(t))[:, None] * n)
    pts = np.vstack(legs)
    a = np.arctan2(pts[:, 1], pts[:, 0])
    return pts[np.argsort(a)]


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("opening_deg", [90.0, 105.0])
def test_lshape_finds_the_corner_of_a_noisy_l(seed, opening_deg):
    rng = np.random.default_rng(seed)
    corner = rng.uniform(6, 15, 2) * rng.choice([-1, 1], 2)
    # legs pointing away from the sensor (a building's outer corner seen from the street)
    out = np.arctan2(corner[1], corner[0])
    phi = out - np.deg2rad(opening_deg) / 2 + rng.uniform(-0.3, 0.3)
    pts = _noisy_l(rng, corner, phi, np.deg2rad(opening_deg))
    cl = Clusters(pts, np.hypot(*pts.T), np.arctan2(pts[:, 1], pts[:, 0]), np.array([0]), np.array([len(pts)]))
    ls = fit_lshapes(cl, np.deg2rad(1.0))
    assert np.linalg.norm(ls.corner[0] - corner) < 0.02
    dirs = np.arctan2(ls.leg_dir[0, :, 1], ls.leg_dir[0, :, 0])
    want = np.array([phi, phi + np.deg2rad(opening_deg)])
    err = np.abs(np.angle(np.exp(1j * (dirs[:, None] - want[None, :])))).min(axis=1)
    assert np.rad2deg(err).max() < 1.0
    assert np.rad2deg(ls.opening[0]) == pytest.approx(opening_deg, abs=1.0)
    assert (ls.leg_rms[0] < 0.02).all()


def test_lshape_fits_many_clusters_at_once():
    rng = np.random.default_rng(9)
    corners = [np.array([10.0, 3.0]), np.array([-4.0, 12.0]), np.array([-9.0, -9.0])]
    parts = []
    for c in corners:
        out = np.arctan2(c[1], c[0])
        parts.append(_noisy_l(rng, c, out - np.pi / 4, np.pi / 2, lengths=(3.0, 2.0)))
    pts = np.vstack(parts)
    counts = np.array([len(p) for p in parts])
    starts = np.cumsum(counts) - counts
    cl = Clusters(pts, np.hypot(*pts.T), np.arctan2(pts[:, 1], pts[:, 0]), starts, counts)
    ls = fit_lshapes(cl, np.deg2rad(1.0))
    for k, c in enumerate(corners):
        assert np.linalg.norm(ls.corner[k] - c) < 0.02


def _variance_criterion(pts, theta):
    """Zhang et al.'s var(E1) + var(E2) for direction theta, written out directly (independent of the
    compiled kernel)."""
    e1 = pts @ np.array([np.cos(theta), np.sin(theta)])
    e2 = pts @ np.array([-np.sin(theta), np.cos(theta)])
    d1 = np.minimum(e1.max() - e1, e1 - e1.min())
    d2 = np.minimum(e2.max() - e2, e2 - e2.min())
    on1 = d1 < d2
    return (d1[on1].var() if on1.any() else 0.0) + (d2[~on1].var() if (~on1).any() else 0.0)


def test_lshape_search_minimises_the_variance_criterion():
    """The coarse-to-fine search returns the best of the ±2 fine steps around the best coarse (4-step) angle,
    each scored on the strided subset of at most SEARCH_POINTS points."""
    rng = np.random.default_rng(3)
    step = np.deg2rad(1.0)
    for _ in range(20):
        c = rng.uniform(-10, 10, 2)
        phi = rng.uniform(0, 2 * np.pi)
        pts = _noisy_l(rng, c, phi, np.deg2rad(rng.uniform(60, 120)), lengths=tuple(rng.uniform(0.5, 4, 2)))
        cl = Clusters(pts, np.hypot(*pts.T), np.arctan2(pts[:, 1], pts[:, 0]), np.array([0]), np.array([len(pts)]))
        theta = fit_lshapes(cl, step).theta[0]
        sub = pts[:: max(1, -(-len(pts) // SEARCH_POINTS))]
        grid = np.arange(0.0, np.pi / 2, 4 * step)
        th0 = grid[np.argmin([_variance_criterion(sub, g) for g in grid])]
        fine = th0 + step * np.arange(-2, 3)
        costs = [_variance_criterion(sub, g) for g in fine]
        assert theta == pytest.approx(np.mod(fine[int(np.argmin(costs))], np.pi / 2), abs=1e-12)


def test_lshape_search_finds_a_right_angle_to_the_fine_step():
    """On right-angled Ls the criterion's minimum is the legs' direction: the coarse (4°) grid alone would be
    up to 2° off, the fine steps bring it within one step (1°), modulo 90°."""
    rng = np.random.default_rng(8)
    step = np.deg2rad(1.0)
    errs = []
    for _ in range(30):
        c = rng.uniform(-10, 10, 2)
        phi = rng.uniform(0, 2 * np.pi)
        pts = _noisy_l(rng, c, phi, np.pi / 2, lengths=tuple(rng.uniform(1.5, 4, 2)))
        cl = Clusters(pts, np.hypot(*pts.T), np.arctan2(pts[:, 1], pts[:, 0]), np.array([0]), np.array([len(pts)]))
        theta = fit_lshapes(cl, step).theta[0]
        d = np.mod(theta - phi, np.pi / 2)
        errs.append(min(d, np.pi / 2 - d))
    assert np.rad2deg(max(errs)) <= 1.0, np.rad2deg(max(errs))


def _dp_reference(pts, s, e, tol, out):
    """Recursive Douglas–Peucker split (perpendicular distance to the chord, first of equal maxima)."""
    if e - s < 2:
        return
    a, b = pts[s], pts[e]
    ab = b - a
    q = pts[s + 1 : e] - a
    length = np.hypot(*ab)
    d = np.abs(ab[0] * q[:, 1] - ab[1] * q[:, 0]) / length if length > 1e-9 else np.hypot(q[:, 0], q[:, 1])
    k = int(np.argmax(d))
    if d[k] > tol:
        out.append(s + 1 + k)
        _dp_reference(pts, s, s + 1 + k, tol, out)
        _dp_reference(pts, s + 1 + k, e, tol, out)


def test_polyline_vertices_match_a_recursive_douglas_peucker():
    rng = np.random.default_rng(4)
    for _ in range(30):
        parts = []
        for _ in range(rng.integers(1, 4)):
            n = int(rng.integers(3, 150))
            ang = np.cumsum(rng.normal(0.0, rng.choice([0.05, 0.3, 0.8]), n))
            parts.append(np.cumsum(0.1 * np.c_[np.cos(ang), np.sin(ang)], axis=0) + rng.normal(0, 0.01, (n, 2)))
        pts = np.vstack(parts)
        counts = np.array([len(p) for p in parts])
        starts = np.cumsum(counts) - counts
        cl = Clusters(pts, np.hypot(*pts.T), np.zeros(len(pts)), starts, counts)
        for tol in (0.02, 0.2):
            want: list[int] = []
            for s0, n in zip(starts, counts, strict=True):
                _dp_reference(pts, int(s0), int(s0 + n - 1), tol, want)
            assert polyline_vertices(cl, tol).tolist() == sorted(want)


# ---- corners of scans and maps -----------------------------------------------------------------------
def _box_facades(poly):
    ring = np.asarray(orient(poly, 1.0).exterior.coords)
    return ring[:-1], ring[1:]


def test_extract_corners_outer_corner_of_a_building():
    a1, a2 = _box_facades(box(10, 5, 25, 15))
    az = np.deg2rad(np.arange(-180, 180, 0.2))
    r = W.raycast(np.zeros(2), az, a1, a2)
    r = r + 0.01 * np.random.default_rng(0).standard_normal(len(r))
    c = extract_corners(Beams(az, r, full_circle=True), CornerParams())
    assert len(c) == 1
    np.testing.assert_allclose(c.xy[0], [10.0, 5.0], atol=0.03)
    assert bool(c.convex[0])
    assert np.rad2deg(c.bisector[0]) == pytest.approx(45.0, abs=1.0)  # legs along +x and +y


def test_extract_corners_inner_corners_of_a_room():
    a1, a2 = _box_facades(box(-4, -3, 6, 5))
    az = np.deg2rad(np.arange(-180, 180, 0.25))
    r = W.raycast(np.zeros(2), az, a1, a2)
    c = extract_corners(Beams(az, r, full_circle=True), CornerParams(min_leg_length_m=1.0))
    got = {tuple(np.round(p).astype(int)) for p in c.xy}
    assert got == {(-4, -3), (6, -3), (6, 5), (-4, 5)}
    assert not c.convex.any()


def test_no_corner_on_a_straight_wall_or_a_gentle_bend():
    az = np.deg2rad(np.arange(-60, 60, 0.25))
    wall = 8.0 / np.cos(az)
    assert len(extract_corners(Beams(az, wall, full_circle=False), CornerParams())) == 0
    bend = np.where(az < 0, wall, 8.0 / np.cos(az - np.deg2rad(10)) * np.cos(np.deg2rad(10)))
    assert len(extract_corners(Beams(az, bend, full_circle=False), CornerParams())) == 0


def test_map_corners_of_an_l_shaped_building():
    poly = orient(Polygon([(0, 0), (20, 0), (20, 10), (10, 10), (10, 20), (0, 20)]), 1.0)
    a1, a2 = _box_facades(poly)
    c, pairs = map_corners(a1, a2, np.deg2rad(30))
    assert len(c) == 6
    concave = c.xy[~c.convex]
    np.testing.assert_allclose(concave, [[10.0, 10.0]])
    # the inner corner's legs open to the outside (+x, +y), the outer corner's at (20, 0) to the inside
    k_in = int(np.flatnonzero(~c.convex)[0])
    assert np.rad2deg(c.bisector[k_in]) == pytest.approx(45.0)
    k_out = int(np.flatnonzero(np.all(np.isclose(c.xy, [20.0, 0.0]), axis=1))[0])
    assert np.rad2deg(c.bisector[k_out]) == pytest.approx(135.0)
    # each corner joins an incoming facade ending there and an outgoing one starting there
    np.testing.assert_allclose(a2[pairs[:, 0]], c.xy)
    np.testing.assert_allclose(a1[pairs[:, 1]], c.xy)


def test_map_corners_skip_shallow_turns():
    poly = orient(Polygon([(0, 0), (10, 0), (20, 1), (20, 10), (0, 10)]), 1.0)  # 5.7° turn at (10, 0)
    a1, a2 = _box_facades(poly)
    c, _ = map_corners(a1, a2, np.deg2rad(30))
    assert len(c) == 4 and not np.any(np.all(np.isclose(c.xy, [10.0, 0.0]), axis=1))
