"""`hybridloc reproduce`: scenario plan, a tiny reproduction (procedural city, 3 frames), its summary beside
the papers' tables, resuming (nothing recomputed; an interrupted run continued; changed settings
recomputed), the paper quotations checked against the paper text, and bad input."""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import pytest

from hybridloc_cli.cli.main import main
from hybridloc_cli.evaluation.reproduce import (
    PAPER_TABLES,
    STAMP,
    ReproduceError,
    plan,
    reproduce,
)
from hybridloc_cli.evaluation.tables import INTERVAL_ROWS
from hybridloc_cli.results import finished_frames

FAST = ["hybrid", "unbounded", "mcl", "prior"]  # the outdoor Tables' methods, without the slow AMCL / IAMCL
SCENARIOS = ["procedural_lod2", "procedural_kitti_osm"]


def _cli(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
        raise SystemExit(0)
    out = capsys.readouterr()
    return exc.value.code or 0, out.out, out.err


@pytest.fixture(scope="module")
def no_data(tmp_path_factory):
    return tmp_path_factory.mktemp("no_data")  # a data root without the maps: the procedural city stands in


@pytest.fixture(scope="module")
def tiny(tmp_path_factory, no_data):
    """One tiny reproduction (2 procedural scenarios × 3 frames, a fast method subset), shared read-only."""
    out = tmp_path_factory.mktemp("rep") / "paper"
    lines: list[str] = []
    res = reproduce(out, frames=3, data=no_data, scenarios=SCENARIOS, echo=lines.append, _methods=FAST)
    return out, res, lines


def _mtimes(root: Path) -> dict[str, int]:
    return {str(p.relative_to(root)): p.stat().st_mtime_ns for p in root.rglob("*") if p.is_file()}


# ------------------------------------------------------------------------------------------------------ plan
def test_plan_without_data_uses_the_procedural_city_for_each_table(no_data):
    p = plan(no_data)
    outdoor = [s for s in p.scenarios if s.kind == "outdoor"]
    assert [(s.name, s.table, s.map_error, s.sensor) for s in outdoor] == [
        ("procedural_lod2", "I", "lod2", "cepton-vista"),
        ("procedural_osm", "II", "osm", "cepton-vista"),
        ("procedural_kitti_osm", "III", "kitti-osm", "hdl64"),
    ]
    assert all(s.map_file is None for s in outdoor)
    # the missing maps are said, not silently replaced
    reasons = " ".join(why for _, why in p.skipped)
    assert (
        "lindenallee_kranichweg_v1.gml not found" in reasons
        and "kaiserslautern_cc.osm.gz not found" in reasons
    )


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
    assert kl.map_file.name == "kaiserslautern_cc.osm.gz" and (kl.sensor, kl.map_error) == (
        "hdl64",
        "kitti-osm",
    )
    assert any("KITTI 0027" in n for n in kl.notes)  # the paper's data is not ours: said in the summary
    short = plan(real_data, short=True)
    assert [s.name for s in short.scenarios if s.kind == "outdoor"] == [
        "karlsruhe_lod2",
        "kaiserslautern_kitti_osm",
    ]
    assert (
        "karlsruhe_osm (Table II)",
        "--short: one map-error model per map (the LoD2 drive is kept)",
    ) in short.skipped


def test_plan_names_what_is_not_selected_and_rejects_unknown_names(no_data):
    p = plan(no_data, scenarios=["procedural_osm"])
    assert [s.name for s in p.scenarios] == ["procedural_osm"]
    assert ("procedural_lod2", "not selected (--scenarios)") in p.skipped
    with pytest.raises(Exception, match="--scenarios: unknown or unavailable scenario"):
        plan(no_data, scenarios=["nowhere"])


def test_indoor_is_planned_or_its_absence_explained(no_data):
    p = plan(no_data)
    indoor = [s for s in p.scenarios if s.kind == "indoor"]
    if indoor:
        (s,) = indoor
        assert s.runs[0].config == "indoor_all.yaml" and (s.locations, s.repeats) == (("A", "B", "C", "D"), 5)
        assert plan(no_data, short=True).scenarios[-1].locations == ("A", "C")
    else:
        assert any(w.startswith("indoor_ubot_lab") for w, _ in p.skipped)


# ------------------------------------------------------------------------------------------------------ run
@pytest.mark.slow  # simulates and runs 2 × 3 frames, writes the plots: ~10 s
def test_tiny_reproduce_writes_reports_and_a_summary_beside_the_paper(tiny):
    out, res, lines = tiny
    assert [o.status for o in res.outcomes] == ["computed", "computed"]
    md = (out / "summary.md").read_text()
    for name in SCENARIOS:
        assert f"`{name}`" in md
        report = out / name / "results" / "report.md"
        assert report.exists() and f"({name}/results/report.md)" in md  # linked
        assert (out / name / "results" / "plots" / "trajectory.png").exists()
        # one line per stage
        assert any(line.endswith(f"{name}: eval → {report}") for line in lines)
    # each scenario's setting
    assert "| map error | simulated: `lod2` model within ± 0.9 m, ± 3.5° |" in md
    assert "| map error | simulated: `kitti-osm` model within ± 2.5 m, ± 6.0° |" in md
    assert "prior ± 5.0 m / ± 10.0°" in md
    assert "| sensor | cepton-vista (simulated) | Cepton Vista |" in md
    assert "| sensor | hdl64 (simulated) | Velodyne HDL-64E |" in md
    assert md.count("simulated drive, 3 frames at 10 Hz") == 2 and "seed 0" in md
    # the paper's numbers beside ours, row by row
    t1 = PAPER_TABLES["I"].values
    row = next(line for line in md.splitlines() if line.startswith("| Translation RMSE |"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    header = next(line for line in md.splitlines() if line.startswith("| Metric | Bounded (hybrid) — ours"))
    cols = [c.strip() for c in header.strip("|").split("|")]
    assert cells[cols.index("Bounded (hybrid) — paper")] == t1["hybrid"]["rmse_translation_m"] == "0.237 m"
    assert cells[cols.index("MCL — paper")] == "0.81 m"
    assert "TABLE III: Evaluation of KITTI 0027 with OSM data." in md and "| 81.7° |" in md
    # our own numbers come from the results: the same as metrics.json
    met = json.loads((out / "procedural_lod2" / "results" / "metrics.json").read_text())
    rmse = met["methods"]["hybrid"]["rmse_translation_m"]
    assert cells[cols.index("Bounded (hybrid) — ours")] == f"{rmse:.3f} m"
    # what was left out is listed with the reason
    assert "- procedural_osm: not selected (--scenarios)" in md
    assert "0.098 s" in md and "1.3 s" in md  # the paper's runtimes
    summary = json.loads((out / "summary.json").read_text())
    assert [s["name"] for s in summary["scenarios"]] == SCENARIOS
    assert summary["scenarios"][0]["runs"]["main"]["methods"]["hybrid"]["frames"] == 3


@pytest.mark.slow
def test_a_second_call_recomputes_nothing(tiny, no_data):
    out, _, _ = tiny
    before = _mtimes(out / "procedural_lod2")
    lines: list[str] = []
    res = reproduce(out, frames=3, data=no_data, scenarios=SCENARIOS, echo=lines.append, _methods=FAST)
    assert [o.status for o in res.outcomes] == ["up to date", "up to date"]
    assert _mtimes(out / "procedural_lod2") == before  # not a file touched (summary.md is rewritten)
    assert any("procedural_lod2: up to date" in line for line in lines)


@pytest.mark.slow
def test_an_interrupted_run_is_continued_not_restarted(tiny, no_data, tmp_path):
    src, _, _ = tiny
    out = tmp_path / "paper"
    shutil.copytree(src, out)
    sc = out / "procedural_lod2"
    # what an interruption leaves: the stamp not complete, run.json not finished, a method a frame short
    stamp = json.loads((sc / STAMP).read_text())
    stamp["complete"] = False
    (sc / STAMP).write_text(json.dumps(stamp))
    run_json = json.loads((sc / "results" / "run.json").read_text())
    run_json["finished"] = None
    (sc / "results" / "run.json").write_text(json.dumps(run_json))
    est = sc / "results" / "mcl" / "estimates.csv"
    est.write_text("".join(est.read_text().splitlines(keepends=True)[:-1]))
    assert finished_frames(est) == {0, 1}
    sim = (sc / "data" / "scenario.yaml").stat().st_mtime_ns
    hybrid = (sc / "results" / "hybrid" / "estimates.csv").read_bytes()
    lines: list[str] = []
    res = reproduce(out, frames=3, data=no_data, scenarios=SCENARIOS, echo=lines.append, _methods=FAST)
    assert [o.status for o in res.outcomes] == ["continued", "up to date"]
    assert any("procedural_lod2: simulate: done earlier" in line for line in lines)
    assert any("continuing the interrupted run" in line for line in lines)
    assert (sc / "data" / "scenario.yaml").stat().st_mtime_ns == sim  # not simulated again
    assert finished_frames(est) == {0, 1, 2}
    assert (sc / "results" / "hybrid" / "estimates.csv").read_bytes() == hybrid  # finished rows kept
    assert json.loads((sc / STAMP).read_text())["complete"] is True


@pytest.mark.slow
def test_changed_settings_recompute_the_scenario(tiny, no_data, tmp_path):
    src, _, _ = tiny
    out = tmp_path / "paper"
    shutil.copytree(src, out)
    lines: list[str] = []
    res = reproduce(
        out, frames=4, data=no_data, scenarios=["procedural_lod2"], echo=lines.append, _methods=FAST
    )
    assert [o.status for o in res.outcomes] == ["computed"]
    assert any("settings changed (frames): recomputing" in line for line in lines)
    assert finished_frames(out / "procedural_lod2" / "results" / "hybrid" / "estimates.csv") == {0, 1, 2, 3}
    assert "simulated drive, 4 frames at 10 Hz" in (out / "summary.md").read_text()


def test_a_changed_simulator_setting_resimulates(tiny, no_data, tmp_path, monkeypatch):
    """Not only the run settings: a simulator setting that differs (here a changed default) recomputes."""
    from hybridloc_cli.evaluation import reproduce as R

    src, _, _ = tiny
    out = tmp_path / "paper"
    shutil.copytree(src, out)
    orig = R._Runner._sim_config

    def changed(self, sc, cfg):
        scfg = orig(self, sc, cfg)
        return scfg.model_copy(update={"trajectory": scfg.trajectory.model_copy(update={"view_candidates": 3})})

    monkeypatch.setattr(R._Runner, "_sim_config", changed)
    lines: list[str] = []
    res = reproduce(out, frames=3, data=no_data, scenarios=["procedural_lod2"], echo=lines.append, _methods=FAST)
    assert [o.status for o in res.outcomes] == ["computed"]
    assert any("settings changed (simulation_digest): recomputing" in line for line in lines)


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


# ----------------------------------------------------------------------------------------------------- errors
def test_a_foreign_directory_is_not_deleted(no_data, tmp_path):
    out = tmp_path / "paper"
    (out / "procedural_lod2").mkdir(parents=True)
    mine = out / "procedural_lod2" / "notes.txt"
    mine.write_text("keep me")
    with pytest.raises(ReproduceError, match=r"procedural_lod2: exists but holds no reproduce.json"):
        reproduce(out, frames=3, data=no_data, scenarios=["procedural_lod2"], echo=lambda s: None)
    assert mine.read_text() == "keep me"
    assert "failed: " in (out / "summary.md").read_text()  # the summary says so


def test_cli_bad_options(capsys, no_data, tmp_path):
    code, _, err = _cli(["reproduce", "--out", str(tmp_path / "x"), "--frames", "0"], capsys)
    assert code == 2 and "--frames" in err
    code, _, err = _cli(
        ["reproduce", "--out", str(tmp_path / "x"), "--data", str(no_data), "--scenarios", "nowhere"], capsys
    )
    assert code == 1 and err.startswith("Error: --scenarios: unknown or unavailable scenario(s) nowhere")
