"""``hybridloc reproduce``: simulate the papers' benchmark scenarios, run every method, evaluate, and write
``DIR/summary.md`` beside the papers' numbers (what ``make reproduce`` runs)."""

from __future__ import annotations

from pathlib import Path

import click

from .options import progress_enabled


@click.command("reproduce")
@click.option(
    "--out",
    "out_dir",
    type=click.Path(file_okay=False, path_type=Path),
    default=Path("results/paper"),
    show_default=True,
    help="Directory of the reproduction (one sub-directory per scenario, summary.md).",
)
@click.option(
    "--frames",
    type=click.IntRange(min=1),
    help="Frames per outdoor drive (default 300; with --short 20).",
)
@click.option("--short", is_flag=True, help="CI mode: fewer scenarios and frames (a few minutes).")
@click.option(
    "--data",
    "data_dir",
    type=click.Path(exists=True, file_okay=False, path_type=Path),
    help="Root of the real data (default: $HYBRIDLOC_DATA, else ../shared/data next to the repository).",
)
@click.option(
    "--jobs",
    type=click.IntRange(min=1),
    default=1,
    show_default=True,
    help="Processes per run (methods are split over them).",
)
@click.option("--seed", type=int, default=0, show_default=True, help="Seed of every simulation and run.")
@click.option(
    "--scenarios",
    help="Comma-separated scenario names to run (default: all; the others are listed as not selected).",
)
@click.pass_context
def reproduce_cmd(ctx, out_dir, frames, short, data_dir, jobs, seed, scenarios):
    """Reproduce the papers' experiments: simulate each scenario, run every applicable method, evaluate,
    and write OUT/summary.md with our numbers beside the papers'. A re-run continues where it stopped."""
    from ..evaluation.reproduce import reproduce

    obj = ctx.find_root().obj or {}
    quiet = obj.get("quiet", False)
    names = None
    if scenarios is not None:
        names = [s.strip() for s in scenarios.split(",") if s.strip()]
        if not names:
            raise click.BadParameter("expected at least one scenario name", param_hint="--scenarios")

    def echo(line: str) -> None:
        if not quiet:
            click.echo(line, err=True)

    result = reproduce(
        out_dir,
        frames=frames,
        short=short,
        data=data_dir,
        jobs=jobs,
        seed=seed,
        scenarios=names,
        progress=progress_enabled(ctx),
        echo=echo,
        console_warnings=obj.get("verbose", 0) > 0,
    )
    if not quiet:
        click.echo(str(result.summary_md))
