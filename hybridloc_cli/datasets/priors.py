"""GNSS-like priors: the priors CSV of DESIGN §3, and priors derived from a dataset's own GNSS.

A prior says: the true LiDAR position lies within ``pos_radius_m`` of (lat, lon) and the true yaw within
``yaw_radius_rad`` of ``yaw_rad`` (a *geographic* heading, 0 = true east, counter-clockwise, like OXTS's).
Inside hybridloc a :class:`~hybridloc_cli.types.Prior` lives in the map frame (a UTM zone), so reading
converts

- (lat, lon) → (easting, northing) with pyproj;
- the geographic heading → grid yaw with the meridian convergence γ at the prior's centre
  (:func:`~hybridloc_cli.maps.projection.grid_yaw`); the yaw radius is enlarged by how much γ varies over the
  position disc (≈1e-6 rad for 5 m; included so the statement stays exact);
- the radius (ground metres) → map-frame metres: a grid distance is k × the ground distance (k = the
  projection's point scale factor), so the map-frame radius is enlarged by the scale factor,
  ``r_map = r · max(k, 1)``. It is never shrunk: a CSV whose radius was computed in grid metres (k < 1, e.g.
  Karlsruhe in zone 32N, k ≈ 0.99962) still contains the truth.

Writing is the conservative inverse (``r = r_map / min(k, 1)``), so a round trip never shrinks a prior.

Priors are aligned to frames by the ``frame`` column (0-based frame number of the dataset).
"""

from __future__ import annotations

import logging
import re
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd

from ..errors import ConfigError, PriorError
from ..maps.projection import meridian_convergence, scale_factor, to_map, to_wgs84
from ..types import Pose2, Prior, wrap_angle

log = logging.getLogger(__name__)

PRIOR_COLUMNS = ("frame", "timestamp_s", "lat", "lon", "yaw_rad", "pos_radius_m", "yaw_radius_rad")
"""Header of a priors CSV, in this order (DESIGN §3)."""

#: |error| ≤ BOUND_MARGIN × radius for the priors :func:`gnss_priors` makes
BOUND_MARGIN = 0.98

_INT_RE = re.compile(r"^\s*\+?\d+\s*$")


# ----------------------------------------------------------------------------------------------------
# checked CSV tables (shared with the scenario loader's truth.csv)


def read_checked_csv(path: Path, columns: Sequence[str], error: type[Exception], what: str) -> pd.DataFrame:
    """Read a CSV with a required header as strings, blank lines dropped, line numbers kept.

    Returns a DataFrame of strings whose index is the 1-based line number in the file (header = line 1).
    Raises ``error`` (one line naming the file) when the file is missing, empty or lacks a column.
    """
    path = Path(path)
    header = ",".join(columns)
    try:
        df = pd.read_csv(
            path, dtype=str, keep_default_na=False, skip_blank_lines=False, skipinitialspace=True
        )
    except FileNotFoundError:
        raise error(f"{path}: {what} file not found") from None
    except IsADirectoryError:
        raise error(f"{path}: is a directory, expected a {what} CSV file") from None
    except pd.errors.EmptyDataError:
        raise error(f"{path}: empty file, expected a {what} CSV with the header {header}") from None
    except (pd.errors.ParserError, UnicodeDecodeError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise error(f"{path}: not a readable CSV ({first}), expected the header {header}") from None
    df.columns = [str(c).strip() for c in df.columns]
    missing = [c for c in columns if c not in df.columns]
    if missing:
        raise error(f"{path}: missing column(s) {', '.join(missing)}; expected the header {header}")
    df = df[list(columns)]
    df.index = np.arange(len(df)) + 2  # line numbers: header is line 1
    blank = (df == "").all(axis=1)
    return df[~blank]


def check_columns(
    path: Path,
    df: pd.DataFrame,
    rules: dict[str, tuple[str, callable]],
    error: type[Exception],
) -> dict[str, np.ndarray]:
    """Parse and check columns of a :func:`read_checked_csv` table, vectorised.

    ``rules`` maps a column to (expectation text, predicate on the parsed float array → bool array). A cell
    that is not a number (or not an integer for the ``frame`` column), NaN, or fails its predicate raises
    ``error`` naming the file, the first offending line and the column.
    """
    parsed: dict[str, np.ndarray] = {}
    bad = np.zeros((len(df), len(rules)), dtype=bool)
    for j, (col, (_, ok)) in enumerate(rules.items()):
        raw = df[col].to_numpy(dtype=str)
        if col == "frame":
            is_int = np.array([bool(_INT_RE.match(s)) for s in raw], dtype=bool)
            vals = np.full(len(raw), np.nan)
            vals[is_int] = raw[is_int].astype(np.int64)
        else:
            vals = pd.to_numeric(pd.Series(raw), errors="coerce").to_numpy(dtype=float)
        with np.errstate(invalid="ignore"):
            good = np.isfinite(vals) & ok(vals)
        bad[:, j] = ~good
        parsed[col] = vals
    if bad.any():
        row = int(np.argmax(bad.any(axis=1)))
        j = int(np.argmax(bad[row]))
        col = list(rules)[j]
        line = int(df.index[row])
        raise error(
            f"{path}: line {line}, column {col!r}: expected {rules[col][0]}, got {df[col].iloc[row]!r}"
        )
    return parsed


# ----------------------------------------------------------------------------------------------------
# priors CSV


def _convergence_spread(crs: str, x: np.ndarray, y: np.ndarray, r: np.ndarray) -> np.ndarray:
    """(N,) how much the meridian convergence (rad) changes across a disc of radius ``r`` around (x, y)
    (map frame, m): |∇γ| · r from central differences (γ is linear at this scale)."""
    lat_e, lon_e = to_wgs84(crs, x + r, y)
    lat_w, lon_w = to_wgs84(crs, x - r, y)
    lat_n, lon_n = to_wgs84(crs, x, y + r)
    lat_s, lon_s = to_wgs84(crs, x, y - r)
    dgx = (meridian_convergence(crs, lat_e, lon_e) - meridian_convergence(crs, lat_w, lon_w)) / 2.0
    dgy = (meridian_convergence(crs, lat_n, lon_n) - meridian_convergence(crs, lat_s, lon_s)) / 2.0
    return np.hypot(dgx, dgy)


def read_priors(path: Path, crs: str) -> list[Prior]:
    """Read a priors CSV (DESIGN §3) into map-frame priors.

    Parameters
    ----------
    path
        CSV with the header ``frame,timestamp_s,lat,lon,yaw_rad,pos_radius_m,yaw_radius_rad``: ``frame`` a
        non-negative integer (0-based frame number), ``lat``/``lon`` WGS84 degrees, ``yaw_rad`` a geographic
        heading (rad, 0 = true east, CCW), radii ≥ 0 (m, rad). More columns may follow and are ignored.
    crs
        The map frame ("EPSG:326NN").

    Returns
    -------
    list of Prior
        Sorted by frame; ``x``, ``y`` in ``crs`` (m), ``yaw`` grid yaw (rad), ``pos_radius_m`` enlarged by the
        scale factor, ``yaw_radius_rad`` enlarged by the convergence spread (module docstring).

    Raises
    ------
    PriorError
        One line naming the file, the line number and the column of the first bad cell (missing column, not a
        number, NaN, negative radius, non-integer frame, latitude outside ±90°), or a repeated frame.
    """
    path = Path(path)
    df = read_checked_csv(path, PRIOR_COLUMNS, PriorError, "priors")
    if len(df) == 0:
        raise PriorError(f"{path}: no prior rows after the header")
    rules = {
        "frame": ("a non-negative integer frame number", lambda v: v >= 0),
        "timestamp_s": ("a finite time in seconds", lambda v: np.ones(v.shape, bool)),
        "lat": ("a WGS84 latitude in degrees within ±90", lambda v: np.abs(v) <= 90.0),
        "lon": ("a WGS84 longitude in degrees within ±180", lambda v: np.abs(v) <= 180.0),
        "yaw_rad": ("a finite heading in radians", lambda v: np.ones(v.shape, bool)),
        "pos_radius_m": ("a radius ≥ 0 in metres", lambda v: v >= 0.0),
        "yaw_radius_rad": ("a radius ≥ 0 in radians", lambda v: v >= 0.0),
    }
    v = check_columns(path, df, rules, PriorError)
    frames = v["frame"].astype(np.int64)
    uniq, first, counts = np.unique(frames, return_index=True, return_counts=True)
    if (counts > 1).any():
        dup = uniq[counts > 1][0]
        lines = df.index[frames == dup]
        raise PriorError(
            f"{path}: line {int(lines[1])}, column 'frame': frame {int(dup)} repeats line {int(lines[0])}"
        )
    return _priors_from_geographic(
        crs,
        frames,
        v["timestamp_s"],
        v["lat"],
        v["lon"],
        v["yaw_rad"],
        v["pos_radius_m"],
        v["yaw_radius_rad"],
    )


def _priors_from_geographic(crs, frames, t, lat, lon, heading, r, yr) -> list[Prior]:
    x, y = to_map(crs, lat, lon)
    k = scale_factor(crs, lat, lon)
    gamma = meridian_convergence(crs, lat, lon)
    yaw = wrap_angle(heading + gamma)
    r_map = r * np.maximum(k, 1.0)
    yr_map = yr + _convergence_spread(crs, x, y, r_map)
    order = np.argsort(frames, kind="stable")
    return [
        Prior(
            int(frames[i]),
            float(t[i]),
            float(x[i]),
            float(y[i]),
            float(yaw[i]),
            float(r_map[i]),
            float(yr_map[i]),
        )
        for i in order
    ]


def write_priors(path: Path, priors: Sequence[Prior], crs: str) -> Path:
    """Write map-frame priors as a priors CSV (DESIGN §3) — what ``hybridloc simulate`` ships.

    (x, y) in ``crs`` → WGS84 (lat, lon); grid yaw → geographic heading; the radii are converted
    conservatively (``r = r_map / min(k, 1)``, yaw radius + convergence spread) so that reading the file back
    gives priors at least as large as these. Floats are written with full precision; rows in frame order.
    """
    path = Path(path)
    if not priors:
        raise PriorError(f"{path}: no priors to write")
    p = sorted(priors, key=lambda q: q.frame)
    frames = np.array([q.frame for q in p], dtype=np.int64)
    x = np.array([q.x for q in p], dtype=float)
    y = np.array([q.y for q in p], dtype=float)
    yaw = np.array([q.yaw for q in p], dtype=float)
    r_map = np.array([q.pos_radius_m for q in p], dtype=float)
    yr_map = np.array([q.yaw_radius_rad for q in p], dtype=float)
    lat, lon = to_wgs84(crs, x, y)
    k = scale_factor(crs, lat, lon)
    gamma = meridian_convergence(crs, lat, lon)
    df = pd.DataFrame(
        {
            "frame": frames,
            "timestamp_s": np.array([q.timestamp_s for q in p], dtype=float),
            "lat": lat,
            "lon": lon,
            "yaw_rad": wrap_angle(yaw - gamma),
            "pos_radius_m": r_map / np.minimum(k, 1.0),
            "yaw_radius_rad": yr_map + _convergence_spread(crs, x, y, r_map),
        },
        columns=list(PRIOR_COLUMNS),
    )
    path.parent.mkdir(parents=True, exist_ok=True)
    df.to_csv(path, index=False, lineterminator="\n")
    return path


# ----------------------------------------------------------------------------------------------------
# priors from the dataset's GNSS


def correlated_unit_noise(
    timestamps: np.ndarray, dims: int, correlation_time_s: float, rng: np.random.Generator
) -> np.ndarray:
    """(N, dims) smooth, stationary, unit-variance random process sampled at ``timestamps`` (s): the slowly
    wandering error of a GNSS receiver (multipath, atmosphere).

    A second-order Gauss–Markov process: a first-order one, z_i = ρ_i z_{i−1} + √(1 − ρ_i²) ε_i with
    ρ_i = exp(−Δt_i / τ), low-pass filtered once more, w_i = ρ_i w_{i−1} + (1 − ρ_i) z_i, so that the error
    changes smoothly from frame to frame (increments ∝ Δt, not √Δt) and decorrelates over a few τ. Both
    stages start in their stationary joint distribution and w is scaled to unit variance (exact for regular
    Δt). The loop runs over frames (once per run), not points.
    """
    t = np.asarray(timestamps, dtype=float)
    n = len(t)
    eps = rng.standard_normal((n, dims))
    eta = rng.standard_normal(dims)
    w = np.empty((n, dims))
    if n == 0:
        return w
    dt = np.abs(np.diff(t))
    rho = np.exp(-dt / correlation_time_s)
    r0 = float(np.exp(-np.median(dt) / correlation_time_s)) if n > 1 else 0.0
    z = eps[0]
    wi = (
        z / (1.0 + r0) + r0 / (1.0 + r0) * eta
    )  # stationary start: Cov(z, w) = 1/(1+ρ), Var w = (1+ρ²)/(1+ρ)²
    w[0] = wi
    for i in range(1, n):
        z = rho[i - 1] * z + np.sqrt(1.0 - rho[i - 1] ** 2) * eps[i]
        wi = rho[i - 1] * wi + (1.0 - rho[i - 1]) * z
        w[i] = wi
    return w / np.sqrt((1.0 + r0**2) / (1.0 + r0) ** 2)


def gnss_priors(
    truth_poses: Sequence[Pose2],
    timestamps: np.ndarray,
    crs: str,
    pos_radius_m: float,
    yaw_radius_rad: float,
    rng: np.random.Generator,
    *,
    correlation_time_s: float = 10.0,
    spread: float = 0.5,
    frames: Sequence[int] | None = None,
) -> list[Prior]:
    """Priors from the dataset's GNSS: the true LiDAR pose displaced by a seeded, bounded, temporally
    correlated error (used when no priors CSV is given; DESIGN §3).

    The error is a unit Gauss–Markov process u (:func:`correlated_unit_noise`, correlation time
    ``correlation_time_s``) squashed into the bounds, so every frame satisfies them strictly:
    position error e = 0.98 · r · tanh(‖s·u_xy‖) · u_xy/‖u_xy‖ (ground metres, converted to the map frame by
    the scale factor k), yaw error 0.98 · r_yaw · tanh(s·u_yaw), with s = ``spread`` (0.5 puts the median
    position error near half the radius).

    Parameters
    ----------
    truth_poses
        (N,) true LiDAR poses in ``crs`` (m, grid yaw rad).
    timestamps
        (N,) frame times (s).
    crs
        Map frame of the poses.
    pos_radius_m, yaw_radius_rad
        Bounds of the error (ground metres, rad); the map-frame prior radius is ``pos_radius_m · k``.
    rng
        Source of the error; the same seed gives the same priors.
    frames
        (N,) frame numbers; default 0..N−1.

    Returns
    -------
    list of Prior
        One prior per pose, in order.
    """
    n = len(truth_poses)
    t = np.asarray(timestamps, dtype=float)
    if t.shape != (n,):
        raise ValueError(f"gnss_priors: timestamps must have shape ({n},), got {t.shape}")
    if pos_radius_m <= 0 or yaw_radius_rad <= 0:
        raise ConfigError(
            f"prior bounds: expected pos_radius_m > 0 and yaw_radius > 0, "
            f"got {pos_radius_m}, {yaw_radius_rad}"
        )
    fr = np.arange(n) if frames is None else np.asarray(frames, dtype=np.int64)
    if n == 0:
        return []
    xy = np.array([[p.x, p.y] for p in truth_poses], dtype=float)
    yaw = np.array([p.yaw for p in truth_poses], dtype=float)
    u = correlated_unit_noise(t, 3, correlation_time_s, rng)
    uxy = spread * u[:, :2]
    norm = np.linalg.norm(uxy, axis=1)
    gain = np.where(norm > 0, np.tanh(norm) / np.where(norm > 0, norm, 1.0), 0.0)
    lat, lon = to_wgs84(crs, xy[:, 0], xy[:, 1])
    k = scale_factor(crs, lat, lon)
    e_xy = BOUND_MARGIN * pos_radius_m * gain[:, None] * uxy * k[:, None]
    e_yaw = BOUND_MARGIN * yaw_radius_rad * np.tanh(spread * u[:, 2])
    px, py = xy[:, 0] + e_xy[:, 0], xy[:, 1] + e_xy[:, 1]
    pyaw = wrap_angle(yaw + e_yaw)
    r_map = pos_radius_m * k
    return [
        Prior(
            int(fr[i]),
            float(t[i]),
            float(px[i]),
            float(py[i]),
            float(pyaw[i]),
            float(r_map[i]),
            float(yaw_radius_rad),
        )
        for i in range(n)
    ]


# ----------------------------------------------------------------------------------------------------
# priors of a dataset


def frame_range(spec: str | None, n: int) -> range:
    """The frames ``START:STOP`` (Python slice semantics, STOP exclusive; either may be empty) selects of
    ``n`` frames; all of them when ``spec`` is None."""
    if spec is None or str(spec).strip() == "":
        return range(n)
    parts = str(spec).split(":")
    try:
        if len(parts) != 2:
            raise ValueError
        start, stop = (int(p) if p.strip() else None for p in parts)
    except ValueError:
        raise ConfigError(
            f"frames: expected START:STOP (integers, either may be empty), got {spec!r}"
        ) from None
    return range(*slice(start, stop).indices(n))


def dataset_priors(
    *,
    csv_path: Path | None,
    truth: Sequence[Pose2] | None,
    timestamps: np.ndarray,
    crs: str,
    pos_radius_m: float,
    yaw_radius_rad: float,
    rng: np.random.Generator,
    frames: range,
    source: str,
) -> dict[int, Prior] | None:
    """The priors of a dataset, by frame number: from ``csv_path`` when given, else :func:`gnss_priors` of the
    truth, else None (no priors available).

    A CSV missing a frame of ``frames`` (the requested range) raises :class:`PriorError` naming the frame. A
    CSV whose timestamps disagree with the dataset's by more than 50 ms gets one WARNING.
    """
    if csv_path is not None:
        priors = {p.frame: p for p in read_priors(csv_path, crs)}
        missing = [f for f in frames if f not in priors]
        if missing:
            more = f" (and {len(missing) - 1} more)" if len(missing) > 1 else ""
            raise PriorError(
                f"{csv_path}: no prior for frame {missing[0]}{more} of the requested frames "
                f"{frames.start}:{frames.stop} of {source}"
            )
        common = [f for f in frames if f < len(timestamps)]
        if common:
            dt = np.abs(np.array([priors[f].timestamp_s for f in common]) - np.asarray(timestamps)[common])
            if dt.max() > 0.05:
                f = common[int(np.argmax(dt))]
                log.warning(
                    "%s: prior timestamps differ from %s's frame times by up to %.3f s (frame %d); "
                    "priors are "
                    "aligned by frame number",
                    csv_path,
                    source,
                    float(dt.max()),
                    f,
                )
        return priors
    if truth is None:
        return None
    return {
        p.frame: p
        for p in gnss_priors(
            truth, np.asarray(timestamps, dtype=float), crs, pos_radius_m, yaw_radius_rad, rng
        )
    }
