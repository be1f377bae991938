"""The Python API (DESIGN §3): ``load_results``, ``evaluate``, ``load_sets`` agree with ``hybridloc eval``."""

from __future__ import annotations

import json
import math
import shutil
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest
import shapely

import hybridloc_cli as hl
from hybridloc_cli.cli.main import main
from hybridloc_cli.config import RunConfig
from hybridloc_cli.config.simulation import SimulationConfig
from hybridloc_cli.errors import ResultsError
from hybridloc_cli.evaluation.runner import run
from hybridloc_cli.results import BASE_COLUMNS, TRUTH_COLUMNS
from hybridloc_cli.simulation import simulate

METHODS = ["hybrid", "unbounded", "mcl", "prior"]


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    cfg = SimulationConfig.model_validate({"frames": 5, "seed": 7, "city": {"blocks_x": 2, "blocks_y": 2},
                                           "map_error": {"model": "osm"}})
    scenario = simulate(cfg, tmp_path_factory.mktemp("sc") / "drive")
    out = tmp_path_factory.mktemp("res") / "res"
    run(scenario, RunConfig(), out, methods=METHODS)
    return out


def _eval_json(path, capsys) -> dict:
    try:
        main(["eval", str(path), "--format", "json", "--no-plots"])
    except SystemExit as exc:
        assert exc.code in (0, None)
    return json.loads(capsys.readouterr().out)


def _close(a, b, tol=1e-9) -> bool:
    if a is None or b is None:
        return a is None and b is None
    if isinstance(a, bool | str) or isinstance(b, bool | str):
        return a == b
    return math.isclose(a, b, rel_tol=tol, abs_tol=tol)


def test_evaluate_is_eval_json(run_dir, capsys):
    ref = _eval_json(run_dir, capsys)["methods"]
    got = hl.evaluate(run_dir)
    assert list(got) == list(ref) == METHODS  # the papers' order
    for method, metrics in ref.items():
        assert set(got[method]) == set(metrics), method
        bad = {k: (got[method][k], v) for k, v in metrics.items() if not _close(got[method][k], v)}
        assert not bad, (method, bad)
    # the drive has truth: the numbers are real, not all None
    assert got["hybrid"]["containment_pct"] is not None and got["mcl"]["rmse_translation_m"] > 0


def test_load_results_rows_columns_and_errors(run_dir):
    df = hl.load_results(run_dir)
    assert isinstance(df, pd.DataFrame)
    assert len(df) == 5 * len(METHODS)
    assert list(df.columns[: 1 + len(BASE_COLUMNS)]) == ["method", *BASE_COLUMNS]
    assert {*TRUTH_COLUMNS, "message", "t_hough_s", "error_m", "yaw_error_deg"} <= set(df.columns)
    assert list(df.method.unique()) == METHODS
    for _, g in df.groupby("method"):
        assert list(g.frame) == [0, 1, 2, 3, 4]
    # the per-frame errors are the truth distances of the file's own columns
    est = df[np.isfinite(df.easting_m)]
    expected = np.hypot(est.easting_m - est.gt_easting_m, est.northing_m - est.gt_northing_m)
    assert np.allclose(est.error_m, expected, rtol=0, atol=1e-12)
    dyaw = np.rad2deg(np.abs(np.angle(np.exp(1j * (est.yaw_rad - est.gt_yaw_rad)))))
    assert np.allclose(est.yaw_error_deg, dyaw, atol=1e-9)
    # … and aggregate to eval's numbers
    metrics = hl.evaluate(run_dir)
    for method, g in df.groupby("method"):
        e = g.error_m.dropna().to_numpy()
        assert math.isclose(np.sqrt(np.mean(e**2)), metrics[method]["rmse_translation_m"], rel_tol=1e-9)
        assert math.isclose(g.yaw_error_deg.mean(), metrics[method]["mean_orientation_error_deg"], rel_tol=1e-9)
        assert math.isclose(g.runtime_s.mean(), metrics[method]["mean_runtime_s"], rel_tol=1e-9)


def test_load_results_without_truth_has_nan_errors(run_dir, tmp_path):
    copy = tmp_path / "notruth"
    shutil.copytree(run_dir, copy)
    for m in METHODS:
        p = copy / m / "estimates.csv"
        t = pd.read_csv(p, dtype=str, keep_default_na=False)
        t[list(TRUTH_COLUMNS)] = ""
        t.to_csv(p, index=False)
    df = hl.load_results(copy)
    assert len(df) == 5 * len(METHODS)
    assert df.error_m.isna().all() and df.yaw_error_deg.isna().all()
    assert hl.evaluate(copy)["mcl"]["rmse_translation_m"] is None


def test_load_sets_are_the_polygons_of_estimates_csv(run_dir):
    gdf = hl.load_sets(run_dir)
    import geopandas as gpd

    assert isinstance(gdf, gpd.GeoDataFrame)
    assert list(gdf.columns) == ["method", "frame", "geometry"]
    meta = json.loads((run_dir / "run.json").read_text())
    assert gdf.crs is not None and gdf.crs.to_string() == meta["crs"]
    assert {"hybrid", "prior"} <= set(gdf.method) and "mcl" not in set(gdf.method)
    for method in METHODS:
        raw = pd.read_csv(run_dir / method / "estimates.csv", dtype={"polygon_wkt": str})
        raw = raw[raw.polygon_wkt.notna() & (raw.polygon_wkt != "")]
        mine = gdf[gdf.method == method]
        assert list(mine.frame) == list(raw.frame), method
        for geom, wkt in zip(mine.geometry, raw.polygon_wkt, strict=True):
            assert shapely.equals_exact(geom, shapely.from_wkt(wkt), tolerance=0.0)
    # every set contains the truth where eval says so (the same geometry eval scores)
    hyb = gdf[gdf.method == "hybrid"]
    truth = pd.read_csv(run_dir / "hybrid" / "estimates.csv").set_index("frame").loc[hyb.frame]
    inside = shapely.distance(hyb.geometry.to_numpy(), shapely.points(truth.gt_easting_m, truth.gt_northing_m))
    assert (inside <= 1e-3).mean() * 100 >= hl.evaluate(run_dir)["hybrid"]["containment_pct"] - 1e-9


def test_local_crs_gives_no_crs_and_bad_crs_is_an_error(run_dir, tmp_path):
    copy = tmp_path / "local"
    shutil.copytree(run_dir, copy)
    meta = json.loads((copy / "run.json").read_text())
    (copy / "run.json").write_text(json.dumps({**meta, "crs": "local"}))
    assert hl.load_sets(copy).crs is None
    (copy / "run.json").write_text(json.dumps({**meta, "crs": "EPSG:nonsense"}))
    with pytest.raises(ResultsError, match=r"run\.json: crs 'EPSG:nonsense'"):
        hl.load_sets(copy)


def test_not_a_results_dir_raises_the_eval_message(tmp_path):
    for fn in (hl.load_results, hl.evaluate, hl.load_sets):
        with pytest.raises(ResultsError, match="no run.json"):
            fn(tmp_path)


def test_import_is_light():
    code = ("import sys, hybridloc_cli as hl; heavy = [m for m in ('pandas', 'geopandas', 'shapely', 'numpy', "
            "'hybridloc_cli.api') if m in sys.modules]; print(heavy); assert not heavy; "
            "assert callable(hl.load_results) and 'hybridloc_cli.api' in sys.modules")
    subprocess.run([sys.executable, "-c", code], check=True)
