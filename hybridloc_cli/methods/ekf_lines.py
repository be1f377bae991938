"""Wall-line measurements of the ``ekf`` (``ekf.use_lines``): scan lines matched to the map's wall segments.

Beyond the fusion paper, whose LiDAR feature is the corner: on 180–361-beam indoor scans a corner is seen in
a fraction of the frames, and between two corner matches the odometry's drift grows unchecked (docs/indoor.md
"The EKF on the corrected logs"). A wall line is seen in nearly every frame. Measurement (Arras & Siegwart
1997): a scan line in Hesse form ``(ρ, φ)`` in the sensor frame (:mod:`~hybridloc_cli.features.lines2d`),
and for a map segment with unit normal n = (cos φ_m, sin φ_m) pointing from free space into the wall (the
reverse of the map's outward normal) and a point a on it, at sensor position p and heading θ

    ρ = n·(a − p),   φ = φ_m − θ.

It fixes the position across the wall and the heading, not the position along it — that comes from the
other walls, the corners and the odometry. Association per scan line, at the prediction: the map segments
whose front the sensor is on, within range, whose extent overlaps the scan line's (its end points moved into
the map by the predicted pose; ``line_overlap_tolerance_m`` of slack for the predicted pose's error), and whose
innovation passes the Mahalanobis gate; the nearest in Mahalanobis distance is taken. Several scan lines may
match one map segment (a wall broken by an occlusion).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.stats import chi2

from ..config.methods import EKFConfig
from ..features.lines2d import ScanLines, line_covariance
from ..types import wrap_angle
from .ekf import segments_near


def line_model(
    x: np.ndarray, normal: np.ndarray, point: np.ndarray, lever_arm_m: float
) -> tuple[np.ndarray, np.ndarray]:
    """Predicted (ρ, φ) of map lines in the sensor frame and their Jacobians.

    Parameters
    ----------
    x
        (3,) state (x m, y m, yaw rad); the sensor sits ``lever_arm_m`` ahead of it along its yaw.
    normal
        (k, 2) unit normals from free space into the wall (local frame).
    point
        (k, 2) a point of each line (local frame, m).

    Returns
    -------
    tuple
        ((k, 2) predicted (ρ m, φ rad), (k, 2, 3) Jacobians).
    """
    th = float(x[2])
    c, s = np.cos(th), np.sin(th)
    p = np.array([x[0] + lever_arm_m * c, x[1] + lever_arm_m * s])
    rho = np.einsum("kd,kd->k", normal, point - p)
    phi = wrap_angle(np.arctan2(normal[:, 1], normal[:, 0]) - th)
    h = np.stack([rho, phi], axis=1)
    J = np.zeros((len(rho), 2, 3))
    J[:, 0, 0] = -normal[:, 0]
    J[:, 0, 1] = -normal[:, 1]
    J[:, 0, 2] = -(normal[:, 0] * (-lever_arm_m * s) + normal[:, 1] * (lever_arm_m * c))
    J[:, 1, 2] = -1.0
    return h, J


@dataclass(frozen=True)
class LineMeasurement:
    """The matched lines of one frame: ``pairs`` (k, 2) (scan line, map segment), ``z`` (k, 2) observed (ρ, φ),
    ``R`` (k, 2, 2) their noise (fit + map)."""

    pairs: np.ndarray
    z: np.ndarray
    R: np.ndarray
    observer: LineObserver

    def __len__(self) -> int:
        return len(self.pairs)

    def linearise(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """((2k,) innovation, (2k, 3) Jacobian, (2k, 2k) block-diagonal noise) at state ``x``."""
        obs = self.observer
        j = self.pairs[:, 1]
        h, J = line_model(x, obs.normal[j], obs.a1[j], obs.cfg.lever_arm_m)
        nu = self.z - h
        nu[:, 1] = wrap_angle(nu[:, 1])
        k = len(nu)
        R = np.zeros((k, 2, k, 2))
        R[np.arange(k), :, np.arange(k), :] = self.R
        return nu.reshape(2 * k), J.reshape(2 * k, 3), R.reshape(2 * k, 2 * k)


class LineObserver:
    """Gated association of scan lines with the map's wall segments (see the module docstring).

    Parameters
    ----------
    a1, a2
        (N, 2) wall segments in the filter's local frame (m).
    outward
        (N, 2) their outward normals (towards the space the laser sees them from).
    cfg
        The ``ekf`` configuration (``line_*`` keys, ``gate_chi2``, ranges, lever arm).
    """

    def __init__(self, a1: np.ndarray, a2: np.ndarray, outward: np.ndarray, cfg: EKFConfig) -> None:
        self.a1 = np.asarray(a1, dtype=float).reshape(-1, 2)
        self.a2 = np.asarray(a2, dtype=float).reshape(-1, 2)
        self.normal = -np.asarray(outward, dtype=float).reshape(-1, 2)
        seg = self.a2 - self.a1
        self.length = np.linalg.norm(seg, axis=1)
        self.dir = seg / np.maximum(self.length, 1e-12)[:, None]
        self.cfg = cfg
        self.gate = float(chi2.ppf(chi2.cdf(cfg.gate_chi2, 2), 2))
        self.map_cov = np.diag([cfg.line_map_sigma_m**2, np.deg2rad(cfg.line_map_sigma_deg) ** 2])
        self._lo = np.minimum(self.a1, self.a2)
        self._hi = np.maximum(self.a1, self.a2)

    def candidates(self, p: np.ndarray) -> np.ndarray:
        """Indices of the segments whose front faces the sensor position ``p`` and that lie within range."""
        if len(self.a1) == 0:
            return np.zeros(0, dtype=np.int64)
        near = segments_near(self._lo, self._hi, p, self.cfg.max_range_m)
        front = np.einsum("kd,kd->k", self.normal[near], self.a1[near] - p) > 0.0
        return near[front]

    def measure(self, x: np.ndarray, P: np.ndarray, lines: ScanLines) -> LineMeasurement | None:
        """Associate the scan's lines with map segments at the predicted state ``x`` (covariance ``P``)."""
        if len(lines) == 0:
            return None
        cfg = self.cfg
        th = float(x[2])
        c, s = np.cos(th), np.sin(th)
        p = np.array([x[0] + cfg.lever_arm_m * c, x[1] + cfg.lever_arm_m * s])
        cand = self.candidates(p)
        if len(cand) == 0:
            return None
        h, J = line_model(x, self.normal[cand], self.a1[cand], cfg.lever_arm_m)  # (M, 2), (M, 2, 3)
        z = np.stack([lines.rho, lines.phi], axis=1)  # (K, 2)
        Rz = line_covariance(lines, cfg.line_sigma_m, cfg.line_max_points) + self.map_cov  # (K, 2, 2)
        nu = z[:, None, :] - h[None, :, :]
        nu[..., 1] = wrap_angle(nu[..., 1])
        S = (J @ P @ np.swapaxes(J, 1, 2))[None, :, :, :] + Rz[:, None, :, :]  # (K, M, 2, 2)
        det = S[..., 0, 0] * S[..., 1, 1] - S[..., 0, 1] * S[..., 1, 0]
        m2 = (S[..., 1, 1] * nu[..., 0] ** 2 - 2 * S[..., 0, 1] * nu[..., 0] * nu[..., 1]
              + S[..., 0, 0] * nu[..., 1] ** 2) / det
        # overlap along the map segment of the scan line moved into the map by the predicted pose
        e0, e1 = lines.endpoints()
        Rm = np.array([[c, -s], [s, c]])
        w0, w1 = e0 @ Rm.T + p, e1 @ Rm.T + p  # (K, 2)
        d, a = self.dir[cand], self.a1[cand]  # (M, 2)
        u0 = np.einsum("md,kmd->km", d, w0[:, None, :] - a[None])
        u1 = np.einsum("md,kmd->km", d, w1[:, None, :] - a[None])
        lo, hi = np.minimum(u0, u1), np.maximum(u0, u1)
        overlap = np.minimum(hi, self.length[cand][None]) - np.maximum(lo, 0.0)
        ok = (m2 <= self.gate) & (overlap >= -cfg.line_overlap_tolerance_m)
        cost = np.where(ok, m2, np.inf)
        best = np.argmin(cost, axis=1)
        rows = np.flatnonzero(np.isfinite(cost[np.arange(len(z)), best]))
        if len(rows) == 0:
            return None
        cols = cand[best[rows]]
        return LineMeasurement(np.stack([rows, cols], axis=1), z[rows], Rz[rows], self)


def line_observer_from_map(bmap, origin: np.ndarray, cfg: EKFConfig) -> LineObserver:
    """The map's wall segments (local frame ``map − origin``) ready for line matching."""
    return LineObserver(bmap.facades.a1 - origin, bmap.facades.a2 - origin, bmap.facades.normal, cfg)


__all__ = ["LineMeasurement", "LineObserver", "line_model", "line_observer_from_map"]
