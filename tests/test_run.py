"""``hybridloc run``: the results files of DESIGN §3, failing frames, --frames, --resume, and one-line errors
for bad input (exit 1, no traceback)."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
import shapely
import yaml
from cli_helpers import run_cli

from hybridloc_cli.cli.main import main
from hybridloc_cli.config import RunConfig, build_config
from hybridloc_cli.config.simulation import SimulationConfig
from hybridloc_cli.datasets.priors import read_priors
from hybridloc_cli.evaluation.runner import run
from hybridloc_cli.methods import METHODS
from hybridloc_cli.methods.prior import PriorLocalizer
from hybridloc_cli.results import BASE_COLUMNS, TRUTH_COLUMNS, read_estimates
from hybridloc_cli.simulation import simulate


@pytest.fixture(scope="module")
def scenario(tmp_path_factory):
    cfg = SimulationConfig.model_validate({"frames": 4, "seed": 3, "city": {"blocks_x": 2, "blocks_y": 2},
                                           "map_error": {"model": "osm"}})
    return simulate(cfg, tmp_path_factory.mktemp("sc") / "drive")


_cli = run_cli


def test_results_files(scenario, tmp_path):
    out = tmp_path / "res"
    summary = run(scenario, RunConfig(), out, methods=["hybrid", "unbounded", "mcl", "prior"])
    meta = json.loads((out / "run.json").read_text())
    assert meta["crs"].startswith("EPSG:326") and meta["frames"] == 4 and meta["finished"]
    assert set(meta["methods"]) == {"hybrid", "unbounded", "mcl", "prior"} and meta["version"]
    # the resolved config has every default written out and loads back
    cfg = build_config(yaml.safe_load((out / "config.yaml").read_text()))
    assert cfg.map.pos_bound_m == 1.8 and cfg.map.angle_bound_deg == 4.5  # from scenario.yaml (osm error)
    assert cfg.hybrid.hough.preset == "authors-code" and cfg.frames == "0:4"
    for m in summary.methods:
        with (out / m / "estimates.csv").open() as f:
            header = next(csv.reader(f))
        assert header[: len(BASE_COLUMNS)] == list(BASE_COLUMNS)
        assert header[len(BASE_COLUMNS) : len(BASE_COLUMNS) + 3] == list(TRUTH_COLUMNS)
        df = read_estimates(out / m / "estimates.csv")
        assert list(df.frame) == [0, 1, 2, 3]
        assert np.isfinite(df.gt_easting_m).all() and (df.runtime_s > 0).all()
        # every method localises every frame of this drive (map error inside its bounds, buildings in view):
        # status ok and an estimate inside the ±5 m prior disc around the truth
        assert list(df.status) == ["ok"] * 4, (m, list(df.status), list(df.message))
        err = np.hypot(df.easting_m - df.gt_easting_m, df.northing_m - df.gt_northing_m)
        assert (err < 5.0).all(), (m, err.tolist())
    hyb = read_estimates(out / "hybrid" / "estimates.csv")
    assert {"t_select_s", "t_hough_s", "t_orientation_s", "t_polygon_s", "t_optimize_s"} <= set(hyb.columns)
    ok = hyb[hyb.status == "ok"]
    assert len(ok) and ok.polygon_wkt.str.startswith("POLYGON").all()
    # the sets contain the truth and the bounded estimate
    for r in ok.itertuples():
        poly = shapely.from_wkt(r.polygon_wkt)
        assert poly.distance(shapely.Point(r.gt_easting_m, r.gt_northing_m)) <= 1e-3, r.frame
        assert poly.distance(shapely.Point(r.easting_m, r.northing_m)) <= 1e-6, r.frame
    # prior: the priors file's position
    pri = read_estimates(out / "prior" / "estimates.csv")
    pf = read_priors(scenario / "priors.csv", meta["crs"])[:4]
    assert np.allclose(pri.easting_m, [q.x for q in pf]) and np.allclose(pri.northing_m, [q.y for q in pf])
    # absolute UTM coordinates
    assert (ok.easting_m > 1e5).all() and (ok.northing_m > 1e6).all()


class _FailsOnFrame(PriorLocalizer):
    name = "fails"

    def process(self, frame):
        if frame.index == 1:
            raise RuntimeError("boom in frame 1")
        return super().process(frame)


def test_a_failing_frame_is_recorded_and_the_run_goes_on(scenario, tmp_path, monkeypatch):
    monkeypatch.setitem(METHODS, "fails", _FailsOnFrame)
    run(scenario, RunConfig(), tmp_path / "r", methods=["fails"])
    df = read_estimates(tmp_path / "r" / "fails" / "estimates.csv")
    assert list(df.status) == ["ok", "failed", "ok", "ok"]
    assert "boom in frame 1" in df.message[1]


def test_frames_and_resume_give_what_a_full_run_gives(scenario, tmp_path):
    full, part = tmp_path / "full", tmp_path / "part"
    run(scenario, RunConfig(), full, methods=["hybrid", "mcl"])
    run(scenario, RunConfig(), part, methods=["hybrid", "mcl"], frames=(0, 4))
    # simulate a crash: keep two finished rows and half a line of the third
    for m in ("hybrid", "mcl"):
        p = part / m / "estimates.csv"
        lines = p.read_text().splitlines(keepends=True)
        p.write_text("".join(lines[:3]) + lines[3][:25])
    run(scenario, RunConfig(), part, resume=True)
    for m in ("hybrid", "mcl"):
        a = read_estimates(full / m / "estimates.csv")
        b = read_estimates(part / m / "estimates.csv")
        assert list(b.frame) == [0, 1, 2, 3]
        cols = ["status", "easting_m", "northing_m", "yaw_rad", "polygon_wkt"]
        # stateful mcl replays the finished frames, so its state (and rng) is what it was
        assert a[cols].equals(b[cols]), m


def test_a_new_run_into_an_earlier_runs_out_replaces_its_frames(scenario, tmp_path):
    """Without --resume a run is new: the frames an earlier run left in --out belong to another configuration
    (before, they were kept and skipped under the new config.yaml, so a changed setting showed no effect)."""
    out = tmp_path / "r"
    cfg = RunConfig()
    run(scenario, cfg, out, methods=["hybrid"])
    p = out / "hybrid" / "estimates.csv"
    lines = p.read_text().splitlines(keepends=True)
    p.write_text("".join(lines[:1] + [ln.replace(",ok,", ",failed,", 1) for ln in lines[1:]]))  # mark them
    run(scenario, cfg, out, methods=["hybrid"])
    df = read_estimates(p)
    assert list(df.frame) == [0, 1, 2, 3] and (df.status != "failed").all()


def test_frame_range(scenario, tmp_path):
    run(scenario, RunConfig(), tmp_path / "r", methods=["prior"], frames=(1, 3))
    assert list(read_estimates(tmp_path / "r" / "prior" / "estimates.csv").frame) == [1, 2]


def test_frames_out_of_range_is_one_line(scenario, tmp_path, capsys):
    code, _, err = _cli(capsys, "run", str(scenario), "--frames", "2:99", "--out", str(tmp_path / "r"))
    assert code == 1
    assert err.count("\n") == 1 and err.startswith("Error: --frames 2:99: out of range")
    assert "Traceback" not in err


def test_bad_frames_syntax_is_usage_error(scenario, tmp_path, capsys):
    code, _, err = _cli(capsys, "run", str(scenario), "--frames", "a:b", "--out", str(tmp_path / "r"))
    assert code == 2 and "--frames" in err


def test_unknown_dataset_layout(tmp_path, capsys):
    (tmp_path / "x").mkdir()
    (tmp_path / "x" / "notes.txt").write_text("hello")
    code, _, err = _cli(capsys, "run", str(tmp_path / "x"), "--out", str(tmp_path / "r"))
    assert code == 1 and err.startswith("Error: ") and err.count("\n") == 1 and "looked for" in err


def test_unknown_method_names_the_option(scenario, tmp_path, capsys):
    code, _, err = _cli(capsys, "run", str(scenario), "--methods", "hybrid,nope", "--out", str(tmp_path / "r"))
    assert code == 2 and "nope" in err and "--methods" in err


def test_debug_shows_the_traceback(scenario, tmp_path):
    from hybridloc_cli.errors import ConfigError

    with pytest.raises(ConfigError):
        main(["--debug", "run", str(scenario), "--frames", "2:99", "--out", str(tmp_path / "r")])


def test_bad_config_value_names_the_field(scenario, tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("hybrid:\n  polygon_mode: sloppy\n")
    code, _, err = _cli(capsys, "run", str(scenario), "--config", str(bad), "--out", str(tmp_path / "r"))
    assert code == 1 and "hybrid.polygon_mode" in err and err.count("\n") == 1
    bad.write_text("hybird: {}\n")
    code, _, err = _cli(capsys, "run", str(scenario), "--config", str(bad), "--out", str(tmp_path / "r"))
    assert code == 1 and "hybird" in err


def test_version(capsys):
    code, out, _ = _cli(capsys, "--version")
    assert code == 0 and out.startswith("hybridloc, version")


def test_jobs_split_methods_over_processes_with_the_same_results(scenario, tmp_path):
    one, two = tmp_path / "one", tmp_path / "two"
    run(scenario, RunConfig(), one, methods=["hybrid", "prior"])
    cfg = RunConfig()
    cfg.jobs = 2
    run(scenario, cfg, two, methods=["hybrid", "prior"])
    for m in ("hybrid", "prior"):
        a = read_estimates(one / m / "estimates.csv")
        b = read_estimates(two / m / "estimates.csv")
        cols = ["frame", "status", "easting_m", "northing_m", "yaw_rad", "polygon_wkt"]
        assert a[cols].equals(b[cols]), m
