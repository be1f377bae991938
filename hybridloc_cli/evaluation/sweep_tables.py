"""The tables of a sweep: ``runs.csv`` (one row per run × method), ``summary.csv`` and ``summary.md`` (mean ± std
over seeds per dataset × grid point × method), built from the runs' records alone (DESIGN §3 "Experiments").

``runs.csv`` columns: ``run_id,dataset,seed,method``, one column per grid key (its dotted key), DESIGN §5's
metrics (:data:`.metrics.METRIC_KEYS`), every other metric ``eval`` reports (frame counts by status, standard
errors, ``runtime_<stage>_s`` …), then ``status`` (``ok`` / ``failed``: of the run) and ``message``.
``summary.csv``: ``dataset``, the grid keys, ``method``, ``seeds`` (finished seeds averaged), then each numeric
metric as ``<metric>`` (mean) and ``<metric>_std`` (sample standard deviation over seeds, ddof = 1; empty with
one seed). Failed runs enter ``runs.csv`` only.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import pandas as pd

from .metrics import METRIC_KEYS
from .sweep_plan import Experiment

ID_COLUMNS = ("run_id", "dataset", "seed", "method")
TAIL_COLUMNS = ("status", "message")


def _cell(value: Any) -> Any:
    """A grid value as a table cell: scalars as they are, lists / mappings as JSON."""
    if value is None or isinstance(value, bool | int | float | str):
        return value
    return json.dumps(value)


def runs_frame(records: Sequence[Mapping[str, Any]], grid_keys: Sequence[str]) -> pd.DataFrame:
    """One row per run × method (a failed run: one row per requested method, metrics empty)."""
    rows: list[dict[str, Any]] = []
    extra: list[str] = []
    for rec in records:
        base = {"run_id": rec["run_id"], "dataset": rec["dataset"], "seed": rec["seed"]}
        grid = {k: _cell(rec.get("grid", {}).get(k)) for k in grid_keys}
        methods = rec.get("methods") or {m: {} for m in rec.get("requested_methods", [])}
        for name, metrics in methods.items():
            for k in metrics:
                if k not in METRIC_KEYS and k not in extra:
                    extra.append(k)
            rows.append({**base, "method": name, **grid, **metrics, "status": rec.get("status", "failed"),
                         "message": rec.get("message", "")})
    columns = [*ID_COLUMNS, *grid_keys, *METRIC_KEYS, *extra, *TAIL_COLUMNS]
    return pd.DataFrame(rows, columns=columns)


def _numeric(df: pd.DataFrame, skip: Sequence[str]) -> list[str]:
    out = []
    for c in df.columns:
        if c in skip or c in TAIL_COLUMNS:
            continue
        values = df[c].dropna()
        if len(values) and all(isinstance(v, int | float) and not isinstance(v, bool) for v in values):
            out.append(c)
    return out


def summary_frame(runs: pd.DataFrame, grid_keys: Sequence[str]) -> pd.DataFrame:
    """Mean and sample std over seeds of every numeric metric, per dataset × grid point × method."""
    keys = ["dataset", *grid_keys, "method"]
    ok = runs[runs.status == "ok"]
    metrics = _numeric(ok, [*ID_COLUMNS, *grid_keys])
    rows = []
    for group, part in ok.groupby(keys, sort=False, dropna=False):
        row = dict(zip(keys, group, strict=True))
        row["seeds"] = int(part.seed.nunique())
        for m in metrics:
            values = pd.to_numeric(part[m], errors="coerce").dropna()
            row[m] = float(values.mean()) if len(values) else None
            row[f"{m}_std"] = float(values.std(ddof=1)) if len(values) > 1 else None
        rows.append(row)
    columns = [*keys, "seeds"] + [c for m in metrics for c in (m, f"{m}_std")]
    return pd.DataFrame(rows, columns=columns)


def _fmt(mean: Any, std: Any) -> str:
    if mean is None or (isinstance(mean, float) and math.isnan(mean)):
        return "–"
    digits = 3 if abs(mean) < 100 else 1
    text = f"{mean:.{digits}f}"
    if std is not None and not (isinstance(std, float) and math.isnan(std)):
        text += f" ± {std:.{digits}f}"
    return text


def render_summary_md(experiment: Experiment, runs: pd.DataFrame, summary: pd.DataFrame) -> str:
    """One table per dataset × grid point: metrics as rows, methods as columns, cells ``mean ± std``."""
    from .tables import render_dataframe

    grid_keys = list(experiment.grid_keys)
    n_runs = runs.run_id.nunique()
    failed = runs[runs.status != "ok"].run_id.unique()
    lines = [
        f"# Sweep `{experiment.name}`",
        "",
        f"- experiment: `{experiment.path}`",
        f"- {n_runs} runs (datasets × seeds × grid points: {len(experiment.datasets)} × {len(experiment.seeds)} × "
        f"{len(experiment.grid_points())}), methods {', '.join(experiment.methods)}; "
        f"seeds {', '.join(map(str, experiment.seeds))}",
        "- cells: mean ± sample standard deviation (ddof = 1) over the seeds that finished; per-run values in "
        "`runs.csv`",
    ]
    if len(failed):
        lines.append(f"- **{len(failed)} failed runs** (not averaged): {', '.join(failed)} — see `runs.csv`")
    lines.append("")
    metric_cols = [c for c in summary.columns[len(grid_keys) + 3 :] if not c.endswith("_std")]
    for (dataset, *point), part in summary.groupby(["dataset", *grid_keys], sort=False, dropna=False):
        label = ", ".join(f"`{k}` = {v}" for k, v in zip(grid_keys, point, strict=True))
        heading = f"## {dataset}" + (f" — {label}" if label else "")
        shown = [m for m in metric_cols if part[m].notna().any()]
        table = pd.DataFrame(
            {row.method: [_fmt(row[m], row[f"{m}_std"]) for m in shown] for _, row in part.iterrows()},
            index=shown,
        )
        seeds = ", ".join(f"{row.method} {row.seeds}" for _, row in part.iterrows())
        lines += [heading, "", f"seeds averaged: {seeds}", "", render_dataframe(table, "md", corner="metric"), ""]
    return "\n".join(lines).rstrip() + "\n"


def _write(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    tmp.replace(path)


TABLES = ("runs.csv", "summary.csv", "summary.md")


def write_tables(
    experiment: Experiment, records: Sequence[Mapping[str, Any]], out_dir: Path, names: Sequence[str] = TABLES
) -> dict[str, Path]:
    """Write ``runs.csv``, ``summary.csv``, ``summary.md`` into ``out_dir`` (each replaced atomically; ``names``:
    the three file names, in that order). Returns ``{"runs.csv" | "summary.csv" | "summary.md": path}``."""
    out_dir = Path(out_dir)
    grid_keys = list(experiment.grid_keys)
    runs = runs_frame(records, grid_keys)
    summary = summary_frame(runs, grid_keys)
    paths = {key: out_dir / name for key, name in zip(TABLES, names, strict=True)}
    _write(paths["runs.csv"], runs.to_csv(index=False))
    _write(paths["summary.csv"], summary.to_csv(index=False))
    _write(paths["summary.md"], render_summary_md(experiment, runs, summary))
    return paths
