"""The papers' tables from :class:`~hybridloc_cli.evaluation.metrics.Metrics`.

Methods are columns, metrics rows, as in the interval paper's Tables I–III (set quality, then the accuracy of
the estimates: bounded = ``hybrid``, unbounded, MCL, plus every other method present) and the fusion paper's
Table 2 (time per method) and Fig. 10 (MAE per axis with standard errors). Renderers: ``text`` (terminal),
``md``, ``latex`` (one ``tabular`` per section) and ``csv`` (machine-readable: one row per method, one
column per metric key of DESIGN §5, plain numbers).

:func:`render_method_table` renders one method × metric table of a results directory; ``make reproduce``'s
summary reuses it (and :func:`metric_frame` for the raw numbers beside the paper's).
"""

from __future__ import annotations

import io
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from .metrics import Metrics, evaluate, order_methods

DISPLAY_NAMES = {
    "hybrid": "Bounded (hybrid)",
    "unbounded": "Unbounded",
    "mcl": "MCL",
    "ekf": "EKF",
    "amcl": "AMCL",
    "iamcl": "IAMCL",
    "prior": "Prior",
    "hybrid-track": "Tracked (beyond the paper)",
    "hybrid-global": "Global (beyond the paper)",
}
MISSING = "–"


@dataclass(frozen=True)
class Row:
    """One table row: a metric key, its label and how to show it (``pct``, ``m``, ``deg``, ``s``, ``count``, ``mean``);
    ``se_key`` adds "± SE" from another key."""

    key: str
    label: str
    unit: str
    se_key: str | None = None


#: Interval paper, Tables I–III (in the paper's order).
INTERVAL_ROWS = (
    Row("containment_pct", "Encloses ground truth pose", "pct"),
    Row("avg_small_side_radius_m", "Average radius of smaller side", "m"),
    Row("avg_large_side_radius_m", "Average radius of larger side", "m"),
    Row("avg_orientation_radius_deg", "Average orientation interval radius", "deg"),
    Row("rmse_translation_m", "Translation RMSE", "m"),
    Row("mean_orientation_error_deg", "Average orientation error", "deg"),
    Row("max_translation_error_m", "Largest translation error", "m"),
    Row("max_orientation_error_deg", "Largest orientation error", "deg"),
    Row("outside_feasible_pct", "Result outside feasible pose sets", "pct"),
)
#: Fusion paper, Fig. 10 (MAE per axis, standard error) and further translation statistics.
ACCURACY_ROWS = (
    Row("mae_x_m", "MAE x", "m", "mae_x_se_m"),
    Row("mae_y_m", "MAE y", "m", "mae_y_se_m"),
    Row("mean_translation_error_m", "Mean translation error", "m"),
    Row("median_translation_error_m", "Median translation error", "m"),
    Row("misleading_information_pct", "Error beyond protection radius", "pct"),
)
#: Fusion paper, Table 2 (mean time per frame); the stage rows are added per results directory.
RUNTIME_ROWS = (
    Row("mean_runtime_s", "Mean time per frame", "s"),
    Row("median_runtime_s", "Median time per frame", "s"),
    Row("max_runtime_s", "Largest time per frame", "s"),
)
#: Association of the interval methods on simulated data (evaluation/association.py); shown only where known.
ASSOCIATION_ROWS = (
    Row("association_recall", "Association recall (seen facades matched)", "ratio"),
    Row("association_precision", "Association precision (matches on a hit facade)", "ratio"),
    Row("assoc_seen_facades", "Facades seen (frames × facades)", "count"),
    Row("assoc_seen_matched", "Seen facades matched", "count"),
    Row("assoc_seen_matched_primary", "Seen facades a line was extracted for", "count"),
    Row("assoc_matches", "Matches", "count"),
    Row("assoc_matches_correct", "Matches whose supporting returns hit the facade", "count"),
)
FRAME_ROWS = (
    Row("frames", "Frames scored", "count"),
    Row("frames_ok", "Status ok", "count"),
    Row("frames_no_facades", "Status no_facades", "count"),
    Row("frames_empty_set", "Status empty_set", "count"),
    Row("frames_failed", "Status failed", "count"),
    Row("frames_with_estimate", "Frames with an estimate", "count"),
    Row("reinit_frames", "Re-initialised from the prior (tracking)", "count"),
)

#: Methods with several disjoint sets per frame (``sets.csv``: ``hybrid-global``).
COMPONENT_ROWS = (
    Row("components_containment_pct", "Truth inside one of the sets", "pct"),
    Row("mean_components", "Sets per frame (mean)", "mean"),
    Row("max_components", "Sets per frame (largest)", "count"),
    Row("single_set_pct", "Frames with a single set", "pct"),
    Row("frames_until_unique", "Frames until a single set", "count"),
    Row("wrong_unique_frames", "Single set without the truth", "count"),
)


def display_name(method: str) -> str:
    return DISPLAY_NAMES.get(method, method)


def runtime_rows(metrics: Metrics) -> tuple[Row, ...]:
    """:data:`RUNTIME_ROWS` plus one row per stage any method timed (``runtime_<stage>_s``)."""
    stages = list(dict.fromkeys(s for name in metrics.methods for s in metrics.stages.get(name, ())))
    return RUNTIME_ROWS + tuple(Row(f"runtime_{s}_s", f"Stage {s}", "s") for s in stages)


def sections(metrics: Metrics) -> list[tuple[str, tuple[Row, ...]]]:
    """The report's tables: (heading, rows)."""
    out = [
        ("Pose sets and estimates (interval paper, Tables I–III)", INTERVAL_ROWS),
        ("Accuracy per axis (fusion paper, Fig. 10)", ACCURACY_ROWS),
        ("Time per frame (fusion paper, Table 2)", runtime_rows(metrics)),
        ("Frames", FRAME_ROWS),
    ]
    if any(m.association is not None for m in metrics.methods.values()):
        out.insert(1, ("Association (simulated: the facades the returns hit)", ASSOCIATION_ROWS))
    if any(m.mean_components is not None for m in metrics.methods.values()):
        out.append(("Several disjoint sets (global localization)", COMPONENT_ROWS))
    return out


def title(metrics: Metrics) -> str:
    """'Evaluation of <dataset> with <map>', marked when the ground truth is a SLAM reference."""
    run = metrics.run
    name = Path(run.dataset).name if run.dataset else run.results_dir.name
    text = f"Evaluation of {name}"
    if run.map:
        text += f" with {Path(run.map).name}"
    if run.slam_reference:
        text += " (ground truth: SLAM-corrected reference poses, not independent truth)"
    elif run.truth == "none":
        text += " (no ground truth: set sizes and times only)"
    return text


def metric_frame(metrics: Metrics, keys: Sequence[str] | None = None, methods: Sequence[str] | None = None):
    """Raw numbers: a DataFrame indexed by metric key with one column per method (NaN = not applicable)."""
    methods = order_methods(methods if methods is not None else metrics.methods)
    data = {m: metrics.methods[m].to_dict() for m in methods}
    if keys is None:
        keys = list(dict.fromkeys(k for d in data.values() for k in d))
    return pd.DataFrame(
        {m: [_num(data[m].get(k)) for k in keys] for m in methods}, index=list(keys), dtype=float
    )


def _num(v) -> float:
    if v is None or isinstance(v, bool):
        return float("nan") if v is None else float(v)
    return float(v)


def format_value(value, unit: str, se=None, style: str = "text") -> str:
    """A metric value as the papers print it: '99.8 %', '0.237 m', '1.8°', '0.036 s', '0.05 ± 0.01 m'
    (times under 10 ms in ms: '9.5 ms')."""
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "--" if style == "latex" else MISSING
    latex = style == "latex"
    pm = " $\\pm$ " if latex else " ± "
    has_se = se is not None and math.isfinite(se)
    if unit == "count":
        return str(int(value))
    if unit == "ratio":
        return f"{value:.3f}"
    if unit == "mean":  # a mean of counts
        return f"{value:.2f}"
    if unit == "pct":
        return f"{value:.1f}\\,\\%" if latex else f"{value:.1f} %"
    if unit == "deg":
        sym = "$^\\circ$" if latex else "°"
        return f"{value:.3f}{pm}{se:.3f}{sym}" if has_se else f"{value:.3f}{sym}"
    if unit == "s":  # the papers print seconds ("0.036 s", "2.09 s"); below 10 ms milliseconds read better
        if 0 < abs(value) < 0.01:
            return f"{value * 1e3:.3g}\\,ms" if latex else f"{value * 1e3:.3g} ms"
        return f"{value:.3g}\\,s" if latex else f"{value:.3g} s"
    num = f"{value:.3f}{pm}{se:.3f}" if has_se else f"{value:.3f}"
    return f"{num}\\,m" if latex else f"{num} m"


def method_table(
    metrics: Metrics, rows: Sequence[Row], methods: Sequence[str] | None = None, style: str = "text"
) -> pd.DataFrame:
    """Formatted strings: one row per :class:`Row` (index = label), one column per method (display name)."""
    methods = order_methods(methods if methods is not None else metrics.methods)
    cols = {}
    for m in methods:
        d = metrics.methods[m].to_dict()
        cols[display_name(m)] = [
            format_value(d.get(r.key), r.unit, d.get(r.se_key) if r.se_key else None, style) for r in rows
        ]
    return pd.DataFrame(cols, index=[r.label for r in rows])


_LATEX_SPECIAL = {
    "&": r"\&",
    "%": r"\%",
    "$": r"\$",
    "#": r"\#",
    "_": r"\_",
    "{": r"\{",
    "}": r"\}",
    "~": r"\textasciitilde{}",
    "^": r"\textasciicircum{}",
    "\\": r"\textbackslash{}",
    "–": "--",
    "—": "---",
    "×": r"$\times$",
    "±": r"$\pm$",
}


def latex_escape(text: str) -> str:
    return "".join(_LATEX_SPECIAL.get(c, c) for c in str(text))


def _render_text(df: pd.DataFrame, heading: str, corner: str = "Method") -> str:
    body = df.to_string(justify="right")
    if not heading:
        return body
    width = max(len(line) for line in body.splitlines())
    return f"{heading}\n{'-' * max(width, len(heading))}\n{body}"


def _render_md(df: pd.DataFrame, heading: str | None, corner: str = "Method") -> str:
    lines = [f"**{heading}**", ""] if heading else []
    lines.append(f"| {corner} | " + " | ".join(str(c) for c in df.columns) + " |")
    lines.append("| --- |" + " ---: |" * len(df.columns))
    for label, row in df.iterrows():
        lines.append(f"| {label} | " + " | ".join(str(v) for v in row) + " |")
    return "\n".join(lines)


def _render_latex(df: pd.DataFrame, heading: str | None, corner: str = "Method") -> str:
    cols = "l" + "r" * len(df.columns)
    lines = [
        r"\begin{table}[t]",
        r"  \centering",
        f"  \\begin{{tabular}}{{{cols}}}",
        r"    \hline",
        f"    {latex_escape(corner)} & " + " & ".join(latex_escape(c) for c in df.columns) + r" \\",
        r"    \hline",
    ]
    for label, row in df.iterrows():  # values are already LaTeX (style="latex")
        lines.append(f"    {latex_escape(label)} & " + " & ".join(str(v) for v in row) + r" \\")
    lines += [r"    \hline", r"  \end{tabular}"]
    if heading:
        lines.append(f"  \\caption{{{latex_escape(heading)}}}")
    lines.append(r"\end{table}")
    return "\n".join(lines)


def render_dataframe(
    df: pd.DataFrame, fmt: str = "md", heading: str | None = None, corner: str = "Method"
) -> str:
    """Render a table of formatted strings (index = row labels, ``corner`` = header of the label column) as
    ``text``, ``md`` or ``latex``."""
    renderers = {"text": _render_text, "md": _render_md, "latex": _render_latex}
    if fmt not in renderers:
        raise ValueError(f"fmt: expected text, md or latex, got {fmt!r}")
    return renderers[fmt](df, heading or "", corner)


def render_method_table(
    source: Metrics | Path | str,
    fmt: str = "md",
    rows: Sequence[Row] = INTERVAL_ROWS,
    methods: Sequence[str] | None = None,
    heading: str | None = None,
) -> str:
    """One method × metric table (methods as columns) of a results directory or of computed metrics.

    Parameters
    ----------
    source : Metrics or path of a results directory
    fmt : "text", "md" or "latex"
    rows : the rows to show (default: the interval paper's Tables I–III)
    methods : subset / order of methods (default: all, in the papers' order)
    heading : caption; default: :func:`title` of the run
    """
    metrics = source if isinstance(source, Metrics) else evaluate(Path(source))
    if fmt not in ("text", "md", "latex"):
        raise ValueError(f"fmt: expected text, md or latex, got {fmt!r}")
    heading = title(metrics) if heading is None else heading
    df = method_table(metrics, rows, methods, style="latex" if fmt == "latex" else "text")
    return render_dataframe(df, fmt, heading)


def location_table(metrics: Metrics, style: str = "text") -> pd.DataFrame | None:
    """MAE x / y ± SE per test location (rows) and method (columns), or None without a location column."""
    if not metrics.locations:
        return None
    methods = order_methods(metrics.locations)
    locs = sorted({loc.location for m in methods for loc in metrics.locations[m]})
    index = [f"{loc} {axis}" for loc in locs for axis in ("x", "y")]
    cols = {}
    for m in methods:
        by = {loc.location: loc for loc in metrics.locations[m]}
        vals = []
        for loc in locs:
            e = by.get(loc)
            vals.append(format_value(e.mae_x_m if e else None, "m", e.mae_x_se_m if e else None, style))
            vals.append(format_value(e.mae_y_m if e else None, "m", e.mae_y_se_m if e else None, style))
        cols[display_name(m)] = vals
    return pd.DataFrame(cols, index=index)


def metrics_csv(metrics: Metrics) -> str:
    """One row per method, one column per metric key (DESIGN §5 + extras), plain numbers, empty = n/a."""
    frame = metric_frame(metrics).T
    frame.index.name = "method"
    buf = io.StringIO()
    frame.to_csv(buf, float_format="%.9g", lineterminator="\n")
    return buf.getvalue()


def render(metrics: Metrics, fmt: str = "table") -> str:
    """Everything ``hybridloc eval`` prints: the title and each section, in ``table``/``md``/``latex``/
    ``csv``/``json``."""
    if fmt == "json":
        return metrics.to_json()
    if fmt == "csv":
        return metrics_csv(metrics)
    style = {"table": "text", "md": "md", "latex": "latex"}.get(fmt)
    if style is None:
        raise ValueError(f"fmt: expected table, md, csv, latex or json, got {fmt!r}")
    parts = []
    head = title(metrics)
    if style == "text":
        parts.append(f"{head}\n{'=' * len(head)}")
    elif style == "md":
        parts.append(f"### {head}")
    # LaTeX tables stand alone in a paper: their captions carry the run's title (like "Evaluation of T_1
    # with LOD2 Map." in the interval paper)
    caption = (lambda h: f"{head}. {h}") if style == "latex" else (lambda h: h)
    for heading, rows in sections(metrics):
        parts.append(render_method_table(metrics, style, rows, heading=caption(heading)))
    loc = location_table(metrics, "latex" if style == "latex" else "text")
    if loc is not None:
        heading = caption("MAE per location (fusion paper, Fig. 10)")
        parts.append(render_dataframe(loc, style, heading, "Location"))
    return "\n\n".join(parts) + "\n"
