"""KITTI odometry loader: standard and flat layouts, Tr from calib or config, anchor georeferencing,
derived odometry; and the real seq-00 folder with configs/kitti_odometry_00.yaml."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from test_datasets_fixtures import TR_00, car_poses_cam0, write_kitti_odometry

from hybridloc_cli.config import build_config, load_config
from hybridloc_cli.datasets import dataset_crs, detect, kitti, open_dataset
from hybridloc_cli.errors import ConfigError, DatasetError
from hybridloc_cli.geometry import se2
from hybridloc_cli.maps.projection import grid_yaw, scale_factor, to_map, to_wgs84
from hybridloc_cli.types import wrap_angle

CRS = "EPSG:32632"
ANCHOR = {"anchor_lat": 48.98, "anchor_lon": 8.39, "anchor_alt_m": 115.0, "anchor_heading_deg": 30.0}
CONFIG = Path(__file__).resolve().parents[1] / "configs" / "kitti_odometry_00.yaml"
SEQ00 = "kitti_odometry_seq00_drive0027"
# 2011_10_03 calib_imu_to_velo.txt as quoted in public docs (not shipped): T_velo_imu
T_VELO_IMU_1003 = np.array(
    [
        [9.999976e-01, 7.553071e-04, -2.035826e-03, -8.086759e-01],
        [-7.854027e-04, 9.998898e-01, -1.482298e-02, 3.195559e-01],
        [2.024406e-03, 1.482454e-02, 9.998881e-01, -7.997231e-01],
        [0, 0, 0, 1],
    ]
)
OXTS_FIX_0 = (48.98254523586602, 8.39036610004500, 116.382141113280)  # PROVENANCE: IMU fix of frame 0


def _open(path, seed=0, **dataset):
    cfg = build_config({"dataset": {**ANCHOR, **dataset}})
    return open_dataset(detect(path), cfg, CRS, np.random.default_rng(seed))


def _lidar_rel_2d(poses: np.ndarray, tr: list[float]) -> np.ndarray:
    """(N, 3) LiDAR poses relative to the LiDAR at frame 0, written out by hand: inv(P0·Tr)·Pi·Tr."""
    T = np.eye(4)
    T[:3] = np.reshape(tr, (3, 4))
    out = []
    for P in poses:
        M = np.linalg.inv(poses[0] @ T) @ P @ T
        out.append([M[0, 3], M[1, 3], np.arctan2(M[1, 0], M[0, 0])])
    return np.array(out)


def _lidar_steps_2d(poses: np.ndarray, tr: list[float]) -> np.ndarray:
    """(N−1, 3) motion of the LiDAR between consecutive frames in the previous LiDAR frame, projected on its
    x-y plane, by hand: inv(P_{i−1}·Tr)·P_i·Tr."""
    T = np.eye(4)
    T[:3] = np.reshape(tr, (3, 4))
    out = []
    for a, b in zip(poses[:-1], poses[1:], strict=True):
        M = np.linalg.inv(a @ T) @ b @ T
        out.append([M[0, 3], M[1, 3], np.arctan2(M[1, 0], M[0, 0])])
    return np.array(out)


def _to_anchor_frame(ds, anchor_lat, anchor_lon, heading_rad) -> np.ndarray:
    """Map-frame truth back into the level LiDAR frame of frame 0 (ground metres)."""
    x0, y0 = to_map(CRS, anchor_lat, anchor_lon)
    k = float(scale_factor(CRS, anchor_lat, anchor_lon))
    yaw0 = float(grid_yaw(CRS, anchor_lat, anchor_lon, heading_rad))
    c, s = np.cos(yaw0), np.sin(yaw0)
    dx, dy = (ds.track.x - x0) / k, (ds.track.y - y0) / k
    return np.stack([c * dx + s * dy, -s * dx + c * dy, wrap_angle(ds.track.yaw - yaw0)], axis=1)


def test_standard_layout_through_pykitti(tmp_path):
    poses = car_poses_cam0(6)
    seq = write_kitti_odometry(tmp_path, poses)
    info = detect(seq)
    assert info.kind == "kitti-odometry" and info.extra["layout"] == "standard"
    ds = _open(seq)
    assert len(ds) == 6 and ds.provides == frozenset({"scan", "truth", "prior", "odometry"})
    # frame 0 truth is the anchor
    f0 = ds[0]
    x0, y0 = to_map(CRS, 48.98, 8.39)
    assert (f0.truth.x, f0.truth.y) == pytest.approx((float(x0), float(y0)), abs=1e-6)
    assert f0.truth.yaw == pytest.approx(float(grid_yaw(CRS, 48.98, 8.39, np.deg2rad(30.0))), abs=1e-9)
    # every frame: LiDAR pose = pose · Tr relative to frame 0, rotated onto the anchor heading
    rel = _to_anchor_frame(ds, 48.98, 8.39, np.deg2rad(30.0))
    want = _lidar_rel_2d(poses, TR_00)
    assert np.abs(rel[:, :2] - want[:, :2]).max() < 1e-6
    assert np.abs(wrap_angle(rel[:, 2] - want[:, 2])).max() < 1e-5  # includes the local grid convergence
    assert f0.scan.points.shape == (40, 3) and ds[5].scan.points.shape == (45, 3)
    assert ds[3].timestamp_s == pytest.approx(3 * 0.1036)


def test_flat_layout_without_tr_needs_velo_to_cam(tmp_path):
    poses = car_poses_cam0(4)
    seq = write_kitti_odometry(tmp_path, poses, layout="flat", with_tr=False, poses_name="KITTI_00_gt.txt")
    info = detect(seq)
    assert info.extra["layout"] == "flat"
    assert [p.name for p in info.extra["poses_candidates"]] == ["KITTI_00_gt.txt"]
    with pytest.raises(ConfigError, match="dataset.velo_to_cam"):
        _open(seq)
    with pytest.raises(ConfigError, match="expected 12 numbers"):
        _open(seq, velo_to_cam=TR_00[:11])
    ds = _open(seq, velo_to_cam=TR_00)
    rel = _to_anchor_frame(ds, 48.98, 8.39, np.deg2rad(30.0))
    assert np.abs(rel[:, :2] - _lidar_rel_2d(poses, TR_00)[:, :2]).max() < 1e-6


def test_missing_anchor_names_the_fields(tmp_path):
    seq = write_kitti_odometry(tmp_path, car_poses_cam0(3))
    cfg = build_config({"dataset": {"anchor_lat": 48.98}})
    with pytest.raises(ConfigError) as e:
        open_dataset(detect(seq), cfg, CRS, np.random.default_rng(0))
    assert "dataset.anchor_lon" in str(e.value) and "dataset.anchor_heading_deg" in str(e.value)
    assert "dataset.anchor_lat," not in str(e.value)


def test_poses_file_choice_and_time_prefixed_poses(tmp_path):
    poses = car_poses_cam0(3)
    seq = write_kitti_odometry(tmp_path, poses, layout="flat", poses_name="a_gt.txt", time_prefix=True)
    (seq / "b_gt.txt").write_text((seq / "a_gt.txt").read_text())
    with pytest.raises(DatasetError, match="several poses files .*dataset.poses_file"):
        _open(seq)
    ds = _open(seq, poses_file="a_gt.txt")
    assert ds.poses_path == seq / "a_gt.txt"
    rel = _to_anchor_frame(ds, 48.98, 8.39, np.deg2rad(30.0))
    assert np.abs(rel[:, :2] - _lidar_rel_2d(poses, TR_00)[:, :2]).max() < 1e-6
    with pytest.raises(ConfigError, match="dataset.poses_file"):
        _open(seq, poses_file="nope.txt")


def test_without_poses_only_scans(tmp_path):
    seq = write_kitti_odometry(tmp_path, car_poses_cam0(3))
    (tmp_path / "poses" / "00.txt").unlink()
    ds = open_dataset(detect(seq), build_config({}), CRS, np.random.default_rng(0))
    assert ds.provides == frozenset({"scan"})
    f = ds[1]
    assert f.truth is None and f.prior is None and f.odometry is None


def test_derived_odometry_is_seeded_noise_on_the_true_motion(tmp_path):
    poses = car_poses_cam0(8)
    seq = write_kitti_odometry(tmp_path, poses)
    exact = _open(seq, odometry_noise=(0, 0, 0, 0))
    true_d = _lidar_steps_2d(poses, TR_00)
    got = np.array([exact[i].odometry.delta for i in range(1, 8)])
    assert exact[0].odometry is None
    assert np.abs(got - true_d).max() < 1e-6  # Tr is orthonormal to ~1e-7 only: transpose ≠ inverse
    assert exact[1].odometry.dt_s == pytest.approx(0.1036)
    a, b = _open(seq, seed=5), _open(seq, seed=5)
    c = _open(seq, seed=6)
    da = np.array([a[i].odometry.delta for i in range(1, 8)])
    assert np.array_equal(da, np.array([b[i].odometry.delta for i in range(1, 8)]))
    assert not np.allclose(da, np.array([c[i].odometry.delta for i in range(1, 8)]))
    # defaults α = (0.05, 0.01, 0.05, 0.01): translation noise √α3 ≈ 22 % of a 0.9 m step, visible but bounded
    err = np.abs(da[:, :2] - true_d[:, :2]).max()
    assert 1e-3 < err < 1.0


def test_odometry_noise_model_statistics():
    rng = np.random.default_rng(1)
    n = 20_000
    delta = np.tile([1.0, 0.0, 0.0], (n, 1))
    out = se2.perturb_odometry(delta, (0.0, 0.0, 0.01, 0.0), rng.standard_normal((n, 3)))
    # pure translation noise: σ_trans = √α3 · 1 m = 0.1 m, no rotation
    assert np.std(np.hypot(out[:, 0], out[:, 1])) == pytest.approx(0.1, rel=0.03)
    assert np.abs(out[:, 2]).max() == 0.0
    back = se2.perturb_odometry(
        np.tile([-1.0, 0.0, np.pi], (n, 1)), (0.01, 0.0, 0.0, 0.0), rng.standard_normal((n, 3))
    )
    # reversing is not a half turn of rotation noise
    assert np.abs(wrap_angle(back[:, 2] - np.pi)).max() < 1e-9


def test_scan_files_beyond_times_are_an_error(tmp_path):
    seq = write_kitti_odometry(tmp_path, car_poses_cam0(3), n_scans=4)
    with pytest.raises(DatasetError, match="3 times but scan 000003.bin needs frame 3"):
        _open(seq)


# ---- real data: the shared seq-00 folder


@pytest.fixture(scope="module")
def seq00_config(real_data):
    cfg = load_config(CONFIG, {"dataset.path": str(real_data / SEQ00)})
    return cfg, real_data / SEQ00


def test_real_seq00_scans_have_their_point_counts(seq00_config):
    cfg, path = seq00_config
    ds = open_dataset(detect(path), cfg, dataset_crs(detect(path), cfg), np.random.default_rng(0))
    assert len(ds) == 10
    counts = [len(ds[i].scan) for i in range(10)]
    assert counts[0] == 124_668
    sizes = [(path / "velodyne" / f"{i:06d}.bin").stat().st_size // 16 for i in range(10)]
    assert counts == sizes
    assert min(counts) >= 121_357 and max(counts) == 124_668
    pts = ds[0].scan.points
    assert pts.dtype == np.float64 and np.isfinite(pts).all()
    assert 0.0 <= ds[0].scan.intensity.min() and ds[0].scan.intensity.max() <= 1.0


def test_real_seq00_frame0_truth_is_the_anchor(seq00_config):
    cfg, path = seq00_config
    ds = open_dataset(detect(path), cfg, CRS, np.random.default_rng(0))
    f0 = ds[0]
    lat, lon = to_wgs84(CRS, f0.truth.x, f0.truth.y)
    d = cfg.dataset
    assert float(lat) == pytest.approx(d.anchor_lat, abs=1e-9) and float(lon) == pytest.approx(
        d.anchor_lon, abs=1e-9
    )
    want_yaw = float(grid_yaw(CRS, d.anchor_lat, d.anchor_lon, np.deg2rad(d.anchor_heading_deg)))
    assert f0.truth.yaw == pytest.approx(want_yaw, abs=1e-9)
    # 1 m along the heading, the grid yaw differs from the geographic heading by the convergence (≈ −0.46°)
    assert np.rad2deg(f0.truth.yaw) - d.anchor_heading_deg == pytest.approx(-0.46, abs=0.01)


def test_real_seq00_odometry_follows_the_ground_truth(seq00_config, real_data):
    cfg, path = seq00_config
    exact = cfg.model_copy(
        update={"dataset": cfg.dataset.model_copy(update={"odometry_noise": (0, 0, 0, 0)})}
    )
    ds = open_dataset(detect(path), exact, CRS, np.random.default_rng(0))
    gt = np.loadtxt(path / "KITTI_00_gt.txt", max_rows=10).reshape(-1, 3, 4)
    poses = np.tile(np.eye(4), (10, 1, 1))
    poses[:, :3] = gt
    want = _lidar_rel_2d(poses, cfg.dataset.velo_to_cam)
    steps = np.array([ds[i].odometry.delta for i in range(1, 10)])
    # (1e-6: the GT rotations carry 7 digits, so transpose and inverse differ at 1e-7)
    assert np.abs(steps - _lidar_steps_2d(poses, cfg.dataset.velo_to_cam)).max() < 1e-6
    # integrated from frame 0 it follows the trajectory; planar steps of a slightly tilted 3D motion drift
    # from the frame-0-plane projection by < 1 mm over these 8.6 m
    pose = np.zeros(3)
    track = [pose]
    for i in range(1, 10):
        pose = se2.compose(pose, ds[i].odometry.delta)
        track.append(pose)
    track = np.array(track)
    assert np.abs(track[:, :2] - want[:, :2]).max() < 1e-3
    assert np.abs(wrap_angle(track[:, 2] - want[:, 2])).max() < 1e-4
    # PROVENANCE: ~8.6 m in the 1 s of these frames, i.e. ~0.86 m per step
    assert np.hypot(steps[:, 0], steps[:, 1]).mean() == pytest.approx(0.86, abs=0.01)
    # and the map-frame truth is the same trajectory, anchored
    rel = _to_anchor_frame(
        ds, cfg.dataset.anchor_lat, cfg.dataset.anchor_lon, np.deg2rad(cfg.dataset.anchor_heading_deg)
    )
    assert np.abs(rel[:, :2] - want[:, :2]).max() < 1e-5
    # with the config's noise, the odometry differs but stays near the truth
    noisy = open_dataset(detect(path), cfg, CRS, np.random.default_rng(0))
    d = np.array([noisy[i].odometry.delta - ds[i].odometry.delta for i in range(1, 10)])
    assert 0 < np.abs(d[:, :2]).max() < 0.1 and np.abs(d[:, 2]).max() < 0.02


def test_real_seq00_config_anchor_is_the_gps_fit(seq00_config):
    """The YAML's heading and anchor are what fitting KittiGps_converted.txt gives (east/north assumed)."""
    cfg, path = seq00_config
    poses = np.tile(np.eye(4), (4541, 1, 1))
    poses[:, :3] = np.loadtxt(path / "KITTI_00_gt.txt").reshape(-1, 3, 4)
    T = np.eye(4)
    T[:3] = np.reshape(cfg.dataset.velo_to_cam, (3, 4))
    _, T_rel = kitti.kitti_odometry_relative_track(poses, T)
    imu_xy = (T_rel @ T_VELO_IMU_1003)[:, :2, 3]
    t = np.loadtxt(path / "times.txt")
    gps = pd.read_csv(path / "KittiGps_converted.txt")
    fit = kitti.fit_gps_track(
        t,
        imu_xy,
        gps.Time.to_numpy(),
        gps[["X", "Y"]].to_numpy(),
        (gps.Time.iloc[0] - 5.0, gps.Time.iloc[0] + 5.0),
    )
    assert np.rad2deg(fit.rotation) == pytest.approx(cfg.dataset.anchor_heading_deg, abs=0.005)
    assert fit.rms_m < 0.35 and fit.max_m < 0.7 and fit.n == 469
    # the anchor is the OXTS fix moved by the lever arm at that heading (roll, pitch ≈ 0)
    T_imu_velo = np.linalg.inv(T_VELO_IMU_1003)
    imu_yaw = fit.rotation - np.arctan2(T_imu_velo[1, 0], T_imu_velo[0, 0])
    lidar = kitti.oxts_lidar_track(
        [OXTS_FIX_0[0]], [OXTS_FIX_0[1]], [OXTS_FIX_0[2]], [0.0], [0.0], [imu_yaw], T_VELO_IMU_1003, CRS
    )
    ax, ay = to_map(CRS, cfg.dataset.anchor_lat, cfg.dataset.anchor_lon)
    assert np.hypot(float(ax) - lidar.x[0], float(ay) - lidar.y[0]) < 0.005
    assert cfg.dataset.anchor_alt_m == pytest.approx(lidar.alt_m[0], abs=0.01)


def test_real_seq00_opening_is_lazy(seq00_config, monkeypatch):
    cfg, path = seq00_config
    calls = []
    real = kitti.read_velodyne
    monkeypatch.setattr(kitti, "read_velodyne", lambda p, t: calls.append(p) or real(p, t))
    t0 = time.perf_counter()
    ds = open_dataset(detect(path), cfg, CRS, np.random.default_rng(0))
    opened = time.perf_counter() - t0
    assert calls == [] and opened < 1.0
    ds[7]
    assert [p.name for p in calls] == ["000007.bin"]
