"""Regression benchmark of the probabilistic baselines on the real corrected laser logs.

Every corrected CARMEN log in ``$HYBRIDLOC_DATA/radish_carmen_corrected_logs`` (or ``--data DIR``) × every seed
× every method is run exactly as a user runs it — ``hybridloc run LOG --methods M --seed S`` with the logs'
default settings (``runner.run``), then ``hybridloc eval`` (``evaluation.metrics.evaluate``) — and the
translation RMSE against the log's SLAM reference is collected. Output:

* ``results/indoor_logs.json``: every run (log, seed, method, RMSE, mean / max error, frames, time) and the
  summary (mean ± std over seeds per log × method);
* ``results/indoor_logs.md``: the same as a table;
* with ``--docs docs/indoor.md``: that table written between the markers ``<!-- bench-logs:start -->`` and
  ``<!-- bench-logs:end -->`` of the file (every number of docs/indoor.md's log table comes from here).

Usage (``make bench-logs`` runs the first line)::

    .venv/bin/python benchmarks/bench_logs.py --seeds 0,1,2 --methods amcl --docs docs/indoor.md
    .venv/bin/python benchmarks/bench_logs.py --logs intel,fhw --seeds 0 --methods amcl,ekf --jobs 2
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
#: the logs' targets (issue 13): AMCL RMSE < 0.3 m for every seed, the EKF (LiDAR) < 0.5 m
TARGETS = {"amcl": 0.3, "iamcl": 0.3, "ekf": 0.5, "mcl": 0.3}


def selected_logs(data: Path | None, names: str) -> dict[str, Path] | None:
    """The logs ``--logs`` names (comma-separated; empty: all) under ``--data`` or the data root; None (and a
    one-line error) without a data root."""
    if data is None:
        from hybridloc_cli.paths import data_root

        data = data_root()
        if data is None:
            print("Error: no data root (set HYBRIDLOC_DATA or pass --data)", file=sys.stderr)
            return None
    return find_logs(data, [s for s in names.split(",") if s] or None)


def find_logs(data: Path, names: list[str] | None) -> dict[str, Path]:
    """``{short name: path}`` of the corrected logs (``NAME-corrected.log.gz``), optionally only ``names``."""
    found = {
        p.name.removesuffix(".log.gz").removesuffix("-corrected"): p
        for p in sorted((data / "radish_carmen_corrected_logs").glob("*-corrected.log.gz"))
    }
    if names:
        missing = [n for n in names if n not in found]
        if missing:
            raise SystemExit(f"Error: --logs: {', '.join(missing)} not found; have: {', '.join(found)}")
        found = {n: found[n] for n in names}
    return found


def run_one(log: str, path: str, seed: int, method: str, work: str, overrides: dict | None = None,
            frames: tuple[int, int | None] | None = None) -> dict:
    """One ``hybridloc run`` + ``eval`` (``overrides``: dotted config keys, as ``--set``; ``frames``: a range of
    scans, as ``--frames A:B``; default the whole log); returns its row."""
    from hybridloc_cli.config import load_config
    from hybridloc_cli.evaluation.metrics import evaluate
    from hybridloc_cli.evaluation.runner import run

    out = Path(work) / f"{log}_s{seed}_{method}"
    shutil.rmtree(out, ignore_errors=True)
    t = time.perf_counter()
    run(Path(path), load_config(None, {**(overrides or {}), "seed": seed}), out, methods=[method], frames=frames)
    wall = time.perf_counter() - t
    m = evaluate(out)
    mm = m.methods[method]
    pf = m.per_frame[method]
    err = pf.loc[pf["scored"], "err_t_m"].to_numpy(float)
    bad = np.flatnonzero(err > 0.5)
    row = {
        "log": log,
        "seed": seed,
        "method": method,
        "frames": int(mm.frames),
        "rmse_m": float(mm.rmse_translation_m),
        "mean_m": float(mm.mean_translation_error_m),
        "max_m": float(mm.max_translation_error_m),
        "within_0_3_pct": float(100.0 * np.mean(err < 0.3)),
        "first_over_0_5": int(pf.loc[pf["scored"], "frame"].to_numpy()[bad[0]]) if len(bad) else None,
        "median_runtime_ms": float(1e3 * mm.median_runtime_s),
        "wall_s": wall,
    }
    shutil.rmtree(out, ignore_errors=True)
    return row


def summarise(rows: list[dict]) -> list[dict]:
    """Mean ± std over seeds per log × method, and whether every seed meets the target."""
    out = []
    keys = sorted({(r["log"], r["method"]) for r in rows})
    for log, method in keys:
        rs = sorted((r for r in rows if r["log"] == log and r["method"] == method), key=lambda r: r["seed"])
        v = np.array([r["rmse_m"] for r in rs])
        out.append(
            {
                "log": log,
                "method": method,
                "seeds": [r["seed"] for r in rs],
                "rmse_m": [r["rmse_m"] for r in rs],
                "rmse_mean_m": float(v.mean()),
                "rmse_std_m": float(v.std(ddof=1)) if len(v) > 1 else 0.0,
                "target_m": TARGETS.get(method),
                "all_below_target": bool(np.all(v < TARGETS.get(method, np.inf))),
            }
        )
    return out


def markdown(rows: list[dict], summary: list[dict], command: str) -> str:
    """The table of docs/indoor.md: per log, per method: mean ± std over seeds and each seed's RMSE."""
    methods = sorted({s["method"] for s in summary})
    seeds = sorted({r["seed"] for r in rows})
    lines = [
        f"Translation RMSE (m) against the logs' SLAM reference, `{command}`",
        "(each run is `hybridloc run LOG --methods M --seed S` + `hybridloc eval`, the logs' default settings"
        + (", with the `--set` overrides of the command)." if " --set " in f" {command} " else ")."),
        "",
        "| log | frames | "
        + " | ".join(f"{m} mean ± std | {m} per seed ({', '.join(map(str, seeds))})" for m in methods)
        + " |",
        "| --- | --- | " + " | ".join("--- | ---" for _ in methods) + " |",
    ]
    for log in sorted({s["log"] for s in summary}):
        frames = next(r["frames"] for r in rows if r["log"] == log)
        cells = []
        for m in methods:
            s = next((s for s in summary if s["log"] == log and s["method"] == m), None)
            if s is None:
                cells += ["–", "–"]
                continue
            mark = "" if s["all_below_target"] else " ✗"
            if len(s["seeds"]) > 1:
                cells.append(f"{s['rmse_mean_m']:.3f} ± {s['rmse_std_m']:.3f}{mark}")
            else:
                cells.append(f"{s['rmse_mean_m']:.3f}{mark} (one seed)")
            missing = [sd for sd in seeds if sd not in s["seeds"]]
            cells.append(
                " / ".join(f"{v:.3f}" for v in s["rmse_m"])
                + (f" (seed {', '.join(map(str, s['seeds']))}; not run: {', '.join(map(str, missing))})"
                   if missing else "")
            )
        lines.append(f"| {log} | {frames} | " + " | ".join(cells) + " |")
    for m in methods:
        ss = [s for s in summary if s["method"] == m]
        runs = [r for r in rows if r["method"] == m]
        t = TARGETS.get(m)
        if t is not None:
            ok = sum(r["rmse_m"] < t for r in runs)
            lines.append("")
            lines.append(
                f"{m}: {ok} of {len(runs)} runs below {t} m; logs with every seed below: "
                f"{sum(s['all_below_target'] for s in ss)} of {len(ss)} (✗ marks the others); "
                f"median time per frame {np.median([r['median_runtime_ms'] for r in runs]):.1f} ms."
            )
    return "\n".join(lines) + "\n"


def write_docs(doc: Path, table: str, marker: str = "bench-logs") -> None:
    """Write ``table`` between ``<!-- MARKER:start -->`` and ``<!-- MARKER:end -->`` of ``doc``."""
    start, end = f"<!-- {marker}:start -->", f"<!-- {marker}:end -->"
    text = doc.read_text()
    if start not in text or end not in text:
        raise SystemExit(f"Error: {doc}: markers {start} / {end} not found")
    head, rest = text.split(start, 1)
    _, tail = rest.split(end, 1)
    doc.write_text(head + start + "\n" + table + end + tail)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", type=Path, default=None, help="data root (default $HYBRIDLOC_DATA or ../shared/data)")
    ap.add_argument("--logs", default="", help="comma-separated short names (default: every corrected log)")
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--methods", default="amcl")
    ap.add_argument("--jobs", type=int, default=1, help="runs in parallel (processes)")
    ap.add_argument("--out", type=Path, default=ROOT / "results" / "indoor_logs")
    ap.add_argument("--docs", type=Path, default=None, help="write the table into this markdown file")
    ap.add_argument("--docs-marker", default="bench-logs",
                    help="the markers <!-- NAME:start --> / <!-- NAME:end --> that --docs writes between")
    ap.add_argument("--resume", action="store_true", help="keep the finished runs of the results file")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="a config override for every run (dotted key, as `hybridloc run --set`); repeatable")
    ap.add_argument("--render-only", action="store_true", help="only render the table of the results file")
    a = ap.parse_args(argv)
    from hybridloc_cli.config import parse_assignment

    overrides = dict(parse_assignment(item) for item in a.set)
    logs = selected_logs(a.data, a.logs)
    if logs is None:
        return 1
    seeds = [int(s) for s in a.seeds.split(",") if s]
    methods = [m for m in a.methods.split(",") if m]
    # shortest logs first; the results file is rewritten after every run (--resume keeps finished runs)
    jobs = sorted(
        ((n, str(p), s, m) for n, p in logs.items() for s in seeds for m in methods),
        key=lambda j: (Path(j[1]).stat().st_size, j[2], j[3]),
    )
    out_json = a.out.with_suffix(".json")
    rows: list[dict] = []
    earlier = ""
    if (a.resume or a.render_only) and out_json.is_file():
        old = json.loads(out_json.read_text())
        rows, earlier = old["runs"], old.get("command", "")
    done = {(r["log"], r["seed"], r["method"]) for r in rows}
    jobs = [] if a.render_only else [j for j in jobs if (j[0], j[2], j[3]) not in done]
    default_out = a.out.resolve() == (ROOT / "results" / "indoor_logs").resolve()
    make = "make bench-logs" + (f" METHODS={a.methods}" if a.methods != "amcl" else "")
    command = make if a.seeds == "0,1,2" and not a.logs and not a.set and default_out else (
        "python benchmarks/bench_logs.py " + " ".join(argv if argv is not None else sys.argv[1:])
    )
    if a.render_only and earlier:
        command = earlier
    elif earlier and earlier != command:  # a resumed run adds to the rows of the earlier command(s)
        command = f"{earlier}` + `{command}"

    def save(row: dict | None) -> None:
        if row is not None:
            rows.append(row)
            print(f"{row['log']:18s} s{row['seed']} {row['method']:5s} rmse {row['rmse_m']:.3f} m", flush=True)
        a.out.parent.mkdir(parents=True, exist_ok=True)
        out_json.write_text(
            json.dumps({"command": command, "runs": rows, "summary": summarise(rows), "version": _version()},
                       indent=1) + "\n"
        )

    work = tempfile.mkdtemp(prefix="bench_logs_")
    try:
        if a.jobs > 1:
            with ProcessPoolExecutor(a.jobs) as ex:
                futs = [ex.submit(run_one, *j, work, overrides) for j in jobs]
                for f in futs:
                    save(f.result())
        else:
            for j in jobs:
                save(run_one(*j, work, overrides))
    finally:
        shutil.rmtree(work, ignore_errors=True)
    save(None)
    summary = summarise(rows)
    table = markdown(rows, summary, command)
    a.out.with_suffix(".md").write_text(table)
    print(table)
    if a.docs is not None:
        write_docs(a.docs, table, a.docs_marker)
    return 0


def _version() -> str:
    from hybridloc_cli import __version__

    return f"{__version__} ({os.environ.get('GIT_COMMIT', 'working tree')})"


if __name__ == "__main__":
    raise SystemExit(main())
