"""The fusion EKF indoors: the switching rule, Eq. 13 weights, Eq. 9 corner selection, the QR pose source
and its
covariance, the ablation configs, and EKF vs AMCL on ubot-lab."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from hybridloc_cli.config import load_config
from hybridloc_cli.features.corners import Corners
from hybridloc_cli.features.qr import (
    CameraExtrinsics,
    CameraIntrinsics,
    QRDetection,
    QRObservation,
    bearing_range,
)
from hybridloc_cli.methods.ekf import CornerObserver, fuse_states
from hybridloc_cli.methods.ekf_sources import QRCornerObserver, qr_pose_covariance
from hybridloc_cli.simulation.indoor import IndoorSimConfig, simulate_indoor

CONFIGS = Path(__file__).resolve().parents[1] / "configs"


def test_switch_zeroes_the_sensor_that_moved_away_from_the_prediction():
    x_pred = np.array([1.0, 1.0, 0.0])
    good, bad = np.array([1.02, 1.0, 0.0]), np.array([1.3, 1.05, 0.0])
    P = np.eye(3) * 1e-3
    blocks = ((P, 0 * P), (0 * P, P))
    # positions measured by the sensors (Eq. 10 and Eq. 11) 0.33 m apart > D_ther = 0.2 m
    f = fuse_states(
        (bad, good), blocks, x_pred, 0.2, positions=(np.array([1.35, 1.0]), np.array([1.02, 1.0]))
    )
    assert f.switched and f.alpha.tolist() == [0.0, 1.0] and f.x == pytest.approx(good)
    f = fuse_states(
        (good, bad), blocks, x_pred, 0.2, positions=(np.array([1.02, 1.0]), np.array([1.35, 1.0]))
    )
    assert f.switched and f.alpha.tolist() == [1.0, 0.0] and f.P == pytest.approx(P)
    # agreeing sensors: Eq. 13 with R = [tr P_ij]; uncorrelated traces 3e-3 and 6e-3 → α = (2/3, 1/3)
    f = fuse_states((good, good + [0.01, 0, 0]), ((P, 0 * P), (0 * P, 2 * P)), x_pred, 0.2)
    assert not f.switched and f.alpha == pytest.approx([2 / 3, 1 / 3])
    assert f.P == pytest.approx((4 / 9) * P + (1 / 9) * 2 * P)  # Eq. 14


def _corners(xy, beta=None):
    xy = np.asarray(xy, dtype=float)
    n = len(xy)
    return Corners(
        xy, np.zeros(n) if beta is None else np.asarray(beta), np.full(n, np.pi / 2), np.zeros(n, bool)
    )


class _Cam:
    """Stand-in for QRCameraSource.current: a decoded code at a robot-frame position."""

    def __init__(self, q_robot, qr_id="Q"):
        self.ext = CameraExtrinsics()
        self.q_robot = np.asarray(q_robot, dtype=float)
        self.current = (None, type("Q", (), {"id": qr_id})())

    def code_in_sensor_frame(self):
        return self.q_robot


def _observer(cam, map_xy, cfg):
    mc = _corners(map_xy)
    a1 = np.array([[-5.0, 3.0], [5.0, 3.0]])
    a2 = np.array([[5.0, 3.0], [5.0, -3.0]])
    n = np.array([[0.0, -1.0]] * len(map_xy))
    return QRCornerObserver(
        mc, (a1, a2), n, n, cfg.ekf, camera=cam, landmark_corner_idx={"Q": 0}, icfg=cfg.ekf.indoor
    )


def test_eq9_picks_the_scan_corner_nearest_to_the_code():
    cfg = load_config(CONFIGS / "indoor_all.yaml")
    cam = _Cam([2.0, 0.3])
    obs = _observer(cam, [[2.4, 0.3], [2.0, -1.5]], cfg)
    scan = _corners([[2.0, -1.5], [2.1, 0.35], [2.4, 0.3]])  # the spurious one (index 1) is nearest the code
    m = obs.measure(np.zeros(3), np.eye(3) * 1e-4, scan)
    assert obs.last_mode == "qr" and m.pairs.tolist() == [[1, 0]]
    assert m.z[0, :2] == pytest.approx([np.hypot(2.1, 0.35), np.arctan2(0.35, 2.1)])
    # Eq. 10 position implied by that pair: the map corner minus the measured vector (0.3 m off the truth)
    assert m.implied_position(np.zeros(3)) == pytest.approx([0.3, -0.05])
    # farther than max_qr_corner_distance_m: no relevant corner, the gated association takes over; of the
    # two map corners only (2.4, 0.3) is seen from outside its facades, and the scan corner on it is chosen
    cam.q_robot = np.array([0.0, 5.0])
    m = obs.measure(np.zeros(3), np.eye(3) * 1e-4, scan)
    assert obs.last_mode == "gated" and m.pairs.tolist() == [[2, 0]]
    assert m.z[0, :2] == pytest.approx([np.hypot(2.4, 0.3), np.arctan2(0.3, 2.4)])
    # the same association as the base class's (Eq. 9 adds to it, it does not change it)
    base = CornerObserver.measure(obs, np.zeros(3), np.eye(3) * 1e-4, scan)
    assert base.pairs.tolist() == m.pairs.tolist()
    # without the fallback nothing is associated, and the mode says so
    cfg.ekf.indoor.corner_fallback = False
    obs = _observer(cam, [[2.4, 0.3], [2.0, -1.5]], cfg)
    assert obs.measure(np.zeros(3), np.eye(3) * 1e-4, scan) is None and obs.last_mode == ""


def test_qr_pose_covariance_matches_finite_differences():
    K, ext = CameraIntrinsics(), CameraExtrinsics()
    icfg = load_config(None).ekf.indoor
    q_c = np.array([0.3, 0.0, 2.0])
    b, r, _ = bearing_range(q_c, ext)
    det = QRDetection("Q", np.zeros((4, 2)), np.zeros(2))
    o = QRObservation("Q", det, q_c, 0.0, float(b), float(r), np.full((4, 3), np.nan))
    th, sy = 0.7, 0.02
    R = qr_pose_covariance(o, th, ext, K, icfg, sy)
    assert np.all(np.linalg.eigvalsh(R) > 0)

    from hybridloc_cli.features.qr import robot_position_from_qr

    def p(rr, bb, tt):
        return robot_position_from_qr((3.0, 4.0), rr, bb, tt, ext)

    eps = 1e-6
    J = np.column_stack(
        [
            (p(r + eps, b, th) - p(r - eps, b, th)) / (2 * eps),
            (p(r, b + eps, th) - p(r, b - eps, th)) / (2 * eps),
            (p(r, b, th + eps) - p(r, b, th - eps)) / (2 * eps),
        ]
    )
    sr = np.hypot(icfg.depth_sigma_k * 4.0, icfg.depth_bias_sigma_m)
    S = np.diag([sr**2, (icfg.pixel_sigma_px / K.fx) ** 2, sy**2])
    assert R[:2, :2] == pytest.approx(J @ S @ J.T, rel=1e-5, abs=1e-12)
    assert R[:2, 2] == pytest.approx(J[:, 2] * sy**2, rel=1e-5)


@pytest.mark.parametrize(
    "name,camera,lidar",
    [
        ("indoor_all", True, True),
        ("indoor_imu_enc", False, False),
        ("indoor_rgbd", True, False),
        ("indoor_lidar", False, True),
    ],
)
def test_ablation_configs(name, camera, lidar):
    cfg = load_config(CONFIGS / f"{name}.yaml")
    assert cfg.ekf.indoor.use_camera is camera and cfg.ekf.indoor.use_lidar is lidar
    assert cfg.ekf.disagreement_threshold_m == pytest.approx(0.2)  # D_ther = 200 mm


@pytest.fixture(scope="module")
def lab_c(tmp_path_factory):
    out = tmp_path_factory.mktemp("ekf") / "c"
    simulate_indoor(out, IndoorSimConfig(seed=2, locations=("C",), repeats=1, rate_hz=2.0))
    return out


def _run(scen, config, out, methods):
    from hybridloc_cli.cli.main import main

    main(["-q", "run", str(scen), "--config", str(config), "--methods", methods, "--out", str(out)])
    return {m: pd.read_csv(out / m / "estimates.csv") for m in methods.split(",")}


def test_malfunction_at_c_is_switched_off(lab_c, tmp_path):
    """At location C the cart hides the code's corner and adds L-shapes next to the code: Eq. 9 picks a wrong
    corner; the switch must then give the LiDAR weight 0 (Fig. 12) and the estimate stays accurate."""
    est = _run(lab_c, CONFIGS / "indoor_all.yaml", tmp_path / "r", "ekf")["ekf"]
    f = pd.read_csv(lab_c / "frames.csv")
    est = est.merge(f[["frame", "spurious_corner"]], on="frame")
    sw = est[est.switched.astype(bool)]
    assert len(sw) >= 3
    assert (sw.alpha_lidar == 0.0).mean() > 0.9 and (sw.spurious_corner == 1).mean() > 0.9
    both = est[np.isfinite(est.alpha_lidar) & ~est.switched.astype(bool) & (est.alpha_camera > 0)]
    assert np.allclose(both.alpha_lidar + both.alpha_camera, 1.0) and (both.alpha_lidar > 0).any()
    err = np.hypot(est.easting_m - est.gt_easting_m, est.northing_m - est.gt_northing_m)
    assert err[est.location == "C"].mean() < 0.05


@pytest.mark.slow  # three EKF runs
def test_ablations_order_like_fig13(lab_c, tmp_path):
    mae = {}
    for name in ("indoor_imu_enc", "indoor_rgbd", "indoor_all"):
        e = _run(lab_c, CONFIGS / f"{name}.yaml", tmp_path / name, "ekf")["ekf"]
        e = e[e.location == "C"]
        mae[name] = np.mean(np.hypot(e.easting_m - e.gt_easting_m, e.northing_m - e.gt_northing_m))
    # dead reckoning from the 0.5 m prior never improves; the camera corrects it; the full fusion is best
    assert mae["indoor_imu_enc"] > 2 * mae["indoor_rgbd"] and mae["indoor_all"] <= mae["indoor_rgbd"] * 1.1


@pytest.mark.slow
def test_ekf_beats_amcl_on_ubot_lab(tmp_path):
    """Brief target: on ubot-lab the EKF's MAE is below AMCL's in x and in y (all four locations)."""
    scen = tmp_path / "lab"
    simulate_indoor(scen, IndoorSimConfig(seed=0, repeats=2, rate_hz=3.0))
    est = _run(scen, CONFIGS / "indoor_all.yaml", tmp_path / "r", "ekf,amcl")
    mae = {
        m: (np.mean(np.abs(e.easting_m - e.gt_easting_m)), np.mean(np.abs(e.northing_m - e.gt_northing_m)))
        for m, e in est.items()
    }
    assert mae["ekf"][0] < mae["amcl"][0] and mae["ekf"][1] < mae["amcl"][1], mae
