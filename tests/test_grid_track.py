"""``hybrid-track`` with the scan-to-grid contractor (``configs/indoor_track.yaml``): the contractor restricted to
a known region keeps the true pose, a laser log's bounded synthetic odometry keeps within its declared bounds,
and on a laser log the tracked sets hold the reference in every scan and are tighter than the single-scan ones."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from shapely import wkt
from shapely.geometry import Point
from test_grid_contractor import _cast, _inside, _room, _scene

from hybridloc_cli.cli.main import main
from hybridloc_cli.config import RunConfig
from hybridloc_cli.datasets.carmen import open_laser_log
from hybridloc_cli.geometry.polygon import halfplanes_of_polygon
from hybridloc_cli.geometry.se2 import between
from hybridloc_cli.methods.hybrid.grid import WallRaster, contract

CONFIG = Path(__file__).resolve().parents[1] / "configs" / "indoor_track.yaml"


def _region_around(truth: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """A random convex polygon (CCW) containing ``truth``'s position, 0.05–0.6 m from it on every side."""
    ang = np.sort(rng.uniform(0, 2 * np.pi, rng.integers(3, 8)))
    if np.max(np.diff(np.concatenate([ang, ang[:1] + 2 * np.pi]))) >= np.pi:  # keep the point inside
        ang = np.linspace(0, 2 * np.pi, 5, endpoint=False) + rng.uniform(0, 1)
    rad = rng.uniform(0.05, 0.6, len(ang)) / np.cos(np.pi / len(ang))
    return truth[:2] + np.stack([rad * np.cos(ang), rad * np.sin(ang)], axis=1)


@pytest.mark.parametrize("seed", range(30))
def test_the_set_inside_a_region_contains_the_true_pose(seed):
    grid, beams, box, truth = _scene(200 + seed)
    ras = WallRaster.build(grid, 0.1)
    rng = np.random.default_rng(seed)
    poly = _region_around(truth, rng)
    region = halfplanes_of_polygon(poly)
    assert region.contains(truth[None, :2])[0]
    gs = contract(ras, beams, box, 0.25, 0.05, np.deg2rad(0.25), region=region.widened(1e-9))
    assert not gs.empty and _inside(gs, truth), f"seed {seed}: the true pose is outside every kept box"
    # every kept box reaches into the region: the rest were dropped
    b = gs.boxes
    corners = np.stack([b[:, [0, 2]], b[:, [1, 2]], b[:, [1, 3]], b[:, [0, 3]]], axis=1)
    least = np.min(corners @ region.normals.T, axis=1)  # (B, K): min over the corners of n·p
    assert np.all(least <= region.offsets + 1e-9)


def _write_log(path: Path, seed: int, scans: int = 24) -> np.ndarray:
    """A CARMEN FLASER log of a robot driving through a random room (exact ranges, 181 beams); returns the
    reference poses (scans, 3)."""
    rng = np.random.default_rng(seed)
    segs = _room(rng)
    w, h = segs[:, [0, 2]].max(), segs[:, [1, 3]].max()
    ang = np.deg2rad(np.arange(-90, 90.5, 1.0))
    around = np.linspace(0, 2 * np.pi, 72, endpoint=False)
    poses: list[np.ndarray] = []
    for _ in range(100 * scans):
        if len(poses) == scans:
            break
        if not poses:
            p = np.array([rng.uniform(1, w - 1), rng.uniform(1, h - 1), rng.uniform(-np.pi, np.pi)])
        else:  # a step of 0.2–0.6 m and a turn of up to ±25° (any turn once blocked)
            q = poses[-1]
            th = q[2] + rng.uniform(-0.45, 0.45) * (1 if rng.uniform() < 0.7 else 7)
            s = rng.uniform(0.2, 0.6)
            p = np.array([q[0] + s * np.cos(th), q[1] + s * np.sin(th), th])
        if np.all(_cast(segs, p, around) > 0.4):
            poses.append(p)
    assert len(poses) == scans, "no free path in the room"
    lines = []
    for i, q in enumerate(poses):
        r = _cast(segs, q, ang)
        r = np.where(np.isfinite(r), r, 81.9)
        vals = " ".join(f"{v:.3f}" for v in r)
        lines.append(f"FLASER {len(r)} {vals} {q[0]:.6f} {q[1]:.6f} {q[2]:.6f} {q[0]:.6f} {q[1]:.6f} {q[2]:.6f} "
                     f"{i:.1f} host {i:.1f}")
    path.write_text("\n".join(lines) + "\n")
    return np.array([[float(v) for v in ln.split()[-9:-6]] for ln in lines])


def test_bounded_log_odometry_keeps_within_its_declared_bounds(tmp_path):
    log = tmp_path / "room-corrected.log"
    poses = _write_log(log, 5, scans=40)
    cfg = RunConfig.model_validate({"dataset": {"odometry_model": "bounded"},
                                    "odometry": {"trans_bound_frac": 0.05, "trans_bound_m": 0.05,
                                                 "yaw_bound_deg": 0.5, "yaw_bound_frac": 0.03,
                                                 "yaw_bound_deg_per_m": 1.0}})
    ds = open_laser_log(log, cfg)
    true = between(poses[:-1], poses[1:])
    meas = np.array([ds.odometry(i).delta for i in range(1, len(poses))])
    err = meas - true
    bt = 0.05 + 0.05 * np.hypot(true[:, 0], true[:, 1])
    assert np.all(np.abs(err[:, :2]) <= 0.8 * bt[:, None] + 1e-9)
    by = np.deg2rad(0.5) + 0.03 * np.abs(true[:, 2]) + np.deg2rad(1.0) * np.hypot(true[:, 0], true[:, 1])
    assert np.all(np.abs(err[:, 2]) <= 0.8 * by + 1e-12)
    # not a quiet odometry: most errors use a good share of the bound (a constant scale / bias part)
    assert np.median(np.abs(err[:, 2]) / by) > 0.3
    assert np.median(np.abs(err[:, :2]) / bt[:, None]) > 0.2
    # the default stays the logs' Gaussian motion model
    gauss = open_laser_log(log, RunConfig())
    assert not np.allclose(np.array([gauss.odometry(i).delta for i in range(1, len(poses))]), meas)


def test_hybrid_track_on_a_laser_log_holds_the_reference_and_tightens(tmp_path):
    log = tmp_path / "room-corrected.log"
    _write_log(log, 11, scans=24)
    out = tmp_path / "res"
    main(["-q", "run", str(log), "--methods", "hybrid,hybrid-track", "--config", str(CONFIG), "--out", str(out)])
    sizes = {}
    for m in ("hybrid", "hybrid-track"):
        est = pd.read_csv(out / m / "estimates.csv")
        assert (est.status == "ok").all(), est.status.value_counts()
        inside = [wkt.loads(p).buffer(1e-6).contains(Point(x, y))
                  for p, x, y in zip(est.polygon_wkt, est.gt_easting_m, est.gt_northing_m, strict=True)]
        dyaw = np.angle(np.exp(1j * (est.gt_yaw_rad - est.theta_lo_rad)))
        in_arc = (dyaw >= -1e-9) & (dyaw <= est.theta_hi_rad - est.theta_lo_rad + 1e-9)
        assert np.all(inside) and np.all(in_arc), m
        sizes[m] = (float(np.mean([wkt.loads(p).area for p in est.polygon_wkt])),
                    float(np.mean(est.theta_hi_rad - est.theta_lo_rad)))
        if m == "hybrid-track":
            assert est.reinit.sum() == 0 and est.propagated.iloc[1:].all()
            err = np.hypot(est.easting_m - est.gt_easting_m, est.northing_m - est.gt_northing_m)
            assert err.max() < 0.15, err.max()
    # the carried sets are smaller than the single-scan ones, in area and in orientation
    assert sizes["hybrid-track"][0] < 0.9 * sizes["hybrid"][0], sizes
    assert sizes["hybrid-track"][1] < 0.9 * sizes["hybrid"][1], sizes


@pytest.mark.parametrize("text, expected", [
    ("dataset:\n  odometry_model: exact\n", "field 'dataset.odometry_model': Input should be 'gaussian' or 'bounded'"),
    ("odometry:\n  yaw_bound_frac: 1.5\n", "field 'odometry.yaw_bound_frac': Input should be less than 1"),
    ("odometry:\n  yaw_bound_deg_per_m: -1\n", "field 'odometry.yaw_bound_deg_per_m'"),
])
def test_bad_odometry_options_are_one_line_errors(tmp_path, capsys, text, expected):
    from cli_helpers import run_cli

    log = tmp_path / "room-corrected.log"
    _write_log(log, 5, scans=3)
    cfg = tmp_path / "bad.yaml"
    cfg.write_text(text)
    code, _, err = run_cli(capsys, "-q", "run", log, "--methods", "hybrid-track", "--config", cfg, "--out",
                           tmp_path / "res")
    assert code != 0 and expected in err, err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1
