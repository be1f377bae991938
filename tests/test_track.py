"""``hybrid-track``: the carried set contains the truth over time on random box worlds with bounded odometry,
frames without facades keep the propagated set, violated bounds re-initialise from the prior, the window
estimate stays in the sets; end to end on a short simulated drive with ``--odometry-noise``."""

from __future__ import annotations

import json

import numpy as np
import pytest
import yaml
from boxworld import ORIGIN, cast_scan, make_scene
from cli_helpers import run_cli
from shapely.geometry import Point

from hybridloc_cli.config import RunConfig
from hybridloc_cli.config.simulation import SimulationConfig
from hybridloc_cli.geometry.polygon import polygon_area
from hybridloc_cli.geometry.se2 import OdometryBounds, between
from hybridloc_cli.methods import METHODS
from hybridloc_cli.methods.base import MethodContext
from hybridloc_cli.methods.hybrid.localizer import HybridPipeline
from hybridloc_cli.results import read_estimates
from hybridloc_cli.sensors import get_profile
from hybridloc_cli.simulation import simulate
from hybridloc_cli.types import Frame, Odometry, Pose2, Prior, Scan

PROFILE = get_profile("hdl64")
BOUNDS = (0.02, 0.02, 0.1)


def _drive(seed: int, n: int = 8, *, odo_error: float = 0.8, empty_frames=(), blunder_at: int | None = None):
    """A box world and a short drive through its free centre: frames with scans, priors containing the
    truth, odometry whose increment errors are within ``odo_error`` × the bounds (or a 25 m blunder)."""
    rng = np.random.default_rng(seed)
    scene = make_scene(rng, PROFILE, pos_bound=0.5, angle_bound_deg=2.0, n_buildings=7)
    heading = rng.uniform(-np.pi, np.pi)
    start = -3.5 * np.array([np.cos(heading), np.sin(heading)])
    turn = rng.uniform(-0.05, 0.05)
    poses = np.array([[*(start + k * 1.0 * np.array([np.cos(heading + k * turn), np.sin(heading + k * turn)])),
                       heading + k * turn] for k in range(n)])
    b = OdometryBounds(BOUNDS[0], BOUNDS[1], np.deg2rad(BOUNDS[2]))
    frames = []
    for k in range(n):
        pts = cast_scan(scene.true_polys, scene.heights, poses[k], PROFILE, rng)
        if k in empty_frames:
            pts = np.zeros((0, 3))
        truth = Pose2(ORIGIN[0] + poses[k, 0], ORIGIN[1] + poses[k, 1], poses[k, 2])
        off = 4.7 * np.sqrt(rng.random()) * np.array([np.cos(a := rng.uniform(-np.pi, np.pi)), np.sin(a)])
        prior = Prior(k, 0.1 * k, truth.x + off[0], truth.y + off[1], truth.yaw + rng.uniform(-0.16, 0.16), 5.0,
                      np.deg2rad(10.0))
        odo = None
        if k:
            d = between(poses[k - 1], poses[k])
            e = b.translation_bound(d)
            err = np.r_[rng.choice([-1, 1], 2) * odo_error * e, rng.choice([-1, 1]) * odo_error * b.yaw_rad]
            if k == blunder_at:
                err[:2] = [25.0, 0.0]
            odo = Odometry(d + err, 0.1)
        frames.append(Frame(k, 0.1 * k, Scan(pts, 0.1 * k), prior=prior, truth=truth, odometry=odo))
    return scene, frames


def _ctx(scene, cfg=None) -> MethodContext:
    cfg = cfg or RunConfig()
    cfg.odometry.trans_bound_frac, cfg.odometry.trans_bound_m, cfg.odometry.yaw_bound_deg = BOUNDS
    return MethodContext(cfg, PROFILE, scene.published.crs, frozenset({"scan", "prior", "odometry", "truth"}),
                         map=scene.published)


def _contains(est, truth: Pose2) -> bool:
    return (est.polygon.distance(Point(truth.x, truth.y)) <= 1e-3
            and (truth.yaw - est.theta_lo) % (2 * np.pi) <= (est.theta_hi - est.theta_lo) + 1e-9)


@pytest.mark.parametrize("seed", [11, 12, 13])
def test_the_tracked_set_contains_the_truth_over_time(seed):
    scene, frames = _drive(seed)
    ctx = _ctx(scene)
    loc = METHODS["hybrid-track"](ctx, np.random.default_rng(0))
    single = HybridPipeline(ctx.map, PROFILE, loc.pipeline.cfg)  # the single-frame sets with the tracker's settings
    areas_track, areas_single = [], []
    for f in frames:
        est = loc.process(f)
        assert est.status == "ok", est.message
        assert _contains(est, f.truth), f"frame {f.index}: truth outside the tracked set"
        # the estimate lies in its own set
        assert est.polygon.distance(Point(est.x, est.y)) <= 1e-6
        assert (est.yaw - est.theta_lo) % (2 * np.pi) <= (est.theta_hi - est.theta_lo) + 1e-6
        areas_track.append(est.polygon.area)
        fs = single.feasible_set(f)
        areas_single.append(polygon_area(fs.polygon) if len(fs.polygon) else 100.0)
    assert loc.reinits == 0
    # after a few frames the carried set is smaller than the single-frame one
    assert np.mean(areas_track[3:]) < np.mean(areas_single[3:])


def test_frames_without_facades_keep_the_propagated_set():
    scene, frames = _drive(21, n=6, empty_frames=(3, 4))
    loc = METHODS["hybrid-track"](_ctx(scene), np.random.default_rng(0))
    out = [loc.process(f) for f in frames]
    for f, est in zip(frames, out, strict=True):
        assert _contains(est, f.truth)
    assert out[3].extra["matches"] == 0 and out[3].extra["propagated"] == 1
    # not the prior box: the propagated set is much smaller than the 10 m × 10 m prior
    assert out[3].polygon.area < 0.5 * 100.0 and out[4].polygon.area < 0.5 * 100.0


def test_violated_bounds_reinitialise_from_the_prior():
    scene, frames = _drive(31, n=6, blunder_at=3)
    loc = METHODS["hybrid-track"](_ctx(scene), np.random.default_rng(0))
    out = [loc.process(f) for f in frames]
    assert out[3].extra["reinit"] == 1 and loc.reinits == 1
    assert sum(e.extra["reinit"] for e in out) == 1
    for f, est in zip(frames[3:], out[3:], strict=True):
        assert _contains(est, f.truth)  # the set re-initialised from the prior holds the truth again


def test_needs_odometry():
    scene, _ = _drive(41, n=1)
    ctx = _ctx(scene)
    no_odo = MethodContext(ctx.config, PROFILE, ctx.crs, frozenset({"scan", "prior", "truth"}), map=ctx.map)
    assert METHODS["hybrid-track"].applicable(ctx) and not METHODS["hybrid-track"].applicable(no_odo)


# ------------------------------------------------------------------------------------------------------
# end to end
# ------------------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def noisy_drive(tmp_path_factory):
    cfg = SimulationConfig.model_validate({"frames": 8, "seed": 4, "city": {"blocks_x": 2, "blocks_y": 2},
                                           "map_error": {"model": "osm"}, "odometry": {"bounds": list(BOUNDS)}})
    return simulate(cfg, tmp_path_factory.mktemp("sc") / "drive")


_cli = run_cli


def test_simulated_odometry_keeps_its_declared_bounds(noisy_drive):
    from hybridloc_cli.datasets import detect, open_dataset
    from hybridloc_cli.evaluation.runner import apply_dataset_defaults

    spec = yaml.safe_load((noisy_drive / "scenario.yaml").read_text())
    assert spec["odometry_bounds"] == {"trans_bound_frac": 0.02, "trans_bound_m": 0.02, "yaw_bound_deg": 0.1}
    info = detect(noisy_drive)
    cfg = apply_dataset_defaults(RunConfig(), info)
    ds = open_dataset(info, cfg, info.extra["crs"], np.random.default_rng(0))
    b = OdometryBounds.from_config(cfg.odometry)
    tr = np.array([[ds[i].truth.x, ds[i].truth.y, ds[i].truth.yaw] for i in range(len(ds))])
    od = np.array([ds[i].odometry.delta for i in range(1, len(ds))])
    td = between(tr[:-1], tr[1:])
    err = od - td
    share_t = np.abs(err[:, :2]).max(axis=1) / b.translation_bound(td)
    share_y = np.abs(err[:, 2]) / b.yaw_rad
    assert share_t.max() <= 0.8 + 1e-6 and share_y.max() <= 0.8 + 1e-6
    assert share_t.mean() > 0.1  # not exact: the errors are there


def test_end_to_end_run_and_eval(noisy_drive, tmp_path, capsys):
    out = tmp_path / "res"
    code, _, err = _cli(capsys, "-q", "run", str(noisy_drive), "--methods", "hybrid,hybrid-track", "--out", str(out))
    assert code == 0, err
    cfg = yaml.safe_load((out / "config.yaml").read_text())
    assert cfg["odometry"] == {"trans_bound_frac": 0.02, "trans_bound_m": 0.02, "yaw_bound_deg": 0.1,
                               "yaw_bound_frac": 0.0, "yaw_bound_deg_per_m": 0.0}
    df = read_estimates(out / "hybrid-track" / "estimates.csv")
    assert {"reinit", "propagated", "window", "t_propagate_s"} <= set(df.columns)
    code, js, err = _cli(capsys, "eval", str(out), "--format", "json")
    assert code == 0, err
    m = json.loads(js[js.index("{"):])["methods"]["hybrid-track"]
    assert m["containment_pct"] == 100.0 and m["reinit_frames"] == 0
    assert m["rmse_translation_m"] < 1.0
    # the CLI's bounds override the scenario's
    out2 = tmp_path / "res2"
    code, _, err = _cli(capsys, "-q", "run", str(noisy_drive), "--methods", "hybrid-track", "--out", str(out2),
                        "--frames", "0:2", "--odometry-bounds", "0.05,0.1,0.5")
    assert code == 0, err
    assert yaml.safe_load((out2 / "config.yaml").read_text())["odometry"]["trans_bound_m"] == 0.1


@pytest.mark.parametrize("value", ["-0.1,0.02,0.1", "0.02,0.02", "a,b,c", "0.9,0.02,0.1", "0.02,nan,0.1"])
def test_bad_bounds_name_the_option(noisy_drive, tmp_path, capsys, value):
    code, _, err = _cli(capsys, "run", str(noisy_drive), "--methods", "hybrid-track", "--out", str(tmp_path / "x"),
                        "--odometry-bounds", value)
    assert code == 2 and "Error: Invalid value for '--odometry-bounds'" in err
    assert sum(line.startswith("Error") for line in err.splitlines()) == 1


def test_a_dataset_without_odometry_is_said_in_one_line(noisy_drive, tmp_path, capsys, monkeypatch):
    from hybridloc_cli.datasets import kitti

    orig = kitti.KittiRawDataset._set_provides

    def without_odometry(self):
        orig(self)
        self.provides = self.provides - {"odometry"}

    monkeypatch.setattr(kitti.KittiRawDataset, "_set_provides", without_odometry)
    code, _, err = _cli(capsys, "run", str(noisy_drive), "--methods", "hybrid-track", "--out", str(tmp_path / "y"))
    assert code == 1
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and "'hybrid-track' needs odometry" in lines[0] and "Traceback" not in err


def _numeric_gradient(arr, x: np.ndarray) -> np.ndarray:
    """Central differences of the window cost."""
    from hybridloc_cli.methods.hybrid.track import _window_system

    num = np.zeros_like(x)
    for i in range(len(x)):
        e = np.zeros_like(x)
        e[i] = 1e-6
        num[i] = (_window_system(arr, x + e)[0] - _window_system(arr, x - e)[0]) / 2e-6
    return num


def test_window_cost_gradient_matches_finite_differences():
    from hybridloc_cli.geometry.polygon import HalfPlanes
    from hybridloc_cli.methods.hybrid.bounded_lm import Problem
    from hybridloc_cli.methods.hybrid.track import _window_system, _WindowArrays, _WindowFrame, line_moments

    rng = np.random.default_rng(0)
    frames = []
    for j in range(4):
        pts = rng.normal(0, 10, (30, 2))
        ang = rng.uniform(-np.pi, np.pi, 30)
        pb = Problem(pts, np.c_[np.cos(ang), np.sin(ang)], rng.normal(0, 5, 30))
        frames.append(_WindowFrame(np.zeros((0, 2)), HalfPlanes(np.zeros((0, 2)), np.zeros(0)), -4.0, 4.0,
                                   line_moments(pb) if j != 2 else None, rng.normal(0, 1, 3) if j else None,
                                   np.array([0.05, 0.05, 0.01]) if j else None, np.zeros(3)))
    arr = _WindowArrays.of(frames)
    x = rng.normal(0, 1, 12)
    cost, g, H = _window_system(arr, x)
    np.testing.assert_allclose(g, _numeric_gradient(arr, x), rtol=1e-5, atol=1e-4)
    assert np.all(np.linalg.eigvalsh(H) > -1e-9)


def test_the_map_error_window_marginalises_each_facade_once_over_the_window():
    """``hybrid_track.lm_cost: map-error``: the window's line cost at any poses equals the explicit least-squares
    minimum over every facade's (δd, δα) — one pair per facade, shared by all frames that see it, with its
    prior — and its gradient equals finite differences (with the odometry and the sets' priors)."""
    from hybridloc_cli.geometry.polygon import HalfPlanes
    from hybridloc_cli.methods.hybrid.bounded_lm import Problem
    from hybridloc_cli.methods.hybrid.track import _window_system, _WindowArrays, _WindowFrame, facade_terms

    rng = np.random.default_rng(3)
    sig = (0.05, 0.6, 0.03)
    frames, problems = [], []
    for j, fids in enumerate(([5, 7, 9], [7, 11, 5], [9, 9, 12])):  # facade 9 twice in frame 2: one unknown
        m = 50
        g = np.r_[0, 1, 2, rng.integers(0, 3, m - 3)]
        ang = rng.uniform(-np.pi, np.pi, 3)
        pb = Problem(rng.normal(0, 10, (m, 2)), np.c_[np.cos(ang), np.sin(ang)][g], rng.normal(0, 5, m), g,
                     rng.normal(0, 6, m), sig, None, None, np.array(fids))
        mom, terms = facade_terms(pb)
        info = np.diag(rng.uniform(0.5, 2.0, 3))
        frames.append(_WindowFrame(np.zeros((0, 2)), HalfPlanes(np.zeros((0, 2)), np.zeros(0)), -4.0, 4.0, mom,
                                   rng.normal(0, 1, 3) if j else None, np.array([0.05, 0.05, 0.01]) if j else None,
                                   np.zeros(3), terms, (rng.normal(0, 1, 3), info)))
        problems.append(pb)
    x = rng.normal(0, 1, 9)
    P = x.reshape(3, 3)
    line_only = _WindowArrays.of([_WindowFrame(f.polygon, f.planes, f.theta_lo, f.theta_hi, f.moments, None, None,
                                               f.pose, f.facade_terms, None) for f in frames[:1]] +
                                 [_WindowFrame(f.polygon, f.planes, f.theta_lo, f.theta_hi, f.moments,
                                               np.zeros(3), np.full(3, 1e9), f.pose, f.facade_terms, None)
                                  for f in frames[1:]])
    # the explicit minimum: unknowns (δd, δα) per distinct facade, points weighted by 1/σ_p
    ids = sorted({int(f) for pb in problems for f in pb.facades})
    rows, rhs = [], []
    for pb, p in zip(problems, P, strict=True):
        A = np.zeros((len(pb.points), 2 * len(ids)))
        col = np.array([ids.index(int(pb.facades[k])) for k in pb.group])
        A[np.arange(len(col)), 2 * col] = 1.0
        A[np.arange(len(col)), 2 * col + 1] = pb.lever
        rows.append(A / sig[0])
        rhs.append(pb._raw(p) / sig[0])
    A = np.vstack([*rows, np.diag(np.tile([1 / sig[1], 1 / sig[2]], len(ids)))])
    b = np.concatenate([*rhs, np.zeros(2 * len(ids))])
    delta = np.linalg.lstsq(A, b, rcond=None)[0]
    cost_line = _window_system(line_only, x)[0]
    odo_part = 0.0
    for j in (1, 2):  # the near-zero weight odometry terms left in line_only
        a, bq = P[j - 1], P[j]
        c, s_ = np.cos(a[2]), np.sin(a[2])
        d = np.array([c * (bq[0] - a[0]) + s_ * (bq[1] - a[1]), -s_ * (bq[0] - a[0]) + c * (bq[1] - a[1]),
                      np.arctan2(np.sin(bq[2] - a[2]), np.cos(bq[2] - a[2]))])
        odo_part += 0.5 * float(np.sum((d / 1e9) ** 2))
    np.testing.assert_allclose(cost_line - odo_part, 0.5 * float(np.sum((A @ delta - b) ** 2)), rtol=1e-9)
    arr = _WindowArrays.of(frames)
    cost, g, H = _window_system(arr, x)
    np.testing.assert_allclose(g, _numeric_gradient(arr, x), rtol=1e-5, atol=1e-3)
    assert np.all(np.linalg.eigvalsh(H) > -1e-6 * np.abs(H).max())


def test_the_tracker_runs_its_own_orientation_splits_and_shares_no_cached_set():
    """``hybrid_track.orientation_splits`` / ``orientation_end_splits`` (defaults 4 / 4) set the tracker's interval
    pipeline, whatever ``hybrid.*`` says (4 sub-arcs, no end splits); ``hybrid`` run first in the same process
    caches its sets, and the tracker's first frame must still be its own set (end splits, coarse cells), not the
    cached one."""
    scene, frames = _drive(3, n=2)
    ctx = _ctx(scene)
    assert ctx.config.hybrid.orientation_splits == 4 and ctx.config.hybrid.orientation_end_splits == 1
    assert ctx.config.hybrid_track.orientation_splits == 4 and ctx.config.hybrid_track.orientation_end_splits == 4
    cfg = ctx.config.model_copy(deep=True)
    cfg.hybrid_track.orientation_splits = 2  # its own key, not hybrid's
    cfg.hybrid_track.orientation_end_splits = 3
    own = METHODS["hybrid-track"](_ctx(scene, cfg), np.random.default_rng(0)).pipeline.cfg
    assert own.orientation_splits == 2 and own.orientation_end_splits == 3
    hyb = METHODS["hybrid"](ctx, np.random.default_rng(0))
    trk = METHODS["hybrid-track"](ctx, np.random.default_rng(0))
    assert hyb.pipeline.cfg.orientation_end_splits == 1 and trk.pipeline.cfg.orientation_end_splits == 4
    # and its own suspect ratio (safeguard 11 against the carried arc)
    assert hyb.pipeline.cfg.suspect_arc_ratio == 2.5 and trk.pipeline.cfg.suspect_arc_ratio == 1.4
    # hybrid-global's cells carry narrow pieces as well: its own ratio, not hybrid's
    assert METHODS["hybrid-global"](ctx, np.random.default_rng(0)).pipeline.cfg.suspect_arc_ratio == 1.4
    # and its own rule for crossing lines: drop, even when hybrid keeps them as alternatives (they cost the
    # tracked sets containment); hybrid-global's cells too
    cfg = ctx.config.model_copy(deep=True)
    cfg.hybrid.crossing_lines = "alternatives"
    alt = _ctx(scene, cfg)
    assert METHODS["hybrid"](alt, np.random.default_rng(0)).pipeline.cfg.crossing_lines == "alternatives"
    assert METHODS["hybrid-track"](alt, np.random.default_rng(0)).pipeline.cfg.crossing_lines == "drop"
    assert METHODS["hybrid-global"](alt, np.random.default_rng(0)).pipeline.cfg.crossing_lines == "drop"
    # the tracker's lines keep the coarse cells (hybrid_track.refine_angle_cell_deg: 0)
    assert hyb.pipeline.hough.refine_angle_cell_rad > 0 and trk.pipeline.hough.refine_angle_cell_rad == 0
    e_h, e_t = hyb.process(frames[0]), trk.process(frames[0])
    coarse = ctx.config.hybrid.hough.model_copy(update={"refine_angle_cell_deg": 0.0})
    mine = ctx.config.hybrid.model_copy(update={"orientation_end_splits": 4, "hough": coarse, "suspect_arc_ratio": 1.4})
    want = HybridPipeline(ctx.map, PROFILE, mine).feasible_set(frames[0])
    assert e_t.status == e_h.status == "ok"
    assert abs(e_t.polygon.area - polygon_area(want.polygon)) < 1e-9
    assert abs(e_t.polygon.area - e_h.polygon.area) > 1e-6  # not hybrid's cached set


def _bare_frame(moments=None, odometry=None, sigma=None, pose=None, set_prior=None, carried=None, terms=None):
    from hybridloc_cli.geometry.polygon import box_vertices, halfplanes_of_polygon
    from hybridloc_cli.methods.hybrid.track import _WindowFrame

    poly = box_vertices(-50.0, -50.0, 50.0, 50.0)
    fr = _WindowFrame(poly, halfplanes_of_polygon(poly), -4.0, 4.0, moments, odometry, sigma,
                      np.zeros(3) if pose is None else np.asarray(pose, float), terms, set_prior)
    fr.carried = carried
    return fr


def test_the_carried_prior_is_the_first_poses_information_moved_through_the_odometry():
    """When the first frame leaves the window, the prior it leaves on the second pose is the information of the
    second pose in the two-frame problem {frame 0's lines (its facades' map errors marginalised over its own
    points), its set and carried priors, the odometry 0 → 1}: the inverse of that joint problem's marginal
    covariance of pose 1, computed here from the full joint matrix."""
    from hybridloc_cli.methods.hybrid.bounded_lm import Problem
    from hybridloc_cli.methods.hybrid.track import (
        _coupled_form,
        _du_dpose,
        _odometry_jacobians,
        carried_prior,
        facade_terms,
    )

    rng = np.random.default_rng(5)
    m = 60
    g = np.r_[0, 1, 2, rng.integers(0, 3, m - 3)]
    ang = rng.uniform(-np.pi, np.pi, 3)
    pb = Problem(rng.normal(0, 10, (m, 2)), np.c_[np.cos(ang), np.sin(ang)][g], rng.normal(0, 5, m), g,
                 rng.normal(0, 6, m), (0.05, 0.6, 0.03), None, None, np.array([4, 8, 15]))
    mom, terms = facade_terms(pb)
    p0, p1 = np.array([1.0, -2.0, 0.3]), np.array([2.1, -1.4, 0.33])
    sig = np.array([0.03, 0.03, 0.002])
    prior0 = (p0 + 0.1, np.diag([4.0, 9.0, 100.0]))
    carried0 = (p0 - 0.05, np.diag([25.0, 1.0, 400.0]))
    frames = [_bare_frame(mom, pose=p0, set_prior=prior0, carried=carried0, terms=terms),
              _bare_frame(None, odometry=np.array([0.9, 0.2, 0.03]), sigma=sig, pose=p1)]
    mean, info = carried_prior(frames)
    np.testing.assert_allclose(mean, p1)
    # the joint information of (p0, p1): frame 0 alone (lines + both priors), then the odometry factor
    D = _du_dpose(p0[None, 2])[0]
    Q = _coupled_form(frames[:1], mom[None])[0, :, 0, :]
    H = np.zeros((6, 6))
    H[:3, :3] = D.T @ Q @ D + prior0[1] + carried0[1]
    J = _odometry_jacobians(p0[None], p1[None], 1.0 / sig[None])[0]
    H += J.T @ J
    expected = np.linalg.inv(np.linalg.inv(H)[3:, 3:])
    np.testing.assert_allclose(info, expected, rtol=1e-6, atol=1e-6 * np.abs(expected).max())
    # without odometry between them nothing is carried
    frames[1].odometry = None
    assert carried_prior(frames) is None


def test_a_window_without_facades_keeps_what_the_frames_before_it_measured():
    """A window whose frames have no line residuals but the last one's set prior (a facade seen after a
    stretch without any): without the carried prior the chain floats and the set prior pulls every pose to
    its mean; with it the poses stay where the frames that slid out put them."""
    from hybridloc_cli.methods.hybrid.track import window_estimate

    still, sig = np.zeros(3), np.array([0.02, 0.02, 0.001])

    def frames(carry):
        out = [_bare_frame(carried=(np.zeros(3), np.diag([100.0, 100.0, 1e4])) if carry else None)]
        out += [_bare_frame(odometry=still, sigma=sig) for _ in range(8)]
        out.append(_bare_frame(odometry=still, sigma=sig,
                               set_prior=(np.array([3.0, 0.0, 0.0]), np.diag([0.4, 0.4, 100.0]))))
        return out

    floating = window_estimate(frames(False), 30)
    held = window_estimate(frames(True), 30)
    assert abs(floating[-1, 0] - 3.0) < 0.05  # pulled all the way to the set prior's mean
    assert abs(held[-1, 0]) < 0.2  # kept: information 100 (σ 0.1 m) against 0.4 (σ 1.6 m)


def test_the_tracker_leaves_a_carried_prior_when_its_window_slides():
    scene, frames = _drive(12, n=6)
    for carry in (True, False):
        cfg = RunConfig()
        cfg.hybrid_track.window, cfg.hybrid_track.carry_prior = 3, carry
        loc = METHODS["hybrid-track"](_ctx(scene, cfg), np.random.default_rng(0))
        for f in frames:
            est = loc.process(f)
            assert _contains(est, f.truth)
        first = loc.window[0]
        if carry:
            assert first.carried is not None and np.all(np.linalg.eigvalsh(first.carried[1]) > 0)
        else:
            assert all(f.carried is None for f in loc.window)
