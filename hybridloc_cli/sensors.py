"""Sensor profiles: the geometry of each LiDAR and the error bounds the interval methods assume.

A profile says how the simulator casts its rays and how wide each measurement's box is (interval paper
§III-B): the true range lies within ``range_bound_m`` of the measured one, the true azimuth / elevation
within ``azimuth_bound_rad`` / ``elevation_bound_rad``. The simulator's noise stays strictly inside these
bounds unless outliers are asked for.
"""

from __future__ import annotations

import numpy as np
from pydantic import BaseModel, ConfigDict, Field


class LidarProfile(BaseModel):
    """Geometry and bounded error model of a LiDAR."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    name: str
    kind: str = Field("3d", description="'3d' (rotating or solid-state) or '2d' (planar scanner)")
    elevations_deg: tuple[float, ...] = Field(..., description="elevation of each ring / row, degrees")
    azimuth_min_deg: float = -180.0
    azimuth_max_deg: float = 180.0
    azimuth_step_deg: float = 0.17
    min_range_m: float = 0.9
    max_range_m: float = 120.0
    mount_height_m: float = 1.73
    range_bound_m: float = 0.05
    azimuth_bound_deg: float = 0.1
    elevation_bound_deg: float = 0.1

    @property
    def azimuths_rad(self) -> np.ndarray:
        """(K,) beam azimuths, rad, counter-clockwise from the forward axis."""
        n = int(round((self.azimuth_max_deg - self.azimuth_min_deg) / self.azimuth_step_deg))
        full = abs(self.azimuth_max_deg - self.azimuth_min_deg - 360.0) < 1e-9
        az = self.azimuth_min_deg + self.azimuth_step_deg * np.arange(n + (0 if full else 1))
        return np.deg2rad(az)

    @property
    def elevations_rad(self) -> np.ndarray:
        return np.deg2rad(np.asarray(self.elevations_deg, dtype=float))

    @property
    def range_bound(self) -> float:
        return self.range_bound_m

    @property
    def azimuth_bound_rad(self) -> float:
        return float(np.deg2rad(self.azimuth_bound_deg))

    @property
    def elevation_bound_rad(self) -> float:
        return float(np.deg2rad(self.elevation_bound_deg))


def _hdl64_elevations() -> tuple[float, ...]:
    # Velodyne HDL-64E: upper block of 32 lasers from +2.0° to −8.33° (≈1/3° apart), lower block of 32 from
    # −8.83° to −24.9° (≈1/2° apart).
    upper = np.linspace(2.0, -8.33, 32)
    lower = np.linspace(-8.83, -24.9, 32)
    return tuple(float(v) for v in np.concatenate([upper, lower]))


PROFILES: dict[str, LidarProfile] = {
    "hdl64": LidarProfile(
        name="hdl64",
        elevations_deg=_hdl64_elevations(),
        azimuth_step_deg=0.17,
        min_range_m=2.5,
        max_range_m=120.0,
        mount_height_m=1.73,
        range_bound_m=0.05,
        azimuth_bound_deg=0.1,
        elevation_bound_deg=0.1,
    ),
    "cepton-vista": LidarProfile(
        name="cepton-vista",
        elevations_deg=tuple(float(v) for v in np.arange(11.0, -11.0 - 1e-9, -0.25)),
        azimuth_min_deg=-30.0,
        azimuth_max_deg=30.0,
        azimuth_step_deg=0.25,
        min_range_m=1.0,
        max_range_m=200.0,
        mount_height_m=1.9,
        range_bound_m=0.05,
        azimuth_bound_deg=0.125,
        elevation_bound_deg=0.125,
    ),
    "rplidar": LidarProfile(
        name="rplidar",
        kind="2d",
        elevations_deg=(0.0,),
        azimuth_step_deg=1.0,
        min_range_m=0.15,
        max_range_m=16.0,
        mount_height_m=0.3,
        range_bound_m=0.05,
        azimuth_bound_deg=0.5,
        elevation_bound_deg=0.0,
    ),
}


def get_profile(name: str, **overrides) -> LidarProfile:
    """The named profile, with field overrides (e.g. from a config's ``sensor`` section)."""
    from .errors import ConfigError

    if name not in PROFILES:
        raise ConfigError(f"sensor profile {name!r}: expected one of {', '.join(sorted(PROFILES))}")
    base = PROFILES[name]
    return base.model_copy(update=overrides) if overrides else base
