"""``hybridloc reproduce``: the papers' experiments (configs/experiments/reproduce.yaml) run by the sweep engine
over several seeds, and ``DIR/summary.md`` beside the papers' numbers (what ``make reproduce`` runs)."""

from __future__ import annotations

import logging
from pathlib import Path

import click

from .options import progress_enabled
from .sweep_cmd import _scheduler


@click.command("reproduce")
@click.option(
    "--out",
    "out_dir",
    type=click.Path(file_okay=False, path_type=Path),
    default=Path("results/paper"),
    show_default=True,
    help="Directory of the reproduction: runs/<run-id>/, datasets/, runs.csv, summary.md, summary.json.",
)
@click.option(
    "--frames",
    type=click.IntRange(min=1),
    help="Frames per outdoor drive (default 300; with --short 20).",
)
@click.option("--short", is_flag=True, help="CI mode: reproduce_short.yaml (fewer scenarios and frames).")
@click.option(
    "--data",
    "data_dir",
    type=click.Path(exists=True, file_okay=False, path_type=Path),
    help="Root of the real data (default: $HYBRIDLOC_DATA, else ../shared/data next to the repository).",
)
@click.option(
    "--seeds",
    type=click.IntRange(min=1),
    help="Number of seeds: every drive and run is repeated with seeds S … S+N−1 (default 3, the experiment "
    "file's); the tables give mean ± std over them.",
)
@click.option("--seed", "first_seed", type=click.IntRange(min=0), default=0, show_default=True,
              help="The first seed S.")
@click.option(
    "--workers",
    type=click.IntRange(min=1),
    help="Worker processes of the local Dask cluster, one run each at a time (default: the number of cores).",
)
@click.option(
    "--scheduler",
    default="local",
    show_default=True,
    callback=_scheduler,
    help="'local' (an embedded LocalCluster) or the address of a running `dask scheduler`, tcp://HOST:PORT.",
)
@click.option(
    "--scenarios",
    help="Comma-separated scenario names to run (default: all; the others are listed as not selected).",
)
@click.pass_context
def reproduce_cmd(ctx, out_dir, frames, short, data_dir, seeds, first_seed, workers, scheduler, scenarios):
    """Reproduce the papers' experiments: the experiment file configs/experiments/reproduce.yaml (--short:
    reproduce_short.yaml) run by the sweep engine — simulate each scenario, run every applicable method, evaluate,
    each over several seeds — and write OUT/summary.md with our numbers (mean ± std) beside the papers'. A re-run
    keeps the finished runs."""
    import distributed  # noqa: F401 - configures its loggers on import; quieted below

    from ..evaluation.reproduce import reproduce

    obj = ctx.find_root().obj or {}
    quiet = obj.get("quiet", False)
    verbose = obj.get("verbose", 0)
    logging.getLogger("distributed").setLevel({0: logging.ERROR, 1: logging.WARNING}.get(verbose, logging.INFO))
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
        seeds=seeds,
        first_seed=first_seed,
        scenarios=names,
        workers=workers,
        scheduler=scheduler,
        progress=progress_enabled(ctx),
        echo=echo,
    )
    if not quiet:
        click.echo(str(result.summary_md))
