"""benchmarks/track_floor.py, the floor behind issue 12's documented statement that the tracked set-size
targets cannot be met: the exact tracked set of perfect lines must hold the true pose in every frame (else it
would be too small to be a floor) and can only be smaller than the single-frame exact set of each frame
(tracking intersects it with every frame's measurement)."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

from hybridloc_cli.config.simulation import SimulationConfig
from hybridloc_cli.simulation import simulate

ROOT = Path(__file__).resolve().parents[1]


def _bench(name: str):
    sys.path.insert(0, str(ROOT / "benchmarks"))
    spec = importlib.util.spec_from_file_location(name, ROOT / "benchmarks" / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def drive(tmp_path_factory):
    """A short procedural drive (its true city is rebuilt from the scenario's seed) with the osm map error and
    odometry errors within 80 % of 2 % + 2 cm / 0.1° per step."""
    cfg = SimulationConfig.model_validate({"frames": 10, "seed": 5, "city": {"blocks_x": 2, "blocks_y": 2},
                                           "map_error": {"model": "osm"}, "odometry": {"bounds": [0.02, 0.02, 0.1]}})
    return simulate(cfg, tmp_path_factory.mktemp("floor") / "drive")


def test_the_tracked_floor_holds_the_truth_and_is_inside_each_frames_exact_set(drive):
    tf, ia = _bench("track_floor"), _bench("interval_ablation")
    res = tf.track_floor(drive, None, {}, step_deg=0.05)
    rows = [r for r in res["rows"] if "small" in r]
    assert len(rows) == 10 and sum(r["seen"] > 0 for r in rows) >= 8
    assert all(r["inside"] for r in rows), [r["frame"] for r in rows if not r["inside"]]
    assert sum(r["reinit"] for r in rows) == 0
    # the single-frame exact set of the same frames (interval_ablation --exact): the tracked floor is inside
    abl = ia.ablate(drive, None, None, all_frames=True, exact=True)
    single = {r["frame"]: r["x_exact"] for r in abl["rows"]}
    assert len(single) == 10
    for r in rows:
        x = single[r["frame"]]
        assert r["small"] <= x["small"] + 0.01 and r["orient_deg"] <= x["orient"] + 0.05, (r, x)
    # and the carried set is smaller on average than the frames alone
    assert np.mean([r["small"] for r in rows]) < np.mean([single[r["frame"]]["small"] for r in rows])
