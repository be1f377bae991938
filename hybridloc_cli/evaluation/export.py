"""Exports of evaluated results: trajectories in TUM and KITTI format, pose sets as GeoJSON (WGS84).

Files go to ``RESULTS_DIR/export/``:

- ``<method>.tum`` (every frame with an estimate) and ``groundtruth.tum`` (every frame with truth): one pose
  a line, ``timestamp tx ty tz qx qy qz qw`` separated by single spaces, a ``#`` header line (TUM RGB-D
  benchmark format, read by evo ``evo_ape tum groundtruth.tum hybrid.tum``, which associates by timestamp);
- ``<method>.kitti`` and ``<method>.gt.kitti``: the first three rows of the 4×4 pose matrix, 12 numbers a
  line, no header and no timestamps (KITTI odometry poses format). KITTI files are matched line by line, so
  both hold exactly the frames where the method has an estimate **and** there is truth;
  ``<method>.kitti.frames`` lists those frame numbers;
- ``<method>.sets.geojson``: a FeatureCollection (RFC 7946: WGS84 lon/lat, exteriors counter-clockwise) with
  one Feature per frame of a method that writes sets: the polygon (null when the frame has none) and the
  properties ``frame``, ``timestamp_s``, ``status``, ``theta_lo_rad``, ``theta_hi_rad``, ``yaw_rad`` and the
  estimate's ``lat`` / ``lon``.

Poses are 2D: z = 0 and the rotation is the yaw about z; positions are absolute in the run's CRS (UTM,
metres), angles grid yaw (counter-clockwise from grid east) as in estimates.csv.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Iterable
from pathlib import Path

import numpy as np
import pandas as pd
import shapely

from ..errors import ConfigError, ResultsError
from ..maps.projection import to_wgs84
from ..results import TRUTH_COLUMNS
from .metrics import Metrics, order_methods

log = logging.getLogger(__name__)

EXPORT_FORMATS = ("tum", "kitti", "geojson")
TRUTH = TRUTH_COLUMNS
EST_TUM = ("timestamp_s", "easting_m", "northing_m", "yaw_rad")


def parse_formats(text: str | Iterable[str]) -> tuple[str, ...]:
    """``"tum,kitti"`` → ("tum", "kitti"); ConfigError naming the unknown format."""
    items = text.split(",") if isinstance(text, str) else list(text)
    names = tuple(dict.fromkeys(s.strip().lower() for s in items if s.strip()))
    bad = [n for n in names if n not in EXPORT_FORMATS]
    if bad or not names:
        raise ConfigError(f"--export {','.join(items)!s}: expected some of {', '.join(EXPORT_FORMATS)}")
    return names


def yaw_quaternions(yaw: np.ndarray) -> np.ndarray:
    """(N, 4) unit quaternions (qx, qy, qz, qw) of rotations by ``yaw`` (rad) about z."""
    h = 0.5 * np.asarray(yaw, dtype=float)
    z = np.zeros_like(h)
    return np.column_stack([z, z, np.sin(h), np.cos(h)])


def write_tum(path: Path, t: np.ndarray, x: np.ndarray, y: np.ndarray, yaw: np.ndarray) -> Path:
    """Write a TUM trajectory: (N,) timestamps (s), positions (m, map frame), grid yaws (rad)."""
    q = yaw_quaternions(yaw)
    data = np.column_stack([t, x, y, np.zeros(len(t)), q])
    np.savetxt(
        path,
        data,
        fmt=["%.6f", "%.6f", "%.6f", "%.6f", "%.9f", "%.9f", "%.9f", "%.9f"],
        header="timestamp tx ty tz qx qy qz qw",
        comments="# ",
    )
    return path


def kitti_rows(x: np.ndarray, y: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """(N, 12) row-major [R | t] of 2D poses (rotation about z, z = 0)."""
    c, s = np.cos(yaw), np.sin(yaw)
    z = np.zeros(len(x))
    o = np.ones(len(x))
    return np.column_stack([c, -s, z, x, s, c, z, y, z, z, o, z])


def write_kitti(path: Path, x: np.ndarray, y: np.ndarray, yaw: np.ndarray) -> Path:
    fmt = ["%.9f", "%.9f", "%.9f", "%.6f"] * 2 + ["%.9f", "%.9f", "%.9f", "%.6f"]
    np.savetxt(path, kitti_rows(x, y, yaw), fmt=fmt)
    return path


def sets_geojson(table: pd.DataFrame, crs: str, method: str) -> dict:
    """A GeoJSON FeatureCollection (WGS84) of one method's per-frame sets (see the module docstring)."""
    geoms = table["geometry"].to_numpy(object)
    present = np.array([g is not None for g in geoms], dtype=bool)
    wgs = np.full(len(geoms), None, dtype=object)
    if present.any():

        def project(coords: np.ndarray) -> np.ndarray:
            lat, lon = to_wgs84(crs, coords[:, 0], coords[:, 1])
            return np.column_stack([lon, lat])

        wgs[present] = shapely.orient_polygons(shapely.transform(geoms[present], project), exterior_cw=False)
    x, y = table["easting_m"].to_numpy(float), table["northing_m"].to_numpy(float)
    lat, lon = to_wgs84(crs, x, y)
    features = []
    for i, row in enumerate(table.itertuples(index=False)):
        props = {
            "frame": int(row.frame),
            "timestamp_s": _f(row.timestamp_s),
            "status": row.status,
            "theta_lo_rad": _f(row.theta_lo_rad),
            "theta_hi_rad": _f(row.theta_hi_rad),
            "yaw_rad": _f(row.yaw_rad),
            "lat": _f(lat[i]),
            "lon": _f(lon[i]),
        }
        if row.message:
            props["message"] = row.message
        geom = shapely.geometry.mapping(wgs[i]) if wgs[i] is not None else None
        features.append({"type": "Feature", "id": int(row.frame), "geometry": geom, "properties": props})
    return {
        "type": "FeatureCollection",
        "name": f"{method} feasible pose sets",
        "source_crs": crs,
        "yaw_convention": f"grid yaw of {crs}, rad, counter-clockwise from grid east",
        "features": features,
    }


def _f(v) -> float | None:
    v = float(v)
    return v if np.isfinite(v) else None


def export_results(metrics: Metrics, formats: Iterable[str], out_dir: Path | None = None) -> list[Path]:
    """Write the requested exports (``tum``, ``kitti``, ``geojson``) of every method; returns the files."""
    formats = parse_formats(formats)
    out_dir = Path(out_dir) if out_dir is not None else metrics.run.results_dir / "export"
    out_dir.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    methods = order_methods(metrics.per_frame)
    if "tum" in formats:
        gt = (
            pd.concat(
                [t.loc[t["has_truth"], ["frame", "timestamp_s", *TRUTH]] for t in metrics.per_frame.values()]
            )
            .drop_duplicates("frame")
            .sort_values("frame")
        )
        gt = gt[np.isfinite(gt["timestamp_s"].to_numpy(float))]
        if len(gt):
            written.append(
                write_tum(
                    out_dir / "groundtruth.tum", *(gt[c].to_numpy(float) for c in ("timestamp_s", *TRUTH))
                )
            )
    for m in methods:
        t = metrics.per_frame[m]
        est = t[t["has_estimate"].to_numpy() & np.isfinite(t["yaw_rad"].to_numpy(float))]
        if "tum" in formats:
            s = est[np.isfinite(est["timestamp_s"].to_numpy(float))]
            if len(s) < len(est):
                log.warning(
                    "%s: %d estimate(s) without a timestamp left out of %s.tum", m, len(est) - len(s), m
                )
            written.append(write_tum(out_dir / f"{m}.tum", *(s[c].to_numpy(float) for c in EST_TUM)))
        if "kitti" in formats:
            s = est[est["has_truth"].to_numpy()]
            written.append(write_kitti(out_dir / f"{m}.kitti", *(s[c].to_numpy(float) for c in EST_TUM[1:])))
            written.append(write_kitti(out_dir / f"{m}.gt.kitti", *(s[c].to_numpy(float) for c in TRUTH)))
            frames = out_dir / f"{m}.kitti.frames"
            frames.write_text("".join(f"{int(f)}\n" for f in s["frame"]))
            written.append(frames)
        if "geojson" in formats and t["has_set"].any():
            if not metrics.run.crs:
                raise ResultsError(
                    f"{metrics.run.results_dir / 'run.json'}: no 'crs'; GeoJSON export needs the map CRS"
                )
            path = out_dir / f"{m}.sets.geojson"
            path.write_text(json.dumps(sets_geojson(t, metrics.run.crs, m), allow_nan=False))
            written.append(path)
    return written
