"""LiDAR sweeps: exact ray casting of a profile's beams, bounded noise (the box model), dropouts, outliers.

The box model of the interval paper (§III-B): the true range, azimuth and elevation of a return lie within
``range_bound_m``, ``azimuth_bound_rad`` and ``elevation_bound_rad`` of the measured ones. Each ray is cast
along its *true* direction; the reported (r, az, el) are the true ones plus independent uniform noise in
± ``noise_fraction`` × bound (strictly inside the box for ``noise_fraction`` < 1). Outliers are an exact
share of the returns whose range error lies outside the bound (multipath: mostly farther than the truth,
by ``outlier_range_m``). Dropouts: a random share, ranges outside the profile's limits, and grazing
incidences. One sweep is cast from one pose (a de-skewed scan, as the localization assumes).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..config.simulation import NoiseConfig
from ..sensors import LidarProfile
from .world import (
    CAR,
    DETAIL,
    GROUND,
    HEDGE,
    MOVING,
    OUTLIER_FLAG,
    POLE,
    ROOF,
    TREE,
    WALL,
    OrientedBox,
    RayCaster,
)

_REFLECTANCE = np.zeros(16)
for _k, _v in {
    GROUND: 0.12,
    WALL: 0.35,
    ROOF: 0.3,
    DETAIL: 0.45,
    CAR: 0.6,
    POLE: 0.5,
    TREE: 0.2,
    HEDGE: 0.18,
    MOVING: 0.6,
}.items():
    _REFLECTANCE[_k] = _v


@dataclass(frozen=True)
class SimulatedScan:
    """One simulated sweep.

    ``points``: (N, 3) measured points, sensor frame (m); ``intensity``: (N,) in [0, 1]; ``true_points``:
    (N, 3) the exact hit points, sensor frame; ``ranges`` / ``true_ranges``: (N,) m; ``azimuth``,
    ``elevation`` and their ``true_*``: (N,) rad; ``label``: (N,) semantic class (``OUTLIER_FLAG`` set for
    outliers); ``primitive``: (N,) index of the world primitive hit (< 0 for moving boxes);
    ``outlier``: (N,) bool; ``rays``: number of rays cast.
    """

    points: np.ndarray
    intensity: np.ndarray
    true_points: np.ndarray
    ranges: np.ndarray
    true_ranges: np.ndarray
    azimuth: np.ndarray
    true_azimuth: np.ndarray
    elevation: np.ndarray
    true_elevation: np.ndarray
    label: np.ndarray
    primitive: np.ndarray
    outlier: np.ndarray
    rays: int


def beam_directions(profile: LidarProfile, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """(M,) true azimuths and elevations (rad) of one sweep's rays; the firing grid starts at a random
    fraction of the azimuth step (a rotating sensor's start angle varies from sweep to sweep)."""
    az = profile.azimuths_rad + rng.uniform(0.0, np.deg2rad(profile.azimuth_step_deg))
    el = profile.elevations_rad
    e, a = np.meshgrid(el, az, indexing="ij")
    return a.ravel(), e.ravel()


def spherical_to_xyz(r: np.ndarray, az: np.ndarray, el: np.ndarray) -> np.ndarray:
    """(N, 3) Cartesian points (x forward, y left, z up) from range (m), azimuth, elevation (rad)."""
    ce = np.cos(el)
    return np.column_stack([r * ce * np.cos(az), r * ce * np.sin(az), r * np.sin(el)])


def simulate_scan(
    caster: RayCaster,
    T_world_sensor: np.ndarray,
    profile: LidarProfile,
    noise: NoiseConfig,
    rng: np.random.Generator,
    boxes: tuple[OrientedBox, ...] = (),
) -> SimulatedScan:
    """Cast one sweep of ``profile`` from the pose ``T_world_sensor`` (4×4, sensor → map frame).

    Parameters
    ----------
    caster : ray caster of the static world.
    T_world_sensor : (4, 4) homogeneous pose of the sensor in the map frame (m).
    profile : beam geometry and the error bounds.
    noise : noise fraction, outliers and dropouts.
    rng : random generator.
    boxes : moving objects (map frame) of this instant.
    """
    az, el = beam_directions(profile, rng)
    d_s = spherical_to_xyz(np.ones_like(az), az, el)
    R, t = T_world_sensor[:3, :3], T_world_sensor[:3, 3]
    d_w = d_s @ R.T
    o_w = np.broadcast_to(t, d_w.shape)
    rays = len(az)
    rng_t, label, prim, cos_inc = caster.cast(np.ascontiguousarray(o_w), d_w, boxes)
    keep = np.isfinite(rng_t) & (rng_t >= profile.min_range_m) & (rng_t <= profile.max_range_m)
    keep &= cos_inc >= np.cos(np.deg2rad(noise.grazing_dropout_deg))
    keep &= rng.random(rays) >= noise.dropout_probability
    idx = np.flatnonzero(keep)
    r_true, a_true, e_true = rng_t[idx], az[idx], el[idx]
    n = len(idx)
    f = noise.noise_fraction
    dr = rng.uniform(-f, f, n) * profile.range_bound_m
    da = rng.uniform(-f, f, n) * profile.azimuth_bound_rad
    de = rng.uniform(-f, f, n) * profile.elevation_bound_rad
    # outliers: an exact share of the returns with |range error| beyond the bound
    outlier = np.zeros(n, dtype=bool)
    n_out = int(round(noise.outlier_fraction * n))
    if n_out:
        sel = rng.choice(n, size=n_out, replace=False)
        lo = max(noise.outlier_range_m[0], 1.5 * profile.range_bound_m)
        mag = rng.uniform(lo, max(lo, noise.outlier_range_m[1]), n_out)
        sign = np.where(rng.random(n_out) < noise.outlier_long_probability, 1.0, -1.0)
        # a short outlier may not come closer than the minimum range
        mag = np.where(sign < 0, np.minimum(mag, np.maximum(r_true[sel] - profile.min_range_m, 0.0)), mag)
        ok = mag > 1.5 * profile.range_bound_m
        sign, mag = np.where(ok, sign, 1.0), np.where(ok, mag, lo)
        dr[sel] = sign * mag
        outlier[sel] = True
    r_m, a_m, e_m = r_true + dr, a_true + da, e_true + de
    pts = spherical_to_xyz(r_m, a_m, e_m)
    true_pts = spherical_to_xyz(r_true, a_true, e_true)
    lab = label[idx].astype(np.int32)
    refl = _REFLECTANCE[lab]
    inten = np.clip(refl * (0.5 + 0.5 * cos_inc[idx]) + rng.uniform(-0.05, 0.05, n), 0.0, 1.0)
    lab = np.where(outlier, lab | OUTLIER_FLAG, lab)
    return SimulatedScan(
        points=pts,
        intensity=inten,
        true_points=true_pts,
        ranges=r_m,
        true_ranges=r_true,
        azimuth=a_m,
        true_azimuth=a_true,
        elevation=e_m,
        true_elevation=e_true,
        label=lab,
        primitive=prim[idx],
        outlier=outlier,
        rays=rays,
    )
