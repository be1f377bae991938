"""Exports users take to other tools: evo on the TUM files against an independent ground truth of the same drive,
the KITTI devkit convention, GeoJSON sets read by geopandas, ``<method>/errors.csv``, vector plots."""

from __future__ import annotations

import datetime as dt
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from hybridloc_cli.cli.main import main
from hybridloc_cli.config import build_config
from hybridloc_cli.config.simulation import SimulationConfig
from hybridloc_cli.evaluation.export import ERRORS_COLUMNS, devkit_rows, export_results, write_errors
from hybridloc_cli.evaluation.metrics import evaluate
from hybridloc_cli.evaluation.runner import run
from hybridloc_cli.simulation import simulate
from hybridloc_cli.types import wrap_angle

CRS = "EPSG:32632"


@pytest.fixture(scope="module")
def drive_run(tmp_path_factory):
    """A simulated 20-frame drive run with ``prior`` (sets) and ``mcl`` on its KITTI raw copy."""
    cfg = SimulationConfig.model_validate(
        {"frames": 20, "seed": 5, "city": {"blocks_x": 2, "blocks_y": 2}, "map_error": {"model": "osm"}}
    )
    sc = simulate(cfg, tmp_path_factory.mktemp("sc") / "drive")
    raw = sc / "2011_09_26" / "2011_09_26_drive_0001_sync"
    out = tmp_path_factory.mktemp("run") / "r"
    rc = build_config({"map": {"path": str(sc / "map.osm")}, "prior": {"path": str(sc / "priors.csv")}})
    run(raw, rc, out, methods=["prior", "mcl"])
    return sc, raw, out


def _cli(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
        raise SystemExit(0)
    out = capsys.readouterr()
    return exc.value.code or 0, out.out, out.err


def _independent_groundtruth_tum(sc: Path, raw: Path, path: Path) -> Path:
    """groundtruth TUM written from the simulator's truth.csv poses and the drive's timestamps.txt strings
    (parsed here with datetime, read as UTC), quaternion from the yaw by hand."""
    truth = pd.read_csv(sc / "truth.csv")
    stamps = [s for s in (raw / "oxts" / "timestamps.txt").read_text().split("\n") if s]
    t = [dt.datetime.strptime(s[:26], "%Y-%m-%d %H:%M:%S.%f").replace(tzinfo=dt.UTC).timestamp() for s in stamps]
    with open(path, "w") as fh:
        for ti, (_, r) in zip(t, truth.iterrows(), strict=True):
            h = r.yaw_rad / 2
            fh.write(f"{ti:.6f} {r.easting_m:.6f} {r.northing_m:.6f} 0 0 0 {np.sin(h):.12f} {np.cos(h):.12f}\n")
    return path


def _evo_ape_rmse(gt: Path, est: Path, home: Path) -> float:
    evo = Path(sys.executable).with_name("evo_ape")
    env = {**os.environ, "HOME": str(home)}  # evo writes its settings under ~/.evo
    res = subprocess.run([str(evo), "tum", str(gt), str(est)], capture_output=True, text=True, env=env, check=True)
    return float(re.search(r"^\s*rmse\s+([0-9.eE+-]+)", res.stdout, re.M).group(1))


def test_evo_ape_on_the_tum_export_reports_evals_rmse(drive_run, tmp_path):
    sc, raw, out = drive_run
    met = evaluate(out)
    files = export_results(met, ["tum"], tmp_path / "export")
    assert tmp_path / "export" / "mcl.tum" in files
    gt = _independent_groundtruth_tum(sc, raw, tmp_path / "independent.tum")
    rmse = _evo_ape_rmse(gt, tmp_path / "export" / "mcl.tum", tmp_path)
    want = met.methods["mcl"].rmse_translation_m
    assert want > 0.05  # MCL is not exact: the comparison means something
    assert rmse == pytest.approx(want, rel=0.01)
    # and against our own groundtruth.tum
    assert _evo_ape_rmse(tmp_path / "export" / "groundtruth.tum", tmp_path / "export" / "mcl.tum", tmp_path) == (
        pytest.approx(want, rel=0.01)
    )


def test_kitti_devkit_export_against_pykitti_calibration(drive_run, tmp_path):
    import pykitti

    sc, raw, out = drive_run
    met = evaluate(out)
    export_results(met, ["kitti-devkit"], tmp_path)
    est = np.loadtxt(tmp_path / "mcl.devkit.txt").reshape(-1, 3, 4)
    gt = np.loadtxt(tmp_path / "mcl.gt.devkit.txt").reshape(-1, 3, 4)
    frames = np.loadtxt(tmp_path / "mcl.kitti.frames", dtype=int)
    assert est.shape == gt.shape == (20, 3, 4) and frames.tolist() == list(range(20))
    np.testing.assert_allclose(gt[0], np.eye(4)[:3], atol=1e-9)  # relative to the first frame
    # the reference: pykitti's own T_cam0_velo (rectified cam0) and truth.csv's LiDAR poses
    calib = pykitti.raw(str(raw.parent.parent), "2011_09_26", "0001").calib
    truth = pd.read_csv(sc / "truth.csv")

    def T(x, y, yaw):
        c, s = np.cos(yaw), np.sin(yaw)
        return np.array([[c, -s, 0, x], [s, c, 0, y], [0, 0, 1, 0], [0, 0, 0, 1.0]])

    Tc = calib.T_cam0_velo
    T0 = T(truth.easting_m[0], truth.northing_m[0], truth.yaw_rad[0])
    for i in (1, 10, 19):
        Ti = T(truth.easting_m[i], truth.northing_m[i], truth.yaw_rad[i])
        want = Tc @ np.linalg.inv(T0) @ Ti @ np.linalg.inv(Tc)
        np.testing.assert_allclose(gt[i], want[:3], atol=2e-3)  # truth.csv vs the OXTS truth of eval: < 1 mm
    # devkit convention: cam0 looks along z; a forward drive on level ground has z growing, y (down) about
    # constant (the camera's 0.85° pitch against the LiDAR: 1.5 % of the distance)
    assert gt[-1, 2, 3] > 5.0 and abs(gt[-1, 1, 3]) < 0.02 * gt[-1, 2, 3]
    R = est[:, :, :3]
    # rotations (the calibration itself is orthonormal to its 7 printed digits only)
    np.testing.assert_allclose(R @ R.transpose(0, 2, 1), np.broadcast_to(np.eye(3), R.shape), atol=1e-6)


def test_devkit_rows_without_calibration_use_the_nominal_axes():
    from hybridloc_cli.evaluation.export import NOMINAL_T_CAM0_VELO

    rows = devkit_rows(np.array([5e5, 5e5 + 3.0]), np.array([5.4e6, 5.4e6]), np.array([0.0, 0.0]), NOMINAL_T_CAM0_VELO)
    # 3 m along the LiDAR's x (forward) is 3 m along cam0's z
    np.testing.assert_allclose(rows[1].reshape(3, 4)[:, 3], [0.0, 0.0, 3.0], atol=1e-9)


def test_geojson_sets_are_wgs84_polygons_at_the_drive(drive_run, tmp_path):
    import geopandas as gpd
    import shapely

    sc, _, out = drive_run
    export_results(evaluate(out), ["geojson"], tmp_path)
    gdf = gpd.read_file(tmp_path / "prior.sets.geojson")
    assert gdf.crs.to_epsg() == 4326 and len(gdf) == 20
    assert set(gdf.geometry.geom_type) == {"Polygon"} and gdf.geometry.is_valid.all()
    truth = pd.read_csv(sc / "truth.csv")
    lon0, lat0 = truth.lon.mean(), truth.lat.mean()
    b = gdf.total_bounds  # within a few hundred metres of the drive
    assert lon0 - 0.01 < b[0] < b[2] < lon0 + 0.01 and lat0 - 0.01 < b[1] < b[3] < lat0 + 0.01
    # the prior box contains the truth, in WGS84 as in UTM
    inside = [g.contains(shapely.Point(lo, la)) for g, lo, la in zip(gdf.geometry, truth.lon, truth.lat, strict=True)]
    assert all(inside)


def test_errors_csv(drive_run, capsys):
    _, _, out = drive_run
    code, stdout, _ = _cli(["-q", "eval", str(out), "--no-plots", "--format", "json"], capsys)
    assert code == 0
    metrics = json.loads(stdout)["methods"]
    est = pd.read_csv(out / "mcl" / "estimates.csv")
    err = pd.read_csv(out / "mcl" / "errors.csv")
    assert tuple(err.columns) == ERRORS_COLUMNS and len(err) == len(est)
    np.testing.assert_array_equal(err.frame, est.frame)
    np.testing.assert_array_equal(err.timestamp_s, est.timestamp_s)  # full precision, the dataset's clock
    np.testing.assert_allclose(err.error_x_m, est.easting_m - est.gt_easting_m, atol=1e-12)
    np.testing.assert_allclose(err.error_y_m, est.northing_m - est.gt_northing_m, atol=1e-12)
    np.testing.assert_allclose(err.error_m, np.hypot(err.error_x_m, err.error_y_m), atol=1e-12)
    np.testing.assert_allclose(err.yaw_error_deg, np.rad2deg(wrap_angle(est.yaw_rad - est.gt_yaw_rad)), atol=1e-9)
    assert np.sqrt(np.mean(err.error_m**2)) == pytest.approx(metrics["mcl"]["rmse_translation_m"], rel=1e-12)


def test_errors_csv_only_where_truth_is_known(drive_run, tmp_path):
    _, _, out = drive_run
    met = evaluate(out)
    assert {p.parent.name for p in write_errors(met, tmp_path)} == {"prior", "mcl"}


@pytest.mark.parametrize(("fmt", "magic"), [("svg", b"<svg"), ("pdf", b"%PDF")])
def test_vector_plots(drive_run, tmp_path, fmt, magic, capsys):
    _, _, out = drive_run
    assert _cli(["-q", "eval", str(out), "--plot-format", fmt], capsys)[0] == 0
    plots = sorted((out / "plots").glob(f"*.{fmt}"))
    assert {p.stem for p in plots} >= {"trajectory", "errors"}
    for p in plots:
        assert magic in p.read_bytes()[:2000]
    assert f"plots/trajectory.{fmt}" in (out / "report.md").read_text()


def test_bad_plot_format_names_the_option(drive_run, capsys):
    _, _, out = drive_run
    code, _, err = _cli(["eval", str(out), "--plot-format", "jpg"], capsys)
    assert code == 2 and "--plot-format" in err
