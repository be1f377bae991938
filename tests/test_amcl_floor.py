"""benchmarks/amcl_floor.py: the oracle floor finds the pose at which a scan fits the grid, not the reference it
is given — on a real log, with the reference displaced after the map was built from it."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]


def _floor_module():
    sys.path.insert(0, str(ROOT / "benchmarks"))
    spec = importlib.util.spec_from_file_location("amcl_floor", ROOT / "benchmarks" / "amcl_floor.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.realdata
def test_the_floor_follows_the_map_not_the_reference(real_data):
    """freiburg-101, scans 0–40, the likelihood field: where map and reference agree the best fits lie within a
    few cm of the reference (measured floor RMSE 0.054 m over the whole log); with the reference shifted by
    0.4 m along x and turned by 2° *after* the map was built from it, the best fits stay on the map, so the
    floor is ≈ 0.4 m and the shift is what the search reports (a floor that returned the reference it was given
    would give 0 here)."""
    mod = _floor_module()
    log = real_data / "radish_carmen_corrected_logs" / "freiburg-101-corrected.log.gz"
    a = mod.parser().parse_args(["--frames", "0:40", "--model", "field", "--per-frame"])
    inputs = mod.prepare_inputs(log, a)
    honest = mod.floor_of_inputs(inputs, a)
    assert honest["floor_rmse_m"] < 0.1 and honest["on_edge_pct"] == 0.0
    poses = inputs.dataset.log.poses
    saved = poses.copy()
    try:
        poses[:, 0] += 0.4
        poses[:, 2] += np.deg2rad(2.0)
        shifted = mod.floor_of_inputs(inputs, a)
    finally:
        poses[:] = saved
    assert 0.3 < shifted["floor_rmse_m"] < 0.5
    # the offsets are the best fit minus the (shifted) reference: ≈ −0.4 m in x, −2° in yaw
    dyaw = np.median(shifted["per_frame"]["dyaw_deg"])
    assert -2.6 < dyaw < -1.4
    assert shifted["median_gain_per_beam"] > honest["median_gain_per_beam"] + 0.1
