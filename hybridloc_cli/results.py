"""Results files (DESIGN §3): ``run.json``, ``config.yaml`` and ``<method>/estimates.csv``.

``estimates.csv`` is appended one row per frame as the frame finishes and flushed at once, so a crash loses
nothing and ``--resume`` continues where the run stopped. Columns, in this order::

    frame,timestamp_s,status,easting_m,northing_m,yaw_rad,theta_lo_rad,theta_hi_rad,polygon_wkt,runtime_s,
    gt_easting_m,gt_northing_m,gt_yaw_rad,message,t_<stage>_s…,<extra columns>…

Coordinates are absolute in ``run.json["crs"]``; ``polygon_wkt`` is written with 6 decimals (1 µm, far below
the 1 mm containment tolerance of ``eval``); empty cells mean "not applicable / unknown".
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .errors import ResultsError
from .types import Estimate, Pose2

BASE_COLUMNS = (
    "frame",
    "timestamp_s",
    "status",
    "easting_m",
    "northing_m",
    "yaw_rad",
    "theta_lo_rad",
    "theta_hi_rad",
    "polygon_wkt",
    "runtime_s",
)
TRUTH_COLUMNS = ("gt_easting_m", "gt_northing_m", "gt_yaw_rad")


def columns_for(stages: Sequence[str], extra: Sequence[str] = ()) -> list[str]:
    """The header of a method's estimates.csv."""
    return [*BASE_COLUMNS, *TRUTH_COLUMNS, "message", *(f"t_{s}_s" for s in stages), *extra]


def _num(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, bool):
        return "1" if v else "0"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return "" if math.isnan(v) else repr(v)
    return str(v)


def polygon_to_wkt(geom) -> str:
    if geom is None or geom.is_empty:
        return ""
    import shapely

    return shapely.to_wkt(geom, rounding_precision=6, trim=True)


def estimate_row(est: Estimate, truth: Pose2 | None, stages: Sequence[str], extra: Sequence[str]) -> list[str]:
    row = [
        str(est.frame),
        _num(float(est.timestamp_s)),
        est.status,
        _num(float(est.x)),
        _num(float(est.y)),
        _num(float(est.yaw)),
        _num(float(est.theta_lo)),
        _num(float(est.theta_hi)),
        polygon_to_wkt(est.polygon),
        _num(float(est.runtime_s)),
    ]
    if truth is not None:
        row += [_num(float(truth.x)), _num(float(truth.y)), _num(float(truth.yaw))]
    else:
        row += ["", "", ""]
    row.append(" ".join(est.message.split()))
    row += [_num(float(est.stages[s])) if s in est.stages else "" for s in stages]
    row += [_num(est.extra.get(c)) for c in extra]
    return row


class EstimatesWriter:
    """Appends rows to ``<method>/estimates.csv``, one flushed line per frame."""

    def __init__(self, path: Path, stages: Sequence[str], extra: Sequence[str] = ()) -> None:
        self.path = Path(path)
        self.stages = tuple(stages)
        self.extra = tuple(extra)
        header = columns_for(self.stages, self.extra)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        exists = self.path.exists() and self.path.stat().st_size > 0
        if exists:
            _truncate_partial_line(self.path)
            with self.path.open(newline="") as f:
                found = next(csv.reader(f), None)
            if found != header:
                raise ResultsError(
                    f"{self.path}: header {','.join(found or [])!r} does not match this method's columns "
                    f"{','.join(header)!r}; cannot resume into it"
                )
        self._fh = self.path.open("a", newline="")
        self._csv = csv.writer(self._fh, lineterminator="\n")
        if not exists:
            self._csv.writerow(header)
            self._fh.flush()

    def write(self, est: Estimate, truth: Pose2 | None) -> None:
        self._csv.writerow(estimate_row(est, truth, self.stages, self.extra))
        self._fh.flush()
        os.fsync(self._fh.fileno())

    def close(self) -> None:
        self._fh.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


SETS_COLUMNS = ("frame", "component", "theta_lo_rad", "theta_hi_rad", "polygon_wkt", "score")


class SetsWriter:
    """Appends ``<method>/sets.csv`` rows (DESIGN §3): one row per disjoint set of a frame, flushed with the
    frame. Opening it for a resumed run keeps only the rows of ``finished`` frames (a crash between a frame's
    sets and its estimates row would otherwise leave them twice)."""

    def __init__(self, path: Path, finished: set[int] | None = None) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        exists = self.path.exists() and self.path.stat().st_size > 0
        if exists:
            _truncate_partial_line(self.path)
            with self.path.open(newline="") as f:
                rows = list(csv.reader(f))
            if not rows or tuple(rows[0]) != SETS_COLUMNS:
                raise ResultsError(
                    f"{self.path}: header does not match {','.join(SETS_COLUMNS)!r}; cannot resume into it")
            keep = [r for r in rows[1:] if r and finished is not None and int(r[0]) in finished]
            with self.path.open("w", newline="") as f:
                w = csv.writer(f, lineterminator="\n")
                w.writerow(SETS_COLUMNS)
                w.writerows(keep)
        self._fh = self.path.open("a", newline="")
        self._csv = csv.writer(self._fh, lineterminator="\n")
        if not exists:
            self._csv.writerow(SETS_COLUMNS)
            self._fh.flush()

    def write(self, est: Estimate) -> None:
        for k, c in enumerate(est.components):
            self._csv.writerow([str(est.frame), str(k), _num(float(c.theta_lo)), _num(float(c.theta_hi)),
                                polygon_to_wkt(c.polygon), _num(float(c.score))])
        self._fh.flush()
        os.fsync(self._fh.fileno())

    def close(self) -> None:
        self._fh.close()


def read_sets(path: Path):
    """Read a sets.csv into a pandas DataFrame (columns of :data:`SETS_COLUMNS`)."""
    import pandas as pd

    path = Path(path)
    if not path.exists():
        raise ResultsError(f"{path}: sets file not found")
    try:
        df = pd.read_csv(path, dtype={"polygon_wkt": str})
    except Exception as exc:  # pandas raises several types for malformed CSV
        raise ResultsError(f"{path}: not a readable sets CSV ({exc})") from None
    missing = [c for c in SETS_COLUMNS[:5] if c not in df.columns]
    if missing:
        raise ResultsError(f"{path}: missing column(s) {', '.join(missing)} (DESIGN §3)")
    import shapely

    wkt = df["polygon_wkt"].fillna("").to_numpy(str)
    try:
        geoms = shapely.from_wkt(wkt)
    except shapely.errors.GEOSException as exc:
        raise ResultsError(f"{path}: polygon_wkt is not valid WKT ({exc})") from None
    kinds = shapely.get_type_id(geoms)
    bad = np.flatnonzero(kinds != 3)  # 3 = POLYGON
    if len(bad):
        raise ResultsError(f"{path}: line {int(bad[0]) + 2}: polygon_wkt must be one POLYGON per row (DESIGN §3)")
    df["geometry"] = geoms
    return df


def _truncate_partial_line(path: Path) -> None:
    """Drop a last line without its newline (a crash in the middle of a write)."""
    data = path.read_bytes()
    if data and not data.endswith(b"\n"):
        cut = data.rfind(b"\n") + 1
        with path.open("r+b") as f:
            f.truncate(cut)


def finished_frames(path: Path) -> set[int]:
    """Frame numbers already written to an estimates.csv (empty when the file does not exist)."""
    path = Path(path)
    if not path.exists():
        return set()
    data = path.read_bytes()
    if data and not data.endswith(b"\n"):
        data = data[: data.rfind(b"\n") + 1]
    rows = csv.reader(io.StringIO(data.decode()))
    header = next(rows, None)
    if header is None:
        return set()
    if header[:1] != ["frame"]:
        raise ResultsError(f"{path}: expected a header starting with 'frame'")
    return {int(r[0]) for r in rows if r}


def read_estimates(path: Path):
    """Read an estimates.csv into a pandas DataFrame (empty cells → NaN / empty string)."""
    import pandas as pd

    path = Path(path)
    if not path.exists():
        raise ResultsError(f"{path}: estimates file not found")
    try:
        df = pd.read_csv(path, dtype={"polygon_wkt": str, "message": str, "status": str}, keep_default_na=True)
    except Exception as exc:  # pandas raises several types for malformed CSV
        raise ResultsError(f"{path}: not a readable estimates CSV ({exc})") from None
    missing = [c for c in BASE_COLUMNS if c not in df.columns]
    if missing:
        raise ResultsError(f"{path}: missing column(s) {', '.join(missing)} (DESIGN §3)")
    df["polygon_wkt"] = df["polygon_wkt"].fillna("")
    if "message" in df.columns:
        df["message"] = df["message"].fillna("")
    return df


def write_json(path: Path, data: dict[str, Any]) -> None:
    tmp = Path(str(path) + ".tmp")
    tmp.write_text(json.dumps(data, indent=2, sort_keys=False) + "\n")
    tmp.replace(path)


def read_run_json(results_dir: Path) -> dict[str, Any]:
    path = Path(results_dir) / "run.json"
    if not path.exists():
        raise ResultsError(f"{results_dir}: no run.json (not a hybridloc results directory)")
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise ResultsError(f"{path}: not valid JSON ({exc.msg} at line {exc.lineno})") from None


def method_dirs(results_dir: Path) -> Iterable[Path]:
    """The method sub-directories that hold an estimates.csv, sorted by name."""
    return sorted(p.parent for p in Path(results_dir).glob("*/estimates.csv"))
