"""Parameters of the scenario simulator (``hybridloc simulate``); not part of :class:`RunConfig`.

Every value the simulator uses is a field here, so that ``scenario.yaml`` (``simulation:``) records the
complete set and the same configuration + seed reproduces the same bytes. A YAML file given with
``--config`` holds a (partial) :class:`SimulationConfig` mapping; command-line options override it.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from ..errors import ConfigError


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid")


class CityConfig(_Section):
    """The procedural city (``--procedural``): a street grid of blocks with varied building footprints."""

    anchor_lat: float = Field(49.0, ge=-80, le=84, description="WGS84 latitude of the city centre (deg)")
    anchor_lon: float = Field(8.4, ge=-180, le=180, description="WGS84 longitude of the city centre (deg)")
    ground_alt_m: float = Field(115.0, description="ellipsoidal height of the ground (m)")
    blocks_x: int = Field(4, ge=1, le=40, description="blocks along grid east")
    blocks_y: int = Field(4, ge=1, le=40, description="blocks along grid north")
    block_size_m: tuple[float, float] = Field((70.0, 110.0), description="block edge length range (m)")
    street_width_m: tuple[float, float] = Field((14.0, 22.0), description="kerb-to-building width range (m)")
    grid_rotation_deg: float = Field(12.0, description="rotation of the street grid against grid east (deg)")
    grid_jitter_deg: float = Field(4.0, ge=0, description="per-street random deviation of direction (deg)")
    setback_m: tuple[float, float] = Field((0.0, 4.0), description="building setback from the block edge (m)")
    height_m: tuple[float, float] = Field((7.0, 24.0), description="building height range (m)")
    shape_weights: dict[str, float] = Field(
        default_factory=lambda: {"rect": 3.0, "l": 2.0, "u": 1.0, "courtyard": 1.0, "row": 2.0},
        description="relative frequency of footprint shapes per block side",
    )
    empty_lot_probability: float = Field(0.08, ge=0, le=1, description="lots left without a building")


class DetailConfig(_Section):
    """Facade detail the map does not have (seeded per building)."""

    balcony_probability: float = Field(0.35, ge=0, le=1, description="buildings with balconies")
    balcony_depth_m: tuple[float, float] = Field((0.8, 1.6))
    bay_window_probability: float = Field(0.2, ge=0, le=1)
    bay_depth_m: tuple[float, float] = Field((0.4, 0.9))
    entrance_probability: float = Field(0.5, ge=0, le=1, description="buildings with a recessed entrance")
    entrance_depth_m: tuple[float, float] = Field((0.6, 1.5))
    eaves_probability: float = Field(0.5, ge=0, le=1)
    eaves_overhang_m: tuple[float, float] = Field((0.3, 0.8))
    min_facade_length_m: float = Field(6.0, gt=0, description="detail only on walls at least this long")


class ClutterConfig(_Section):
    """Objects along the streets that are not in the map."""

    parked_car_spacing_m: float = Field(14.0, gt=0, description="mean spacing of parked cars per kerb (m)")
    parked_car_probability: float = Field(0.55, ge=0, le=1, description="share of kerb slots with a car")
    pole_spacing_m: float = Field(30.0, gt=0)
    tree_spacing_m: float = Field(25.0, gt=0)
    tree_probability: float = Field(0.5, ge=0, le=1)
    hedge_probability: float = Field(0.25, ge=0, le=1, description="building fronts with a hedge")
    moving_vehicle_probability: float = Field(
        0.1, ge=0, le=1, description="share of frames in which an oncoming vehicle passes the sensor"
    )
    clearance_m: float = Field(1.2, ge=0, description="minimum gap between the vehicle path and clutter (m)")


class TrajectoryConfig(_Section):
    """The drive: along the street network, 10 Hz, smooth yaw, lane offset, turns and stops."""

    rate_hz: float = Field(10.0, gt=0)
    speed_range_mps: tuple[float, float] = Field((5.0, 12.0), description="cruise speed range (m/s)")
    accel_mps2: float = Field(1.5, gt=0, description="longitudinal acceleration / deceleration (m/s²)")
    lateral_accel_mps2: float = Field(2.0, gt=0, description="speed in curves is limited by this (m/s²)")
    lane_offset_m: float = Field(1.8, ge=0, description="offset to the right of the street centre line (m)")
    turn_radius_m: float = Field(9.0, gt=0, description="radius of the corner fillets at junctions (m)")
    stop_probability: float = Field(0.25, ge=0, le=1, description="junctions at which the vehicle stops")
    stop_duration_s: tuple[float, float] = Field((1.0, 4.0))
    min_clearance_m: float = Field(
        3.0, gt=0, description="minimum distance from the LiDAR to any building (m)"
    )
    medial_axis_spacing_m: float = Field(2.0, gt=0, description="boundary sampling of the medial axis (m)")
    view_candidates: int = Field(
        8, ge=1, le=64,
        description="with a sensor narrower than 360°: plan this many valid routes and drive the one that has a "
        "mapped building within view_radius_m in its field of view in the most frames (1: the first route)",
    )
    view_radius_m: float = Field(40.0, gt=0, description="range of the field-of-view test of view_candidates (m)")


class NoiseConfig(_Section):
    """LiDAR measurement errors: bounded noise (the box model), dropouts and outliers."""

    noise_fraction: float = Field(
        0.8, ge=0, lt=1, description="uniform noise within ± this fraction of each profile bound"
    )
    outlier_fraction: float = Field(
        0.0, ge=0, le=0.5, description="returns whose range error exceeds the bound"
    )
    outlier_range_m: tuple[float, float] = Field((0.3, 6.0), description="|range error| of an outlier (m)")
    outlier_long_probability: float = Field(
        0.8, ge=0, le=1, description="multipath: outliers farther than truth"
    )
    dropout_probability: float = Field(0.02, ge=0, lt=1, description="random missing returns")
    grazing_dropout_deg: float = Field(86.0, gt=0, le=90, description="returns at larger incidence are lost")


class MapErrorConfig(_Section):
    """The published map's error (DESIGN §3). Bounds default to the model's (interval paper §VI)."""

    model: Literal["none", "lod2", "osm", "kitti-osm"] = "none"
    pos_bound_m: float | None = Field(None, ge=0, description="default: 0 / 0.9 / 1.8 / 2.5 m")
    angle_bound_deg: float | None = Field(None, ge=0, description="default: 0 / 3.5 / 4.5 / 6 deg")
    regional_fraction: float = Field(
        0.5, ge=0, le=1, description="share of the bound taken by regional offsets"
    )
    regional_scale_m: float = Field(150.0, gt=0, description="correlation length of the regional offsets (m)")
    jitter_fraction: float = Field(
        0.2, ge=0, le=1, description="share of the bound taken by per-building shifts"
    )
    generalisation_m: float = Field(
        0.3, ge=0, description="Douglas–Peucker tolerance of the generalisation (m)"
    )
    min_building_area_m2: float = Field(12.0, ge=0, description="generalisation drops smaller buildings")

    def resolved_bounds(self) -> tuple[float, float]:
        """(pos_bound_m, angle_bound_deg) with the model's defaults filled in."""
        pos, ang = MAP_ERROR_DEFAULTS[self.model]
        return (
            float(self.pos_bound_m if self.pos_bound_m is not None else pos),
            float(self.angle_bound_deg if self.angle_bound_deg is not None else ang),
        )


MAP_ERROR_DEFAULTS: dict[str, tuple[float, float]] = {
    "none": (0.0, 0.0),
    "lod2": (0.9, 3.5),
    "osm": (1.8, 4.5),
    "kitti-osm": (2.5, 6.0),
}


class OdometryConfig(_Section):
    """Noise of the OXTS velocities ``vf, vl, wu`` written for the tracking baselines."""

    vf_sigma_mps: float = Field(0.05, ge=0)
    vl_sigma_mps: float = Field(0.02, ge=0)
    wu_sigma_radps: float = Field(0.005, ge=0)
    vf_scale_error: float = Field(0.01, ge=0, description="bound of a constant relative speed scale error")
    wu_bias_radps: float = Field(0.002, ge=0, description="bound of a constant yaw-rate bias")
    bounds: tuple[float, float, float] | None = Field(
        None,
        description="FRAC, M, DEG: write dead-reckoned OXTS whose LiDAR increments have errors within ± (M + "
        "FRAC·step) per axis and ± DEG per step (the velocity noise above is then not used), and declare them "
        "in scenario.yaml (odometry_bounds)",
    )
    error_fraction: float = Field(0.8, ge=0, le=1, description="errors are drawn within this share of the bounds")
    correlation_frames: float = Field(
        10.0, gt=0, description="time constant (frames) of the slowly varying part of the increment errors"
    )

    @model_validator(mode="after")
    def _check_bounds(self) -> OdometryConfig:
        if self.bounds is not None:
            frac = self.bounds[0]
            if not all(math.isfinite(v) and v >= 0 for v in self.bounds) or frac >= 0.7071:
                raise ValueError(f"odometry.bounds: expected FRAC, M, DEG ≥ 0 with FRAC < 0.7071, got {self.bounds}")
        return self


class PriorSimConfig(_Section):
    """GNSS priors: truth displaced by a seeded error within these bounds."""

    pos_radius_m: float = Field(5.0, gt=0)
    yaw_radius_deg: float = Field(10.0, gt=0)


class CalibrationConfig(_Section):
    """IMU → Velodyne calibration like KITTI's (``calib_imu_to_velo.txt``): ``p_velo = R p_imu + T``."""

    translation_m: tuple[float, float, float] = Field(
        (-0.81, 0.32, -0.80), description="T: the IMU origin in the Velodyne frame (m)"
    )
    rotation_deg: tuple[float, float, float] = Field(
        (0.06, -0.11, 0.05), description="roll, pitch, yaw of R (deg, Rz·Ry·Rx)"
    )


class SimulationConfig(_Section):
    """Every parameter of one simulated drive (written to ``scenario.yaml`` as ``simulation:``)."""

    map_path: str | None = Field(None, description="OSM or CityGML input; None = procedural city")
    map_crs: str | None = Field(None, description="CRS of the input map when it names none")
    frames: int = Field(100, ge=1)
    sensor: Literal["hdl64", "cepton-vista"] = "hdl64"
    seed: int = 0
    date: str = Field("2011_09_26", pattern=r"^\d{4}_\d{2}_\d{2}$", description="KITTI drive date")
    drive_number: int = Field(1, ge=0, le=9999)
    start_time: str = Field("13:02:25.000000000", description="time of day of frame 0 (HH:MM:SS.fffffffff)")
    city: CityConfig = Field(default_factory=CityConfig)
    detail: DetailConfig = Field(default_factory=DetailConfig)
    clutter: ClutterConfig = Field(default_factory=ClutterConfig)
    trajectory: TrajectoryConfig = Field(default_factory=TrajectoryConfig)
    noise: NoiseConfig = Field(default_factory=NoiseConfig)
    map_error: MapErrorConfig = Field(default_factory=MapErrorConfig)
    odometry: OdometryConfig = Field(default_factory=OdometryConfig)
    prior: PriorSimConfig = Field(default_factory=PriorSimConfig)
    calibration: CalibrationConfig = Field(default_factory=CalibrationConfig)

    @model_validator(mode="after")
    def _check_ranges(self) -> SimulationConfig:
        for name, rng in (
            ("trajectory.speed_range_mps", self.trajectory.speed_range_mps),
            ("city.block_size_m", self.city.block_size_m),
            ("city.height_m", self.city.height_m),
            ("noise.outlier_range_m", self.noise.outlier_range_m),
        ):
            if not (0 < rng[0] <= rng[1]):
                raise ValueError(f"{name}: expected 0 < LO ≤ HI, got {rng}")
        return self

    @property
    def drive(self) -> str:
        """KITTI drive folder name, e.g. ``2011_09_26_drive_0001_sync``."""
        return f"{self.date}_drive_{self.drive_number:04d}_sync"


def build_simulation_config(data: dict[str, Any], source: str = "command line") -> SimulationConfig:
    """Validate a mapping into a :class:`SimulationConfig`; the error names the field."""
    try:
        return SimulationConfig.model_validate(data)
    except ValidationError as exc:
        err = exc.errors()[0]
        loc = ".".join(str(p) for p in err["loc"]) or "simulation"
        raise ConfigError(f"{source}: field {loc!r}: {err['msg']}") from None


def load_simulation_config(
    path: Path | None = None, overrides: dict[str, Any] | None = None
) -> SimulationConfig:
    """Read a YAML file (a mapping of :class:`SimulationConfig` fields, or a scenario.yaml's
    ``simulation:`` section) and apply dotted-key overrides (``{"noise.outlier_fraction": 0.05}``)."""
    from . import set_dotted

    data: dict[str, Any] = {}
    if path is not None:
        path = Path(path)
        try:
            data = yaml.safe_load(path.read_text()) or {}
        except FileNotFoundError:
            raise ConfigError(f"{path}: simulation config file not found") from None
        except yaml.YAMLError as exc:
            raise ConfigError(f"{path}: is not valid YAML ({getattr(exc, 'problem', exc)})") from None
        if not isinstance(data, dict):
            raise ConfigError(f"{path}: expected a YAML mapping of simulation parameters")
        if data.get("format") == "hybridloc-scenario":
            data = dict(data.get("simulation") or {})
    for k, v in (overrides or {}).items():
        if v is not None:
            set_dotted(data, k, v)
    return build_simulation_config(data, str(path) if path is not None else "command line")
