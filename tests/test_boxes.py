"""The LiDAR box model (interval paper §III-B): every true point lies in the boxes of its measured return
whenever the measurement error is inside the profile's bounds; the height band, invalid returns and the
subset keep that promise."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hybridloc_cli.features.boxes import lidar_boxes
from hybridloc_cli.sensors import get_profile
from hybridloc_cli.types import Scan

HDL64 = get_profile("hdl64")


def _measure(rng, true_xyz, profile, fraction):
    """Measured returns of the true points with range / azimuth / elevation errors of up to ``fraction`` of
    the profile's bounds (signs and sizes random, the extremes included)."""
    x, y, z = true_xyz.T
    r = np.sqrt(x * x + y * y + z * z)
    az = np.arctan2(y, x)
    el = np.arctan2(z, np.hypot(x, y))
    n = len(r)
    pick = rng.choice([-1.0, 1.0, 0.0], n)[:, None] * np.ones((1, 3))
    err = np.where(rng.random((n, 3)) < 0.3, pick, rng.uniform(-1.0, 1.0, (n, 3))) * fraction
    r_m = r + err[:, 0] * profile.range_bound_m
    az_m = az + err[:, 1] * profile.azimuth_bound_rad
    el_m = el + err[:, 2] * profile.elevation_bound_rad
    return np.stack([r_m * np.cos(el_m) * np.cos(az_m), r_m * np.cos(el_m) * np.sin(az_m), r_m * np.sin(el_m)],
                    axis=1)


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**31 - 1), st.sampled_from(["hdl64", "cepton-vista", "rplidar"]))
def test_true_points_lie_in_the_boxes_of_their_returns(seed, name):
    profile = get_profile(name)
    rng = np.random.default_rng(seed)
    n = 500
    rho = rng.uniform(1.0, 100.0, n)
    az = rng.uniform(-np.pi, np.pi, n)
    z = np.zeros(n) if profile.kind == "2d" else rng.uniform(-1.5, 2.0, n)
    true = np.stack([rho * np.cos(az), rho * np.sin(az), z], axis=1)
    meas = _measure(rng, true, profile, 0.999)
    if profile.kind == "2d":
        meas[:, 2] = 0.0
    b = lidar_boxes(Scan(meas, 0.0), profile, band=(-10.0, 10.0))
    assert len(b) == n and np.array_equal(b.index, np.arange(n))
    t = true[b.index]
    t_rho, t_phi = np.hypot(t[:, 0], t[:, 1]), np.arctan2(t[:, 1], t[:, 0])
    assert np.all((b.rho.lo <= t_rho) & (t_rho <= b.rho.hi))
    # azimuth intervals are unwrapped around the measured azimuth
    d = t_phi - b.phi.mid
    d = d - 2 * np.pi * np.round(d / (2 * np.pi))
    assert np.all((b.phi.lo - b.phi.mid <= d) & (d <= b.phi.hi - b.phi.mid))
    assert np.all((b.x.lo <= t[:, 0]) & (t[:, 0] <= b.x.hi) & (b.y.lo <= t[:, 1]) & (t[:, 1] <= b.y.hi))
    # and the boxes are not loose: about the bounds, not more
    assert np.max(b.rho.hi - b.rho.lo) < 2.2 * profile.range_bound_m + 2 * rho.max() * profile.elevation_bound_rad


def test_height_band_and_invalid_returns_are_dropped():
    pts = np.array([
        [10.0, 0.0, 0.0],         # 1.73 m above the ground: kept
        [10.0, 1.0, -1.6],        # 0.13 m: ground, dropped
        [10.0, 2.0, 3.0],         # 4.73 m: overhang, dropped
        [np.nan, 0.0, 0.0],       # no return
        [np.inf, 1.0, 0.5],
        [0.0, 0.0, 0.5],          # on the sensor axis: no azimuth
        [20.0, -5.0, 1.0],        # 2.73 m: kept
    ])
    b = lidar_boxes(Scan(pts, 0.0), HDL64, band=(1.8 - 0.2, 4.0))
    assert list(b.index) == [0, 6]
    assert np.allclose(b.centre, pts[[0, 6], :2])
    everything = lidar_boxes(Scan(pts, 0.0), HDL64, band=None)
    assert list(everything.index) == [0, 1, 2, 6]  # no band: only the invalid returns go


def test_max_boxes_is_a_seeded_subset_of_unshrunk_boxes():
    rng = np.random.default_rng(4)
    pts = np.stack([rng.uniform(-50, 50, 3000), rng.uniform(-50, 50, 3000), rng.uniform(0.0, 1.5, 3000)], axis=1)
    full = lidar_boxes(Scan(pts, 0.0), HDL64)
    sub = lidar_boxes(Scan(pts, 0.0), HDL64, max_boxes=500, rng=np.random.default_rng(1))
    again = lidar_boxes(Scan(pts, 0.0), HDL64, max_boxes=500, rng=np.random.default_rng(1))
    assert len(sub) == 500 and np.array_equal(sub.index, again.index)
    pos = np.searchsorted(full.index, sub.index)
    assert np.array_equal(full.index[pos], sub.index)  # a subset, in scan order
    for a, b in ((full.rho, sub.rho), (full.phi, sub.phi), (full.x, sub.x), (full.y, sub.y)):
        assert np.array_equal(a.lo[pos], b.lo) and np.array_equal(a.hi[pos], b.hi)  # the same boxes


@pytest.mark.parametrize("max_range", [30.0, np.inf])
def test_max_range_drops_far_returns(max_range):
    pts = np.array([[10.0, 0.0, 0.0], [40.0, 0.0, 0.0]])
    b = lidar_boxes(Scan(pts, 0.0), HDL64, max_range_m=max_range)
    assert list(b.index) == ([0] if np.isfinite(max_range) else [0, 1])
