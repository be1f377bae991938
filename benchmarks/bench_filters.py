"""Per-frame runtime of the ``mcl`` and ``ekf`` filters on real HDL-64 scans.

The scans are KITTI odometry seq. 00 frames 0–9 (``$HYBRIDLOC_DATA/kitti_odometry_seq00_drive0027/velodyne``,
~120 k points each). No building map of that area ships with the data, so the map is the fabricated street of
``tests/data/filters_world.py`` placed around the drive: the timings are those of the real point counts
(projection, clustering, field lookups), not of a meaningful localization. A second set of timings uses
ray-cast scans in the fabricated street, where the filters converge, at an HDL-64-like density.

Usage::

    .venv/bin/python benchmarks/bench_filters.py [--frames N] [--repeat R] [--format text|json]

``run_benchmark()`` returns the numbers as a dict, for ``hybridloc bench``.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def _world():
    spec = importlib.util.spec_from_file_location(
        "filters_world", ROOT / "tests" / "data" / "filters_world.py"
    )
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _kitti_scans(data_root: Path) -> list[np.ndarray]:
    d = data_root / "kitti_odometry_seq00_drive0027" / "velodyne"
    files = sorted(d.glob("*.bin"))
    if not files:
        raise FileNotFoundError(f"no KITTI scans in {d} (set HYBRIDLOC_DATA)")
    return [np.fromfile(f, dtype=np.float32).reshape(-1, 4)[:, :3].astype(np.float64) for f in files]


def _time_method(cls, ctx, frames, repeat: int) -> dict:
    """Wall and CPU time per frame (the CPU time of this process leaves out time-slicing by other
    processes on a shared machine; both are reported)."""
    wall, cpu, stages = [], [], {s: [] for s in cls.stages}
    first = float("nan")
    for r in range(repeat):
        loc = cls(ctx, np.random.default_rng(r))
        for f in frames:
            t0, c0 = time.perf_counter(), time.process_time()
            est = loc.process(f)
            dt, dc = time.perf_counter() - t0, time.process_time() - c0
            if f.index > 0:  # frame 0 builds the initial field tiles / corner map: reported apart
                wall.append(dt)
                cpu.append(dc)
                for s in cls.stages:
                    stages[s].append(est.stages.get(s, 0.0))
            else:
                first = dt
    a, c = np.asarray(wall), np.asarray(cpu)
    return {
        "frames_timed": len(a),
        "mean_ms": 1e3 * float(a.mean()),
        "median_ms": 1e3 * float(np.median(a)),
        "p95_ms": 1e3 * float(np.percentile(a, 95)),
        "cpu_mean_ms": 1e3 * float(c.mean()),
        "cpu_median_ms": 1e3 * float(np.median(c)),
        "first_frame_ms": 1e3 * first,
        "stages_median_ms": {s: 1e3 * float(np.median(v)) for s, v in stages.items()},
    }


def run_benchmark(frames: int = 10, repeat: int = 3, data_root: Path | None = None) -> dict:
    """Time ``mcl`` (400 particles) and ``ekf`` per frame.

    Returns ``{"particles", "beams", "kitti": {...}, "fabricated": {...}}`` with per-method mean, median and
    95th-percentile milliseconds per frame (frame 0, which builds the first field tiles, reported apart).
    """
    from hybridloc_cli.methods.ekf import EKFLocalizer
    from hybridloc_cli.methods.mcl import MCLLocalizer
    from hybridloc_cli.types import Frame, Odometry, Pose2, Prior, Scan

    W = _world()
    bmap = W.make_map()
    ctx = W.make_context(bmap)
    out: dict = {
        "particles": ctx.config.mcl.particles,
        "beams": ctx.config.mcl.likelihood.beams,
        "load_average_1min": os.getloadavg()[0],
    }
    root = Path(data_root or os.environ.get("HYBRIDLOC_DATA", ROOT.parent / "shared" / "data"))
    try:
        scans = _kitti_scans(root)[:frames]
    except FileNotFoundError as exc:
        out["kitti"] = {"skipped": str(exc)}
    else:
        truth = W.street_drive(len(scans))  # the real car moved ~0.86 m per frame, roughly like this
        kitti_frames = []
        for k, pts in enumerate(scans):
            pose = truth[k] + np.r_[W.ORIGIN, 0.0]
            odo = None if k == 0 else Odometry(delta=W.between(truth[k - 1], truth[k]), dt_s=0.1)
            prior = Prior(k, 0.1 * k, pose[0], pose[1], pose[2], 5.0, np.deg2rad(10.0))
            kitti_frames.append(Frame(k, 0.1 * k, Scan(pts, 0.1 * k), prior, Pose2(*pose), odo))
        out["kitti"] = {
            "points_per_scan": int(np.mean([len(s) for s in scans])),
            "mcl": _time_method(MCLLocalizer, ctx, kitti_frames, repeat),
            "ekf": _time_method(EKFLocalizer, ctx, kitti_frames, repeat),
        }
    rng = np.random.default_rng(0)
    fab = W.make_frames(
        W.street_drive(max(frames, 30)),
        bmap,
        rng,
        scan_kw={"azimuth_step_deg": 0.17, "elevations_deg": tuple(np.linspace(2.0, -24.9, 64))},
    )
    out["fabricated"] = {
        "points_per_scan": int(np.mean([len(f.scan) for f in fab])),
        "mcl": _time_method(MCLLocalizer, ctx, fab, repeat),
        "ekf": _time_method(EKFLocalizer, ctx, fab, repeat),
    }
    return out


def _print_text(res: dict) -> None:
    print(f"load average (1 min) at the start: {res['load_average_1min']:.2f}")
    for key in ("kitti", "fabricated"):
        r = res[key]
        if "skipped" in r:
            print(f"{key}: skipped ({r['skipped']})")
            continue
        print(f"{key}: {r['points_per_scan']} points/scan")
        for m in ("mcl", "ekf"):
            t = r[m]
            st = ", ".join(f"{s} {v:.2f}" for s, v in t["stages_median_ms"].items())
            print(
                f"  {m}: wall mean {t['mean_ms']:.2f} ms, median {t['median_ms']:.2f}, "
                f"p95 {t['p95_ms']:.2f}; "
                f"CPU mean {t['cpu_mean_ms']:.2f}, median {t['cpu_median_ms']:.2f}; first frame "
                f"{t['first_frame_ms']:.1f} ms ({t['frames_timed']} frames; stage medians {st})"
            )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=10)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--format", choices=("text", "json"), default="text")
    a = ap.parse_args()
    res = run_benchmark(a.frames, a.repeat)
    if a.format == "json":
        print(json.dumps(res, indent=2))
    else:
        _print_text(res)


if __name__ == "__main__":
    main()
