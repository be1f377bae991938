"""2D laser logs as datasets: CARMEN ``FLASER`` / ``ROBOTLASER1`` logs (``.log``, ``.log.gz``), the MIT
Killian
Court g2o graph with ``ROBOTLASER1`` scans (read from its zip, never unpacked), and the CMU Wean Hall logs
(``O`` / ``L`` lines, centimetres, raw odometry).

What a frame holds (DESIGN §2)
------------------------------
* ``scan``: the laser sweep in the **laser frame** (x forward, y left; z = 0): ``ranges`` / ``angles`` (M,)
  with ``inf`` for no return, ``points`` (K, 3) of the returns only.
* ``truth``: the log's pose of the laser when the log has reference poses. For the corrected CARMEN logs, the
  Freiburg ``csail.log`` and ``killian.g2o`` these are **SLAM-corrected references, not independent truth**:
  ``DatasetInfo.extra["truth"] = "slam-reference"`` (run.json ``truth``) so that ``eval`` can say so. The
  Wean logs have none (``"none"``).
* ``odometry``: for reference-pose logs, derived from consecutive reference poses and perturbed by the
  odometry motion model with ``config.dataset.odometry_noise`` = (α1, α2, α3, α4) (Thrun et al., Probabilistic
  Robotics, Table 5.6), seeded per frame — or, with ``dataset.odometry_model: bounded``, by errors within 0.8 ×
  the declared ``odometry.*`` bounds (``hybrid-track``'s bounds then hold); for the Wean logs the robot's own
  raw odometry (laser poses of the ``L`` lines).
* ``prior``: the reference pose displaced by a seeded error uniform in the disc of radius
  ``config.prior.pos_radius_m`` and in ``± config.prior.yaw_radius_deg`` — the prior's stated bounds hold
  by construction. None for logs without reference.

Every random draw of frame ``i`` comes from ``numpy.random.default_rng([seed, i, stream])`` so the same seed
gives the same frame whatever order frames are read in.

Beam angles (PROVENANCE of the corrected logs): ``FLASER`` beam i lies at ``−π/2 + i·step`` in the laser
frame,
``step = π/n`` for n = 180 / 360 and ``π/(n − 1)`` for n = 181 / 361; ``ROBOTLASER1`` states start angle and
resolution; Wean beam i at ``−π/2 + i·π/180``. No-return readings are the saturation values at the top of a
log's range (e.g. 81.83 m, 51.15 m, 8183 cm): any reading within 0.15 m of the log's largest value, or an
exact
value ≥ 90 % of it repeated in ≥ 0.5 % of all readings, or ≤ 0, becomes ``inf``.

Run defaults (``DatasetInfo.extra["config_defaults"]``, merged by the runner under the user's config): the
Wean logs declare the configuration their global localization needs (:data:`WEAN_RUN_DEFAULTS`,
docs/indoor.md "Wean"); the logs with reference poses AMCL's motion noise (that of their synthetic odometry)
and likelihood exponent (:data:`REFERENCE_RUN_DEFAULTS`, docs/indoor.md "AMCL on the corrected logs").

Timestamps: where a log's clock is unusable (quantised absolute times, wrapped counters, zeros: csail,
belgioioso,
infinite-corridor, orebro, freiburg-campus) the frames are timed ``index × 1 s`` in line order and
``extra["timestamps"] = "synthetic"``.
"""

from __future__ import annotations

import copy
import gzip
import logging
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import DatasetError
from ..geometry.se2 import between as relative_motion  # the increment p1 in p0's frame
from ..geometry.se2 import bounded_increment_errors, perturb_odometry, wrap_angle
from ..types import Frame, Odometry, Pose2, Prior, Scan
from .base import Dataset, DatasetInfo

log = logging.getLogger(__name__)

KINDS = ("carmen", "wean", "g2o-laser")

_WEAN_AMCL = {
    # nav2's α = 0.2 (a translation σ of 45 % of each step) lets the estimate slide along the long corridors;
    # the robot's raw odometry is far better than that
    "motion": {"alpha1": 0.05, "alpha2": 0.02, "alpha3": 0.05, "alpha4": 0.02},
    # a SICK-class laser (no-return at 81.8 m), not the RPLIDAR default of 16 m: the long beams along the
    # corridors are the ones that tell one stretch of corridor from the next
    "likelihood": {"max_range_m": 30.0},
    # 480 m² of free space: 20 000 uniform particles (≈ 40 per m²) found the start in 16/16 seeded runs of
    # robotdata1/3, 10 000 in 4/8
    "max_particles": 20000,
}
#: ``hybrid-global`` on ``wean.dat`` (docs/interval.md "Global localization", Wean): the walls of the grid as
#: facades with bounds of two 10 cm cells and 2° (the walls are traced contours moved half a cell towards free
#: space; not verified against truth, there is none — at the tracking reference 89.5 % (robotdata1) and 96.6 %
#: (robotdata3) of the returns within 16 m lie within 0.2 m of a wall cell, benchmarks/bench_wean_global.py;
#: the rest are people, doors and clutter, which the pipeline treats as unmatched), and the pipeline of
#: configs/indoor_hybrid.yaml (planar Hough preset, 16 m range, crossing lines dropped)
_WEAN_INTERVAL = {
    "map": {"pos_bound_m": 0.2, "angle_bound_deg": 2.0},
    "hybrid": {"crossing_lines": "drop", "max_range_m": 16.0, "max_facade_distance_m": 16.0,
               "hough": {"preset": "planar"}},
}
#: Configuration defaults of the CMU Wean Hall logs (global localization with AMCL / IAMCL / hybrid-global on
#: ``wean.dat``).
WEAN_RUN_DEFAULTS: dict = {"amcl": _WEAN_AMCL, "iamcl": {"base": _WEAN_AMCL}, **_WEAN_INTERVAL}

#: the default synthetic odometry noise of these logs (``DatasetConfig.odometry_noise``), which AMCL's motion
#: model takes for α2..α4 below
_LOG_ODOMETRY_NOISE = (0.05, 0.01, 0.05, 0.01)
#: AMCL's settings on these logs with the likelihood field (IAMCL's base, below)
_REFERENCE_AMCL_FIELD = {
    # the motion model of the data's odometry (nav2: "alpha1..alpha5 should be set to the robot's odometry"):
    # nav2's α2..α4 = 0.2 turn a 1 m step into a translation σ of 0.45 m and a heading σ of 25°, so the few
    # hundred particles KLD keeps sample a cloud far wider than the odometry's error and the likelihood picks
    # a wrong one (Örebro seed 0: 3.5 m, acapulco 10.9 m, infinite-corridor 91 m); the data's own α2..α4
    # (0.01, 0.05, 0.01): Örebro 0.12 / 0.21 / 0.10 m, acapulco 0.10 / 0.12 / 0.11 m (seeds 0–2). α1 stays
    # nav2's 0.2: in the in-place turns of these logs the laser pose moves a few centimetres sideways, rot1 ≈
    # ±90°, and the synthetic odometry's heading error (drawn with the *true* rot1) can be 4σ of a model that
    # computes the variance from the *measured* rot1 (Intel scan 397: 62° off; α1 = 0.05 loses Intel at
    # scan 398, 5.6 m; α1 = 0.1: 6.9 m seed 2; α1 = 0.2: 0.13 / 0.10 / 0.12 m). docs/indoor.md
    "motion": {
        "alpha1": 0.2,
        "alpha2": _LOG_ODOMETRY_NOISE[1],
        "alpha3": _LOG_ODOMETRY_NOISE[2],
        "alpha4": _LOG_ODOMETRY_NOISE[3],
    },
    # the 60 beams of a scan are not independent measurements: people around the robot, clutter and the
    # errors of the map built from the log make whole groups of beams miss together, and the full product
    # lets such a group move the filter by decimetres with certainty (Intel scan 25). The product raised to 0.25
    # (≈ 15 independent beams), with the motion noise above: Intel RMSE 0.13 / 0.10 / 0.12 m, seeds 0–2; the
    # full product 5.60 / 0.11 / 1.50 m (docs/indoor.md "AMCL on the corrected logs")
    "likelihood_exponent": 0.25,
}
#: AMCL on these logs: the settings above with nav2's beam laser model
_REFERENCE_AMCL = {
    **_REFERENCE_AMCL_FIELD,
    # nav2's beam model instead of the likelihood field: it knows a beam can end short of a wall (people) but
    # not pass through one, which holds FHW's crowd (0.14 / 0.15 / 0.11 m, seeds 0–2; the field 1.9 / 17.5 /
    # 20.9 m) and infinite-corridor (0.35 / 0.33 / 0.31 m; the field lost seed 2, 75 m). Its likelihood is the
    # sharper in pose, so the exponent is 0.1 (0.25: Intel seed 0 lost, 11.1 m; 0.15: 9.8 m; 0.05: 1.15 m).
    # Over the 11 logs × seeds 0–2: 24 runs below 0.3 m (the field 23) and 29 below 0.5 m (the field 24)
    "laser_model_type": "beam",
    "likelihood_exponent": 0.1,
}
_REFERENCE_EKF = {
    # the odometry's own noise (the car defaults are 10× too confident in heading: the gate then rejects the
    # right corners; freiburg-101 seed 0 RMSE 1.02 → 0.82 m with this alone), α1 as AMCL's (the in-place turns,
    # see _REFERENCE_AMCL): with α1 = 0.05 the LiDAR-only filter is lost on Intel at scan 249 (30° off, 4σ)
    "motion": {**_REFERENCE_AMCL["motion"]},
    # a SICK-class 2D laser indoors (180–361 beams, ~1 cm noise): short walls and door jambs, not facades
    "min_range_m": 0.1,
    "max_range_m": 20.0,
    "min_cluster_points": 6,
    "min_leg_length_m": 0.3,
    "max_leg_rms_m": 0.05,
    "max_corner_gap_m": 0.3,
    "abp_sigma_r_m": 0.01,
    "corner_sigma_m": 0.05,
    # the grid is built from these scans at 5 cm: its corners are not off by the OSM-type ±1.8 m map bound
    # (σ 1.04 m per corner, i.e. corners that hardly correct), measured 0.09 m median scan-to-map distance
    "map_bounds_in_corner_sigma": False,
    # the 5 m prior admits wrong corners through the gate at the start (edmonton: 9.6 m at scan 0): start
    # where the first scan fits the grid best inside the prior
    "init_align": True,
    # beyond the paper (docs/indoor.md "The EKF on the corrected logs"): ~1 corner per scan, matched in 17–24 %
    # of the frames, left the odometry's drift unchecked between matches. Wall lines (methods/ekf_lines.py; a
    # scan sees 3–5); every feature associated at the pose where the scan fits the grid best near the prediction
    # (a heading tens of degrees off after an in-place turn paired walls with the wrong walls); that pose also
    # a measurement, with the sampled covariance of its fit (the position along a corridor, which lines and
    # corners do not fix: Orebro LiDAR-only 0.52 m with it only where nothing matched, 0.084 m); a full-circle
    # heading search when the fit is much worse than the recent ones (Intel seed 1, scan 194: 60° off)
    "use_lines": True,
    "association_align": True,
    "scan_match": "always",
    # the covariance window as wide as 3σ of the prediction (a fixed ±0.3 m window bounded the along-corridor
    # direction at its own variance: infinite-corridor seed 1 53.2 → 0.23 m, Orebro 0.069 → 0.084 m)
    "scan_match_window_sigmas": 3.0,
    "association_recovery_ll": 0.3,
    # a scan whose alignment fits 0.5 nats per beam worse than the recent median gives no scan-match pose
    # measurement: freiburg-campus has stretches the grid does not explain even at the reference (15 % of its
    # scans below −2 nats per beam with AMCL's beam model, the other logs ≤ 1.8 %); their best fit turned the
    # heading by tens of degrees and the filter was lost (28.0 / 3.4 / 15.6 m, seeds 0–2; with it 0.30 / 0.30 /
    # 0.33 m, the other logs within ±0.05 m, freiburg-079 seed 1 0.74 → 0.07 m; docs/indoor.md "The EKF on the
    # corrected logs", item 6)
    "scan_match_poor_fit_ll": 0.5,
    # the prior bounds the true pose: a scan match outside it is a wrong fit (Intel seed 1: at scans 777–781 a
    # heading 91° off fitted the walls of this rectilinear building and the filter stayed there, 2.75 m RMSE;
    # rejected, 0.087 m — with both rules 33 of 33 runs below 0.5 m; docs/indoor.md "The EKF on the corrected
    # logs", item 7)
    "scan_match_in_prior": True,
}
_REFERENCE_MCL = {
    # the interval paper's MCL (400 particles from the prior box, full-product likelihood) with the logs' motion
    # noise (as AMCL's) and a 2D laser's likelihood field (nav2's σ_hit 0.2 m at 5 cm, 60 beams, 0.15–16 m)
    # instead of the car's (σ_hit 0.5 m at 20 cm, returns from 1 m): Orebro / freiburg-101 seed 0 31.97 / 9.39 m
    # with the car's, 0.17 / 0.11 m with these (Orebro with only the field the car's: 3.05 m)
    "motion": {**_REFERENCE_AMCL["motion"]},
    "likelihood": {
        "resolution_m": 0.05, "sigma_hit_m": 0.2, "z_hit": 0.5, "z_rand": 0.5, "max_distance_m": 2.0,
        "beams": 60, "min_range_m": 0.15, "max_range_m": 16.0,
    },
}
#: Configuration defaults of the logs with SLAM-reference poses (the corrected CARMEN logs, csail.log, killian).
REFERENCE_RUN_DEFAULTS: dict = {
    "amcl": _REFERENCE_AMCL, "iamcl": {"base": _REFERENCE_AMCL_FIELD}, "ekf": _REFERENCE_EKF, "mcl": _REFERENCE_MCL,
}


@dataclass(frozen=True)
class LaserLog:
    """A parsed 2D laser log.

    Attributes
    ----------
    ranges
        (N, M) float64 ranges (m), ``inf`` = no return.
    angles
        (M,) beam angles (rad) in the laser frame, counter-clockwise from the laser's forward axis.
    poses
        (N, 3) laser poses (x m, y m, yaw rad) at each scan: reference poses (``pose_kind == "reference"``)
        or raw odometry poses (``"odometry"``).
    timestamps
        (N,) seconds; synthetic (index × 1 s) when the log's clock is unusable.
    laser_offset
        (3,) pose of the laser in the robot frame (x m, y m, yaw rad).
    """

    path: Path
    format: str
    ranges: np.ndarray
    angles: np.ndarray
    poses: np.ndarray
    timestamps: np.ndarray
    pose_kind: str
    max_range_m: float
    laser_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    timestamps_synthetic: bool = False

    def __len__(self) -> int:
        return len(self.ranges)

    @property
    def beams(self) -> int:
        return self.ranges.shape[1]


# ------------------------------------------------------------------------------------------------------
# reading
# ------------------------------------------------------------------------------------------------------
def _open_text_lines(path: Path) -> list[str]:
    try:
        if path.suffix == ".zip":
            with zipfile.ZipFile(path) as zf:
                names = [n for n in zf.namelist() if not n.startswith("__MACOSX") and not n.endswith("/")]
                if not names:
                    raise DatasetError(f"{path}: zip holds no log file")
                with zf.open(names[0]) as fh:
                    return fh.read().decode("latin-1").splitlines()
        if path.suffix == ".gz":
            with gzip.open(path, "rt", encoding="latin-1") as fh:
                return fh.read().splitlines()
        return path.read_text(encoding="latin-1").splitlines()
    except FileNotFoundError:
        raise DatasetError(f"{path}: laser log not found") from None
    except (OSError, zipfile.BadZipFile, EOFError) as exc:
        raise DatasetError(f"{path}: cannot read the laser log ({exc})") from None


def sniff_log(path: str | Path) -> str | None:
    """The kind of laser log at ``path`` (``carmen``, ``wean``, ``g2o-laser``) from its first lines, or
    None."""
    path = Path(path)
    if not path.is_file():
        return None
    try:
        if path.suffix == ".zip":
            with zipfile.ZipFile(path) as zf:
                names = [n for n in zf.namelist() if not n.startswith("__MACOSX") and not n.endswith("/")]
                if not names:
                    return None
                with zf.open(names[0]) as fh:
                    head = fh.read(1 << 16).decode("latin-1")
        elif path.suffix == ".gz":
            with gzip.open(path, "rb") as fh:
                head = fh.read(1 << 16).decode("latin-1")
        else:
            with open(path, "rb") as fh:
                head = fh.read(1 << 16).decode("latin-1")
    except (OSError, zipfile.BadZipFile, EOFError):
        return None
    tokens = {ln.split(None, 1)[0] for ln in head.splitlines() if ln.strip()}
    if "VERTEX_SE2" in tokens and "ROBOTLASER1" in tokens:
        return "g2o-laser"
    if "FLASER" in tokens or "ROBOTLASER1" in tokens:
        return "carmen"
    if tokens & {"L", "O"} and tokens <= {"L", "O"}:
        return "wean"
    return None


def _saturation_to_inf(ranges: np.ndarray) -> tuple[np.ndarray, float]:
    """Replace no-return readings by ``inf`` (see module docstring); returns (ranges, saturation value)."""
    r = np.asarray(ranges, dtype=float).copy()
    valid = r[r > 0]
    if valid.size == 0:
        r[:] = np.inf
        return r, float("nan")
    sat = float(valid.max())
    nored = (r <= 0) | (r >= sat - 0.15)
    vals, counts = np.unique(r[r >= 0.9 * sat], return_counts=True)
    for v in vals[counts >= 0.005 * r.size]:
        nored |= r == v
    r[nored] = np.inf
    return r, sat


def _flaser_angles(n: int) -> np.ndarray:
    step = np.pi / (n - 1) if n % 2 == 1 else np.pi / n
    return -np.pi / 2 + step * np.arange(n)


def _parse_carmen(path: Path, lines: list[str]) -> LaserLog:
    scans: list[np.ndarray] = []
    poses: list[tuple[float, float, float]] = []
    times: list[float] = []
    angle_sets: set[tuple[float, float, int]] = set()
    fmt = None
    laser_offset = 0.0
    for ln_no, line in enumerate(lines, start=1):
        if not line or line[0] == "#":
            continue
        head = line.split(None, 1)[0]
        if head == "PARAM":
            parts = line.split()
            if len(parts) >= 3 and parts[1] == "robot_frontlaser_offset":
                try:
                    laser_offset = float(parts[2])
                except ValueError:
                    pass
            continue
        if head not in ("FLASER", "ROBOTLASER1"):
            continue
        parts = line.split()
        try:
            if head == "FLASER":
                n = int(parts[1])
                if len(parts) < n + 11:
                    raise ValueError(f"expected {n + 11} fields, got {len(parts)}")
                r = np.array(parts[2 : 2 + n], dtype=float)
                x, y, th = (float(v) for v in parts[2 + n : 5 + n])
                ts = float(parts[8 + n])
                angle_sets.add((-np.pi / 2, np.pi / (n - 1) if n % 2 else np.pi / n, n))
                fmt = fmt or "carmen-flaser"
            else:
                start, _fov, res, _maxr = (float(v) for v in parts[2:6])
                n = int(parts[8])
                r = np.array(parts[9 : 9 + n], dtype=float)
                nrem = int(parts[9 + n])
                k = 10 + n + nrem
                # laser pose (laser_x laser_y laser_theta), then robot pose; we track the laser
                x, y, th = (float(v) for v in parts[k : k + 3])
                ts = float(parts[k + 11])
                angle_sets.add((start, res, n))
                fmt = fmt or "carmen-robotlaser1"
        except (ValueError, IndexError) as exc:
            raise DatasetError(f"{path}: line {ln_no}: malformed {head} message ({exc})") from None
        scans.append(r)
        poses.append((x, y, th))
        times.append(ts)
    if not scans:
        raise DatasetError(f"{path}: no FLASER or ROBOTLASER1 lines (expected a CARMEN laser log)")
    if len({a[2] for a in angle_sets}) != 1:
        raise DatasetError(f"{path}: scans have different beam counts {sorted({a[2] for a in angle_sets})}")
    start, step, n = sorted(angle_sets)[0]
    angles = start + step * np.arange(n) if fmt == "carmen-robotlaser1" else _flaser_angles(n)
    ranges, sat = _saturation_to_inf(np.vstack(scans))
    return LaserLog(
        path=path,
        format=fmt or "carmen",
        ranges=ranges,
        angles=angles,
        poses=np.array(poses, dtype=float),
        timestamps=np.array(times, dtype=float),
        pose_kind="reference",
        max_range_m=sat,
        laser_offset=(laser_offset, 0.0, 0.0),
    )


def _parse_g2o(path: Path, lines: list[str]) -> LaserLog:
    """killian.g2o: every ``ROBOTLASER1`` follows its ``VERTEX_SE2``; the laser pose of the line equals the
    (corrected) vertex pose."""
    base = _parse_carmen(path, lines)
    return LaserLog(
        path=path,
        format="g2o-robotlaser1",
        ranges=base.ranges,
        angles=base.angles,
        poses=base.poses,
        timestamps=base.timestamps,
        pose_kind="reference",
        max_range_m=base.max_range_m,
    )


def _parse_wean(path: Path, lines: list[str]) -> LaserLog:
    scans, poses, times = [], [], []
    for ln_no, line in enumerate(lines, start=1):
        if not line.startswith("L "):
            continue
        parts = line.split()
        if len(parts) != 188:
            raise DatasetError(f"{path}: line {ln_no}: expected 188 fields in an L line, got {len(parts)}")
        v = np.array(parts[1:], dtype=float)
        poses.append((v[3] / 100.0, v[4] / 100.0, v[5]))  # laser pose, cm → m
        scans.append(v[6:186] / 100.0)
        times.append(v[186])
    if not scans:
        raise DatasetError(f"{path}: no 'L' lines (expected a CMU Wean Hall log)")
    ranges, sat = _saturation_to_inf(np.vstack(scans))
    return LaserLog(
        path=path,
        format="wean",
        ranges=ranges,
        angles=-np.pi / 2 + np.pi / 180 * np.arange(180),
        poses=np.array(poses),
        timestamps=np.array(times),
        pose_kind="odometry",
        max_range_m=sat,
        laser_offset=(0.25, 0.0, 0.0),
    )


def _fix_timestamps(t: np.ndarray) -> tuple[np.ndarray, bool]:
    """Keep a log's clock when it is usable (≥ 90 % of steps positive, ≥ 90 % distinct values), else
    index × 1 s."""
    if len(t) < 2:
        return t - (t[0] if len(t) else 0.0), False
    d = np.diff(t)
    usable = (d > 0).mean() >= 0.9 and len(np.unique(t)) >= 0.9 * len(t) and np.all(np.abs(t) < 4.0e9)
    if usable:
        return t - t[0], False
    return np.arange(len(t), dtype=float), True


def read_laser_log(path: str | Path) -> LaserLog:
    """Parse a 2D laser log of any supported kind (see :func:`sniff_log`).

    Raises
    ------
    DatasetError
        Unknown content, malformed lines, mixed beam counts.
    """
    path = Path(path)
    kind = sniff_log(path)
    if kind is None:
        raise DatasetError(
            f"{path}: not a 2D laser log (expected CARMEN FLASER/ROBOTLASER1 lines, a g2o file with "
            "VERTEX_SE2 + ROBOTLASER1, or CMU Wean 'O'/'L' lines)"
        )
    lines = _open_text_lines(path)
    parsed = {"carmen": _parse_carmen, "g2o-laser": _parse_g2o, "wean": _parse_wean}[kind](path, lines)
    t, synthetic = _fix_timestamps(parsed.timestamps)
    return LaserLog(
        path=parsed.path,
        format=parsed.format,
        ranges=parsed.ranges,
        angles=parsed.angles,
        poses=parsed.poses,
        timestamps=t,
        pose_kind=parsed.pose_kind,
        max_range_m=parsed.max_range_m,
        laser_offset=parsed.laser_offset,
        timestamps_synthetic=synthetic,
    )


# ------------------------------------------------------------------------------------------------------
# odometry from reference poses
# ------------------------------------------------------------------------------------------------------
#: ``dataset.odometry_model: bounded``: the errors use at most this share of the declared bounds, with a
#: slowly varying part of this time constant (frames) — ``simulate --odometry-noise``'s defaults
BOUNDED_ODOMETRY_FRACTION = 0.8
BOUNDED_ODOMETRY_CORRELATION = 10.0


def noisy_odometry(delta: np.ndarray, alphas, rng: np.random.Generator) -> np.ndarray:
    """Perturb a relative motion (dx, dy, dyaw) with the odometry motion model's noise.

    Decomposes the motion into rot1, trans, rot2 and draws each with variance
    ``α1·rot² + α2·trans²`` (rotations) and ``α3·trans² + α4·(rot1² + rot2²)`` (translation), the
    variance form of Thrun et al., *Probabilistic Robotics*, Table 5.6 (nav2's ``DifferentialMotionModel``).
    """
    return perturb_odometry(np.asarray(delta, dtype=float), alphas, -rng.standard_normal(3))


def random_prior(truth: np.ndarray, pos_radius_m: float, yaw_radius_rad: float, rng: np.random.Generator):
    """(x, y, yaw) displaced from ``truth`` uniformly inside the disc of ``pos_radius_m`` and within
    ``± yaw_radius_rad``: the bounds of the resulting prior hold by construction."""
    rho = pos_radius_m * np.sqrt(rng.uniform())
    phi = rng.uniform(-np.pi, np.pi)
    dyaw = rng.uniform(-yaw_radius_rad, yaw_radius_rad)
    return truth[0] + rho * np.cos(phi), truth[1] + rho * np.sin(phi), wrap_angle(truth[2] + dyaw)


# ------------------------------------------------------------------------------------------------------
# the dataset
# ------------------------------------------------------------------------------------------------------
def detect_laser_log(path: str | Path) -> DatasetInfo | None:
    """A :class:`DatasetInfo` for a 2D laser log file, or None when ``path`` is not one."""
    path = Path(path)
    kind = sniff_log(path)
    if kind is None:
        return None
    wean_map = None
    if kind == "wean":
        cand = path.parent / "wean.dat.gz"
        wean_map = (
            cand
            if cand.is_file()
            else (path.parent / "wean.dat" if (path.parent / "wean.dat").is_file() else None)
        )
    return DatasetInfo(
        kind=kind,
        path=path,
        map_path=wean_map,
        sensor="rplidar",
        extra={
            "crs": "local",
            "truth": "none" if kind == "wean" else "slam-reference",
            "map_from": "file" if wean_map is not None else ("log-reference" if kind != "wean" else None),
            "config_defaults": copy.deepcopy(WEAN_RUN_DEFAULTS if kind == "wean" else REFERENCE_RUN_DEFAULTS),
        },
    )


class LaserLogDataset(Dataset):
    """A 2D laser log read as frames (see the module docstring for what each frame holds).

    Parameters
    ----------
    info
        From :func:`detect_laser_log`.
    config
        The run's :class:`~hybridloc_cli.config.RunConfig` (``dataset.odometry_noise``, ``prior``, ``seed``);
        defaults when None.
    """

    kind = "carmen"

    def __init__(self, info: DatasetInfo, config=None, crs: str = "local", rng=None) -> None:
        from ..config import RunConfig

        super().__init__(info, crs)
        self.config = config if config is not None else RunConfig()
        self.log = read_laser_log(info.path)
        self._occupancy = None
        self._odo_errors: np.ndarray | None = None
        self.kind = info.kind
        self.has_reference = self.log.pose_kind == "reference"
        self.provides = frozenset(
            {"scan", "odometry"} | ({"truth", "prior"} if self.has_reference else set())
        )
        self.seed = int(self.config.seed)
        self._cos = np.cos(self.log.angles)
        self._sin = np.sin(self.log.angles)
        info.extra["timestamps"] = "synthetic" if self.log.timestamps_synthetic else "log"
        info.extra["beams"] = self.log.beams
        # the laser's geometry overrides the 2D profile's (runner: get_profile(info.sensor, **sensor_bounds))
        prof = self.sensor_profile()
        info.extra["sensor_bounds"] = {
            k: getattr(prof, k)
            for k in (
                "azimuth_min_deg",
                "azimuth_max_deg",
                "azimuth_step_deg",
                "max_range_m",
                "min_range_m",
                "azimuth_bound_deg",
            )
        }

    @property
    def timestamps(self) -> np.ndarray:
        return self.log.timestamps

    @property
    def name(self) -> str:
        n = self.info.path.name
        for suf in (".gz", ".zip", ".log", ".g2o"):
            n = n.removesuffix(suf)
        return n

    def sensor_profile(self):
        """A 2D :class:`~hybridloc_cli.sensors.LidarProfile` with this log's beam geometry and range."""
        from ..sensors import LidarProfile

        a = self.log.angles
        step = float(np.rad2deg(np.median(np.diff(a))))
        return LidarProfile(
            name=f"{self.name}-laser",
            kind="2d",
            elevations_deg=(0.0,),
            azimuth_min_deg=float(np.rad2deg(a[0])),
            azimuth_max_deg=float(np.rad2deg(a[-1])),
            azimuth_step_deg=step,
            min_range_m=0.05,
            max_range_m=float(self.log.max_range_m) if np.isfinite(self.log.max_range_m) else 80.0,
            mount_height_m=0.3,
            range_bound_m=0.05,
            azimuth_bound_deg=step / 2,
            elevation_bound_deg=0.0,
        )

    def scan(self, index: int) -> Scan:
        r = self.log.ranges[index]
        ok = np.isfinite(r)
        pts = np.zeros((int(ok.sum()), 3))
        pts[:, 0] = r[ok] * self._cos[ok]
        pts[:, 1] = r[ok] * self._sin[ok]
        return Scan(
            points=pts, timestamp_s=float(self.timestamps[index]), ranges=r.copy(), angles=self.log.angles
        )

    def odometry(self, index: int) -> Odometry | None:
        if index == 0:
            return None
        p = self.log.poses
        delta = relative_motion(p[index - 1], p[index])
        if self.has_reference and self.config.dataset.odometry_model == "bounded":
            delta = delta + self._bounded_errors()[index - 1]
        elif self.has_reference:
            rng = np.random.default_rng([self.seed, index, 2])
            delta = noisy_odometry(delta, self.config.dataset.odometry_noise, rng)
        dt = float(self.timestamps[index] - self.timestamps[index - 1])
        return Odometry(delta=np.asarray(delta, dtype=float), dt_s=dt)

    def _bounded_errors(self) -> np.ndarray:
        """(N−1, 3) the increments' errors of ``dataset.odometry_model: bounded``: within
        :data:`BOUNDED_ODOMETRY_FRACTION` of the declared ``odometry.*`` bounds of each true increment (so the
        bounds ``hybrid-track`` is given hold), drawn once per run from the seed."""
        if self._odo_errors is None:
            o = self.config.odometry
            p = self.log.poses
            self._odo_errors = bounded_increment_errors(
                relative_motion(p[:-1], p[1:]), (o.trans_bound_frac, o.trans_bound_m, o.yaw_bound_deg),
                BOUNDED_ODOMETRY_FRACTION, BOUNDED_ODOMETRY_CORRELATION, np.random.default_rng([self.seed, 3]),
                yaw_frac=o.yaw_bound_frac, yaw_deg_per_m=o.yaw_bound_deg_per_m)
        return self._odo_errors

    def truth(self, index: int) -> Pose2 | None:
        if not self.has_reference:
            return None
        x, y, th = self.log.poses[index]
        return Pose2(float(x), float(y), float(th))

    def prior(self, index: int) -> Prior | None:
        if not self.has_reference:
            return None
        rng = np.random.default_rng([self.seed, index, 1])
        pc = self.config.prior
        yr = float(np.deg2rad(pc.yaw_radius_deg))
        x, y, yaw = random_prior(self.log.poses[index], pc.pos_radius_m, yr, rng)
        return Prior(
            index, float(self.timestamps[index]), float(x), float(y), float(yaw), pc.pos_radius_m, yr
        )

    def __getitem__(self, index: int) -> Frame:
        if not -len(self) <= index < len(self):
            raise IndexError(f"frame {index} out of range 0..{len(self) - 1}")
        index = index % len(self)
        return Frame(
            index=index,
            timestamp_s=float(self.timestamps[index]),
            scan=self.scan(index),
            prior=self.prior(index),
            truth=self.truth(index),
            odometry=self.odometry(index),
            extras={"truth": self.info.extra.get("truth")},
        )

    def build_map(self, resolution_m: float = 0.05, max_range_m: float = 30.0):
        """Occupancy grid built from the reference poses and scans (log-odds,
        :func:`~hybridloc_cli.maps.occupancy.build_from_scans`); only for logs with reference poses."""
        from ..maps.occupancy import build_from_scans

        if not self.has_reference:
            raise DatasetError(f"{self.info.path}: has no reference poses to build a map from; pass --map")
        return build_from_scans(
            self.log.poses,
            self.log.ranges,
            self.log.angles,
            resolution_m=resolution_m,
            max_range_m=max_range_m,
            source=f"{self.info.path} (built from reference poses)",
        )

    @property
    def occupancy(self):
        """The occupancy grid built from the reference poses (0.05 m, cached), or None for logs without
        reference poses (the Wean logs come with their own map)."""
        if not self.has_reference or self.info.map_path is not None:
            return None
        if self._occupancy is None:
            self._occupancy = self.build_map()
        return self._occupancy


def open_laser_log(path_or_info, config=None, crs: str = "local", rng=None) -> LaserLogDataset:
    """Open a 2D laser log (a path, or the :class:`DatasetInfo` of :func:`detect_laser_log`) as a dataset.

    ``rng`` is unused: every random draw is seeded from ``config.seed`` and the frame index (module
    docstring).
    """
    info = path_or_info if isinstance(path_or_info, DatasetInfo) else detect_laser_log(path_or_info)
    if info is None:
        raise DatasetError(
            f"{path_or_info}: not a 2D laser log (expected CARMEN FLASER/ROBOTLASER1, g2o + ROBOTLASER1, "
            "or Wean O/L lines)"
        )
    return LaserLogDataset(info, config, crs)


__all__ = [
    "LaserLog",
    "LaserLogDataset",
    "read_laser_log",
    "sniff_log",
    "detect_laser_log",
    "open_laser_log",
    "relative_motion",
    "noisy_odometry",
    "random_prior",
    "WEAN_RUN_DEFAULTS",
    "REFERENCE_RUN_DEFAULTS",
]
