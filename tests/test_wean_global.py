"""``hybrid-global`` without a prior on an occupancy grid (the CMU Wean Hall logs): the grid's free space bounds
the pose (docs/interval.md "Global localization", Wean)."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
import shapely
from shapely import wkt

from hybridloc_cli.cli.main import main
from hybridloc_cli.maps.occupancy import OccupancyGrid
from hybridloc_cli.methods.hybrid.free_space import SolidRaster


def test_grid_raster_marks_nothing_within_the_margin_of_a_free_cell():
    """SolidRaster.from_grid: every point of a marked cell is farther than the margin from every free cell
    (the sensor test removes only poses the grid's free space excludes), and far-away cells are marked."""
    rng = np.random.default_rng(3)
    prob = np.full((120, 150), np.nan, dtype=np.float32)  # unknown
    prob[40:55, 10:140] = 0.05  # a corridor
    prob[55:110, 70:80] = 0.05  # and a branch
    prob[rng.random(prob.shape) < 0.002] = 0.05  # a few isolated free cells
    g = OccupancyGrid(prob=prob, resolution_m=0.1, origin=(2.0, -3.0, 0.0))
    anchor = np.array([5.0, 1.0])
    margin = 0.6
    r = SolidRaster.from_grid(g, anchor, (-10.0, -10.0, 20.0, 15.0), 0.25, margin)
    h, w = r.shape
    rows, cols = np.nonzero(g.free)
    free = g.cell_to_world(rows, cols) - anchor
    half = 0.05
    fp = shapely.MultiPolygon([shapely.box(x - half, y - half, x + half, y + half) for x, y in free]).buffer(0)
    marked = 0
    for j in range(h):
        for i in range(w):
            x0, y0 = r.x0 + i * r.res, r.y0 + j * r.res
            if r.all_solid(np.array([x0 + 1e-6]), np.array([y0 + 1e-6]), np.array([x0 + r.res - 1e-6]),
                           np.array([y0 + r.res - 1e-6]))[0]:
                marked += 1
                assert fp.distance(shapely.box(x0, y0, x0 + r.res, y0 + r.res)) > margin
    assert marked > 0.5 * h * w  # most of the unknown space is excluded


@pytest.mark.slow
def test_hybrid_global_runs_on_a_wean_log_without_a_prior(real_data, tmp_path):
    """`hybridloc run robotdata1 --map wean.dat.gz --methods hybrid-global` (first 4 scans): every frame `ok`
    with at least one component in sets.csv, and frame 0's sets hold the logs' start found by the exhaustive
    search (docs/indoor.md "Wean": (41.3 m, 40.0 m) heading 174°; the tracking reference there at frame 0 is
    (41.07 m, 39.97 m, 173.4°)) — the sets cover that pose: the free-space test, the long-wall test and the
    pipeline removed nothing the robot can be at."""
    d = real_data / "cmu_wean_hall_mcl"
    out = tmp_path / "res"
    main(["-q", "run", str(d / "robotdata1.log.gz"), "--map", str(d / "wean.dat.gz"), "--methods", "hybrid-global",
          "--frames", "0:4", "--out", str(out)])
    est = pd.read_csv(out / "hybrid-global" / "estimates.csv")
    sets = pd.read_csv(out / "hybrid-global" / "sets.csv")
    assert len(est) == 4 and (est.status == "ok").all() and (est.components >= 1).all()
    assert (sets.groupby("frame").size().reindex(est.frame).to_numpy() == est.components.to_numpy()).all()
    first = sets[sets.frame == 0]
    start, yaw = shapely.Point(41.3, 40.0), np.deg2rad(174.0)
    assert any(wkt.loads(s.polygon_wkt).distance(start) <= 0.3
               and np.mod(yaw - s.theta_lo_rad + 0.1, 2 * np.pi) <= s.theta_hi_rad - s.theta_lo_rad + 0.2
               for s in first.itertuples())
    # the prior of a log without one: the grid's free space (480 m² of an 80 m map), not the whole grid
    area = sum(wkt.loads(p).area for p in first.polygon_wkt)
    assert area < 80.0 * 80.0
