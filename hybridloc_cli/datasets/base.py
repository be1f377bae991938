"""The dataset interface: lazy per-frame reads, optional ground truth, priors and odometry.

A loader is picked by :func:`hybridloc_cli.datasets.detect` from the contents of the path; every loader
returns a :class:`Dataset`. ``provides`` says which inputs a method may rely on (``scan``, ``prior``,
``truth``, ``odometry``, ``camera``, ``imu``, ``encoders``) so that ``--methods all`` runs exactly the methods
whose sensors the dataset has.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..types import Frame


@dataclass(frozen=True)
class DatasetInfo:
    """What detection found at a path, before anything heavy is read.

    ``map_path``: the map the dataset names (scenario directories), ``map_bounds``: (pos ± m, angle ± deg)
    of that map's error when known, ``sensor``: LiDAR profile name, ``priors_path``: a priors CSV shipped
    with the dataset.
    """

    kind: str
    path: Path
    map_path: Path | None = None
    map_bounds: tuple[float, float] | None = None
    sensor: str = "hdl64"
    priors_path: Path | None = None
    extra: dict[str, Any] = field(default_factory=dict)


class Dataset(abc.ABC):
    """A sequence of frames read lazily; ``dataset[i]`` reads frame i's scan from disk."""

    kind: str = "abstract"
    provides: frozenset[str] = frozenset({"scan"})
    clock: str = "dataset"
    """What ``timestamps`` count (run.json ``"clock"``, DESIGN §3): ``"posix"`` (POSIX seconds, UTC: KITTI
    raw ``timestamps.txt``, ROS bag stamps), ``"relative"`` (seconds since the recording's start, e.g. KITTI
    odometry ``times.txt``), ``"dataset"`` (the dataset's own clock, origin unstated) or ``"synthetic"``
    (no usable clock: frames timed by their index)."""

    def __init__(self, info: DatasetInfo, crs: str) -> None:
        self.info = info
        self.crs = crs

    @property
    def name(self) -> str:
        return self.info.path.name

    @property
    @abc.abstractmethod
    def timestamps(self) -> np.ndarray:
        """(N,) frame times (s)."""

    def __len__(self) -> int:
        return len(self.timestamps)

    @abc.abstractmethod
    def __getitem__(self, index: int) -> Frame:
        """Read frame ``index`` (0-based)."""

    def __iter__(self):
        for i in range(len(self)):
            yield self[i]
