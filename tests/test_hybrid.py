"""The interval method: hand-computed scenes, the truth-containment property over random scenes, both
polygon constructions, and the bounded optimisation staying inside its set."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from boxworld import ORIGIN, building_map, make_scene
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from shapely import affinity
from shapely.geometry import Point, Polygon

from hybridloc_cli.config import RunConfig
from hybridloc_cli.geometry.angles import Arc, arc_hull
from hybridloc_cli.geometry.interval import Interval
from hybridloc_cli.geometry.polygon import HalfPlanes, corner_deletion
from hybridloc_cli.methods import METHODS
from hybridloc_cli.methods.base import MethodContext
from hybridloc_cli.methods.hybrid import localizer
from hybridloc_cli.methods.hybrid.localizer import HybridPipeline
from hybridloc_cli.methods.hybrid.orientation import binding_matches
from hybridloc_cli.methods.hybrid.position import _stripes_rigorous, support_extents
from hybridloc_cli.sensors import get_profile
from hybridloc_cli.types import Frame, Pose2, Prior, Scan

PROFILE = get_profile("hdl64")


def _cfg(preset="authors-code", mode="rigorous") -> RunConfig:
    cfg = RunConfig()
    cfg.hybrid.hough.preset = preset
    cfg.hybrid.polygon_mode = mode
    return cfg


def _contains(fs, truth: Pose2, tol=1e-3) -> bool:
    poly = Polygon(fs.polygon + fs.origin)
    return poly.distance(Point(truth.x, truth.y)) <= tol and bool(fs.theta.contains(truth.yaw))


def _wall_scan(segments, yaw, pos, rng, heights=(-1.0, -0.5, 0.0, 0.5, 1.0), step_deg=0.2, noise=0.8):
    """Exact returns of the sensor at ``pos`` (local), yaw ``yaw``, from vertical walls (2D segments in the
    local map frame), at several heights; noise inside the hdl64 bounds."""
    az = np.deg2rad(np.arange(-180, 180, step_deg))
    d = np.stack([np.cos(az + yaw), np.sin(az + yaw)], axis=1)
    best = np.full(len(az), np.inf)
    for a, b in segments:
        a, b = np.asarray(a, float) - pos, np.asarray(b, float) - pos
        seg = b - a
        den = d[:, 0] * seg[1] - d[:, 1] * seg[0]
        with np.errstate(divide="ignore", invalid="ignore"):
            s = (a[0] * seg[1] - a[1] * seg[0]) / den
            u = (a[0] * d[:, 1] - a[1] * d[:, 0]) / den
        ok = (np.abs(den) > 1e-12) & (s > 0) & (u >= 0) & (u <= 1)
        best = np.where(ok & (s < best), s, best)
    good = np.isfinite(best)
    pts = []
    for h in heights:
        r_h = best[good]
        x, y = r_h * np.cos(az[good]), r_h * np.sin(az[good])
        pts.append(np.stack([x, y, np.full(len(x), h)], axis=1))
    P = np.concatenate(pts)
    r = np.linalg.norm(P, axis=1) + rng.uniform(-noise, noise, len(P)) * PROFILE.range_bound_m
    a = np.arctan2(P[:, 1], P[:, 0]) + rng.uniform(-noise, noise, len(P)) * PROFILE.azimuth_bound_rad
    e = np.arctan2(P[:, 2], np.hypot(P[:, 0], P[:, 1]))
    e = e + rng.uniform(-noise, noise, len(P)) * PROFILE.elevation_bound_rad
    return np.stack([r * np.cos(e) * np.cos(a), r * np.cos(e) * np.sin(a), r * np.sin(e)], axis=1)


def _scene_from_walls(polys, truth_local, prior_offset, yaw_offset, rng, pos_bound=0.5, angle_deg=2.0):
    bmap = building_map([Polygon(np.asarray(p.exterior.coords) + ORIGIN) for p in polys], pos_bound,
                        np.deg2rad(angle_deg))
    segs = []
    for p in polys:
        c = np.asarray(p.exterior.coords)
        segs += list(zip(c[:-1], c[1:], strict=True))
    pts = _wall_scan(segs, truth_local[2], np.asarray(truth_local[:2]), rng)
    truth = Pose2(ORIGIN[0] + truth_local[0], ORIGIN[1] + truth_local[1], truth_local[2])
    prior = Prior(0, 0.0, truth.x + prior_offset[0], truth.y + prior_offset[1], truth.yaw + yaw_offset, 5.0,
                  np.deg2rad(10.0))
    return bmap, Frame(0, 0.0, Scan(pts, 0.0), prior=prior, truth=truth), truth


def test_one_wall_constrains_distance_and_heading():
    """A 30 m wall 12 m east of the sensor: x and θ shrink to about the map bounds, y stays with the prior
    where the seen segment can slide along the wall."""
    rng = np.random.default_rng(0)
    wall = Polygon([(12, -15), (20, -15), (20, 15), (12, 15)])
    bmap, frame, truth = _scene_from_walls([wall], (0.0, 0.0, 0.05), (2.0, -3.0), np.deg2rad(6), rng)
    fs = HybridPipeline(bmap, PROFILE, _cfg().hybrid).feasible_set(frame)
    assert fs.status == "ok" and len(fs.matches) == 1
    assert _contains(fs, truth)
    poly = Polygon(fs.polygon)
    minx, miny, maxx, maxy = poly.bounds
    # normal stripe: ± (0.5 m map bound + Hough cell + box + lever), well inside the ±5 m prior
    assert maxx - minx < 2.2
    # along the wall the 30 m facade seen over ~ ±(15) m leaves the prior's y range largely open
    assert maxy - miny > 4.0
    # orientation: prior ±10° contracted to about ± (2° map bound + a Hough cell)
    assert np.rad2deg(fs.theta.rad) < 3.0


def test_corner_of_two_walls_gives_a_small_set():
    rng = np.random.default_rng(1)
    house = Polygon([(8, 6), (25, 6), (25, 25), (8, 25)])  # two walls facing the sensor: west and south
    bmap, frame, truth = _scene_from_walls([house], (0.0, 0.0, -0.3), (-3.0, 2.5), np.deg2rad(-7), rng)
    fs = HybridPipeline(bmap, PROFILE, _cfg().hybrid).feasible_set(frame)
    assert fs.status == "ok" and len(fs.matches) == 2
    assert _contains(fs, truth)
    poly = Polygon(fs.polygon)
    minx, miny, maxx, maxy = poly.bounds
    assert maxx - minx < 2.2 and maxy - miny < 2.2  # both axes pinned near the map bound


def test_two_buildings_and_polygon_methods_agree():
    rng = np.random.default_rng(2)
    polys = [Polygon([(10, -8), (18, -8), (18, 8), (10, 8)]), Polygon([(-6, 9), (6, 9), (6, 15), (-6, 15)])]
    bmap, frame, truth = _scene_from_walls(polys, (0.3, -0.2, 0.2), (1.0, 1.0), np.deg2rad(4), rng)
    pipe = HybridPipeline(bmap, PROFILE, _cfg().hybrid)
    fs = pipe.feasible_set(frame)
    assert fs.status == "ok" and len(fs.matches) == 2  # the west wall of one, the south wall of the other
    assert _contains(fs, truth)
    # the paper's corner deletion (Fig. 8) on the same stripes gives the same polygon as clipping
    ext = support_extents(fs.matches, fs.boxes)
    planes, empty = _stripes_rigorous(bmap.facades, fs.matches, ext, fs.theta, fs.origin, 7.08)
    assert not empty
    box = HalfPlanes.from_box(-5.0, -5.0, 5.0, 5.0)
    from hybridloc_cli.geometry.polygon import box_vertices, clip_halfplanes

    a = Polygon(clip_halfplanes(box_vertices(-5, -5, 5, 5), planes))
    b = Polygon(corner_deletion(box + planes))
    assert a.symmetric_difference(b).area < 1e-6 * max(a.area, 1e-3)


# three long buildings around the sensor, one wall facing it on each of three sides (east, north, west)
_THREE_SIDES = [Polygon([(12, -15), (20, -15), (20, 15), (12, 15)]),
                Polygon([(-15, 12), (15, 12), (15, 20), (-15, 20)]),
                Polygon([(-20, -15), (-12, -15), (-12, 15), (-20, 15)])]


def _published(polys, rot_deg=(0.0, 0.0, 0.0), shift_east_m=0.0, about=(0.3, -0.4)):
    """The map of :data:`_THREE_SIDES` with building k turned by ``rot_deg[k]`` about the sensor (each alone is
    then consistent with a yaw 8° off, inside the ±10° prior) and the east one moved east; bounds ±0.5 m /
    ±2°."""
    moved = [affinity.rotate(p, r, origin=about) for p, r in zip(polys, rot_deg, strict=True)]
    moved[0] = affinity.translate(moved[0], shift_east_m, 0.0)
    return building_map([Polygon(np.asarray(p.exterior.coords) + ORIGIN) for p in moved], 0.5, np.deg2rad(2.0))


def _sets_strict_and_relaxed(bmap, frame):
    out = []
    for relax in (False, True):
        cfg = _cfg()
        cfg.hybrid.relax_one_match = relax
        out.append(HybridPipeline(bmap, PROFILE, cfg.hybrid).feasible_set(frame))
    return out


@pytest.mark.parametrize("seed", [0, 1])
def test_empty_set_when_the_matched_facades_contradict_each_other(seed):
    """The east and west buildings are published turned by −8° and +8° about the sensor (the north one true):
    every wall is matched (each alone fits a yaw inside the prior), but no two of them agree on the
    orientation under the ±2° bound. The set is empty — also with the q = 1 relaxation, since every
    leave-one-out set still holds two contradicting matches — and the method gives no estimate."""
    rng = np.random.default_rng(seed)
    _, frame, truth = _scene_from_walls(_THREE_SIDES, (0.3, -0.4, 0.1), (1.0, -1.5), 0.0, rng)
    bmap = _published(_THREE_SIDES, rot_deg=(-8.0, 0.0, 8.0))
    for fs in _sets_strict_and_relaxed(bmap, frame):
        assert fs.status == "empty_set" and len(fs.matches) == 3 and fs.relaxed == 0
        assert fs.theta is None  # the orientation contraction (Eq. 5) is what came out empty
    est = METHODS["hybrid"](_ctx(bmap, _cfg()), np.random.default_rng(0)).process(frame)
    assert est.status == "empty_set" and np.isnan(est.x) and np.isnan(est.y)


@pytest.mark.parametrize("seed", [0, 1])
def test_one_contradicting_facade_empties_the_strict_set_and_the_relaxation_keeps_the_truth(seed):
    """One wrong facade among three: turned by 8° (orientation), or the east wall published 3 m east of where
    it is (position: [θ] is consistent, the stripes of east and west are disjoint). Without relaxation the
    set is empty; with it (documented: sound if at most one of ≥ 2 matches is wrong) the set contains the
    truth and is marked relaxed."""
    rng = np.random.default_rng(seed)
    _, frame, truth = _scene_from_walls(_THREE_SIDES, (0.3, -0.4, 0.1), (1.0, -1.5), 0.0, rng)
    for bmap, theta_empty in ((_published(_THREE_SIDES, rot_deg=(0.0, 8.0, 0.0)), True),
                              (_published(_THREE_SIDES, shift_east_m=3.0), False)):
        strict, relaxed = _sets_strict_and_relaxed(bmap, frame)
        assert strict.status == "empty_set" and len(strict.matches) == 3
        assert (strict.theta is None) is theta_empty  # which stage found the contradiction
        assert relaxed.status == "ok" and relaxed.relaxed == 1 and len(relaxed.matches) == 3
        assert _contains(relaxed, truth)


# four buildings, one wall facing the sensor on each side
_FOUR_SIDES = _THREE_SIDES + [Polygon([(-15, -20), (15, -20), (15, -12), (-15, -12)])]


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_suspect_match_that_cuts_the_arc_is_left_out_and_the_set_keeps_the_truth(seed):
    """One of four walls published turned by 3.2° about the sensor (beyond its ±2° bound: like a line tilted by
    clutter, its arc alone ends 1.2° short of the true yaw while the other three agree on it): the set cuts
    the truth out of [θ]. With ``hybrid.suspect_arc_ratio`` the match that narrows [θ] to a fraction of the
    other three's intersection is a suspect, and the set (the hull with and without it) holds the truth; the
    consistent map gives the same set either way (no suspect)."""
    rng = np.random.default_rng(seed)
    _, frame, truth = _scene_from_walls(_FOUR_SIDES, (0.3, -0.4, 0.1), (1.0, -1.5), 0.0, rng)
    moved = [affinity.rotate(p, 3.2 if k == 1 else 0.0, origin=(0.3, -0.4)) for k, p in enumerate(_FOUR_SIDES)]
    for polys, wrong in ((moved, True), (_FOUR_SIDES, False)):
        bmap = building_map([Polygon(np.asarray(p.exterior.coords) + ORIGIN) for p in polys], 0.5, np.deg2rad(2.0))
        sets = []
        for ratio in (0.0, 2.5):
            cfg = _cfg()
            cfg.hybrid.suspect_arc_ratio = ratio
            sets.append(HybridPipeline(bmap, PROFILE, cfg.hybrid).feasible_set(frame))
        plain, robust = sets
        assert plain.status == robust.status == "ok" and len(plain.matches) == 4
        assert robust.suspects == int(wrong) and plain.suspects == 0
        assert _contains(plain, truth) is not wrong  # the wrong wall cuts the true yaw out
        assert _contains(robust, truth)
        if not wrong:
            assert np.allclose(robust.polygon, plain.polygon) and robust.theta == plain.theta
        else:
            assert Polygon(robust.polygon).buffer(1e-9).contains(Polygon(plain.polygon))


def test_binding_matches_give_the_q1_relaxed_arc():
    """The hull of [θ] and its leave-one-out arcs for the binding matches is the hull of every θ of [θ_init]
    that lies in all arcs but at most one (checked on a dense grid), on random arc sets, across the ±π seam."""
    rng = np.random.default_rng(5)
    grid = np.deg2rad(np.linspace(-12, 12, 4801))  # offsets from the scene's centre angle
    step = grid[1] - grid[0]
    relaxed_wider = 0
    for _ in range(300):
        n = int(rng.integers(2, 9))
        centre = rng.choice([rng.uniform(-np.pi, np.pi), np.pi - 0.01])
        init = Arc.around(centre + rng.uniform(-0.05, 0.05), np.deg2rad(10.0))
        mid, half = np.deg2rad(rng.uniform(-4, 4, n)), np.deg2rad(rng.uniform(2.0, 8.0, n))
        am = [Interval(float(centre + m - h), float(centre + m + h)) for m, h in zip(mid, half, strict=True)]
        al = [Interval(0.0, 0.0)] * n
        whole, without = binding_matches(init, am, al)
        inside = np.abs(grid[None, :] - mid[:, None]) <= half[:, None]
        in_init = init.contains(centre + grid)
        q1 = grid[in_init & (inside.sum(axis=0) >= n - 1)]
        if whole is None:
            assert not (in_init & inside.all(axis=0)).any()
            continue
        hull = arc_hull([whole, *without.values()])
        assert hull.contains(centre + q1).all()
        inside_hull = grid[hull.contains(centre + grid)]
        assert inside_hull.min() >= q1.min() - 2 * step and inside_hull.max() <= q1.max() + 2 * step
        relaxed_wider += hull.width > whole.width + 1e-6
    assert relaxed_wider > 100  # most draws have a binding match whose removal widens [θ]


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(0, 2**31 - 1))
def test_truth_is_inside_the_set_in_random_scenes(seed):
    """Containment as a property: random buildings, map jitter inside its bounds, LiDAR noise inside the box
    model, a prior containing the truth → the set contains the truth (or no facade was matched)."""
    scene = make_scene(np.random.default_rng(seed), PROFILE)
    fs = HybridPipeline(scene.published, PROFILE, _cfg().hybrid).feasible_set(scene.frame)
    _check_sound(fs, scene, seed)


def _check_sound(fs, scene, seed) -> None:
    """What every scene of the box world must give: never an empty set (the assumptions hold, so an empty set
    is a wrong one); ``ok`` → the set contains the truth; ``no_facades`` → no match, the prior box."""
    assert fs.status in ("ok", "no_facades"), f"seed {seed}: {fs.status}"
    if fs.status == "ok":
        assert _contains(fs, scene.truth), f"seed {seed}: truth outside the set"
    else:
        p = scene.frame.prior
        assert len(fs.matches) == 0, f"seed {seed}: no_facades with {len(fs.matches)} matches"
        assert np.hypot(p.x - scene.truth.x, p.y - scene.truth.y) <= p.pos_radius_m, f"seed {seed}"


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(0, 2**31 - 1))
def test_paper_preset_also_contains_the_truth_with_rigorous_polygons(seed):
    """The paper preset's lines with rigorous polygons: sound in random box worlds (300 of 300 scenes of a
    seeded scan, session 31) — but not always: a jog with a few corner returns can take the truth out of [θ]
    (1 of the 3 000 scenes of ``benchmarks/boxworld_sweep.py --preset paper``, session 33); rare enough that
    this property holds."""
    scene = make_scene(np.random.default_rng(seed), PROFILE, n_buildings=5)
    fs = HybridPipeline(scene.published, PROFILE, _cfg("paper").hybrid).feasible_set(scene.frame)
    _check_sound(fs, scene, seed)


@pytest.mark.parametrize("preset,n_buildings", [("paper", 5), ("authors-code", 6)])
def test_both_presets_localise_nearly_every_box_world(preset, n_buildings):
    """The containment properties above accept ``no_facades``; this one says how often the method actually
    localises: with 5–6 buildings 12–40 m around the sensor nearly every scene must be ``ok`` (measured:
    40 / 40 seeds for both presets), and every scene is sound."""
    statuses = []
    for seed in range(30):
        scene = make_scene(np.random.default_rng(seed), PROFILE, n_buildings=n_buildings)
        fs = HybridPipeline(scene.published, PROFILE, _cfg(preset).hybrid).feasible_set(scene.frame)
        _check_sound(fs, scene, seed)
        statuses.append(fs.status)
    assert statuses.count("ok") >= 27, statuses


@pytest.mark.parametrize("seed", [3, 11])
def test_threads_give_the_same_set(seed):
    """hybrid.threads spreads the per-facade Hough transforms over threads; the set must not change."""
    scene = make_scene(np.random.default_rng(seed), PROFILE)
    sets = []
    for n in (1, 2, 3):
        cfg = _cfg()
        cfg.hybrid.threads = n
        sets.append(HybridPipeline(scene.published, PROFILE, cfg.hybrid).feasible_set(scene.frame))
    one = sets[0]
    assert one.status == "ok" and len(one.matches) > 0
    for many in sets[1:]:
        assert one.status == many.status and len(one.matches) == len(many.matches)
        assert np.array_equal(one.polygon, many.polygon)
        assert one.theta == many.theta
        for a, b in zip(one.matches, many.matches, strict=True):
            assert np.array_equal(a.line.support, b.line.support)
            assert (a.line.alpha.lo, a.line.alpha.hi, a.line.d.lo, a.line.d.hi) == (
                b.line.alpha.lo, b.line.alpha.hi, b.line.d.lo, b.line.d.hi)


def _ctx(bmap, cfg):
    return MethodContext(config=cfg, sensor=PROFILE, crs=bmap.crs, provides=frozenset({"scan", "prior", "truth"}),
                         map=bmap)


@pytest.mark.parametrize("lm_cost", ["paper", "map-error"])
@pytest.mark.parametrize("seed", [5, 17, 23])
def test_bounded_estimate_stays_in_its_set_and_unbounded_solves_the_same_problem(seed, lm_cost):
    scene = make_scene(np.random.default_rng(seed), PROFILE)
    cfg = _cfg()
    cfg.hybrid.lm_cost = lm_cost
    ctx = _ctx(scene.published, cfg)
    hyb = METHODS["hybrid"](ctx, np.random.default_rng(0)).process(scene.frame)
    unb = METHODS["unbounded"](ctx, np.random.default_rng(0)).process(scene.frame)
    assert hyb.status == "ok" and unb.status == "ok"
    assert hyb.polygon.distance(Point(hyb.x, hyb.y)) <= 1e-9
    width = hyb.theta_hi - hyb.theta_lo
    assert np.mod(hyb.yaw - hyb.theta_lo, 2 * np.pi) <= width + 1e-12
    # with the paper's cost both minimise Eq. 11: the unbounded minimum is never worse than the bounded one
    if lm_cost == "paper":
        assert unb.extra["lm_cost"] <= hyb.extra["lm_cost"] * (1 + 1e-6) + 1e-9
    # the estimate and the truth share the set, so the error is at most the set's diameter
    err = np.hypot(hyb.x - scene.truth.x, hyb.y - scene.truth.y)
    xs, ys = np.asarray(hyb.polygon.exterior.coords).T
    diameter = np.max(np.hypot(xs[:, None] - xs[None, :], ys[:, None] - ys[None, :]))
    assert err <= diameter + 1e-3
    assert unb.polygon is None and np.isnan(unb.theta_lo)


def test_the_map_error_problem_groups_each_matchs_points_on_its_facade():
    """``problem(map_error=True)``: one group per match, each point's lever is its place along its facade (within
    the facade's half length, plus the map bound, at the true pose), the set's centre as the prior mean; and at
    the truth its cost is below Eq. 11's, which charges every point the facade's whole map error."""
    scene = make_scene(np.random.default_rng(5), PROFILE)
    pipe = HybridPipeline(scene.published, PROFILE, _cfg().hybrid)
    fs = pipe.feasible_set(scene.frame)
    assert fs.status == "ok" and len(fs.matches) >= 2
    truth = np.array([scene.truth.x, scene.truth.y]) - fs.origin
    p = np.array([truth[0], truth[1], scene.truth.yaw])
    pb, paper = pipe.problem(fs, p, map_error=True), pipe.problem(fs, p)
    assert int(pb.group.max()) + 1 == len(fs.matches) and np.array_equal(pb.points, paper.points)
    fac = scene.published.facades
    half = 0.5 * fac.length[[m.facades[0] for m in fs.matches]].max()
    assert np.all(np.abs(pb.lever) <= half + 2 * fac.pos_bound_m + 0.5)
    assert np.allclose(pb.prior_mean, p)
    assert float(np.sum(pb.residuals(p) ** 2)) < float(np.sum(paper.residuals(p) ** 2))


def test_no_facades_returns_the_prior():
    scene = make_scene(np.random.default_rng(4), PROFILE)
    empty_scan = Frame(0, 0.0, Scan(np.zeros((0, 3)), 0.0), prior=scene.frame.prior, truth=scene.truth)
    est = METHODS["hybrid"](_ctx(scene.published, _cfg()), np.random.default_rng(0)).process(empty_scan)
    assert est.status == "no_facades"
    assert (est.x, est.y) == (scene.frame.prior.x, scene.frame.prior.y)
    assert est.polygon.area == pytest.approx(100.0)


def test_one_wrong_association_is_tolerated_when_the_set_would_be_empty():
    """A building published 6 m off (beyond the ±1.8 m bound) makes its facades' matches wrong: where the
    strict set is empty, the relaxed set (hull of the leave-one-out sets) still contains the truth."""
    from shapely import affinity

    relaxed_cases = 0
    for seed in range(12):
        scene = make_scene(np.random.default_rng(seed), PROFILE, n_buildings=6)
        cfg = _cfg()
        fs = HybridPipeline(scene.published, PROFILE, cfg.hybrid).feasible_set(scene.frame)
        if fs.status != "ok" or len(fs.matches) < 4:
            continue
        # move the building of one matched facade far beyond the bounds
        b = int(scene.published.facades.building[fs.matches[0].facade])
        polys = [bd.footprint for bd in scene.published.buildings]
        n = scene.published.facades.normal[fs.matches[0].facade]
        polys[b] = affinity.translate(polys[b], *(6.0 * n))
        moved = building_map(polys, 1.8, np.deg2rad(4.5))
        strict = _cfg()
        strict.hybrid.relax_one_match = False
        fs0 = HybridPipeline(moved, PROFILE, strict.hybrid).feasible_set(scene.frame)
        if fs0.status != "empty_set":
            continue
        fs1 = HybridPipeline(moved, PROFILE, cfg.hybrid).feasible_set(scene.frame)
        assert fs1.status == "ok" and fs1.relaxed == 1, f"seed {seed}"
        assert _contains(fs1, scene.truth), f"seed {seed}"
        relaxed_cases += 1
    assert relaxed_cases >= 2


def test_a_jog_mixed_into_one_tilted_line_keeps_the_truth_with_the_default_preset():
    """A scene hypothesis found (seed 1000000000 of the paper-preset property test): building 0 has two
    parallel walls 0.55 m apart (a jog of 0.55 m between an 8 m and a 5.9 m wall). The paper preset's coarse
    iHT (1° cells, 0.95·v) extracts one line across both, 2.2° off both walls, and its orientation arc excludes
    the true heading by 0.43° (docs/interval.md "Choices where the paper is silent"). The default preset's lines
    keep the truth there; since session 33 the paper preset's do too (a thick jog's sides are the step test's
    two runs, not the sides of the tilted line, which mix the walls)."""
    scene = make_scene(np.random.default_rng(1_000_000_000), PROFILE, n_buildings=5)
    for preset in ("authors-code", "paper"):
        fs = HybridPipeline(scene.published, PROFILE, _cfg(preset).hybrid).feasible_set(scene.frame)
        assert fs.status == "ok" and _contains(fs, scene.truth), preset


@pytest.mark.parametrize("seed", [14011880, 762600201, 1221879107, 86823913, 10907])
def test_a_jog_thinner_than_the_thickness_test_is_split_by_the_step_test(monkeypatch, seed):
    """Scene hypotheses found by the default preset's property tests, each a building with two parallel walls
    0.3–0.4 m apart whose tilted line through both stayed thinner than ``max_thickness_m`` (0.3 m) and whose
    orientation arc missed the true heading. 14011880: the two walls in one support (the step test splits
    it: a 0.29 m step, 14 % of the one line's squared residuals). 762600201 (a sweep of 3 000 scenes, session
    32): the two walls one run of a support split at a gap — a run's own line is now jog-tested as well.
    1221879107 (the same sweep): the two walls 5 m apart along the line, so the gap split's runs are too
    small for lines and the unsplit line kept for them is their chord — the runs' own lines now join it
    (``_kernels._parallel_runs``). 86823913 (a sweep of scenes 3 000–6 000, session 33): a 0.46 m jog, thick
    enough for the thickness test, whose sides across the tilted line each mixed both walls — the sides are now
    the step test's runs. 10907 (session 34, drawn by the random-scene property test): a 0.15 m jog between a 9.2
    and a 9.7 m wall with noise near the bounds, whose measured step and residual ratio missed the step test's
    thresholds of then (0.15 m, 0.3; now 0.10 m, 0.4 — with the old ones its truth is outside the set). With the
    step test off (``min_step_m`` infinite) each scene's truth is outside the set again."""
    scene = make_scene(np.random.default_rng(seed), PROFILE)
    fs = HybridPipeline(scene.published, PROFILE, _cfg().hybrid).feasible_set(scene.frame)
    assert fs.status == "ok" and _contains(fs, scene.truth)
    orig = localizer.hough_params
    monkeypatch.setattr(localizer, "hough_params",
                        lambda *a, **k: dataclasses.replace(orig(*a, **k), min_step_m=np.inf))
    off = HybridPipeline(scene.published, PROFILE, _cfg().hybrid).feasible_set(scene.frame)
    assert off.status == "ok" and not _contains(off, scene.truth), "the scene no longer tests the step split"
    if seed == 10907:
        monkeypatch.setattr(localizer, "hough_params",
                            lambda *a, **k: dataclasses.replace(orig(*a, **k), min_step_m=0.15, max_step_ratio=0.3))
        old = HybridPipeline(scene.published, PROFILE, _cfg().hybrid).feasible_set(scene.frame)
        assert old.status == "ok" and not _contains(old, scene.truth), "the scene no longer tests the thresholds"
