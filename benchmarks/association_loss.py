"""Where the seen facades of a simulated drive drop out of the interval method's association.

For every frame of a scenario directory written by ``hybridloc simulate`` (with its facade-hit record), each
facade that is *seen* (eval's definition, docs/evaluation.md *Association*) is followed through the stages
of ``HybridPipeline.feasible_set`` up to the association (``_resolve_shared``), mirrored here step by step
with the run's default configuration:

* ``not near Φ_init / too short``: not among the facades near the prior box (``facades_near``, length);
* ``back faces Φ_init``: its outer side cannot face the sensor from the prior box;
* ``no line from the iHT``: a candidate, but the interval Hough transform extracted no line for it;
* ``line dropped``: it had a line, but the line shared boxes with lines of non-parallel facades and the
  group was dropped as ambiguous (or it only claimed boxes: a short facade);
* ``matched``: some match names it (eval's ``assoc_seen_matched``; the script asserts nothing, but on the
  drives of docs/evaluation.md its count equals eval's).

Usage::

    .venv/bin/python benchmarks/association_loss.py SCENARIO_DIR [FRAMES]
"""

from __future__ import annotations

import sys
from collections import Counter
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from hybridloc_cli.evaluation.association import _thresholds, load_truth  # noqa: E402
from hybridloc_cli.evaluation.runner import config_for_run, prepare  # noqa: E402
from hybridloc_cli.features.boxes import lidar_boxes  # noqa: E402
from hybridloc_cli.geometry.angles import Arc  # noqa: E402
from hybridloc_cli.geometry.interval import Interval  # noqa: E402
from hybridloc_cli.methods.hybrid.facades import facade_params  # noqa: E402
from hybridloc_cli.methods.hybrid.hough import interval_hough_many  # noqa: E402
from hybridloc_cli.methods.hybrid.localizer import HybridPipeline, _resolve_shared  # noqa: E402
from hybridloc_cli.methods.hybrid.position import ndot_box  # noqa: E402
from hybridloc_cli.methods.hybrid.select import select_clusters  # noqa: E402


def losses(scenario: Path, frames: int | None = None) -> Counter:
    dataset, cfg = config_for_run(scenario, None, {})
    inp = prepare(dataset, cfg, methods=["hybrid"])
    bmap, hc = inp.context.map, cfg.hybrid
    fac = bmap.facades
    truth = load_truth(str(scenario), scenario)
    if truth is None:
        raise SystemExit(f"{scenario}: no facade-hit record (simulate it again with this version)")
    if not np.allclose(truth.facades[["x1_m", "y1_m"]].to_numpy(), fac.a1, atol=1e-3):
        raise SystemExit(f"{scenario}: the loaded map's facades are not those of facades.csv")
    min_support, min_len, max_boxes = _thresholds(None, truth)
    pipe = HybridPipeline(bmap, inp.context.sensor, hc)
    count: Counter = Counter()
    n_frames = len(inp.dataset) if frames is None else min(frames, len(inp.dataset))
    for i in range(n_frames):
        h = truth.hits[truth.hits.frame == i]
        n = truth.band_returns(i)
        keep = min(1.0, max_boxes / n) if n else 1.0
        long = fac.length[h.facade.to_numpy()] >= min_len
        seen = set(h[(h.band_hits.to_numpy() * keep >= min_support) & long].facade.tolist())
        if not seen:
            continue
        fr = inp.dataset[i]
        prior = fr.prior
        o, r = np.array([prior.x, prior.y]), prior.pos_radius_m
        # the stages of HybridPipeline.feasible_set (no init), up to the association
        boxes = lidar_boxes(fr.scan, inp.context.sensor, band=tuple(hc.ground_band_m), max_range_m=hc.max_range_m,
                            max_boxes=hc.max_boxes, rng=np.random.default_rng(fr.index))
        reach = r + min(hc.max_facade_distance_m, hc.max_range_m)
        ids = bmap.facades_near(o[0] - reach, o[1] - reach, o[0] + reach, o[1] + reach)
        ids = ids[fac.length[ids] >= min(1.0, pipe.hough.min_length_m)]
        tx = ty = Interval(np.nextafter(-r, -np.inf), np.nextafter(r, np.inf))
        th_iv = Arc.around(prior.yaw, prior.yaw_radius_rad).to_interval_near(prior.yaw)
        fp = facade_params(fac, ids, o)
        reach_d = ndot_box(fp.alpha, Interval(np.full(len(ids), tx.lo), np.full(len(ids), tx.hi)),
                           Interval(np.full(len(ids), ty.lo), np.full(len(ids), ty.hi)))
        d_win = fp.d - reach_d
        vis = np.flatnonzero(d_win.lo < 0.0)
        fp, d_win = facade_params(fac, ids[vis], o), d_win[vis]
        clusters = select_clusters(boxes, fp, tx, ty, th_iv)
        d_wins = Interval(d_win.lo, np.minimum(d_win.hi, 0.0))
        short = (fp.length < pipe.hough.min_length_m).tolist()
        res = interval_hough_many(boxes, clusters, fp.alpha - th_iv, d_wins, pipe.hough, fp.ids.tolist(), short,
                                  threads=hc.threads)
        lines = [ln for ln in res if ln is not None]
        matches, _ = _resolve_shared(lines, fac, len(boxes))
        near, cand = set(ids.tolist()), set(fp.ids.tolist())
        with_line = {ln.facade for ln in lines}
        named = {f for m in matches for f in m.facades}
        for f in seen:
            if f in named:
                count["matched"] += 1
            elif f not in near:
                count["not near Φ_init / too short"] += 1
            elif f not in cand:
                count["back faces Φ_init"] += 1
            elif f not in with_line:
                count["no line from the iHT"] += 1
            else:
                count["line dropped (ambiguous group / claim-only)"] += 1
                count[f"  of which {_partners(f, lines, fac)}"] += 1
        count["seen"] += len(seen)
    return count


def _partners(f: int, lines, fac) -> str:
    """What a dropped line of facade f shared its boxes with (more than a tenth of the smaller support, the
    grouping rule of ``_resolve_shared``): a short facade's claim, a facade of the same building, another
    building's."""
    mine = next(ln for ln in lines if ln.facade == f)
    kinds = set()
    for ln in lines:
        if ln.facade == f:
            continue
        shared = len(np.intersect1d(mine.support, ln.support, assume_unique=False))
        if shared > 0.1 * min(len(mine.support), len(ln.support)):
            kinds.add("a short facade's claim" if ln.claim_only else
                      "a facade of the same building" if fac.building[ln.facade] == fac.building[f] else
                      "another building's facade")
    if not kinds:
        return "shared only through other lines of the group"
    return "shared with " + " + ".join(sorted(kinds))


if __name__ == "__main__":
    sc = Path(sys.argv[1])
    c = losses(sc, int(sys.argv[2]) if len(sys.argv) > 2 else None)
    seen = c.pop("seen", 0)
    print(f"{sc.name}: {seen} seen facades (frames × facades)")
    for k, v in sorted(c.items(), key=lambda kv: (kv[0].startswith("  "), -kv[1])):
        print(f"  {k}: {v} ({100 * v / max(seen, 1):.1f} %)")
