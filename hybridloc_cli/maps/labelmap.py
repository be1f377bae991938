"""Building maps made from labelled scans (SemanticKITTI).

No public OSM or CityGML covers the KITTI drive the interval paper used, so to run the interval method on
real KITTI scans hybridloc can make a footprint map from the scans themselves: points labelled *building*
(SemanticKITTI class 50) of several frames are put into the map frame with the ground-truth poses,
rasterised, closed morphologically, and their outlines simplified to polygons (OpenCV ``findContours`` +
``approxPolyDP``). The result is a map of the *seen* sides of the buildings — exactly the facades the method
can match — whose error is the raster and simplification error, declared as the map bounds.

Such a map is made with the truth, so it only tests line extraction, association and timing on real scans;
it is not an independent map and results on it say so.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from shapely.geometry import Polygon
from shapely.validation import make_valid

from ..errors import DatasetError
from ..types import Building, BuildingMap, Pose2
from .facades import build_facades

BUILDING_CLASS = 50


def read_labels(path: Path, n_points: int | None = None) -> np.ndarray:
    """SemanticKITTI ``.label``: (N,) semantic classes (lower 16 bits of each uint32)."""
    path = Path(path)
    raw = np.fromfile(path, dtype="<u4")
    if n_points is not None and len(raw) != n_points:
        raise DatasetError(f"{path}: {len(raw)} labels for {n_points} points (expected one per point)")
    return (raw & 0xFFFF).astype(np.int32)


def footprints_from_points(
    points_xy: np.ndarray,
    *,
    resolution_m: float = 0.2,
    close_m: float = 0.6,
    simplify_m: float = 0.3,
    min_area_m2: float = 2.0,
) -> list[Polygon]:
    """Polygons around 2D points (map frame, (N, 2) m): rasterise, close gaps up to ``close_m``, trace the
    outer contours and simplify them by ``simplify_m``."""
    import cv2

    if len(points_xy) == 0:
        return []
    lo = points_xy.min(axis=0) - 2.0
    ij = np.floor((points_xy - lo) / resolution_m).astype(np.int64)
    shape = ij.max(axis=0) + 3
    img = np.zeros((int(shape[1]), int(shape[0])), dtype=np.uint8)
    img[ij[:, 1], ij[:, 0]] = 255
    k = max(1, int(round(close_m / resolution_m)))
    img = cv2.morphologyEx(img, cv2.MORPH_CLOSE, np.ones((2 * k + 1, 2 * k + 1), np.uint8))
    contours, _ = cv2.findContours(img, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    polys: list[Polygon] = []
    for c in contours:
        c = cv2.approxPolyDP(c, simplify_m / resolution_m, True)[:, 0, :].astype(float)
        if len(c) < 3:
            continue
        xy = (c + 0.5) * resolution_m + lo
        p = make_valid(Polygon(xy))
        for g in getattr(p, "geoms", [p]):
            if g.geom_type == "Polygon" and g.area >= min_area_m2:
                polys.append(g)
    return polys


def label_map(
    scans_xyz: list[np.ndarray],
    labels: list[np.ndarray],
    poses: list[Pose2],
    crs: str,
    *,
    height_band: tuple[float, float] = (-1.2, 3.0),
    pos_bound_m: float = 0.5,
    angle_bound_deg: float = 3.0,
    min_facade_length_m: float = 1.0,
) -> BuildingMap:
    """A :class:`BuildingMap` of the building-labelled points of some scans.

    ``scans_xyz``: per frame (N, 3) sensor-frame points; ``labels``: per frame (N,) classes; ``poses``: the
    frames' true poses in ``crs``. ``height_band``: sensor-frame z of the points used (m).
    """
    world = []
    for pts, lab, pose in zip(scans_xyz, labels, poses, strict=True):
        keep = (lab == BUILDING_CLASS) & (pts[:, 2] >= height_band[0]) & (pts[:, 2] <= height_band[1])
        p = pts[keep, :2]
        c, s = np.cos(pose.yaw), np.sin(pose.yaw)
        world.append(np.stack([c * p[:, 0] - s * p[:, 1] + pose.x, s * p[:, 0] + c * p[:, 1] + pose.y], axis=1))
    xy = np.concatenate(world) if world else np.zeros((0, 2))
    polys = footprints_from_points(xy)
    buildings = tuple(Building(f"label/{i}", p, height_m=10.0) for i, p in enumerate(polys))
    fac = build_facades([b.footprint for b in buildings], merge_angle_rad=np.deg2rad(3.0),
                        min_length_m=min_facade_length_m, shared_tolerance_m=0.05,
                        pos_bound_m=pos_bound_m, angle_bound_rad=np.deg2rad(angle_bound_deg))
    return BuildingMap(crs, "semantickitti-labels", "label-map", buildings, fac, source_crs=crs)
