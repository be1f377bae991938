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
           "4 orientation sub-arcs: the seed-7 osm drive's sets 11.6 % smaller in small side than with one arc "
           "(2.91 vs 3.30 m, 300 frames; short: 16.7 %, 2.53 vs 3.04 m over 60), containment the same", "%",
           orientation_splits_gain, Form(300, Claim(11.6, 2.0)), Form(60, Claim(16.7, 2.0))),
    Figure("interval.track_carried_prior", "docs/interval.md",
           "hybrid-track with the carried prior on the independent West-Oakland drives (seeds 0-2): RMSE 0.39 / "
           "0.10 / 0.33 m, mean 0.27 m (short: seed 0, 0.39 m)", "m", track_carried_prior_rmse,
           Form(3, Claim(0.272, 0.05, "at_most")), Form(1, Claim(0.388, 0.05, "at_most"))),
    Figure("interval.track_carried_prior_gain", "docs/interval.md",
           "the carried prior lowers that RMSE by 0.20 m on average (0.91 / 0.10 / 0.40 m without it; short: "
           "seed 0, by 0.52 m)", "m", track_carried_prior_gain, Form(3, Claim(0.199, 0.05, "at_least")),
           Form(1, Claim(0.521, 0.1, "at_least")), part_of="interval.track_carried_prior"),
    Figure("simulation.ground_band_default", "docs/simulation.md",
           "default height band: 100 % containment on each of three 60-frame osm drives with clutter (seed 7: "
           "100 %)", "%", ground_band_default, Form(3, Claim(100.0, 0.1, "at_least")),
           Form(1, Claim(100.0, 0.1, "at_least"))),
    Figure("simulation.ground_band_above_cars", "docs/simulation.md",
           "height band [1.8, 3.5] m (above the cars): 100 % on the same drives (seed 7: 100 %)", "%",
           ground_band_above_cars, Form(3, Claim(100.0, 0.1, "at_least")), Form(1, Claim(100.0, 0.1, "at_least")),
           part_of="simulation.ground_band_default"),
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
