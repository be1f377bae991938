"""The fusion paper's indoor comparison (Fig. 10: MAE x / y per test location) on simulated ubot-lab runs,
over seeds, with and without the real-robot error sources of ``simulate-indoor``.

Each (variant, seed) is ``hybridloc simulate-indoor --seed S`` (``realistic``: the defaults — time offsets
between the sensors, a miscalibrated laser mount, people walking, a glass window; ``clean``: all of them off,
:meth:`IndoorSimConfig.clean`), then ``hybridloc run DIR --config configs/indoor_all.yaml --seed S`` (ekf, amcl,
iamcl) and ``hybridloc eval``. Output: ``OUT/indoor_sim.json`` (every run's per-location MAE) and, with
``--docs docs/indoor.md``, the tables between ``<!-- indoor-sim:start -->`` and ``<!-- indoor-sim:end -->``
(mean ± std over the seeds of each location's MAE).

Usage::

    .venv/bin/python benchmarks/bench_indoor_sim.py --seeds 0,1,2 --jobs 2 --docs docs/indoor.md
    .venv/bin/python benchmarks/bench_indoor_sim.py --sources 1 --jobs 2   # which source loses the LiDAR EKF
"""

from __future__ import annotations

import argparse
import json
import re
import shutil
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
METHODS = ("ekf", "amcl", "iamcl")
LOCATIONS = ("A", "B", "C", "D")


#: the EKF ablations of Fig. 13 (configs/…yaml), run on the realistic variant
ABLATIONS = {"IMU+Enc": "indoor_imu_enc", "IMU+Enc+RGB-D": "indoor_rgbd", "IMU+Enc+LiDAR": "indoor_lidar",
             "all": "indoor_all"}


def run_one(variant: str, seed: int, out: str, resume: bool, ablations: bool, methods: tuple[str, ...] = METHODS,
            sim: dict | None = None) -> dict:
    """Simulate, run and evaluate one (variant, seed); returns its per-location MAE (and, ``ablations``, the
    EKF's MAE with each sensor set of Fig. 13). ``methods``: a subset of :data:`METHODS`; ``sim``: further
    :class:`IndoorSimConfig` fields (a smaller scenario, e.g. ``{"locations": ("D",), "repeats": 1}``)."""
    from hybridloc_cli.config import load_config
    from hybridloc_cli.evaluation.metrics import evaluate
    from hybridloc_cli.evaluation.runner import run
    from hybridloc_cli.simulation.indoor import IndoorSimConfig, simulate_indoor

    base = Path(out) / f"{variant}_s{seed}"
    scen, res = base / "scenario", base / "run"
    done = base / "row.json"
    row = json.loads(done.read_text()) if resume and done.exists() else None
    if row is not None and (not ablations or "ablations" in row):
        return row
    if row is None or not (scen / "camera").is_dir():  # the images are deleted when done: simulate again
        shutil.rmtree(scen, ignore_errors=True)
        cfg = IndoorSimConfig(seed=seed, **(sim or {}))
        simulate_indoor(scen, cfg.clean() if variant == "clean" else cfg)
    if row is None:
        shutil.rmtree(res, ignore_errors=True)
        run(scen, load_config(ROOT / "configs" / "indoor_all.yaml", {"seed": seed}), res, methods=list(methods))
        m = evaluate(res)
        row = {"variant": variant, "seed": seed, "methods": {}}
        for name in methods:
            mm = m.methods[name]
            locs = {loc.location: [loc.mae_x_m, loc.mae_y_m] for loc in m.locations.get(name, ())}
            row["methods"][name] = {"all": [mm.mae_x_m, mm.mae_y_m], **locs}
    if ablations:
        row["ablations"] = {"all": row["methods"]["ekf"]["all"]}
        for label, cfg_name in ABLATIONS.items():
            if cfg_name == "indoor_all":
                continue
            d = base / cfg_name
            shutil.rmtree(d, ignore_errors=True)
            run(scen, load_config(ROOT / "configs" / f"{cfg_name}.yaml", {"seed": seed}), d, methods=["ekf"])
            mm = evaluate(d).methods["ekf"]
            row["ablations"][label] = [mm.mae_x_m, mm.mae_y_m]
    done.write_text(json.dumps(row))
    shutil.rmtree(scen / "camera", ignore_errors=True)  # the images: 1 GB per seed, not needed any more
    return row


#: one real-robot error source off at a time (``--sources SEED``): the IndoorSimConfig fields it resets
SOURCES = {
    "no time offsets": {"lidar_time_offset_s": 0.0, "camera_time_offset_s": 0.0},
    "no mount error": {"lidar_mount_error": (0.0, 0.0, 0.0)},
    "no window": {"glass_return_deg": 90.0},
    "no people": {"people": 0},
}


def run_source(label: str, seed: int, out: str) -> tuple[str, float, float]:
    """The LiDAR-only EKF (``configs/indoor_lidar.yaml``) on the realistic run of ``seed`` with one error source
    off; returns (label, MAE x, MAE y)."""
    from dataclasses import replace

    from hybridloc_cli.config import load_config
    from hybridloc_cli.evaluation.metrics import evaluate
    from hybridloc_cli.evaluation.runner import run
    from hybridloc_cli.simulation.indoor import IndoorSimConfig, simulate_indoor

    base = Path(out) / f"sources_s{seed}" / label.replace(" ", "_")
    shutil.rmtree(base, ignore_errors=True)
    simulate_indoor(base / "scenario", replace(IndoorSimConfig(seed=seed), **SOURCES[label]))
    run(base / "scenario", load_config(ROOT / "configs" / "indoor_lidar.yaml", {"seed": seed}), base / "run",
        methods=["ekf"])
    mm = evaluate(base / "run").methods["ekf"]
    shutil.rmtree(base / "scenario" / "camera", ignore_errors=True)
    return label, mm.mae_x_m, mm.mae_y_m


def table(rows: list[dict], variant: str) -> list[str]:
    """Markdown rows: per location, each method's MAE x / y (mm, mean ± std over seeds)."""
    mine = [r for r in rows if r["variant"] == variant]
    head = "| location | " + " | ".join(f"{m.upper()} x / y (mm)" for m in METHODS) + " |"
    lines = [head, "| --- |" + " --- |" * len(METHODS)]
    wins = total = 0
    for loc in (*LOCATIONS, "all"):
        cells = []
        per = {}
        for name in METHODS:
            v = np.array([r["methods"][name][loc] for r in mine if loc in r["methods"][name]]) * 1e3
            per[name] = v
            cells.append(" / ".join(f"{v[:, i].mean():.1f} ± {v[:, i].std():.1f}" for i in range(2)))
        if loc != "all":
            for i in range(2):
                total += len(per["ekf"])
                wins += int(np.sum(per["ekf"][:, i] < per["amcl"][:, i]))
        label = "all frames" if loc == "all" else loc
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    lines.append("")
    lines.append(f"{variant}: EKF below AMCL in {wins} of {total} (location, axis, seed) cells; seeds "
                 f"{', '.join(str(r['seed']) for r in mine)}.")
    return lines


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--variants", default="realistic,clean")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--out", default=str(ROOT / "results" / "indoor_sim"))
    ap.add_argument("--docs", default=None, help="write the tables into this file between the markers")
    ap.add_argument("--resume", action="store_true", help="keep finished (variant, seed) runs")
    ap.add_argument("--sources", type=int, default=None, metavar="SEED",
                    help="instead: the LiDAR-only EKF on seed SEED with each error source off in turn (a table)")
    a = ap.parse_args(argv)
    if a.sources is not None:
        with ProcessPoolExecutor(max_workers=max(1, a.jobs)) as ex:
            res = list(ex.map(run_source, list(SOURCES), [a.sources] * len(SOURCES), [a.out] * len(SOURCES)))
        print(f"LiDAR-only EKF (configs/indoor_lidar.yaml), seed {a.sources}, one error source off:")
        print("| run | MAE x / y (mm) |\n| --- | --- |")
        for label, x, y in res:
            print(f"| {label} | {1e3 * x:.1f} / {1e3 * y:.1f} |")
        return 0
    seeds = [int(s) for s in a.seeds.split(",") if s.strip()]
    variants = [v.strip() for v in a.variants.split(",") if v.strip()]
    bad = [v for v in variants if v not in ("realistic", "clean")]
    if bad:
        print(f"Error: --variants: {', '.join(bad)}: expected realistic or clean", file=sys.stderr)
        return 2
    Path(a.out).mkdir(parents=True, exist_ok=True)
    jobs = [(v, s) for v in variants for s in seeds]
    with ProcessPoolExecutor(max_workers=max(1, a.jobs)) as ex:
        rows = list(ex.map(run_one, [v for v, _ in jobs], [s for _, s in jobs], [a.out] * len(jobs),
                           [a.resume] * len(jobs), [v == "realistic" for v, _ in jobs]))
    (Path(a.out) / "indoor_sim.json").write_text(json.dumps(rows, indent=1))
    cmd = f"python benchmarks/bench_indoor_sim.py --seeds {a.seeds} --jobs {a.jobs} --docs docs/indoor.md"
    text = [f"MAE per test location over seeds {a.seeds} (`{cmd}`; each run `hybridloc simulate-indoor --seed S` "
            "+ `hybridloc run DIR --config configs/indoor_all.yaml --seed S` + `hybridloc eval`).", ""]
    for v in variants:
        text += [f"**{v}**" + (" (the simulator's defaults)" if v == "realistic" else
                              " (`IndoorSimConfig.clean()`: no time offsets, exact mount, no people, glass as a wall)"),
                 "", *table(rows, v), ""]
    abl = [r for r in rows if "ablations" in r]
    if abl:
        text += ["EKF ablations (Fig. 13), realistic variant, MAE x / y over all frames (mm, mean ± std over the "
                 "seeds; `configs/indoor_imu_enc.yaml`, `indoor_rgbd.yaml`, `indoor_lidar.yaml`, `indoor_all.yaml`):",
                 "", "| sensors | MAE x / y (mm) |", "| --- | --- |"]
        for label in ABLATIONS:
            v = np.array([r["ablations"][label] for r in abl]) * 1e3
            text.append(f"| {label} | {v[:, 0].mean():.1f} ± {v[:, 0].std():.1f} / {v[:, 1].mean():.1f} ± "
                        f"{v[:, 1].std():.1f} |")
        text.append("")
    block = "\n".join(text).rstrip() + "\n"
    print(block)
    if a.docs:
        p = Path(a.docs)
        s = p.read_text()
        pat = re.compile(r"(<!-- indoor-sim:start -->\n).*?(<!-- indoor-sim:end -->)", re.S)
        if not pat.search(s):
            print(f"Error: {p}: markers <!-- indoor-sim:start --> / <!-- indoor-sim:end --> not found", file=sys.stderr)
            return 2
        p.write_text(pat.sub(lambda m: m.group(1) + block + m.group(2), s))
    return 0


if __name__ == "__main__":
    sys.exit(main())
