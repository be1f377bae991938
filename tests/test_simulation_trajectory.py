"""The drive: along the streets in the right-hand lane, 10 Hz, speeds in range, smooth yaw, turns and stops,
clear of the buildings; the CityGML medial axis gives a street loop."""

from __future__ import annotations

import numpy as np
import pytest
import shapely

from hybridloc_cli.config.simulation import CityConfig, TrajectoryConfig
from hybridloc_cli.simulation.city import procedural_city
from hybridloc_cli.simulation.trajectory import medial_axis, plan_trajectory, street_graph


def test_drive_turns_stops_and_keeps_clear():
    city = procedural_city(CityConfig(blocks_x=3, blocks_y=3), np.random.default_rng(1))
    union = shapely.union_all([b.footprint for b in city.buildings])
    cfg = TrajectoryConfig(stop_probability=1.0)
    tr = plan_trajectory(city.streets, union, 400, cfg, np.random.default_rng(2))
    assert np.allclose(np.diff(tr.t), 0.1)
    assert tr.speed.min() >= 0 and tr.speed.max() <= cfg.speed_range_mps[1] + 1e-6
    assert tr.stopped.sum() >= 10  # stopped at a junction for ≥ 1 s
    assert np.ptp(tr.yaw) > np.deg2rad(60)  # turned at a junction
    # smooth: bounded yaw rate and yaw acceleration, consistent with the poses
    dyaw = np.diff(tr.yaw) / 0.1
    assert np.abs(dyaw).max() < 1.0
    assert np.abs(np.diff(dyaw)).max() < 0.5
    assert np.allclose(0.5 * (tr.yaw_rate[1:] + tr.yaw_rate[:-1]), dyaw, atol=0.05)
    step = np.linalg.norm(np.diff(tr.xy, axis=0), axis=1) / 0.1
    assert np.allclose(step, 0.5 * (tr.speed[1:] + tr.speed[:-1]), atol=0.3)
    assert shapely.distance(union, shapely.points(tr.xy)).min() >= cfg.min_clearance_m
    # the right-hand lane: the path is lane_offset_m to the right of the street centre line
    streets = shapely.union_all([shapely.LineString(s) for s in city.streets])
    d = shapely.distance(streets, shapely.points(tr.xy[~tr.stopped]))
    assert abs(np.median(d) - cfg.lane_offset_m) < 0.2


def test_medial_axis_of_buildings_is_a_loop_between_them():
    blocks = [shapely.box(x, y, x + 30, y + 20) for x in (0, 50, 100) for y in (0, 45)]
    union = shapely.union_all(blocks)
    lines = medial_axis(union, (-25, -25, 155, 90), 2.0, 4.8)
    g = street_graph(lines, union, 4.8)
    assert g.number_of_edges() > 0
    pts = np.array(g.nodes)
    # the network runs between the buildings: through the 15 m wide corridors at y ≈ 32.5 and x ≈ 40, 90
    assert np.any(np.abs(pts[:, 1] - 32.5) < 1.0)
    cyc = len(g.edges) - len(g.nodes) + 1
    assert cyc >= 2


def test_narrow_sensor_drives_the_route_with_buildings_in_view():
    """A forward-looking sensor (±30°): of the candidate routes the one with a building in view in the most
    frames is driven; a 360° sensor keeps the first valid route."""
    from hybridloc_cli.simulation.trajectory import view_share

    city = procedural_city(CityConfig(blocks_x=3, blocks_y=3), np.random.default_rng(5))
    union = shapely.union_all([b.footprint for b in city.buildings])
    fov = (np.deg2rad(-30.0), np.deg2rad(30.0))
    shares = []
    for seed in range(4):
        first = plan_trajectory(city.streets, union, 200, TrajectoryConfig(view_candidates=1),
                                np.random.default_rng(seed), azimuth_range_rad=fov)
        best = plan_trajectory(city.streets, union, 200, TrajectoryConfig(view_candidates=6),
                               np.random.default_rng(seed), azimuth_range_rad=fov)
        a, b = view_share(first, union, fov, 40.0), view_share(best, union, fov, 40.0)
        assert b >= a  # the first route is one of the candidates
        shares.append((a, b))
        full = plan_trajectory(city.streets, union, 200, TrajectoryConfig(view_candidates=6),
                               np.random.default_rng(seed), azimuth_range_rad=(-np.pi, np.pi))
        assert np.array_equal(full.xy, first.xy)  # 360°: no selection
    assert any(b > a for a, b in shares)


def test_view_share_counts_the_frames_that_see_a_building():
    """A straight drive along y = 0 past a building at x 20…30, y 3…8 with a ±30°, 40 m sensor: heading +x it
    is in view from x ≥ 20 − √(40² − 3²) (range to the corner (20, 3)) until x ≤ 30 − 3 / tan 30° (the
    corner (30, 3) leaves the sector); heading −x from x ≥ 20 + 3 / tan 30°."""
    from hybridloc_cli.simulation.trajectory import Trajectory, view_share

    x = np.arange(-50.5, 50.0, 1.0)
    n = len(x)
    z = np.zeros(n)

    def drive(yaw):
        return Trajectory(t=0.1 * np.arange(n), xy=np.c_[x, z], yaw=np.full(n, yaw), speed=z + 10, yaw_rate=z,
                          accel=z, path=np.c_[x, z], s=x - x[0], stopped=np.zeros(n, bool))

    building = shapely.box(20.0, 3.0, 30.0, 8.0)
    fov = (np.deg2rad(-30.0), np.deg2rad(30.0))
    lo, hi = 20.0 - np.sqrt(40.0**2 - 3.0**2), 30.0 - 3.0 / np.tan(np.deg2rad(30.0))
    assert view_share(drive(0.0), building, fov, 40.0) == pytest.approx(np.mean((x >= lo) & (x <= hi)))
    # heading −x it comes into view once the corner (20, 3) is inside the sector: x ≥ 20 + 3 / tan 30°
    lo2 = 20.0 + 3.0 / np.tan(np.deg2rad(30.0))
    assert view_share(drive(np.pi), building, fov, 40.0) == pytest.approx(np.mean(x >= lo2))
