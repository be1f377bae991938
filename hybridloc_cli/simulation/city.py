"""The procedural city (``hybridloc simulate --procedural``): a street grid of blocks with varied buildings.

The grid's streets deviate from a regular lattice by a per-street angle, so blocks are quadrilaterals and the
facades along the streets face many directions. Along each side of a block, lots get rectangles, L- and
U-shaped buildings or terraces of touching row houses; some blocks are perimeter blocks with a courtyard
(a footprint with a hole). The city is anchored at a WGS84 position (default Karlsruhe, 49.0 N 8.4 E) and
built directly in that position's UTM zone.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import shapely
from shapely.geometry import Polygon

from ..config.simulation import CityConfig
from ..maps.projection import to_map, utm_crs_for
from ..types import Building


@dataclass(frozen=True)
class SourceMap:
    """The true world's 2D map: buildings (map frame), street centre lines, CRS and provenance.

    ``format``: "procedural", "osm" or "citygml"; ``path``: the input file (None for procedural);
    ``source_crs``: the CRS the input file is written in; ``ground_z``: height of the ground (m).
    """

    crs: str
    format: str
    buildings: tuple[Building, ...]
    streets: tuple[np.ndarray, ...]
    ground_z: float
    path: str | None = None
    source_crs: str | None = None
    extra: dict = field(default_factory=dict)


def _intersect(p1: np.ndarray, d1: np.ndarray, p2: np.ndarray, d2: np.ndarray) -> np.ndarray:
    """Intersection of the lines p1 + s d1 and p2 + t d2 (2D)."""
    a = np.column_stack([d1, -d2])
    s, _ = np.linalg.solve(a, p2 - p1)
    return p1 + s * d1


def _side_building(
    shape: str, s0: float, s1: float, setback: float, depth: float, rng: np.random.Generator
) -> Polygon:
    """A footprint in side coordinates (s along the block side, t into the block)."""
    t0, t1 = setback, setback + depth
    body = shapely.box(s0, t0, s1, t1)
    width = s1 - s0
    if shape == "l" and width > 12:
        ww = rng.uniform(5.0, min(9.0, 0.5 * width))
        wing = rng.uniform(5.0, 12.0)
        left = rng.random() < 0.5
        wx = (s0, s0 + ww) if left else (s1 - ww, s1)
        body = shapely.union(body, shapely.box(wx[0], t1 - 0.01, wx[1], t1 + wing))
    elif shape == "u" and width > 18:
        ww = rng.uniform(4.5, min(7.0, 0.3 * width))
        wing = rng.uniform(5.0, 10.0)
        body = shapely.union_all(
            [
                body,
                shapely.box(s0, t1 - 0.01, s0 + ww, t1 + wing),
                shapely.box(s1 - ww, t1 - 0.01, s1, t1 + wing),
            ]
        )
    return shapely.simplify(shapely.make_valid(body), 0.02)


def procedural_city(cfg: CityConfig, rng: np.random.Generator) -> SourceMap:
    """Generate a city of ``blocks_x × blocks_y`` blocks.

    Parameters
    ----------
    cfg : the city parameters.
    rng : the only source of randomness.

    Returns
    -------
    SourceMap with buildings (footprints in the UTM frame of the anchor, m, heights in m) and the street
    centre lines ((K, 2) arrays, same frame), ``ground_z`` = ``cfg.ground_alt_m``.
    """
    crs = utm_crs_for(cfg.anchor_lon, cfg.anchor_lat)
    e0, n0 = (float(v) for v in to_map(crs, cfg.anchor_lat, cfg.anchor_lon))
    bx, by = cfg.blocks_x, cfg.blocks_y
    wx = rng.uniform(*cfg.street_width_m, bx + 1)
    wy = rng.uniform(*cfg.street_width_m, by + 1)
    sx = rng.uniform(*cfg.block_size_m, bx)
    sy = rng.uniform(*cfg.block_size_m, by)
    ux = np.concatenate([[0.0], np.cumsum(0.5 * wx[:-1] + sx + 0.5 * wx[1:])])
    uy = np.concatenate([[0.0], np.cumsum(0.5 * wy[:-1] + sy + 0.5 * wy[1:])])
    ux -= ux.mean()
    uy -= uy.mean()
    jit = np.deg2rad(cfg.grid_jitter_deg)
    ax = np.pi / 2 + rng.uniform(-jit, jit, bx + 1)  # directions of the "vertical" streets
    ay = rng.uniform(-jit, jit, by + 1)
    dxs = np.column_stack([np.cos(ax), np.sin(ax)])
    dys = np.column_stack([np.cos(ay), np.sin(ay)])
    pxs = np.column_stack([ux, np.zeros(bx + 1)])
    pys = np.column_stack([np.zeros(by + 1), uy])
    nxs = np.column_stack([dxs[:, 1], -dxs[:, 0]])  # normal towards +u
    nys = np.column_stack([-dys[:, 1], dys[:, 0]])  # normal towards +v

    # junctions and street centre lines (local frame)
    nodes = np.array(
        [[_intersect(pxs[i], dxs[i], pys[j], dys[j]) for j in range(by + 1)] for i in range(bx + 1)]
    )
    streets_local = [nodes[i, :, :] for i in range(bx + 1)] + [nodes[:, j, :] for j in range(by + 1)]

    weights = cfg.shape_weights
    names = [k for k in ("rect", "l", "u", "courtyard", "row") if weights.get(k, 0) > 0]
    probs = np.array([weights[k] for k in names], dtype=float)
    probs /= probs.sum()
    side_names = [k for k in names if k != "courtyard"]
    side_probs = np.array([weights[k] for k in side_names], dtype=float)
    side_probs = side_probs / side_probs.sum() if side_probs.sum() > 0 else None

    footprints: list[Polygon] = []
    heights: list[float] = []
    for i in range(bx):
        for j in range(by):
            # block corners: offset street lines inward by half their width (CCW order)
            lines = [
                (pys[j] + nys[j] * 0.5 * wy[j], dys[j]),  # south
                (pxs[i + 1] - nxs[i + 1] * 0.5 * wx[i + 1], dxs[i + 1]),  # east
                (pys[j + 1] - nys[j + 1] * 0.5 * wy[j + 1], dys[j + 1]),  # north
                (pxs[i] + nxs[i] * 0.5 * wx[i], dxs[i]),  # west
            ]
            corners = np.array([_intersect(*lines[k - 1], *lines[k]) for k in range(4)])
            block = Polygon(corners)
            if not block.exterior.is_ccw:
                block = Polygon(corners[::-1])
            style = names[int(rng.choice(len(names), p=probs))]
            placed: list[Polygon] = []
            if style == "courtyard" and block.area > 3000:
                sb = rng.uniform(*cfg.setback_m)
                depth = rng.uniform(10.0, 15.0)
                outer = block.buffer(-sb, join_style="mitre")
                inner = block.buffer(-(sb + depth), join_style="mitre")
                if not inner.is_empty and inner.area > 100:
                    placed.append(shapely.simplify(outer.difference(inner), 0.02))
            else:
                coords = np.asarray(block.exterior.coords)[:-1]
                for k in range(4):
                    a, b = coords[k], coords[(k + 1) % 4]
                    length = float(np.linalg.norm(b - a))
                    d = (b - a) / length
                    nrm = np.array([-d[1], d[0]])  # into the block (CCW ring)
                    kind = (
                        side_names[int(rng.choice(len(side_names), p=side_probs))]
                        if side_probs is not None
                        else "rect"
                    )
                    sb = rng.uniform(*cfg.setback_m)
                    s = rng.uniform(0.0, 3.0)
                    base_h = rng.uniform(*cfg.height_m)
                    depth_row = rng.uniform(9.0, 14.0)
                    while s < length - 8.0:
                        if kind == "row":
                            w = rng.uniform(6.0, 10.0)
                            depth = depth_row + rng.uniform(-0.8, 0.8)
                            gap = 0.0 if rng.random() > 0.1 else rng.uniform(3.0, 6.0)
                            shape = "rect"
                            h = float(np.clip(base_h + rng.uniform(-1.5, 1.5), *cfg.height_m))
                        else:
                            w = rng.uniform(12.0, 26.0)
                            depth = rng.uniform(9.0, 16.0)
                            gap = rng.uniform(2.5, 8.0)
                            shape = kind if kind in ("l", "u") else "rect"
                            h = float(rng.uniform(*cfg.height_m))
                        s1 = min(s + w, length)
                        if s1 - s < 6.0:
                            break
                        if rng.random() >= cfg.empty_lot_probability:
                            local = _side_building(shape, s, s1, sb, depth, rng)
                            xy = shapely.get_coordinates(local)
                            world = a + xy[:, :1] * d + xy[:, 1:] * nrm
                            fp = shapely.set_coordinates(local, world)
                            fp = fp.intersection(block)
                            existing = shapely.union_all(placed) if placed else None
                            if existing is not None:
                                fp = fp.difference(existing)
                            fp = _largest_polygon(fp)
                            if fp is not None:
                                placed.append(fp)
                                heights.append(h)
                                footprints.append(fp)
                        s = s1 + gap
                continue
            for fp in placed:
                fp = _largest_polygon(fp)
                if fp is not None:
                    footprints.append(fp)
                    heights.append(float(rng.uniform(*cfg.height_m)))

    # local → UTM: rotate by the grid rotation, translate to the anchor
    rot = np.deg2rad(cfg.grid_rotation_deg)
    c, s_ = np.cos(rot), np.sin(rot)
    mat = np.array([[c, -s_], [s_, c]])

    def to_utm(xy: np.ndarray) -> np.ndarray:
        return xy @ mat.T + np.array([e0, n0])

    buildings = []
    for k, (fp, h) in enumerate(zip(footprints, heights, strict=True)):
        g = shapely.transform(fp, to_utm)
        g = (
            shapely.orient_polygons(g)
            if hasattr(shapely, "orient_polygons")
            else shapely.geometry.polygon.orient(g)
        )
        buildings.append(Building(id=f"b{k:04d}", footprint=g, height_m=h, ground_z_m=cfg.ground_alt_m))
    streets = tuple(to_utm(np.asarray(line)) for line in streets_local)
    return SourceMap(
        crs=crs,
        format="procedural",
        buildings=tuple(buildings),
        streets=streets,
        ground_z=cfg.ground_alt_m,
        extra={"anchor": (cfg.anchor_lat, cfg.anchor_lon), "street_widths_m": (wx.tolist(), wy.tolist())},
    )


def _largest_polygon(g) -> Polygon | None:
    """The largest polygon part of ``g`` if it is a sound building footprint (≥ 40 m², ≥ 3 m wide)."""
    if g is None or g.is_empty:
        return None
    # morphological opening removes the slivers and spikes that clipping against neighbours leaves
    g = shapely.make_valid(g).buffer(-0.4, join_style="mitre").buffer(0.4, join_style="mitre")
    parts = [p for p in shapely.get_parts(shapely.make_valid(g)) if p.geom_type == "Polygon"]
    if not parts:
        return None
    p = max(parts, key=lambda q: q.area)
    p = shapely.simplify(p, 0.05)
    if p.is_empty or p.geom_type != "Polygon" or not p.is_valid or p.area < 40.0 or p.buffer(-1.5).is_empty:
        return None
    return p
