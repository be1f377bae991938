"""The plan of a sweep: the experiment file (DESIGN §3 "Experiments") read, validated and expanded into runs.

Everything here is data and checks — nothing runs, nothing is written. :func:`load_experiment` reads and
validates a file (unknown keys, missing dataset paths, unknown methods, grid keys that name no configuration
field, grid values the configuration refuses: each a :class:`~hybridloc_cli.errors.ConfigError` naming the
file and the element); :func:`plan_runs` expands it into :class:`RunSpec` values, one per dataset × seed ×
grid point, with deterministic ids. The engine that executes them is :mod:`.sweep`.
"""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import itertools
import json
import typing
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from ..errors import ConfigError
from ..paths import expand

SEED_TOKEN = "{seed}"

#: grid keys that the experiment file sets by other means
RESERVED_GRID_KEYS = {
    "seed": "the seeds come from 'seeds:'",
    "methods": "the methods come from 'methods:'",
    "dataset.path": "the datasets come from 'datasets:'",
    "jobs": "a sweep runs each run in one process",
    "frames": "runs.csv has a metric column 'frames'; give the frames per dataset (datasets[].frames)",
}

#: ``simulate:`` keys named like the ``hybridloc simulate`` options → the SimulationConfig field they set.
#: Any other key is a dotted SimulationConfig key (``trajectory.speed_range_mps``).
SIMULATE_OPTIONS = {
    "map": "map_path",
    "map_error": "map_error.model",
    "prior_radius": "prior.pos_radius_m",
    "prior_yaw_deg": "prior.yaw_radius_deg",
    "outliers": "noise.outlier_fraction",
    "noise_fraction": "noise.noise_fraction",
    "speed_range": "trajectory.speed_range_mps",
}


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


class DatasetEntry(_Strict):
    """One ``datasets:`` entry: on disk (``path``) or simulated (``simulate`` / ``simulate_indoor``)."""

    name: str = Field(pattern=r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")
    path: str | None = None
    simulate: dict[str, Any] | None = None
    simulate_indoor: dict[str, Any] | None = None
    map: str | None = None
    priors: str | None = None
    map_pos_bound: float | None = Field(None, ge=0)
    map_angle_bound: float | None = Field(None, ge=0)
    sensor: str | None = None
    odometry_bounds: str | None = None
    frames: str | None = Field(None, pattern=r"^\d*:\d*$")
    config: str | None = None
    methods: list[str] | None = Field(None, min_length=1)
    fallback: DatasetEntry | None = None

    def source(self) -> str:
        given = [k for k in ("path", "simulate", "simulate_indoor") if getattr(self, k) is not None]
        if len(given) != 1:
            raise ValueError("expected exactly one of 'path', 'simulate', 'simulate_indoor'")
        return given[0]

    def named_files(self) -> list[tuple[str, str]]:
        """(element, value) of every file this entry names: ``path``, ``map``, ``priors``, ``config`` and the
        ``map`` / ``config`` of a ``simulate:`` block (unresolved, ``{seed}`` not substituted)."""
        out = [(k, getattr(self, k)) for k in ("path", "map", "priors", "config") if getattr(self, k) is not None]
        for kind in ("simulate", "simulate_indoor"):
            block = getattr(self, kind) or {}
            out += [(f"{kind}.{k}", block[k]) for k in ("map", "config") if isinstance(block.get(k), str)]
        return out


DatasetEntry.model_rebuild()


class ExperimentFile(_Strict):
    """The experiment file of DESIGN §3 (``plots`` is an addition: draw each run's plots, default off)."""

    name: str = Field(pattern=r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")
    datasets: list[DatasetEntry] = Field(min_length=1)
    methods: list[str] = Field(min_length=1)
    seeds: list[int] = Field(min_length=1)
    config: str | None = None
    grid: dict[str, list[Any]] = Field(default_factory=dict)
    plots: bool = False

    @field_validator("grid")
    @classmethod
    def _non_empty(cls, grid: dict[str, list[Any]]) -> dict[str, list[Any]]:
        for k, values in grid.items():
            if not values:
                raise ValueError(f"grid key {k!r} has no values")
        return grid


@dataclass(frozen=True)
class DatasetSpec:
    """A dataset of the experiment for one seed: either a path on disk or a simulator and its parameters."""

    name: str
    kind: str  # "path" | "simulate" | "simulate_indoor"
    path: str | None  # on disk: the dataset; simulated: None until simulated
    simulation: Mapping[str, Any] | None  # the simulator's parameters, seed substituted
    digest: str

    @property
    def simulated(self) -> bool:
        return self.kind != "path"


@dataclass(frozen=True)
class RunSpec:
    """One run: a dataset × seed × grid point, everything the task needs (picklable, plain data)."""

    run_id: str
    dataset: DatasetSpec
    seed: int
    grid: Mapping[str, Any]  # dotted key → value of this grid point (ordered as the file)
    methods: tuple[str, ...]
    config: Mapping[str, Any]  # the run's configuration mapping (base ← dataset ← grid ← seed), unvalidated
    plots: bool


@dataclass(frozen=True)
class Experiment:
    """A validated experiment file."""

    path: Path
    name: str
    datasets: tuple[DatasetEntry, ...]
    methods: tuple[str, ...]
    seeds: tuple[int, ...]
    base_config: Mapping[str, Any]
    grid: Mapping[str, tuple[Any, ...]]
    plots: bool
    text: str
    #: datasets replaced by their ``fallback:`` (a file they name is missing): (name, fallback name, why)
    substituted: tuple[tuple[str, str, str], ...] = ()

    @property
    def grid_keys(self) -> tuple[str, ...]:
        return tuple(self.grid)

    def grid_points(self) -> list[dict[str, Any]]:
        """The cartesian product of the grid, in file order (one empty point without a grid)."""
        keys = list(self.grid)
        return [dict(zip(keys, values, strict=True)) for values in itertools.product(*self.grid.values())]


# ----------------------------------------------------------------------------------------------- reading
def _digest(obj: Any, n: int = 10) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()[:n]


def _where(path: Path, loc: tuple) -> str:
    parts = []
    for p in loc:
        parts.append(f"[{p}]" if isinstance(p, int) else (("." if parts else "") + str(p)))
    return f"{path}: {''.join(parts)}" if parts else str(path)


def _resolve(base: Path, value: str) -> str:
    p = Path(expand(value))
    return str(p if p.is_absolute() else (base / p).resolve())


def _substitute(value: Any, seed: int) -> Any:
    """``"{seed}"`` → the seed (an int when it is the whole value), recursively. An unquoted ``{seed}`` in a
    YAML flow mapping is read as the mapping ``{"seed": None}``; it is taken for the token too."""
    if value == {"seed": None}:
        return seed
    if isinstance(value, str):
        return seed if value == SEED_TOKEN else value.replace(SEED_TOKEN, str(seed))
    if isinstance(value, dict):
        return {k: _substitute(v, seed) for k, v in value.items()}
    if isinstance(value, list):
        return [_substitute(v, seed) for v in value]
    return value


def _model_of(annotation: Any) -> type[BaseModel] | None:
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return annotation
    for arg in typing.get_args(annotation):
        m = _model_of(arg)
        if m is not None:
            return m
    return None


def check_dotted_key(key: str, model: type[BaseModel] | None = None) -> None:
    """Raise ``ValueError`` naming the first part of ``key`` that is no field of the configuration models."""
    from ..config import RunConfig

    model = model or RunConfig
    parts = key.split(".")
    for depth, part in enumerate(parts):
        section = ".".join(parts[:depth]) or "the configuration"
        if part not in model.model_fields:
            raise ValueError(f"{section!s} has no field {part!r}; expected one of: {', '.join(model.model_fields)}")
        sub = _model_of(model.model_fields[part].annotation)
        if depth == len(parts) - 1:
            if sub is not None:
                raise ValueError(f"{key!r} is a section; expected one of its fields: {', '.join(sub.model_fields)}")
            return
        if sub is None:
            raise ValueError(f"{'.'.join(parts[: depth + 1])!r} is a value, not a section")
        model = sub


def read_experiment_file(path: Path) -> tuple[Any, str]:
    """The parsed YAML of an experiment file and its text (errors name the file and the line)."""
    import yaml

    path = Path(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise ConfigError(f"{path}: experiment file not found") from None
    except IsADirectoryError:
        raise ConfigError(f"{path}: expected an experiment YAML file, got a directory") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" line {mark.line + 1}:" if mark is not None else ""
        raise ConfigError(f"{path}:{where} is not valid YAML ({getattr(exc, 'problem', exc)})") from None
    return data, text


def _missing_file(entry: DatasetEntry, base_dir: Path) -> str | None:
    """The first file ``entry`` names that does not exist (as ``"<element>: <path> does not exist"``), else None.
    A ``{seed}`` in a name is not checked here (``dataset_spec`` checks it per seed)."""
    for element, value in entry.named_files():
        if SEED_TOKEN in value:
            continue
        resolved = _resolve(base_dir, value)
        if not Path(resolved).exists():
            return f"{element}: {resolved} does not exist"
    return None


def load_experiment(path: Path) -> Experiment:
    """Read and validate an experiment file; every error names the file and the element at fault."""
    data, text = read_experiment_file(path)
    return build_experiment(data, Path(path), text)


def build_experiment(data: Any, path: Path, text: str) -> Experiment:
    """Validate an experiment read from ``path`` (``data``: its parsed YAML, possibly edited; ``text``: what is
    written to ``DIR/experiment.yaml``). Relative paths are relative to ``path``'s directory."""
    from ..config import read_yaml
    from ..methods import METHODS

    path = Path(path)
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a YAML mapping (name, datasets, methods, seeds, config, grid)")
    # top-level keys "x-…" hold blocks for YAML anchors (as in compose files); they are not part of the experiment
    data = {k: v for k, v in data.items() if not (isinstance(k, str) and k.startswith("x-"))}
    try:
        exp = ExperimentFile.model_validate(data)
    except ValidationError as exc:
        err = exc.errors()[0]
        loc = tuple(err["loc"])
        if err["type"] == "extra_forbidden":
            raise ConfigError(f"{_where(path, loc)}: unknown key in the experiment file") from None
        raise ConfigError(f"{_where(path, loc)}: {err['msg']}") from None
    base_dir = path.resolve().parent

    def check_methods(methods: list[str], where: str) -> None:
        for m in methods:
            if m != "all" and m not in METHODS:
                raise ConfigError(f"{where}: unknown method {m!r}; expected 'all' or some of: {', '.join(METHODS)}")

    check_methods(exp.methods, f"{path}: methods")

    base_config: dict[str, Any] = {}
    if exp.config is not None:
        cfg_path = Path(_resolve(base_dir, exp.config))
        if not cfg_path.is_file():
            raise ConfigError(f"{path}: config: {cfg_path} not found")
        base_config = read_yaml(cfg_path)

    # a dataset whose files are missing is replaced by its fallback (said in Experiment.substituted)
    entries: list[DatasetEntry] = []
    substituted: list[tuple[str, str, str]] = []
    for k, d in enumerate(exp.datasets):
        if d.fallback is not None:
            if d.fallback.fallback is not None:
                raise ConfigError(f"{path}: datasets[{k}] ({d.name}).fallback: a fallback cannot have a fallback")
            why = _missing_file(d, base_dir)
            if why is not None:
                substituted.append((d.name, d.fallback.name, why))
                d = d.fallback
        entries.append(d)
    exp.datasets = entries
    names = [d.name for d in exp.datasets]
    for k, d in enumerate(exp.datasets):
        where = f"{path}: datasets[{k}] ({d.name})"
        if d.methods is not None:
            check_methods(d.methods, f"{where}: methods")
        if names.count(d.name) > 1:
            raise ConfigError(f"{where}: dataset name {d.name!r} is used twice; names must be unique")
        try:
            d.source()
        except ValueError as exc:
            raise ConfigError(f"{where}: {exc}") from None

    for key in exp.grid:
        if key in RESERVED_GRID_KEYS:
            raise ConfigError(f"{path}: grid: {key!r} cannot be a grid key ({RESERVED_GRID_KEYS[key]})")
        try:
            check_dotted_key(key)
        except ValueError as exc:
            raise ConfigError(f"{path}: grid: unknown key {key!r}: {exc}") from None

    experiment = Experiment(
        path=path.resolve(),
        name=exp.name,
        datasets=tuple(exp.datasets),
        methods=tuple(exp.methods),
        seeds=tuple(exp.seeds),
        base_config=base_config,
        grid={k: tuple(v) for k, v in exp.grid.items()},
        plots=exp.plots,
        text=text,
        substituted=tuple(substituted),
    )
    # every dataset resolvable for every seed, every grid value accepted by the configuration models
    for k, entry in enumerate(experiment.datasets):
        for seed in experiment.seeds:
            spec = dataset_spec(experiment, k, seed)
            _config_for(experiment, entry, spec, seed, {}, where=f"{path}: datasets[{k}] ({entry.name})")
    entry0 = experiment.datasets[0]
    spec0 = dataset_spec(experiment, 0, experiment.seeds[0])
    for key, values in experiment.grid.items():
        for v in values:
            _config_for(experiment, entry0, spec0, experiment.seeds[0], {key: v}, where=f"{path}: grid: {key}={v!r}")
    return experiment


# ------------------------------------------------------------------------------------------ datasets / runs
def _simulation_config(params: Mapping[str, Any], where: str):
    """The SimulationConfig of a ``simulate:`` block (seed substituted), validated."""
    from ..config import _deep_merge, set_dotted
    from ..config.simulation import build_simulation_config, load_simulation_config

    params = dict(params)
    procedural = params.pop("procedural", None)
    config_file = params.pop("config", None)
    data: dict[str, Any] = {}
    for k, v in params.items():
        dotted = SIMULATE_OPTIONS.get(k, k)
        if k == "anchor":
            set_dotted(data, "city.anchor_lat", v[0])
            set_dotted(data, "city.anchor_lon", v[1])
            continue
        set_dotted(data, dotted, v)
    base = load_simulation_config(Path(config_file)).model_dump() if config_file else {}
    cfg = build_simulation_config(_deep_merge(base, data), where)
    if procedural and cfg.map_path is not None:
        raise ConfigError(f"{where}: give either 'map' or 'procedural: true', not both")
    return cfg


def _indoor_config(params: Mapping[str, Any], where: str):
    """The IndoorSimConfig of a ``simulate_indoor:`` block (its field names; ``malfunction`` as the
    ``simulate-indoor`` option) and the keyword arguments that make it, validated."""
    from ..simulation.indoor import IndoorSimConfig

    known = {f.name for f in dataclasses.fields(IndoorSimConfig)}
    kwargs: dict[str, Any] = {}
    for k, v in params.items():
        if k == "malfunction":
            k, v = "malfunction_location", (None if str(v).lower() == "none" else v)
        if k not in known:
            raise ConfigError(f"{where}: unknown key {k!r}; expected some of: {', '.join(sorted(known))}")
        kwargs[k] = tuple(v) if k == "locations" else v
    try:
        return IndoorSimConfig(**kwargs), kwargs
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{where}: {exc}") from None


def dataset_spec(experiment: Experiment, index: int, seed: int) -> DatasetSpec:
    """Dataset ``index`` of the experiment for ``seed`` (``{seed}`` substituted), validated."""
    entry = experiment.datasets[index]
    where = f"{experiment.path}: datasets[{index}] ({entry.name})"
    base_dir = experiment.path.parent
    kind = entry.source()
    if kind == "path":
        path = _resolve(base_dir, str(_substitute(entry.path, seed)))
        if not Path(path).exists():
            raise ConfigError(f"{where}: path: {path} does not exist")
        from ..datasets import detect
        from ..errors import DatasetError

        try:
            detect(Path(path))  # the format is known from the contents (cheap: a few header lines)
        except DatasetError as exc:
            raise ConfigError(f"{where}: path: {exc}") from None
        return DatasetSpec(entry.name, kind, path, None, _digest([kind, path]))
    block = _substitute(dict(getattr(entry, kind)), seed)
    for key in ("map", "config"):
        if isinstance(block.get(key), str):
            block[key] = _resolve(base_dir, block[key])
            if not Path(block[key]).exists():
                raise ConfigError(f"{where}: {kind}.{key}: {block[key]} does not exist")
    if kind == "simulate":
        params = _simulation_config(block, f"{where}: simulate").model_dump(mode="json")
    else:
        cfg, params = _indoor_config(block, f"{where}: simulate_indoor")
        return DatasetSpec(entry.name, kind, None, params, _digest([kind, dataclasses.asdict(cfg)]))
    return DatasetSpec(entry.name, kind, None, params, _digest([kind, params]))


def _config_for(
    experiment: Experiment, entry: DatasetEntry, spec: DatasetSpec, seed: int, point: Mapping[str, Any], *, where: str
) -> tuple[dict[str, Any], dict[str, Any]]:
    """The run's configuration mapping: base config ← the dataset's options ← the grid point ← the seed;
    validated against the configuration models (the error names ``where``), and its resolved form (every
    default written out: what the run id digests)."""
    from ..config import _deep_merge, build_config, read_yaml, set_dotted

    data = copy.deepcopy(dict(experiment.base_config))
    base_dir = experiment.path.parent
    if entry.config is not None:
        cfg_path = Path(_resolve(base_dir, entry.config))
        if not cfg_path.is_file():
            raise ConfigError(f"{where}: config: {cfg_path} not found")
        data = _deep_merge(data, read_yaml(cfg_path))
    over: dict[str, Any] = {
        "map.path": entry.map,
        "prior.path": entry.priors,
    }
    for key in ("map.path", "prior.path"):
        if over[key] is not None:
            over[key] = _resolve(base_dir, str(_substitute(over[key], seed)))
            if not Path(over[key]).exists():
                raise ConfigError(f"{where}: {'map' if key == 'map.path' else 'priors'}: {over[key]} does not exist")
    over.update({
        "map.pos_bound_m": entry.map_pos_bound,
        "map.angle_bound_deg": entry.map_angle_bound,
        "sensor.profile": entry.sensor,
        "frames": entry.frames,
    })
    if entry.odometry_bounds is not None:
        try:
            frac, m, deg = (float(v) for v in entry.odometry_bounds.split(","))
        except ValueError:
            raise ConfigError(f"{where}: odometry_bounds: expected FRAC,M,DEG, got {entry.odometry_bounds!r}") from None
        over.update({"odometry.trans_bound_frac": frac, "odometry.trans_bound_m": m, "odometry.yaw_bound_deg": deg})
    for k, v in over.items():
        if v is not None:
            set_dotted(data, k, v)
    for k, v in point.items():
        set_dotted(data, k, v)
    data["seed"] = int(seed)
    data.pop("methods", None)
    resolved = build_config(copy.deepcopy(data), where).model_dump(mode="json")
    return data, resolved


def run_id(dataset: str, seed: int, grid_index: int | None, identity: Any) -> str:
    """``<dataset>-seed<S>[-g<K>]-<digest>``: readable, and the digest of everything that makes the run
    (dataset spec, seed, grid point, methods, configuration) so that a changed experiment never reuses a run."""
    g = "" if grid_index is None else f"-g{grid_index}"
    return f"{dataset}-seed{seed}{g}-{_digest(identity)}"


def plan_runs(experiment: Experiment) -> list[RunSpec]:
    """Every run of the experiment, in a fixed order: datasets (file order) × seeds × grid points."""
    runs: list[RunSpec] = []
    points = experiment.grid_points()
    for k, entry in enumerate(experiment.datasets):
        for seed in experiment.seeds:
            spec = dataset_spec(experiment, k, seed)
            for g, point in enumerate(points):
                where = f"{experiment.path}: datasets[{k}] ({entry.name}), seed {seed}, grid point {point}"
                cfg, resolved = _config_for(experiment, entry, spec, seed, point, where=where)
                methods = tuple(entry.methods) if entry.methods is not None else experiment.methods
                # the resolved configuration (every default written out): a changed default is a changed run
                identity = [spec.digest, seed, point, list(methods), resolved]
                rid = run_id(entry.name, seed, g if experiment.grid else None, identity)
                runs.append(RunSpec(rid, spec, seed, point, methods, cfg, experiment.plots))
    return runs
