"""The EKF on laser logs: the scan-to-map alignment that starts it inside the prior, the log defaults (the
data's motion noise, corner σ without the OSM-type map bound, the LiDAR-only switch), and the real
freiburg-101 log."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest
from shapely.geometry import box

from hybridloc_cli.config import DatasetConfig, build_config, load_config
from hybridloc_cli.datasets.carmen import REFERENCE_RUN_DEFAULTS
from hybridloc_cli.methods.align import align_scan
from hybridloc_cli.methods.ekf import EKFLocalizer, GnssPoseSource, corner_observer_from_map
from hybridloc_cli.methods.likelihood import LikelihoodField, LikelihoodParams
from hybridloc_cli.simulation.indoor_world import cast_rays, wall_segments

# an asymmetric room with a pillar and an alcove (no pose is the mirror of another)
FREE = box(0, 0, 9, 6).difference(box(3.0, 2.0, 3.6, 2.6)).union(box(9, 4, 11, 6))
A1, A2 = wall_segments(FREE)
ANG = np.deg2rad(np.arange(-90.0, 90.5, 1.0))  # a 181-beam SICK-like scan
PARAMS = LikelihoodParams(
    resolution_m=0.05, sigma_hit_m=0.2, z_hit=0.5, z_rand=0.5, max_distance_m=2.0, z_max_m=16.0
)


def _scan_xy(pose, noise=0.01, seed=0):
    r, _ = cast_rays(pose[:2], np.c_[np.cos(pose[2] + ANG), np.sin(pose[2] + ANG)], A1, A2, max_range=16)
    r = r + np.random.default_rng(seed).normal(0, noise, len(r))
    ok = np.isfinite(r)
    return np.c_[r[ok] * np.cos(ANG[ok]), r[ok] * np.sin(ANG[ok])][::3]  # 60 beams, as nav2's max_beams


@pytest.mark.parametrize("pose", [(2.2, 1.3, 0.4), (6.5, 4.1, -2.6), (1.0, 4.8, -1.2)])
def test_alignment_finds_the_pose_inside_a_5m_prior(pose):
    """From a prior 5 m / 10° wide whose centre is 2–3 m and 8° off, the search lands within 0.1 m and 1.5° of
    the truth (measured: within 0.03 m / 0.5°); the prior's centre scores clearly worse."""
    pose = np.array(pose)
    field = LikelihoodField.from_segments(A1, A2, PARAMS)
    xy = _scan_xy(pose)
    c = pose + np.array([1.8, -1.6, np.deg2rad(8.0)])
    box_ = (c[0] - 5.0, c[1] - 5.0, c[0] + 5.0, c[1] + 5.0)
    a = align_scan(field, xy, box_, c[2], np.deg2rad(10.0))
    assert np.hypot(*(a.pose[:2] - pose[:2])) < 0.1
    assert abs(np.rad2deg(a.pose[2] - pose[2])) < 1.5
    at_centre = field.log_likelihood(c[None], xy)[0] / len(xy)
    assert a.mean_log_likelihood > at_centre + 0.5
    with pytest.raises(ValueError, match="no beams"):
        align_scan(field, np.zeros((0, 2)), box_, c[2], 0.1)


def test_log_defaults_of_the_ekf():
    """The logs declare the odometry's own noise (α1 as AMCL's), 2D-laser corner thresholds, corner σ without
    the map bound and the aligned start; the rest of the section keeps its defaults (the GNSS-like prior stays
    a source)."""
    ekf = REFERENCE_RUN_DEFAULTS["ekf"]
    motion = tuple(ekf["motion"][k] for k in ("alpha1", "alpha2", "alpha3", "alpha4"))
    assert motion[1:] == tuple(DatasetConfig().odometry_noise)[1:]
    assert motion[0] == REFERENCE_RUN_DEFAULTS["amcl"]["motion"]["alpha1"]
    assert ekf["init_align"] is True and ekf["map_bounds_in_corner_sigma"] is False
    cfg = build_config({"ekf": ekf})
    assert cfg.ekf.use_gnss and cfg.ekf.gate_chi2 == build_config({}).ekf.gate_chi2
    # beyond the paper, the logs' LiDAR corrections: wall lines, association at the scan-matched pose, that pose
    # as a measurement, the full-circle recovery; the outdoor / indoor defaults keep the paper's corner EKF
    assert cfg.ekf.use_lines and cfg.ekf.association_align and cfg.ekf.scan_match == "always"
    assert cfg.ekf.association_recovery_ll > 0 and cfg.ekf.scan_match_poor_fit_ll > 0 and cfg.ekf.scan_match_in_prior
    paper = build_config({}).ekf
    assert not (paper.use_lines or paper.association_align) and paper.scan_match == "off"
    assert paper.scan_match_poor_fit_ll == 0 and not paper.scan_match_in_prior


def _filters_world():
    """The fabricated street world of the EKF tests (tests/data/filters_world.py)."""
    spec = importlib.util.spec_from_file_location(
        "filters_world", Path(__file__).parent / "data" / "filters_world.py"
    )
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_corner_sigma_without_the_map_bound_and_the_lidar_only_switch():
    W = _filters_world()
    bmap = W.make_map(pos_bound_m=1.0, angle_bound_deg=2.0)
    with_bound = corner_observer_from_map(bmap, W.ORIGIN, build_config({}).ekf)
    cfg = build_config({"ekf": {"map_bounds_in_corner_sigma": False, "use_gnss": False}})
    without = corner_observer_from_map(bmap, W.ORIGIN, cfg.ekf)
    assert bmap.facades.pos_bound_m > 0 and with_bound.sigma_pos > without.sigma_pos
    assert without.sigma_pos == pytest.approx(cfg.ekf.corner_sigma_m)
    assert without.sigma_beta == pytest.approx(np.deg2rad(cfg.ekf.corner_orientation_sigma_deg))
    lidar_only = EKFLocalizer(W.make_context(bmap, cfg), np.random.default_rng(0))
    assert lidar_only.make_pose_sources(W.ORIGIN) == []
    gnss = EKFLocalizer(W.make_context(bmap), np.random.default_rng(0)).make_pose_sources(W.ORIGIN)
    assert len(gnss) == 1 and isinstance(gnss[0], GnssPoseSource)


def _log_errors(real_data, log, overrides=None, seed=0, stop=None, frames=None):
    """Per-frame translation errors (m) of the ekf on a corrected log with its defaults (+ ``overrides``), over
    ``frames`` (START, STOP) as ``hybridloc run --frames`` (default all), then the first ``stop`` of them."""
    from hybridloc_cli.evaluation.runner import method_seed, prepare

    cfg = load_config(None, {"seed": seed, **(overrides or {})})
    inp = prepare(real_data / "radish_carmen_corrected_logs" / f"{log}-corrected.log.gz", cfg, methods=["ekf"],
                  frames=frames)
    loc = EKFLocalizer(inp.context, method_seed(seed, "ekf"))
    err = []
    for i in inp.frames[:stop]:
        f = inp.dataset[i]
        e = loc.process(f)
        err.append(np.hypot(e.x - f.truth.x, e.y - f.truth.y))
    return np.asarray(err)


def _fr101(real_data, overrides=None):
    return _log_errors(real_data, "freiburg-101", overrides)


@pytest.mark.slow
def test_ekf_on_freiburg_101_with_the_log_defaults(real_data):
    """freiburg-101, seed 0: RMSE 1.02 m with the car defaults, 0.42 m with the log's (measured); the aligned
    start is within 0.3 m at scan 0, the prior's centre 3.4 m off."""
    err = _fr101(real_data)
    assert np.sqrt(np.mean(err**2)) < 0.5 and err[0] < 0.3
    unaligned = _fr101(real_data, {"ekf.init_align": False})
    assert unaligned[0] > 1.0


#: the LiDAR configuration on the logs: odometry + the LiDAR's corrections, no prior as a pose source
LIDAR_ONLY = {"ekf.use_gnss": False}


@pytest.mark.slow
def test_the_scan_matched_pose_measurement_holds_the_corridors_of_orebro(real_data):
    """Orebro, seed 0, LiDAR only: scans up to 3.3 m apart along corridors, where lines and corners fix only the
    lateral position. With the aligned pose as a measurement in every frame (``scan_match: always``) RMSE 0.084 m
    (measured); only where no feature matched (``fallback``) 0.52 m (2.09 m with a fixed ±0.3 m covariance
    window); associating at the prediction with no scan matching at all, lost (38.8 m)."""
    err = _log_errors(real_data, "orebro", LIDAR_ONLY)
    rmse = np.sqrt(np.mean(err**2))
    assert rmse < 0.15
    fallback = _log_errors(real_data, "orebro", {**LIDAR_ONLY, "ekf.scan_match": "fallback"})
    assert np.sqrt(np.mean(fallback**2)) > 3 * rmse


@pytest.mark.slow
def test_the_full_circle_recovery_after_an_in_place_turn_on_intel(real_data):
    """Intel, seed 1, LiDAR only: at scan 194 an in-place turn leaves the prediction's heading 60° off (2σ of
    the odometry model) — outside the ±45° association search. The full-circle search, taken when the fit is
    much worse than the recent ones, brings the filter back (measured: up to 4.6 m off at scans 196–210, within
    0.16 m from scan 217); without it the filter is lost (1.8–7.7 m over scans 220–229)."""
    err = _log_errors(real_data, "intel", LIDAR_ONLY, seed=1, stop=230)
    assert err[220:230].max() < 0.3
    lost = _log_errors(real_data, "intel", {**LIDAR_ONLY, "ekf.association_recovery_ll": 0.0}, seed=1, stop=230)
    assert lost[220:230].min() > 1.0


@pytest.mark.slow
def test_the_scan_match_window_follows_the_prediction_in_the_infinite_corridor(real_data):
    """Infinite corridor, seed 1 (the logs' defaults): a fixed ±0.3 m covariance window bounds the direction
    along the corridor at the window's own variance, which the filter takes for a measurement — from scan 643
    the error grows by 0.5 m per 1 m step (median 6.6 m over scans 650–700, measured); with the window as wide as
    3σ of the prediction the median there is 0.11 m."""
    # the scan match outside the prior (rejected by default since session 36) also stops that drift: off here
    alone = {"ekf.scan_match_in_prior": False}
    err = _log_errors(real_data, "infinite-corridor", alone, seed=1, stop=700)
    assert np.median(err[650:700]) < 0.3
    fixed = _log_errors(real_data, "infinite-corridor", {**alone, "ekf.scan_match_window_sigmas": 0.0}, seed=1,
                        stop=700)
    assert np.median(fixed[650:700]) > 2.0


@pytest.mark.slow
def test_a_scan_the_map_does_not_explain_gives_no_pose_measurement_on_freiburg_campus(real_data):
    """freiburg-campus, seed 0, scans 480–620: at scans 516–527 the scans fit the grid badly even at the reference
    (−2.0 … −2.8 nats per beam with AMCL's beam model; the other logs' 5 % quantile is −0.9 … −1.6): most returns
    lie beyond 16 m and those within end metres from any wall of the grid. Their best fit near the prediction
    is then no evidence of the pose; taken as a measurement (``ekf.scan_match_poor_fit_ll: 0``) it turned the
    heading by 16–65° over scans 521–527 and the filter was lost (RMSE 14.0 m over these scans, measured); with
    the scan-match skipped where the fit is 0.5 nats per beam worse than the recent median (the logs' default)
    0.24 m."""
    # (the scan match outside the prior, rejected by default too, holds this stretch by itself: off here)
    alone = {"ekf.scan_match_in_prior": False}
    err = _log_errors(real_data, "freiburg-campus", alone, frames=(480, 620))
    assert np.sqrt(np.mean(err**2)) < 0.5
    taken = _log_errors(real_data, "freiburg-campus", {**alone, "ekf.scan_match_poor_fit_ll": 0.0}, frames=(480, 620))
    assert np.sqrt(np.mean(taken**2)) > 5.0
    assert np.sqrt(np.mean(_log_errors(real_data, "freiburg-campus", frames=(480, 620)) ** 2)) < 0.5
    # without the prior as a source the scan match is kept: Intel seed 0, LiDAR only, scan 249 (an in-place turn
    # whose odometry is 30° off) fits badly near the prediction, yet its fit turns the heading back; skipped, the
    # filter was lost from there (0.39 m at scan 249, 1.8 m at 253, 4.9 m at 258; 0.882 m RMSE over the log; kept:
    # at most 0.31 m over scans 245–300, 0.085 m RMSE over the log)
    lidar = _log_errors(real_data, "intel", LIDAR_ONLY, stop=300)
    assert lidar[245:300].max() < 1.0


@pytest.mark.slow
def test_a_scan_match_outside_the_prior_is_rejected_on_intel(real_data):
    """Intel, seed 1 (the logs' defaults): in-place turns at scans 770–778 leave the heading far off, and at scan
    777 a heading 91° off fits the walls of this rectilinear building; its scan match kept the filter there (lost:
    1.0 m at scan 778, 3.1–5.1 m over scans 780–790, 2.75 m RMSE over the log, measured). The prior bounds the
    heading to ±10°, so that fit cannot be the pose; rejected, the filter is 0.9 m off at scan 777 and back
    within 0.43 m from scan 779 (0.085 m RMSE over the log)."""
    err = _log_errors(real_data, "intel", seed=1, stop=800)
    assert err[780:800].max() < 0.5 and np.sqrt(np.mean(err**2)) < 0.15
    kept = _log_errors(real_data, "intel", {"ekf.scan_match_in_prior": False}, seed=1, stop=800)
    assert kept[780:800].min() > 2.0
