"""AMCL / IAMCL: the KLD bound and the particle count it gives, tracking on an occupancy grid and on a
facade map,
the real Intel log's reference poses, the per-update time at 10 000 particles."""

from __future__ import annotations

import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from scipy.stats import norm
from shapely.geometry import box

from hybridloc_cli.config import RunConfig, build_config
from hybridloc_cli.maps.occupancy import occupancy_to_building_map, rasterize_segments
from hybridloc_cli.methods import METHODS, MethodContext
from hybridloc_cli.methods.amcl import AMCLLocalizer, kld_bound, kld_sample
from hybridloc_cli.methods.iamcl import IAMCLLocalizer
from hybridloc_cli.methods.mcl import scan_beams
from hybridloc_cli.sensors import get_profile
from hybridloc_cli.simulation.indoor_world import cast_rays, wall_segments
from hybridloc_cli.types import Building, BuildingMap, Facades, Frame, Odometry, Pose2, Prior, Scan


def test_kld_bound_by_hand():
    z = norm.ppf(0.99)
    for k in (2, 10, 100):
        a = 2 / (9 * (k - 1))
        assert kld_bound(k, 0.05, 0.99) == pytest.approx((k - 1) / 0.1 * (1 - a + np.sqrt(a) * z) ** 3)
    assert kld_bound(1, 0.05, 0.99) == 1.0
    assert np.all(np.diff(kld_bound(np.arange(1, 500), 0.01, 0.99)) > 0)


def test_particle_count_adapts_to_the_spread():
    cfg = RunConfig().amcl
    rng = np.random.default_rng(0)
    # a cloud inside one KLD bin (0.5 m × 0.5 m × 10°, yaw bins counted from −π)
    yc = -np.pi + 18.5 * np.deg2rad(cfg.kld_bin_deg)
    tight = np.column_stack(
        [rng.normal(0.25, 0.03, 5000), rng.normal(0.25, 0.03, 5000), rng.normal(yc, 0.01, 5000)]
    )
    wide = np.column_stack([rng.uniform(-10, 10, 5000), rng.uniform(-10, 10, 5000), rng.uniform(-3, 3, 5000)])
    w = np.full(5000, 1 / 5000)
    n_tight = len(kld_sample(tight, w, cfg, rng)[0])
    n_wide, k_wide = kld_sample(wide, w, cfg, rng)
    assert n_tight == cfg.min_particles  # one bin: the lower clamp
    assert len(n_wide) == cfg.max_particles  # > 1000 bins: the bound exceeds the maximum
    mid = np.column_stack([rng.normal(0, 0.3, 5000), rng.normal(0, 0.3, 5000), rng.normal(0, 0.1, 5000)])
    n_mid, k_mid = kld_sample(mid, w, cfg, rng)
    assert cfg.min_particles < len(n_mid) < cfg.max_particles
    # the prefix is exactly the first one that meets the bound of the bins it occupies
    assert len(n_mid) >= kld_bound(k_mid, cfg.pf_err, cfg.pf_z) - 1


# ---- a small world: a room with a pillar, scans ray-cast from a known trajectory -------------------------
FREE = box(0, 0, 8, 5).difference(box(3.0, 2.0, 3.6, 2.6))
A1, A2 = wall_segments(FREE)
ANG = np.deg2rad(np.arange(-180.0, 180.0, 1.0))


def _frames(n=40, seed=0, noise=0.01):
    rng = np.random.default_rng(seed)
    out, prev = [], None
    for i in range(n):
        t = i / n
        pose = np.array([1.5 + 5.0 * t, 1.0 + 0.8 * np.sin(3 * t), 0.3 * np.cos(3 * t)])
        r, _ = cast_rays(pose[:2], np.c_[np.cos(pose[2] + ANG), np.sin(pose[2] + ANG)], A1, A2, max_range=16)
        r = r + rng.normal(0, noise, len(r))
        ok = np.isfinite(r)
        pts = np.zeros((ok.sum(), 3))
        pts[:, 0], pts[:, 1] = r[ok] * np.cos(ANG[ok]), r[ok] * np.sin(ANG[ok])
        odo = None
        if prev is not None:
            c, s = np.cos(prev[2]), np.sin(prev[2])
            d = pose[:2] - prev[:2]
            odo = Odometry(np.array([c * d[0] + s * d[1], -s * d[0] + c * d[1], pose[2] - prev[2]]), 0.2)
        prior = Prior(i, 0.2 * i, pose[0] + 0.2, pose[1] - 0.15, pose[2] + 0.05, 0.5, np.deg2rad(10))
        out.append(Frame(i, 0.2 * i, Scan(pts, 0.2 * i, ranges=r, angles=ANG), prior, Pose2(*pose), odo))
        prev = pose
    return out


def _ctx(cfg=None, occupancy=True):
    cfg = cfg or RunConfig()
    grid = rasterize_segments(A1, A2, (-0.5, -0.5, 8.5, 5.5), 0.05, free_polygons=FREE)
    bmap = occupancy_to_building_map(grid, cfg.map)
    if not occupancy:  # a facade map (the outdoor path): the same walls as Facades, no grid
        bmap = BuildingMap(
            "local", "test", "test", (Building("b", FREE),), Facades(A1, A2, np.zeros(len(A1), int))
        )
    return MethodContext(
        cfg,
        get_profile("rplidar"),
        "local",
        frozenset({"scan", "prior", "odometry", "truth"}),
        map=bmap,
        occupancy=grid if occupancy else None,
    )


@pytest.mark.parametrize("occupancy", [True, False], ids=["occupancy-grid", "facade-map"])
def test_amcl_tracks_and_shrinks_its_particle_set(occupancy):
    cfg = build_config({"amcl": {"update_min_d": 0.0, "update_min_a": 0.0}})
    loc = AMCLLocalizer(_ctx(cfg, occupancy), np.random.default_rng(1))
    errs, counts = [], []
    frames = _frames()
    loc._initialise(frames[0])
    assert len(loc.particles) == cfg.amcl.max_particles  # drawn uniformly in the first prior
    loc.particles = None
    for f in frames:
        e = loc.process(f)
        errs.append(np.hypot(e.x - f.truth.x, e.y - f.truth.y))
        counts.append(e.extra["particles"])
    assert counts[-1] < 0.3 * cfg.amcl.max_particles  # KLD shrinks the set once it has converged
    assert np.mean(errs[10:]) < 0.05 and np.max(errs[10:]) < 0.15


def test_amcl_waits_for_update_min_d():
    cfg = build_config({"amcl": {"update_min_d": 0.5, "update_min_a": 1.0}})
    loc = AMCLLocalizer(_ctx(cfg), np.random.default_rng(1))
    updated = [loc.process(f).extra["updated"] for f in _frames(20)]
    # 0.13–0.3 m per frame: an update every two to four frames, the first frame always
    assert updated[0] and 3 <= sum(updated) <= 10


def test_iamcl_repeats_updates_while_confidence_is_low():
    cfg = build_config({"iamcl": {"base": {"update_min_d": 0.0, "update_min_a": 0.0}}})
    loc = IAMCLLocalizer(_ctx(cfg), np.random.default_rng(2))
    frames = [replace(f, prior=replace(f.prior, pos_radius_m=1.5, yaw_radius_rad=0.6)) for f in _frames(15)]
    est = [loc.process(f) for f in frames]
    it = [e.extra["iterations"] for e in est]
    # the first scan picks out a few of the particles spread over the prior box: low ESS, repeated updates
    assert it[0] > 1
    # every repetition stops at the confidence threshold or at max_iterations
    for e in est:
        assert e.extra["ess_fraction"] >= cfg.iamcl.confidence_threshold or (
            e.extra["iterations"] == cfg.iamcl.max_iterations
        )
    # it tracks: every estimate after the first few frames is near the truth in x and y (the prior centre is
    # 0.25 m off, so it cannot pass for the estimate)
    err = [np.hypot(e.x - f.truth.x, e.y - f.truth.y) for e, f in zip(est, frames, strict=True)]
    assert max(err[3:]) < 0.1, err
    assert METHODS["amcl"] is AMCLLocalizer and METHODS["iamcl"] is IAMCLLocalizer


@pytest.mark.slow  # a timing benchmark: meaningful on an idle machine only
def test_update_at_10000_particles_keeps_them_all_and_is_not_pathological():
    """10 000 particles are updated as 10 000 (the KLD floor set to them). The ≤ 40 ms target is measured by
    ``hybridloc bench`` (a benchmark, not a timed test); here only a generous guard against a slow path
    (measured 28–69 ms on this shared 2-core machine)."""
    cfg = build_config({"amcl": {"update_min_d": 0.0, "update_min_a": 0.0, "min_particles": 10000}})
    loc = AMCLLocalizer(_ctx(cfg), np.random.default_rng(3))
    frames = _frames(12)
    loc.process(frames[0])
    times = []
    for f in frames[1:]:
        t = time.perf_counter()
        e = loc.process(f)
        times.append(time.perf_counter() - t)
        assert e.extra["particles"] == 10000
    assert np.median(times) <= 0.5, f"median update {np.median(times) * 1e3:.1f} ms"


def test_likelihood_exponent_tempers_the_weights():
    """The particles are weighted by the scan likelihood raised to ``likelihood_exponent``."""
    frames = _frames(3)
    for beta in (1.0, 0.25):
        cfg = build_config({"amcl": {"likelihood_exponent": beta, "update_min_d": 0.0, "update_min_a": 0.0}})
        loc = AMCLLocalizer(_ctx(cfg), np.random.default_rng(4))
        loc._initialise(frames[0])
        xy = scan_beams(frames[0], loc.ctx, loc.cfg.likelihood).xy()
        ll = loc.field.log_likelihood(loc.particles, xy)
        loc._weight(xy)
        expect = np.exp(beta * (ll - ll.max()))
        np.testing.assert_allclose(loc.weights, expect / expect.sum(), rtol=1e-9, atol=1e-300)


def test_beam_skipping_leaves_out_beams_the_map_cannot_explain():
    """nav2's beam skipping: once converged, beams that end far from the map for (almost) every particle — a
    person in front of the robot — are left out; when ≥ ``beam_skip_error_threshold`` of the beams are such,
    all are used (nav2: the set is probably wrong)."""
    f = _frames(1)[0]
    cfg = build_config({"amcl": {"do_beamskip": True}})
    loc = AMCLLocalizer(_ctx(cfg), np.random.default_rng(5))
    loc._initialise(f)
    rng = np.random.default_rng(6)
    t = np.array([f.truth.x, f.truth.y, f.truth.yaw]) - np.r_[loc.origin, 0.0]
    loc.particles = t + rng.normal(0, [0.03, 0.03, 0.01], (400, 3))
    loc.converged = True
    walls = scan_beams(f, loc.ctx, loc.cfg.likelihood).xy()
    person = np.c_[np.full(8, 0.6), np.linspace(-0.1, 0.1, 8)]  # 0.6 m ahead: free space in the room
    assert np.all(loc.field.distance(loc.field.beam_points(t[None], person)) > 0.5)
    ll = loc._scan_log_likelihood(np.vstack([walls, person]))
    assert loc.beams_skipped == len(person)
    np.testing.assert_allclose(ll, loc.field.log_likelihood(loc.particles, walls))
    loc.converged = False  # nav2 skips only once the set has converged
    assert np.allclose(loc._scan_log_likelihood(np.vstack([walls, person])),
                       loc.field.log_likelihood(loc.particles, np.vstack([walls, person])))
    loc.converged = True  # a scan the map cannot explain at all: nav2 falls back to every beam ...
    np.testing.assert_allclose(loc._scan_log_likelihood(person), loc.field.log_likelihood(loc.particles, person))
    # ... unless the threshold is 1: then only a scan without one agreeing beam does
    loc.cfg = loc.cfg.model_copy(update={"beam_skip_error_threshold": 1.0})
    scan = np.vstack([walls[:1], person])
    np.testing.assert_allclose(loc._scan_log_likelihood(scan), loc.field.log_likelihood(loc.particles, walls[:1]))


def _log_run(real_data, log: str, frames: int | None, overrides: dict | None = None, seed: int = 0) -> np.ndarray:
    """Translation errors of ``amcl`` on the first ``frames`` scans (all: None) of a corrected log, run as
    ``hybridloc run`` runs it (the log's default settings, the map built from its reference poses)."""
    from hybridloc_cli.config import load_config
    from hybridloc_cli.evaluation.runner import method_seed, prepare

    cfg = load_config(None, {"seed": seed, **(overrides or {})})
    inp = prepare(
        real_data / "radish_carmen_corrected_logs" / f"{log}-corrected.log.gz", cfg, methods=["amcl"],
        frames=None if frames is None else (0, frames),
    )
    loc = AMCLLocalizer(inp.context, method_seed(seed, "amcl"))
    err = []
    for i in inp.frames:
        f = inp.dataset[i]
        e = loc.process(f)
        err.append(np.hypot(e.x - f.truth.x, e.y - f.truth.y))
    return np.asarray(err)


def _intel_run(real_data, frames: int, overrides: dict | None = None, seed: int = 0) -> np.ndarray:
    return _log_run(real_data, "intel", frames, overrides, seed)


#: the likelihood field with the product raised to 0.25, the logs' laser model before the beam model
FIELD = {"amcl.laser_model_type": "likelihood_field", "amcl.likelihood_exponent": 0.25}
#: nav2's motion noise (alpha1..alpha4 = 0.2), the former default on the logs
NAV2_MOTION = {"amcl.motion": {"alpha1": 0.2, "alpha2": 0.2, "alpha3": 0.2, "alpha4": 0.2}, **FIELD}


def test_log_defaults_take_the_odometry_noise_of_the_data():
    """The corrected logs declare AMCL's α2..α4 = the synthetic odometry's default noise and nav2's α1 (docs/
    indoor.md, "AMCL on the corrected logs"); a user's motion section still wins."""
    from hybridloc_cli.config import DatasetConfig, load_config
    from hybridloc_cli.datasets.base import DatasetInfo
    from hybridloc_cli.datasets.carmen import REFERENCE_RUN_DEFAULTS
    from hybridloc_cli.evaluation.runner import apply_dataset_defaults

    noise = DatasetConfig().odometry_noise
    for section in (REFERENCE_RUN_DEFAULTS["amcl"], REFERENCE_RUN_DEFAULTS["iamcl"]["base"]):
        m = section["motion"]
        assert (m["alpha2"], m["alpha3"], m["alpha4"]) == tuple(noise[1:]) and m["alpha1"] == 0.2
    info = DatasetInfo(kind="carmen", path=Path("x.log"), extra={"config_defaults": REFERENCE_RUN_DEFAULTS})
    cfg = apply_dataset_defaults(load_config(None, {}), info)
    assert cfg.amcl.motion.alphas == (0.2, *noise[1:]) and cfg.amcl.likelihood_exponent == 0.1
    assert cfg.amcl.laser_model_type == "beam"
    # IAMCL's base keeps the likelihood field (with the beam model its repeated updates cost 0.5 s per frame)
    assert cfg.iamcl.base.laser_model_type == "likelihood_field" and cfg.iamcl.base.likelihood_exponent == 0.25
    assert cfg.amcl.max_particles == 10000  # the rest of the section keeps nav2's values
    cfg = apply_dataset_defaults(load_config(None, NAV2_MOTION), info)
    assert cfg.amcl.motion.alphas == (0.2, 0.2, 0.2, 0.2)


@pytest.mark.slow
def test_amcl_holds_orebro_with_the_motion_noise_of_the_data(real_data):
    """Örebro's scans are up to 3.3 m apart: nav2's α = 0.2 spreads the few hundred particles KLD keeps over
    ±0.9 m × ±50° per 2 m step and the likelihood picks a wrong one (seed 0 lost at scan 13, RMSE 3.5 m);
    with the data's α2..α4 every seed tracks (measured with the logs' beam model 0.15 / 0.21 / 0.12 m; with the
    likelihood field 0.12 / 0.21 / 0.10 m, and lost with nav2's α as the test checks)."""
    for seed in (0, 1, 2):
        err = _log_run(real_data, "orebro", None, seed=seed)
        assert np.sqrt(np.mean(err**2)) < 0.3, seed
    lost = _log_run(real_data, "orebro", None, NAV2_MOTION, seed=0)
    assert np.sqrt(np.mean(lost**2)) > 1.0


@pytest.mark.slow
def test_amcl_covers_the_heading_errors_of_in_place_turns(real_data):
    """In the in-place turns the laser pose moves a few cm sideways (rot1 ≈ ±90°) and the synthetic odometry's
    heading error, drawn with the true rot1, can be several σ of a model that takes its variance from the
    measured rot1 (Intel scan 397: 62° off). nav2's α1 = 0.2 covers it (measured max 0.2 m over scans
    390–420, seed 0); the data's α1 = 0.05 loses the track there (> 1 m from scan 398 on). Measured with the
    likelihood field (``FIELD``)."""
    err = _intel_run(real_data, 421, FIELD)
    assert err[390:].max() < 0.5
    matched = {"amcl.motion": {"alpha1": 0.05, "alpha2": 0.01, "alpha3": 0.05, "alpha4": 0.01}, **FIELD}
    lost = _intel_run(real_data, 421, matched)
    assert lost[399:].min() > 1.0


@pytest.mark.slow
def test_the_full_product_likelihood_loses_intel(real_data):
    """The 60 beams' errors are correlated (people, clutter, map errors): with the motion noise of the data the
    independent-beam product (exponent 1) makes the filter follow a handful of particles and seed 0 loses the
    Intel log (measured RMSE 5.6 m; 5.60 / 0.11 / 1.50 m seeds 0–2) with the likelihood field, whose exponent
    0.25 held it (0.13 m)."""
    lost = _intel_run(real_data, 910, {**FIELD, "amcl.likelihood_exponent": 1.0})
    assert np.sqrt(np.mean(lost**2)) > 1.0


@pytest.mark.slow
def test_amcl_tracks_the_whole_intel_log(real_data):
    """AMCL over all 910 Intel scans, seed 0, the log's default settings (the beam model, exponent 0.1): RMSE
    0.30 m against the reference, median 0.06 m, short excursions (18 scans beyond 0.5 m: 251–253, 779–786,
    …; up to 4.7 m) it recovers from (docs/indoor.md's table, ``make bench-logs``; the likelihood field: 0.13 m
    on this seed)."""
    err = _intel_run(real_data, 910)
    assert np.sqrt(np.mean(err**2)) < 0.35 and np.median(err) < 0.1 and (err < 0.3).mean() > 0.95
