"""Likelihood field (Thrun et al. 2005 §6.4) and the 3D → 2D scan projection it scores."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest
from scipy.stats import norm

from hybridloc_cli.config.methods import LikelihoodConfig
from hybridloc_cli.features.scan2d import Beams, project_scan, subsample_beams
from hybridloc_cli.methods.likelihood import LikelihoodField, LikelihoodParams, distance_grid
from hybridloc_cli.types import Scan


def _load_world():
    spec = importlib.util.spec_from_file_location(
        "filters_world", Path(__file__).parent / "data" / "filters_world.py"
    )
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


W = _load_world()
PARAMS = LikelihoodParams(
    resolution_m=0.2, sigma_hit_m=0.5, z_hit=0.9, z_rand=0.1, max_distance_m=5.0, z_max_m=60.0
)


def brute_distance(q: np.ndarray, a1: np.ndarray, a2: np.ndarray) -> np.ndarray:
    """(Q,) exact distance of points (Q, 2) to the nearest of segments a1–a2 (F, 2)."""
    ab = a2 - a1
    t = np.clip(((q[:, None, :] - a1) * ab).sum(-1) / (ab * ab).sum(-1), 0.0, 1.0)
    return np.linalg.norm(q[:, None, :] - (a1 + t[..., None] * ab), axis=-1).min(axis=1)


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("h", [0.2, 0.13])
def test_distance_grid_equals_brute_force_within_half_a_cell(seed, h):
    rng = np.random.default_rng(seed)
    a1 = rng.uniform(-5, 35, (15, 2))
    a2 = a1 + rng.uniform(-12, 12, (15, 2))
    nx, ny = 140, 110
    x0, y0 = -3.3, 1.7
    d = distance_grid(a1, a2, x0, y0, nx, ny, h, 5.0)
    xs = x0 + (np.arange(nx) + 0.5) * h
    ys = y0 + (np.arange(ny) + 0.5) * h
    X, Y = np.meshgrid(xs, ys)
    exact = np.minimum(brute_distance(np.c_[X.ravel(), Y.ravel()], a1, a2), 5.0).reshape(ny, nx)
    err = np.abs(d - exact)
    assert err.max() <= 0.5 * h
    assert err.max() > 0  # a discretised field, not the brute force itself
    assert (d <= 5.0).all() and (d == np.float32(5.0)).any()


def test_tiled_field_matches_brute_force_across_tiles_and_absolute_origin():
    """The field of a city map in the local frame: tile seams and the UTM offset introduce no error."""
    bmap = W.make_map()
    origin = W.ORIGIN + np.array([0.4, -0.3])
    field = LikelihoodField.from_map(bmap, PARAMS, origin, tile_cells=64)
    h = PARAMS.resolution_m
    # cell centres of a region spanning several 12.8 m tiles: a random sample, plus the cells along the seams
    rng = np.random.default_rng(0)
    i = rng.integers(-40, 500, 15_000)
    j = rng.integers(-150, 150, 15_000)
    seam = np.arange(-40, 500)
    i = np.r_[i, seam, seam, np.full(300, 63), np.full(300, 64)]
    j = np.r_[j, np.full(540, -1), np.full(540, 0), np.arange(-150, 150), np.arange(-150, 150)]
    q = np.c_[(i + 0.5) * h, (j + 0.5) * h]
    d = field.distance(q)
    exact = np.minimum(brute_distance(q, bmap.facades.a1 - origin, bmap.facades.a2 - origin), 5.0)
    assert np.abs(d - exact).max() <= 0.5 * h
    assert field.tiles_built >= 20


def test_far_points_and_empty_regions_count_as_max_distance():
    field = LikelihoodField.from_segments(np.array([[0.0, 0.0]]), np.array([[10.0, 0.0]]), PARAMS)
    d = field.distance(np.array([[5.0, 0.0], [5.0, 3.0], [5.0, 30.0], [1e4, 1e4]]))
    # a query takes its cell's value: ≤ √2·h/2 from the cell centre, plus the field's ≤ 0.42 h
    tol = (np.sqrt(2) / 2 + 0.42) * PARAMS.resolution_m
    assert d[0] == pytest.approx(0.0, abs=tol)
    assert d[1] == pytest.approx(3.0, abs=tol)
    assert d[2] == 5.0 and d[3] == 5.0


def test_tile_cache_is_bounded():
    a1 = np.array([[0.0, 0.0]])
    field = LikelihoodField.from_segments(a1, np.array([[500.0, 0.0]]), PARAMS, tile_cells=32, max_tiles=16)
    for x in np.arange(0, 500, 20):
        field.distance(np.array([[x, 0.5]]))
    assert len(field._tiles) <= 16
    assert field.distance(np.array([[250.05, 1.05]]))[0] == pytest.approx(1.05, abs=0.5 * PARAMS.resolution_m)


def test_log_prob_is_the_mixture_of_thrun_6_4():
    d = np.array([0.0, 0.3, 1.0, 2.5, 5.0])
    p = PARAMS
    want = np.log(p.z_hit * norm.pdf(d, 0, p.sigma_hit_m) + p.z_rand / p.z_max_m)
    np.testing.assert_allclose(p.log_prob_of_distance(d), want, rtol=1e-12)
    # z_hit = 0: only the random term is left
    p0 = LikelihoodParams(0.2, 0.5, 0.0, 0.1, 5.0, 60.0)
    np.testing.assert_allclose(p0.log_prob_of_distance(d), np.log(0.1 / 60.0))


def test_log_likelihood_sums_beams_and_peaks_at_the_true_pose():
    bmap = W.make_map()
    rng = np.random.default_rng(4)
    truth = np.array([60.0, 1.0, 0.1])
    scan = W.make_scan(truth + np.r_[W.ORIGIN, 0.0], bmap, rng)
    beams = subsample_beams(
        project_scan(scan, mount_height_m=1.73, height_band_m=(1.8, 4.0), azimuth_bins=720, max_range_m=60),
        180,
    )
    xy = beams.xy()
    field = LikelihoodField.from_map(bmap, PARAMS, W.ORIGIN)
    poses = np.array([truth, truth + [0.5, 0, 0], truth + [0, -0.5, 0], truth + [0, 0, np.deg2rad(3)]])
    ll = field.log_likelihood(poses, xy)
    assert np.argmax(ll) == 0
    # equals the per-beam sum computed point by point
    c, s = np.cos(truth[2]), np.sin(truth[2])
    world = np.c_[truth[0] + c * xy[:, 0] - s * xy[:, 1], truth[1] + s * xy[:, 0] + c * xy[:, 1]]
    assert ll[0] == pytest.approx(field.log_prob(world).astype(float).sum(), rel=1e-12)


def test_occupancy_field_distances():
    occ = np.zeros((50, 60), dtype=bool)
    occ[10, 5:40] = True  # a wall along y at row 10
    f = LikelihoodField.from_occupancy(occ, (-1.0, 2.0), LikelihoodParams(0.1, 0.2, 0.9, 0.1, 2.0, 16.0))
    # a point 1 m above the wall's cell centres: y = 2 + 10.5·0.1 + 1.0
    assert f.distance(np.array([[-1.0 + 20.5 * 0.1, 2.0 + 1.05 + 1.0]]))[0] == pytest.approx(1.0, abs=1e-6)
    assert f.distance(np.array([[100.0, 100.0]]))[0] == 2.0


def test_likelihood_params_from_config():
    cfg = LikelihoodConfig(sigma_hit_m=0.3, max_range_m=40.0)
    p = LikelihoodParams.from_config(cfg)
    assert p.sigma_hit_m == 0.3 and p.z_max_m == 40.0


# ---- scan projection ---------------------------------------------------------------------------------
def test_project_scan_keeps_the_nearest_return_per_bin_in_the_height_band():
    mount = 1.73
    pts = np.array(
        [
            [10.0, 0.0, 2.5 - mount],  # kept: 2.5 m above ground, bin of azimuth 0
            [8.0, 0.0, 3.0 - mount],  # nearer in the same bin: this one wins
            [5.0, 0.0, 0.5 - mount],  # a car's height: below the band
            [3.0, 0.0, -mount],  # ground
            [0.0, 12.0, 2.0 - mount],  # azimuth +90°
            [-20.0, 0.1, 6.0 - mount],  # above the band
        ]
    )
    beams = project_scan(Scan(pts, 0.0), mount_height_m=mount, height_band_m=(1.8, 4.0), azimuth_bins=8)
    assert len(beams) == 8
    assert beams.valid.sum() == 2
    k0 = int(np.floor((0.0 + np.pi) / (2 * np.pi / 8)))
    k90 = int(np.floor((np.pi / 2 + np.pi) / (2 * np.pi / 8)))
    assert beams.ranges[k0] == pytest.approx(8.0)
    assert beams.angles[k0] == pytest.approx(0.0)  # the kept point's own azimuth, not the bin centre
    assert beams.ranges[k90] == pytest.approx(12.0)
    np.testing.assert_allclose(beams.xy(), [[8.0, 0.0], [0.0, 12.0]], atol=1e-12)


def test_project_scan_uses_2d_beams_as_they_are():
    ang = np.linspace(-np.pi / 2, np.pi / 2, 181)
    r = np.full(181, 4.0)
    r[10] = np.inf
    r[20] = 0.05
    s = Scan(np.zeros((181, 3)), 0.0, ranges=r, angles=ang)
    b = project_scan(s, mount_height_m=0.3, height_band_m=(1.8, 4.0), azimuth_bins=720, min_range_m=0.15)
    assert len(b) == 181 and b.valid.sum() == 179 and not b.full_circle


def test_subsample_beams_is_even_and_bounded():
    ang = np.linspace(-np.pi, np.pi, 720, endpoint=False)
    r = np.where(np.arange(720) % 3 == 0, np.inf, 5.0)
    b = subsample_beams(Beams(ang, r), 100)
    assert len(b) == 100 and np.isfinite(b.ranges).all()
    gaps = np.diff(b.angles)
    assert gaps.max() < 3 * gaps.min()
    assert len(subsample_beams(Beams(ang, r), 10_000)) == 480


@pytest.mark.parametrize("seed", range(3))
def test_compiled_fixed_grid_likelihood_equals_the_vectorised_gather(seed):
    """A fixed grid's log_likelihood runs a compiled per-pose loop; it must give the vectorised
    ``log_prob(beam_points(...)).sum`` of the tiled path — for poses inside, across and outside the grid."""
    rng = np.random.default_rng(seed)
    occ = rng.random((120, 90)) > 0.97
    f = LikelihoodField.from_occupancy(occ, (-2.0, 1.5), LikelihoodParams(0.05, 0.2, 0.5, 0.5, 1.0, 16.0))
    poses = np.c_[rng.uniform(-4, 7, 500), rng.uniform(-1, 9, 500), rng.uniform(-np.pi, np.pi, 500)]
    b = rng.uniform(-6, 6, (37, 2))
    ref = f.log_prob(f.beam_points(poses, b)).sum(axis=1, dtype=float)
    got = f.log_likelihood(poses, b)
    assert np.allclose(got, ref, rtol=0, atol=1e-9)
    outside = f.log_likelihood(np.array([[500.0, 500.0, 0.3]]), b)[0]
    assert outside == pytest.approx(len(b) * f.log_prob(np.array([[500.0, 500.0]]))[0])
