"""Files of a scenario directory: the KITTI raw drive (calibration, Velodyne sweeps, OXTS, timestamps), the
published map (OSM XML or the input CityGML with each building's coordinates transformed), truth.csv.

The KITTI layout is what ``pykitti.raw`` reads: ``YYYY_MM_DD/calib_{imu_to_velo,velo_to_cam,cam_to_cam}.txt``,
``YYYY_MM_DD/YYYY_MM_DD_drive_NNNN_sync/velodyne_points/{data/NNNNNNNNNN.bin, timestamps*.txt}`` and
``…/oxts/{data/NNNNNNNNNN.txt (30 fields), timestamps.txt, dataformat.txt}``. No camera images are simulated;
the camera calibration (KITTI's 2011_09_26 values) is there because pykitti.raw requires the file.
"""

from __future__ import annotations

import datetime as dt
from pathlib import Path

import numpy as np
import pandas as pd
import shapely
from lxml import etree

from ..maps.projection import to_wgs84, transform
from ..types import Building

OXTS_DATAFORMAT = """lat:   latitude of the oxts-unit (deg)
lon:   longitude of the oxts-unit (deg)
alt:   altitude of the oxts-unit (m)
roll:  roll angle (rad),  0 = level, positive = left side up (-pi..pi)
pitch: pitch angle (rad), 0 = level, positive = front down (-pi/2..pi/2)
yaw:   heading (rad),     0 = east,  positive = counter clockwise (-pi..pi)
vn:    velocity towards north (m/s)
ve:    velocity towards east (m/s)
vf:    forward velocity, i.e. parallel to earth-surface (m/s)
vl:    leftward velocity, i.e. parallel to earth-surface (m/s)
vu:    upward velocity, i.e. perpendicular to earth-surface (m/s)
ax:    acceleration in x, i.e. in direction of vehicle front (m/s^2)
ay:    acceleration in y, i.e. in direction of vehicle left (m/s^2)
az:    acceleration in z, i.e. in direction of vehicle top (m/s^2)
af:    forward acceleration (m/s^2)
al:    leftward acceleration (m/s^2)
au:    upward acceleration (m/s^2)
wx:    angular rate around x (rad/s)
wy:    angular rate around y (rad/s)
wz:    angular rate around z (rad/s)
wf:    angular rate around forward axis (rad/s)
wl:    angular rate around leftward axis (rad/s)
wu:    angular rate around upward axis (rad/s)
pos_accuracy:  velocity accuracy (north/east in m)
vel_accuracy:  velocity accuracy (north/east in m/s)
navstat:       navigation status (see navstat_to_string)
numsats:       number of satellites tracked by primary GPS receiver
posmode:       position mode of primary GPS receiver (see gps_mode_to_string)
velmode:       velocity mode of primary GPS receiver (see gps_mode_to_string)
orimode:       orientation mode of primary GPS receiver (see gps_mode_to_string)
"""

# KITTI 2011_09_26 camera calibration (rectified projections; identity rectifying rotations)
_F, _CX, _CY = 7.215377e02, 6.095593e02, 1.728540e02
_P_RECT = {
    "00": (0.0, 0.0, 0.0),
    "01": (-3.875744e02, 0.0, 0.0),
    "02": (4.485728e01, 2.163791e-01, 2.745884e-03),
    "03": (-3.395242e02, 2.199936e00, 2.729905e-03),
}


def _cam_to_cam() -> str:
    lines = ["calib_time: 09-Jan-2012 13:57:47", "corner_dist: 9.950000e-02"]
    for cam, (tx, ty, tz) in _P_RECT.items():
        P = np.array([[_F, 0.0, _CX, tx], [0.0, _F, _CY, ty], [0.0, 0.0, 1.0, tz]])
        lines += [
            f"S_rect_{cam}: 1.242000e+03 3.750000e+02",
            f"R_rect_{cam}: {_fmt(np.eye(3))}",
            f"P_rect_{cam}: {_fmt(P)}",
        ]
    return "\n".join(lines) + "\n"


# Velodyne → unrectified cam0 (x right, y down, z forward), KITTI-like
_VELO_TO_CAM_R = np.array(
    [
        [7.533745e-03, -9.999714e-01, -6.166020e-04],
        [1.480249e-02, 7.280733e-04, -9.998902e-01],
        [9.998621e-01, 7.523790e-03, 1.480755e-02],
    ]
)
_VELO_TO_CAM_T = np.array([-4.069766e-03, -7.631618e-02, -2.717806e-01])


def _fmt(v) -> str:
    return " ".join(f"{x:.9e}" for x in np.ravel(v))


def write_calibration(date_dir: Path, T_velo_imu: np.ndarray) -> None:
    """``calib_imu_to_velo.txt`` (R, T of ``T_velo_imu``: p_velo = R p_imu + T), ``calib_velo_to_cam.txt``
    and ``calib_cam_to_cam.txt``."""
    date_dir.mkdir(parents=True, exist_ok=True)
    stamp = "calib_time: 25-May-2012 16:47:16\n"
    (date_dir / "calib_imu_to_velo.txt").write_text(
        f"{stamp}R: {_fmt(T_velo_imu[:3, :3])}\nT: {_fmt(T_velo_imu[:3, 3])}\n"
    )
    (date_dir / "calib_velo_to_cam.txt").write_text(
        f"calib_time: 15-Mar-2012 11:37:16\nR: {_fmt(_VELO_TO_CAM_R)}\nT: {_fmt(_VELO_TO_CAM_T)}\n"
        "delta_f: 0.000000e+00 0.000000e+00\ndelta_c: 0.000000e+00 0.000000e+00\n"
    )
    (date_dir / "calib_cam_to_cam.txt").write_text(_cam_to_cam())


def kitti_timestamps(start: dt.datetime, t: np.ndarray) -> list[str]:
    """KITTI timestamp lines (``YYYY-MM-DD HH:MM:SS.fffffffff``, nanoseconds) for times ``t`` (s) after
    ``start``."""
    ns = np.round(np.asarray(t) * 1e9).astype(np.int64)
    out = []
    base = start.replace(microsecond=0)
    base_ns = start.microsecond * 1000
    for n in ns:  # one line per frame
        tot = base_ns + int(n)
        sec, frac = divmod(tot, 1_000_000_000)
        out.append(f"{(base + dt.timedelta(seconds=sec)).strftime('%Y-%m-%d %H:%M:%S')}.{frac:09d}")
    return out


def write_lines(path: Path, lines: list[str]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("".join(line + "\n" for line in lines))


def write_velodyne(path: Path, points: np.ndarray, intensity: np.ndarray) -> None:
    """A KITTI ``.bin`` sweep: (N, 4) float32 x, y, z (m, sensor frame), reflectance."""
    arr = np.column_stack([points, intensity]).astype(np.float32)
    arr.tofile(path)


def write_labels(path: Path, labels: np.ndarray, primitive: np.ndarray) -> None:
    """Per-point uint32 labels, SemanticKITTI-like ``.label``: the class (and bit 15 = outlier) in the low 16
    bits, the instance in the high 16 bits = index of the world primitive hit + 1 (0 for moving vehicles,
    0xFFFF for an index beyond 65533)."""
    inst = np.where(primitive >= 0, np.minimum(primitive + 1, 0xFFFF), 0).astype(np.uint32)
    words = (inst << np.uint32(16)) | (np.asarray(labels, dtype=np.uint32) & np.uint32(0xFFFF))
    words.astype(np.uint32).tofile(path)


def read_labels(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """(class with outlier bit (N,), primitive index (N,), −1 where none / moving) of a ``.label`` file."""
    w = np.fromfile(path, dtype=np.uint32)
    return (w & 0xFFFF).astype(np.int64), (w >> 16).astype(np.int64) - 1


def oxts_line(values: np.ndarray) -> str:
    """One OXTS packet line: 25 floats and 5 integers (KITTI's field order, dataformat.txt)."""
    floats = " ".join(repr(float(v)) if i >= 2 else f"{v:.12f}" for i, v in enumerate(values[:25]))
    ints = " ".join(str(int(v)) for v in values[25:])
    return f"{floats} {ints}"


def write_truth(path: Path, frames, t, x, y, yaw, lat, lon, alt) -> None:
    """truth.csv: ``frame,timestamp_s,easting_m,northing_m,yaw_rad,lat,lon,alt_m`` (LiDAR pose)."""
    df = pd.DataFrame(
        {
            "frame": np.asarray(frames, dtype=np.int64),
            "timestamp_s": t,
            "easting_m": x,
            "northing_m": y,
            "yaw_rad": yaw,
            "lat": lat,
            "lon": lon,
            "alt_m": alt,
        }
    )
    df.to_csv(path, index=False, lineterminator="\n", float_format="%.15g")


# ---------------------------------------------------------------------------------------------------- OSM XML
def write_osm(path: Path, buildings: tuple[Building, ...], streets, crs: str) -> Path:
    """Write buildings (map frame) and street centre lines as OSM XML with WGS84 nodes.

    Simple footprints become closed ways tagged ``building=yes`` and ``height``; footprints with holes or
    several parts become ``type=multipolygon`` relations with outer / inner member ways. Streets are ways
    tagged ``highway=residential``. Coordinates carry 9 decimals (≈ 0.1 mm; readers that quantise to OSM's
    1e-7° add up to 6 mm).
    """
    root = etree.Element("osm", version="0.6", generator="hybridloc simulate")
    node_els, way_els, rel_els = [], [], []
    nid = [0]
    wid = [0]

    def add_nodes(xy: np.ndarray) -> list[int]:
        lat, lon = to_wgs84(crs, xy[:, 0], xy[:, 1])
        ids = []
        for la, lo in zip(np.atleast_1d(lat), np.atleast_1d(lon), strict=True):
            nid[0] += 1
            node_els.append(
                etree.Element("node", id=str(nid[0]), version="1", lat=f"{la:.9f}", lon=f"{lo:.9f}")
            )
            ids.append(nid[0])
        return ids

    def add_way(refs: list[int], tags: dict[str, str]) -> int:
        wid[0] += 1
        w = etree.Element("way", id=str(wid[0]), version="1")
        for r in refs:
            etree.SubElement(w, "nd", ref=str(r))
        for k, v in tags.items():
            etree.SubElement(w, "tag", k=k, v=v)
        way_els.append(w)
        return wid[0]

    all_xy = []
    rid = 0
    for b in buildings:
        tags = {"building": "yes"}
        if b.height_m is not None:
            tags["height"] = f"{b.height_m:.2f}"
        tags["ref:hybridloc"] = str(b.id)
        parts = [p for p in shapely.get_parts(b.footprint) if p.geom_type == "Polygon"]
        for p in parts:
            all_xy.append(np.asarray(p.exterior.coords))
        if len(parts) == 1 and not parts[0].interiors:
            ring = np.asarray(parts[0].exterior.coords)[:-1]
            ids = add_nodes(ring)
            add_way(ids + ids[:1], tags)
            continue
        members = []
        for p in parts:
            for role, ring in [("outer", p.exterior), *[("inner", r) for r in p.interiors]]:
                c = np.asarray(ring.coords)[:-1]
                ids = add_nodes(c)
                members.append((role, add_way(ids + ids[:1], {})))
        rid += 1
        rel = etree.Element("relation", id=str(rid), version="1")
        for role, w in members:
            etree.SubElement(rel, "member", type="way", ref=str(w), role=role)
        for k, v in {"type": "multipolygon", **tags}.items():
            etree.SubElement(rel, "tag", k=k, v=v)
        rel_els.append(rel)
    for k, s in enumerate(streets):
        s = np.asarray(s)
        if len(s) < 2:
            continue
        all_xy.append(s)
        add_way(add_nodes(s), {"highway": "residential", "name": f"Street {k + 1}"})
    xy = np.concatenate(all_xy) if all_xy else np.zeros((1, 2))
    lat, lon = to_wgs84(crs, xy[:, 0], xy[:, 1])
    etree.SubElement(
        root,
        "bounds",
        minlat=f"{np.min(lat):.9f}",
        minlon=f"{np.min(lon):.9f}",
        maxlat=f"{np.max(lat):.9f}",
        maxlon=f"{np.max(lon):.9f}",
    )
    for el in node_els + way_els + rel_els:
        root.append(el)
    etree.ElementTree(root).write(str(path), xml_declaration=True, encoding="UTF-8", pretty_print=True)
    return path


# --------------------------------------------------------------------------------------------------- CityGML
_GML_NS = ("http://www.opengis.net/gml", "http://www.opengis.net/gml/3.2")


def write_citygml(src_path: Path, out_path: Path, errors: dict, source_crs: str, map_crs: str) -> Path:
    """Copy the input CityGML with every coordinate of each disturbed building moved by its rigid error.

    ``errors``: building ``gml:id`` → :class:`~hybridloc_cli.simulation.maperror.RigidError` (map frame). Each
    ``gml:posList`` / ``gml:pos`` / ``gml:coordinates`` inside the building is taken to the map frame,
    moved, and taken back to ``source_crs`` (x, y in the file's axis order, always_xy; heights unchanged),
    so the file's format, CRS and everything else stay as they were — except that a file naming no CRS gets
    ``srsName`` = ``source_crs`` on its envelope (the scenario must be readable without ``--map-crs``).
    """
    parser = etree.XMLParser(remove_blank_text=False, huge_tree=True)
    tree = etree.parse(str(src_path), parser)
    geographic = source_crs.upper() in ("EPSG:4326", "EPSG:4979", "EPSG:4258")
    prec = 10 if geographic else 4
    for el in tree.iter():
        if not isinstance(el.tag, str) or etree.QName(el).localname != "Building":
            continue
        bid = el.get("{http://www.opengis.net/gml}id") or el.get("{http://www.opengis.net/gml/3.2}id")
        err = errors.get(bid)
        if err is None:
            continue
        for c in el.iter():
            if not isinstance(c.tag, str):
                continue
            q = etree.QName(c)
            if (
                q.namespace not in _GML_NS
                or q.localname not in ("posList", "pos", "coordinates")
                or not c.text
            ):
                continue
            if q.localname == "coordinates":
                tuples = [t.split(",") for t in c.text.split()]
                vals = np.array(tuples, dtype=float)
            else:
                dim = int(c.get("srsDimension") or _parent_dim(c) or 3)
                vals = np.array(c.text.split(), dtype=float).reshape(-1, dim)
            mx, my = transform(source_crs, map_crs, vals[:, 0], vals[:, 1])
            moved = err.apply(np.column_stack([mx, my]))
            sx, sy = transform(map_crs, source_crs, moved[:, 0], moved[:, 1])
            vals = vals.copy()
            vals[:, 0], vals[:, 1] = sx, sy
            if q.localname == "coordinates":
                c.text = " ".join(",".join(f"{v:.{prec}f}" for v in row) for row in vals)
            else:
                c.text = " ".join(f"{v:.{prec if j < 2 else 4}f}" for row in vals for j, v in enumerate(row))
    root = tree.getroot()
    if not root.xpath("//@*[local-name()='srsName']"):
        # a file that relied on --map-crs names its CRS now, so the scenario needs nothing else
        envs = [e for e in root.iter() if isinstance(e.tag, str) and etree.QName(e).localname == "Envelope"]
        targets = envs[:1] or [
            e
            for e in root.iter()
            if isinstance(e.tag, str)
            and etree.QName(e).localname in ("MultiSurface", "Solid", "CompositeSurface")
        ]
        for e in targets:
            e.set("srsName", source_crs)
    tree.write(str(out_path), xml_declaration=True, encoding="UTF-8")
    return out_path


def _parent_dim(el) -> int | None:
    p = el.getparent()
    while p is not None:
        d = p.get("srsDimension")
        if d:
            return int(d)
        p = p.getparent()
    return None
