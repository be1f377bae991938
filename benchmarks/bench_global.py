"""``hybrid-global`` on simulated OSM drives with a wide prior (issue 16's benchmark).

Per map × seed: ``hybridloc simulate`` a drive (OSM map error ±1.8 m / ±4.5°, bounded odometry
``--odometry-noise 0.02,0.02,0.1``, priors whose true offset is within ``--offset`` m and whose yaw error
is anything within ±180°), the priors' radius then widened to ``--radius`` m and their yaw radius to π (the
heading unknown), ``hybridloc run --methods hybrid-global``, ``hybridloc eval``. Prints one row per drive and
the targets::

    .venv/bin/python benchmarks/bench_global.py --out /tmp/bench_global --seeds 0 1 --frames 120

Targets (issue 16): truth inside one of the sets ≥ 99 % of the frames, > 50 % of the frames with a single set,
translation RMSE ≤ 1.5 m, median time per frame ≤ 2 s on this 2-core machine.
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
from pathlib import Path

import pandas as pd
import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from hybridloc_cli.paths import data_root  # noqa: E402

#: the shared data ($HYBRIDLOC_DATA, else ../shared/data next to the repository, as every command reads it)
DATA = data_root() or ROOT.parent / "shared" / "data"
MAPS = {
    "west-oakland": DATA / "osm_osmnx_testdata" / "West-Oakland_2017-10-10.osm.bz2",
    "kaiserslautern-uni": DATA / "osm_kaiserslautern" / "kaiserslautern_uni.osm.gz",
}
KEYS = ("components_containment_pct", "single_set_pct", "rmse_translation_m", "median_runtime_s",
        "mean_runtime_s", "mean_components", "max_components", "frames_until_unique", "wrong_unique_frames",
        "frames_no_facades", "frames_empty_set", "frames_failed", "reinit_frames")
TARGETS = {"components_containment_pct": (">=", 99.0), "single_set_pct": (">", 50.0),
           "rmse_translation_m": ("<=", 1.5), "median_runtime_s": ("<=", 2.0)}


def markdown(rows: list[dict]) -> str:
    """A markdown table of rows of one set of keys (numbers to 3 significant digits)."""
    keys = list(rows[0])
    fmt = lambda v: f"{v:.3g}" if isinstance(v, float) else ("–" if v is None else str(v))  # noqa: E731
    lines = ["| " + " | ".join(keys) + " |", "|" + "---|" * len(keys)]
    lines += ["| " + " | ".join(fmt(r[k]) for k in keys) + " |" for r in rows]
    return "\n".join(lines)


def _hl(*args: str) -> None:
    subprocess.run([sys.executable, "-m", "hybridloc_cli", "-q", *args], check=True, stdout=subprocess.DEVNULL)


def widen_priors(scenario: Path, radius_m: float) -> None:
    """Set every prior's position radius to ``radius_m`` and its yaw radius to π (scenario.yaml follows)."""
    path = scenario / "priors.csv"
    df = pd.read_csv(path)
    df["pos_radius_m"] = float(radius_m)
    df["yaw_radius_rad"] = math.pi
    df.to_csv(path, index=False)
    spec = yaml.safe_load((scenario / "scenario.yaml").read_text())
    spec["prior_bounds"] = {"pos_radius_m": float(radius_m), "yaw_radius_deg": 180.0}
    (scenario / "scenario.yaml").write_text(yaml.safe_dump(spec, sort_keys=False))


def drive(out: Path, name: str, seed: int, frames: int, radius: float, offset: float) -> dict:
    sim = out / f"{name}_s{seed}"
    if not (sim / "scenario.yaml").exists():
        _hl("simulate", "--map", str(MAPS[name]), "--frames", str(frames), "--map-error", "osm",
            "--odometry-noise", "0.02,0.02,0.1", "--prior-radius", str(offset), "--prior-yaw-deg", "180",
            "--seed", str(seed), "--out", str(sim))
        widen_priors(sim, radius)
    res = out / f"{name}_s{seed}_res"
    if not (res / "metrics.json").exists():
        _hl("run", str(sim), "--methods", "hybrid-global", "--out", str(res),
            *(["--resume"] if (res / "run.json").exists() else ["--seed", str(seed)]))
        _hl("eval", str(res), "--format", "json")
    m = json.loads((res / "metrics.json").read_text())["methods"]["hybrid-global"]
    return {"map": name, "seed": seed, **{k: m.get(k) for k in KEYS}}


def scaling(scenario: Path, radii: list[float], radius0: float, frames: int = 1) -> list[dict]:
    """Cost of the first ``frames`` frames against the prior radius r (the same drive; each prior's radius
    replaced by r and its offset from the truth scaled by r / ``radius0``, so the truth stays inside): cells,
    pieces left after the first frame, time of the free-space / long-wall tests and of the pipeline."""
    import time
    from dataclasses import replace

    import numpy as np

    from hybridloc_cli.evaluation.runner import config_for_run, prepare
    from hybridloc_cli.methods import METHODS

    _, cfg = config_for_run(scenario, None, {})
    inputs = prepare(scenario, cfg, methods=["hybrid-global"])
    data = [inputs.dataset[i] for i in range(frames)]
    out = []
    for r in radii:
        loc = METHODS["hybrid-global"](inputs.context, np.random.default_rng(0))
        t0 = time.process_time()
        w0 = time.perf_counter()
        k = r / radius0
        ests = [loc.process(replace(f, prior=replace(f.prior, pos_radius_m=r, x=f.truth.x + k * (f.prior.x - f.truth.x),
                                                      y=f.truth.y + k * (f.prior.y - f.truth.y)))) for f in data]
        cpu, wall = time.process_time() - t0, time.perf_counter() - w0
        e = ests[0]
        g = cfg.hybrid_global
        cells = int(np.ceil(2 * r / g.cell_m - 1e-9)) ** 2 * int(round(360 / g.cell_deg))
        pipe = sum(e.stages.get(k, 0.0) for k in ("select", "hough", "orientation", "polygon"))
        out.append({"radius_m": r, "area_m2": (2 * r) ** 2, "cells": cells, "pieces_after_frame0": e.extra["pieces"],
                    "free_space_s": e.stages["free_space"], "pipeline_s": pipe, "wall_s": wall, "cpu_s": cpu,
                    "truth_in_a_set": any(c.contains(data[0].truth.x, data[0].truth.y, data[0].truth.yaw)
                                          for c in e.components)})
    return out


def _met(value, op: str, bound: float) -> bool:
    return value is not None and {"<=": value <= bound, ">=": value >= bound, ">": value > bound}[op]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("/tmp/bench_global"))
    ap.add_argument("--maps", nargs="+", default=list(MAPS), choices=list(MAPS))
    ap.add_argument("--seeds", nargs="+", type=int, default=[0, 1])
    ap.add_argument("--frames", type=int, default=120)
    ap.add_argument("--radius", type=float, default=50.0, help="prior radius (m)")
    ap.add_argument("--offset", type=float, default=40.0, help="largest true offset of the prior centre (m)")
    ap.add_argument("--scaling", nargs="*", type=float, default=None,
                    help="instead: time the first frame of the first drive for these prior radii (m)")
    a = ap.parse_args(argv)
    a.out.mkdir(parents=True, exist_ok=True)
    if a.scaling is not None:
        drive(a.out, a.maps[0], a.seeds[0], a.frames, a.radius, a.offset)
        rows = scaling(a.out / f"{a.maps[0]}_s{a.seeds[0]}", a.scaling or [12.5, 25.0, 50.0, 100.0], a.radius)
        print(markdown(rows))
        (a.out / "bench_global_scaling.json").write_text(json.dumps(rows, indent=2))
        return 0
    rows = [drive(a.out, name, seed, a.frames, a.radius, a.offset) for name in a.maps for seed in a.seeds]
    table = pd.DataFrame(rows)
    print(markdown(rows))
    summary = {}
    for key, (op, bound) in TARGETS.items():
        vals = table[key].astype(float)
        summary[key] = {"mean": float(vals.mean()), "target": f"{op} {bound:g}",
                        "met_in": int(sum(_met(v, op, bound) for v in vals)), "drives": len(vals)}
        print(f"{key}: mean {vals.mean():.3g} (target {op} {bound:g}; met in {summary[key]['met_in']}/{len(vals)})")
    (a.out / "bench_global.json").write_text(json.dumps({"drives": rows, "targets": summary}, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
