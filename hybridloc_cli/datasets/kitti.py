"""KITTI loaders: raw drives (through ``pykitti.raw``) and odometry sequences (``pykitti.odometry`` for the
standard layout, the same files read with the same conventions for a flat sequence directory).

Conventions (DESIGN §4). The pose of a frame is the LiDAR origin in 2D in the map frame ``crs`` (a UTM zone),
yaw = heading of the LiDAR's x axis counter-clockwise from grid east.

- **KITTI raw**: the OXTS (IMU) pose — lat/lon/alt projected with pyproj (not pykitti's Mercator poses),
  attitude R_w_imu = Rz(yaw)·Ry(pitch)·Rx(roll) in the local east-north-up frame — is composed with the
  calibration (``T_imu_velo = T_velo_imu⁻¹``, ``calib_imu_to_velo.txt``): the LiDAR sits at
  p_imu + R_w_imu·t_imu_velo, its x axis is R_w_imu·R_imu_velo·e_x, and its heading (geographic) becomes grid
  yaw with the meridian convergence. Odometry comes from the OXTS velocities ``vf``, ``vl`` (level frame,
  m/s) and ``wu`` (rad/s), trapezoid-averaged between consecutive frames, integrated over Δt as a constant
  twist, and transferred to the LiDAR frame through the lever arm (T_velo_imu ∘ Δ_imu ∘ T_imu_velo in SE(2)).
- **KITTI odometry**: poses are cam0 poses in the cam0 frame of frame 0; the LiDAR pose is pose · Tr (Tr =
  Velodyne → cam0). Poses are taken relative to the LiDAR at frame 0, whose x-y plane is assumed level, and
  georeferenced by an anchor (where the LiDAR is at frame 0 and its geographic heading): the local frame is a
  transverse Mercator projection centred on the anchor (scale 1, true north up), so positions go through
  WGS84 into ``crs`` exactly and headings pick up both projections' convergence. Odometry is *derived*: the
  relative ground-truth pose between consecutive frames plus seeded noise of the odometry motion model
  (α1..α4 = ``dataset.odometry_noise``).

Scans are read lazily, one ``.bin`` per ``dataset[i]``.
"""

from __future__ import annotations

import contextlib
import datetime
import io
import logging
import operator
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.optimize import minimize_scalar
from scipy.spatial.transform import Rotation

from ..errors import ConfigError, DatasetError, PriorError
from ..geometry.se2 import compose, inverse, perturb_odometry, wrap_angle
from ..maps.projection import (
    geographic_heading,
    grid_yaw,
    meridian_convergence,
    scale_factor,
    to_map,
    to_wgs84,
    utm_crs_for,
)
from ..types import Frame, Odometry, Pose2, Prior, Scan
from .base import Dataset, DatasetInfo
from .priors import dataset_priors, frame_range

log = logging.getLogger(__name__)

RAW_DRIVE_RE = re.compile(r"^(\d{4}_\d{2}_\d{2})_drive_(\d{4})_sync$")
RAW_CALIB_FILES = ("calib_imu_to_velo.txt", "calib_velo_to_cam.txt", "calib_cam_to_cam.txt")
OXTS_FIELDS = 30
_POINT_BYTES = 16  # KITTI .bin: x, y, z, reflectance as float32


# ----------------------------------------------------------------------------------------------------
# planar poses from homogeneous transforms (composition etc.: geometry.se2)


def se2_from_matrix(T: np.ndarray) -> np.ndarray:
    """(..., 4, 4) homogeneous transforms → (..., 3) planar poses: translation x, y and the heading of the
    x axis projected onto the x-y plane."""
    T = np.asarray(T, dtype=float)
    return np.stack([T[..., 0, 3], T[..., 1, 3], np.arctan2(T[..., 1, 0], T[..., 0, 0])], axis=-1)


def _homogeneous(T34: np.ndarray) -> np.ndarray:
    T34 = np.asarray(T34, dtype=float)
    out = np.zeros(T34.shape[:-2] + (4, 4))
    out[..., :3, :] = T34
    out[..., 3, 3] = 1.0
    return out


def _rigid_inverse(T: np.ndarray) -> np.ndarray:
    R, t = T[..., :3, :3], T[..., :3, 3]
    Rt = np.swapaxes(R, -1, -2)
    out = np.zeros_like(T)
    out[..., :3, :3] = Rt
    out[..., :3, 3] = -np.einsum("...ij,...j->...i", Rt, t)
    out[..., 3, 3] = 1.0
    return out


# ----------------------------------------------------------------------------------------------------
# scans


def read_velodyne(path: Path, timestamp_s: float) -> Scan:
    """Read one KITTI Velodyne ``.bin`` (N×4 little-endian float32: x, y, z in m, Velodyne frame;
    reflectance).

    Returns a :class:`Scan` with ``points`` (N, 3) float64 (m, x forward, y left, z up) and ``intensity`` (N,)
    float64 reflectance in [0, 1]. A file whose size is not a multiple of 16 bytes raises
    :class:`DatasetError` naming the file and its size.
    """
    import pykitti.utils

    path = Path(path)
    try:
        size = path.stat().st_size
    except FileNotFoundError:
        raise DatasetError(f"{path}: scan file not found") from None
    if size % _POINT_BYTES:
        raise DatasetError(
            f"{path}: {size} bytes is not a multiple of 16 "
            "(KITTI .bin holds N×4 float32: x, y, z, reflectance)"
        )
    data = pykitti.utils.load_velo_scan(str(path))
    return Scan(
        points=data[:, :3].astype(np.float64),
        timestamp_s=float(timestamp_s),
        intensity=data[:, 3].astype(np.float64),
    )


# ----------------------------------------------------------------------------------------------------
# OXTS → LiDAR truth and odometry (KITTI raw)


@dataclass(frozen=True)
class LidarTrack:
    """The LiDAR's pose per frame: ``x``, ``y`` (N,) in the map frame (m), ``yaw`` (N,) grid yaw (rad),
    ``lat``, ``lon`` (N,) WGS84 degrees, ``alt_m`` (N,) (m), ``heading`` (N,) geographic heading (rad,
    0 = true east, CCW)."""

    x: np.ndarray
    y: np.ndarray
    yaw: np.ndarray
    lat: np.ndarray
    lon: np.ndarray
    alt_m: np.ndarray
    heading: np.ndarray

    def __len__(self) -> int:
        return len(self.x)

    def poses(self) -> list[Pose2]:
        return [Pose2(float(a), float(b), float(c)) for a, b, c in zip(self.x, self.y, self.yaw, strict=True)]

    def as_array(self) -> np.ndarray:
        """(N, 3) x, y, yaw."""
        return np.stack([self.x, self.y, self.yaw], axis=1)


def oxts_rotation(roll, pitch, yaw) -> np.ndarray:
    """(N, 3, 3) IMU attitude in the local east-north-up frame, R = Rz(yaw)·Ry(pitch)·Rx(roll) (KITTI
    OXTS convention, as in the devkit and pykitti)."""
    angles = np.stack([np.atleast_1d(yaw), np.atleast_1d(pitch), np.atleast_1d(roll)], axis=-1).astype(float)
    return Rotation.from_euler("ZYX", angles).as_matrix()


def oxts_lidar_track(lat, lon, alt, roll, pitch, yaw, T_velo_imu: np.ndarray, crs: str) -> LidarTrack:
    """LiDAR poses from OXTS packets and the IMU→Velodyne calibration (DESIGN §4: OXTS pose ∘ calib).

    Parameters
    ----------
    lat, lon, alt
        (N,) IMU position, WGS84 degrees and metres.
    roll, pitch, yaw
        (N,) IMU attitude (rad); ``yaw`` is the geographic heading (0 = east, CCW).
    T_velo_imu
        (4, 4) maps IMU coordinates to Velodyne coordinates (``calib_imu_to_velo.txt``).
    crs
        Map frame.

    Returns
    -------
    LidarTrack
        The LiDAR origin and the heading of its x axis projected onto the horizontal plane, in ``crs``.
    """
    lat, lon, alt = (np.atleast_1d(np.asarray(v, dtype=float)) for v in (lat, lon, alt))
    R_w_imu = oxts_rotation(roll, pitch, yaw)
    T_imu_velo = _rigid_inverse(np.asarray(T_velo_imu, dtype=float))
    # lever arm: the LiDAR origin relative to the IMU in east-north-up metres
    d = np.einsum("nij,j->ni", R_w_imu, T_imu_velo[:3, 3])
    R_w_velo = R_w_imu @ T_imu_velo[:3, :3]
    heading = np.arctan2(R_w_velo[:, 1, 0], R_w_velo[:, 0, 0])
    # ground metres east/north → grid: rotate by the convergence, scale by k (both at the IMU)
    e_imu, n_imu = to_map(crs, lat, lon)
    gamma = meridian_convergence(crs, lat, lon)
    k = scale_factor(crs, lat, lon)
    c, s = np.cos(gamma), np.sin(gamma)
    x = e_imu + k * (c * d[:, 0] - s * d[:, 1])
    y = n_imu + k * (s * d[:, 0] + c * d[:, 1])
    lat_v, lon_v = to_wgs84(crs, x, y)
    yaw_grid = grid_yaw(crs, lat_v, lon_v, heading)
    return LidarTrack(
        x=x,
        y=y,
        yaw=np.atleast_1d(yaw_grid),
        lat=lat_v,
        lon=lon_v,
        alt_m=alt + d[:, 2],
        heading=wrap_angle(heading),
    )


def imu_in_velo_2d(T_velo_imu: np.ndarray) -> np.ndarray:
    """(3,) the IMU frame's planar pose in the Velodyne frame (x, y m; yaw rad), from ``T_velo_imu``."""
    return se2_from_matrix(np.asarray(T_velo_imu, dtype=float))


def oxts_odometry(
    t: np.ndarray, vf: np.ndarray, vl: np.ndarray, wu: np.ndarray, T_velo_imu: np.ndarray
) -> np.ndarray:
    """LiDAR motion between consecutive frames from OXTS velocities.

    Parameters
    ----------
    t
        (N,) frame times (s).
    vf, vl, wu
        (N,) forward and leftward velocity (m/s, parallel to the ground) and yaw rate about the upward axis
        (rad/s) of the vehicle (IMU) at each frame.
    T_velo_imu
        (4, 4) IMU→Velodyne calibration.

    Returns
    -------
    numpy.ndarray
        (N, 3) motion (dx m, dy m, dyaw rad) of frame i in the LiDAR frame of frame i−1; row 0 is NaN. The
        velocities of frames i−1 and i are averaged (trapezoid) and integrated as a constant twist over Δt,
        then conjugated by the planar IMU pose in the LiDAR frame (lever arm).
    """
    t, vf, vl, wu = (np.asarray(v, dtype=float) for v in (t, vf, vl, wu))
    out = np.full((len(t), 3), np.nan)
    if len(t) < 2:
        return out
    dt = np.diff(t)
    vx, vy, w = (0.5 * (v[1:] + v[:-1]) for v in (vf, vl, wu))
    th = w * dt
    small = np.abs(th) < 1e-9
    th_safe = np.where(small, 1.0, th)
    a = np.where(small, 1.0 - th**2 / 6.0, np.sin(th_safe) / th_safe)
    b = np.where(small, th / 2.0, (1.0 - np.cos(th_safe)) / th_safe)
    d_imu = np.stack([(a * vx - b * vy) * dt, (b * vx + a * vy) * dt, th], axis=1)
    C = imu_in_velo_2d(T_velo_imu)
    out[1:] = compose(compose(C, d_imu), inverse(C))
    return out


# ----------------------------------------------------------------------------------------------------
# georeferencing of KITTI odometry (anchor) and its derivation from a GPS track


@dataclass(frozen=True)
class Anchor:
    """Where the LiDAR is at frame 0 (WGS84 degrees, m) and its geographic heading (rad, 0 = east, CCW)."""

    lat: float
    lon: float
    alt_m: float
    heading: float

    @classmethod
    def from_config(cls, cfg, source: str) -> Anchor:
        """From ``config.dataset``; names the missing fields in a :class:`ConfigError`."""
        missing = [
            f"dataset.{k}"
            for k in ("anchor_lat", "anchor_lon", "anchor_heading_deg")
            if getattr(cfg, k) is None
        ]
        if missing:
            raise ConfigError(
                f"{source}: KITTI odometry poses are relative to frame 0; georeferencing them needs "
                f"{', '.join(missing)} (the LiDAR's WGS84 position and geographic heading at frame 0)"
            )
        return cls(
            float(cfg.anchor_lat),
            float(cfg.anchor_lon),
            float(cfg.anchor_alt_m),
            float(np.deg2rad(cfg.anchor_heading_deg)),
        )

    @property
    def local_crs(self) -> str:
        """A transverse Mercator centred on the anchor (scale 1): metres east/north of it, true north up."""
        return (
            f"+proj=tmerc +lat_0={self.lat!r} +lon_0={self.lon!r} +k=1 +x_0=0 +y_0=0 +ellps=WGS84 "
            "+units=m +no_defs +type=crs"
        )


def georeference(rel: np.ndarray, rel_z: np.ndarray, anchor: Anchor, crs: str) -> LidarTrack:
    """Planar poses relative to the LiDAR at frame 0 → map frame.

    Parameters
    ----------
    rel
        (N, 3) x, y (m), yaw (rad) in the (level) LiDAR frame of frame 0.
    rel_z
        (N,) height above the LiDAR at frame 0 (m).
    anchor
        The LiDAR's position and geographic heading at frame 0.
    crs
        Map frame.
    """
    rel = np.asarray(rel, dtype=float)
    c, s = np.cos(anchor.heading), np.sin(anchor.heading)
    e = c * rel[:, 0] - s * rel[:, 1]
    n = s * rel[:, 0] + c * rel[:, 1]
    local = anchor.local_crs
    lat, lon = to_wgs84(local, e, n)
    x, y = to_map(crs, lat, lon)
    heading = geographic_heading(local, lat, lon, anchor.heading + rel[:, 2])
    yaw = grid_yaw(crs, lat, lon, heading)
    return LidarTrack(
        x=np.atleast_1d(x),
        y=np.atleast_1d(y),
        yaw=np.atleast_1d(yaw),
        lat=np.atleast_1d(lat),
        lon=np.atleast_1d(lon),
        alt_m=anchor.alt_m + np.asarray(rel_z, dtype=float),
        heading=np.atleast_1d(heading),
    )


@dataclass(frozen=True)
class GpsFit:
    """A planar rigid fit of a trajectory to a GPS track: ``gps ≈ R(rotation)·xy + translation``.

    ``time_offset_s``: GPS time of trajectory time 0; ``rms_m``/``max_m``: residuals over ``n`` fixes.
    """

    rotation: float
    translation: np.ndarray
    time_offset_s: float
    rms_m: float
    max_m: float
    n: int


def _rigid_fit_2d(a: np.ndarray, b: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """Least-squares rotation + translation taking a (N, 2) onto b (N, 2) (2D Procrustes, closed form)."""
    ca, cb = a.mean(axis=0), b.mean(axis=0)
    a0, b0 = a - ca, b - cb
    ang = float(np.arctan2(np.sum(a0[:, 0] * b0[:, 1] - a0[:, 1] * b0[:, 0]), np.sum(a0 * b0)))
    c, s = np.cos(ang), np.sin(ang)
    R = np.array([[c, -s], [s, c]])
    t = cb - R @ ca
    res = np.linalg.norm(a @ R.T + t - b, axis=1)
    return ang, t, res


def fit_gps_track(
    t: np.ndarray,
    xy: np.ndarray,
    gps_t: np.ndarray,
    gps_xy: np.ndarray,
    offset_bounds: tuple[float, float],
    step_s: float = 0.02,
) -> GpsFit:
    """Fit a trajectory to a GPS track in rotation, translation and time offset.

    Parameters
    ----------
    t, xy
        (N,) times (s) and (N, 2) positions (m) of the GPS antenna / IMU in the trajectory's frame.
    gps_t, gps_xy
        (M,) times (s, another clock) and (M, 2) positions (m, e.g. east/north) of the fixes.
    offset_bounds
        Range of GPS-clock times of trajectory time 0 to search (grid of ``step_s``, then refined).

    Returns
    -------
    GpsFit
        With ``rotation`` the angle (rad, CCW) taking trajectory axes to GPS axes: when the trajectory frame
        is the LiDAR frame at frame 0 and the GPS axes are east/north, it is the LiDAR's geographic heading.
    """
    t, xy, gps_t, gps_xy = (np.asarray(v, dtype=float) for v in (t, xy, gps_t, gps_xy))

    def at(offset: float):
        tt = gps_t - offset
        m = (tt >= t[0]) & (tt <= t[-1])
        a = np.stack([np.interp(tt[m], t, xy[:, 0]), np.interp(tt[m], t, xy[:, 1])], axis=1)
        return a, gps_xy[m]

    def cost(offset: float) -> float:
        a, b = at(offset)
        if len(a) < 3:
            return np.inf
        return float(np.sqrt(np.mean(_rigid_fit_2d(a, b)[2] ** 2)))

    grid = np.arange(offset_bounds[0], offset_bounds[1] + step_s, step_s)
    best = grid[int(np.argmin([cost(o) for o in grid]))]
    res = minimize_scalar(
        cost, bounds=(best - step_s, best + step_s), method="bounded", options={"xatol": 1e-4}
    )
    off = float(res.x) if res.fun <= cost(best) else float(best)
    a, b = at(off)
    ang, trans, r = _rigid_fit_2d(a, b)
    return GpsFit(
        rotation=ang,
        translation=trans,
        time_offset_s=off,
        rms_m=float(np.sqrt(np.mean(r**2))),
        max_m=float(r.max()),
        n=len(r),
    )


def kitti_odometry_relative_track(
    poses_cam0: np.ndarray, T_cam0_velo: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """KITTI odometry cam0 poses → LiDAR poses relative to the LiDAR at the poses' frame 0.

    Parameters
    ----------
    poses_cam0
        (N, 4, 4) T_w_cam0 (the cam0 frame of frame 0 is the world).
    T_cam0_velo
        (4, 4) Tr, Velodyne → cam0.

    Returns
    -------
    (rel, T_rel)
        (N, 3) planar poses (m, m, rad) in the LiDAR frame of frame 0, and the (N, 4, 4) transforms
        ``T_velo0_velo`` they are projected from (``T_rel[:, 2, 3]`` is the height above frame 0).
    """
    T_w_velo = poses_cam0 @ T_cam0_velo
    T_rel = _rigid_inverse(T_w_velo[0]) @ T_w_velo
    return se2_from_matrix(T_rel), T_rel


# ----------------------------------------------------------------------------------------------------
# datasets


class KittiDataset(Dataset):
    """Shared frame assembly of the KITTI loaders: per-frame arrays are prepared at open (cheap), scans are
    read on access."""

    def __init__(self, info: DatasetInfo, crs: str) -> None:
        super().__init__(info, crs)
        self._velo_files: list[Path] = []
        self._t = np.zeros(0)
        self.track: LidarTrack | None = None
        self._odom: np.ndarray | None = None
        self._odom_dt: np.ndarray | None = None
        self._odom_vel: np.ndarray | None = None
        self._priors: dict[int, Prior] | None = None
        self._priors_source = "the dataset's GNSS"

    @property
    def timestamps(self) -> np.ndarray:
        return self._t

    @property
    def truth(self) -> list[Pose2] | None:
        """(N,) true LiDAR poses in ``crs``, or None."""
        return None if self.track is None else self.track.poses()

    def _set_provides(self) -> None:
        p = {"scan"}
        if self.track is not None:
            p.add("truth")
        if self._priors is not None:
            p.add("prior")
        if self._odom is not None:
            p.add("odometry")
        self.provides = frozenset(p)

    def _index(self, index) -> int:
        n = len(self)
        try:
            i = operator.index(index)
        except TypeError:
            i = None
        if i is None or not (0 <= i < n):
            raise DatasetError(
                f"{self.info.path}: frame {index!r} out of range (the dataset has {n} frames, 0–{n - 1})"
            )
        return i

    def _extras(self, i: int) -> dict:
        return {}

    def __getitem__(self, index) -> Frame:
        i = self._index(index)
        t = float(self._t[i])
        scan = read_velodyne(self._velo_files[i], t)
        truth = None
        if self.track is not None:
            truth = Pose2(float(self.track.x[i]), float(self.track.y[i]), float(self.track.yaw[i]))
        prior = None
        if self._priors is not None:
            prior = self._priors.get(i)
            if prior is None:
                raise PriorError(f"{self._priors_source}: no prior for frame {i}")
        odom = None
        if self._odom is not None and i > 0:
            vel = self._odom_vel[i] if self._odom_vel is not None else (None, None, None)
            odom = Odometry(
                delta=self._odom[i].copy(),
                dt_s=float(self._odom_dt[i]),
                vf=None if vel[0] is None else float(vel[0]),
                vl=None if vel[1] is None else float(vel[1]),
                wu=None if vel[2] is None else float(vel[2]),
            )
        extras = self._extras(i)
        if self.track is not None:
            extras.update(
                truth_lat=float(self.track.lat[i]),
                truth_lon=float(self.track.lon[i]),
                truth_alt_m=float(self.track.alt_m[i]),
            )
        return Frame(
            index=i, timestamp_s=t, scan=scan, prior=prior, truth=truth, odometry=odom, extras=extras
        )

    def _load_priors(self, config, rng: np.random.Generator, csv_path: Path | None) -> None:
        self._priors = dataset_priors(
            csv_path=csv_path,
            truth=self.truth,
            timestamps=self._t,
            crs=self.crs,
            pos_radius_m=config.prior.pos_radius_m,
            yaw_radius_rad=float(np.deg2rad(config.prior.yaw_radius_deg)),
            rng=rng,
            frames=frame_range(config.frames, len(self)),
            source=str(self.info.path),
        )
        if csv_path is not None:
            self._priors_source = str(csv_path)


# ---- KITTI raw


def detect_raw(path: Path) -> DatasetInfo | None:
    """A KITTI raw drive ``…/YYYY_MM_DD/YYYY_MM_DD_drive_NNNN_sync`` (velodyne_points/, oxts/, calibration one
    level up), or None when ``path`` does not look like one. A drive with missing pieces raises
    :class:`DatasetError` naming them."""
    path = Path(path)
    if not path.is_dir():
        return None
    m = RAW_DRIVE_RE.match(path.name)
    has_dirs = (path / "velodyne_points").is_dir() and (path / "oxts").is_dir()
    if m is None:
        if has_dirs:
            raise DatasetError(
                f"{path}: has velodyne_points/ and oxts/ like a KITTI raw drive, but a drive directory "
                "must be "
                "named YYYY_MM_DD_drive_NNNN_sync inside its YYYY_MM_DD/ date directory"
            )
        return None
    date, drive = m.groups()
    if path.parent.name != date:
        raise DatasetError(
            f"{path}: a KITTI raw drive must sit in its date directory {date}/ (calibration one level up), "
            f"found it in {path.parent.name}/"
        )
    need = [path / "velodyne_points" / "data", path / "oxts" / "data", path / "oxts" / "timestamps.txt"]
    need += [path.parent / f for f in RAW_CALIB_FILES]
    missing = [str(p.relative_to(path.parent)) for p in need if not p.exists()]
    if missing:
        raise DatasetError(
            f"{path}: KITTI raw drive is missing {', '.join(missing)} (relative to {path.parent})"
        )
    info = DatasetInfo(
        kind="kitti-raw",
        path=path,
        sensor="hdl64",
        extra={"base": path.parent.parent, "date": date, "drive": drive},
    )
    info.extra["crs"] = raw_crs(info, None)  # the UTM zone of the first OXTS fix (one small file)
    return info


def _bad_oxts_file(files: Sequence[str]) -> str | None:
    for f in files:
        parts = Path(f).read_text().split()
        try:
            [float(x) for x in parts]
        except ValueError:
            return f"{f}: OXTS line is not numeric (expected {OXTS_FIELDS} numbers)"
        if len(parts) != OXTS_FIELDS:
            return f"{f}: {len(parts)} OXTS fields, expected {OXTS_FIELDS}"
    return None


def open_pykitti_raw(info: DatasetInfo):
    """``pykitti.raw(base, date, drive)`` for a detected drive, its failures turned into one-line
    :class:`DatasetError`s."""
    import pykitti

    base, date, drive = info.extra["base"], info.extra["date"], info.extra["drive"]
    try:
        raw = pykitti.raw(str(base), date, drive)
    except FileNotFoundError as exc:
        raise DatasetError(f"{info.path}: KITTI raw drive is missing {exc.filename}") from None
    except KeyError as exc:
        raise DatasetError(
            f"{info.path.parent}: a calibration file lacks the entry {exc.args[0]!r} that pykitti.raw needs "
            f"({', '.join(RAW_CALIB_FILES)})"
        ) from None
    except (ValueError, TypeError, IndexError) as exc:
        oxts = sorted(str(p) for p in (info.path / "oxts" / "data").glob("*.txt"))
        bad = _bad_oxts_file(oxts)
        if bad is not None:
            raise DatasetError(bad) from None
        raise DatasetError(
            f"{info.path}: cannot parse the KITTI raw files "
            "(timestamps 'YYYY-MM-DD HH:MM:SS.fffffffff' one per "
            f"line, calibration 'key: numbers'): {exc}"
        ) from None
    return raw


def posix_seconds(stamps: Sequence[datetime.datetime]) -> np.ndarray:
    """(N,) POSIX seconds of KITTI timestamps (``YYYY-MM-DD HH:MM:SS.fff…`` as parsed by pykitti, naive
    datetimes): the strings are UTC, so a naive stamp is taken as UTC — never the local time zone of the
    machine reading them."""
    return np.array(
        [(ts if ts.tzinfo is not None else ts.replace(tzinfo=datetime.UTC)).timestamp() for ts in stamps],
        dtype=float,
    )


class KittiRawDataset(KittiDataset):
    """A KITTI raw drive read through ``pykitti.raw``: scans, OXTS truth of the LiDAR, OXTS odometry, GNSS
    priors (or a priors CSV). Frame times are POSIX seconds (UTC) of ``oxts/timestamps.txt``."""

    kind = "kitti-raw"
    clock = "posix"

    def __init__(
        self, info: DatasetInfo, config, crs: str, rng: np.random.Generator, priors_csv: Path | None = None
    ) -> None:
        super().__init__(info, crs)
        raw = open_pykitti_raw(info)
        self.raw = raw
        self._velo_files = [Path(f) for f in raw.velo_files]
        n = len(self._velo_files)
        if n == 0:
            raise DatasetError(f"{info.path}: no scans in velodyne_points/data/*.bin")
        if len(raw.oxts) != n or len(raw.timestamps) != n:
            raise DatasetError(
                f"{info.path}: {n} scans but {len(raw.oxts)} OXTS files and "
                f"{len(raw.timestamps)} OXTS timestamps; "
                "a synced drive has one of each per frame"
            )
        self.start_time = raw.timestamps[0]
        # timestamps.txt holds UTC wall-clock strings (KITTI devkit readme): POSIX seconds on that clock
        self._t = posix_seconds(raw.timestamps)
        if np.any(np.diff(self._t) <= 0):
            i = int(np.argmax(np.diff(self._t) <= 0)) + 1
            raise DatasetError(
                f"{info.path / 'oxts' / 'timestamps.txt'}: line {i + 1}: time does not increase"
            )
        pk = np.array([tuple(o.packet) for o in raw.oxts], dtype=float)  # (N, 30), pykitti's field order
        self._oxts = pk
        self.T_velo_imu = np.asarray(raw.calib.T_velo_imu, dtype=float)
        f = {name: pk[:, j] for j, name in enumerate(raw.oxts[0].packet._fields)}
        self.track = oxts_lidar_track(
            f["lat"], f["lon"], f["alt"], f["roll"], f["pitch"], f["yaw"], self.T_velo_imu, crs
        )
        self._odom = oxts_odometry(self._t, f["vf"], f["vl"], f["wu"], self.T_velo_imu)
        self._odom_dt = np.concatenate([[np.nan], np.diff(self._t)])
        vel = np.stack([f["vf"], f["vl"], f["wu"]], axis=1)
        self._odom_vel = np.vstack([np.full((1, 3), np.nan), 0.5 * (vel[1:] + vel[:-1])])
        self._oxts_fields = raw.oxts[0].packet._fields
        if config is not None:
            csv = priors_csv if config.prior.path is None else Path(config.prior.path)
            self._load_priors(config, rng, csv)
        self._set_provides()

    def _extras(self, i: int) -> dict:
        return {"oxts": dict(zip(self._oxts_fields, self._oxts[i].tolist(), strict=True))}


def open_raw(info: DatasetInfo, config, crs: str, rng: np.random.Generator) -> KittiRawDataset:
    """Open a detected KITTI raw drive (:func:`detect_raw`)."""
    return KittiRawDataset(info, config, crs, rng)


def raw_crs(info: DatasetInfo, config) -> str:
    """The UTM zone of the drive's first OXTS fix."""
    files = sorted((info.path / "oxts" / "data").glob("*.txt"))
    if not files:
        raise DatasetError(f"{info.path}: no OXTS files in oxts/data/")
    parts = files[0].read_text().split()
    try:
        lat, lon = float(parts[0]), float(parts[1])
    except (IndexError, ValueError):
        raise DatasetError(f"{files[0]}: expected {OXTS_FIELDS} numbers starting with lat lon") from None
    return utm_crs_for(lon, lat)


# ---- KITTI odometry


def _pose_file_columns(path: Path) -> int | None:
    """12 or 13 when the first line of ``path`` is a KITTI pose line (optionally time-prefixed), else None."""
    try:
        with open(path) as fh:
            line = fh.readline()
        n = len([float(x) for x in line.split()])
    except (OSError, UnicodeDecodeError, ValueError):
        return None
    return n if n in (12, 13) else None


def detect_odometry(path: Path) -> DatasetInfo | None:
    """A KITTI odometry sequence: ``velodyne/`` + ``times.txt`` + ``calib.txt``, in the standard
    ``sequences/NN`` layout (poses in ``../../poses/NN.txt``) or a flat directory holding its poses file
    (any ``*.txt`` whose lines are 12 — or time-prefixed 13 — numbers)."""
    path = Path(path)
    if not (path.is_dir() and (path / "velodyne").is_dir() and (path / "times.txt").is_file()):
        return None
    if not (path / "calib.txt").is_file():
        raise DatasetError(f"{path}: KITTI odometry sequence (velodyne/, times.txt) without calib.txt")
    layout = "standard" if path.parent.name == "sequences" else "flat"
    candidates: list[Path] = []
    if layout == "standard":
        p = path.parent.parent / "poses" / f"{path.name}.txt"
        if p.is_file():
            candidates = [p]
    else:
        for p in sorted(path.glob("*.txt")):
            if p.name not in ("times.txt", "calib.txt") and _pose_file_columns(p) is not None:
                candidates.append(p)
    return DatasetInfo(
        kind="kitti-odometry",
        path=path,
        sensor="hdl64",
        extra={"layout": layout, "sequence": path.name, "poses_candidates": candidates},
    )


def _loadtxt(path: Path, what: str) -> np.ndarray:
    try:
        return np.loadtxt(path, ndmin=2, dtype=float)
    except FileNotFoundError:
        raise DatasetError(f"{path}: {what} file not found") from None
    except ValueError as exc:
        raise DatasetError(
            f"{path}: expected {what} as rows of numbers ({str(exc).splitlines()[0]})"
        ) from None


class KittiOdometryDataset(KittiDataset):
    """A KITTI odometry sequence: scans, LiDAR truth (pose · Tr, georeferenced by the anchor), derived noisy
    odometry, GNSS-like priors from the truth (or a priors CSV)."""

    kind = "kitti-odometry"
    clock = "relative"  # times.txt: seconds since the start of the sequence, no absolute clock

    def __init__(self, info: DatasetInfo, config, crs: str, rng: np.random.Generator) -> None:
        super().__init__(info, crs)
        import pykitti.utils

        path = info.path
        rng_prior, rng_odom = rng.spawn(2)
        dcfg = config.dataset
        # poses file
        poses_path: Path | None
        if dcfg.poses_file is not None:
            poses_path = Path(dcfg.poses_file)
            if not poses_path.is_absolute():
                poses_path = path / poses_path
            if not poses_path.is_file():
                raise ConfigError(f"dataset.poses_file: {poses_path} not found")
        else:
            cands = info.extra.get("poses_candidates", [])
            if len(cands) > 1:
                raise DatasetError(
                    f"{path}: several poses files ({', '.join(p.name for p in cands)}); choose one with "
                    "dataset.poses_file"
                )
            poses_path = cands[0] if cands else None
        self.poses_path = poses_path
        # calibration
        calib_path = path / "calib.txt"
        try:
            calib = pykitti.utils.read_calib_file(str(calib_path))
        except (ValueError, OSError) as exc:
            raise DatasetError(f"{calib_path}: expected 'KEY: numbers' lines ({exc})") from None
        if "Tr" in calib:
            tr = np.asarray(calib["Tr"], dtype=float)
            if tr.size != 12:
                raise DatasetError(
                    f"{calib_path}: Tr has {tr.size} numbers, expected 12 (3×4 Velodyne → cam0)"
                )
        elif dcfg.velo_to_cam is not None:
            tr = np.asarray(dcfg.velo_to_cam, dtype=float)
            if tr.size != 12:
                raise ConfigError(
                    f"dataset.velo_to_cam: expected 12 numbers (3×4 Velodyne → cam0), got {tr.size}"
                )
        else:
            raise ConfigError(
                f"{calib_path} has no 'Tr:' line (Velodyne → cam0); set dataset.velo_to_cam to its 12 numbers"
            )
        self.T_cam0_velo = _homogeneous(tr.reshape(3, 4))
        # files: pykitti.odometry for the standard layout with a complete calib, the same reads otherwise
        std_poses = path.parent.parent / "poses" / f"{path.name}.txt"
        use_pykitti = (
            info.extra.get("layout") == "standard"
            and "Tr" in calib
            and all(f"P{j}" in calib for j in range(4))
            and poses_path in (None, std_poses)
        )
        poses: np.ndarray | None = None
        if use_pykitti:
            import pykitti

            with contextlib.redirect_stdout(io.StringIO()):  # pykitti prints when poses are absent
                try:
                    seq = pykitti.odometry(str(path.parent.parent), path.name)
                except (ValueError, OSError) as exc:
                    raise DatasetError(f"{path}: cannot read the KITTI odometry sequence ({exc})") from None
            velo = [Path(f) for f in seq.velo_files]
            times = np.array([td.total_seconds() for td in seq.timestamps], dtype=float)
            if seq.poses:
                poses = np.asarray(seq.poses, dtype=float)
        else:
            velo = sorted(path.glob("velodyne/*.bin"))
            times = _loadtxt(path / "times.txt", "times").ravel()
            if poses_path is not None:
                rows = _loadtxt(poses_path, "poses")
                if rows.shape[1] == 13:
                    rows = rows[:, 1:]
                if rows.shape[1] != 12:
                    raise DatasetError(
                        f"{poses_path}: {rows.shape[1]} numbers per line, expected 12 (3×4 pose)"
                    )
                poses = _homogeneous(rows.reshape(-1, 3, 4))
        if not velo:
            raise DatasetError(f"{path}: no scans in velodyne/*.bin")
        try:
            stems = np.array([int(p.stem) for p in velo], dtype=np.int64)
        except ValueError:
            raise DatasetError(
                f"{path / 'velodyne'}: scan files must be named by frame number (000000.bin)"
            ) from None
        if stems.max() >= len(times):
            raise DatasetError(
                f"{path / 'times.txt'}: {len(times)} times but scan {velo[int(np.argmax(stems))].name} needs "
                f"frame {stems.max()}"
            )
        self._velo_files = velo
        self.frame_numbers = stems
        self._t = times[stems]
        if poses is not None:
            if stems.max() >= len(poses):
                raise DatasetError(
                    f"{poses_path}: {len(poses)} poses but the scans reach frame {stems.max()}"
                )
            rel_all, T_rel_all = kitti_odometry_relative_track(poses, self.T_cam0_velo)
            anchor = Anchor.from_config(dcfg, str(path))
            self.anchor = anchor
            self.track = georeference(rel_all[stems], T_rel_all[stems, 2, 3], anchor, crs)
            T_rel = T_rel_all[stems]
            d = np.full((len(stems), 3), np.nan)
            d[1:] = se2_from_matrix(_rigid_inverse(T_rel[:-1]) @ T_rel[1:])
            self.true_odometry = d
            normals = rng_odom.standard_normal((len(stems), 3))
            self._odom = perturb_odometry(d, dcfg.odometry_noise, normals)
            self._odom_dt = np.concatenate([[np.nan], np.diff(self._t)])
        csv = None if config.prior.path is None else Path(config.prior.path)
        self._load_priors(config, rng_prior, csv)
        self._set_provides()

    def _extras(self, i: int) -> dict:
        return {"file_frame": int(self.frame_numbers[i])}


def open_odometry(info: DatasetInfo, config, crs: str, rng: np.random.Generator) -> KittiOdometryDataset:
    """Open a detected KITTI odometry sequence (:func:`detect_odometry`)."""
    return KittiOdometryDataset(info, config, crs, rng)


def odometry_crs(info: DatasetInfo, config) -> str:
    """The UTM zone of the anchor."""
    a = Anchor.from_config(config.dataset, str(info.path))
    return utm_crs_for(a.lon, a.lat)
