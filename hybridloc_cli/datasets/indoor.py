"""Indoor scenario directories written by ``hybridloc simulate-indoor`` (``scenario.yaml`` with
``format: hybridloc-indoor-scenario``; layout in :mod:`hybridloc_cli.simulation.indoor` and docs/indoor.md).

A frame holds
-------------
* ``scan``: the RPLIDAR sweep in the robot/LiDAR frame (``ranges``/``angles`` (360,), ``inf`` = no return).
* ``truth``: the simulated LiDAR pose (exact, independent truth).
* ``odometry``: from the wheel encoders and the IMU: the travelled distance
  ``Δs = r (Δφ_L + Δφ_R) / 2`` with ``Δφ = 2π Δticks / 4096``, the heading increment Δθ from the integrated
  IMU yaw rate, ``delta = (Δs cos(Δθ/2), Δs sin(Δθ/2), Δθ)``; ``vf = Δs/dt``, ``wu`` = mean IMU yaw rate.
  ``extras["encoder_dyaw_rad"]`` keeps the encoders' own heading increment ``r (Δφ_R − Δφ_L) / b``.
* ``prior``: the truth displaced by the simulator's seeded bounded error (columns ``prior_*`` of frames.csv).
* ``extras``: ``camera`` (a :class:`CameraFrame`, images read only when asked for), ``encoder_ticks`` (2,)
  cumulative (left, right), ``imu_yaw_rate_rad_s``, ``imu_dyaw_rad``, ``location`` (A–D or ``transit``),
  ``phase``, and the injected faults ``spurious_corner`` / ``qr_depth_fault`` (for analysis only; no method
  reads them).

Run defaults
------------
:func:`detect` declares the configuration an indoor run starts from (``DatasetInfo.extra["config_defaults"]``,
merged by the runner under the user's config): the ``run_defaults:`` mapping of ``scenario.yaml`` when the
scenario has one, else :data:`INDOOR_RUN_DEFAULTS` — the ``ekf`` section of ``configs/indoor_all.yaml`` (a 2D
RPLIDAR in a room, encoder-level motion noise, D_ther = 200 mm), so that ``hybridloc run DIR`` alone runs the
paper's indoor setting.
The scenario's ``odometry_bounds:`` (the bounds its encoder + IMU odometry keeps per frame, derived by
``simulate-indoor`` from its error model) become the run's ``odometry`` section unless ``run_defaults`` or the
user's config sets one: what ``hybrid-track`` carries its sets with (``configs/indoor_lab_track.yaml``).
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from ..errors import DatasetError
from ..features.qr import CameraExtrinsics, CameraIntrinsics
from ..types import Frame, Odometry, Pose2, Prior, Scan
from .base import Dataset, DatasetInfo

FORMAT = "hybridloc-indoor-scenario"
SCENARIO_FILE = "scenario.yaml"
FRAME_COLUMNS = (
    "frame",
    "timestamp_s",
    "gt_x_m",
    "gt_y_m",
    "gt_yaw_rad",
    "location",
    "phase",
    "enc_left_ticks",
    "enc_right_ticks",
    "imu_yaw_rate_rad_s",
    "imu_dyaw_rad",
    "prior_x_m",
    "prior_y_m",
    "prior_yaw_rad",
    "prior_pos_radius_m",
    "prior_yaw_radius_rad",
    "rgb",
    "depth",
)


#: Indoor run configuration (fusion paper §4–5): what ``configs/indoor_all.yaml`` sets for the ``ekf``
#: (``tests/test_indoor_defaults.py`` keeps the two equal). Methods, seeds and everything else keep the
#: general defaults.
INDOOR_RUN_DEFAULTS: dict = {
    "ekf": {
        "disagreement_threshold_m": 0.2,  # D_ther = 200 mm (§4)
        # a 2D RPLIDAR in a room: short ranges and short walls
        "min_range_m": 0.15,
        "max_range_m": 8.0,
        "azimuth_bins": 360,
        "min_cluster_points": 6,
        "min_leg_points": 4,
        "min_leg_length_m": 0.25,
        "max_leg_rms_m": 0.05,
        "max_corner_gap_m": 0.3,
        "abp_sigma_r_m": 0.01,
        "corner_sigma_m": 0.03,
        "corner_orientation_sigma_deg": 3.0,
        # wheel encoders (4096 pulses/rev) + IMU: translation σ ≈ 3 % of the step
        "motion": {"alpha1": 0.01, "alpha2": 0.0001, "alpha3": 0.001, "alpha4": 0.0001},
        "indoor": {"use_camera": True, "use_lidar": True, "qr_yaw_sigma_deg": 1.0},
    },
}


@dataclass(frozen=True)
class CameraFrame:
    """The RGB-D images of one frame, read from disk on demand.

    ``rgb()``: (480, 640, 3) uint8 BGR; ``depth_m()``: (480, 640) float32 depth along the optical axis (m,
    0 = invalid). ``intrinsics``/``extrinsics``: the camera model (Eq. 1–3).
    """

    rgb_path: Path
    depth_path: Path
    depth_scale_m: float
    intrinsics: CameraIntrinsics
    extrinsics: CameraExtrinsics

    def rgb(self) -> np.ndarray:
        import cv2

        img = cv2.imread(str(self.rgb_path), cv2.IMREAD_COLOR)
        if img is None:
            raise DatasetError(f"{self.rgb_path}: cannot read the RGB image")
        return img

    def depth_m(self) -> np.ndarray:
        import cv2

        d = cv2.imread(str(self.depth_path), cv2.IMREAD_UNCHANGED)
        if d is None:
            raise DatasetError(f"{self.depth_path}: cannot read the depth image")
        return d.astype(np.float32) * np.float32(self.depth_scale_m)


def _read_meta(yml: Path) -> dict:
    try:
        meta = yaml.safe_load(yml.read_text())
    except yaml.YAMLError as exc:
        raise DatasetError(f"{yml}: not valid YAML ({exc})") from None
    return meta if isinstance(meta, dict) else {}


#: the fields of ``odometry_bounds:`` in scenario.yaml (the ``odometry`` config section's)
ODOMETRY_BOUND_KEYS = ("trans_bound_frac", "trans_bound_m", "yaw_bound_deg", "yaw_bound_frac", "yaw_bound_deg_per_m")


def declared_odometry_bounds(meta: dict, yml: Path) -> dict | None:
    """The scenario's ``odometry_bounds:`` (what its encoder + IMU odometry keeps per frame, written by
    ``simulate-indoor`` from its error model: :func:`~hybridloc_cli.simulation.indoor.odometry_bounds`) as the
    ``odometry`` config section, or None when the scenario declares none (written before they were added). The
    runner merges it under the user's config: an ``odometry`` section of the config wins."""
    ob = meta.get("odometry_bounds")
    if ob is None:
        return None
    if not isinstance(ob, dict):
        raise DatasetError(f"{yml}: 'odometry_bounds' must be a mapping ({', '.join(ODOMETRY_BOUND_KEYS)})")
    out = {}
    for key in ODOMETRY_BOUND_KEYS:
        v = ob.get(key, 0.0 if key in ("yaw_bound_frac", "yaw_bound_deg_per_m") else None)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v) or v < 0:
            raise DatasetError(f"{yml}: odometry_bounds.{key}: expected a number ≥ 0, got {v!r}")
        out[key] = float(v)
    return out


def detect(path: str | Path) -> DatasetInfo | None:
    """An indoor scenario directory (or its scenario.yaml); None for anything else (including the outdoor
    scenario format)."""
    path = Path(path)
    if path.is_file() and path.name == SCENARIO_FILE:
        path = path.parent
    yml = path / SCENARIO_FILE
    if not yml.is_file():
        return None
    meta = _read_meta(yml)
    if meta.get("format") != FORMAT:
        return None
    for key in ("map", "landmarks", "frames"):
        if key not in meta:
            raise DatasetError(f"{yml}: key {key!r} missing (format {FORMAT})")
        if not (path / str(meta[key])).is_file():
            raise DatasetError(f"{yml}: key {key!r}: {path / str(meta[key])} not found")
    lidar = meta.get("lidar") or {}
    for key in ("ranges", "angles"):
        if not (path / str(lidar.get(key, ""))).is_file():
            raise DatasetError(f"{yml}: lidar.{key}: file not found (expected lidar/{key}.npy)")
    mb = meta.get("map_bounds") or {}
    defaults = meta.get("run_defaults", INDOOR_RUN_DEFAULTS)
    if not isinstance(defaults, dict):
        raise DatasetError(f"{yml}: 'run_defaults' must be a mapping of config sections (e.g. ekf: {{...}})")
    bounds = declared_odometry_bounds(meta, yml)
    if bounds is not None and "odometry" not in defaults:
        defaults = {**defaults, "odometry": bounds}
    return DatasetInfo(
        kind="indoor",
        path=path,
        map_path=path / str(meta["map"]),
        map_bounds=(float(mb.get("pos_bound_m", 0.05)), float(mb.get("angle_bound_deg", 1.0))),
        sensor=str(meta.get("sensor", "rplidar")),
        extra={
            "crs": "local",
            "landmarks_path": path / str(meta["landmarks"]),
            "truth": "independent",
            "meta": meta,
            "config_defaults": copy.deepcopy(defaults),
        },
    )


class IndoorDataset(Dataset):
    """Frames of an indoor scenario directory (see the module docstring)."""

    kind = "indoor"
    provides = frozenset({"scan", "truth", "prior", "odometry", "camera", "imu", "encoders"})

    def __init__(self, info: DatasetInfo, config=None, crs: str = "local", rng=None) -> None:
        import pandas as pd

        super().__init__(info, crs)
        meta = info.extra.get("meta") or _read_meta(info.path / SCENARIO_FILE)
        self.meta = meta
        fpath = info.path / str(meta["frames"])
        try:
            df = pd.read_csv(fpath, keep_default_na=False)
        except Exception as exc:  # pandas raises several types for malformed CSV
            raise DatasetError(f"{fpath}: not a readable frames CSV ({exc})") from None
        missing = [c for c in FRAME_COLUMNS if c not in df.columns]
        if missing:
            raise DatasetError(f"{fpath}: missing column(s) {', '.join(missing)}")
        self.df = df
        lidar = meta["lidar"]
        self.ranges = np.load(info.path / lidar["ranges"], mmap_mode="r")
        self.angles = np.load(info.path / lidar["angles"])
        if self.ranges.shape != (len(df), len(self.angles)):
            raise DatasetError(
                f"{info.path / lidar['ranges']}: shape {self.ranges.shape}, "
                f"expected ({len(df)}, {len(self.angles)})"
            )
        cam = meta.get("camera") or {}
        self.intrinsics = CameraIntrinsics(**(cam.get("intrinsics") or {}))
        ext = cam.get("extrinsics") or {}
        self.extrinsics = CameraExtrinsics(
            np.asarray(ext.get("psi", CameraExtrinsics().psi)),
            np.asarray(ext.get("delta", CameraExtrinsics().delta)),
        )
        self.depth_scale = float(cam.get("depth_scale_m", 0.001))
        robot = (meta.get("parameters") or {}).get("robot") or {}
        self.wheel_radius = float(robot.get("wheel_radius_m", 0.0825))
        self.wheel_base = float(robot.get("wheel_base_m", 0.36))
        self.ticks_per_rev = int(robot.get("ticks_per_rev", 4096))
        self._t = df["timestamp_s"].to_numpy(float)
        self._ticks = df[["enc_left_ticks", "enc_right_ticks"]].to_numpy(np.int64)
        self._cos, self._sin = np.cos(self.angles), np.sin(self.angles)

    @property
    def timestamps(self) -> np.ndarray:
        return self._t

    @property
    def locations(self) -> dict[str, tuple[float, float]]:
        return {k: tuple(v) for k, v in (self.meta.get("locations") or {}).items()}

    def odometry(self, i: int) -> Odometry | None:
        if i == 0:
            return None
        row = self.df.iloc[i]
        dticks = self._ticks[i] - self._ticks[i - 1]
        dphi = 2 * np.pi * dticks / self.ticks_per_rev
        ds = self.wheel_radius * float(dphi.sum()) / 2
        dth = float(row["imu_dyaw_rad"])
        dt = float(self._t[i] - self._t[i - 1])
        delta = np.array([ds * np.cos(dth / 2), ds * np.sin(dth / 2), dth])
        return Odometry(
            delta=delta, dt_s=dt, vf=ds / dt if dt > 0 else None, vl=0.0, wu=float(row["imu_yaw_rate_rad_s"])
        )

    def __getitem__(self, i: int) -> Frame:
        n = len(self)
        if not -n <= i < n:
            raise IndexError(f"frame {i} out of range 0..{n - 1}")
        i %= n
        row = self.df.iloc[i]
        r = np.asarray(self.ranges[i], dtype=float)
        ok = np.isfinite(r)
        pts = np.zeros((int(ok.sum()), 3))
        pts[:, 0] = r[ok] * self._cos[ok]
        pts[:, 1] = r[ok] * self._sin[ok]
        t = float(self._t[i])
        scan = Scan(points=pts, timestamp_s=t, ranges=r, angles=self.angles)
        prior = Prior(
            i,
            t,
            float(row["prior_x_m"]),
            float(row["prior_y_m"]),
            float(row["prior_yaw_rad"]),
            float(row["prior_pos_radius_m"]),
            float(row["prior_yaw_radius_rad"]),
        )
        truth = Pose2(float(row["gt_x_m"]), float(row["gt_y_m"]), float(row["gt_yaw_rad"]))
        extras: dict = {
            "location": str(row["location"]),
            "phase": str(row["phase"]),
            "encoder_ticks": self._ticks[i].copy(),
            "imu_yaw_rate_rad_s": float(row["imu_yaw_rate_rad_s"]),
            "imu_dyaw_rad": float(row["imu_dyaw_rad"]),
        }
        if i > 0:
            dphi = 2 * np.pi * (self._ticks[i] - self._ticks[i - 1]) / self.ticks_per_rev
            extras["encoder_dyaw_rad"] = float(self.wheel_radius * (dphi[1] - dphi[0]) / self.wheel_base)
        for k in ("spurious_corner", "qr_depth_fault"):
            if k in row.index:
                extras[k] = bool(int(row[k]))
        if str(row["rgb"]):
            extras["camera"] = CameraFrame(
                self.info.path / str(row["rgb"]),
                self.info.path / str(row["depth"]),
                self.depth_scale,
                self.intrinsics,
                self.extrinsics,
            )
        return Frame(
            index=i,
            timestamp_s=t,
            scan=scan,
            prior=prior,
            truth=truth,
            odometry=self.odometry(i),
            extras=extras,
        )


def open_indoor(info: DatasetInfo, config=None, crs: str = "local", rng=None) -> IndoorDataset:
    """Open a detected indoor scenario (:func:`detect`)."""
    return IndoorDataset(info, config, crs, rng)


__all__ = ["CameraFrame", "IndoorDataset", "detect", "open_indoor", "FORMAT", "INDOOR_RUN_DEFAULTS"]
