"""Builders of small results directories (DESIGN §3) for the eval tests, and checks of the builders.

The CSV is written here with the csv module, independently of the runner's writer, so that the eval tests
check the reader against the documented format rather than against another piece of our own code.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import shapely
from shapely import affinity
from shapely.geometry import Polygon, box

BASE = [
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
]
TRUTH = ["gt_easting_m", "gt_northing_m", "gt_yaw_rad"]

# Karlsruhe, UTM 32N
E0, N0 = 456_300.0, 5_427_400.0


def _cell(v) -> str:
    if v is None:
        return ""
    if isinstance(v, float | np.floating):
        return "" if np.isnan(v) else repr(float(v))
    if isinstance(v, np.integer):
        return str(int(v))
    if isinstance(v, shapely.Geometry):
        return "" if v.is_empty else shapely.to_wkt(v, rounding_precision=6, trim=True)
    return str(v)


def write_estimates(path: Path, rows: list[dict], stages=(), extra=()) -> Path:
    """Write one estimates.csv with DESIGN §3's column order; missing keys are empty cells."""
    path.parent.mkdir(parents=True, exist_ok=True)
    header = [*BASE, *TRUTH, "message", *(f"t_{s}_s" for s in stages), *extra]
    with path.open("w", newline="") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(header)
        for r in rows:
            r = dict(r)
            if "polygon" in r:
                r["polygon_wkt"] = r.pop("polygon")
            w.writerow([_cell(r.get(c)) for c in header])
    return path


def write_results(
    root: Path,
    methods: dict[str, list[dict]],
    *,
    stages: dict[str, tuple[str, ...]] | None = None,
    extra: dict[str, tuple[str, ...]] | None = None,
    run: dict | None = None,
    config: bool = True,
) -> Path:
    """A results directory: run.json, config.yaml, <method>/estimates.csv."""
    root.mkdir(parents=True, exist_ok=True)
    meta = {
        "crs": "EPSG:32632",
        "dataset": str(root / "dataset" / "2011_09_26_drive_0001_sync"),
        "map": None,
        "methods": list(methods),
        "frames": max((len(r) for r in methods.values()), default=0),
        "truth": "independent",
        "version": "0.1.0",
        "started": "2025-01-01T00:00:00+00:00",
        "finished": "2025-01-01T00:01:00+00:00",
    }
    meta.update(run or {})
    (root / "run.json").write_text(json.dumps(meta))
    if config:
        (root / "config.yaml").write_text(
            "seed: 0\nmap:\n  pos_bound_m: 1.8\n  angle_bound_deg: 4.5\nprior:\n  pos_radius_m: 5.0\n"
        )
    for name, rows in methods.items():
        write_estimates(
            root / name / "estimates.csv", rows, (stages or {}).get(name, ()), (extra or {}).get(name, ())
        )
    return root


def rotated_rect(cx: float, cy: float, half_a: float, half_b: float, angle_rad: float) -> Polygon:
    """A rectangle of half sides (half_a along the angle, half_b across) centred at (cx, cy)."""
    r = box(-half_a, -half_b, half_a, half_b)
    return affinity.translate(affinity.rotate(r, angle_rad, origin=(0, 0), use_radians=True), cx, cy)


HYBRID_STAGES = ("select", "iht", "contraction", "polygon", "lm")


def synthetic_run(root: Path, rng: np.random.Generator, n: int = 80, locations: bool = False) -> Path:
    """A realistic small run: a vehicle driving a loop (yaw crosses ±π), hybrid sets around the truth,
    the unbounded and MCL estimates, with a no_facades, an empty_set and a failed frame."""
    s = np.linspace(0.0, 1.0, n)
    ang = 2 * np.pi * s
    gx = E0 + 60 * np.cos(ang)
    gy = N0 + 30 * np.sin(ang)
    gyaw = np.arctan2(30 * np.cos(ang), -60 * np.sin(ang))  # direction of travel
    ts = 1_317_000_000.0 + 0.1 * np.arange(n)
    hybrid, unbounded, mcl, ekf = [], [], [], []
    locs = np.array(["A", "B", "C", "D"])[np.arange(n) * 4 // n]
    for i in range(n):
        truth = {"gt_easting_m": gx[i], "gt_northing_m": gy[i], "gt_yaw_rad": gyaw[i]}
        common = {"frame": i, "timestamp_s": ts[i], **truth}
        if locations:
            common["location"] = locs[i]
        stage_t = dict(zip((f"t_{k}_s" for k in HYBRID_STAGES), rng.uniform(0.005, 0.04, 5), strict=True))
        # the set: a rectangle across the street, the truth inside (offset ≤ 80 % of each half side)
        ha, hb = rng.uniform(2.5, 5.0), rng.uniform(0.5, 1.5)
        off = rng.uniform(-0.8, 0.8, 2) * [ha, hb]
        c, sn = np.cos(gyaw[i]), np.sin(gyaw[i])
        cx, cy = gx[i] - (c * off[0] - sn * off[1]), gy[i] - (sn * off[0] + c * off[1])
        poly = rotated_rect(cx, cy, ha, hb, gyaw[i])
        tr = np.deg2rad(rng.uniform(1.0, 3.0))
        t_off = rng.uniform(-0.8, 0.8) * tr
        lo, hi = gyaw[i] - t_off - tr, gyaw[i] - t_off + tr
        ex, ey = gx[i] + rng.normal(0, 0.25), gy[i] + rng.normal(0, 0.25)
        if not poly.contains(shapely.Point(ex, ey)):  # the bounded LM stays in the set
            ex, ey = gx[i], gy[i]
        eyaw = float(np.clip(gyaw[i] + rng.normal(0, np.deg2rad(0.3)), lo, hi))
        status = "ok"
        if i == 7:
            status, poly = "no_facades", box(gx[i] - 5, gy[i] - 5, gx[i] + 5, gy[i] + 5)
            lo, hi = gyaw[i] - np.deg2rad(10), gyaw[i] + np.deg2rad(10)
            ex, ey = gx[i] + 2.0, gy[i] - 1.0
        row = dict(
            common,
            status=status,
            easting_m=ex,
            northing_m=ey,
            yaw_rad=eyaw,
            theta_lo_rad=lo,
            theta_hi_rad=hi,
            polygon=poly,
            runtime_s=sum(stage_t.values()) + 0.002,
            **stage_t,
        )
        if i == 11:
            row.update(
                status="empty_set",
                easting_m=None,
                northing_m=None,
                yaw_rad=None,
                polygon=None,
                theta_lo_rad=None,
                theta_hi_rad=None,
            )
        if i == 13:
            row = dict(common, status="failed", runtime_s=0.01, message="LinAlgError: singular matrix")
        hybrid.append(row)
        ub = dict(
            common,
            status="ok",
            easting_m=gx[i] + rng.normal(0, 0.4),
            northing_m=gy[i] + rng.normal(0, 0.4),
            yaw_rad=gyaw[i] + rng.normal(0, np.deg2rad(0.5)),
            runtime_s=0.03,
        )
        if i % 9 == 4:
            ub["easting_m"] = gx[i] + 6.0  # diverged: outside every set
        unbounded.append(ub)
        mcl.append(
            dict(
                common,
                status="ok",
                easting_m=gx[i] + rng.normal(0, 0.8),
                northing_m=gy[i] + rng.normal(0, 0.8),
                yaw_rad=gyaw[i] + rng.normal(0, np.deg2rad(0.8)),
                runtime_s=rng.uniform(1.0, 1.5),
            )
        )
        ekf.append(
            dict(
                common,
                status="ok",
                easting_m=gx[i] + rng.normal(0, 0.05),
                northing_m=gy[i] + rng.normal(0, 0.1),
                yaw_rad=gyaw[i],
                runtime_s=0.036,
                t_predict_s=0.006,
                t_corners_s=0.02,
                t_fusion_s=0.01,
            )
        )
    extra = ("location",) if locations else ()
    return write_results(
        root,
        {"hybrid": hybrid, "unbounded": unbounded, "mcl": mcl, "ekf": ekf},
        stages={"hybrid": HYBRID_STAGES, "ekf": ("predict", "corners", "fusion")},
        extra={m: extra for m in ("hybrid", "unbounded", "mcl", "ekf")},
    )


def test_written_estimates_have_design_header_and_parse(tmp_path):
    """The builder writes DESIGN §3's columns in order and WKT that shapely reads back to the same set."""
    p = rotated_rect(E0, N0, 3.0, 1.0, 0.4)
    path = write_estimates(tmp_path / "m" / "estimates.csv", [{"frame": 0, "status": "ok", "polygon": p}])
    with path.open() as f:
        header, row = list(csv.reader(f))
    assert header[:10] == BASE
    back = shapely.from_wkt(row[BASE.index("polygon_wkt")])
    assert back.hausdorff_distance(p) < 1e-6  # 6 decimals = 1 µm


def test_synthetic_run_is_consistent(tmp_path, rng_seed):
    """Its hybrid sets contain the truth except on the empty_set and failed frames (so the eval tests know
    the answer)."""
    root = synthetic_run(tmp_path / "r", np.random.default_rng(rng_seed), n=40)
    with (root / "hybrid" / "estimates.csv").open() as f:
        rows = list(csv.DictReader(f))
    inside = [
        r["polygon_wkt"] != ""
        and shapely.from_wkt(r["polygon_wkt"]).contains(
            shapely.Point(float(r["gt_easting_m"]), float(r["gt_northing_m"]))
        )
        for r in rows
    ]
    assert [i for i, ok in enumerate(inside) if not ok] == [11, 13]
