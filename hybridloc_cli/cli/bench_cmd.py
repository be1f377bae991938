"""``hybridloc bench``: wall and CPU time per frame and per stage of each method, beside our targets and the
papers' timings (a benchmark: it measures and prints, it does not fail on a slow machine; it exits 1 when a
suite raised, after printing the others)."""

from __future__ import annotations

import json
from pathlib import Path

import click


def _names(value: str | None, param: str) -> list[str] | None:
    if value is None:
        return None
    names = [v.strip() for v in value.split(",") if v.strip()]
    if not names:
        raise click.BadParameter("expected at least one name", param_hint=param)
    return names


@click.command("bench")
@click.option(
    "--format",
    "fmt",
    type=click.Choice(["text", "json"]),
    default="text",
    show_default=True,
    help="Text tables, or one JSON object for machines.",
)
@click.option(
    "--frames",
    type=click.IntRange(min=1),
    default=10,
    show_default=True,
    help="Timed frames per suite (the real KITTI scans give at most 9).",
)
@click.option(
    "--methods",
    help="Comma-separated subset of hybrid, unbounded, hybrid-track, mcl, ekf, amcl, iamcl (hybrid-track runs on "
    "the outdoor suites' consecutive frames with their odometry, as in hybridloc run).",
)
@click.option("--suites", help="Comma-separated subset of kitti, simulated, indoor (default: all).")
@click.option(
    "--repeat",
    type=click.IntRange(min=1),
    default=1,
    show_default=True,
    help="Passes over the frames (a fresh localizer each).",
)
@click.option(
    "--data",
    "data_dir",
    type=click.Path(exists=True, file_okay=False, path_type=Path),
    help="Root of the real data (default: $HYBRIDLOC_DATA, else ../shared/data).",
)
@click.option("--seed", type=int, default=0, show_default=True)
@click.option(
    "--threads",
    type=click.IntRange(min=0),
    help="hybrid.threads for hybrid/unbounded/hybrid-track (default: the configuration's, 0 = all cores).",
)
@click.option(
    "--set",
    "settings",
    multiple=True,
    metavar="KEY=VALUE",
    help="A dotted configuration key for the outdoor suites, e.g. hybrid.orientation_splits=4 (repeatable).",
)
@click.pass_context
def bench_cmd(ctx, fmt, frames, methods, suites, repeat, data_dir, seed, threads, settings):
    """Time every method and its stages on real KITTI scans, simulated HDL-64 frames and the indoor
    scenario; print the medians next to the targets and the papers' values."""
    from ..config import parse_assignment
    from ..errors import ConfigError
    from ..evaluation.bench import BenchFailed, bench

    quiet = (ctx.find_root().obj or {}).get("quiet", False)
    try:
        overrides = dict(parse_assignment(item) for item in settings)
    except ConfigError as exc:
        raise click.BadParameter(str(exc).removeprefix("--set "), param_hint="--set") from None
    try:
        res = bench(
            frames=frames,
            methods=_names(methods, "--methods"),
            suites=_names(suites, "--suites"),
            repeat=repeat,
            data=data_dir,
            seed=seed,
            threads=threads,
            overrides=overrides,
            progress=None if quiet else (lambda line: click.echo(line, err=True)),
        )
    except ConfigError as exc:
        opt = str(exc).split(":", 1)[0]
        if opt in ("--methods", "--suites"):
            raise click.BadParameter(str(exc).split(": ", 1)[-1], param_hint=opt) from None
        raise
    except BenchFailed as exc:  # print what was measured, then exit 1 with the failure's one line
        _print(exc.result, fmt)
        raise
    _print(res, fmt)


def _print(res, fmt: str) -> None:
    from ..evaluation.bench import render_text

    if fmt == "json":
        click.echo(json.dumps(res, indent=2))
    else:
        click.echo(render_text(res), nl=False)
