"""``ekf``: the fusion paper's feature EKF, outdoors (LiDAR corners of buildings + GNSS).

Per frame (:meth:`EKFLocalizer.process`, Algorithm 1 of the fusion paper):

1. **predict** the state (x, y, yaw) of the LiDAR origin with the odometry motion model
   (:func:`~hybridloc_cli.methods.motion.propagate_increment`); where the frame has a yaw rate (IMU),
   its increment ``wu·dt`` first conditions the odometry increment (:func:`~.motion.fuse_yaw_rate`);
2. **features**: the scan as a planar scan (nearest return per azimuth in a height band), median filter, ABP
   clusters, L-shapes → corners (:mod:`hybridloc_cli.features.corners`, Eq. 5–9);
3. **correct** twice from the same prediction: with the corners matched to the map's corners
   (:class:`CornerObserver`, measurement model Eq. 10) → X_Lidar, P_Lidar; with the second pose source
   (:class:`PoseSource`: GNSS outdoors, the camera's QR landmarks indoors, Eq. 11) → X_2, P_2;
4. **fuse** the two state vectors (:func:`fuse_states`, Eq. 12–14) with the disagreement switch: when the
   two positions are farther apart than ``disagreement_threshold_m`` (D_ther), the one that moved farther
   from the prediction is taken as the failed one and gets weight 0.

Reading of the paper where its text is ambiguous (also in docs/baselines.md):

* Eq. 10 writes the pose given a corner of known map position (x^L, y^L), its measured range r and angle
  θ_L: ``x = x^L − r cos(θ_L + θ) − L_h cos θ`` (and y). Its inverse is the range–bearing model
  ``r = ‖c − p‖, θ_L = atan2(c − p) − θ`` with ``p = (x, y) + L_h (cos θ, sin θ)``, which is what the
  update linearises (the EKF needs z = h(x)). Eq. 10c ties the heading to "the known angle of the corner
  feature": we measure the orientation β of the L in the sensor frame, whose map orientation β_m is known,
  so ``β = β_m − θ`` is a third component (``use_corner_orientation``).
* Eq. 13's R is the 2 × 2 matrix of the traces of the (cross-)covariances. The two corrected states share
  the prediction, so their cross-covariance is ``(I − K₁H₁) P⁻ (I − K₂H₂)ᵀ`` (not zero); the weights are
  clipped to [0, 1] as the paper states they lie there.
* The switch calls the estimate "of higher Euclidean norm" the failed one; a norm of absolute coordinates
  depends on the origin, so we take the norm of each estimate's displacement from the prediction.
* The map's corners carry the map's position bound: a corner's position σ is
  ``sqrt(corner_sigma_m² + pos_bound_m²/3)`` (the variance of a uniform error within ± pos_bound_m), its
  orientation σ likewise with ``angle_bound_rad``.

The filter works in a local frame (map minus the first prior's centre) and writes absolute coordinates.
"""

from __future__ import annotations

import abc
import logging
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from scipy.linalg import block_diag
from scipy.optimize import linear_sum_assignment
from scipy.stats import chi2

from ..config.methods import EKFConfig
from ..features.corners import CornerParams, Corners, extract_corners, map_corners
from ..features.lines2d import LineParams, ScanLines, extract_lines
from ..features.scan2d import project_scan
from ..types import Estimate, Frame, wrap_angle
from .base import Localizer, MethodContext
from .motion import fuse_yaw_rate, increment_covariance, propagate_increment

log = logging.getLogger(__name__)


# ---- EKF algebra -------------------------------------------------------------------------------------
_TWO_PI = 2.0 * math.pi


def _wrap(a: float) -> float:
    """A scalar angle wrapped to (−π, π] (``types.wrap_angle`` for one float, without the array machinery:
    the filter wraps a few scalars per iteration)."""
    w = math.fmod(a + math.pi, _TWO_PI)
    if w < 0.0:
        w += _TWO_PI
    w -= math.pi
    return w + _TWO_PI if w <= -math.pi else w


@dataclass(frozen=True)
class Update:
    """Result of one EKF correction: state (3,), covariance (3, 3), gain K (3, m) and Jacobian H (m, 3)."""

    x: np.ndarray
    P: np.ndarray
    K: np.ndarray
    H: np.ndarray

    def error_map(self) -> np.ndarray:
        """(3, 3) ``I − K H``: how the prediction's error enters this estimate's error."""
        return np.eye(3) - self.K @ self.H


def ekf_update(
    x: np.ndarray,
    P: np.ndarray,
    innovation: np.ndarray,
    H: np.ndarray,
    R: np.ndarray,
) -> Update:
    """One (extended) Kalman correction in Joseph form.

    Parameters
    ----------
    x
        (3,) predicted state (x m, y m, yaw rad).
    P
        (3, 3) predicted covariance.
    innovation
        (m,) ``z − h(x)``, angular components already wrapped.
    H
        (m, 3) Jacobian of h at x.
    R
        (m, m) measurement noise covariance.

    Returns
    -------
    Update
        Corrected state (yaw wrapped), covariance ``(I − KH) P (I − KH)ᵀ + K R Kᵀ``, gain, Jacobian.
    """
    K = _gain(P, H, R)
    x_new = np.asarray(x, dtype=float) + K @ innovation
    x_new[2] = _wrap(x_new[2])
    return Update(x_new, _joseph(P, K, H, R), K, H)


def _gain(P: np.ndarray, H: np.ndarray, R: np.ndarray) -> np.ndarray:
    """(3, m) Kalman gain ``P Hᵀ (H P Hᵀ + R)⁻¹``."""
    PHt = P @ H.T
    return np.linalg.solve(H @ PHt + R, PHt.T).T  # S is symmetric: K = (S⁻¹ H P)ᵀ


def _joseph(P: np.ndarray, K: np.ndarray, H: np.ndarray, R: np.ndarray) -> np.ndarray:
    """(3, 3) Joseph-form covariance ``(I − KH) P (I − KH)ᵀ + K R Kᵀ``, symmetrised."""
    A = np.eye(3) - K @ H
    P_new = A @ P @ A.T + K @ R @ K.T
    return 0.5 * (P_new + P_new.T)


def iterated_update(
    x: np.ndarray,
    P: np.ndarray,
    linearise,
    iterations: int,
) -> Update:
    """Iterated EKF correction (Gauss–Newton on the MAP cost; Bell & Cathey 1993).

    ``linearise(x_i)`` returns ``(z − h(x_i), H_i, R)`` (angular innovation components wrapped). Each
    iteration re-linearises at ``x_{i+1} = x⁻ + K_i (z − h(x_i) − H_i (x⁻ − x_i))``; one iteration is the
    plain EKF update. The covariance is the Joseph form at the last linearisation point.

    Parameters
    ----------
    x, P
        (3,) predicted state and (3, 3) covariance.
    linearise
        Callable (3,) → ((m,), (m, 3), (m, m)).
    iterations
        ≥ 1.
    """
    x = np.asarray(x, dtype=float)
    xi = x.copy()
    for _ in range(max(1, int(iterations))):
        nu, H, R = linearise(xi)
        d = x - xi
        d[2] = _wrap(d[2])
        K = _gain(P, H, R)
        x_new = x + K @ (nu - H @ d)
        x_new[2] = _wrap(x_new[2])
        step = x_new - xi
        xi = x_new
        if math.hypot(step[0], step[1]) < 1e-4 and abs(_wrap(step[2])) < 1e-6:
            break
    # the covariance of the last linearisation (Joseph form), computed once
    return Update(xi, _joseph(P, K, H, R), K, H)


@dataclass(frozen=True)
class Fusion:
    """Outcome of :func:`fuse_states`: state, covariance, the weights α and whether the switch fired."""

    x: np.ndarray
    P: np.ndarray
    alpha: np.ndarray
    switched: bool
    distance_m: float


def fuse_states(
    xs: Sequence[np.ndarray],
    Ps: Sequence[Sequence[np.ndarray]],
    x_pred: np.ndarray,
    threshold_m: float,
    positions: tuple[np.ndarray, np.ndarray] | None = None,
) -> Fusion:
    """Robust state-vector fusion of two estimates (fusion paper Eq. 12–14 and Algorithm 1, lines 26–38).

    Parameters
    ----------
    xs
        Two (3,) estimates X₁, X₂.
    Ps
        2 × 2 nested sequence of (3, 3) blocks: ``Ps[i][i]`` the covariance of X_i, ``Ps[i][j]`` the
        cross-covariance of X_i and X_j.
    x_pred
        (3,) the prediction both estimates were corrected from (for the switch).
    threshold_m
        D_ther: positions farther apart than this disagree.

    Returns
    -------
    Fusion
        ``X_C = Σ αᵢ Xᵢ`` (yaw as α-weighted wrapped offset), ``P_C = Σᵢⱼ αᵢ αⱼ Pᵢⱼ`` with
        ``α = R⁻¹e / (eᵀR⁻¹e)``, ``R = [tr Pᵢⱼ]`` (Eq. 13), clipped to [0, 1]; when the switch fires, the
        estimate that moved farther from the prediction gets α = 0.
    """
    x1, x2 = (np.asarray(v, dtype=float) for v in xs)
    # the positions the switch compares: the estimates' own, or (indoors) the poses each sensor measured
    # (Eq. 10 and Eq. 11, Algorithm 1 line 28), passed as ``positions``
    p1, p2 = (x1[:2], x2[:2]) if positions is None else (np.asarray(v, dtype=float)[:2] for v in positions)
    dist = float(np.hypot(*(p1 - p2)))
    switched = dist > threshold_m
    if switched:
        move = [np.hypot(*(v - x_pred[:2])) for v in (p1, p2)]
        alpha = np.array([0.0, 1.0]) if move[0] > move[1] else np.array([1.0, 0.0])
    else:
        Rm = np.array([[np.trace(Ps[i][j]) for j in range(2)] for i in range(2)])
        e = np.ones(2)
        try:
            ri = np.linalg.solve(Rm, e)
            alpha = ri / (e @ ri)
        except np.linalg.LinAlgError:
            alpha = np.array([0.5, 0.5])
        if not np.all(np.isfinite(alpha)):
            alpha = np.array([0.5, 0.5])
        alpha = np.clip(alpha, 0.0, 1.0)
        alpha = alpha / alpha.sum()
    x = alpha[0] * x1 + alpha[1] * x2
    x[2] = wrap_angle(x1[2] + alpha[1] * wrap_angle(x2[2] - x1[2]))
    P = sum(alpha[i] * alpha[j] * np.asarray(Ps[i][j]) for i in range(2) for j in range(2))
    return Fusion(x, 0.5 * (P + P.T), alpha, bool(switched), dist)


# ---- pose sources (the second sensor of the fusion) --------------------------------------------------
class PoseSource(abc.ABC):
    """A sensor that measures the full pose directly (GNSS outdoors, the camera's QR landmarks indoors).

    ``measure`` returns ``(z, R)`` — (3,) pose (x m, y m, yaw rad) in the filter's local frame and its (3, 3)
    covariance — or None when the sensor has nothing this frame. ``state``/``cov`` are the predicted state
    and covariance, for sources whose measurement depends on them (Eq. 11 uses the heading).
    """

    name: str = "pose"

    @abc.abstractmethod
    def measure(
        self, frame: Frame, state: np.ndarray, cov: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray] | None:
        """The pose measurement of this frame, or None."""

    def prepare(self, frame: Frame) -> None:
        """Called once per frame before the corner association (the indoor QR source decodes its image here:
        Eq. 9 selects the LiDAR corner nearest to the decoded code). Default: nothing."""
        return None


class GnssPoseSource(PoseSource):
    """The GNSS prior of each frame as a pose measurement.

    The prior bounds the error by ``pos_radius_m`` and ``yaw_radius_rad`` (DESIGN §3); the measurement's σ is
    ``sigma_scale`` × those radii (1/√3 = the σ of an error uniform within the bound).
    """

    name = "gnss"

    def __init__(self, origin: np.ndarray, sigma_scale: float) -> None:
        self.origin = np.asarray(origin, dtype=float)
        self.sigma_scale = float(sigma_scale)

    def measure(
        self, frame: Frame, state: np.ndarray, cov: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray] | None:
        p = frame.prior
        if p is None:
            return None
        z = np.array([p.x - self.origin[0], p.y - self.origin[1], p.yaw])
        s = self.sigma_scale
        R = np.diag([(s * p.pos_radius_m) ** 2, (s * p.pos_radius_m) ** 2, (s * p.yaw_radius_rad) ** 2])
        return z, R


def pose_update(x: np.ndarray, P: np.ndarray, z: np.ndarray, R: np.ndarray) -> Update:
    """Correction with a direct pose measurement (H = I)."""
    nu = np.asarray(z, dtype=float) - x
    nu[2] = _wrap(nu[2])
    return ekf_update(x, P, nu, np.eye(3), R)


# ---- corner measurements (the LiDAR of the fusion) ---------------------------------------------------
@dataclass(frozen=True)
class CornerMeasurement:
    """The corner measurement of one frame: matched pairs and their observed values.

    ``pairs``: (k, 2) (scan corner index, map corner index); ``z``: (k, d) observed (range m, bearing rad[,
    orientation rad]); :meth:`linearise` gives the stacked innovation, Jacobian and noise at any state.
    """

    pairs: np.ndarray
    z: np.ndarray
    observer: CornerObserver

    @cached_property
    def _map_corners(self) -> Corners:
        return self.observer.corners.subset(self.pairs[:, 1])

    def linearise(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """((k·d,) innovation z − h(x), (k·d, 3) Jacobian, (k·d, k·d) block-diagonal noise) at state ``x``."""
        obs = self.observer
        mc = self._map_corners
        h, J = corner_model(x, mc.xy, mc.bisector, obs.cfg.lever_arm_m, obs.dim == 3)
        nu = self.z - h
        nu[:, 1:] = wrap_angle(nu[:, 1:])
        k, d = nu.shape
        R = np.zeros((k, d, k, d))
        R[np.arange(k), :, np.arange(k), :] = obs.noise(h[:, 0])  # the (d, d) block of each feature
        return nu.reshape(k * d), J.reshape(k * d, 3), R.reshape(k * d, k * d)

    def __len__(self) -> int:
        return len(self.pairs)

    def implied_position(self, x: np.ndarray) -> np.ndarray:
        """(2,) Eq. 10: the position the matched corners imply at heading ``x[2]`` — each map corner minus its
        measured range/bearing rotated by the heading, minus the lever arm — averaged over the corners."""
        mc = self.observer.corners.subset(self.pairs[:, 1])
        th = float(x[2])
        a = self.z[:, 1] + th
        p = mc.xy - self.z[:, 0:1] * np.stack([np.cos(a), np.sin(a)], axis=1)
        p -= self.observer.cfg.lever_arm_m * np.array([np.cos(th), np.sin(th)])
        return p.mean(axis=0)


def corner_model(
    x: np.ndarray, corners_xy: np.ndarray, corners_beta: np.ndarray, lever_arm_m: float, with_beta: bool
) -> tuple[np.ndarray, np.ndarray]:
    """Predicted corner measurements and their Jacobians (inverse of the fusion paper's Eq. 10).

    Parameters
    ----------
    x
        (3,) state: LiDAR-origin pose (x m, y m, yaw rad) in the local frame.
    corners_xy
        (k, 2) map corners (local frame, m).
    corners_beta
        (k,) their orientation β_m (rad, map frame).
    lever_arm_m
        L_h: the sensor sits L_h ahead of the state's origin along its yaw.
    with_beta
        Include the orientation component.

    Returns
    -------
    tuple
        ((k, d) predicted (range m, bearing rad[, orientation rad]) in the sensor frame, (k, d, 3) Jacobians),
        d = 3 with orientation, else 2.
    """
    th = x[2]
    c, s = np.cos(th), np.sin(th)
    px, py = x[0] + lever_arm_m * c, x[1] + lever_arm_m * s
    dx = corners_xy[:, 0] - px
    dy = corners_xy[:, 1] - py
    q = dx * dx + dy * dy
    r = np.sqrt(q)
    d = 3 if with_beta else 2
    h = np.empty((len(r), d))
    h[:, 0] = r
    h[:, 1] = wrap_angle(np.arctan2(dy, dx) - th)
    J = np.zeros((len(r), d, 3))
    dpx_dth, dpy_dth = -lever_arm_m * s, lever_arm_m * c
    J[:, 0, 0] = -dx / r
    J[:, 0, 1] = -dy / r
    J[:, 0, 2] = -(dx * dpx_dth + dy * dpy_dth) / r
    J[:, 1, 0] = dy / q
    J[:, 1, 1] = -dx / q
    J[:, 1, 2] = (dy * dpx_dth - dx * dpy_dth) / q - 1.0
    if with_beta:
        h[:, 2] = wrap_angle(corners_beta - th)
        J[:, 2, 2] = -1.0
    return h, J


class CornerObserver:
    """Matches scan corners to map corners and builds the stacked EKF measurement.

    Parameters
    ----------
    corners
        Map corners in the local frame (:func:`~hybridloc_cli.features.corners.map_corners`).
    facades
        (F, 2) and (F, 2) local-frame facade endpoints ``(a1, a2)``; a map corner is a candidate only when
        the predicted sensor sees both of its facades from their outer side, within ``max_range_m``, with no
        other facade in between.
    normals_in, normals_out
        (K, 2) outward normals of each corner's incoming and outgoing facade.
    cfg
        The ``ekf`` configuration.
    pos_bound_m, angle_bound_rad
        The map's error bounds (added to the measurement noise).
    """

    def __init__(
        self,
        corners: Corners,
        facades: tuple[np.ndarray, np.ndarray],
        normals_in: np.ndarray,
        normals_out: np.ndarray,
        cfg: EKFConfig,
        pos_bound_m: float = 0.0,
        angle_bound_rad: float = 0.0,
    ) -> None:
        self.corners = corners
        self.a1, self.a2 = (np.asarray(a, dtype=float) for a in facades)
        self._lo = np.minimum(self.a1, self.a2)  # facade bounding boxes, to test only nearby facades
        self._hi = np.maximum(self.a1, self.a2)
        self.n_in = np.asarray(normals_in, dtype=float)
        self.n_out = np.asarray(normals_out, dtype=float)
        self.cfg = cfg
        if not cfg.map_bounds_in_corner_sigma:
            pos_bound_m, angle_bound_rad = 0.0, 0.0
        self.sigma_pos = float(np.hypot(cfg.corner_sigma_m, pos_bound_m / np.sqrt(3.0)))
        self.sigma_beta = float(
            np.hypot(np.deg2rad(cfg.corner_orientation_sigma_deg), angle_bound_rad / np.sqrt(3.0))
        )
        dof_prob = chi2.cdf(cfg.gate_chi2, 2)
        self.dim = 3 if cfg.use_corner_orientation else 2
        self.gate = float(chi2.ppf(dof_prob, self.dim))

    def visible(self, x: np.ndarray) -> np.ndarray:
        """Indices of the map corners the sensor at pose ``x`` can see as an L (both facades from outside,
        in range, line of sight free)."""
        c = self.corners.xy
        if len(c) == 0:
            return np.zeros(0, dtype=np.int64)
        p = x[:2] + self.cfg.lever_arm_m * np.array([np.cos(x[2]), np.sin(x[2])])
        rel = p - c
        rng_ = np.linalg.norm(rel, axis=1)
        front = (np.einsum("kd,kd->k", rel, self.n_in) > 0) & (np.einsum("kd,kd->k", rel, self.n_out) > 0)
        cand = np.flatnonzero(front & (rng_ <= self.cfg.max_range_m) & (rng_ > self.cfg.min_range_m))
        if len(cand) == 0 or len(self.a1) == 0:
            return cand
        # line of sight p → corner (shortened by 5 cm at the corner end) against the facades within range
        near = segments_near(self._lo, self._hi, p, self.cfg.max_range_m)
        q = c[cand] + 0.05 * (p - c[cand]) / rng_[cand, None]
        blocked = _segments_cross(np.broadcast_to(p, q.shape), q, self.a1[near], self.a2[near])
        return cand[~blocked]

    def measure(self, x: np.ndarray, P: np.ndarray, scan_corners: Corners) -> CornerMeasurement | None:
        """Gate and associate scan corners with map corners one-to-one (minimum total Mahalanobis distance).

        A pair is admissible when the scan and map corners have the same convexity and the Mahalanobis
        distance of the innovation is within the gate; ``scipy.optimize.linear_sum_assignment`` picks the
        assignment.
        """
        if len(scan_corners) == 0:
            return None
        vis = self.visible(x)
        if len(vis) == 0:
            return None
        mc = self.corners.subset(vis)
        d = self.dim
        h, J = corner_model(x, mc.xy, mc.bisector, self.cfg.lever_arm_m, d == 3)
        zc = scan_corners.xy
        z = np.empty((len(zc), d))
        z[:, 0] = np.hypot(zc[:, 0], zc[:, 1])
        z[:, 1] = np.arctan2(zc[:, 1], zc[:, 0])
        if d == 3:
            z[:, 2] = scan_corners.bisector
        # innovations for every (scan, map) pair
        nu = z[:, None, :] - h[None, :, :]
        nu[..., 1:] = wrap_angle(nu[..., 1:])
        Rd = self.noise(h[:, 0])  # (M, d, d)
        S = J @ P @ np.swapaxes(J, 1, 2) + Rd  # (M, d, d)
        Si = np.linalg.inv(S)
        m2 = np.einsum("kmi,mij,kmj->km", nu, Si, nu)
        same = scan_corners.convex[:, None] == mc.convex[None, :]
        cost = np.where(same & (m2 <= self.gate), m2, np.inf)
        if not np.isfinite(cost).any():
            return None
        big = 1e9
        rows, cols = linear_sum_assignment(np.where(np.isfinite(cost), cost, big))
        ok = np.isfinite(cost[rows, cols])
        rows, cols = rows[ok], cols[ok]
        if len(rows) == 0:
            return None
        return CornerMeasurement(np.stack([rows, vis[cols]], axis=1), z[rows], self)

    def noise(self, ranges: np.ndarray) -> np.ndarray:
        """(k, d, d) measurement noise of corners at ``ranges`` (m): σ_pos on the range, σ_pos / r on the
        bearing, σ_β on the orientation."""
        d = self.dim
        R = np.zeros((len(ranges), d, d))
        R[:, 0, 0] = self.sigma_pos**2
        R[:, 1, 1] = (self.sigma_pos / np.maximum(ranges, 1.0)) ** 2
        if d == 3:
            R[:, 2, 2] = self.sigma_beta**2
        return R


def segments_near(lo: np.ndarray, hi: np.ndarray, p: np.ndarray, reach: float) -> np.ndarray:
    """Indices of the segments whose bounding boxes ((N, 2) ``lo``, ``hi``) come within ``reach`` of ``p``
    (per axis): the cheap pre-test before any per-segment geometry."""
    return np.flatnonzero(
        (hi[:, 0] >= p[0] - reach)
        & (lo[:, 0] <= p[0] + reach)
        & (hi[:, 1] >= p[1] - reach)
        & (lo[:, 1] <= p[1] + reach)
    )


def _segments_cross(p: np.ndarray, q: np.ndarray, a1: np.ndarray, a2: np.ndarray) -> np.ndarray:
    """(K,) True where segment p_k–q_k properly crosses any of the segments a1–a2 ((K, 2), (F, 2))."""

    def orient(o, a, b):
        return (a[..., 0] - o[..., 0]) * (b[..., 1] - o[..., 1]) - (a[..., 1] - o[..., 1]) * (
            b[..., 0] - o[..., 0]
        )

    P, Q = p[:, None, :], q[:, None, :]
    A, B = a1[None, :, :], a2[None, :, :]
    d1 = orient(P, Q, A)
    d2 = orient(P, Q, B)
    d3 = orient(A, B, P)
    d4 = orient(A, B, Q)
    return ((d1 * d2 < 0) & (d3 * d4 < 0)).any(axis=1)


def corner_observer_from_map(bmap, origin: np.ndarray, cfg: EKFConfig) -> CornerObserver:
    """The map's building corners (local frame ``map − origin``) ready for matching."""
    a1 = bmap.facades.a1 - origin
    a2 = bmap.facades.a2 - origin
    mc, pairs = map_corners(a1, a2, np.deg2rad(cfg.min_corner_angle_deg))
    normals = bmap.facades.normal
    return CornerObserver(
        mc,
        (a1, a2),
        normals[pairs[:, 0]] if len(pairs) else np.zeros((0, 2)),
        normals[pairs[:, 1]] if len(pairs) else np.zeros((0, 2)),
        cfg,
        pos_bound_m=bmap.facades.pos_bound_m,
        angle_bound_rad=bmap.facades.angle_bound_rad,
    )


def _stacked(parts):
    """One ``linearise`` of several measurements (corners, lines): innovations and Jacobians stacked, the noise
    block-diagonal (the features' errors are independent)."""
    if len(parts) == 1:
        return parts[0]

    def linearise(x):
        out = [f(x) for f in parts]
        return (
            np.concatenate([o[0] for o in out]),
            np.vstack([o[1] for o in out]),
            block_diag(*[o[2] for o in out]),
        )

    return linearise


# ---- the localizer -----------------------------------------------------------------------------------
class EKFLocalizer(Localizer):
    """Feature EKF (fusion paper) with GNSS as the second pose source; see the module docstring.

    Subclasses (the indoor variant) override :meth:`make_pose_sources` and :meth:`make_corner_observer`.
    """

    name = "ekf"
    requires = frozenset({"scan", "prior", "odometry", "map"})
    stages = ("scan", "features", "predict", "camera", "correct")
    # alpha_camera: weight of the second pose source (the camera's QR codes indoors, GNSS outdoors)
    extra_columns = (
        "corners", "matched", "alpha_lidar", "switched", "alpha_camera", "location", "lines", "lines_matched",
    )
    stateful = True

    def __init__(self, ctx: MethodContext, rng: np.random.Generator) -> None:
        super().__init__(ctx, rng)
        self.cfg: EKFConfig = ctx.config.ekf
        self.corner_params = CornerParams.from_config(self.cfg)
        self.line_params = LineParams.from_config(self.cfg)
        self.line_observer = None
        self._lf = None
        self._aligned = None
        self._beams_xy = np.zeros((0, 2))
        self._ll_history: list[float] = []
        self._poor_fit = False  # the last alignment fitted far worse than the recent ones (scan_match_poor_fit_ll)
        self._recoveries = 0
        self.origin: np.ndarray | None = None
        self.x: np.ndarray | None = None
        self.P: np.ndarray | None = None
        self.observer: CornerObserver | None = None
        self.sources: list[PoseSource] = []

    def make_pose_sources(self, origin: np.ndarray) -> list[PoseSource]:
        """The second pose source(s); outdoors the GNSS prior, indoors (a landmark file) the camera's QR codes
        (:mod:`.ekf_sources`, made with the corner observer)."""
        if self.ctx.landmarks is not None:
            return list(self._indoor_sources)
        if not self.cfg.use_gnss:
            return []
        return [GnssPoseSource(origin, self.cfg.gnss_sigma_scale)]

    def make_corner_observer(self, origin: np.ndarray) -> CornerObserver:
        if self.ctx.landmarks is not None:
            from .ekf_sources import indoor_observer_and_sources

            observer, self._indoor_sources = indoor_observer_and_sources(
                self.ctx.map, self.ctx.landmarks, origin, self.cfg
            )
            return observer
        return corner_observer_from_map(self.ctx.map, origin, self.cfg)

    def _initialise(self, frame: Frame) -> None:
        p = frame.prior
        if p is None:
            raise ValueError(
                f"frame {frame.index}: the ekf is initialised from a prior, and this frame has none"
            )
        self.origin = np.array([round(p.x), round(p.y)], dtype=float)
        s = self.cfg.gnss_sigma_scale
        self.x = np.array([p.x - self.origin[0], p.y - self.origin[1], p.yaw])
        self.P = np.diag([(s * p.pos_radius_m) ** 2, (s * p.pos_radius_m) ** 2, (s * p.yaw_radius_rad) ** 2])
        if self.cfg.init_align:
            self._align_start(frame)
        self.observer = self.make_corner_observer(self.origin)
        if self.cfg.use_lines:
            from .ekf_lines import line_observer_from_map

            self.line_observer = line_observer_from_map(self.ctx.map, self.origin, self.cfg)
        self.sources = self.make_pose_sources(self.origin)

    def _field(self):
        """The map's likelihood field in the filter's local frame (built once; the alignments use it)."""
        if self._lf is not None:
            return self._lf
        from .likelihood import LikelihoodField, LikelihoodParams

        lc = self.cfg.init_likelihood
        grid = self.ctx.occupancy
        if grid is not None and abs(grid.origin[2]) < 1e-9:
            params = LikelihoodParams(
                resolution_m=grid.resolution_m, sigma_hit_m=lc.sigma_hit_m, z_hit=lc.z_hit, z_rand=lc.z_rand,
                max_distance_m=lc.max_distance_m, z_max_m=lc.max_range_m,
            )
            corner = (grid.origin[0] - self.origin[0], grid.origin[1] - self.origin[1])
            self._lf = LikelihoodField.from_occupancy(grid.walls, corner, params)
        else:
            self._lf = LikelihoodField.from_map(
                self.ctx.map, LikelihoodParams.from_config(lc), self.origin, tile_cells=lc.tile_cells,
                max_tiles=lc.max_tiles,
            )
        return self._lf

    def _align_start(self, frame: Frame) -> None:
        """``ekf.init_align``: the start is the pose in the first prior (box × yaw interval) where the first
        scan fits the map's likelihood field best (:func:`~.align.align_scan`), with σ ``init_align_sigma_*``."""
        from .align import align_scan
        from .mcl import scan_beams

        xy = scan_beams(frame, self.ctx, self.cfg.init_likelihood).xy()
        if len(xy) == 0:
            log.warning("ekf: frame %d has no beams to align; starting from the prior's centre", frame.index)
            return
        p = frame.prior
        xmin, ymin, xmax, ymax = p.box()
        box = (xmin - self.origin[0], ymin - self.origin[1], xmax - self.origin[0], ymax - self.origin[1])
        a = align_scan(self._field(), xy, box, p.yaw, p.yaw_radius_rad)
        self.x = a.pose
        self.P = self._aligned_cov()

    def _aligned_cov(self) -> np.ndarray:
        sm, sa = self.cfg.init_align_sigma_m, np.deg2rad(self.cfg.init_align_sigma_deg)
        return np.diag([sm**2, sm**2, sa**2])

    def _association_pose(self, frame: Frame, x: np.ndarray, P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``ekf.association_align``: the pose (and its σ) at which the features are associated — where the scan
        fits the likelihood field best within ``association_align_sigmas`` σ of the prediction (clipped to
        ``association_align_max_m`` / ``_max_deg``). The update itself still starts from the prediction; only
        *which* map feature a scan feature is, is decided at the aligned pose, so that a heading error of tens of
        degrees after an in-place turn does not pair walls with the wrong walls."""
        from .align import align_scan
        from .mcl import scan_beams

        cfg = self.cfg
        xy = scan_beams(frame, self.ctx, cfg.init_likelihood).xy()
        self._beams_xy = xy
        if len(xy) == 0:
            return x, P
        k = cfg.association_align_sigmas
        step = 0.2
        hx = float(np.clip(k * np.sqrt(max(P[0, 0], 0.0)), step, cfg.association_align_max_m))
        hy = float(np.clip(k * np.sqrt(max(P[1, 1], 0.0)), step, cfg.association_align_max_m))
        hth = float(np.clip(k * np.sqrt(max(P[2, 2], 0.0)), np.deg2rad(2.0), np.deg2rad(cfg.association_align_max_deg)))
        prior = (np.asarray(x, dtype=float), np.linalg.inv(P)) if cfg.association_map else None
        a = align_scan(
            self._field(), xy, (x[0] - hx, x[1] - hy, x[0] + hx, x[1] + hy), float(x[2]), hth, step_m=step,
            prior=prior, exponent=cfg.scan_match_exponent,
        )
        if cfg.association_recovery_ll > 0 or cfg.scan_match_poor_fit_ll > 0:
            a = self._recover(xy, x, hx, hy, a)
        self._aligned = a
        return a.pose, self._aligned_cov()

    def _recover(self, xy: np.ndarray, x: np.ndarray, hx: float, hy: float, a):
        """``ekf.association_recovery_ll``: when the alignment near the prediction fits much worse (per beam)
        than the recent ones did, the heading is searched over the full circle (likelihood alone); the wider
        result is taken when it fits better by that margin and within half of it of the recent median. An
        in-place turn of these logs can leave the prediction's heading 60° off at 2σ — outside any ±3σ search
        clipped for speed. ``ekf.scan_match_poor_fit_ll``: an alignment that still fits worse than that median by
        this margin is marked (``_poor_fit``): the scan gives no scan-match pose measurement."""
        from .align import align_scan

        cfg = self.cfg
        hist = self._ll_history
        ref = float(np.median(hist)) if len(hist) >= 5 else None
        worse = ref is not None and a.mean_log_likelihood < ref - cfg.association_recovery_ll
        if cfg.association_recovery_ll > 0 and worse:
            wide = align_scan(
                self._field(), xy, (x[0] - hx, x[1] - hy, x[0] + hx, x[1] + hy), float(x[2]), np.pi, step_m=0.2,
            )
            # taken only when it fits about as well as the recent frames did: in a crowd (fhw) no pose fits,
            # and a far heading that fits a little better is no evidence
            if (wide.mean_log_likelihood > a.mean_log_likelihood + cfg.association_recovery_ll
                    and wide.mean_log_likelihood >= ref - 0.5 * cfg.association_recovery_ll):
                a = wide
                self._recoveries += 1
        self._poor_fit = (ref is not None and cfg.scan_match_poor_fit_ll > 0
                          and a.mean_log_likelihood < ref - cfg.scan_match_poor_fit_ll)
        hist.append(a.mean_log_likelihood)
        del hist[:-30]
        return a

    def _scan_match(self, frame: Frame, x: np.ndarray, P: np.ndarray):
        """``ekf.scan_match``: the aligned pose as a pose measurement with the sampled covariance of the
        likelihood around it (:func:`~.align.pose_distribution`), as a ``linearise`` callable; None when there is
        no alignment, when ``scan_match_poor_fit_ll`` / ``scan_match_in_prior`` skip it, or when it fails the 3-dof
        gate (99.9 %) against the prediction."""
        from .align import pose_distribution

        a = self._aligned
        if a is None or len(self._beams_xy) == 0:
            return None
        # a scan the map does not explain (scan_match_poor_fit_ll) and a fit outside the prior (scan_match_in_prior)
        # are skipped only while the prior is a pose source that bounds the drift; without it the scan match is the
        # only correction there is (LiDAR only, Intel seed 0: 0.085 → 0.882 m with the first skip — the scans of an
        # in-place turn that fit badly near a prediction 30° off, yet whose fit turns it back)
        cfg = self.cfg
        if cfg.use_gnss and (self._poor_fit or (cfg.scan_match_in_prior and not self._inside_prior(frame, a.pose))):
            return None
        # the window of the covariance: fixed, or as wide as the prediction is uncertain (a window narrower than
        # the uncertainty bounds an unconstrained direction — along a corridor — at the window's own variance,
        # which the filter then takes for a measurement: infinite-corridor seed 1 drifted 0.5 m per 1 m step)
        half, step = (0.3, np.deg2rad(3.0)), (0.05, np.deg2rad(0.5))
        if cfg.scan_match_window_sigmas > 0:
            k = cfg.scan_match_window_sigmas
            hp = float(np.clip(k * np.sqrt(max(P[0, 0], P[1, 1])), 0.3, 1.5))
            ht = float(np.clip(k * np.sqrt(P[2, 2]), np.deg2rad(3.0), np.deg2rad(10.0)))
            half, step = (hp, ht), (hp / 6.0, ht / 6.0)
        z, R = pose_distribution(
            self._field(), self._beams_xy, a.pose, half=half, step=step, exponent=cfg.scan_match_exponent,
        )
        nu = z - x
        nu[2] = _wrap(nu[2])
        if float(nu @ np.linalg.solve(P + R, nu)) > chi2.ppf(0.999, 3):
            return None
        eye = np.eye(3)

        def linearise(xi):
            r = z - xi
            r[2] = _wrap(r[2])
            return r, eye, R

        return linearise

    def _inside_prior(self, frame: Frame, pose: np.ndarray) -> bool:
        """``ekf.scan_match_in_prior``: whether a pose (this filter's local frame) lies inside the frame's prior —
        its heading within the prior's yaw interval, its position within the prior's box. The prior bounds the
        true pose (DESIGN §3), so a scan match outside it is a wrong fit: in a rectilinear building a heading 90°
        off fits the walls as well (Intel seed 1, scans 777–781). A frame without a prior accepts every pose."""
        p = frame.prior
        if p is None:
            return True
        dx, dy = pose[0] + self.origin[0] - p.x, pose[1] + self.origin[1] - p.y
        return (abs(_wrap(pose[2] - p.yaw)) <= p.yaw_radius_rad
                and max(abs(dx), abs(dy)) <= p.pos_radius_m)

    def _predict(self, frame: Frame) -> None:
        """Odometry prediction; a yaw rate (IMU) conditions the odometry's yaw increment first."""
        odo = frame.odometry
        if odo is None:
            log.warning("ekf: frame %d has no odometry; the state is not moved", frame.index)
            return
        delta = np.asarray(odo.delta, dtype=float)
        cov = increment_covariance(delta, self.cfg.motion.alphas)
        if odo.wu is not None and odo.dt_s > 0:
            var_gyro = (self.cfg.yaw_rate_sigma_rad_s * odo.dt_s) ** 2
            delta, cov = fuse_yaw_rate(delta, cov, odo.wu * odo.dt_s, var_gyro)
        self.x, self.P = propagate_increment(self.x, self.P, delta, cov)

    def process(self, frame: Frame) -> Estimate:
        times: dict[str, float] = {}
        t0 = time.perf_counter()
        first = self.x is None
        if first:
            self._initialise(frame)
        cfg = self.cfg
        beams = project_scan(
            frame.scan,
            mount_height_m=self.ctx.sensor.mount_height_m,
            height_band_m=cfg.height_band_m,
            azimuth_bins=cfg.azimuth_bins,
            min_range_m=cfg.min_range_m,
            max_range_m=cfg.max_range_m,
        )
        t1 = time.perf_counter()
        times["scan"] = t1 - t0
        scan_corners = extract_corners(beams, self.corner_params)
        scan_lines = extract_lines(beams, self.line_params) if self.line_observer is not None else ScanLines.empty()
        t2 = time.perf_counter()
        times["features"] = t2 - t1
        if not first:
            self._predict(frame)
        t3 = time.perf_counter()
        times["predict"] = t3 - t2
        x_pred, P_pred = self.x.copy(), self.P.copy()
        for src in self.sources:  # e.g. decode the frame's QR codes before the corner association (Eq. 9)
            src.prepare(frame)
        t4 = time.perf_counter()
        times["camera"] = t4 - t3
        # X_Lidar: correction with the matched corners (Eq. 10)
        lidar = None
        x_as, P_as = x_pred, P_pred
        self._aligned = None
        if cfg.association_align and not first:
            x_as, P_as = self._association_pose(frame, x_pred, P_pred)
        meas = self.observer.measure(x_as, P_as, scan_corners)
        lines = None
        if self.line_observer is not None:
            lines = self.line_observer.measure(x_as, P_as, scan_lines)
        parts = [m.linearise for m in (meas, lines) if m is not None]
        if not first and (cfg.scan_match == "always" or (cfg.scan_match == "fallback" and not parts)):
            sm = self._scan_match(frame, x_pred, P_pred)
            if sm is not None:
                parts.append(sm)
        if parts:
            lidar = iterated_update(x_pred, P_pred, _stacked(parts), cfg.iterations)
        # X_2: correction with the second pose source (the first frame's prior initialised the filter)
        second = None
        z_second = None
        if not first:
            for src in self.sources:
                m = src.measure(frame, x_pred, P_pred)
                if m is not None:
                    second = pose_update(x_pred, P_pred, *m)
                    z_second = m[0]
                    break
        # robust state-vector fusion (Eq. 12–14)
        alpha_lidar, switched = float("nan"), False
        if lidar is not None and second is not None:
            A1, A2 = lidar.error_map(), second.error_map()
            cross = A1 @ P_pred @ A2.T
            positions = None
            if self.ctx.landmarks is not None and cfg.indoor.switch_on_measurements and meas is not None:
                positions = (meas.implied_position(x_pred), z_second[:2])
            fus = fuse_states(
                (lidar.x, second.x),
                ((lidar.P, cross), (cross.T, second.P)),
                x_pred,
                cfg.disagreement_threshold_m,
                positions,
            )
            self.x, self.P = fus.x, fus.P
            alpha_lidar, switched = float(fus.alpha[0]), fus.switched
        elif lidar is not None:
            self.x, self.P = lidar.x, lidar.P
            alpha_lidar = 1.0
        elif second is not None:
            self.x, self.P = second.x, second.P
            alpha_lidar = 0.0
        times["correct"] = time.perf_counter() - t4
        return Estimate(
            frame=frame.index,
            timestamp_s=frame.timestamp_s,
            status="ok",
            x=float(self.x[0] + self.origin[0]),
            y=float(self.x[1] + self.origin[1]),
            yaw=float(wrap_angle(self.x[2])),
            stages=times,
            extra={
                "corners": len(scan_corners),
                "matched": 0 if meas is None else len(meas.pairs),
                "alpha_lidar": alpha_lidar,
                "switched": switched,
                "alpha_camera": 1.0 - alpha_lidar if np.isfinite(alpha_lidar) else float("nan"),
                "location": frame.extras.get("location", ""),
                "lines": len(scan_lines),
                "lines_matched": 0 if lines is None else len(lines),
            },
        )
