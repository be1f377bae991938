"""Configuration: pydantic models (extra="forbid"), YAML files in ``configs/``, the resolved config written
with every run (``DIR/config.yaml``).

Each section is a model of its own module; :class:`RunConfig` gathers them. ``load_config`` reads a YAML file
(which may ``extends:`` another one, relative to itself) and applies command-line overrides given as dotted
keys (``{"map.pos_bound_m": 0.9}``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from ..errors import ConfigError
from ..paths import expand
from .core import DatasetConfig, MapConfig, PriorConfig, SensorConfig
from .methods import (
    AMCLConfig,
    EKFConfig,
    HybridConfig,
    IAMCLConfig,
    MCLConfig,
)
from .tracking import GlobalConfig, OdometryConfig, TrackConfig


class RunConfig(BaseModel):
    """Everything ``hybridloc run`` needs, every default written out."""

    model_config = ConfigDict(extra="forbid")

    methods: list[str] = Field(default_factory=lambda: ["all"])
    seed: int = 0
    frames: str | None = Field(None, description="START:STOP (Python slice semantics, STOP exclusive)")
    jobs: int = 1
    dataset: DatasetConfig = Field(default_factory=DatasetConfig)
    map: MapConfig = Field(default_factory=MapConfig)
    prior: PriorConfig = Field(default_factory=PriorConfig)
    sensor: SensorConfig = Field(default_factory=SensorConfig)
    hybrid: HybridConfig = Field(default_factory=HybridConfig)
    mcl: MCLConfig = Field(default_factory=MCLConfig)
    ekf: EKFConfig = Field(default_factory=EKFConfig)
    amcl: AMCLConfig = Field(default_factory=AMCLConfig)
    iamcl: IAMCLConfig = Field(default_factory=IAMCLConfig)
    odometry: OdometryConfig = Field(default_factory=OdometryConfig)
    hybrid_track: TrackConfig = Field(default_factory=TrackConfig)
    hybrid_global: GlobalConfig = Field(default_factory=GlobalConfig)


def _deep_merge(base: dict, over: dict) -> dict:
    out = dict(base)
    for k, v in over.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = _deep_merge(out[k], v)
        else:
            out[k] = v
    return out


def read_yaml(path: Path) -> dict[str, Any]:
    """Read a YAML mapping, following ``extends:`` (a path relative to the file)."""
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text()) or {}
    except FileNotFoundError:
        raise ConfigError(f"{path}: config file not found") from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" line {mark.line + 1}" if mark is not None else ""
        raise ConfigError(f"{path}:{where} is not valid YAML ({getattr(exc, 'problem', exc)})") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a YAML mapping at the top level")
    parent = data.pop("extends", None)
    if parent is not None:
        data = _deep_merge(read_yaml((path.parent / parent).resolve()), data)
    # paths inside a config may name ${HYBRIDLOC_DATA} and are relative to the config file
    for section, key in (("dataset", "path"), ("map", "path"), ("prior", "path")):
        sec = data.get(section)
        if isinstance(sec, dict) and isinstance(sec.get(key), str):
            value = expand(sec[key])
            sec[key] = value if Path(value).is_absolute() else str((path.parent / value).resolve())
    return data


def parse_assignment(item: str, option: str = "--set") -> tuple[str, Any]:
    """``KEY=VALUE`` of a command-line override → (dotted key, YAML value); ConfigError naming the option."""
    import yaml

    key, sep, value = item.partition("=")
    if not sep or not key.strip():
        raise ConfigError(f"{option} {item!r}: expected KEY=VALUE")
    return key.strip(), yaml.safe_load(value)


def set_dotted(data: dict, dotted: str, value: Any) -> None:
    keys = dotted.split(".")
    cur = data
    for k in keys[:-1]:
        cur = cur.setdefault(k, {})
    cur[keys[-1]] = value


def build_config(data: dict[str, Any], source: str = "configuration") -> RunConfig:
    """Validate a mapping into a :class:`RunConfig`; errors name the field and what was expected."""
    try:
        return RunConfig.model_validate(data)
    except ValidationError as exc:
        err = exc.errors()[0]
        loc = ".".join(str(p) for p in err["loc"])
        raise ConfigError(f"{source}: field {loc!r}: {err['msg']}") from None


def load_config(path: Path | None = None, overrides: dict[str, Any] | None = None) -> RunConfig:
    data = read_yaml(path) if path is not None else {}
    for k, v in (overrides or {}).items():
        if v is not None:
            set_dotted(data, k, v)
    return build_config(data, str(path) if path is not None else "command line")


def dump_config(cfg: RunConfig) -> str:
    return yaml.safe_dump(cfg.model_dump(mode="json"), sort_keys=False)


__all__ = [
    "RunConfig",
    "DatasetConfig",
    "MapConfig",
    "PriorConfig",
    "SensorConfig",
    "HybridConfig",
    "MCLConfig",
    "EKFConfig",
    "AMCLConfig",
    "IAMCLConfig",
    "OdometryConfig",
    "TrackConfig",
    "GlobalConfig",
    "load_config",
    "build_config",
    "dump_config",
    "read_yaml",
    "set_dotted",
]
