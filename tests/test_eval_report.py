"""The eval command and its files: report, metrics.json, plots, tables in every format, exports."""

from __future__ import annotations

import io
import json

import numpy as np
import pandas as pd
import pytest
import shapely
from PIL import Image
from test_eval_support import E0, N0, rotated_rect, synthetic_run, write_results

from hybridloc_cli.cli.main import main
from hybridloc_cli.evaluation.export import export_results
from hybridloc_cli.evaluation.metrics import METRIC_KEYS, evaluate
from hybridloc_cli.evaluation.plots import plot_trajectory, write_plots
from hybridloc_cli.evaluation.report import write_report
from hybridloc_cli.evaluation.tables import INTERVAL_ROWS, metric_frame, render, render_method_table
from hybridloc_cli.maps.projection import to_map
from hybridloc_cli.types import Building, BuildingMap, Facades


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    return synthetic_run(
        tmp_path_factory.mktemp("eval") / "run", np.random.default_rng(11), n=40, locations=True
    )


def _cli(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
        raise SystemExit(0)
    out = capsys.readouterr()
    return exc.value.code or 0, out.out, out.err


def _not_blank(path):
    img = np.asarray(Image.open(path).convert("L"), dtype=float)
    assert img.shape[0] > 200 and img.shape[1] > 200
    assert img.std() > 5.0, f"{path.name} looks blank"


# ------------------------------------------------------------------------------------------ report
def test_report_files_exist_and_are_not_empty(run_dir):
    files = write_report(evaluate(run_dir))
    assert files.metrics_json == run_dir / "metrics.json" and files.report_md == run_dir / "report.md"
    names = sorted(p.name for p in files.plots)
    assert names == sorted(
        ["trajectory.png", "errors.png", "set_size.png", "integrity.png", "runtime.png", "mae.png"]
    )
    for p in (files.metrics_json, files.report_md, *files.plots):
        assert p.is_file() and p.stat().st_size > 0
    for p in files.plots:
        _not_blank(p)
    md = files.report_md.read_text()
    assert "| Encloses ground truth pose |" in md and "| Result outside feasible pose sets |" in md
    assert "hybrid: 1 × LinAlgError: singular matrix" in md
    for p in files.plots:  # the report links every plot, relative to itself
        assert f"](plots/{p.name})" in md
    data = json.loads(files.metrics_json.read_text())
    assert set(METRIC_KEYS) <= set(data["methods"]["hybrid"])
    assert set(data["locations"]["ekf"]) == {"A", "B", "C", "D"}


def test_synthetic_numbers_are_the_expected_ones(run_dir):
    """The builder puts the truth in every hybrid set except frames 11 (empty_set) and 13 (failed), the
    hybrid estimate inside its set, and the unbounded estimate 6 m off on every 9th frame."""
    m = evaluate(run_dir).methods
    assert m["hybrid"].containment_pct == pytest.approx(100 * 38 / 40)
    assert m["hybrid"].outside_feasible_pct == 0.0
    assert (m["hybrid"].frames_empty_set, m["hybrid"].frames_failed, m["hybrid"].frames_no_facades) == (
        1,
        1,
        1,
    )
    assert m["unbounded"].max_translation_error_m > 5.5
    # "outside the feasible sets", recomputed here from the files: judged are the 38 frames where hybrid has
    # a set (all but 11 and 13); the 6 m divergences of frames 4, 22, 31 (13 is hybrid's failed frame) are
    # outside, and so are the frames whose 0.4 m noise left the narrow set
    outside = _outside_hybrid_sets(run_dir, "unbounded")
    assert m["unbounded"].outside_feasible_frames == len(outside) == 38
    assert {4, 22, 31} <= {f for f, out in outside.items() if out}
    assert m["unbounded"].outside_feasible_pct == pytest.approx(100 * np.mean(list(outside.values())))
    assert m["hybrid"].outside_feasible_pct == 0.0 and not any(_outside_hybrid_sets(run_dir, "hybrid").values())


def _outside_hybrid_sets(run_dir, method) -> dict[int, bool]:
    """Per judged frame: is ``method``'s estimate outside hybrid's set (position > 1 mm from the polygon or
    yaw outside [θ] modulo 2π)? Written out directly from the CSV files (independent of metrics.py)."""
    h = pd.read_csv(run_dir / "hybrid" / "estimates.csv").set_index("frame")
    e = pd.read_csv(run_dir / method / "estimates.csv").set_index("frame")
    out = {}
    for f, r in e.iterrows():
        wkt = h.polygon_wkt.get(f)
        if not isinstance(wkt, str) or not np.isfinite(r.easting_m):
            continue
        far = shapely.from_wkt(wkt).distance(shapely.Point(r.easting_m, r.northing_m)) > 1e-3
        lo, hi = h.theta_lo_rad[f], h.theta_hi_rad[f]
        off_yaw = np.mod(r.yaw_rad - lo, 2 * np.pi) > hi - lo + 1e-9
        out[int(f)] = bool(far or off_yaw)
    return out


def test_slam_reference_is_marked_in_titles(tmp_path):
    rows = [
        {
            "frame": 0,
            "timestamp_s": 0.0,
            "status": "ok",
            "easting_m": E0,
            "northing_m": N0,
            "yaw_rad": 0.0,
            "gt_easting_m": E0,
            "gt_northing_m": N0,
            "gt_yaw_rad": 0.0,
        }
    ]
    met = evaluate(write_results(tmp_path, {"amcl": rows}, run={"truth": "slam-reference"}))
    for fmt in ("table", "md", "latex"):
        assert "SLAM" in render(met, fmt) and "not independent truth" in render(met, fmt)
    assert "SLAM-corrected reference poses" in write_report(met, plots=False).report_md.read_text()


# ------------------------------------------------------------------------------------------ tables
def test_tables_put_methods_in_columns_in_the_papers_order(run_dir):
    met = evaluate(run_dir)
    md = render_method_table(met, "md", INTERVAL_ROWS, heading="")
    header = md.splitlines()[0]
    assert header == "| Method | Bounded (hybrid) | Unbounded | MCL | EKF |"
    assert len(md.splitlines()) == 2 + len(INTERVAL_ROWS)
    tex = render(met, "latex")
    assert r"\begin{tabular}{lrrrr}" in tex and r"\,\%" in tex and "$^\\circ$" in tex
    assert " % " not in tex.replace(r"\%", "")  # every percent sign escaped
    text = render(met, "table")
    assert "Translation RMSE" in text and "Bounded (hybrid)" in text


def test_csv_is_machine_readable_and_matches_metrics(run_dir):
    met = evaluate(run_dir)
    df = pd.read_csv(io.StringIO(render(met, "csv")), index_col="method")
    assert list(df.index) == ["hybrid", "unbounded", "mcl", "ekf"]
    assert set(METRIC_KEYS) <= set(df.columns)
    assert df.loc["mcl", "rmse_translation_m"] == pytest.approx(
        met.methods["mcl"].rmse_translation_m, rel=1e-8
    )
    assert np.isnan(df.loc["mcl", "containment_pct"])
    raw = metric_frame(met, ["rmse_translation_m", "containment_pct"])
    assert raw.loc["containment_pct", "hybrid"] == pytest.approx(95.0)


# ------------------------------------------------------------------------------------------ CLI
def test_cli_json_parses_with_design_keys(run_dir, capsys):
    code, out, err = _cli(["eval", str(run_dir), "--format", "json", "--no-plots"], capsys)
    assert code == 0
    data = json.loads(out)
    assert set(data["methods"]) == {"hybrid", "unbounded", "mcl", "ekf"}
    for name, values in data["methods"].items():
        assert set(METRIC_KEYS) <= set(values), name
    assert "runtime_iht_s" in data["methods"]["hybrid"] and "runtime_fusion_s" in data["methods"]["ekf"]
    assert "metrics.json" in err


def test_cli_directory_without_estimates_is_one_line_error(tmp_path, capsys):
    write_results(tmp_path, {})
    code, out, err = _cli(["eval", str(tmp_path), "--no-plots"], capsys)
    assert code == 1 and out == ""
    assert err.startswith("Error: ") and "no <method>/estimates.csv" in err and err.count("\n") == 1
    assert "Traceback" not in err


def test_cli_bad_export_names_the_option(run_dir, capsys):
    code, _, err = _cli(["eval", str(run_dir), "--export", "tum,ply"], capsys)
    assert code == 2 and "--export" in err and "tum, kitti, kitti-devkit, geojson" in err


def test_cli_md_with_exports(run_dir, capsys):
    code, out, _ = _cli(
        ["-q", "eval", str(run_dir), "--format", "md", "--no-plots", "--export", "tum"], capsys
    )
    assert code == 0 and out.startswith("### Evaluation of") and "| Translation RMSE |" in out
    assert (run_dir / "export" / "hybrid.tum").is_file()


# ------------------------------------------------------------------------------------------ exports
def test_tum_and_kitti_exports_round_trip(run_dir, tmp_path):
    met = evaluate(run_dir)
    export_results(met, ["tum", "kitti"], tmp_path)
    t = met.per_frame["hybrid"]
    est = t[t["has_estimate"]]
    tum = np.loadtxt(tmp_path / "hybrid.tum")  # '#' header skipped like evo does
    assert tum.shape == (len(est), 8)
    assert (tmp_path / "hybrid.tum").read_text().splitlines()[0] == "# timestamp tx ty tz qx qy qz qw"
    np.testing.assert_allclose(tum[:, 0], est["timestamp_s"], atol=1e-6)
    np.testing.assert_allclose(tum[:, 1:3], est[["easting_m", "northing_m"]], atol=1e-6)
    np.testing.assert_allclose(np.linalg.norm(tum[:, 4:], axis=1), 1.0, atol=1e-8)
    yaw = 2 * np.arctan2(tum[:, 6], tum[:, 7])
    np.testing.assert_allclose(np.angle(np.exp(1j * (yaw - est["yaw_rad"].to_numpy()))), 0.0, atol=1e-8)
    gt = np.loadtxt(tmp_path / "groundtruth.tum")
    assert gt.shape == (40, 8)

    kitti = np.loadtxt(tmp_path / "hybrid.kitti.txt")
    kgt = np.loadtxt(tmp_path / "hybrid.gt.kitti.txt")
    frames = np.loadtxt(tmp_path / "hybrid.kitti.frames", dtype=int)
    assert kitti.shape == kgt.shape == (len(frames), 12) and len(frames) == len(est)
    R = kitti.reshape(-1, 3, 4)[:, :, :3]
    np.testing.assert_allclose(R @ R.transpose(0, 2, 1), np.broadcast_to(np.eye(3), R.shape), atol=1e-8)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-8)
    np.testing.assert_allclose(kgt[:, [3, 7]], est[["gt_easting_m", "gt_northing_m"]], atol=1e-6)
    np.testing.assert_allclose(np.arctan2(kitti[:, 4], kitti[:, 0]), est["yaw_rad"], atol=1e-8)


def test_geojson_sets_in_wgs84_one_feature_per_frame(run_dir, tmp_path):
    met = evaluate(run_dir)
    (path,) = [p for p in export_results(met, ["geojson"], tmp_path) if p.suffix == ".geojson"]
    assert path.name == "hybrid.sets.geojson"  # only methods with sets
    data = json.loads(path.read_text())
    feats = data["features"]
    t = met.per_frame["hybrid"]
    assert [f["properties"]["frame"] for f in feats] == t["frame"].tolist()
    failed = next(f for f in feats if f["properties"]["status"] == "failed")
    assert failed["geometry"] is None and "LinAlgError" in failed["properties"]["message"]
    f0 = feats[0]
    assert {"frame", "status", "theta_lo_rad", "theta_hi_rad"} <= set(f0["properties"])
    assert f0["properties"]["theta_lo_rad"] == pytest.approx(t["theta_lo_rad"].iloc[0])
    poly = shapely.geometry.shape(f0["geometry"])
    lon, lat = np.asarray(poly.exterior.coords).T
    assert np.all((8.0 < lon) & (lon < 9.0)) and np.all((48.5 < lat) & (lat < 49.5))  # Karlsruhe, lon first
    assert poly.exterior.is_ccw  # RFC 7946 right-hand rule
    e, n = to_map("EPSG:32632", lat, lon)
    back = shapely.Polygon(np.column_stack([e, n]))
    assert back.hausdorff_distance(t["geometry"].iloc[0]) < 1e-6


# ------------------------------------------------------------------------------------------ plots
def test_trajectory_is_drawn_over_a_map(run_dir, tmp_path):
    fp = [rotated_rect(E0 + dx, N0 + dy, 8.0, 5.0, 0.2) for dx, dy in ((0, 0), (-20, -5), (25, 8))]
    fp.append(shapely.box(E0 + 5000, N0, E0 + 5010, N0 + 10))  # far away: culled
    a1 = np.array([[E0 - 70, N0 - 40], [E0 + 70, N0 - 40]])  # two walls around the loop, inside the view
    a2 = np.array([[E0 + 70, N0 - 40], [E0 + 70, N0 + 40]])
    bmap = BuildingMap(
        crs="EPSG:32632",
        source="test",
        format="test",
        buildings=tuple(Building(str(i), f) for i, f in enumerate(fp)),
        facades=Facades(a1, a2, np.zeros(2, dtype=int)),
    )
    met = evaluate(run_dir)
    p = plot_trajectory(met, tmp_path / "trajectory_map.png", bmap, every=5)
    _not_blank(p)
    walls_only = BuildingMap("EPSG:32632", "test", "test", (), Facades(a1, a2, np.zeros(2, dtype=int)))
    _not_blank(plot_trajectory(met, tmp_path / "trajectory_walls.png", walls_only))


def test_plots_without_sets_or_locations(tmp_path):
    rows = [
        {
            "frame": i,
            "timestamp_s": float(i),
            "status": "ok",
            "easting_m": E0 + i,
            "northing_m": N0,
            "yaw_rad": 0.0,
            "gt_easting_m": E0 + i + 0.1,
            "gt_northing_m": N0,
            "gt_yaw_rad": 0.01,
            "runtime_s": 0.01,
        }
        for i in range(10)
    ]
    met = evaluate(write_results(tmp_path, {"mcl": rows}))
    names = sorted(p.name for p in write_plots(met, tmp_path / "plots"))
    assert names == ["errors.png", "runtime.png", "trajectory.png"]


def test_values_are_formatted_like_the_papers():
    from hybridloc_cli.evaluation.tables import format_value

    assert format_value(99.8, "pct") == "99.8 %" and format_value(99.8, "pct", style="latex") == r"99.8\,\%"
    assert format_value(0.237, "m") == "0.237 m" and format_value(0.052, "m", 0.004) == "0.052 ± 0.004 m"
    assert format_value(1.8, "deg") == "1.800°" and format_value(2.09, "s") == "2.09 s"
    assert format_value(0.036, "s") == "0.036 s" and format_value(0.0095, "s") == "9.5 ms"
    assert format_value(None, "m") == "–" and format_value(float("nan"), "pct", style="latex") == "--"


def test_report_notes_stage_times_that_exceed_the_runtime(tmp_path):
    """A method reusing another's stages (unbounded reuses hybrid's feasible set) is flagged in report.md."""
    rows = [
        {
            "frame": i,
            "timestamp_s": float(i),
            "status": "ok",
            "easting_m": E0,
            "northing_m": N0,
            "yaw_rad": 0.0,
            "gt_easting_m": E0,
            "gt_northing_m": N0,
            "gt_yaw_rad": 0.0,
            "runtime_s": 0.001,
            "t_boxes_s": 0.02,
        }
        for i in range(3)
    ]
    met = evaluate(write_results(tmp_path, {"unbounded": rows}, stages={"unbounded": ("boxes",)}))
    md = write_report(met, plots=False).report_md.read_text()
    assert (
        "## Notes on the result files" in md and "unbounded: its t_<stage>_s columns add up to 0.02 s" in md
    )
