"""The EKF's wall lines (features/lines2d.py, methods/ekf_lines.py) and the scan-matched association and
pose measurement (methods/align.py) that the laser logs use."""

from __future__ import annotations

import numpy as np
import pytest
from shapely.geometry import Point, box

from hybridloc_cli.config import build_config
from hybridloc_cli.features.lines2d import LineParams, ScanLines, extract_lines, line_covariance
from hybridloc_cli.features.scan2d import Beams
from hybridloc_cli.methods.align import align_scan, pose_distribution
from hybridloc_cli.methods.ekf_lines import LineObserver, line_model
from hybridloc_cli.methods.likelihood import LikelihoodField, LikelihoodParams
from hybridloc_cli.simulation.indoor_world import cast_rays, wall_segments
from hybridloc_cli.types import wrap_angle

# an asymmetric room with a pillar and an alcove (as tests/test_ekf_logs.py)
FREE = box(0, 0, 9, 6).difference(box(3.0, 2.0, 3.6, 2.6)).union(box(9, 4, 11, 6))
A1, A2 = wall_segments(FREE)
ANG = np.deg2rad(np.arange(-90.0, 90.5, 0.5))  # a 361-beam SICK-like scan
PARAMS = LikelihoodParams(
    resolution_m=0.05, sigma_hit_m=0.2, z_hit=0.5, z_rand=0.5, max_distance_m=2.0, z_max_m=16.0
)
LOG_EKF = build_config({"ekf": {"use_lines": True, "min_range_m": 0.1, "max_range_m": 20.0}}).ekf


def _outward(a1, a2):
    """Normals of wall_segments' walls towards the free space (the side the laser sees them from)."""
    d = (a2 - a1) / np.linalg.norm(a2 - a1, axis=1, keepdims=True)
    n = np.c_[d[:, 1], -d[:, 0]]
    mid = 0.5 * (a1 + a2)
    inside = np.array([FREE.contains(Point(*(m + 0.02 * k))) for m, k in zip(mid, n, strict=True)])
    return np.where(inside[:, None], n, -n)


OUT = _outward(A1, A2)


def _beams(pose, a1=A1, a2=A2, noise=0.01, seed=0, ang=ANG):
    r, _ = cast_rays(pose[:2], np.c_[np.cos(pose[2] + ang), np.sin(pose[2] + ang)], a1, a2, max_range=16)
    r = r + np.random.default_rng(seed).normal(0, noise, len(r))
    return Beams(ang.copy(), r, full_circle=False)


def _world_lines(lines: ScanLines, pose):
    """(K,) ρ and φ of scan lines moved into the world by ``pose``."""
    phi = wrap_angle(lines.phi + pose[2])
    n = np.c_[np.cos(phi), np.sin(phi)]
    return lines.rho + n @ np.asarray(pose[:2]), phi


def _on_wall(lines: ScanLines, pose, tol_m=0.03, tol_deg=1.0):
    """(K, N) bool: scan line k lies on wall n (both end points, moved into the world, within ``tol_m`` of the
    wall's line and the directions within ``tol_deg``)."""
    e0, e1 = lines.endpoints()
    c, s = np.cos(pose[2]), np.sin(pose[2])
    R = np.array([[c, -s], [s, c]])
    w0, w1 = e0 @ R.T + pose[:2], e1 @ R.T + pose[:2]
    wr, wp = _wall_lines()
    n = np.c_[np.cos(wp), np.sin(wp)]
    _, phi = _world_lines(lines, pose)
    d0 = np.abs(w0 @ n.T - wr[None])
    d1 = np.abs(w1 @ n.T - wr[None])
    dphi = np.abs(wrap_angle(phi[:, None] - wp[None]))
    return (d0 < tol_m) & (d1 < tol_m) & (dphi < np.deg2rad(tol_deg))


def _wall_lines():
    """(N,) ρ and φ of every wall (normal from free space into the wall), world frame."""
    n = -OUT
    return np.einsum("kd,kd->k", n, A1), np.arctan2(n[:, 1], n[:, 0])


@pytest.mark.parametrize("pose", [(2.2, 1.3, 0.4), (6.5, 4.1, -2.6), (1.0, 4.8, -1.2), (8.0, 1.0, 2.0)])
def test_every_extracted_line_lies_on_a_wall(pose):
    """A 361-beam scan with 1 cm noise: at least 3 lines, each on a wall — within 10 cm / 3° of it (end points
    to the wall's line, directions), and the wall's (ρ, φ) inside the line's 99.9 % covariance ellipse (what
    the EKF's gate relies on)."""
    pose = np.array(pose)
    lines = extract_lines(_beams(pose), LineParams.from_config(LOG_EKF))
    assert len(lines) >= 3
    on = _on_wall(lines, pose, 0.1, 3.0)
    assert on.any(axis=1).all()
    C = line_covariance(lines, LOG_EKF.line_sigma_m, LOG_EKF.line_max_points)
    h, _ = line_model(pose, -OUT, A1, 0.0)
    for k in range(len(lines)):
        e = np.c_[lines.rho[k] - h[:, 0], wrap_angle(lines.phi[k] - h[:, 1])]
        m2 = np.einsum("ni,ij,nj->n", e, np.linalg.inv(C[k]), e)
        assert m2[on[k]].min() < 13.8
    assert np.all(lines.rho > 0) and np.all(lines.t1 - lines.t0 >= LOG_EKF.line_min_length_m)


def test_the_line_covariance_is_calibrated_for_independent_noise():
    """Over 300 noisy scans of one wall the (ρ, φ) errors' squared Mahalanobis distance under
    line_covariance (no correlation cap, no σ floor) averages 2 (χ² with 2 dof) — and the capped default
    covariance, which the EKF uses, is wider."""
    a1, a2 = np.array([[-3.0, 2.0]]), np.array([[4.0, 2.5]])
    n = np.array([-(a2 - a1)[0, 1], (a2 - a1)[0, 0]])
    n /= np.linalg.norm(n)
    rho0, phi0 = float(n @ a1[0]), float(np.arctan2(n[1], n[0]))
    params = LineParams(median_window=1, split_tolerance_m=0.2, min_points=8, min_length_m=0.5, max_rms_m=0.1)
    m2, wider = [], []
    for seed in range(300):
        lines = extract_lines(_beams(np.zeros(3), a1, a2, noise=0.02, seed=seed), params)
        assert len(lines) == 1
        e = np.array([lines.rho[0] - rho0, wrap_angle(lines.phi[0] - phi0)])
        C = line_covariance(lines, sigma_m=1e-9, max_points=10**6)[0]
        m2.append(e @ np.linalg.solve(C, e))
        wider.append(np.linalg.det(line_covariance(lines, 0.02, 20)[0]) > np.linalg.det(C))
    # the fit's RMS (not the true σ) enters, which makes the mean slightly larger than 2
    assert 1.6 < np.mean(m2) < 2.6
    assert all(wider)


def test_line_model_jacobian_matches_finite_differences():
    rng = np.random.default_rng(3)
    normal = rng.normal(size=(5, 2))
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    point = rng.uniform(-5, 5, size=(5, 2))
    x = np.array([0.3, -0.7, 0.9])
    h, J = line_model(x, normal, point, lever_arm_m=0.25)
    for k in range(3):
        dx = np.zeros(3)
        dx[k] = 1e-6
        hp, _ = line_model(x + dx, normal, point, 0.25)
        hm, _ = line_model(x - dx, normal, point, 0.25)
        num = (hp - hm) / 2e-6
        num[:, 1] = wrap_angle(hp[:, 1] - hm[:, 1]) / 2e-6
        assert np.allclose(J[:, :, k], num, atol=1e-6)


@pytest.mark.parametrize("seed", range(6))
def test_lines_are_associated_with_their_own_wall_from_an_offset_prediction(seed):
    """Prediction 0.3 m and 6° off the truth, P covering it: every associated scan line is paired with a wall
    whose line is the one the scan line truly lies on (within 3 cm / 1° at the true pose)."""
    rng = np.random.default_rng(seed)
    pose = np.array([rng.uniform(0.8, 8.2), rng.uniform(0.8, 5.2), rng.uniform(-np.pi, np.pi)])
    if FREE.exterior.distance(Point(*pose[:2])) < 0.5:
        pose[:2] = (1.5, 1.5)
    if box(2.6, 1.6, 4.0, 3.0).contains(Point(*pose[:2])):
        pose[:2] = (6.0, 3.0)
    lines = extract_lines(_beams(pose, seed=seed), LineParams.from_config(LOG_EKF))
    obs = LineObserver(A1, A2, OUT, LOG_EKF)
    off = np.array([0.3 * np.cos(seed), 0.3 * np.sin(seed), np.deg2rad(6.0)])
    P = np.diag([0.2**2, 0.2**2, np.deg2rad(5.0) ** 2])
    m = obs.measure(pose + off, P, lines)
    assert m is not None and len(m) >= 2
    on = _on_wall(lines, pose)
    assert all(on[i, j] for i, j in m.pairs)
    # the update from the prediction moves towards the truth
    nu, H, R = m.linearise(pose + off)
    step = P @ H.T @ np.linalg.solve(H @ P @ H.T + R, nu)
    after = pose + off + step
    assert abs(wrap_angle(after[2] - pose[2])) < np.deg2rad(1.0)


def test_the_scan_matched_covariance_is_long_along_a_corridor():
    """In a 30 m × 2 m corridor the sampled covariance of the scan's pose is wide along it and narrow across."""
    corridor = box(0, 0, 30, 2)
    a1, a2 = wall_segments(corridor)
    field = LikelihoodField.from_segments(a1, a2, PARAMS)
    pose = np.array([15.0, 1.0, 0.05])
    b = _beams(pose, a1, a2)
    xy = np.c_[b.ranges * np.cos(b.angles), b.ranges * np.sin(b.angles)][np.isfinite(b.ranges)][::6]
    mean, cov = pose_distribution(field, xy, pose)
    # along: near the window's own σ (uniform over ±0.3 m: 0.17 m); across: the beams' fit
    assert np.sqrt(cov[0, 0]) > 0.12 and np.sqrt(cov[0, 0]) > 2 * np.sqrt(cov[1, 1])
    assert np.sqrt(cov[1, 1]) < 0.08 and abs(mean[1] - 1.0) < 0.05
    along = np.sqrt(cov[0, 0])
    # in the asymmetric room every direction is constrained, and the mean is on the truth
    field = LikelihoodField.from_segments(A1, A2, PARAMS)
    pose = np.array([2.2, 1.3, 0.4])
    b = _beams(pose)
    xy = np.c_[b.ranges * np.cos(b.angles), b.ranges * np.sin(b.angles)][np.isfinite(b.ranges)][::6]
    mean, cov = pose_distribution(field, xy, pose + np.array([0.1, -0.1, 0.02]))
    assert np.linalg.eigvalsh(cov[:2, :2]).max() ** 0.5 < 0.8 * along
    assert np.hypot(*(mean[:2] - pose[:2])) < 0.05 and abs(mean[2] - pose[2]) < np.deg2rad(1.0)


def test_the_map_alignment_prefers_the_pose_the_prediction_supports():
    """A square room fits a scan equally well turned by 90°: with the prediction's Gaussian in the score the
    search returns the truth (the prediction 25° off with σ 30°), not a turned copy."""
    square = box(0, 0, 6, 6)
    a1, a2 = wall_segments(square)
    field = LikelihoodField.from_segments(a1, a2, PARAMS)
    ang = np.deg2rad(np.arange(-180.0, 180.0, 1.0))
    for yaw in np.deg2rad([10.0, 55.0, -120.0]):
        pose = np.array([3.0, 3.0, yaw])
        b = _beams(pose, a1, a2, ang=ang)
        xy = np.c_[b.ranges * np.cos(b.angles), b.ranges * np.sin(b.angles)][::6]
        pred = pose + np.array([0.1, -0.1, np.deg2rad(25.0)])
        P = np.diag([0.2**2, 0.2**2, np.deg2rad(30.0) ** 2])
        a = align_scan(field, xy, (2.0, 2.0, 4.0, 4.0), float(pred[2]), np.deg2rad(120.0),
                       prior=(pred, np.linalg.inv(P)), exponent=0.25)
        assert abs(np.rad2deg(wrap_angle(a.pose[2] - yaw))) < 1.5
        assert np.hypot(*(a.pose[:2] - pose[:2])) < 0.1
