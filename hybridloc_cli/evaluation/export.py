"""Exports of evaluated results: trajectories in TUM, KITTI and KITTI-devkit format, pose sets as GeoJSON
(WGS84), and the per-frame errors file ``<method>/errors.csv`` that ``eval`` always writes.

Files go to ``RESULTS_DIR/export/`` (DESIGN §3):

- ``<method>.tum`` (every frame with an estimate) and ``groundtruth.tum`` (every frame with truth): one pose
  a line, ``timestamp tx ty tz qx qy qz qw`` separated by single spaces, a ``#`` header line (TUM RGB-D
  benchmark format). Timestamps are estimates.csv's ``timestamp_s`` — POSIX seconds on the dataset's own
  clock (run.json ``"clock"``) — so ``evo_ape tum groundtruth.tum hybrid.tum`` associates them with any
  ground-truth file on that clock, not only with ours;
- ``<method>.kitti.txt`` and ``<method>.gt.kitti.txt``: the first three rows of the 4×4 LiDAR pose (UTM,
  absolute), 12 numbers a line, no header and no timestamps (KITTI odometry poses format). KITTI files are
  matched line by line, so both hold exactly the frames where the method has an estimate **and** there is
  truth (every frame with an estimate when the run has no truth at all); ``<method>.kitti.frames`` lists
  those frame numbers;
- ``<method>.devkit.txt`` and ``<method>.gt.devkit.txt``: the KITTI devkit convention — poses of the left
  grey camera (cam0) relative to its pose at the first written frame, T_cam0(0)⁻¹ · T_cam0(i) with
  T_w_cam0 = T_w_velo · T_cam0_velo⁻¹, 12 numbers a line, the same frames as the ``.kitti.txt`` files. The
  Velodyne → cam0 calibration is the drive's (KITTI raw: ``R_rect_00 · calib_velo_to_cam``; KITTI odometry:
  ``calib.txt`` ``Tr``; scenario: its drive's); other datasets get the nominal axis change (cam0 x right,
  y down, z forward; no offset) with a WARNING;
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

EXPORT_FORMATS = ("tum", "kitti", "kitti-devkit", "geojson")
ERRORS_COLUMNS = ("frame", "timestamp_s", "error_m", "error_x_m", "error_y_m", "yaw_error_deg")
"""Header of ``<method>/errors.csv`` (DESIGN §3)."""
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


# nominal Velodyne → camera axes (KITTI): cam x = −velo y, cam y = −velo z, cam z = velo x
NOMINAL_T_CAM0_VELO = np.array(
    [[0.0, -1.0, 0.0, 0.0], [0.0, 0.0, -1.0, 0.0], [1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]]
)


def planar_matrices(x: np.ndarray, y: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """(N, 4, 4) homogeneous transforms of 2D poses (rotation about z, z = 0)."""
    return np.concatenate(
        [kitti_rows(x, y, yaw).reshape(-1, 3, 4), np.tile([[[0.0, 0.0, 0.0, 1.0]]], (len(x), 1, 1))], axis=1
    )


def devkit_rows(x: np.ndarray, y: np.ndarray, yaw: np.ndarray, T_cam0_velo: np.ndarray) -> np.ndarray:
    """(N, 12) KITTI devkit poses of LiDAR poses (map frame): cam0 relative to cam0 at the first row,
    ``T_cam0_velo · T_w_velo(0)⁻¹ · T_w_velo(i) · T_cam0_velo⁻¹``, row-major 3×4.

    The relative LiDAR motion is formed about the first pose before anything is multiplied, so UTM
    magnitudes do not cost precision."""
    T = planar_matrices(np.asarray(x, float) - x[0], np.asarray(y, float) - y[0], yaw)
    rel = np.linalg.inv(T[0]) @ T
    P = T_cam0_velo @ rel @ np.linalg.inv(T_cam0_velo)
    return P[:, :3, :].reshape(len(x), 12)


def write_devkit(path: Path, x, y, yaw, T_cam0_velo: np.ndarray) -> Path:
    np.savetxt(path, devkit_rows(x, y, yaw, T_cam0_velo) if len(x) else np.zeros((0, 12)), fmt="%.9e")
    return path


def velo_to_cam0(run) -> tuple[np.ndarray, str]:
    """(T_cam0_velo (4, 4), where it came from) for a results directory's dataset (module docstring)."""
    import pykitti.utils
    import yaml

    kind = run.meta.get("dataset_kind")
    ds = Path(run.dataset) if run.dataset else None
    drive = None
    if ds is not None and kind == "kitti-raw":
        drive = ds
    elif ds is not None and kind == "scenario":
        try:
            drive = ds / yaml.safe_load((ds / "scenario.yaml").read_text())["drive"]
        except (OSError, KeyError, TypeError, yaml.YAMLError):
            drive = None
    try:
        if drive is not None:
            velo = pykitti.utils.read_calib_file(str(drive.parent / "calib_velo_to_cam.txt"))
            cam = pykitti.utils.read_calib_file(str(drive.parent / "calib_cam_to_cam.txt"))
            T = np.eye(4)
            T[:3, :3] = np.reshape(velo["R"], (3, 3))
            T[:3, 3] = np.reshape(velo["T"], 3)
            R_rect = np.eye(4)
            R_rect[:3, :3] = np.reshape(cam["R_rect_00"], (3, 3))
            return R_rect @ T, str(drive.parent / "calib_velo_to_cam.txt")
        if ds is not None and kind == "kitti-odometry":
            calib = pykitti.utils.read_calib_file(str(ds / "calib.txt"))
            T = np.eye(4)
            T[:3, :] = np.reshape(calib["Tr"], (3, 4))
            return T, str(ds / "calib.txt")
    except (OSError, KeyError, ValueError) as exc:
        log.warning("%s: cannot read the Velodyne → cam0 calibration (%s); using the nominal axes", ds, exc)
        return NOMINAL_T_CAM0_VELO, "nominal"
    log.warning(
        "%s: the dataset (%s) has no Velodyne → cam0 calibration; the devkit export uses the nominal camera axes "
        "(x right, y down, z forward) at the LiDAR origin",
        ds,
        kind,
    )
    return NOMINAL_T_CAM0_VELO, "nominal"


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
    """Write the requested exports (``tum``, ``kitti``, ``kitti-devkit``, ``geojson``) of every method;
    returns the files."""
    formats = parse_formats(formats)
    out_dir = Path(out_dir) if out_dir is not None else metrics.run.results_dir / "export"
    out_dir.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    methods = order_methods(metrics.per_frame)
    if "tum" in formats:
        gt = (
            pd.concat([t.loc[t["has_truth"], ["frame", "timestamp_s", *TRUTH]] for t in metrics.per_frame.values()])
            .drop_duplicates("frame")
            .sort_values("frame")
        )
        gt = gt[np.isfinite(gt["timestamp_s"].to_numpy(float))]
        if len(gt):
            written.append(
                write_tum(out_dir / "groundtruth.tum", *(gt[c].to_numpy(float) for c in ("timestamp_s", *TRUTH)))
            )
    T_cam0_velo = velo_to_cam0(metrics.run)[0] if "kitti-devkit" in formats else None
    for m in methods:
        t = metrics.per_frame[m]
        est = t[t["has_estimate"].to_numpy() & np.isfinite(t["yaw_rad"].to_numpy(float))]
        if "tum" in formats:
            s = est[np.isfinite(est["timestamp_s"].to_numpy(float))]
            if len(s) < len(est):
                log.warning("%s: %d estimate(s) without a timestamp left out of %s.tum", m, len(est) - len(s), m)
            written.append(write_tum(out_dir / f"{m}.tum", *(s[c].to_numpy(float) for c in EST_TUM)))
        # KITTI files are matched line by line: the frames with an estimate and truth (all estimates when
        # the run has no truth)
        paired = est[est["has_truth"].to_numpy()] if t["has_truth"].any() else est
        truth = bool(t["has_truth"].any())
        if "kitti" in formats:
            written.append(write_kitti(out_dir / f"{m}.kitti.txt", *(paired[c].to_numpy(float) for c in EST_TUM[1:])))
            if truth:
                written.append(write_kitti(out_dir / f"{m}.gt.kitti.txt", *(paired[c].to_numpy(float) for c in TRUTH)))
        if "kitti-devkit" in formats and len(paired):
            written.append(
                write_devkit(
                    out_dir / f"{m}.devkit.txt", *(paired[c].to_numpy(float) for c in EST_TUM[1:]), T_cam0_velo
                )
            )
            if truth:
                written.append(
                    write_devkit(
                        out_dir / f"{m}.gt.devkit.txt", *(paired[c].to_numpy(float) for c in TRUTH), T_cam0_velo
                    )
                )
        if "kitti" in formats or "kitti-devkit" in formats:
            frames = out_dir / f"{m}.kitti.frames"
            frames.write_text("".join(f"{int(f)}\n" for f in paired["frame"]))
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


def errors_table(table: pd.DataFrame) -> pd.DataFrame:
    """``errors.csv`` rows of one method's per-frame table (:class:`Metrics` ``per_frame``): the frames with
    truth and an estimate; ``error_m`` the 2D translation error, ``error_x_m`` / ``error_y_m`` estimate −
    truth along easting / northing (m), ``yaw_error_deg`` the wrapped yaw error (deg; empty without a yaw)."""
    rows = table[table["has_truth"].to_numpy() & table["has_estimate"].to_numpy()]
    return pd.DataFrame(
        {
            "frame": rows["frame"].to_numpy(np.int64),
            "timestamp_s": rows["timestamp_s"].to_numpy(float),
            "error_m": rows["err_t_m"].to_numpy(float),
            "error_x_m": rows["err_x_m"].to_numpy(float),
            "error_y_m": rows["err_y_m"].to_numpy(float),
            "yaw_error_deg": np.rad2deg(rows["err_yaw_rad"].to_numpy(float)),
        },
        columns=list(ERRORS_COLUMNS),
    )


def write_errors(metrics: Metrics, results_dir: Path | None = None) -> list[Path]:
    """``<method>/errors.csv`` for every method with truth (DESIGN §3); returns the files written."""
    base = Path(results_dir) if results_dir is not None else metrics.run.results_dir
    written = []
    for m in order_methods(metrics.per_frame):
        t = metrics.per_frame[m]
        if not t["has_truth"].any():
            continue
        path = base / m / "errors.csv"
        path.parent.mkdir(parents=True, exist_ok=True)
        errors_table(t).to_csv(path, index=False, lineterminator="\n")
        written.append(path)
    return written
