"""Scenario directories: scenario.yaml validation, truth.csv vs the OXTS-derived LiDAR truth, priors.csv."""

from __future__ import annotations

import numpy as np
import pytest
import yaml
from test_datasets_fixtures import T_VELO_IMU, independent_lidar_truth, oxts_rows, write_kitti_raw

from hybridloc_cli.config import build_config
from hybridloc_cli.datasets import dataset_crs, detect, open_dataset
from hybridloc_cli.datasets.priors import gnss_priors, write_priors
from hybridloc_cli.errors import DatasetError, PriorError
from hybridloc_cli.types import Pose2, wrap_angle

MAP_CRS = "EPSG:32632"
SPEC = {
    "format": "hybridloc-scenario",
    "version": 1,
    "drive": "2011_09_26/2011_09_26_drive_0001_sync",
    "map": "map.osm",
    "map_crs": MAP_CRS,
    "map_error": {"model": "osm", "pos_bound_m": 1.8, "angle_bound_deg": 4.5},
    "sensor": "hdl64",
    "sensor_bounds": {"range_bound_m": 0.05, "azimuth_bound_deg": 0.1, "elevation_bound_deg": 0.1},
    "prior_bounds": {"pos_radius_m": 5.0, "yaw_radius_deg": 10.0},
    "priors": "priors.csv",
    "truth": "truth.csv",
    "seed": 0,
    "frames": 3,
    "simulation": {"speed_range": [5, 12], "noise_fraction": 0.8},
}


def _write_truth(path, truth, t, frames=None):
    lines = ["frame,timestamp_s,easting_m,northing_m,yaw_rad,lat,lon,alt_m"]
    for i in frames if frames is not None else range(len(truth)):
        lines.append(",".join([str(i)] + [repr(float(v)) for v in (t[i], *truth[i])]))
    path.write_text("\n".join(lines) + "\n")


@pytest.fixture
def scenario(tmp_path):
    """A 3-frame scenario: KITTI raw drive with known OXTS, truth.csv by independent geodesy, priors.csv."""
    sc = tmp_path / "sc"
    rows, t = oxts_rows(3, roll=0.01, pitch=0.02, w=0.4)
    write_kitti_raw(sc, rows, t)
    truth = independent_lidar_truth(rows, T_VELO_IMU, MAP_CRS)
    _write_truth(sc / "truth.csv", truth, t)
    poses = [Pose2(*r[:3]) for r in truth]
    write_priors(
        sc / "priors.csv",
        gnss_priors(poses, t, MAP_CRS, 5.0, np.deg2rad(10), np.random.default_rng(9)),
        MAP_CRS,
    )
    (sc / "map.osm").write_text("<?xml version='1.0' encoding='UTF-8'?>\n<osm version='0.6'></osm>\n")
    (sc / "scenario.yaml").write_text(yaml.safe_dump(SPEC, sort_keys=False))
    return sc, truth, t


def _spec(sc, **changes):
    data = yaml.safe_load((sc / "scenario.yaml").read_text())
    for key, value in changes.items():
        cur = data
        *head, last = key.split(".")
        for h in head:
            cur = cur[h]
        if value is KeyError:
            del cur[last]
        else:
            cur[last] = value
    (sc / "scenario.yaml").write_text(yaml.safe_dump(data, sort_keys=False))


def _open(sc, crs=MAP_CRS, **cfg):
    return open_dataset(detect(sc), build_config(cfg), crs, np.random.default_rng(0))


def test_detect_fills_the_info_from_scenario_yaml(scenario):
    sc, _, _ = scenario
    info = detect(sc)
    assert info.kind == "scenario"
    assert info.map_path == (sc / "map.osm").resolve()
    assert info.map_bounds == (1.8, 4.5)
    assert info.sensor == "hdl64"
    assert info.priors_path == (sc / "priors.csv").resolve()
    assert info.extra["sensor_bounds"]["range_bound_m"] == 0.05
    assert info.extra["prior_bounds"] == {"pos_radius_m": 5.0, "yaw_radius_deg": 10.0}
    assert dataset_crs(info, build_config({})) == MAP_CRS
    assert detect(sc / "scenario.yaml").path == sc  # the YAML itself names the directory


def test_oxts_truth_agrees_with_truth_csv(scenario, caplog):
    sc, truth, _ = scenario
    with caplog.at_level("WARNING"):
        ds = _open(sc)
    assert not [r for r in caplog.records if "disagree" in r.message]
    assert ds.provides == frozenset({"scan", "prior", "truth", "odometry"})
    oxts = ds.oxts_track
    assert np.abs(oxts.x - truth[:, 0]).max() < 1e-5 and np.abs(oxts.y - truth[:, 1]).max() < 1e-5
    assert np.abs(wrap_angle(oxts.yaw - truth[:, 2])).max() < 1e-7
    for i in range(3):
        f = ds[i]
        # the scenario's truth is truth.csv, exactly
        assert (f.truth.x, f.truth.y, f.truth.yaw) == (truth[i, 0], truth[i, 1], wrap_angle(truth[i, 2]))
        assert np.hypot(f.prior.x - f.truth.x, f.prior.y - f.truth.y) <= f.prior.pos_radius_m
        assert abs(wrap_angle(f.prior.yaw - f.truth.yaw)) <= f.prior.yaw_radius_rad
        assert len(f.scan) == 50 + i
    assert ds[1].odometry is not None and ds[0].odometry is None


def test_truth_csv_off_by_5_cm_is_reported(scenario, caplog):
    sc, truth, t = scenario
    bad = truth.copy()
    bad[2, 0] += 0.05
    _write_truth(sc / "truth.csv", bad, t)
    with caplog.at_level("WARNING"):
        _open(sc)
    msgs = [r.message for r in caplog.records if "disagree" in r.message]
    assert len(msgs) == 1 and "0.050 m" in msgs[0] and "frame 2" in msgs[0]


def test_another_crs_reprojects_the_truth(scenario):
    sc, truth, _ = scenario
    a = _open(sc)
    b = _open(sc, crs="EPSG:25832")  # ETRS89 / UTM 32N: same zone, other datum realisation (< 1 m)
    assert abs(b[0].truth.x - a[0].truth.x) < 1.0
    assert wrap_angle(b[0].truth.yaw - a[0].truth.yaw) == pytest.approx(0.0, abs=1e-6)
    assert np.hypot(b.oxts_track.x - b.track.x, b.oxts_track.y - b.track.y).max() < 1e-4


@pytest.mark.parametrize(
    ("change", "key"),
    [
        ({"truth": KeyError}, "truth"),
        ({"map_error.pos_bound_m": "1.8 m"}, "map_error.pos_bound_m"),
        ({"frames": 3.5}, "frames"),
        ({"seed": "0"}, "seed"),
        ({"format": "kitti"}, "format"),
        ({"version": 2}, "version"),
        ({"sensor_bounds.range_bound_m": -1.0}, "sensor_bounds.range_bound_m"),
        ({"prior_bounds": [5, 10]}, "prior_bounds"),
        ({"sensor": "velodyne"}, "sensor"),
        ({"map_crs": "EPSG:99999999"}, "map_crs"),
        ({"map": "missing.osm"}, "map"),
        ({"map_error.colour": "red"}, "map_error.colour"),
    ],
)
def test_bad_scenario_yaml_names_the_file_and_key(scenario, change, key):
    sc, _, _ = scenario
    _spec(sc, **change)
    with pytest.raises(DatasetError) as e:
        detect(sc)
    msg = str(e.value)
    assert "\n" not in msg and "scenario.yaml" in msg and repr(key) in msg


def test_unknown_top_level_key_is_a_warning(scenario, caplog):
    sc, _, _ = scenario
    _spec(sc, notes="hand-made")
    with caplog.at_level("WARNING"):
        detect(sc)
    assert any("unknown key 'notes'" in r.message for r in caplog.records)


def test_frames_and_truth_rows_must_match_the_drive(scenario):
    sc, truth, t = scenario
    _spec(sc, frames=4)
    with pytest.raises(DatasetError, match="'frames' is 4 but the drive has 3 frames"):
        _open(sc)
    _spec(sc, frames=3)
    _write_truth(sc / "truth.csv", truth, t, frames=[0, 2])
    with pytest.raises(DatasetError, match="truth.csv: no truth for frame 1"):
        _open(sc)
    (sc / "truth.csv").write_text("frame,timestamp_s,easting_m\n0,0.0,1.0\n")
    with pytest.raises(DatasetError, match="missing column\\(s\\) northing_m"):
        _open(sc)


def test_priors_csv_missing_a_frame(scenario):
    sc, _, _ = scenario
    lines = (sc / "priors.csv").read_text().splitlines()
    (sc / "priors.csv").write_text("\n".join(lines[:2] + lines[3:]) + "\n")  # drop frame 1
    with pytest.raises(PriorError, match="no prior for frame 1"):
        _open(sc)
    # …unless the requested frames avoid it
    ds = _open(sc, frames="2:3")
    assert ds[2].prior.frame == 2
    with pytest.raises(PriorError, match="priors.csv: no prior for frame 1"):
        ds[1]


def test_a_config_priors_file_overrides_the_scenarios(scenario, tmp_path):
    sc, truth, t = scenario
    poses = [Pose2(*r[:3]) for r in truth]
    other = write_priors(
        tmp_path / "other.csv", gnss_priors(poses, t, MAP_CRS, 2.0, 0.05, np.random.default_rng(1)), MAP_CRS
    )
    ds = _open(sc, prior={"path": str(other)})
    assert ds[0].prior.pos_radius_m == pytest.approx(2.0, rel=1e-3)
