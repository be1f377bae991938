"""``hybridloc simulate``: write a simulated drive (KITTI raw layout + published map + priors + truth)."""

from __future__ import annotations

from pathlib import Path

import click

from .options import ODOMETRY_BOUNDS, progress_enabled


class SpeedRange(click.ParamType):
    """``LO:HI`` in m/s, 0 < LO ≤ HI."""

    name = "LO:HI"

    def convert(self, value, param, ctx):
        if isinstance(value, tuple):
            return value
        try:
            lo, hi = (float(v) for v in str(value).split(":"))
        except ValueError:
            self.fail(f"expected LO:HI in m/s, got {value!r}", param, ctx)
        if not (0 < lo <= hi):
            self.fail(f"expected 0 < LO ≤ HI, got {value!r}", param, ctx)
        return (lo, hi)


class LatLon(click.ParamType):
    """``LAT,LON`` in WGS84 degrees."""

    name = "LAT,LON"

    def convert(self, value, param, ctx):
        if isinstance(value, tuple):
            return value
        try:
            lat, lon = (float(v) for v in str(value).split(","))
        except ValueError:
            self.fail(f"expected LAT,LON in degrees, got {value!r}", param, ctx)
        if not (-80 <= lat <= 84 and -180 <= lon <= 180):
            self.fail(
                f"expected a latitude in [-80, 84] and a longitude in [-180, 180], got {value!r}", param, ctx
            )
        return (lat, lon)


@click.command("simulate")
@click.option(
    "--map",
    "map_path",
    type=click.Path(exists=True, dir_okay=False, path_type=Path),
    help="OSM (.osm/.osm.gz/.pbf) or CityGML building map to drive in.",
)
@click.option("--procedural", is_flag=True, help="Generate a city (the default when no --map is given).")
@click.option(
    "--out",
    "out_dir",
    required=True,
    type=click.Path(file_okay=False, path_type=Path),
    help="Scenario directory to write.",
)
@click.option("--frames", type=click.IntRange(min=1), help="Number of frames at 10 Hz (default 100).")
@click.option("--sensor", type=click.Choice(["hdl64", "cepton-vista"]), help="LiDAR profile (default hdl64).")
@click.option(
    "--map-error",
    type=click.Choice(["none", "lod2", "osm", "kitti-osm"]),
    help="Error of the published map (default none).",
)
@click.option("--map-crs", help="CRS of a map file that names none, e.g. EPSG:31467.")
@click.option(
    "--prior-radius", type=click.FloatRange(min=0, min_open=True), help="Prior position bound (m, default 5)."
)
@click.option(
    "--prior-yaw-deg", type=click.FloatRange(min=0, min_open=True), help="Prior yaw bound (deg, default 10)."
)
@click.option("--seed", type=int, help="Seed of every random choice (default 0).")
@click.option(
    "--outliers", type=click.FloatRange(0, 0.5), help="Share of returns beyond the range bound (default 0)."
)
@click.option(
    "--noise-fraction",
    type=click.FloatRange(0, 1, max_open=True),
    help="Uniform noise within ± this share of each sensor bound (default 0.8).",
)
@click.option("--speed-range", type=SpeedRange(), help="Cruise speeds LO:HI (m/s, default 5:12).")
@click.option("--anchor", type=LatLon(), help="LAT,LON of the procedural city (default 49.0,8.4).")
@click.option(
    "--config",
    "config_file",
    type=click.Path(exists=True, dir_okay=False, path_type=Path),
    help="YAML of simulator parameters (docs/simulation.md); options override it.",
)
@click.option(
    "--odometry-noise",
    type=ODOMETRY_BOUNDS,
    help="Write dead-reckoned OXTS whose per-step increment errors stay within FRAC,M,DEG (drawn at ≤ 80 %% of "
    "them, correlated) and declare these bounds in scenario.yaml (default: near-exact OXTS, no bounds).",
)
@click.pass_context
def simulate_cmd(
    ctx,
    map_path,
    procedural,
    out_dir,
    frames,
    sensor,
    map_error,
    map_crs,
    prior_radius,
    prior_yaw_deg,
    seed,
    outliers,
    noise_fraction,
    speed_range,
    anchor,
    config_file,
    odometry_noise,
):
    """Simulate a drive with exact ground truth and write it as a scenario directory that
    `hybridloc run DIR` reads."""
    import time

    from ..config.simulation import load_simulation_config
    from ..simulation import simulate

    if map_path is not None and procedural:
        raise click.BadParameter(
            "give either --map FILE or --procedural, not both", param_hint="--procedural"
        )
    overrides = {
        "map_path": str(map_path.resolve()) if map_path else None,
        "map_crs": map_crs,
        "frames": frames,
        "sensor": sensor,
        "seed": seed,
        "map_error.model": map_error,
        "prior.pos_radius_m": prior_radius,
        "prior.yaw_radius_deg": prior_yaw_deg,
        "noise.outlier_fraction": outliers,
        "noise.noise_fraction": noise_fraction,
        "trajectory.speed_range_mps": list(speed_range) if speed_range else None,
        "city.anchor_lat": anchor[0] if anchor else None,
        "city.anchor_lon": anchor[1] if anchor else None,
        "odometry.bounds": list(odometry_noise) if odometry_noise else None,
    }
    cfg = load_simulation_config(config_file, overrides)
    if procedural and cfg.map_path is not None:
        cfg = cfg.model_copy(update={"map_path": None})
    t0 = time.perf_counter()
    timings: dict = {}
    out = simulate(cfg, out_dir, progress=progress_enabled(ctx), timings=timings)
    if not (ctx.find_root().obj or {}).get("quiet"):
        names = ("city", "trajectory", "world", "map_error", "lidar", "write_scans", "priors")
        stages = ", ".join(f"{k} {timings[k]:.2f} s" for k in names if k in timings)
        click.echo(
            f"{cfg.frames} frames in {out} ({time.perf_counter() - t0:.1f} s: {stages}; "
            f"{timings['per_frame_lidar_s'] * 1e3:.0f} ms per sweep)"
        )
