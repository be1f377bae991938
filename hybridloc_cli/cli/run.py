"""``hybridloc run DATASET``: run localization methods frame by frame and write the results files."""

from __future__ import annotations

from pathlib import Path

import click

from .options import FRAME_RANGE, METHOD_LIST, ODOMETRY_BOUNDS, TOPICS, progress_enabled


@click.command("run")
@click.argument("dataset", type=click.Path(exists=True, path_type=Path))
@click.option("--map", "map_path", type=click.Path(exists=True, dir_okay=False, path_type=Path),
              help="Building map (OSM, CityGML) or ROS map_server YAML; default: the dataset's own.")
@click.option("--map-crs", help="CRS of a map file that names none, e.g. EPSG:31467.")
@click.option("--priors", type=click.Path(exists=True, dir_okay=False, path_type=Path),
              help="Priors CSV (DESIGN §3); default: the dataset's GNSS with a seeded bounded error.")
@click.option("--methods", type=METHOD_LIST, help="Comma-separated methods, or 'all' (default).")
@click.option("--map-pos-bound", type=float, help="Map position uncertainty ± m (default: the dataset's, else 1.8).")
@click.option("--map-angle-bound", type=float, help="Map orientation uncertainty ± deg (default: dataset's, else 4.5).")
@click.option("--config", "config_file", type=click.Path(exists=True, dir_okay=False, path_type=Path),
              help="YAML configuration (see configs/).")
@click.option("--frames", type=FRAME_RANGE, help="Frames START:STOP (STOP exclusive).")
@click.option("--out", "out_dir", type=click.Path(file_okay=False, path_type=Path),
              help="Results directory (default: results/<dataset name>).")
@click.option("--jobs", type=click.IntRange(min=1), help="Processes (methods are split over them).")
@click.option("--resume", is_flag=True, help="Continue an interrupted run in --out.")
@click.option("--seed", type=int, help="Seed of every random choice (default 0).")
@click.option("--odometry-bounds", type=ODOMETRY_BOUNDS,
              help="Odometry error bounds per step FRAC,M,DEG (default: the dataset's, else 0.02,0.02,0.1).")
@click.option("--sensor", help="LiDAR box model (hdl64, cepton-vista, rplidar) where the dataset names none.")
@click.option("--topics", callback=TOPICS, metavar="K=TOPIC,...",
              help="ROS bag topics where several fit: lidar=/x,odom=/y,gnss=/z.")
@click.pass_context
def run_cmd(ctx, dataset, map_path, map_crs, priors, methods, map_pos_bound, map_angle_bound, config_file,
            frames, out_dir, jobs, resume, seed, odometry_bounds, sensor, topics):
    """Run methods over DATASET (KITTI raw/odometry, a simulated scenario, a ROS bag, a laser log, or a YAML
    experiment file) and write run.json, config.yaml and <method>/estimates.csv."""
    from ..evaluation.runner import config_for_run, run

    overrides = {
        "map.path": str(map_path.resolve()) if map_path else None,
        "map.crs": map_crs,
        "prior.path": str(priors.resolve()) if priors else None,
        "map.pos_bound_m": map_pos_bound,
        "map.angle_bound_deg": map_angle_bound,
        "jobs": jobs,
        "seed": seed,
        "sensor.profile": sensor,
        "dataset.topics": topics,
    }
    if odometry_bounds is not None:
        overrides.update(zip(("odometry.trans_bound_frac", "odometry.trans_bound_m", "odometry.yaw_bound_deg"),
                             odometry_bounds, strict=True))
    dataset_path, cfg = config_for_run(dataset, config_file, overrides)
    if out_dir is None:
        out_dir = Path("results") / dataset_path.resolve().name
    summary = run(dataset_path, cfg, out_dir, methods=methods, frames=frames, resume=resume,
                  progress=progress_enabled(ctx))
    if not (ctx.find_root().obj or {}).get("quiet"):
        for name in summary.methods:
            c = summary.status_counts.get(name, {})
            parts = ", ".join(f"{k} {v}" for k, v in sorted(c.items())) or "nothing new"
            click.echo(f"{name}: {parts}")
        click.echo(f"results in {summary.out_dir} ({summary.seconds:.1f} s)")
