"""The interval method's tightening (issue: sets as tight as the paper's) — each piece keeps the guarantee.

* the iHT votes about each cluster's own reference point (hough.recentred_boxes): the re-expressed polar
  boxes enclose the original annular sectors, and a far wall seen obliquely gets a narrow [α_l], [d_l] that
  still contains the true line;
* a polygon handed to the bounded LM clockwise (the relaxed sets' hull) is the same region as counter-clockwise.
"""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from hybridloc_cli.features.boxes import Boxes2D
from hybridloc_cli.geometry.interval import Interval
from hybridloc_cli.geometry.polygon import convex_hull, halfplanes_of_polygon, polygon_area
from hybridloc_cli.methods.hybrid.hough import HoughParams, interval_hough_many, recentred_boxes


@settings(max_examples=200, deadline=None)
@given(
    rho=st.floats(0.5, 80.0),
    drho=st.floats(0.0, 0.3),
    phi=st.floats(-np.pi, np.pi),
    dphi=st.floats(0.0, 0.05),
    rx=st.floats(-60.0, 60.0),
    ry=st.floats(-60.0, 60.0),
    seed=st.integers(0, 2**31 - 1),
)
def test_recentred_polar_boxes_enclose_the_sector(rho, drho, phi, dphi, rx, ry, seed):
    rng = np.random.default_rng(seed)
    r_iv = Interval(np.array([rho]), np.array([rho + drho]))
    p_iv = Interval(np.array([phi - dphi]), np.array([phi + dphi]))
    ref = np.array([[rx, ry]])
    r_lo, r_hi, bearing, half = recentred_boxes(r_iv, p_iv, ref)
    # points of the annular sector, its corners and edges included
    rr = np.r_[rho, rho, rho + drho, rho + drho, rng.uniform(rho, rho + drho, 300)]
    pp = np.r_[phi - dphi, phi + dphi, phi - dphi, phi + dphi, rng.uniform(phi - dphi, phi + dphi, 300)]
    pts = np.stack([rr * np.cos(pp), rr * np.sin(pp)], axis=1) - ref
    dist = np.hypot(pts[:, 0], pts[:, 1])
    assert np.all(dist >= r_lo[0] - 1e-9) and np.all(dist <= r_hi[0] + 1e-9)
    ang = np.abs(np.mod(np.arctan2(pts[:, 1], pts[:, 0]) - bearing[0] + np.pi, 2 * np.pi) - np.pi)
    far = dist > 1e-6  # the bearing of a point at ref itself is undefined
    assert np.all(ang[far] <= half[0] + 1e-9)


def _oblique_wall(rng, noise=0.8, d=-20.0):
    """Boxes of a wall 30–50 m ahead seen at 60° (range ±5 cm, azimuth ±0.125°), and its true (α, d)."""
    alpha = np.deg2rad(-60.0)  # outward normal of the wall seen from the sensor: n·p = d < 0 on the wall
    n = np.array([np.cos(alpha), np.sin(alpha)])
    u = np.array([-n[1], n[0]])
    s = rng.uniform(20.0, 40.0, 600)
    pts = d * n + s[:, None] * u
    rho_t, phi_t = np.hypot(pts[:, 0], pts[:, 1]), np.arctan2(pts[:, 1], pts[:, 0])
    rb, ab = 0.05, np.deg2rad(0.125)
    rho_m = rho_t + rng.uniform(-noise, noise, len(s)) * rb
    phi_m = phi_t + rng.uniform(-noise, noise, len(s)) * ab
    boxes = Boxes2D(Interval(rho_m - rb, rho_m + rb), Interval(phi_m - ab, phi_m + ab),
                    np.stack([rho_m * np.cos(phi_m), rho_m * np.sin(phi_m)], axis=1), np.arange(len(s)))
    return boxes, alpha, d


def _extract_line(boxes, alpha, d, params):
    """The iHT's line of one wall's boxes in a window of ±13.5° and ±8 m around its true (α, d)."""
    win_a = Interval(np.array([alpha - np.deg2rad(13.5)]), np.array([alpha + np.deg2rad(13.5)]))
    win_d = Interval(np.array([d - 8.0]), np.array([min(d + 8.0, 0.0)]))
    (line,) = interval_hough_many(boxes, [np.arange(len(boxes))], win_a, win_d, params, [0], [False])
    return line


def test_far_oblique_wall_gives_a_narrow_line_that_contains_the_truth():
    rng = np.random.default_rng(3)
    params = HoughParams(np.deg2rad(0.5), 0.01, 0.98, 2.0, 150, 3.0)
    for _ in range(5):
        boxes, alpha, d = _oblique_wall(rng)
        line = _extract_line(boxes, alpha, d, params)
        assert line is not None
        assert float(line.alpha.lo) <= alpha <= float(line.alpha.hi)
        assert float(line.d.lo) <= d <= float(line.d.hi)
        # voting about the sensor origin this wall gives ±1.0° and ±0.42 m (a diagonal band of kept cells
        # hulled into a box); about the cluster's own point ±0.5° and ±0.31 m
        assert float(line.alpha.hi - line.alpha.lo) / 2 <= np.deg2rad(0.75)
        assert float(line.d.hi - line.d.lo) / 2 <= 0.36


def test_the_fine_refinement_keeps_the_true_line_and_narrows_it():
    """``hybrid.hough.refine_angle_cell_deg``: each hypothesis extracted again with 0.1° cells over its own
    boxes, in the window of its 0.5° cells. Over random far oblique walls (LiDAR noise near its bounds) the
    refined [α_l] and [e] contain the true line and [α_l] is narrower (measured: 1.0° → 0.63° wide on
    average; with 0.5° cells the kept region is the boxes' set of lines widened by up to a cell each side)."""
    rng = np.random.default_rng(11)
    coarse = HoughParams(np.deg2rad(0.5), 0.01, 0.98, 2.0, 150, 3.0)
    fine = HoughParams(np.deg2rad(0.5), 0.01, 0.98, 2.0, 150, 3.0, refine_angle_cell_rad=np.deg2rad(0.1))
    wc, wf = [], []
    for _ in range(20):
        boxes, alpha, d = _oblique_wall(rng, noise=0.9, d=float(rng.uniform(-30.0, -10.0)))
        a, b = _extract_line(boxes, alpha, d, coarse), _extract_line(boxes, alpha, d, fine)
        assert a is not None and b is not None
        assert float(b.alpha.lo) <= alpha <= float(b.alpha.hi)
        e_true = d - float(np.cos(alpha) * b.pivot[0] + np.sin(alpha) * b.pivot[1])
        assert float(b.e.lo) <= e_true <= float(b.e.hi)
        assert float(b.d.lo) <= d <= float(b.d.hi)
        assert float(b.alpha.lo) >= float(a.alpha.lo) and float(b.alpha.hi) <= float(a.alpha.hi)
        wc.append(float(a.alpha.width))
        wf.append(float(b.alpha.width))
    assert np.mean(wf) < 0.75 * np.mean(wc), (np.rad2deg(np.mean(wc)), np.rad2deg(np.mean(wf)))


def test_the_pivot_form_of_a_far_oblique_wall_contains_the_true_line_and_is_narrow():
    """The iHT keeps each line's own form about its cluster's reference point p: n(α)·(m − p) ∈ [e] for
    α ∈ [α_l]. For the true line (α, d) that means d − n(α)·p ∈ [e]; and [e] is far narrower than [d_l]
    (measured on these walls: ±0.01–0.02 m against ±0.3 m), which is what the position stripes gain."""
    rng = np.random.default_rng(5)
    params = HoughParams(np.deg2rad(0.5), 0.01, 0.98, 2.0, 150, 3.0)
    for _ in range(5):
        boxes, alpha, d = _oblique_wall(rng)
        line = _extract_line(boxes, alpha, d, params)
        assert line is not None and line.pivot is not None and line.e is not None
        e_true = d - float(np.cos(alpha) * line.pivot[0] + np.sin(alpha) * line.pivot[1])
        assert float(line.e.lo) <= e_true <= float(line.e.hi)
        assert float(line.e.hi - line.e.lo) < 0.25 * float(line.d.hi - line.d.lo)


def test_orientation_splits_give_subsets_that_contain_the_truth():
    """``hybrid.orientation_splits``: the polygon per sub-arc of [θ] (with the pivot form of each line's
    normal stripe), the set their hull. Over random box worlds (map errors and LiDAR noise near their
    bounds) every split set contains the truth, lies inside the unsplit one, and on average is smaller."""
    import sys
    from pathlib import Path

    from shapely.geometry import Point, Polygon

    from hybridloc_cli.config import RunConfig
    from hybridloc_cli.evaluation.metrics import rectangle_radii
    from hybridloc_cli.methods.hybrid.localizer import HybridPipeline
    from hybridloc_cli.sensors import get_profile

    sys.path.insert(0, str(Path(__file__).parent))
    from boxworld import make_scene

    profile = get_profile("hdl64")
    one, many = RunConfig().hybrid, RunConfig().hybrid
    one.orientation_splits, many.orientation_splits = 1, 8
    small_one, small_many = [], []
    for seed in range(40):
        scene = make_scene(np.random.default_rng(1000 + seed), profile, n_buildings=5)
        a = HybridPipeline(scene.published, profile, one).feasible_set(scene.frame)
        b = HybridPipeline(scene.published, profile, many).feasible_set(scene.frame)
        assert a.status in ("ok", "no_facades") and b.status == a.status, f"seed {seed}: {a.status} {b.status}"
        if a.status != "ok":
            continue
        t = scene.truth
        pa, pb = Polygon(a.polygon + a.origin), Polygon(b.polygon + b.origin)
        assert pb.distance(Point(t.x, t.y)) <= 1e-6 and b.theta.contains(t.yaw), f"seed {seed}: truth outside"
        assert pa.buffer(1e-6).contains(pb), f"seed {seed}: split set outside the unsplit one"
        assert b.theta.width <= a.theta.width + 1e-9
        small_one.append(rectangle_radii(np.array([pa], dtype=object))[0][0])
        small_many.append(rectangle_radii(np.array([pb], dtype=object))[0][0])
    assert len(small_one) >= 30
    assert np.mean(small_many) < 0.97 * np.mean(small_one), (np.mean(small_one), np.mean(small_many))


def test_clockwise_polygon_gives_the_same_region():
    rng = np.random.default_rng(0)
    pts = rng.normal(size=(40, 2)) * 3.0
    ccw = convex_hull(pts)
    assert polygon_area(ccw) > 0
    inside = rng.uniform(-0.5, 0.5, size=(200, 2)) + ccw.mean(axis=0)
    inside = inside[halfplanes_of_polygon(ccw).contains(inside)]
    assert len(inside) > 50
    cw = ccw[::-1]
    assert polygon_area(cw) < 0
    # the relaxed sets' shapely hull came clockwise: the bounded LM then saw an empty region
    assert np.all(halfplanes_of_polygon(cw).contains(inside))
    assert np.all(halfplanes_of_polygon(ccw).contains(pts, tol=1e-9))


def test_convex_hull_of_collinear_points_contains_them():
    pts = np.array([[0.0, 0.0], [1.0, 1.0], [2.0, 2.0]])
    hull = convex_hull(pts)
    assert polygon_area(hull) >= 0
    assert np.all(halfplanes_of_polygon(hull).contains(pts, tol=0.0))


def _wall_with_a_small_run(rng, n_big, n_small, offset):
    """A wall 12 m ahead: a long run of boxes and, 4 m past a gap, a short run offset by ``offset`` (m)."""
    s = np.r_[rng.uniform(-6.0, 4.0, n_big), rng.uniform(8.0, 10.0, n_small)]
    off = np.r_[np.zeros(n_big), np.full(n_small, offset)]
    pts = np.stack([12.0 + off + rng.uniform(-0.03, 0.03, len(s)), s], axis=1)
    rho, phi = np.hypot(pts[:, 0], pts[:, 1]), np.arctan2(pts[:, 1], pts[:, 0])
    rb, ab = 0.05, np.deg2rad(0.125)
    return Boxes2D(Interval(rho - rb, rho + rb), Interval(phi - ab, phi + ab), pts, np.arange(len(s)))


@settings(max_examples=12, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), n_small=st.integers(20, 120), offset=st.floats(-0.06, 0.06))
def test_a_gap_split_only_widens_when_a_run_gives_no_line(seed, n_small, offset):
    """The gap split replaces a line by its runs' lines; a run below the minimum support gives none, and
    then, the runs lying on one straight line (one wall seen through an occlusion), the unsplit line (which
    may be that run's wall) stays in the hull: the split never narrows. "One straight line" is the bend
    test's: the runs' chord tilts by less than one angle cell (0.5° here; an offset of 6 cm over the 10 m
    between the runs is 0.34°). A larger offset (0.14 m: 0.8°) is two walls, whose chord is not kept — see
    the next test; hypothesis found such offsets when this test drew them up to 0.15 m."""
    rng = np.random.default_rng(seed)
    boxes = _wall_with_a_small_run(rng, 300, n_small, offset)
    win_a = Interval(np.array([-np.deg2rad(10.0)]), np.array([np.deg2rad(10.0)]))
    win_d = Interval(np.array([9.0]), np.array([15.0]))
    out = {}
    for gap in (3.0, 1e9):
        params = HoughParams(np.deg2rad(0.5), 0.01, 0.98, 2.0, 150, 3.0, max_gap_m=gap)
        (line,) = interval_hough_many(boxes, [np.arange(len(boxes))], win_a, win_d, params, [0], [False])
        out[gap] = line
    split, whole = out[3.0], out[1e9]
    if whole is None:
        return
    assert split is not None
    assert float(split.alpha.lo) <= float(whole.alpha.lo) and float(whole.alpha.hi) <= float(split.alpha.hi)
    assert float(split.d.lo) <= float(whole.d.lo) and float(whole.d.hi) <= float(split.d.hi)
    assert set(whole.support.tolist()) <= set(split.support.tolist()) | set(range(300))


def _recess(rng, n_per_wall, step, alpha, half_gap=1.6, length=5.5, dist=24.0):
    """Two parallel walls of normal angle ``alpha``, ``length`` long, the second ``step`` behind the first,
    ``2·half_gap`` apart along them (an occlusion or a recess between them: the box-world scene of seed 11
    that once broke containment). The chord through both is tilted by about atan(step / span) against them."""
    n = np.array([np.cos(alpha), np.sin(alpha)])
    t = np.array([-n[1], n[0]])
    s = np.r_[rng.uniform(-half_gap - length, -half_gap, n_per_wall),
              rng.uniform(half_gap, half_gap + length, n_per_wall)]
    off = np.r_[np.zeros(n_per_wall), np.full(n_per_wall, step)]
    pts = (dist + off + rng.uniform(-0.02, 0.02, len(s)))[:, None] * n + s[:, None] * t
    rho, phi = np.hypot(pts[:, 0], pts[:, 1]), np.arctan2(pts[:, 1], pts[:, 0])
    rb, ab = 0.05, np.deg2rad(0.1)
    return Boxes2D(Interval(rho - rb, rho + rb), Interval(phi - ab, phi + ab), pts, np.arange(len(s)))


@settings(max_examples=10, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), step=st.floats(0.25, 0.4))
def test_a_gap_split_keeps_no_tilted_chord_of_two_walls(seed, step):
    """Two parallel offset walls beyond a gap fit one line through both (the chord, tilted against them)
    within the boxes. The gap split gives each run too few boxes for a line of its own; the unsplit line may
    stand in for them only when the runs lie on one straight line — here they do not, so any line extracted
    contains the walls' true normal angle (before: the chord was kept and its [α_l] missed the walls')."""
    rng = np.random.default_rng(seed)
    alpha = np.deg2rad(93.6)
    boxes = _recess(rng, 100, step, alpha)
    win_a = Interval(np.array([alpha - np.deg2rad(10.0)]), np.array([alpha + np.deg2rad(10.0)]))
    win_d = Interval(np.array([21.0]), np.array([27.0]))
    params = HoughParams(np.deg2rad(0.5), 0.01, 0.98, 2.0, 150, 3.0, max_gap_m=3.0)
    (line,) = interval_hough_many(boxes, [np.arange(len(boxes))], win_a, win_d, params, [0], [False])
    if line is not None:
        assert float(line.alpha.lo) <= alpha <= float(line.alpha.hi)


def test_a_kinked_wall_is_not_merged_beyond_the_tolerance():
    """A merged facade is read as one straight wall under the map bounds; a 1° kink over 10 m puts the
    middle vertex 17 cm off the chord, so with the default tolerance (2 cm) it stays two facades, while a
    vertex exactly on a straight edge is merged away."""
    from shapely.geometry import Polygon

    from hybridloc_cli.config.core import MapConfig
    from hybridloc_cli.maps.facades import build_facades

    kink = 10 * np.tan(np.deg2rad(1.0))
    ring = [(0, 0), (5, 0), (10, 0), (20, kink), (20, 5), (20, 10), (12, 10), (0, 10)]
    tol = MapConfig().merge_tolerance_m
    f = build_facades([Polygon(ring)], merge_angle_rad=np.deg2rad(3.0), min_length_m=1.0, shared_tolerance_m=0.05,
                      merge_tolerance_m=tol)
    assert len(f) == 5
    # every published vertex of the ring lies on some facade (no chord cuts a corner)
    pts = np.array(ring, dtype=float)
    d = np.min([np.abs((pts - a) @ n) + np.maximum(0, np.abs((pts - (a + b) / 2) @ np.array([-n[1], n[0]]))
                                                     - np.linalg.norm(b - a) / 2)
                for a, b, n in zip(f.a1, f.a2, f.normal, strict=True)], axis=0)
    assert d.max() <= tol + 1e-9


def test_hough_presets_by_sensor_kind():
    """``auto`` picks the planar preset for 2D scanners (tens of returns per wall) and the authors' for 3D."""
    from hybridloc_cli.config.methods import HOUGH_PRESETS, HoughConfig, HybridConfig
    from hybridloc_cli.methods.hybrid.localizer import hough_params

    auto = HoughConfig(preset="auto")
    assert auto.resolved("2d") == HOUGH_PRESETS["planar"]
    assert auto.resolved("3d") == HOUGH_PRESETS["authors-code"]
    assert HoughConfig(preset="auto", min_support=40).resolved("2d")["min_support"] == 40
    assert hough_params(HybridConfig(hough=HoughConfig(preset="auto")), "2d").min_support == 12
    assert hough_params(HybridConfig(), "2d").min_support == 150  # the default stays the authors' preset


def test_more_passes_give_subsets_that_still_contain_the_truth():
    """``hybrid.passes`` = 2 re-runs selection and iHT inside the first set: on random box worlds every second
    set lies inside the first (orientation arc and polygon), contains the truth, and some are smaller."""
    import sys
    from pathlib import Path

    from shapely.geometry import Point, Polygon

    from hybridloc_cli.config import RunConfig
    from hybridloc_cli.methods.hybrid.localizer import HybridPipeline
    from hybridloc_cli.sensors import get_profile

    sys.path.insert(0, str(Path(__file__).parent))
    from boxworld import make_scene

    profile = get_profile("hdl64")
    one, two = RunConfig().hybrid, RunConfig().hybrid
    two.passes = 2
    shrunk = 0
    for seed in range(12):
        scene = make_scene(np.random.default_rng(seed), profile, n_buildings=6)
        a = HybridPipeline(scene.published, profile, one).refined_set(scene.frame)
        b = HybridPipeline(scene.published, profile, two).refined_set(scene.frame)
        if a.status != "ok":
            continue
        assert b.status == "ok"
        pa, pb = Polygon(a.polygon + a.origin), Polygon(b.polygon + b.origin)
        assert pa.buffer(1e-6).contains(pb), f"seed {seed}: second pass outside the first"
        # (outward rounding may widen an arc by a few ulp)
        assert b.theta.width <= a.theta.width + 1e-9 and a.theta.contains(b.theta.lo + 1e-9)
        t = scene.truth
        assert pb.distance(Point(t.x, t.y)) <= 1e-3 and b.theta.contains(t.yaw), f"seed {seed}: truth lost"
        shrunk += pb.area < pa.area - 1e-3 or b.theta.width < a.theta.width - 1e-9
    assert shrunk >= 3


def test_a_merged_line_keeps_a_pivot_form_that_holds_the_true_line():
    """Lines of several clusters merged into one match (shared boxes of parallel facades) keep the pivot form
    about the best line's reference point: each member's [e] is moved there with n([α])·(p_g − p). When the
    best line is another wall's, the true line of the other member must still satisfy the merged form."""
    from hybridloc_cli.methods.hybrid.localizer import _merge

    rng = np.random.default_rng(11)
    params = HoughParams(np.deg2rad(0.5), 0.01, 0.98, 2.0, 150, 3.0)

    for _ in range(5):
        true_line = _extract_line(*(wall := _oblique_wall(rng)), params)
        _, alpha, d = wall
        other = _extract_line(*_oblique_wall(rng, d=-21.5), params)
        assert true_line is not None and other is not None  # a parallel wall 1.5 m further: its reference point too
        m = _merge([other, true_line], other)
        assert m.pivot is not None and np.array_equal(m.pivot, other.pivot)
        e_true = d - float(np.cos(alpha) * m.pivot[0] + np.sin(alpha) * m.pivot[1])
        assert float(m.e.lo) <= e_true <= float(m.e.hi)


def test_pruning_a_lines_facades_keeps_the_truth_and_shrinks_the_sets():
    """``hybrid.prune_alternatives``: in a street of terraced houses a line on one house front is named for its
    collinear neighbours too (the match holds several facades). A facade whose own stripes do not meet the
    polygon and the other matches' stripes cannot be the right one and leaves the hull, and the set is
    computed again without it (narrower [α_m] hull, shorter levers). Over random streets with map errors and
    LiDAR noise near their bounds every pruned set contains the truth, and on average it is smaller."""
    import sys
    from pathlib import Path

    from shapely.geometry import Point, Polygon

    from hybridloc_cli.config import RunConfig
    from hybridloc_cli.evaluation.metrics import rectangle_radii
    from hybridloc_cli.methods.hybrid.localizer import HybridPipeline
    from hybridloc_cli.sensors import get_profile

    sys.path.insert(0, str(Path(__file__).parent))
    from boxworld import make_scene, row_houses

    profile = get_profile("hdl64")
    on, off = RunConfig().hybrid, RunConfig().hybrid
    off.prune_alternatives = False
    small_on, small_off, shared = [], [], 0
    for seed in range(40):
        rng = np.random.default_rng(2000 + seed)
        scene = make_scene(rng, profile, buildings=row_houses(rng))
        a = HybridPipeline(scene.published, profile, off).feasible_set(scene.frame)
        b = HybridPipeline(scene.published, profile, on).feasible_set(scene.frame)
        assert b.status == a.status, f"seed {seed}: {a.status} {b.status}"
        if b.status != "ok":
            continue
        shared += any(len(m.facades) > 1 for m in b.matches)
        t = scene.truth
        pa, pb = Polygon(a.polygon + a.origin), Polygon(b.polygon + b.origin)
        assert pb.distance(Point(t.x, t.y)) <= 1e-6 and b.theta.contains(t.yaw), f"seed {seed}: truth outside"
        assert b.theta.width <= a.theta.width + 1e-9
        small_off.append(rectangle_radii(np.array([pa], dtype=object))[0][0])
        small_on.append(rectangle_radii(np.array([pb], dtype=object))[0][0])
    assert len(small_on) >= 35 and shared >= 30, (len(small_on), shared)
    # measured: 2.56 → 2.51 m (40 streets); without the pruning the ratio is 1
    assert np.mean(small_on) < 0.99 * np.mean(small_off), (np.mean(small_off), np.mean(small_on))


def test_corner_exclusion_keeps_the_truth():
    """``hybrid.corner_exclusion``: a line extracted again without the boxes it shares at one end with the
    line of a crossing facade. Over random box worlds (L-shaped buildings: corners in every scan, map and
    LiDAR errors near their bounds) every set contains the truth, with the option on as off, and some lines
    are re-extracted."""
    import sys
    from pathlib import Path

    from shapely.geometry import Point, Polygon

    from hybridloc_cli.config import RunConfig
    from hybridloc_cli.methods.hybrid import localizer as loc
    from hybridloc_cli.sensors import get_profile

    sys.path.insert(0, str(Path(__file__).parent))
    from boxworld import make_scene

    profile = get_profile("hdl64")
    cfg = RunConfig().hybrid
    cfg.corner_exclusion = True
    again = []
    orig = loc.interval_hough_many

    def counting(boxes, clusters, *a, **kw):
        again.append(len(clusters))
        return orig(boxes, clusters, *a, **kw)

    ok = 0
    for seed in range(30):
        scene = make_scene(np.random.default_rng(3000 + seed), profile, n_buildings=6)
        pipe = loc.HybridPipeline(scene.published, profile, cfg)
        loc.interval_hough_many = counting
        try:
            fs = pipe.feasible_set(scene.frame)
        finally:
            loc.interval_hough_many = orig
        assert fs.status in ("ok", "no_facades"), f"seed {seed}: {fs.status}"
        if fs.status != "ok":
            continue
        ok += 1
        t = scene.truth
        assert Polygon(fs.polygon + fs.origin).distance(Point(t.x, t.y)) <= 1e-6 and fs.theta.contains(t.yaw), seed
    assert ok >= 25
    assert len(again) >= 35, len(again)  # one first pass per frame, and re-extractions in some frames


def _long_wall_match(length=60.0, dist=10.0, pos_bound=0.5, angle_deg=2.0):
    """A building whose south facade, ``length`` m long, lies ``dist`` m north of a sensor at the map origin
    heading east; the exact local line of that facade with boxes on it. Returns (facades, match, boxes)."""
    import sys
    from pathlib import Path

    from shapely.geometry import box

    from hybridloc_cli.methods.hybrid.hough import LocalLine
    from hybridloc_cli.methods.hybrid.position import Match

    sys.path.insert(0, str(Path(__file__).parent))
    from boxworld import building_map

    bmap = building_map([box(-length / 2, dist, length / 2, dist + 15.0)], pos_bound, np.deg2rad(angle_deg))
    fac = bmap.facades
    f = int(np.argmin(np.hypot(fac.normal[:, 0], fac.normal[:, 1] + 1.0)))  # outward normal (0, −1)
    a_l = float(np.arctan2(fac.normal[f, 1], fac.normal[f, 0]))  # heading 0: the local normal is the world's
    d_l = float(fac.normal[f] @ fac.a1[f])  # −dist
    xs = np.linspace(-0.4 * length, 0.4 * length, 41)
    pts = np.stack([xs, np.full_like(xs, dist)], axis=1)
    boxes = Boxes2D(Interval.around(np.hypot(pts[:, 0], pts[:, 1]), 0.05),
                    Interval.around(np.arctan2(pts[:, 1], pts[:, 0]), 1e-3), pts, np.arange(len(xs)))
    sup = np.arange(len(xs))
    line = LocalLine(f, Interval(a_l - 1e-9, a_l + 1e-9), Interval(d_l - 1e-9, d_l + 1e-9), np.array([0, len(xs) - 1]),
                     sup, len(sup), float(np.ptp(xs)), sup)
    return fac, Match((f,), line), boxes


def test_a_long_facades_endpoint_boxes_rule_out_a_turned_heading():
    """The normal stripe also encloses n(α*)·[a₁] and n(α*)·[a₂] (every point of the true line, the true
    endpoints too, has the same n(α*)·q): for a 60 m facade and a heading 1.6–2° off, the two endpoint boxes
    (± 0.5 m) project 60·sin 1.6° = 1.7 m apart — more than the stripe's 1.0 m width — so no position fits,
    although the angle bound (2°) allows that heading. The nearest-point form alone keeps it (fails without
    the endpoint forms); around the true heading the truth stays inside."""
    from shapely.geometry import Point, Polygon

    from hybridloc_cli.geometry.angles import Arc
    from hybridloc_cli.methods.hybrid.position import position_polygons

    fac, m, boxes = _long_wall_match()
    turned = Arc(np.deg2rad(1.6), np.deg2rad(0.4))
    near = Arc(np.deg2rad(-0.3), np.deg2rad(0.6))
    off, ok = position_polygons(fac, [m], boxes, [turned, near], np.zeros(2), 5.0)
    assert len(off) == 0, "a heading the endpoint boxes exclude kept a position"
    assert len(ok) and Polygon(ok).distance(Point(0.0, 0.0)) <= 1e-9
    # a short facade (10 m: 0.28 m apart) cannot rule that heading out by its endpoints
    fac, m, boxes = _long_wall_match(length=10.0)
    (short,) = position_polygons(fac, [m], boxes, [turned], np.zeros(2), 5.0)
    assert len(short)


def test_end_splits_narrow_the_arc_and_keep_the_truth():
    """``hybrid.orientation_end_splits``: the first and the last sub-arc with a polygon split again, pieces
    without a polygon leaving [θ]. Over random box worlds (map errors and LiDAR noise near their bounds) the
    set with end splits contains the truth, lies inside the set without (in position and in [θ]), and its
    orientation radius is smaller on average (fails when the pieces are not computed)."""
    import sys
    from pathlib import Path

    from shapely.geometry import Point, Polygon

    from hybridloc_cli.config import RunConfig
    from hybridloc_cli.methods.hybrid.localizer import HybridPipeline
    from hybridloc_cli.sensors import get_profile

    sys.path.insert(0, str(Path(__file__).parent))
    from boxworld import make_scene
    from shapely import affinity
    from shapely.geometry import box

    profile = get_profile("hdl64")
    off, on = RunConfig().hybrid, RunConfig().hybrid
    off.orientation_end_splits, on.orientation_end_splits = 1, 4
    w_off, w_on = [], []
    for seed in range(30):
        rng = np.random.default_rng(2000 + seed)
        # a street of two long blocks (40–90 m fronts) and a cross block, turned at random: long facades are
        # where a turned heading moves the endpoint boxes apart
        w = rng.uniform(14.0, 22.0) / 2
        la, lb = rng.uniform(40.0, 90.0, 2)
        blocks = [box(-la / 2, w, la / 2, w + 15.0), box(-lb / 2 + 5.0, -w - 15.0, lb / 2 + 5.0, -w),
                  box(la / 2 + 14.0, -w, la / 2 + 30.0, w + 10.0)]
        turn = rng.uniform(0.0, 360.0)
        blocks = [affinity.rotate(b, turn, origin=(0.0, 0.0)) for b in blocks]
        scene = make_scene(rng, profile, pos_bound=1.0, angle_bound_deg=2.0, buildings=blocks)
        a = HybridPipeline(scene.published, profile, off).feasible_set(scene.frame)
        b = HybridPipeline(scene.published, profile, on).feasible_set(scene.frame)
        assert a.status in ("ok", "no_facades") and b.status == a.status, f"seed {seed}: {a.status} {b.status}"
        if a.status != "ok":
            continue
        t = scene.truth
        pa, pb = Polygon(a.polygon + a.origin), Polygon(b.polygon + b.origin)
        assert pb.distance(Point(t.x, t.y)) <= 1e-6 and b.theta.contains(t.yaw), f"seed {seed}: truth outside"
        assert pa.buffer(1e-6).contains(pb), f"seed {seed}: end-split set outside the other"
        assert b.theta.width <= a.theta.width + 1e-9
        w_off.append(a.theta.width)
        w_on.append(b.theta.width)
    assert len(w_off) >= 22
    # measured: 3.3 % narrower on average (2.84° → 2.75° wide), narrower in most scenes
    assert np.mean(w_on) < 0.985 * np.mean(w_off), (np.mean(w_off), np.mean(w_on))
    assert sum(b < a - 1e-6 for a, b in zip(w_off, w_on, strict=True)) >= len(w_off) // 3


def _merge_per_group(group, best):
    """``localizer._merge`` as it was written before the groups were merged together (the reference)."""
    from hybridloc_cli.methods.hybrid.hough import LocalLine
    from hybridloc_cli.methods.hybrid.position import ndot_box

    if len(group) == 1:
        return group[0]
    ref = float(best.alpha.mid)
    shifts = [2 * np.pi * np.round((ref - float(g.alpha.mid)) / (2 * np.pi)) for g in group]
    alpha = Interval(min(float(g.alpha.lo) + k for g, k in zip(group, shifts, strict=True)),
                     max(float(g.alpha.hi) + k for g, k in zip(group, shifts, strict=True)))
    d = Interval(min(float(g.d.lo) for g in group), max(float(g.d.hi) for g in group))
    support = np.unique(np.concatenate([g.support for g in group]))
    pivot, e = None, None
    if all(g.pivot is not None and g.e is not None for g in group):
        pivot = best.pivot
        k = np.array(shifts)
        a_lo = np.array([float(g.alpha.lo) for g in group])
        a_hi = np.array([float(g.alpha.hi) for g in group])
        ag = Interval(np.where(k != 0, a_lo + k, a_lo), np.where(k != 0, a_hi + k, a_hi))
        v = np.array([g.pivot for g in group], dtype=float) - pivot
        eg = Interval(np.array([float(g.e.lo) for g in group]), np.array([float(g.e.hi) for g in group])) + ndot_box(
            ag, Interval.around(v[:, 0], 1e-12), Interval.around(v[:, 1], 1e-12))
        e = Interval(float(np.min(eg.lo)), float(np.max(eg.hi)))
    return LocalLine(best.facade, alpha, d, best.ends, support, best.votes, best.length, best.primary,
                     sum(g.hypotheses for g in group), False, pivot, e)


def test_merging_every_group_at_once_equals_merging_each():
    """``_merge_many`` (the groups' pivot forms in one call) gives bit for bit what merging each group on its
    own gave: groups of 1–4 lines, with and without pivots, across the ±π seam."""
    from hybridloc_cli.methods.hybrid.hough import LocalLine
    from hybridloc_cli.methods.hybrid.localizer import _merge_many

    rng = np.random.default_rng(17)

    def line(a):
        w, dw = rng.uniform(0.001, 0.05), rng.uniform(0.01, 0.3)
        d0 = rng.uniform(-40.0, -3.0)
        sup = np.sort(rng.choice(500, int(rng.integers(3, 60)), replace=False))
        piv = rng.random() < 0.85
        return LocalLine(int(rng.integers(0, 50)), Interval(a - w, a + w), Interval(d0 - dw, d0 + dw), sup[[0, -1]],
                         sup, int(rng.integers(10, 500)), 8.0, sup[:3], int(rng.integers(1, 3)), False,
                         rng.uniform(-30.0, 30.0, 2) if piv else None,
                         Interval(d0 - dw, d0 + dw + 0.01) if piv else None)

    for _ in range(30):
        groups = []
        for _ in range(int(rng.integers(1, 6))):
            a0 = rng.uniform(-np.pi, np.pi)
            group = [line(a0 + rng.normal(0.0, 0.02) + 2 * np.pi * rng.integers(-1, 2))
                     for _ in range(int(rng.integers(1, 5)))]
            groups.append((group, group[int(rng.integers(0, len(group)))]))
        for got, (group, best) in zip(_merge_many(groups), groups, strict=True):
            want = _merge_per_group(group, best)
            for attr in ("alpha", "d", "e"):
                x, y = getattr(got, attr), getattr(want, attr)
                assert (x is None) == (y is None)
                if x is not None:
                    assert float(x.lo) == float(y.lo) and float(x.hi) == float(y.hi)
            assert np.array_equal(got.support, want.support) and got.hypotheses == want.hypotheses
            assert (got.pivot is None) == (want.pivot is None)
            if got.pivot is not None:
                assert np.array_equal(got.pivot, want.pivot)
