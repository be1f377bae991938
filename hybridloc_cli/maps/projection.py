"""Projections between WGS84 and the map frame (a UTM zone), and GNSS heading → grid yaw.

Grid yaw differs from a geographic heading by the meridian convergence γ as pyproj reports it
(``Factors.meridian_convergence``): the direction of true north (and of true east) in the grid frame is
rotated by γ counter-clockwise from grid north (grid east). A heading ψ_geo measured counter-clockwise from
true east therefore becomes ψ_grid = ψ_geo + γ. West of a zone's central meridian in the northern hemisphere
γ < 0 (Karlsruhe, zone 32N: γ ≈ −0.46°, checked numerically in the tests by projecting a short step east).
That is more than the accuracy hybridloc claims, so it is never ignored.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from pyproj import CRS, Proj, Transformer

from ..errors import ConfigError


def utm_crs_for(lon: float, lat: float) -> str:
    """The WGS84 / UTM zone CRS ("EPSG:326NN" north, "EPSG:327NN" south) containing (lon, lat)."""
    if not (np.isfinite(lon) and np.isfinite(lat)) or abs(lat) > 84.0:
        raise ConfigError(f"position lon={lon}, lat={lat}: expected a finite WGS84 position within UTM range")
    zone = int(np.floor((lon + 180.0) / 6.0)) % 60 + 1
    return f"EPSG:{32600 + zone if lat >= 0 else 32700 + zone}"


@lru_cache(maxsize=64)
def _transformer(src: str, dst: str) -> Transformer:
    return Transformer.from_crs(CRS.from_user_input(src), CRS.from_user_input(dst), always_xy=True)


def transform(src: str, dst: str, x, y):
    """Transform coordinates (always x=easting/longitude first) between two CRSs."""
    if src == dst:
        return np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    xx, yy = _transformer(src, dst).transform(np.asarray(x, dtype=float), np.asarray(y, dtype=float))
    return np.asarray(xx, dtype=float), np.asarray(yy, dtype=float)


def to_map(crs: str, lat, lon):
    """WGS84 (lat, lon in degrees) → (easting, northing) in ``crs`` (m)."""
    return transform("EPSG:4326", crs, lon, lat)


def to_wgs84(crs: str, easting, northing):
    """(easting, northing) in ``crs`` → (lat, lon) in degrees."""
    lon, lat = transform(crs, "EPSG:4326", easting, northing)
    return lat, lon


@lru_cache(maxsize=64)
def _proj(crs: str) -> Proj:
    return Proj(CRS.from_user_input(crs))


def meridian_convergence(crs: str, lat, lon) -> np.ndarray:
    """Meridian convergence γ (rad) of ``crs`` at (lat, lon), pyproj's sign: true north lies γ
    counter-clockwise from grid north in the grid frame."""
    f = _proj(crs).get_factors(np.asarray(lon, dtype=float), np.asarray(lat, dtype=float))
    return np.deg2rad(np.asarray(f.meridian_convergence, dtype=float))


def scale_factor(crs: str, lat, lon) -> np.ndarray:
    """Point scale factor k of ``crs`` at (lat, lon): grid distance = k × ground distance."""
    f = _proj(crs).get_factors(np.asarray(lon, dtype=float), np.asarray(lat, dtype=float))
    return np.asarray(f.meridional_scale, dtype=float)


def grid_yaw(crs: str, lat, lon, heading):
    """Geographic heading (rad, 0 = true east, CCW; OXTS ``yaw``) → grid yaw in ``crs`` (rad, wrapped)."""
    from ..types import wrap_angle

    return wrap_angle(np.asarray(heading, dtype=float) + meridian_convergence(crs, lat, lon))


def geographic_heading(crs: str, lat, lon, yaw):
    """Inverse of :func:`grid_yaw`."""
    from ..types import wrap_angle

    return wrap_angle(np.asarray(yaw, dtype=float) - meridian_convergence(crs, lat, lon))
