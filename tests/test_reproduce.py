"""`hybridloc reproduce`: the plan (the experiment files with the options applied, the procedural fallbacks),
a tiny reproduction on the sweep engine (procedural city, 3 frames, 2 seeds) and its summary — mean ± std over
the seeds, checked against runs.csv with pandas — beside the papers' tables, re-runs (nothing recomputed; a lost
run computed again; changed settings computed as new runs), the paper quotations checked against the paper
text, and bad input."""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import pandas as pd
import pytest

from hybridloc_cli.cli.main import main
from hybridloc_cli.evaluation.reproduce import PAPER_TABLES, ReproduceError, experiment_variant, plan, reproduce
from hybridloc_cli.evaluation.reproduce_plan import EXPERIMENTS_DIR, FULL_EXPERIMENT, SHORT_EXPERIMENT
from hybridloc_cli.evaluation.reproduce_report import mean_std
from hybridloc_cli.evaluation.sweep import RUN_RECORD
from hybridloc_cli.evaluation.sweep_plan import load_experiment, plan_runs
from hybridloc_cli.evaluation.tables import INTERVAL_ROWS

# the outdoor tables' methods and the tracked one, without the slow AMCL / IAMCL / EKF
FAST = ["hybrid", "unbounded", "mcl", "prior", "hybrid-track"]
SCENARIOS = ["procedural_lod2", "procedural_kitti_osm"]


def _cli(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
        raise SystemExit(0)
    out = capsys.readouterr()
    return exc.value.code or 0, out.out, out.err


def fast_experiment(directory: Path, **over) -> Path:
    """reproduce_short.yaml with the fast methods (``over``: options per dataset name)."""
    return experiment_variant(directory / "fast.yaml", short=True, methods=FAST, dataset_options=over)


@pytest.fixture(scope="module")
def no_data(tmp_path_factory):
    return tmp_path_factory.mktemp("no_data")  # a data root without the maps: the procedural city stands in


@pytest.fixture(scope="module")
def fast_file(tmp_path_factory):
    return fast_experiment(tmp_path_factory.mktemp("exp"))


def _tiny(out: Path, no_data: Path, fast_file: Path, **kw):
    lines: list[str] = []
    res = reproduce(out, frames=kw.pop("frames", 3), seeds=2, data=no_data, scenarios=SCENARIOS, workers=1,
                    echo=lines.append, experiment_file=fast_file, **kw)
    return res, lines


@pytest.fixture(scope="module")
def tiny(tmp_path_factory, no_data, fast_file):
    """One tiny reproduction (2 procedural scenarios × 2 seeds × 3 frames, fast methods), shared read-only."""
    out = tmp_path_factory.mktemp("rep") / "paper"
    res, lines = _tiny(out, no_data, fast_file)
    return out, res, lines


def _mtimes(root: Path) -> dict[str, int]:
    return {str(p.relative_to(root)): p.stat().st_mtime_ns for p in root.rglob("*") if p.is_file()}


# ------------------------------------------------------------------------------------------------------ plan
def test_plan_without_data_uses_the_procedural_city_for_each_table(no_data):
    p = plan(no_data)
    outdoor = [s for s in p.scenarios if s.kind == "outdoor"]
    assert [(s.name, s.table, s.map_error, s.sensor, s.frames) for s in outdoor] == [
        ("procedural_lod2", "I", "lod2", "cepton-vista", 300),
        ("procedural_osm", "II", "osm", "cepton-vista", 300),
        ("procedural_kitti_osm", "III", "kitti-osm", "hdl64", 300),
    ]
    assert all(s.map_file is None for s in outdoor)
    assert p.seeds == (0, 1, 2)  # 3 seeds by default
    # the missing maps are said, not silently replaced
    reasons = " ".join(why for _, why in p.skipped)
    assert "lindenallee_kranichweg_v1.gml does not exist: `procedural_lod2` stands in" in reasons
    assert "kaiserslautern_cc.osm.gz does not exist: `procedural_kitti_osm` stands in" in reasons
    # every run is one dataset × seed of the experiment, the methods per dataset
    runs = plan_runs(p.experiment)
    assert len(runs) == 3 * (3 + 4)
    assert {r.methods for r in runs if r.dataset.name == "indoor_ubot_lab"} == {("ekf", "amcl", "iamcl")}
    assert {r.methods for r in runs if r.dataset.name == "indoor_ubot_lab.rgbd"} == {("ekf",)}
    assert {r.methods for r in runs if r.dataset.name == "procedural_osm"} == {("all",)}


@pytest.mark.realdata
def test_plan_with_the_real_data_uses_karlsruhe_and_kaiserslautern(real_data):
    p = plan(real_data)
    outdoor = {s.name: s for s in p.scenarios if s.kind == "outdoor"}
    assert list(outdoor) == ["karlsruhe_lod2", "karlsruhe_osm", "kaiserslautern_kitti_osm"]
    ka = outdoor["karlsruhe_lod2"]
    assert ka.map_file == real_data / "citygml_karlsruhe_g3m" / "lindenallee_kranichweg_v1.gml"
    assert (ka.map_crs, ka.sensor, ka.table) == ("EPSG:31467", "cepton-vista", "I")
    assert outdoor["karlsruhe_osm"].map_error == "osm" and outdoor["karlsruhe_osm"].table == "II"
    kl = outdoor["kaiserslautern_kitti_osm"]
    assert kl.map_file.name == "kaiserslautern_cc.osm.gz" and (kl.sensor, kl.map_error) == ("hdl64", "kitti-osm")
    assert any("KITTI 0027" in n for n in kl.notes)  # the paper's data is not ours: said in the summary
    assert not p.skipped
    short = plan(real_data, short=True)
    assert [s.name for s in short.scenarios if s.kind == "outdoor"] == ["karlsruhe_lod2", "kaiserslautern_kitti_osm"]
    assert ("karlsruhe_osm (Table II)", "--short: not in reproduce_short.yaml (one map-error model per map)") in (
        short.skipped
    )
    assert {s.frames for s in short.scenarios if s.kind == "outdoor"} == {20}


def test_the_experiment_files_are_sweep_experiments():
    """`hybridloc sweep configs/experiments/reproduce.yaml` runs the same plan (fallbacks as needed)."""
    for name in (FULL_EXPERIMENT, SHORT_EXPERIMENT):
        exp = load_experiment(EXPERIMENTS_DIR / name)
        assert exp.seeds == (0, 1, 2) and exp.plots
        sims = {tuple(r.dataset.simulation["odometry"]["bounds"]) for r in plan_runs(exp)
                if r.dataset.kind == "simulate"}
        assert sims == {(0.02, 0.02, 0.1)}  # issue 12: realistic odometry noise on every outdoor drive


def test_plan_applies_frames_seeds_and_scenarios(no_data):
    p = plan(no_data, frames=7, seeds=2, first_seed=5, scenarios=["procedural_osm", "indoor_ubot_lab"])
    assert [s.name for s in p.scenarios] == ["procedural_osm", "indoor_ubot_lab"]
    assert p.seeds == (5, 6) and p.frames == 7
    runs = plan_runs(p.experiment)
    assert len(runs) == 2 * (1 + 4)
    assert {r.dataset.simulation["frames"] for r in runs if r.dataset.kind == "simulate"} == {7}
    assert {r.dataset.simulation["seed"] for r in runs} == {5, 6}  # "{seed}" substituted
    assert ("procedural_lod2", "not selected (--scenarios)") in p.skipped
    with pytest.raises(Exception, match="--scenarios: unknown or unavailable scenario"):
        plan(no_data, scenarios=["karlsruhe_lod2"])  # its map is missing: not available
    with pytest.raises(Exception, match="--seeds 0: expected at least 1"):
        plan(no_data, seeds=0)


def test_indoor_is_one_simulation_with_four_configurations(no_data, tmp_path):
    from hybridloc_cli.evaluation.sweep import dataset_dirs

    p = plan(no_data)
    (s,) = [s for s in p.scenarios if s.kind == "indoor"]
    assert [(r.key, r.config) for r in s.runs] == [
        ("all", "indoor_all.yaml"), ("imu_enc", "indoor_imu_enc.yaml"), ("rgbd", "indoor_rgbd.yaml"),
        ("lidar", "indoor_lidar.yaml"),
    ]
    assert (s.locations, s.repeats) == (("A", "B", "C", "D"), 5)
    assert [x for x in plan(no_data, short=True).scenarios if x.kind == "indoor"][0].locations == ("A", "C")
    dirs = dataset_dirs(plan_runs(p.experiment), tmp_path)
    indoor = {k: v for k, v in dirs.items() if k[0] == "simulate_indoor"}
    assert len(indoor) == 3 and all(v.name.startswith("indoor_ubot_lab-seed") for v in indoor.values())


# ------------------------------------------------------------------------------------------------------ run
@pytest.mark.slow  # simulates and runs 2 scenarios × 2 seeds × 3 frames on a 1-worker cluster, with plots
def test_tiny_reproduce_writes_the_summary_as_mean_and_std_over_seeds(tiny):
    out, res, lines = tiny
    assert not res.failed and len(res.outcomes) == 4
    md = (out / "summary.md").read_text()
    runs = pd.read_csv(out / "runs.csv")
    assert len(runs) == 4 * len(FAST) and (runs.status == "ok").all()
    for name in SCENARIOS:
        assert f"`{name}`" in md
        for rid in runs[runs.dataset == name].run_id.unique():
            report = out / "runs" / rid / "report.md"
            assert report.exists() and f"(runs/{rid}/report.md)" in md  # linked
            assert (out / "runs" / rid / "plots" / "trajectory.png").exists()
    assert any(line.startswith(f"reproduce → {out}") for line in lines)
    # each scenario's setting
    assert "| map error | simulated: `lod2` model within ± 0.9 m, ± 3.5° |" in md
    assert "| map error | simulated: `kitti-osm` model within ± 2.5 m, ± 6.0° |" in md
    assert "prior ± 5.0 m / ± 10.0°" in md
    assert "| odometry | dead-reckoned, per-step errors within 2 % + 0.02 m and 0.1° (declared" in md
    assert "| sensor | cepton-vista (simulated) | Cepton Vista |" in md
    assert "| sensor | hdl64 (simulated) | Velodyne HDL-64E |" in md
    assert md.count("simulated drives, 3 frames at 10 Hz") == 2 and "2 seeds (0, 1)" in md
    # the paper's numbers beside ours, row by row; ours = mean ± std over the seeds of runs.csv
    t1 = PAPER_TABLES["I"].values
    row = next(line for line in md.splitlines() if line.startswith("| Translation RMSE |"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    header = next(line for line in md.splitlines() if line.startswith("| Metric | Bounded (hybrid) — ours"))
    cols = [c.strip() for c in header.strip("|").split("|")]
    assert cells[cols.index("Bounded (hybrid) — paper")] == t1["hybrid"]["rmse_translation_m"] == "0.237 m"
    assert cells[cols.index("MCL — paper")] == "0.81 m"
    h = runs[(runs.dataset == "procedural_lod2") & (runs.method == "hybrid")].rmse_translation_m
    assert len(h) == 2 and h.nunique() == 2  # two seeds, two drives
    assert cells[cols.index("Bounded (hybrid) — ours")] == f"{h.mean():.3f} ± {h.std(ddof=1):.3f} m"
    # hybrid-track is a column, marked as beyond the paper, with no paper column beside it
    assert "Tracked (beyond the paper) — ours" in cols and "Tracked (beyond the paper) — paper" not in cols
    assert "TABLE III: Evaluation of KITTI 0027 with OSM data." in md and "| 81.7° |" in md
    # what was left out is listed with the reason
    assert "- indoor_ubot_lab: not selected (--scenarios)" in md
    assert "`procedural_lod2` stands in" in md
    assert "0.098 s" in md and "1.3 s" in md  # the paper's runtimes
    # summary.json as DESIGN §3: scenarios[].runs.main.methods.METHOD.{metric, metric_std}
    summary = json.loads((out / "summary.json").read_text())
    assert [s["name"] for s in summary["scenarios"]] == SCENARIOS and summary["seeds"] == [0, 1]
    for s in summary["scenarios"]:
        part = runs[runs.dataset == s["name"]]
        for method, d in s["runs"]["main"]["methods"].items():
            values = part[part.method == method].containment_pct.dropna()
            if len(values):
                mean, std = mean_std(values.tolist())
                assert d["containment_pct"] == pytest.approx(values.mean(), rel=1e-12) == pytest.approx(mean)
                assert d["containment_pct_std"] == pytest.approx(std, abs=1e-12)
            assert d["frames"] == 3 and d["seeds"] == 2
    # the sweep's own tables are there too, under names that do not clash with the summary's
    assert (out / "summary.csv").exists() and (out / "sweep_summary.md").exists()


@pytest.mark.slow
def test_a_second_call_recomputes_nothing(tiny, no_data, fast_file):
    out, _, _ = tiny
    before = _mtimes(out / "runs")
    res, _ = _tiny(out, no_data, fast_file)
    assert {o.reused for o in res.outcomes} == {True}
    assert _mtimes(out / "runs") == before  # not a file of a run touched (summary.md is rewritten)
    assert "| up to date |" in (out / "summary.md").read_text()


@pytest.mark.slow
def test_a_lost_run_is_computed_again_the_others_kept(tiny, no_data, fast_file, tmp_path):
    src, _, _ = tiny
    out = tmp_path / "paper"
    shutil.copytree(src, out)
    runs = pd.read_csv(out / "runs.csv")
    lost = runs.run_id.iloc[0]
    (out / "runs" / lost / RUN_RECORD).unlink()  # what an interruption leaves: a run without its record
    kept = {rid: (out / "runs" / rid / RUN_RECORD).stat().st_mtime_ns for rid in runs.run_id.unique() if rid != lost}
    res, _ = _tiny(out, no_data, fast_file)
    assert [o.run_id for o in res.outcomes if not o.reused] == [lost]
    assert {rid: (out / "runs" / rid / RUN_RECORD).stat().st_mtime_ns for rid in kept} == kept
    assert (out / "runs" / lost / RUN_RECORD).exists()
    assert "| continued |" in (out / "summary.md").read_text()


@pytest.mark.slow
def test_changed_settings_are_new_runs(tiny, no_data, fast_file, tmp_path):
    src, _, _ = tiny
    out = tmp_path / "paper"
    shutil.copytree(src, out)
    old = set(pd.read_csv(out / "runs.csv").run_id)
    res, _ = _tiny(out, no_data, fast_file, frames=4)
    new = set(pd.read_csv(out / "runs.csv").run_id)
    assert not old & new and not any(o.reused for o in res.outcomes)  # a changed drive is a new run
    assert "simulated drives, 4 frames at 10 Hz" in (out / "summary.md").read_text()
    assert all((out / "runs" / rid / RUN_RECORD).exists() for rid in old)  # the old runs are not deleted


@pytest.mark.slow
def test_a_failing_run_is_summarised_and_reported(no_data, tmp_path):
    exp = fast_experiment(tmp_path, procedural_lod2={"frames": "50:60"})  # beyond the 3-frame drive
    out = tmp_path / "paper"
    with pytest.raises(ReproduceError, match=r"^1 of 1 runs failed: procedural_lod2-seed0-\w+ \(.*out of range"):
        reproduce(out, frames=3, seeds=1, data=no_data, scenarios=["procedural_lod2"], workers=1,
                  echo=lambda s: None, experiment_file=exp)
    md = (out / "summary.md").read_text()
    assert "failed: 1 of 1 runs" in md and "out of range" in md


# ------------------------------------------------------------------------------------------------------ paper
def _paper_table_rows(text: str, caption: str) -> dict[str, list[str]]:
    """The rows (label → cells) of the interval paper's table printed just before ``caption``."""
    end = text.index(caption)
    start = text.rindex("Method\tHybrid Localization", 0, end)
    rows = {}
    for line in text[start:end].splitlines()[1:]:
        cells = [c.strip() for c in line.split("\t")]
        if len(cells) > 1:
            rows[cells[0]] = cells[1:]
    return rows


def test_quoted_paper_values_are_the_papers_tables(papers):
    text = next(papers.glob("000_*.txt")).read_text()
    for table in PAPER_TABLES.values():
        rows = _paper_table_rows(text, table.caption)
        for r in INTERVAL_ROWS:
            cells = [c for c in rows[r.label] if c]
            quoted = [table.values[m][r.key] for m in ("hybrid", "unbounded", "mcl")]
            if r in INTERVAL_ROWS[:4]:  # set rows: one value for the hybrid method, "–" for MCL
                assert [quoted[0], quoted[2]] == cells, (table.number, r.label)
            else:
                assert quoted == cells, (table.number, r.label)
    fusion = next(papers.glob("001_*.txt")).read_text()
    assert re.search(r"EKF-Based \(Ours\)\t0\.036\s+AMCL\t0\.112\s+IAMCL\t2\.09", fusion)


def test_mean_std_is_the_sample_standard_deviation():
    assert mean_std([1.0, 2.0, 4.0]) == pytest.approx((7 / 3, pd.Series([1.0, 2.0, 4.0]).std(ddof=1)))
    assert mean_std([3.0]) == (3.0, None) and mean_std([None, float("nan")]) == (None, None)


# ----------------------------------------------------------------------------------------------------- errors
def test_a_foreign_directory_is_refused_and_not_deleted(no_data, tmp_path, capsys):
    out = tmp_path / "paper"
    out.mkdir()
    mine = out / "notes.txt"
    mine.write_text("keep me")
    code, _, err = _cli(["reproduce", "--out", str(out), "--data", str(no_data), "--frames", "3"], capsys)
    assert code == 1 and err.startswith(f"Error: --out {out}: exists and holds 'notes.txt' but no reproduction")
    assert err.count("\n") == 1 and mine.read_text() == "keep me" and sorted(out.iterdir()) == [mine]
    # the per-scenario layout of earlier versions is not mixed with the new one
    old = tmp_path / "old"
    (old / "karlsruhe_lod2").mkdir(parents=True)
    (old / "karlsruhe_lod2" / "reproduce.json").write_text("{}")
    (old / "summary.json").write_text("{}")
    code, _, err = _cli(["reproduce", "--out", str(old), "--data", str(no_data)], capsys)
    assert code == 1 and "holds the per-scenario layout of an earlier hybridloc (karlsruhe_lod2 with" in err


def test_cli_bad_options(capsys, no_data, tmp_path):
    code, _, err = _cli(["reproduce", "--out", str(tmp_path / "x"), "--frames", "0"], capsys)
    assert code == 2 and "--frames" in err
    code, _, err = _cli(["reproduce", "--out", str(tmp_path / "x"), "--seeds", "0"], capsys)
    assert code == 2 and "--seeds" in err
    code, _, err = _cli(["reproduce", "--out", str(tmp_path / "x"), "--scheduler", "nowhere"], capsys)
    assert code == 2 and "--scheduler" in err
    code, _, err = _cli(
        ["reproduce", "--out", str(tmp_path / "x"), "--data", str(no_data), "--scenarios", "nowhere"], capsys
    )
    assert code == 1 and err.startswith("Error: --scenarios: unknown or unavailable scenario(s) nowhere")
    assert not (tmp_path / "x").exists()  # nothing written
