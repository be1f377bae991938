"""How often the iHT's step test (docs/interval.md "Additions for soundness" item 3) would split a matched line.

For every frame of the given simulated drives the interval pipeline runs with the step test off
(``min_step_m`` infinite, so every thin support stays one line), and each matched line's primary support (the
peak line's own boxes) is put to ``_kernels._step_split`` at the given residual ratios, along the midpoint of
the line's [α_l] — the test the extraction applies to every thin support along its peak cells' angle. It
prints, per drive and ratio, the matched lines and how many the test would split, with their steps and
ratios::

    .venv/bin/python benchmarks/step_stats.py results/paper/datasets/karlsruhe_lod2-seed0-* \\
        --config configs/paper_lod2.yaml --frames 300 --ratios 0.3,0.5
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from hybridloc_cli.evaluation.runner import config_for_run, prepare  # noqa: E402
from hybridloc_cli.methods.hybrid import _kernels  # noqa: E402
from hybridloc_cli.methods.hybrid.localizer import HybridPipeline  # noqa: E402


def _fit(px: np.ndarray, py: np.ndarray, am: float, order: np.ndarray, k: int) -> tuple[float, float]:
    """Offset step and residual ratio of the two parallel lines split at position k of ``order``."""
    s = -px * np.sin(am) + py * np.cos(am)
    r = px * np.cos(am) + py * np.sin(am)
    s, r = s[order] - s[order[0]], r[order] - r[order[0]]

    def sse(u, v):
        u, v = u - u.mean(), v - v.mean()
        return float(v @ v - (u @ v) ** 2 / (u @ u)), u, v

    one, _, _ = sse(s, r)
    (_, u0, v0), (_, u1, v1) = sse(s[:k], r[:k]), sse(s[k:], r[k:])
    b = (u0 @ v0 + u1 @ v1) / (u0 @ u0 + u1 @ u1)
    two = float(v0 @ v0 + v1 @ v1 - b * (u0 @ v0 + u1 @ v1))
    step = (r[k:].mean() - b * s[k:].mean()) - (r[:k].mean() - b * s[:k].mean())
    return abs(step), two / one


def drive_stats(scenario: Path, config: Path | None, frames: int, ratios: list[float], min_step: float) -> dict:
    dataset, cfg = config_for_run(scenario, config, {})
    inp = prepare(dataset, cfg, methods=["hybrid"])
    pipe = HybridPipeline(inp.context.map, inp.context.sensor, inp.context.config.hybrid)
    pipe.hough = dataclasses.replace(pipe.hough, min_step_m=np.inf)
    lines = 0
    split: dict[float, list] = {r: [] for r in ratios}
    for i in range(min(frames, len(inp.dataset))):
        fr = inp.dataset[i]
        fs = pipe.feasible_set(fr)
        if fs.status != "ok":
            continue
        for m in fs.matches:
            prim = m.line.primary
            lines += 1
            px, py = fs.boxes.centre[prim, 0].astype(float), fs.boxes.centre[prim, 1].astype(float)
            am = float(m.line.alpha.mid)
            order = np.argsort(-px * np.sin(am) + py * np.cos(am))
            for r in ratios:
                k = _kernels._step_split(px, py, am, order, _kernels._MIN_BEND_SIDE, min_step, r)
                if k > 0:
                    step, ratio = _fit(px, py, am, order, k)
                    split[r].append({"frame": i, "boxes": len(prim), "step_m": round(step, 3),
                                     "ratio": round(ratio, 3)})
    return {"drive": scenario.name, "frames": min(frames, len(inp.dataset)), "matched_lines": lines,
            "split": {str(r): v for r, v in split.items()}}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenarios", nargs="+", type=Path)
    ap.add_argument("--config", type=Path, default=None)
    ap.add_argument("--frames", type=int, default=40)
    ap.add_argument("--ratios", default="0.3,0.5", help="residual ratios to test (comma-separated)")
    ap.add_argument("--min-step", type=float, default=0.15, help="the step test's minimum offset (m)")
    ap.add_argument("--out", type=Path, default=None, help="write the counts as JSON")
    a = ap.parse_args(argv)
    ratios = [float(r) for r in a.ratios.split(",")]
    out = []
    for sc in a.scenarios:
        st = drive_stats(sc, a.config, a.frames, ratios, a.min_step)
        out.append(st)
        parts = []
        for r in ratios:
            v = st["split"][str(r)]
            desc = ""
            if v:
                steps, rat = [x["step_m"] for x in v], [x["ratio"] for x in v]
                desc = f" (steps {min(steps):.2f}–{max(steps):.2f} m, ratios {min(rat):.2f}–{max(rat):.2f})"
            parts.append(f"ratio ≤ {r}: {len(v)}{desc}")
        print(f"{st['drive']}: {st['matched_lines']} matched lines in {st['frames']} frames; split " + "; ".join(parts))
    if a.out:
        a.out.write_text(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
