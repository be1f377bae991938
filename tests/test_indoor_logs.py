"""2D laser logs as datasets: CARMEN FLASER / ROBOTLASER1, the Killian g2o zip, the Wean logs; beam counts and
conventions their PROVENANCE states; derived odometry and priors; detection through the dataset registry."""

from __future__ import annotations

import gzip

import numpy as np
import pytest

from hybridloc_cli.config import RunConfig, build_config
from hybridloc_cli.datasets import detect, open_dataset
from hybridloc_cli.datasets.carmen import (
    noisy_odometry,
    open_laser_log,
    random_prior,
    read_laser_log,
    relative_motion,
    sniff_log,
)
from hybridloc_cli.errors import DatasetError

# (path under the data root, kind, format, scans, beams) as the PROVENANCE files state them
LOGS = [
    ("radish_carmen_corrected_logs/intel-corrected.log.gz", "carmen", "carmen-flaser", 910, 180),
    ("radish_carmen_corrected_logs/freiburg-079-corrected.log.gz", "carmen", "carmen-flaser", 4791, 360),
    ("radish_carmen_corrected_logs/csail-corrected.log.gz", "carmen", "carmen-flaser", 406, 361),
    ("radish_carmen_corrected_logs/orebro-corrected.log.gz", "carmen", "carmen-flaser", 237, 181),
    ("radish_carmen_corrected_logs/infinite-corridor-corrected.log.gz", "carmen", "carmen-flaser", 1941, 180),
    ("freiburg_robot_mapping_exercise_data/csail.log", "carmen", "carmen-robotlaser1", 686, 361),
    ("mit_killian_court_g2o/killian.g2o.zip", "g2o-laser", "g2o-robotlaser1", 3873, 180),
    ("cmu_wean_hall_mcl/robotdata1.log.gz", "wean", "wean", 713, 180),
]


@pytest.mark.parametrize("rel,kind,fmt,scans,beams", LOGS, ids=[r[0].split("/")[-1] for r in LOGS])
def test_real_logs_load_with_their_beam_counts(real_data, rel, kind, fmt, scans, beams):
    path = real_data / rel
    assert sniff_log(path) == kind
    log = read_laser_log(path)
    assert log.format == fmt and len(log) == scans and log.beams == beams
    # 180° centred on the heading, right to left (counter-clockwise)
    assert np.rad2deg(log.angles[0]) == pytest.approx(-90.0, abs=1e-3)
    assert np.rad2deg(log.angles[-1]) == pytest.approx(90.0, abs=1.01)
    assert np.all(np.diff(log.angles) > 0)
    # saturated readings are no-returns, the rest are plausible indoor ranges
    finite = log.ranges[np.isfinite(log.ranges)]
    assert finite.min() > 0 and finite.max() < log.max_range_m - 0.1
    assert np.isfinite(log.ranges).mean() > 0.7
    assert log.pose_kind == ("odometry" if kind == "wean" else "reference")


def test_wean_units_and_laser_offset(real_data):
    log = read_laser_log(real_data / "cmu_wean_hall_mcl" / "robotdata1.log.gz")
    with gzip.open(real_data / "cmu_wean_hall_mcl" / "robotdata1.log.gz", "rt") as fh:
        first = next(ln for ln in fh if ln.startswith("L ")).split()
    # laser pose (xl, yl, thetal) in metres; ranges cm → m
    assert log.poses[0] == pytest.approx([float(first[4]) / 100, float(first[5]) / 100, float(first[6])])
    assert log.ranges[0, 0] == pytest.approx(float(first[7]) / 100)
    assert log.laser_offset == (0.25, 0.0, 0.0)


def test_dataset_frames_reference_truth_odometry_and_prior(real_data):
    path = real_data / "radish_carmen_corrected_logs" / "intel-corrected.log.gz"
    info = detect(path)
    assert info.kind == "carmen" and info.extra["truth"] == "slam-reference" and info.extra["crs"] == "local"
    cfg = RunConfig()
    ds = open_dataset(info, cfg, "local", np.random.default_rng(0))
    assert len(ds) == 910 and {"scan", "truth", "prior", "odometry"} <= ds.provides
    f0, f5 = ds[0], ds[5]
    assert f0.odometry is None and f5.odometry is not None
    assert f5.scan.ranges.shape == (180,) and f5.scan.points.shape[1] == 3
    assert np.all(f5.scan.points[:, 2] == 0)
    # the same seed gives the same frame, whatever the reading order
    again = open_dataset(info, cfg, "local", np.random.default_rng(99))[5]
    assert np.array_equal(again.odometry.delta, f5.odometry.delta) and again.prior == f5.prior
    # the odometry is the reference motion plus noise; the prior respects its bounds
    ref = relative_motion(ds.log.poses[4], ds.log.poses[5])
    assert np.hypot(*(f5.odometry.delta[:2] - ref[:2])) < 0.3
    assert not np.allclose(f5.odometry.delta, ref)
    for f in (ds[i] for i in range(0, 910, 91)):
        assert np.hypot(f.prior.x - f.truth.x, f.prior.y - f.truth.y) <= cfg.prior.pos_radius_m + 1e-9
        d = (f.prior.yaw - f.truth.yaw + np.pi) % (2 * np.pi) - np.pi
        assert abs(d) <= np.deg2rad(cfg.prior.yaw_radius_deg) + 1e-9
    # the profile follows the laser's geometry
    assert info.extra["sensor_bounds"]["azimuth_step_deg"] == pytest.approx(1.0)


def test_noise_free_odometry_is_the_reference_motion(real_data):
    path = real_data / "freiburg_robot_mapping_exercise_data" / "csail.log"
    cfg = build_config({"dataset": {"odometry_noise": [0.0, 0.0, 0.0, 0.0]}})
    ds = open_laser_log(path, cfg)
    ref = relative_motion(ds.log.poses[9], ds.log.poses[10])
    assert ds[10].odometry.delta == pytest.approx(ref, abs=1e-9)


def test_wean_log_has_raw_odometry_no_truth(real_data):
    info = detect(real_data / "cmu_wean_hall_mcl" / "robotdata1.log.gz")
    assert info.kind == "wean" and info.map_path.name == "wean.dat.gz" and info.extra["truth"] == "none"
    ds = open_dataset(info, RunConfig(), "local", np.random.default_rng(0))
    assert ds.provides == frozenset({"scan", "odometry"})
    f = ds[3]
    assert f.truth is None and f.prior is None
    assert f.odometry.delta == pytest.approx(relative_motion(ds.log.poses[2], ds.log.poses[3]))


def test_noisy_odometry_statistics():
    rng = np.random.default_rng(0)
    delta = np.array([0.5, 0.0, 0.1])
    d = np.array([noisy_odometry(delta, (0.0, 0.0, 0.04, 0.0), rng) for _ in range(4000)])
    # translation variance α3·trans² → σ = 0.2 · 0.5 m
    assert np.std(np.hypot(d[:, 0], d[:, 1])) == pytest.approx(0.1, rel=0.1)
    assert np.mean(d[:, 2]) == pytest.approx(0.1, abs=1e-9)  # no rotation noise asked
    p = np.array([random_prior(np.zeros(3), 2.0, 0.1, rng) for _ in range(2000)])
    assert np.hypot(p[:, 0], p[:, 1]).max() <= 2.0 and np.abs(p[:, 2]).max() <= 0.1


def test_malformed_logs_are_named(tmp_path):
    p = tmp_path / "bad.log"
    p.write_text("FLASER 3 1.0 2.0\n")
    with pytest.raises(DatasetError, match="line 1: malformed FLASER"):
        read_laser_log(p)
    q = tmp_path / "mixed.log"
    q.write_text("FLASER 2 1.0 2.0 0 0 0 0 0 0 1.0 host 1.0\nFLASER 3 1.0 2.0 3.0 0 0 0 0 0 0 2.0 host 2.0\n")
    with pytest.raises(DatasetError, match="different beam counts"):
        read_laser_log(q)
    r = tmp_path / "none.log"
    r.write_text("hello world\n")
    assert sniff_log(r) is None
    with pytest.raises(DatasetError, match="not a 2D laser log"):
        read_laser_log(r)


def test_map_built_from_reference_poses(real_data):
    ds = open_laser_log(real_data / "radish_carmen_corrected_logs" / "intel-corrected.log.gz")
    g = ds.occupancy
    assert g.format == "log-reference" and g.resolution_m == 0.05
    # the Intel lab is ~ 30 m × 30 m; its walls are crisp: most scan end points fall on wall cells
    assert 25 < g.width_m < 50 and 25 < g.height_m < 50
    f = ds[100]
    c, s = np.cos(f.truth.yaw), np.sin(f.truth.yaw)
    pts = f.scan.points[:, :2] @ np.array([[c, s], [-s, c]]) + [f.truth.x, f.truth.y]
    d = g.distance_to_walls()[g.world_to_cell(pts)]
    assert np.median(d) < 0.06
