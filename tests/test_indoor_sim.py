"""simulate-indoor: the scenario directory, its sensors (encoders, IMU, LiDAR, RGB-D), the paper's
protocol, the
injected malfunction, reproducibility, the loader and ``hybridloc run DIR`` on it."""

from __future__ import annotations

import hashlib

import numpy as np
import pandas as pd
import pytest
import yaml

from hybridloc_cli.cli.main import main
from hybridloc_cli.datasets import detect, open_dataset
from hybridloc_cli.features.qr import observe_qr
from hybridloc_cli.maps.landmarks import read_landmarks
from hybridloc_cli.maps.occupancy import read_occupancy
from hybridloc_cli.simulation.indoor import IndoorSimConfig, mounted, simulate_indoor
from hybridloc_cli.simulation.indoor_world import cast_rays, ubot_lab

SMALL = dict(locations=("C",), repeats=1, trip_plus_m=0.4, trip_minus_m=0.4, rate_hz=2.0)


@pytest.fixture(scope="module")
def scen(tmp_path_factory):
    out = tmp_path_factory.mktemp("indoor") / "scen"
    res = simulate_indoor(out, IndoorSimConfig(seed=4, **SMALL))
    return out, res


def test_directory_layout_and_scenario_yaml(scen):
    out, res = scen
    meta = yaml.safe_load((out / "scenario.yaml").read_text())
    assert meta["format"] == "hybridloc-indoor-scenario" and meta["crs"] == "local" and meta["seed"] == 4
    for key in ("map", "landmarks", "frames", "truth"):
        assert (out / meta[key]).is_file()
    assert meta["camera"]["intrinsics"]["fx"] == 570.34 and meta["camera"]["intrinsics"]["cx"] == 314.5
    frames = pd.read_csv(out / "frames.csv")
    assert len(frames) == res.frames == meta["frames_count"]
    assert np.load(out / "lidar" / "ranges.npy").shape == (res.frames, 360)
    assert (out / frames.rgb[0]).is_file() and (out / frames.depth[0]).is_file()
    # the published map and landmarks read back
    g = read_occupancy(out / "map.yaml")
    assert g.resolution_m == 0.05 and g.walls.sum() > 1000
    lm = read_landmarks(out / "landmarks.yaml")
    assert {q.id for q in lm.qr} == {"QR1", "QR2", "QR3", "QR4"} and len(lm.corners) > 10


def test_protocol_rotate_until_found_then_round_trips_along_y(scen):
    out, _ = scen
    f = pd.read_csv(out / "frames.csv")
    at_c = f[f.location == "C"]
    phases = list(dict.fromkeys(at_c.phase))  # order of first appearance
    assert phases[:1] in (["rotate"], ["align"], ["pause"])
    for p in ("plus_out", "plus_back", "minus_out", "minus_back", "at_mark"):
        assert p in phases
    x0, y0 = ubot_lab().locations["C"]
    trips = at_c[at_c.phase.str.startswith(("plus", "minus"))]
    assert np.allclose(trips.gt_x_m, x0, atol=1e-6)  # along ±Y only
    assert trips.gt_y_m.max() == pytest.approx(y0 + 0.4, abs=0.07) and trips.gt_y_m.min() == pytest.approx(
        y0 - 0.4, abs=0.07
    )
    assert np.allclose(trips.gt_yaw_rad, np.pi / 2, atol=1e-3)  # facing the code on the north wall
    mark = at_c[at_c.phase == "at_mark"]
    assert np.allclose(mark[["gt_x_m", "gt_y_m"]].to_numpy(), [x0, y0], atol=0.03)


def test_encoders_and_imu_follow_the_motion(scen):
    out, _ = scen
    ds = open_dataset(detect(out), None, "local", np.random.default_rng(0))
    true_step, odo_step, yaw_true, yaw_imu = [], [], [], []
    for i in range(1, len(ds)):
        f, prev = ds[i], ds[i - 1]
        true_step.append(np.hypot(f.truth.x - prev.truth.x, f.truth.y - prev.truth.y))
        odo_step.append(abs(f.odometry.delta[0]))
        yaw_true.append((f.truth.yaw - prev.truth.yaw + np.pi) % (2 * np.pi) - np.pi)
        yaw_imu.append(f.extras["imu_dyaw_rad"])
    true_step, odo_step = np.array(true_step), np.array(odo_step)
    # 4096 pulses / rev, ~0.4 % scale error and slip: the travelled distance within a few per cent
    assert odo_step.sum() == pytest.approx(true_step.sum(), rel=0.03)
    assert np.max(np.abs(odo_step - true_step)) < 0.02
    # IMU: bias 0.004 rad/s + noise: heading increments within 0.02 rad of the truth per 0.5 s frame
    assert np.max(np.abs(np.array(yaw_imu) - np.array(yaw_true))) < 0.02
    assert ds[3].extras["encoder_ticks"].dtype.kind == "i"


def test_lidar_ranges_match_the_floor_plan(scen):
    out, _ = scen
    world = ubot_lab()
    ds = open_dataset(detect(out), None, "local", np.random.default_rng(0))
    frames = pd.read_csv(out / "frames.csv")
    # a frame at rest (no motion skew) without the cart of location C
    i = int(frames.index[frames.phase.isin(["pause", "at_mark"]) & (frames.spurious_corner == 0)][0])
    f = ds[i]
    t = f.truth
    # the laser sits at the simulator's (miscalibrated) mount on the base, not where the scan declares it
    lx, ly, lyaw = mounted(np.array([[t.x, t.y, t.yaw]]), IndoorSimConfig().lidar_mount_error)[0]
    a = lyaw + f.scan.angles
    ref, _ = cast_rays((lx, ly), np.c_[np.cos(a), np.sin(a)], world.a1, world.a2, max_range=16.0)
    ok = np.isfinite(ref) & np.isfinite(f.scan.ranges)
    err = np.abs(f.scan.ranges[ok] - ref[ok])
    # noise 1 cm clipped to the 5 cm bound; azimuth jitter within ±0.25° (large range changes at grazing walls
    # and edges only), 1 % outliers, 0.5 % dropouts, two people walking, the window seen through
    assert np.median(err) < 0.015 and np.mean(err < 0.06) > 0.9 and ok.mean() > 0.9


def test_camera_images_show_the_code_at_the_mark(scen):
    out, _ = scen
    ds = open_dataset(detect(out), None, "local", np.random.default_rng(0))
    f = pd.read_csv(out / "frames.csv")
    i = int(f.index[f.phase == "at_mark"][0])
    cam = ds[i].extras["camera"]
    rgb, depth = cam.rgb(), cam.depth_m()
    assert rgb.shape == (480, 640, 3) and depth.shape == (480, 640)
    valid = depth[depth > 0]
    assert valid.min() >= 0.6 and valid.max() <= 8.0
    obs = observe_qr(rgb, depth, cam.intrinsics, cam.extrinsics)
    assert [o.text for o in obs] == ["QR3"]
    assert obs[0].range_m == pytest.approx(
        1.8 - 0.12, abs=0.06
    )  # C is 1.8 m from the wall, camera 12 cm ahead


def test_malfunction_only_at_its_location(tmp_path):
    out = tmp_path / "s"
    simulate_indoor(
        out,
        IndoorSimConfig(
            seed=1,
            locations=("C", "B"),
            repeats=1,
            trip_plus_m=0.3,
            trip_minus_m=0.3,
            rate_hz=2.0,
            camera_every=50,
        ),
    )
    f = pd.read_csv(out / "frames.csv")
    assert f.spurious_corner[f.location != "C"].sum() == 0 and f.qr_depth_fault[f.location != "C"].sum() == 0
    assert f.qr_depth_fault[f.location == "C"].all()


def _digest(out):
    h = hashlib.sha256()
    for name in ("frames.csv", "lidar/ranges.npy", "map.pgm", "landmarks.yaml", "camera/depth/000003.png"):
        h.update((out / name).read_bytes())
    return h.hexdigest()


def test_same_seed_same_files(tmp_path, scen):
    out, _ = scen
    again = tmp_path / "again"
    simulate_indoor(again, IndoorSimConfig(seed=4, **SMALL))
    assert _digest(again) == _digest(out)
    other = tmp_path / "other"
    simulate_indoor(other, IndoorSimConfig(seed=5, **SMALL))
    assert _digest(other) != _digest(out)


def test_cli_errors_name_the_option(tmp_path, capsys):
    with pytest.raises(SystemExit) as e:
        main(["simulate-indoor", "--out", str(tmp_path / "x"), "--locations", "Z"])
    assert e.value.code == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("Error: --locations") and "'Z'" in err[0]
    with pytest.raises(SystemExit) as e:
        main(["simulate-indoor", "--out", str(tmp_path / "y"), "--scenario", "mars-base"])
    assert e.value.code == 1 and "--scenario 'mars-base'" in capsys.readouterr().err


def test_run_on_the_scenario_needs_nothing_else(scen, tmp_path):
    out, _ = scen
    info = detect(out)
    assert info.kind == "indoor" and info.extra["truth"] == "independent"
    res = tmp_path / "res"
    main(["-q", "run", str(out), "--methods", "ekf,amcl", "--out", str(res)])  # returns normally on success
    est = pd.read_csv(res / "ekf" / "estimates.csv")
    assert (est.status == "ok").all() and set(est.location) >= {"C"}
    assert {"alpha_lidar", "alpha_camera", "switched"} <= set(est.columns)
    amcl = pd.read_csv(res / "amcl" / "estimates.csv")
    err = np.hypot(amcl.easting_m - amcl.gt_easting_m, amcl.northing_m - amcl.gt_northing_m)
    assert err.median() < 0.1
