"""AMCL's beam laser model (``amcl.laser_model_type: beam``): exact ray casting in the grid, what the model
tolerates (short readings: people) and what it does not (readings through walls), and the real log where the
likelihood field loses the track in a crowd."""

from __future__ import annotations

import numpy as np
import pytest

from hybridloc_cli.methods.likelihood import BeamModel

RES = 0.05


def _room(h: int = 80, w: int = 120) -> np.ndarray:
    """A rectangular room: wall cells on the grid's border ring, free inside (cells 1..w−2 × 1..h−2)."""
    g = np.zeros((h, w), dtype=bool)
    g[0, :] = g[-1, :] = g[:, 0] = g[:, -1] = True
    return g


def _model(walls, **kw) -> BeamModel:
    p = dict(sigma_hit_m=0.2, z_hit=0.5, z_short=0.05, z_max=0.05, z_rand=0.5, lambda_short=0.1, max_range_m=16.0)
    p.update(kw)
    return BeamModel(walls, (0.0, 0.0), RES, **p)


def test_ray_casting_is_the_exact_distance_to_the_first_wall_cell():
    walls = _room()
    h, w = walls.shape
    lo, hi = np.array([RES, RES]), np.array([(w - 1) * RES, (h - 1) * RES])  # the inner faces of the ring
    rng = np.random.default_rng(0)
    poses = np.column_stack([rng.uniform(lo[0], hi[0], 200), rng.uniform(lo[1], hi[1], 200),
                             rng.uniform(-np.pi, np.pi, 200)])
    bearings = np.deg2rad(np.arange(-180.0, 180.0, 7.0))
    got = _model(walls).expected_ranges(poses, bearings)
    a = poses[:, 2:3] + bearings[None]
    d = np.stack([np.cos(a), np.sin(a)], axis=-1)
    with np.errstate(divide="ignore"):
        tx = np.where(d[..., 0] > 0, (hi[0] - poses[:, :1]) / d[..., 0], (lo[0] - poses[:, :1]) / d[..., 0])
        ty = np.where(d[..., 1] > 0, (hi[1] - poses[:, 1:2]) / d[..., 1], (lo[1] - poses[:, 1:2]) / d[..., 1])
    exact = np.minimum(np.where(np.isfinite(tx), tx, np.inf), np.where(np.isfinite(ty), ty, np.inf))
    np.testing.assert_allclose(got, exact, atol=1e-9)
    # capped at the range; a pose inside a wall cell sees it at 0
    assert np.all(_model(walls, max_range_m=1.0).expected_ranges(poses, bearings) <= 1.0)
    assert _model(walls).expected_ranges(np.array([[0.01, 0.01, 0.3]]), bearings).max() == 0.0


def test_a_short_reading_is_likely_a_reading_through_a_wall_is_not():
    walls = _room()
    m = _model(walls)
    pose = np.array([[3.0, 2.0, 0.0]])  # 2.95 m from the east face along bearing 0
    z_star = float(m.expected_ranges(pose, np.array([0.0]))[0, 0])
    ll = {z: float(m.log_likelihood(pose, np.array([[z, 0.0]]))[0]) for z in (z_star, z_star - 1.5, z_star + 1.5)}
    # short: a person (z_short); long: through the wall (only z_rand explains it)
    assert ll[z_star] > ll[z_star - 1.5] > ll[z_star + 1.5] + 0.3


def test_the_true_pose_stands_out_when_people_cut_a_fifth_of_the_beams():
    walls = _room()
    walls[30:40, 70:75] = True  # a pillar: the room is not symmetric any more
    m = _model(walls)
    truth = np.array([2.0, 1.5, 0.4])
    bearings = np.deg2rad(np.arange(-180.0, 180.0, 1.0))
    z = m.expected_ranges(truth[None], bearings)[0]
    z[40:112] = 0.8  # a group of people 0.8 m away over 72 of the 360 beams
    beams = np.column_stack([z * np.cos(bearings), z * np.sin(bearings)])
    dx, dth = np.meshgrid(np.arange(-0.5, 0.51, 0.05), np.deg2rad(np.arange(-10.0, 10.1, 1.0)), indexing="ij")
    cand = np.column_stack([truth[0] + dx.ravel(), np.full(dx.size, truth[1]), truth[2] + dth.ravel()])
    along_y = np.column_stack([np.full(dx.size, truth[0]), truth[1] + dx.ravel(), truth[2] + dth.ravel()])
    cand = np.vstack([cand, along_y])
    best = cand[int(np.argmax(m.log_likelihood(cand, beams)))]
    assert np.hypot(*(best[:2] - truth[:2])) < 0.051 and abs(best[2] - truth[2]) < np.deg2rad(1.01)


def test_beam_needs_an_occupancy_grid():
    from test_amcl import _ctx, _frames

    from hybridloc_cli.config import RunConfig, build_config
    from hybridloc_cli.methods.amcl import AMCLLocalizer

    cfg = build_config({"amcl": {"laser_model_type": "beam"}}, "test")
    loc = AMCLLocalizer(_ctx(cfg, occupancy=False), np.random.default_rng(0))
    with pytest.raises(ValueError, match="laser_model_type: beam needs an unrotated occupancy grid"):
        loc.process(_frames(2)[0])
    assert RunConfig().amcl.laser_model_type == "likelihood_field"  # nav2's default


def test_amcl_with_the_beam_model_tracks_the_log_with_the_crowd(real_data):
    """FHW seed 1: at scans 48–65 the robot stands in a crowd (50–90 % of the beams end > 0.5 m from the map
    at the reference pose); after the in-place turn at scan 56 the likelihood field follows a cloud turned by
    116° (measured RMSE 17.5 m over the log); the beam model, which knows a beam can end short of the wall but
    not pass through it, holds it (measured 0.15 m)."""
    from test_amcl import FIELD, _log_run

    beam = _log_run(real_data, "fhw", None, seed=1)  # the logs' default: the beam model, exponent 0.1
    assert np.sqrt(np.mean(beam**2)) < 0.3
    field = _log_run(real_data, "fhw", 120, FIELD, seed=1)
    assert field[60:120].max() > 1.0
