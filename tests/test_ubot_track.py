"""``hybrid-track`` with the scan-to-grid contractor on simulated ubot-lab runs (``configs/indoor_lab_track.yaml``,
docs/indoor.md "Interval tracking on ubot-lab"): the odometry bounds a scenario declares enclose its encoder + IMU
odometry's true errors, the loader hands them to the tracker, and on a short run the truth is in every tracked
set without a re-initialisation."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml
from shapely import wkt
from shapely.geometry import Point

from hybridloc_cli.cli.main import main
from hybridloc_cli.config import load_config
from hybridloc_cli.datasets import detect, open_dataset
from hybridloc_cli.evaluation.runner import prepare
from hybridloc_cli.geometry.se2 import OdometryBounds, between, wrap_angle
from hybridloc_cli.simulation.indoor import ImuParams, IndoorSimConfig, RobotParams, simulate_indoor

CONFIG = Path(__file__).resolve().parents[1] / "configs" / "indoor_lab_track.yaml"
#: a short lab run: the D → A transit (turns and straight drives) and a round trip at each (~1 min, no images)
SHORT = {"locations": ("D", "A"), "repeats": 1, "camera_every": 100000}


@pytest.fixture(scope="module")
def lab(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("ubot") / "lab"
    simulate_indoor(out, IndoorSimConfig(seed=3, **SHORT))
    return out


def _errors(path: Path) -> tuple[np.ndarray, np.ndarray, OdometryBounds]:
    ds = open_dataset(detect(path), None, "local", np.random.default_rng(0))
    ob = yaml.safe_load((path / "scenario.yaml").read_text())["odometry_bounds"]
    bounds = OdometryBounds(ob["trans_bound_frac"], ob["trans_bound_m"], float(np.deg2rad(ob["yaw_bound_deg"])))
    gt = ds.df[["gt_x_m", "gt_y_m", "gt_yaw_rad"]].to_numpy(float)
    true = between(gt[:-1], gt[1:])
    err = np.array([ds.odometry(i).delta for i in range(1, len(gt))]) - true
    err[:, 2] = wrap_angle(err[:, 2])
    return true, err, bounds


@pytest.mark.parametrize("variant", ["default", "worse-sensors"])
def test_declared_odometry_bounds_enclose_the_true_increments(tmp_path, lab, variant):
    """Every frame increment's error (encoder + IMU odometry − truth) is inside the bounds scenario.yaml declares,
    for the default error model and for one with 5× the IMU bias, 3× the slip and 5× the calibration errors (the
    bounds follow the model); and the bounds are not vacuous (the yaw error uses a good share of its bound)."""
    if variant == "default":
        path = lab
    else:
        path = tmp_path / "lab"
        simulate_indoor(path, IndoorSimConfig(
            seed=5, **SHORT, robot=RobotParams(scale_error_left=0.02, scale_error_right=-0.015, slip_sigma=0.09),
            imu=ImuParams(bias_rad_s=0.02)))
    true, err, bounds = _errors(path)
    bt, by = bounds.translation_bound(true), bounds.yaw_bound(true)
    assert np.all(np.abs(err[:, :2]) <= bt[:, None]), np.max(np.abs(err[:, :2]) / bt[:, None], axis=0)
    assert np.all(np.abs(err[:, 2]) <= by), np.max(np.abs(err[:, 2]) / by)
    assert np.max(np.abs(err[:, 2]) / by) > 0.15
    assert np.max(np.abs(err[:, :2]) / bt[:, None]) > 0.05


def test_the_loader_declares_the_scenarios_odometry_bounds(lab):
    """The run's odometry section is the scenario's (configs/indoor_lab_track.yaml sets none); a config's own
    odometry section wins."""
    ob = yaml.safe_load((lab / "scenario.yaml").read_text())["odometry_bounds"]
    odo = prepare(lab, load_config(CONFIG), methods=["hybrid-track"]).context.config.odometry
    assert odo.trans_bound_frac == ob["trans_bound_frac"] and odo.trans_bound_m == ob["trans_bound_m"]
    assert odo.yaw_bound_deg == ob["yaw_bound_deg"] and 0 < odo.yaw_bound_deg < 1
    own = load_config(CONFIG, {"odometry.yaw_bound_deg": 2.0})
    assert prepare(lab, own, methods=["hybrid-track"]).context.config.odometry.yaw_bound_deg == 2.0


def test_a_bad_declared_bound_is_a_one_line_error(tmp_path, lab, capsys):
    import shutil

    bad = tmp_path / "bad"
    shutil.copytree(lab, bad)
    meta = yaml.safe_load((bad / "scenario.yaml").read_text())
    meta["odometry_bounds"]["yaw_bound_deg"] = -1.0
    (bad / "scenario.yaml").write_text(yaml.safe_dump(meta, sort_keys=False))
    with pytest.raises(SystemExit) as exc:
        main(["-q", "run", str(bad), "--methods", "hybrid-track", "--config", str(CONFIG), "--frames", "0:1",
              "--out", str(tmp_path / "res")])
    assert exc.value.code != 0
    err = capsys.readouterr().err.strip()
    assert "odometry_bounds.yaw_bound_deg: expected a number ≥ 0, got -1.0" in err and len(err.splitlines()) == 1


def test_hybrid_track_on_a_short_lab_run_holds_the_truth(tmp_path, lab):
    """``hybridloc run LAB --methods hybrid-track --config configs/indoor_lab_track.yaml`` over the end of the
    D → A transit and the arrival at A (18 frames: a turn, straight drives, the start of the round trips): the
    truth is inside every tracked set (position and orientation), every set after the first is carried, no
    re-initialisation."""
    df = pd.read_csv(lab / "frames.csv", keep_default_na=False)
    first_a = int(df.frame[df.location == "A"].min())
    a, b = first_a - 10, first_a + 8
    out = tmp_path / "res"
    main(["-q", "run", str(lab), "--methods", "hybrid-track", "--config", str(CONFIG), "--frames", f"{a}:{b}",
          "--out", str(out)])
    est = pd.read_csv(out / "hybrid-track" / "estimates.csv")
    assert len(est) == b - a and (est.status == "ok").all(), est.status.value_counts()
    inside = [wkt.loads(p).buffer(1e-6).contains(Point(x, y))
              for p, x, y in zip(est.polygon_wkt, est.gt_easting_m, est.gt_northing_m, strict=True)]
    dyaw = np.angle(np.exp(1j * (est.gt_yaw_rad - est.theta_lo_rad)))
    in_arc = (dyaw >= -1e-9) & (dyaw <= est.theta_hi_rad - est.theta_lo_rad + 1e-9)
    assert np.all(inside) and np.all(in_arc), (np.flatnonzero(~np.array(inside)), np.flatnonzero(~in_arc))
    assert est.reinit.sum() == 0 and est.propagated.iloc[1:].all()
    err = np.hypot(est.easting_m - est.gt_easting_m, est.northing_m - est.gt_northing_m)
    assert err.max() < 0.1, err.max()
