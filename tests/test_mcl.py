"""Particle-filter core (resampling, ESS, weighted mean) and the ``mcl`` localizer on a fabricated drive."""

from __future__ import annotations

import importlib.util
import math
from pathlib import Path

import numpy as np
import pytest
from scipy.stats import chi2

from hybridloc_cli.config import RunConfig
from hybridloc_cli.methods import METHODS
from hybridloc_cli.methods.mcl import MCLLocalizer
from hybridloc_cli.methods.particles import (
    effective_sample_size,
    normalize_log_weights,
    systematic_resample,
    uniform_poses,
    weighted_covariance,
    weighted_mean_pose,
)


def _load_world():
    spec = importlib.util.spec_from_file_location(
        "filters_world", Path(__file__).parent / "data" / "filters_world.py"
    )
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


W = _load_world()


# ---- resampling --------------------------------------------------------------------------------------
def test_systematic_resampling_keeps_n_and_copies_floor_or_ceil():
    rng = np.random.default_rng(0)
    w = rng.gamma(0.5, size=50)
    w /= w.sum()
    for n in (50, 400):
        idx = systematic_resample(w, rng, n)
        assert len(idx) == n and idx.dtype == np.int64
        assert np.all(np.diff(idx) >= 0)
        counts = np.bincount(idx, minlength=len(w))
        # low variance: every particle gets ⌊n·w⌋ or ⌈n·w⌉ copies
        assert np.all(counts >= np.floor(n * w) - 1e-9) and np.all(counts <= np.ceil(n * w) + 1e-9)


def test_systematic_resampling_is_unbiased():
    """Mean copies over R runs → n·wᵢ. Each run's count is ⌊n wᵢ⌋ + Bernoulli(frac(n wᵢ)) (variance ≤ ¼), so
    the mean over R runs has standard error ≤ ½/√R; a χ² test on the pooled counts checks them all at once."""
    rng = np.random.default_rng(42)
    w = np.array([0.30, 0.005, 0.12, 0.0, 0.075, 0.25, 0.05, 0.2])
    n, R = 20, 4000
    total = np.zeros(len(w))
    for _ in range(R):
        total += np.bincount(systematic_resample(w, rng, n), minlength=len(w))
    expected = R * n * w
    mean = total / R
    assert np.all(np.abs(mean - n * w) <= 4 * 0.5 / np.sqrt(R))
    assert total[w == 0].sum() == 0
    pos = w > 0
    stat = np.sum((total[pos] - expected[pos]) ** 2 / expected[pos])
    assert stat < chi2.ppf(0.999, pos.sum() - 1)


def test_ess_and_log_weight_normalisation():
    assert effective_sample_size(np.full(100, 0.01)) == pytest.approx(100)
    one = np.zeros(100)
    one[3] = 1.0
    assert effective_sample_size(one) == pytest.approx(1.0)
    w = normalize_log_weights(np.array([-1000.0, -1001.0, -np.inf]))
    np.testing.assert_allclose(w, [1 / (1 + math.exp(-1)), math.exp(-1) / (1 + math.exp(-1)), 0.0])
    np.testing.assert_allclose(normalize_log_weights(np.full(4, -np.inf)), 0.25)


def test_weighted_mean_is_circular_in_yaw():
    poses = np.array([[0.0, 0.0, np.pi - 0.1], [2.0, 4.0, -np.pi + 0.1]])
    m = weighted_mean_pose(poses, np.array([1.0, 1.0]))
    np.testing.assert_allclose(m[:2], [1.0, 2.0])
    assert abs(abs(m[2]) - np.pi) < 1e-12
    m = weighted_mean_pose(poses, np.array([3.0, 1.0]))
    assert m[0] == pytest.approx(0.5)
    cov = weighted_covariance(poses, np.array([1.0, 1.0]))
    assert cov[2, 2] == pytest.approx(0.01)


def test_uniform_poses_fill_the_box_and_yaw_interval():
    rng = np.random.default_rng(1)
    p = uniform_poses(5000, (10.0, -5.0, 20.0, 5.0), 3.0, 0.3, rng)
    assert p[:, 0].min() >= 10 and p[:, 0].max() <= 20 and p[:, 1].min() >= -5 and p[:, 1].max() <= 5
    d = np.angle(np.exp(1j * (p[:, 2] - 3.0)))  # wraps across ±π
    assert np.abs(d).max() <= 0.3 + 1e-12 and np.abs(d).min() < 0.01
    assert p[:, 0].mean() == pytest.approx(15.0, abs=0.15)


# ---- the localizer -----------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def drive():
    bmap = W.make_map()
    rng = np.random.default_rng(2024)
    frames = W.make_frames(W.street_drive(60), bmap, rng)
    return bmap, frames


def _run(ctx, frames, seed):
    loc = MCLLocalizer(ctx, np.random.default_rng(seed))
    return loc, [loc.process(f) for f in frames]


def test_mcl_is_registered_and_declares_its_inputs():
    assert METHODS["mcl"] is MCLLocalizer
    assert MCLLocalizer.requires == {"scan", "prior", "odometry", "map"}
    assert MCLLocalizer.stateful


def test_mcl_tracks_a_fabricated_drive(drive):
    """Bound: the first prior spreads 400 particles over 10 m × 10 m × 20° (≈ 0.5 m apart); once the field
    has drawn them together (10 frames, 8 m) the estimate is limited by the 0.2 m cells (≤ 0.25 m lookup
    error) and the motion noise. Measured over seeds 0–3 and 7: mean 0.04–0.09 m, worst 0.16 m, yaw 0.03°;
    asserted: mean < 0.25 m, worst < 0.6 m, yaw < 1° (a filter stuck on a wrong mode is metres off)."""
    bmap, frames = drive
    ctx = W.make_context(bmap)
    _, est = _run(ctx, frames, 7)
    et, ey = W.errors(est, frames)
    assert et[10:].mean() < 0.25
    assert et[10:].max() < 0.6
    assert np.rad2deg(ey[10:].mean()) < 1.0
    e = est[-1]
    assert e.status == "ok" and math.isnan(e.theta_lo) and math.isnan(e.theta_hi) and e.polygon is None
    assert set(e.stages) == set(MCLLocalizer.stages)
    assert e.extra["beams"] == 180 and e.x > 4e5  # absolute map coordinates


def test_mcl_same_seed_same_run_other_seed_other_run(drive):
    bmap, frames = drive
    ctx = W.make_context(bmap)
    a = [(e.x, e.y, e.yaw) for e in _run(ctx, frames[:8], 3)[1]]
    b = [(e.x, e.y, e.yaw) for e in _run(ctx, frames[:8], 3)[1]]
    c = [(e.x, e.y, e.yaw) for e in _run(ctx, frames[:8], 4)[1]]
    assert a == b
    assert a != c


def test_mcl_particles_start_in_the_first_prior(drive):
    bmap, frames = drive
    cfg = RunConfig.model_validate({"mcl": {"particles": 250}})
    loc = MCLLocalizer(W.make_context(bmap, cfg), np.random.default_rng(0))
    loc._initialise(frames[0])
    p = frames[0].prior
    xs = loc.particles[:, 0] + loc.origin[0]
    ys = loc.particles[:, 1] + loc.origin[1]
    assert len(xs) == 250
    assert xs.min() >= p.x - p.pos_radius_m and xs.max() <= p.x + p.pos_radius_m
    assert ys.min() >= p.y - p.pos_radius_m and ys.max() <= p.y + p.pos_radius_m
    dyaw = np.angle(np.exp(1j * (loc.particles[:, 2] - p.yaw)))
    assert np.abs(dyaw).max() <= p.yaw_radius_rad + 1e-12


def _mcl_on_orebro(real_data, overrides=None):
    from hybridloc_cli.config import load_config
    from hybridloc_cli.evaluation.runner import method_seed, prepare

    cfg = load_config(None, {"seed": 0, **(overrides or {})})
    inp = prepare(real_data / "radish_carmen_corrected_logs" / "orebro-corrected.log.gz", cfg, methods=["mcl"])
    loc = MCLLocalizer(inp.context, method_seed(0, "mcl"))
    err = []
    for i in inp.frames:
        f = inp.dataset[i]
        e = loc.process(f)
        err.append(math.hypot(e.x - f.truth.x, e.y - f.truth.y))
    return np.sqrt(np.mean(np.square(err)))


@pytest.mark.slow
def test_mcl_on_a_laser_log_uses_a_2d_lasers_likelihood_field(real_data):
    """The logs declare mcl defaults: their motion noise and nav2's 2D-laser likelihood field. Orebro seed 0:
    RMSE 0.17 m with them (measured), 3.05 m with the car's field (σ_hit 0.5 m at 20 cm, returns from 1 m) and
    the logs' motion noise, 32 m with the car's field and motion noise."""
    assert _mcl_on_orebro(real_data) < 0.3
    car = RunConfig().mcl.likelihood.model_dump()
    car.pop("height_band_m")
    assert _mcl_on_orebro(real_data, {f"mcl.likelihood.{k}": v for k, v in car.items()}) > 2.0
