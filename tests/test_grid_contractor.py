"""The scan-to-grid contractor (``hybrid.contractor: grid``): its sets contain the true pose whenever the stated
bounds hold (random rooms, many seeds), they contract the prior, an impossible scan gives an empty set, and
``hybridloc run`` uses it end to end."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from hybridloc_cli.cli.main import main
from hybridloc_cli.maps.occupancy import OccupancyGrid
from hybridloc_cli.methods.hybrid.grid import Beams, WallRaster, best_pose, contract

RES = 0.05
RANGE_BOUND = 0.03
AZ_BOUND = np.deg2rad(0.5)


def _room(rng: np.random.Generator) -> np.ndarray:
    """(S, 4) wall segments x1 y1 x2 y2: a room of random size with random inner boxes (pillars, furniture)."""
    w, h = rng.uniform(6, 14), rng.uniform(5, 10)
    segs = [[0, 0, w, 0], [w, 0, w, h], [w, h, 0, h], [0, h, 0, 0]]
    for _ in range(rng.integers(2, 6)):
        cx, cy = rng.uniform(1, w - 1), rng.uniform(1, h - 1)
        a, b = rng.uniform(0.2, 1.0, size=2)
        segs += [[cx - a, cy - b, cx + a, cy - b], [cx + a, cy - b, cx + a, cy + b],
                 [cx + a, cy + b, cx - a, cy + b], [cx - a, cy + b, cx - a, cy - b]]
    return np.asarray(segs, dtype=float)


def _grid(segs: np.ndarray, shift: np.ndarray) -> OccupancyGrid:
    """Cells touched by the walls moved by ``shift`` (the map's error) are occupied, the rest free."""
    x0, y0 = -2.0, -2.0
    w = int(np.ceil((segs[:, [0, 2]].max() + 4) / RES))
    h = int(np.ceil((segs[:, [1, 3]].max() + 4) / RES))
    prob = np.zeros((h, w), dtype=np.float32)
    for x1, y1, x2, y2 in segs:
        n = int(np.ceil(np.hypot(x2 - x1, y2 - y1) / (RES / 8))) + 1
        t = np.linspace(0, 1, n)
        px, py = x1 + t * (x2 - x1) + shift[0], y1 + t * (y2 - y1) + shift[1]
        prob[np.floor((py - y0) / RES).astype(int), np.floor((px - x0) / RES).astype(int)] = 1.0
    return OccupancyGrid(prob, RES, (x0, y0, 0.0))


def _cast(segs: np.ndarray, pose: np.ndarray, ang: np.ndarray) -> np.ndarray:
    """Exact ranges of rays from ``pose`` at sensor angles ``ang`` against the segments (inf: no hit)."""
    d = np.stack([np.cos(pose[2] + ang), np.sin(pose[2] + ang)], axis=1)[:, None, :]
    a, b = segs[None, :, :2], segs[None, :, 2:]
    e = b - a
    den = d[..., 0] * e[..., 1] - d[..., 1] * e[..., 0]
    q = a - pose[:2]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (q[..., 0] * e[..., 1] - q[..., 1] * e[..., 0]) / den
        u = (q[..., 0] * d[..., 1] - q[..., 1] * d[..., 0]) / den
    ok = (np.abs(den) > 1e-12) & (t > 0) & (u >= 0) & (u <= 1)
    return np.where(ok, t, np.inf).min(axis=1)


def _scene(seed: int, outliers: float = 0.2, delta: float = 0.1, clearance: float | None = 0.3):
    rng = np.random.default_rng(seed)
    segs = _room(rng)
    w, h = segs[:, [0, 2]].max(), segs[:, [1, 3]].max()
    for _ in range(100):  # a pose in free space, 0.3 m from every wall
        truth = np.array([rng.uniform(0.5, w - 0.5), rng.uniform(0.5, h - 0.5), rng.uniform(-np.pi, np.pi)])
        if np.all(_cast(segs, truth, np.linspace(0, 2 * np.pi, 72, endpoint=False)) > 0.3):
            break
    # the map's error: every wall moved by one vector of length < delta (cells cover the rest)
    ang = rng.uniform(0, 2 * np.pi)
    grid = _grid(segs, 0.9 * delta * rng.uniform() * np.array([np.cos(ang), np.sin(ang)]))
    beam = np.deg2rad(np.arange(-90, 90.5, 1.0))
    true_ang = beam + rng.uniform(-AZ_BOUND, AZ_BOUND, len(beam)) * 0.99
    r = _cast(segs, truth, true_ang) + rng.uniform(-RANGE_BOUND, RANGE_BOUND, len(beam)) * 0.99
    bad = rng.choice(len(beam), int(outliers * len(beam)), replace=False)  # people, glass: anything
    r[bad] = rng.uniform(0.3, 8.0, len(bad))
    keep = np.isfinite(r)
    pts = np.stack([r[keep] * np.cos(beam[keep]), r[keep] * np.sin(beam[keep]), np.zeros(keep.sum())], axis=1)
    prior = truth + np.concatenate([rng.uniform(-1.0, 1.0, 2), rng.uniform(-0.1, 0.1, 1)])
    box = np.array([prior[0] - 1.5, prior[0] + 1.5, prior[1] - 1.5, prior[1] + 1.5, prior[2] - 0.15,
                    prior[2] + 0.15])
    beams = Beams.from_points(pts, RANGE_BOUND, AZ_BOUND, 0.05, 30.0, free_clearance_m=clearance)
    # the contractor works in the grid's own frame (origin at its lower-left corner)
    o = np.array([grid.origin[0], grid.origin[1], 0.0])
    return grid, beams, box - np.repeat(o, 2), truth - o


def _inside(gs, truth) -> bool:
    b = gs.boxes
    t = truth[2] + 2 * np.pi * np.round((b[:, 4].mean() - truth[2]) / (2 * np.pi))
    return bool(np.any((b[:, 0] <= truth[0]) & (truth[0] <= b[:, 1]) & (b[:, 2] <= truth[1])
                       & (truth[1] <= b[:, 3]) & (b[:, 4] <= t) & (t <= b[:, 5])))


@pytest.mark.parametrize("free", [True, False], ids=["rays", "returns"])
@pytest.mark.parametrize("seed", range(40))
def test_the_set_contains_the_true_pose_when_the_bounds_hold(seed, free):
    grid, beams, box, truth = _scene(seed, clearance=0.3 if free else None)
    gs = contract(WallRaster.build(grid, 0.1, free_space=free), beams, box, 0.25, 0.05, np.deg2rad(0.25))
    assert not gs.empty and _inside(gs, truth), f"seed {seed}: the true pose is outside every kept box"


def test_the_sets_contract_the_prior_and_the_estimate_is_close():
    small, err = [], []
    for seed in range(12):
        grid, beams, box, truth = _scene(100 + seed)
        ras = WallRaster.build(grid, 0.1)
        gs = contract(ras, beams, box, 0.25, 0.05, np.deg2rad(0.25))
        b = gs.boxes
        small.append(min(b[:, 1].max() - b[:, 0].min(), b[:, 3].max() - b[:, 2].min()) / 2)
        p = best_pose(ras, beams, gs)
        err.append(np.hypot(*(p[:2] - truth[:2])))
    # the prior box is ±1.5 m: a random room pins the pose to a few decimetres
    assert np.median(small) < 0.6, small
    assert np.median(err) < 0.1, err


def test_too_many_outliers_for_the_stated_bound_empty_the_set():
    grid, beams, box, truth = _scene(7, outliers=0.0)
    # the scan of another room: nothing in this one explains it
    other, _, _, _ = _scene(8)
    gs = contract(WallRaster.build(other, 0.1), beams, box, 0.05, 0.05, np.deg2rad(0.25))
    assert gs.empty


def test_marked_cells_cover_every_point_within_delta_of_a_wall():
    rng = np.random.default_rng(3)
    prob = (rng.uniform(size=(40, 50)) > 0.97).astype(np.float32)
    grid = OccupancyGrid(prob, 0.05, (1.0, -2.0, 0.0))
    ras = WallRaster.build(grid, 0.12)
    occ = np.argwhere(prob > 0.65)
    for r, c in occ[:20]:
        # random points within 0.12 m of a random point of the occupied cell's square
        base = np.array([1.0 + (c + rng.uniform()) * 0.05, -2.0 + (r + rng.uniform()) * 0.05])
        ang = rng.uniform(0, 2 * np.pi, 50)
        rad = 0.12 * np.sqrt(rng.uniform(size=50))
        p = base + np.stack([rad * np.cos(ang), rad * np.sin(ang)], axis=1)
        g = ras.to_grid(p)
        touch, _ = ras.touch_and_inside(g[:, 0], g[:, 1], g[:, 0], g[:, 1])
        inside_grid = (p[:, 0] > 1.0) & (p[:, 0] < 1.0 + 50 * 0.05) & (p[:, 1] > -2.0) & (p[:, 1] < -2.0 + 40 * 0.05)
        assert touch[inside_grid].all()


def test_hybrid_run_with_the_grid_contractor(tmp_path):
    from hybridloc_cli.simulation.indoor import IndoorSimConfig, simulate_indoor

    scen = tmp_path / "scen"
    simulate_indoor(scen, IndoorSimConfig(seed=4, locations=("C",), repeats=1, trip_plus_m=0.4,
                                          trip_minus_m=0.4, rate_hz=2.0))
    cfg = tmp_path / "grid.yaml"
    cfg.write_text("hybrid:\n  contractor: grid\n  max_range_m: 12.0\n")
    out = tmp_path / "res"
    main(["-q", "run", str(scen), "--methods", "hybrid", "--config", str(cfg), "--frames", "0:12", "--out", str(out)])
    est = pd.read_csv(out / "hybrid" / "estimates.csv")
    assert (est.status == "ok").all()
    assert (est.grid_beams > 100).all() and (est.grid_kept > 0).all()
    err = np.hypot(est.easting_m - est.gt_easting_m, est.northing_m - est.gt_northing_m)
    assert err.median() < 0.15
    from shapely import wkt

    inside = [wkt.loads(p).buffer(1e-6).contains(
        __import__("shapely").geometry.Point(x, y)) for p, x, y in zip(est.polygon_wkt, est.gt_easting_m,
                                                                        est.gt_northing_m, strict=True)]
    assert np.mean(inside) >= 0.9


def test_the_grid_contractor_needs_a_grid(tmp_path):
    from hybridloc_cli.config import HybridConfig
    from hybridloc_cli.errors import ConfigError
    from hybridloc_cli.methods.hybrid.localizer import HybridPipeline
    from hybridloc_cli.sensors import LidarProfile

    cfg = HybridConfig(contractor="grid")
    with pytest.raises(ConfigError, match="contractor: grid needs an occupancy grid"):
        HybridPipeline(None, LidarProfile(name="x", kind="2d", elevations_deg=(0.0,)), cfg)


def test_the_grid_contractor_is_for_2d_scanners():
    from hybridloc_cli.config import HybridConfig
    from hybridloc_cli.errors import ConfigError
    from hybridloc_cli.methods.hybrid.localizer import HybridPipeline
    from hybridloc_cli.sensors import LidarProfile

    grid = OccupancyGrid(np.zeros((10, 10), dtype=np.float32), 0.05)
    with pytest.raises(ConfigError, match="grid is for 2D scanners"):
        HybridPipeline(None, LidarProfile(name="hdl64", kind="3d", elevations_deg=(0.0, 1.0)),
                       HybridConfig(contractor="grid"), grid=grid)
