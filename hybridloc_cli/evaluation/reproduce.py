"""``hybridloc reproduce``: the papers' experiments on a fresh machine, and ``summary.md`` beside the papers.

For each benchmark scenario :func:`reproduce` simulates the data into ``DIR/<scenario>/data``, runs every
applicable method with the scenario's configuration (``configs/paper_*.yaml``, ``configs/indoor_*.yaml``) into
``DIR/<scenario>/results*``, evaluates them there (``metrics.json``, ``report.md``, ``plots/``) and
finally writes ``DIR/summary.md`` (and ``DIR/summary.json``): per scenario its setting, our numbers in the
layout of the interval paper's Tables I–III beside the paper's (quoted), and for the indoor experiment the
fusion paper's Table 2, Fig. 10 and Fig. 13 settings with our numbers.

Scenarios (:func:`plan`)
------------------------
With the real data (``--data``, else ``$HYBRIDLOC_DATA``, else ``../shared/data`` next to the repository):

* ``karlsruhe_lod2`` — Table I's setting: the Karlsruhe-Daxlanden CityGML LoD2 block (EPSG:31467), map error
  ``lod2`` (± 0.9 m, ± 3.5°), a simulated Cepton Vista (the sensor of the paper's own drive T_1);
* ``karlsruhe_osm`` — Table II's setting: the same map and drive, map error ``osm`` (± 1.8 m, ± 4.5°);
* ``kaiserslautern_kitti_osm`` — Table III's setting: OSM footprints of Kaiserslautern city centre, map error
  ``kitti-osm`` (± 2.5 m, ± 6°), a simulated HDL-64 (KITTI's LiDAR). The paper used KITTI 0027 with OSM;
  no OSM of that area is in the data (and only 10 of its scans), so this is a stand-in.

Without the data the three settings run on the procedural city (``procedural_lod2``, ``procedural_osm``,
``procedural_kitti_osm``). The indoor experiment (``indoor_ubot_lab``: ``simulate-indoor --scenario
ubot-lab``, methods ekf / amcl / iamcl, plus the EKF sensor ablations of Fig. 13) runs when its pieces are
installed; what is left out, and why, is written in the summary. Every scenario's drive uses the same seed,
so the two Karlsruhe scenarios are one drive evaluated with two maps, as T_1 is in Tables I and II.

Resuming
--------
Each scenario directory holds ``reproduce.json``: the scenario's settings and whether it finished. A re-run
with the same settings skips finished scenarios, keeps a finished simulation, continues an interrupted run
(the runner's ``--resume``) and re-evaluates. Other settings (e.g. another ``--frames``) recompute the
scenario from scratch. A scenario directory without ``reproduce.json`` is never deleted: that is an error.

Library use::

    from hybridloc_cli.evaluation.reproduce import reproduce
    result = reproduce("results/paper", frames=300)
    print(result.summary_md.read_text())
"""

from __future__ import annotations

import contextlib
import hashlib
import importlib.util
import json
import logging
import math
import os
import shutil
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import asdict, dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import pandas as pd
import yaml

from .. import __version__
from ..errors import ConfigError, HybridlocError
from ..paths import configs_dir
from ..results import finished_frames, read_run_json, write_json
from .metrics import Metrics, evaluate, order_methods
from .tables import INTERVAL_ROWS, MISSING, display_name, format_value, render_dataframe

log = logging.getLogger(__name__)

CONFIGS_DIR = configs_dir()  # packaged: an installed wheel reproduces too
STAMP = "reproduce.json"
DEFAULT_FRAMES = 300
SHORT_FRAMES = 20

KARLSRUHE_GML = "citygml_karlsruhe_g3m/lindenallee_kranichweg_v1.gml"
# the file names no srsName: DHDN / 3-degree Gauss-Krüger zone 3 (its PROVENANCE.md)
KARLSRUHE_CRS = "EPSG:31467"
# The city-centre extract: 1 961 buildings on 1.2 × 1.1 km, a building within 20 m of 99-100 % of the frames
# of 300-frame drives (seeds 0-3); the campus extract (kaiserslautern_uni) leaves 6-18 % of them farther.
KAISERSLAUTERN_OSM = "osm_kaiserslautern/kaiserslautern_cc.osm.gz"


# ------------------------------------------------------------------------------------------------------
# The papers' numbers (quotations; text extractions in /work/shared/papers, see its README)
# ------------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class PaperTable:
    """One of the interval paper's Tables I–III, as printed: ``values[method][metric key]`` (keys of
    :data:`~hybridloc_cli.evaluation.tables.INTERVAL_ROWS`; "–" where the paper has a dash)."""

    number: str
    caption: str
    data: str
    map: str
    bounds: str
    sensor: str
    values: Mapping[str, Mapping[str, str]]


def _table(sets: Sequence[str], bounded: Sequence[str], unbounded: Sequence[str], mcl: Sequence[str]) -> dict:
    set_keys = [r.key for r in INTERVAL_ROWS[:4]]
    est_keys = [r.key for r in INTERVAL_ROWS[4:]]
    return {
        "hybrid": {**dict(zip(set_keys, sets, strict=True)), **dict(zip(est_keys, bounded, strict=True))},
        "unbounded": {**dict.fromkeys(set_keys, MISSING), **dict(zip(est_keys, unbounded, strict=True))},
        "mcl": {**dict.fromkeys(set_keys, MISSING), **dict(zip(est_keys, mcl, strict=True))},
    }


#: Interval paper, Tables I–III (§VII), quoted. Rows: encloses, smaller side, larger side, orientation radius;
#: translation RMSE, average orientation error, largest translation error, largest orientation error, outside.
PAPER_TABLES: dict[str, PaperTable] = {
    "I": PaperTable(
        "I",
        "TABLE I: Evaluation of T_1 with LOD2 Map.",
        "the authors' drive T_1 in Hanover",
        "LOD2 map",
        "map ± 0.9 m / ± 3.5°, initial pose ± 5 m / ± 10°",
        "Cepton Vista",
        _table(
            ["99.8 %", "0.91 m", "4.2 m", "1.8°"],
            ["0.237 m", "0.339°", "2.83 m", "2.921°", "0.0 %"],
            ["0.241 m", "0.343°", "2.994 m", "5.935°", "0.725 %"],
            ["0.81 m", "0.75°", "4.67 m", "6.1°", MISSING],
        ),
    ),
    "II": PaperTable(
        "II",
        "TABLE II: Evaluation of T_1 with OSM data.",
        "the authors' drive T_1 in Hanover",
        "OpenStreetMap",
        "map ± 1.8 m / ± 4.5°, initial pose ± 5 m / ± 10°",
        "Cepton Vista",
        _table(
            ["99.8 %", "1.79 m", "5.23 m", "2.39°"],
            ["0.615 m", "0.818°", "5.03 m", "6.54°", "0.0 %"],
            ["0.645 m", "0.843°", "8.137 m", "6.543°", "4.178 %"],
            ["0.85 m", "0.83°", "3.5 m", "3.92°", MISSING],
        ),
    ),
    "III": PaperTable(
        "III",
        "TABLE III: Evaluation of KITTI 0027 with OSM data.",
        "KITTI 2011_10_03_drive_0027 (Karlsruhe)",
        "OpenStreetMap",
        "map ± 2.5 m / ± 6.0°, initial pose ± 5 m / ± 10°",
        "Velodyne HDL-64E",
        _table(
            ["100 %", "1.94 m", "3.48 m", "2.7°"],
            ["1.12 m", "1.149°", "4.4 m", "9.99°", "0.0 %"],
            ["1.3 m", "1.78°", "6.5 m", "81.7°", "11.7 %"],
            ["1.18 m", "1.2°", "3.5 m", "2.4°", MISSING],
        ),
    ),
}

#: Interval paper §VII-A (runtime on an Intel Core i7-9850H laptop, dataset T_1), quoted, seconds.
PAPER_RUNTIME_S = {"hybrid": 0.098, "mcl": 1.3}
PAPER_RUNTIME_TEXT = (
    "The proposed method has an average execution time of 0.098 s. [...] the orientation contraction and "
    "polygon estimation only needs 44 ms while the map line selection with 0.041 s and the iHT with 0.046 s "
    "take "
    "the most time. In contrast to our method, the MCL with 400 particles needs 1.3 s for the same dataset"
)
#: Fusion paper, Table 2 (mean computation time per method), quoted, seconds.
FUSION_TABLE2_S = {"ekf": 0.036, "amcl": 0.112, "iamcl": 2.09}
#: Fusion paper §5.1 on Fig. 10 (the figure's bars are not in the text), quoted.
FUSION_FIG10_TEXT = (
    "Our method exhibits maximum localization errors of 0.052m in the X-axis and 0.105m in the Y-axis, which "
    "are lower than those of AMCL and IAMCL."
)
FUSION_FIG10_MAX_M = {"x": 0.052, "y": 0.105}
#: Fusion paper §5.3 on Fig. 13 (sensor ablation; the figure's bars are not in the text), summarised quotes.
FUSION_FIG13_TEXT = (
    "IMU+Enc, demonstrates increased X and Y errors across all locations [...] the IMU+Enc+RGB-D "
    "configuration "
    "significantly reduces localization errors, it still faces challenges in depth perception [...] the "
    "IMU+Enc+LiDAR setup illustrates improved localization accuracy [...] However, this setup lacks detailed "
    "feature recognition and fails to provide precise measurements at location C."
)
FUSION_SETTING = (
    "real robot Ubot in a lab (Fig. 6: SLAM map refined by hand; QR codes and corners as landmarks); test "
    "locations A–D; at each the robot rotates (ω = 0.3–0.8 rad/s) until it finds a landmark, then round "
    "trips "
    "along +Y (> 1 m and back) and −Y (2 m and back), five times; AMCL / IAMCL: differential-drive motion "
    "model, "
    "likelihood-field laser model, 10 000 particles (Table 1); fusion switch D_ther = 200 mm; sensor "
    "malfunction (depth error, spurious corners) at C (Fig. 11, 12)"
)


# ------------------------------------------------------------------------------------------------------
# Scenarios
# ------------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class OutdoorScenario:
    """A simulated drive in the setting of one of Tables I–III.

    ``map_file``: the true map (None = procedural city); ``config``: the run configuration (``configs/``);
    ``map_error``: the simulator's error model for the published map (bounds from the config's ``map``).
    """

    name: str
    table: str
    config: str
    map_error: str
    sensor: str
    map_file: Path | None
    map_crs: str | None
    map_label: str
    notes: tuple[str, ...] = ()
    kind: str = "outdoor"


@dataclass(frozen=True)
class IndoorRun:
    """One run over the indoor scenario: a configuration, its results directory and what it reproduces."""

    key: str
    config: str
    subdir: str
    label: str
    sensors: str


@dataclass(frozen=True)
class IndoorScenario:
    """The fusion paper's experiment: ``simulate-indoor`` + the full system and its sensor ablations."""

    name: str
    scenario: str
    locations: tuple[str, ...]
    repeats: int
    runs: tuple[IndoorRun, ...]
    notes: tuple[str, ...] = ()
    kind: str = "indoor"


Scenario = OutdoorScenario | IndoorScenario

INDOOR_RUNS = (
    IndoorRun("all", "indoor_all.yaml", "results", "full system (Fig. 10, Table 2)", "IMU+Enc+RGB-D+LiDAR"),
    IndoorRun("imu_enc", "indoor_imu_enc.yaml", "results_imu_enc", "Fig. 13 configuration 1", "IMU+Enc"),
    IndoorRun("rgbd", "indoor_rgbd.yaml", "results_rgbd", "Fig. 13 configuration 2", "IMU+Enc+RGB-D"),
    IndoorRun("lidar", "indoor_lidar.yaml", "results_lidar", "Fig. 13 configuration 3", "IMU+Enc+LiDAR"),
)
INDOOR_METHODS = ("ekf", "amcl", "iamcl")


@dataclass(frozen=True)
class Plan:
    """What :func:`reproduce` will do: the scenarios in order and everything left out, with the reason."""

    scenarios: tuple[Scenario, ...]
    skipped: tuple[tuple[str, str], ...]
    data_root: Path | None
    data_note: str


def resolve_data_root(data: str | Path | None = None) -> tuple[Path | None, str]:
    """The data root: ``data``, else :func:`hybridloc_cli.paths.data_root` (``$HYBRIDLOC_DATA``, else
    ``../shared/data`` next to the repository, else ``/work/shared/data``).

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


def _karlsruhe(name: str, table: str, config: str, error: str, gml: Path) -> OutdoorScenario:
    return OutdoorScenario(
        name,
        table,
        config,
        error,
        "cepton-vista",
        gml,
        KARLSRUHE_CRS,
        "Karlsruhe-Daxlanden CityGML LoD2 (`citygml_karlsruhe_g3m/lindenallee_kranichweg_v1.gml`, CityGML "
        "1.0, "
        "EPSG:31467, 95 buildings on ≈ 250 × 260 m, real official LoD2)",
        (
            "The drive is simulated over the real Karlsruhe-Daxlanden footprints (exact truth; a Cepton "
            "Vista "
            "with its ±30° field of view); the paper's T_1 is a real drive in Hanover with the authors' "
            "maps.",
            f"The published map is the true map perturbed by our `{error}` error model inside the stated "
            "bounds "
            "(docs/simulation.md), not a second real map of the area.",
        ),
    )


def _procedural(name: str, table: str, config: str, error: str, sensor: str) -> OutdoorScenario:
    return OutdoorScenario(
        name,
        table,
        config,
        error,
        sensor,
        None,
        None,
        "procedural city (`simulate --procedural`: 4 × 4 blocks of varied footprints, seeded)",
        (
            "No real map was found (see 'Data'), so the drive and its map are procedural; the paper's data "
            "are "
            "real drives (T_1 in Hanover, KITTI 0027).",
            f"The published map is the true map perturbed by our `{error}` error model inside the stated "
            "bounds.",
        ),
    )


def _indoor_status(configs_dir: Path) -> tuple[tuple[IndoorRun, ...], list[tuple[str, str]], str | None]:
    """(runs available, runs skipped with reasons, reason the whole indoor experiment is skipped or None)."""
    from ..datasets import LOADERS
    from ..methods import METHODS

    missing = [m for m in INDOOR_METHODS if m not in METHODS]
    if importlib.util.find_spec("hybridloc_cli.simulation.indoor") is None:
        return (
            (),
            [],
            "the indoor simulator (hybridloc_cli.simulation.indoor, `simulate-indoor`) is not installed",
        )
    if "indoor" not in LOADERS:
        return (), [], "the indoor scenario loader (datasets LOADERS['indoor']) is not registered"
    if missing:
        return (), [], f"method(s) {', '.join(missing)} are not in METHODS"
    runs, skipped = [], []
    for r in INDOOR_RUNS:
        if (configs_dir / r.config).is_file():
            runs.append(r)
        else:
            skipped.append(
                (f"indoor_ubot_lab: {r.sensors} ({r.label})", f"configs/{r.config} does not exist")
            )
    if not runs or runs[0].key != "all":
        return (), skipped, "configs/indoor_all.yaml (the full system) does not exist"
    return tuple(runs), skipped, None


def plan(
    data_root: Path | None,
    *,
    short: bool = False,
    configs_dir: Path = CONFIGS_DIR,
    scenarios: Sequence[str] | None = None,
    data_note: str = "",
) -> Plan:
    """The scenarios of a reproduction (module docstring) and what is left out, with reasons."""
    skipped: list[tuple[str, str]] = []
    chosen: list[Scenario] = []
    gml = data_root / KARLSRUHE_GML if data_root is not None else None
    osm = data_root / KAISERSLAUTERN_OSM if data_root is not None else None
    have_gml = gml is not None and gml.is_file()
    have_osm = osm is not None and osm.is_file()
    if data_root is not None and not have_gml:
        skipped.append(
            ("Karlsruhe CityGML (Tables I, II)", f"{gml} not found: the procedural city stands in")
        )
    if data_root is not None and not have_osm:
        skipped.append(("Kaiserslautern OSM (Table III)", f"{osm} not found: the procedural city stands in"))
    if have_gml:
        chosen += [
            _karlsruhe("karlsruhe_lod2", "I", "paper_lod2.yaml", "lod2", gml),
            _karlsruhe("karlsruhe_osm", "II", "paper_osm.yaml", "osm", gml),
        ]
    else:
        chosen += [
            _procedural("procedural_lod2", "I", "paper_lod2.yaml", "lod2", "cepton-vista"),
            _procedural("procedural_osm", "II", "paper_osm.yaml", "osm", "cepton-vista"),
        ]
    if have_osm:
        chosen.append(
            OutdoorScenario(
                "kaiserslautern_kitti_osm",
                "III",
                "paper_kitti_osm.yaml",
                "kitti-osm",
                "hdl64",
                osm,
                None,
                "Kaiserslautern city-centre OpenStreetMap (`osm_kaiserslautern/kaiserslautern_cc.osm.gz`, "
                "2013, "
                "1 961 buildings on ≈ 1.2 × 1.1 km)",
                (
                    "The paper's Table III is KITTI 2011_10_03_drive_0027 with OSM. Our data has no OSM (or "
                    "CityGML) of the KITTI 0027 area and only 10 of its scans, so the setting — HDL-64, OSM, "
                    "± 2.5 m / ± 6° — is reproduced with a simulated HDL-64 drive over real OSM footprints "
                    "of "
                    "Kaiserslautern instead.",
                    "The published map is the true OSM map perturbed by our `kitti-osm` error model inside "
                    "the "
                    "stated bounds; the real KITTI-vs-OSM inconsistencies the paper describes are not "
                    "modelled "
                    "beyond that.",
                ),
            )
        )
    else:
        chosen.append(
            _procedural("procedural_kitti_osm", "III", "paper_kitti_osm.yaml", "kitti-osm", "hdl64")
        )
    runs, run_skips, why = _indoor_status(configs_dir)
    locations = ("A", "C") if short else ("A", "B", "C", "D")
    repeats = 1 if short else 5
    if why is not None:
        skipped.append(("indoor_ubot_lab (fusion paper Fig. 10, 13, Table 2)", why))
    else:
        skipped += run_skips
        chosen.append(
            IndoorScenario(
                "indoor_ubot_lab",
                "ubot-lab",
                locations,
                repeats,
                runs,
                (
                    "Simulated: our reconstruction of the lab of the fusion paper's Fig. 6 (`ubot-lab`), "
                    "encoders + IMU, an RPLIDAR, an RGB-D camera rendering the QR codes, exact truth; the "
                    "paper's "
                    "numbers are from the real robot Ubot with grid-marker ground truth.",
                    "Fig. 10's MAE is over the five poses the robot returned after its round trips; ours is "
                    "over "
                    "every frame at the location (rotation, round trips, pauses), as `hybridloc eval` "
                    "computes it.",
                ),
            )
        )
    if short:
        drop = {
            "karlsruhe_osm": "--short: one map-error model per map (the LoD2 drive is kept)",
            "procedural_osm": "--short: one map-error model per map",
            "procedural_kitti_osm": "--short: one map-error model per map",
        }
        for s in list(chosen):
            if s.name in drop:
                chosen.remove(s)
                skipped.append((f"{s.name} (Table {s.table})", drop[s.name]))
    if scenarios is not None:
        names = {s.name for s in chosen}
        unknown = [n for n in scenarios if n not in names]
        if unknown:
            raise ConfigError(
                f"--scenarios: unknown or unavailable scenario(s) {', '.join(unknown)}; "
                f"expected some of: {', '.join(sorted(names))}"
            )
        for s in list(chosen):
            if s.name not in scenarios:
                chosen.remove(s)
                skipped.append((s.name, "not selected (--scenarios)"))
    return Plan(tuple(chosen), tuple(skipped), data_root, data_note)


# ------------------------------------------------------------------------------------------------------
# Running
# ------------------------------------------------------------------------------------------------------
@dataclass
class Outcome:
    """What happened to one scenario in this invocation."""

    name: str
    status: str  # computed | continued | up to date | failed
    seconds: float = 0.0
    message: str = ""
    warnings: int = 0


@dataclass(frozen=True)
class ReproduceResult:
    """What :func:`reproduce` wrote and did."""

    out_dir: Path
    summary_md: Path
    summary_json: Path
    plan: Plan
    outcomes: tuple[Outcome, ...]
    seconds: float

    @property
    def failed(self) -> list[Outcome]:
        return [o for o in self.outcomes if o.status == "failed"]


class ReproduceError(HybridlocError):
    """Some scenario of a reproduction failed (the others were still computed and summarised)."""


class _CountingFileHandler(logging.FileHandler):
    def __init__(self, path: Path) -> None:
        super().__init__(path, mode="a", encoding="utf-8")
        self.count = 0
        self.setLevel(logging.WARNING)
        self.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s"))

    def emit(self, record: logging.LogRecord) -> None:
        self.count += 1
        super().emit(record)


class _OnlyOwnBelowError(logging.Filter):
    """Console filter while a scenario runs: other modules' warnings go to the scenario's log file only."""

    def filter(self, record: logging.LogRecord) -> bool:
        return record.levelno >= logging.ERROR or record.name.startswith(__name__)


@contextlib.contextmanager
def _scenario_log(path: Path, console_warnings: bool) -> Iterator[_CountingFileHandler]:
    """Send WARNINGs of a scenario to ``path`` (counted); hide them from the console unless asked."""
    root = logging.getLogger()
    handler = _CountingFileHandler(path)
    root.addHandler(handler)
    filt = _OnlyOwnBelowError()
    others = [h for h in root.handlers if h is not handler]
    if not console_warnings:
        for h in others:
            h.addFilter(filt)
    try:
        yield handler
    finally:
        root.removeHandler(handler)
        handler.close()
        for h in others:
            h.removeFilter(filt)


def _digest(obj: Any) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()[:16]


def _run_config(config: Path, seed: int, jobs: int):
    """The run configuration of a scenario: the YAML with ``seed`` (and ``jobs``) applied."""
    from ..config import load_config

    if not config.is_file():
        raise ConfigError(f"{config}: configuration of the reproduction not found")
    return load_config(config, {"seed": seed, "jobs": jobs})


def _read_stamp(sc_dir: Path) -> dict[str, Any] | None:
    p = sc_dir / STAMP
    if not p.exists():
        return None
    try:
        data = json.loads(p.read_text())
    except json.JSONDecodeError as exc:
        raise ConfigError(
            f"{p}: not valid JSON ({exc.msg}); remove the scenario directory to recompute"
        ) from None
    if not isinstance(data, dict) or "spec" not in data:
        raise ConfigError(
            f"{p}: expected a JSON object with 'spec'; remove the scenario directory to recompute"
        )
    return data


def _run_state(res: Path) -> str:
    """``absent``, ``partial`` (the runner can resume it) or ``complete`` (every method wrote every frame)."""
    if not (res / "run.json").exists() or not (res / "config.yaml").exists():
        return "absent"
    meta = read_run_json(res)
    a, b = meta.get("frame_range") or [0, meta.get("frames", 0)]
    want = set(range(int(a), int(b)))
    for m in meta.get("methods") or []:
        if not want <= finished_frames(res / m / "estimates.csv"):
            return "partial"
    return "complete" if meta.get("finished") else "partial"


class _Runner:
    """Executes one plan; one instance per :func:`reproduce` call."""

    def __init__(
        self,
        out_dir: Path,
        *,
        frames: int,
        seed: int,
        jobs: int,
        progress: bool,
        echo: Callable[[str], None],
        console_warnings: bool,
        configs_dir: Path,
        methods: Sequence[str] | None,
        plots: bool,
    ) -> None:
        self.out = out_dir
        self.frames = frames
        self.seed = seed
        self.jobs = jobs
        self.progress = progress
        self.echo = echo
        self.console_warnings = console_warnings
        self.configs_dir = configs_dir
        self.methods = list(methods) if methods else None
        self.plots = plots

    # -- specs --------------------------------------------------------------------------------------
    def spec(self, sc: Scenario) -> dict[str, Any]:
        """Everything that changes a scenario's numbers (a different spec recomputes it)."""
        base = {"name": sc.name, "kind": sc.kind, "seed": self.seed, "version": __version__}
        if isinstance(sc, OutdoorScenario):
            cfg = _run_config(self.configs_dir / sc.config, self.seed, 1)
            return {
                **base,
                "map": str(sc.map_file) if sc.map_file else "procedural",
                "map_crs": sc.map_crs,
                "map_error": sc.map_error,
                "sensor": sc.sensor,
                "frames": self.frames,
                "config": sc.config,
                "config_digest": _digest(cfg.model_dump(mode="json")),
                # every other simulator setting (a changed default re-simulates); the keys above are left out
                "simulation_digest": _digest(self._sim_config(sc, cfg).model_dump(
                    mode="json", exclude={"frames", "seed", "sensor", "map_path", "map_crs"})),
                "methods": self.methods or "config",
            }
        from ..simulation.indoor import IndoorSimConfig

        cfgs = {r.key: _run_config(self.configs_dir / r.config, self.seed, 1) for r in sc.runs}
        icfg = IndoorSimConfig(scenario=sc.scenario, seed=self.seed, locations=sc.locations, repeats=sc.repeats)
        return {
            **base,
            "simulation_digest": _digest(asdict(icfg)),
            "scenario": sc.scenario,
            "locations": list(sc.locations),
            "repeats": sc.repeats,
            "runs": {
                k: {"config": r.config, "digest": _digest(cfgs[k].model_dump(mode="json"))}
                for k, r in zip(cfgs, sc.runs, strict=True)
            },
        }

    # -- one scenario -------------------------------------------------------------------------------
    def scenario(self, sc: Scenario, k: int, n: int) -> Outcome:
        sc_dir = self.out / sc.name
        tag = f"[{k}/{n}] {sc.name}"
        spec = self.spec(sc)
        stamp = _read_stamp(sc_dir)
        if stamp is None and sc_dir.exists() and any(sc_dir.iterdir()):
            raise ConfigError(
                f"{sc_dir}: exists but holds no {STAMP} (not written by hybridloc reproduce); "
                "remove it or choose another --out"
            )
        results = self._results_dirs(sc)
        if stamp is not None and stamp["spec"] != spec:
            old = stamp["spec"]
            changed = sorted(key for key in set(spec) | set(old) if spec.get(key) != old.get(key))
            self.echo(f"{tag}: settings changed ({', '.join(changed)}): recomputing")
            for d in [sc_dir / "data", *results.values()]:
                if d.exists():
                    shutil.rmtree(d)
            stamp = None
        if (
            stamp is not None
            and stamp.get("complete")
            and all((d / "report.md").exists() for d in results.values())
        ):
            self.echo(f"{tag}: up to date (delete {sc_dir} to recompute)")
            if isinstance(sc, OutdoorScenario) and "view_coverage" not in stamp:  # stamps of earlier versions
                cfg = _run_config(self.configs_dir / sc.config, self.seed, self.jobs)
                stamp["view_coverage"] = view_coverage(sc_dir / "data", sc.sensor, cfg.map)
                write_json(sc_dir / STAMP, stamp)
            return Outcome(sc.name, "up to date")
        status = "computed" if stamp is None else "continued"
        stamp = stamp or {"spec": spec, "complete": False, "stages_s": {}, "created": _now()}
        sc_dir.mkdir(parents=True, exist_ok=True)
        write_json(sc_dir / STAMP, stamp)
        t0 = time.perf_counter()
        with _scenario_log(sc_dir / "reproduce.log", self.console_warnings) as wlog:
            if isinstance(sc, OutdoorScenario):
                self._outdoor(sc, sc_dir, tag, stamp)
            else:
                self._indoor(sc, sc_dir, tag, stamp)
        stamp["complete"] = True
        stamp["finished"] = _now()
        write_json(sc_dir / STAMP, stamp)
        secs = time.perf_counter() - t0
        note = f" ({wlog.count} warnings in {sc.name}/reproduce.log)" if wlog.count else ""
        self.echo(f"{tag}: done in {secs:.1f} s{note}")
        return Outcome(sc.name, status, secs, warnings=wlog.count)

    def _results_dirs(self, sc: Scenario) -> dict[str, Path]:
        sc_dir = self.out / sc.name
        if isinstance(sc, OutdoorScenario):
            return {"main": sc_dir / "results"}
        return {r.key: sc_dir / r.subdir for r in sc.runs}

    def _timed(self, stamp: dict, sc_dir: Path, stage: str, fn: Callable[[], Any]) -> Any:
        t0 = time.perf_counter()
        out = fn()
        stamp["stages_s"][stage] = stamp["stages_s"].get(stage, 0.0) + (time.perf_counter() - t0)
        write_json(sc_dir / STAMP, stamp)
        return out

    def _sim_config(self, sc: OutdoorScenario, cfg):
        """The simulation settings of an outdoor scenario (``cfg``: its run configuration)."""
        from ..config.simulation import load_simulation_config

        return load_simulation_config(
            None,
            {
                "map_path": str(sc.map_file) if sc.map_file else None,
                "map_crs": sc.map_crs,
                "frames": self.frames,
                "sensor": sc.sensor,
                "seed": self.seed,
                "map_error.model": sc.map_error,
                "map_error.pos_bound_m": cfg.map.pos_bound_m,
                "map_error.angle_bound_deg": cfg.map.angle_bound_deg,
                "prior.pos_radius_m": cfg.prior.pos_radius_m,
                "prior.yaw_radius_deg": cfg.prior.yaw_radius_deg,
            },
        )

    def _outdoor(self, sc: OutdoorScenario, sc_dir: Path, tag: str, stamp: dict) -> None:
        from ..simulation import simulate

        data, res = sc_dir / "data", sc_dir / "results"
        cfg_path = self.configs_dir / sc.config
        cfg = _run_config(cfg_path, self.seed, self.jobs)
        if (data / "scenario.yaml").exists():
            self.echo(f"{tag}: simulate: done earlier")
        else:
            if data.exists():
                shutil.rmtree(data)
            self.echo(
                f"{tag}: simulate {self.frames} frames ({sc.sensor}, map error {sc.map_error} "
                f"± {cfg.map.pos_bound_m:g} m / ± {cfg.map.angle_bound_deg:g}°) → {data}"
            )
            scfg = self._sim_config(sc, cfg)
            self._timed(stamp, sc_dir, "simulate", lambda: simulate(scfg, data, progress=self.progress))
        if "view_coverage" not in stamp:
            stamp["view_coverage"] = view_coverage(data, sc.sensor, cfg.map)
            write_json(sc_dir / STAMP, stamp)
        self._run(tag, sc_dir, stamp, "run", data, cfg_path, res, self.methods)
        self._eval(tag, sc_dir, stamp, "eval", res)

    def _indoor(self, sc: IndoorScenario, sc_dir: Path, tag: str, stamp: dict) -> None:
        from ..simulation.indoor import IndoorSimConfig, simulate_indoor

        data = sc_dir / "data"
        if (data / "scenario.yaml").exists():
            self.echo(f"{tag}: simulate-indoor: done earlier")
        else:
            if data.exists():
                shutil.rmtree(data)
            self.echo(
                f"{tag}: simulate-indoor {sc.scenario}, locations {','.join(sc.locations)}, "
                f"{sc.repeats} round trip(s) each → {data}"
            )
            icfg = IndoorSimConfig(
                scenario=sc.scenario, seed=self.seed, locations=sc.locations, repeats=sc.repeats
            )
            self._timed(
                stamp, sc_dir, "simulate", lambda: simulate_indoor(data, icfg, progress=self.progress)
            )
        for r in sc.runs:
            res = sc_dir / r.subdir
            self._run(
                tag, sc_dir, stamp, f"run_{r.key}", data, self.configs_dir / r.config, res, None, r.sensors
            )
            self._eval(tag, sc_dir, stamp, f"eval_{r.key}", res)

    def _run(self, tag, sc_dir, stamp, stage, data, cfg_path, res, methods, label: str | None = None) -> None:
        from .runner import config_for_run, run

        state = _run_state(res)
        what = f" [{label}]" if label else ""
        if state == "complete":
            self.echo(f"{tag}: run{what}: done earlier")
            return
        if state == "partial":
            self.echo(f"{tag}: run{what}: continuing the interrupted run in {res}")
            self._timed(
                stamp, sc_dir, stage, lambda: run(data, None, res, resume=True, progress=self.progress)
            )
            return
        if res.exists():
            shutil.rmtree(res)
        dataset, cfg = config_for_run(data, cfg_path, {"seed": self.seed, "jobs": self.jobs})
        names = methods or cfg.methods
        self.echo(f"{tag}: run{what} {', '.join(names)} with configs/{cfg_path.name} → {res}")
        self._timed(
            stamp, sc_dir, stage, lambda: run(dataset, cfg, res, methods=methods, progress=self.progress)
        )

    def _eval(self, tag, sc_dir, stamp, stage, res) -> None:
        from .report import write_report

        self.echo(f"{tag}: eval → {res / 'report.md'}")
        self._timed(stamp, sc_dir, stage, lambda: write_report(evaluate(res), plots=self.plots))


VIEW_RADIUS_M = 40.0


def view_coverage(
    data_dir: Path, sensor: str, map_cfg=None, radius_m: float = VIEW_RADIUS_M
) -> dict[str, Any]:
    """How often the simulated sensor had a building in view: the share of frames whose field of view (the
    sensor profile's azimuth range, out to ``radius_m``) meets a footprint of the scenario's published map.

    Parameters
    ----------
    data_dir : a scenario directory written by ``simulate`` (``scenario.yaml``, ``truth.csv``, the map).
    sensor : the LiDAR profile name (its ``azimuth_min_deg`` / ``azimuth_max_deg`` give the sector).

    Returns
    -------
    ``{"radius_m", "fov_deg", "frames", "share"}``; ``share`` in [0, 1].
    """
    import numpy as np
    import shapely

    from ..maps import load_map
    from ..sensors import get_profile
    from ..simulation.trajectory import fov_sectors

    meta = yaml.safe_load((data_dir / "scenario.yaml").read_text()) or {}
    bmap = load_map(data_dir / str(meta.get("map", "map.osm")), config=map_cfg)
    truth = pd.read_csv(data_dir / str(meta.get("truth", "truth.csv")))
    prof = get_profile(sensor)
    a0, a1 = np.deg2rad(prof.azimuth_min_deg), np.deg2rad(prof.azimuth_max_deg)
    xy = truth[["easting_m", "northing_m"]].to_numpy(float)
    sectors = fov_sectors(xy, truth["yaw_rad"].to_numpy(float), (a0, a1), radius_m)
    tree = shapely.STRtree([b.footprint for b in bmap.buildings])
    seen, _ = tree.query(sectors, predicate="intersects")
    n = len(truth)
    return {
        "radius_m": radius_m,
        "fov_deg": float(np.rad2deg(a1 - a0)),
        "frames": n,
        "share": float(len(np.unique(seen)) / n) if n else 0.0,
    }


def _now() -> str:
    return datetime.now(UTC).isoformat(timespec="seconds")


def reproduce(
    out_dir: str | Path,
    *,
    frames: int | None = None,
    short: bool = False,
    data: str | Path | None = None,
    jobs: int = 1,
    seed: int = 0,
    scenarios: Sequence[str] | None = None,
    progress: bool = False,
    echo: Callable[[str], None] | None = None,
    console_warnings: bool = True,
    configs_dir: str | Path = CONFIGS_DIR,
    _methods: Sequence[str] | None = None,
    _plots: bool = True,
) -> ReproduceResult:
    """Simulate, run, evaluate every scenario of :func:`plan` and write ``summary.md`` / ``summary.json``.

    Parameters
    ----------
    out_dir : the reproduction's directory (``DIR``; one sub-directory per scenario).
    frames : frames per outdoor drive (default 300, ``short``: 20). The indoor drive's length is set by its
        protocol (locations × round trips), not by ``frames``.
    short : the CI reproduction: one map-error model per map, indoor at two locations with one round trip.
    data : the data root (default: ``$HYBRIDLOC_DATA``, else ``../shared/data`` next to the repository).
    jobs : processes per run (the methods are split over them).
    seed : seed of every simulation and run.
    scenarios : run only these scenario names (the others are listed as not selected).
    progress : tqdm bars of the simulations and runs.
    echo : called with one line per stage (default: the module logger at INFO).
    console_warnings : False hides other modules' warnings from the console while a scenario runs (they are
        always written to ``DIR/<scenario>/reproduce.log``).
    configs_dir : where ``paper_*.yaml`` and ``indoor_*.yaml`` are.
    _methods, _plots : test-only: a method subset for the outdoor runs; report plots on/off.

    Raises
    ------
    ReproduceError
        One or more scenarios failed; the summary was still written (with the failures).
    """
    t0 = time.perf_counter()
    out = Path(out_dir)
    frames = int(frames if frames is not None else (SHORT_FRAMES if short else DEFAULT_FRAMES))
    if frames < 1:
        raise ConfigError(f"--frames {frames}: expected at least 1")
    if jobs < 1:
        raise ConfigError(f"--jobs {jobs}: expected at least 1")
    echo = echo or log.info
    root, note = resolve_data_root(data)
    the_plan = plan(root, short=short, configs_dir=Path(configs_dir), scenarios=scenarios, data_note=note)
    out.mkdir(parents=True, exist_ok=True)
    runner = _Runner(
        out,
        frames=frames,
        seed=seed,
        jobs=jobs,
        progress=progress,
        echo=echo,
        console_warnings=console_warnings,
        configs_dir=Path(configs_dir),
        methods=_methods,
        plots=_plots,
    )
    echo(
        f"reproduce → {out}: data {note}; {len(the_plan.scenarios)} scenario(s)"
        + (", short mode" if short else "")
    )
    outcomes: list[Outcome] = []
    n = len(the_plan.scenarios)
    for k, sc in enumerate(the_plan.scenarios, start=1):
        t_sc = time.perf_counter()
        try:
            outcomes.append(runner.scenario(sc, k, n))
        except HybridlocError as exc:
            log.error("%s failed: %s", sc.name, exc)
            outcomes.append(Outcome(sc.name, "failed", time.perf_counter() - t_sc, str(exc)))
        except Exception as exc:  # noqa: BLE001 - one broken scenario must not lose the others' summary
            log.error("%s failed", sc.name, exc_info=True)
            outcomes.append(
                Outcome(sc.name, "failed", time.perf_counter() - t_sc, f"{type(exc).__name__}: {exc}")
            )
    seconds = time.perf_counter() - t0
    summary = build_summary(
        out, the_plan, outcomes, frames=frames, seed=seed, short=short, seconds=seconds, jobs=jobs
    )
    md, js = out / "summary.md", out / "summary.json"
    md.write_text(render_summary(summary))
    write_json(js, summary)
    echo(f"summary → {md} ({seconds:.1f} s)")
    result = ReproduceResult(out, md, js, the_plan, tuple(outcomes), seconds)
    if result.failed:
        names = ", ".join(f"{o.name} ({o.message})" for o in result.failed)
        raise ReproduceError(f"{len(result.failed)} scenario(s) failed: {names}; see {md}")
    return result


# ------------------------------------------------------------------------------------------------------
# Summary
# ------------------------------------------------------------------------------------------------------
def _rel(path: Path, base: Path) -> str:
    try:
        return Path(path).resolve().relative_to(base.resolve()).as_posix()
    except ValueError:
        return str(path)


def _num(v: Any) -> float | None:
    if v is None:
        return None
    try:
        f = float(v)
    except (TypeError, ValueError):
        return None
    return f if math.isfinite(f) else None


def _metrics_dict(metrics: Metrics) -> dict[str, dict[str, Any]]:
    return {m: metrics.methods[m].to_dict() for m in order_methods(metrics.methods)}


def _scenario_facts(sc: Scenario, sc_dir: Path) -> dict[str, Any]:
    data = sc_dir / "data"
    facts: dict[str, Any] = {}
    p = data / "scenario.yaml"
    if p.exists():
        meta = yaml.safe_load(p.read_text()) or {}
        keys = (
            "map_error",
            "sensor",
            "prior_bounds",
            "map_bounds",
            "prior",
            "frames",
            "frames_count",
            "duration_s",
            "seed",
            "map_crs",
            "crs",
            "parameters",
        )
        facts["scenario_yaml"] = {k: meta.get(k) for k in keys if k in meta}
    s = data / "statistics.yaml"
    if s.exists():
        facts["statistics"] = yaml.safe_load(s.read_text()) or {}
    return facts


def build_summary(
    out: Path,
    the_plan: Plan,
    outcomes: Sequence[Outcome],
    *,
    frames: int,
    seed: int,
    short: bool,
    seconds: float,
    jobs: int = 1,
) -> dict[str, Any]:
    """The content of ``summary.json`` (and what :func:`render_summary` lays out): settings, our metrics and
    the papers' numbers per scenario."""
    by_name = {o.name: o for o in outcomes}
    scenarios = []
    for sc in the_plan.scenarios:
        sc_dir = out / sc.name
        stamp = _read_stamp(sc_dir) if (sc_dir / STAMP).exists() else None
        o = by_name.get(sc.name)
        entry: dict[str, Any] = {
            "name": sc.name,
            "kind": sc.kind,
            "status": o.status if o else "not run",
            "message": o.message if o else "",
            "warnings": o.warnings if o else 0,
            "stages_s": (stamp or {}).get("stages_s", {}),
            "view_coverage": (stamp or {}).get("view_coverage"),
            "spec": (stamp or {}).get("spec"),
            "notes": list(sc.notes),
            **_scenario_facts(sc, sc_dir),
        }
        runs = {}
        items = (
            [("main", sc.config, sc_dir / "results", f"Table {sc.table}")]
            if isinstance(sc, OutdoorScenario)
            else [(r.key, r.config, sc_dir / r.subdir, f"{r.sensors}, {r.label}") for r in sc.runs]
        )
        for key, config, res, label in items:
            r: dict[str, Any] = {"config": f"configs/{config}", "results": _rel(res, out), "label": label}
            if (res / "report.md").exists() and (o is None or o.status != "failed"):
                try:
                    met = evaluate(res)
                except HybridlocError as exc:
                    r["error"] = str(exc)
                else:
                    r["report"] = _rel(res / "report.md", out)
                    r["methods"] = _metrics_dict(met)
                    r["locations"] = met.to_dict()["locations"]
                    cfg = met.run.config or {}
                    r["bounds"] = {
                        "map": {k: (cfg.get("map") or {}).get(k) for k in ("pos_bound_m", "angle_bound_deg")},
                        "prior": {
                            k: (cfg.get("prior") or {}).get(k) for k in ("pos_radius_m", "yaw_radius_deg")
                        },
                    }
                    r["resolved_config"] = dict(cfg)
                    r["frames"] = met.run.meta.get("frames")
                    r["sensor"] = met.run.meta.get("sensor")
            runs[key] = r
        entry["runs"] = runs
        if isinstance(sc, OutdoorScenario):
            entry.update(
                table=sc.table,
                map=sc.map_label,
                map_file=str(sc.map_file) if sc.map_file else None,
                map_error=sc.map_error,
                sensor=sc.sensor,
                paper=PAPER_TABLES[sc.table].values,
                paper_caption=PAPER_TABLES[sc.table].caption,
            )
        else:
            entry.update(scenario=sc.scenario, locations=list(sc.locations), repeats=sc.repeats)
        scenarios.append(entry)
    return {
        "version": __version__,
        "finished": _now(),
        "seed": seed,
        "frames": frames,
        "short": short,
        "jobs": jobs,
        "data": the_plan.data_note,
        "seconds_this_invocation": seconds,
        "compute_seconds_total": sum(sum(s["stages_s"].values()) for s in scenarios),
        "scenarios": scenarios,
        "skipped": [{"what": w, "why": y} for w, y in the_plan.skipped],
        "paper": {
            "interval_runtime_s": PAPER_RUNTIME_S,
            "fusion_table2_s": FUSION_TABLE2_S,
            "fusion_fig10_max_mae_m": FUSION_FIG10_MAX_M,
        },
    }


def _fmt(v: Any, unit: str) -> str:
    return format_value(_num(v), unit)


def _bounds_text(run: Mapping[str, Any]) -> str:
    b = run.get("bounds") or {}
    mp, pr = b.get("map") or {}, b.get("prior") or {}
    return (
        f"map ± {mp.get('pos_bound_m')} m / ± {mp.get('angle_bound_deg')}°, "
        f"prior ± {pr.get('pos_radius_m')} m / ± {pr.get('yaw_radius_deg')}°"
    )


def _interval_frame(methods: Mapping[str, Mapping[str, Any]], paper: Mapping[str, Mapping[str, str]]):
    """Rows of Tables I–III; per method our column, and the paper's beside it where the paper has one."""
    cols: dict[str, list[str]] = {}
    for m in order_methods(methods):
        d = methods[m]
        cols[f"{display_name(m)} — ours"] = [_fmt(d.get(r.key), r.unit) for r in INTERVAL_ROWS]
        if m in paper:
            cols[f"{display_name(m)} — paper"] = [paper[m].get(r.key, MISSING) for r in INTERVAL_ROWS]
    return pd.DataFrame(cols, index=[r.label for r in INTERVAL_ROWS])


def _status_frame(methods: Mapping[str, Mapping[str, Any]]):
    rows = [
        ("frames", "Frames scored"),
        ("frames_ok", "ok"),
        ("frames_no_facades", "no_facades"),
        ("frames_empty_set", "empty_set"),
        ("frames_failed", "failed"),
    ]
    cols = {
        display_name(m): [str(int(methods[m].get(k) or 0)) for k, _ in rows] for m in order_methods(methods)
    }
    return pd.DataFrame(cols, index=[label for _, label in rows])


def _time_frame(methods: Mapping[str, Mapping[str, Any]], paper_s: Mapping[str, float], paper_label: str):
    rows = []
    for m in order_methods(methods):
        d = methods[m]
        p = paper_s.get(m)
        rows.append(
            {
                "Method": display_name(m),
                "mean (ours)": _fmt(d.get("mean_runtime_s"), "s"),
                "median (ours)": _fmt(d.get("median_runtime_s"), "s"),
                "largest (ours)": _fmt(d.get("max_runtime_s"), "s"),
                paper_label: format_value(p, "s") if p is not None else MISSING,
            }
        )
    return pd.DataFrame(rows).set_index("Method")


def _stage_line(d: Mapping[str, Any]) -> str:
    parts = []
    for stage in ("boxes", "select", "hough", "orientation", "polygon", "optimize"):
        v = _num(d.get(f"runtime_{stage}_s"))
        if v is not None:
            parts.append(f"{stage} {format_value(v, 's')}")
    return ", ".join(parts)


def _location_frame(per_config: Mapping[str, Mapping[str, Any]]):
    """MAE x / y ± SE per test location (A–D; transit frames left out) and column."""
    locs = sorted({loc for col, locd in per_config.items() for loc in locd if loc != "transit"})
    index, cols = [], {c: [] for c in per_config}
    for loc in locs:
        for axis in ("x", "y"):
            index.append(f"{loc} {axis}")
            for c, locd in per_config.items():
                e = locd.get(loc)
                cols[c].append(
                    format_value(_num(e.get(f"mae_{axis}_m")), "m", _num(e.get(f"mae_{axis}_se_m")))
                    if e
                    else MISSING
                )
    return pd.DataFrame(cols, index=index) if index else None


def _coverage_text(cov: Mapping[str, Any] | None) -> str:
    if not cov:
        return "?"
    fov = "360°" if cov["fov_deg"] >= 359.9 else f"± {cov['fov_deg'] / 2:g}°"
    return (
        f"{100 * cov['share']:.0f} % of the frames have a mapped building within {cov['radius_m']:g} m in "
        f"the sensor's field of view ({fov})"
    )


def _machine(jobs: int) -> str:
    cpus = os.cpu_count() or 0
    split = "one process per run" if jobs == 1 else f"methods split over {jobs} processes"
    return f"wall time per frame on this machine ({cpus} CPUs, possibly shared with other work), {split}"


def _outdoor_section(s: Mapping[str, Any], k: int, jobs: int = 1) -> list[str]:
    run = s["runs"]["main"]
    facts = s.get("scenario_yaml") or {}
    stats = s.get("statistics") or {}
    lines = [f"## {k}. `{s['name']}` — interval paper Table {s['table']} setting", ""]
    me = facts.get("map_error") or {}
    pb = facts.get("prior_bounds") or {}
    paper = PAPER_TABLES[s["table"]]
    length = f", {stats['path_length_m']:.0f} m" if stats.get("path_length_m") is not None else ""
    lines += [
        "| setting | ours | paper |",
        "| --- | --- | --- |",
        f"| data | simulated drive, {facts.get('frames', '?')} frames at 10 Hz{length}, seed "
        f"{facts.get('seed', '?')} | {paper.data} |",
        f"| map | {s['map']} | {paper.map} |",
        f"| map error | simulated: `{me.get('model', s['map_error'])}` model within ± "
        f"{me.get('pos_bound_m', '?')} m, ± {me.get('angle_bound_deg', '?')}° | the real map's |",
        f"| bounds the methods assume | {_bounds_text(run) if 'bounds' in run else '?'} | {paper.bounds} |",
        f"| prior | simulated GNSS: truth displaced within ± {pb.get('pos_radius_m', '?')} m, "
        f"± {pb.get('yaw_radius_deg', '?')}° | GNSS, ± 5 m / ± 10° |",
        f"| sensor | {s['sensor']} (simulated) | {paper.sensor} |",
        f"| buildings in view | {_coverage_text(s.get('view_coverage'))} | – |",
        f"| configuration | `{run['config']}` | MCL: 400 particles, uniform in the first prior |",
        "",
    ]
    if s["status"] == "failed":
        return lines + [f"**Failed:** {s['message']}", ""]
    if "methods" not in run:
        return lines + [f"No results ({run.get('error', 'not computed')}).", ""]
    methods = run["methods"]
    lines += [
        f"**Ours beside the paper's {paper.caption}** (paper columns are quotations of the paper; '–' = not "
        "applicable)",
        "",
        render_dataframe(_interval_frame(methods, paper.values), "md", corner="Metric"),
        "",
        "**Frames per status** (`no_facades`: no facade matched, the prior set is returned; `empty_set`: the "
        "measurements contradict the map under the bounds)",
        "",
        render_dataframe(_status_frame(methods), "md", corner="Status"),
        "",
        f"**Time per frame** (ours: {_machine(jobs)}; paper: Intel Core i7-9850H laptop, dataset T_1, "
        "§VII-A)",
        "",
        render_dataframe(_time_frame(methods, PAPER_RUNTIME_S, "paper (§VII-A)"), "md"),
        "",
    ]
    if "hybrid" in methods:
        lines += [
            f"Stages of `hybrid` (mean per frame): {_stage_line(methods['hybrid'])}. Paper: map line "
            "selection "
            "0.041 s, iHT 0.046 s, orientation contraction + polygon 44 ms.",
            "",
        ]
    notes = list(s["notes"])
    h = methods.get("hybrid") or {}
    n_all = int(h.get("frames") or 0)
    if n_all:
        nf, es, fl = (int(h.get(k) or 0) for k in ("frames_no_facades", "frames_empty_set", "frames_failed"))
        cov = s.get("view_coverage") or {}
        if nf and cov and cov["share"] < 0.6:
            notes.append(
                f"Only {100 * cov['share']:.0f} % of the frames have a building in the sensor's view (row "
                "'buildings in view'): the simulated drive (the simulator's path over this map) runs largely "
                "along the edge of the built-up area, which explains most `no_facades` frames; the paper's "
                "T_1 is a drive through built-up streets."
            )
        elif nf and cov and cov["share"] < 1.0:
            notes.append(
                f"{100 * (1 - cov['share']):.0f} % of the frames have no mapped building within "
                f"{cov['radius_m']:g} m in the sensor's view (row 'buildings in view'); with the narrow field of "
                "view, buildings farther away or beside the vehicle explain the other `no_facades` frames."
            )
        if nf:
            notes.append(
                f"{nf} of {n_all} frames ({100 * nf / n_all:.0f} %) matched no facade: their set is the "
                "prior "
                "(paper: 'For those sections where no facades are seen, the initial pose estimate [...] can "
                "not be "
                "further narrowed down'); they enter the set sizes and containment like any other frame."
            )
        if es:
            notes.append(
                f"{es} of {n_all} frames ({100 * es / n_all:.0f} %) were `empty_set` for `hybrid`: no set, "
                "no "
                "estimate; they count as not containing the truth."
            )
        if fl:
            notes.append(f"{fl} frames failed in `hybrid` (messages in the report).")
    lines += ["Notes:", "", *(f"- {n}" for n in notes), "", f"Report: [{run['report']}]({run['report']})", ""]
    return lines


def _indoor_section(s: Mapping[str, Any], k: int, jobs: int = 1) -> list[str]:
    facts = s.get("scenario_yaml") or {}
    runs = s["runs"]
    main = runs.get("all", {})
    lines = [f"## {k}. `{s['name']}` — fusion paper Fig. 10, Fig. 13, Table 2 setting", ""]
    mb, pr = facts.get("map_bounds") or {}, facts.get("prior") or {}
    par = facts.get("parameters") or {}
    cfg = main.get("resolved_config") or {}
    amcl, ekf = cfg.get("amcl") or {}, cfg.get("ekf") or {}
    fault = par.get("malfunction_location")
    lines += [
        "| setting | ours | paper (§5) |",
        "| --- | --- | --- |",
        f"| data | `simulate-indoor --scenario {s['scenario']}`: {facts.get('frames_count', '?')} frames at "
        f"{par.get('rate_hz', '?')} Hz ({_num(facts.get('duration_s')) or 0:.0f} s), exact truth, seed "
        f"{facts.get('seed', '?')} | the real robot Ubot in a lab; grid markers as ground truth |",
        f"| protocol | locations {', '.join(s['locations'])}; rotate at ω = {par.get('omega_min', '?')}–"
        f"{par.get('omega_max', '?')} rad/s until the QR code is found, then round trips "
        f"+{par.get('trip_plus_m', '?')}"
        f" m / −{par.get('trip_minus_m', '?')} m along Y, {s['repeats']} time(s) | locations A–D; rotate at "
        "ω = 0.3–0.8 rad/s until a landmark is found; round trips > 1 m along +Y and 2 m along −Y, five "
        "times |",
        f"| map | occupancy grid of our floor plan (± {mb.get('pos_bound_m', '?')} m, ± "
        f"{mb.get('angle_bound_deg', '?')}°) + landmark file (QR codes, corners) | SLAM map refined by hand, "
        "landmark coordinates (Fig. 6, 7) |",
        "| sensors | encoders + IMU, RPLIDAR, RGB-D camera (simulated) | encoders + IMU, LiDAR, RGB-D "
        "camera |",
        f"| AMCL / IAMCL | {amcl.get('min_particles', '?')}–{amcl.get('max_particles', '?')} particles "
        "(KLD), "
        "likelihood field, differential drive | 10 000 particles, likelihood field, differential steering "
        "(Table 1) |",
        f"| fusion switch | D_ther = {ekf.get('disagreement_threshold_m', '?')} m | D_ther = 200 mm |",
        f"| sensor malfunction | {'at ' + str(fault) if fault else 'none'} (depth error, spurious corners) | "
        "at C "
        "(Fig. 11, 12) |",
        f"| prior | truth within ± {pr.get('pos_radius_m', '?')} m, ± {pr.get('yaw_radius_deg', '?')}° | "
        "initial pose of the experiment |",
        "| runs | "
        + ", ".join(f"`{r['config']}` ({r['label']})" for r in runs.values())
        + " | EKF, AMCL, IAMCL |",
        "",
    ]
    if s["status"] == "failed":
        return lines + [f"**Failed:** {s['message']}", ""]
    if "methods" not in main:
        return lines + [f"No results ({main.get('error', 'not computed')}).", ""]
    methods = main["methods"]
    locs = main.get("locations") or {}
    cols = {f"{display_name(m)} — ours": locs[m] for m in order_methods(locs)}
    loc_df = _location_frame(cols)
    lines += [
        "**MAE per test location** (fusion paper Fig. 10; ours ± standard error over the frames at the "
        "location; frames in transit between locations are left out)",
        "",
    ]
    if loc_df is not None:
        lines += [render_dataframe(loc_df, "md", corner="Location"), ""]
    worst = []
    for m in order_methods(locs):
        ex = [_num(v.get("mae_x_m")) for loc, v in locs[m].items() if loc != "transit"]
        ey = [_num(v.get("mae_y_m")) for loc, v in locs[m].items() if loc != "transit"]
        ex, ey = [v for v in ex if v is not None], [v for v in ey if v is not None]
        if ex and ey:
            worst.append(f"{display_name(m)} {max(ex):.3f} m (x), {max(ey):.3f} m (y)")
    lines += [
        f'Largest location MAE, ours: {"; ".join(worst) or "–"}. Paper (quoted, §5.1): "{FUSION_FIG10_TEXT}"',
        "",
        "**Time per frame** (fusion paper Table 2, quoted: EKF 0.036 s, AMCL 0.112 s, IAMCL 2.09 s; ours: "
        f"{_machine(jobs)})",
        "",
        render_dataframe(_time_frame(methods, FUSION_TABLE2_S, "paper (Table 2)"), "md"),
        "",
    ]
    abl = {r["label"].split(",")[0]: (r.get("locations") or {}).get("ekf") for r in runs.values()}
    abl = {k2: v for k2, v in abl.items() if v}
    if len(abl) > 1:
        lines += [
            "**Sensor ablation of the EKF** (fusion paper Fig. 13: MAE per location and configuration)",
            "",
        ]
        df = _location_frame(abl)
        if df is not None:
            lines += [render_dataframe(df, "md", corner="Location"), ""]
        lines += [f'Paper (quoted, §5.3): "{FUSION_FIG13_TEXT}"', ""]
    lines += ["Notes:", "", *(f"- {n}" for n in s["notes"]), ""]
    lines += [
        "Reports: " + ", ".join(f"[{r['label']}]({r['report']})" for r in runs.values() if "report" in r),
        "",
    ]
    return lines


def render_summary(summary: Mapping[str, Any]) -> str:
    """The Markdown of ``summary.md`` from :func:`build_summary`'s content."""
    mode = "short (CI) mode" if summary["short"] else "full mode"
    total = summary["compute_seconds_total"]
    lines = [
        "# hybridloc — reproduction of the papers' experiments",
        "",
        f"hybridloc {summary['version']}, {mode}, seed {summary['seed']}, {summary['frames']} frames per "
        "outdoor "
        f"drive; finished {summary['finished']}. This invocation took "
        f"{summary['seconds_this_invocation']:.0f} s; "
        f"computing every scenario took {total:.0f} s in all (sum of the stage times in each "
        f"`<scenario>/{STAMP}`, over interrupted and resumed sessions).",
        "",
        f"Data: {summary['data']}.",
        "",
        "**Read this first.** Every number below labelled *ours* was measured on drives hybridloc simulated "
        "(exact "
        "ground truth; LiDAR with bounded noise; published maps with a modelled error inside the stated "
        "bounds). "
        "The paper columns are quotations of the papers, measured on real drives (Hanover T_1, KITTI 0027) "
        "and a "
        "real robot. The settings are matched (map type, error bounds, prior bounds, sensor, methods), the "
        "data "
        "are not: the numbers are comparable in kind, not identical experiments.",
        "",
        "## Scenarios",
        "",
        "| # | scenario | reproduces | status | compute time | report |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for k, s in enumerate(summary["scenarios"], start=1):
        what = (
            f"interval paper Table {s['table']}"
            if s["kind"] == "outdoor"
            else "fusion paper Fig. 10, 13, Table 2"
        )
        reports = (
            ", ".join(
                f"[{r['label'].split(',')[0] if s['kind'] == 'indoor' else 'report'}]({r['report']})"
                for r in s["runs"].values()
                if "report" in r
            )
            or "–"
        )
        st = s["status"] + (f": {s['message']}" if s["message"] else "")
        lines.append(
            f"| {k} | `{s['name']}` | {what} | {st} | {sum(s['stages_s'].values()):.0f} s | {reports} |"
        )
    lines.append("")
    if summary["skipped"]:
        lines += ["## Left out", "", *(f"- {d['what']}: {d['why']}" for d in summary["skipped"]), ""]
    else:
        lines += ["Nothing was left out.", ""]
    for k, s in enumerate(summary["scenarios"], start=1):
        section = _outdoor_section if s["kind"] == "outdoor" else _indoor_section
        lines += section(s, k, summary.get("jobs", 1))
    lines += [
        "## Where the paper numbers come from",
        "",
        "- Interval paper (`/work/shared/papers/000_*.txt`, Tables I–III and §VII-A), quoted as printed: "
        f'"{PAPER_RUNTIME_TEXT}".',
        "- Fusion paper (`/work/shared/papers/001_*.txt`): Table 2 (EKF-based 0.036 s, AMCL 0.112 s, IAMCL "
        "2.09 s), "
        "§5.1 on Fig. 10 and §5.3 on Fig. 13 (the figures' bars are not in the text).",
        "- Metric definitions: docs/evaluation.md (DESIGN §5). How this summary is made: docs/reproduce.md.",
        "",
    ]
    return "\n".join(lines).rstrip() + "\n"


__all__ = [
    "PAPER_TABLES",
    "PAPER_RUNTIME_S",
    "FUSION_TABLE2_S",
    "OutdoorScenario",
    "IndoorScenario",
    "IndoorRun",
    "Plan",
    "Outcome",
    "ReproduceResult",
    "ReproduceError",
    "resolve_data_root",
    "plan",
    "reproduce",
    "build_summary",
    "render_summary",
]
