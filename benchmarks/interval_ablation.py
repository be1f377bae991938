"""Where the interval method's set size comes from: an ablation against oracles on simulated drives.

For every frame of a simulated scenario directory (``hybridloc simulate``; the true map is the file named in
its ``scenario.yaml``) the interval pipeline runs as usual, then its associations are judged and its local
lines replaced:

* **match correctness** — a match is *correct* when the published facade it was matched to belongs to the
  true wall its supporting boxes lie on: with the true pose, at least half of the line's primary boxes lie
  within 0.3 m of that facade's true wall (the true map's facade of the same building nearest to it). The
  script reports the share of correct matches (association precision);
* **(a) oracle lines** — the pipeline's correct matches with their local lines replaced by the exact line of
  the true wall in the true sensor frame (point intervals): the set size that the map bounds alone leave for
  these associations — the floor under the stated bounds;
* **(b) extracted lines, correct matches only** — the pipeline's own lines of the correct matches;
* **(c) the full pipeline** — every match, as ``hybrid`` computes it.

For each variant the script also takes the bounded estimate inside that variant's set, with the paper's cost
(Eq. 11) and with the map-error cost (``hybrid.lm_cost: map-error``), and the set's centroid, and reports their
translation RMSE over the frames: (a0)'s is the floor of a single-frame estimate under the map's errors (every
seen facade, rightly associated, its own returns).

Usage::

    .venv/bin/python benchmarks/interval_ablation.py SCENARIO_DIR [SCENARIO_DIR ...] --config configs/paper_lod2.yaml

prints a table (average small-side radius, orientation radius, containment per variant over the frames
where the full pipeline has a set) and writes it with ``--out FILE.json``. ``--all-frames`` averages over every
frame instead, with the prior box where a variant has no set (as ``results/paper/summary.json`` does);
``--exact`` adds **(x)**, the exact pose set that the map bounds leave for every seen facade's exact line (no
enclosure: :func:`exact_set`) — the floor of any sound single-frame set with perfect lines and recall.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import yaml
from shapely.geometry import MultiPoint, Point, Polygon

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from hybridloc_cli.config import MapConfig  # noqa: E402
from hybridloc_cli.evaluation.metrics import rectangle_radii  # noqa: E402
from hybridloc_cli.evaluation.runner import config_for_run, prepare  # noqa: E402
from hybridloc_cli.geometry.angles import Arc  # noqa: E402
from hybridloc_cli.geometry.interval import Interval  # noqa: E402
from hybridloc_cli.geometry.polygon import (  # noqa: E402
    HalfPlanes,
    box_vertices,
    clip_halfplanes,
    polygon_centroid,
)
from hybridloc_cli.maps.loader import load_map  # noqa: E402
from hybridloc_cli.methods.hybrid.hough import LocalLine  # noqa: E402
from hybridloc_cli.methods.hybrid.localizer import HybridPipeline  # noqa: E402
from hybridloc_cli.methods.hybrid.position import Match  # noqa: E402


def _true_facades(scenario: Path, crs: str, cfg: MapConfig):
    spec = yaml.safe_load((scenario / "scenario.yaml").read_text())
    sim = spec.get("simulation", {})
    path = sim.get("map_path")
    if path:
        return load_map(path, crs=sim.get("map_crs"), config=cfg)
    # the procedural city: rebuilt from the scenario's parameters and seed (the simulator's first stream)
    import tempfile

    from hybridloc_cli.config.simulation import SimulationConfig
    from hybridloc_cli.simulation.city import procedural_city
    from hybridloc_cli.simulation.simulate import STAGES
    from hybridloc_cli.simulation.writers import write_osm

    params = SimulationConfig.model_validate(sim)
    stream = np.random.default_rng(params.seed).spawn(len(STAGES))[STAGES.index("city")]
    src = procedural_city(params.city, stream)
    with tempfile.TemporaryDirectory() as tmp:
        osm = write_osm(Path(tmp) / "true.osm", src.buildings, src.streets, src.crs)
        return load_map(osm, crs=src.crs, config=cfg)


def _published_ids(scenario: Path) -> dict[str, str]:
    """Published building id → true building id: an OSM map written by ``simulate`` tags each building with
    ``ref:hybridloc`` (its true id); a CityGML one keeps the ids."""
    osm = scenario / "map.osm"
    if not osm.is_file():
        return {}
    sim = yaml.safe_load((scenario / "scenario.yaml").read_text()).get("simulation", {})
    if not sim.get("map_path"):  # the rebuilt procedural city is written by the same writer, in the same
        return {}                # order: its ids are the published ones
    from lxml import etree

    out = {}
    for kind in ("way", "relation"):
        for el in etree.parse(str(osm)).getroot().iter(kind):
            ref = el.find("tag[@k='ref:hybridloc']")
            if ref is not None:
                out[f"{kind}/{el.get('id')}"] = ref.get("v")
    return out


def _counterpart(pub, true, f: int, ids: dict[str, str]) -> int | None:
    """The true facade of the same building nearest (in angle and offset) to published facade f."""
    bid = pub.buildings[pub.facades.building[f]].id
    bid = ids.get(bid, bid)
    cand = [k for k, b in enumerate(true.buildings) if b.id == bid]
    if not cand:
        return None
    ids = np.flatnonzero(np.isin(true.facades.building, cand))
    if not len(ids):
        return None
    tf, pf = true.facades, pub.facades
    da = np.abs(np.angle(np.exp(1j * (tf.alpha[ids] - pf.alpha[f]))))
    mid = 0.5 * (pf.a1[f] + pf.a2[f])
    off = np.abs(np.einsum("ij,ij->i", tf.normal[ids], mid - tf.a1[ids]))
    score = da * 20.0 + off
    k = int(np.argmin(score))
    return int(ids[k]) if da[k] < np.deg2rad(10) and off[k] < 5.0 else None


def _seen_facades(scenario: Path, config, pub):
    """The simulator's record: per frame the facades.csv ids seen well enough for the preset (as ``eval``'s
    association recall counts them), the map from facades.csv ids to the published map's facade indices, and
    the record itself (None without one)."""
    from scipy.spatial import cKDTree

    from hybridloc_cli.evaluation.association import IDENTITY_TOL_M, load_truth, per_frame_seen

    truth = load_truth(str(scenario), scenario)
    if truth is None:
        return {}, {}, None
    seen = per_frame_seen(truth, {"hybrid": config.hybrid.model_dump()})
    fac = truth.facades
    ends = np.concatenate([pub.facades.a1, pub.facades.a2], axis=1)
    d, j = cKDTree(ends).query(fac[["x1_m", "y1_m", "x2_m", "y2_m"]].to_numpy(float))
    ok = d <= IDENTITY_TOL_M
    return seen, dict(zip(fac["facade"].to_numpy(int)[ok].tolist(), j[ok].tolist(), strict=True)), truth


def _true_wall_distance(true, g: int, pts_world: np.ndarray) -> np.ndarray:
    a1, a2 = true.facades.a1[g], true.facades.a2[g]
    u = (a2 - a1) / np.linalg.norm(a2 - a1)
    s = np.clip((pts_world - a1) @ u, 0.0, np.linalg.norm(a2 - a1))
    return np.linalg.norm(pts_world - (a1 + s[:, None] * u), axis=1)


def _radii(poly: np.ndarray, theta) -> tuple[float, float]:
    if theta is None or len(poly) == 0:
        return float("nan"), float("nan")
    small, _ = rectangle_radii(np.array([Polygon(poly)], dtype=object))
    return float(small[0]), float(np.rad2deg(theta.width) / 2)


def seen_matches(i: int, boxes, tr, seen_by_frame: dict, csv_to_pub: dict, truth, pub, true, ids: dict) -> list:
    """(a0)'s matches of frame ``i``: every facade the simulator's record says the scan sees well enough, with
    the exact line of its true wall in the true sensor frame (pose ``tr``) and its own ``boxes``."""
    seen = []
    labels = truth.returns(i) if truth is not None else None
    for fid in sorted(seen_by_frame.get(i, ())):
        f = csv_to_pub.get(fid)
        g = _counterpart(pub, true, f, ids) if f is not None else None
        if g is None or labels is None:
            continue
        sup = np.flatnonzero(labels[boxes.index] == fid)
        if len(sup) < 2:
            continue
        n_w = true.facades.normal[g]
        a_l = float(np.arctan2(n_w[1], n_w[0]) - tr.yaw)
        d_l = float(n_w @ (true.facades.a1[g] - np.array([tr.x, tr.y])))
        u = np.array([-np.sin(a_l), np.cos(a_l)])
        along = boxes.centre[sup] @ u
        ends = np.array([sup[np.argmin(along)], sup[np.argmax(along)]])
        line = LocalLine(f, Interval(a_l - 1e-9, a_l + 1e-9), Interval(d_l - 1e-9, d_l + 1e-9), ends, sup,
                         len(sup), float(np.ptp(along)), sup)
        seen.append(Match((f,), line))
    return seen


def exact_halfplanes(pub, seen, origin: np.ndarray, th: float, pos_bound: float, angle_bound: float
                     ) -> HalfPlanes | None:
    """The positions (local to ``origin``) at which heading ``th`` fits every facade of ``seen`` with its exact
    line under the map bounds (:func:`exact_set`): four half-planes per facade, or None when ``th`` turns
    some facade's normal beyond ``angle_bound``."""
    f = np.array([m.facades[0] for m in seen])
    a_l = np.array([m.line.alpha.mid for m in seen])
    d_l = np.array([m.line.d.mid for m in seen])
    pn = pub.facades.normal[f]
    phi = np.arctan2(pn[:, 1], pn[:, 0])
    ang = a_l + th
    if np.any(np.abs(np.angle(np.exp(1j * (ang - phi)))) > angle_bound):
        return None
    ends = np.stack([pub.facades.a1[f], pub.facades.a2[f]], axis=1) - origin  # (F, 2, 2) local
    n = np.stack([np.cos(ang), np.sin(ang)], axis=1)  # (F, 2)
    slack = pos_bound * np.abs(n).sum(axis=1)
    nc = np.einsum("fj,fkj->fk", n, ends) - d_l[:, None]  # (F, 2): n·c − d_l per endpoint
    # |nc − n·t| ≤ slack  ⇔  n·t ≤ nc + slack  and  −n·t ≤ slack − nc
    normals = np.concatenate([np.repeat(n, 2, axis=0), -np.repeat(n, 2, axis=0)])
    offsets = np.concatenate([(nc + slack[:, None]).ravel(), (slack[:, None] - nc).ravel()])
    return HalfPlanes(normals, offsets)


def exact_set(pub, seen, origin: np.ndarray, prior_r: float, th0, pos_bound: float, angle_bound: float,
              step_rad: float = np.deg2rad(0.02)) -> tuple[np.ndarray, object]:
    """(x): the exact pose set that the map bounds leave for exactly known lines — no enclosure, no line
    error. A pose (t, θ) fits a facade when the world line of its exact local line, n(α_l + θ)·(q − t) = d_l,
    passes through both published endpoints' boxes (± ``pos_bound`` per axis: there are true endpoints within
    the bounds on it) and its normal lies within ``angle_bound`` of the published facade's. For a fixed θ that
    is four half-planes per facade (|n·c − d_l − n·t| ≤ b(|n_x| + |n_y|) for each endpoint box centre c), so
    the position set of each sampled θ (``step_rad`` apart over the prior arc) is a convex polygon; the
    result is the convex hull of these (the shape every set of the pipeline has) and the arc of the θ's with
    a non-empty polygon, widened by one step each side. The floor of any sound single-frame set with these
    associations."""
    box = box_vertices(-prior_r, -prior_r, prior_r, prior_r)
    if not seen:
        return box, th0
    n_th = max(2, int(np.ceil(th0.width / step_rad)) + 1)
    thetas = th0.lo + np.linspace(0.0, th0.width, n_th)
    pts, kept = [], []
    for th in thetas:
        hp = exact_halfplanes(pub, seen, origin, th, pos_bound, angle_bound)
        poly = clip_halfplanes(box, hp) if hp is not None else np.zeros((0, 2))
        if len(poly):
            pts.append(poly)
            kept.append(th)
    if not kept:
        return np.zeros((0, 2)), None
    hull = np.asarray(MultiPoint(np.concatenate(pts)).convex_hull.exterior.coords)[:-1]
    lo, hi = min(kept) - step_rad, max(kept) + step_rad
    return hull, Arc(lo, hi - lo)


def _estimate_errors(pipe: HybridPipeline, fs, matches, poly: np.ndarray, th, here: np.ndarray) -> dict:
    """Translation errors (m) of the set's centroid and of the bounded estimate inside (poly, th) from these
    matches, with Eq. 11 and with the map-error cost (``here``: the truth in the local frame)."""
    nan = float("nan")
    if th is None or len(poly) < 3:
        return {"err_centroid": nan, "err_paper": nan, "err_map": nan}
    c = polygon_centroid(poly)
    out = {"err_centroid": float(np.hypot(*(c - here)))}
    if not matches:
        return {**out, "err_paper": out["err_centroid"], "err_map": out["err_centroid"]}
    sub = replace(fs, matches=list(matches), polygon=poly, theta=th, excluded=[])
    for key, me in (("err_paper", False), ("err_map", True)):
        out[key] = float(np.hypot(*(pipe.bounded_estimate(sub, me).p[:2] - here)))
    return out


def ablate(scenario: Path, config: Path | None, frames: int | None, passes: int = 1,
           overrides: dict | None = None, all_frames: bool = False, exact: bool = False) -> dict:
    dataset, cfg = config_for_run(scenario, config, {"hybrid.passes": passes, **(overrides or {})})
    inp = prepare(dataset, cfg, methods=["hybrid"])
    pub = inp.context.map
    true = _true_facades(scenario, pub.crs, cfg.map)
    ids = _published_ids(scenario)
    pipe = HybridPipeline(pub, inp.context.sensor, inp.context.config.hybrid)
    seen_by_frame, csv_to_pub, truth = _seen_facades(scenario, inp.context.config, pub)
    rows = []
    n = len(inp.dataset) if frames is None else min(frames, len(inp.dataset))
    for i in range(n):
        fr = inp.dataset[i]
        t0 = time.perf_counter()
        fs = pipe.feasible_set(fr)
        t1 = time.perf_counter()
        if fr.truth is None or (fs.status != "ok" and not (all_frames and fs.boxes is not None)):
            continue
        # (c) with hybrid.passes; (a), (b) from the first pass
        full = pipe.refined_set(fr) if passes > 1 and fs.status == "ok" else fs
        t_full = time.perf_counter() - t1 if passes > 1 else t1 - t0
        tr = fr.truth
        loc = np.array([tr.x, tr.y]) - fs.origin
        c, s = np.cos(tr.yaw), np.sin(tr.yaw)
        rot = np.array([[c, -s], [s, c]])
        correct, oracle, single = [], [], []
        for m in fs.matches:
            q = fs.boxes.centre[m.line.primary] @ rot.T + np.array([tr.x, tr.y])
            good = None
            for f in m.facades:
                g = _counterpart(pub, true, f, ids)
                if g is not None and np.mean(_true_wall_distance(true, g, q) < 0.3) >= 0.5:
                    good = (f, g)
                    break
            if good is None:
                continue
            correct.append(m)
            f, g = good
            single.append(Match((f,), m.line))
            # the true wall's line in the true sensor frame (outward normal seen from the sensor: d < 0)
            n_w = true.facades.normal[g]
            a_l = float(np.arctan2(n_w[1], n_w[0]) - tr.yaw)
            d_l = float(n_w @ (true.facades.a1[g] - np.array([tr.x, tr.y])))
            eps = 1e-9
            line = replace(m.line, alpha=Interval(a_l - eps, a_l + eps), d=Interval(d_l - eps, d_l + eps),
                           pivot=None, e=None)
            oracle.append(Match((f,), line))
        # (a0) every facade the scan sees well enough (the simulator's record), with its exact line and its
        # own boxes: the floor with perfect recall as well as perfect lines
        seen = seen_matches(i, fs.boxes, tr, seen_by_frame, csv_to_pub, truth, pub, true, ids)
        th0 = Arc.around(fr.prior.yaw, fr.prior.yaw_radius_rad)
        r = fr.prior.pos_radius_m
        row = {"frame": i, "matches": len(fs.matches), "correct": len(correct), "t_full_s": t_full}
        row["seen"] = len(seen)
        for key, ms in (("c_full", fs.matches), ("b_correct", correct), ("a_oracle", oracle), ("a0_seen", seen),
                        ("b1_single", single), ("x_exact", seen)):
            if key == "x_exact":
                if not exact:
                    continue
                mb = inp.context.config.map
                poly, th = exact_set(pub, seen, fs.origin, r, th0, mb.pos_bound_m, np.deg2rad(mb.angle_bound_deg))
            elif key == "c_full" and full.status != "ok":  # what `hybrid` reports without a set: the prior
                th, poly = th0, box_vertices(-r, -r, r, r)
            elif key == "c_full":
                th, poly = full.theta, full.polygon
            elif ms:
                th, poly = pipe._sets(ms, th0, fs.boxes, fs.origin, r, {})
            else:
                th, poly = th0, box_vertices(-r, -r, r, r)
            small, orient = _radii(poly, th)
            here = loc if key != "c_full" else np.array([tr.x, tr.y]) - full.origin
            inside = (th is not None and len(poly) > 0 and th.contains(tr.yaw)
                      and Polygon(poly).distance(Point(*here)) <= 1e-3)
            base = full if key == "c_full" else fs
            row[key] = {"small": small, "orient": orient, "inside": bool(inside),
                        **_estimate_errors(pipe, base, ms, poly, th, here)}
        rows.append(row)
    return {"scenario": str(scenario), "rows": rows}


def summary(results: list[dict]) -> dict:
    rows = [r for res in results for r in res["rows"]]
    out = {"frames": len(rows), "median_time_full_ms": 1e3 * float(np.median([r["t_full_s"] for r in rows])),
           "precision_pct": 100.0 * sum(r["correct"] for r in rows) / max(1, sum(r["matches"] for r in rows))}
    out["seen_per_frame"] = float(np.mean([r.get("seen", 0) for r in rows]))
    out["matches_per_frame"] = float(np.mean([r["matches"] for r in rows]))
    for key in ("x_exact", "a0_seen", "a_oracle", "b1_single", "b_correct", "c_full"):
        if not all(key in r for r in rows):
            continue
        small = np.array([r[key]["small"] for r in rows], dtype=float)
        orient = np.array([r[key]["orient"] for r in rows], dtype=float)
        out[key] = {"avg_small_side_radius_m": float(np.nanmean(small)),
                    "avg_orientation_radius_deg": float(np.nanmean(orient)),
                    "containment_pct": 100.0 * float(np.mean([r[key]["inside"] for r in rows]))}
        for e in ("err_centroid", "err_paper", "err_map"):
            v = np.array([r[key].get(e, np.nan) for r in rows], dtype=float)
            out[key][f"rmse_{e[4:]}_m"] = float(np.sqrt(np.nanmean(v ** 2))) if np.isfinite(v).any() else None
    return out


def overrides_of(ap: argparse.ArgumentParser, items: list[str]) -> dict:
    """The ``--set KEY=VALUE`` options as dotted config overrides; a bad one is the parser's one-line error."""
    from hybridloc_cli.config import parse_assignment
    from hybridloc_cli.errors import ConfigError

    try:
        return dict(parse_assignment(item) for item in items)
    except ConfigError as exc:
        ap.error(str(exc))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenarios", nargs="+", type=Path)
    ap.add_argument("--config", type=Path, default=None)
    ap.add_argument("--frames", type=int, default=None)
    ap.add_argument("--passes", type=int, default=1, help="hybrid.passes of the full pipeline (c)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="a dotted config override for every variant, e.g. hybrid.orientation_splits=4")
    ap.add_argument("--all-frames", action="store_true",
                    help="every frame, the prior where a variant has no set (as results/paper/summary.json "
                         "averages), not only those where the full pipeline has one")
    ap.add_argument("--exact", action="store_true",
                    help="also (x): the exact set of every seen facade's exact line under the bounds, sampled in θ")
    ap.add_argument("--out", type=Path, default=None)
    a = ap.parse_args(argv)
    overrides = overrides_of(ap, a.set)
    results = [ablate(s, a.config, a.frames, a.passes, overrides, a.all_frames, a.exact) for s in a.scenarios]
    summ = summary(results)
    which = "in all" if a.all_frames else "with a set"
    print(f"{summ['frames']} frames {which}; association precision {summ['precision_pct']:.1f} %; "
          f"(c) median {summ['median_time_full_ms']:.0f} ms per frame (interval part, passes {a.passes})")
    print(f"seen facades per frame {summ['seen_per_frame']:.2f}, matches per frame {summ['matches_per_frame']:.2f}")
    print("| variant | avg small-side radius (m) | avg orientation radius (°) | containment | RMSE centroid / "
          "Eq. 11 / map-error (m) |")
    print("| --- | ---: | ---: | ---: | ---: |")
    names = {"x_exact": "(x) the exact set of (a0)'s lines under the bounds (no enclosure)",
             "a0_seen": "(a0) exact lines, every seen facade (recall 1)",
             "a_oracle": "(a) exact lines, correct matches (floor)",
             "b1_single": "(b1) our lines, correct matches, the right facade only",
             "b_correct": "(b) our lines, correct matches",
             "c_full": "(c) full pipeline"}
    for key, label in names.items():
        if key not in summ:
            continue
        s = summ[key]
        rm = " / ".join("–" if s[f"rmse_{e}_m"] is None else f"{s[f'rmse_{e}_m']:.2f}"
                        for e in ("centroid", "paper", "map"))
        print(f"| {label} | {s['avg_small_side_radius_m']:.2f} | {s['avg_orientation_radius_deg']:.2f} | "
              f"{s['containment_pct']:.1f} % | {rm} |")
    if a.out:
        a.out.parent.mkdir(parents=True, exist_ok=True)
        a.out.write_text(json.dumps({"summary": summ, "results": results}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
