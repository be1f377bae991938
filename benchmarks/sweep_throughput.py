"""Throughput of ``hybridloc sweep`` on 1 and 2 local workers, and Dask's overhead per task.

The experiment: two simulated drives written once beforehand (not timed) × ``--seeds`` seeds × a grid of two
``mcl.particles`` values × the methods ``prior, mcl, hybrid``, so ``4 × seeds`` runs of ``--frames`` frames each.
For every worker count a LocalCluster is started and warmed up (hybridloc imported on every worker, not timed);
then the runs are submitted with :func:`hybridloc_cli.evaluation.sweep.submit_runs` and the wall time until the
last one finished is taken. Speed-up = wall(1 worker) / wall(2 workers). ``overhead_per_task_ms`` is the wall
time per task of 2 000 no-op tasks on the 2-worker cluster (scheduler + worker bookkeeping, no work).

The machine is shared: the load average before and after each measurement is reported next to it, and the
*CPU share* — CPU seconds of the tasks / (wall × workers), 1.0 when every worker had a core to itself. Linux
schedules by autogroup (one per session, ``/proc/sys/kernel/sched_autogroup_enabled``): while other sessions
keep the cores busy, this benchmark's session gets its fair share of the machine however many workers it runs,
and the speed-up it measures says nothing about the engine — only measurements with a CPU share near 1 do.

Usage::

    .venv/bin/python benchmarks/sweep_throughput.py [--frames 8] [--seeds 4] [--repeat 1] [--format text|json]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import tempfile
import time
from pathlib import Path

import yaml


def _noop(x):
    return x


def _warm(drive: str, out: str) -> bool:
    """One frame of every method on this worker: imports, numba's cached kernels loaded, not timed."""
    import uuid

    from hybridloc_cli.config import build_config
    from hybridloc_cli.evaluation.runner import run
    from hybridloc_cli.evaluation.sweep import _limit_threads

    _limit_threads()
    run(Path(drive), build_config({"frames": "0:1"}), Path(out) / uuid.uuid4().hex, methods=["prior", "mcl", "hybrid"])
    return True


def _datasets(root: Path, frames: int) -> dict[str, Path]:
    from hybridloc_cli.config.simulation import build_simulation_config
    from hybridloc_cli.simulation import simulate

    out = {}
    for name, error, seed in (("osm", "osm", 0), ("lod2", "lod2", 1)):
        cfg = build_simulation_config({"frames": frames, "seed": seed, "map_error": {"model": error},
                                       "city": {"blocks_x": 2, "blocks_y": 2}})
        out[name] = simulate(cfg, root / f"drive_{name}")
    return out


def _experiment(root: Path, drives: dict[str, Path], seeds: int) -> Path:
    exp = {
        "name": "throughput",
        "datasets": [{"name": n, "path": str(p)} for n, p in drives.items()],
        "methods": ["prior", "mcl", "hybrid"],
        "seeds": list(range(seeds)),
        "grid": {"mcl.particles": [200, 400]},
    }
    path = root / "throughput.yaml"
    path.write_text(yaml.safe_dump(exp, sort_keys=False))
    return path


def measure(workers: int, runs, root: Path, tag: str, drive: Path) -> dict:
    from distributed import wait

    from hybridloc_cli.evaluation.sweep import connect, submit_runs

    out = root / f"out_{tag}"
    with connect("local", workers) as client:
        client.run(_warm, str(drive), str(root / "warm"))
        load0 = os.getloadavg()[0]
        t0 = time.perf_counter()
        futures = submit_runs(client, list(runs), out, retries=0)
        wait(list(futures))
        wall = time.perf_counter() - t0
        records = [f.result() for f in futures]
        load1 = os.getloadavg()[0]
        overhead = None
        if workers > 1:
            t1 = time.perf_counter()
            wait(client.map(_noop, range(2000), pure=False))
            overhead = (time.perf_counter() - t1) / 2000 * 1e3
    failed = [r["run_id"] for r in records if r["status"] != "ok"]
    if failed:
        raise RuntimeError(f"runs failed: {failed}")
    task_s = [r["seconds"] for r in records]
    cpu_s = sum(r["cpu_seconds"] for r in records)
    return {
        "workers": workers,
        "runs": len(records),
        "wall_s": wall,
        "runs_per_min": 60 * len(records) / wall,
        "task_mean_s": statistics.fmean(task_s),
        "task_sum_s": sum(task_s),
        "task_cpu_sum_s": cpu_s,
        "cpu_per_run_s": cpu_s / len(records),
        # share of the workers' wall time the tasks got a core: 1.0 on an idle machine
        "cpu_share": cpu_s / (wall * workers),
        "load_before": load0,
        "load_after": load1,
        "overhead_per_task_ms": overhead,
    }


def run_benchmark(frames: int = 8, seeds: int = 4, repeat: int = 1) -> dict:
    from hybridloc_cli.evaluation.sweep_plan import load_experiment, plan_runs

    with tempfile.TemporaryDirectory(prefix="sweep_bench_") as tmp:
        root = Path(tmp)
        drives = _datasets(root, frames)
        exp = load_experiment(_experiment(root, drives, seeds))
        runs = plan_runs(exp)
        results = []
        for k in range(repeat):
            for n in (1, 2):
                results.append(measure(n, runs, root, f"{n}_{k}", drives["osm"]))
    one = statistics.median(r["wall_s"] for r in results if r["workers"] == 1)
    two = statistics.median(r["wall_s"] for r in results if r["workers"] == 2)
    return {
        "frames": frames,
        "runs": len(runs),
        "cpus": os.cpu_count(),
        "measurements": results,
        "speedup_2_vs_1": one / two,
        "overhead_per_task_ms": statistics.median(
            r["overhead_per_task_ms"] for r in results if r["overhead_per_task_ms"] is not None
        ),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=8, help="frames per drive (default 8)")
    ap.add_argument("--seeds", type=int, default=4, help="seeds (runs = 4 × seeds; default 4)")
    ap.add_argument("--repeat", type=int, default=1, help="measurements per worker count (median taken)")
    ap.add_argument("--format", choices=("text", "json"), default="text")
    args = ap.parse_args()
    res = run_benchmark(args.frames, args.seeds, args.repeat)
    if args.format == "json":
        print(json.dumps(res, indent=2))
        return
    print(f"{res['runs']} runs of {res['frames']} frames (prior, mcl, hybrid) on {res['cpus']} cores")
    for r in res["measurements"]:
        print(f"  {r['workers']} worker(s): {r['wall_s']:.1f} s wall, {r['runs_per_min']:.1f} runs/min, "
              f"mean task {r['task_mean_s']:.2f} s, {r['cpu_per_run_s']:.2f} CPU s per run, CPU share "
              f"{r['cpu_share']:.2f}; "
              f"load average {r['load_before']:.1f} → {r['load_after']:.1f}")
    print(f"speed-up 2 vs 1 workers: {res['speedup_2_vs_1']:.2f}×; Dask overhead per task "
          f"{res['overhead_per_task_ms']:.2f} ms")


if __name__ == "__main__":
    main()
