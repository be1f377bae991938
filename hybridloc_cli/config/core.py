"""Configuration sections shared by every method: dataset, map, prior, sensor."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid")


class DatasetConfig(_Section):
    """Where the data is and how to georeference it."""

    path: str | None = None
    # KITTI odometry sequences carry no GNSS: frame 0 is anchored here (grid yaw derived from the heading).
    anchor_lat: float | None = Field(None, description="WGS84 latitude of the LiDAR at frame 0")
    anchor_lon: float | None = None
    anchor_alt_m: float = 0.0
    anchor_heading_deg: float | None = Field(
        None, description="geographic heading of the LiDAR's forward axis at frame 0, 0 = east, CCW (OXTS yaw)"
    )
    poses_file: str | None = Field(None, description="KITTI odometry poses (cam0); default: found next to it")
    velo_to_cam: list[float] | None = Field(
        None, description="12 numbers of KITTI's Tr (Velodyne → cam0) when calib.txt lacks it"
    )
    # ROS bags: the topic of each role where several fit (--topics lidar=/x,odom=/y,gnss=/z)
    topics: dict[str, str] | None = Field(
        None, description="ROS bag topics by role: lidar, odom, gnss (default: the one topic of each fitting type)"
    )
    # CARMEN / 2D laser logs
    odometry_noise: tuple[float, float, float, float] = Field(
        (0.05, 0.01, 0.05, 0.01),
        description="alpha1..4 of the odometry motion model used to derive noisy odometry from reference poses",
    )
    odometry_model: Literal["gaussian", "bounded"] = Field(
        "gaussian",
        description="the synthetic odometry of logs with reference poses: 'gaussian' (odometry_noise's motion "
        "model, unbounded) or 'bounded' (errors within 0.8 × the declared odometry.* bounds, a constant part plus a "
        "slowly varying one, as simulate --odometry-noise: for hybrid-track, whose sets need bounds that hold; "
        "every method of the run gets the same odometry)",
    )


class MapConfig(_Section):
    """The building map and its uncertainty (interval paper §III-C)."""

    path: str | None = None
    crs: str | None = Field(None, description="CRS of the map file when it names none (e.g. EPSG:31467)")
    pos_bound_m: float = Field(1.8, ge=0, description="every facade endpoint is within ± this (m, per axis)")
    angle_bound_deg: float = Field(4.5, ge=0, description="every facade direction is within ± this (deg)")
    merge_angle_deg: float = Field(3.0, ge=0, description="collinear neighbours closer than this are merged")
    merge_tolerance_m: float = Field(
        0.02, ge=0,
        description="... if every merged vertex lies within this of the merged chord (m): a kinked wall stays "
        "two facades, since the map bounds describe straight walls (a merged kink could lose the truth)",
    )
    min_facade_length_m: float = Field(1.0, ge=0, description="shorter wall segments are dropped")
    shared_wall_tolerance_m: float = Field(
        0.05, ge=0, description="walls of touching buildings closer than this are removed"
    )
    occupancy_walls: Literal["contours", "lines"] = Field(
        "contours",
        description="occupancy grids: walls as the traced contours of the wall cells, or as straight lines fitted "
        "to them (long walls from dashed grids; docs/indoor.md)",
    )
    default_height_m: float = Field(10.0, gt=0, description="OSM buildings without height or levels")
    level_height_m: float = 3.0


class PriorConfig(_Section):
    """Where the per-frame priors come from."""

    path: str | None = Field(None, description="priors CSV (DESIGN §3); default: the dataset's GNSS")
    pos_radius_m: float = Field(5.0, gt=0, description="bound of the GNSS prior's position error (m)")
    yaw_radius_deg: float = Field(10.0, gt=0, description="bound of the prior's yaw error (deg)")


class SensorConfig(_Section):
    """The LiDAR profile and overrides of its bounded error model."""

    profile: str | None = Field(None, description="hdl64, cepton-vista, rplidar; default: the dataset's")
    range_bound_m: float | None = None
    azimuth_bound_deg: float | None = None
    elevation_bound_deg: float | None = None

    def overrides(self) -> dict:
        return {
            k: v
            for k, v in self.model_dump().items()
            if k != "profile" and v is not None
        }
