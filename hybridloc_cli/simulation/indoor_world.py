"""Indoor floor plans for the simulator: free space, wall segments, corners, QR codes and test locations.

The default scenario ``ubot-lab`` follows the fusion paper's Fig. 6: a lab room with a partition wall,
cabinets,
a free-standing pillar, a door niche and an alcove, QR codes placed on walls next to corners, and the four
test
locations A–D, each ≈ 1.8 m in front of "its" code so that the round trips along ±Y (+1 m, −2 m) stay in the
room. The map frame is local (m); walls are 2.5 m high.

Wall segments are the boundary of the free space, oriented so that the side a sensor sees a wall from is the
segment's outward normal (``types.Facades``: ``(a2 − a1)`` rotated by −90° points into free space).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from shapely.geometry import Polygon, box
from shapely.geometry.polygon import orient
from shapely.ops import unary_union

from ..errors import ConfigError
from ..maps.landmarks import CornerLandmark, LandmarkMap, QRLandmark


@dataclass(frozen=True)
class IndoorWorld:
    """A floor plan.

    Attributes
    ----------
    free
        shapely Polygon of the free space (map frame, m).
    a1, a2
        (S, 2) wall segment endpoints (m); the outward normal faces free space.
    landmarks
        QR codes and corners (corners carry the bisector of their free-space side).
    locations
        Test location name → (x, y) (m).
    location_qr
        Test location name → id of the code it is set up to see.
    wall_height_m
        Height of every wall (m).
    """

    name: str
    free: Polygon
    a1: np.ndarray
    a2: np.ndarray
    landmarks: LandmarkMap
    locations: dict[str, tuple[float, float]]
    location_qr: dict[str, str]
    wall_height_m: float = 2.5
    route: tuple[str, ...] = ()
    waypoints: dict[str, tuple[tuple[float, float], ...]] = field(default_factory=dict)
    fault_boxes: dict[str, tuple[float, float, float, float]] = field(default_factory=dict)
    mapping_clutter: tuple[tuple[float, float, float, float], ...] = ()
    #: glass panes in the walls, (x1, y1, x2, y2) each (m): part of the floor plan (and the published map), but
    #: a laser beam returns from them only near normal incidence (``IndoorSimConfig.glass_return_deg``)
    glass: tuple[tuple[float, float, float, float], ...] = ()

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        return tuple(float(v) for v in self.free.bounds)  # type: ignore[return-value]

    def corner_of(self, qr_id: str) -> CornerLandmark:
        """The corner nearest to a code (the 'relevant corner' of Eq. 9 in the map)."""
        q = self.landmarks.qr_by_id[qr_id]
        i = self.landmarks.nearest_corner((q.x, q.y))
        return self.landmarks.corners[i]


def wall_segments(free: Polygon) -> tuple[np.ndarray, np.ndarray]:
    """Boundary segments of the free space with outward normals into it (exterior clockwise, holes
    counter-clockwise)."""
    g = orient(free, -1.0)
    a1s, a2s = [], []
    for ring in [g.exterior, *g.interiors]:
        xy = np.asarray(ring.coords)[:, :2]
        a1s.append(xy[:-1])
        a2s.append(xy[1:])
    return np.concatenate(a1s), np.concatenate(a2s)


def corners_of(free: Polygon, min_turn_deg: float = 30.0) -> list[CornerLandmark]:
    """Vertices of the free space where the boundary turns by more than ``min_turn_deg``, with the bisector
    of their free-space side (rad)."""
    g = orient(free, -1.0)
    out: list[CornerLandmark] = []
    k = 0
    for ring in [g.exterior, *g.interiors]:
        xy = np.asarray(ring.coords)[:-1, :2]
        n = len(xy)
        for i in range(n):
            p_prev, p, p_next = xy[i - 1], xy[i], xy[(i + 1) % n]
            e_in, e_out = p - p_prev, p_next - p
            e_in = e_in / np.linalg.norm(e_in)
            e_out = e_out / np.linalg.norm(e_out)
            turn = np.degrees(np.arccos(np.clip(e_in @ e_out, -1, 1)))
            if turn < min_turn_deg:
                continue
            n_in = np.array([e_in[1], -e_in[0]])
            n_out = np.array([e_out[1], -e_out[0]])
            b = n_in + n_out
            k += 1
            out.append(CornerLandmark(f"K{k}", float(p[0]), float(p[1]), float(np.arctan2(b[1], b[0]))))
    return out


def ubot_lab() -> IndoorWorld:
    """The default scenario (fusion paper Fig. 6 layout; dimensions chosen here, the paper gives none)."""
    room = box(0.0, 0.0, 10.0, 7.0)
    niche = box(5.0, 7.0, 6.0, 7.3)  # door niche in the north wall: four adjacent corners (location C)
    alcove = box(10.0, 2.0, 11.5, 3.2)  # doorway to an alcove in the east wall
    partition = box(2.95, 5.4, 3.05, 7.0)  # thin partition wall hanging from the north wall
    cabinets = box(0.0, 4.35, 1.8, 4.95)  # row of cabinets on the west wall
    pillar = box(5.5, 1.0, 6.5, 2.0)  # free-standing pillar
    free = unary_union([room, niche, alcove]).difference(unary_union([partition, cabinets, pillar]))
    free = orient(free.simplify(0.0), -1.0)
    a1, a2 = wall_segments(free)
    qr = (
        QRLandmark("QR1", 2.50, 7.0, float(np.deg2rad(-90.0)), 0.45, 0.30),
        QRLandmark("QR2", 9.60, 7.0, float(np.deg2rad(-90.0)), 0.45, 0.30),
        QRLandmark("QR3", 3.45, 7.0, float(np.deg2rad(-90.0)), 0.45, 0.30),
        QRLandmark("QR4", 1.55, 4.35, float(np.deg2rad(-90.0)), 0.45, 0.30),
    )
    landmarks = LandmarkMap(qr=qr, corners=tuple(corners_of(free)), frame="local", source="ubot-lab")
    locations = {"A": (2.45, 5.2), "B": (9.5, 5.2), "C": (3.6, 5.2), "D": (2.3, 2.55)}
    location_qr = {"A": "QR1", "B": "QR2", "C": "QR3", "D": "QR4"}
    # route through the room: D → A → C → B with waypoints that keep ≥ 0.4 m from walls
    waypoints = {
        "A": (),
        "C": ((2.45, 4.6), (3.6, 4.6)),
        "B": (),
    }
    # location C's malfunction (fusion paper Fig. 11): a low cart (below the code) pushed into the corner
    # of the
    # partition and the north wall, seen by the LiDAR only: it hides the true corner and adds three adjacent
    # L-shapes, one right under the code, which Eq. 9 then selects
    fault_boxes = {"C": (3.06, 6.55, 3.38, 6.99)}
    return IndoorWorld(
        name="ubot-lab",
        free=free,
        a1=a1,
        a2=a2,
        landmarks=landmarks,
        locations=locations,
        location_qr=location_qr,
        route=("D", "A", "C", "B"),
        waypoints=waypoints,
        fault_boxes=fault_boxes,
        # chairs and boxes standing in the lab while it was mapped (gone during the test runs)
        mapping_clutter=(
            (4.3, 2.6, 4.75, 3.05),
            (7.4, 3.8, 7.85, 4.25),
            (0.8, 0.9, 1.25, 1.35),
            (8.2, 0.4, 9.0, 0.8),
        ),
        # a window in the south wall: the laser sees it only when facing it
        glass=((6.8, 0.0, 9.6, 0.0),),
    )


SCENARIOS = {"ubot-lab": ubot_lab}


def get_world(name: str) -> IndoorWorld:
    if name not in SCENARIOS:
        raise ConfigError(f"--scenario {name!r}: expected one of {', '.join(SCENARIOS)}")
    return SCENARIOS[name]()


def cast_rays(origin, directions: np.ndarray, a1: np.ndarray, a2: np.ndarray, max_range: float = np.inf):
    """Distance along each ray to the first wall segment (vectorised over rays × segments).

    Parameters
    ----------
    origin
        (2,) ray origin (m, map frame), or (R, 2): one origin per ray.
    directions
        (R, 2) unit ray directions.
    a1, a2
        (S, 2) segment endpoints.

    Returns
    -------
    (R,) distances (m; ``inf`` when nothing is hit within ``max_range``) and (R,) index of the segment hit
    (−1 for none).
    """
    o = np.asarray(origin, dtype=float)
    d = np.asarray(directions, dtype=float)
    e = a2 - a1  # (S, 2)
    po = a1[None, :, :] - (o[None, None, :] if o.ndim == 1 else o[:, None, :])  # (1 or R, S, 2)
    denom = d[:, 0:1] * e[None, :, 1] - d[:, 1:2] * e[None, :, 0]  # cross(d, e), (R, S)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (po[..., 0] * e[None, :, 1] - po[..., 1] * e[None, :, 0]) / denom
        u = (po[..., 0] * d[:, 1:2] - po[..., 1] * d[:, 0:1]) / denom
    ok = (np.abs(denom) > 1e-12) & (t > 1e-9) & (u >= 0.0) & (u <= 1.0)
    t = np.where(ok, t, np.inf)
    idx = np.argmin(t, axis=1)
    dist = t[np.arange(len(d)), idx]
    idx = np.where(np.isfinite(dist) & (dist <= max_range), idx, -1)
    dist = np.where(dist <= max_range, dist, np.inf)
    return dist, idx


def on_glass(world: IndoorWorld, points: np.ndarray, tol_m: float = 1e-6) -> np.ndarray:
    """(R,) index of the glass pane of ``world`` each of ``points`` (R, 2) lies on (within ``tol_m``), −1 for
    none."""
    out = np.full(len(points), -1, dtype=np.int64)
    for k, (x1, y1, x2, y2) in enumerate(world.glass):  # panes: a handful
        a, e = np.array([x1, y1]), np.array([x2 - x1, y2 - y1])
        L = float(np.hypot(*e))
        u = e / L
        q = points - a
        along, off = q @ u, q[:, 0] * u[1] - q[:, 1] * u[0]
        out[(np.abs(off) <= tol_m) & (along >= -tol_m) & (along <= L + tol_m) & (out < 0)] = k
    return out


__all__ = ["on_glass", "IndoorWorld", "SCENARIOS", "get_world", "ubot_lab", "wall_segments", "corners_of", "cast_rays"]
