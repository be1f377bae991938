"""Datasets: KITTI raw, KITTI odometry, scenario directories, ROS bags (and, registered by the indoor track,
2D laser logs); priors.

:func:`detect` finds the kind of a path from its contents by asking each loader of :data:`LOADERS` in order;
:func:`open_dataset` opens it. A new kind is one more entry in :data:`LOADERS`::

    LOADERS["carmen"] = Loader(carmen.detect, carmen.open_log, "a CARMEN laser log (FLASER / ROBOTLASER1)")

A loader's ``detect(path)`` returns a :class:`DatasetInfo` when the path is its kind, ``None`` when it is not,
and raises :class:`DatasetError` when it clearly is its kind but broken (so the user hears what is wrong
rather than "unknown layout").
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import DatasetError
from . import carmen, indoor, kitti, rosbag, scenario
from .base import Dataset, DatasetInfo


@dataclass(frozen=True)
class Loader:
    """One dataset kind: ``detect(path) -> DatasetInfo | None``, ``open(info, config, crs, rng) -> Dataset``,
    ``looks_for`` (what detection checks, for the error message) and optionally ``crs(info, config) -> str``
    (the map frame to use when no map says otherwise)."""

    detect: Callable[[Path], DatasetInfo | None]
    open: Callable[..., Dataset]
    looks_for: str
    crs: Callable[[DatasetInfo, object], str] | None = None


LOADERS: dict[str, Loader] = {
    "indoor": Loader(
        indoor.detect, indoor.open_indoor, "an indoor scenario directory (scenario.yaml, hybridloc-indoor-scenario)"
    ),
    "scenario": Loader(
        scenario.detect, scenario.open_scenario, "a scenario directory (scenario.yaml)", scenario.scenario_crs
    ),
    "kitti-raw": Loader(
        kitti.detect_raw,
        kitti.open_raw,
        "a KITTI raw drive (YYYY_MM_DD/YYYY_MM_DD_drive_NNNN_sync with velodyne_points/ and oxts/, "
        "calib_*.txt one level up)",
        kitti.raw_crs,
    ),
    "kitti-odometry": Loader(
        kitti.detect_odometry,
        kitti.open_odometry,
        "a KITTI odometry sequence (velodyne/, times.txt, calib.txt; poses in ../../poses/NN.txt "
        "or a poses .txt beside them)",
        kitti.odometry_crs,
    ),
    "rosbag": Loader(
        rosbag.detect,
        rosbag.open_bag,
        "a ROS bag (rosbag2 directory with metadata.yaml and .db3 / .mcap storage, a .db3 / .mcap file, or a "
        "ROS 1 .bag)",
        rosbag.bag_crs,
    ),
    "carmen": Loader(
        carmen.detect_laser_log, carmen.open_laser_log, "a CARMEN laser log (FLASER / ROBOTLASER1, .log[.gz])"
    ),
    "g2o-laser": Loader(carmen.detect_laser_log, carmen.open_laser_log, "a g2o file with ROBOTLASER1 (.g2o.zip)"),
    "wean": Loader(carmen.detect_laser_log, carmen.open_laser_log, "a CMU Wean Hall log (O / L lines)"),
}
"""Dataset kinds, tried by :func:`detect` in this order."""


def detect(path: str | Path) -> DatasetInfo:
    """What kind of dataset ``path`` is, from its contents.

    Raises
    ------
    DatasetError
        The path does not exist, fits no loader (the message lists what was looked for), or is a broken
        instance of one kind (the loader says what is missing).
    """
    path = Path(path)
    if not path.exists():
        raise DatasetError(f"{path}: no such file or directory")
    for loader in LOADERS.values():
        info = loader.detect(path)
        if info is not None:
            return info
    wanted = "; ".join(loader.looks_for for loader in LOADERS.values())
    raise DatasetError(f"{path}: not a dataset hybridloc reads; looked for {wanted}")


def open_dataset(info: DatasetInfo, config, crs: str, rng: np.random.Generator) -> Dataset:
    """Open a detected dataset in the map frame ``crs`` with the run's configuration; ``rng`` seeds what the
    loader derives (GNSS priors without a priors CSV, noisy odometry of KITTI odometry)."""
    try:
        loader = LOADERS[info.kind]
    except KeyError:
        raise DatasetError(
            f"{info.path}: no loader for dataset kind {info.kind!r} (known: {', '.join(LOADERS)})"
        ) from None
    return loader.open(info, config, crs, rng)


def dataset_crs(info: DatasetInfo, config) -> str | None:
    """The map frame the dataset suggests (scenario: its map_crs; KITTI raw: the UTM zone of the first OXTS
    fix; KITTI odometry: the anchor's zone), or None when its loader has no opinion."""
    loader = LOADERS.get(info.kind)
    if loader is None or loader.crs is None:
        return None
    return loader.crs(info, config)


__all__ = ["LOADERS", "Loader", "Dataset", "DatasetInfo", "detect", "open_dataset", "dataset_crs"]
