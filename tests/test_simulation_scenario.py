"""End to end: a simulated drive is a KITTI raw drive pykitti reads unchanged, its points lie on the world
(exactly, without noise), its priors contain the truth, hybridloc's own loader opens it, and the same seed
writes the same bytes."""

from __future__ import annotations

import hashlib
import logging
from pathlib import Path

import numpy as np
import pandas as pd
import pykitti
import pytest
import yaml
from pyproj import Proj, Transformer
from scipy.spatial.transform import Rotation

from hybridloc_cli.config.simulation import SimulationConfig
from hybridloc_cli.simulation import simulate
from hybridloc_cli.simulation.simulate import build_scenario
from hybridloc_cli.simulation.world import MOVING, OUTLIER_FLAG, distance_to_box, distance_to_primitives
from hybridloc_cli.simulation.writers import read_labels


def _rounded(v):
    if isinstance(v, float):
        return float(f"{v:.12g}")
    if isinstance(v, dict):
        return {k: _rounded(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return type(v)(_rounded(x) for x in v)
    return v


def small(**kw) -> SimulationConfig:
    base = {
        "frames": 4,
        "city": {"blocks_x": 2, "blocks_y": 2},
        "clutter": {"moving_vehicle_probability": 1.0},
    }
    for k, v in kw.items():
        if isinstance(v, dict):
            base[k] = {**base.get(k, {}), **v}
        else:
            base[k] = v
    return SimulationConfig.model_validate(base)


@pytest.fixture(scope="module")
def exact(tmp_path_factory):
    cfg = small(seed=4, noise={"noise_fraction": 0.0, "dropout_probability": 0.0})
    out = simulate(cfg, tmp_path_factory.mktemp("exact") / "drive")
    return cfg, out


def _raw(out: Path, cfg: SimulationConfig):
    return pykitti.raw(str(out), cfg.date, f"{cfg.drive_number:04d}")


def _lidar_poses_from_oxts(raw, crs: str) -> np.ndarray:
    """(N, 4, 4) LiDAR poses in the UTM frame from the OXTS packets and calib_imu_to_velo, computed here
    independently of the simulator: pyproj position, grid yaw = heading + meridian convergence,
    R = Rz·Ry·Rx (KITTI), T_w_velo = T_w_imu · T_velo_imu⁻¹."""
    tr = Transformer.from_crs("EPSG:4326", crs, always_xy=True)
    proj = Proj(crs)
    out = []
    for o in raw.oxts:
        p = o.packet
        e, n = tr.transform(p.lon, p.lat)
        gamma = np.deg2rad(proj.get_factors(p.lon, p.lat).meridian_convergence)
        T = np.eye(4)
        T[:3, :3] = Rotation.from_euler("ZYX", [p.yaw + gamma, p.pitch, p.roll]).as_matrix()
        T[:3, 3] = [e, n, p.alt]
        out.append(T @ np.linalg.inv(raw.calib.T_velo_imu))
    return np.array(out)


def test_pykitti_reads_the_drive_unchanged(exact):
    cfg, out = exact
    raw = _raw(out, cfg)
    assert len(raw) == cfg.frames and len(raw.velo_files) == cfg.frames and len(raw.oxts) == cfg.frames
    assert all(len(line.split()) == 30 for f in raw.oxts_files for line in open(f))
    scan = raw.get_velo(0)
    assert scan.dtype == np.float32 and scan.shape[1] == 4 and len(scan) > 50_000
    assert np.all((scan[:, 3] >= 0) & (scan[:, 3] <= 1))
    # KITTI-like lever arm: the IMU ~0.8 m behind and below the LiDAR, a small rotation
    T = raw.calib.T_velo_imu
    assert T[:3, 3] == pytest.approx([-0.81, 0.32, -0.80])
    assert 0 < np.rad2deg(np.arccos((np.trace(T[:3, :3]) - 1) / 2)) < 0.5
    dts = np.diff([t.timestamp() for t in raw.timestamps])
    assert dts == pytest.approx(np.full(cfg.frames - 1, 0.1), abs=1e-6)
    spec = yaml.safe_load((out / "scenario.yaml").read_text())
    assert spec["format"] == "hybridloc-scenario" and spec["frames"] == cfg.frames
    assert spec["map_error"] == {"model": "none", "pos_bound_m": 0.0, "angle_bound_deg": 0.0}
    assert spec["sensor_bounds"] == {
        "range_bound_m": 0.05,
        "azimuth_bound_deg": 0.1,
        "elevation_bound_deg": 0.1,
    }
    # every parameter is recorded (floats compared to 12 digits: a value may come back one ulp off)
    assert _rounded(SimulationConfig.model_validate(spec["simulation"]).model_dump()) == _rounded(cfg.model_dump())


def test_without_noise_every_point_lies_on_the_world(exact):
    cfg, out = exact
    raw = _raw(out, cfg)
    sc = build_scenario(cfg)  # the same seed rebuilds the same world
    truth = pd.read_csv(out / "truth.csv")
    T = _lidar_poses_from_oxts(raw, sc.crs)
    # the OXTS chain reproduces truth.csv (position and grid yaw of the LiDAR)
    assert np.abs(T[:, 0, 3] - truth.easting_m).max() < 1e-6
    assert np.abs(T[:, 1, 3] - truth.northing_m).max() < 1e-6
    yaw = np.arctan2(T[:, 1, 0], T[:, 0, 0])
    assert np.abs(np.angle(np.exp(1j * (yaw - truth.yaw_rad)))).max() < 1e-9
    moving = 0
    for i in range(cfg.frames):
        pts = raw.get_velo(i)[:, :3].astype(float)
        cls, prim = read_labels(out / cfg.date / cfg.drive / "velodyne_points" / "labels" / f"{i:010d}.label")
        assert len(cls) == len(pts) and not np.any(cls & OUTLIER_FLAG)
        w = pts @ T[i, :3, :3].T + T[i, :3, 3]
        static = prim >= 0
        d = distance_to_primitives(w[static], sc.world, prim[static])
        assert d.max() < 1e-3, f"frame {i}: a point {d.max():.4f} m off its surface"
        mv = cls == MOVING
        assert np.array_equal(mv, ~static)
        if mv.any():
            dm = np.min([distance_to_box(w[mv], b) for b in sc.boxes[i]], axis=0)
            assert dm.max() < 1e-3
            moving += int(mv.sum())
    assert moving > 0  # the oncoming car was seen
    # every class of the world shows up: ground, walls, detail and clutter
    cls_all = np.concatenate(
        [
            read_labels(p)[0]
            for p in sorted((out / cfg.date / cfg.drive / "velodyne_points" / "labels").glob("*"))
        ]
    )
    assert {1, 2, 5} <= set(np.unique(cls_all).tolist())


def test_vehicle_stays_out_of_buildings_and_clutter(exact):
    cfg, _ = exact
    sc = build_scenario(cfg)
    import shapely

    union = shapely.union_all([b.footprint for b in sc.source.buildings])
    lidar = shapely.points(sc.T_w_velo[:, :2, 3])
    imu = shapely.points(sc.T_w_imu[:, :2, 3])
    assert shapely.distance(union, lidar).min() >= cfg.trajectory.min_clearance_m - 0.5
    clutter = shapely.union_all(
        [p.polygon for p in sc.world.primitives if getattr(p, "owner", 0) < 0 and p.label != 1]
    )
    assert shapely.distance(clutter, imu).min() > 1.0
    v = sc.traj.speed
    assert v.max() <= cfg.trajectory.speed_range_mps[1] + 1e-6


def test_priors_contain_the_truth_and_loader_opens_it(exact, caplog):
    from hybridloc_cli.config import RunConfig
    from hybridloc_cli.datasets import dataset_crs, detect, open_dataset

    cfg, out = exact
    info = detect(out)
    assert info.kind == "scenario" and info.map_path.name == "map.osm"
    run_cfg = RunConfig()
    crs = dataset_crs(info, run_cfg)
    with caplog.at_level(logging.WARNING):
        ds = open_dataset(info, run_cfg, crs, np.random.default_rng(0))
    assert not [r for r in caplog.records if "disagree" in r.getMessage()]
    assert len(ds) == cfg.frames and {"scan", "truth", "prior", "odometry"} <= set(ds.provides)
    for i in range(len(ds)):
        f = ds[i]
        d = np.hypot(f.prior.x - f.truth.x, f.prior.y - f.truth.y)
        dyaw = abs(np.angle(np.exp(1j * (f.prior.yaw - f.truth.yaw))))
        assert d <= f.prior.pos_radius_m and dyaw <= f.prior.yaw_radius_rad
        assert f.odometry is not None or i == 0


def _tree_hash(root: Path) -> str:
    h = hashlib.sha256()
    for p in sorted(root.rglob("*")):
        if p.is_file():
            h.update(str(p.relative_to(root)).encode())
            h.update(p.read_bytes())
    return h.hexdigest()


def test_same_seed_same_bytes(tmp_path):
    cfg = small(frames=2, seed=8, map_error={"model": "osm"}, noise={"outlier_fraction": 0.05})
    a = _tree_hash(simulate(cfg, tmp_path / "a"))
    b = _tree_hash(simulate(cfg, tmp_path / "b"))
    c = _tree_hash(simulate(cfg.model_copy(update={"seed": 9}), tmp_path / "c"))
    assert a == b
    assert a != c
