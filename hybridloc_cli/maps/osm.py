"""OpenStreetMap readers: OSM XML (``.osm``, gzip, bz2) and ``.osm.pbf``, both through pyosmium.

Buildings are the ways and ``type=multipolygon`` relations tagged ``building`` (``building=no`` is not a
building), inner rings included. Street centre lines are the ``highway`` ways of the drivable classes
(:data:`DRIVABLE_HIGHWAYS`).

The registered reader of both formats is :func:`read_osm_pbf` (``READERS["osm"]`` is
:func:`read_osm_xml_pyosmium`, the same code on XML): one pyosmium pass (:func:`scan`) with libosmium's
multipolygon assembler, about 4× faster than osmnx on the 15 122-building Kaiserslautern extract. The osmnx
reader :func:`read_osm_xml` is kept as an independent cross-check: on every real XML file of the data both
give the same ids, heights, warnings, footprints and facades (``tests/test_maps_osm.py``,
``tests/test_packaging.py``).

The scan checks every building way and every multipolygon relation. It also records what osmnx needs
worked around: osmnx 2.1 silently drops a way whose nodes are not all in the file (extracts cut at the box
edge leave ways with one node, or with dangling node references) and *crashes* (``shapely EmptyPartError``
in ``_build_relation_geometry``) on a multipolygon relation one of whose member ways has missing nodes
(``West-Oakland_2017-10-10.osm.bz2`` does). The scan names each such element in a WARNING and the osmnx
reader hands osmnx a copy without the broken relations. osmnx itself decompresses by file suffix only
(``.gz`` / ``.bz2``); a compressed file with another name is given to it decompressed.

Heights: ``height`` (``"12"``, ``"12.5 m"``, ``"40 ft"``, ``"12'6\\""``), else ``building:levels`` ×
``MapConfig.level_height_m``, else ``MapConfig.default_height_m``.
"""

from __future__ import annotations

import logging
import re
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import shapely

from ..config.core import MapConfig
from ..errors import MapFormatError
from .source import SourceMap, polygonal

log = logging.getLogger(__name__)

#: OSM ``highway`` values a car drives on (the simulator's trajectories follow them)
DRIVABLE_HIGHWAYS = frozenset({
    "motorway", "motorway_link", "trunk", "trunk_link", "primary", "primary_link", "secondary",
    "secondary_link", "tertiary", "tertiary_link", "residential", "living_street", "service", "unclassified",
})

# relation types osmnx builds polygons for (osmnx.features._RELATION_TYPES)
_AREA_RELATION_TYPES = frozenset({"multipolygon", "boundary"})

#: libosmium format string per detected compression (osmium guesses from the suffix otherwise)
_OSMIUM_XML_FORMAT = {None: "osm", "gzip": "osm.gz", "bz2": "osm.bz2"}

_NUMBER = r"[0-9]+(?:[.,][0-9]+)?"
_LENGTH_RE = re.compile(rf"^\s*(?P<v>{_NUMBER})\s*(?P<u>m|meters?|metres?|ft|feet|')?\s*$", re.IGNORECASE)
_FEET_INCHES_RE = re.compile(r"^\s*(?P<ft>[0-9]+)\s*'\s*(?P<in>[0-9]+(?:\.[0-9]+)?)\s*(?:\"|'')\s*$")
_FOOT_M = 0.3048


def parse_length_m(text: str | None) -> float | None:
    """An OSM length tag in metres: ``"12"``, ``"12.5"``, ``"12,5 m"``, ``"40 ft"``, ``"40'"``, ``"12'6\\""``.

    Returns None for a missing or unparsable value.
    """
    if text is None:
        return None
    text = str(text).strip()
    m = _LENGTH_RE.match(text)
    if m:
        value = float(m["v"].replace(",", "."))
        unit = (m["u"] or "m").lower()
        return value * _FOOT_M if unit in ("ft", "feet", "'") else value
    m = _FEET_INCHES_RE.match(text)
    if m:
        return (float(m["ft"]) + float(m["in"]) / 12.0) * _FOOT_M
    return None


def building_height_m(bid: str, height: str | None, levels: str | None, config: MapConfig,
                      source: SourceMap) -> float:
    """Height of an OSM building (m): ``height``, else ``building:levels`` × level height, else default.

    A value that is present but unparsable is reported as a WARNING naming ``bid`` and the next rule is used.
    """
    if height is not None:
        h = parse_length_m(height)
        if h is not None and h > 0:
            return h
        source.warn(f"{bid}: height={height!r} is not a positive length; using building:levels or default")
    if levels is not None:
        try:
            n = float(str(levels).replace(",", "."))
        except ValueError:
            n = -1.0
        if n > 0 and np.isfinite(n):
            return n * config.level_height_m
        source.warn(f"{bid}: building:levels={levels!r} is not a positive number; using the default height")
    return config.default_height_m


def _present(value) -> str | None:
    """A tag value from a GeoDataFrame cell (NaN → None)."""
    if value is None or (isinstance(value, float) and np.isnan(value)):
        return None
    return str(value)


def way_problem(n_nodes: int, closed: bool, n_missing: int) -> str | None:
    """Why a building way cannot be a footprint, or None when it can."""
    if n_missing:
        which = (f"none of its {n_nodes} nodes is in the file" if n_missing == n_nodes
                 else f"{n_missing} of its {n_nodes} nodes are not in the file")
        return f"{which} (cut by the extract boundary)"
    if not closed:
        return f"it is not closed ({n_nodes} nodes; cut by the extract boundary)"
    if n_nodes < 4:
        return f"it has only {n_nodes} nodes (cut by the extract boundary)"
    return None


@dataclass
class OsmScan:
    """What one pyosmium pass over an OSM file found (see :func:`scan`)."""

    building_ways: list[int] = field(default_factory=list)  # ids of ways tagged building (not "no")
    way_problems: dict[int, str] = field(default_factory=dict)  # building ways that cannot be footprints
    building_relations: list[int] = field(default_factory=list)  # multipolygon relations tagged building
    broken_relations: dict[int, str] = field(default_factory=dict)  # any area relation with missing parts
    # area relations with a member way that has missing nodes: osmnx 2.1 crashes on them (EmptyPartError)
    osmnx_crashers: set[int] = field(default_factory=set)
    tags: dict[str, tuple[str | None, str | None]] = field(default_factory=dict)  # id → (height, levels)
    area_wkb: dict[str, str] = field(default_factory=dict)  # id → hex WKB (lon, lat) when areas were built
    # building ways as hex WKB linestrings (lon, lat): the footprint where libosmium made no area (a
    # self-intersecting ring), repaired with make_valid like osmnx does
    way_rings: dict[str, str] = field(default_factory=dict)
    street_wkb: list[str] = field(default_factory=list)  # complete drivable ways, hex WKB (lon, lat)
    streets: list[np.ndarray] = field(default_factory=list)  # runs of incomplete ones, (K, 2) lon, lat


def _is_building(tags) -> bool:
    v = tags.get("building")
    return v is not None and v != "no"


def _line_parts(way) -> list[np.ndarray]:
    """A way's node locations as (K, 2) lon/lat runs, split where a node is missing from the file."""
    locs = np.array([(n.lon, n.lat) if n.location.valid() else (np.nan, np.nan) for n in way.nodes])
    if len(locs) == 0:
        return []
    ok = np.isfinite(locs[:, 0])
    # split at missing nodes: run boundaries where validity changes
    edges = np.flatnonzero(np.diff(ok.astype(np.int8))) + 1
    return [run for run in np.split(locs, edges) if np.isfinite(run[0, 0]) and len(run) >= 2]


def scan(path: Path, compression: str | None, *, pbf: bool, areas: bool) -> OsmScan:
    """One pyosmium pass: check building ways and area relations, collect drivable streets.

    With ``areas`` the building footprints are assembled by libosmium's multipolygon assembler and kept as
    WKB (lon, lat). Raises :class:`MapFormatError` naming the file and line for malformed XML.
    """
    import osmium

    fmt = "pbf" if pbf else _OSMIUM_XML_FORMAT[compression]
    file = osmium.io.File(str(path), fmt)
    proc = osmium.FileProcessor(file)
    proc = proc.with_areas(osmium.filter.KeyFilter("building")) if areas else proc.with_locations()
    wanted = osmium.osm.WAY | osmium.osm.RELATION | osmium.osm.AREA
    proc = proc.with_filter(osmium.filter.EntityFilter(wanted))
    wkb = osmium.geom.WKBFactory()
    out = OsmScan()
    incomplete_ways: set[int] = set()
    seen_ways: set[int] = set()
    area_relations: dict[int, list[int]] = {}
    try:
        for obj in proc:
            if obj.is_way():
                seen_ways.add(obj.id)
                nodes = obj.nodes
                line, n_missing = None, 0
                try:  # libosmium builds the line in C++ and tells whether a node is missing
                    line = wkb.create_linestring(obj, osmium.geom.ALL)
                except (osmium.InvalidLocationError, RuntimeError):  # missing nodes, or fewer than two
                    n_missing = sum(1 for n in nodes if not n.location.valid())
                if n_missing:
                    incomplete_ways.add(obj.id)
                tags = obj.tags
                if _is_building(tags):
                    out.building_ways.append(obj.id)
                    problem = way_problem(len(nodes), obj.is_closed(), n_missing)
                    if problem:
                        out.way_problems[obj.id] = problem
                    elif areas and line is not None:
                        out.way_rings[f"way/{obj.id}"] = line
                    out.tags[f"way/{obj.id}"] = (tags.get("height"), tags.get("building:levels"))
                if tags.get("highway") in DRIVABLE_HIGHWAYS:
                    if n_missing:
                        out.streets.extend(_line_parts(obj))
                    elif line is not None:
                        out.street_wkb.append(line)
            elif obj.is_relation():
                tags = obj.tags
                if tags.get("type") in _AREA_RELATION_TYPES:
                    area_relations[obj.id] = [m.ref for m in obj.members if m.type == "w"]
                    if _is_building(tags) and tags.get("type") == "multipolygon":
                        out.building_relations.append(obj.id)
                        out.tags[f"relation/{obj.id}"] = (tags.get("height"), tags.get("building:levels"))
            elif obj.is_area() and _is_building(obj.tags):
                key = f"{'way' if obj.from_way() else 'relation'}/{obj.orig_id()}"
                try:
                    out.area_wkb[key] = wkb.create_multipolygon(obj)
                except RuntimeError as exc:  # libosmium could not build the rings
                    log.debug("%s: no multipolygon (%s)", key, exc)
    except RuntimeError as exc:
        msg = " ".join(str(exc).split())
        kind = "PBF" if pbf else "XML"
        if "XML" in msg:
            raise MapFormatError(f"{path}: malformed XML ({msg})") from exc
        if "out of order" in msg:
            raise MapFormatError(f"{path}: OSM data not sorted by type and id ({msg}); libosmium needs "
                                 "sorted input: run `osmium sort` on it") from exc
        raise MapFormatError(f"{path}: cannot read the OSM {kind} data ({msg})") from exc
    for rid, members in area_relations.items():
        missing = [w for w in members if w not in seen_ways]
        broken = [w for w in members if w in incomplete_ways]
        if broken:
            out.osmnx_crashers.add(rid)
        if missing:
            out.broken_relations[rid] = f"member way {missing[0]} is not in the file"
        elif broken:
            out.broken_relations[rid] = f"member way {broken[0]} has nodes that are not in the file"
        elif not members:
            out.broken_relations[rid] = "it has no member ways"
    return out


def _warn_skipped(sc: OsmScan, source: SourceMap) -> set[str]:
    """WARNING for every building element the scan found broken; returns their ids (``way/…``)."""
    skipped: set[str] = set()
    for wid, problem in sc.way_problems.items():
        source.warn(f"way {wid} (building): {problem}; skipped")
        skipped.add(f"way/{wid}")
    for rid in sc.building_relations:
        if rid in sc.broken_relations:
            source.warn(f"relation {rid} (building): {sc.broken_relations[rid]} "
                        "(cut by the extract boundary); skipped")
            skipped.add(f"relation/{rid}")
    return skipped


def _add_streets(sc: OsmScan, source: SourceMap) -> None:
    if sc.street_wkb:
        coords, which = shapely.get_coordinates(shapely.from_wkb(sc.street_wkb), return_index=True)
        source.streets.extend(np.split(coords, np.flatnonzero(np.diff(which)) + 1))
    source.streets.extend(s for s in sc.streets if len(s) >= 2)


def read_osm_xml(path: Path, compression: str | None, *, crs: str | None, config: MapConfig) -> SourceMap:
    """Read OSM XML (plain, gzip or bz2, detected from the contents) with osmnx ``features_from_xml``: the
    independent reference the registered pyosmium reader is tested against (not registered: 4× slower).

    Parameters
    ----------
    path
        The file.
    compression
        ``None``, ``"gzip"`` or ``"bz2"`` as detected from the magic bytes.
    crs
        Ignored: OSM is always WGS84 (a different value is reported as a WARNING).
    config
        Height rules (``level_height_m``, ``default_height_m``).

    Returns
    -------
    SourceMap
        Footprints in WGS84 (lon, lat), ``format="osm"``.
    """
    import osmnx
    from osmnx._errors import InsufficientResponseError

    source = SourceMap(format="osm", source_crs="EPSG:4326")
    _check_crs_arg(crs, source)
    sc = scan(path, compression, pbf=False, areas=False)
    skipped = _warn_skipped(sc, source)
    _add_streets(sc, source)

    with tempfile.TemporaryDirectory(prefix="hybridloc-osm-") as tmp:
        # osmnx decompresses by suffix (case-sensitive ".gz" / ".bz2"); the contents decide here
        osmnx_guess = {".gz": "gzip", ".bz2": "bz2"}.get(path.suffix)
        needs_copy = bool(sc.osmnx_crashers) or osmnx_guess != compression
        xml_path = _osmnx_input(path, compression, sc, Path(tmp)) if needs_copy else path
        try:
            gdf = osmnx.features_from_xml(xml_path, tags={"building": True})
        except InsufficientResponseError:
            gdf = None
        except Exception as exc:  # noqa: BLE001 - osmnx/expat raise assorted types for one cause
            raise MapFormatError(f"{path}: osmnx could not read the OSM XML "
                                 f"({type(exc).__name__}: {exc})") from exc

    found: set[str] = set()
    if gdf is not None and "building" in gdf.columns:
        heights = gdf["height"] if "height" in gdf.columns else [None] * len(gdf)
        levels = gdf["building:levels"] if "building:levels" in gdf.columns else [None] * len(gdf)
        for (element, oid), building, geom, h, lv in zip(gdf.index, gdf["building"], gdf.geometry, heights,
                                                         levels, strict=True):
            if element not in ("way", "relation") or _present(building) in (None, "no"):
                continue
            bid = f"{element}/{oid}"
            if bid in skipped:
                continue
            found.add(bid)
            fp = polygonal(geom)
            if fp is None:
                source.warn(f"{element} {oid} (building): its outline encloses no area "
                            f"({geom.geom_type}); skipped")
                continue
            source.add_building(bid, fp, building_height_m(bid, _present(h), _present(lv), config, source))
    _warn_unassembled(sc, skipped | found, source)
    source.sort_osm()
    return source


def _warn_unassembled(sc: OsmScan, handled: set[str], source: SourceMap) -> None:
    """WARNING for valid-looking building elements that still produced no footprint."""
    for rid in sc.building_relations:
        if f"relation/{rid}" not in handled:
            source.warn(f"relation {rid} (building): its member ways do not form closed rings; skipped")
    for wid in sc.building_ways:
        if f"way/{wid}" not in handled:
            source.warn(f"way {wid} (building): no polygon could be built from its nodes; skipped")


def _osmnx_input(path: Path, compression: str | None, sc: OsmScan, tmp: Path) -> Path:
    """A plain OSM XML copy for osmnx: decompressed, without the relations osmnx would crash on."""
    import osmium

    out = tmp / "map.osm"
    drop = sc.osmnx_crashers
    if drop:
        log.debug("%s: leaving %d relations with incomplete member ways out of the osmnx input",
                  path, len(drop))
    with osmium.SimpleWriter(str(out)) as writer:
        for obj in osmium.FileProcessor(osmium.io.File(str(path), _OSMIUM_XML_FORMAT[compression])):
            if obj.is_relation() and obj.id in drop:
                continue
            writer.add(obj)
    return out


def read_osm_pbf(path: Path, compression: str | None, *, crs: str | None, config: MapConfig,
                 pbf: bool = True) -> SourceMap:
    """Read OSM PBF (or, with ``pbf=False``, OSM XML) with pyosmium; multipolygons by libosmium's assembler.

    Same buildings, ids, heights and streets as :func:`read_osm_xml` (tested on the aguascalientes .bz2 /
    .pbf pair and on every XML file against osmnx). Returns footprints in WGS84 (lon, lat).
    """
    source = SourceMap(format="osm-pbf" if pbf else "osm", source_crs="EPSG:4326")
    _check_crs_arg(crs, source)
    if pbf and compression is not None:
        raise MapFormatError(f"{path}: a {compression}-compressed PBF file is not an OSM format; "
                             "expected a plain .osm.pbf")
    sc = scan(path, compression, pbf=pbf, areas=True)
    skipped = _warn_skipped(sc, source)
    _add_streets(sc, source)
    candidates = (*(f"way/{w}" for w in sc.building_ways), *(f"relation/{r}" for r in sc.building_relations))
    keys = [k for k in candidates
            if k not in skipped and (k in sc.area_wkb or k in sc.way_rings)]
    geoms = shapely.from_wkb([sc.area_wkb[k] for k in keys if k in sc.area_wkb]) if keys else []
    geoms = iter(geoms)
    # libosmium builds no area from a self-intersecting way; like osmnx, take the ring and make it valid
    geoms = [next(geoms) if k in sc.area_wkb else shapely.Polygon(shapely.get_coordinates(
        shapely.from_wkb(sc.way_rings[k]))) for k in keys]
    for bid, fp in zip(keys, _footprints(geoms), strict=True):
        if fp is None:
            source.warn(f"{bid.replace('/', ' ')} (building): its outline encloses no area; skipped")
            continue
        h, lv = sc.tags.get(bid, (None, None))
        source.add_building(bid, fp, building_height_m(bid, h, lv, config, source))
    _warn_unassembled(sc, skipped | set(keys), source)
    source.sort_osm()
    return source


def _footprints(geoms: list) -> list:
    """:func:`~.source.polygonal` of each geometry, the common case vectorised: libosmium hands every
    footprint over as a MultiPolygon, and a valid one with a single part of positive area is that part (what
    ``polygonal`` returns for it); only the others (several parts, invalid rings) go through ``polygonal``."""
    if not geoms:
        return []
    arr = np.empty(len(geoms), dtype=object)
    arr[:] = geoms
    single = (shapely.get_num_geometries(arr) == 1) & shapely.is_valid(arr)
    first = shapely.get_geometry(arr, 0)
    single &= (shapely.get_type_id(first) == shapely.GeometryType.POLYGON) & (shapely.area(first) > 0)
    return [f if ok else polygonal(g) for g, f, ok in zip(arr, first, single, strict=True)]


def read_osm_xml_pyosmium(path: Path, compression: str | None, *, crs: str | None,
                          config: MapConfig) -> SourceMap:
    """OSM XML through pyosmium (the registered XML reader; ≈ 4× faster than :func:`read_osm_xml` with osmnx on
    15 000 buildings, same result)."""
    return read_osm_pbf(path, compression, crs=crs, config=config, pbf=False)


def _check_crs_arg(crs: str | None, source: SourceMap) -> None:
    if crs is None:
        return
    from pyproj import CRS

    try:
        same = CRS.from_user_input(crs).equals(CRS.from_epsg(4326), ignore_axis_order=True)
    except Exception:  # noqa: BLE001 - any unparsable value simply differs
        same = False
    if not same:
        source.warn(f"map CRS {crs!r} ignored: OSM coordinates are always WGS84 (EPSG:4326)")
