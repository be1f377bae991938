"""The summary of ``hybridloc reproduce``: ``summary.md`` and ``summary.json``, a report over the sweep's
``runs.csv`` (mean ± sample standard deviation over the seeds), set beside the papers' numbers.

For each scenario of the plan (:mod:`.reproduce_plan`): its setting beside the paper's, our numbers in the
layout of the interval paper's Tables I–III with the paper's quoted beside them (``hybrid-track`` as a column
"beyond the paper"), the frames per status and the time per frame; for the indoor experiment the fusion paper's
Table 2, Fig. 10 (MAE per test location) and Fig. 13 (the EKF's sensor ablations). The metrics come from
``runs.csv``; what it does not hold — the MAE per location, each run's resolved configuration, the simulated
drive's facts — from the run and dataset directories it names (``runs/<run-id>/metrics.json``,
``config.yaml``, the dataset's ``scenario.yaml``).

``summary.json`` (DESIGN §3): ``{"scenarios": [{"name", "runs": {"main" | "all" | "imu_enc" | …:
{"methods": {METHOD: {metric: mean over seeds, metric + "_std": sample std (None for one seed)}}}}}], …}``.
"""

from __future__ import annotations

import json
import logging
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import pandas as pd
import yaml

from .. import __version__
from .metrics import order_methods
from .reproduce_plan import ReproducePlan, Scenario
from .tables import INTERVAL_ROWS, MISSING, display_name, format_value, render_dataframe

VIEW_RADIUS_M = 40.0


# ------------------------------------------------------------------------------------------------------
# The papers' numbers (quotations; text extractions in /work/shared/papers, see its README)
# ------------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class PaperTable:
    """One of the interval paper's Tables I–III, as printed: ``values[method][metric key]`` (keys of
    :data:`~hybridloc_cli.evaluation.tables.INTERVAL_ROWS`; "–" where the paper has a dash)."""

    number: str
    caption: str
    data: str
    map: str
    bounds: str
    sensor: str
    values: Mapping[str, Mapping[str, str]]


def _table(sets: Sequence[str], bounded: Sequence[str], unbounded: Sequence[str], mcl: Sequence[str]) -> dict:
    set_keys = [r.key for r in INTERVAL_ROWS[:4]]
    est_keys = [r.key for r in INTERVAL_ROWS[4:]]
    return {
        "hybrid": {**dict(zip(set_keys, sets, strict=True)), **dict(zip(est_keys, bounded, strict=True))},
        "unbounded": {**dict.fromkeys(set_keys, MISSING), **dict(zip(est_keys, unbounded, strict=True))},
        "mcl": {**dict.fromkeys(set_keys, MISSING), **dict(zip(est_keys, mcl, strict=True))},
    }


#: Interval paper, Tables I–III (§VII), quoted. Rows: encloses, smaller side, larger side, orientation radius;
#: translation RMSE, average orientation error, largest translation error, largest orientation error, outside.
PAPER_TABLES: dict[str, PaperTable] = {
    "I": PaperTable(
        "I",
        "TABLE I: Evaluation of T_1 with LOD2 Map.",
        "the authors' drive T_1 in Hanover",
        "LOD2 map",
        "map ± 0.9 m / ± 3.5°, initial pose ± 5 m / ± 10°",
        "Cepton Vista",
        _table(
            ["99.8 %", "0.91 m", "4.2 m", "1.8°"],
            ["0.237 m", "0.339°", "2.83 m", "2.921°", "0.0 %"],
            ["0.241 m", "0.343°", "2.994 m", "5.935°", "0.725 %"],
            ["0.81 m", "0.75°", "4.67 m", "6.1°", MISSING],
        ),
    ),
    "II": PaperTable(
        "II",
        "TABLE II: Evaluation of T_1 with OSM data.",
        "the authors' drive T_1 in Hanover",
        "OpenStreetMap",
        "map ± 1.8 m / ± 4.5°, initial pose ± 5 m / ± 10°",
        "Cepton Vista",
        _table(
            ["99.8 %", "1.79 m", "5.23 m", "2.39°"],
            ["0.615 m", "0.818°", "5.03 m", "6.54°", "0.0 %"],
            ["0.645 m", "0.843°", "8.137 m", "6.543°", "4.178 %"],
            ["0.85 m", "0.83°", "3.5 m", "3.92°", MISSING],
        ),
    ),
    "III": PaperTable(
        "III",
        "TABLE III: Evaluation of KITTI 0027 with OSM data.",
        "KITTI 2011_10_03_drive_0027 (Karlsruhe)",
        "OpenStreetMap",
        "map ± 2.5 m / ± 6.0°, initial pose ± 5 m / ± 10°",
        "Velodyne HDL-64E",
        _table(
            ["100 %", "1.94 m", "3.48 m", "2.7°"],
            ["1.12 m", "1.149°", "4.4 m", "9.99°", "0.0 %"],
            ["1.3 m", "1.78°", "6.5 m", "81.7°", "11.7 %"],
            ["1.18 m", "1.2°", "3.5 m", "2.4°", MISSING],
        ),
    ),
}

#: Interval paper §VII-A (runtime on an Intel Core i7-9850H laptop, dataset T_1), quoted, seconds.
PAPER_RUNTIME_S = {"hybrid": 0.098, "mcl": 1.3}
PAPER_RUNTIME_TEXT = (
    "The proposed method has an average execution time of 0.098 s. [...] the orientation contraction and "
    "polygon estimation only needs 44 ms while the map line selection with 0.041 s and the iHT with 0.046 s "
    "take "
    "the most time. In contrast to our method, the MCL with 400 particles needs 1.3 s for the same dataset"
)
#: Fusion paper, Table 2 (mean computation time per method), quoted, seconds.
FUSION_TABLE2_S = {"ekf": 0.036, "amcl": 0.112, "iamcl": 2.09}
#: Fusion paper §5.1 on Fig. 10 (the figure's bars are not in the text), quoted.
FUSION_FIG10_TEXT = (
    "Our method exhibits maximum localization errors of 0.052m in the X-axis and 0.105m in the Y-axis, which "
    "are lower than those of AMCL and IAMCL."
)
FUSION_FIG10_MAX_M = {"x": 0.052, "y": 0.105}
#: Fusion paper §5.3 on Fig. 13 (sensor ablation; the figure's bars are not in the text), summarised quotes.
FUSION_FIG13_TEXT = (
    "IMU+Enc, demonstrates increased X and Y errors across all locations [...] the IMU+Enc+RGB-D "
    "configuration "
    "significantly reduces localization errors, it still faces challenges in depth perception [...] the "
    "IMU+Enc+LiDAR setup illustrates improved localization accuracy [...] However, this setup lacks detailed "
    "feature recognition and fails to provide precise measurements at location C."
)
FUSION_SETTING = (
    "real robot Ubot in a lab (Fig. 6: SLAM map refined by hand; QR codes and corners as landmarks); test "
    "locations A–D; at each the robot rotates (ω = 0.3–0.8 rad/s) until it finds a landmark, then round "
    "trips "
    "along +Y (> 1 m and back) and −Y (2 m and back), five times; AMCL / IAMCL: differential-drive motion "
    "model, "
    "likelihood-field laser model, 10 000 particles (Table 1); fusion switch D_ther = 200 mm; sensor "
    "malfunction (depth error, spurious corners) at C (Fig. 11, 12)"
)



# ------------------------------------------------------------------------------------------------------
# Facts of the simulated drives
# ------------------------------------------------------------------------------------------------------
def view_coverage(
    data_dir: Path, sensor: str, map_cfg=None, radius_m: float = VIEW_RADIUS_M
) -> dict[str, Any]:
    """How often the simulated sensor had a building in view: the share of frames whose field of view (the
    sensor profile's azimuth range, out to ``radius_m``) meets a footprint of the scenario's published map.

    Parameters
    ----------
    data_dir : a scenario directory written by ``simulate`` (``scenario.yaml``, ``truth.csv``, the map).
    sensor : the LiDAR profile name (its ``azimuth_min_deg`` / ``azimuth_max_deg`` give the sector).

    Returns
    -------
    ``{"radius_m", "fov_deg", "frames", "share"}``; ``share`` in [0, 1].
    """
    import numpy as np
    import shapely

    from ..maps import load_map
    from ..sensors import get_profile
    from ..simulation.trajectory import fov_sectors

    meta = yaml.safe_load((data_dir / "scenario.yaml").read_text()) or {}
    bmap = load_map(data_dir / str(meta.get("map", "map.osm")), config=map_cfg)
    truth = pd.read_csv(data_dir / str(meta.get("truth", "truth.csv")))
    prof = get_profile(sensor)
    a0, a1 = np.deg2rad(prof.azimuth_min_deg), np.deg2rad(prof.azimuth_max_deg)
    xy = truth[["easting_m", "northing_m"]].to_numpy(float)
    sectors = fov_sectors(xy, truth["yaw_rad"].to_numpy(float), (a0, a1), radius_m)
    tree = shapely.STRtree([b.footprint for b in bmap.buildings])
    seen, _ = tree.query(sectors, predicate="intersects")
    n = len(truth)
    return {
        "radius_m": radius_m,
        "fov_deg": float(np.rad2deg(a1 - a0)),
        "frames": n,
        "share": float(len(np.unique(seen)) / n) if n else 0.0,
    }


def _quiet_view_coverage(data_dir: Path, sensor: str, cfg: Mapping[str, Any]) -> dict[str, Any]:
    """:func:`view_coverage` without the map reader's warnings (the simulation wrote them to its log)."""
    from ..config import build_config

    maps_log = logging.getLogger("hybridloc_cli.maps")
    level = maps_log.level
    maps_log.setLevel(logging.ERROR)
    try:
        return view_coverage(data_dir, sensor, build_config(dict(cfg)).map)
    finally:
        maps_log.setLevel(level)


SCENARIO_YAML_KEYS = (
    "map_error", "sensor", "prior_bounds", "map_bounds", "prior", "frames", "frames_count", "duration_s", "seed",
    "map_crs", "crs", "parameters", "odometry_bounds",
)


def _dataset_facts(data_dir: Path) -> dict[str, Any]:
    """``scenario.yaml``'s settings and ``statistics.yaml`` of a simulated dataset directory."""
    facts: dict[str, Any] = {}
    p = data_dir / "scenario.yaml"
    if p.exists():
        meta = yaml.safe_load(p.read_text()) or {}
        facts["scenario_yaml"] = {k: meta.get(k) for k in SCENARIO_YAML_KEYS if k in meta}
    s = data_dir / "statistics.yaml"
    if s.exists():
        facts["statistics"] = yaml.safe_load(s.read_text()) or {}
    return facts


# ------------------------------------------------------------------------------------------------------
# Mean ± std over seeds
# ------------------------------------------------------------------------------------------------------
def _num(v: Any) -> float | None:
    if v is None or isinstance(v, bool):
        return None
    try:
        f = float(v)
    except (TypeError, ValueError):
        return None
    return f if math.isfinite(f) else None


def mean_std(values: Sequence[Any]) -> tuple[float | None, float | None]:
    """Mean and sample standard deviation (ddof = 1; None for fewer than two values) of the finite values."""
    xs = [x for x in (_num(v) for v in values) if x is not None]
    if not xs:
        return None, None
    m = sum(xs) / len(xs)
    if len(xs) < 2:
        return m, None
    return m, math.sqrt(sum((x - m) ** 2 for x in xs) / (len(xs) - 1))


def _aggregate(rows: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """``{metric: mean, metric + "_std": std}`` over rows (one per seed) of numeric metrics."""
    keys = list(dict.fromkeys(k for r in rows for k in r))
    out: dict[str, Any] = {}
    for k in keys:
        vals = [r.get(k) for r in rows]
        if not any(_num(v) is not None for v in vals):
            continue
        out[k], out[f"{k}_std"] = mean_std(vals)
    return out


def _runs_table(runs_csv: Path) -> pd.DataFrame:
    df = pd.read_csv(runs_csv)
    return df[df.status == "ok"]


def _method_metrics(ok: pd.DataFrame, dataset: str) -> tuple[dict[str, dict[str, Any]], list[int]]:
    """Per method of ``dataset``'s finished runs: every numeric metric of ``runs.csv`` as mean / std over seeds."""
    part = ok[ok.dataset == dataset]
    skip = {"run_id", "dataset", "seed", "method", "status", "message"}
    cols = [c for c in part.columns if c not in skip and pd.api.types.is_numeric_dtype(part[c])]
    out: dict[str, dict[str, Any]] = {}
    for method in order_methods(part.method.unique()):
        rows = part[part.method == method]
        out[method] = {"seeds": int(rows.seed.nunique())}
        for c in cols:
            m, s = mean_std(rows[c].tolist())
            if m is not None:
                out[method][c], out[method][f"{c}_std"] = m, s
    return out, sorted(int(s) for s in part.seed.unique())


def _locations(run_dirs: Sequence[Path]) -> dict[str, dict[str, dict[str, Any]]]:
    """MAE per test location (``metrics.json`` ``locations``), mean / std over the runs (seeds)."""
    per: dict[str, dict[str, list[Mapping[str, Any]]]] = {}
    for d in run_dirs:
        p = d / "metrics.json"
        if not p.exists():
            continue
        for method, locs in (json.loads(p.read_text()).get("locations") or {}).items():
            for loc, v in locs.items():
                per.setdefault(method, {}).setdefault(loc, []).append(v)
    return {m: {loc: {**_aggregate(vs), "seeds": len(vs)} for loc, vs in locs.items()} for m, locs in per.items()}


def _now() -> str:
    return datetime.now(UTC).isoformat(timespec="seconds")


def _rel(path: Path, base: Path) -> str:
    try:
        return Path(path).resolve().relative_to(base.resolve()).as_posix()
    except ValueError:
        return str(path)


@dataclass(frozen=True)
class RunOutcome:
    """One run of the sweep as the summary sees it (from its record)."""

    run_id: str
    dataset: str
    seed: int
    status: str  # ok | failed
    message: str
    seconds: float
    reused: bool  # finished in an earlier invocation


def _scenario_entry(sc: Scenario, out: Path, ok: pd.DataFrame, outcomes: Sequence[RunOutcome]) -> dict[str, Any]:
    mine = [o for o in outcomes if any(o.dataset == r.dataset for r in sc.runs)]
    failed = [o for o in mine if o.status != "ok"]
    if failed:
        status = f"failed: {len(failed)} of {len(mine)} runs"
        message = "; ".join(f"{o.run_id}: {o.message}" for o in failed)
    elif mine and all(o.reused for o in mine):
        status, message = "up to date", ""
    elif any(o.reused for o in mine):
        status, message = "continued", ""
    else:
        status, message = "computed", ""
    entry: dict[str, Any] = {
        "name": sc.name,
        "kind": sc.kind,
        "status": status,
        "message": message,
        "compute_s": sum(o.seconds for o in mine),
        "notes": list(sc.notes),
        "seeds": sorted({o.seed for o in mine if o.status == "ok"}),
    }
    runs: dict[str, Any] = {}
    first_data: Path | None = None
    coverage: list[dict[str, Any]] = []
    for r in sc.runs:
        done = [o for o in mine if o.dataset == r.dataset and o.status == "ok"]
        dirs = [out / "runs" / o.run_id for o in done]
        run: dict[str, Any] = {
            "config": f"configs/{r.config}",
            "label": f"{r.sensors}, {r.label}" if r.sensors else r.label,
            "dataset": r.dataset,
            "run_ids": [o.run_id for o in done],
            "reports": [_rel(d / "report.md", out) for d in dirs if (d / "report.md").exists()],
        }
        if done:
            methods, seeds = _method_metrics(ok, r.dataset)
            run["methods"] = methods
            run["seeds"] = seeds
            run["locations"] = _locations(dirs)
            cfg = yaml.safe_load((dirs[0] / "config.yaml").read_text()) or {}
            run["bounds"] = {
                "map": {k: (cfg.get("map") or {}).get(k) for k in ("pos_bound_m", "angle_bound_deg")},
                "prior": {k: (cfg.get("prior") or {}).get(k) for k in ("pos_radius_m", "yaw_radius_deg")},
            }
            run["resolved_config"] = cfg
            meta = json.loads((dirs[0] / "run.json").read_text())
            run["frames"] = meta.get("frames")
            run["sensor"] = meta.get("sensor")
            if first_data is None:
                first_data = Path(str(meta.get("dataset")))
            if sc.kind == "outdoor" and r.key == "main":
                for d in dirs:
                    data_dir = Path(str(json.loads((d / "run.json").read_text()).get("dataset")))
                    if (data_dir / "scenario.yaml").exists():
                        coverage.append(_quiet_view_coverage(data_dir, sc.sensor or "hdl64", cfg))
        runs[r.key] = run
    entry["runs"] = runs
    if first_data is not None:
        entry.update(_dataset_facts(first_data))
    if coverage:
        share, share_std = mean_std([c["share"] for c in coverage])
        entry["view_coverage"] = {**coverage[0], "share": share, "share_std": share_std, "seeds": len(coverage)}
    if sc.kind == "outdoor":
        lengths = []
        for o in mine:
            if o.status == "ok" and o.dataset == sc.runs[0].dataset:
                meta = json.loads((out / "runs" / o.run_id / "run.json").read_text())
                s = Path(str(meta.get("dataset"))) / "statistics.yaml"
                if s.exists():
                    lengths.append((yaml.safe_load(s.read_text()) or {}).get("path_length_m"))
        entry.update(
            table=sc.table,
            map=sc.map_label,
            map_file=str(sc.map_file) if sc.map_file else None,
            map_error=sc.map_error,
            sensor=sc.sensor,
            path_length_m=mean_std(lengths)[0],
            paper=PAPER_TABLES[sc.table].values,
            paper_caption=PAPER_TABLES[sc.table].caption,
        )
    else:
        entry.update(scenario="ubot-lab", locations=list(sc.locations), repeats=sc.repeats)
    return entry


def build_summary(
    out: Path,
    the_plan: ReproducePlan,
    outcomes: Sequence[RunOutcome],
    *,
    seconds: float,
    workers: int,
) -> dict[str, Any]:
    """The content of ``summary.json`` (and what :func:`render_summary` lays out), from ``out/runs.csv`` and the
    run directories it names."""
    runs_csv = out / "runs.csv"
    ok = _runs_table(runs_csv) if runs_csv.exists() else pd.DataFrame(columns=["dataset", "method", "seed"])
    scenarios = [_scenario_entry(sc, out, ok, outcomes) for sc in the_plan.scenarios]
    return {
        "version": __version__,
        "finished": _now(),
        "experiment": str(the_plan.experiment_file),
        "seeds": list(the_plan.seeds),
        "frames": the_plan.frames,
        "short": the_plan.short,
        "workers": workers,
        "data": the_plan.data_note,
        "seconds_this_invocation": seconds,
        "compute_seconds_total": sum(s["compute_s"] for s in scenarios),
        "runs": {"total": len(outcomes), "reused": sum(o.reused for o in outcomes),
                 "failed": sum(o.status != "ok" for o in outcomes)},
        "scenarios": scenarios,
        "skipped": [{"what": w, "why": y} for w, y in the_plan.skipped],
        "paper": {
            "interval_runtime_s": PAPER_RUNTIME_S,
            "fusion_table2_s": FUSION_TABLE2_S,
            "fusion_fig10_max_mae_m": FUSION_FIG10_MAX_M,
        },
    }


# ------------------------------------------------------------------------------------------------------
# summary.md
# ------------------------------------------------------------------------------------------------------
def fmt_pm(d: Mapping[str, Any], key: str, unit: str) -> str:
    """``d[key]`` ± ``d[key + "_std"]`` as the papers print the unit ('0.237 ± 0.012 m', '99.8 ± 0.2 %')."""
    mean, std = _num(d.get(key)), _num(d.get(f"{key}_std"))
    if mean is None:
        return MISSING
    if std is None or unit == "count":
        return format_value(mean, unit)
    if unit == "pct":
        return f"{mean:.1f} ± {std:.1f} %"
    if unit == "s":
        return f"{format_value(mean, 's')} ± {format_value(std, 's')}"
    return format_value(mean, unit, std)


def _bounds_text(run: Mapping[str, Any]) -> str:
    b = run.get("bounds") or {}
    mp, pr = b.get("map") or {}, b.get("prior") or {}
    return (
        f"map ± {mp.get('pos_bound_m')} m / ± {mp.get('angle_bound_deg')}°, "
        f"prior ± {pr.get('pos_radius_m')} m / ± {pr.get('yaw_radius_deg')}°"
    )


def _interval_frame(methods: Mapping[str, Mapping[str, Any]], paper: Mapping[str, Mapping[str, str]]):
    """Rows of Tables I–III; per method our column (mean ± std over seeds), the paper's beside it where the
    paper has one."""
    cols: dict[str, list[str]] = {}
    for m in order_methods(methods):
        d = methods[m]
        cols[f"{display_name(m)} — ours"] = [fmt_pm(d, r.key, r.unit) for r in INTERVAL_ROWS]
        if m in paper:
            cols[f"{display_name(m)} — paper"] = [paper[m].get(r.key, MISSING) for r in INTERVAL_ROWS]
    return pd.DataFrame(cols, index=[r.label for r in INTERVAL_ROWS])


def _count(d: Mapping[str, Any], key: str) -> str:
    v = _num(d.get(key))
    if v is None:
        return "0"
    return str(int(v)) if abs(v - round(v)) < 1e-9 else f"{v:.1f}"


def _status_frame(methods: Mapping[str, Mapping[str, Any]]):
    rows = [
        ("frames", "Frames scored"),
        ("frames_ok", "ok"),
        ("frames_no_facades", "no_facades"),
        ("frames_empty_set", "empty_set"),
        ("frames_failed", "failed"),
    ]
    cols = {display_name(m): [_count(methods[m], k) for k, _ in rows] for m in order_methods(methods)}
    return pd.DataFrame(cols, index=[label for _, label in rows])


def _time_frame(methods: Mapping[str, Mapping[str, Any]], paper_s: Mapping[str, float], paper_label: str):
    rows = []
    for m in order_methods(methods):
        d = methods[m]
        p = paper_s.get(m)
        rows.append(
            {
                "Method": display_name(m),
                "mean (ours)": fmt_pm(d, "mean_runtime_s", "s"),
                "median (ours)": fmt_pm(d, "median_runtime_s", "s"),
                "largest (ours)": fmt_pm(d, "max_runtime_s", "s"),
                paper_label: format_value(p, "s") if p is not None else MISSING,
            }
        )
    return pd.DataFrame(rows).set_index("Method")


def _stage_line(d: Mapping[str, Any]) -> str:
    parts = []
    for stage in ("boxes", "select", "hough", "orientation", "polygon", "optimize"):
        v = _num(d.get(f"runtime_{stage}_s"))
        if v is not None:
            parts.append(f"{stage} {format_value(v, 's')}")
    return ", ".join(parts)


def _location_frame(per_config: Mapping[str, Mapping[str, Any]]):
    """MAE x / y per test location (A–D; transit frames left out) and column: mean ± std over seeds, or with
    one seed ± the standard error over the location's frames."""
    locs = sorted({loc for col, locd in per_config.items() for loc in locd if loc != "transit"})
    index, cols = [], {c: [] for c in per_config}
    for loc in locs:
        for axis in ("x", "y"):
            index.append(f"{loc} {axis}")
            for c, locd in per_config.items():
                e = locd.get(loc)
                if not e:
                    cols[c].append(MISSING)
                elif _num(e.get(f"mae_{axis}_m_std")) is not None:
                    cols[c].append(fmt_pm(e, f"mae_{axis}_m", "m"))
                else:
                    cols[c].append(format_value(_num(e.get(f"mae_{axis}_m")), "m", _num(e.get(f"mae_{axis}_se_m"))))
    return pd.DataFrame(cols, index=index) if index else None


def _coverage_text(cov: Mapping[str, Any] | None) -> str:
    if not cov:
        return "?"
    fov = "360°" if cov["fov_deg"] >= 359.9 else f"± {cov['fov_deg'] / 2:g}°"
    spread = f" ± {100 * cov['share_std']:.0f}" if _num(cov.get("share_std")) is not None else ""
    return (
        f"{100 * cov['share']:.0f}{spread} % of the frames have a mapped building within {cov['radius_m']:g} m in "
        f"the sensor's field of view ({fov})"
    )


def _machine(workers: int) -> str:
    cpus = os.cpu_count() or 0
    at_once = f"{workers} worker(s) at a time" if workers else "computed in an earlier invocation"
    return (
        f"wall time per frame on this machine ({cpus} CPUs, possibly shared with other work), one run per "
        f"worker process, {at_once}"
    )


def _seeds_text(run: Mapping[str, Any]) -> str:
    seeds = run.get("seeds") or []
    n = len(seeds)
    return f"{n} seed{'s' if n != 1 else ''} ({', '.join(map(str, seeds))})" if n else "no seeds"


def _reports(run: Mapping[str, Any]) -> str:
    return ", ".join(f"[seed {s}]({p})" for s, p in zip(run.get("seeds") or [], run.get("reports") or [],
                                                          strict=False)) or "–"


def _outdoor_section(s: Mapping[str, Any], k: int, workers: int) -> list[str]:
    run = s["runs"]["main"]
    facts = s.get("scenario_yaml") or {}
    lines = [f"## {k}. `{s['name']}` — interval paper Table {s['table']} setting", ""]
    me = facts.get("map_error") or {}
    pb = facts.get("prior_bounds") or {}
    ob = facts.get("odometry_bounds")
    paper = PAPER_TABLES[s["table"]]
    length = f", {s['path_length_m']:.0f} m on average" if _num(s.get("path_length_m")) is not None else ""
    if isinstance(ob, Mapping) and all(k in ob for k in ("trans_bound_frac", "trans_bound_m", "yaw_bound_deg")):
        odometry = (
            f"dead-reckoned, per-step errors within {100 * float(ob['trans_bound_frac']):g} % + "
            f"{float(ob['trans_bound_m']):g} m and {float(ob['yaw_bound_deg']):g}° (declared; drawn at ≤ 80 % of "
            "them), the same for every method"
        )
    else:
        odometry = "near-exact OXTS velocities (no declared bounds)"
    lines += [
        "| setting | ours | paper |",
        "| --- | --- | --- |",
        f"| data | simulated drives, {facts.get('frames', '?')} frames at 10 Hz{length}, "
        f"{_seeds_text(run)} | {paper.data} |",
        f"| map | {s['map']} | {paper.map} |",
        f"| map error | simulated: `{me.get('model', s['map_error'])}` model within ± "
        f"{me.get('pos_bound_m', '?')} m, ± {me.get('angle_bound_deg', '?')}° | the real map's |",
        f"| bounds the methods assume | {_bounds_text(run) if 'bounds' in run else '?'} | {paper.bounds} |",
        f"| prior | simulated GNSS: truth displaced within ± {pb.get('pos_radius_m', '?')} m, "
        f"± {pb.get('yaw_radius_deg', '?')}° | GNSS, ± 5 m / ± 10° |",
        f"| odometry | {odometry} | the vehicle's |",
        f"| sensor | {s['sensor']} (simulated) | {paper.sensor} |",
        f"| buildings in view | {_coverage_text(s.get('view_coverage'))} | – |",
        f"| configuration | `{run['config']}` | MCL: 400 particles, uniform in the first prior |",
        "",
    ]
    if s["status"].startswith("failed"):
        lines += [f"**Failed:** {s['message']}", ""]
    if "methods" not in run:
        return lines + ["No results (no run of this scenario finished).", ""]
    methods = run["methods"]
    lines += [
        f"**Ours beside the paper's {paper.caption}** (ours: mean ± sample standard deviation over "
        f"{_seeds_text(run)}; paper columns are quotations of the paper; '–' = not applicable; "
        "`hybrid-track` is beyond the paper: its future work, tracking the set with the odometry)",
        "",
        render_dataframe(_interval_frame(methods, paper.values), "md", corner="Metric"),
        "",
        "**Frames per status** (mean over seeds; `no_facades`: no facade matched, the prior set is returned; "
        "`empty_set`: the measurements contradict the map under the bounds)",
        "",
        render_dataframe(_status_frame(methods), "md", corner="Status"),
        "",
        f"**Time per frame** (ours: {_machine(workers)}; paper: Intel Core i7-9850H laptop, dataset T_1, §VII-A)",
        "",
        render_dataframe(_time_frame(methods, PAPER_RUNTIME_S, "paper (§VII-A)"), "md"),
        "",
    ]
    if "hybrid" in methods:
        lines += [
            f"Stages of `hybrid` (mean per frame): {_stage_line(methods['hybrid'])}. Paper: map line selection "
            "0.041 s, iHT 0.046 s, orientation contraction + polygon 44 ms.",
            "",
        ]
    notes = list(s["notes"])
    h = methods.get("hybrid") or {}
    n_all = _num(h.get("frames")) or 0
    if n_all:
        nf, es, fl = (_num(h.get(key)) or 0 for key in ("frames_no_facades", "frames_empty_set", "frames_failed"))
        cov = s.get("view_coverage") or {}
        if nf and cov and cov["share"] < 0.6:
            notes.append(
                f"Only {100 * cov['share']:.0f} % of the frames have a building in the sensor's view (row "
                "'buildings in view'): the simulated drive (the simulator's path over this map) runs largely along "
                "the edge of the built-up area, which explains most `no_facades` frames; the paper's T_1 is a drive "
                "through built-up streets."
            )
        elif nf and cov and cov["share"] < 1.0:
            notes.append(
                f"{100 * (1 - cov['share']):.0f} % of the frames have no mapped building within "
                f"{cov['radius_m']:g} m in the sensor's view (row 'buildings in view'); with the narrow field of "
                "view, buildings farther away or beside the vehicle explain the other `no_facades` frames."
            )
        if nf:
            notes.append(
                f"{nf:.1f} of {n_all:.0f} frames ({100 * nf / n_all:.0f} %, mean over seeds) matched no facade: their "
                "set is the prior (paper: 'For those sections where no facades are seen, the initial pose estimate "
                "[...] can not be further narrowed down'); they enter the set sizes and containment like any other "
                "frame."
            )
        if es:
            notes.append(
                f"{es:.1f} of {n_all:.0f} frames ({100 * es / n_all:.0f} %, mean over seeds) were `empty_set` for "
                "`hybrid`: no set, no estimate; they count as not containing the truth."
            )
        if fl:
            notes.append(f"{fl:.1f} frames (mean over seeds) failed in `hybrid` (messages in the reports).")
    lines += ["Notes:", "", *(f"- {n}" for n in notes), "", f"Reports: {_reports(run)}", ""]
    return lines


def _indoor_section(s: Mapping[str, Any], k: int, workers: int) -> list[str]:
    facts = s.get("scenario_yaml") or {}
    runs = s["runs"]
    main = runs.get("all", {})
    lines = [f"## {k}. `{s['name']}` — fusion paper Fig. 10, Fig. 13, Table 2 setting", ""]
    mb, pr = facts.get("map_bounds") or {}, facts.get("prior") or {}
    par = facts.get("parameters") or {}
    cfg = main.get("resolved_config") or {}
    amcl, ekf = cfg.get("amcl") or {}, cfg.get("ekf") or {}
    fault = par.get("malfunction_location")
    lines += [
        "| setting | ours | paper (§5) |",
        "| --- | --- | --- |",
        f"| data | `simulate-indoor --scenario {s['scenario']}`: {facts.get('frames_count', '?')} frames at "
        f"{par.get('rate_hz', '?')} Hz ({_num(facts.get('duration_s')) or 0:.0f} s), exact truth, "
        f"{_seeds_text(main)} | the real robot Ubot in a lab; grid markers as ground truth |",
        f"| protocol | locations {', '.join(s['locations'])}; rotate at ω = {par.get('omega_min', '?')}–"
        f"{par.get('omega_max', '?')} rad/s until the QR code is found, then round trips "
        f"+{par.get('trip_plus_m', '?')}"
        f" m / −{par.get('trip_minus_m', '?')} m along Y, {s['repeats']} time(s) | locations A–D; rotate at "
        "ω = 0.3–0.8 rad/s until a landmark is found; round trips > 1 m along +Y and 2 m along −Y, five times |",
        f"| map | occupancy grid of our floor plan (± {mb.get('pos_bound_m', '?')} m, ± "
        f"{mb.get('angle_bound_deg', '?')}°) + landmark file (QR codes, corners) | SLAM map refined by hand, "
        "landmark coordinates (Fig. 6, 7) |",
        "| sensors | encoders + IMU, RPLIDAR, RGB-D camera (simulated) | encoders + IMU, LiDAR, RGB-D camera |",
        f"| AMCL / IAMCL | {amcl.get('min_particles', '?')}–{amcl.get('max_particles', '?')} particles (KLD), "
        "likelihood field, differential drive | 10 000 particles, likelihood field, differential steering "
        "(Table 1) |",
        f"| fusion switch | D_ther = {ekf.get('disagreement_threshold_m', '?')} m | D_ther = 200 mm |",
        f"| sensor malfunction | {'at ' + str(fault) if fault else 'none'} (depth error, spurious corners) | at C "
        "(Fig. 11, 12) |",
        f"| prior | truth within ± {pr.get('pos_radius_m', '?')} m, ± {pr.get('yaw_radius_deg', '?')}° | "
        "initial pose of the experiment |",
        "| runs | " + ", ".join(f"`{r['config']}` ({r['label']})" for r in runs.values()) + " | EKF, AMCL, IAMCL |",
        "",
    ]
    if s["status"].startswith("failed"):
        lines += [f"**Failed:** {s['message']}", ""]
    if "methods" not in main:
        return lines + ["No results (no run of the full system finished).", ""]
    methods = main["methods"]
    locs = main.get("locations") or {}
    cols = {f"{display_name(m)} — ours": locs[m] for m in order_methods(locs)}
    loc_df = _location_frame(cols)
    many = len(main.get("seeds") or []) > 1
    spread = "mean ± sample standard deviation over the seeds" if many else (
        "± standard error over the frames at the location")
    lines += [
        f"**MAE per test location** (fusion paper Fig. 10; ours: {spread}; frames in transit between locations are "
        "left out)",
        "",
    ]
    if loc_df is not None:
        lines += [render_dataframe(loc_df, "md", corner="Location"), ""]
    worst = []
    for m in order_methods(locs):
        ex = [_num(v.get("mae_x_m")) for loc, v in locs[m].items() if loc != "transit"]
        ey = [_num(v.get("mae_y_m")) for loc, v in locs[m].items() if loc != "transit"]
        ex, ey = [v for v in ex if v is not None], [v for v in ey if v is not None]
        if ex and ey:
            worst.append(f"{display_name(m)} {max(ex):.3f} m (x), {max(ey):.3f} m (y)")
    lines += [
        f'Largest location MAE, ours (mean over seeds): {"; ".join(worst) or "–"}. Paper (quoted, §5.1): '
        f'"{FUSION_FIG10_TEXT}"',
        "",
        "**Time per frame** (fusion paper Table 2, quoted: EKF 0.036 s, AMCL 0.112 s, IAMCL 2.09 s; ours: "
        f"{_machine(workers)})",
        "",
        render_dataframe(_time_frame(methods, FUSION_TABLE2_S, "paper (Table 2)"), "md"),
        "",
    ]
    abl = {r["label"].split(",")[0]: (r.get("locations") or {}).get("ekf") for r in runs.values()}
    abl = {k2: v for k2, v in abl.items() if v}
    if len(abl) > 1:
        lines += ["**Sensor ablation of the EKF** (fusion paper Fig. 13: MAE per location and configuration)", ""]
        df = _location_frame(abl)
        if df is not None:
            lines += [render_dataframe(df, "md", corner="Location"), ""]
        lines += [f'Paper (quoted, §5.3): "{FUSION_FIG13_TEXT}"', ""]
    lines += ["Notes:", "", *(f"- {n}" for n in s["notes"]), ""]
    lines += ["Reports: " + "; ".join(f"{r['label'].split(',')[0]}: {_reports(r)}" for r in runs.values()), ""]
    return lines


def render_summary(summary: Mapping[str, Any]) -> str:
    """The Markdown of ``summary.md`` from :func:`build_summary`'s content."""
    mode = "short (CI) mode" if summary["short"] else "full mode"
    seeds = summary["seeds"]
    runs = summary["runs"]
    lines = [
        "# hybridloc — reproduction of the papers' experiments",
        "",
        f"hybridloc {summary['version']}, {mode}, seeds {', '.join(map(str, seeds))} ({len(seeds)}), "
        f"{summary['frames']} frames per outdoor drive; finished {summary['finished']}. Experiment "
        f"`{summary['experiment']}`, run by the sweep engine on {summary['workers']} worker(s): {runs['total']} runs "
        f"({runs['reused']} finished earlier, {runs['failed']} failed); this invocation took "
        f"{summary['seconds_this_invocation']:.0f} s; computing every run took {summary['compute_seconds_total']:.0f} "
        "s in all (sum of the runs' wall times, over interrupted and resumed sessions). Per-run numbers: "
        "`runs.csv`; mean ± std per dataset: `summary.csv` (the sweep's tables).",
        "",
        f"Data: {summary['data']}.",
        "",
        "**Read this first.** Every number below labelled *ours* was measured on drives hybridloc simulated (exact "
        "ground truth; LiDAR with bounded noise; published maps with a modelled error inside the stated bounds), "
        "as mean ± sample standard deviation over the seeds (each seed a different drive). The paper columns are "
        "quotations of the papers, measured on real drives (Hanover T_1, KITTI 0027) and a real robot. The "
        "settings are matched (map type, error bounds, prior bounds, sensor, methods), the data are not: the "
        "numbers are comparable in kind, not identical experiments.",
        "",
        "## Scenarios",
        "",
        "| # | scenario | reproduces | status | compute time | reports |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for k, s in enumerate(summary["scenarios"], start=1):
        what = (
            f"interval paper Table {s['table']}" if s["kind"] == "outdoor" else "fusion paper Fig. 10, 13, Table 2"
        )
        main = s["runs"].get("main") or s["runs"].get("all") or {}
        st = s["status"] + (f": {s['message']}" if s["message"] else "")
        lines.append(f"| {k} | `{s['name']}` | {what} | {st} | {s['compute_s']:.0f} s | {_reports(main)} |")
    lines.append("")
    if summary["skipped"]:
        lines += ["## Left out", "", *(f"- {d['what']}: {d['why']}" for d in summary["skipped"]), ""]
    else:
        lines += ["Nothing was left out.", ""]
    for k, s in enumerate(summary["scenarios"], start=1):
        section = _outdoor_section if s["kind"] == "outdoor" else _indoor_section
        lines += section(s, k, summary.get("workers", 1))
    lines += [
        "## Where the paper numbers come from",
        "",
        "- Interval paper (`/work/shared/papers/000_*.txt`, Tables I–III and §VII-A), quoted as printed: "
        f'"{PAPER_RUNTIME_TEXT}".',
        "- Fusion paper (`/work/shared/papers/001_*.txt`): Table 2 (EKF-based 0.036 s, AMCL 0.112 s, IAMCL 2.09 s), "
        "§5.1 on Fig. 10 and §5.3 on Fig. 13 (the figures' bars are not in the text).",
        "- Metric definitions: docs/evaluation.md (DESIGN §5). How this summary is made: docs/reproduce.md.",
        "",
    ]
    return "\n".join(lines).rstrip() + "\n"


__all__ = [
    "PAPER_TABLES",
    "PAPER_RUNTIME_S",
    "FUSION_TABLE2_S",
    "RunOutcome",
    "view_coverage",
    "mean_std",
    "build_summary",
    "render_summary",
]
