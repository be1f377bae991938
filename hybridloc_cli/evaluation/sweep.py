"""``hybridloc sweep``: an experiment's runs as tasks on dask.distributed (DESIGN §3 "Experiments").

The plan (:mod:`.sweep_plan`) is data; this module executes it. Each run — one dataset × seed × grid point —
is one task, :func:`execute_run`, which does an ordinary ``run`` + ``eval`` into ``DIR/runs/<run-id>/`` with
:func:`.runner.run`, :func:`.metrics.evaluate` and :func:`.report.write_report`, and writes the run's record
``sweep.json`` atomically **last**: a run is finished exactly when that file exists. A simulated dataset is one
more task per dataset × seed, :func:`simulate_dataset`, shared by the runs of its grid points and written to
``DIR/datasets/`` under a temporary name renamed into place when complete.

- ``scheduler="local"`` starts an embedded ``LocalCluster`` of ``workers`` processes with one thread each;
  an address (``tcp://HOST:PORT``) connects to a cluster started with ``dask scheduler`` / ``dask worker``
  (``DIR`` must then be the same path on a file system every worker sees).
- A task lost with its worker is rescheduled by the scheduler (up to ``distributed.scheduler.allowed-failures``);
  ``retries`` re-runs a task whose infrastructure failed (an exception outside the run itself). A task that
  starts again first removes what the lost attempt left in its run directory — or returns the record the lost
  attempt had finished.
- A run that fails (bad dataset, a method that does not apply …) is recorded with its message; the sweep goes
  on, and :class:`SweepResult` lists the failures.
- ``resume=True`` keeps every finished run and computes only the others.
- The metrics do not depend on the scheduler or the number of workers: every random choice is seeded from the
  run's seed, each task runs on one thread (numba's threads set to 1 in the task, BLAS/OpenMP threads to 1 by
  the Dask nanny), and no state is shared between runs.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import re
import shutil
import socket
import threading
import time
import uuid
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..errors import ConfigError
from ..results import write_json
from .sweep_plan import DatasetSpec, Experiment, RunSpec, plan_runs

log = logging.getLogger(__name__)

#: seconds to wait for a scheduler (and for its first worker) before giving up
CONNECT_TIMEOUT_S = 5.0
#: the run's record, written atomically last: the run is finished iff it exists
RUN_RECORD = "sweep.json"
#: what a failed attempt leaves (informative; a failed run is computed again with --resume)
FAILED_RECORD = "failed.json"
ADDRESS_RE = re.compile(r"^(tcp|tls|inproc|ucx|ws|wss)://\S+$")


@dataclass
class SweepResult:
    """What :func:`sweep` did; ``records`` in plan order (one per run)."""

    out_dir: Path
    records: list[dict[str, Any]]
    computed: int
    reused: int
    seconds: float
    workers: int
    tables: dict[str, Path] = field(default_factory=dict)

    @property
    def failed(self) -> list[dict[str, Any]]:
        return [r for r in self.records if r.get("status") != "ok"]


# --------------------------------------------------------------------------------------------- worker side
def _one_line(exc: BaseException) -> str:
    text = f"{type(exc).__name__}: {exc}" if not isinstance(exc, ConfigError) else str(exc)
    return " ".join(text.split())


#: glibc ``mallopt`` parameters and the values a worker gets: the Dask nanny starts every worker with
#: ``MALLOC_TRIM_THRESHOLD_=65536``, and setting any such variable switches off glibc's *dynamic* mmap
#: threshold — so every NumPy temporary above 128 KiB (a Hough accumulator, a particle array) was mapped and
#: unmapped again, page-faulted in zeroed pages on each use: a third of a sweep's CPU time was system time
#: (a Kaiserslautern run: 115 000 minor faults per second, 35 % system time). Large blocks are kept on the
#: heap instead (up to glibc's 32 MiB maximum for the mmap threshold) and freed memory is kept for reuse.
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3
MALLOC_SETTINGS = {_M_MMAP_THRESHOLD: 32 * 1024 * 1024, _M_TRIM_THRESHOLD: 512 * 1024 * 1024}


def _tune_malloc() -> bool:
    """Apply :data:`MALLOC_SETTINGS` to this process (glibc only; elsewhere nothing is done). True if applied."""
    import ctypes
    import ctypes.util

    name = ctypes.util.find_library("c")
    if name is None:
        return False
    try:
        libc = ctypes.CDLL(name)
        mallopt = libc.mallopt
    except (OSError, AttributeError):  # not glibc (musl, macOS)
        return False
    mallopt.argtypes, mallopt.restype = [ctypes.c_int, ctypes.c_int], ctypes.c_int
    return all(mallopt(param, value) == 1 for param, value in MALLOC_SETTINGS.items())


def _limit_threads() -> None:
    """One task, one core: numba's threads of this thread set to 1 (the Dask nanny sets OMP/BLAS to 1); and
    the worker's allocator keeps large blocks (:func:`_tune_malloc`)."""
    import numba

    numba.set_num_threads(1)
    _tune_malloc()


@contextlib.contextmanager
def _run_log(path: Path) -> Iterator[None]:
    """hybridloc's log records of this thread into ``path`` (not onto the worker's stderr)."""
    handler = logging.FileHandler(path)
    handler.setFormatter(logging.Formatter("%(levelname)s: %(name)s: %(message)s"))
    me = threading.get_ident()
    handler.addFilter(lambda record: record.thread == me)
    logger = logging.getLogger("hybridloc_cli")
    logger.addHandler(handler)
    try:
        yield
    finally:
        logger.removeHandler(handler)
        handler.close()


def simulate_dataset(spec: DatasetSpec, target: str) -> dict[str, Any]:
    """Simulate one dataset × seed into ``target`` (skipped when it exists: it is renamed into place only when
    complete; its warnings, e.g. map elements skipped, go to ``target + ".log"``). Returns
    ``{"status": "ok", "path"}`` or ``{"status": "failed", "message"}``."""
    out = Path(target)
    if out.exists():
        return {"status": "ok", "path": str(out)}
    out.parent.mkdir(parents=True, exist_ok=True)
    with _run_log(out.parent / f"{out.name}.log"):
        return _simulate(spec, out)


def _simulate(spec: DatasetSpec, out: Path) -> dict[str, Any]:
    tmp = out.parent / f".{out.name}.tmp-{uuid.uuid4().hex[:8]}"
    try:
        _limit_threads()
        if spec.kind == "simulate":
            from ..config.simulation import build_simulation_config
            from ..simulation import simulate

            simulate(build_simulation_config(dict(spec.simulation or {})), tmp)
        else:
            from ..simulation.indoor import IndoorSimConfig, simulate_indoor

            simulate_indoor(tmp, IndoorSimConfig(**dict(spec.simulation or {})))
        try:
            tmp.rename(out)
        except OSError:
            if not out.exists():  # not a twin attempt that finished first
                raise
            shutil.rmtree(tmp, ignore_errors=True)
    except Exception as exc:  # noqa: BLE001 - recorded against every run of this dataset, the sweep goes on
        shutil.rmtree(tmp, ignore_errors=True)
        log.debug("simulating %s failed", spec.name, exc_info=True)
        return {"status": "failed", "message": f"simulating dataset {spec.name!r}: {_one_line(exc)}"}
    return {"status": "ok", "path": str(out)}


def _worker_name() -> str | None:
    from distributed import get_worker

    try:
        worker = get_worker()
    except ValueError:  # not on a Dask worker (called directly)
        return None
    return f"{worker.name} ({worker.address})"


def _method_order(spec: RunSpec, names) -> list[str]:
    from .metrics import order_methods

    first = [m for m in spec.methods if m in names]
    return first + [m for m in order_methods(names) if m not in first]


def execute_run(spec: RunSpec, run_dir: str, dataset: str | dict[str, Any]) -> dict[str, Any]:
    """One run of the sweep: ``run`` + ``eval`` into ``run_dir``, then its record ``sweep.json`` (atomic, last).

    ``dataset`` is the dataset's path, or the result of :func:`simulate_dataset`. Returns the record:
    ``{"run_id", "dataset", "seed", "grid", "status": "ok"|"failed", "message", "methods": {NAME: metrics}}``.
    """
    from ..config import build_config
    from .metrics import evaluate
    from .report import write_report
    from .runner import run

    out = Path(run_dir)
    marker = out / RUN_RECORD
    if marker.exists():  # an earlier attempt finished before its worker was lost
        return json.loads(marker.read_text())
    record: dict[str, Any] = {
        "run_id": spec.run_id,
        "dataset": spec.dataset.name,
        "seed": spec.seed,
        "grid": dict(spec.grid),
        "requested_methods": list(spec.methods),
        "status": "failed",
        "message": "",
        "methods": {},
        "host": socket.gethostname(),
        "worker": _worker_name(),
    }
    if isinstance(dataset, dict):
        if dataset.get("status") != "ok":
            record["message"] = dataset.get("message", "simulation failed")
            return record
        dataset = dataset["path"]
    if out.exists():  # what a lost or failed attempt left
        shutil.rmtree(out)
    out.mkdir(parents=True)
    t0, c0 = time.perf_counter(), time.process_time()
    with _run_log(out / "sweep.log"):
        try:
            _limit_threads()
            cfg = build_config(dict(spec.config), f"run {spec.run_id}")
            run(Path(dataset), cfg, out, methods=list(spec.methods), progress=False)
            metrics = evaluate(out)
            write_report(metrics, plots=spec.plots)
        except Exception as exc:  # noqa: BLE001 - a failing run is recorded and the sweep goes on
            logging.getLogger("hybridloc_cli").error("run %s failed", spec.run_id, exc_info=True)  # → sweep.log
            record["message"] = _one_line(exc)
            record["seconds"] = time.perf_counter() - t0
            write_json(out / FAILED_RECORD, record)
            return record
    per_method = json.loads(metrics.to_json())["methods"]
    record.update(
        status="ok",
        seconds=time.perf_counter() - t0,
        cpu_seconds=time.process_time() - c0,  # of the worker process (one task at a time on 1 thread)
        methods={name: per_method[name] for name in _method_order(spec, per_method)},
    )
    write_json(marker, record)
    return record


# --------------------------------------------------------------------------------------------- client side
def check_scheduler(value: str) -> str:
    """``local`` or a Dask address ``tcp://HOST:PORT``; raises ``ValueError`` otherwise."""
    if value == "local" or ADDRESS_RE.match(value):
        return value
    raise ValueError(f"expected 'local' or an address like tcp://HOST:PORT, got {value!r}")


@contextlib.contextmanager
def connect(scheduler: str, workers: int | None, worker_log_level: int = logging.CRITICAL) -> Iterator[Any]:
    """A ``distributed.Client``: on an embedded LocalCluster (``"local"``) or on the cluster at ``scheduler``.

    ``worker_log_level``: what the local workers' Dask loggers print (by default only crashes, not e.g. the
    heartbeat that fails while the cluster shuts down)."""
    from distributed import Client, LocalCluster

    if scheduler == "local":
        n = workers or os.cpu_count() or 1
        with LocalCluster(
            n_workers=n,
            threads_per_worker=1,
            processes=True,
            dashboard_address=None,
            scheduler_kwargs={"dashboard_address": ":0"},  # its HTTP server on a free port, not 8787
            memory_limit=0,
            silence_logs=worker_log_level,
        ) as cluster, Client(cluster) as client:
            yield client
        return
    if workers is not None:
        log.warning("--workers applies to --scheduler local; the cluster at %s has its own workers", scheduler)
    try:
        client = Client(scheduler, timeout=CONNECT_TIMEOUT_S)
    except (OSError, TimeoutError) as exc:
        raise ConfigError(
            f"--scheduler {scheduler}: no Dask scheduler answered within {CONNECT_TIMEOUT_S:g} s "
            f"({' '.join(str(exc).split())[:160]})"
        ) from None
    try:
        try:
            client.wait_for_workers(1, timeout=CONNECT_TIMEOUT_S)
        except (TimeoutError, OSError):
            raise ConfigError(
                f"--scheduler {scheduler}: the scheduler has no workers (start some with 'dask worker {scheduler}')"
            ) from None
        yield client
    finally:
        client.close()


def _check_shared(client: Any, out_dir: Path) -> None:
    """Every worker must see ``out_dir``'s nearest existing ancestor (a shared file system)."""
    probe = out_dir
    while not probe.exists():
        probe = probe.parent
    seen = client.run(os.path.isdir, str(probe))
    blind = sorted(w for w, ok in seen.items() if not ok)
    if blind:
        raise ConfigError(
            f"--out {out_dir}: {probe} is not visible on worker(s) {', '.join(blind)}; the results directory must be "
            "on a file system shared by every worker"
        )


def dataset_dirs(runs: list[RunSpec], out_dir: Path) -> dict[tuple[str, str, int], Path]:
    """The directory of every simulated dataset × seed, keyed by (kind, digest, seed): the same simulation (the
    same resolved parameters — the digest — under other names, e.g. one drive run with several configurations,
    or under other run seeds when the simulation's own seed is fixed) shares one directory, named after the
    first of them in plan order."""
    dirs: dict[tuple[str, str, int], Path] = {}
    shared: dict[tuple[str, str], Path] = {}
    for r in runs:
        if r.dataset.simulated:
            sim = (r.dataset.kind, r.dataset.digest)
            if sim not in shared:
                shared[sim] = out_dir / "datasets" / f"{r.dataset.name}-seed{r.seed}-{r.dataset.digest}"
            dirs[(*sim, r.seed)] = shared[sim]
    return dirs


def check_out_dir(out_dir: Path, resume: bool) -> None:
    """Without ``resume`` the results directory must hold no earlier sweep."""
    if resume:
        return
    held = [p.name for p in (out_dir / "runs", out_dir / "runs.csv") if p.exists()]
    if held:
        raise ConfigError(
            f"--out {out_dir}: holds an earlier sweep ({', '.join(held)}); pass --resume to continue it or choose "
            "another --out"
        )


def _failure(r: RunSpec, exc: BaseException) -> dict[str, Any]:
    return {
        "run_id": r.run_id, "dataset": r.dataset.name, "seed": r.seed, "grid": dict(r.grid),
        "requested_methods": list(r.methods), "status": "failed", "message": _one_line(exc), "methods": {},
    }


def submit_runs(
    client: Any, todo: list[RunSpec], out_dir: Path, retries: int, runs: list[RunSpec] | None = None
) -> dict[Any, RunSpec]:
    """One task per run, one per simulated dataset × seed (its runs depend on it; ``runs``: the whole plan, which
    names the datasets' directories — default ``todo``)."""
    sims: dict[Path, Any] = {}
    futures: dict[Any, RunSpec] = {}
    dirs = dataset_dirs(runs if runs is not None else todo, out_dir)
    tag = uuid.uuid4().hex[:6]  # keys unique to this sweep on a shared cluster
    # Dask runs ready tasks in priority order (higher first): the plan's order, the simulations before the runs
    # (list long runs first in an experiment file and the last wave of runs is short)
    for k, r in enumerate(todo):
        dataset: Any = r.dataset.path
        if r.dataset.simulated:
            target = dirs[(r.dataset.kind, r.dataset.digest, r.seed)]
            if target not in sims:
                sims[target] = client.submit(
                    simulate_dataset, r.dataset, str(target), key=f"simulate-{target.name}-{tag}",
                    retries=retries, pure=False, priority=2 * len(todo) - k,
                )
            dataset = sims[target]
        fut = client.submit(
            execute_run, r, str(out_dir / "runs" / r.run_id), dataset, key=f"run-{r.run_id}-{tag}",
            retries=retries, pure=False, priority=len(todo) - k,
        )
        futures[fut] = r
    return futures


def sweep(
    experiment: Experiment,
    out_dir: Path,
    *,
    scheduler: str = "local",
    workers: int | None = None,
    resume: bool = False,
    progress: bool = False,
    retries: int = 2,
    worker_log_level: int = logging.CRITICAL,
    tables: tuple[str, str, str] | None = None,
) -> SweepResult:
    """Run every run of ``experiment`` not finished yet and write ``runs.csv``, ``summary.csv``, ``summary.md``
    (``tables``: other names for these three files, in that order).

    Every check (the plan, the results directory, the scheduler) happens before anything is written. With
    nothing left to compute (``resume`` of a finished sweep) no cluster is started.
    """
    from .sweep_tables import TABLES, write_tables

    t0 = time.perf_counter()
    out_dir = Path(out_dir).resolve()
    runs = plan_runs(experiment)
    check_out_dir(out_dir, resume)
    records: dict[str, dict[str, Any]] = {}
    for r in runs:
        marker = out_dir / "runs" / r.run_id / RUN_RECORD
        if marker.exists():
            records[r.run_id] = json.loads(marker.read_text())
    todo = [r for r in runs if r.run_id not in records]
    reused = len(records)
    n_workers = 0
    if reused:
        log.info("%d of %d runs finished earlier; %d to compute", reused, len(runs), len(todo))
    if todo:
        from distributed import as_completed

        with connect(scheduler, workers, worker_log_level) as client:
            _check_shared(client, out_dir)
            n_workers = len(client.scheduler_info(n_workers=-1)["workers"])
            out_dir.mkdir(parents=True, exist_ok=True)
            (out_dir / "experiment.yaml").write_text(experiment.text)
            futures = submit_runs(client, todo, out_dir, retries, runs)
            bar = None
            if progress:
                from tqdm import tqdm

                bar = tqdm(total=len(futures), unit="run", desc="sweep", dynamic_ncols=True)
            try:
                for fut in as_completed(list(futures)):
                    r = futures[fut]
                    try:
                        rec = fut.result()
                    except Exception as exc:  # noqa: BLE001 - e.g. KilledWorker: recorded, the sweep goes on
                        rec = _failure(r, exc)
                    records[r.run_id] = rec
                    if rec.get("status") != "ok":
                        log.warning("run %s failed: %s", r.run_id, rec.get("message"))
                    if bar is not None:
                        bar.update(1)
            finally:
                if bar is not None:
                    bar.close()
    ordered = [records[r.run_id] for r in runs]
    out_dir.mkdir(parents=True, exist_ok=True)
    written = write_tables(experiment, ordered, out_dir, tables or TABLES)
    return SweepResult(out_dir, ordered, len(todo), reused, time.perf_counter() - t0, n_workers, written)
