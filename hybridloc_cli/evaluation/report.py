"""``metrics.json``, ``report.md`` and ``plots/*.png`` of a results directory.

:func:`write_report` is what ``hybridloc eval`` calls after :func:`~.metrics.evaluate`;
it can be scripted the same way::

    from hybridloc_cli.evaluation.metrics import evaluate
    from hybridloc_cli.evaluation.report import write_report
    files = write_report(evaluate("results/kitti_0027"))
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..results import write_json
from .metrics import Metrics, consistency_notes, order_methods
from .tables import location_table, render_dataframe, render_method_table, sections, title

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class ReportFiles:
    """What :func:`write_report` wrote."""

    metrics_json: Path
    report_md: Path
    plots: tuple[Path, ...] = field(default_factory=tuple)


FRAME_RULES = """\
Which frames enter each metric: *scored* frames are the frames with ground truth. Containment counts every
scored frame of a method that writes sets (a `failed` or `empty_set` frame does not contain the truth; a
`no_facades` frame is judged on the prior set it returns). Set sizes are averaged over frames with a set,
errors over frames with an estimate, "outside feasible" over frames where the method has an estimate and
`hybrid` a set. Containment: position within 1 mm of the polygon and yaw inside [θ] modulo 2π."""


def _run_lines(metrics: Metrics) -> list[str]:
    run = metrics.run
    meta = run.meta
    lines = [
        f"- results: `{run.results_dir}`",
        f"- dataset: `{run.dataset}`" + (f" ({meta['dataset_kind']})" if meta.get("dataset_kind") else ""),
        f"- map: `{run.map}`" if run.map else "- map: none",
        f"- CRS: {run.crs}",
        f"- methods: {', '.join(order_methods(metrics.methods))}",
        f"- frames in the run: {meta.get('frames', '?')}; hybridloc {meta.get('version', '?')}; "
        f"started {meta.get('started', '?')}, finished {meta.get('finished') or 'not finished'}",
        {
            "independent": "- ground truth: independent (dataset truth)",
            "slam-reference": "- ground truth: **SLAM-corrected reference poses, not independent truth**",
            "none": "- ground truth: none (set sizes and runtimes only)",
        }.get(run.truth, f"- ground truth: {run.truth}"),
    ]
    cfg = run.config or {}
    mp, pr = cfg.get("map") or {}, cfg.get("prior") or {}
    bounds = [
        f"{what} ± {sec[key]}{unit}"
        for what, sec, key, unit in (
            ("map position", mp, "pos_bound_m", " m"),
            ("map angle", mp, "angle_bound_deg", "°"),
            ("prior position", pr, "pos_radius_m", " m"),
            ("prior yaw", pr, "yaw_radius_deg", "°"),
        )
        if key in sec
    ]
    if bounds:
        lines.append("- bounds (config.yaml): " + ", ".join(bounds))
    return lines


def _failed_messages(metrics: Metrics, limit: int = 5) -> list[str]:
    out = []
    for name in order_methods(metrics.per_frame):
        t = metrics.per_frame[name]
        failed = t[t["status"] == "failed"]
        if not len(failed):
            continue
        counts = failed["message"].fillna("").replace("", "(no message)").value_counts()
        for msg, n in counts.head(limit).items():
            out.append(f"- {name}: {n} × {msg}")
        if len(counts) > limit:
            out.append(f"- {name}: … and {len(counts) - limit} other message(s)")
    return out


def render_report(
    metrics: Metrics, plots: list[Path] | tuple[Path, ...] = (), base: Path | None = None
) -> str:
    """The Markdown of report.md: run facts, the tables, the frame rules, failures, the plots (linked
    relative to ``base``, the report's directory; default the results directory)."""
    parts = [f"# {title(metrics)}", "", *_run_lines(metrics), ""]
    for heading, rows in sections(metrics):
        parts += [f"## {heading}", "", render_method_table(metrics, "md", rows, heading=""), ""]
    loc = location_table(metrics)
    if loc is not None:
        parts += [
            "## MAE per location (fusion paper, Fig. 10)",
            "",
            render_dataframe(loc, "md", corner="Location"),
            "",
        ]
    parts += [FRAME_RULES, ""]
    notes = consistency_notes(metrics)
    if notes:
        parts += ["## Notes on the result files", "", *(f"- {n}" for n in notes), ""]
    failed = _failed_messages(metrics)
    if failed:
        parts += ["## Failed frames", "", *failed, ""]
    if plots:
        parts += ["## Plots", ""]
        base = Path(base) if base is not None else metrics.run.results_dir
        for p in plots:
            rel = Path(p).relative_to(base) if Path(p).is_relative_to(base) else Path(p)
            parts += [f"![{Path(p).stem}]({rel.as_posix()})", ""]
    return "\n".join(parts).rstrip() + "\n"


def write_report(
    metrics: Metrics,
    out_dir: Path | None = None,
    *,
    plots: bool = True,
    building_map: Any = None,
    map_path: str | Path | None = None,
    every: int | None = None,
    plot_format: str = "png",
) -> ReportFiles:
    """Write ``metrics.json``, ``report.md`` and (``plots=True``) ``plots/*.<plot_format>`` (png, pdf, svg)
    into ``out_dir`` (default: the results directory).

    ``building_map`` is drawn under the trajectory; without it the map is loaded from ``map_path`` (the
    CLI's ``--map``) or run.json's ``map`` when possible.
    """
    out_dir = Path(out_dir) if out_dir is not None else metrics.run.results_dir
    out_dir.mkdir(parents=True, exist_ok=True)
    metrics_json = out_dir / "metrics.json"
    write_json(metrics_json, json.loads(metrics.to_json()))
    made: list[Path] = []
    if plots:
        from .plots import load_plot_map, write_plots

        if building_map is None:
            building_map = load_plot_map(metrics.run, map_path)
        made = write_plots(metrics, out_dir / "plots", building_map, every, plot_format)
    report = out_dir / "report.md"
    report.write_text(render_report(metrics, made, out_dir))
    return ReportFiles(metrics_json, report, tuple(made))
