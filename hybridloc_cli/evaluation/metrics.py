"""The metrics of ``hybridloc eval`` (DESIGN §5), computed from the result files alone.

A results directory (DESIGN §3) holds ``run.json``, ``config.yaml`` and one ``<method>/estimates.csv`` per
method. :func:`load_results` reads and validates them, :func:`compute_metrics` turns them into typed
:class:`Metrics`, :func:`evaluate` does both.

Which frames count
------------------
*Scored frames* are the frames of a method with ground truth (finite ``gt_easting_m``, ``gt_northing_m``,
``gt_yaw_rad``). When a method has no frame with ground truth at all, every frame is scored and the
truth-dependent metrics are ``None``. Within the scored frames:

- ``containment_pct`` (methods that write sets, or report ``empty_set``): the denominator is **every**
  scored frame, whatever its status. A ``failed`` or ``empty_set`` frame (no set) does not contain the
  truth; a ``no_facades`` frame is judged on the set it returns (the prior set). Position inside the
  polygon with a 1 mm tolerance **and** yaw inside [θ] modulo 2π (a set without θ bounds constrains
  position only).
- set sizes (``avg_*_radius``): frames with a non-empty polygon / finite θ bounds (``ok`` and
  ``no_facades`` frames in practice).
- errors (RMSE, mean, median, max, MAE): frames with a finite estimate; the yaw error also needs a finite
  estimated yaw. ``failed`` frames normally carry no estimate and so do not enter; their count is reported.
- ``outside_feasible_pct``: frames where the method has an estimate **and** the ``hybrid`` method has a
  non-empty set for the same frame; outside = position farther than 1 mm from the hybrid polygon or yaw
  outside the hybrid [θ] (the paper's "result outside feasible pose sets" concerns the whole pose).
- runtimes: every scored frame with a finite time (a failed frame still cost time).

The interval paper omits its modulo-2π handling; here a yaw ψ lies in [θ_lo, θ_hi] (θ_lo ≤ θ_hi, θ_hi may
exceed π) when ``(ψ − θ_lo) mod 2π ≤ θ_hi − θ_lo`` (plus 1e-9 rad either side), or when the width is ≥ 2π.

References
----------
Interval paper, §V and Tables I–III (set sizes from the minimum-area enclosing rectangle; RMSE; largest
errors; results outside the feasible pose sets). Fusion paper, Eq. (15) (MAE), Fig. 10 (MAE per axis with
standard-error bars), Table 2 (time per method).
"""

from __future__ import annotations

import json
import logging
import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import shapely

from ..errors import ResultsError
from ..results import BASE_COLUMNS, TRUTH_COLUMNS, method_dirs, read_run_json, read_sets
from ..types import STATUSES, wrap_angle

log = logging.getLogger(__name__)

#: Position tolerance of set containment (m), DESIGN §5.
CONTAINMENT_TOL_M = 1e-3
#: Angular tolerance of the θ-interval test (rad): only float round-off.
ANGLE_TOL_RAD = 1e-9

_NUMERIC = ("timestamp_s", "easting_m", "northing_m", "yaw_rad", "theta_lo_rad", "theta_hi_rad", "runtime_s")

#: Column order of the papers' tables: bounded (hybrid), unbounded, MCL, EKF, then the fusion baselines.
PREFERRED_ORDER = ("hybrid", "unbounded", "mcl", "ekf", "amcl", "iamcl")


# ----------------------------------------------------------------------------------------------- geometry
def yaw_in_interval(yaw, theta_lo, theta_hi, tol: float = ANGLE_TOL_RAD) -> np.ndarray:
    """Whether yaws lie in orientation intervals, modulo 2π.

    Parameters
    ----------
    yaw, theta_lo, theta_hi : array_like, broadcastable, rad
        Grid yaws and interval bounds; ``theta_lo ≤ theta_hi``, either may lie outside (−π, π].

    Returns
    -------
    numpy.ndarray of bool
        True where ``(yaw − theta_lo) mod 2π ≤ theta_hi − theta_lo`` (with ``tol`` either side) or the
        interval spans the whole circle; False where any input is NaN.
    """
    yaw, lo, hi = np.broadcast_arrays(*(np.asarray(a, dtype=float) for a in (yaw, theta_lo, theta_hi)))
    width = hi - lo
    with np.errstate(invalid="ignore"):
        off = np.mod(yaw - lo, 2.0 * np.pi)
        inside = (off <= width + tol) | (off >= 2.0 * np.pi - tol) | (width >= 2.0 * np.pi - tol)
    return inside & np.isfinite(yaw) & np.isfinite(width)


def rectangle_radii(geoms: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Half the shorter and longer side of each geometry's minimum-area enclosing rotated rectangle.

    Parameters
    ----------
    geoms : numpy.ndarray of shapely geometries or None, shape (N,)
        Position sets in the map frame (m).

    Returns
    -------
    small, large : numpy.ndarray, shape (N,), m
        NaN where the geometry is missing or empty. A degenerate set (segment, point) has a zero side.

    References
    ----------
    Interval paper §V: "we fit an enclosing rotated rectangle with the smallest area" (shapely
    ``oriented_envelope``, GEOS minimum-area rectangle, computed about each set's centre because GEOS
    loses ~0.1 mm at UTM coordinates).
    """
    geoms = np.asarray(geoms, dtype=object)
    small = np.full(len(geoms), np.nan)
    large = np.full(len(geoms), np.nan)
    present = ~(shapely.is_missing(geoms) | shapely.is_empty(geoms)) if len(geoms) else np.zeros(0, bool)
    if not present.any():
        return small, large
    # GEOS loses ~1e-4 m at UTM magnitudes (5e6 m): compute about each set's own centre
    rect = shapely.oriented_envelope(_centred(geoms[present]))
    tid = shapely.get_type_id(rect)
    a = np.zeros(len(rect))  # first side (m)
    b = np.zeros(len(rect))  # second side (m); a segment has b = 0, a point a = b = 0
    poly = tid == 3
    line = tid == 1
    if poly.any():
        ring = shapely.get_exterior_ring(rect[poly])
        c0, c1, c2 = (shapely.get_coordinates(shapely.get_point(ring, i)) for i in range(3))
        a[poly] = np.hypot(*(c1 - c0).T)
        b[poly] = np.hypot(*(c2 - c1).T)
    if line.any():
        a[line] = shapely.length(rect[line])
    small[present] = 0.5 * np.minimum(a, b)
    large[present] = 0.5 * np.maximum(a, b)
    return small, large


def _centred(geoms: np.ndarray) -> np.ndarray:
    """Copies of the geometries translated so that each one's bounding-box centre is the origin."""
    b = shapely.bounds(geoms)
    centre = 0.5 * (b[:, :2] + b[:, 2:])
    coords, owner = shapely.get_coordinates(geoms, return_index=True)
    return shapely.set_coordinates(np.array(geoms, dtype=object, copy=True), coords - centre[owner])


def protection_radius(geoms: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Largest distance from each estimate to a vertex of its own polygon (the set's protection radius).

    Parameters
    ----------
    geoms : numpy.ndarray of shapely geometries or None, shape (N,)
    x, y : numpy.ndarray, shape (N,), m, map frame
        The estimated positions.

    Returns
    -------
    numpy.ndarray, shape (N,), m
        NaN where the set or the estimate is missing. Every point of a polygon is at most this far from
        the estimate, so a truth inside the set has an error ≤ the radius.
    """
    geoms = np.asarray(geoms, dtype=object)
    out = np.full(len(geoms), np.nan)
    if not len(geoms):
        return out
    ok = ~(shapely.is_missing(geoms) | shapely.is_empty(geoms)) & np.isfinite(x) & np.isfinite(y)
    if not ok.any():
        return out
    idx = np.flatnonzero(ok)
    coords, owner = shapely.get_coordinates(geoms[idx], return_index=True)
    d = np.hypot(coords[:, 0] - x[idx][owner], coords[:, 1] - y[idx][owner])
    best = np.full(len(idx), -np.inf)
    np.maximum.at(best, owner, d)
    out[idx] = best
    return out


def contains_position(geoms: np.ndarray, x, y, tol_m: float = CONTAINMENT_TOL_M) -> np.ndarray:
    """Whether points lie in (or within ``tol_m`` of) their polygons; False for a missing or empty set."""
    geoms = np.asarray(geoms, dtype=object)
    if not len(geoms):
        return np.zeros(0, dtype=bool)
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    good = ~(shapely.is_missing(geoms) | shapely.is_empty(geoms)) & np.isfinite(x) & np.isfinite(y)
    out = np.zeros(len(geoms), dtype=bool)
    if good.any():
        pts = shapely.points(x[good], y[good])
        out[good] = shapely.distance(geoms[good], pts) <= tol_m
    return out


# ----------------------------------------------------------------------------------------------- reading
@dataclass(frozen=True)
class RunInfo:
    """What ``run.json`` and ``config.yaml`` say about a results directory.

    ``truth``: ``"independent"`` (e.g. OXTS, simulation truth), ``"slam-reference"`` (SLAM-corrected
    reference poses of laser logs, not independent truth) or ``"none"``.
    """

    results_dir: Path
    crs: str | None
    dataset: str | None
    map: str | None
    truth: str
    methods: tuple[str, ...]
    meta: Mapping[str, Any] = field(default_factory=dict)
    config: Mapping[str, Any] | None = None

    @property
    def slam_reference(self) -> bool:
        return self.truth == "slam-reference"


@dataclass(frozen=True)
class MethodResults:
    """One method's ``estimates.csv``, validated: one row per frame (sorted), ``geometry`` holds the parsed
    polygons (shapely, map frame) or None, ``stages`` the names of its ``t_<stage>_s`` columns."""

    name: str
    path: Path
    table: pd.DataFrame
    stages: tuple[str, ...]
    #: ``<method>/sets.csv`` (methods yielding several disjoint sets per frame) with a ``geometry`` column, or None
    sets: pd.DataFrame | None = None


@dataclass(frozen=True)
class Results:
    run: RunInfo
    methods: Mapping[str, MethodResults]


def order_methods(names) -> list[str]:
    """The papers' column order: hybrid, unbounded, mcl, ekf, amcl, iamcl, then the others by name."""
    names = list(dict.fromkeys(names))
    first = [n for n in PREFERRED_ORDER if n in names]
    return first + sorted(n for n in names if n not in PREFERRED_ORDER)


def _read_run_json(results_dir: Path) -> dict[str, Any]:
    data = read_run_json(results_dir)
    if not isinstance(data, dict):
        raise ResultsError(f"{results_dir / 'run.json'}: expected a JSON object (crs, dataset, methods …)")
    return data


def _read_config(results_dir: Path) -> dict[str, Any] | None:
    path = results_dir / "config.yaml"
    if not path.is_file():
        log.warning("%s: no config.yaml; the report will not show the run's configuration", results_dir)
        return None
    import yaml

    try:
        data = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as exc:
        raise ResultsError(f"{path}: not valid YAML ({getattr(exc, 'problem', exc)})") from None
    if not isinstance(data, dict):
        raise ResultsError(f"{path}: expected a YAML mapping (the resolved run configuration)")
    return data


def _line_of(df: pd.DataFrame, mask: np.ndarray) -> int:
    """1-based file line of the first masked row (header = line 1)."""
    return int(df.index[np.flatnonzero(mask)[0]]) + 2


def read_estimates(path: Path) -> tuple[pd.DataFrame, tuple[str, ...]]:
    """Read and validate one ``<method>/estimates.csv`` (DESIGN §3).

    Stricter than :func:`hybridloc_cli.results.read_estimates` (which the runner uses to resume): every
    value is checked and errors name the line, and a results directory can be evaluated while its run is
    still writing.

    A last line without its newline (a run still writing, or a crash) is dropped with a warning; a frame
    written twice (a resumed run) keeps its last row. Empty cells are NaN.

    Returns
    -------
    table : pandas.DataFrame
        One row per frame, sorted by frame; numeric columns as float64, ``frame`` int64, ``polygon_wkt`` and
        ``message`` as str, plus ``geometry`` (object: shapely Polygon/MultiPolygon or None).
    stages : tuple of str
        Stage names from the ``t_<stage>_s`` columns, in file order.

    Raises
    ------
    ResultsError
        Unreadable file, missing column, a non-numeric value, an unknown status or bad WKT; the message
        names the file, the line or frame and what was expected.
    """
    path = Path(path)
    import io

    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise ResultsError(f"{path}: cannot read ({exc.strerror})") from None
    if raw and not raw.endswith(b"\n"):
        cut = raw.rfind(b"\n") + 1
        if cut > 0:
            log.warning("%s: dropping an unfinished last line (run still writing or interrupted)", path)
            raw = raw[:cut]
    if not raw.strip():
        raise ResultsError(f"{path}: empty file (expected a header {','.join(BASE_COLUMNS)},…)")
    try:
        df = pd.read_csv(io.BytesIO(raw), dtype=str, keep_default_na=False, na_values=[""])
    except (pd.errors.ParserError, UnicodeDecodeError, ValueError) as exc:
        raise ResultsError(f"{path}: not a readable CSV ({str(exc).splitlines()[0]})") from None
    missing = [c for c in BASE_COLUMNS if c not in df.columns]
    if missing:
        raise ResultsError(f"{path}: missing column(s) {', '.join(missing)} (expected DESIGN §3's header)")
    stages = tuple(c[2:-2] for c in df.columns if c.startswith("t_") and c.endswith("_s") and len(c) > 4)

    out = pd.DataFrame(index=df.index)
    frame = pd.to_numeric(df["frame"], errors="coerce")
    bad = frame.isna().to_numpy() | (frame.fillna(0) % 1 != 0).to_numpy()
    if bad.any():
        line = _line_of(df, bad)
        got = df["frame"].iloc[line - 2]
        raise ResultsError(f"{path}: line {line}: column frame: expected an integer, got {got!r}")
    out["frame"] = frame.astype(np.int64)
    status = df["status"].fillna("").str.strip()
    bad = ~status.isin(STATUSES).to_numpy()
    if bad.any():
        line = _line_of(df, bad)
        raise ResultsError(
            f"{path}: line {line}: status {status.iloc[line - 2]!r}: expected one of {', '.join(STATUSES)}"
        )
    out["status"] = status
    numeric = [*_NUMERIC, *(c for c in TRUTH_COLUMNS if c in df.columns), *(f"t_{s}_s" for s in stages)]
    for col in numeric:
        val = pd.to_numeric(df[col], errors="coerce")
        bad = (val.isna() & df[col].notna()).to_numpy()
        if bad.any():
            line = _line_of(df, bad)
            got = df[col].iloc[line - 2]
            raise ResultsError(f"{path}: line {line}: column {col}: expected a number, got {got!r}")
        out[col] = val.astype(float)
    for col in TRUTH_COLUMNS:
        if col not in out:
            out[col] = np.nan
    out["polygon_wkt"] = df["polygon_wkt"].fillna("")
    out["message"] = df["message"].fillna("") if "message" in df.columns else ""
    for col in df.columns:  # extra columns (location, …) pass through as text
        if col not in out.columns:
            out[col] = df[col]

    dup = out["frame"].duplicated(keep="last").to_numpy()
    if dup.any():
        log.warning(
            "%s: %d frame(s) written more than once (resumed run?); keeping the last row of each",
            path,
            int(dup.sum()),
        )
        out = out[~dup]
    out = out.sort_values("frame", kind="stable").reset_index(drop=True)
    out["geometry"] = _parse_polygons(out, path)
    return out, stages


def _parse_polygons(df: pd.DataFrame, path: Path) -> np.ndarray:
    wkt = df["polygon_wkt"].to_numpy(dtype=object)
    has = np.array([bool(s.strip()) for s in wkt], dtype=bool) if len(wkt) else np.zeros(0, bool)
    geoms = np.full(len(wkt), None, dtype=object)
    if not has.any():
        return geoms
    texts = wkt[has]
    try:
        parsed = shapely.from_wkt(texts, on_invalid="raise")
    except shapely.errors.ShapelyError:
        parsed = shapely.from_wkt(texts, on_invalid="ignore")
        bad = np.flatnonzero(shapely.is_missing(parsed))[0]
        frame = int(df["frame"].to_numpy()[has][bad])
        raise ResultsError(
            f"{path}: frame {frame}: polygon_wkt is not valid WKT (expected POLYGON or MULTIPOLYGON)"
        ) from None
    tid = shapely.get_type_id(parsed)
    bad = ~np.isin(tid, (3, 6))
    if bad.any():
        frame = int(df["frame"].to_numpy()[has][np.flatnonzero(bad)[0]])
        kind = shapely.get_type_id(parsed[np.flatnonzero(bad)[0]])
        raise ResultsError(
            f"{path}: frame {frame}: polygon_wkt is geometry type {kind}, expected POLYGON or MULTIPOLYGON"
        )
    parsed = np.where(shapely.is_empty(parsed), None, parsed)
    geoms[has] = parsed
    return geoms


def load_results(results_dir: Path) -> Results:
    """Read a results directory: run.json, config.yaml (optional) and every ``<method>/estimates.csv``.

    Methods are those listed in ``run.json["methods"]`` plus any sub-directory holding an estimates.csv; a
    listed method without its file is skipped with a warning.

    Raises
    ------
    ResultsError
        Not a directory, no run.json, or no estimates at all.
    """
    results_dir = Path(results_dir)
    if not results_dir.is_dir():
        raise ResultsError(f"{results_dir}: not a directory (expected a results directory of hybridloc run)")
    meta = _read_run_json(results_dir)
    config = _read_config(results_dir)
    listed = meta.get("methods") or []
    if not isinstance(listed, list) or not all(isinstance(m, str) for m in listed):
        raise ResultsError(f"{results_dir / 'run.json'}: 'methods' must be a list of method names")
    found = [p.name for p in method_dirs(results_dir)]
    for name in listed:
        if name not in found:
            log.warning("%s: method %s is in run.json but has no estimates.csv; skipped", results_dir, name)
    names = order_methods([*listed, *found])
    names = [n for n in names if n in found]
    if not names:
        raise ResultsError(
            f"{results_dir}: no <method>/estimates.csv found (expected the output of hybridloc run --out)"
        )
    methods = {}
    for name in names:
        path = results_dir / name / "estimates.csv"
        table, stages = read_estimates(path)
        sets_path = results_dir / name / "sets.csv"
        methods[name] = MethodResults(name, path, table, stages, read_sets(sets_path) if sets_path.exists() else None)
    truth = meta.get("truth")
    if truth is None:
        known = any(m.table["gt_easting_m"].notna().any() for m in methods.values())
        truth = "independent" if known else "none"
    run = RunInfo(
        results_dir=results_dir,
        crs=meta.get("crs"),
        dataset=meta.get("dataset"),
        map=meta.get("map"),
        truth=str(truth),
        methods=tuple(names),
        meta=meta,
        config=config,
    )
    return Results(run, methods)


# ----------------------------------------------------------------------------------------------- metrics
@dataclass(frozen=True)
class MethodMetrics:
    """DESIGN §5's metrics of one method; ``None`` where a metric does not apply (no sets, no truth, no
    ``hybrid`` run …). Lengths in m, angles in degrees, times in s, percentages in %."""

    frames: int
    frames_ok: int
    frames_no_facades: int
    frames_empty_set: int
    frames_failed: int
    frames_with_estimate: int
    frames_with_set: int
    has_ground_truth: bool
    containment_pct: float | None
    avg_small_side_radius_m: float | None
    avg_large_side_radius_m: float | None
    avg_orientation_radius_deg: float | None
    rmse_translation_m: float | None
    mean_translation_error_m: float | None
    median_translation_error_m: float | None
    max_translation_error_m: float | None
    mean_orientation_error_deg: float | None
    max_orientation_error_deg: float | None
    outside_feasible_pct: float | None
    outside_feasible_frames: int
    mae_x_m: float | None
    mae_x_se_m: float | None
    mae_y_m: float | None
    mae_y_se_m: float | None
    misleading_information_pct: float | None
    integrity_frames: int
    mean_runtime_s: float | None
    median_runtime_s: float | None
    max_runtime_s: float | None
    runtime_stages_s: Mapping[str, float | None] = field(default_factory=dict)
    #: frames where a tracking method re-initialised its set from the prior (column ``reinit``); None for
    #: methods that do not track a set
    reinit_frames: int | None = None
    #: association recall / precision and their counts (``evaluation.association.ASSOCIATION_KEYS``) for a
    #: method that records its matches on a simulated drive that records its facade hits; None otherwise
    #: (the keys are then absent from :meth:`to_dict`)
    association: Mapping[str, Any] | None = None
    #: methods with several disjoint sets per frame (``sets.csv``), over scored frames: % of frames whose truth
    #: is in one of the components, mean / largest number of components, % of frames with exactly one, the
    #: frames from the first scored one until the first frame with one component (None: never), and the frames
    #: with one component that does not contain the truth
    components_containment_pct: float | None = None
    mean_components: float | None = None
    max_components: int | None = None
    single_set_pct: float | None = None
    frames_until_unique: int | None = None
    wrong_unique_frames: int | None = None

    def to_dict(self) -> dict[str, Any]:
        """Flat mapping with DESIGN §5's keys; stage times as ``runtime_<stage>_s``; the association keys
        where they apply."""
        out: dict[str, Any] = {}
        for f in fields(self):
            if f.name in ("runtime_stages_s", "association"):
                continue
            out[f.name] = getattr(self, f.name)
        for stage, v in self.runtime_stages_s.items():
            out[f"runtime_{stage}_s"] = v
        if self.association is not None:
            out.update(self.association)
        return out


@dataclass(frozen=True)
class LocationMAE:
    """MAE per axis at one test location (fusion paper Fig. 10), m; SE = standard error of the mean."""

    location: str
    frames: int
    mae_x_m: float | None
    mae_x_se_m: float | None
    mae_y_m: float | None
    mae_y_se_m: float | None


@dataclass(frozen=True)
class Metrics:
    """Everything ``eval`` computes for a results directory.

    ``per_frame[name]``: the method's validated estimates table plus per-frame columns ``scored``,
    ``has_estimate``, ``has_set``, ``err_x_m``, ``err_y_m``, ``err_t_m``, ``err_yaw_rad`` (wrapped),
    ``contains`` (bool, set methods), ``small_radius_m``, ``large_radius_m``, ``theta_radius_rad``,
    ``protection_radius_m``, ``outside_feasible`` (float 0/1, NaN when not judged).
    """

    run: RunInfo
    methods: Mapping[str, MethodMetrics]
    per_frame: Mapping[str, pd.DataFrame]
    stages: Mapping[str, tuple[str, ...]]
    locations: Mapping[str, tuple[LocationMAE, ...]] = field(default_factory=dict)
    #: ``sets.csv`` of the methods that write one (with a ``geometry`` column)
    sets: Mapping[str, pd.DataFrame] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: ``{"methods": {NAME: {metric: value}}, "locations": …, "truth": …, "run": …}``."""
        return _jsonable(
            {
                "methods": {n: m.to_dict() for n, m in self.methods.items()},
                "locations": {
                    n: {loc.location: {k: v for k, v in vars(loc).items() if k != "location"} for loc in locs}
                    for n, locs in self.locations.items()
                },
                "truth": self.run.truth,
                "run": {
                    "results_dir": str(self.run.results_dir),
                    "crs": self.run.crs,
                    "dataset": self.run.dataset,
                    "map": self.run.map,
                    **{k: self.run.meta.get(k) for k in ("frames", "version", "started", "finished")},
                },
            }
        )

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2, allow_nan=False)


def _jsonable(obj):
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, bool | np.bool_):
        return bool(obj)
    if isinstance(obj, int | np.integer):
        return int(obj)
    if isinstance(obj, float | np.floating):
        return None if not math.isfinite(float(obj)) else float(obj)
    return obj


def _stat(fn, values: np.ndarray) -> float | None:
    values = values[np.isfinite(values)]
    return float(fn(values)) if len(values) else None


def _se(values: np.ndarray) -> float | None:
    values = values[np.isfinite(values)]
    if len(values) < 2:
        return None
    return float(np.std(values, ddof=1) / np.sqrt(len(values)))


def _rmse(values: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(values))))


def _per_frame(res: MethodResults) -> pd.DataFrame:
    """Per-frame error, containment and set-size columns of one method (vectorised)."""
    t = res.table.copy()
    x, y, yaw = (t[c].to_numpy(float) for c in ("easting_m", "northing_m", "yaw_rad"))
    gx, gy, gyaw = (t[c].to_numpy(float) for c in TRUTH_COLUMNS)
    lo, hi = t["theta_lo_rad"].to_numpy(float), t["theta_hi_rad"].to_numpy(float)
    geoms = t["geometry"].to_numpy(object)
    has_truth = np.isfinite(gx) & np.isfinite(gy) & np.isfinite(gyaw)
    t["has_truth"] = has_truth
    t["scored"] = has_truth if has_truth.any() else np.ones(len(t), dtype=bool)
    t["has_estimate"] = np.isfinite(x) & np.isfinite(y)
    t["has_set"] = np.array([g is not None for g in geoms], dtype=bool) if len(t) else np.zeros(0, bool)
    t["err_x_m"] = x - gx
    t["err_y_m"] = y - gy
    t["err_t_m"] = np.hypot(x - gx, y - gy)
    t["err_yaw_rad"] = wrap_angle(yaw - gyaw) if len(t) else np.zeros(0)
    theta_known = np.isfinite(lo) & np.isfinite(hi)
    in_yaw = np.where(theta_known, yaw_in_interval(gyaw, lo, hi), True)
    t["contains"] = contains_position(geoms, gx, gy) & in_yaw & has_truth
    small, large = rectangle_radii(geoms)
    t["small_radius_m"] = small
    t["large_radius_m"] = large
    t["theta_radius_rad"] = np.where(theta_known, 0.5 * (hi - lo), np.nan)
    t["protection_radius_m"] = protection_radius(geoms, x, y)
    return t


def _outside_feasible(t: pd.DataFrame, hybrid: pd.DataFrame) -> np.ndarray:
    """Per-frame 1.0 (outside the hybrid set), 0.0 (inside) or NaN (not judged) for the rows of ``t``."""
    h = hybrid.set_index("frame")
    idx = h.index.get_indexer(t["frame"].to_numpy())
    found = idx >= 0
    geoms = np.full(len(t), None, dtype=object)
    lo = np.full(len(t), np.nan)
    hi = np.full(len(t), np.nan)
    geoms[found] = h["geometry"].to_numpy(object)[idx[found]]
    lo[found] = h["theta_lo_rad"].to_numpy(float)[idx[found]]
    hi[found] = h["theta_hi_rad"].to_numpy(float)[idx[found]]
    x, y, yaw = (t[c].to_numpy(float) for c in ("easting_m", "northing_m", "yaw_rad"))
    judged = np.array([g is not None for g in geoms], dtype=bool) & t["has_estimate"].to_numpy()
    inside = contains_position(geoms, x, y)
    yaw_checked = np.isfinite(lo) & np.isfinite(hi) & np.isfinite(yaw)
    inside &= np.where(yaw_checked, yaw_in_interval(yaw, lo, hi), True)
    return np.where(judged, (~inside).astype(float), np.nan)


def _method_metrics(
    t: pd.DataFrame, stages: tuple[str, ...], is_set_method: bool, have_hybrid: bool,
    sets_table: pd.DataFrame | None = None,
) -> MethodMetrics:
    s = t[t["scored"].to_numpy()]
    truth = bool(s["has_truth"].any()) if len(s) else False
    status = s["status"].value_counts()
    est = s[s["has_estimate"].to_numpy()] if truth else s.iloc[0:0]
    et = est["err_t_m"].to_numpy(float)
    eyaw = np.abs(est["err_yaw_rad"].to_numpy(float))
    eyaw = np.rad2deg(eyaw[np.isfinite(eyaw)])
    sets = s[s["has_set"].to_numpy()]
    theta_r = s["theta_radius_rad"].to_numpy(float)
    ex = np.abs(est["err_x_m"].to_numpy(float))
    ey = np.abs(est["err_y_m"].to_numpy(float))
    rt = s["runtime_s"].to_numpy(float)
    of = s["outside_feasible"].to_numpy(float) if "outside_feasible" in s else np.zeros(0)
    of = of[np.isfinite(of)]
    integ = s[s["has_set"].to_numpy() & s["has_estimate"].to_numpy() & s["has_truth"].to_numpy()]
    mi = integ["err_t_m"].to_numpy(float) > integ["protection_radius_m"].to_numpy(float)
    return MethodMetrics(
        frames=int(len(s)),
        frames_ok=int(status.get("ok", 0)),
        frames_no_facades=int(status.get("no_facades", 0)),
        frames_empty_set=int(status.get("empty_set", 0)),
        frames_failed=int(status.get("failed", 0)),
        frames_with_estimate=int(s["has_estimate"].sum()),
        frames_with_set=int(len(sets)),
        has_ground_truth=truth,
        containment_pct=100.0 * float(s["contains"].mean()) if (is_set_method and truth and len(s)) else None,
        avg_small_side_radius_m=_stat(np.mean, sets["small_radius_m"].to_numpy(float)),
        avg_large_side_radius_m=_stat(np.mean, sets["large_radius_m"].to_numpy(float)),
        avg_orientation_radius_deg=_stat(np.mean, np.rad2deg(theta_r)),
        rmse_translation_m=_stat(_rmse, et),
        mean_translation_error_m=_stat(np.mean, et),
        median_translation_error_m=_stat(np.median, et),
        max_translation_error_m=_stat(np.max, et),
        mean_orientation_error_deg=_stat(np.mean, eyaw),
        max_orientation_error_deg=_stat(np.max, eyaw),
        outside_feasible_pct=(100.0 * float(of.mean())) if (have_hybrid and len(of)) else None,
        outside_feasible_frames=int(len(of)),
        mae_x_m=_stat(np.mean, ex),
        mae_x_se_m=_se(ex),
        mae_y_m=_stat(np.mean, ey),
        mae_y_se_m=_se(ey),
        misleading_information_pct=(100.0 * float(mi.mean())) if len(integ) else None,
        integrity_frames=int(len(integ)),
        mean_runtime_s=_stat(np.mean, rt),
        median_runtime_s=_stat(np.median, rt),
        max_runtime_s=_stat(np.max, rt),
        runtime_stages_s={st: _stat(np.mean, s[f"t_{st}_s"].to_numpy(float)) for st in stages},
        reinit_frames=_reinit_count(s),
        **_component_metrics(s, sets_table, truth),
    )


def _component_rows(t: pd.DataFrame, sets: pd.DataFrame) -> pd.DataFrame:
    """Per-frame ``n_components`` and ``in_component`` (truth inside one of them) of the rows of ``t``."""
    frame = sets["frame"].to_numpy(np.int64)
    geoms = sets["geometry"].to_numpy(object)
    idx = pd.Index(t["frame"].to_numpy(np.int64)).get_indexer(frame)
    ok = idx >= 0
    gx, gy, gyaw = (t[c].to_numpy(float)[idx[ok]] for c in TRUTH_COLUMNS)
    inside = np.zeros(len(frame), dtype=bool)
    if ok.any():
        inside[ok] = contains_position(geoms[ok], gx, gy) & yaw_in_interval(
            gyaw, sets["theta_lo_rad"].to_numpy(float)[ok], sets["theta_hi_rad"].to_numpy(float)[ok])
    n = np.bincount(idx[ok], minlength=len(t))
    hit = np.bincount(idx[ok], weights=inside[ok].astype(float), minlength=len(t)) > 0
    return pd.DataFrame({"n_components": n[:len(t)], "in_component": hit[:len(t)]}, index=t.index)


def _component_metrics(s: pd.DataFrame, sets: pd.DataFrame | None, truth: bool) -> dict[str, Any]:
    if sets is None or not len(s):
        return {}
    c = _component_rows(s, sets)
    n = c["n_components"].to_numpy()
    unique = n == 1
    first = int(np.argmax(unique)) if unique.any() else None
    has_truth = s["has_truth"].to_numpy(bool)
    wrong = unique & has_truth & ~c["in_component"].to_numpy(bool)
    return {
        "components_containment_pct": 100.0 * float(c["in_component"].mean()) if truth else None,
        "mean_components": float(n.mean()),
        "max_components": int(n.max()),
        "single_set_pct": 100.0 * float(unique.mean()),
        "frames_until_unique": first,
        "wrong_unique_frames": int(wrong.sum()) if truth else None,
    }


def _reinit_count(s: pd.DataFrame) -> int | None:
    """Number of scored frames with ``reinit`` = 1 (a tracker's set re-initialised from the prior)."""
    if "reinit" not in s.columns:
        return None
    v = pd.to_numeric(s["reinit"], errors="coerce").to_numpy(float)
    return int(np.nansum(v > 0))


def _locations(t: pd.DataFrame) -> tuple[LocationMAE, ...]:
    if "location" not in t.columns:
        return ()
    s = t[t["scored"].to_numpy() & t["has_truth"].to_numpy() & t["has_estimate"].to_numpy()]
    s = s[s["location"].notna() & (s["location"].astype(str).str.strip() != "")]
    out = []
    for loc, g in s.groupby(s["location"].astype(str).str.strip(), sort=True):
        ex = np.abs(g["err_x_m"].to_numpy(float))
        ey = np.abs(g["err_y_m"].to_numpy(float))
        out.append(LocationMAE(str(loc), len(g), _stat(np.mean, ex), _se(ex), _stat(np.mean, ey), _se(ey)))
    return tuple(out)


def _association(results: Results, per_frame: dict[str, pd.DataFrame]) -> dict[str, dict[str, Any]]:
    """Association metrics of the methods that record their matches, on a simulated drive that records its
    facade hits (``evaluation/association.py``); the per-frame counts join ``per_frame`` as ``assoc_seen``,
    ``assoc_seen_matched``, ``assoc_seen_primary``, ``assoc_matches``, ``assoc_correct``, ``assoc_unknown``."""
    if not any("match_facades" in t.columns for t in per_frame.values()):
        return {}
    from .association import association_metrics, load_truth, per_frame_association

    truth = load_truth(results.run.dataset, results.run.results_dir)
    if truth is None:
        return {}
    out = {}
    for name, t in per_frame.items():
        per = per_frame_association(t, truth, results.run.config)
        if per is None:
            continue
        out[name] = association_metrics(per)
        cols = per.rename(columns={"seen": "assoc_seen", "seen_matched": "assoc_seen_matched",
                                   "seen_primary": "assoc_seen_primary",
                                   "matches": "assoc_matches", "correct": "assoc_correct",
                                   "unknown": "assoc_unknown"}).set_index("frame")
        for c in cols.columns:
            t[c] = t["frame"].map(cols[c])
    return out


def compute_metrics(results: Results) -> Metrics:
    """DESIGN §5's metrics of every method of a loaded results directory (see the module docstring for
    which frames enter each metric)."""
    per_frame = {name: _per_frame(res) for name, res in results.methods.items()}
    assoc = _association(results, per_frame)
    hybrid = per_frame.get("hybrid")
    have_hybrid = hybrid is not None and bool(hybrid["has_set"].any())
    methods: dict[str, MethodMetrics] = {}
    locations: dict[str, tuple[LocationMAE, ...]] = {}
    for name, t in per_frame.items():
        if have_hybrid:
            t["outside_feasible"] = _outside_feasible(t, hybrid)
        else:
            t["outside_feasible"] = np.nan
        # a set method writes polygons, or says its set came out empty: a hybrid run whose every frame is
        # empty_set has containment 0 %, not "not applicable"
        is_set = bool(t["has_set"].any() or (t["status"] == "empty_set").any())
        methods[name] = _method_metrics(t, results.methods[name].stages, is_set, have_hybrid,
                                        results.methods[name].sets)
        if name in assoc:
            methods[name] = replace(methods[name], association=assoc[name])
        locs = _locations(t)
        if locs:
            locations[name] = locs
    stages = {name: res.stages for name, res in results.methods.items()}
    sets = {name: res.sets for name, res in results.methods.items() if res.sets is not None}
    return Metrics(results.run, methods, per_frame, stages, locations, sets)


def consistency_notes(metrics: Metrics) -> list[str]:
    """Things in the result files a reader of the tables should know (one sentence each): stage times that
    add up to more than the method's ``runtime_s`` (stages computed once and shared with another method),
    methods without any scored estimate."""
    notes = []
    for name, m in metrics.methods.items():
        stage_sum = sum(v for v in m.runtime_stages_s.values() if v is not None)
        if m.mean_runtime_s is not None and stage_sum > 1.05 * m.mean_runtime_s + 1e-6:
            notes.append(
                f"{name}: its t_<stage>_s columns add up to {stage_sum:.3g} s per frame on average, more "
                f"than its runtime_s ({m.mean_runtime_s:.3g} s): the stages were timed once and are shared "
                "with another method, so runtime_s alone is not this method's full cost"
            )
        if m.frames and not m.frames_with_estimate:
            notes.append(f"{name}: no scored frame has an estimate; its error metrics are empty")
    return notes


def evaluate(results_dir: Path) -> Metrics:
    """Read a results directory and compute every metric of DESIGN §5 from its files alone."""
    return compute_metrics(load_results(Path(results_dir)))


#: The metric keys DESIGN §5 fixes (``runtime_<stage>_s`` come on top, one per stage).
METRIC_KEYS = (
    "frames",
    "frames_ok",
    "containment_pct",
    "avg_small_side_radius_m",
    "avg_large_side_radius_m",
    "avg_orientation_radius_deg",
    "rmse_translation_m",
    "mean_translation_error_m",
    "median_translation_error_m",
    "mean_orientation_error_deg",
    "max_translation_error_m",
    "max_orientation_error_deg",
    "outside_feasible_pct",
    "mae_x_m",
    "mae_y_m",
    "mean_runtime_s",
    "median_runtime_s",
)
