"""CityGML 1.0 / 2.0 / 3.0 building reader (lxml, namespace-agnostic: elements matched by local name).

Per ``Building`` (its ``BuildingPart``\\ s merged into it) the 2D footprint is, per building or part, the
first of: the union of its ``GroundSurface`` polygons; its ``lod0FootPrint`` (or a ``lod0MultiSurface``
outside any thematic surface, CityGML 3.0); the rings formed by the bottom edges of its ``WallSurface``
polygons; the 2D union of all its polygons (e.g. an ``lod1Solid``). The LoD2 ``WallSurface`` /
``RoofSurface`` / ``GroundSurface`` / ``ClosureSurface`` polygons (``OuterCeilingSurface`` counted as roof,
``OuterFloorSurface`` as ground) are kept as 3D exterior rings. Height = max z − min z of the building's
coordinates, ground = min z; without z (or all z equal): ``measuredHeight`` (3.0: ``Height/value``), else
``MapConfig.default_height_m``. Polygons
only referenced by ``xlink:href`` are not followed (every real file seen keeps them inline).

CRS
    From the ``srsName`` attributes (one CRS per file), in any spelling: ``EPSG:n``,
    ``urn:ogc:def:crs:EPSG::n`` (also with a version), compound ``urn:ogc:def:crs,crs:EPSG::n,crs:EPSG::m``,
    ``urn:ogc:def,crs::EPSG:n``, ``http://www.opengis.net/def/crs/EPSG/0/n``,
    ``http://www.opengis.net/gml/srs/epsg.xml#n``, ``urn:adv:crs:ETRS89_UTM32*DE_DHHN92_NH`` (German AdV
    names). 3D and compound CRSs are reduced to their horizontal part with pyproj. A file without
    ``srsName`` needs the CRS from the caller (``--map-crs`` / ``map.crs``).

Axis order (:func:`axis_order`)
    GML 3 writes coordinates in the CRS's authority axis order (EPSG:4326: lat lon; EPSG:31467: northing
    easting) but many producers write easting / longitude first anyway. The order is decided once per file:
    (1) a latitude must lie within ±90°; (2) the data's centre must lie in the CRS's area of use (pyproj
    ``area_of_use``) — decisive for projected CRSs; (3) for geographic CRSs, buildings are mostly
    rectangular: the order under which clearly more footprint corners are right angles (within 5°) wins —
    swapping lat and lon skews them by the cos(lat) aspect ratio; (4) otherwise the authority order (pyproj
    ``axis_info``). The Innenstadt-Ost file (``EPSG:4326``, lon lat) is decided by (3), the Daxlanden file
    (EPSG:31467 given by the user, easting first) by (2).
"""

from __future__ import annotations

import logging
import re
import zlib
from collections import defaultdict
from pathlib import Path

import numpy as np
import shapely
from pyproj import CRS
from pyproj.exceptions import CRSError
from shapely.geometry import Polygon

from ..config.core import MapConfig
from ..errors import MapFormatError
from .source import SourceMap, open_stream, polygonal, stream_error, xml_error

log = logging.getLogger(__name__)

#: thematic surface local name → ``Surface3D.kind``
SURFACE_KINDS = {
    "WallSurface": "wall",
    "RoofSurface": "roof",
    "GroundSurface": "ground",
    "ClosureSurface": "closure",
    "OuterCeilingSurface": "roof",
    "OuterFloorSurface": "ground",
}
_KEPT_KINDS = frozenset(SURFACE_KINDS.values())
_COMPONENTS = ("Building", "BuildingPart")
_FOOTPRINT_PROPS = ("lod0FootPrint", "lod0MultiSurface")
# never part of a footprint: roof outlines overhang the walls, installations (balconies) stick out, openings
# are holes in walls (their polygons are not kept as surfaces either)
_IGNORED_PROPS = ("lod0RoofEdge", "BuildingInstallation", "IntBuildingInstallation")
_OPENINGS = ("Window", "Door")
_WALL_BOTTOM_TOL_M = 0.05  # a wall edge within this of the wall's lowest z is a bottom edge
_RIGHT_ANGLE_TOL_RAD = np.deg2rad(5.0)
_FLAT_M = 0.01  # a building whose z range is below this has no height from its coordinates

#: German AdV CRS names (urn:adv:crs:…) → EPSG code of the horizontal part
_ADV_CRS = {
    "ETRS89_UTM31": 25831, "ETRS89_UTM32": 25832, "ETRS89_UTM33": 25833,
    "DE_DHDN_3GK2": 31466, "DE_DHDN_3GK3": 31467, "DE_DHDN_3GK4": 31468, "DE_DHDN_3GK5": 31469,
}
_EPSG_RE = re.compile(r"EPSG[^0-9]*?(?:[0-9]+(?:\.[0-9]+)+[^0-9]+)?([0-9]{4,6})(?![0-9])", re.IGNORECASE)


def _local(tag) -> str:
    return tag.rsplit("}", 1)[-1] if isinstance(tag, str) else ""


def _attr(el, name: str) -> str | None:
    """Attribute by local name, in any namespace (``gml:id``, ``srsDimension``, ``gml:srsDimension``)."""
    for k, v in el.attrib.items():
        if k == name or k.endswith("}" + name):
            return v
    return None


def parse_srs_name(name: str) -> tuple[CRS, int]:
    """The horizontal CRS named by a GML ``srsName`` and the dimension of the named CRS (2 or 3).

    Raises :class:`ValueError` for an unrecognised name.
    """
    text = name.strip()
    crs: CRS | None = None
    try:
        crs = CRS.from_user_input(text)
    except CRSError:
        adv = re.match(r"urn:adv:crs:([A-Za-z0-9_]+)", text)
        codes = _EPSG_RE.findall(text)
        if adv and adv.group(1) in _ADV_CRS:
            crs = CRS.from_epsg(_ADV_CRS[adv.group(1)])
            return crs, 3 if "*" in text else 2
        if codes:
            crs = CRS.from_epsg(int(codes[0]))  # first of a compound is the horizontal part
            return _horizontal(crs)[0], 3 if len(codes) > 1 else len(crs.axis_info)
        raise ValueError(f"unrecognised srsName {name!r}") from None
    return _horizontal(crs)


def _horizontal(crs: CRS) -> tuple[CRS, int]:
    dim = len(crs.axis_info)
    if crs.is_compound:
        crs = crs.sub_crs_list[0]
    if len(crs.axis_info) > 2:
        crs = crs.to_2d()
    return crs, dim


def crs_string(crs: CRS) -> str:
    """``EPSG:n`` when the CRS has an EPSG code, else its WKT."""
    code = crs.to_epsg()
    return f"EPSG:{code}" if code else crs.to_wkt()


# ---------------------------------------------------------------------------------------------- axis order
def _right_angle_share(rings: list[np.ndarray], lat_col: int) -> tuple[float, int]:
    """Share of ring corners within 5° of 90° when column ``lat_col`` is latitude (local equirectangular
    metric), and the number of corners tested."""
    if not rings:
        return 0.0, 0
    xy = []
    for r in rings:
        lat = np.deg2rad(r[:, lat_col])
        lon = np.deg2rad(r[:, 1 - lat_col])
        xy.append(np.column_stack([lon * np.cos(lat.mean()), lat]))
    # corners: for each ring vertex (rings are closed: drop the repeated last point)
    pts = [p[:-1] for p in xy if len(p) >= 4]
    if not pts:
        return 0.0, 0
    cur = np.concatenate(pts)
    nxt = np.concatenate([np.roll(p, -1, axis=0) for p in pts])
    prv = np.concatenate([np.roll(p, 1, axis=0) for p in pts])
    u, v = nxt - cur, prv - cur
    nu, nv = np.hypot(*u.T), np.hypot(*v.T)
    ok = (nu > 0) & (nv > 0)
    cosang = np.einsum("ij,ij->i", u[ok], v[ok]) / (nu[ok] * nv[ok])
    ang = np.arccos(np.clip(cosang, -1.0, 1.0))
    straight = np.abs(ang - np.pi) < _RIGHT_ANGLE_TOL_RAD
    corners = ~straight
    n = int(corners.sum())
    if n == 0:
        return 0.0, 0
    return float((np.abs(ang[corners] - np.pi / 2) < _RIGHT_ANGLE_TOL_RAD).sum() / n), n


def _area_bbox(crs: CRS) -> tuple[float, float, float, float] | None:
    """Area of use of ``crs`` in its own (east, north) coordinates, or None when unknown."""
    aou = crs.area_of_use
    if aou is None:
        return None
    if crs.is_geographic:
        return aou.west, aou.south, aou.east, aou.north
    from pyproj import Transformer

    lon, lat = np.meshgrid(np.linspace(aou.west, aou.east, 15), np.linspace(aou.south, aou.north, 15))
    t = Transformer.from_crs(CRS.from_epsg(4326), crs, always_xy=True)
    x, y = t.transform(lon.ravel(), lat.ravel())
    x, y = np.asarray(x), np.asarray(y)
    good = np.isfinite(x) & np.isfinite(y)
    if not good.any():
        return None
    return float(x[good].min()), float(y[good].min()), float(x[good].max()), float(y[good].max())


def axis_order(crs: CRS, rings: list[np.ndarray]) -> tuple[bool, str]:
    """Decide whether the file's first coordinate is north / latitude (the rule of the module docstring).

    Parameters
    ----------
    crs
        The horizontal CRS of the file.
    rings
        Closed coordinate rings (K, ≥2) as written in the file (first two columns used).

    Returns
    -------
    north_first, reason
        True when columns must be swapped to get (east, north); ``reason`` names the rule that decided.
    """
    authority_nf = crs.axis_info[0].direction.lower() in ("north", "south")
    if not rings:
        return authority_nf, "authority axis order (no coordinates)"
    pts = np.concatenate([r[:, :2] for r in rings])
    if crs.is_geographic:
        if np.abs(pts[:, 0]).max() > 90.0:
            return False, "first coordinate exceeds ±90°, so it is the longitude"
        if np.abs(pts[:, 1]).max() > 90.0:
            return True, "second coordinate exceeds ±90°, so it is the longitude"
    centre = pts.mean(axis=0)
    box = _area_bbox(crs)
    if box is not None:
        w, s, e, n = box
        mx, my = 0.1 * (e - w), 0.1 * (n - s)

        def inside(x: float, y: float) -> bool:
            return bool(w - mx <= x <= e + mx and s - my <= y <= n + my)

        east_first, north_first = inside(centre[0], centre[1]), inside(centre[1], centre[0])
        if east_first != north_first:
            return north_first, "only this order puts the data inside the CRS's area of use"
    if crs.is_geographic:
        with_area = [r for r in rings if len(r) >= 4 and abs(_shoelace(r)) > 0][:5000]
        share_nf, n_nf = _right_angle_share(with_area, lat_col=0)
        share_ef, n_ef = _right_angle_share(with_area, lat_col=1)
        if min(n_nf, n_ef) >= 12:
            if share_ef >= 1.5 * share_nf and share_ef - share_nf >= 0.1:
                return False, (f"lon lat: {share_ef:.0%} of {n_ef} footprint corners are right angles "
                               f"(lat lon: {share_nf:.0%})")
            if share_nf >= 1.5 * share_ef and share_nf - share_ef >= 0.1:
                return True, (f"lat lon: {share_nf:.0%} of {n_nf} footprint corners are right angles "
                              f"(lon lat: {share_ef:.0%})")
    return authority_nf, "authority axis order (pyproj axis_info)"


def _shoelace(r: np.ndarray) -> float:
    x, y = r[:, 0], r[:, 1]
    return 0.5 * float(np.dot(x[:-1], y[1:]) - np.dot(x[1:], y[:-1]))


# --------------------------------------------------------------------------------------------- coordinates
def _dimension(el, default: int | None) -> int | None:
    """srsDimension of ``el`` or its nearest ancestor that states one."""
    node = el
    while node is not None:
        v = _attr(node, "srsDimension")
        if v is not None:
            try:
                return int(v)
            except ValueError:
                return default
        node = node.getparent()
    return default


def _ring_coords(ring, default_dim: int | None) -> np.ndarray | None:
    """(K, 3) coordinates of a LinearRing (z NaN when 2D), as written (no axis swap), or None."""
    pos_list = ring.find("{*}posList")
    if pos_list is not None and pos_list.text:
        vals = np.array(pos_list.text.split(), dtype=float)
        dim = _dimension(pos_list, default_dim) or _guess_dim(vals)
    else:
        pos = ring.findall("{*}pos")
        if pos:
            rows = [p.text.split() for p in pos if p.text]
            dim = len(rows[0]) if rows else 0
            if dim < 2 or any(len(r) != dim for r in rows):
                return None
            vals = np.array(rows, dtype=float).ravel()
        else:
            c = ring.find("{*}coordinates")  # GML 2: "x,y[,z] x,y[,z] …"
            if c is None or not c.text:
                return None
            rows = [t.split(",") for t in c.text.split()]
            dim = len(rows[0])
            if dim < 2 or any(len(r) != dim for r in rows):
                return None
            vals = np.array(rows, dtype=float).ravel()
    if dim not in (2, 3) or len(vals) % dim or len(vals) < 3 * dim:
        return None
    xyz = vals.reshape(-1, dim)
    if dim == 2:
        xyz = np.column_stack([xyz, np.full(len(xyz), np.nan)])
    if not np.all(np.isfinite(xyz[:, :2])):
        return None
    if np.any(xyz[0, :2] != xyz[-1, :2]):
        xyz = np.vstack([xyz, xyz[:1]])
    return xyz


def _guess_dim(vals: np.ndarray) -> int:
    """Dimension of an unlabelled posList: the one under which the ring closes (3 for CityGML when both)."""
    for d in (3, 2):
        if len(vals) % d == 0 and len(vals) >= 4 * d and np.all(vals[:d] == vals[-d:]):
            return d
    return 3 if len(vals) % 3 == 0 else 2


def _polygon_rings(poly, default_dim: int | None) -> tuple[np.ndarray | None, list[np.ndarray]]:
    """Exterior and interior rings of a gml:Polygon (GML 3 exterior/interior, GML 2 outer/innerBoundaryIs)."""
    ext = poly.find("{*}exterior/{*}LinearRing")
    if ext is None:
        ext = poly.find("{*}outerBoundaryIs/{*}LinearRing")
    if ext is None:
        return None, []
    shell = _ring_coords(ext, default_dim)
    holes = [_ring_coords(r, default_dim) for r in
             [*poly.findall("{*}interior/{*}LinearRing"), *poly.findall("{*}innerBoundaryIs/{*}LinearRing")]]
    return shell, [h for h in holes if h is not None]


class _Poly:
    """One parsed gml:Polygon of a building: its rings and where it sits in the building model."""

    __slots__ = ("component", "kind", "footprint", "ignored", "shell", "holes")

    def __init__(self, component, kind, footprint, ignored, shell, holes):
        self.component, self.kind, self.footprint, self.ignored = component, kind, footprint, ignored
        self.shell, self.holes = shell, holes


def _classify(poly, building):
    """(owning Building/BuildingPart element, surface kind or None, in lod0 footprint, in ignored prop)."""
    kind, footprint, ignored = None, False, False
    node = poly.getparent()
    while node is not None:
        name = _local(node.tag)
        if name in _OPENINGS and kind is None:
            kind, ignored = "opening", True
        elif name in SURFACE_KINDS and kind is None:
            kind = SURFACE_KINDS[name]
        elif name in _FOOTPRINT_PROPS and kind is None:
            footprint = True
        elif name in _IGNORED_PROPS:
            ignored = True
        if name in _COMPONENTS:
            return node, kind, footprint and kind is None, ignored
        if node is building:
            break
        node = node.getparent()
    return building, kind, footprint, ignored


def _to_polygon(shell: np.ndarray, holes: list[np.ndarray], swap: bool) -> Polygon | None:
    cols = [1, 0] if swap else [0, 1]
    try:
        p = Polygon(shell[:, cols], [h[:, cols] for h in holes])
    except (ValueError, shapely.errors.GEOSException):
        return None
    return p if not p.is_empty else None


def _wall_bottom_footprint(walls: list[_Poly], swap: bool):
    """Polygons enclosed by the bottom edges of the wall polygons (z within 5 cm of each wall's lowest)."""
    cols = [1, 0] if swap else [0, 1]
    segs = []
    for w in walls:
        r = w.shell
        if not np.all(np.isfinite(r[:, 2])):
            continue
        low = r[:, 2] <= np.nanmin(r[:, 2]) + _WALL_BOTTOM_TOL_M
        edge = low[:-1] & low[1:]
        for k in np.flatnonzero(edge):
            if np.any(r[k, :2] != r[k + 1, :2]):
                segs.append(r[[k, k + 1]][:, cols])
    if not segs:
        return None
    lines = shapely.union_all(shapely.linestrings(np.array(segs)))
    return polygonal(shapely.polygonize(list(shapely.get_parts(lines))))


def _component_footprint(polys: list[_Poly], swap: bool):
    """The first available footprint rule (module docstring) for one Building or BuildingPart."""
    polys = [p for p in polys if not p.ignored]
    for rule in (lambda p: p.kind == "ground", lambda p: p.footprint):
        chosen = [_to_polygon(p.shell, p.holes, swap) for p in polys if rule(p)]
        fp = polygonal(shapely.union_all([c for c in chosen if c is not None])) if chosen else None
        if fp is not None:
            return fp
    fp = _wall_bottom_footprint([p for p in polys if p.kind == "wall"], swap)
    if fp is not None:
        return fp
    every = [_to_polygon(p.shell, p.holes, swap) for p in polys]
    every = [polygonal(c) for c in every if c is not None]
    every = [c for c in every if c is not None]
    return polygonal(shapely.union_all(every)) if every else None


def _citygml_version(root, buildings) -> str:
    """1.0 / 2.0 / 3.0 from the namespaces of the root and the building elements."""
    for uri in [etree_ns(root.tag), *(etree_ns(b.tag) for b in buildings[:1]), *root.nsmap.values()]:
        m = re.search(r"opengis\.net/citygml/(?:[a-z]+/)?([0-9]\.[0-9])", uri or "")
        if m:
            return m.group(1)
    return "2.0"


def etree_ns(tag) -> str:
    return tag[1:].split("}", 1)[0] if isinstance(tag, str) and tag.startswith("{") else ""


def _file_crs(path: Path, root, crs: str | None, source: SourceMap) -> tuple[CRS, int | None]:
    """The file's horizontal CRS (from its srsName attributes, else ``crs``) and the named dimension."""
    names = sorted(set(root.xpath("//@*[local-name()='srsName']")))
    parsed: dict[str, tuple[CRS, int]] = {}
    for n in names:
        try:
            parsed[n] = parse_srs_name(n)
        except ValueError as exc:
            raise MapFormatError(f"{path}: srsName {n!r} is not a CRS pyproj knows; expected e.g. EPSG:25832 "
                                 "or urn:ogc:def:crs:EPSG::25832") from exc
    distinct = {crs_string(c) for c, _ in parsed.values()}
    if len(distinct) > 1:
        raise MapFormatError(f"{path}: mixed CRSs in one file ({', '.join(sorted(distinct))}); expected one")
    if parsed:
        file_crs, dim = next(iter(parsed.values()))
        if crs is not None:
            try:
                given = parse_srs_name(crs)[0]
            except ValueError:
                given = None
            if given is None or not given.equals(file_crs):
                source.warn(f"map CRS {crs!r} ignored: {path.name} declares srsName {names[0]!r}")
        return file_crs, dim
    if crs is None:
        raise MapFormatError(f"{path}: the file names no CRS (no srsName); pass it with --map-crs EPSG:NNNN "
                             "(map.crs in the config)")
    try:
        return parse_srs_name(crs)[0], None
    except ValueError as exc:
        raise MapFormatError(f"--map-crs {crs!r}: not a CRS pyproj knows; expected e.g. EPSG:31467") from exc


def read_citygml(path: Path, compression: str | None, *, crs: str | None, config: MapConfig) -> SourceMap:
    """Read the buildings of a CityGML 1.0 / 2.0 / 3.0 file (see the module docstring for the rules).

    Parameters
    ----------
    path
        The file (plain, gzip or bz2 as detected).
    compression
        ``None``, ``"gzip"`` or ``"bz2"``.
    crs
        CRS for a file without ``srsName`` (e.g. ``"EPSG:31467"``); a declared ``srsName`` wins.
    config
        ``default_height_m`` for buildings without any height information.

    Returns
    -------
    SourceMap
        Footprints and 3D surfaces in the file's horizontal CRS with (east, north) axis order.
    """
    from lxml import etree

    try:
        with open_stream(path, compression) as f:
            tree = etree.parse(f, etree.XMLParser(huge_tree=True, resolve_entities=False, no_network=True))
    except etree.XMLSyntaxError as exc:
        raise xml_error(path, exc) from exc
    except (OSError, EOFError, zlib.error) as exc:
        raise stream_error(path, compression, exc) from exc
    root = tree.getroot()
    buildings = [b for b in root.iter("{*}Building")
                 if not any(_local(a.tag) == "Building" for a in b.iterancestors())]
    if not buildings:
        raise MapFormatError(f"{path}: CityGML file without buildings (no Building element)")
    version = _citygml_version(root, buildings)
    source = SourceMap(format=f"citygml-{version}", source_crs="")
    file_crs, named_dim = _file_crs(path, root, crs, source)
    default_dim = 3 if named_dim == 3 else None  # a 3D CRS without srsDimension: x y z triples
    source.source_crs = crs_string(file_crs)

    parsed: list[tuple[str, object, list[_Poly]]] = []
    for i, b in enumerate(buildings):
        bid = _attr(b, "id") or f"Building[{i}]"
        polys = []
        for poly in b.iter("{*}Polygon"):
            shell, holes = _polygon_rings(poly, default_dim)
            if shell is None:
                pid = _attr(poly, "id") or "?"
                source.warn(f"{bid}: polygon {pid} has no readable exterior ring; skipped")
                continue
            comp, kind, fp, ignored = _classify(poly, b)
            polys.append(_Poly(comp, kind, fp, ignored, shell, holes))
        parsed.append((bid, b, polys))

    rings = [p.shell for _, _, ps in parsed for p in ps]
    swap, reason = axis_order(file_crs, rings)
    log.info("%s: %s coordinates read as %s (%s)", path.name, source.source_crs,
             "north/lat first" if swap else "east/lon first", reason)

    for bid, b, polys in parsed:
        by_comp: dict[object, list[_Poly]] = defaultdict(list)
        for p in polys:
            by_comp[p.component].append(p)
        parts = [fp for fp in (_component_footprint(ps, swap) for ps in by_comp.values()) if fp is not None]
        footprint = polygonal(shapely.union_all(parts)) if parts else None
        if footprint is None:
            source.warn(f"{bid}: no footprint (no ground surface, lod0 footprint, wall or solid polygons "
                        "enclosing an area); skipped")
            continue
        z = np.concatenate([p.shell[:, 2] for p in polys]) if polys else np.zeros(0)
        z = z[np.isfinite(z)]
        ground = float(z.min()) if len(z) else None
        if len(z) and z.max() - z.min() > _FLAT_M:
            height = float(z.max() - z.min())
        else:  # 2D or flat (a lod0 footprint only)
            height = _measured_height(b, config)
        cols = [1, 0, 2] if swap else [0, 1, 2]
        surfaces = [(p.kind, p.shell[:-1][:, cols]) for p in polys
                    if p.kind in _KEPT_KINDS and np.all(np.isfinite(p.shell[:, 2])) and len(p.shell) >= 4]
        source.add_building(bid, footprint, height, ground, surfaces)
    return source


def _measured_height(b, config: MapConfig) -> float:
    """``measuredHeight`` (1.0 / 2.0) or ``Height/value`` (3.0), else the configured default."""
    el = b.find(".//{*}measuredHeight")
    if el is None:
        el = b.find(".//{*}Height/{*}value")
    if el is not None and el.text:
        try:
            h = float(el.text)
            if h > 0:
                return h
        except ValueError:
            pass
    return config.default_height_m
