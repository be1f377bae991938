"""KITTI raw loader and dataset detection: truth, odometry, laziness, bad input."""

from __future__ import annotations

import datetime as dt

import numpy as np
import pykitti.utils
import pytest
from pyproj import Transformer
from test_datasets_fixtures import (
    START,
    T_VELO_IMU,
    independent_lidar_truth,
    oxts_rows,
    write_kitti_raw,
)

from hybridloc_cli.config import build_config
from hybridloc_cli.datasets import dataset_crs, detect, kitti, open_dataset
from hybridloc_cli.errors import DatasetError
from hybridloc_cli.geometry import se2
from hybridloc_cli.maps.projection import meridian_convergence
from hybridloc_cli.types import wrap_angle

CRS = "EPSG:32632"


def _open(drive, **cfg):
    info = detect(drive)
    return open_dataset(info, build_config(cfg), CRS, np.random.default_rng(0))


@pytest.fixture
def drive(tmp_path):
    rows, t = oxts_rows(3, roll=0.02, pitch=-0.03)
    return write_kitti_raw(tmp_path, rows, t), rows, t


def test_detect_kitti_raw_from_its_layout(drive):
    d, _, _ = drive
    info = detect(d)
    assert info.kind == "kitti-raw"
    assert info.extra["date"] == "2011_09_26" and info.extra["drive"] == "0001"
    assert info.extra["base"] == d.parent.parent
    assert dataset_crs(info, build_config({})) == "EPSG:32632" == info.extra["crs"]


def test_raw_truth_is_the_lidar_pose_by_independent_geodesy(drive):
    d, rows, _ = drive
    ds = _open(d)
    want = independent_lidar_truth(rows, T_VELO_IMU, CRS)
    for i in range(3):
        f = ds[i]
        assert f.truth.x == pytest.approx(want[i, 0], abs=1e-5)
        assert f.truth.y == pytest.approx(want[i, 1], abs=1e-5)
        assert wrap_angle(f.truth.yaw - want[i, 2]) == pytest.approx(0.0, abs=1e-7)
        assert f.extras["truth_lat"] == pytest.approx(want[i, 3], abs=1e-8)
        assert f.extras["truth_alt_m"] == pytest.approx(want[i, 5], abs=1e-6)
    # the lever arm matters: the IMU is ~0.87 m from the LiDAR horizontally (less when tilted)
    imu_x, imu_y = Transformer.from_crs("EPSG:4326", CRS, always_xy=True).transform(rows[0, 1], rows[0, 0])
    assert np.hypot(ds[0].truth.x - imu_x, ds[0].truth.y - imu_y) == pytest.approx(0.87, abs=0.05)


def test_oxts_rotation_is_pykittis():
    rpy = np.array([[0.1, -0.2, 1.3], [-0.05, 0.03, -2.9]])
    R = kitti.oxts_rotation(rpy[:, 0], rpy[:, 1], rpy[:, 2])
    for k, (r, p, y) in enumerate(rpy):
        want = pykitti.utils.rotz(y) @ pykitti.utils.roty(p) @ pykitti.utils.rotx(r)
        assert np.allclose(R[k], want, atol=1e-12)


def test_meridian_convergence_matches_pyproj_grid_north():
    # direction of a 10 m step to true north, measured in the grid by projecting it with pyproj
    lat, lon = 48.98, 8.39
    tf = Transformer.from_crs("EPSG:4326", CRS, always_xy=True)
    x0, y0 = tf.transform(lon, lat)
    x1, y1 = tf.transform(lon, lat + 10.0 / 111_200.0)
    measured = np.arctan2(-(x1 - x0), y1 - y0)  # CCW from grid north
    assert float(meridian_convergence(CRS, lat, lon)) == pytest.approx(measured, abs=1e-6)
    assert np.rad2deg(measured) == pytest.approx(-0.46, abs=0.005)


def test_heading_east_at_karlsruhe_is_grid_yaw_minus_046_deg(tmp_path):
    rows, t = oxts_rows(2, lat0=48.98, lon0=8.39, yaw0=0.0, w=0.0)
    T = np.eye(4)
    T[:3, 3] = [-0.8, 0.3, -0.8]  # lever arm only, no rotation: LiDAR heading = IMU heading
    ds = _open(write_kitti_raw(tmp_path, rows, t, T_velo_imu=T))
    assert np.rad2deg(ds[0].truth.yaw) == pytest.approx(-0.4602, abs=5e-4)


def test_raw_odometry_is_the_lidar_motion(tmp_path):
    # constant-twist drive: OXTS velocities are exact, so the odometry must equal the truth's relative motion
    rows, t = oxts_rows(4, v=10.0, w=0.3)
    ds = _open(write_kitti_raw(tmp_path, rows, t))
    truth = np.array([[f.truth.x, f.truth.y, f.truth.yaw] for f in ds])
    rel = se2.between(truth[:-1], truth[1:])
    odo = np.array([ds[i].odometry.delta for i in range(1, 4)])
    assert ds[0].odometry is None
    # grid metres are k ≈ 0.9996 ground metres: 0.4 mm per 1 m step
    assert np.abs(odo[:, :2] - rel[:, :2]).max() < 1e-3
    assert np.abs(wrap_angle(odo[:, 2] - rel[:, 2])).max() < 1e-5
    o = ds[2].odometry
    assert (
        o.dt_s == pytest.approx(0.1, abs=1e-6) and o.vf == pytest.approx(10.0) and o.wu == pytest.approx(0.3)
    )
    # the lever arm is used: the IMU's own motion differs from the LiDAR's during a turn
    imu_dy = 10.0 / 0.3 * (1.0 - np.cos(0.03))  # the IMU's own lateral motion over one step
    assert odo[0, 1] - imu_dy == pytest.approx(0.81 * 0.03, abs=2e-3)


def test_raw_scans_and_provides(drive):
    d, _, _ = drive
    ds = _open(d)
    assert len(ds) == 3
    assert ds.provides == frozenset({"scan", "prior", "truth", "odometry"})
    f = ds[2]
    raw = np.fromfile(d / "velodyne_points" / "data" / "0000000002.bin", dtype="<f4").reshape(-1, 4)
    assert f.scan.points.dtype == np.float64 and f.scan.points.shape == (52, 3)
    assert np.array_equal(f.scan.points, raw[:, :3].astype(np.float64))
    assert np.array_equal(f.scan.intensity, raw[:, 3].astype(np.float64))
    # POSIX seconds of the timestamps.txt strings read as UTC (DESIGN §3), not seconds since frame 0
    t2 = (START.replace(tzinfo=dt.UTC) + dt.timedelta(seconds=0.2)).timestamp()
    assert f.timestamp_s == pytest.approx(t2, abs=1e-6) and f.scan.timestamp_s == f.timestamp_s
    assert ds.clock == "posix"
    assert f.extras["oxts"]["yaw"] == pytest.approx(0.34)


def test_raw_gnss_priors_contain_the_truth_and_are_seeded(drive):
    d, _, _ = drive
    a, b = _open(d), _open(d)
    for i in range(3):
        p, tr = a[i].prior, a[i].truth
        assert np.hypot(p.x - tr.x, p.y - tr.y) <= 0.98 * p.pos_radius_m
        assert abs(wrap_angle(p.yaw - tr.yaw)) <= 0.98 * p.yaw_radius_rad
        assert p == b[i].prior
    c = open_dataset(detect(d), build_config({}), CRS, np.random.default_rng(1))
    assert c[0].prior != a[0].prior


def test_opening_reads_no_scan(drive, monkeypatch):
    d, _, _ = drive
    calls = []
    real = kitti.read_velodyne
    monkeypatch.setattr(kitti, "read_velodyne", lambda p, t: calls.append(p) or real(p, t))
    ds = _open(d)
    assert calls == []
    ds[1]
    assert [p.name for p in calls] == ["0000000001.bin"]


def test_bin_size_not_multiple_of_16(drive):
    d, _, _ = drive
    bad = d / "velodyne_points" / "data" / "0000000001.bin"
    bad.write_bytes(b"\0" * 17)
    ds = _open(d)
    ds[0]
    with pytest.raises(DatasetError, match=r"0000000001\.bin: 17 bytes is not a multiple of 16"):
        ds[1]


def test_frame_out_of_range(drive):
    ds = _open(drive[0])
    for bad in (3, -1, "1"):
        with pytest.raises(DatasetError, match="out of range"):
            ds[bad]


def test_missing_calibration_is_named(drive):
    d, _, _ = drive
    (d.parent / "calib_cam_to_cam.txt").unlink()
    with pytest.raises(DatasetError, match="calib_cam_to_cam.txt"):
        detect(d)


def test_bad_oxts_file_is_named(drive):
    d, _, _ = drive
    f = d / "oxts" / "data" / "0000000001.txt"
    f.write_text(" ".join(f.read_text().split()[:29]) + "\n")
    with pytest.raises(DatasetError, match=r"0000000001\.txt: 29 OXTS fields, expected 30"):
        _open(d)


def test_count_mismatch(drive):
    d, _, _ = drive
    (d / "velodyne_points" / "data" / "0000000002.bin").unlink()
    with pytest.raises(DatasetError, match="2 scans but 3 OXTS files"):
        _open(d)


def test_drive_outside_its_date_directory(tmp_path, drive):
    d, _, _ = drive
    moved = tmp_path / "elsewhere" / d.name
    moved.parent.mkdir()
    d.rename(moved)
    with pytest.raises(DatasetError, match="date directory 2011_09_26/"):
        detect(moved)


def test_unknown_layout_says_what_was_looked_for(tmp_path):
    (tmp_path / "notes.txt").write_text("hello\n")
    with pytest.raises(DatasetError) as e:
        detect(tmp_path)
    msg = str(e.value)
    assert "\n" not in msg and str(tmp_path) in msg
    for want in ("scenario.yaml", "KITTI raw", "KITTI odometry", "times.txt"):
        assert want in msg
    with pytest.raises(DatasetError, match="no such file"):
        detect(tmp_path / "missing")
