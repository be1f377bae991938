"""Set size, containment and accuracy of the interval method over seeded simulated drives.

Each scenario is simulated once per seed (cached under ``--work``), run with the interval methods and the
prior, and evaluated; the script prints mean ± std over the seeds and writes them as JSON / Markdown:

* ``procedural-osm`` — the procedural city, hdl64, map error ``osm`` (±1.8 m / ±4.5°), prior ±5 m / ±10°
  (the drive of docs/interval.md "Measured");
* ``karlsruhe-lod2`` / ``karlsruhe-osm`` — the Karlsruhe-Daxlanden CityGML LoD2 with a Cepton Vista and the
  ``lod2`` (±0.9 m / ±3.5°) / ``osm`` map error (Tables I and II's settings; needs the data);
* ``kaiserslautern-kitti-osm`` — Kaiserslautern OSM, hdl64, ``kitti-osm`` (±2.5 m / ±6°) (Table III's setting).

Usage::

    .venv/bin/python benchmarks/interval_sets.py --scenarios procedural-osm --seeds 7,8,9 --frames 1000 \\
        --out results/benchmarks/interval_sets

The numbers of docs/interval.md come from this script (the command is written next to each table).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from hybridloc_cli.paths import data_root  # noqa: E402

KEYS = (
    "frames", "frames_ok", "containment_pct", "avg_small_side_radius_m", "avg_large_side_radius_m",
    "avg_orientation_radius_deg", "rmse_translation_m", "mean_orientation_error_deg", "max_translation_error_m",
    "outside_feasible_pct", "median_runtime_s",
)


def scenarios(root: Path | None) -> dict[str, dict]:
    gml = root / "citygml_karlsruhe_g3m" / "lindenallee_kranichweg_v1.gml" if root else None
    osm = root / "osm_kaiserslautern" / "kaiserslautern_cc.osm.gz" if root else None
    return {
        "procedural-osm": dict(sim=["--procedural", "--map-error", "osm", "--sensor", "hdl64"],
                               config="configs/paper_osm.yaml", needs=None),
        "karlsruhe-lod2": dict(sim=["--map", str(gml), "--map-crs", "EPSG:31467", "--map-error", "lod2",
                                    "--sensor", "cepton-vista"], config="configs/paper_lod2.yaml", needs=gml),
        "karlsruhe-osm": dict(sim=["--map", str(gml), "--map-crs", "EPSG:31467", "--map-error", "osm",
                                   "--sensor", "cepton-vista"], config="configs/paper_osm.yaml", needs=gml),
        "kaiserslautern-kitti-osm": dict(sim=["--map", str(osm), "--map-error", "kitti-osm", "--sensor", "hdl64"],
                                         config="configs/paper_kitti_osm.yaml", needs=osm),
    }


def _cli(*args: str) -> None:
    exe = [str(Path(sys.executable).parent / "hybridloc")]
    env = {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    subprocess.run([*exe, "-q", *args], check=True, env=env, cwd=ROOT, stdout=subprocess.DEVNULL)


def run_one(name: str, spec: dict, seed: int, frames: int, work: Path, methods: str, cache: Path,
            config: Path | None = None, tag: str = "") -> dict:
    """Simulate (once, into ``cache``), run and evaluate one scenario × seed; the methods' metrics. ``config``:
    another configuration file than the scenario's (e.g. one that ``extends:`` it with a changed key), ``tag``:
    appended to the run's directory name."""
    data = cache / f"{name}-s{seed}-f{frames}"
    if not (data / "scenario.yaml").is_file():
        _cli("simulate", *spec["sim"], "--frames", str(frames), "--seed", str(seed), "--out", str(data))
    res = work / "runs" / f"{name}-s{seed}-f{frames}{tag}"
    _cli("run", str(data), "--config", str(config or ROOT / spec["config"]), "--methods", methods, "--out", str(res),
         "--seed", str(seed))
    _cli("eval", str(res), "--format", "json")
    return json.loads((res / "metrics.json").read_text())["methods"]


def summarise(per_seed: list[dict]) -> dict:
    out: dict[str, dict] = {}
    for method in per_seed[0]:
        rows = [m[method] for m in per_seed if method in m]
        out[method] = {}
        for k in KEYS:
            vals = np.array([r.get(k, np.nan) for r in rows], dtype=float)
            if np.all(np.isnan(vals)):
                continue
            out[method][k] = float(np.nanmean(vals))
            out[method][k + "_std"] = float(np.nanstd(vals))
    return out


def markdown(results: dict) -> str:
    lines = []
    for name, r in results.items():
        lines.append(f"### {name} (seeds {', '.join(map(str, r['seeds']))}, {r['frames']} frames each)\n")
        methods = list(r["summary"])
        lines.append("| metric | " + " | ".join(methods) + " |")
        lines.append("| --- |" + " ---: |" * len(methods))
        for k in KEYS:
            cells = []
            for m in methods:
                s = r["summary"][m]
                cells.append(f"{s[k]:.3g} ± {s[k + '_std']:.2g}" if k in s else "–")
            lines.append(f"| {k} | " + " | ".join(cells) + " |")
        lines.append("")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenarios", default="procedural-osm")
    ap.add_argument("--seeds", default="7,8,9")
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--methods", default="hybrid,unbounded,prior")
    ap.add_argument("--work", type=Path, default=ROOT / "results" / "benchmarks" / "work")
    ap.add_argument("--data", type=Path, default=None, help="simulated drives (default WORK/data)")
    ap.add_argument("--out", type=Path, default=ROOT / "results" / "benchmarks" / "interval_sets")
    a = ap.parse_args(argv)
    specs = scenarios(data_root())
    seeds = [int(s) for s in a.seeds.split(",")]
    results = {}
    for name in a.scenarios.split(","):
        spec = specs[name]
        if spec["needs"] is not None and not Path(spec["needs"]).is_file():
            print(f"{name}: skipped, {spec['needs']} not found", file=sys.stderr)
            continue
        cache = a.data or a.work / "data"
        per_seed = [run_one(name, spec, s, a.frames, a.work, a.methods, cache) for s in seeds]
        results[name] = {"seeds": seeds, "frames": a.frames, "per_seed": per_seed, "summary": summarise(per_seed)}
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.with_suffix(".json").write_text(json.dumps(results, indent=1))
    md = markdown(results)
    a.out.with_suffix(".md").write_text(md)
    print(md)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
