"""``hybridloc map info FILE``: what a building map holds once loaded (DESIGN §2)."""

from __future__ import annotations

import json
from pathlib import Path

import click


@click.group("map")
def map_group() -> None:
    """Inspect building maps (OSM XML / PBF, CityGML 1.0–3.0)."""


@map_group.command("info")
@click.argument("file", type=click.Path(exists=True, dir_okay=False, path_type=Path))
@click.option("--map-crs", help="CRS of a map file that names none, e.g. EPSG:31467.")
@click.option("--format", "fmt", type=click.Choice(["text", "json"]), default="text", show_default=True,
              help="Output format.")
def info_cmd(file: Path, map_crs: str | None, fmt: str) -> None:
    """Load FILE (format detected from its contents), project it to UTM, build its facades and summarise."""
    import time

    from ..maps import load_map, map_summary

    t0 = time.perf_counter()
    bmap = load_map(file, crs=map_crs)
    summary = map_summary(bmap)
    summary["load_time_s"] = round(time.perf_counter() - t0, 3)
    if fmt == "json":
        click.echo(json.dumps(summary, indent=2))
        return
    b = summary["bounds"]
    h = summary["height_m"]
    lines = [
        f"map        {summary['source']}",
        f"format     {summary['format']}",
        f"CRS        {summary['crs']} (source {summary['source_crs_name']})",
        f"buildings  {summary['buildings']} (with LoD2 surfaces: {summary['buildings_with_surfaces']}, "
        f"surfaces: {summary['surfaces']})",
        f"heights    min {h['min']:.1f} m, median {h['median']:.1f} m, max {h['max']:.1f} m"
        if h["min"] is not None else "heights    unknown",
        f"facades    {summary['facades']} (total {summary['facade_length_m']:.0f} m, "
        f"median {summary['facade_median_length_m']:.1f} m)",
        f"streets    {summary['streets']} (total {summary['street_length_m']:.0f} m)",
        f"bounds     E {b[0]:.1f} … {b[2]:.1f}, N {b[1]:.1f} … {b[3]:.1f} "
        f"({b[2] - b[0]:.0f} × {b[3] - b[1]:.0f} m)",
        f"bounds     lat {summary['bounds_wgs84'][0]:.6f} … {summary['bounds_wgs84'][2]:.6f}, "
        f"lon {summary['bounds_wgs84'][1]:.6f} … {summary['bounds_wgs84'][3]:.6f}",
        f"map error  ±{summary['pos_bound_m']} m, ±{summary['angle_bound_deg']}°",
        f"warnings   {summary['warnings']} skipped or repaired elements",
        f"loaded in  {summary['load_time_s']:.2f} s",
    ]
    click.echo("\n".join(lines))
