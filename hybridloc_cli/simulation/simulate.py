"""``simulate``: one drive with exact ground truth over a real or procedural map, written as a scenario
directory (DESIGN §3) that ``hybridloc run DIR`` reads through the KITTI raw loader.

Pipeline (one random stream per stage, spawned from the seed, so e.g. the map error does not change when the
number of frames does):

1. the true 2D map: the procedural city, or an OSM / CityGML file (``maps.load_map``);
2. the drive along its streets (IMU = vehicle reference, level, 10 Hz);
3. the 3D world around the drive (bodies, facade detail, clutter) and its ray caster;
4. the published map (map error within the declared bounds), written as ``map.osm`` / ``map.gml``;
5. per frame: moving vehicles, the LiDAR pose (IMU pose ∘ ``T_imu_velo``), the sweep, ``.bin`` + labels;
6. OXTS packets (true pose of the IMU, noisy ``vf, vl, wu``), timestamps, calibration, truth.csv, priors.csv,
   scenario.yaml.
"""

from __future__ import annotations

import datetime as dt
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import shapely
import yaml
from scipy.spatial.transform import Rotation

from ..config.simulation import SimulationConfig
from ..errors import ConfigError, MapFormatError
from ..maps.projection import geographic_heading, meridian_convergence, to_wgs84
from ..sensors import get_profile
from ..types import Building, Pose2, wrap_angle
from .city import SourceMap, procedural_city
from .facade_hits import FacadeAttribution, hit_rows, write_facades, write_hits
from .lidar import simulate_scan
from .maperror import PublishedMap, publish_map
from .scene import assemble_world, moving_vehicles
from .trajectory import Trajectory, medial_axis, plan_trajectory
from .world import WALL, RayCaster, World
from .writers import (
    OXTS_DATAFORMAT,
    kitti_timestamps,
    oxts_line,
    write_calibration,
    write_citygml,
    write_labels,
    write_lines,
    write_osm,
    write_truth,
    write_velodyne,
)

log = logging.getLogger(__name__)

STAGES = ("city", "trajectory", "world", "map_error", "lidar", "priors", "odometry", "moving")


def calibration_matrix(translation_m, rotation_deg) -> np.ndarray:
    """(4, 4) ``T_velo_imu`` from KITTI-style T (m) and roll, pitch, yaw (deg) of R = Rz·Ry·Rx."""
    T = np.eye(4)
    r, p, y = np.deg2rad(rotation_deg)
    T[:3, :3] = Rotation.from_euler("ZYX", [y, p, r]).as_matrix()
    T[:3, 3] = translation_m
    return T


def load_source_map(cfg: SimulationConfig) -> SourceMap:
    """The true 2D map of the drive: the input file through ``maps.load_map``, or the procedural city."""
    if cfg.map_path is None:
        raise ConfigError("simulation: map_path is None; use procedural_city")
    from ..config.core import MapConfig
    from ..maps import load_map

    bmap = load_map(cfg.map_path, crs=cfg.map_crs, config=MapConfig(crs=cfg.map_crs))
    fmt = "citygml" if bmap.format.startswith("citygml") else "osm"
    good = []
    for b in bmap.buildings:
        fp = b.footprint
        if not fp.is_valid:
            fp = shapely.make_valid(fp)
            polys = [p for p in shapely.get_parts(fp) if p.geom_type == "Polygon"]
            if not polys:
                log.warning("%s: building %s has no valid footprint; skipped", cfg.map_path, b.id)
                continue
            fp = shapely.MultiPolygon(polys) if len(polys) > 1 else polys[0]
        good.append(Building(b.id, fp, b.height_m, b.ground_z_m, b.surfaces))
    if fmt == "citygml":
        gz = np.array([b.ground_z_m for b in good if b.ground_z_m is not None], dtype=float)
        if not len(gz):
            gz = np.array(
                [np.min(np.concatenate([s.vertices[:, 2] for s in b.surfaces])) for b in good if b.surfaces]
            )
        ground_z = float(np.percentile(gz, 10)) if len(gz) else 0.0
    else:
        ground_z = cfg.city.ground_alt_m
    return SourceMap(
        crs=bmap.crs,
        format=fmt,
        buildings=tuple(good),
        streets=tuple(bmap.streets),
        ground_z=ground_z,
        path=str(cfg.map_path),
        source_crs=bmap.source_crs,
    )


def _start_time(cfg: SimulationConfig) -> dt.datetime:
    try:
        day = dt.datetime.strptime(cfg.date, "%Y_%m_%d")
        hms, _, frac = cfg.start_time.partition(".")
        h, m, s = (int(v) for v in hms.split(":"))
        us = int((frac + "000000")[:6]) if frac else 0
        return day.replace(hour=h, minute=m, second=s, microsecond=us)
    except ValueError:
        raise ConfigError(
            f"simulation: date {cfg.date!r} / start_time {cfg.start_time!r}: expected "
            "YYYY_MM_DD and HH:MM:SS[.fffffffff]"
        ) from None


@dataclass
class Scenario:
    """Everything a drive is made of before it is written (what :func:`build_scenario` returns).

    ``T_w_velo`` / ``T_w_imu``: (N, 4, 4) LiDAR / IMU poses in the map frame (m); ``boxes``: per frame the
    moving vehicles; ``streams``: the per-stage random generators (``lidar``, ``priors``, ``odometry`` are
    still unused when it is returned).
    """

    params: SimulationConfig
    source: SourceMap
    traj: Trajectory
    world: World
    caster: RayCaster
    boxes: list
    published: PublishedMap
    T_velo_imu: np.ndarray
    T_w_imu: np.ndarray
    T_w_velo: np.ndarray
    streams: dict
    timings: dict = field(default_factory=dict)

    @property
    def crs(self) -> str:
        return self.source.crs


def build_scenario(params: SimulationConfig, rng: np.random.Generator | int | None = None) -> Scenario:
    """Stages 1–4 of the pipeline (module docstring): map, drive, world, published map — nothing written.

    Parameters
    ----------
    params : every simulator parameter (``params.seed`` is used when ``rng`` is None).
    rng : a Generator (its spawned children drive the stages) or an integer seed.
    """
    if rng is None or isinstance(rng, int | np.integer):
        rng = np.random.default_rng(params.seed if rng is None else int(rng))
    streams = dict(zip(STAGES, rng.spawn(len(STAGES)), strict=True))
    tm: dict[str, float] = {}
    profile = get_profile(params.sensor)

    def clock(name: str, t0: float) -> float:
        t1 = time.perf_counter()
        tm[name] = tm.get(name, 0.0) + t1 - t0
        return t1

    t0 = time.perf_counter()
    # 1. true map
    source = (
        procedural_city(params.city, streams["city"]) if params.map_path is None else load_source_map(params)
    )
    if not source.buildings:
        raise MapFormatError(f"{params.map_path}: no buildings to simulate")
    union = shapely.union_all([b.footprint for b in source.buildings])
    streets = source.streets
    if source.format == "citygml" or not streets:
        xmin, ymin, xmax, ymax = shapely.total_bounds(
            np.array([b.footprint for b in source.buildings], dtype=object)
        )
        streets = tuple(
            medial_axis(
                union,
                (xmin - 15, ymin - 15, xmax + 15, ymax + 15),
                params.trajectory.medial_axis_spacing_m,
                params.trajectory.min_clearance_m + params.trajectory.lane_offset_m,
            )
        )
        source = replace(source, streets=streets)
    t0 = clock("city", t0)

    # 2. drive (IMU = vehicle reference point, level; LiDAR = IMU ∘ T_imu_velo)
    traj = plan_trajectory(streets, union, params.frames, params.trajectory, streams["trajectory"],
                           azimuth_range_rad=(np.deg2rad(profile.azimuth_min_deg), np.deg2rad(profile.azimuth_max_deg)))
    T_velo_imu = calibration_matrix(params.calibration.translation_m, params.calibration.rotation_deg)
    T_imu_velo = np.linalg.inv(T_velo_imu)
    n = params.frames
    imu_z = source.ground_z + profile.mount_height_m - T_imu_velo[2, 3]
    T_w_imu = np.tile(np.eye(4), (n, 1, 1))
    c, s = np.cos(traj.yaw), np.sin(traj.yaw)
    T_w_imu[:, 0, 0], T_w_imu[:, 0, 1], T_w_imu[:, 1, 0], T_w_imu[:, 1, 1] = c, -s, s, c
    T_w_imu[:, 0, 3], T_w_imu[:, 1, 3], T_w_imu[:, 2, 3] = traj.xy[:, 0], traj.xy[:, 1], imu_z
    T_w_velo = T_w_imu @ T_imu_velo
    t0 = clock("trajectory", t0)

    # 3. world
    world = assemble_world(
        source,
        traj,
        params.detail,
        params.clutter,
        params.trajectory.lane_offset_m,
        profile.max_range_m,
        streams["world"],
    )
    caster = RayCaster(world)
    boxes = moving_vehicles(
        traj, n, params.clutter, params.trajectory.lane_offset_m, source.ground_z, streams["moving"]
    )
    t0 = clock("world", t0)

    # 4. published map
    published = publish_map(
        source.buildings, params.map_error, streams["map_error"], generalise=source.format != "citygml"
    )
    clock("map_error", t0)
    return Scenario(
        params, source, traj, world, caster, boxes, published, T_velo_imu, T_w_imu, T_w_velo, streams, tm
    )


def _facade_attribution(params: SimulationConfig, sc: Scenario, map_path: Path) -> FacadeAttribution:
    """The published map as ``hybridloc run`` loads it, and the attribution of returns to its facades."""
    from ..config.core import MapConfig
    from ..maps import load_map

    published = load_map(map_path, config=MapConfig())
    pos_b, _ = params.map_error.resolved_bounds()
    osm_like = params.map_error.model in ("osm", "kitti-osm") and sc.source.format != "citygml"
    tau = min(params.map_error.generalisation_m, 0.25 * pos_b) if osm_like else 0.0
    from .facade_hits import ATTRIBUTION_SLACK_M

    return FacadeAttribution.build(published, sc.published, [b.id for b in sc.source.buildings], sc.world,
                                   map_path, tau + ATTRIBUTION_SLACK_M, get_profile(params.sensor).mount_height_m)


def simulate(
    params: SimulationConfig,
    out_dir: str | Path,
    rng: np.random.Generator | int | None = None,
    progress: bool | Callable = False,
    timings: dict | None = None,
) -> Path:
    """Simulate one drive and write its scenario directory.

    Parameters
    ----------
    params : every simulator parameter (``params.seed`` is used when ``rng`` is None).
    out_dir : the scenario directory (created; existing files of the same names are overwritten).
    rng : a Generator (its spawned children drive the stages) or an integer seed.
    progress : show a tqdm bar over the frames (True), or a callable ``f(iterable, total) -> iterable``.
    timings : if given, filled with the total wall time per stage (s) and per-frame means.

    Returns
    -------
    Path of ``out_dir``.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    sc = build_scenario(params, rng)
    tm = sc.timings
    profile = get_profile(params.sensor)
    source, traj, world, caster, boxes, published = (
        sc.source,
        sc.traj,
        sc.world,
        sc.caster,
        sc.boxes,
        sc.published,
    )
    streams, T_velo_imu, T_w_velo = sc.streams, sc.T_velo_imu, sc.T_w_velo
    crs = source.crs
    n = params.frames
    imu_z = float(sc.T_w_imu[0, 2, 3])
    lidar_xy = T_w_velo[:, :2, 3]
    lidar_yaw = wrap_angle(np.arctan2(T_w_velo[:, 1, 0], T_w_velo[:, 0, 0]))
    t0 = time.perf_counter()
    if source.format == "citygml":
        map_name = "map.gml"
        write_citygml(Path(source.path), out / map_name, published.errors, source.source_crs or crs, crs)
    else:
        map_name = "map.osm"
        write_osm(out / map_name, published.buildings, source.streets, crs)
    tm["write_map"] = time.perf_counter() - t0
    # which published facade each return hits (the truth of eval's association metrics)
    t0 = time.perf_counter()
    attribution = _facade_attribution(params, sc, out / map_name)
    write_facades(out / "facades.csv", attribution.published)
    hit_table: list[tuple[int, int, int, int]] = []
    tm["facades"] = time.perf_counter() - t0

    # 5. sweeps
    drive_dir = out / params.date / params.drive
    velo_dir = drive_dir / "velodyne_points"
    (velo_dir / "data").mkdir(parents=True, exist_ok=True)
    (velo_dir / "labels").mkdir(parents=True, exist_ok=True)
    (velo_dir / "facades").mkdir(parents=True, exist_ok=True)
    frames = range(n)
    if progress is True:
        from tqdm import tqdm

        frames = tqdm(frames, total=n, desc="simulate", unit="frame")
    elif callable(progress):
        frames = progress(frames, n)
    counts = np.zeros(4, dtype=np.int64)  # rays, returns, outliers, moving
    counts_wall = np.zeros(2, dtype=np.int64)  # wall returns attributed to a published facade, wall returns
    lidar_rng = streams["lidar"]
    t_cast = 0.0
    t_write = 0.0
    for i in frames:
        ta = time.perf_counter()
        scan = simulate_scan(caster, T_w_velo[i], profile, params.noise, lidar_rng, boxes[i])
        tb = time.perf_counter()
        write_velodyne(velo_dir / "data" / f"{i:010d}.bin", scan.points, scan.intensity)
        write_labels(velo_dir / "labels" / f"{i:010d}.label", scan.label, scan.primitive)
        seen = attribution.attribute(T_w_velo[i], scan.points, scan.true_points, scan.label, scan.primitive)
        seen.astype("<i4").tofile(velo_dir / "facades" / f"{i:010d}.bin")
        hit_table += hit_rows(i, seen, attribution.in_band(scan.points))
        counts_wall += [int(np.sum(seen >= 0)), int(np.sum(((scan.label & 0xFF) == WALL) & ~scan.outlier))]
        t_write += time.perf_counter() - tb
        t_cast += tb - ta
        counts += [
            scan.rays,
            len(scan.points),
            int(scan.outlier.sum()),
            int(np.sum((scan.label & 0xFF) == 9)),
        ]
    write_hits(out / "facade_hits.csv", hit_table)
    tm["lidar"] = t_cast
    tm["write_scans"] = t_write
    t0 = time.perf_counter()

    # 6. OXTS, timestamps, calibration, truth, priors, scenario.yaml
    start = _start_time(params)
    stamps = kitti_timestamps(start, traj.t)
    # truth.csv and priors.csv on the drive's clock: POSIX seconds of the UTC timestamps (DESIGN §3)
    t_posix = start.replace(tzinfo=dt.UTC).timestamp() + traj.t
    write_lines(velo_dir / "timestamps.txt", stamps)
    write_lines(velo_dir / "timestamps_start.txt", kitti_timestamps(start, traj.t - 0.05))
    write_lines(velo_dir / "timestamps_end.txt", kitti_timestamps(start, traj.t + 0.05))
    oxts_dir = drive_dir / "oxts"
    (oxts_dir / "data").mkdir(parents=True, exist_ok=True)
    write_lines(oxts_dir / "timestamps.txt", stamps)
    (oxts_dir / "dataformat.txt").write_text(OXTS_DATAFORMAT)
    write_calibration(out / params.date, T_velo_imu)
    lat, lon = to_wgs84(crs, traj.xy[:, 0], traj.xy[:, 1])
    heading = geographic_heading(crs, lat, lon, wrap_angle(traj.yaw))
    gamma = meridian_convergence(crs, lat, lon)
    odo = params.odometry
    orng = streams["odometry"]
    scale = 1.0 + orng.uniform(-odo.vf_scale_error, odo.vf_scale_error)
    bias = orng.uniform(-odo.wu_bias_radps, odo.wu_bias_radps)
    vf_n = traj.speed * scale + orng.normal(0, odo.vf_sigma_mps, n)
    vl_n = orng.normal(0, odo.vl_sigma_mps, n)
    wu_n = traj.yaw_rate + bias + orng.normal(0, odo.wu_sigma_radps, n)
    if odo.bounds is not None and n > 1:
        # dead-reckoned OXTS: the LiDAR increments it integrates to have errors within the declared bounds
        from ..datasets.kitti import imu_in_velo_2d
        from .odometry import dead_reckoned_oxts

        v, _ = dead_reckoned_oxts(np.c_[lidar_xy, lidar_yaw], traj.t, imu_in_velo_2d(T_velo_imu),
                                  np.array([traj.speed[0], 0.0, traj.yaw_rate[0]]), odo.bounds,
                                  odo.error_fraction, odo.correlation_frames, orng)
        vf_n, vl_n, wu_n = v[:, 0], v[:, 1], v[:, 2]
    geo = traj.yaw - gamma  # velocity direction w.r.t. true east
    zeros = np.zeros(n)
    packets = np.column_stack(
        [
            lat,
            lon,
            np.full(n, imu_z),
            zeros,
            zeros,
            heading,
            traj.speed * np.sin(geo),
            traj.speed * np.cos(geo),
            vf_n,
            vl_n,
            zeros,
            traj.accel,
            traj.speed * traj.yaw_rate,
            np.full(n, 9.81),
            traj.accel,
            traj.speed * traj.yaw_rate,
            np.full(n, 9.81),
            zeros,
            zeros,
            traj.yaw_rate,
            zeros,
            zeros,
            wu_n,
            np.full(n, 0.05),
            np.full(n, 0.02),
            np.full(n, 4),
            np.full(n, 10),
            np.full(n, 5),
            np.full(n, 5),
            np.full(n, 6),
        ]
    )
    for i in range(n):  # one small text file per frame
        (oxts_dir / "data" / f"{i:010d}.txt").write_text(oxts_line(packets[i]) + "\n")
    tm["odometry"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    lat_v, lon_v = to_wgs84(crs, lidar_xy[:, 0], lidar_xy[:, 1])
    write_truth(
        out / "truth.csv",
        np.arange(n),
        t_posix,
        lidar_xy[:, 0],
        lidar_xy[:, 1],
        lidar_yaw,
        lat_v,
        lon_v,
        T_w_velo[:, 2, 3],
    )
    from ..datasets.priors import gnss_priors, write_priors

    truth_poses = [Pose2(float(x), float(y), float(a)) for (x, y), a in zip(lidar_xy, lidar_yaw, strict=True)]
    priors = gnss_priors(
        truth_poses,
        traj.t,
        crs,
        params.prior.pos_radius_m,
        np.deg2rad(params.prior.yaw_radius_deg),
        streams["priors"],
    )
    # the same draws as before the clock was absolute; the rows carry the drive's POSIX times
    priors = [replace(p, timestamp_s=float(tp)) for p, tp in zip(priors, t_posix, strict=True)]
    write_priors(out / "priors.csv", priors, crs)
    tm["priors"] = time.perf_counter() - t0
    pos_b, ang_b = params.map_error.resolved_bounds()
    spec = {
        "format": "hybridloc-scenario",
        "version": 1,
        "drive": f"{params.date}/{params.drive}",
        "map": map_name,
        "map_crs": crs,
        "map_error": {"model": params.map_error.model, "pos_bound_m": pos_b, "angle_bound_deg": ang_b},
        "sensor": params.sensor,
        "sensor_bounds": {
            "range_bound_m": float(profile.range_bound_m),
            "azimuth_bound_deg": float(profile.azimuth_bound_deg),
            "elevation_bound_deg": float(profile.elevation_bound_deg),
        },
        "prior_bounds": {
            "pos_radius_m": float(params.prior.pos_radius_m),
            "yaw_radius_deg": float(params.prior.yaw_radius_deg),
        },
        "priors": "priors.csv",
        "truth": "truth.csv",
        "facades": "facades.csv",
        "facade_hits": {
            "file": "facade_hits.csv",
            "returns": "velodyne_points/facades",
            "band_m": [float(v) for v in attribution.band_m],
            "max_range_m": attribution.max_range_m,
            "tolerance_m": attribution.tolerance_m,
        },
        "seed": int(params.seed),
        "frames": int(n),
        "simulation": params.model_dump(mode="json"),
    }
    stats = {
        "buildings_true": len(source.buildings),
        "buildings_published": len(published.buildings),
        "world_triangles": int(len(world)),
        "rays": int(counts[0]),
        "returns": int(counts[1]),
        "outliers": int(counts[2]),
        "moving_vehicle_returns": int(counts[3]),
        "path_length_m": float(traj.s[-1] - traj.s[0]),
        "stopped_frames": int(traj.stopped.sum()),
        "wall_returns": int(counts_wall[1]),
        "wall_returns_on_published_facades": int(counts_wall[0]),
    }
    if odo.bounds is not None:  # what `hybridloc run DIR` trusts the odometry to (DESIGN §2)
        frac_b, m_b, deg_b = (float(v) for v in odo.bounds)
        spec["odometry_bounds"] = {"trans_bound_frac": frac_b, "trans_bound_m": m_b, "yaw_bound_deg": deg_b}
    (out / "scenario.yaml").write_text(yaml.safe_dump(spec, sort_keys=False, allow_unicode=True))
    (out / "statistics.yaml").write_text(yaml.safe_dump(stats, sort_keys=False))
    if timings is not None:
        timings.update(tm)
        timings["per_frame_lidar_s"] = t_cast / n
        timings["per_frame_write_s"] = t_write / n
        timings["triangles"] = len(world)
        timings["returns_per_frame"] = counts[1] / n
    log.info("simulated %d frames into %s (%s)", n, out, ", ".join(f"{k} {v:.2f} s" for k, v in tm.items()))
    return out
