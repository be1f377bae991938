"""Scenario directories written by ``hybridloc simulate`` (DESIGN §3; the spec is in docs/datasets.md).

A scenario directory holds a KITTI raw drive (read by the *same* loader as real KITTI), the published map,
``priors.csv``, ``truth.csv`` and ``scenario.yaml``, which names all of them::

    format: hybridloc-scenario
    version: 1
    drive: 2011_09_26/2011_09_26_drive_0001_sync   # relative path of the KITTI raw drive inside the dir
    map: map.osm                # or map.gml; the *published* map (with map error)
    map_crs: EPSG:32632         # the UTM zone truth.csv is written in
    map_error: {model: osm, pos_bound_m: 1.8, angle_bound_deg: 4.5}
    sensor: hdl64               # LiDAR profile name (sensors.PROFILES)
    sensor_bounds: {range_bound_m: 0.05, azimuth_bound_deg: 0.1, elevation_bound_deg: 0.1}
    prior_bounds: {pos_radius_m: 5.0, yaw_radius_deg: 10.0}
    priors: priors.csv
    truth: truth.csv
    seed: 0
    frames: 100
    simulation: {...}           # every simulator parameter, free-form
    facades: facades.csv        # optional (simulate writes them): the published facades and
    facade_hits: {file: facade_hits.csv, returns: velodyne_points/facades, band_m: [1.8, 4.0],
                  max_range_m: 60.0, tolerance_m: 0.35}   # which of them the returns hit (docs/simulation.md)

``truth.csv``: ``frame,timestamp_s,easting_m,northing_m,yaw_rad,lat,lon,alt_m`` — the LiDAR pose, grid yaw in
``map_crs``, one row per frame of the drive. It is the scenario's ground truth (exact); the OXTS-derived truth
of the drive is checked against it when the scenario is opened (a WARNING names any disagreement > 1 cm /
1e-4 rad).
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any, Literal

import numpy as np
import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from ..errors import DatasetError
from ..maps.projection import geographic_heading, grid_yaw, to_map
from ..sensors import PROFILES
from ..types import wrap_angle
from .base import DatasetInfo
from .kitti import KittiRawDataset, LidarTrack, detect_raw
from .priors import check_columns, read_checked_csv

log = logging.getLogger(__name__)

SCENARIO_FILE = "scenario.yaml"
FORMAT = "hybridloc-scenario"
TRUTH_COLUMNS = ("frame", "timestamp_s", "easting_m", "northing_m", "yaw_rad", "lat", "lon", "alt_m")
"""Header of truth.csv, in this order."""

TRUTH_POS_TOL_M = 0.01
TRUTH_YAW_TOL_RAD = 1e-4


class _Strict(BaseModel):
    model_config = ConfigDict(strict=True, extra="forbid")


class MapErrorSpec(_Strict):
    """The published map's error model and its bounds (every facade endpoint within ± ``pos_bound_m`` per
    axis, every direction within ± ``angle_bound_deg``)."""

    model: str
    pos_bound_m: float = Field(ge=0)
    angle_bound_deg: float = Field(ge=0)


class SensorBoundsSpec(_Strict):
    range_bound_m: float = Field(ge=0)
    azimuth_bound_deg: float = Field(ge=0)
    elevation_bound_deg: float = Field(ge=0)


class PriorBoundsSpec(_Strict):
    pos_radius_m: float = Field(gt=0)
    yaw_radius_deg: float = Field(gt=0)


class OdometryBoundsSpec(_Strict):
    """The bounds the simulated odometry's increment errors keep (``simulate --odometry-noise``)."""

    trans_bound_frac: float = Field(ge=0, lt=0.7071)
    trans_bound_m: float = Field(ge=0)
    yaw_bound_deg: float = Field(ge=0)


class ScenarioSpec(BaseModel):
    """The contents of scenario.yaml (strict types; unknown top-level keys are kept and logged)."""

    model_config = ConfigDict(strict=True, extra="allow")

    format: Literal["hybridloc-scenario"]
    version: Literal[1]
    drive: str
    map: str
    map_crs: str
    map_error: MapErrorSpec
    sensor: str
    sensor_bounds: SensorBoundsSpec
    prior_bounds: PriorBoundsSpec
    priors: str
    truth: str
    seed: int
    frames: int = Field(ge=0)
    simulation: dict[str, Any]
    odometry_bounds: OdometryBoundsSpec | None = None
    # the published facades and which of them each return hit (simulation/facade_hits.py; eval's association
    # metrics); scenarios written before them have neither
    facades: str | None = None
    facade_hits: dict[str, Any] | None = None


def read_scenario_spec(path: Path) -> ScenarioSpec:
    """Parse and validate ``scenario.yaml``; a missing or ill-typed key raises :class:`DatasetError` naming
    the file and the key."""
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text())
    except OSError as exc:
        raise DatasetError(f"{path}: cannot read ({exc.strerror})") from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" line {mark.line + 1}" if mark is not None else ""
        raise DatasetError(f"{path}:{where} is not valid YAML ({getattr(exc, 'problem', exc)})") from None
    if not isinstance(data, dict):
        raise DatasetError(f"{path}: expected a YAML mapping with format: {FORMAT}")
    try:
        spec = ScenarioSpec.model_validate(data)
    except ValidationError as exc:
        err = exc.errors()[0]
        key = ".".join(str(p) for p in err["loc"]) or "(top level)"
        if err["type"] == "missing":
            raise DatasetError(f"{path}: key {key!r} is missing") from None
        if err["type"] == "extra_forbidden":
            raise DatasetError(f"{path}: unknown key {key!r}") from None
        got = err.get("input")
        raise DatasetError(f"{path}: key {key!r}: {err['msg']} (got {got!r})") from None
    for k in sorted(spec.model_extra or {}):
        log.warning("%s: unknown key %r ignored", path, k)
    if spec.sensor not in PROFILES:
        raise DatasetError(
            f"{path}: key 'sensor': expected one of {', '.join(PROFILES)}, got {spec.sensor!r}"
        )
    from pyproj import CRS
    from pyproj.exceptions import CRSError

    try:
        CRS.from_user_input(spec.map_crs)
    except CRSError:
        raise DatasetError(
            f"{path}: key 'map_crs': expected a CRS such as EPSG:32632, got {spec.map_crs!r}"
        ) from None
    return spec


def detect(path: Path) -> DatasetInfo | None:
    """A scenario directory (holds scenario.yaml; ``path`` may also be the scenario.yaml itself)."""
    path = Path(path)
    if path.is_file() and path.name == SCENARIO_FILE:
        path = path.parent
    yml = path / SCENARIO_FILE
    if not yml.is_file():
        return None
    spec = read_scenario_spec(yml)
    files = {}
    for key in ("drive", "map", "priors", "truth"):
        p = (path / getattr(spec, key)).resolve()
        if not p.exists():
            raise DatasetError(f"{yml}: key {key!r}: {p} not found")
        files[key] = p
    drive_info = detect_raw(files["drive"])
    if drive_info is None:
        raise DatasetError(
            f"{yml}: key 'drive': {files['drive']} is not a KITTI raw drive "
            "(YYYY_MM_DD/YYYY_MM_DD_drive_NNNN_sync)"
        )
    return DatasetInfo(
        kind="scenario",
        path=path,
        map_path=files["map"],
        map_bounds=(spec.map_error.pos_bound_m, spec.map_error.angle_bound_deg),
        sensor=spec.sensor,
        priors_path=files["priors"],
        extra={
            "spec": spec,
            "drive_info": drive_info,
            "truth_path": files["truth"],
            "map_crs": spec.map_crs,
            "crs": spec.map_crs,
            "map_error_model": spec.map_error.model,
            "sensor_bounds": spec.sensor_bounds.model_dump(),
            "prior_bounds": spec.prior_bounds.model_dump(),
            "seed": spec.seed,
            # the declared odometry bounds become the run's defaults (the user's config/CLI still wins)
            **({"config_defaults": {"odometry": spec.odometry_bounds.model_dump()}} if spec.odometry_bounds else {}),
        },
    )


def read_truth(path: Path, map_crs: str, crs: str, n_frames: int) -> tuple[LidarTrack, np.ndarray]:
    """Read truth.csv; returns the track in ``crs`` (exact when ``crs == map_crs``, else re-projected through
    lat/lon with the convergence of both) and the (N,) timestamps. Every frame 0..n_frames−1 must be
    present."""
    df = read_checked_csv(path, TRUTH_COLUMNS, DatasetError, "truth")
    anything = ("a finite number", lambda v: np.ones(v.shape, bool))
    rules = {c: anything for c in TRUTH_COLUMNS}
    rules["frame"] = ("a non-negative integer frame number", lambda v: v >= 0)
    rules["lat"] = ("a WGS84 latitude within ±90", lambda v: np.abs(v) <= 90)
    rules["lon"] = ("a WGS84 longitude within ±180", lambda v: np.abs(v) <= 180)
    v = check_columns(path, df, rules, DatasetError)
    frames = v["frame"].astype(np.int64)
    order = np.argsort(frames, kind="stable")
    frames = frames[order]
    v = {k: a[order] for k, a in v.items()}
    if len(np.unique(frames)) != len(frames):
        dup = frames[np.argmax(np.diff(frames) == 0)]
        raise DatasetError(f"{path}: frame {int(dup)} appears twice")
    have = set(frames.tolist())
    missing = [f for f in range(n_frames) if f not in have]
    if missing:
        raise DatasetError(f"{path}: no truth for frame {missing[0]} (the drive has {n_frames} frames)")
    sel = np.searchsorted(frames, np.arange(n_frames))
    v = {k: a[sel] for k, a in v.items()}
    lat, lon = v["lat"], v["lon"]
    if crs == map_crs:
        x, y, yaw = v["easting_m"], v["northing_m"], wrap_angle(v["yaw_rad"])
        heading = geographic_heading(map_crs, lat, lon, yaw)
    else:
        x, y = to_map(crs, lat, lon)
        heading = geographic_heading(map_crs, lat, lon, v["yaw_rad"])
        yaw = grid_yaw(crs, lat, lon, heading)
    track = LidarTrack(
        x=np.asarray(x, float),
        y=np.asarray(y, float),
        yaw=np.atleast_1d(yaw),
        lat=lat,
        lon=lon,
        alt_m=v["alt_m"],
        heading=np.atleast_1d(heading),
    )
    return track, v["timestamp_s"]


class ScenarioDataset(KittiRawDataset):
    """A scenario directory: scans, OXTS odometry and timestamps from its KITTI raw drive (pykitti.raw),
    truth from truth.csv, priors from priors.csv (or ``config.prior.path``)."""

    kind = "scenario"

    def __init__(self, info: DatasetInfo, config, crs: str, rng: np.random.Generator) -> None:
        drive_info: DatasetInfo = info.extra["drive_info"]
        spec: ScenarioSpec = info.extra["spec"]
        # read the drive without priors: they need the truth of truth.csv first
        super().__init__(drive_info, None, crs, rng)
        self.info = info
        self.spec = spec
        n = len(self)
        yml = info.path / SCENARIO_FILE
        if spec.frames != n:
            raise DatasetError(f"{yml}: key 'frames' is {spec.frames} but the drive has {n} frames")
        self.oxts_track = self.track
        self.track, _ = read_truth(info.extra["truth_path"], spec.map_crs, crs, n)
        self._check_truth_against_oxts()
        csv = info.priors_path if config.prior.path is None else Path(config.prior.path)
        self._load_priors(config, rng, csv)
        self._set_provides()

    def _check_truth_against_oxts(self) -> None:
        dpos = np.hypot(self.track.x - self.oxts_track.x, self.track.y - self.oxts_track.y)
        dyaw = np.abs(wrap_angle(self.track.yaw - self.oxts_track.yaw))
        if dpos.max() > TRUTH_POS_TOL_M or dyaw.max() > TRUTH_YAW_TOL_RAD:
            i = int(np.argmax(dpos)) if dpos.max() > TRUTH_POS_TOL_M else int(np.argmax(dyaw))
            log.warning(
                "%s: truth.csv and the OXTS-derived LiDAR truth disagree by up to %.3f m / %.2e rad "
                "(frame %d)",
                self.info.path,
                float(dpos.max()),
                float(dyaw.max()),
                i,
            )

    @property
    def name(self) -> str:
        return self.info.path.name


def open_scenario(info: DatasetInfo, config, crs: str, rng: np.random.Generator) -> ScenarioDataset:
    """Open a detected scenario directory (:func:`detect`)."""
    return ScenarioDataset(info, config, crs, rng)


def scenario_crs(info: DatasetInfo, config) -> str:
    """The scenario's ``map_crs``."""
    return info.extra["map_crs"]


__all__ = [
    "ScenarioSpec",
    "ScenarioDataset",
    "read_scenario_spec",
    "read_truth",
    "detect",
    "open_scenario",
]
