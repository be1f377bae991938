"""``hybrid.corner_trim``: a line whose peak support holds returns of the perpendicular walls at its ends is
extracted again without them (``localizer.corner_returns``)."""

from __future__ import annotations

import numpy as np
import pytest
from boxworld import make_scene
from shapely.geometry import Point, Polygon

from hybridloc_cli.config import RunConfig
from hybridloc_cli.methods.hybrid.localizer import HybridPipeline, corner_returns
from hybridloc_cli.sensors import get_profile

PROFILE = get_profile("hdl64")


def _inside(seed: int, preset: str, **hybrid) -> bool:
    scene = make_scene(np.random.default_rng(seed), PROFILE)
    cfg = RunConfig()
    cfg.hybrid.hough.preset = preset
    for key, value in hybrid.items():
        setattr(cfg.hybrid, key, value)
    fs = HybridPipeline(scene.published, PROFILE, cfg.hybrid).feasible_set(scene.frame)
    t = scene.truth
    return (fs.status == "ok" and fs.theta.contains(t.yaw)
            and Polygon(fs.polygon + fs.origin).distance(Point(t.x, t.y)) <= 1e-3)


@pytest.mark.parametrize("seed", [132088829, 1310150277])
def test_a_short_walls_corner_returns_are_trimmed(monkeypatch, seed):
    """Random box worlds of the paper preset (`benchmarks/boxworld_sweep.py --preset paper`, session 34) with
    `crossing_share: peak`: a 5 m wall's line of 35–40 boxes, 9 + 4 of them on the walls at its corners,
    tilted out of the true heading. Trimmed, the set holds the truth; untrimmed it does not — with the step
    test's thresholds of session 34 (0.15 m, 0.3): since session 35's (0.10 m, 0.4) the step test splits
    1310150277's untrimmed line at the corner returns as well, and its set holds the truth either way."""
    import dataclasses

    from hybridloc_cli.methods.hybrid import localizer

    assert _inside(seed, "paper", crossing_share="peak", corner_trim=True)
    orig = localizer.hough_params
    monkeypatch.setattr(localizer, "hough_params",
                        lambda *a, **k: dataclasses.replace(orig(*a, **k), min_step_m=0.15, max_step_ratio=0.3))
    assert _inside(seed, "paper", crossing_share="peak", corner_trim=True)
    assert not _inside(seed, "paper", crossing_share="peak", corner_trim=False)


def _wall(rng, n: int, length: float, sigma: float) -> np.ndarray:
    """n boxes of a straight wall 10 m ahead (x = 10), along y, with noise ``sigma`` across it."""
    y = rng.uniform(-length / 2, length / 2, n)
    return np.column_stack([10.0 + rng.normal(0.0, sigma, n), y])


def test_a_straight_wall_is_never_trimmed():
    """300 random straight walls (3–40 m, 20–600 boxes, noise 5–50 mm, Gaussian or uniform, a normal up to 5°
    off the line's): no box is taken for another wall's, whatever the peak rule's tolerance."""
    rng = np.random.default_rng(0)
    for _ in range(300):
        n = int(rng.integers(20, 600))
        q = _wall(rng, n, rng.uniform(3.0, 40.0), rng.uniform(0.005, 0.05))
        if rng.random() < 0.5:
            q[:, 0] = 10.0 + rng.uniform(-0.05, 0.05, n)
        alpha = np.pi + np.deg2rad(rng.uniform(-5.0, 5.0))
        for peak_fraction in (0.95, 0.98):
            assert corner_returns(q, alpha, peak_fraction) is None


def test_the_perpendicular_walls_returns_at_an_end_are_found():
    """A 6 m wall (150 boxes, 1 cm noise) and, at its end y = 3, 12 returns of the perpendicular wall going back
    from the corner (x = 10.02 … 10.4): the returns more than 0.1 m off the wall are found, no wall box is; with
    fewer of them than the peak rule tolerates nothing is trimmed."""
    rng = np.random.default_rng(1)
    wall = _wall(rng, 150, 6.0, 0.01)
    side = np.column_stack([np.linspace(10.02, 10.4, 12), 3.0 + rng.normal(0.0, 0.01, 12)])
    q = np.vstack([wall, side])
    bad = corner_returns(q, np.pi, 0.95)
    assert bad is not None
    assert not bad[:150].any()
    off = side[:, 0] - 10.0
    assert bad[150:][off > 0.13].all() and not bad[150:][off < 0.07].any()
    assert corner_returns(np.vstack([wall, side[-2:]]), np.pi, 0.95) is None  # 2 of 152: tolerated


def _corner_returns_numpy(q, alpha, peak_fraction):
    """The rule of ``corner_returns`` written with numpy (its implementation before it was compiled): the
    reference the compiled batch is compared with."""
    from hybridloc_cli.methods.hybrid.localizer import TRIM_END, TRIM_MIN_BOXES, TRIM_MIN_M, TRIM_SIGMAS, _tls_normal

    n = len(q)
    if n < TRIM_MIN_BOXES:
        return None
    s = q @ np.array([-np.sin(alpha), np.cos(alpha)])
    lo, hi = np.quantile(s, [TRIM_END, 1.0 - TRIM_END])
    mid = (s > lo) & (s < hi)
    if np.count_nonzero(mid) < TRIM_MIN_BOXES // 2:
        return None
    c0 = q[mid].mean(axis=0)
    res = (q - c0) @ _tls_normal(q[mid] - c0)
    spread = 1.4826 * float(np.median(np.abs(res[mid] - np.median(res[mid]))))
    bad = ~mid & (np.abs(res) > max(TRIM_SIGMAS * spread, TRIM_MIN_M))
    return bad if np.count_nonzero(bad) > (1.0 - peak_fraction) * n else None


def test_the_compiled_batch_marks_what_the_numpy_rule_marks():
    """200 random lines in one call of ``corner_returns_many`` — walls of 5–400 boxes (some below the minimum),
    half with 0–30 returns of a perpendicular wall at one or both ends, turned anywhere around the sensor — mark the
    same boxes per line as the rule written with numpy, and a line that does not fire marks none."""
    from hybridloc_cli.methods.hybrid.localizer import corner_returns_many

    rng = np.random.default_rng(7)
    pts, supports, alphas, expect = [], [], [], []
    base = 0
    for _ in range(200):
        n = int(rng.integers(5, 400))
        q = _wall(rng, n, rng.uniform(2.0, 30.0), rng.uniform(0.003, 0.04))
        if rng.random() < 0.5:
            for end in rng.choice([-1, 1], size=int(rng.integers(1, 3)), replace=False):
                k = int(rng.integers(0, 30))
                y_end = end * np.abs(q[:, 1]).max()
                q = np.vstack([q, np.column_stack([10.0 + rng.uniform(0.0, 0.6, k), y_end + rng.normal(0, 0.01, k)])])
        turn = rng.uniform(-np.pi, np.pi)  # anywhere around the sensor
        c, s = np.cos(turn), np.sin(turn)
        q = q @ np.array([[c, s], [-s, c]])
        alpha = turn + np.pi + np.deg2rad(rng.uniform(-2.0, 2.0))
        idx = base + rng.permutation(len(q))
        pts.append(q)
        supports.append(idx)
        alphas.append(alpha)
        expect.append((alpha, idx))
        base += len(q)
    centre = np.vstack(pts)
    for peak_fraction in (0.95, 0.98):
        bad, fired = corner_returns_many(centre, supports, np.array(alphas), peak_fraction)
        at = np.r_[0, np.cumsum([len(s) for s in supports])]
        n_fired = 0
        for i, (alpha, idx) in enumerate(expect):
            ref = _corner_returns_numpy(centre[idx], alpha, peak_fraction)
            mine = bad[at[i]:at[i + 1]]
            assert fired[i] == (ref is not None)
            assert np.array_equal(mine, ref if ref is not None else np.zeros(len(idx), dtype=bool))
            n_fired += bool(fired[i])
        assert 20 <= n_fired <= 180  # both kinds of line are in the draw
