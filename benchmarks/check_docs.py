"""``make check-docs``: re-measure the figures README.md and docs/*.md quote, and fail when one no longer holds.

A documented figure is registered here as a :class:`Figure`: an id, the doc file that quotes it (which carries
the marker ``<!-- check-docs: ID -->`` next to the figure), the function that measures it, and per form
(``full``: what the docs quote; ``short``: a smaller sample for CI) the sample size and the :class:`Claim`
(expected value, tolerance, direction). A run measures every selected figure, writes
``results/check_docs/<form>.json`` (value, claim, verdict, seconds and the command of each figure) and exits 1
when a claim fails or a marker is missing from its doc (or a doc names an unknown id).

Usage::

    .venv/bin/python benchmarks/check_docs.py              # full form (make check-docs)
    .venv/bin/python benchmarks/check_docs.py --short      # short form (make check-docs-short)
    .venv/bin/python benchmarks/check_docs.py --only interval.boxworld_containment --list

Adding a figure: write a ``measure(n, work) -> dict`` (``n``: the form's sample size, ``work``: a scratch
directory; return ``{"value": float, ...details}``), append a :class:`Figure` to :data:`FIGURES`, and put the
marker next to the figure in its doc. Measurements share simulated drives through :func:`simulated_drive`.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import re
import shutil
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "results" / "check_docs"
MARKER = re.compile(r"<!-- check-docs: ([\w.\-]+) -->")


# ------------------------------------------------------------------------------------------------------
# the registry's types
# ------------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Claim:
    """``value`` must be ≥ ``expected − tolerance`` (``at_least``), ≤ ``expected + tolerance`` (``at_most``)
    or within ``expected ± tolerance`` (``near``)."""

    expected: float
    tolerance: float = 0.0
    kind: str = "near"

    def holds(self, value: float) -> bool:
        if not np.isfinite(value):
            return False
        if self.kind == "at_least":
            return value >= self.expected - self.tolerance
        if self.kind == "at_most":
            return value <= self.expected + self.tolerance
        return abs(value - self.expected) <= self.tolerance

    def text(self) -> str:
        if self.kind == "near":
            return f"= {self.expected:g}" + (f" ± {self.tolerance:g}" if self.tolerance else "")
        sign = -1.0 if self.kind == "at_least" else 1.0
        bound = f"{self.expected + sign * self.tolerance:g}"
        slack = f" ({self.expected:g} {'−' if sign < 0 else '+'} {self.tolerance:g})" if self.tolerance else ""
        return f"{'≥' if sign < 0 else '≤'} {bound}{slack}"


@dataclass(frozen=True)
class Form:
    """One form of a check: the sample size given to ``measure`` and the claim its value must meet."""

    n: int
    claim: Claim


@dataclass(frozen=True)
class Figure:
    id: str
    doc: str  # path relative to the repository
    what: str  # the figure as the doc states it
    unit: str
    measure: Callable[[int, Path], dict[str, Any]]
    full: Form
    short: Form
    part_of: str = ""  # several figures may come from one measurement (the first one's id)
    extra: dict[str, Any] = field(default_factory=dict)


# ------------------------------------------------------------------------------------------------------
# shared pieces of the measurements
# ------------------------------------------------------------------------------------------------------
def _tests_module(name: str):
    spec = importlib.util.spec_from_file_location(name, ROOT / "tests" / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    spec.loader.exec_module(mod)
    return mod


def _bench_module(name: str):
    """A script of ``benchmarks/`` as a module (its functions are what the figures re-run)."""
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.spec_from_file_location(name, ROOT / "benchmarks" / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    spec.loader.exec_module(mod)
    return mod


def _need_data(what: str, *parts: str) -> Path:
    """``parts`` under the data root; ConfigError naming ``what`` when it is not there."""
    from hybridloc_cli.errors import ConfigError
    from hybridloc_cli.paths import data_root

    root = data_root()
    path = root.joinpath(*parts) if root else None
    if path is None or not path.exists():
        raise ConfigError(f"{what}: {'/'.join(parts)} is not in the data root ({root})")
    return path


def simulated_drive(work: Path, frames: int, seed: int, map_error: str = "osm", sensor: str = "hdl64",
                    name: str | None = None, **more: Any) -> Path:
    """A simulated drive (``hybridloc simulate --frames F --map-error E --seed S``; the procedural city unless
    ``more`` names a ``map_path``; ``more``: further dotted simulator keys), simulated once per check-docs run
    into ``work`` (``name``: its directory there, needed with ``more``)."""
    from hybridloc_cli.config.simulation import load_simulation_config
    from hybridloc_cli.simulation import simulate

    d = work / (name or f"drive-{map_error}-{sensor}-f{frames}-s{seed}")
    if not (d / "scenario.yaml").exists():
        if d.exists():
            shutil.rmtree(d)
        cfg = load_simulation_config(None, {"frames": frames, "seed": seed, "map_error.model": map_error,
                                            "sensor": sensor, **more})
        simulate(cfg, d)
    return d


def hybrid_metrics(dataset: Path, out: Path, config: Path | None = None, method: str = "hybrid", **overrides: Any):
    """``hybridloc run DATASET --methods METHOD`` (default hybrid; with config overrides) then ``hybridloc
    eval``: the method's :class:`~hybridloc_cli.evaluation.metrics.MethodMetrics`."""
    from hybridloc_cli.config import load_config
    from hybridloc_cli.evaluation.metrics import evaluate
    from hybridloc_cli.evaluation.runner import run

    if out.exists():
        shutil.rmtree(out)
    run(dataset, load_config(config, overrides), out, methods=[method])
    return evaluate(out).methods[method]


_memo: dict[tuple, dict[str, Any]] = {}


def _memoised(fn: Callable[[int, Path], dict[str, Any]]) -> Callable[[int, Path], dict[str, Any]]:
    def wrapped(n: int, work: Path) -> dict[str, Any]:
        key = (fn.__name__, n, str(work))
        if key not in _memo:
            _memo[key] = fn(n, work)
        return _memo[key]

    wrapped.__name__ = fn.__name__
    return wrapped


# ------------------------------------------------------------------------------------------------------
# measurements
# ------------------------------------------------------------------------------------------------------
def boxworld_containment(n: int, work: Path) -> dict[str, Any]:
    """Share (%) of ``n`` random box worlds (tests/boxworld.py, seeds 0…n−1, default configuration) whose set
    contains the truth."""
    from shapely.geometry import Point, Polygon

    from hybridloc_cli.config import RunConfig
    from hybridloc_cli.methods.hybrid.localizer import HybridPipeline
    from hybridloc_cli.sensors import get_profile

    bw = _tests_module("boxworld")
    profile = get_profile("hdl64")
    cfg = RunConfig().hybrid
    inside, statuses = [], {}
    for seed in range(n):
        scene = bw.make_scene(np.random.default_rng(seed), profile)
        fs = HybridPipeline(scene.published, profile, cfg).feasible_set(scene.frame)
        statuses[fs.status] = statuses.get(fs.status, 0) + 1
        ok = fs.status == "ok" and Polygon(fs.polygon + fs.origin).distance(
            Point(scene.truth.x, scene.truth.y)) <= 1e-3 and bool(fs.theta.contains(scene.truth.yaw))
        inside.append(ok)
    misses = [s for s, ok in enumerate(inside) if not ok]
    return {"value": 100.0 * float(np.mean(inside)), "scenes": n, "statuses": statuses, "seeds_missed": misses}


GROUND_BAND_SEEDS = (7, 8, 9)


@_memoised
def ground_band(n: int, work: Path) -> dict[str, Any]:
    """Containment (%) of hybrid on ``n`` drives (60 frames each, procedural city with clutter, ``osm`` map
    error, seeds 7, 8, 9 …) with the default height band and with ``hybrid.ground_band_m: [1.8, 3.5]``."""
    per = {"default": [], "above_cars": []}
    for seed in GROUND_BAND_SEEDS[:n]:
        d = simulated_drive(work, 60, seed)
        per["default"].append(hybrid_metrics(d, work / f"gb-default-{seed}").containment_pct)
        per["above_cars"].append(
            hybrid_metrics(d, work / f"gb-above-{seed}", **{"hybrid.ground_band_m": [1.8, 3.5]}).containment_pct)
    return {k: {"mean": float(np.mean(v)), "std": float(np.std(v)), "per_drive": v} for k, v in per.items()}


def ground_band_default(n: int, work: Path) -> dict[str, Any]:
    r = ground_band(n, work)
    return {"value": r["default"]["mean"], **r}


def ground_band_above_cars(n: int, work: Path) -> dict[str, Any]:
    r = ground_band(n, work)
    return {"value": r["above_cars"]["mean"], **r}


@_memoised
def polygon_modes(n: int, work: Path) -> dict[str, Any]:
    """Containment (%) of the rigorous and the paper polygon constructions on the first ``n`` frames of the
    procedural ``osm`` drive of seed 7 (``simulate --procedural --frames n --map-error osm --seed 7``)."""
    d = simulated_drive(work, n, 7)
    out = {}
    for mode in ("rigorous", "paper"):
        m = hybrid_metrics(d, work / f"poly-{mode}-{n}", **{"hybrid.polygon_mode": mode})
        out[mode] = {"containment_pct": m.containment_pct, "frames": m.frames, "empty_set": m.frames_empty_set}
    return out


def polygon_rigorous(n: int, work: Path) -> dict[str, Any]:
    r = polygon_modes(n, work)
    return {"value": r["rigorous"]["containment_pct"], **r}


def polygon_paper(n: int, work: Path) -> dict[str, Any]:
    r = polygon_modes(n, work)
    return {"value": r["paper"]["containment_pct"], **r}


@_memoised
def relaxation(n: int, work: Path) -> dict[str, Any]:
    """Containment (%) of hybrid with ``hybrid.relax_one_match`` off and on over the first ``n`` frames of
    ``make reproduce``'s Table III drive (seed 0 of ``kaiserslautern_kitti_osm`` in
    ``configs/experiments/reproduce.yaml``, or its procedural stand-in without the OSM file)."""
    from hybridloc_cli.evaluation.metrics import evaluate
    from hybridloc_cli.evaluation.reproduce import experiment_variant, plan, reproduce
    from hybridloc_cli.paths import configs_dir, data_root

    rep = work / f"reproduce-{n}"
    exp_file = experiment_variant(work / "reproduce-hybrid.yaml", methods=["hybrid"], plots=False)
    names = [s.name for s in plan(data_root(), experiment_file=exp_file).scenarios]
    sc = "kaiserslautern_kitti_osm" if "kaiserslautern_kitti_osm" in names else "procedural_kitti_osm"
    res = reproduce(rep, frames=n, seeds=1, workers=1, scenarios=[sc], experiment_file=exp_file, echo=lambda s: None)
    (outcome,) = res.outcomes
    run_dir = rep / "runs" / outcome.run_id
    on = evaluate(run_dir).methods["hybrid"]  # reproduce's own run: the default (relaxation on)
    data = Path(json.loads((run_dir / "run.json").read_text())["dataset"])
    off = hybrid_metrics(data, work / f"relax-off-{n}", configs_dir() / "paper_kitti_osm.yaml",
                         **{"hybrid.relax_one_match": False})
    return {"scenario": sc, "frames": on.frames, "on": on.containment_pct, "off": off.containment_pct,
            "empty_set_off": off.frames_empty_set, "empty_set_on": on.frames_empty_set}


def relaxation_on(n: int, work: Path) -> dict[str, Any]:
    r = relaxation(n, work)
    return {"value": r["on"], **r}


def relaxation_gain(n: int, work: Path) -> dict[str, Any]:
    r = relaxation(n, work)
    return {"value": r["on"] - r["off"], **r}


@_memoised
def orientation_splits(n: int, work: Path) -> dict[str, Any]:
    """Average small-side radius (m) and containment (%) of hybrid with ``hybrid.orientation_splits`` 4 (the
    default) and 1 over the first ``n`` frames of the procedural ``osm`` drive of seed 7."""
    d = simulated_drive(work, n, 7)
    out = {}
    for k in (4, 1):
        m = hybrid_metrics(d, work / f"splits-{k}-{n}", **{"hybrid.orientation_splits": k})
        out[k] = {"small_m": m.avg_small_side_radius_m, "orient_deg": m.avg_orientation_radius_deg,
                  "containment_pct": m.containment_pct}
    return out


def orientation_splits_gain(n: int, work: Path) -> dict[str, Any]:
    r = orientation_splits(n, work)
    return {"value": 100.0 * (1.0 - r[4]["small_m"] / r[1]["small_m"]), "splits": r}


@_memoised
def track_carried_prior(n: int, work: Path) -> dict[str, Any]:
    """Translation RMSE (m, mean over seeds 0…n−1) of hybrid-track with and without the carried prior
    (``hybrid_track.carry_prior``) on 120-frame West-Oakland drives in the independent setting of
    ``configs/experiments/independent_osm.yaml`` (map error within 0.5 m / 1° declared as 1.0 m / 2°, odometry
    errors within 80 % of 2 % + 2 cm / 0.1°)."""
    from hybridloc_cli.errors import ConfigError
    from hybridloc_cli.paths import data_root

    root = data_root()
    osm = root / "osm_osmnx_testdata" / "West-Oakland_2017-10-10.osm.bz2" if root else None
    if osm is None or not osm.is_file():
        raise ConfigError(f"track_carried_prior: the West-Oakland map is not in the data root ({root})")
    rmse: dict[bool, list[float]] = {True: [], False: []}
    for seed in range(n):
        d = simulated_drive(work, 120, seed, name=f"west-oakland-independent-s{seed}", map_path=str(osm),
                            **{"map_error.pos_bound_m": 0.5, "map_error.angle_bound_deg": 1.0,
                               "odometry.bounds": [0.02, 0.02, 0.1]})
        for carry in (True, False):
            m = hybrid_metrics(d, work / f"west-oakland-independent-s{seed}-carry{int(carry)}", method="hybrid-track",
                               **{"map.pos_bound_m": 1.0, "map.angle_bound_deg": 2.0,
                                  "hybrid_track.carry_prior": carry})
            rmse[carry].append(m.rmse_translation_m)
    return {"with": float(np.mean(rmse[True])), "without": float(np.mean(rmse[False])), "per_seed": rmse}


def track_carried_prior_rmse(n: int, work: Path) -> dict[str, Any]:
    r = track_carried_prior(n, work)
    return {"value": r["with"], **r}


def track_carried_prior_gain(n: int, work: Path) -> dict[str, Any]:
    r = track_carried_prior(n, work)
    return {"value": r["without"] - r["with"], **r}


def track_floor_west_oakland(n: int, work: Path) -> dict[str, Any]:
    """The exact tracked floor's average small-side radius (m, mean over seeds 0…n−1) on the 120-frame
    West-Oakland drives of :func:`track_carried_prior` (the same simulations), bounds declared as ± 1.0 m / ± 2°
    (``benchmarks/track_floor.py``)."""
    from hybridloc_cli.errors import ConfigError
    from hybridloc_cli.paths import data_root

    root = data_root()
    osm = root / "osm_osmnx_testdata" / "West-Oakland_2017-10-10.osm.bz2" if root else None
    if osm is None or not osm.is_file():
        raise ConfigError(f"track_floor_west_oakland: the West-Oakland map is not in the data root ({root})")
    tf = _bench_module("track_floor")
    per_seed = []
    for seed in range(n):
        d = simulated_drive(work, 120, seed, name=f"west-oakland-independent-s{seed}", map_path=str(osm),
                            **{"map_error.pos_bound_m": 0.5, "map_error.angle_bound_deg": 1.0,
                               "odometry.bounds": [0.02, 0.02, 0.1]})
        res = tf.track_floor(d, None, {"map.pos_bound_m": 1.0, "map.angle_bound_deg": 2.0})
        m = tf.summary([res])
        if m["containment_pct"] < 100.0:
            raise AssertionError(f"track_floor: seed {seed}: the floor lost the truth ({m['containment_pct']:.1f} %)")
        per_seed.append(m["avg_small_side_radius_m"])
    return {"value": float(np.mean(per_seed)), "per_seed": per_seed}


def global_containment(n: int, work: Path) -> dict[str, Any]:
    """``hybrid-global``'s truth-in-a-set share (%, mean over the drives) on ``benchmarks/bench_global.py``'s
    120-frame drives, prior 50 m / ±180°: both maps × seeds 0…n−1; ``n`` = 1 (the short form) runs
    Kaiserslautern-uni seed 2 alone, the drive that lost the truth with the cells at ``hybrid``'s suspect ratio."""
    from hybridloc_cli.errors import ConfigError

    bg = _bench_module("bench_global")
    drives = [("kaiserslautern-uni", 2)] if n == 1 else [(m, s) for m in bg.MAPS for s in range(n)]
    rows = []
    for name, seed in drives:
        if not bg.MAPS[name].is_file():
            raise ConfigError(f"global_containment: the map {bg.MAPS[name]} is not in the data root")
        rows.append(bg.drive(work / "global", name, seed, 120, 50.0, 40.0))
    per = [r["components_containment_pct"] for r in rows]
    return {"value": float(np.mean(per)), "per_drive": {f"{r['map']}-s{r['seed']}": r["components_containment_pct"]
                                                        for r in rows},
            "wrong_single_sets": int(sum(r["wrong_unique_frames"] or 0 for r in rows))}


INTERVAL_SETS_SEEDS = (7, 8, 9)


@_memoised
def interval_drives(n: int, work: Path) -> dict[str, Any]:
    """Containment (%) and more of ``hybrid`` on the procedural ``osm`` drives of ``n`` frames
    (``benchmarks/interval_sets.py --scenarios procedural-osm --seeds 7,8,9 --frames n --methods hybrid``: its
    :func:`run_one`, ``configs/paper_osm.yaml``): seeds 7, 8, 9 for ``n`` ≥ 1000, below only seed 7 (the short
    form; :func:`boxes_per_facade` shares its run)."""
    bench = _bench_module("interval_sets")
    spec = bench.scenarios(None)["procedural-osm"]
    seeds = INTERVAL_SETS_SEEDS if n >= 1000 else INTERVAL_SETS_SEEDS[:1]
    per = {}
    for s in seeds:
        per[s] = bench.run_one("procedural-osm", spec, s, n, work / "interval_sets", "hybrid",
                               work / "interval_sets" / "data")["hybrid"]
        if s != 7:  # a 1000-frame drive's scans take 2.6 GB; seed 7's are kept for boxes_per_facade
            shutil.rmtree(work / "interval_sets" / "data" / f"procedural-osm-s{s}-f{n}", ignore_errors=True)
    keys = ("containment_pct", "avg_small_side_radius_m", "avg_large_side_radius_m", "avg_orientation_radius_deg",
            "rmse_translation_m", "median_runtime_s")
    return {"per_seed": {s: {k: m[k] for k in keys} for s, m in per.items()},
            "containment_mean": float(np.mean([m["containment_pct"] for m in per.values()])),
            "containment_min": float(np.min([m["containment_pct"] for m in per.values()]))}


def interval_drives_containment(n: int, work: Path) -> dict[str, Any]:
    r = interval_drives(n, work)
    return {"value": r["containment_min"], **r}


@_memoised
def boxes_per_facade(n: int, work: Path) -> dict[str, Any]:
    """Containment (%), set radii and RMSE of ``hybrid`` with ``hybrid.max_boxes_per_facade`` 1000 (the default:
    :func:`interval_drives`' run of seed 7), 500 and 300 on the procedural ``osm`` drive of seed 7 with ``n``
    frames (``interval_sets.py``'s :func:`run_one` with ``configs/paper_osm.yaml`` extended by the key)."""
    bench = _bench_module("interval_sets")
    spec = bench.scenarios(None)["procedural-osm"]
    d7 = interval_drives(n, work)["per_seed"][7]
    out = {1000: {"containment_pct": d7["containment_pct"], "small_m": d7["avg_small_side_radius_m"],
                  "large_m": d7["avg_large_side_radius_m"], "rmse_m": d7["rmse_translation_m"],
                  "median_runtime_s": d7["median_runtime_s"]}}
    for k in (500, 300):
        cfg = work / f"paper_osm_boxes{k}.yaml"
        cfg.write_text(f"extends: {ROOT / spec['config']}\nhybrid:\n  max_boxes_per_facade: {k}\n")
        m = bench.run_one("procedural-osm", spec, 7, n, work / "interval_sets", "hybrid",
                          work / "interval_sets" / "data", config=cfg, tag=f"-boxes{k}")["hybrid"]
        out[k] = {"containment_pct": m["containment_pct"], "small_m": m["avg_small_side_radius_m"],
                  "large_m": m["avg_large_side_radius_m"], "rmse_m": m["rmse_translation_m"],
                  "median_runtime_s": m["median_runtime_s"]}
    shutil.rmtree(work / "interval_sets" / "data" / f"procedural-osm-s7-f{n}", ignore_errors=True)
    return out


def boxes_per_facade_500(n: int, work: Path) -> dict[str, Any]:
    r = boxes_per_facade(n, work)
    return {"value": r[500]["containment_pct"], **r}


def boxes_per_facade_300(n: int, work: Path) -> dict[str, Any]:
    r = boxes_per_facade(n, work)
    return {"value": r[300]["containment_pct"], **r}


def boxes_per_facade_1000(n: int, work: Path) -> dict[str, Any]:
    r = boxes_per_facade(n, work)
    return {"value": r[1000]["containment_pct"], **r}


def _sim_tag(sim: dict[str, Any] | None) -> str:
    """A directory-name tag of ``IndoorSimConfig`` overrides (empty for the defaults)."""
    items = sorted((sim or {}).items())
    return "".join(f"-{k}{'_'.join(map(str, v)) if isinstance(v, tuple) else v}" for k, v in items)


def indoor_scenario(work: Path, seed: int, sim: dict[str, Any] | None = None) -> Path:
    """``hybridloc simulate-indoor --seed SEED`` (ubot-lab; ``sim``: further ``IndoorSimConfig`` fields), once per
    check-docs run: the realistic scenario of ``bench_indoor_sim.py`` (:func:`indoor_mae`) when that ran first."""
    from hybridloc_cli.simulation.indoor import IndoorSimConfig, simulate_indoor

    tag = _sim_tag(sim)
    bench = work / "indoor_sim" / f"realistic{tag}_s{seed}" / "scenario"
    if (bench / "scenario.yaml").exists():
        return bench
    d = work / f"indoor-ubot-lab{tag}-s{seed}"
    if not (d / "scenario.yaml").exists():
        shutil.rmtree(d, ignore_errors=True)
        simulate_indoor(d, IndoorSimConfig(seed=seed, **(sim or {})))
    return d


#: the short forms' smaller ubot-lab run: one test location (D, where the route starts), one round trip
INDOOR_SHORT = {"locations": ("D",), "repeats": 1}


@_memoised
def indoor_interval(n: int, work: Path) -> dict[str, Any]:
    """``hybridloc run DIR --config configs/indoor_hybrid.yaml --methods hybrid,unbounded --frames 0:n`` on
    ``simulate-indoor`` ubot-lab seed 0 (``n`` ≥ 300: the whole default route; below: the one-location route of
    :data:`INDOOR_SHORT`, its first ``n`` frames)."""
    from hybridloc_cli.config import load_config
    from hybridloc_cli.evaluation.metrics import evaluate
    from hybridloc_cli.evaluation.runner import run

    scen = indoor_scenario(work, 0, None if n >= 300 else INDOOR_SHORT)
    out = work / f"indoor-interval-{n}"
    shutil.rmtree(out, ignore_errors=True)
    run(scen, load_config(ROOT / "configs" / "indoor_hybrid.yaml", {}), out, methods=["hybrid", "unbounded"],
        frames=(0, n))
    m = evaluate(out).methods
    h, u = m["hybrid"], m["unbounded"]
    return {"frames": h.frames, "frames_ok": h.frames_ok, "containment_pct": h.containment_pct,
            "rmse_bounded_m": h.rmse_translation_m, "rmse_unbounded_m": u.rmse_translation_m,
            "small_m": h.avg_small_side_radius_m, "large_m": h.avg_large_side_radius_m,
            "orient_deg": h.avg_orientation_radius_deg, "unbounded_outside_pct": u.outside_feasible_pct}


def indoor_interval_containment(n: int, work: Path) -> dict[str, Any]:
    r = indoor_interval(n, work)
    return {"value": r["containment_pct"], **r}


def indoor_interval_rmse(n: int, work: Path) -> dict[str, Any]:
    r = indoor_interval(n, work)
    return {"value": r["rmse_bounded_m"], **r}


@_memoised
def indoor_mae(n: int, work: Path) -> dict[str, Any]:
    """MAE x / y (mm, mean over seeds) of ``ekf`` and ``amcl`` on the realistic ubot-lab runs of
    ``benchmarks/bench_indoor_sim.py`` (its :func:`run_one`: ``simulate-indoor --seed S`` + ``hybridloc run DIR
    --config configs/indoor_all.yaml --seed S``): ``n`` ≥ 2 — seeds 0…n−1 of the default route; ``n`` = 1 — seed 0
    of the one-location route of :data:`INDOOR_SHORT`."""
    bench = _bench_module("bench_indoor_sim")
    seeds, sim = (list(range(n)), None) if n >= 2 else ([0], INDOOR_SHORT)
    tag = _sim_tag(sim)
    rows = []
    for s in seeds:
        # run_one's directory is OUT/realistic_sS: the tag keeps the short route's apart (indoor_scenario reuses it)
        out = work / "indoor_sim"
        row = bench.run_one("realistic", s, str(out), False, False, ("ekf", "amcl"), sim)
        if tag:
            shutil.move(str(out / f"realistic_s{s}"), str(out / f"realistic{tag}_s{s}"))
        rows.append(row)
    res: dict[str, Any] = {"seeds": seeds, "route": "default" if sim is None else sim}
    for m in ("ekf", "amcl"):
        v = 1e3 * np.array([r["methods"][m]["all"] for r in rows], dtype=float)
        res[m] = {"mae_x_mm": float(v[:, 0].mean()), "mae_y_mm": float(v[:, 1].mean()),
                  "std_x_mm": float(v[:, 0].std()), "std_y_mm": float(v[:, 1].std())}
        locs = sorted({k for r in rows for k in r["methods"][m] if k != "all"})
        res[m]["per_location_mm"] = {
            loc: (1e3 * np.mean([r["methods"][m][loc] for r in rows if loc in r["methods"][m]], axis=0)).tolist()
            for loc in locs}
    return res


def indoor_mae_ekf_x(n: int, work: Path) -> dict[str, Any]:
    r = indoor_mae(n, work)
    return {"value": r["ekf"]["mae_x_mm"], **r}


def indoor_mae_ekf_y(n: int, work: Path) -> dict[str, Any]:
    r = indoor_mae(n, work)
    return {"value": r["ekf"]["mae_y_mm"], **r}


def indoor_mae_amcl_x(n: int, work: Path) -> dict[str, Any]:
    r = indoor_mae(n, work)
    return {"value": r["amcl"]["mae_x_mm"], **r}


def indoor_mae_amcl_y(n: int, work: Path) -> dict[str, Any]:
    r = indoor_mae(n, work)
    return {"value": r["amcl"]["mae_y_mm"], **r}


#: the short form's drives of baselines_accuracy (frames; the experiment file's are 200)
BASELINES_SHORT_FRAMES = 80


@_memoised
def baselines_accuracy(n: int, work: Path) -> dict[str, Any]:
    """Translation RMSE (m) of ``mcl``, ``ekf`` and ``prior`` on the two 200-frame procedural drives of
    ``configs/experiments/baselines_accuracy.yaml`` (exact map, ``osm`` map error) over its first ``n`` run
    seeds: the sweep's own plan, simulation and runs (``plan_runs``, ``simulate_dataset``, ``execute_run``),
    one after the other without a cluster. ``n`` = 1 (the short form): seed 0 on the same drives shortened to
    :data:`BASELINES_SHORT_FRAMES` frames (the file with its ``frames: 200`` changed)."""
    from hybridloc_cli.evaluation.sweep import dataset_dirs, execute_run, simulate_dataset
    from hybridloc_cli.evaluation.sweep_plan import load_experiment, plan_runs

    exp_file = ROOT / "configs" / "experiments" / "baselines_accuracy.yaml"
    if n == 1:
        text = exp_file.read_text(encoding="utf-8")
        if text.count("frames: 200") != 2:
            raise RuntimeError(f"{exp_file}: expected two datasets with 'frames: 200'")
        exp_file = work / "baselines_accuracy_short.yaml"
        exp_file.write_text(text.replace("frames: 200", f"frames: {BASELINES_SHORT_FRAMES}"), encoding="utf-8")
    exp = load_experiment(exp_file)
    seeds = list(exp.seeds)[:n]
    runs = [r for r in plan_runs(exp) if r.seed in seeds]
    out = work / "baselines_accuracy"
    dirs = dataset_dirs(runs, out)
    per: dict[str, dict[str, list[float]]] = {}
    for r in runs:
        sim = simulate_dataset(r.dataset, str(dirs[(r.dataset.kind, r.dataset.digest, r.seed)]))
        rec = execute_run(r, str(out / "runs" / r.run_id), sim)
        if rec["status"] != "ok":
            raise RuntimeError(f"baselines_accuracy: run {r.run_id} failed: {rec['message']}")
        for m, mm in rec["methods"].items():
            d = per.setdefault(r.dataset.name, {}).setdefault(m, [])
            d.append(float(mm["rmse_translation_m"]))
    res: dict[str, Any] = {"seeds": seeds, "per_seed_rmse_m": per}
    for ds, methods in per.items():
        for m, v in methods.items():
            res[f"{ds}.{m}.median"] = float(np.median(v))
            res[f"{ds}.{m}.mean"] = float(np.mean(v))
    return res


def _baselines(key: str):
    def measure(n: int, work: Path) -> dict[str, Any]:
        r = baselines_accuracy(n, work)
        return {"value": r[key], **r}

    measure.__name__ = f"baselines_{key.replace('.', '_')}"
    return measure


#: docs/indoor.md's AMCL rows of the corrected logs that check-docs re-runs
LOG_FIGURES = ("intel", "csail")
#: the short form: a stretch of scans of each (csail's first 200 of 406, Intel's first 200 of 910), seed 0
LOG_SHORT_SCANS = {"intel": 200, "csail": 200}


@_memoised
def logs_amcl(n: int, work: Path) -> dict[str, Any]:
    """Translation RMSE (m) of ``amcl`` on the corrected Intel and CSAIL logs against their SLAM reference
    (``benchmarks/bench_logs.py --logs intel,csail --methods amcl``: its :func:`run_one`, the logs' default
    settings): ``n`` ≥ 2 — whole logs, seeds 0…n−1, mean over them; ``n`` = 1 — seed 0, the first scans of
    :data:`LOG_SHORT_SCANS`."""
    bench = _bench_module("bench_logs")
    data = _need_data("logs_amcl", "radish_carmen_corrected_logs")
    logs = bench.find_logs(data.parent, list(LOG_FIGURES))
    seeds = list(range(n)) if n >= 2 else [0]
    res: dict[str, Any] = {"seeds": seeds}
    for log, path in logs.items():
        frames = None if n >= 2 else (0, LOG_SHORT_SCANS[log])
        rows = [bench.run_one(log, str(path), s, "amcl", str(work / "logs"), None, frames) for s in seeds]
        res[log] = {"rmse_m": [r["rmse_m"] for r in rows], "mean_m": float(np.mean([r["rmse_m"] for r in rows])),
                    "frames": rows[0]["frames"]}
    return res


@_memoised
def logs_ekf_campus(n: int, work: Path) -> dict[str, Any]:
    """Translation RMSE (m) of ``ekf`` on the corrected freiburg-campus log against its SLAM reference, the logs'
    default settings (``bench_logs.py``'s :func:`run_one`): ``n`` ≥ 2 — the whole log, seeds 0…n−1, mean over
    them; ``n`` = 1 — seed 0, scans 480–620 (where the scans the grid does not explain turned the filter before
    ``ekf.scan_match_poor_fit_ll``)."""
    bench = _bench_module("bench_logs")
    data = _need_data("logs_ekf_campus", "radish_carmen_corrected_logs")
    path = bench.find_logs(data.parent, ["freiburg-campus"])["freiburg-campus"]
    seeds = list(range(n)) if n >= 2 else [0]
    frames = None if n >= 2 else (480, 620)
    rows = [bench.run_one("freiburg-campus", str(path), s, "ekf", str(work / "logs"), None, frames) for s in seeds]
    v = [r["rmse_m"] for r in rows]
    return {"value": float(np.mean(v)), "rmse_m": v, "seeds": seeds, "frames": rows[0]["frames"]}


def _log_rmse(log: str):
    def measure(n: int, work: Path) -> dict[str, Any]:
        r = logs_amcl(n, work)
        return {"value": r[log]["mean_m"], **r}

    measure.__name__ = f"logs_amcl_{log}"
    return measure


@_memoised
def grid_logs_fr101(n: int, work: Path) -> dict[str, Any]:
    """``hybrid`` with the scan-to-grid contractor (configs/indoor_grid.yaml) on the corrected freiburg-101 log
    (``benchmarks/bench_grid_logs.py --logs freiburg-101``: its :func:`run_one`): ``n`` ≥ 2 — seeds 0…n−1,
    30 scans evenly spaced (the docs' table row), means over the seeds; ``n`` = 1 — seed 0, 8 scans."""
    scans = 30 if n >= 2 else 8
    return {"scans": scans, **_fr101_rows("grid_logs_fr101", n, work, "indoor_grid.yaml", scans=scans)}


def _fr101_rows(name: str, n: int, work: Path, config: str, **select: Any) -> dict[str, Any]:
    """``bench_grid_logs.run_one`` on freiburg-101 with ``configs/CONFIG`` for seeds 0…n−1 (``n`` ≥ 2) or seed 0:
    the rows and their means."""
    bench = _bench_module("bench_grid_logs")
    data = _need_data(name, "radish_carmen_corrected_logs", "freiburg-101-corrected.log.gz")
    seeds = list(range(n)) if n >= 2 else [0]
    rows = [bench.run_one("freiburg-101", str(data), s, 1, str(ROOT / "configs" / config), str(work / name),
                          **select) for s in seeds]
    mean = {k: float(np.mean([r[k] for r in rows])) for k in ("containment_pct", "small_m", "orientation_deg",
                                                               "rmse_m")}
    return {"seeds": seeds, "rows": rows, **mean}


def _value_of(fn: Callable[[int, Path], dict[str, Any]], key: str):
    """A measurement reporting ``fn``'s ``key`` as its value (several figures from one memoised run)."""
    def measure(n: int, work: Path) -> dict[str, Any]:
        r = fn(n, work)
        return {"value": r[key], **r}

    measure.__name__ = f"{fn.__name__}_{key}"
    return measure


def _grid_fr101(key: str):
    return _value_of(grid_logs_fr101, key)


@_memoised
def grid_track_fr101(n: int, work: Path) -> dict[str, Any]:
    """``hybrid-track`` with the scan-to-grid contractor (configs/indoor_track.yaml) on the corrected
    freiburg-101 log (``benchmarks/bench_grid_logs.py --method hybrid-track --segments 2 --length 20 --logs
    freiburg-101``: its :func:`run_one`): ``n`` ≥ 2 — seeds 0…n−1, two runs of 20 consecutive scans (the docs'
    table row), means over the seeds; ``n`` = 1 — seed 0, one run of 10 scans."""
    segments, length = (2, 20) if n >= 2 else (1, 10)
    return {"segments": segments, "length": length,
            **_fr101_rows("grid_track_fr101", n, work, "indoor_track.yaml", method="hybrid-track",
                          segments=segments, length=length)}


def _track_fr101(key: str):
    return _value_of(grid_track_fr101, key)


#: robotdata3's scans (the longer log): ``wean_amcl``'s ``n`` from which the whole logs are run
WEAN_WHOLE = 1241


@_memoised
def wean_amcl(n: int, work: Path) -> dict[str, Any]:
    """``hybridloc run robotdataK.log.gz --map wean.dat.gz --methods amcl --frames 0:n`` for robotdata1 and 3
    (seed 0, the Wean logs' defaults: global localization; ``n`` ≥ :data:`WEAN_WHOLE`: the whole logs): the
    first frame from which AMCL's particle spread (``spread_m``) stays below 0.5 m, the largest spread after it,
    the final ``confidence``."""
    import pandas as pd

    from hybridloc_cli.config import load_config
    from hybridloc_cli.evaluation.runner import run

    d = _need_data("wean_amcl", "cmu_wean_hall_mcl")
    res: dict[str, Any] = {}
    for log in ("robotdata1", "robotdata3"):
        out = work / f"wean-{log}-{n}"
        shutil.rmtree(out, ignore_errors=True)
        run(d / f"{log}.log.gz", load_config(None, {"map.path": str(d / "wean.dat.gz"), "seed": 0}), out,
            methods=["amcl"], frames=None if n >= WEAN_WHOLE else (0, n))
        est = pd.read_csv(out / "amcl" / "estimates.csv")
        spread = est["spread_m"].to_numpy(float)
        above = np.flatnonzero(~(spread < 0.5))
        first = int(above[-1] + 1) if len(above) else 0
        res[log] = {"frames": len(est), "converged_frame": int(est["frame"].iloc[first]) if first < len(est) else None,
                    "max_spread_after_m": float(spread[first:].max()) if first < len(est) else float("nan"),
                    "final_confidence": float(est["confidence"].iloc[-1])}
    return res


def _wean(log: str):
    def measure(n: int, work: Path) -> dict[str, Any]:
        r = wean_amcl(n, work)
        f = r[log]["converged_frame"]
        return {"value": float("nan") if f is None else float(f), **r}

    measure.__name__ = f"wean_amcl_{log}"
    return measure


# ------------------------------------------------------------------------------------------------------
# the registry
# ------------------------------------------------------------------------------------------------------
FIGURES: tuple[Figure, ...] = (
    Figure("interval.boxworld_containment", "docs/interval.md",
           "300 of 300 random box worlds contain the truth (default configuration)", "%",
           boxworld_containment, Form(300, Claim(100.0, 0.0, "at_least")), Form(60, Claim(100.0, 0.0, "at_least"))),
    Figure("interval.relaxation_on", "docs/interval.md",
           "relaxation on: 100 % (300 / 300) of the Table III drive's sets contain the truth (short: 60 / 60)",
           "%",
           relaxation_on, Form(300, Claim(100.0, 0.4, "at_least")), Form(60, Claim(100.0, 0.1, "at_least"))),
    Figure("interval.relaxation_gain", "docs/interval.md",
           "relaxation on never contains the truth less often than off on the Table III drive (both 100 %)",
           "percentage points", relaxation_gain, Form(300, Claim(0.0, 0.0, "at_least")),
           Form(60, Claim(0.0, 0.0, "at_least")), part_of="interval.relaxation_on"),
    Figure("interval.polygon_rigorous", "docs/interval.md",
           "rigorous polygons: 299 / 300 (99.7 %) of the seed-7 osm drive's sets contain the truth (short: 60 / 60)",
           "%", polygon_rigorous, Form(300, Claim(99.7, 0.4, "at_least")), Form(60, Claim(100.0, 0.1, "at_least"))),
    Figure("interval.polygon_paper", "docs/interval.md",
           "paper polygons: 240 / 300 (80.0 %) contain the truth (short: 21 / 60)", "%",
           polygon_paper, Form(300, Claim(80.0, 3.0)), Form(60, Claim(35.0, 10.0)),
           part_of="interval.polygon_rigorous"),
    Figure("interval.orientation_splits_gain", "docs/interval.md",
           "4 orientation sub-arcs: the seed-7 osm drive's sets 12.5 % smaller in small side than with one arc "
           "(2.88 vs 3.29 m, 300 frames; short: 18.6 %, 2.47 vs 3.03 m over 60), containment the same", "%",
           orientation_splits_gain, Form(300, Claim(12.5, 2.0)), Form(60, Claim(18.6, 2.0))),
    Figure("interval.track_carried_prior", "docs/interval.md",
           "hybrid-track with the carried prior on the independent West-Oakland drives (seeds 0-2): RMSE 0.48 / "
           "0.10 / 0.28 m, mean 0.29 m (short: seed 0, 0.48 m; session 35, with the tracker's sub-arcs and end "
           "splits — 0.44 / 0.10 / 0.33 m before)", "m", track_carried_prior_rmse,
           Form(3, Claim(0.289, 0.05, "at_most")), Form(1, Claim(0.481, 0.05, "at_most"))),
    Figure("interval.track_carried_prior_gain", "docs/interval.md",
           "the carried prior lowers that RMSE by 0.17 m on average (0.94 / 0.11 / 0.32 m without it; short: "
           "seed 0, by 0.46 m)", "m", track_carried_prior_gain, Form(3, Claim(0.167, 0.05, "at_least")),
           Form(1, Claim(0.461, 0.1, "at_least")), part_of="interval.track_carried_prior"),
    Figure("interval.track_floor_west_oakland", "docs/interval.md",
           "the exact tracked floor on the independent West-Oakland drives: small side 1.58 / 1.19 / 1.45 m, mean "
           "1.41 m — above issue 12's 1.0 m (short: seed 0, 1.58 m)", "m", track_floor_west_oakland,
           Form(3, Claim(1.41, 0.05)), Form(1, Claim(1.58, 0.05))),
    Figure("interval.global_containment", "docs/interval.md",
           "hybrid-global, prior 50 m / ±180°: truth in a set in 100 % of the frames of the six bench_global drives "
           "(short: Kaiserslautern-uni seed 2, 100 %; 97.5 % with hybrid's suspect ratio)", "%", global_containment,
           Form(3, Claim(100.0, 0.1, "at_least")), Form(1, Claim(100.0, 0.1, "at_least"))),
    Figure("simulation.ground_band_default", "docs/simulation.md",
           "default height band: 100 % containment on each of three 60-frame osm drives with clutter (seed 7: "
           "100 %)", "%", ground_band_default, Form(3, Claim(100.0, 0.1, "at_least")),
           Form(1, Claim(100.0, 0.1, "at_least"))),
    Figure("simulation.ground_band_above_cars", "docs/simulation.md",
           "height band [1.8, 3.5] m (above the cars): 100 % on the same drives (seed 7: 100 %)", "%",
           ground_band_above_cars, Form(3, Claim(100.0, 0.1, "at_least")), Form(1, Claim(100.0, 0.1, "at_least")),
           part_of="simulation.ground_band_default"),
    Figure("interval.drives_1000_containment", "README.md",
           "interval sets contain the truth in 100 % of the frames of each of the three 1000-frame procedural osm "
           "drives, seeds 7-9 (benchmarks/interval_sets.py; the lowest of the three; short: a 100-frame drive of "
           "seed 7)", "%",
           interval_drives_containment, Form(1000, Claim(100.0, 0.1, "at_least")),
           Form(100, Claim(100.0, 0.0, "at_least"))),
    Figure("interval.boxes_per_facade_500", "docs/interval.md",
           "hybrid.max_boxes_per_facade 500 on the whole 1000-frame seed-7 drive: containment 99.5 % (short: the "
           "100-frame seed-7 drive)", "%", boxes_per_facade_500, Form(1000, Claim(99.5, 0.5)),
           Form(100, Claim(100.0, 1.0))),
    Figure("interval.boxes_per_facade_300", "docs/interval.md",
           "300 boxes per facade: 99.3 % (short: the 100-frame drive, 99 %)", "%", boxes_per_facade_300,
           Form(1000, Claim(99.3, 0.5)), Form(100, Claim(99.0, 1.0)), part_of="interval.boxes_per_facade_500"),
    Figure("interval.boxes_per_facade_1000", "docs/interval.md",
           "the default 1000 boxes per facade: 100 % on the same drive (short: the 100-frame drive)", "%",
           boxes_per_facade_1000, Form(1000, Claim(100.0, 0.1, "at_least")), Form(100, Claim(100.0, 0.0, "at_least")),
           part_of="interval.boxes_per_facade_500"),
    Figure("indoor.sim_ekf_mae_x", "README.md",
           "indoor ekf on simulated ubot-lab (realistic, seeds 0-2): MAE x 11.3 mm (short: seed 0, location D only, "
           "1 round trip: 20.9 mm)", "mm", indoor_mae_ekf_x, Form(3, Claim(11.3, 1.5, "at_most")),
           Form(1, Claim(20.9, 3.0, "at_most"))),
    Figure("indoor.sim_ekf_mae_y", "README.md", "indoor ekf: MAE y 11.5 mm (short: 14.3 mm)", "mm", indoor_mae_ekf_y,
           Form(3, Claim(11.5, 1.5, "at_most")), Form(1, Claim(14.3, 3.0, "at_most")),
           part_of="indoor.sim_ekf_mae_x"),
    Figure("indoor.sim_amcl_mae_x", "README.md", "indoor amcl (10 000 particles): MAE x 17.4 mm (short: 6.1 mm)", "mm",
           indoor_mae_amcl_x, Form(3, Claim(17.4, 2.0)), Form(1, Claim(6.1, 2.0)), part_of="indoor.sim_ekf_mae_x"),
    Figure("indoor.sim_amcl_mae_y", "README.md", "indoor amcl: MAE y 21.7 mm (short: 19.4 mm)", "mm",
           indoor_mae_amcl_y, Form(3, Claim(21.7, 2.0)), Form(1, Claim(19.4, 2.0)), part_of="indoor.sim_ekf_mae_x"),
    Figure("interval.indoor_containment", "docs/interval.md",
           "indoors (simulate-indoor ubot-lab seed 0, configs/indoor_hybrid.yaml, frames 0-300): the sets contain the "
           "truth in 99.0 % of the frames (short: the one-location route D, 1 round trip, 120 frames: 99.2 %)", "%",
           indoor_interval_containment, Form(300, Claim(99.0, 0.4, "at_least")),
           Form(120, Claim(99.2, 0.9, "at_least"))),
    Figure("interval.indoor_rmse", "docs/interval.md",
           "indoors: translation RMSE of the bounded estimate 0.167 m (short: 0.191 m)", "m", indoor_interval_rmse,
           Form(300, Claim(0.167, 0.02, "at_most")), Form(120, Claim(0.191, 0.03, "at_most")),
           part_of="interval.indoor_containment"),
    Figure("baselines.mcl_rmse_exact", "docs/baselines.md",
           "mcl on the 200-frame procedural drive with an exact map: RMSE median 0.126 m over run seeds 0-9 (short: "
           "seed 0 on the drive shortened to 80 frames, 0.424 m)", "m", _baselines("procedural_exact.mcl.median"),
           Form(10, Claim(0.126, 0.03)), Form(1, Claim(0.424, 0.03))),
    Figure("baselines.mcl_rmse_osm", "docs/baselines.md",
           "mcl with the osm map error: RMSE median 0.366 m (short: 0.483 m)", "m",
           _baselines("procedural_osm.mcl.median"), Form(10, Claim(0.366, 0.03)), Form(1, Claim(0.483, 0.03)),
           part_of="baselines.mcl_rmse_exact"),
    Figure("baselines.ekf_rmse_exact", "docs/baselines.md", "ekf with an exact map: RMSE 0.027 m (short: 0.020 m)", "m",
           _baselines("procedural_exact.ekf.median"), Form(10, Claim(0.027, 0.005, "at_most")),
           Form(1, Claim(0.020, 0.005, "at_most")), part_of="baselines.mcl_rmse_exact"),
    Figure("baselines.ekf_rmse_osm", "docs/baselines.md", "ekf with the osm map error: RMSE 0.50 m (short: 0.485 m)",
           "m",
           _baselines("procedural_osm.ekf.median"), Form(10, Claim(0.50, 0.05, "at_most")),
           Form(1, Claim(0.485, 0.05, "at_most")), part_of="baselines.mcl_rmse_exact"),
    Figure("indoor.logs_amcl_intel", "docs/indoor.md",
           "amcl on the corrected Intel log (seeds 0-2, whole log): RMSE 0.240 m mean (0.303 / 0.102 / 0.313; short: "
           "seed 0, scans 0-200: 0.090 m)", "m", _log_rmse("intel"), Form(3, Claim(0.240, 0.05, "at_most")),
           Form(1, Claim(0.090, 0.05, "at_most"))),
    Figure("indoor.logs_ekf_campus", "docs/indoor.md",
           "ekf on the corrected freiburg-campus log (seeds 0-2, whole log): RMSE 0.361 m mean (0.298 / 0.435 / "
           "0.351; short: seed 0, scans 480-620: 0.229 m)", "m", logs_ekf_campus,
           Form(3, Claim(0.361, 0.05, "at_most")), Form(1, Claim(0.229, 0.05, "at_most"))),
    Figure("indoor.logs_amcl_csail", "docs/indoor.md",
           "amcl on the corrected CSAIL log: RMSE 0.128 m mean (0.119 / 0.130 / 0.136; short: seed 0, scans 0-200: "
           "0.127 m)", "m", _log_rmse("csail"), Form(3, Claim(0.128, 0.02, "at_most")),
           Form(1, Claim(0.127, 0.03, "at_most")),
           part_of="indoor.logs_amcl_intel"),
    Figure("interval.grid_logs_fr101_containment", "docs/interval.md",
           "hybrid with the scan-to-grid contractor on freiburg-101 (seeds 0-2, 30 scans): the sets contain the "
           "reference in 100 % of the scans (short: seed 0, 8 scans: 100 %)", "%", _grid_fr101("containment_pct"),
           Form(3, Claim(100.0, 0.0, "at_least")), Form(1, Claim(100.0, 0.0, "at_least"))),
    Figure("interval.grid_logs_fr101_small", "docs/interval.md",
           "... average small-side radius 0.35 m (short: 0.40 m)", "m", _grid_fr101("small_m"),
           Form(3, Claim(0.35, 0.03, "at_most")), Form(1, Claim(0.40, 0.03, "at_most")),
           part_of="interval.grid_logs_fr101_containment"),
    Figure("interval.grid_logs_fr101_rmse", "docs/interval.md",
           "... translation RMSE 0.043 m (short: 0.052 m)", "m", _grid_fr101("rmse_m"),
           Form(3, Claim(0.043, 0.01, "at_most")), Form(1, Claim(0.052, 0.01, "at_most")),
           part_of="interval.grid_logs_fr101_containment"),
    Figure("interval.grid_track_fr101_containment", "docs/interval.md",
           "hybrid-track with the scan-to-grid contractor on freiburg-101 (configs/indoor_track.yaml, seeds 0-2, two "
           "runs of 20 consecutive scans): the sets contain the reference in 100 % of the scans (short: seed 0, one "
           "run of 10 scans: 100 %)", "%", _track_fr101("containment_pct"),
           Form(3, Claim(100.0, 0.0, "at_least")), Form(1, Claim(100.0, 0.0, "at_least"))),
    Figure("interval.grid_track_fr101_small", "docs/interval.md",
           "... average small-side radius 0.33 m (short: 0.33 m)", "m", _track_fr101("small_m"),
           Form(3, Claim(0.33, 0.03, "at_most")), Form(1, Claim(0.33, 0.03, "at_most")),
           part_of="interval.grid_track_fr101_containment"),
    Figure("interval.grid_track_fr101_orientation", "docs/interval.md",
           "... average orientation radius 4.2° (short: 5.5°, its first scan the prior's ±10°)", "deg",
           _track_fr101("orientation_deg"), Form(3, Claim(4.2, 0.5, "at_most")), Form(1, Claim(5.5, 0.5, "at_most")),
           part_of="interval.grid_track_fr101_containment"),
    Figure("interval.grid_track_fr101_rmse", "docs/interval.md",
           "... translation RMSE 0.035 m (short: 0.038 m)", "m", _track_fr101("rmse_m"),
           Form(3, Claim(0.035, 0.01, "at_most")), Form(1, Claim(0.038, 0.01, "at_most")),
           part_of="interval.grid_track_fr101_containment"),
    Figure("indoor.wean_amcl_robotdata1", "docs/indoor.md",
           "global amcl on Wean robotdata1 (seed 0): the spread first < 0.5 m (and stays below) at frame 69 of 713 "
           "(short: the first 200 scans)", "frame", _wean("robotdata1"), Form(1241, Claim(69, 10, "at_most")),
           Form(200, Claim(69, 10, "at_most"))),
    Figure("indoor.wean_amcl_robotdata3", "docs/indoor.md",
           "global amcl on Wean robotdata3 (seed 0): at frame 81 of 1 241 (short: the first 200 scans)", "frame",
           _wean("robotdata3"), Form(1241, Claim(81, 10, "at_most")), Form(200, Claim(81, 10, "at_most")),
           part_of="indoor.wean_amcl_robotdata1"),
)


# ------------------------------------------------------------------------------------------------------
# running the checks
# ------------------------------------------------------------------------------------------------------
def check_markers(figures=FIGURES) -> list[str]:
    """Problems with the doc markers: a registered figure whose doc lacks its marker, a marker naming no
    registered figure."""
    problems = []
    ids = {f.id for f in FIGURES}
    for f in figures:
        text = (ROOT / f.doc).read_text(encoding="utf-8")
        if f"<!-- check-docs: {f.id} -->" not in text:
            problems.append(f"{f.doc}: no marker <!-- check-docs: {f.id} --> next to the figure")
    for doc in [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]:
        for m in MARKER.finditer(doc.read_text(encoding="utf-8")):
            if m.group(1) not in ids:
                problems.append(f"{doc.relative_to(ROOT)}: marker {m.group(1)!r} names no registered figure")
    return problems


def run_checks(short: bool, only: list[str] | None = None, out: Path = OUT,
               echo: Callable[[str], None] = print) -> dict[str, Any]:
    form_name = "short" if short else "full"
    figures = [f for f in FIGURES if not only or f.id in only or f.part_of in only]
    unknown = sorted(set(only or ()) - {f.id for f in FIGURES})
    if unknown:
        raise SystemExit(f"Error: --only: unknown figure id(s) {', '.join(unknown)}; known: "
                         + ", ".join(f.id for f in FIGURES))
    work = out / f"work-{form_name}"
    if work.exists():
        shutil.rmtree(work)
    work.mkdir(parents=True)
    rows = []
    t_all = time.perf_counter()
    for f in figures:
        form = f.short if short else f.full
        t0 = time.perf_counter()
        try:
            res = f.measure(form.n, work)
            value, error = float(res.pop("value")), None
        except Exception as exc:  # noqa: BLE001 - a measurement that crashes is a failed check, reported
            res, value, error = {}, float("nan"), f"{type(exc).__name__}: {exc}"
        ok = error is None and form.claim.holds(value)
        rows.append({
            "id": f.id, "doc": f.doc, "what": f.what, "unit": f.unit, "form": form_name, "n": form.n,
            "value": value, "claim": form.claim.text(), "expected": form.claim.expected,
            "tolerance": form.claim.tolerance, "kind": form.claim.kind, "passed": ok, "error": error,
            "seconds": time.perf_counter() - t0, "details": res,
            "command": f"benchmarks/check_docs.py{' --short' if short else ''} --only {f.part_of or f.id}",
        })
        echo(f"{'ok  ' if ok else 'FAIL'} {f.id}: {value:.4g} {f.unit} (claim {form.claim.text()}, n = {form.n})"
             + (f" — {error}" if error else "") + f"  [{rows[-1]['seconds']:.0f} s]")
    markers = check_markers(figures)
    for p in markers:
        echo(f"FAIL marker: {p}")
    result = {"form": form_name, "seconds": time.perf_counter() - t_all, "figures": rows, "marker_problems": markers,
              "passed": all(r["passed"] for r in rows) and not markers}
    out.mkdir(parents=True, exist_ok=True)
    name = form_name if not only else f"{form_name}-only"
    (out / f"{name}.json").write_text(json.dumps(result, indent=2, default=float) + "\n", encoding="utf-8")
    shutil.rmtree(work, ignore_errors=True)
    echo(f"check-docs ({form_name}): {sum(r['passed'] for r in rows)} / {len(rows)} figures hold"
         f"{', marker problems: ' + str(len(markers)) if markers else ''}; {result['seconds']:.0f} s → "
         f"{(out / f'{name}.json').relative_to(ROOT) if out.is_relative_to(ROOT) else out / f'{name}.json'}")
    return result


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--short", action="store_true", help="the short form (CI): smaller samples")
    ap.add_argument("--only", help="comma-separated figure ids")
    ap.add_argument("--list", action="store_true", help="list the registered figures and exit")
    ap.add_argument("--out", type=Path, default=OUT, help=f"results directory (default {OUT.relative_to(ROOT)})")
    a = ap.parse_args(argv)
    if a.list:
        for f in FIGURES:
            print(f"{f.id:40} {f.doc:22} full n={f.full.n} {f.full.claim.text():14} short n={f.short.n} "
                  f"{f.short.claim.text():14} {f.what}")
        return 0
    only = [s.strip() for s in a.only.split(",") if s.strip()] if a.only else None
    return 0 if run_checks(a.short, only, a.out)["passed"] else 1


if __name__ == "__main__":
    raise SystemExit(main())
