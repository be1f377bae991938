"""From a 2D map to the 3D world: building bodies, facade detail the map lacks, clutter along the streets.

Buildings: OSM and procedural footprints are extruded to their height; CityGML buildings keep their LoD2 wall
and roof polygons as they are (with a skirt down to the ground plane where their ground lies above it).
Detail (seeded per building, so one building's detail does not depend on the others): balconies, bay windows,
recessed entrances (a notch in the ground floor under an intact upper body), eaves. Clutter: parked cars
in the parking lanes, poles and trees on the sidewalks, hedges in front of buildings — none of it in the map,
none of it closer than ``clearance_m`` to the vehicle's path. Moving vehicles are oriented boxes on the
opposite lane, driving towards the sensor for a few seconds at a time.
"""

from __future__ import annotations

import logging

import numpy as np
import shapely
from shapely.geometry import LineString, Polygon

from ..config.simulation import ClutterConfig, DetailConfig
from ..types import Building
from .city import SourceMap
from .trajectory import Trajectory
from .world import (
    CAR,
    DETAIL,
    HEDGE,
    POLE,
    ROOF,
    TREE,
    WALL,
    Facet,
    OrientedBox,
    Prism,
    World,
    build_world,
)

log = logging.getLogger(__name__)

VEHICLE_HALF_WIDTH_M = 1.0
CAR_SIZE_M = (4.4, 1.8)


def _edge_rect(a: np.ndarray, b: np.ndarray, s0: float, s1: float, t0: float, t1: float) -> Polygon:
    """Rectangle in edge coordinates: s along a→b (m from a), t to the right of a→b (outward for a CCW
    exterior ring)."""
    d = (b - a) / np.linalg.norm(b - a)
    r = np.array([d[1], -d[0]])
    pts = [a + d * s0 + r * t0, a + d * s1 + r * t0, a + d * s1 + r * t1, a + d * s0 + r * t1]
    return shapely.orient_polygons(Polygon(pts))


def _exterior_edges(fp, min_len: float) -> list[tuple[np.ndarray, np.ndarray]]:
    out = []
    for p in shapely.get_parts(shapely.orient_polygons(fp)):
        c = np.asarray(p.exterior.coords)
        for a, b in zip(c[:-1], c[1:], strict=True):
            if np.linalg.norm(b - a) >= min_len:
                out.append((a, b))
    return out


def building_primitives(
    k: int,
    b: Building,
    ground_z: float,
    others,
    corridor,
    cfg: DetailConfig,
    rng: np.random.Generator,
) -> tuple[list[Prism], list[Facet]]:
    """The 3D primitives of building ``k``: body (prism or LoD2 facets) and its facade detail.

    ``others``: shapely geometry of the other buildings' footprints (detail must not enter them);
    ``corridor``: the vehicle's swept corridor (detail must not enter it); ``rng``: this building's own
    generator.
    """
    prisms: list[Prism] = []
    facets: list[Facet] = []
    fp = b.footprint
    base = ground_z - 1.0
    if b.surfaces:
        for s in b.surfaces:
            if s.kind in ("wall", "roof", "closure"):
                facets.append(Facet(np.asarray(s.vertices, float), WALL if s.kind != "roof" else ROOF, k))
        zs = np.concatenate([np.asarray(s.vertices)[:, 2] for s in b.surfaces])
        z_lo = float(b.ground_z_m if b.ground_z_m is not None else zs.min())
        walls = [np.asarray(s.vertices) for s in b.surfaces if s.kind == "wall"]
        top = float(np.min([w[:, 2].max() for w in walls])) if walls else float(zs.max())
        if z_lo > ground_z + 0.01:  # skirt down to the ground plane
            for poly in shapely.get_parts(fp):
                prisms.append(Prism(poly, base, z_lo, WALL, k, top=False))
        height = top - ground_z
    else:
        height = float(b.height_m if b.height_m is not None else 10.0)
        top = ground_z + height
    edges = _exterior_edges(fp, cfg.min_facade_length_m)
    parts = [p for p in shapely.get_parts(fp) if p.geom_type == "Polygon"]

    def free(poly: Polygon) -> bool:
        return not (
            (others is not None and poly.intersects(others))
            or (corridor is not None and poly.intersects(corridor))
        )

    if not b.surfaces:
        body_done = False
        eaves = rng.random() < cfg.eaves_probability and height < 16.0
        if rng.random() < cfg.entrance_probability and edges and len(parts) == 1:
            a, e = edges[int(rng.integers(len(edges)))]
            L = float(np.linalg.norm(e - a))
            w = rng.uniform(1.8, min(3.2, 0.4 * L))
            s0 = rng.uniform(0.5, L - w - 0.5)
            depth = rng.uniform(*cfg.entrance_depth_m)
            notch = _edge_rect(a, e, s0, s0 + w, 0.05, -depth)  # inward (negative t)
            lower = parts[0].difference(notch)
            z_ent = ground_z + rng.uniform(2.6, 3.2)
            if lower.geom_type == "Polygon" and lower.is_valid and z_ent < top - 1.0:
                prisms.append(Prism(lower, base, z_ent, WALL, k, top=False))
                prisms.append(
                    Prism(parts[0], z_ent, top, WALL, k, bottom=True, top=not eaves, top_label=ROOF)
                )
                body_done = True
        if not body_done:
            for p in parts:
                prisms.append(Prism(p, base, top, WALL, k, top=not eaves, top_label=ROOF))
        if eaves:
            over = rng.uniform(*cfg.eaves_overhang_m)
            for p in parts:
                slab = p.buffer(over, join_style="mitre")
                if free(slab.difference(p)):
                    prisms.append(
                        Prism(slab, top - 0.25, top, DETAIL, k, bottom=True, top=True, top_label=ROOF)
                    )
                else:
                    prisms.append(Prism(p, top - 0.25, top, WALL, k, top=True, top_label=ROOF))
    # balconies and bay windows on the long exterior walls (upper floors only)
    floors = np.arange(ground_z + 3.0, top - 2.5, 3.0)
    if len(floors) and edges and rng.random() < cfg.balcony_probability:
        for a, e in [edges[i] for i in rng.permutation(len(edges))[:2]]:
            L = float(np.linalg.norm(e - a))
            depth = rng.uniform(*cfg.balcony_depth_m)
            width = rng.uniform(2.5, 4.0)
            for s0 in np.arange(1.5, L - width - 1.0, max(width + 2.0, 6.0)):
                rect = _edge_rect(a, e, s0, s0 + width, 0.0, depth)
                if not free(rect):
                    continue
                for z in floors:
                    prisms.append(Prism(rect, z, z + 1.05, DETAIL, k, bottom=True, top=True))
    if height > 7.0 and edges and rng.random() < cfg.bay_window_probability:
        a, e = edges[int(rng.integers(len(edges)))]
        L = float(np.linalg.norm(e - a))
        width = rng.uniform(2.0, min(3.5, 0.5 * L))
        s0 = rng.uniform(0.5, L - width - 0.5)
        rect = _edge_rect(a, e, s0, s0 + width, 0.0, rng.uniform(*cfg.bay_depth_m))
        if free(rect):
            prisms.append(Prism(rect, ground_z + 3.0, top - 1.0, DETAIL, k, bottom=True, top=True))
    return prisms, facets


def _octagon(c: np.ndarray, r: float) -> Polygon:
    a = np.arange(8) * np.pi / 4 + np.pi / 8
    return Polygon(np.column_stack([c[0] + r * np.cos(a), c[1] + r * np.sin(a)]))


def _box(c: np.ndarray, yaw: float, length: float, width: float) -> Polygon:
    d = np.array([np.cos(yaw), np.sin(yaw)])
    n = np.array([-d[1], d[0]])
    h, w = 0.5 * length, 0.5 * width
    return Polygon([c - d * h - n * w, c + d * h - n * w, c + d * h + n * w, c - d * h + n * w])


def clutter_primitives(
    source: SourceMap,
    buildings_union,
    corridor,
    near,
    cfg: ClutterConfig,
    lane_offset_m: float,
    ground_z: float,
    rng: np.random.Generator,
) -> list[Prism]:
    """Parked cars, poles, trees and hedges along the streets within ``near`` (shapely region)."""
    out: list[Prism] = []
    placed: list[Polygon] = []
    park_off = lane_offset_m + 3.0  # a car in either lane passes a parked car with > 0.5 m

    def ok(poly: Polygon, corridor_too: bool = True) -> bool:
        if buildings_union is not None and poly.buffer(0.2).intersects(buildings_union):
            return False
        if corridor_too and corridor is not None and poly.intersects(corridor):
            return False
        return not any(poly.intersects(q) for q in placed[-40:])

    for street in source.streets:
        line = LineString(street)
        if line.length < 10 or (near is not None and not line.intersects(near)):
            continue
        for side in (1.0, -1.0):
            for kind, spacing in (
                ("car", cfg.parked_car_spacing_m),
                ("pole", cfg.pole_spacing_m),
                ("tree", cfg.tree_spacing_m),
                ("hedge", 12.0),
            ):
                s_vals = np.arange(rng.uniform(0, spacing), line.length, spacing)
                for s in s_vals:
                    p = np.asarray(line.interpolate(s).coords[0])
                    q = np.asarray(line.interpolate(min(s + 0.5, line.length)).coords[0])
                    if np.linalg.norm(q - p) < 1e-6:
                        continue
                    d = (q - p) / np.linalg.norm(q - p)
                    right = np.array([d[1], -d[0]]) * side
                    yaw = float(np.arctan2(d[1], d[0]))
                    if near is not None and not near.contains(shapely.Point(p)):
                        continue
                    d_b = (
                        float(shapely.Point(p).distance(buildings_union))
                        if buildings_union is not None
                        else 15.0
                    )
                    if kind == "car":
                        if rng.random() >= cfg.parked_car_probability or d_b < park_off + 2.0:
                            continue
                        c = p + right * park_off
                        poly = _box(c, yaw + rng.normal(0, 0.03), *CAR_SIZE_M)
                        if ok(poly):
                            placed.append(poly)
                            out.append(
                                Prism(poly, ground_z + 0.3, ground_z + 1.0, CAR, -1, bottom=True, top=True)
                            )
                            cab = _box(c + d * rng.uniform(-0.4, 0.2), yaw, 2.3, 1.6)
                            out.append(
                                Prism(
                                    cab, ground_z + 1.0, ground_z + rng.uniform(1.4, 1.6), CAR, -1, top=True
                                )
                            )
                    elif kind == "pole":
                        off = min(park_off + 2.2, d_b - 0.8)
                        if off < park_off + 1.2:
                            continue
                        poly = _octagon(p + right * off, 0.08)
                        if ok(poly):
                            placed.append(poly)
                            out.append(
                                Prism(poly, ground_z, ground_z + rng.uniform(4.5, 7.0), POLE, -1, top=True)
                            )
                    elif kind == "tree":
                        if rng.random() >= cfg.tree_probability:
                            continue
                        off = min(park_off + 2.0, d_b - 1.5)
                        if off < park_off + 1.0:
                            continue
                        c = p + right * off
                        trunk = _octagon(c, rng.uniform(0.15, 0.3))
                        crown = _octagon(c, rng.uniform(1.2, 2.4))
                        z_c = ground_z + rng.uniform(3.2, 4.0)
                        if ok(trunk) and ok(crown, corridor_too=False):
                            placed.extend([trunk, crown])
                            out.append(Prism(trunk, ground_z, z_c, TREE, -1, top=False))
                            out.append(
                                Prism(
                                    crown, z_c, z_c + rng.uniform(3.0, 6.0), TREE, -1, bottom=True, top=True
                                )
                            )
                    else:  # hedge in front of a building
                        if rng.random() >= cfg.hedge_probability:
                            continue
                        off = d_b - 0.9
                        if off < park_off + 3.0:
                            continue
                        poly = _box(p + right * off, yaw, rng.uniform(4.0, 10.0), 0.7)
                        if ok(poly):
                            placed.append(poly)
                            out.append(
                                Prism(poly, ground_z, ground_z + rng.uniform(0.8, 1.6), HEDGE, -1, top=True)
                            )
    return out


def moving_vehicles(
    traj: Trajectory,
    frames: int,
    cfg: ClutterConfig,
    lane_offset_m: float,
    ground_z: float,
    rng: np.random.Generator,
) -> list[tuple[OrientedBox, ...]]:
    """Per frame, the oriented boxes (map frame) of oncoming vehicles.

    An event is a car that appears 10–60 m ahead on the opposite lane and drives towards the sensor at
    6–12 m/s until it is 30 m behind (≈ 3–5 s). Events start at a rate that makes about
    ``moving_vehicle_probability`` of the frames show a car; with that probability one is already under way
    at frame 0.
    """
    boxes: list[tuple[OrientedBox, ...]] = [() for _ in range(frames)]
    p = cfg.moving_vehicle_probability
    if p <= 0 or frames == 0:
        return boxes
    path = traj.path
    seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
    s_path = np.concatenate([[0.0], np.cumsum(seg)])
    head = np.unwrap(np.arctan2(np.gradient(path[:, 1]), np.gradient(path[:, 0])))
    dt = float(traj.t[1] - traj.t[0]) if frames > 1 else 0.1
    duration = 40.0
    rate = min(p / (duration * max(1.0 - p, 1e-6)), 1.0 / duration)
    starts = [(0, rng.uniform(10.0, 60.0))] if rng.random() < p else []
    starts += [(int(f), rng.uniform(35.0, 60.0)) for f in np.flatnonzero(rng.random(frames) < rate)]
    for f0, ahead in starts:
        v = rng.uniform(6.0, 12.0)
        s0 = traj.s[f0] + ahead
        for f in range(f0, frames):
            s = s0 - v * (f - f0) * dt
            if s <= traj.s[f] - 30.0:
                break
            if s >= s_path[-1]:
                continue
            x = np.interp(s, s_path, path[:, 0])
            y = np.interp(s, s_path, path[:, 1])
            h = np.interp(s, s_path, head)
            left = np.array([-np.sin(h), np.cos(h)])
            c = np.array([x, y]) + left * 2.0 * lane_offset_m
            box = OrientedBox(
                np.array([c[0], c[1], ground_z + 0.95]), float(h + np.pi), np.array([2.25, 0.9, 0.7])
            )
            boxes[f] = boxes[f] + (box,)
    return boxes


def assemble_world(
    source: SourceMap,
    traj: Trajectory,
    detail: DetailConfig,
    clutter: ClutterConfig,
    lane_offset_m: float,
    max_range_m: float,
    rng: np.random.Generator,
) -> World:
    """Build the world around the trajectory (buildings within ``max_range_m`` of it, clutter within 80 m)."""
    path_line = LineString(traj.xy) if len(traj.xy) > 1 else LineString([traj.xy[0], traj.xy[0] + 0.01])
    corridor = path_line.buffer(VEHICLE_HALF_WIDTH_M + clutter.clearance_m)
    region = path_line.buffer(max_range_m + 10.0)
    near = path_line.buffer(80.0)
    fps = [b.footprint for b in source.buildings]
    tree = shapely.STRtree(fps)
    sel = sorted(int(i) for i in tree.query(region, predicate="intersects"))
    union = shapely.union_all([fps[i] for i in sel]) if sel else None
    prisms: list[Prism] = []
    facets: list[Facet] = []
    detail_seed = int(rng.integers(2**31))
    for k in sel:
        b = source.buildings[k]
        nb = [int(i) for i in tree.query(b.footprint.buffer(3.0)) if int(i) != k]
        others = shapely.union_all([fps[i] for i in nb]) if nb else None
        brng = np.random.default_rng([detail_seed, k])
        p, f = building_primitives(k, b, source.ground_z, others, corridor, detail, brng)
        prisms.extend(p)
        facets.extend(f)
    prisms.extend(
        clutter_primitives(source, union, corridor, near, clutter, lane_offset_m, source.ground_z, rng)
    )
    xmin, ymin, xmax, ymax = region.bounds
    world = build_world(prisms, facets, source.ground_z, (xmin, ymin, xmax, ymax))
    world.stats.update(
        buildings=len(sel),
        prisms=len(prisms),
        facets=len(facets),
        triangles=len(world),
        clutter=sum(1 for p in prisms if p.owner < 0),
    )
    log.info(
        "world: %d buildings, %d primitives, %d triangles", len(sel), len(prisms) + len(facets), len(world)
    )
    return world
