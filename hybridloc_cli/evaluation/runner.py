"""``hybridloc run``: every selected method over a dataset, frame by frame, results on disk as they finish.

The loop reads each frame once and hands it to every method in turn; each method appends its row to
``<method>/estimates.csv`` (flushed) as soon as it has it. A frame that fails — in the loader or in one
method — is recorded as ``failed`` with its message and the run goes on. ``resume=True`` continues a run
from its own ``config.yaml``/``run.json``: finished frames are skipped; stateful methods (filters) replay the
finished frames without writing so that their state is what it was.
"""

from __future__ import annotations

import logging
import time
import zlib
from collections.abc import Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from .. import __version__
from ..config import RunConfig, build_config, dump_config, read_yaml
from ..datasets.base import Dataset, DatasetInfo
from ..errors import ConfigError, ResultsError
from ..methods import METHODS, Localizer, MethodContext
from ..methods.base import REUSED_KEY
from ..results import EstimatesWriter, SetsWriter, finished_frames, read_run_json, write_json
from ..sensors import LidarProfile, get_profile
from ..types import Estimate, Frame

log = logging.getLogger(__name__)


@dataclass
class RunInputs:
    """What a run is made of once everything is loaded."""

    config: RunConfig
    info: DatasetInfo
    dataset: Dataset
    context: MethodContext
    methods: list[str]
    frames: range
    map_path: str | None


@dataclass
class RunSummary:
    out_dir: Path
    methods: list[str]
    frames: int
    status_counts: dict[str, dict[str, int]] = field(default_factory=dict)
    seconds: float = 0.0


def method_seed(seed: int, name: str) -> np.random.Generator:
    """Independent, reproducible generator per method (same seed → same files)."""
    return np.random.default_rng([int(seed), zlib.crc32(name.encode())])


def _resolve_map_bounds(cfg: RunConfig, info: DatasetInfo) -> RunConfig:
    """Map bounds: explicit config/CLI > the scenario's declared bounds > defaults."""
    if info.map_bounds is None:
        return cfg
    set_fields = cfg.map.model_fields_set
    upd = {}
    if "pos_bound_m" not in set_fields:
        upd["pos_bound_m"] = float(info.map_bounds[0])
    if "angle_bound_deg" not in set_fields:
        upd["angle_bound_deg"] = float(info.map_bounds[1])
    if not upd:
        return cfg
    data = cfg.model_dump()
    data["map"].update(upd)
    return build_config(data)


def _under(defaults: dict, base: dict) -> dict:
    """``defaults`` with every section it names filled from ``base`` (the model defaults), so that a partial
    section (``{"amcl": {"likelihood": {"max_range_m": 30}}}``) keeps the method's own defaults for the rest."""
    out = dict(base)
    for k, v in defaults.items():
        out[k] = _under(v, base[k]) if isinstance(v, dict) and isinstance(base.get(k), dict) else v
    return out


def apply_dataset_defaults(cfg: RunConfig, info: DatasetInfo) -> RunConfig:
    """Configuration defaults the dataset declares (``info.extra["config_defaults"]``, a nested mapping of
    ``RunConfig`` sections) merged *under* what the user gave: every value set in the user's config file or on
    the command line wins (``model_dump(exclude_unset=True)``), the dataset's values replace only the model
    defaults. The sections the dataset names become explicit; the others stay as the user left them."""
    defaults = info.extra.get("config_defaults")
    if not defaults:
        return cfg
    if not isinstance(defaults, dict):
        raise ConfigError(f"{info.path}: the dataset's config defaults must be a mapping of config sections")
    base = {k: v for k, v in RunConfig().model_dump().items() if k in defaults}
    merged = _under(cfg.model_dump(exclude_unset=True), _under(defaults, base))
    return build_config(merged, f"{info.path}: config defaults of the dataset")


def _resolve_sensor(cfg: RunConfig, info: DatasetInfo) -> LidarProfile:
    name = cfg.sensor.profile or info.sensor
    over = dict(info.extra.get("sensor_bounds", {}) or {})
    over.update(cfg.sensor.overrides())
    return get_profile(name, **over)


def load_maps(map_path: str | None, cfg: RunConfig) -> tuple[Any, Any, Any]:
    """(building map, occupancy grid, landmarks) for a map path; occupancy grids also yield wall facades."""
    if map_path is None:
        return None, None, None
    p = Path(map_path)
    if not p.exists():
        raise ConfigError(f"--map {map_path}: file not found")
    name = p.name.lower()
    if name.endswith((".yaml", ".yml", ".dat", ".dat.gz")):
        from ..maps import occupancy

        grid = occupancy.load_occupancy(p)
        return occupancy.occupancy_to_building_map(grid, cfg.map), grid, None
    from ..maps import load_map

    return load_map(p, crs=cfg.map.crs, config=cfg.map), None, None


def prepare(
    dataset_path: Path,
    cfg: RunConfig,
    *,
    methods: Sequence[str] | None = None,
    frames: tuple[int, int | None] | None = None,
) -> RunInputs:
    """Detect and open everything a run needs; every error names the input at fault."""
    from ..datasets import dataset_crs, detect, open_dataset

    info = detect(Path(dataset_path))
    cfg = apply_dataset_defaults(cfg, info)
    cfg = _resolve_map_bounds(cfg, info)
    map_path = cfg.map.path or (str(info.map_path) if info.map_path else None)
    bmap, grid, landmarks = load_maps(map_path, cfg)
    if landmarks is None and info.extra.get("landmarks_path"):
        from ..maps import landmarks as lm

        landmarks = lm.load_landmarks(Path(info.extra["landmarks_path"]))
    if grid is None and info.extra.get("occupancy_path") and bmap is None:
        bmap, grid, _ = load_maps(str(info.extra["occupancy_path"]), cfg)
    if bmap is not None:
        crs = bmap.crs
    elif grid is not None or info.extra.get("crs") == "local":
        crs = "local"
    elif info.extra.get("crs"):
        crs = str(info.extra["crs"])
    elif (suggested := dataset_crs(info, cfg)) is not None:
        crs = suggested
    else:
        raise ConfigError(f"{dataset_path}: no map given and the dataset names none; pass --map FILE")
    rng = np.random.default_rng([int(cfg.seed), 0])
    dataset = open_dataset(info, cfg, crs, rng)
    if bmap is None and grid is None and getattr(dataset, "occupancy", None) is not None:
        grid = dataset.occupancy
        from ..maps import occupancy

        bmap = occupancy.occupancy_to_building_map(grid, cfg.map)
    sensor = _resolve_sensor(cfg, info)
    ctx = MethodContext(
        config=cfg,
        sensor=sensor,
        crs=crs,
        provides=frozenset(dataset.provides),
        map=bmap,
        occupancy=grid,
        landmarks=landmarks,
        extra={"dataset_kind": info.kind},
    )
    names = list(methods) if methods else list(cfg.methods)
    if not names or "all" in names:
        chosen = [n for n, cls in METHODS.items() if cls.applicable(ctx)]
        extra = [n for n in names if n != "all" and n not in chosen]
        names = chosen + extra
    for n in names:
        if n not in METHODS:
            raise ConfigError(f"--methods: unknown method {n!r}; expected some of: {', '.join(METHODS)}")
        cls = METHODS[n]
        if not cls.applicable(ctx):
            have = set(ctx.provides) | {k for k in ("map", "occupancy", "landmarks") if getattr(ctx, k) is not None}
            missing = sorted(cls.requires - have)
            raise ConfigError(
                f"--methods: {n!r} needs {', '.join(missing)}, which dataset {info.path} does not provide"
            )
    n_frames = len(dataset)
    start, stop = frames if frames is not None else _frames_from_config(cfg)
    stop = n_frames if stop is None else stop
    if start >= n_frames or stop > n_frames or start >= stop:
        raise ConfigError(
            f"--frames {start}:{stop}: out of range; dataset {info.path} has frames 0:{n_frames}"
        )
    data = cfg.model_dump()
    data["methods"] = names
    data["frames"] = f"{start}:{stop}"
    data["map"]["path"] = map_path
    data["dataset"]["path"] = str(Path(dataset_path).resolve())
    cfg = build_config(data)
    ctx = MethodContext(**{**ctx.__dict__, "config": cfg})
    return RunInputs(cfg, info, dataset, ctx, names, range(start, stop), map_path)


def _frames_from_config(cfg: RunConfig) -> tuple[int, int | None]:
    if not cfg.frames:
        return 0, None
    a, _, b = cfg.frames.partition(":")
    try:
        return (int(a) if a else 0), (int(b) if b else None)
    except ValueError:
        raise ConfigError(f"config field 'frames': expected START:STOP, got {cfg.frames!r}") from None


def config_for_run(dataset: Path, config_file: Path | None, overrides: dict[str, Any]) -> tuple[Path, RunConfig]:
    """The dataset path and configuration of a run. ``dataset`` may itself be a YAML experiment file."""
    from ..config import load_config, set_dotted

    dataset = Path(dataset)
    if dataset.is_file() and dataset.suffix.lower() in (".yaml", ".yml") and config_file is None:
        data = read_yaml(dataset)
        if (data.get("format") or "").startswith("hybridloc-"):
            # a scenario.yaml given directly: the dataset is its directory
            return dataset.parent, load_config(None, overrides)
        for k, v in overrides.items():
            if v is not None:
                set_dotted(data, k, v)
        cfg = build_config(data, str(dataset))
        if not cfg.dataset.path:
            raise ConfigError(f"{dataset}: experiment file has no 'dataset.path'")
        return Path(cfg.dataset.path), cfg
    return dataset, load_config(config_file, overrides)


def dataset_clock(inputs: RunInputs) -> str:
    """run.json's ``"clock"`` (DESIGN §3): what ``timestamp_s`` counts — the dataset's
    :attr:`~hybridloc_cli.datasets.base.Dataset.clock`, or ``"synthetic"`` where the loader found no usable
    clock (laser logs timed by index, ``info.extra["timestamps"] == "synthetic"``)."""
    if inputs.info.extra.get("timestamps") == "synthetic":
        return "synthetic"
    return inputs.dataset.clock


def _failed(frame_index: int, timestamp: float, exc: BaseException) -> Estimate:
    msg = f"{type(exc).__name__}: {exc}"
    return Estimate(frame=frame_index, timestamp_s=timestamp, status="failed", message=msg)


def run(
    dataset_path: Path,
    cfg: RunConfig,
    out_dir: Path,
    *,
    methods: Sequence[str] | None = None,
    frames: tuple[int, int | None] | None = None,
    resume: bool = False,
    progress: bool = False,
) -> RunSummary:
    """Run methods over a dataset and write DESIGN §3 results into ``out_dir``."""
    out_dir = Path(out_dir)
    t_start = time.perf_counter()
    if resume:
        if not (out_dir / "config.yaml").exists():
            raise ResultsError(f"--resume: {out_dir} holds no config.yaml of an earlier run")
        run_meta = read_run_json(out_dir)
        cfg = build_config(read_yaml(out_dir / "config.yaml"), str(out_dir / "config.yaml"))
        dataset_path = Path(run_meta["dataset"])
        methods = run_meta["methods"]
        frames = None
        log.info("resuming %s (methods %s)", out_dir, ", ".join(methods))
    inputs = prepare(dataset_path, cfg, methods=methods, frames=frames)
    out_dir.mkdir(parents=True, exist_ok=True)
    run_meta = {
        "crs": inputs.context.crs,
        "dataset": str(Path(dataset_path).resolve()),
        "dataset_kind": inputs.info.kind,
        "map": inputs.map_path,
        "methods": inputs.methods,
        "frames": len(inputs.frames),
        "frame_range": [inputs.frames.start, inputs.frames.stop],
        "sensor": inputs.context.sensor.name,
        "truth": inputs.info.extra.get("truth", "independent" if "truth" in inputs.dataset.provides else "none"),
        "clock": dataset_clock(inputs),
        "version": __version__,
        "started": datetime.now(UTC).isoformat(timespec="seconds"),
        "finished": None,
    }
    if resume:
        old = read_run_json(out_dir)
        run_meta["started"] = old.get("started", run_meta["started"])
    else:
        (out_dir / "config.yaml").write_text(dump_config(inputs.config))
        # a new run: an earlier run's frames in the same --out are not this configuration's (only --resume
        # continues them) — before, they were kept and skipped, under the new config.yaml
        for name in inputs.methods:
            for fname in ("estimates.csv", "sets.csv"):
                stale = out_dir / name / fname
                if stale.exists():
                    log.warning("%s: replacing the earlier run's %s (use --resume to continue it)", out_dir, stale.name)
                    stale.unlink()
    write_json(out_dir / "run.json", run_meta)
    jobs = max(1, min(int(inputs.config.jobs), len(inputs.methods)))
    if jobs == 1:
        counts = _loop(inputs, out_dir, progress=progress)
    else:
        counts = _parallel(inputs, out_dir, jobs)
    run_meta["finished"] = datetime.now(UTC).isoformat(timespec="seconds")
    write_json(out_dir / "run.json", run_meta)
    return RunSummary(out_dir, inputs.methods, len(inputs.frames), counts, time.perf_counter() - t_start)


def _loop(inputs: RunInputs, out_dir: Path, *, progress: bool) -> dict[str, dict[str, int]]:
    cfg = inputs.config
    localizers: dict[str, Localizer] = {}
    writers: dict[str, EstimatesWriter] = {}
    set_writers: dict[str, SetsWriter] = {}
    done: dict[str, set[int]] = {}
    counts: dict[str, dict[str, int]] = {}
    try:
        for name in inputs.methods:
            cls = METHODS[name]
            localizers[name] = cls(inputs.context, method_seed(cfg.seed, name))
            path = out_dir / name / "estimates.csv"
            done[name] = finished_frames(path)
            writers[name] = EstimatesWriter(path, cls.stages, cls.extra_columns)
            if cls.writes_sets:
                set_writers[name] = SetsWriter(out_dir / name / "sets.csv", done[name])
            counts[name] = {}
        frames = inputs.frames
        # frames still to write for some method; stateful methods replay the finished ones
        need = [
            i
            for i in frames
            if any(i not in done[n] or localizers[n].stateful for n in inputs.methods)
        ]
        bar = None
        if progress:
            from tqdm import tqdm

            bar = tqdm(total=len(need), unit="frame", desc="run", dynamic_ncols=True)
        for i in need:
            todo = [n for n in inputs.methods if i not in done[n] or localizers[n].stateful]
            try:
                frame: Frame | None = inputs.dataset[i]
                load_error: BaseException | None = None
            except Exception as exc:  # noqa: BLE001 - a bad frame is recorded, the run goes on
                frame, load_error = None, exc
            for name in todo:
                replay = i in done[name]
                if frame is None:
                    if replay:
                        continue
                    ts = float(inputs.dataset.timestamps[i]) if i < len(inputs.dataset.timestamps) else float("nan")
                    est = _failed(i, ts, load_error)
                    writers[name].write(est, None)
                    counts[name]["failed"] = counts[name].get("failed", 0) + 1
                    continue
                t0 = time.perf_counter()
                try:
                    est = localizers[name].process(frame)
                except Exception as exc:  # noqa: BLE001 - recorded as failed, the run goes on
                    if not replay:
                        log.debug("frame %d failed in %s", i, name, exc_info=True)
                    est = _failed(frame.index, frame.timestamp_s, exc)
                elapsed = time.perf_counter() - t0
                if replay:
                    continue
                # work another method did for this frame and this one reused (the interval part shared by
                # hybrid and unbounded) counts in both, so that runtimes compare methods, not run orders
                elapsed += float(est.extra.get(REUSED_KEY, 0.0))
                est = Estimate(**{**est.__dict__, "runtime_s": elapsed})
                if name in set_writers:  # the frame's sets first: a frame counts as finished by its estimates row
                    set_writers[name].write(est)
                writers[name].write(est, frame.truth)
                counts[name][est.status] = counts[name].get(est.status, 0) + 1
            if bar is not None:
                bar.update(1)
        if bar is not None:
            bar.close()
    finally:
        for w in [*writers.values(), *set_writers.values()]:
            w.close()
    return counts


def _worker(dataset_path: str, cfg_data: dict, out_dir: str, methods: list[str]) -> dict[str, dict[str, int]]:
    cfg = build_config(cfg_data)
    a, _, b = (cfg.frames or "0:").partition(":")
    inputs = prepare(Path(dataset_path), cfg, methods=methods, frames=(int(a), int(b) if b else None))
    return _loop(inputs, Path(out_dir), progress=False)


def _parallel(inputs: RunInputs, out_dir: Path, jobs: int) -> dict[str, dict[str, int]]:
    """Methods split over ``jobs`` processes; each reads the frames itself. The workers are spawned, not
    forked: the interval Hough transform runs on numba's threads, and GNU OpenMP (numba's "omp" threading
    layer) aborts a child forked from a process that has used it."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    groups = [inputs.methods[k::jobs] for k in range(jobs)]
    data = inputs.config.model_dump(mode="json")
    counts: dict[str, dict[str, int]] = {}
    with ProcessPoolExecutor(max_workers=jobs, mp_context=multiprocessing.get_context("spawn")) as pool:
        futs = [pool.submit(_worker, data["dataset"]["path"], data, str(out_dir), g) for g in groups]
        for f in futs:
            counts.update(f.result())
    return counts
