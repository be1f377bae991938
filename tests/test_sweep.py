"""``hybridloc sweep``: the experiment of DESIGN §3 on dask.distributed — 16 rows for 2 datasets × 2 seeds × 2 grid
values × 2 methods, the same metrics on 1 and 2 local workers and on a ``dask scheduler`` + 2 ``dask worker``
cluster that loses a worker mid-sweep, ``--resume`` recomputing nothing, failing runs recorded, and one-line
errors for bad experiment files before anything is written."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest
import yaml
from cli_helpers import run_cli

from hybridloc_cli.cli.main import main
from hybridloc_cli.evaluation.metrics import METRIC_KEYS

REPO = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
SIM = {"procedural": True, "frames": 2, "seed": "{seed}", "city.blocks_x": 2, "city.blocks_y": 2}


def _experiment(path: Path, **over) -> Path:
    exp = {
        "name": "tiny",
        "datasets": [
            {"name": "osm", "simulate": {**SIM, "map_error": "osm"}},
            {"name": "lod2", "simulate": {**SIM, "map_error": "lod2"}},
        ],
        "methods": ["prior", "mcl"],
        "seeds": [0, 1],
        "grid": {"mcl.particles": [30, 60]},
    }
    exp.update(over)
    path.write_text(yaml.safe_dump(exp, sort_keys=False))
    return path


def _cli(capsys, *args):
    return run_cli(capsys, "-q", *args)


def _metrics(runs_csv: Path) -> pd.DataFrame:
    """runs.csv without what may differ between executions (times)."""
    df = pd.read_csv(runs_csv)
    return df[[c for c in df.columns if "runtime" not in c]].sort_values(["run_id", "method"]).reset_index(drop=True)


def _records(out: Path) -> dict[str, float]:
    return {p.parent.name: p.stat().st_mtime_ns for p in (out / "runs").glob("*/sweep.json")}


@pytest.fixture(scope="module")
def exp_file(tmp_path_factory) -> Path:
    return _experiment(tmp_path_factory.mktemp("exp") / "tiny.yaml")


@pytest.fixture(scope="module")
def two_workers(exp_file, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("sweep") / "two"
    code = 0
    try:
        main(["-q", "sweep", str(exp_file), "--out", str(out), "--workers", "2"])
    except SystemExit as exc:
        code = exc.code
    assert code in (0, None)
    return out


@pytest.mark.slow
def test_runs_csv_has_a_row_per_run_and_method(two_workers):
    runs = pd.read_csv(two_workers / "runs.csv")
    assert len(runs) == 16 and runs.run_id.nunique() == 8
    assert list(runs.columns[:5]) == ["run_id", "dataset", "seed", "method", "mcl.particles"]
    assert list(runs.columns[5 : 5 + len(METRIC_KEYS)]) == list(METRIC_KEYS)
    assert (runs.status == "ok").all()
    assert sorted(runs.groupby(["dataset", "seed", "mcl.particles", "method"]).size().unique()) == [1]
    assert (runs.frames == 2).all() and runs.rmse_translation_m.notna().all()
    # every run is an ordinary run + eval directory; its record is written last
    for rid in runs.run_id.unique():
        d = two_workers / "runs" / rid
        assert {"run.json", "config.yaml", "metrics.json", "report.md", "sweep.json"} <= {p.name for p in d.iterdir()}
        metrics = json.loads((d / "metrics.json").read_text())["methods"]
        row = runs[(runs.run_id == rid) & (runs.method == "mcl")].iloc[0]
        assert metrics["mcl"]["rmse_translation_m"] == pytest.approx(row.rmse_translation_m, abs=1e-12)
        cfg = yaml.safe_load((d / "config.yaml").read_text())
        assert cfg["mcl"]["particles"] == row["mcl.particles"] and cfg["seed"] == row.seed
    # the seed reaches the simulation and the run: seeds give different drives and errors
    prior = runs[runs.method == "prior"]
    assert prior.groupby("seed").rmse_translation_m.mean().nunique() == 2
    # the grid reaches the method: prior does not depend on it, mcl does
    p = prior.pivot_table(index=["dataset", "seed"], columns="mcl.particles", values="rmse_translation_m")
    assert (p[30] == p[60]).all()
    m = runs[runs.method == "mcl"].pivot_table(index=["dataset", "seed"], columns="mcl.particles",
                                               values="rmse_translation_m")
    assert (m[30] != m[60]).any()


@pytest.mark.slow
def test_summary_is_mean_and_std_over_seeds(two_workers):
    runs = pd.read_csv(two_workers / "runs.csv")
    summary = pd.read_csv(two_workers / "summary.csv")
    assert len(summary) == 8 and (summary.seeds == 2).all()
    assert list(summary.columns[:4]) == ["dataset", "mcl.particles", "method", "seeds"]
    for _, row in summary.iterrows():
        part = runs[(runs.dataset == row.dataset) & (runs["mcl.particles"] == row["mcl.particles"])
                    & (runs.method == row.method)]
        assert row.rmse_translation_m == pytest.approx(part.rmse_translation_m.mean(), rel=1e-12)
        assert row.rmse_translation_m_std == pytest.approx(part.rmse_translation_m.std(ddof=1), rel=1e-9)
    md = (two_workers / "summary.md").read_text()
    assert "## osm — `mcl.particles` = 30" in md and " ± " in md


@pytest.mark.slow
def test_one_worker_gives_the_same_metrics_and_resume_recomputes_nothing(exp_file, two_workers, tmp_path, capsys):
    out = tmp_path / "one"
    code, _, err = _cli(capsys, "sweep", exp_file, "--out", out, "--workers", "1")
    assert code in (0, None), err
    pd.testing.assert_frame_equal(_metrics(out / "runs.csv"), _metrics(two_workers / "runs.csv"))

    before = _records(out)
    assert len(before) == 8
    code, _, err = _cli(capsys, "sweep", exp_file, "--out", out, "--resume")
    assert code in (0, None), err
    assert _records(out) == before
    # a run whose record is missing (its worker died before writing it) is the only one computed again
    victim = sorted(before)[3]
    (out / "runs" / victim / "sweep.json").unlink()
    (out / "runs" / victim / "metrics.json").unlink()
    code, _, err = _cli(capsys, "sweep", exp_file, "--out", out, "--resume", "--workers", "1")
    assert code in (0, None), err
    after = _records(out)
    assert {k for k in after if after[k] != before.get(k)} == {victim}
    pd.testing.assert_frame_equal(_metrics(out / "runs.csv"), _metrics(two_workers / "runs.csv"))


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.slow
def test_dask_cluster_losing_a_worker_gives_the_same_metrics(exp_file, two_workers, tmp_path):
    env = {**os.environ, "PYTHONPATH": f"{REPO}{os.pathsep}{os.environ.get('PYTHONPATH', '')}"}
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    procs: list[subprocess.Popen] = []

    def start(*args):
        p = subprocess.Popen([str(BIN / "dask"), *args], env=env, stdout=subprocess.DEVNULL,
                             stderr=subprocess.DEVNULL, start_new_session=True)
        procs.append(p)
        return p

    out = tmp_path / "cluster"
    try:
        start("scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard")
        workers = [start("worker", address, "--nthreads", "1", "--no-dashboard", "--name", f"w{k}")
                   for k in range(2)]
        sweep = subprocess.Popen([str(BIN / "hybridloc"), "-q", "sweep", str(exp_file), "--out", str(out),
                                  "--scheduler", address], env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                 text=True)
        # once a worker has finished a run (and taken the next one), kill it with its nanny, like a machine
        # that goes away mid-task
        deadline = time.monotonic() + 240
        while not (done := list((out / "runs").glob("*/sweep.json"))) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert done and sweep.poll() is None, "the sweep ended before a worker could be killed"
        time.sleep(0.2)  # the record is replaced into place atomically; let the worker take its next task
        first = json.loads(done[0].read_text())["worker"]
        os.killpg(workers[int(first[1])].pid, signal.SIGKILL)
        stdout, stderr = sweep.communicate(timeout=300)
        assert sweep.returncode == 0, stderr
    finally:
        for p in procs:
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGKILL)
            p.wait()
    pd.testing.assert_frame_equal(_metrics(out / "runs.csv"), _metrics(two_workers / "runs.csv"))
    by = pd.Series([json.loads(p.read_text())["worker"].split()[0] for p in (out / "runs").glob("*/sweep.json")])
    # the killed worker finished some runs, the survivor all the others, including the one lost mid-task
    assert set(by) == {"w0", "w1"} and (by == first.split()[0]).sum() < 8


@pytest.mark.slow
def test_a_failing_run_is_recorded_and_the_sweep_goes_on(tmp_path, capsys):
    exp = _experiment(tmp_path / "e.yaml", datasets=[
        {"name": "short", "simulate": {**SIM, "map_error": "osm"}, "frames": "1:2"},
        {"name": "long", "simulate": {**SIM, "map_error": "osm"}, "frames": "0:50"},
    ], methods=["prior"], seeds=[0], grid={})
    out = tmp_path / "out"
    code, _, err = _cli(capsys, "sweep", exp, "--out", out, "--workers", "1")
    runs = pd.read_csv(out / "runs.csv")
    assert code == 1 and len(runs) == 2
    ok, bad = runs[runs.frames_ok.notna()].iloc[0], runs[runs.frames_ok.isna()].iloc[0]
    assert ok.status == "ok" and ok["frames"] == 1 and ok["frames"] == ok.frames_ok
    assert bad.status == "failed" and "--frames 0:50: out of range" in bad.message
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("Error: 1 of 2 runs failed: ") and bad.run_id in lines[0]


# ---------------------------------------------------------------------------------------------- bad input
BAD = {
    "unknown top-level key": ({"metods": ["prior"]}, "metods: unknown key in the experiment file"),
    "unknown dataset key": ({"datasets": [{"name": "x", "path": "bad.yaml", "mapp": "m.osm"}]},
                            "datasets[0].mapp: unknown key"),
    "missing dataset": ({"datasets": [{"name": "gone", "path": "no/such/drive"}]},
                        "datasets[0] (gone): path: "),
    "not a dataset": ({"datasets": [{"name": "this", "path": "."}]}, "datasets[0] (this): path: "),
    "unknown method": ({"methods": ["prior", "mlc"]}, "methods: unknown method 'mlc'"),
    "unknown grid key": ({"grid": {"mcl.particle": [1, 2]}}, "grid: unknown key 'mcl.particle': mcl has no field"),
    "grid key of a section": ({"grid": {"hybrid.hough": [1]}}, "grid: unknown key 'hybrid.hough'"),
    "bad grid value": ({"grid": {"hybrid.max_boxes_per_facade": [500, 10]}},
                       "grid: hybrid.max_boxes_per_facade=10: field 'hybrid.max_boxes_per_facade'"),
    "reserved grid key": ({"grid": {"seed": [1, 2]}}, "grid: 'seed' cannot be a grid key"),
    "grid key named like a metric": ({"grid": {"frames": ["0:2"]}}, "grid: 'frames' cannot be a grid key"),
    "unknown simulate key": ({"datasets": [{"name": "c", "simulate": {"frame": 3}}]},
                             "datasets[0] (c): simulate: field 'frame'"),
    "no dataset source": ({"datasets": [{"name": "c"}]}, "expected exactly one of 'path', 'simulate'"),
    "unknown method of a dataset": ({"datasets": [{"name": "c", "simulate": {"frames": 2}, "methods": ["mlc"]}]},
                                    "datasets[0] (c): methods: unknown method 'mlc'"),
    "missing map without fallback": ({"datasets": [{"name": "c", "simulate": {"map": "nowhere.osm"}}]},
                                     "datasets[0] (c): simulate.map:"),
    "fallback of a fallback": ({"datasets": [{"name": "c", "simulate": {"map": "nowhere.osm"}, "fallback": {
        "name": "d", "simulate": {"frames": 2}, "fallback": {"name": "e", "simulate": {"frames": 2}}}}]},
        "datasets[0] (c).fallback: a fallback cannot have a fallback"),
    "unknown key in a fallback": ({"datasets": [{"name": "c", "simulate": {"frames": 2}, "fallback": {
        "name": "d", "simulate": {"frames": 2}, "mapp": "x"}}]}, "datasets[0].fallback.mapp: unknown key"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_experiment_is_one_line_and_writes_nothing(case, tmp_path, capsys):
    over, expected = BAD[case]
    exp = _experiment(tmp_path / "bad.yaml", **over)
    out = tmp_path / "out"
    code, _, err = _cli(capsys, "sweep", exp, "--out", out)
    lines = err.strip().splitlines()
    assert code == 1 and len(lines) == 1, err
    assert lines[0].startswith(f"Error: {exp}") and expected in lines[0], lines[0]
    assert not out.exists()


def test_unreachable_scheduler_is_one_line_within_10_s(exp_file, tmp_path, capsys):
    out = tmp_path / "out"
    address = f"tcp://127.0.0.1:{_free_port()}"
    t0 = time.monotonic()
    code, _, err = _cli(capsys, "sweep", exp_file, "--out", out, "--scheduler", address)
    assert time.monotonic() - t0 < 10
    lines = err.strip().splitlines()
    assert code == 1 and len(lines) == 1 and lines[0].startswith(f"Error: --scheduler {address}: no Dask scheduler")
    assert not out.exists()


def test_bad_scheduler_value_is_a_usage_error(exp_file, tmp_path, capsys):
    code, _, err = _cli(capsys, "sweep", exp_file, "--out", tmp_path / "o", "--scheduler", "127.0.0.1:8786")
    assert code == 2 and "--scheduler" in err and "tcp://HOST:PORT" in err


def test_an_earlier_sweep_needs_resume(exp_file, tmp_path, capsys):
    out = tmp_path / "out"
    (out / "runs").mkdir(parents=True)
    code, _, err = _cli(capsys, "sweep", exp_file, "--out", out)
    assert code == 1 and "holds an earlier sweep" in err and "--resume" in err


@pytest.mark.realdata
def test_indoor_logs_experiment_validates(real_data):
    """configs/experiments/indoor_logs.yaml: every corrected CARMEN log (and the Freiburg course's CSAIL log)
    × seeds 0, 1, 2 × amcl, ekf — each path a laser log hybridloc reads."""
    from hybridloc_cli.datasets import detect
    from hybridloc_cli.evaluation.sweep_plan import load_experiment, plan_runs

    exp = load_experiment(REPO / "configs" / "experiments" / "indoor_logs.yaml")
    runs = plan_runs(exp)
    logs = sorted((real_data / "radish_carmen_corrected_logs").glob("*-corrected.log.gz"))
    assert len(logs) >= 11 and exp.methods == ("amcl", "ekf") and exp.seeds == (0, 1, 2)
    paths = {Path(r.dataset.path) for r in runs}
    assert set(logs) <= paths and len(runs) == 3 * len(paths)
    assert {detect(p).kind for p in paths} == {"carmen"}
    assert len({r.run_id for r in runs}) == len(runs)


def test_the_documented_experiment_files_plan_what_their_docs_say(real_data, monkeypatch):
    """configs/experiments/lm_cost.yaml (docs/interval.md "The estimate") simulates exactly the three outdoor
    drives of reproduce.yaml (the same digests) × the two costs × two σ; baselines_accuracy.yaml
    (docs/baselines.md) one drive per map error, simulated once for its 10 run seeds."""
    from hybridloc_cli.evaluation.reproduce_plan import plan
    from hybridloc_cli.evaluation.sweep import dataset_dirs
    from hybridloc_cli.evaluation.sweep_plan import load_experiment, plan_runs

    monkeypatch.setenv("HYBRIDLOC_DATA", str(real_data))
    lm = plan_runs(load_experiment(REPO / "configs" / "experiments" / "lm_cost.yaml"))
    assert len(lm) == 3 * 3 * 4 and {r.grid["hybrid.lm_cost"] for r in lm} == {"paper", "map-error"}
    repro = plan_runs(plan(real_data).experiment)
    outdoor = {(r.dataset.kind, r.dataset.digest) for r in repro if r.dataset.kind == "simulate"}
    assert {(r.dataset.kind, r.dataset.digest) for r in lm} == outdoor and len(outdoor) == 9
    # track_splits.yaml (docs/interval.md "Tracking"): the same nine drives × one arc / 4 sub-arcs × end splits
    ts = plan_runs(load_experiment(REPO / "configs" / "experiments" / "track_splits.yaml"))
    assert len(ts) == 9 * 4 and {(r.dataset.kind, r.dataset.digest) for r in ts} == outdoor
    assert {(r.grid["hybrid_track.orientation_splits"], r.grid["hybrid_track.orientation_end_splits"])
            for r in ts} == {
        (1, 1), (1, 4), (4, 1), (4, 4)}
    ba = plan_runs(load_experiment(REPO / "configs" / "experiments" / "baselines_accuracy.yaml"))
    assert len(ba) == 2 * 10 and len(set(dataset_dirs(ba, Path("out")).values())) == 2


def test_plan_ids_seeds_and_precedence(tmp_path):
    """Run ids are deterministic and change exactly with what makes a run; "{seed}" reaches the simulator (also
    written unquoted); a run's configuration is base config ← dataset options ← grid point ← seed."""
    from hybridloc_cli.evaluation.sweep_plan import load_experiment, plan_runs

    (tmp_path / "base.yaml").write_text("map: {pos_bound_m: 0.5, angle_bound_deg: 2.0}\nmcl: {particles: 10}\n")
    text = """\
name: p
config: base.yaml
datasets:
  - {name: a, simulate: {procedural: true, frames: 2, seed: {seed}}, map_pos_bound: 0.7}
  - {name: b, simulate: {procedural: true, frames: 2, seed: "{seed}", map_error: osm}}
methods: [prior]
seeds: [3, 4]
grid: {map.angle_bound_deg: [1.0, 3.0]}
"""
    (tmp_path / "e.yaml").write_text(text)
    runs = plan_runs(load_experiment(tmp_path / "e.yaml"))
    assert [(r.dataset.name, r.seed, r.grid["map.angle_bound_deg"]) for r in runs] == [
        (d, s, g) for d in "ab" for s in (3, 4) for g in (1.0, 3.0)]
    assert all(r.dataset.simulation["seed"] == r.seed for r in runs)
    assert runs[0].run_id.startswith("a-seed3-g0-") and len({r.run_id for r in runs}) == 8
    a, b = runs[0].config, runs[4].config
    assert a["map"] == {"pos_bound_m": 0.7, "angle_bound_deg": 1.0} and a["mcl"]["particles"] == 10
    assert b["map"] == {"pos_bound_m": 0.5, "angle_bound_deg": 1.0} and a["seed"] == 3
    # the same file elsewhere gives the same ids; a changed grid value changes exactly its runs
    (tmp_path / "copy").mkdir()
    (tmp_path / "copy" / "base.yaml").write_text((tmp_path / "base.yaml").read_text())
    (tmp_path / "copy" / "e.yaml").write_text(text.replace("3.0]", "5.0]"))
    again = plan_runs(load_experiment(tmp_path / "copy" / "e.yaml"))
    same = {r.run_id for r in runs} & {r.run_id for r in again}
    assert same == {r.run_id for r in runs if r.grid["map.angle_bound_deg"] == 1.0}
    # the ids cover the resolved configuration: a default written out is the same run, another value is not
    # (so a changed default — a new release — recomputes the runs it touches instead of reusing them)
    from hybridloc_cli.config import RunConfig

    default = RunConfig().hybrid.lm_map_sigma
    for value, same_ids in ((default, True), (0.5, False)):
        (tmp_path / "base.yaml").write_text(
            "map: {pos_bound_m: 0.5, angle_bound_deg: 2.0}\nmcl: {particles: 10}\n"
            f"hybrid: {{lm_map_sigma: {value}}}\n")
        ids = {r.run_id for r in plan_runs(load_experiment(tmp_path / "e.yaml"))}
        assert (ids == {r.run_id for r in runs}) is same_ids


def test_fallbacks_per_dataset_methods_anchor_blocks_and_shared_simulations(tmp_path):
    """A dataset whose file is missing is replaced by its ``fallback:`` (said in ``substituted``), one whose files
    exist is not; ``datasets[].methods`` replaces the experiment's methods for that dataset; top-level ``x-`` keys
    hold YAML anchors and are not part of the experiment; datasets simulating the same drive share its directory."""
    from hybridloc_cli.evaluation.sweep import dataset_dirs
    from hybridloc_cli.evaluation.sweep_plan import load_experiment, plan_runs

    (tmp_path / "city.osm").write_text("<osm version='0.6'></osm>")
    text = """\
name: f
x-sim: &sim {procedural: true, frames: 2, seed: "{seed}"}
datasets:
  - name: real
    simulate: {map: missing.osm, frames: 2}
    fallback: {name: stand-in, simulate: *sim, methods: [prior]}
  - name: here
    simulate: {map: city.osm, frames: 2}
    fallback: {name: never, simulate: *sim}
  - {name: twin.a, simulate: *sim}
  - {name: twin.b, simulate: *sim, methods: [mcl]}
methods: [prior, mcl]
seeds: [0, 1]
"""
    (tmp_path / "e.yaml").write_text(text)
    exp = load_experiment(tmp_path / "e.yaml")
    assert [d.name for d in exp.datasets] == ["stand-in", "here", "twin.a", "twin.b"]
    ((name, fallback, why),) = exp.substituted
    assert (name, fallback) == ("real", "stand-in")
    assert why == f"simulate.map: {tmp_path / 'missing.osm'} does not exist"
    runs = plan_runs(exp)
    methods = {r.dataset.name: r.methods for r in runs}
    assert methods == {"stand-in": ("prior",), "here": ("prior", "mcl"), "twin.a": ("prior", "mcl"),
                       "twin.b": ("mcl",)}
    dirs = dataset_dirs(runs, tmp_path / "out")
    twins = {r.dataset.name: dirs[(r.dataset.kind, r.dataset.digest, r.seed)] for r in runs if r.seed == 0}
    # stand-in and the twins simulate the same procedural drive: one directory, named after the first
    assert twins["stand-in"] == twins["twin.a"] == twins["twin.b"] != twins["here"]
    assert twins["twin.b"].name.startswith("stand-in-seed0-")
    assert len(dirs) == 2 * 2  # (the procedural drive, the city) × 2 seeds


def test_a_simulation_with_its_own_seed_is_shared_by_every_run_seed(tmp_path):
    """A ``simulate:`` block with a fixed seed is one drive whatever the run seed (MCL's draws): it is simulated
    once, not once per run seed (docs/baselines.md's 10-seed MCL table would simulate its drive 10 times)."""
    from hybridloc_cli.evaluation.sweep import dataset_dirs
    from hybridloc_cli.evaluation.sweep_plan import load_experiment, plan_runs

    (tmp_path / "e.yaml").write_text("""\
name: fixed
datasets:
  - {name: one, simulate: {procedural: true, frames: 2, seed: 1}}
  - {name: per_seed, simulate: {procedural: true, frames: 2, seed: "{seed}"}}
methods: [prior]
seeds: [0, 1, 2]
""")
    runs = plan_runs(load_experiment(tmp_path / "e.yaml"))
    dirs = dataset_dirs(runs, tmp_path / "out")
    one = {dirs[(r.dataset.kind, r.dataset.digest, r.seed)] for r in runs if r.dataset.name == "one"}
    per_seed = {dirs[(r.dataset.kind, r.dataset.digest, r.seed)] for r in runs if r.dataset.name == "per_seed"}
    assert len(one) == 1 and len(per_seed) == 3


def _faults_of_large_temporaries(tune: bool) -> int:
    """Minor page faults of 40 passes through a 2 MiB NumPy temporary, in this (worker) process."""
    import resource

    import numpy as np

    from hybridloc_cli.evaluation.sweep import _limit_threads

    if tune:
        _limit_threads()
    a = np.ones(1 << 18)
    before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    for _ in range(40):
        b = a * 2.0
        del b
    return resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's mallopt")
def test_a_sweep_worker_keeps_large_blocks_instead_of_faulting_them_in_again():
    """The Dask nanny starts workers with MALLOC_TRIM_THRESHOLD_ set, which switches off glibc's dynamic mmap
    threshold: each large temporary is mapped and page-faulted in anew (a third of a sweep's CPU was system
    time). A run's worker set-up must undo that."""
    from hybridloc_cli.evaluation.sweep import connect

    with connect("local", 1) as client:
        env = client.run(lambda: os.environ.get("MALLOC_TRIM_THRESHOLD_"))
        assert list(env.values()) != [None], "the nanny no longer sets MALLOC_TRIM_THRESHOLD_: re-check the test"
        untuned = client.submit(_faults_of_large_temporaries, False, pure=False).result()
        tuned = client.submit(_faults_of_large_temporaries, True, pure=False).result()
    assert untuned > 40 * 256, untuned  # ≥ half of each temporary's 512 pages faulted in, every pass
    assert tuned < 1000, tuned  # at most the first pass's pages
