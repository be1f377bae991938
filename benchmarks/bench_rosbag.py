"""Reading a drive from a ROS bag against reading its KITTI-raw copy, per frame (issue 15).

A simulated drive (HDL-64 sweeps of ~117 000 points: 1.9 MB .bin files, 2.8 MB PointCloud2 messages) is
written as rosbag2 sqlite3, rosbag2 mcap and ROS 1 with the writer of tests/rosbag_fixtures.py; in each of
``--repeat`` passes every dataset is opened and its frames are read in order (``dataset[i]``: scan decoded,
prior, odometry), as ``hybridloc run`` does, frame i of every dataset in turn. Prints the mean ± std over the
passes of the median time per frame, and of the time to open.

    PYTHONPATH=$PWD .venv/bin/python benchmarks/bench_rosbag.py --frames 30 --repeat 5 [--organised]

``--mcl-seeds N`` instead runs MCL (seeds 0…N−1) on a 12-frame drive's KITTI-raw copy and on the same drive as
a rosbag2 sqlite3 bag (its odometry: base_link at 50 Hz through /tf_static) and prints the translation RMSE of
both against the simulator's truth.csv.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from rosbag_fixtures import write_bag  # noqa: E402

from hybridloc_cli.config import build_config  # noqa: E402
from hybridloc_cli.config.simulation import SimulationConfig  # noqa: E402
from hybridloc_cli.datasets import detect, open_dataset  # noqa: E402
from hybridloc_cli.simulation import simulate  # noqa: E402

CRS = "EPSG:32632"


def _open(path: Path, cfg):
    t0 = time.perf_counter()
    ds = open_dataset(detect(path), cfg, CRS, np.random.default_rng(0))
    return ds, time.perf_counter() - t0


def _read(ds, i: int) -> float:
    a = time.perf_counter()
    f = ds[i]
    dt = time.perf_counter() - a
    assert len(f.scan) > 0
    return dt


def mcl_rmse(seeds: int) -> None:
    import pandas as pd

    from hybridloc_cli.evaluation.runner import run

    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        sim = SimulationConfig.model_validate(
            {"frames": 12, "seed": 3, "city": {"blocks_x": 2, "blocks_y": 2}, "map_error": {"model": "osm"}}
        )
        sc = simulate(sim, tmp / "drive")
        raw = sc / "2011_09_26" / "2011_09_26_drive_0001_sync"
        bag = write_bag(raw, tmp / "bag", CRS, "sqlite3")
        truth = pd.read_csv(sc / "truth.csv")
        res = {"kitti-raw": [], "bag sqlite3": []}
        for seed in range(seeds):
            for name, path in (("kitti-raw", raw), ("bag sqlite3", bag)):
                cfg = build_config(
                    {"map": {"path": str(sc / "map.osm")}, "prior": {"path": str(sc / "priors.csv")},
                     "sensor": {"profile": "hdl64"}, "seed": seed}
                )  # fmt: skip
                out = tmp / f"{name}-{seed}".replace(" ", "_")
                run(path, cfg, out, methods=["mcl"])
                e = pd.read_csv(out / "mcl" / "estimates.csv")
                res[name].append(
                    float(
                        np.sqrt(np.mean((e.easting_m - truth.easting_m) ** 2 + (e.northing_m - truth.northing_m) ** 2))
                    )
                )
        rel = [100 * (b - k) / k for k, b in zip(res["kitti-raw"], res["bag sqlite3"], strict=True)]
        for name, v in res.items():
            print(f"MCL RMSE {name:<12} {statistics.mean(v):.3f} ± {statistics.stdev(v):.3f} m over {seeds} seeds")
        print(f"bag − KITTI: {statistics.mean(rel):+.2f} ± {statistics.stdev(rel):.2f} % (per seed)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=30)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument(
        "--organised",
        action="store_true",
        help="write organised clouds (4 rows, NaN points filling the last) instead of one dense row",
    )
    ap.add_argument("--mcl-seeds", type=int, default=0, help="compare MCL RMSE over this many seeds instead")
    args = ap.parse_args()
    if args.mcl_seeds:
        mcl_rmse(args.mcl_seeds)
        return
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        sim = SimulationConfig.model_validate(
            {"frames": args.frames, "seed": 1, "city": {"blocks_x": 2, "blocks_y": 2}, "map_error": {"model": "osm"}}
        )
        sc = simulate(sim, tmp / "drive")
        raw = sc / "2011_09_26" / "2011_09_26_drive_0001_sync"
        paths = {"kitti-raw": raw}
        rows = 4 if args.organised else 1
        for storage in ("sqlite3", "mcap", "ros1"):
            out = tmp / ("drive.bag" if storage == "ros1" else f"drive_{storage}")
            paths[f"bag {storage}"] = write_bag(raw, out, CRS, storage, rows=rows)
        cfg = build_config({"sensor": {"profile": "hdl64"}, "prior": {"path": str(sc / "priors.csv")}})
        n_points = np.fromfile(next((raw / "velodyne_points" / "data").glob("*.bin")), np.float32).size // 4
        kind = "organised, NaN-padded" if args.organised else "dense"
        print(f"{args.frames} frames of ~{n_points} points ({kind} clouds in the bags), {args.repeat} passes")
        print(f"{'dataset':<14} {'per frame (ms)':>18} {'open (ms)':>16}")
        opens = {k: [] for k in paths}
        per = {k: [] for k in paths}
        for _ in range(args.repeat):
            # every dataset opened, then frame i read from each in turn: load on the (shared) machine hits
            # every reader alike; each reads its frames in order, as a run does
            ds = {}
            for k, p in paths.items():
                ds[k], t_open = _open(p, cfg)
                opens[k].append(t_open)
            times = {k: [] for k in paths}
            for i in range(args.frames):
                for k in paths:
                    times[k].append(_read(ds[k], i))
            for k in paths:
                per[k].append(statistics.median(times[k]))
        for k in paths:
            o = [1e3 * v for v in opens[k]]
            f = [1e3 * v for v in per[k]]
            print(
                f"{k:<14} {statistics.mean(f):>10.2f} ± {statistics.stdev(f):5.2f} "
                f"{statistics.mean(o):>9.1f} ± {statistics.stdev(o):5.1f}"
            )


if __name__ == "__main__":
    main()
