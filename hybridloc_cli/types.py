"""Typed values that flow between the stages of hybridloc.

Small frozen dataclasses; ``__post_init__`` checks shapes and names the field at fault. Conventions
(DESIGN §4): SI units, radians; map frame = the UTM zone of the map (easting, northing in metres); yaw =
angle of the sensor's forward axis counter-clockwise from grid east, wrapped to (−π, π].
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np

from .geometry.se2 import wrap_angle  # noqa: F401 - re-exported: the one definition is in geometry.se2

STATUSES = ("ok", "no_facades", "empty_set", "failed")


def _check_array(name: str, arr: np.ndarray, ndim: int, last: int | None = None) -> None:
    if not isinstance(arr, np.ndarray) or arr.ndim != ndim or (last is not None and arr.shape[-1] != last):
        shape = getattr(arr, "shape", type(arr).__name__)
        want = f"({'N, ' if ndim == 2 else ''}{last if last is not None else 'N'})"
        raise ValueError(f"{name}: expected an array of shape {want}, got {shape}")


@dataclass(frozen=True)
class Pose2:
    """A 2D pose in the map frame: position (m) and grid yaw (rad, wrapped to (−π, π])."""

    x: float
    y: float
    yaw: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "yaw", wrap_angle(self.yaw))

    def as_array(self) -> np.ndarray:
        return np.array([self.x, self.y, self.yaw])


@dataclass(frozen=True)
class Surface3D:
    """A planar 3D polygon of a building model (CityGML LoD2), vertices (K, 3) in the map frame (m)."""

    kind: str  # "wall", "roof", "ground", "closure"
    vertices: np.ndarray

    def __post_init__(self) -> None:
        _check_array("Surface3D.vertices", self.vertices, 2, 3)


@dataclass(frozen=True)
class Building:
    """One building: its 2D footprint in the map frame and what is known of its height."""

    id: str
    footprint: Any  # shapely Polygon or MultiPolygon, map frame (m), holes are courtyards
    height_m: float | None = None
    ground_z_m: float | None = None
    surfaces: tuple[Surface3D, ...] = ()


@dataclass(frozen=True)
class Facades:
    """Straight wall segments of a building map, one row per facade.

    ``a1``, ``a2``: (N, 2) endpoints in the map frame (m), ordered so that the outward normal (the side the
    wall is seen from) is ``(a2 − a1)`` rotated by −90°. ``building``: (N,) index into
    ``BuildingMap.buildings``. ``pos_bound_m`` and ``angle_bound_rad`` are the map uncertainty: every true
    endpoint lies in the box ``a ± pos_bound_m`` and the true facade direction within ``± angle_bound_rad``
    (interval paper §III-C).
    """

    a1: np.ndarray
    a2: np.ndarray
    building: np.ndarray
    pos_bound_m: float = 0.0
    angle_bound_rad: float = 0.0

    def __post_init__(self) -> None:
        _check_array("Facades.a1", self.a1, 2, 2)
        _check_array("Facades.a2", self.a2, 2, 2)
        _check_array("Facades.building", self.building, 1)
        if not (len(self.a1) == len(self.a2) == len(self.building)):
            raise ValueError("Facades: a1, a2 and building must have the same length")

    def __len__(self) -> int:
        return len(self.a1)

    @cached_property
    def normal(self) -> np.ndarray:
        """(N, 2) unit outward normals."""
        d = self.a2 - self.a1
        n = np.stack([d[:, 1], -d[:, 0]], axis=1)
        return n / np.linalg.norm(n, axis=1, keepdims=True)

    @cached_property
    def alpha(self) -> np.ndarray:
        """(N,) angle of the outward normal, rad in (−π, π]."""
        return np.arctan2(self.normal[:, 1], self.normal[:, 0])

    @cached_property
    def length(self) -> np.ndarray:
        """(N,) segment lengths (m)."""
        return np.linalg.norm(self.a2 - self.a1, axis=1)

    def with_bounds(self, pos_bound_m: float, angle_bound_rad: float) -> Facades:
        return Facades(self.a1, self.a2, self.building, float(pos_bound_m), float(angle_bound_rad))

    def subset(self, idx: np.ndarray) -> Facades:
        return Facades(self.a1[idx], self.a2[idx], self.building[idx], self.pos_bound_m, self.angle_bound_rad)


@dataclass(frozen=True)
class Scan:
    """One sensor sweep.

    ``points``: (N, 3) float64 in the sensor frame (x forward, y left, z up; m). ``intensity``: (N,) or None.
    For 2D laser scanners z is 0 and ``ranges``/``angles`` (M,) keep the raw beams including no-returns
    (``inf``).
    """

    points: np.ndarray
    timestamp_s: float
    intensity: np.ndarray | None = None
    ranges: np.ndarray | None = None
    angles: np.ndarray | None = None

    def __post_init__(self) -> None:
        _check_array("Scan.points", self.points, 2, 3)

    def __len__(self) -> int:
        return len(self.points)


@dataclass(frozen=True)
class Prior:
    """A GNSS-like prior: the true sensor position lies within ``pos_radius_m`` of (x, y) in the map frame
    and the true grid yaw within ``yaw_radius_rad`` of ``yaw``. Φ_init is the enclosing axis-aligned box."""

    frame: int
    timestamp_s: float
    x: float
    y: float
    yaw: float
    pos_radius_m: float
    yaw_radius_rad: float

    def box(self) -> tuple[float, float, float, float]:
        """(xmin, ymin, xmax, ymax) of Φ_init."""
        r = self.pos_radius_m
        return (self.x - r, self.y - r, self.x + r, self.y + r)


@dataclass(frozen=True)
class Odometry:
    """Motion since the previous frame, in the previous sensor frame.

    ``delta``: (3,) = (dx m, dy m, dyaw rad). ``dt_s``: elapsed time. ``vf``, ``vl``, ``wu``: the velocities
    (KITTI OXTS fields: forward, leftward m/s, yaw rate rad/s) it was integrated from, when known.
    """

    delta: np.ndarray
    dt_s: float
    vf: float | None = None
    vl: float | None = None
    wu: float | None = None

    def __post_init__(self) -> None:
        _check_array("Odometry.delta", self.delta, 1)
        if self.delta.shape != (3,):
            raise ValueError(f"Odometry.delta: expected shape (3,), got {self.delta.shape}")


@dataclass(frozen=True)
class Frame:
    """Everything a localizer may use at one time step (read lazily by the dataset)."""

    index: int
    timestamp_s: float
    scan: Scan
    prior: Prior | None = None
    truth: Pose2 | None = None
    odometry: Odometry | None = None
    extras: Mapping[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class PoseSet:
    """A feasible pose set: position polygon Φ (shapely, map frame) × orientation arc [θ].

    ``theta_lo`` ≤ ``theta_hi``, ``theta_hi − theta_lo`` ≤ 2π; a yaw ψ is inside when
    ``(ψ − theta_lo) mod 2π ≤ theta_hi − theta_lo``.
    """

    polygon: Any
    theta_lo: float
    theta_hi: float
    score: float = float("nan")  # how well the measurements support this set (methods that rank sets)

    def contains(self, x: float, y: float, yaw: float, tol_m: float = 1e-3) -> bool:
        from shapely.geometry import Point

        width = self.theta_hi - self.theta_lo
        in_theta = np.mod(yaw - self.theta_lo, 2 * np.pi) <= width + 1e-12 or width >= 2 * np.pi
        return bool(in_theta) and self.polygon.distance(Point(x, y)) <= tol_m


@dataclass(frozen=True)
class Estimate:
    """One row of ``<method>/estimates.csv`` (DESIGN §3)."""

    frame: int
    timestamp_s: float
    status: str
    x: float = float("nan")
    y: float = float("nan")
    yaw: float = float("nan")
    theta_lo: float = float("nan")
    theta_hi: float = float("nan")
    polygon: Any = None  # shapely Polygon/MultiPolygon or None
    runtime_s: float = 0.0
    stages: Mapping[str, float] = field(default_factory=dict)
    message: str = ""
    extra: Mapping[str, Any] = field(default_factory=dict)
    #: the disjoint pose sets of a method that yields several (``hybrid-global``: one row each in sets.csv)
    components: tuple[PoseSet, ...] = ()

    def __post_init__(self) -> None:
        if self.status not in STATUSES:
            raise ValueError(f"Estimate.status: expected one of {STATUSES}, got {self.status!r}")


@dataclass(frozen=True)
class BuildingMap:
    """A building map in the map frame (UTM zone of the map, ``crs`` = "EPSG:326NN"/"EPSG:327NN").

    ``facades`` carry the map uncertainty; ``streets`` are street centre lines ((K, 2) arrays, map frame) when
    the source has them (OSM highways), used by the simulator's trajectories. ``source_crs`` is the CRS the
    file was written in.
    """

    crs: str
    source: str
    format: str
    buildings: tuple[Building, ...]
    facades: Facades
    streets: tuple[np.ndarray, ...] = ()
    source_crs: str | None = None
    warnings: tuple[str, ...] = ()

    @cached_property
    def _facade_tree(self):
        from shapely import STRtree, linestrings

        coords = np.stack([self.facades.a1, self.facades.a2], axis=1)
        return STRtree(linestrings(coords))

    def facades_near(self, xmin: float, ymin: float, xmax: float, ymax: float) -> np.ndarray:
        """Indices of the facades whose segment's bounding box meets the box (map frame, m), sorted."""
        from shapely import box

        if len(self.facades) == 0:
            return np.zeros(0, dtype=np.int64)
        idx = self._facade_tree.query(box(xmin, ymin, xmax, ymax))
        return np.sort(np.asarray(idx, dtype=np.int64))

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """[min_e, min_n, max_e, max_n] of all footprints (m)."""
        if not self.buildings:
            return (float("nan"),) * 4
        from shapely import bounds as _bounds

        b = np.array([_bounds(bd.footprint) for bd in self.buildings])
        return (float(b[:, 0].min()), float(b[:, 1].min()), float(b[:, 2].max()), float(b[:, 3].max()))
