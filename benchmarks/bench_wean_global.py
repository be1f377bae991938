"""Global localization indoors on the CMU Wean Hall logs (no truth, no prior): ``hybrid-global`` against
global ``amcl`` (issue 16's indoor deliverable; docs/interval.md "Global localization", docs/indoor.md "Wean").

Per log (robotdata1, robotdata3 by default):

* **the truth proxy** ("tracking reference", docs/indoor.md "Wean": rightness without truth is agreement with
  a pose-tracking filter started at the logs' start found by the exhaustive search, the door at (41.3 m,
  40.0 m) heading 174° / 167°): ``amcl`` with a prior box of ±``REF_RADIUS_M`` × ±``REF_YAW_DEG`` around that
  start (not a global start), ``REF_PARTICLES`` particles, the logs' defaults otherwise, seed 0, in process;
* **global AMCL**: ``hybridloc run LOG --map wean.dat.gz --methods amcl --seed S`` (the logs' defaults, the
  documented procedure), seeds 0, 1, 2: the frame from which ``spread_m`` stays below 0.5 m (its convergence)
  and whether it is right — the median distance to the reference after convergence below 0.5 m (also the
  share of those frames within 0.5 m);
* **hybrid-global**: ``hybridloc run LOG --map wean.dat.gz --methods hybrid-global --frames 0:N`` (the
  logs' defaults; its prior is the grid's free space, any yaw): the first frame from which a single set
  remains and whether it stays single, whether the reference lies inside the set (position in the polygon,
  within ``--tol`` m, and yaw in the arc, within ``--tol-deg``) in the frames with a single set, the component
  counts over time, median / mean time per frame.

Writes ``results/wean_global.json`` (``--out``) and prints a markdown table::

    .venv/bin/python benchmarks/bench_wean_global.py --frames 200 --work /tmp/wean_global

Every run is cached in ``--work`` (delete it to re-run). ``--frames 0`` runs the whole logs.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import shapely
from shapely import wkt

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT.parent / "shared" / "data" / "cmu_wean_hall_mcl"
#: the logs' start in the map, from the exhaustive search of docs/indoor.md "Wean" (position m, heading deg)
STARTS = {"robotdata1": (41.3, 40.0, 174.0), "robotdata3": (41.3, 40.0, 167.0)}
REF_RADIUS_M, REF_YAW_DEG, REF_PARTICLES = 1.0, 15.0, 3000
#: AMCL's convergence: the spread stays below this from that frame on (docs/indoor.md "Wean")
SPREAD_M = 0.5
#: right: the median distance to the reference after convergence is below this (m)
RIGHT_M = 0.5


def _hl(*args: str) -> None:
    subprocess.run([sys.executable, "-m", "hybridloc_cli", "-q", *args], check=True, stdout=subprocess.DEVNULL)


def reference(log: str, work: Path) -> pd.DataFrame:
    """The tracking reference of ``log``: frame, x, y, yaw, beam_ll (cached as CSV)."""
    path = work / f"{log}_reference.csv"
    if path.exists():
        return pd.read_csv(path)
    from dataclasses import replace

    from hybridloc_cli.config import build_config
    from hybridloc_cli.evaluation.runner import method_seed, prepare
    from hybridloc_cli.methods.amcl import AMCLLocalizer
    from hybridloc_cli.types import Prior

    x, y, deg = STARTS[log]
    cfg = build_config({"map": {"path": str(DATA / "wean.dat.gz")},
                        "amcl": {"max_particles": REF_PARTICLES, "init_particles": REF_PARTICLES}})
    inp = prepare(DATA / f"{log}.log.gz", cfg)
    loc = AMCLLocalizer(inp.context, method_seed(0, "amcl"))
    rows = []
    for k, i in enumerate(inp.frames):
        f = inp.dataset[i]
        if k == 0:
            f = replace(f, prior=Prior(f.index, f.timestamp_s, x, y, float(np.deg2rad(deg)), REF_RADIUS_M,
                                       float(np.deg2rad(REF_YAW_DEG))))
        e = loc.process(f)
        rows.append({"frame": f.index, "x": e.x, "y": e.y, "yaw": e.yaw, "beam_ll": e.extra["beam_ll"],
                     "spread_m": e.extra["spread_m"]})
    df = pd.DataFrame(rows)
    work.mkdir(parents=True, exist_ok=True)
    df.to_csv(path, index=False)
    return df


def wall_residuals(log: str, ref: pd.DataFrame, max_range_m: float = 16.0) -> dict:
    """How well the map bound holds at the reference: the share of the returns within ``max_range_m`` that
    lie within 0.1 / 0.2 / 0.3 m of a wall cell centre when the scan is placed at the reference pose."""
    from hybridloc_cli.config import build_config
    from hybridloc_cli.evaluation.runner import prepare

    inp = prepare(DATA / f"{log}.log.gz", build_config({"map": {"path": str(DATA / "wean.dat.gz")}}))
    g = inp.context.occupancy
    dist = g.distance_to_walls(5.0)
    refi = ref.set_index("frame")
    ds = []
    for i in inp.frames:
        f = inp.dataset[i]
        r = np.asarray(f.scan.ranges, float)
        a = np.asarray(f.scan.angles, float)
        ok = np.isfinite(r) & (r < max_range_m)
        x, y, yaw = refi.loc[f.index, ["x", "y", "yaw"]]
        pts = np.c_[x + r[ok] * np.cos(yaw + a[ok]), y + r[ok] * np.sin(yaw + a[ok])]
        rows, cols = g.world_to_cell(pts)
        ins = g.inside(rows, cols)
        ds.append(np.where(ins, dist[np.clip(rows, 0, g.shape[0] - 1), np.clip(cols, 0, g.shape[1] - 1)], 5.0))
    d = np.concatenate(ds)
    return {f"within_{t}_m_pct": float(100 * np.mean(d <= t)) for t in (0.1, 0.2, 0.3)}


def amcl_global(log: str, seed: int, work: Path, ref: pd.DataFrame) -> dict:
    """Global AMCL on the whole log (the documented procedure): convergence frame and rightness."""
    out = work / f"{log}_amcl_s{seed}"
    if not (out / "run.json").exists() or not (out / "amcl" / "estimates.csv").exists():
        _hl("run", str(DATA / f"{log}.log.gz"), "--map", str(DATA / "wean.dat.gz"), "--methods", "amcl",
            "--seed", str(seed), "--out", str(out))
    est = pd.read_csv(out / "amcl" / "estimates.csv")
    spread = est["spread_m"].to_numpy(float)
    above = np.flatnonzero(~(spread < SPREAD_M))
    first = int(above[-1] + 1) if len(above) else 0
    m = est.merge(ref, on="frame")
    d = np.hypot(m["easting_m"] - m["x"], m["northing_m"] - m["y"]).to_numpy()
    after = d[first:] if first < len(d) else np.array([])
    conv = int(est["frame"].iloc[first]) if first < len(est) else None
    return {"log": log, "seed": seed, "frames": len(est), "converged_frame": conv,
            "median_dist_after_m": float(np.median(after)) if len(after) else None,
            "share_within_after_pct": float(100 * np.mean(after < RIGHT_M)) if len(after) else None,
            "dist_at_convergence_m": float(d[first]) if first < len(d) else None,
            "right": bool(len(after) and np.median(after) < RIGHT_M),
            "median_runtime_ms": float(1e3 * est["runtime_s"].median())}


def _contains(poly, lo: float, hi: float, x: float, y: float, yaw: float, tol: float, tol_rad: float) -> bool:
    inside = poly.distance(shapely.Point(x, y)) <= tol
    d = np.mod(yaw - lo + tol_rad, 2 * np.pi)
    return bool(inside and d <= (hi - lo) + 2 * tol_rad)


def hybrid_global(log: str, frames: int, work: Path, ref: pd.DataFrame, tol: float, tol_deg: float) -> dict:
    """``hybrid-global`` on the first ``frames`` scans (0: all): frames until single, containment, counts."""
    out = work / f"{log}_hg_{frames}"
    if not (out / "run.json").exists() or not (out / "hybrid-global" / "estimates.csv").exists():
        t0 = time.perf_counter()
        _hl("run", str(DATA / f"{log}.log.gz"), "--map", str(DATA / "wean.dat.gz"), "--methods", "hybrid-global",
            "--out", str(out), *(["--frames", f"0:{frames}"] if frames else []))
        (out / "wall_s.txt").write_text(f"{time.perf_counter() - t0:.1f}\n")
    est = pd.read_csv(out / "hybrid-global" / "estimates.csv")
    sets = pd.read_csv(out / "hybrid-global" / "sets.csv")
    comps = est["components"].to_numpy(int)
    single = comps == 1
    not_single = np.flatnonzero(~single)
    first_single = int(np.argmax(single)) if single.any() else None
    stays_from = int(not_single[-1] + 1) if len(not_single) else 0
    refi = ref.set_index("frame")
    tol_rad = float(np.deg2rad(tol_deg))
    inside_any = []
    for f, grp in sets.groupby("frame"):
        if f not in refi.index:
            continue
        r = refi.loc[f]
        polys = [wkt.loads(g.polygon_wkt) for g in grp.itertuples()]
        hits = [_contains(p, g.theta_lo_rad, g.theta_hi_rad, r.x, r.y, r.yaw, tol, tol_rad)
                for p, g in zip(polys, grp.itertuples(), strict=True)]
        arc = float(np.sum(np.minimum(grp.theta_hi_rad - grp.theta_lo_rad, 2 * np.pi)))
        inside_any.append((f, any(hits), len(grp), float(sum(p.area for p in polys)), float(np.rad2deg(arc))))
    ia = pd.DataFrame(inside_any, columns=["frame", "inside", "n", "area_m2", "arc_deg"])
    sgl = ia[ia.n == 1]
    inside = sgl["inside"].to_numpy(bool)
    d = np.hypot(est["easting_m"] - refi.loc[est["frame"], "x"].to_numpy(),
                 est["northing_m"] - refi.loc[est["frame"], "y"].to_numpy())
    sample = [int(est["frame"].iloc[k]) for k in np.linspace(0, len(est) - 1, min(len(est), 9)).astype(int)]
    return {"log": log, "frames": len(est), "status": est["status"].value_counts().to_dict(),
            "first_single_frame": None if first_single is None else int(est["frame"].iloc[first_single]),
            "single_from_frame": int(est["frame"].iloc[stays_from]) if stays_from < len(est) else None,
            "single_pct": float(100 * single.mean()),
            "ref_in_a_set_pct": float(100 * ia["inside"].mean()) if len(ia) else None,
            "ref_in_single_set_pct": float(100 * inside.mean()) if len(inside) else None,
            "wrong_single_frames": int((~inside).sum()),
            "components_mean": float(comps.mean()), "components_max": int(comps.max()),
            "components_at": {str(f): int(est.set_index("frame").loc[f, "components"]) for f in sample},
            "pieces_at": {str(f): int(est.set_index("frame").loc[f, "pieces"]) for f in sample},
            "area_m2_at": {str(int(f)): float(ia.set_index("frame").loc[f, "area_m2"]) for f in sample
                           if f in set(ia.frame)},
            "arc_deg_at": {str(int(f)): float(ia.set_index("frame").loc[f, "arc_deg"]) for f in sample
                           if f in set(ia.frame)},
            "area_m2_last": float(ia["area_m2"].iloc[-1]) if len(ia) else None,
            "estimate_dist_median_m": float(np.median(d)),
            "estimate_dist_single_median_m": float(np.median(d[single])) if single.any() else None,
            "median_runtime_s": float(est["runtime_s"].median()), "mean_runtime_s": float(est["runtime_s"].mean()),
            "first_frame_s": float(est["runtime_s"].iloc[0]), "reinit_frames": int(est["reinit"].sum())}


def markdown(rows: list[dict], keys: list[str]) -> str:
    fmt = lambda v: f"{v:.3g}" if isinstance(v, float) else ("–" if v is None else str(v))  # noqa: E731
    lines = ["| " + " | ".join(keys) + " |", "|" + "---|" * len(keys)]
    lines += ["| " + " | ".join(fmt(r.get(k)) for k in keys) + " |" for r in rows]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--logs", nargs="+", default=["robotdata1", "robotdata3"], choices=sorted(STARTS))
    ap.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2], help="global AMCL's seeds")
    ap.add_argument("--frames", type=int, default=200, help="hybrid-global's scans from the start (0: all)")
    ap.add_argument("--tol", type=float, default=0.0, help="reference within this of the polygon counts (m)")
    ap.add_argument("--tol-deg", type=float, default=0.0, help="… and within this of the arc (deg)")
    ap.add_argument("--work", type=Path, default=Path("/tmp/wean_global"))
    ap.add_argument("--out", type=Path, default=ROOT / "results" / "wean_global.json")
    ap.add_argument("--no-hybrid", action="store_true", help="the reference and AMCL only")
    a = ap.parse_args(argv)
    if not DATA.is_dir():
        print(f"Error: the Wean data is not at {DATA}", file=sys.stderr)
        return 1
    a.work.mkdir(parents=True, exist_ok=True)
    res: dict = {"frames": a.frames, "seeds": a.seeds, "tol_m": a.tol, "tol_deg": a.tol_deg,
                 "reference": {"starts": STARTS, "radius_m": REF_RADIUS_M, "yaw_deg": REF_YAW_DEG,
                               "particles": REF_PARTICLES}, "amcl": [], "hybrid_global": [], "ref_beam_ll": {}}
    for log in a.logs:
        ref = reference(log, a.work)
        res["ref_beam_ll"][log] = float(ref["beam_ll"].mean())
        res.setdefault("ref_wall_residuals", {})[log] = wall_residuals(log, ref)
        for s in a.seeds:
            res["amcl"].append(amcl_global(log, s, a.work, ref))
        if not a.no_hybrid:
            res["hybrid_global"].append(hybrid_global(log, a.frames, a.work, ref, a.tol, a.tol_deg))
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(json.dumps(res, indent=1))
    print(markdown(res["amcl"], ["log", "seed", "frames", "converged_frame", "dist_at_convergence_m",
                                 "median_dist_after_m", "share_within_after_pct", "right", "median_runtime_ms"]))
    if res["hybrid_global"]:
        print()
        print(markdown(res["hybrid_global"], ["log", "frames", "first_single_frame", "single_from_frame",
                                              "single_pct", "ref_in_a_set_pct", "ref_in_single_set_pct",
                                              "wrong_single_frames", "components_mean", "components_max",
                                              "area_m2_last", "median_runtime_s", "mean_runtime_s",
                                              "first_frame_s"]))
    print(f"\nreference mean beam_ll: {res['ref_beam_ll']}")
    print(f"returns at the reference near a wall cell: {res['ref_wall_residuals']}; written {a.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
