"""The interval method on the real corrected laser logs: set sizes, containment and accuracy of ``hybrid``.

Every corrected log in ``$HYBRIDLOC_DATA/radish_carmen_corrected_logs`` (or ``--data DIR``) × every seed (the
seed draws the priors, ±5 m / ±10° around the reference) is run as ``hybridloc run LOG --methods hybrid
--config CONFIG --seed S`` does it (``runner.prepare``, the method's own ``process``, the estimates written
with the run's writer and scored by ``hybridloc eval``'s ``evaluate``), on every ``--step``-th scan or on
``--scans N`` scans evenly spaced over each log (whole logs take hours: 12 700 scans at 1–9 s each).
Output: ``results/grid_logs.json`` (every run and the means), ``results/grid_logs.md`` (the table), and with
``--docs FILE`` the table between the markers ``<!-- grid-logs:start -->`` / ``<!-- grid-logs:end -->`` of
FILE (``--docs-marker`` for another pair).

Usage::

    .venv/bin/python benchmarks/bench_grid_logs.py --seeds 0,1,2 --scans 30 --jobs 2 --docs docs/interval.md
    .venv/bin/python benchmarks/bench_grid_logs.py --logs freiburg-101 --seeds 0 --step 1
    .venv/bin/python benchmarks/bench_grid_logs.py --config configs/indoor_hybrid.yaml --out results/lines_logs
    .venv/bin/python benchmarks/bench_grid_logs.py --method hybrid-track --segments 3 --length 20 \\
        --out results/grid_track_logs --docs docs/interval.md --docs-marker grid-track-logs

``--method hybrid-track`` (``configs/indoor_track.yaml``: the logs' synthetic odometry drawn within its
declared bounds) runs the tracker over ``--segments`` runs of consecutive scans; ``--method hybrid`` with the
same ``--segments`` gives the single-scan sets of the same scans.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_logs import selected_logs, write_docs  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
#: issue 11's targets on the logs
TARGETS = {"containment_pct": 99.0, "small_m": 0.5, "orientation_deg": 3.0}


def segment_frames(n_all: int, segments: int, length: int) -> list[list[int]]:
    """``segments`` runs of ``length`` consecutive scans, their starts evenly spaced over a log of ``n_all``."""
    length = min(length, n_all)
    starts = sorted({int(k) for k in np.linspace(0, n_all - length, segments)})
    return [list(range(s, s + length)) for s in starts]


def run_segments(inputs, method: str, seed: int, runs: list[list[int]], out: Path, truth: str = "independent",
                 before=None):
    """``method`` over ``runs`` of frames of ``inputs`` (a fresh localizer at each run's first frame: tracking
    starts again), written to ``out`` (run.json, <method>/estimates.csv) and evaluated: (the method's
    :class:`~hybridloc_cli.evaluation.metrics.MethodMetrics`, wall seconds). ``before(localizer, frame)`` runs
    before each frame (the oracle's bound)."""
    from hybridloc_cli.evaluation.metrics import evaluate
    from hybridloc_cli.evaluation.runner import method_seed
    from hybridloc_cli.methods import METHODS
    from hybridloc_cli.results import EstimatesWriter, write_json
    from hybridloc_cli.types import Estimate

    cls = METHODS[method]
    shutil.rmtree(out, ignore_errors=True)
    out.mkdir(parents=True)
    frames = [k for r in runs for k in r]
    write_json(out / "run.json", {"crs": inputs.context.crs, "dataset": str(inputs.info.path), "methods": [method],
                                  "frames": len(frames), "truth": truth})
    writer = EstimatesWriter(out / method / "estimates.csv", cls.stages, cls.extra_columns)
    starts = {r[0] for r in runs}
    loc = None
    t_all = time.perf_counter()
    try:
        for k in frames:
            if loc is None or k in starts:
                loc = cls(inputs.context, method_seed(seed, method))
            frame = inputs.dataset[k]
            if before is not None:
                before(loc, frame)
            t0 = time.perf_counter()
            est = loc.process(frame)
            writer.write(Estimate(**{**est.__dict__, "runtime_s": time.perf_counter() - t0}), frame.truth)
    finally:
        writer.close()
    return evaluate(out).methods[method], time.perf_counter() - t_all


def run_one(log: str, path: str, seed: int, step: int, config: str, work: str,
            overrides: dict | None = None, oracle: bool = False, scans: int = 0, method: str = "hybrid",
            segments: int = 0, length: int = 0) -> dict:
    """``method`` (``hybrid``, or ``hybrid-track``) on every ``step``-th scan of one log (``scans`` > 0: that
    many scans evenly spaced over the log instead; ``segments`` > 0: that many runs of ``length`` consecutive
    scans, a fresh localizer at the start of each — what tracking needs) with one seed's priors; its row.
    ``oracle``: each frame's outlier bound is the number of beams the contractor rejects at the reference pose
    itself (known only with the truth): the smallest sets the grid contractor can give that still hold the
    reference."""
    from hybridloc_cli.config import load_config
    from hybridloc_cli.evaluation.runner import prepare
    from hybridloc_cli.methods.hybrid.grid import outliers_at

    cfg = load_config(Path(config), {**(overrides or {}), "seed": seed})
    inputs = prepare(Path(path), cfg, methods=[method])
    out = Path(work) / f"{log}_s{seed}_{method}"
    n_all = len(inputs.dataset)
    if segments > 0:
        runs = segment_frames(n_all, segments, length)
    else:
        runs = [sorted({int(k) for k in np.linspace(0, n_all - 1, scans)}) if scans > 0
                else list(range(0, n_all, step))]
    before = None
    if oracle:
        def before(loc, frame):  # this scan's own outlier count at the reference as the bound
            pipe = loc.pipeline
            beams = pipe.grid_beams(frame)
            ras = pipe._raster
            t = frame.truth
            xy = ras.to_grid(np.array([t.x, t.y]))
            n_out = outliers_at(ras, beams, np.array([xy[0], xy[1], t.yaw - ras.origin[2]]))
            q = min((n_out + 0.5) / max(len(beams), 1), 0.999)
            grid_cfg = pipe.cfg.grid.model_copy(update={"outlier_fraction": q})
            pipe.cfg = pipe.cfg.model_copy(update={"grid": grid_cfg})
    m, wall = run_segments(inputs, method, seed, runs, out, inputs.info.extra.get("truth", "independent"), before)
    row = {
        "log": log, "seed": seed, "step": step, "scans": scans, "segments": segments, "length": length,
        "method": method, "log_scans": n_all, "frames": int(m.frames),
        "ok": int(m.frames_ok),
        "empty": int(m.frames_empty_set), "containment_pct": m.containment_pct,
        "small_m": m.avg_small_side_radius_m, "large_m": m.avg_large_side_radius_m,
        "orientation_deg": m.avg_orientation_radius_deg, "rmse_m": m.rmse_translation_m,
        "median_runtime_s": m.median_runtime_s, "wall_s": wall, "oracle": oracle,
        "reinit": int(m.reinit_frames) if getattr(m, "reinit_frames", None) is not None else None,
    }
    shutil.rmtree(out, ignore_errors=True)
    return row


def _f(v, fmt: str) -> str:
    return "–" if v is None or (isinstance(v, float) and not np.isfinite(v)) else format(v, fmt)


def markdown(rows: list[dict], command: str) -> str:
    logs = sorted({r["log"] for r in rows})
    seeds = sorted({r["seed"] for r in rows})
    oracle = any(r.get("oracle") for r in rows)
    method = rows[0].get("method", "hybrid") if rows else "hybrid"
    r0 = rows[0] if rows else {}
    if r0.get("segments"):
        which = (f"{r0['segments']} runs of {r0['length']} consecutive scans each, their starts evenly spaced over "
                 "each log (a fresh localizer at each start)")
    elif r0.get("scans"):
        which = f"{r0['scans']} scans evenly spaced over each log"
    else:
        which = f"every {r0.get('step', '?')}th scan"
    tracked = any(r.get("reinit") is not None for r in rows)
    lines = [
        ("The oracle floor (each frame's outlier bound from the reference pose) of " if oracle else "")
        + f"`{method}` on the corrected logs, `{command}` (seeds {', '.join(map(str, seeds))}: the priors, ±5 m / "
        f"±10° around the reference; {which}; mean ± std over the seeds; scored against the SLAM reference):",
        "",
        "| log | scans run (of) | empty sets | contains the reference | small side | large side | orientation | RMSE | "
        "median time |" + (" re-inits |" if tracked else ""),
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- |" + (" --- |" if tracked else ""),
    ]

    def ms(rs, key, fmt, unit=""):
        v = np.array([r[key] for r in rs if r[key] is not None], dtype=float)
        if not len(v):
            return "–"
        return f"{v.mean():{fmt}}{unit}" + (f" ± {v.std(ddof=1):{fmt}}" if len(v) > 1 else "")

    for log in logs:
        rs = [r for r in rows if r["log"] == log]
        lines.append(
            f"| {log} | {rs[0]['frames']} ({rs[0].get('log_scans', '?')}) | {sum(r['empty'] for r in rs)} | "
            f"{ms(rs, 'containment_pct', '.1f', ' %')} | "
            f"{ms(rs, 'small_m', '.2f', ' m')} | {ms(rs, 'large_m', '.2f', ' m')} | "
            f"{ms(rs, 'orientation_deg', '.1f', '°')} | {ms(rs, 'rmse_m', '.3f', ' m')} | "
            f"{ms(rs, 'median_runtime_s', '.2f', ' s')} |"
            + (f" {sum(r.get('reinit') or 0 for r in rs)} |" if tracked else "")
        )
    if rows:
        allv = {k: np.array([r[k] for r in rows if r[k] is not None], dtype=float)
                for k in ("containment_pct", "small_m", "orientation_deg", "rmse_m")}
        met = [f"containment ≥ 99 % in {sum(r['containment_pct'] >= 99 for r in rows)} of {len(rows)} runs",
               f"small side ≤ 0.5 m in {sum((r['small_m'] or 9) <= 0.5 for r in rows)}",
               f"orientation ≤ 3° in {sum((r['orientation_deg'] or 99) <= 3 for r in rows)}"]
        lines += ["", f"Over all runs: containment {allv['containment_pct'].mean():.1f} %, small side "
                  f"{allv['small_m'].mean():.2f} m, orientation {allv['orientation_deg'].mean():.1f}°, RMSE "
                  f"{allv['rmse_m'].mean():.3f} m (means of the runs); issue 11's targets: " + ", ".join(met) + "."]
    return "\n".join(lines) + "\n"


def _version() -> str:
    from hybridloc_cli import __version__

    return __version__


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", type=Path, default=None, help="data root (default $HYBRIDLOC_DATA or ../shared/data)")
    ap.add_argument("--logs", default="", help="comma-separated short names (default: every corrected log)")
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--step", type=int, default=10, help="every STEP-th scan (1: the whole log)")
    ap.add_argument("--scans", type=int, default=0, help="N scans evenly spaced over each log (instead of --step)")
    ap.add_argument("--segments", type=int, default=0,
                    help="K runs of --length consecutive scans per log (for --method hybrid-track)")
    ap.add_argument("--length", type=int, default=20, help="scans per run of --segments")
    ap.add_argument("--method", default="hybrid", choices=["hybrid", "hybrid-track"])
    ap.add_argument("--config", default=None,
                    help="default: configs/indoor_grid.yaml (hybrid) / configs/indoor_track.yaml (hybrid-track)")
    ap.add_argument("--jobs", type=int, default=1, help="runs in parallel (processes)")
    ap.add_argument("--out", type=Path, default=ROOT / "results" / "grid_logs")
    ap.add_argument("--docs", type=Path, default=None, help="write the table into this markdown file")
    ap.add_argument("--docs-marker", default="grid-logs")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="a config override for every run (dotted key); repeatable")
    ap.add_argument("--oracle", action="store_true",
                    help="each frame's outlier bound from the reference pose (the floor; needs truth)")
    ap.add_argument("--render-only", action="store_true", help="only render the table of the results file")
    a = ap.parse_args(argv)
    from hybridloc_cli.config import parse_assignment

    overrides = dict(parse_assignment(item) for item in a.set)
    if a.config is None:
        a.config = str(ROOT / "configs" / ("indoor_track.yaml" if a.method == "hybrid-track" else "indoor_grid.yaml"))
    out_json = a.out.with_suffix(".json")
    command = "python benchmarks/bench_grid_logs.py " + " ".join(argv if argv is not None else sys.argv[1:])
    rows: list[dict] = []
    if a.render_only:
        old = json.loads(out_json.read_text())
        rows, command = old["runs"], old["command"]
    else:
        logs = selected_logs(a.data, a.logs)
        if logs is None:
            return 1
        seeds = [int(s) for s in a.seeds.split(",") if s]
        jobs = sorted(((n, str(p), s) for n, p in logs.items() for s in seeds),
                      key=lambda j: (-Path(j[1]).stat().st_size, j[2]))  # longest first: better packing
        work = tempfile.mkdtemp(prefix="bench_grid_logs_")

        def save(row: dict) -> None:
            rows.append(row)
            print(f"{row['log']:18s} s{row['seed']} contains {_f(row['containment_pct'], '.1f')} % small "
                  f"{_f(row['small_m'], '.2f')} m orientation {_f(row['orientation_deg'], '.1f')} deg rmse "
                  f"{_f(row['rmse_m'], '.3f')} m ({row['wall_s']:.0f} s)", flush=True)
            a.out.parent.mkdir(parents=True, exist_ok=True)
            out_json.write_text(json.dumps({"command": command, "runs": rows, "version": _version()}, indent=1)
                                + "\n")

        try:
            if a.jobs > 1:
                with ProcessPoolExecutor(a.jobs) as ex:
                    futs = [ex.submit(run_one, n, p, s, a.step, a.config, work, overrides, a.oracle, a.scans,
                                      a.method, a.segments, a.length)
                            for n, p, s in jobs]
                    for f in futs:
                        save(f.result())
            else:
                for n, p, s in jobs:
                    save(run_one(n, p, s, a.step, a.config, work, overrides, a.oracle, a.scans, a.method,
                                     a.segments, a.length))
        finally:
            shutil.rmtree(work, ignore_errors=True)
    rows.sort(key=lambda r: (r["log"], r["seed"]))
    table = markdown(rows, command)
    a.out.with_suffix(".md").write_text(table)
    print(table)
    if a.docs is not None:
        write_docs(a.docs, table, a.docs_marker)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
