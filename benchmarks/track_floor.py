"""The floor of interval tracking: the exact tracked pose set of perfect lines, sampled in heading (issue 12).

For a simulated drive (``hybridloc simulate``; the true map is the scenario's ``simulation.map_path`` or the
rebuilt procedural city) this carries, frame by frame, the pose set that the declared bounds leave when
every facade the scan sees is known with its exact line (``interval_ablation.seen_matches``: perfect
extraction, perfect recall) — no enclosure, and no product of a polygon and an arc:

* the set is kept as *slices*: for each heading θ_j = j·``step`` the exact positions (a shapely polygon, possibly
  not convex) at that heading;
* propagation: slice j moved by the odometry's true increments — its polygon dilated by a disc of the increment
  box's smaller half-width, rotated and shifted to the box centre at θ_j, sent to every slice j' whose heading
  θ_j' lies in θ_j + [dθ] (the declared yaw bound) — each slice the union of what reaches it;
* measurement: ∩ the prior's box and arc, ∩ the exact per-heading set of this frame's seen facades
  (``interval_ablation.exact_halfplanes``: the exact line must pass through both published endpoints' boxes,
  its normal within the angle bound);
* an empty set re-initialises from the frame's own exact set (counted).

Every step keeps a *subset* of the exact tracked set — headings only at the samples, a disc inside the
increment box, the moved headings only from sampled ones — so the radii are a floor: no sound tracker (with
any line extractor, association or set representation) can report smaller sets from these bounds on this
drive; the hull of the slices is the floor of a convex polygon × arc. Against it the tracker's own sets
(``hybrid-track``) and the single-frame exact floor (``interval_ablation.py --exact``).

Usage::

    .venv/bin/python benchmarks/track_floor.py SCENARIO_DIR [...] [--set map.pos_bound_m=1.0 ...] [--frames N]

prints per drive and in all: average small / large side radius and orientation radius of the floor, its
containment (the truth at the nearest sampled heading), re-initialisations, and writes ``--out FILE.json``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import shapely
from shapely import affinity
from shapely.geometry import Point, Polygon

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

import interval_ablation as ia  # noqa: E402

from hybridloc_cli.evaluation.metrics import rectangle_radii  # noqa: E402
from hybridloc_cli.evaluation.runner import config_for_run, prepare  # noqa: E402
from hybridloc_cli.geometry.angles import wrap_angle  # noqa: E402
from hybridloc_cli.geometry.polygon import box_vertices, clip_halfplanes  # noqa: E402
from hybridloc_cli.geometry.se2 import OdometryBounds  # noqa: E402
from hybridloc_cli.methods.hybrid.localizer import HybridPipeline  # noqa: E402


def _measured(pub, seen, origin, off, r, th, pos_bound, angle_bound) -> Polygon | None:
    """This frame's exact position set at heading ``th`` (anchor frame), None when ``th`` fits no facade."""
    box = box_vertices(-r, -r, r, r)
    if not seen:
        return Polygon(box + off)
    hp = ia.exact_halfplanes(pub, seen, origin, th, pos_bound, angle_bound)
    if hp is None:
        return None
    poly = clip_halfplanes(box, hp)
    return Polygon(poly + off) if len(poly) >= 3 else None


def track_floor(scenario: Path, config: Path | None, overrides: dict, frames: int | None = None,
                step_deg: float = 0.05) -> dict:
    dataset, cfg = config_for_run(scenario, config, overrides)
    inp = prepare(dataset, cfg, methods=["hybrid-track"])
    ctx = inp.context
    pub = ctx.map
    true = ia._true_facades(scenario, pub.crs, cfg.map)
    ids = ia._published_ids(scenario)
    pipe = HybridPipeline(pub, ctx.sensor, ctx.config.hybrid)
    seen_by_frame, csv_to_pub, truth = ia._seen_facades(scenario, ctx.config, pub)
    bounds = OdometryBounds.from_config(ctx.config.odometry)
    pos_bound, angle_bound = ctx.config.map.pos_bound_m, np.deg2rad(ctx.config.map.angle_bound_deg)
    step = np.deg2rad(step_deg)
    anchor = None
    slices: dict[int, Polygon] = {}
    rows = []
    n = len(inp.dataset) if frames is None else min(frames, len(inp.dataset))
    for i in range(n):
        fr = inp.dataset[i]
        t0 = time.perf_counter()
        tr, prior = fr.truth, fr.prior
        # the frame's boxes only: the simulator's record says which facade each box hit
        seen = ia.seen_matches(i, pipe.frame_boxes(fr), tr, seen_by_frame, csv_to_pub, truth, pub, true, ids)
        origin = np.array([prior.x, prior.y])  # the pipeline's local frame: the prior centre
        if anchor is None:
            anchor = origin.copy()
        off = origin - anchor
        r = float(prior.pos_radius_m)
        prior_box = shapely.box(off[0] - r, off[1] - r, off[0] + r, off[1] + r)

        def fresh(prior=prior, prior_box=prior_box) -> dict[int, Polygon]:
            lo = int(np.ceil((prior.yaw - prior.yaw_radius_rad) / step))
            hi = int(np.floor((prior.yaw + prior.yaw_radius_rad) / step))
            return {j: prior_box for j in range(lo, hi + 1)}

        odo = fr.odometry
        if slices and odo is not None and np.all(np.isfinite(odo.delta)):
            dx, dy, dth = bounds.increment_box(np.asarray(odo.delta, dtype=float))
            cx, cy = float(dx.mid), float(dy.mid)
            rad = float(min(dx.hi - dx.mid, dy.hi - dy.mid))
            reach: dict[int, list] = {}
            for j, P in slices.items():
                th = j * step
                c, s = np.cos(th), np.sin(th)
                moved = affinity.translate(P.buffer(rad, quad_segs=2) if rad > 0 else P,
                                           c * cx - s * cy, s * cx + c * cy)
                j_lo, j_hi = int(np.ceil((th + float(dth.lo)) / step)), int(np.floor((th + float(dth.hi)) / step))
                for j2 in range(j_lo, j_hi + 1):
                    reach.setdefault(j2, []).append(moved)
            cand = {j: (g[0] if len(g) == 1 else shapely.union_all(g)) for j, g in reach.items()}
        else:
            cand = fresh()
        reinit = 0
        for attempt in range(2):
            out: dict[int, Polygon] = {}
            for j, P in cand.items():
                th = j * step
                if abs(wrap_angle(th - prior.yaw)) > prior.yaw_radius_rad:
                    continue
                M = _measured(pub, seen, origin, off, r, th, pos_bound, angle_bound)
                if M is None:
                    continue
                Q = P.intersection(M) if P is not prior_box else M.intersection(prior_box)
                if not Q.is_empty and Q.area > 0:
                    out[j] = Q
            if out or attempt == 1:
                break
            reinit = int(bool(slices))  # empty: a bound was violated (or a sampling gap) — start again
            cand = fresh()
        slices = out
        dt = time.perf_counter() - t0
        row = {"frame": i, "seen": len(seen), "reinit": reinit, "slices": len(slices), "time_s": dt}
        if slices:
            hull = shapely.union_all(list(slices.values())).convex_hull
            small, large = rectangle_radii(np.array([affinity.translate(hull, *anchor)], dtype=object))
            js = np.array(sorted(slices))
            row.update(small=float(small[0]), large=float(large[0]), orient=float((js[-1] - js[0]) * step / 2),
                       orient_deg=float(np.rad2deg((js[-1] - js[0]) * step / 2)))
            here = Point(tr.x - anchor[0], tr.y - anchor[1])
            near = [P for j, P in slices.items() if abs(wrap_angle(j * step - tr.yaw)) <= step]
            row["inside"] = bool(near) and shapely.union_all(near).distance(here) <= 1e-3
        rows.append(row)
    return {"scenario": str(scenario), "step_deg": step_deg, "rows": rows}


def summary(results: list[dict]) -> dict:
    rows = [r for res in results for r in res["rows"] if "small" in r]
    if not rows:
        return {"frames": 0}
    return {"frames": len(rows),
            "avg_small_side_radius_m": float(np.mean([r["small"] for r in rows])),
            "avg_large_side_radius_m": float(np.mean([r["large"] for r in rows])),
            "avg_orientation_radius_deg": float(np.mean([r["orient_deg"] for r in rows])),
            "containment_pct": 100.0 * float(np.mean([r["inside"] for r in rows])),
            "reinit": int(sum(r["reinit"] for r in rows)),
            "frames_without_a_facade": int(sum(r["seen"] == 0 for r in rows)),
            "median_time_s": float(np.median([r["time_s"] for r in rows]))}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenarios", nargs="+", type=Path)
    ap.add_argument("--config", type=Path, default=None)
    ap.add_argument("--frames", type=int, default=None)
    ap.add_argument("--step-deg", type=float, default=0.05, help="heading sample step of the slices (deg)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="a dotted config override, e.g. map.pos_bound_m=1.0")
    ap.add_argument("--out", type=Path, default=None)
    a = ap.parse_args(argv)
    overrides = ia.overrides_of(ap, a.set)
    results = []
    print("| drive | frames | small / large side radius (m) | orientation radius (°) | containment | re-init | "
          "frames without a facade |")
    print("| --- | ---: | --- | ---: | ---: | ---: | ---: |")
    for s in a.scenarios:
        res = track_floor(s, a.config, overrides, a.frames, a.step_deg)
        results.append(res)
        m = summary([res])
        print(f"| {s.name} | {m['frames']} | {m['avg_small_side_radius_m']:.2f} / {m['avg_large_side_radius_m']:.2f} | "
              f"{m['avg_orientation_radius_deg']:.2f} | {m['containment_pct']:.1f} % | {m['reinit']} | "
              f"{m['frames_without_a_facade']} |", flush=True)
    m = summary(results)
    print(f"| all | {m['frames']} | {m['avg_small_side_radius_m']:.2f} / {m['avg_large_side_radius_m']:.2f} | "
          f"{m['avg_orientation_radius_deg']:.2f} | {m['containment_pct']:.1f} % | {m['reinit']} | "
          f"{m['frames_without_a_facade']} |")
    if a.out:
        a.out.parent.mkdir(parents=True, exist_ok=True)
        a.out.write_text(json.dumps({"summary": m, "per_drive": [summary([r]) for r in results],
                                     "results": results}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
