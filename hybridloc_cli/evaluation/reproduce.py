"""``hybridloc reproduce``: the papers' experiments on a fresh machine, and ``summary.md`` beside the papers.

A reproduction is an experiment file run by the sweep engine, and a report over its ``runs.csv``:

1. **plan** (:mod:`.reproduce_plan`): ``configs/experiments/reproduce.yaml`` (``--short``:
   ``reproduce_short.yaml``) with the command's options applied — the data root, ``--frames``, ``--seeds``,
   ``--scenarios``; a dataset whose real map is missing is replaced by its procedural ``fallback:``;
2. **run** (:func:`.sweep.sweep`): every dataset × seed is one task on an embedded Dask cluster (or a running
   one), an ordinary ``run`` + ``eval`` into ``DIR/runs/<run-id>/``; the sweep's tables ``DIR/runs.csv``,
   ``DIR/summary.csv`` and ``DIR/sweep_summary.md`` (its ``summary.md``, renamed: that name is the paper summary's);
3. **report** (:mod:`.reproduce_report`): ``DIR/summary.md`` and ``DIR/summary.json`` — per scenario its setting
   and our numbers (mean ± std over the seeds) in the layout of the interval paper's Tables I–III and the
   fusion paper's Table 2 / Fig. 10 / Fig. 13, beside the papers' (quoted).

A re-run continues: finished runs are kept (the sweep's ``--resume``), a run of changed settings has a new id and
is computed. Library use::

    from hybridloc_cli.evaluation.reproduce import reproduce
    result = reproduce("results/paper", seeds=3)
    print(result.summary_md.read_text())
"""

from __future__ import annotations

import json
import logging
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from ..errors import ConfigError, HybridlocError
from ..results import write_json
from .reproduce_plan import (
    EXPERIMENTS_DIR,
    INDOOR_RUNS,
    SCENARIOS,
    ReproducePlan,
    RunEntry,
    Scenario,
    experiment_variant,
    plan,
    resolve_data_root,
)
from .reproduce_report import (
    FUSION_TABLE2_S,
    PAPER_RUNTIME_S,
    PAPER_TABLES,
    RunOutcome,
    build_summary,
    render_summary,
    view_coverage,
)

log = logging.getLogger(__name__)

#: what the reproduction of an earlier version left in each scenario directory (a layout no longer written)
STAMP = "reproduce.json"


@dataclass(frozen=True)
class ReproduceResult:
    """What :func:`reproduce` wrote and did."""

    out_dir: Path
    summary_md: Path
    summary_json: Path
    plan: ReproducePlan
    outcomes: tuple[RunOutcome, ...]
    seconds: float
    workers: int

    @property
    def failed(self) -> list[RunOutcome]:
        return [o for o in self.outcomes if o.status != "ok"]


class ReproduceError(HybridlocError):
    """Some run of a reproduction failed (the others were still computed and summarised)."""


def check_out_dir(out: Path) -> None:
    """``out`` is new, empty, or a reproduction's (or sweep's) directory; a directory of something else, or of
    the per-scenario layout of earlier versions, is refused (nothing there is deleted)."""
    if not out.exists():
        return
    if not out.is_dir():
        raise ConfigError(f"--out {out}: not a directory")
    entries = list(out.iterdir())
    if not entries or (out / "runs").is_dir() or (out / "summary.json").exists():
        old = sorted(p.parent.name for p in out.glob(f"*/{STAMP}"))
        if old:
            raise ConfigError(
                f"--out {out}: holds the per-scenario layout of an earlier hybridloc ({', '.join(old)} with {STAMP}); "
                "remove it or choose another --out"
            )
        return
    raise ConfigError(
        f"--out {out}: exists and holds {entries[0].name!r} but no reproduction (runs/, summary.json); remove it or "
        "choose another --out"
    )


def _outcomes(records: Sequence[dict], reused: set[str]) -> tuple[RunOutcome, ...]:
    return tuple(
        RunOutcome(
            run_id=r["run_id"],
            dataset=r["dataset"],
            seed=int(r["seed"]),
            status=r.get("status", "failed"),
            message=r.get("message", ""),
            seconds=float(r.get("seconds") or 0.0),
            reused=r["run_id"] in reused,
        )
        for r in records
    )


def reproduce(
    out_dir: str | Path,
    *,
    frames: int | None = None,
    short: bool = False,
    data: str | Path | None = None,
    seeds: int | None = None,
    first_seed: int = 0,
    scenarios: Sequence[str] | None = None,
    workers: int | None = None,
    scheduler: str = "local",
    progress: bool = False,
    echo: Callable[[str], None] | None = None,
    experiment_file: str | Path | None = None,
) -> ReproduceResult:
    """Plan, run (the sweep engine) and summarise the reproduction into ``out_dir``.

    Parameters
    ----------
    out_dir : the reproduction's directory: ``runs/<run-id>/`` and ``datasets/`` (the sweep's), ``runs.csv``,
        ``summary.csv`` and ``sweep_summary.md`` (the sweep's tables), ``summary.md`` and ``summary.json``.
    frames : frames per outdoor drive (default: the experiment file's, 300; ``short``: 20). The indoor drive's
        length is set by its protocol (locations × round trips).
    short : the CI reproduction (``reproduce_short.yaml``): one map-error model per map, 20 frames, indoor at
        two locations with one round trip.
    data : the data root (default: ``$HYBRIDLOC_DATA``, else ``../shared/data``).
    seeds, first_seed : seeds ``first_seed … first_seed + seeds − 1`` (default: the file's, 0, 1, 2).
    scenarios : only these scenarios (the others are listed as not selected).
    workers, scheduler : the sweep's Dask cluster (default: a local cluster, one worker per core).
    progress : a tqdm bar over the runs.
    echo : called with a line at the start and the end (default: the module logger at INFO).
    experiment_file : another experiment file in the reproduction's format (tests).

    Raises
    ------
    ReproduceError
        One or more runs failed; the summary was still written (with the failures).
    """
    from .sweep import RUN_RECORD, sweep
    from .sweep_plan import plan_runs

    t0 = time.perf_counter()
    out = Path(out_dir)
    echo = echo or log.info
    root, note = resolve_data_root(data)
    the_plan = plan(
        root, short=short, scenarios=scenarios, frames=frames, seeds=seeds, first_seed=first_seed,
        experiment_file=experiment_file, data_note=note,
    )
    check_out_dir(out)
    runs = plan_runs(the_plan.experiment)
    reused = {r.run_id for r in runs if (out / "runs" / r.run_id / RUN_RECORD).exists()}
    echo(
        f"reproduce → {out}: data {note}; {len(the_plan.scenarios)} scenario(s), {len(runs)} runs "
        f"(seeds {', '.join(map(str, the_plan.seeds))}" + (f"; {len(reused)} finished earlier" if reused else "")
        + ")" + (", short mode" if short else "")
    )
    result = sweep(
        the_plan.experiment, out, scheduler=scheduler, workers=workers, resume=True, progress=progress,
        tables=("runs.csv", "summary.csv", "sweep_summary.md"),
    )
    seconds = time.perf_counter() - t0
    outcomes = _outcomes(result.records, reused)
    summary = build_summary(out, the_plan, outcomes, seconds=seconds, workers=result.workers)
    md, js = out / "summary.md", out / "summary.json"
    md.write_text(render_summary(summary))
    write_json(js, json.loads(json.dumps(summary, default=str)))
    echo(f"summary → {md} ({seconds:.1f} s)")
    res = ReproduceResult(out, md, js, the_plan, outcomes, seconds, result.workers)
    if res.failed:
        names = ", ".join(f"{o.run_id} ({o.message[:200]})" for o in res.failed)
        raise ReproduceError(f"{len(res.failed)} of {len(outcomes)} runs failed: {names}; see {md}")
    return res


__all__ = [
    "EXPERIMENTS_DIR",
    "PAPER_TABLES",
    "PAPER_RUNTIME_S",
    "FUSION_TABLE2_S",
    "SCENARIOS",
    "INDOOR_RUNS",
    "Scenario",
    "RunEntry",
    "ReproducePlan",
    "ReproduceResult",
    "ReproduceError",
    "RunOutcome",
    "resolve_data_root",
    "experiment_variant",
    "plan",
    "reproduce",
    "build_summary",
    "render_summary",
    "view_coverage",
]
