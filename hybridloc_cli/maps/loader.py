"""``load_map``: any supported building map file → :class:`~hybridloc_cli.types.BuildingMap` in UTM.

The format is detected from the contents, never from the file name:

1. compression by magic bytes: gzip ``1f 8b``, bzip2 ``BZh``;
2. OSM PBF: a 4-byte big-endian BlobHeader length followed by the BlobHeader whose type is ``OSMHeader``;
3. XML: the local name of the root element, ``osm`` (OSM XML) or ``CityModel`` (CityGML 1.0 / 2.0 / 3.0).

The reader registered for the format (:data:`READERS`, an explicit dict) parses the file into a
:class:`~.source.SourceMap`; everything is then projected with one pyproj call to the UTM zone of the map's
centre (:func:`~.projection.utm_crs_for`) and the facades are built (:func:`~.facades.build_facades`).
"""

from __future__ import annotations

import logging
import zlib
from collections.abc import Callable
from pathlib import Path

import numpy as np
import shapely

from ..config.core import MapConfig
from ..errors import MapFormatError
from ..types import Building, BuildingMap, Surface3D
from . import citygml, osm
from .facades import build_facades, oriented
from .projection import transform, utm_crs_for
from .source import SourceMap, open_stream, stream_error, xml_error

log = logging.getLogger(__name__)

Reader = Callable[..., SourceMap]

#: detected format → reader ``(path, compression, *, crs, config) -> SourceMap``
READERS: dict[str, Reader] = {
    "osm": osm.read_osm_xml_pyosmium,
    "osm-pbf": osm.read_osm_pbf,
    "citygml": citygml.read_citygml,
}

_EXPECTED = ("expected OSM XML (root <osm>), OSM PBF (OSMHeader block) or CityGML 1.0/2.0/3.0 "
             "(root <CityModel>), optionally gzip- or bzip2-compressed")


def _sniff_compression(head: bytes) -> str | None:
    if head[:2] == b"\x1f\x8b":
        return "gzip"
    if head[:3] == b"BZh":
        return "bz2"
    return None


def _is_pbf(head: bytes) -> bool:
    """An OSM PBF file starts with int32 BlobHeader length, then field 1 (type) = "OSMHeader"."""
    if len(head) < 15:
        return False
    n = int.from_bytes(head[:4], "big")
    return 0 < n < 64 * 1024 and head[4] == 0x0A and head[5] == 9 and head[6:15] == b"OSMHeader"


def _xml_root(path: Path, compression: str | None) -> str:
    """Local name of the root element (reads only the start of the file)."""
    from lxml import etree

    try:
        with open_stream(path, compression) as f:
            for _, el in etree.iterparse(f, events=("start",), huge_tree=True, resolve_entities=False,
                                         no_network=True):
                return etree.QName(el).localname
    except etree.XMLSyntaxError as exc:
        raise xml_error(path, exc) from exc
    except (OSError, EOFError, zlib.error) as exc:
        raise stream_error(path, compression, exc) from exc
    raise MapFormatError(f"{path}: XML without a root element; {_EXPECTED}")


def detect_format(path: str | Path) -> tuple[str, str | None]:
    """``(format, compression)`` of a map file from its contents.

    ``format`` is a key of :data:`READERS` (``osm``, ``osm-pbf``, ``citygml``); ``compression`` is None,
    ``"gzip"`` or ``"bz2"``. Raises :class:`MapFormatError` saying what was looked for.
    """
    path = Path(path)
    if not path.is_file():
        raise MapFormatError(f"{path}: no such map file")
    with open(path, "rb") as f:
        head = f.read(64)
    compression = _sniff_compression(head)
    if compression:
        try:
            with open_stream(path, compression) as f:
                head = f.read(64)
        except (OSError, EOFError, zlib.error) as exc:
            raise stream_error(path, compression, exc) from exc
    if _is_pbf(head):
        return "osm-pbf", compression
    text = head.lstrip(b"\xef\xbb\xbf \t\r\n")
    if not text.startswith(b"<"):
        what = f"{compression}-compressed data" if compression else "this file"
        raise MapFormatError(f"{path}: unknown map format: {what} is neither XML nor OSM PBF; {_EXPECTED}")
    root = _xml_root(path, compression)
    if root == "osm":
        return "osm", compression
    if root == "CityModel":
        return "citygml", compression
    raise MapFormatError(f"{path}: unknown map format: XML root <{root}>; {_EXPECTED}")


def _project(src: SourceMap) -> tuple[str, np.ndarray, list[tuple[Surface3D, ...]], tuple[np.ndarray, ...]]:
    """Footprints, surfaces and streets of ``src`` in the UTM zone of its centre (one pyproj call each)."""
    fps = np.empty(len(src.footprints), dtype=object)
    fps[:] = src.footprints
    xmin, ymin, xmax, ymax = shapely.total_bounds(fps)
    lon, lat = transform(src.source_crs, "EPSG:4326", (xmin + xmax) / 2.0, (ymin + ymax) / 2.0)
    crs = utm_crs_for(float(lon), float(lat))

    def to_map(xy: np.ndarray) -> np.ndarray:
        x, y = transform(src.source_crs, crs, xy[:, 0], xy[:, 1])
        return np.column_stack([x, y])

    fps_map = shapely.transform(fps, to_map)

    counts = [len(v) for surfs in src.surfaces for _, v in surfs]
    surfaces: list[tuple[Surface3D, ...]] = []
    if counts:
        allv = np.concatenate([v for surfs in src.surfaces for _, v in surfs])
        allv = np.column_stack([to_map(allv[:, :2]), allv[:, 2]])
        pieces = iter(np.split(allv, np.cumsum(counts)[:-1]))
        for surfs in src.surfaces:
            surfaces.append(tuple(Surface3D(kind, next(pieces)) for kind, _ in surfs))
    else:
        surfaces = [()] * len(src.footprints)

    streets: tuple[np.ndarray, ...] = ()
    if src.streets:
        lens = [len(s) for s in src.streets]
        allp = to_map(np.concatenate(src.streets))
        streets = tuple(np.split(allp, np.cumsum(lens)[:-1]))
    return crs, fps_map, surfaces, streets


def load_map(path: str | Path, *, crs: str | None = None, config: MapConfig | None = None) -> BuildingMap:
    """Read a building map (OSM XML / PBF, CityGML 1.0–3.0), project it to UTM and build its facades.

    Parameters
    ----------
    path
        The map file; its format and compression are detected from the contents.
    crs
        CRS of a file that names none (CityGML without ``srsName``), e.g. ``"EPSG:31467"``; default
        ``config.crs``. A file's own ``srsName`` wins (a different ``crs`` is reported as a WARNING).
    config
        Facade extraction and map uncertainty (``MapConfig`` defaults when None).

    Returns
    -------
    BuildingMap
        ``crs`` = the UTM zone of the map's centre (``EPSG:326NN`` / ``EPSG:327NN``); buildings with
        footprints (and LoD2 surfaces) in that frame; facades with ``pos_bound_m = config.pos_bound_m`` and
        ``angle_bound_rad = deg2rad(config.angle_bound_deg)``; ``format`` ``osm`` / ``osm-pbf`` /
        ``citygml-1.0|2.0|3.0``; ``warnings`` = every skipped element.

    Raises
    ------
    MapFormatError
        Unknown format, malformed file (with file and line), no CRS, or no buildings.
    """
    config = config or MapConfig()
    path = Path(path)
    kind, compression = detect_format(path)
    src = READERS[kind](path, compression, crs=crs if crs is not None else config.crs, config=config)
    if not src.footprints:
        skipped = f" ({len(src.warnings)} elements skipped, see the warnings)" if src.warnings else ""
        raise MapFormatError(f"{path}: no buildings with a footprint in this {src.format} file{skipped}")

    map_crs, fps, surfaces, streets = _project(src)
    fps = oriented(fps)
    buildings = tuple(
        Building(id=bid, footprint=fp, height_m=None if np.isnan(h) else float(h),
                 ground_z_m=None if np.isnan(z) else float(z), surfaces=surfs)
        for bid, fp, h, z, surfs in zip(src.ids, fps, src.heights_m, src.ground_z_m, surfaces, strict=True)
    )
    facades = build_facades(
        fps,
        merge_angle_rad=float(np.deg2rad(config.merge_angle_deg)),
        merge_tolerance_m=float(config.merge_tolerance_m),
        min_length_m=config.min_facade_length_m,
        shared_tolerance_m=config.shared_wall_tolerance_m,
        pos_bound_m=config.pos_bound_m,
        angle_bound_rad=float(np.deg2rad(config.angle_bound_deg)),
    )
    log.info("%s: %s, %d buildings, %d facades, %s", path, src.format, len(buildings), len(facades), map_crs)
    return BuildingMap(crs=map_crs, source=str(path), format=src.format, buildings=buildings, facades=facades,
                       streets=streets, source_crs=src.source_crs, warnings=tuple(src.warnings))


def map_summary(bmap: BuildingMap) -> dict:
    """JSON-ready summary of a loaded map (``hybridloc map info``; DESIGN §2 keys first).

    ``bounds`` = [min_e, min_n, max_e, max_n] in ``crs`` (m); ``bounds_wgs84`` = [min_lat, min_lon, max_lat,
    max_lon] of the same box's corners; lengths in m; ``warnings`` = number of skipped / repaired elements.
    """
    from pyproj import CRS

    from .projection import to_wgs84

    f = bmap.facades
    bounds = [float(v) for v in bmap.bounds]
    lat, lon = to_wgs84(bmap.crs, np.array(bounds[0::2])[[0, 1, 0, 1]], np.array(bounds[1::2])[[0, 0, 1, 1]])
    heights = np.array([b.height_m for b in bmap.buildings if b.height_m is not None], dtype=float)
    street_len = float(sum(np.hypot(*np.diff(s, axis=0).T).sum() for s in bmap.streets))
    try:
        src_name = CRS.from_user_input(bmap.source_crs).name if bmap.source_crs else None
    except Exception:  # noqa: BLE001 - a name is cosmetic
        src_name = bmap.source_crs
    return {
        "format": bmap.format,
        "crs": bmap.crs,
        "buildings": len(bmap.buildings),
        "facades": len(f),
        "bounds": bounds,
        "source": bmap.source,
        "source_crs": bmap.source_crs,
        "source_crs_name": src_name,
        "bounds_wgs84": [float(lat.min()), float(lon.min()), float(lat.max()), float(lon.max())],
        "facade_length_m": float(f.length.sum()) if len(f) else 0.0,
        "facade_median_length_m": float(np.median(f.length)) if len(f) else 0.0,
        "pos_bound_m": f.pos_bound_m,
        "angle_bound_deg": float(np.rad2deg(f.angle_bound_rad)),
        "buildings_with_surfaces": sum(1 for b in bmap.buildings if b.surfaces),
        "surfaces": sum(len(b.surfaces) for b in bmap.buildings),
        "height_m": {
            "min": float(heights.min()) if len(heights) else None,
            "median": float(np.median(heights)) if len(heights) else None,
            "max": float(heights.max()) if len(heights) else None,
        },
        "streets": len(bmap.streets),
        "street_length_m": street_len,
        "warnings": len(bmap.warnings),
    }
