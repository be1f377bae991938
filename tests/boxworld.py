"""Random 2.5D "box worlds" for property tests of the interval method.

Buildings are random rectangles and L-shapes (vertical walls, flat roofs) around a sensor; the scan is an
exact ray cast of a reduced 3D LiDAR against walls and ground, with range / azimuth / elevation noise inside
the profile's bounds; the published map is the true one with per-building rigid jitter inside the map
bounds (every endpoint within ±pos per axis, every direction within ±angle); the prior contains the truth.
Everything the interval method assumes holds, so its sets must contain the truth in every scene.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from shapely import affinity
from shapely.geometry import Polygon, box
from shapely.geometry.polygon import orient

from hybridloc_cli.sensors import LidarProfile
from hybridloc_cli.types import Building, BuildingMap, Facades, Frame, Pose2, Prior, Scan

ORIGIN = np.array([456_000.0, 5_430_000.0])  # absolute UTM-like coordinates, as in real maps


def facades_of(polys: list[Polygon]) -> Facades:
    a1, a2, b = [], [], []
    for i, p in enumerate(polys):
        p = orient(p, sign=1.0)
        for ring in [p.exterior, *p.interiors]:
            c = np.asarray(ring.coords)[:-1]
            a1.append(c)
            a2.append(np.roll(c, -1, axis=0))
            b.append(np.full(len(c), i))
    return Facades(np.concatenate(a1), np.concatenate(a2), np.concatenate(b))


def building_map(polys: list[Polygon], pos_bound: float, angle_bound_rad: float) -> BuildingMap:
    fac = facades_of(polys).with_bounds(pos_bound, angle_bound_rad)
    blds = tuple(Building(str(i), p, height_m=12.0) for i, p in enumerate(polys))
    return BuildingMap("EPSG:32632", "boxworld", "synthetic", blds, fac)


def _random_building(rng, centre, size_range=(8.0, 25.0)) -> Polygon:
    w, h = rng.uniform(*size_range, 2)
    p = box(-w / 2, -h / 2, w / 2, h / 2)
    if rng.random() < 0.4:  # L-shape
        cut = box(rng.uniform(0, w / 2) - w / 2 + w * 0.3, rng.uniform(0, h / 2), w / 2 + 1, h / 2 + 1)
        p = p.difference(cut)
        if p.geom_type != "Polygon":
            p = box(-w / 2, -h / 2, w / 2, h / 2)
    p = affinity.rotate(p, rng.uniform(0, 360), origin=(0, 0))
    return affinity.translate(p, *centre)


@dataclass
class Scene:
    truth: Pose2
    true_polys: list[Polygon]
    published: BuildingMap
    frame: Frame
    heights: np.ndarray


def make_scene(
    rng: np.random.Generator,
    profile: LidarProfile,
    *,
    pos_bound: float = 1.8,
    angle_bound_deg: float = 4.5,
    prior_radius: float = 5.0,
    prior_yaw_deg: float = 10.0,
    noise_fraction: float = 0.9,
    n_buildings: int = 6,
    azimuth_step_deg: float = 0.3,
    elevations_deg: tuple[float, ...] = tuple(np.linspace(-8.0, 2.0, 12)),
    buildings: list[Polygon] | None = None,
) -> Scene:
    """A random scene; ``buildings``: the true footprints (local frame, sensor near the origin) instead of
    ``n_buildings`` random ones."""
    # buildings around the sensor, none within 6 m of it, no overlaps
    polys: list[Polygon] = [] if buildings is None else list(buildings)
    tries = 0
    while buildings is None and len(polys) < n_buildings and tries < 400:
        tries += 1
        ang = rng.uniform(-np.pi, np.pi)
        dist = rng.uniform(12.0, 40.0)
        c = dist * np.array([np.cos(ang), np.sin(ang)])
        p = _random_building(rng, c)
        if p.distance(Polygon([(-6, -6), (6, -6), (6, 6), (-6, 6)])) < 1.0:
            continue
        if any(p.distance(q) < 2.0 for q in polys):
            continue
        polys.append(p)
    heights = rng.uniform(6.0, 20.0, len(polys))
    truth_local = np.array([rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(-np.pi, np.pi)])

    # published map: per-building rotation about its centroid + translation, all vertices within ±pos
    e = pos_bound * 0.95
    delta = np.deg2rad(angle_bound_deg) * 0.95
    pub = []
    for p in polys:
        cen = np.array(p.centroid.coords[0])
        rmax = float(np.max(np.linalg.norm(np.asarray(p.exterior.coords) - cen, axis=1)))
        phi_max = min(delta, 2 * np.arcsin(min(1.0, 0.5 * e / max(rmax, 1e-9))))
        phi = rng.uniform(-phi_max, phi_max)
        disp_rot = 2 * rmax * np.sin(abs(phi) / 2)  # largest vertex move by the rotation
        budget = max(0.0, e - disp_rot)
        shift = rng.uniform(-budget, budget, 2)
        q = affinity.rotate(p, phi, origin=tuple(cen), use_radians=True)
        pub.append(affinity.translate(q, *shift))
    to_abs = lambda g: affinity.translate(g, *ORIGIN)  # noqa: E731
    published = building_map([to_abs(q) for q in pub], pos_bound, np.deg2rad(angle_bound_deg))

    meas = cast_scan(polys, heights, truth_local, profile, rng, noise_fraction=noise_fraction,
                     azimuth_step_deg=azimuth_step_deg, elevations_deg=elevations_deg)
    yaw = truth_local[2]

    # prior containing the truth
    off_r = prior_radius * 0.95 * np.sqrt(rng.random())
    off_a = rng.uniform(-np.pi, np.pi)
    px, py = truth_local[:2] + off_r * np.array([np.cos(off_a), np.sin(off_a)])
    pyaw = yaw + rng.uniform(-0.95, 0.95) * np.deg2rad(prior_yaw_deg)
    truth = Pose2(ORIGIN[0] + truth_local[0], ORIGIN[1] + truth_local[1], yaw)
    prior = Prior(0, 0.0, ORIGIN[0] + px, ORIGIN[1] + py, pyaw, prior_radius, np.deg2rad(prior_yaw_deg))
    frame = Frame(0, 0.0, Scan(meas, 0.0), prior=prior, truth=truth)
    return Scene(truth, polys, published, frame, heights)


def row_houses(rng, street_width=(14.0, 22.0), width=(6.0, 14.0), gap=(0.3, 1.5), depth=(8.0, 14.0),
               per_side=5) -> list[Polygon]:
    """Terraced houses on both sides of a straight street through the origin (random direction), each row's
    fronts on one line with short gaps, and a building across the street's end: a street canyon whose
    facades are collinear neighbours (a line on one of them is named for several)."""
    half = 0.5 * rng.uniform(*street_width)
    polys = []
    for side in (-1.0, 1.0):
        x = rng.uniform(-35.0, -25.0)
        for _ in range(per_side):
            w = rng.uniform(*width)
            dpt = rng.uniform(*depth)
            y0, y1 = (half, half + dpt) if side > 0 else (-half - dpt, -half)
            polys.append(box(x, y0, x + w, y1))
            x += w + rng.uniform(*gap)
    end = rng.uniform(28.0, 40.0)
    polys.append(box(max(end, max(p.bounds[2] for p in polys) + 2.0), -half - 6.0,
                     max(end, max(p.bounds[2] for p in polys) + 2.0) + 10.0, half + 6.0))
    turn = rng.uniform(0, 360)
    return [affinity.rotate(p, turn, origin=(0, 0)) for p in polys]


def cast_scan(
    polys: list[Polygon],
    heights: np.ndarray,
    truth_local: np.ndarray,
    profile: LidarProfile,
    rng: np.random.Generator,
    *,
    noise_fraction: float = 0.9,
    azimuth_step_deg: float = 0.3,
    elevations_deg: tuple[float, ...] = tuple(np.linspace(-8.0, 2.0, 12)),
) -> np.ndarray:
    """(N, 3) scan of the sensor at ``truth_local`` (x, y, yaw in the local world frame): an exact ray cast
    against walls (heights per building) and ground, noise inside the profile's bounds."""
    fac = facades_of(polys)
    yaw = truth_local[2]
    R = np.array([[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]])
    a1 = (fac.a1 - truth_local[:2]) @ R  # world → sensor frame (R^T applied to row vectors)
    a2 = (fac.a2 - truth_local[:2]) @ R
    hb = heights[fac.building]
    az = np.deg2rad(np.arange(-180.0, 180.0, azimuth_step_deg))
    d = np.stack([np.cos(az), np.sin(az)], axis=1)  # (K, 2)
    seg = a2 - a1  # (F, 2)
    den = d[:, None, 0] * seg[None, :, 1] - d[:, None, 1] * seg[None, :, 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        s = (a1[None, :, 0] * seg[None, :, 1] - a1[None, :, 1] * seg[None, :, 0]) / den
        u = (a1[None, :, 0] * d[:, None, 1] - a1[None, :, 1] * d[:, None, 0]) / den
    hit = (np.abs(den) > 1e-12) & (s > 0.1) & (u >= 0) & (u <= 1)
    s = np.where(hit, s, np.inf)
    mount = profile.mount_height_m
    el = np.deg2rad(np.asarray(elevations_deg))
    pts = []
    for e_ in el:  # few rings: loop over rings, vectorised over azimuths and walls
        z = mount + s * np.tan(e_)  # (K, F) height of the hit on each wall
        ok = hit & (z >= 0) & (z <= hb[None, :])
        sw = np.where(ok, s, np.inf).min(axis=1)
        sg = mount / np.tan(-e_) if e_ < 0 else np.inf
        rng_h = np.minimum(sw, sg)
        good = np.isfinite(rng_h) & (rng_h < 80.0)
        hx = rng_h[good] * d[good, 0]
        hy = rng_h[good] * d[good, 1]
        hz = np.full(good.sum(), mount) + rng_h[good] * np.tan(e_) - mount
        pts.append(np.stack([hx, hy, hz], axis=1))
    P = np.concatenate(pts)
    # noise strictly inside the box model: perturb (r, azimuth, elevation)
    r = np.linalg.norm(P, axis=1)
    a = np.arctan2(P[:, 1], P[:, 0])
    ev = np.arctan2(P[:, 2], np.hypot(P[:, 0], P[:, 1]))
    f = noise_fraction
    r = r + rng.uniform(-f, f, len(r)) * profile.range_bound_m
    a = a + rng.uniform(-f, f, len(a)) * profile.azimuth_bound_rad
    ev = ev + rng.uniform(-f, f, len(ev)) * profile.elevation_bound_rad
    meas = np.stack([r * np.cos(ev) * np.cos(a), r * np.cos(ev) * np.sin(a), r * np.sin(ev)], axis=1)

    return meas
