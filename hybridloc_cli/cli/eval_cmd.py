"""``hybridloc eval RESULTS_DIR``: DESIGN §5's metrics from the result files, the papers' tables, plots and
exports."""

from __future__ import annotations

from pathlib import Path

import click

FORMATS = ("table", "md", "csv", "latex", "json")


def _export_formats(ctx, param, value):
    if value is None:
        return ()
    from ..errors import ConfigError
    from ..evaluation.export import parse_formats

    try:
        return parse_formats(value)
    except ConfigError as exc:
        raise click.BadParameter(str(exc).split(": ", 1)[-1], ctx=ctx, param=param) from None


@click.command("eval")
@click.argument("results_dir", type=click.Path(exists=True, file_okay=False, path_type=Path))
@click.option(
    "--format",
    "fmt",
    type=click.Choice(FORMATS),
    default="table",
    show_default=True,
    help='How to print the tables (json: {"methods": {NAME: {metric: value}}}).',
)
@click.option("--plots/--no-plots", default=True, show_default=True, help="Write RESULTS_DIR/plots/*.")
@click.option(
    "--plot-format",
    type=click.Choice(("png", "pdf", "svg")),
    default="png",
    show_default=True,
    help="File format of the plots (pdf, svg: vector figures for papers).",
)
@click.option(
    "--map",
    "map_path",
    type=click.Path(exists=True, dir_okay=False, path_type=Path),
    help="Map drawn under the trajectory when run.json names none (or to override it).",
)
@click.option(
    "--every",
    type=click.IntRange(min=1),
    help="Draw the feasible polygons of every K-th frame (default: about 30 polygons).",
)
@click.option(
    "--export",
    "export",
    callback=_export_formats,
    metavar="FORMATS",
    help="Also write trajectories / sets to RESULTS_DIR/export: comma-separated tum,kitti,kitti-devkit,geojson.",
)
@click.pass_context
def eval_cmd(ctx, results_dir, fmt, plots, plot_format, map_path, every, export):
    """Evaluate the results of `hybridloc run` in RESULTS_DIR: print the tables and write metrics.json,
    report.md, <method>/errors.csv and plots/* into it."""
    from ..evaluation.export import export_results, write_errors
    from ..evaluation.metrics import evaluate
    from ..evaluation.report import write_report
    from ..evaluation.tables import render

    metrics = evaluate(results_dir)
    files = write_report(metrics, plots=plots, map_path=map_path, every=every, plot_format=plot_format)
    errors = write_errors(metrics)
    exported = export_results(metrics, export) if export else []
    click.echo(render(metrics, fmt), nl=False)
    if not (ctx.find_root().obj or {}).get("quiet"):
        note = f"wrote {files.metrics_json}, {files.report_md}"
        if errors:
            note += f", {len(errors)} errors.csv"
        if files.plots:
            note += f", {len(files.plots)} plots in {files.plots[0].parent}"
        if exported:
            note += f", {len(exported)} export files in {exported[0].parent}"
        click.echo(note, err=True)
