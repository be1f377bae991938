"""simulate-indoor's real-robot error sources: each one is in the data as specified, and off in ``clean()``.

Each test simulates the same short run with one source on and the others off, and checks the scans against
the floor plan at the true pose — where the source says the laser was, not where the robot base is."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pandas as pd
import pytest

from hybridloc_cli.sensors import get_profile
from hybridloc_cli.simulation.indoor import IndoorSimConfig, mounted, simulate_indoor, simulate_scan
from hybridloc_cli.simulation.indoor_world import ubot_lab

SMALL = dict(locations=("C",), repeats=1, trip_plus_m=0.4, trip_minus_m=0.4, rate_hz=2.0)
WORLD = ubot_lab()


def _quiet(**kw) -> IndoorSimConfig:
    """One error source (``kw``) on a run without the others and without range noise, outliers, dropouts or
    the cart of location C."""
    base = IndoorSimConfig(seed=5, malfunction_location=None, lidar_range_sigma_m=0.0, lidar_outlier_prob=0.0,
                           lidar_dropout_prob=0.0, lidar_rate_hz=0.0, **SMALL).clean()
    return replace(base, **kw)


def _wall_distance(points: np.ndarray) -> np.ndarray:
    """(N,) distance of each point to the nearest wall segment of ubot-lab."""
    a, b = WORLD.a1[None], WORLD.a2[None]
    ab = b - a
    t = np.clip(np.sum((points[:, None] - a) * ab, axis=2) / np.sum(ab * ab, axis=2), 0.0, 1.0)
    return np.min(np.linalg.norm(points[:, None] - (a + t[..., None] * ab), axis=2), axis=1)


def _scan_points(out, frames=None, poses=None):
    """(frame, points (M, 2) in the map frame at the given laser poses (default: the truth))."""
    ranges = np.load(out / "lidar" / "ranges.npy")
    angles = np.load(out / "lidar" / "angles.npy")
    f = pd.read_csv(out / "frames.csv")
    truth = f[["gt_x_m", "gt_y_m", "gt_yaw_rad"]].to_numpy()
    poses = truth if poses is None else poses
    for i in frames if frames is not None else range(len(f)):
        r = ranges[i].astype(float)
        ok = np.isfinite(r)
        a = poses[i, 2] + angles[ok]
        yield i, poses[i, :2] + r[ok, None] * np.c_[np.cos(a), np.sin(a)]


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("realism")
    cfgs = {
        "clean": _quiet(),
        "mount": _quiet(lidar_mount_error=(0.04, -0.03, 1.5)),
        "lag": _quiet(lidar_time_offset_s=0.5),
        "people": _quiet(people=4),
        "camera": _quiet(camera_time_offset_s=0.5),
    }
    for name, cfg in cfgs.items():
        simulate_indoor(root / name, cfg)
    return root, cfgs


def test_the_clean_run_matches_the_floor_plan(runs):
    root, _ = runs
    d = np.concatenate([_wall_distance(p) for _, p in _scan_points(root / "clean")])
    # no range noise left: every return on a wall at the true pose, but for the beams' azimuth jitter
    # (±0.125°, the profile's; up to a few cm at grazing incidence)
    assert np.median(d) < 0.003 and np.quantile(d, 0.95) < 0.015


def test_a_miscalibrated_mount_puts_the_scans_off_the_walls_at_the_base_pose(runs):
    root, cfgs = runs
    f = pd.read_csv(root / "mount" / "frames.csv")
    truth = f[["gt_x_m", "gt_y_m", "gt_yaw_rad"]].to_numpy()
    at_base = np.concatenate([_wall_distance(p) for _, p in _scan_points(root / "mount")])
    at_mount = np.concatenate([_wall_distance(p) for _, p in
                               _scan_points(root / "mount", poses=mounted(truth, cfgs["mount"].lidar_mount_error))])
    assert np.median(at_mount) < 0.003 and np.quantile(at_mount, 0.95) < 0.015
    assert np.median(at_base) > 0.02  # 4 cm / 3 cm and 1.5° off: the declared (zero) mount does not fit


def test_a_time_offset_takes_the_scan_later_than_the_frame(runs):
    root, cfgs = runs
    f = pd.read_csv(root / "lag" / "frames.csv")
    truth = f[["gt_x_m", "gt_y_m", "gt_yaw_rad"]].to_numpy()
    moving = _moving(truth)
    assert len(moving) >= 3
    at_frame = np.concatenate([_wall_distance(p) for _, p in _scan_points(root / "lag", moving)])
    later = truth.copy()
    later[:-1] = truth[1:]  # the pose 0.5 s after each frame
    at_later = np.concatenate([_wall_distance(p) for _, p in _scan_points(root / "lag", moving, later)])
    assert np.median(at_later) < 0.003 and np.quantile(at_later, 0.95) < 0.015
    assert np.median(at_frame) > 0.02


def _moving(truth: np.ndarray) -> np.ndarray:
    """Frames where the robot drives straight on at the same speed for the next frame."""
    step = np.linalg.norm(np.diff(truth[:, :2], axis=0), axis=1)
    return np.flatnonzero((step[:-1] > 0.05) & (np.abs(step[1:] - step[:-1]) < 1e-3)
                          & (np.abs(np.diff(truth[:, 2]))[:-1] < 1e-6))


def test_a_camera_time_offset_renders_the_image_later_than_the_frame(runs):
    import cv2

    from hybridloc_cli.features.qr import CameraExtrinsics, CameraIntrinsics
    from hybridloc_cli.simulation.indoor_camera import RGBDRenderer

    root, _ = runs
    f = pd.read_csv(root / "camera" / "frames.csv")
    truth = f[["gt_x_m", "gt_y_m", "gt_yaw_rad"]].to_numpy()
    moving = _moving(truth)[:3]
    assert len(moving) >= 1
    render = RGBDRenderer(WORLD, CameraIntrinsics(), CameraExtrinsics(), lidar_height_m=0.3)
    for i in moving:
        depth = cv2.imread(str(root / "camera" / f.depth[i]), cv2.IMREAD_UNCHANGED).astype(float) / 1000.0
        ok = depth > 0
        at_frame = render.render(truth[i], np.random.default_rng(0)).depth_m
        later = render.render(truth[i + 1], np.random.default_rng(0)).depth_m
        near = np.median(np.abs(depth - later)[ok & (later > 0)])
        far = np.median(np.abs(depth - at_frame)[ok & (at_frame > 0)])
        assert near < 0.01 and far > 0.05, (i, near, far)  # 0.5 s later: the image of the next frame's pose


def test_people_walk_through_the_scans(runs):
    root, _ = runs
    share, where = [], []
    for _, p in _scan_points(root / "people"):
        off = _wall_distance(p) > 0.05
        share.append(np.mean(off))
        where.append(p[off])
    share, where = np.array(share), np.concatenate(where)
    # four people's legs block a few per cent of the beams, never most of a scan, and they walk: the blocked
    # returns spread over the room
    assert 0.005 < np.median(share) < 0.2 and share.max() < 0.5
    assert np.ptp(where[:, 0]) > 2.0 and np.ptp(where[:, 1]) > 2.0
    # and never closer than the 0.6 m a person keeps from the robot, less a leg's offset from the person
    ranges = np.load(root / "people" / "lidar" / "ranges.npy")
    assert np.min(ranges[np.isfinite(ranges)]) > 0.6 - 0.125 - 0.06 - 1e-6


def test_glass_returns_only_near_normal_incidence():
    profile = get_profile("rplidar", azimuth_bound_deg=0.0)
    cfg = _quiet(glass_return_deg=20.0)
    pose = (8.2, 1.0, -np.pi / 2)  # 1 m north of the window (x 6.8-9.6 on the south wall), facing it
    angles = np.deg2rad(np.array([0.0, 10.0, -10.0, 35.0, -35.0, 60.0]))
    r = simulate_scan(pose, WORLD, angles, profile, cfg, np.random.default_rng(0))
    assert r[:3] == pytest.approx(1.0 / np.cos(angles[:3]))  # within 20° of the normal: the pane reflects
    assert np.all(np.isinf(r[3:5]))  # beyond: through the window, nothing behind it in range
    assert np.isfinite(r[5])  # 60° off hits the south wall west of the window (x = 6.47): a wall reflects
    wall = simulate_scan(pose, WORLD, angles, profile, cfg.clean(), np.random.default_rng(0))
    assert wall == pytest.approx(1.0 / np.cos(angles))  # clean(): glass is a wall
