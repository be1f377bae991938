"""``hybrid-track`` against single-scan ``hybrid`` (scan-to-grid contractor) on simulated ubot-lab runs.

Per seed: ``hybridloc simulate-indoor --seed S --camera-every 100000`` (the simulator's defaults with every
real-robot error source; no camera images after frame 0, which these methods do not read — the LiDAR, encoder
and IMU streams are drawn as in the default run, the cart toggling at C excepted, whose stream the camera's
depth fault shares), then

* **the odometry against its declared bounds**: every frame increment of the loader's encoder + IMU odometry
  against the true one (``between`` of consecutive reference poses), each error component against the
  scenario's ``odometry_bounds`` (``OdometryBounds``, from the true increment);
* **the scan bound at the truth**: the share of each frame's beams the grid contractor counts as outliers at
  the reference pose (``grid.outliers_at``) against ``hybrid.grid.outlier_fraction``, over every frame;
* **the methods**: ``hybrid`` and ``hybrid-track`` with ``--config`` (default ``configs/indoor_lab_track.yaml``),
  as ``hybridloc run`` runs them (``runner.prepare``, each method's ``process``, the run's writer, ``hybridloc
  eval``'s ``evaluate``), on one run of ``--length`` consecutive frames per test location starting ``--lead``
  frames before the robot reaches it (the transit's end with its turn, the in-place rotation until the code
  is seen, the alignment, the pause and the start of the round trips); a fresh localizer at each run's
  start. Whole runs (≈ 2 550 frames at
  ≈ 1 s per frame and method) take hours on this machine.

Output: ``results/ubot_track.json`` (every run, the odometry and scan checks), ``results/ubot_track.md`` (the
tables) and with ``--docs FILE`` the tables between ``<!-- ubot-track:start -->`` / ``<!-- ubot-track:end -->``.

Usage::

    .venv/bin/python benchmarks/bench_ubot_track.py --seeds 0,1,2 --docs docs/indoor.md
    .venv/bin/python benchmarks/bench_ubot_track.py --seeds 0 --length 10 --out /tmp/ubot_short
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_grid_logs import run_segments  # noqa: E402
from bench_logs import write_docs  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
METHODS = ("hybrid", "hybrid-track")


def simulate(out: Path, seed: int) -> Path:
    from hybridloc_cli.simulation.indoor import IndoorSimConfig, simulate_indoor

    shutil.rmtree(out, ignore_errors=True)
    simulate_indoor(out, IndoorSimConfig(seed=seed, camera_every=100000))
    return out


def odometry_check(dataset) -> dict:
    """Every increment's error (measured − true, per component) against the declared bounds of the true
    increment: the share inside, the largest error / bound, per component."""
    from hybridloc_cli.geometry.se2 import OdometryBounds, between, wrap_angle

    ob = dataset.meta["odometry_bounds"]
    bounds = OdometryBounds(ob["trans_bound_frac"], ob["trans_bound_m"], float(np.deg2rad(ob["yaw_bound_deg"])),
                            ob.get("yaw_bound_frac", 0.0), float(np.deg2rad(ob.get("yaw_bound_deg_per_m", 0.0))))
    gt = dataset.df[["gt_x_m", "gt_y_m", "gt_yaw_rad"]].to_numpy(float)
    true = between(gt[:-1], gt[1:])
    meas = np.array([dataset.odometry(i).delta for i in range(1, len(gt))])
    err = meas - true
    err[:, 2] = wrap_angle(err[:, 2])
    bt, by = bounds.translation_bound(true), bounds.yaw_bound(true)
    ratio = np.abs(err) / np.stack([bt, bt, by], axis=1)
    return {
        "increments": int(len(err)),
        "inside_pct": float(100.0 * np.mean(np.all(ratio <= 1.0, axis=1))),
        "max_ratio": [float(v) for v in ratio.max(axis=0)],
        "max_error": [float(np.abs(err[:, 0]).max()), float(np.abs(err[:, 1]).max()),
                      float(np.rad2deg(np.abs(err[:, 2]).max()))],
        "declared": {k: ob[k] for k in ("trans_bound_frac", "trans_bound_m", "yaw_bound_deg")},
    }


def scan_check(inputs, seed: int) -> dict:
    """The share of each frame's beams that are outliers at the reference pose, over every frame."""
    from hybridloc_cli.methods import METHODS as ALL
    from hybridloc_cli.methods.hybrid.grid import outliers_at

    pipe = ALL["hybrid"](inputs.context, seed).pipeline
    ras = pipe._raster
    q = np.empty(len(inputs.dataset))
    for k in range(len(inputs.dataset)):
        fr = inputs.dataset[k]
        beams = pipe.grid_beams(fr)
        xy = ras.to_grid(np.array([fr.truth.x, fr.truth.y]))
        q[k] = outliers_at(ras, beams, np.array([xy[0], xy[1], fr.truth.yaw - ras.origin[2]])) / max(len(beams), 1)
    qmax = float(pipe.cfg.grid.outlier_fraction)
    return {"frames": int(len(q)), "outlier_fraction": qmax, "median": float(np.median(q)),
            "p99": float(np.percentile(q, 99)), "max": float(q.max()), "over": int(np.sum(q > qmax))}


def segments(dataset, length: int, lead: int) -> list[list[int]]:
    """One run of ``length`` consecutive frames per test location, from ``lead`` frames before the robot
    arrives there (the end of the transit; the first location has none)."""
    df = dataset.df
    out = []
    for loc in dict.fromkeys(df.location[df.location != "transit"]):
        first = int(np.flatnonzero((df.location == loc).to_numpy())[0])
        s = max(0, first - lead)
        out.append(list(range(s, min(s + length, len(df)))))
    return out


def run_method(inputs, method: str, seed: int, runs: list[list[int]], work: Path) -> dict:
    out = work / f"s{seed}_{method}"
    m, wall = run_segments(inputs, method, seed, runs, out)
    row = {"seed": seed, "method": method, "frames": int(m.frames), "empty": int(m.frames_empty_set),
           "containment_pct": m.containment_pct, "small_m": m.avg_small_side_radius_m,
           "large_m": m.avg_large_side_radius_m, "orientation_deg": m.avg_orientation_radius_deg,
           "rmse_m": m.rmse_translation_m, "median_runtime_s": m.median_runtime_s,
           "reinit": int(m.reinit_frames) if getattr(m, "reinit_frames", None) is not None else None,
           "wall_s": wall, "runs": [[r[0], r[-1]] for r in runs]}
    shutil.rmtree(out, ignore_errors=True)
    return row


def _ms(vals, fmt: str, unit: str = "") -> str:
    v = np.array([x for x in vals if x is not None], dtype=float)
    if not len(v):
        return "–"
    return f"{v.mean():{fmt}}{unit}" + (f" ± {v.std(ddof=1):{fmt}}" if len(v) > 1 else "")


def markdown(res: dict, command: str) -> str:
    rows, seeds = res["rows"], res["seeds"]
    r0 = rows[0]
    lines = [
        f"`hybrid` and `hybrid-track` on simulated ubot-lab runs, `{command}` (seeds {', '.join(map(str, seeds))}; "
        f"`{res['config']}`; {len(r0['runs'])} runs of {res['length']} consecutive frames per seed, one per test "
        f"location from {res['lead']} frames before the robot reaches it, a fresh localizer at each; mean ± std "
        "over the seeds; scored against the simulator's truth):",
        "",
        "| method | frames | empty sets | contains the truth | small side | large side | orientation | RMSE | "
        "re-inits | median time |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for m in METHODS:
        rs = [r for r in rows if r["method"] == m]
        if not rs:
            continue
        lines.append(
            f"| {m} | {rs[0]['frames']} | {sum(r['empty'] for r in rs)} | "
            f"{_ms([r['containment_pct'] for r in rs], '.1f', ' %')} | "
            f"{_ms([r['small_m'] for r in rs], '.3f', ' m')} | {_ms([r['large_m'] for r in rs], '.3f', ' m')} | "
            f"{_ms([r['orientation_deg'] for r in rs], '.2f', '°')} | {_ms([r['rmse_m'] for r in rs], '.3f', ' m')} | "
            + ("–" if m == "hybrid" else str(sum(r["reinit"] or 0 for r in rs)))
            + f" | {_ms([r['median_runtime_s'] for r in rs], '.2f', ' s')} |")
    lines += ["", "The odometry (every frame increment of each seed) and the scan bound at the truth (every frame):",
              "",
              "| seed | increments inside the declared bounds | largest error / bound (dx, dy, dyaw) | largest error "
              "(dx, dy, dyaw) | declared (frac, m, deg) | beams outlying at the truth: median / p99 / max (allowed) |",
              "| --- | --- | --- | --- | --- | --- |"]
    for s in seeds:
        o, q = res["odometry"][str(s)], res["scan"][str(s)]
        d = o["declared"]
        lines.append(
            f"| {s} | {o['inside_pct']:.2f} % of {o['increments']} | "
            + " / ".join(f"{v:.2f}" for v in o["max_ratio"])
            + f" | {o['max_error'][0] * 1000:.2f} mm / {o['max_error'][1] * 1000:.2f} mm / {o['max_error'][2]:.3f}° | "
            f"{d['trans_bound_frac']:.4f} / {d['trans_bound_m']:.4f} / {d['yaw_bound_deg']:.3f} | "
            f"{100 * q['median']:.1f} / {100 * q['p99']:.1f} / {100 * q['max']:.1f} % "
            f"({100 * q['outlier_fraction']:.0f} %; "
            f"{q['over']} of {q['frames']} frames over) |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--length", type=int, default=30, help="consecutive frames per run (one run per location)")
    ap.add_argument("--lead", type=int, default=10, help="frames before the robot reaches a location a run starts")
    ap.add_argument("--config", default="configs/indoor_lab_track.yaml")
    ap.add_argument("--methods", default=",".join(METHODS))
    ap.add_argument("--work", type=Path, default=None, help="where the scenarios are simulated (default: a temp dir)")
    ap.add_argument("--out", type=Path, default=ROOT / "results" / "ubot_track", help="writes OUT.json and OUT.md")
    ap.add_argument("--docs", type=Path, default=None, help="replace the table between the markers of this file")
    ap.add_argument("--docs-marker", default="ubot-track")
    args = ap.parse_args(argv)
    from hybridloc_cli.config import load_config
    from hybridloc_cli.evaluation.runner import prepare

    seeds = [int(s) for s in args.seeds.split(",") if s.strip()]
    methods = [m for m in args.methods.split(",") if m]
    bad = [m for m in methods if m not in METHODS]
    if bad or args.length < 1 or args.lead < 0:
        ap.error(f"--methods: one of {', '.join(METHODS)}" if bad else "--length ≥ 1, --lead ≥ 0")
    config = Path(args.config)
    if not config.is_file():
        ap.error(f"--config {config}: file not found")
    tmp = None
    work = args.work
    if work is None:
        tmp = tempfile.TemporaryDirectory(prefix="ubot_track_")
        work = Path(tmp.name)
    rows, odo, scan = [], {}, {}
    t0 = time.perf_counter()
    for s in seeds:
        lab = simulate(work / f"lab{s}", s)
        cfg = load_config(config, {"seed": s})
        inputs = prepare(lab, cfg, methods=methods)
        odo[str(s)] = odometry_check(inputs.dataset)
        scan[str(s)] = scan_check(inputs, s)
        runs = segments(inputs.dataset, args.length, args.lead)
        for m in methods:
            rows.append(run_method(inputs, m, s, runs, work / "runs"))
            r = rows[-1]
            print(f"seed {s} {m}: {r['containment_pct']:.1f} %, {r['small_m']:.3f} / {r['large_m']:.3f} m, "
                  f"{r['orientation_deg']:.2f}°, RMSE {r['rmse_m']:.3f} m, re-inits {r['reinit']}, "
                  f"{r['median_runtime_s']:.2f} s median ({r['wall_s']:.0f} s)", flush=True)
    command = "python benchmarks/bench_ubot_track.py " + " ".join(argv if argv is not None else sys.argv[1:])
    res = {"seeds": seeds, "config": str(args.config), "length": args.length, "lead": args.lead, "rows": rows,
           "odometry": odo, "scan": scan, "wall_s": time.perf_counter() - t0, "command": command.strip()}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.with_suffix(".json").write_text(json.dumps(res, indent=1))
    md = markdown(res, command.strip())
    args.out.with_suffix(".md").write_text(md)
    print(md)
    if args.docs is not None:
        write_docs(args.docs, md, args.docs_marker)
    if tmp is not None:
        tmp.cleanup()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
