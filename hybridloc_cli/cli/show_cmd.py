"""``hybridloc show DATASET --frame N --out FILE.png``: one frame's points over the map."""

from __future__ import annotations

from pathlib import Path

import click


@click.command("show")
@click.argument("dataset", type=click.Path(exists=True, path_type=Path))
@click.option(
    "--frame", type=click.IntRange(min=0), default=0, show_default=True, help="Frame index (0-based)."
)
@click.option(
    "--out",
    "out_path",
    required=True,
    type=click.Path(dir_okay=False, path_type=Path),
    help="PNG file to write.",
)
@click.option(
    "--map",
    "map_path",
    type=click.Path(exists=True, dir_okay=False, path_type=Path),
    help="Building map; default: the dataset's own.",
)
@click.option(
    "--radius",
    type=click.FloatRange(min=1),
    default=60.0,
    show_default=True,
    help="Half the side of the area shown (m).",
)
@click.pass_context
def show_cmd(ctx, dataset, frame, out_path, map_path, radius):
    """Render frame N of DATASET: points (coloured by height) over the map, with the true pose, the prior
    box and the sensor's heading."""
    if out_path.suffix.lower() != ".png":
        raise click.BadParameter(f"expected a .png file, got {out_path.name!r}", param_hint="--out")
    from ..simulation.render import render_frame

    out = render_frame(dataset, frame, out_path, map_path=map_path, view_radius_m=radius)
    if not (ctx.find_root().obj or {}).get("quiet"):
        click.echo(f"wrote {out}")
