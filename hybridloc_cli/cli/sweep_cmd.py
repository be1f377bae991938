"""``hybridloc sweep EXPERIMENT.yaml``: datasets × seeds × grid × methods as tasks on dask.distributed
(DESIGN §3 "Experiments"; docs/sweep.md)."""

from __future__ import annotations

import logging
from pathlib import Path

import click

from .options import progress_enabled


def _scheduler(ctx, param, value):
    from ..evaluation.sweep import check_scheduler

    try:
        return check_scheduler(value)
    except ValueError as exc:
        raise click.BadParameter(str(exc), ctx=ctx, param=param) from None


@click.command("sweep")
@click.argument("experiment", type=click.Path(dir_okay=False, path_type=Path))
@click.option(
    "--out",
    "out_dir",
    type=click.Path(file_okay=False, path_type=Path),
    help="Directory of the sweep (default: results/<experiment name>): runs/<run-id>/, runs.csv, summary.*.",
)
@click.option(
    "--scheduler",
    default="local",
    show_default=True,
    callback=_scheduler,
    help="'local' (an embedded LocalCluster) or the address of a running `dask scheduler`, tcp://HOST:PORT.",
)
@click.option(
    "--workers",
    type=click.IntRange(min=1),
    help="Worker processes of the local cluster, one thread each (default: the number of cores).",
)
@click.option("--resume", is_flag=True, help="Continue the sweep in --out: finished runs are kept, never recomputed.")
@click.pass_context
def sweep_cmd(ctx, experiment, out_dir, scheduler, workers, resume):
    """Run the experiment file EXPERIMENT.yaml — every dataset × seed × grid point, each an ordinary `run` +
    `eval` — and write runs.csv, summary.csv and summary.md (mean ± std over seeds). Exit 1 when a run failed."""
    from ..errors import HybridlocError
    from ..evaluation.sweep import sweep
    from ..evaluation.sweep_plan import load_experiment

    verbose = (ctx.find_root().obj or {}).get("verbose", 0)
    # Dask's own log (cluster start/stop at INFO, lost workers at WARNING) only with -v / -vv; set after
    # importing distributed, which configures its loggers on import
    import distributed  # noqa: F401

    level = {0: logging.ERROR, 1: logging.WARNING}.get(verbose, logging.INFO)
    logging.getLogger("distributed").setLevel(level)
    exp = load_experiment(experiment)
    if out_dir is None:
        out_dir = Path("results") / exp.name
    result = sweep(exp, out_dir, scheduler=scheduler, workers=workers, resume=resume, progress=progress_enabled(ctx),
                   worker_log_level=logging.CRITICAL if verbose == 0 else level)
    if not (ctx.find_root().obj or {}).get("quiet"):
        click.echo(
            f"{len(result.records)} runs ({result.computed} computed, {result.reused} finished earlier) on "
            f"{result.workers} workers in {result.seconds:.1f} s; {result.tables['runs.csv']}, "
            f"{result.tables['summary.md']}"
        )
    if result.failed:
        names = ", ".join(f"{r['run_id']} ({r.get('message', '')[:200]})" for r in result.failed)
        raise HybridlocError(f"{len(result.failed)} of {len(result.records)} runs failed: {names}")
