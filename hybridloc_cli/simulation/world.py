"""The simulated 3D world: buildings, facade detail, ground and clutter as triangles, and exact ray casting.

Every object is a *primitive*: a vertical :class:`Prism` (a shapely polygon extruded between two heights:
OSM buildings, balconies, bay windows, eaves, parked cars, poles, tree trunks and crowns, hedges) or a planar
:class:`Facet` (a CityGML LoD2 wall / roof polygon as it is). Primitives are triangulated into one triangle
soup whose triangles remember their primitive, so a return can be checked against the primitive's own
geometry independently of the triangulation.

Ray casting uses Intel Embree (``embreex``): ~20 ms for the 135 k rays of an HDL-64 sweep over a city of a
few thousand triangles on one core (Open3D's ``RaycastingScene`` is as fast but a 105 MB wheel that needs
``libusb`` and imports plotly / dash). Embree works in float32, so the scene is shifted to a local origin and
every hit is re-intersected in float64 with the plane of the triangle Embree found: the returned ranges are
exact to ~1e-9 m along the ray.

All coordinates are in the map frame (the UTM zone of the map, m), treated as Euclidean: simulated ranges are
grid metres, so the map, the points and the truth are mutually exact (the UTM scale factor, 0.9996, is not
applied to the sensor).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import shapely
from shapely.geometry import Polygon

# semantic classes of returns (labels/*.label, lower 16 bits)
GROUND, WALL, ROOF, DETAIL, CAR, POLE, TREE, HEDGE, MOVING = 1, 2, 3, 4, 5, 6, 7, 8, 9
LABEL_NAMES = {
    GROUND: "ground",
    WALL: "wall",
    ROOF: "roof",
    DETAIL: "facade-detail",
    CAR: "parked-car",
    POLE: "pole",
    TREE: "tree",
    HEDGE: "hedge",
    MOVING: "moving-vehicle",
}
OUTLIER_FLAG = 0x8000  # set in a label when the return violates the box bounds


@dataclass(frozen=True)
class Prism:
    """A vertical prism: ``polygon`` (shapely, map frame, m) extruded from ``z0`` to ``z1`` (m).

    ``label``: semantic class of its side walls (its top cap is ``ROOF`` for building bodies);
    ``owner``: building index, or −1 for clutter; ``bottom`` / ``top``: whether the caps exist.
    """

    polygon: Polygon
    z0: float
    z1: float
    label: int
    owner: int = -1
    bottom: bool = False
    top: bool = True
    top_label: int | None = None


@dataclass(frozen=True)
class Facet:
    """A planar polygon in 3D: ``vertices`` (K, 3) map frame (m), exterior ring, not closed."""

    vertices: np.ndarray
    label: int
    owner: int = -1
    holes: tuple[np.ndarray, ...] = ()


@dataclass
class World:
    """Triangles of every primitive, in the map frame.

    ``triangles``: (T, 3, 3) float64 vertices (m); ``labels``: (T,) semantic class; ``primitive``: (T,) index
    into ``primitives``; ``ground_z``: height of the ground plane (m); ``origin``: (3,) local origin of the
    float32 ray-casting scene.
    """

    triangles: np.ndarray
    labels: np.ndarray
    primitive: np.ndarray
    primitives: list
    ground_z: float
    origin: np.ndarray
    stats: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.triangles)


# ---------------------------------------- triangulation
def _ring_walls(coords: np.ndarray, z0: float, z1: float) -> np.ndarray:
    """(2(K−1), 3, 3) triangles of the vertical quads on a closed ring (K, 2)."""
    a, b = coords[:-1], coords[1:]
    keep = np.linalg.norm(b - a, axis=1) > 1e-9
    a, b = a[keep], b[keep]
    n = len(a)
    lo_a = np.column_stack([a, np.full(n, z0)])
    lo_b = np.column_stack([b, np.full(n, z0)])
    hi_a = np.column_stack([a, np.full(n, z1)])
    hi_b = np.column_stack([b, np.full(n, z1)])
    t1 = np.stack([lo_a, lo_b, hi_b], axis=1)
    t2 = np.stack([lo_a, hi_b, hi_a], axis=1)
    return np.concatenate([t1, t2])


def _triangulate_2d(polys: list[Polygon]) -> list[np.ndarray]:
    """Constrained Delaunay triangulation of each polygon → list of (M, 3, 2) arrays."""
    if not polys:
        return []
    cols = shapely.constrained_delaunay_triangles(np.asarray(polys, dtype=object))
    out = []
    for gc in np.atleast_1d(cols):
        parts = shapely.get_parts(gc)
        if len(parts) == 0:
            out.append(np.zeros((0, 3, 2)))
            continue
        rings = shapely.get_exterior_ring(parts)
        xy = shapely.get_coordinates(rings).reshape(len(parts), 4, 2)[:, :3, :]
        out.append(xy)
    return out


def prism_triangles(prisms: list[Prism]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Triangulate prisms → (triangles (T, 3, 3), labels (T,), primitive index (T,))."""
    tris, labs, prim = [], [], []
    caps = _triangulate_2d([p.polygon for p in prisms])
    for i, (p, cap) in enumerate(zip(prisms, caps, strict=True)):
        rings = [np.asarray(p.polygon.exterior.coords)] + [np.asarray(r.coords) for r in p.polygon.interiors]
        parts = [_ring_walls(r, p.z0, p.z1) for r in rings]
        labels = [np.full(len(parts[0]) + sum(len(q) for q in parts[1:]), p.label)]
        for flag, z, lab in ((p.bottom, p.z0, p.label), (p.top, p.z1, p.top_label or p.label)):
            if flag and len(cap):
                parts.append(np.concatenate([cap, np.full(cap.shape[:2] + (1,), z)], axis=2))
                labels.append(np.full(len(cap), lab))
        t = np.concatenate(parts)
        tris.append(t)
        labs.append(np.concatenate(labels))
        prim.append(np.full(len(t), i))
    return (
        np.concatenate(tris) if tris else np.zeros((0, 3, 3)),
        np.concatenate(labs).astype(np.int32) if labs else np.zeros(0, np.int32),
        np.concatenate(prim).astype(np.int64) if prim else np.zeros(0, np.int64),
    )


def _plane_basis(v: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Origin, 2 in-plane unit axes and the unit normal of a planar polygon (K, 3) (Newell's method)."""
    nxt = np.roll(v, -1, axis=0)
    n = np.array(
        [
            np.sum((v[:, 1] - nxt[:, 1]) * (v[:, 2] + nxt[:, 2])),
            np.sum((v[:, 2] - nxt[:, 2]) * (v[:, 0] + nxt[:, 0])),
            np.sum((v[:, 0] - nxt[:, 0]) * (v[:, 1] + nxt[:, 1])),
        ]
    )
    norm = np.linalg.norm(n)
    if norm < 1e-12:
        raise ValueError("degenerate facet")
    n = n / norm
    ref = np.array([0.0, 0.0, 1.0]) if abs(n[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    u = np.cross(ref, n)
    u /= np.linalg.norm(u)
    w = np.cross(n, u)
    return v.mean(axis=0), np.stack([u, w]), n


def facet_triangles(facets: list[Facet], offset: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Triangulate planar 3D polygons in their own plane → (triangles, labels, primitive index).

    Vertices are projected onto the facet's best-fit plane for the triangulation; the triangles keep the
    original 3D vertices where they coincide with them (CDT adds no Steiner points), so non-planarity of the
    input is kept, not flattened.
    """
    polys, frames, keep = [], [], []
    for i, f in enumerate(facets):
        try:
            o, ax, _ = _plane_basis(f.vertices)
        except ValueError:
            continue
        ext = (f.vertices - o) @ ax.T
        holes = [(h - o) @ ax.T for h in f.holes]
        poly = shapely.make_valid(Polygon(ext, holes))
        if poly.is_empty or poly.area < 1e-6:
            continue
        if poly.geom_type != "Polygon":
            poly = max(shapely.get_parts(poly), key=lambda g: g.area if g.geom_type == "Polygon" else -1)
            if poly.geom_type != "Polygon":
                continue
        polys.append(poly)
        frames.append((o, ax, f))
        keep.append(i)
    caps = _triangulate_2d(polys)
    tris, labs, prim = [], [], []
    for i, (o, ax, f), cap in zip(keep, frames, caps, strict=True):
        if not len(cap):
            continue
        pts3 = o + cap @ ax  # (M, 3, 3) on the plane
        # snap back to the original vertices (exact input coordinates) where they coincide
        allv = np.concatenate([f.vertices, *f.holes]) if f.holes else f.vertices
        proj = (allv - o) @ ax.T
        d = np.linalg.norm(cap[:, :, None, :] - proj[None, None, :, :], axis=-1)
        j = np.argmin(d, axis=-1)
        close = np.take_along_axis(d, j[..., None], axis=-1)[..., 0] < 1e-6
        pts3 = np.where(close[..., None], allv[j], pts3)
        tris.append(pts3)
        labs.append(np.full(len(pts3), f.label))
        prim.append(np.full(len(pts3), offset + i))
    return (
        np.concatenate(tris) if tris else np.zeros((0, 3, 3)),
        np.concatenate(labs).astype(np.int32) if labs else np.zeros(0, np.int32),
        np.concatenate(prim).astype(np.int64) if prim else np.zeros(0, np.int64),
    )


def build_world(
    prisms: list[Prism], facets: list[Facet], ground_z: float, extent: tuple[float, float, float, float]
) -> World:
    """Assemble the world: primitives + a ground plane over ``extent`` (xmin, ymin, xmax, ymax; m)."""
    xmin, ymin, xmax, ymax = extent
    ground = Prism(shapely.box(xmin, ymin, xmax, ymax), ground_z - 1.0, ground_z, GROUND, top=True)
    prims: list = [ground, *prisms]
    t1, l1, p1 = prism_triangles(prims)
    t2, l2, p2 = facet_triangles(list(facets), offset=len(prims))
    prims.extend(facets)
    tris = np.concatenate([t1, t2])
    labels = np.concatenate([l1, l2])
    prim = np.concatenate([p1, p2])
    # drop degenerate triangles
    cr = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
    ok = np.linalg.norm(cr, axis=1) > 1e-10
    origin = np.array([0.5 * (xmin + xmax), 0.5 * (ymin + ymax), ground_z])
    return World(tris[ok], labels[ok], prim[ok], prims, float(ground_z), origin)


# ---------------------------------------- ray casting
@dataclass(frozen=True)
class OrientedBox:
    """A box with vertical axis: centre (3,) map frame (m), yaw (rad), half extents (3,) (m)."""

    centre: np.ndarray
    yaw: float
    half: np.ndarray


class RayCaster:
    """Exact first-hit ray casting against a :class:`World` (Embree BVH + float64 re-intersection)."""

    def __init__(self, world: World) -> None:
        from embreex import rtcore_scene
        from embreex.mesh_construction import TriangleMesh

        self.world = world
        local = (world.triangles - world.origin).astype(np.float32)
        self._scene = rtcore_scene.EmbreeScene()
        TriangleMesh(self._scene, local)
        v0 = world.triangles[:, 0]
        n = np.cross(world.triangles[:, 1] - v0, world.triangles[:, 2] - v0)
        self._normal = n / np.linalg.norm(n, axis=1, keepdims=True)
        self._offset = np.einsum("ij,ij->i", self._normal, v0 - world.origin)

    def cast(
        self, origins: np.ndarray, directions: np.ndarray, boxes: tuple[OrientedBox, ...] = ()
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """First hits of rays.

        Parameters
        ----------
        origins : (N, 3) ray origins, map frame (m).
        directions : (N, 3) unit directions, map frame.
        boxes : moving objects of this instant, hit analytically (slab test).

        Returns
        -------
        t : (N,) range to the first hit (m), ``inf`` for no hit.
        label : (N,) semantic class (0 for no hit).
        primitive : (N,) index into ``world.primitives``, −2 − k for box k, −1 for no hit.
        cos_incidence : (N,) |cos| of the angle between the ray and the surface normal (0 for no hit).
        """
        o_loc = origins - self.world.origin
        res = self._scene.run(o_loc.astype(np.float32), directions.astype(np.float32), output=1)
        tri = np.asarray(res["primID"], dtype=np.int64)
        geom = np.asarray(res["geomID"], dtype=np.int64)
        hit = geom >= 0
        t = np.full(len(origins), np.inf)
        idx = tri[hit]
        n = self._normal[idx]
        denom = np.einsum("ij,ij->i", n, directions[hit])
        t_ref = (self._offset[idx] - np.einsum("ij,ij->i", n, o_loc[hit])) / denom
        t_emb = np.asarray(res["tfar"], dtype=np.float64)[hit]
        # the float64 plane intersection is exact; keep Embree's value only if the ray is (nearly) in-plane
        t[hit] = np.where(np.abs(denom) > 1e-9, t_ref, t_emb)
        label = np.zeros(len(origins), dtype=np.int32)
        label[hit] = self.world.labels[idx]
        prim = np.full(len(origins), -1, dtype=np.int64)
        prim[hit] = self.world.primitive[idx]
        cos_inc = np.zeros(len(origins))
        cos_inc[hit] = np.abs(denom)
        for k, box in enumerate(boxes):
            tb, cb = ray_box(origins, directions, box)
            closer = tb < t
            t[closer] = tb[closer]
            label[closer] = MOVING
            prim[closer] = -2 - k
            cos_inc[closer] = cb[closer]
        return t, label, prim, cos_inc


def ray_box(origins: np.ndarray, directions: np.ndarray, box: OrientedBox) -> tuple[np.ndarray, np.ndarray]:
    """Entry range (N,) of each ray into an oriented box (slab method, ``inf`` where it misses; m) and the
    |cos| of the incidence on the face it enters (N,)."""
    c, s = np.cos(box.yaw), np.sin(box.yaw)
    rot = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])  # map → box frame
    o = (origins - box.centre) @ rot.T
    d = directions @ rot.T
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / d
        t1 = (-box.half - o) * inv
        t2 = (box.half - o) * inv
    t1 = np.where(np.isnan(t1), -np.inf, t1)
    t2 = np.where(np.isnan(t2), np.inf, t2)
    tnear = np.minimum(t1, t2)
    tmin = np.max(tnear, axis=1)
    tmax = np.min(np.maximum(t1, t2), axis=1)
    ok = (tmax >= tmin) & (tmin > 0)
    face = np.argmax(tnear, axis=1)
    cos_inc = np.abs(d[np.arange(len(d)), face])
    return np.where(ok, tmin, np.inf), cos_inc


# ---------------------------------------- independent checks
def distance_to_primitives(points: np.ndarray, world: World, primitive: np.ndarray) -> np.ndarray:
    """(N,) distance of each point (map frame, m) to the surface of the primitive it claims to lie on.

    Computed from the primitive's own definition (prism polygon and heights, facet plane and polygon), not
    from the triangles, so it cross-checks the triangulation and the ray caster.
    """
    out = np.full(len(points), np.inf)
    for k in np.unique(primitive[primitive >= 0]):
        sel = np.flatnonzero(primitive == k)
        p = points[sel]
        prim = world.primitives[k]
        if isinstance(prim, Prism):
            boundary = prim.polygon.boundary
            d_side = shapely.distance(boundary, shapely.points(p[:, :2]))
            dz_out = np.maximum(0.0, np.maximum(prim.z0 - p[:, 2], p[:, 2] - prim.z1))
            d = np.hypot(d_side, dz_out)
            d_in = shapely.distance(prim.polygon, shapely.points(p[:, :2]))
            for flag, z in ((prim.bottom, prim.z0), (prim.top, prim.z1)):
                if flag:
                    d = np.minimum(d, np.hypot(d_in, p[:, 2] - z))
        else:
            o, ax, n = _plane_basis(prim.vertices)
            dn = np.abs((p - o) @ n)
            poly = Polygon((prim.vertices - o) @ ax.T, [(h - o) @ ax.T for h in prim.holes])
            d_in = shapely.distance(poly, shapely.points((p - o) @ ax.T))
            d = np.hypot(dn, d_in)
        out[sel] = d
    return out


def distance_to_box(points: np.ndarray, box: OrientedBox) -> np.ndarray:
    """(N,) distance of points (map frame, m) to the surface of an oriented box (exact for points inside or
    near a face; the signed-distance magnitude of the box)."""
    c, s = np.cos(box.yaw), np.sin(box.yaw)
    d = points - box.centre
    q = np.column_stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1], d[:, 2]])
    e = np.abs(q) - box.half
    outside = np.linalg.norm(np.maximum(e, 0.0), axis=1)
    inside = np.minimum(np.max(e, axis=1), 0.0)
    return np.abs(outside + inside)
