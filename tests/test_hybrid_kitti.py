"""The interval method on the real KITTI seq-00 scans (~120 k points each).

No public building map covers this drive, so the map is made from the SemanticKITTI building labels of the
same scans (``maps.labelmap``): this checks line extraction and association on real data, not map accuracy.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from shapely.geometry import Point, Polygon

from hybridloc_cli.config import load_config
from hybridloc_cli.datasets import dataset_crs, detect, open_dataset
from hybridloc_cli.maps.labelmap import BUILDING_CLASS, label_map, read_labels
from hybridloc_cli.methods.hybrid.localizer import HybridPipeline
from hybridloc_cli.sensors import get_profile

CONFIG = Path(__file__).resolve().parents[1] / "configs" / "kitti_odometry_00.yaml"


@pytest.fixture(scope="module")
def seq00(real_data):
    root = real_data / "kitti_odometry_seq00_drive0027"
    cfg = load_config(CONFIG, {"dataset.path": str(root)})
    info = detect(root)
    crs = dataset_crs(info, cfg)
    ds = open_dataset(info, cfg, crs, np.random.default_rng(0))
    frames = [ds[i] for i in range(len(ds))]
    labels = [read_labels(root / "labels" / f"{i:06d}.label", len(f.scan.points)) for i, f in enumerate(frames)]
    return cfg, crs, frames, labels


def test_label_map_has_the_seen_buildings(seq00):
    cfg, crs, frames, labels = seq00
    bmap = label_map([f.scan.points for f in frames], labels, [f.truth for f in frames], crs)
    assert len(bmap.buildings) >= 3 and len(bmap.facades) >= 20
    assert bmap.crs == crs == "EPSG:32632"


@pytest.mark.slow
def test_extracted_lines_are_building_points_and_sets_hold_the_truth(seq00):
    """docs/interval.md, 'Real KITTI scans': with map bounds ±0.5 m / ±5° every one of the 10 frames is ``ok``
    and its set contains the true pose. (±5°, not ±3°: the outline simplification of the label map (0.3 m)
    turns short edges by more than 3°, and at ±3° two frames' [θ] miss the true yaw — a bound the map does
    not keep, so no containment is promised there.)"""
    cfg, crs, frames, labels = seq00
    bmap = label_map([f.scan.points for f in frames], labels, [f.truth for f in frames], crs,
                     pos_bound_m=0.5, angle_bound_deg=5.0)
    pipe = HybridPipeline(bmap, get_profile("hdl64"), cfg.hybrid)
    fractions, ok, inside = [], 0, 0
    for f, lab in zip(frames, labels, strict=True):
        fs = pipe.feasible_set(f)
        for m in fs.matches:
            fractions.append(float(np.mean(lab[fs.boxes.index[m.line.primary]] == BUILDING_CLASS)))
        if fs.status == "ok":
            ok += 1
            poly = Polygon(fs.polygon + fs.origin)
            inside += poly.distance(Point(f.truth.x, f.truth.y)) <= 1e-3 and bool(fs.theta.contains(f.truth.yaw))
    fractions = np.asarray(fractions)
    assert len(fractions) >= 20
    # most extracted lines are supported by building-labelled points
    assert np.mean(fractions >= 0.5) >= 0.9, fractions
    assert ok == len(frames) == 10
    assert inside == ok
