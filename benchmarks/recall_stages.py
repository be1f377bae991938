"""Where the seen facades go unmatched: the interval pipeline's stages counted on a simulated drive.

For every frame of a simulated scenario directory (``hybridloc simulate``) the facades the scan sees well
enough (as ``eval``'s association recall counts them: ``evaluation.association.per_frame_seen``) are followed
through ``HybridPipeline.feasible_set`` and each is put in the first stage that loses it:

* ``matched`` — some match of the frame names it (the recall's numerator);
* ``not_candidate`` — not among the facades the map-line selection tests (out of reach, not visible from
  Φ_init, shorter than the minimum);
* ``no_line`` — its iHT gave no line (no significant peak with the minimum support);
* ``see_through`` — its line was dropped by the see-through test (safeguard 10) or left out by
  ``hybrid.corner_exclusion``;
* ``shared`` — its line was dropped as ambiguous by the shared-line rule (safeguard 4);
* ``reduced`` — it was matched but left the matches before Eq. 5 (its direction fits no θ of the set).

Usage::

    .venv/bin/python benchmarks/recall_stages.py results/paper/datasets/karlsruhe_osm-seed0-* \\
        --config configs/paper_osm.yaml [--set hybrid.crossing_share=peak] [--frames 300] [--examples 10]

prints the counts per stage (and, with ``--examples``, the first frames and facades of each lost stage:
frame, facade index, its boxes in the frame, its cluster size, its length) and writes them with ``--out``.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import Counter, defaultdict
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

import interval_ablation as ia  # noqa: E402

from hybridloc_cli.evaluation.runner import config_for_run, prepare  # noqa: E402
from hybridloc_cli.methods.hybrid import localizer as L  # noqa: E402

STAGES = ("matched", "not_candidate", "no_line", "see_through", "shared", "reduced")


class _Recorder:
    """Wraps the pipeline's iHT and shared-line calls to keep what the frame's first pass gave each facade."""

    def __init__(self) -> None:
        self.rec: dict = {}
        self._hough, self._resolve = L.interval_hough_many, L._resolve_shared

    def __enter__(self) -> _Recorder:
        def hough(boxes, clusters, alpha_wins, d_wins, params, ids, short, threads=1):
            res = self._hough(boxes, clusters, alpha_wins, d_wins, params, ids, short, threads=threads)
            if "lines" not in self.rec:  # the first call of the frame (a re-extraction comes later)
                self.rec["clusters"] = {f: len(c) for f, c in zip(ids, clusters, strict=True)}
                self.rec["lines"] = dict(zip(ids, res, strict=True))
            return res

        def resolve(lines, fac, n_boxes, *args, **kwargs):
            out = self._resolve(lines, fac, n_boxes, *args, **kwargs)
            self.rec["kept"] = {ln.facade for ln in lines}
            self.rec["resolved"] = {f for m in out[0] for f in m.facades}
            return out

        L.interval_hough_many, L._resolve_shared = hough, resolve
        return self

    def __exit__(self, *exc) -> None:
        L.interval_hough_many, L._resolve_shared = self._hough, self._resolve


def stages(scenario: Path, config: Path | None, overrides: dict, frames: int | None) -> dict:
    dataset, cfg = config_for_run(scenario, config, overrides)
    inp = prepare(dataset, cfg, methods=["hybrid"])
    pub = inp.context.map
    pipe = L.HybridPipeline(pub, inp.context.sensor, inp.context.config.hybrid)
    seen_by_frame, csv_to_pub, truth = ia._seen_facades(scenario, inp.context.config, pub)
    if truth is None:
        raise SystemExit(f"{scenario}: no simulator record of the facades seen (facade_hits in scenario.yaml)")
    count: Counter = Counter()
    examples: dict[str, list] = defaultdict(list)
    n = len(inp.dataset) if frames is None else min(frames, len(inp.dataset))
    with _Recorder() as r:
        for i in range(n):
            fr = inp.dataset[i]
            r.rec.clear()
            fs = pipe.feasible_set(fr)
            labels = truth.returns(i)
            final = {f for m in fs.matches for f in m.facades}
            for fid in sorted(seen_by_frame.get(i, ())):
                f = csv_to_pub.get(fid)
                if f is None:
                    count["not_in_map"] += 1
                    continue
                if f in final:
                    why = "matched"
                elif f not in r.rec.get("clusters", {}):
                    why = "not_candidate"
                elif r.rec["lines"][f] is None:
                    why = "no_line"
                elif f not in r.rec.get("kept", set()):
                    why = "see_through"
                elif f not in r.rec.get("resolved", set()):
                    why = "shared"
                else:
                    why = "reduced"
                count[why] += 1
                boxes = int(np.sum(labels[fs.boxes.index] == fid)) if labels is not None and fs.boxes else -1
                examples[why].append([i, int(f), boxes, int(r.rec.get("clusters", {}).get(f, -1)),
                                      round(float(pub.facades.length[f]), 2)])
    seen = sum(count.values())
    return {"scenario": str(scenario), "frames": n, "seen": seen, "counts": {k: count.get(k, 0) for k in STAGES},
            "recall": count["matched"] / seen if seen else float("nan"), "examples": dict(examples)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("scenarios", nargs="+", type=Path)
    ap.add_argument("--config", type=Path)
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--frames", type=int)
    ap.add_argument("--examples", type=int, default=0)
    ap.add_argument("--out", type=Path)
    a = ap.parse_args(argv)
    overrides = ia.overrides_of(ap, a.set)
    results = [stages(s, a.config, overrides, a.frames) for s in a.scenarios]
    for res in results:
        c = res["counts"]
        print(f"{res['scenario']}: {res['seen']} seen over {res['frames']} frames, recall {res['recall']:.3f}: "
              + ", ".join(f"{k} {c[k]}" for k in STAGES))
        for k in STAGES[1:]:
            if a.examples and res["examples"].get(k):
                print(f"  {k} (frame, facade, its boxes, cluster, length m): {res['examples'][k][:a.examples]}")
    if a.out:
        a.out.write_text(json.dumps(results, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
