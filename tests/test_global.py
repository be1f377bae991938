"""``hybrid-global``: every component set of a wide prior together contains the truth on random box worlds
(one frame and over a drive), a point-symmetric world gives point-symmetric components, the pieces cover
what they replace (cells, splits, merges, free-space carving), the solid raster and the trig bounds are
sound, bad priors and priors without facades give the statuses of DESIGN §3, and ``run`` / ``eval`` write
and score ``sets.csv`` end to end."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
from boxworld import ORIGIN, building_map, cast_scan, make_scene
from cli_helpers import run_cli
from hypothesis import given, settings
from hypothesis import strategies as st
from shapely import affinity
from shapely.geometry import Point, Polygon, box

from hybridloc_cli.config import RunConfig
from hybridloc_cli.config.simulation import SimulationConfig
from hybridloc_cli.geometry.angles import Arc
from hybridloc_cli.geometry.polygon import box_vertices
from hybridloc_cli.geometry.se2 import OdometryBounds, between
from hybridloc_cli.methods import METHODS
from hybridloc_cli.methods.base import MethodContext
from hybridloc_cli.methods.hybrid.free_space import SolidRaster, cos_sin_bounds, ray_samples
from hybridloc_cli.methods.hybrid.global_search import (
    Piece,
    carve,
    components_of,
    merge_pieces,
    prior_cells,
    split_piece,
)
from hybridloc_cli.methods.hybrid.localizer import HybridPipeline
from hybridloc_cli.results import SETS_COLUMNS, SetsWriter, read_sets
from hybridloc_cli.sensors import get_profile
from hybridloc_cli.simulation import simulate
from hybridloc_cli.types import Estimate, Frame, Odometry, Pose2, PoseSet, Prior, Scan

PROFILE = get_profile("hdl64")
BOUNDS = (0.02, 0.02, 0.1)
R = 15.0  # prior radius of the box-world tests: 3 × 3 cells × 18 yaw cells


def _ctx(bmap, cfg=None) -> MethodContext:
    cfg = cfg or RunConfig()
    cfg.odometry.trans_bound_frac, cfg.odometry.trans_bound_m, cfg.odometry.yaw_bound_deg = BOUNDS
    return MethodContext(cfg, PROFILE, bmap.crs, frozenset({"scan", "prior", "odometry", "truth"}), map=bmap)


def _wide(frame: Frame, centre: np.ndarray, radius: float = R) -> Frame:
    p = Prior(frame.index, frame.timestamp_s, float(centre[0]), float(centre[1]), 0.3, radius, np.pi)
    return Frame(frame.index, frame.timestamp_s, frame.scan, prior=p, truth=frame.truth, odometry=frame.odometry)


def _in_some(est: Estimate, truth: Pose2) -> list[bool]:
    return [c.contains(truth.x, truth.y, truth.yaw) for c in est.components]


def _offset(rng, radius: float) -> np.ndarray:
    a = rng.uniform(-np.pi, np.pi)
    return 0.8 * radius * np.sqrt(rng.random()) * np.array([np.cos(a), np.sin(a)])


# ------------------------------------------------------------------------------------------------------
# the pieces cover what they replace
# ------------------------------------------------------------------------------------------------------
@settings(max_examples=60, deadline=None)
@given(st.floats(-30, 30), st.floats(-30, 30), st.floats(0.5, 40), st.floats(-3.2, 3.2), st.floats(0.01, 3.2),
       st.integers(0, 10_000))
def test_prior_cells_cover_the_prior(cx, cy, r, yaw, yaw_r, seed):
    prior = Prior(0, 0.0, 456_000.0 + cx, 5_430_000.0 + cy, yaw, r, yaw_r)
    anchor = np.array([456_000.0, 5_430_000.0])
    cells = prior_cells(prior, anchor, 10.0, np.deg2rad(20.0))
    n = int(np.ceil(2 * r / 10.0 - 1e-9))
    assert len(cells) == n * n * max(1, int(np.ceil(min(2 * yaw_r + 2e-13, 2 * np.pi) / np.deg2rad(20.0) - 1e-9)))
    rng = np.random.default_rng(seed)
    pts = np.c_[cx + rng.uniform(-r, r, 40), cy + rng.uniform(-r, r, 40), yaw + rng.uniform(-yaw_r, yaw_r, 40)]
    pts[:4, :2] = [[cx - r, cy - r], [cx + r, cy + r], [cx - r, cy + r], [cx + r, cy - r]]  # the corners
    for x, y, t in pts:
        assert any(Polygon(c.poly).distance(Point(x, y)) <= 1e-9 and c.arc.contains(t) for c in cells)


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 10_000))
def test_splits_and_merges_cover_their_pieces(seed):
    rng = np.random.default_rng(seed)
    polys = []
    for _ in range(3):
        c = rng.uniform(-10, 10, 2)
        g = affinity.rotate(box(-rng.uniform(1, 12), -rng.uniform(1, 6), rng.uniform(1, 12), rng.uniform(1, 6)),
                            rng.uniform(0, 180))
        polys.append(np.asarray(affinity.translate(g, *c).exterior.coords)[:-1][::-1])  # shapely box: CW → CCW
    pieces = [Piece(p if Polygon(p).exterior.is_ccw else p[::-1], Arc(rng.uniform(-4, 4), rng.uniform(0.05, 2.0)))
              for p in polys]
    parts = [q for p in pieces for q in split_piece(p, 6.0, np.deg2rad(30.0))]
    assert all(np.max(q.extent()) <= 6.0 + 1e-6 and q.arc.width <= np.deg2rad(30.0) + 1e-9 for q in parts)
    merged = merge_pieces(parts, 5.0, np.deg2rad(20.0), 7.5, np.deg2rad(30.0))
    assert len(merged) <= len(parts)
    for p in pieces:
        for _ in range(30):
            x, y = rng.uniform(p.poly.min(axis=0), p.poly.max(axis=0))
            t = p.arc.lo + rng.random() * p.arc.width
            if not Polygon(p.poly).covers(Point(x, y)):
                continue
            for group in (parts, merged):
                assert any(Polygon(q.poly).distance(Point(x, y)) <= 1e-9 and q.arc.contains(t) for q in group)


def test_components_are_disjoint_and_connect_touching_pieces():
    a = Piece(box_vertices(0, 0, 5, 5), Arc(0.0, 0.3))
    b = Piece(box_vertices(5, 0, 10, 5), Arc(0.2, 0.3))  # touches a, arcs overlap: one component with a
    c = Piece(box_vertices(5, 0, 10, 5), Arc(2.0, 0.3))  # same place, another heading: its own component
    d = Piece(box_vertices(30, 30, 35, 35), Arc(0.0, 0.3), score=5.0)
    comps = components_of([a, b, c, d])
    assert sorted(len(k.members) for k in comps) == [1, 1, 2]
    assert comps[0].members == (3,)  # the best score first
    ab = next(k for k in comps if len(k.members) == 2)
    assert Polygon(ab.poly).area == pytest.approx(50.0) and ab.arc.contains(0.0) and ab.arc.contains(0.5)


# ------------------------------------------------------------------------------------------------------
# free space
# ------------------------------------------------------------------------------------------------------
@settings(max_examples=200, deadline=None)
@given(st.floats(-20.0, 20.0), st.floats(0.0, 3.0))
def test_cos_sin_bounds_enclose(lo, width):
    cmin, cmax, smin, smax = cos_sin_bounds(np.array([lo]), np.array([lo + width]))
    a = np.linspace(lo, lo + width, 2001)
    assert np.all(np.cos(a) >= cmin[0]) and np.all(np.cos(a) <= cmax[0])
    assert np.all(np.sin(a) >= smin[0]) and np.all(np.sin(a) <= smax[0])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_solid_cells_are_inside_the_true_buildings(seed):
    """Every raster cell marked solid lies inside a true building, whatever the published error within the
    bounds (the scene's published map is the true one jittered within ±pos per vertex)."""
    rng = np.random.default_rng(seed)
    scene = make_scene(rng, PROFILE, pos_bound=1.8, angle_bound_deg=4.5, n_buildings=6)
    anchor = ORIGIN
    raster = SolidRaster.build(scene.published, anchor, (-60, -60, 60, 60), 0.5, 0.0, 4.0)
    h, w = raster.shape
    mask = np.diff(np.diff(raster.sat, axis=0), axis=1) > 0
    assert mask.sum() > 50  # something is solid
    jj, ii = np.nonzero(mask)
    truth = [Polygon(p.exterior.coords) for p in scene.true_polys]
    from shapely import union_all

    true_union = union_all(truth)
    for dx in (0.0, 0.5):
        for dy in (0.0, 0.5):
            xs = raster.x0 + ii * raster.res + dx
            ys = raster.y0 + jj * raster.res + dy
            assert all(true_union.covers(Point(x, y)) for x, y in zip(xs, ys, strict=True))


@pytest.mark.parametrize("seed", [3, 4])
def test_carving_keeps_the_truth_and_removes_poses(seed):
    rng = np.random.default_rng(seed)
    scene = make_scene(rng, PROFILE, pos_bound=0.5, angle_bound_deg=2.0, n_buildings=7)
    frame = _wide(scene.frame, np.array([scene.truth.x, scene.truth.y]) + _offset(rng, R))
    pipe = HybridPipeline(scene.published, PROFILE, RunConfig().hybrid)
    boxes = pipe.frame_boxes(frame)
    anchor = np.array([frame.prior.x, frame.prior.y])
    cells = prior_cells(frame.prior, anchor, 10.0, np.deg2rad(20.0))
    raster = SolidRaster.build(scene.published, anchor, (-100, -100, 100, 100), 0.5, 0.5, 4.0)
    kept = carve(cells, raster, ray_samples(boxes, 72, (0.2, 0.4, 0.6, 0.8, 0.95)), 2.5, np.deg2rad(5.0), 2)
    t = np.array([scene.truth.x, scene.truth.y]) - anchor
    assert any(Polygon(p.poly).distance(Point(*t)) <= 1e-9 and p.arc.contains(scene.truth.yaw) for p in kept)
    area = lambda ps: sum(Polygon(p.poly).area * p.arc.width for p in ps)  # noqa: E731
    assert area(kept) < 0.8 * area(cells)  # the test removes poses (it is not vacuous)


@pytest.mark.parametrize("seed", [3, 5, 9])
def test_long_runs_are_explained_at_the_truth_and_not_far_from_it(seed):
    from hybridloc_cli.methods.hybrid.completeness import strong_lines, unexplained

    scene = make_scene(np.random.default_rng(seed), PROFILE, pos_bound=1.8, angle_bound_deg=4.5, n_buildings=7)
    pipe = HybridPipeline(scene.published, PROFILE, RunConfig().hybrid)
    lines = strong_lines(pipe.frame_boxes(scene.frame), 50, 6.0)
    assert len(lines) >= 2 and np.all(lines.span >= 6.0) and np.all(lines.support >= 50)
    t = np.array([scene.truth.x, scene.truth.y]) - ORIGIN
    yaw = scene.truth.yaw
    # pose boxes (x0, y0, x1, y1, t0, t1): at the truth (as wide as a sub-box), and the same box moved 25 m
    at = np.array([[t[0] - 1.2, t[1] - 1.2, t[0] + 1.3, t[1] + 1.3, yaw - 0.04, yaw + 0.05]])
    far = at + np.array([25.0, -25.0, 25.0, -25.0, 0.0, 0.0])
    turned = at + np.array([0.0, 0.0, 0.0, 0.0, 0.6, 0.6])
    boxes = np.concatenate([at, far, turned])
    n = unexplained(lines, scene.published.facades, boxes, boxes, np.arange(3), ORIGIN, 1.0, 6.0)
    assert n[0] == 0  # sound: every long run has a facade at the true pose
    assert n[1] > 0 or n[2] > 0  # and the test removes wrong poses


# ------------------------------------------------------------------------------------------------------
# the method
# ------------------------------------------------------------------------------------------------------
def test_the_pipeline_boxes_hook_gives_the_same_set():
    scene = make_scene(np.random.default_rng(5), PROFILE)
    pipe = HybridPipeline(scene.published, PROFILE, RunConfig().hybrid)
    a = pipe.feasible_set(scene.frame)
    b = pipe.feasible_set(scene.frame, boxes=pipe.frame_boxes(scene.frame))
    assert a.status == b.status == "ok"
    assert np.array_equal(a.polygon, b.polygon) and a.theta == b.theta and len(a.matches) == len(b.matches)


@pytest.mark.parametrize("seed", [21, 22, 23])
def test_one_frame_the_truth_is_in_a_component(seed):
    rng = np.random.default_rng(seed)
    scene = make_scene(rng, PROFILE, pos_bound=0.5, angle_bound_deg=2.0, n_buildings=7)
    frame = _wide(scene.frame, np.array([scene.truth.x, scene.truth.y]) + _offset(rng, R))
    loc = METHODS["hybrid-global"](_ctx(scene.published), np.random.default_rng(0))
    est = loc.process(frame)
    assert est.status == "ok" and est.components
    assert sum(_in_some(est, scene.truth)) >= 1
    # the estimate lies in the chosen set (the first component)
    assert est.polygon.distance(Point(est.x, est.y)) <= 1e-6
    assert est.extra["pieces"] < 18 * 9  # the free-space test and the pipeline removed cells


def _drive(seed: int, n: int):
    rng = np.random.default_rng(seed)
    scene = make_scene(rng, PROFILE, pos_bound=0.5, angle_bound_deg=2.0, n_buildings=7)
    heading = rng.uniform(-np.pi, np.pi)
    start = -3.5 * np.array([np.cos(heading), np.sin(heading)])
    poses = np.array([[*(start + k * np.array([np.cos(heading), np.sin(heading)])), heading] for k in range(n)])
    b = OdometryBounds(BOUNDS[0], BOUNDS[1], np.deg2rad(BOUNDS[2]))
    off = _offset(rng, R)
    frames = []
    for k in range(n):
        truth = Pose2(ORIGIN[0] + poses[k, 0], ORIGIN[1] + poses[k, 1], poses[k, 2])
        scan = Scan(cast_scan(scene.true_polys, scene.heights, poses[k], PROFILE, rng), 0.1 * k)
        odo = None
        if k:
            d = between(poses[k - 1], poses[k])
            err = np.r_[rng.choice([-1, 1], 2) * 0.8 * b.translation_bound(d), rng.choice([-1, 1]) * 0.8 * b.yaw_rad]
            odo = Odometry(d + err, 0.1)
        f = Frame(k, 0.1 * k, scan, truth=truth, odometry=odo)
        frames.append(_wide(f, np.array([truth.x, truth.y]) + off))
    return scene, frames


@pytest.mark.parametrize("seed", [11, 14])
def test_over_a_drive_the_truth_stays_in_a_component_and_pieces_die(seed):
    scene, frames = _drive(seed, 6)
    loc = METHODS["hybrid-global"](_ctx(scene.published), np.random.default_rng(0))
    pieces = []
    for f in frames:
        est = loc.process(f)
        assert est.status == "ok"
        assert sum(_in_some(est, f.truth)) >= 1, f"frame {f.index}: the truth left every component"
        assert est.extra["reinit"] == 0
        pieces.append(est.extra["pieces"])
    assert pieces[0] < 9 * 18 and pieces[-1] <= pieces[0]  # cells were removed, and carrying adds none


def _twin_of(poly: np.ndarray, arc: Arc, pieces) -> float:
    """How far the nearest piece is from the polygon turned by π about the origin with the arc + π: the
    symmetric difference's area relative to the polygon's (inf when no piece has the turned arc)."""
    turned = affinity.rotate(Polygon(poly), 180, origin=(0, 0))
    best = np.inf
    for q in pieces:
        d = (arc.lo + np.pi - q.arc.lo + np.pi) % (2 * np.pi) - np.pi
        if abs(d) < np.deg2rad(0.5) and abs(arc.width - q.arc.width) < np.deg2rad(0.5):
            best = min(best, turned.symmetric_difference(Polygon(q.poly)).area / max(turned.area, 1e-9))
    return best


def test_a_point_symmetric_world_gives_point_symmetric_components():
    """Buildings and their copies turned by π about the sensor: the poses (0, 0, ψ) and (0, 0, ψ + π) see the
    same scan, so every piece and every component has a twin turned by π (polygon about the origin, arc + π).
    With the prior centred on the origin the cells are symmetric too."""
    rng = np.random.default_rng(8)
    polys = [box(9, -5, 19, 3), affinity.rotate(box(-6, 12, 8, 20), 20, origin=(1, 16)), box(-20, -2, -12, 9)]
    polys += [affinity.rotate(p, 180, origin=(0, 0)) for p in polys]
    heights = np.full(len(polys), 12.0)
    yaw = 0.4
    pts = cast_scan(polys, heights, np.array([0.0, 0.0, yaw]), PROFILE, rng)
    bmap = building_map([affinity.translate(p, *ORIGIN) for p in polys], 0.5, np.deg2rad(2.0))
    truth = Pose2(ORIGIN[0], ORIGIN[1], yaw)
    frame = Frame(0, 0.0, Scan(pts, 0.0), prior=Prior(0, 0.0, ORIGIN[0], ORIGIN[1], 0.0, 10.0, np.pi), truth=truth)
    loc = METHODS["hybrid-global"](_ctx(bmap), np.random.default_rng(0))
    est = loc.process(frame)
    twin = Pose2(ORIGIN[0], ORIGIN[1], yaw - np.pi)
    assert any(_in_some(est, truth)) and any(_in_some(est, twin))
    measured = [p for p in loc.pieces if p.measured]
    assert len(measured) >= 2
    for p in loc.pieces:
        assert _twin_of(p.poly, p.arc, loc.pieces) <= 0.02
    local = [Piece(np.asarray(c.polygon.exterior.coords)[:-1] - ORIGIN, Arc(c.theta_lo, c.theta_hi - c.theta_lo))
             for c in est.components]
    for c in local:
        assert _twin_of(c.poly, c.arc, local) <= 0.02


def test_no_facade_in_the_prior_returns_the_prior_as_one_set():
    scene = make_scene(np.random.default_rng(6), PROFILE)
    far = building_map([affinity.translate(p, ORIGIN[0] + 5000.0, ORIGIN[1]) for p in scene.true_polys], 0.5,
                       np.deg2rad(2.0))
    frame = _wide(scene.frame, np.array([scene.truth.x, scene.truth.y]))
    est = METHODS["hybrid-global"](_ctx(far), np.random.default_rng(0)).process(frame)
    assert est.status == "no_facades"
    assert (est.x, est.y) == (frame.prior.x, frame.prior.y)
    assert len(est.components) == 1
    c = est.components[0]
    assert c.polygon.equals_exact(box(*frame.prior.box()), 1e-6) or abs(c.polygon.area - (2 * R) ** 2) < 1e-3
    assert c.theta_hi - c.theta_lo >= 2 * np.pi - 1e-9


@pytest.mark.parametrize("radius", [float("nan"), float("inf"), 0.0])
def test_a_prior_without_a_radius_is_refused_in_one_line(radius):
    scene = make_scene(np.random.default_rng(7), PROFILE)
    frame = _wide(scene.frame, np.array([scene.truth.x, scene.truth.y]), radius=radius)
    with pytest.raises(ValueError, match="needs a prior with a finite position radius") as exc:
        METHODS["hybrid-global"](_ctx(scene.published), np.random.default_rng(0)).process(frame)
    assert "\n" not in str(exc.value)


# ------------------------------------------------------------------------------------------------------
# sets.csv, run, eval
# ------------------------------------------------------------------------------------------------------
def test_sets_writer_round_trip_and_resume(tmp_path):
    path = tmp_path / "m" / "sets.csv"
    sq = box(0, 0, 1, 1)
    est = Estimate(0, 0.0, "ok", components=(PoseSet(sq, 0.0, 0.5, 3.0), PoseSet(box(5, 5, 6, 6), 1.0, 1.2, 1.0)))
    w = SetsWriter(path)
    w.write(est)
    w.write(Estimate(1, 0.1, "ok", components=(PoseSet(sq, 0.0, 0.5, 2.0),)))
    w.close()
    df = read_sets(path)
    assert tuple(df.columns[:6]) == SETS_COLUMNS and list(df["frame"]) == [0, 0, 1]
    assert list(df["component"]) == [0, 1, 0] and df["geometry"].iloc[1].equals(box(5, 5, 6, 6))
    # resuming after frame 0 only: the rows of frame 1 go (its estimates row was never written)
    SetsWriter(path, finished={0}).close()
    assert list(read_sets(path)["frame"]) == [0, 0]
    df = pd.read_csv(path)
    df.loc[1, "polygon_wkt"] = "LINESTRING (0 0, 1 1)"
    df.to_csv(path, index=False)
    with pytest.raises(Exception, match="POLYGON"):
        read_sets(path)


@pytest.fixture(scope="module")
def drive(tmp_path_factory):
    cfg = SimulationConfig.model_validate({"frames": 4, "seed": 4, "city": {"blocks_x": 2, "blocks_y": 2},
                                           "map_error": {"model": "osm"}, "odometry": {"bounds": list(BOUNDS)},
                                           "prior": {"pos_radius_m": 12.0, "yaw_radius_deg": 180.0}})
    return simulate(cfg, tmp_path_factory.mktemp("sc") / "drive")


_cli = run_cli


def test_end_to_end_sets_csv_and_component_metrics(drive, tmp_path, capsys):
    out = tmp_path / "res"
    code, _, err = _cli(capsys, "-q", "run", str(drive), "--methods", "hybrid-global", "--out", str(out))
    assert code == 0, err
    sets = read_sets(out / "hybrid-global" / "sets.csv")
    est = pd.read_csv(out / "hybrid-global" / "estimates.csv")
    assert set(sets["frame"]) == set(est["frame"]) == {0, 1, 2, 3}
    assert (est["components"].to_numpy() == sets.groupby("frame").size().to_numpy()).all()
    code, js, err = _cli(capsys, "eval", str(out), "--format", "json")
    assert code == 0, err
    m = json.loads(js[js.index("{"):])["methods"]["hybrid-global"]
    assert m["components_containment_pct"] == 100.0
    assert m["mean_components"] == pytest.approx(est["components"].mean())
    assert m["wrong_unique_frames"] == 0
    single = (est["components"] == 1).to_numpy()
    assert m["frames_until_unique"] == (int(np.argmax(single)) if single.any() else None)
    code, _, err = _cli(capsys, "-q", "eval", str(out), "--plots")
    assert code == 0, err
    assert (out / "plots" / "components.png").stat().st_size > 10_000
    assert "Several disjoint sets" in (out / "report.md").read_text()


def test_a_priors_file_without_radius_is_one_error_line(drive, tmp_path, capsys):
    priors = pd.read_csv(drive / "priors.csv").drop(columns=["pos_radius_m"])
    bad = tmp_path / "priors.csv"
    priors.to_csv(bad, index=False)
    code, _, err = _cli(capsys, "run", str(drive), "--methods", "hybrid-global", "--priors", str(bad),
                        "--out", str(tmp_path / "x"))
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert code == 1 and len(lines) == 1 and "pos_radius_m" in lines[0] and lines[0].startswith("Error")


def test_with_a_single_set_the_estimate_is_the_trackers_window_inside_that_set():
    """``hybrid_global.window_estimate``: while one set remains, the estimate comes from hybrid-track's sliding
    window over the frames since (the window grows frame by frame and every estimate lies in the set); with
    several sets, or with the option off, the window stays empty and the estimate is the best piece's own LM."""
    scene, frames = _drive(11, 8)  # two sets for five frames, then one
    for on in (True, False):
        cfg = RunConfig()
        cfg.odometry.trans_bound_frac, cfg.odometry.trans_bound_m, cfg.odometry.yaw_bound_deg = BOUNDS
        cfg.hybrid_global.window_estimate = on
        loc = METHODS["hybrid-global"](_ctx(scene.published, cfg), np.random.default_rng(0))
        single_run = 0
        for f in frames:
            est = loc.process(f)
            single_run = single_run + 1 if est.extra["components"] == 1 else 0
            assert len(loc.estimator.window) == (min(single_run, cfg.hybrid_track.window) if on else 0)
            chosen = est.components[0]
            assert chosen.polygon.buffer(1e-6).contains(Point(est.x, est.y))
        if on:
            assert single_run >= 3  # the drive ends with a single set for a few frames: the window was used


# ------------------------------------------------------------------------------------------------------
# the evidence that picks the estimate's component
# ------------------------------------------------------------------------------------------------------
def _kiosk_world():
    """The point-symmetric world of the test above plus a 2.5 m kiosk in front of the western building: its
    walls are shorter than the 3 m facades the pipeline matches, so the pose and its twin turned by π match
    the same facades with the same points, but only the true pose puts the kiosk's returns on a wall."""
    polys = [box(9, -5, 19, 3), affinity.rotate(box(-6, 12, 8, 20), 20, origin=(1, 16)), box(-20, -2, -12, 9)]
    polys += [affinity.rotate(p, 180, origin=(0, 0)) for p in polys]
    polys.append(box(-7.5, -1.25, -5, 1.25))
    return polys, building_map([affinity.translate(p, *ORIGIN) for p in polys], 0.5, np.deg2rad(2.0))


@pytest.mark.parametrize("yaw", [0.4, 0.4 - np.pi])
def test_the_field_evidence_picks_the_component_that_explains_every_return(yaw):
    """``hybrid_global.evidence: field``: of two components that match the same facades equally well (the
    old facade evidence ties them exactly, and its tie goes to the same heading whichever is true — with
    ``evidence: facades`` one of the two headings fails), the estimate is the one whose pose puts the kiosk's
    returns on the map's walls; the sets themselves are those of the facade evidence."""
    polys, bmap = _kiosk_world()
    pts = cast_scan(polys, np.full(len(polys), 12.0), np.array([0.0, 0.0, yaw]), PROFILE, np.random.default_rng(0))
    truth, twin = Pose2(ORIGIN[0], ORIGIN[1], yaw), Pose2(ORIGIN[0], ORIGIN[1], yaw - np.pi)
    frame = Frame(0, 0.0, Scan(pts, 0.0), prior=Prior(0, 0.0, ORIGIN[0], ORIGIN[1], 0.0, 10.0, np.pi), truth=truth)
    ests = {}
    for ev in ("field", "facades"):
        cfg = RunConfig()
        cfg.hybrid_global.evidence = ev
        ests[ev] = METHODS["hybrid-global"](_ctx(bmap, cfg), np.random.default_rng(0)).process(frame)
    est = ests[RunConfig().hybrid_global.evidence]
    assert sorted(c.polygon.wkt for c in ests["field"].components) == sorted(
        c.polygon.wkt for c in ests["facades"].components)  # the same sets, ranked differently
    assert any(_in_some(est, twin)), "the twin must remain a consistent component"
    assert est.components[0].contains(truth.x, truth.y, truth.yaw)
    assert not est.components[0].contains(twin.x, twin.y, twin.yaw)
    assert np.hypot(est.x - truth.x, est.y - truth.y) < 0.5
    assert abs((est.yaw - yaw + np.pi) % (2 * np.pi) - np.pi) < np.deg2rad(2.0)


def test_field_evidence_is_highest_on_the_walls_and_negative_inside_buildings():
    """The evidence of a pose: at the truth the returns lie on the facades (the most); turned by 90° they land
    mostly away from walls (less); moved into the middle of a large building, with its returns inside it, below
    zero — and zero-floored (not below 0) with ``inside_penalty: 0``."""
    polys = [box(-40, 8, 40, 40), box(-40, -40, 40, -8)]
    bmap = building_map([affinity.translate(p, *ORIGIN) for p in polys], 0.5, np.deg2rad(2.0))
    pts = cast_scan(polys, np.full(2, 12.0), np.array([0.0, 0.0, 0.0]), PROFILE, np.random.default_rng(0))
    frame = Frame(0, 0.0, Scan(pts, 0.0), prior=Prior(0, 0.0, ORIGIN[0], ORIGIN[1], 0.0, 5.0, 0.3),
                  truth=Pose2(ORIGIN[0], ORIGIN[1], 0.0))
    poses = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, np.pi / 2], [0.0, 24.0, 0.0]])
    out = {}
    for pen in (1.0, 0.0):
        cfg = RunConfig()
        cfg.hybrid_global.inside_penalty = pen
        loc = METHODS["hybrid-global"](_ctx(bmap, cfg), np.random.default_rng(0))
        loc.process(frame)  # anchor and solid raster
        out[pen] = loc.field_evidence(frame, poses - np.r_[loc.anchor - ORIGIN, 0.0])
    on, turned, inside = out[1.0]
    assert on > turned > inside and inside < 0
    assert out[0.0][2] >= 0 and out[0.0][0] == pytest.approx(on)
