"""A small fabricated world for the filter tests and benchmarks: a street between buildings, scans by ray
casting against the facades in numpy, a drive with noisy odometry and bounded GNSS priors.

Not a simulator (that is ``hybridloc_cli.simulation``): just enough geometry to exercise the filters with a
known truth. Loaded by path (``tests/data`` is not a package): see ``load_world`` in the tests.
"""

from __future__ import annotations

import numpy as np
from shapely.geometry import Polygon, box
from shapely.geometry.polygon import orient

from hybridloc_cli.config import RunConfig
from hybridloc_cli.geometry.se2 import between, compose
from hybridloc_cli.methods.base import MethodContext
from hybridloc_cli.sensors import get_profile
from hybridloc_cli.types import (
    Building,
    BuildingMap,
    Facades,
    Frame,
    Odometry,
    Pose2,
    Prior,
    Scan,
    wrap_angle,
)

ORIGIN = np.array([455_000.0, 5_428_000.0])  # UTM-like absolute coordinates (zone 32 N, Karlsruhe)


def footprints() -> list:
    """Building footprints (local metres): both sides of a 200 m street along x at y = 0, one L-shape."""
    south = [
        box(0, -26, 18, -9),
        box(24, -22, 40, -8),
        box(47, -30, 70, -10),
        box(76, -24, 90, -9),
        box(97, -25, 118, -8.5),
        box(125, -22, 140, -9),
        box(146, -28, 170, -10),
        box(176, -24, 195, -8),
    ]
    north = [
        box(2, 9, 20, 24),
        box(27, 8, 41, 26),
        Polygon([(48, 9), (72, 9), (72, 20), (62, 20), (62, 30), (48, 30)]),  # an L-shaped building
        box(80, 10, 96, 25),
        box(103, 8.5, 121, 22),
        box(128, 9, 150, 27),
        box(157, 8, 172, 23),
        box(178, 10, 196, 24),
    ]
    return south + north


def make_map(
    offset: np.ndarray = ORIGIN, pos_bound_m: float = 0.0, angle_bound_deg: float = 0.0
) -> BuildingMap:
    """The world as a :class:`BuildingMap` in absolute coordinates (facades CCW: building on the left)."""
    buildings, a1, a2, bidx = [], [], [], []
    from shapely.affinity import translate

    for k, fp in enumerate(footprints()):
        fp = orient(translate(fp, *offset), 1.0)
        buildings.append(Building(id=f"b{k}", footprint=fp, height_m=12.0))
        ring = np.asarray(fp.exterior.coords)
        a1.append(ring[:-1])
        a2.append(ring[1:])
        bidx.append(np.full(len(ring) - 1, k))
    fac = Facades(
        np.vstack(a1), np.vstack(a2), np.concatenate(bidx), pos_bound_m, np.deg2rad(angle_bound_deg)
    )
    return BuildingMap(
        crs="EPSG:32632", source="fabricated", format="test", buildings=tuple(buildings), facades=fac
    )


def raycast(
    origin: np.ndarray, azimuths: np.ndarray, a1: np.ndarray, a2: np.ndarray, max_range: float = np.inf
) -> np.ndarray:
    """(A,) horizontal distance from ``origin`` (2,) along world directions ``azimuths`` to the nearest
    segment, ``inf`` when none within ``max_range``."""
    d = np.stack([np.cos(azimuths), np.sin(azimuths)], axis=1)  # (A, 2)
    e = a2 - a1  # (F, 2)
    w = a1 - origin  # (F, 2)
    den = d[:, None, 0] * e[None, :, 1] - d[:, None, 1] * e[None, :, 0]  # (A, F)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (w[None, :, 0] * e[None, :, 1] - w[None, :, 1] * e[None, :, 0]) / den
        s = (w[None, :, 0] * d[:, None, 1] - w[None, :, 1] * d[:, None, 0]) / den
    hit = (np.abs(den) > 1e-12) & (t > 0) & (s >= 0) & (s <= 1)
    t = np.where(hit, t, np.inf).min(axis=1)
    return np.where(t <= max_range, t, np.inf)


def make_scan(
    pose: np.ndarray,
    bmap: BuildingMap,
    rng: np.random.Generator,
    *,
    azimuth_step_deg: float = 0.5,
    elevations_deg=(2.0, 1.5, 1.0, 0.5, 0.0, -2.0, -5.0, -10.0, -20.0),
    mount_height_m: float = 1.73,
    range_sigma_m: float = 0.02,
    max_range_m: float = 80.0,
    timestamp_s: float = 0.0,
) -> Scan:
    """A 3D scan from ``pose`` (absolute (x, y, yaw)): facade points at every elevation whose ray meets the
    wall below the roof (12 m), ground points where a downward ray reaches the ground first."""
    az = np.deg2rad(np.arange(-180.0, 180.0, azimuth_step_deg))
    t = raycast(pose[:2], az + pose[2], bmap.facades.a1, bmap.facades.a2, max_range_m)
    el = np.deg2rad(np.asarray(elevations_deg, dtype=float))
    T = np.broadcast_to(t[:, None], (len(az), len(el)))
    with np.errstate(invalid="ignore"):
        height = mount_height_m + T * np.tan(el)[None, :]  # height above ground where the ray meets the wall
    wall = np.isfinite(T) & (height >= 0) & (height <= 12.0)
    ground_d = np.where(el < 0, mount_height_m / np.tan(-np.minimum(el, -1e-9)), np.inf)[None, :]
    ground = (el[None, :] < 0) & (ground_d < np.where(wall, T, np.inf)) & (ground_d <= max_range_m)
    horiz = np.where(ground, ground_d, T)
    keep = wall | ground
    A = np.broadcast_to(az[:, None], keep.shape)[keep]
    E = np.broadcast_to(el[None, :], keep.shape)[keep]
    rng_h = horiz[keep]
    slant = rng_h / np.cos(E) + range_sigma_m * rng.standard_normal(len(rng_h))
    h = slant * np.cos(E)
    pts = np.stack([h * np.cos(A), h * np.sin(A), slant * np.sin(E)], axis=1)
    return Scan(points=pts, timestamp_s=timestamp_s)


def street_drive(n: int, *, speed_mps: float = 8.0, dt_s: float = 0.1, x0: float = 10.0) -> np.ndarray:
    """(n, 3) true poses (local metres) along the street: gentle lane changes, yaw along the path."""
    s = x0 + speed_mps * dt_s * np.arange(n + 1)
    y = 1.5 * np.sin(s / 25.0)
    yaw = np.arctan2(np.gradient(y), np.gradient(s))
    return np.stack([s, y, yaw], axis=1)[:n]


def make_frames(
    truth_local: np.ndarray,
    bmap: BuildingMap,
    rng: np.random.Generator,
    *,
    offset: np.ndarray = ORIGIN,
    dt_s: float = 0.1,
    odo_sigma=(0.02, 0.01, 0.002),
    prior_radius_m: float = 5.0,
    prior_yaw_deg: float = 10.0,
    yaw_rate: bool = True,
    scan_kw: dict | None = None,
) -> list[Frame]:
    """Frames of a drive: scans from the true poses, odometry = true increment + Gaussian noise (σ of dx m,
    dy m, dyaw rad), priors = truth + an error uniform within the bounds (independent per frame)."""
    frames = []
    scan_kw = scan_kw or {}
    truth = truth_local.copy()
    truth[:, :2] += offset
    for k, pose in enumerate(truth):
        t = k * dt_s
        odo = None
        if k > 0:
            d = between(truth[k - 1], pose) + rng.standard_normal(3) * np.asarray(odo_sigma)
            wu = (
                (wrap_angle(pose[2] - truth[k - 1][2]) / dt_s + 0.002 * rng.standard_normal())
                if yaw_rate
                else None
            )
            odo = Odometry(delta=d, dt_s=dt_s, wu=wu)
        r = prior_radius_m
        yr = np.deg2rad(prior_yaw_deg)
        e = rng.uniform(-1, 1, 3)
        prior = Prior(
            frame=k,
            timestamp_s=t,
            x=pose[0] + r * e[0],
            y=pose[1] + r * e[1],
            yaw=wrap_angle(pose[2] + yr * e[2]),
            pos_radius_m=r,
            yaw_radius_rad=yr,
        )
        scan = make_scan(pose, bmap, rng, timestamp_s=t, **scan_kw)
        frames.append(Frame(index=k, timestamp_s=t, scan=scan, prior=prior, truth=Pose2(*pose), odometry=odo))
    return frames


def make_context(bmap: BuildingMap, config: RunConfig | None = None) -> MethodContext:
    return MethodContext(
        config=config or RunConfig(),
        sensor=get_profile("hdl64"),
        crs=bmap.crs,
        provides=frozenset({"scan", "prior", "odometry", "truth"}),
        map=bmap,
    )


def errors(estimates, frames) -> tuple[np.ndarray, np.ndarray]:
    """(translation errors m, absolute yaw errors rad) of estimates against the frames' truth."""
    et = np.array(
        [np.hypot(e.x - f.truth.x, e.y - f.truth.y) for e, f in zip(estimates, frames, strict=True)]
    )
    ey = np.array([abs(wrap_angle(e.yaw - f.truth.yaw)) for e, f in zip(estimates, frames, strict=True)])
    return et, ey


__all__ = [
    "ORIGIN",
    "compose",
    "make_map",
    "make_scan",
    "make_frames",
    "make_context",
    "street_drive",
    "raycast",
    "errors",
    "footprints",
]
