"""``hybridloc simulate-indoor``: write an indoor scenario (floor-plan map, landmarks, LiDAR scans, RGB-D
images,
encoders, IMU, truth) that ``hybridloc run DIR`` reads without further options."""

from __future__ import annotations

from pathlib import Path

import click

from .options import progress_enabled


@click.command("simulate-indoor")
@click.option(
    "--out",
    "out_dir",
    required=True,
    type=click.Path(file_okay=False, path_type=Path),
    help="Scenario directory to write (must not exist or be empty).",
)
@click.option(
    "--scenario", default="ubot-lab", show_default=True, help="Floor plan (ubot-lab: fusion paper Fig. 6)."
)
@click.option("--seed", type=int, default=0, show_default=True, help="Seed of every random choice.")
@click.option(
    "--locations",
    default="A,B,C,D",
    show_default=True,
    help="Test locations visited, comma-separated (route order is the scenario's).",
)
@click.option(
    "--repeats", type=click.IntRange(min=1), default=5, show_default=True, help="Round trips per location."
)
@click.option(
    "--rate-hz",
    type=click.FloatRange(min=0.5, max=50),
    default=5.0,
    show_default=True,
    help="Frame rate (LiDAR sweeps; camera images every --camera-every frames).",
)
@click.option("--camera-every", type=click.IntRange(min=1), default=1, show_default=True)
@click.option(
    "--malfunction",
    default="C",
    show_default=True,
    help="Location where depth errors and spurious corners are injected, or 'none'.",
)
@click.option(
    "--map-source",
    type=click.Choice(["exact", "slam"]),
    default="exact",
    show_default=True,
    help="Published map: the floor plan (the paper's hand-refined map) or built by SLAM from a mapping run.",
)
@click.option(
    "--clean",
    is_flag=True,
    help="Without the real-robot error sources (sensor time offsets, laser mount error, people, glass).",
)
@click.pass_context
def simulate_indoor_cmd(
    ctx, out_dir, scenario, seed, locations, repeats, rate_hz, camera_every, malfunction, map_source, clean
):
    """Simulate the fusion paper's protocol: rotate at each test location until its QR code is found, then
    round trips along ±Y (+1 m and back, −2 m and back)."""
    from ..simulation.indoor import IndoorSimConfig, simulate_indoor

    locs = tuple(v.strip() for v in locations.split(",") if v.strip())
    if not locs:
        raise click.BadParameter("expected at least one location", param_hint="--locations")
    cfg = IndoorSimConfig(
        scenario=scenario,
        seed=seed,
        locations=locs,
        repeats=repeats,
        rate_hz=rate_hz,
        camera_every=camera_every,
        malfunction_location=None if malfunction.lower() == "none" else malfunction,
        map_source=map_source,
    )
    if clean:
        cfg = cfg.clean()
    res = simulate_indoor(out_dir, cfg, progress=progress_enabled(ctx))
    click.echo(f"wrote {res.frames} frames ({res.duration_s:.0f} s) to {res.out}")
