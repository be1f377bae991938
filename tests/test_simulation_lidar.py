"""LiDAR sweeps: noise strictly inside the profile's box bounds, outliers the requested share and outside
them, zero noise gives the exact hits."""

from __future__ import annotations

import numpy as np
import pytest
import shapely

from hybridloc_cli.config.simulation import NoiseConfig
from hybridloc_cli.sensors import get_profile
from hybridloc_cli.simulation.lidar import simulate_scan, spherical_to_xyz
from hybridloc_cli.simulation.world import OUTLIER_FLAG, WALL, Prism, RayCaster, build_world

E0, N0 = 456000.0, 5427000.0


@pytest.fixture(scope="module")
def caster():
    ring = shapely.box(E0 - 30, N0 - 25, E0 + 35, N0 + 20).difference(
        shapely.box(E0 - 22, N0 - 15, E0 + 25, N0 + 12)
    )
    world = build_world([Prism(ring, 99.0, 115.0, WALL, 0)], [], 100.0, (E0 - 60, N0 - 60, E0 + 60, N0 + 60))
    return RayCaster(world)


def _pose(yaw=0.4):
    T = np.eye(4)
    c, s = np.cos(yaw), np.sin(yaw)
    T[:2, :2] = [[c, -s], [s, c]]
    T[:3, 3] = [E0 + 1.0, N0 - 2.0, 101.73]
    return T


def test_noise_stays_inside_the_bounds_and_fills_them(caster):
    prof = get_profile("hdl64")
    scan = simulate_scan(caster, _pose(), prof, NoiseConfig(noise_fraction=0.8), np.random.default_rng(0))
    assert len(scan.points) > 100_000 and not scan.outlier.any()
    dr = np.abs(scan.ranges - scan.true_ranges)
    da = np.abs(scan.azimuth - scan.true_azimuth)
    de = np.abs(scan.elevation - scan.true_elevation)
    for err, bound in (
        (dr, prof.range_bound_m),
        (da, prof.azimuth_bound_rad),
        (de, prof.elevation_bound_rad),
    ):
        assert err.max() < 0.8 * bound + 1e-12
        assert err.max() > 0.79 * bound  # uniform over the whole ± 0.8 bound, not a token amount
    # the written Cartesian points are the measured spherical coordinates
    np.testing.assert_allclose(scan.points, spherical_to_xyz(scan.ranges, scan.azimuth, scan.elevation))


def test_outliers_are_the_requested_share_and_violate_the_range_bound(caster):
    prof = get_profile("hdl64")
    noise = NoiseConfig(noise_fraction=0.5, outlier_fraction=0.07)
    scan = simulate_scan(caster, _pose(1.1), prof, noise, np.random.default_rng(1))
    n = len(scan.points)
    assert scan.outlier.sum() == round(0.07 * n)
    dr = np.abs(scan.ranges - scan.true_ranges)
    assert np.all(dr[scan.outlier] > prof.range_bound_m)
    assert np.all(dr[~scan.outlier] < 0.5 * prof.range_bound_m + 1e-12)
    assert np.array_equal((scan.label & OUTLIER_FLAG) != 0, scan.outlier)
    # multipath: most outliers are farther than the truth
    assert np.mean(scan.ranges[scan.outlier] > scan.true_ranges[scan.outlier]) > 0.7


def test_zero_noise_returns_exact_hits_and_respects_range_limits(caster):
    prof = get_profile("cepton-vista")
    noise = NoiseConfig(noise_fraction=0.0, dropout_probability=0.0)
    scan = simulate_scan(caster, _pose(-0.2), prof, noise, np.random.default_rng(2))
    np.testing.assert_array_equal(scan.points, scan.true_points)
    assert scan.true_ranges.min() >= prof.min_range_m and scan.true_ranges.max() <= prof.max_range_m
    # a 60° × 22° solid-state field of view
    assert np.abs(scan.true_azimuth).max() <= np.deg2rad(30.0 + prof.azimuth_step_deg)
    assert np.abs(scan.true_elevation).max() <= np.deg2rad(11.0) + 1e-12


def test_same_seed_same_scan(caster):
    prof = get_profile("hdl64", elevations_deg=(2.0, -5.0, -12.0), azimuth_step_deg=1.0)
    a = simulate_scan(caster, _pose(), prof, NoiseConfig(outlier_fraction=0.1), np.random.default_rng(9))
    b = simulate_scan(caster, _pose(), prof, NoiseConfig(outlier_fraction=0.1), np.random.default_rng(9))
    c = simulate_scan(caster, _pose(), prof, NoiseConfig(outlier_fraction=0.1), np.random.default_rng(10))
    assert np.array_equal(a.points, b.points) and np.array_equal(a.label, b.label)
    m = min(len(a.points), len(c.points))
    assert m > 100 and not np.array_equal(a.ranges[:m], c.ranges[:m])
