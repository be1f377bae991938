"""The plan of ``hybridloc reproduce``: the experiment files ``configs/experiments/reproduce.yaml`` (``make
reproduce``) and ``reproduce_short.yaml`` (``--short``, CI) read, the command's options applied, and the
scenarios the summary reports on.

The plan is data: the datasets (simulated drives over the real maps, with the procedural city as each one's
``fallback:`` when its map is missing), methods, seeds and configurations are in the experiment file, which the
sweep engine (:mod:`.sweep`) runs. This module only

* reads the file and applies ``--data`` (``${HYBRIDLOC_DATA}``), ``--frames``, ``--seeds`` / ``--seed`` and
  ``--scenarios`` to it (:func:`plan`), and
* groups its datasets into the scenarios of the summary: a dataset named ``<scenario>`` or
  ``<scenario>.<run>`` is run ``main`` (outdoor) / ``all`` (indoor) or ``<run>`` of that scenario; the paper
  table a scenario mirrors and the notes on how its setting differs from the paper's are here
  (:data:`SCENARIOS`).

Nothing runs and nothing is written here (:mod:`.reproduce` runs the plan, :mod:`.reproduce_report` writes the
summary).
"""

from __future__ import annotations

import copy
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from ..errors import ConfigError
from ..paths import configs_dir
from .sweep_plan import Experiment, build_experiment, read_experiment_file

EXPERIMENTS_DIR = configs_dir() / "experiments"  # packaged: an installed wheel reproduces too
FULL_EXPERIMENT = "reproduce.yaml"
SHORT_EXPERIMENT = "reproduce_short.yaml"
DATA_TOKEN = "${HYBRIDLOC_DATA}"
DEFAULT_SEEDS = 3

_KARLSRUHE_MAP = (
    "Karlsruhe-Daxlanden CityGML LoD2 (`citygml_karlsruhe_g3m/lindenallee_kranichweg_v1.gml`, CityGML 1.0, "
    "EPSG:31467, 95 buildings on ≈ 250 × 260 m, real official LoD2)"
)
_PROCEDURAL_MAP = "procedural city (`simulate --procedural`: 4 × 4 blocks of varied footprints, seeded)"


def _karlsruhe_notes(error: str) -> tuple[str, ...]:
    return (
        "The drive is simulated over the real Karlsruhe-Daxlanden footprints (exact truth; a Cepton Vista with "
        "its ±30° field of view); the paper's T_1 is a real drive in Hanover with the authors' maps.",
        f"The published map is the true map perturbed by our `{error}` error model inside the stated bounds "
        "(docs/simulation.md), not a second real map of the area.",
    )


def _procedural_notes(error: str) -> tuple[str, ...]:
    return (
        "No real map was found (see 'Left out'), so the drive and its map are procedural; the paper's data are "
        "real drives (T_1 in Hanover, KITTI 0027).",
        f"The published map is the true map perturbed by our `{error}` error model inside the stated bounds.",
    )


_ODOMETRY_NOTE = (
    "Odometry is dead-reckoned with per-step errors within 2 % + 2 cm and 0.1° (drawn at ≤ 80 % of the bounds, "
    "correlated over frames) for every method alike: MCL, the EKF, AMCL / IAMCL and `hybrid-track` see the same "
    "noisy increments; `hybrid-track` carries its sets under exactly these declared bounds."
)


@dataclass(frozen=True)
class ScenarioInfo:
    """What the summary says about a scenario besides its numbers."""

    kind: str  # outdoor | indoor
    table: str | None  # interval paper Table I / II / III (outdoor)
    map_label: str
    notes: tuple[str, ...]


SCENARIOS: dict[str, ScenarioInfo] = {
    "karlsruhe_lod2": ScenarioInfo("outdoor", "I", _KARLSRUHE_MAP, _karlsruhe_notes("lod2")),
    "karlsruhe_osm": ScenarioInfo("outdoor", "II", _KARLSRUHE_MAP, _karlsruhe_notes("osm")),
    "kaiserslautern_kitti_osm": ScenarioInfo(
        "outdoor",
        "III",
        "Kaiserslautern city-centre OpenStreetMap (`osm_kaiserslautern/kaiserslautern_cc.osm.gz`, 2013, 1 961 "
        "buildings on ≈ 1.2 × 1.1 km)",
        (
            "The paper's Table III is KITTI 2011_10_03_drive_0027 with OSM. Our data has no OSM (or CityGML) of the "
            "KITTI 0027 area and only 10 of its scans, so the setting — HDL-64, OSM, ± 2.5 m / ± 6° — is reproduced "
            "with a simulated HDL-64 drive over real OSM footprints of Kaiserslautern instead.",
            "The published map is the true OSM map perturbed by our `kitti-osm` error model inside the stated "
            "bounds; the real KITTI-vs-OSM inconsistencies the paper describes are not modelled beyond that.",
        ),
    ),
    "procedural_lod2": ScenarioInfo("outdoor", "I", _PROCEDURAL_MAP, _procedural_notes("lod2")),
    "procedural_osm": ScenarioInfo("outdoor", "II", _PROCEDURAL_MAP, _procedural_notes("osm")),
    "procedural_kitti_osm": ScenarioInfo("outdoor", "III", _PROCEDURAL_MAP, _procedural_notes("kitti-osm")),
    "indoor_ubot_lab": ScenarioInfo(
        "indoor",
        None,
        "occupancy grid of our floor plan",
        (
            "Simulated: our reconstruction of the lab of the fusion paper's Fig. 6 (`ubot-lab`), encoders + IMU, an "
            "RPLIDAR, an RGB-D camera rendering the QR codes, exact truth; the paper's numbers are from the real "
            "robot Ubot with grid-marker ground truth.",
            "Fig. 10's MAE is over the five poses the robot returned after its round trips; ours is over every frame "
            "at the location (rotation, round trips, pauses), as `hybridloc eval` computes it.",
        ),
    ),
}

#: the indoor runs: run key → (what it reproduces, the sensors the EKF uses)
INDOOR_RUNS: dict[str, tuple[str, str]] = {
    "all": ("full system (Fig. 10, Table 2)", "IMU+Enc+RGB-D+LiDAR"),
    "imu_enc": ("Fig. 13 configuration 1", "IMU+Enc"),
    "rgbd": ("Fig. 13 configuration 2", "IMU+Enc+RGB-D"),
    "lidar": ("Fig. 13 configuration 3", "IMU+Enc+LiDAR"),
}


@dataclass(frozen=True)
class RunEntry:
    """One run of a scenario: the experiment's dataset that makes it, its configuration and what it shows."""

    key: str  # main (outdoor), all / imu_enc / rgbd / lidar (indoor)
    dataset: str  # the experiment's dataset name
    config: str  # the configuration file's name (configs/)
    label: str
    sensors: str = ""


@dataclass(frozen=True)
class Scenario:
    """A scenario of the summary: one simulated setting and the runs over it."""

    name: str
    kind: str  # outdoor | indoor
    table: str | None
    runs: tuple[RunEntry, ...]
    map_label: str
    notes: tuple[str, ...]
    # outdoor: the simulator's settings
    map_error: str | None = None
    sensor: str | None = None
    map_file: Path | None = None
    map_crs: str | None = None
    frames: int | None = None
    # indoor: the protocol
    locations: tuple[str, ...] = ()
    repeats: int | None = None

    @property
    def config(self) -> str:
        return self.runs[0].config


@dataclass(frozen=True)
class ReproducePlan:
    """What :func:`~hybridloc_cli.evaluation.reproduce.reproduce` runs: the experiment (validated, options
    applied), the scenarios in summary order and everything left out, with the reason."""

    experiment: Experiment
    scenarios: tuple[Scenario, ...]
    skipped: tuple[tuple[str, str], ...]
    data_root: Path | None
    data_note: str
    short: bool
    seeds: tuple[int, ...]
    frames: int | None
    experiment_file: Path = field(default=Path())


def resolve_data_root(data: str | Path | None = None) -> tuple[Path | None, str]:
    """The data root: ``data``, else :func:`hybridloc_cli.paths.data_root` (``$HYBRIDLOC_DATA``, else
    ``../shared/data`` next to the repository or the current directory).

    Returns (path or None when absent, a sentence saying where it came from).
    """
    from ..paths import data_root, describe_data_root

    if data is not None:
        p = Path(data)
        if not p.is_dir():
            raise ConfigError(f"--data {data}: not a directory")
        return p.resolve(), f"`{p.resolve()}` (--data)"
    root = data_root()
    env = os.environ.get("HYBRIDLOC_DATA")
    if root is not None:
        return root, f"`{root}` ($HYBRIDLOC_DATA)" if env else f"`{root}` (default data root)"
    return None, f"no data: {describe_data_root()}"


def scenario_of(dataset: str) -> tuple[str, str | None]:
    """``"indoor_ubot_lab.rgbd"`` → ``("indoor_ubot_lab", "rgbd")``; ``"karlsruhe_lod2"`` → (name, None)."""
    name, _, run = dataset.partition(".")
    return name, run or None


def _substitute_data(value: Any, root: Path) -> Any:
    if isinstance(value, str):
        return value.replace(DATA_TOKEN, str(root))
    if isinstance(value, dict):
        return {k: _substitute_data(v, root) for k, v in value.items()}
    if isinstance(value, list):
        return [_substitute_data(v, root) for v in value]
    return value


def _entries_with_fallbacks(data: Mapping[str, Any]) -> list[dict[str, Any]]:
    out = []
    for d in data.get("datasets") or []:
        if isinstance(d, dict):
            out.append(d)
            if isinstance(d.get("fallback"), dict):
                out.append(d["fallback"])
    return out


def _scenarios(exp: Experiment) -> list[Scenario]:
    """The experiment's datasets grouped into scenarios (file order of each scenario's first dataset)."""
    groups: dict[str, list] = {}
    for entry in exp.datasets:
        name, _ = scenario_of(entry.name)
        groups.setdefault(name, []).append(entry)
    out = []
    for name, entries in groups.items():
        info = SCENARIOS.get(name)
        if info is None:
            raise ConfigError(
                f"{exp.path}: datasets: {name!r} is no scenario of the reproduction; expected names "
                f"<scenario>[.<run>] with a scenario among: {', '.join(SCENARIOS)}"
            )
        runs = []
        for e in entries:
            _, run = scenario_of(e.name)
            key = run or ("main" if info.kind == "outdoor" else "all")
            label, sensors = INDOOR_RUNS.get(key, (f"Table {info.table}", "")) if info.kind == "indoor" else (
                f"Table {info.table}", "")
            runs.append(RunEntry(key, e.name, Path(e.config).name if e.config else "", label, sensors))
        first = entries[0]
        if info.kind == "outdoor":
            sim = dict(first.simulate or {})
            map_value = sim.get("map")
            out.append(Scenario(
                name, "outdoor", info.table, tuple(runs), info.map_label, (*info.notes, _ODOMETRY_NOTE)
                if (sim.get("odometry.bounds") is not None) else info.notes,
                map_error=sim.get("map_error"), sensor=sim.get("sensor"),
                map_file=Path(map_value) if isinstance(map_value, str) else None, map_crs=sim.get("map_crs"),
                frames=int(sim["frames"]) if sim.get("frames") is not None else None,
            ))
        else:
            sim = dict(first.simulate_indoor or {})
            out.append(Scenario(
                name, "indoor", None, tuple(runs), info.map_label, info.notes,
                locations=tuple(sim.get("locations") or ()), repeats=sim.get("repeats"),
            ))
    return out


def experiment_variant(
    dest: str | Path,
    *,
    short: bool = False,
    methods: Sequence[str] | None = None,
    plots: bool | None = None,
    dataset_options: Mapping[str, Mapping[str, Any]] | None = None,
) -> Path:
    """Write a copy of the reproduction's experiment file to ``dest`` with other ``methods`` / ``plots`` and, per
    dataset name (fallbacks included), entries of ``dataset_options`` merged in; its configuration paths are made
    absolute, so that it may lie anywhere. For checks and tests that need a cheaper reproduction
    (``plan(..., experiment_file=dest)``)."""
    source = EXPERIMENTS_DIR / (SHORT_EXPERIMENT if short else FULL_EXPERIMENT)
    data, _ = read_experiment_file(source)
    data = {k: v for k, v in data.items() if not (isinstance(k, str) and k.startswith("x-"))}
    if methods is not None:
        data["methods"] = list(methods)
    if plots is not None:
        data["plots"] = bool(plots)
    for entry in _entries_with_fallbacks(data):
        if isinstance(entry.get("config"), str):
            entry["config"] = str((source.parent / entry["config"]).resolve())
        entry.update((dataset_options or {}).get(entry.get("name"), {}))
    dest = Path(dest)
    dest.parent.mkdir(parents=True, exist_ok=True)
    dest.write_text(f"# {source} with other settings (experiment_variant)\n" + yaml.safe_dump(data, sort_keys=False))
    return dest


def plan(
    data_root: Path | None,
    *,
    short: bool = False,
    scenarios: Sequence[str] | None = None,
    frames: int | None = None,
    seeds: int | None = None,
    first_seed: int = 0,
    experiment_file: str | Path | None = None,
    data_note: str = "",
) -> ReproducePlan:
    """The reproduction's experiment with the options applied, and its scenarios.

    Parameters
    ----------
    data_root : replaces ``${HYBRIDLOC_DATA}`` in the file's paths (None: left to the environment, as in
        ``hybridloc sweep``); a map missing there makes its dataset's ``fallback:`` stand in.
    short : read ``reproduce_short.yaml`` instead of ``reproduce.yaml`` (``experiment_file`` overrides both).
    scenarios : keep only these scenarios (names after the fallbacks); the others are listed as not selected.
    frames : frames of every outdoor drive (default: the file's).
    seeds, first_seed : the seeds ``first_seed … first_seed + seeds − 1`` (default: the file's seeds).
    """
    path = Path(experiment_file) if experiment_file is not None else (
        EXPERIMENTS_DIR / (SHORT_EXPERIMENT if short else FULL_EXPERIMENT))
    raw, _ = read_experiment_file(path)
    if not isinstance(raw, dict):
        raise ConfigError(f"{path}: expected a YAML mapping (name, datasets, methods, seeds, …)")
    data = copy.deepcopy(raw)
    data = {k: v for k, v in data.items() if not (isinstance(k, str) and k.startswith("x-"))}
    if data_root is not None:
        data = _substitute_data(data, data_root)
    if frames is not None:
        if frames < 1:
            raise ConfigError(f"--frames {frames}: expected at least 1")
        for entry in _entries_with_fallbacks(data):
            if isinstance(entry.get("simulate"), dict):
                entry["simulate"]["frames"] = int(frames)
    if seeds is not None:
        if seeds < 1:
            raise ConfigError(f"--seeds {seeds}: expected at least 1")
        data["seeds"] = list(range(int(first_seed), int(first_seed) + int(seeds)))
    elif first_seed:
        data["seeds"] = [int(first_seed) + s for s in range(len(data.get("seeds") or [0]))]

    def build(d: Mapping[str, Any]) -> Experiment:
        text = f"# {path} as run by `hybridloc reproduce` (its options applied)\n" + yaml.safe_dump(
            dict(d), sort_keys=False, allow_unicode=True)
        return build_experiment(copy.deepcopy(dict(d)), path, text)

    exp = build(data)
    skipped: list[tuple[str, str]] = []
    for name, fallback, why in exp.substituted:
        if data_root is None and DATA_TOKEN in why:  # "${HYBRIDLOC_DATA}" unresolved: say why, not a bogus path
            why = f"{why.split(':')[0]}: the data root was not found ({data_note or 'no data root'})"
        info = SCENARIOS.get(scenario_of(name)[0])
        what = f"{name} (Table {info.table})" if info and info.table else name
        skipped.append((what, f"{why}: `{fallback}` stands in"))
    if short:
        full_raw, _ = read_experiment_file(EXPERIMENTS_DIR / FULL_EXPERIMENT)
        short_names = {d.get("name") for d in _entries_with_fallbacks(data)}
        for d in (full_raw or {}).get("datasets") or []:
            if isinstance(d, dict) and d.get("name") not in short_names:
                info = SCENARIOS.get(scenario_of(str(d.get("name")))[0])
                table = f" (Table {info.table})" if info and info.table else ""
                skipped.append(
                    (f"{d.get('name')}{table}", f"--short: not in {SHORT_EXPERIMENT} (one map-error model per map)")
                )
    chosen = _scenarios(exp)
    if scenarios is not None:
        names = [s.name for s in chosen]
        unknown = [n for n in scenarios if n not in names]
        if unknown:
            raise ConfigError(
                f"--scenarios: unknown or unavailable scenario(s) {', '.join(unknown)}; "
                f"expected some of: {', '.join(sorted(names))}"
            )
        skipped += [(s.name, "not selected (--scenarios)") for s in chosen if s.name not in scenarios]
        keep = {s.name for s in chosen if s.name in scenarios}
        # the raw entries of the kept scenarios (exp.datasets are the raw entries, fallbacks applied, in order)
        data["datasets"] = [
            raw_d for raw_d, d in zip(data["datasets"], exp.datasets, strict=True) if scenario_of(d.name)[0] in keep
        ]
        exp = build(data)
        chosen = [s for s in chosen if s.name in keep]
    # the summary's order: the interval paper's tables, then the fusion paper's experiment
    chosen.sort(key=lambda s: (s.kind != "outdoor", s.table or ""))
    outdoor_frames = [s.frames for s in chosen if s.kind == "outdoor" and s.frames is not None]
    return ReproducePlan(
        experiment=exp,
        scenarios=tuple(chosen),
        skipped=tuple(skipped),
        data_root=data_root,
        data_note=data_note,
        short=short,
        seeds=exp.seeds,
        frames=outdoor_frames[0] if outdoor_frames else frames,
        experiment_file=path,
    )


__all__ = [
    "SCENARIOS",
    "INDOOR_RUNS",
    "Scenario",
    "RunEntry",
    "ReproducePlan",
    "resolve_data_root",
    "scenario_of",
    "experiment_variant",
    "plan",
]
