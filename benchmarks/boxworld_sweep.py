"""Truth containment of ``hybrid`` over many random box worlds — a wider net than the property tests' 40 draws.

Scene k is ``tests/boxworld.make_scene`` drawn from the seed ``default_rng(k).integers(0, 2**31 - 1)`` (the
same kind of 31-bit seeds hypothesis draws, so a failing scene is replayed with ``make_scene(
np.random.default_rng(SEED), PROFILE)``), the default configuration (or ``--preset``). Prints every scene
whose set misses the truth or has a status other than ``ok`` / ``no_facades``, then the counts::

    .venv/bin/python benchmarks/boxworld_sweep.py --scenes 0:3000 [--preset paper] [--jobs 2]
"""

from __future__ import annotations

import argparse
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))


def _check(args: tuple[int, int, str]) -> dict:
    from boxworld import make_scene
    from shapely.geometry import Point, Polygon

    from hybridloc_cli.config import RunConfig
    from hybridloc_cli.methods.hybrid.localizer import HybridPipeline
    from hybridloc_cli.sensors import get_profile

    lo, hi, preset = args
    profile = get_profile("hdl64")
    cfg = RunConfig()
    cfg.hybrid.hough.preset = preset
    out = {"ok": 0, "no_facades": 0, "missed": [], "other": []}
    for k in range(lo, hi):
        seed = int(np.random.default_rng(k).integers(0, 2**31 - 1))
        scene = make_scene(np.random.default_rng(seed), profile)
        fs = HybridPipeline(scene.published, profile, cfg.hybrid).feasible_set(scene.frame)
        t = scene.truth
        if fs.status == "ok":
            out["ok"] += 1
            inside = Polygon(fs.polygon + fs.origin).distance(Point(t.x, t.y)) <= 1e-3 and fs.theta.contains(t.yaw)
            if not inside:
                out["missed"].append(seed)
        elif fs.status == "no_facades":
            out["no_facades"] += 1
        else:
            out["other"].append((seed, fs.status))
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", default="0:1000", help="scene indices START:STOP")
    ap.add_argument("--preset", default="authors-code", choices=["authors-code", "paper", "planar"])
    ap.add_argument("--jobs", type=int, default=2)
    a = ap.parse_args(argv)
    lo, hi = (int(x) for x in a.scenes.split(":"))
    edges = np.linspace(lo, hi, a.jobs + 1).astype(int)
    with ProcessPoolExecutor(a.jobs) as ex:
        parts = list(ex.map(_check, [(int(edges[i]), int(edges[i + 1]), a.preset) for i in range(a.jobs)]))
    ok = sum(p["ok"] for p in parts)
    missed = [s for p in parts for s in p["missed"]]
    other = [s for p in parts for s in p["other"]]
    for s in missed:
        print(f"missed: seed {s}")
    for s, st in other:
        print(f"status {st}: seed {s}")
    print(f"{hi - lo} scenes ({a.preset}): {ok} with a set, {sum(p['no_facades'] for p in parts)} no_facades; "
          f"truth outside {len(missed)}, other statuses {len(other)}")
    return 1 if missed or other else 0


if __name__ == "__main__":
    raise SystemExit(main())
