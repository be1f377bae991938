"""What a map reader hands to the loader: buildings, surfaces and streets in the file's own CRS.

Readers (:mod:`.osm`, :mod:`.citygml`) only parse; :func:`hybridloc_cli.maps.loader.load_map` projects a
:class:`SourceMap` to the UTM zone of its centre and builds the facades. Keeping the two apart lets every
reader share one batched projection (a single pyproj call for all coordinates of a map).
"""

from __future__ import annotations

import bz2
import gzip
import logging
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import numpy as np
import shapely
from shapely.geometry import MultiPolygon, Polygon

from ..errors import MapFormatError

log = logging.getLogger(__name__)

#: compression name → opener of a binary stream (detected from the magic bytes, never from the suffix)
OPENERS = {
    None: lambda p: open(p, "rb"),  # noqa: SIM115 - closed by the caller's ``with``
    "gzip": lambda p: gzip.open(p, "rb"),
    "bz2": lambda p: bz2.open(p, "rb"),
}


def open_stream(path: Path, compression: str | None) -> IO[bytes]:
    """Open ``path`` for binary reading, decompressing ``gzip`` / ``bz2`` on the fly."""
    return OPENERS[compression](path)


@dataclass
class SourceMap:
    """Buildings of one map file in its source CRS, coordinates x = easting / longitude first.

    Parameters
    ----------
    format
        ``osm``, ``osm-pbf``, ``citygml-1.0``, ``citygml-2.0`` or ``citygml-3.0``.
    source_crs
        Horizontal CRS of every coordinate below (``EPSG:n`` when it has a code, else WKT). Axis order is
        already normalised to (east, north) / (lon, lat) by the reader.
    ids
        One id per building (``way/123``, ``relation/45``, a CityGML ``gml:id``).
    footprints
        One shapely Polygon / MultiPolygon per building, source CRS, holes are courtyards.
    heights_m, ground_z_m
        (N,) building height and ground height (m), NaN where unknown.
    surfaces
        Per building a sequence of ``(kind, vertices)`` with ``vertices`` (K, 3): x, y in the source CRS,
        z in metres (CityGML LoD2 wall / roof / ground / closure polygons; empty for OSM).
    streets
        Street centre lines, each (K, 2) in the source CRS.
    warnings
        One line per skipped or repaired element, already logged as WARNING by the reader.
    """

    format: str
    source_crs: str
    ids: list[str] = field(default_factory=list)
    footprints: list[Any] = field(default_factory=list)
    heights_m: list[float] = field(default_factory=list)
    ground_z_m: list[float] = field(default_factory=list)
    surfaces: list[Sequence[tuple[str, np.ndarray]]] = field(default_factory=list)
    streets: list[np.ndarray] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)

    def add_building(self, bid: str, footprint, height_m: float | None = None,
                     ground_z_m: float | None = None,
                     surfaces: Sequence[tuple[str, np.ndarray]] = ()) -> None:
        self.ids.append(bid)
        self.footprints.append(footprint)
        self.heights_m.append(np.nan if height_m is None else float(height_m))
        self.ground_z_m.append(np.nan if ground_z_m is None else float(ground_z_m))
        self.surfaces.append(tuple(surfaces))

    def sort_osm(self) -> None:
        """Order buildings as ``way/…`` then ``relation/…``, each by numeric id (reader-independent)."""
        def key(i: int) -> tuple[int, int]:
            kind, _, num = self.ids[i].partition("/")
            return (0 if kind == "way" else 1, int(num))

        order = sorted(range(len(self.ids)), key=key)
        for name in ("ids", "footprints", "heights_m", "ground_z_m", "surfaces"):
            values = getattr(self, name)
            setattr(self, name, [values[i] for i in order])

    def warn(self, message: str) -> None:
        """Log ``message`` as a WARNING and keep it for ``BuildingMap.warnings``."""
        log.warning(message)
        self.warnings.append(message)


def polygonal(geom) -> Polygon | MultiPolygon | None:
    """The polygonal part of ``geom`` (valid, non-empty), or None.

    ``make_valid`` may turn a self-intersecting ring into a GeometryCollection of polygons and lines; only
    the polygons are a footprint.
    """
    if geom is None or geom.is_empty:
        return None
    if not geom.is_valid:
        geom = shapely.make_valid(geom)
    parts = [g for g in shapely.get_parts(geom) if g.geom_type in ("Polygon", "MultiPolygon") and g.area > 0]
    if not parts:
        return None
    out = parts[0] if len(parts) == 1 else shapely.union_all(parts)
    return out if out.geom_type in ("Polygon", "MultiPolygon") and not out.is_empty else None


def xml_error(path: Path, exc: Exception) -> MapFormatError:
    """A one-line :class:`MapFormatError` for a malformed XML file, naming the file and line."""
    line = getattr(exc, "lineno", None)
    if line is None:
        line = (getattr(exc, "position", None) or (None,))[0]
    msg = getattr(exc, "msg", None) or str(exc)
    msg = " ".join(str(msg).split())
    where = f" at line {line}" if line else ""
    return MapFormatError(f"{path}: malformed XML{where}: {msg}")


def stream_error(path: Path, compression: str | None, exc: Exception) -> MapFormatError:
    """A one-line :class:`MapFormatError` for a truncated or corrupt compressed stream."""
    what = f"{compression} stream" if compression else "file"
    return MapFormatError(f"{path}: cannot read the {what} ({type(exc).__name__}: {exc})")
