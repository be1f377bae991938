"""Indoor landmark maps (fusion paper §5, Fig. 7): QR codes on walls and wall / door corners, in the map
frame of
an occupancy grid.

File formats
------------
YAML (``format: hybridloc-landmarks``)::

    format: hybridloc-landmarks
    frame: local
    qr_codes:
      - {id: QR1, x: 1.20, y: 3.40, normal_deg: -90.0, z: 0.45, size: 0.16}
    corners:
      - {id: C1, x: 1.00, y: 3.50, bisector_deg: 45.0}

CSV (header required): ``kind,id,x_m,y_m,normal_deg,z_m,size_m`` with ``kind`` ∈ ``qr``, ``corner``; for
corners ``normal_deg``
holds the optional bisector (degrees) and the last two columns stay empty.

``normal_deg`` is the direction (degrees, counter-clockwise from map +x) of the wall's normal on the side the
code is printed on, i.e. where a camera must be to see it; ``z`` the height of the code's centre above the
floor
(m), ``size`` its printed edge length (m, the QR symbol including its quiet zone). ``id`` is the text the
QR code
encodes.
"""

from __future__ import annotations

import csv
import io
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np
import yaml

from ..errors import MapFormatError

FORMAT = "hybridloc-landmarks"
CSV_COLUMNS = ("kind", "id", "x_m", "y_m", "normal_deg", "z_m", "size_m")


@dataclass(frozen=True)
class QRLandmark:
    """A QR code on a wall: centre (x, y, z) in the map frame (m), outward wall normal ``normal`` (rad),
    printed edge length ``size_m`` (m). ``id`` is the encoded text."""

    id: str
    x: float
    y: float
    normal: float
    z: float = 0.5
    size_m: float = 0.16


@dataclass(frozen=True)
class CornerLandmark:
    """A wall / door corner at (x, y) in the map frame (m); ``bisector`` (rad, optional): direction of the
    bisector of its free-space side (into the room for a room corner, away from the wall for a protruding
    one), which fixes the heading when the corner is seen by the LiDAR."""

    id: str
    x: float
    y: float
    bisector: float | None = None


@dataclass(frozen=True)
class LandmarkMap:
    """QR codes and corners of one floor, map frame ``frame`` (``"local"``: the occupancy grid's)."""

    qr: tuple[QRLandmark, ...] = ()
    corners: tuple[CornerLandmark, ...] = ()
    frame: str = "local"
    source: str = ""

    def __post_init__(self) -> None:
        ids = [q.id for q in self.qr]
        if len(set(ids)) != len(ids):
            dup = sorted({i for i in ids if ids.count(i) > 1})
            raise ValueError(f"LandmarkMap: duplicate QR ids {dup}")

    @cached_property
    def qr_by_id(self) -> dict[str, QRLandmark]:
        return {q.id: q for q in self.qr}

    @cached_property
    def qr_xy(self) -> np.ndarray:
        """(K, 2) QR centres (m)."""
        return np.array([[q.x, q.y] for q in self.qr], dtype=float).reshape(-1, 2)

    @cached_property
    def corner_xy(self) -> np.ndarray:
        """(C, 2) corner positions (m)."""
        return np.array([[c.x, c.y] for c in self.corners], dtype=float).reshape(-1, 2)

    def nearest_corner(self, xy) -> int | None:
        """Index of the corner nearest to the map-frame point ``xy`` (2,), or None without corners."""
        if len(self.corners) == 0:
            return None
        return int(np.argmin(np.linalg.norm(self.corner_xy - np.asarray(xy, dtype=float), axis=1)))


def _num(value, where: str, name: str, default: float | None = None) -> float:
    if value is None or (isinstance(value, str) and value.strip() == ""):
        if default is None:
            raise MapFormatError(f"{where}: missing {name!r} (expected a number)")
        return default
    try:
        return float(value)
    except (TypeError, ValueError):
        raise MapFormatError(f"{where}: {name} = {value!r}: expected a number") from None


def read_landmarks(path: str | Path) -> LandmarkMap:
    """Read a landmark file (YAML or CSV, chosen from the contents).

    Raises
    ------
    MapFormatError
        Unknown layout, missing or non-numeric fields, duplicate QR ids.
    """
    path = Path(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise MapFormatError(f"{path}: landmark file not found") from None
    first = text.lstrip().split("\n", 1)[0]
    qrs: list[QRLandmark] = []
    corners: list[CornerLandmark] = []
    frame = "local"
    if first.replace(" ", "").startswith("kind,"):
        reader = csv.DictReader(io.StringIO(text))
        missing = [c for c in ("kind", "id", "x_m", "y_m") if c not in (reader.fieldnames or [])]
        if missing:
            raise MapFormatError(f"{path}: CSV header lacks {missing} (expected {','.join(CSV_COLUMNS)})")
        for row_no, row in enumerate(reader, start=2):
            where = f"{path}: line {row_no}"
            kind = (row.get("kind") or "").strip().lower()
            lid = (row.get("id") or "").strip()
            if not lid:
                raise MapFormatError(f"{where}: empty id")
            x, y = _num(row.get("x_m"), where, "x_m"), _num(row.get("y_m"), where, "y_m")
            if kind == "qr":
                qrs.append(
                    QRLandmark(
                        lid,
                        x,
                        y,
                        float(np.deg2rad(_num(row.get("normal_deg"), where, "normal_deg"))),
                        _num(row.get("z_m"), where, "z_m", 0.5),
                        _num(row.get("size_m"), where, "size_m", 0.16),
                    )
                )
            elif kind == "corner":
                bis = row.get("normal_deg")
                bis = (
                    None
                    if bis is None or str(bis).strip() == ""
                    else np.deg2rad(_num(bis, where, "normal_deg"))
                )
                corners.append(CornerLandmark(lid, x, y, None if bis is None else float(bis)))
            else:
                raise MapFormatError(f"{where}: kind {kind!r}: expected 'qr' or 'corner'")
    else:
        try:
            data = yaml.safe_load(text)
        except yaml.YAMLError as exc:
            raise MapFormatError(f"{path}: not valid YAML ({exc})") from None
        if not isinstance(data, dict) or data.get("format") != FORMAT:
            raise MapFormatError(
                f"{path}: expected a YAML mapping with 'format: {FORMAT}' or a CSV with header "
                f"{','.join(CSV_COLUMNS)}"
            )
        frame = str(data.get("frame", "local"))
        for i, q in enumerate(data.get("qr_codes") or []):
            where = f"{path}: qr_codes[{i}]"
            if not isinstance(q, dict) or "id" not in q:
                raise MapFormatError(f"{where}: expected a mapping with id, x, y, normal_deg")
            qrs.append(
                QRLandmark(
                    str(q["id"]),
                    _num(q.get("x"), where, "x"),
                    _num(q.get("y"), where, "y"),
                    float(np.deg2rad(_num(q.get("normal_deg"), where, "normal_deg"))),
                    _num(q.get("z"), where, "z", 0.5),
                    _num(q.get("size"), where, "size", 0.16),
                )
            )
        for i, c in enumerate(data.get("corners") or []):
            where = f"{path}: corners[{i}]"
            if not isinstance(c, dict):
                raise MapFormatError(f"{where}: expected a mapping with id, x, y")
            bis = c.get("bisector_deg")
            corners.append(
                CornerLandmark(
                    str(c.get("id", f"C{i + 1}")),
                    _num(c.get("x"), where, "x"),
                    _num(c.get("y"), where, "y"),
                    None if bis is None else float(np.deg2rad(_num(bis, where, "bisector_deg"))),
                )
            )
    try:
        return LandmarkMap(tuple(qrs), tuple(corners), frame=frame, source=str(path))
    except ValueError as exc:
        raise MapFormatError(f"{path}: {exc}") from None


def write_landmarks(landmarks: LandmarkMap, path: str | Path) -> Path:
    """Write ``landmarks`` as YAML (``.yaml``/``.yml``) or CSV (any other suffix)."""
    path = Path(path)
    if path.suffix in (".yaml", ".yml"):
        data = {
            "format": FORMAT,
            "frame": landmarks.frame,
            "qr_codes": [
                {
                    "id": q.id,
                    "x": round(q.x, 6),
                    "y": round(q.y, 6),
                    "normal_deg": round(float(np.rad2deg(q.normal)), 6),
                    "z": q.z,
                    "size": q.size_m,
                }
                for q in landmarks.qr
            ],
            "corners": [
                {"id": c.id, "x": round(c.x, 6), "y": round(c.y, 6)}
                | ({} if c.bisector is None else {"bisector_deg": round(float(np.rad2deg(c.bisector)), 6)})
                for c in landmarks.corners
            ],
        }
        path.write_text(yaml.safe_dump(data, sort_keys=False))
    else:
        with open(path, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(CSV_COLUMNS)
            for q in landmarks.qr:
                w.writerow(["qr", q.id, q.x, q.y, float(np.rad2deg(q.normal)), q.z, q.size_m])
            for c in landmarks.corners:
                bis = "" if c.bisector is None else float(np.rad2deg(c.bisector))
                w.writerow(["corner", c.id, c.x, c.y, bis, "", ""])
    return path


def load_landmarks(path: str | Path) -> LandmarkMap:
    """The runner's entry point: :func:`read_landmarks`."""
    return read_landmarks(path)


def looks_like_landmarks(path: str | Path) -> bool:
    path = Path(path)
    if not path.is_file():
        return False
    head = path.read_text(errors="replace")[:400]
    return FORMAT in head or head.lstrip().replace(" ", "").startswith("kind,id,")


__all__ = [
    "QRLandmark",
    "CornerLandmark",
    "LandmarkMap",
    "read_landmarks",
    "load_landmarks",
    "write_landmarks",
    "looks_like_landmarks",
]
