"""Oracle floor of map-based localization on the corrected laser logs: how close to the SLAM reference can a
localizer that follows the map get at all?

For every scan of a log, the pose near the reference at which the scan fits the occupancy grid best (the
grid the runs use: built from all scans at their reference poses, ``LaserLogDataset.occupancy``), found by an
exhaustive search in ``±window_m`` × ``±window_deg`` around the reference pose with two refinements
(``methods/align.py`` ``align_scan``: step ``step_m`` / ``step_deg``, then halves) and scored with AMCL's own
laser model and beams on these logs (the logs' default settings, ``runner.prepare``): ``--model beam`` (the
logs' default, ``amcl.laser_model_type``) or ``field`` (the likelihood field). The RMSE of this best-fit
trajectory against the reference is the floor: where the map and the reference disagree, a filter that
weights its particles with the map is pulled towards the best fit, not the reference. It is an indicator,
not a strict bound — a filter also integrates the odometry, which can carry it through a short stretch where
the best fit is off — but a floor of ≥ 0.3 m over a whole log means the scans themselves point away from the
reference there.

Besides the RMSE the summary reports the share of scans whose best fit is more than 0.3 / 0.5 m off, the
share whose best fit lies on the window's edge (then the true disagreement may be larger: widen the window),
the per-beam log-likelihood gain of the best fit over the reference pose, and the *decisive* floor: the RMSE
counting only the scans whose best fit beats the reference by more than ``--decisive-gain`` nats per beam
(the others as 0). A single scan in a featureless corridor fits about equally well anywhere along it, so its
best fit can lie metres from the reference with a gain near 0 — ambiguity, which a filter's odometry
resolves; a best fit that is clearly better than the reference is the map disagreeing with the reference.

Usage::

    PYTHONPATH=. .venv/bin/python benchmarks/amcl_floor.py --logs intel,infinite-corridor
    PYTHONPATH=. .venv/bin/python benchmarks/amcl_floor.py --logs freiburg-079 --frames 800:1500 --model field
    PYTHONPATH=. .venv/bin/python benchmarks/amcl_floor.py --logs freiburg-campus --window-m 3 --window-deg 10

Output: one line per log on stdout, ``results/amcl_floor.json`` (``--out``): the summary per log and, with
``--per-frame``, every scan's offset (along-track / cross-track / yaw) and log-likelihood gain.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))


def scorer(inputs, model: str):
    """The scoring model in the map frame: an object with ``log_likelihood(poses (P, 3), xy (B, 2))``."""
    from hybridloc_cli.methods.likelihood import BeamModel, LikelihoodField, LikelihoodParams

    cfg = inputs.config.amcl
    lc = cfg.likelihood
    grid = inputs.context.occupancy
    if grid is None or abs(grid.origin[2]) > 1e-9:
        raise SystemExit(f"Error: {inputs.info.path}: no unrotated occupancy grid to score against")
    corner = (float(grid.origin[0]), float(grid.origin[1]))
    if model == "beam":
        return BeamModel(
            grid.walls, corner, grid.resolution_m, sigma_hit_m=lc.sigma_hit_m, z_hit=lc.z_hit, z_short=cfg.z_short,
            z_max=cfg.z_max, z_rand=lc.z_rand, lambda_short=cfg.lambda_short, max_range_m=lc.max_range_m,
        )
    params = LikelihoodParams(
        resolution_m=grid.resolution_m, sigma_hit_m=lc.sigma_hit_m, z_hit=lc.z_hit, z_rand=lc.z_rand,
        max_distance_m=lc.max_distance_m, z_max_m=lc.max_range_m,
    )
    return LikelihoodField.from_occupancy(grid.walls, corner, params)


def floor_of_log(path: Path, a: argparse.Namespace) -> dict:
    """The best-fit pose of every scan of ``path`` (in ``a.frames``) and the summary against the reference."""
    t0 = time.perf_counter()
    out = floor_of_inputs(prepare_inputs(path, a), a)
    out["wall_s"] = time.perf_counter() - t0
    return out


def floor_of_inputs(inputs, a: argparse.Namespace) -> dict:
    """:func:`floor_of_log` for a prepared run (``runner.prepare``): the scored reference is
    ``inputs.dataset.log.poses``, the map ``inputs.context.occupancy``."""
    from hybridloc_cli.methods.align import align_scan
    from hybridloc_cli.methods.mcl import scan_beams
    from hybridloc_cli.types import wrap_angle

    model = scorer(inputs, a.model)
    lc = inputs.config.amcl.likelihood
    ds = inputs.dataset
    ref = np.asarray(ds.log.poses, dtype=float)
    frames = np.asarray(list(inputs.frames))
    half = float(a.window_m)
    yr = float(np.deg2rad(a.window_deg))
    best = np.full((len(frames), 3), np.nan)
    gain = np.full(len(frames), np.nan)
    ll_ref = np.full(len(frames), np.nan)
    for k, i in enumerate(frames):
        frame = ds[int(i)]
        xy = scan_beams(frame, inputs.context, lc).xy()
        if len(xy) == 0:
            continue
        x, y, th = ref[i]
        al = align_scan(model, xy, (x - half, y - half, x + half, y + half), th, yr, step_m=a.step_m,
                        step_rad=np.deg2rad(a.step_deg), keep=a.keep, refinements=a.refinements)
        best[k] = al.pose
        ll_ref[k] = float(model.log_likelihood(ref[i][None], xy)[0]) / len(xy)
        gain[k] = al.mean_log_likelihood - ll_ref[k]
    ok = np.isfinite(best[:, 0])
    d = best[ok, :2] - ref[frames[ok], :2]
    err = np.hypot(d[:, 0], d[:, 1])
    c, s = np.cos(ref[frames[ok], 2]), np.sin(ref[frames[ok], 2])
    along = c * d[:, 0] + s * d[:, 1]
    cross = -s * d[:, 0] + c * d[:, 1]
    dyaw = wrap_angle(best[ok, 2] - ref[frames[ok], 2])
    edge = (np.abs(d) >= half - 0.5 * a.step_m).any(axis=1) | (np.abs(dyaw) >= yr - 0.5 * np.deg2rad(a.step_deg))
    worst = np.argsort(err)[::-1][:5]
    out = {
        "log": inputs.info.path.name.removesuffix(".log.gz").removesuffix("-corrected"),
        "model": a.model,
        "frames": f"{int(frames[0])}:{int(frames[-1]) + 1}",
        "scans": int(ok.sum()),
        "window": {"m": half, "deg": float(a.window_deg), "step_m": a.step_m, "step_deg": a.step_deg},
        "floor_rmse_m": float(np.sqrt(np.mean(err**2))),
        "mean_m": float(err.mean()),
        "median_m": float(np.median(err)),
        "p95_m": float(np.quantile(err, 0.95)),
        "max_m": float(err.max()),
        "rms_along_m": float(np.sqrt(np.mean(along**2))),
        "rms_cross_m": float(np.sqrt(np.mean(cross**2))),
        "rms_yaw_deg": float(np.rad2deg(np.sqrt(np.mean(dyaw**2)))),
        "over_0_3_pct": float(100 * np.mean(err > 0.3)),
        "over_0_5_pct": float(100 * np.mean(err > 0.5)),
        "on_edge_pct": float(100 * np.mean(edge)),
        "median_gain_per_beam": float(np.median(gain[ok])),
        # the scans whose best fit beats the reference pose by more than decisive_gain nats per beam: where the
        # map disagrees with the reference, not where the scan cannot tell poses apart (a featureless corridor)
        "decisive_rmse_m": float(np.sqrt(np.mean(np.where(gain[ok] > a.decisive_gain, err, 0.0) ** 2))),
        "decisive_over_0_5_pct": float(100 * np.mean((gain[ok] > a.decisive_gain) & (err > 0.5))),
        "worst_frames": [[int(frames[ok][j]), round(float(err[j]), 3)] for j in worst],
    }
    if a.per_frame:
        out["per_frame"] = {
            "frame": frames[ok].tolist(), "err_m": err.round(4).tolist(), "along_m": along.round(4).tolist(),
            "cross_m": cross.round(4).tolist(), "dyaw_deg": np.rad2deg(dyaw).round(3).tolist(),
            "ll_ref": ll_ref[ok].round(4).tolist(), "gain": gain[ok].round(4).tolist(),
        }
    return out


def prepare_inputs(path: Path, a: argparse.Namespace):
    """``runner.prepare`` with the logs' default settings (and ``--set`` overrides), AMCL as the method."""
    from hybridloc_cli.config import load_config, parse_assignment
    from hybridloc_cli.evaluation.runner import prepare

    over = dict(parse_assignment(item) for item in a.set)
    frames = None
    if a.frames:
        lo, _, hi = a.frames.partition(":")
        frames = (int(lo or 0), int(hi) if hi else None)
    return prepare(path, load_config(None, {**over, "seed": 0}), methods=["amcl"], frames=frames)


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", type=Path, default=None, help="data root (default $HYBRIDLOC_DATA or ../shared/data)")
    ap.add_argument("--logs", default="", help="comma-separated short names (default: every corrected log)")
    ap.add_argument("--frames", default="", help="START:STOP of every log (default: all scans)")
    ap.add_argument("--model", choices=("beam", "field"), default="field")
    ap.add_argument("--window-m", type=float, default=1.0, help="search half-width in x and y (m)")
    ap.add_argument("--window-deg", type=float, default=5.0, help="search half-width in yaw (deg)")
    ap.add_argument("--step-m", type=float, default=0.1)
    ap.add_argument("--step-deg", type=float, default=1.0)
    ap.add_argument("--keep", type=int, default=10, help="candidates refined")
    ap.add_argument("--refinements", type=int, default=3, help="refinement rounds (each halves the step)")
    ap.add_argument("--decisive-gain", type=float, default=0.2,
                    help="nats per beam by which a best fit must beat the reference to count in decisive_rmse_m")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="config override")
    ap.add_argument("--per-frame", action="store_true", help="keep every scan's offset in the JSON")
    ap.add_argument("--out", type=Path, default=ROOT / "results" / "amcl_floor.json")
    return ap


def main(argv: list[str] | None = None) -> int:
    from bench_logs import selected_logs

    a = parser().parse_args(argv)
    logs = selected_logs(a.data, a.logs)
    if logs is None:
        return 1
    rows = []
    for name, path in logs.items():
        r = floor_of_log(path, a)
        rows.append(r)
        print(
            f"{name:18s} {r['model']:5s} frames {r['frames']:>10s}  floor RMSE {r['floor_rmse_m']:.3f} m  "
            f"(along {r['rms_along_m']:.3f}, cross {r['rms_cross_m']:.3f} m, yaw {r['rms_yaw_deg']:.2f}°)  "
            f"median {r['median_m']:.3f}  p95 {r['p95_m']:.3f}  max {r['max_m']:.2f} m  "
            f">0.3 m {r['over_0_3_pct']:.1f} %  >0.5 m {r['over_0_5_pct']:.1f} %  on edge {r['on_edge_pct']:.1f} %  "
            f"decisive RMSE {r['decisive_rmse_m']:.3f} m ({r['decisive_over_0_5_pct']:.1f} % > 0.5 m)  "
            f"worst {r['worst_frames'][:3]}  {r['wall_s']:.0f} s",
            flush=True,
        )
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(json.dumps({"command": "python benchmarks/amcl_floor.py " + " ".join(
        argv if argv is not None else sys.argv[1:]), "logs": rows}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
