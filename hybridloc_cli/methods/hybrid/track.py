"""The ``hybrid-track`` method: the interval feasible set carried through time with bounded odometry.

Per frame k (the paper's future work; the authors' later code tracks the set):

1. **Propagate** the previous set through the odometry increment under its declared bounds
   (:func:`~hybridloc_cli.geometry.se2.propagate_set`: a sound, outward-rounded polygon enclosure of the
   Minkowski sum ``Φ_{k−1} ⊕ {R(θ)·d : θ ∈ [θ_{k−1}], d ∈ [d_k]}`` and the arc ``[θ_{k−1}] + [dyaw_k]``).
2. **Intersect** with the prior of frame k (its box and yaw arc).
3. **Measure**: the interval pipeline of frame k with that set as Φ_init
   (:meth:`HybridPipeline.feasible_set` with ``init``) — the map-line selection and the iHT windows shrink to
   the propagated set, and the measurement constraints are intersected with it.
4. A frame without facades keeps the propagated set. An empty intersection (a bound was violated, or an
   association is wrong) **re-initialises** from the prior: the single-frame set of frame k (column
   ``reinit`` = 1).
5. **Estimate**: a bounded optimisation over a sliding window of the last ``hybrid_track.window`` frames —
   the point-to-facade residuals of each frame (Eq. 10) plus the odometry residuals between consecutive
   frames, each pose constrained to its own frame's set (SLSQP with the sets' half-planes and yaw bounds).

Why the set stays sound: if the truth of frame k−1 is in set_{k−1} and the odometry error is within its
bounds, the truth of frame k is in the propagated set (step 1 encloses every such motion); the prior and the
measurement constraints contain it by the interval method's assumptions; the intersection of sets that
contain the truth contains it.
"""

from __future__ import annotations

import time
from collections import deque
from dataclasses import dataclass, replace

import numpy as np
from shapely.geometry import Point, Polygon

from ...geometry.angles import Arc, arc_hull, intersect
from ...geometry.polygon import HalfPlanes, box_vertices, clip_halfplanes, halfplanes_of_polygon, polygon_centroid
from ...geometry.se2 import OdometryBounds, compose, propagate_set, wrap_angle
from ...types import Estimate, Frame
from ..base import MethodContext
from ..prior import prior_estimate
from .bounded_lm import Problem, bounded_lm
from .localizer import STAGES, FeasibleSet, _IntervalMethod, _lm_options, pipeline_variant

TRACK_STAGES = ("propagate", *STAGES)


@dataclass
class _WindowFrame:
    """One frame of the sliding window, in the tracker's anchor frame (map frame minus ``anchor``)."""

    polygon: np.ndarray  # the frame's position set (V, 2) and its half-planes
    planes: HalfPlanes
    theta_lo: float  # its yaw bounds (a real interval on the branch of theta_lo)
    theta_hi: float
    moments: np.ndarray | None  # (5, 5) moments of its weighted point-to-facade residuals (anchor frame)
    odometry: np.ndarray | None  # measured increment from the previous window frame, or None
    odo_sigma: np.ndarray | None  # (3,) its residual scales
    pose: np.ndarray  # (3,) current estimate (anchor frame)
    facade_terms: FacadeTerms | None = None  # the map-error cost's per-facade sums (hybrid_track.lm_cost)
    set_prior: tuple[np.ndarray, np.ndarray] | None = None  # (mean (3,), information (3, 3)) of the frame's set
    carried: tuple[np.ndarray, np.ndarray] | None = None  # (mean, information) left by the frames before the window

    def priors(self) -> tuple[np.ndarray, np.ndarray] | None:
        """The frame's Gaussian pseudo-measurements (set prior, carried prior) as one (mean, information)."""
        got = [p for p in (self.set_prior, self.carried) if p is not None]
        if len(got) < 2:
            return got[0] if got else None
        (m1, i1), (m2, i2) = got
        m2 = m2.copy()
        m2[2] = m1[2] + wrap_angle(m2[2] - m1[2])
        info = i1 + i2
        return np.linalg.solve(info, i1 @ m1 + i2 @ m2), info


@dataclass(frozen=True)
class FacadeTerms:
    """One frame's point-to-facade residuals grouped by facade, for the map-error window cost: with
    ``r_i = z_iᵀ u(p)`` (:func:`line_moments`) and facade f's unknown offset δd and rotation δα about its middle
    (``r_i − δd − s_i δα``, s_i the point's position along the facade), the sums over f's points of this frame,
    each divided by the frame's point variance σ_p²: ``S[g] = Σ (z_i; s_i z_i)`` (2, 5) and
    ``AtA[g] = Σ (1, s_i; s_i, s_i²)`` (2, 2). ``inv_prior``: diag(1/σ_d², 1/σ_α²) of the map error."""

    facades: np.ndarray  # (G,) map facade index of each group
    S: np.ndarray  # (G, 2, 5)
    AtA: np.ndarray  # (G, 2, 2)
    inv_prior: np.ndarray  # (2,)


def facade_terms(pb: Problem) -> tuple[np.ndarray, FacadeTerms]:
    """(the frame's moments Σ z zᵀ / σ_p² (5, 5), its :class:`FacadeTerms`) of a map-error problem
    (``HybridPipeline.problem(map_error=True)``, already in the anchor frame)."""
    z = _line_rows(pb)
    sp, sd, sa = pb.sigmas
    w = 1.0 / (sp * sp)
    g, lev = pb.group, pb.lever
    n_g = int(g.max()) + 1
    S = np.zeros((n_g, 2, 5))
    for k in range(5):
        S[:, 0, k] = np.bincount(g, weights=z[:, k], minlength=n_g)
        S[:, 1, k] = np.bincount(g, weights=lev * z[:, k], minlength=n_g)
    AtA = np.zeros((n_g, 2, 2))
    AtA[:, 0, 0] = np.bincount(g, minlength=n_g)
    AtA[:, 0, 1] = AtA[:, 1, 0] = np.bincount(g, weights=lev, minlength=n_g)
    AtA[:, 1, 1] = np.bincount(g, weights=lev * lev, minlength=n_g)
    inv_prior = np.array([1.0 / (sd * sd), 1.0 / (sa * sa)])
    return w * (z.T @ z), FacadeTerms(pb.facades, w * S, w * AtA, inv_prior)


def _shift_problem(pb: Problem, origin: np.ndarray, anchor: np.ndarray, weight: np.ndarray) -> Problem:
    """A problem posed in the local frame of ``origin`` → the anchor frame, residuals scaled by ``weight``."""
    off = pb.offsets + pb.normals @ (origin - anchor)
    return Problem(pb.points, pb.normals * weight[:, None], off * weight)


def _shift_full(pb: Problem, origin: np.ndarray, anchor: np.ndarray) -> Problem:
    """A map-error problem posed in the local frame of ``origin`` → the anchor frame (offsets and the set
    prior's mean move; groups, levers and σ do not depend on the frame)."""
    shift = origin - anchor
    mean = None if pb.prior_mean is None else pb.prior_mean + np.r_[shift, 0.0]
    return replace(pb, offsets=pb.offsets + pb.normals @ shift, prior_mean=mean)


def _match_weights(pb: Problem, sigma: float, n_eff: float) -> np.ndarray:
    """(M,) residual weights: the points of one match (one facade line: equal normal and offset) count as
    ``n_eff`` independent observations of standard deviation ``sigma`` — the map error of a facade is
    common to all its points, so hundreds of points are not hundreds of independent measurements."""
    key = np.round(np.c_[pb.normals, pb.offsets], 9)
    _, inv, counts = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    n = counts[inv.ravel()].astype(float)
    return np.sqrt(np.minimum(1.0, n_eff / n)) / sigma


def _project_inside(p: np.ndarray, poly: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """The nearest point of the polygon (if p is outside it) and the yaw clamped to [lo, hi]."""
    q = np.array(p, dtype=float)
    q[2] = lo + np.mod(q[2] - lo, 2 * np.pi)
    if q[2] > hi:  # past the upper end: the nearer end of the interval
        q[2] = hi if (q[2] - hi) < (lo + 2 * np.pi - q[2]) else lo
    region = Polygon(poly)
    if not region.covers(Point(q[0], q[1])):
        from shapely.ops import nearest_points

        inner = region.buffer(-1e-7) if region.area > 1e-10 else region
        target = inner if not inner.is_empty else region
        n = nearest_points(target, Point(q[0], q[1]))[0]
        q[0], q[1] = n.x, n.y
    return q


def line_moments(pb: Problem) -> np.ndarray:
    """(5, 5) moments of a frame's point-to-facade residuals: ``r_i = z_iᵀ u(p)`` with
    ``u = (cos θ, sin θ, t_x, t_y, 1)`` and ``z_i = (n·q_i, n × q_i, n_x, n_y, −d_i)``, so that
    ``Σ r_i² = uᵀ M u`` with ``M = Σ z_i z_iᵀ`` — the window's cost of a frame in O(1) per evaluation."""
    z = _line_rows(pb)
    return z.T @ z


def _line_rows(pb: Problem) -> np.ndarray:
    """(M, 5) rows z_i of a problem's residuals ``r_i = z_iᵀ u(p)``, u = (cos θ, sin θ, t_x, t_y, 1)."""
    q, n = pb.points, pb.normals
    return np.stack([n[:, 0] * q[:, 0] + n[:, 1] * q[:, 1], n[:, 1] * q[:, 0] - n[:, 0] * q[:, 1], n[:, 0], n[:, 1],
                     -pb.offsets], axis=1)


@dataclass(frozen=True)
class _WindowArrays:
    """The window's data stacked over its W frames (vectorised cost evaluation)."""

    moments: np.ndarray  # (W, 5, 5), zeros for frames without line residuals
    odometry: np.ndarray  # (W − 1, 3) measured increments between consecutive frames
    inv_sigma: np.ndarray  # (W − 1, 3)
    #: (W, 5, W, 5) the line cost's quadratic form in the stacked u's when facades share map-error unknowns
    #: across frames (None: the frames' moments alone, block-diagonal)
    coupled: np.ndarray | None = None
    set_mean: np.ndarray | None = None  # (W, 3) the sets' moment-matched means, and (W, 3, 3) information
    set_info: np.ndarray | None = None

    @classmethod
    def of(cls, frames: list[_WindowFrame]) -> _WindowArrays:
        w = len(frames)
        M = np.zeros((w, 5, 5))
        for j, f in enumerate(frames):
            if f.moments is not None:
                M[j] = f.moments
        odo = np.array([f.odometry for f in frames[1:]]).reshape(-1, 3)
        sig = np.array([f.odo_sigma for f in frames[1:]]).reshape(-1, 3)
        coupled = _coupled_form(frames, M) if any(f.facade_terms is not None for f in frames) else None
        mean = info = None
        priors = [f.priors() for f in frames]
        if any(p is not None for p in priors):
            mean, info = np.zeros((w, 3)), np.zeros((w, 3, 3))
            for j, p in enumerate(priors):
                if p is not None:
                    mean[j], info[j] = p
        return cls(M, odo, 1.0 / sig, coupled, mean, info)


def _coupled_form(frames: list[_WindowFrame], M: np.ndarray) -> np.ndarray:
    """(W, 5, W, 5) Q with Σ_frames Σ_points min over every facade's (δd, δα) of the map-error cost = uᵀ Q u:
    ``Q = blockdiag(M_j) − Σ_f S_fᵀ (Σ_j AtA_jf + Σ⁻¹)⁻¹ S_f``, S_f = (S_1f … S_Wf) (2, 5W) — one facade's
    map error is the same unknown in every frame that sees it (the residuals of a facade seen from ten poses
    share one offset and one rotation), marginalised in closed form (a 2 × 2 solve per facade)."""
    w = len(frames)
    Q = np.zeros((w, 5, w, 5))
    for j in range(w):
        Q[j, :, j, :] = M[j]
    where: dict[int, list[tuple[int, int]]] = {}
    inv_prior = None
    for j, f in enumerate(frames):
        t = f.facade_terms
        if t is None:
            continue
        inv_prior = t.inv_prior
        for g, fid in enumerate(t.facades.tolist()):
            where.setdefault(int(fid), []).append((j, g))
    for seen in where.values():
        js = np.array([j for j, _ in seen])
        S = np.stack([frames[j].facade_terms.S[g] for j, g in seen])  # (n, 2, 5)
        A = np.diag(inv_prior) + sum(frames[j].facade_terms.AtA[g] for j, g in seen)
        C = np.einsum("pia,ij,qjb->pqab", S, np.linalg.inv(A), S)  # (n, n, 5, 5): S_pᵀ K S_q
        # (a facade twice in one frame: both of its groups' blocks land on that frame's block)
        np.subtract.at(Q, (js[:, None], slice(None), js[None, :], slice(None)), C)
    return Q


def _odometry_jacobians(a: np.ndarray, b: np.ndarray, inv_sigma: np.ndarray) -> np.ndarray:
    """(n, 3, 6) ∂r/∂(p_a, p_b) of the scaled odometry residuals r = (R(θ_a)ᵀ(t_b − t_a), θ_b − θ_a) − measured."""
    ca, sa = np.cos(a[:, 2]), np.sin(a[:, 2])
    ddx, ddy = b[:, 0] - a[:, 0], b[:, 1] - a[:, 1]
    d0, d1 = ca * ddx + sa * ddy, -sa * ddx + ca * ddy
    J = np.zeros((len(a), 3, 6))
    J[:, 0, 0], J[:, 0, 1], J[:, 0, 2], J[:, 0, 3], J[:, 0, 4] = -ca, -sa, d1, ca, sa
    J[:, 1, 0], J[:, 1, 1], J[:, 1, 2], J[:, 1, 3], J[:, 1, 4] = sa, -ca, -d0, -sa, ca
    J[:, 2, 2], J[:, 2, 5] = -1.0, 1.0
    return J * inv_sigma[:, :, None]


def _du_dpose(theta: np.ndarray) -> np.ndarray:
    """(n, 5, 3) ∂u/∂(t_x, t_y, θ) of the residual moments' vector u = (cos θ, sin θ, t_x, t_y, 1)."""
    D = np.zeros((len(theta), 5, 3))
    D[:, 0, 2], D[:, 1, 2], D[:, 2, 0], D[:, 3, 1] = -np.sin(theta), np.cos(theta), 1.0, 1.0
    return D


def carried_prior(frames: list[_WindowFrame]) -> tuple[np.ndarray, np.ndarray] | None:
    """What the window's first frame leaves to the second when it slides out (a fixed-lag smoother's
    marginalisation prior): the information H₀₀ of its pose — its own lines (the Gauss–Newton matrix of its
    residuals at its estimate, each facade's map error marginalised over this frame's points alone, so a facade
    the later frames see again is not counted as exactly known), its set and carried priors, the odometry to
    the second frame — marginalised through that odometry onto the second pose: the Schur complement
    J₁ᵀJ₁ − J₁ᵀJ₀ H₀₀⁻¹ J₀ᵀJ₁ of the odometry factor's Jacobians J₀, J₁, about the second pose's estimate.
    None without odometry between them."""
    if len(frames) < 2 or frames[1].odometry is None:
        return None
    J = _odometry_jacobians(frames[0].pose[None], frames[1].pose[None], 1.0 / frames[1].odo_sigma[None])[0]
    J0, J1 = J[:, :3], J[:, 3:]
    f0 = frames[0]
    pr = f0.priors()
    H00 = (pr[1] if pr is not None else np.zeros((3, 3))) + J0.T @ J0
    if f0.moments is not None:  # its lines, their facades' map errors marginalised over this frame alone
        Q = _coupled_form([f0], f0.moments[None])[0, :, 0, :] if f0.facade_terms is not None else f0.moments
        D = _du_dpose(f0.pose[None, 2])[0]
        H00 = H00 + D.T @ Q @ D
    try:
        K = J0 @ np.linalg.solve(H00, J0.T)
    except np.linalg.LinAlgError:
        return None
    info = J1.T @ (np.eye(3) - K) @ J1
    info = 0.5 * (info + info.T)
    if not np.all(np.isfinite(info)) or np.linalg.eigvalsh(info)[0] <= 0:
        return None
    return frames[1].pose.copy(), info


def _window_system(arr: _WindowArrays, x: np.ndarray, derivatives: bool = True
                   ) -> tuple[float, np.ndarray | None, np.ndarray | None]:
    """Cost ½‖r‖², gradient Jᵀr and Gauss–Newton matrix JᵀJ of the window at the stacked poses x (3W,);
    ``derivatives=False``: the cost alone (a trial step of the LM), gradient and matrix None."""
    P = x.reshape(-1, 3)
    w = len(P)
    c, s = np.cos(P[:, 2]), np.sin(P[:, 2])
    # line residuals from their moments: Σ r² = uᵀ M u, u = (cos θ, sin θ, t_x, t_y, 1)
    u = np.stack([c, s, P[:, 0], P[:, 1], np.ones(w)], axis=1)
    n = 3 * w
    if arr.coupled is not None:
        Q2 = arr.coupled.reshape(5 * w, 5 * w)
        Qu = (Q2 @ u.ravel()).reshape(w, 5)
    else:
        Qu = np.einsum("wij,wj->wi", arr.moments, u)
    cost = 0.5 * float(np.einsum("ja,ja->", u, Qu))
    if arr.set_mean is not None:  # each frame's set as a Gaussian pseudo-measurement of its pose
        e = P - arr.set_mean
        e[:, 2] = np.arctan2(np.sin(e[:, 2]), np.cos(e[:, 2]))
        ie = np.einsum("wij,wj->wi", arr.set_info, e)
        cost += 0.5 * float(np.einsum("wi,wi->", e, ie))
    if w > 1:  # odometry residuals between consecutive poses (earlier pose's body frame)
        a, b = P[:-1], P[1:]
        ca, sa = c[:-1], s[:-1]
        ddx, ddy = b[:, 0] - a[:, 0], b[:, 1] - a[:, 1]
        d = np.stack([ca * ddx + sa * ddy, -sa * ddx + ca * ddy, b[:, 2] - a[:, 2]], axis=1)
        r = d - arr.odometry
        r[:, 2] = np.arctan2(np.sin(r[:, 2]), np.cos(r[:, 2]))
        r *= arr.inv_sigma
        cost += 0.5 * float(np.sum(r * r))
    if not derivatives:
        return cost, None, None
    D = _du_dpose(P[:, 2])
    g = np.einsum("jak,ja->jk", D, Qu).ravel()
    if arr.coupled is not None:  # Dᵀ Q D with D block-diagonal (5W × 3W)
        Dbd = np.zeros((w, 5, w, 3))
        Dbd[np.arange(w), :, np.arange(w), :] = D
        Dbd = Dbd.reshape(5 * w, 3 * w)
        H = (Dbd.T @ Q2 @ Dbd).reshape(w, 3, w, 3)
    else:
        H = np.zeros((w, 3, w, 3))
        H[np.arange(w), :, np.arange(w), :] = np.einsum("wik,wij,wjl->wkl", D, arr.moments, D)
    if arr.set_mean is not None:
        g = g + ie.ravel()
        H[np.arange(w), :, np.arange(w), :] += arr.set_info
    H = H.reshape(n * n)
    if w > 1:
        J = _odometry_jacobians(a, b, arr.inv_sigma)  # ∂r/∂(p_{j−1}, p_j)
        gj = np.einsum("wik,wi->wk", J, r)
        Hj = np.einsum("wik,wil->wkl", J, J)
        k6 = 3 * np.arange(w - 1)
        i6 = np.arange(6)
        g += np.bincount((k6[:, None] + i6).ravel(), gj.ravel(), minlength=n)
        H += np.bincount(((k6[:, None, None] + i6[:, None]) * n + (k6[:, None, None] + i6[None, :])).ravel(),
                         Hj.ravel(), minlength=n * n)
    return cost, g, H.reshape(n, n)


def _max_feasible_step(A: np.ndarray, b: np.ndarray, x: np.ndarray, step: np.ndarray) -> float:
    """Largest α ∈ [0, 1] with A(x + α·step) ≤ b (x feasible): the steps stay inside every frame's set."""
    slack = b - A @ x
    rate = A @ step
    grow = rate > 1e-15
    if not grow.any():
        return 1.0
    return float(np.clip(np.min(np.maximum(slack[grow], 0.0) / rate[grow]), 0.0, 1.0))


def window_estimate(frames: list[_WindowFrame], max_iterations: int) -> np.ndarray:
    """(W, 3) poses minimising the stacked line and odometry residuals, each pose inside its frame's set.

    Levenberg–Marquardt on the window (Gauss–Newton matrix from the frames' residual moments and the
    odometry Jacobians) whose steps are cut at the boundary of the sets (a feasible-direction variant of the
    bounded LM: a step is shortened to stay inside, and accepted only when it lowers the cost)."""
    w = len(frames)
    x = np.concatenate([f.pose for f in frames])
    # the constraints: each pose's half-planes (position) and yaw interval
    rows, offs = [], []
    for j, f in enumerate(frames):
        a = np.zeros((len(f.planes) + 2, 3 * w))
        a[:len(f.planes), 3 * j:3 * j + 2] = f.planes.normals
        a[len(f.planes), 3 * j + 2], a[len(f.planes) + 1, 3 * j + 2] = 1.0, -1.0
        rows.append(a)
        offs.append(np.r_[f.planes.offsets, f.theta_hi, -f.theta_lo])
    A, b = np.concatenate(rows), np.concatenate(offs)
    arr = _WindowArrays.of(frames)
    cost, g, H = _window_system(arr, x)
    lam = 1e-3
    for _ in range(max_iterations):
        D = np.maximum(np.diag(H), 1e-9)
        improved = False
        while lam <= 1e10:
            try:
                step = np.linalg.solve(H + lam * np.diag(D), -g)
            except np.linalg.LinAlgError:
                lam *= 10.0
                continue
            alpha = _max_feasible_step(A, b, x, step)
            cand = x + alpha * step
            c_new = _window_system(arr, cand, derivatives=False)[0]
            if alpha > 0 and c_new < cost:
                rel = (cost - c_new) / max(cost, 1e-300)
                x, (cost, g, H) = cand, _window_system(arr, cand)
                lam = max(lam / 10.0, 1e-9)
                improved = True
                if rel < 1e-8 or np.max(np.abs(alpha * step)) < 1e-6:
                    return x.reshape(w, 3)
                break
            lam *= 10.0
        if not improved:
            break
    return x.reshape(w, 3)




class WindowEstimator:
    """The sliding-window bounded estimate of ``hybrid-track`` (and of ``hybrid-global`` once a single set
    remains): the window of the last ``hybrid_track.window`` frames, each frame's residuals and set, the
    odometry between them and the carried prior of the frames that left it (``hybrid_track.*``)."""

    def __init__(self, ctx: MethodContext, pipeline, bounds: OdometryBounds, tcfg) -> None:
        self.ctx, self.pipeline, self.bounds, self.tcfg = ctx, pipeline, bounds, tcfg
        self.anchor: np.ndarray | None = None
        self.window: deque[_WindowFrame] = deque(maxlen=tcfg.window)

    def estimate(self, frame: Frame, fs: FeasibleSet | None, poly: np.ndarray, arc: Arc, reinit: int
                 ) -> tuple[np.ndarray, int, float]:
        """(x, y, yaw) in the anchor frame, LM iterations and cost of this frame's own bounded LM: the newest pose
        of the window after adding this frame (its set ``poly`` × ``arc`` in the anchor frame; ``fs`` its
        measurement, None or without matches when nothing was measured). ``reinit``: start the window again."""
        h = self.ctx.config.hybrid
        th = arc.to_interval_near(frame.prior.yaw)
        th_lo, th_hi = float(th.lo), float(th.hi)
        planes = halfplanes_of_polygon(poly)
        c = polygon_centroid(poly)
        # the frame's own residuals (as ``hybrid``), in the anchor frame, weighted per point
        problem = None
        p_single = np.array([c[0], c[1], float(th.mid)])
        iters, cost = 0, float("nan")
        odo = None if (reinit or not self.window or frame.odometry is None) else np.asarray(frame.odometry.delta)
        terms, set_prior = None, None
        map_error = self.tcfg.lm_cost == "map-error"
        if fs is not None and fs.status == "ok" and fs.matches:
            p0_local = np.array([c[0] - (fs.origin - self.anchor)[0], c[1] - (fs.origin - self.anchor)[1],
                                 float(th.mid)])
            # (an ok frame's set is this frame's polygon × arc: the map-error problem's set prior)
            local = self.pipeline.problem(fs, p0_local, map_error=map_error)
            if map_error:  # one facade's map error shared by its points and by every window frame seeing it
                problem = _shift_full(local, fs.origin, self.anchor)
                if self.tcfg.set_prior:
                    info = (problem.prior_sqrt_info.T @ problem.prior_sqrt_info) / problem.sigmas[0] ** 2
                    set_prior = (problem.prior_mean.copy(), info)
            else:
                if self.tcfg.points_per_match >= h.max_points_per_facade:  # every point counts: equal weights
                    wt = np.full(len(local.points), 1.0 / self.tcfg.line_sigma_m)
                else:
                    wt = _match_weights(local, self.tcfg.line_sigma_m, self.tcfg.points_per_match)
                problem = _shift_problem(local, fs.origin, self.anchor, wt)
            # the bounded LM of this frame alone (as ``hybrid``) starts the window's new pose: measured on a
            # 120-frame OSM drive, starting from the odometry prediction instead gave RMSE 1.02 m against 0.91 m
            res = bounded_lm(problem, p_single, planes, th_lo, th_hi, max_iterations=h.lm_max_iterations,
                             **_lm_options(h))
            p_single, iters, cost = res.p, res.iterations, res.cost
        if odo is None:
            self.window.clear()
        sigma = None
        if odo is not None:  # start from the previous estimate moved by the odometry, inside this frame's set
            e = float(self.bounds.measured_translation_bound(odo))
            ey = float(self.bounds.measured_yaw_bound(odo))
            sigma = np.array([max(e, 1e-4), max(e, 1e-4), max(ey, 1e-5)]) / np.sqrt(3.0)
            guess = compose(self.window[-1].pose, odo)
            guess[2] = th_lo + np.mod(guess[2] - th_lo, 2 * np.pi)
            guess = _project_inside(guess, poly, th_lo, th_hi) if problem is None else p_single
        else:
            guess = p_single
        if problem is not None and map_error:
            moments, terms = facade_terms(problem)
        else:
            moments = line_moments(problem) if problem is not None else None
        if self.tcfg.carry_prior and odo is not None and len(self.window) == self.window.maxlen > 1:
            # the first frame slides out: its information stays, as a prior on the (new) first frame
            self.window[1].carried = carried_prior(list(self.window))
        self.window.append(_WindowFrame(poly, planes, th_lo, th_hi, moments, odo, sigma, guess, terms, set_prior))
        if len(self.window) == 1:
            return self.window[-1].pose, iters, cost
        frames = list(self.window)
        poses = window_estimate(frames, self.tcfg.max_iterations)
        for f, p in zip(frames, poses, strict=True):
            f.pose = _project_inside(p, f.polygon, f.theta_lo, f.theta_hi) if not (
                f.planes.contains(p[None, :2], tol=1e-6)[0] and f.theta_lo - 1e-9 <= p[2] <= f.theta_hi + 1e-9
            ) else p
        return self.window[-1].pose, iters, cost


class HybridTrackLocalizer(_IntervalMethod):
    """Interval tracking: set_k = propagate(set_{k−1}, odometry_k) ∩ prior_k ∩ measurements_k; the estimate
    from a sliding-window bounded optimisation."""

    name = "hybrid-track"
    requires = frozenset({"scan", "prior", "map", "odometry"})
    stages = TRACK_STAGES
    stateful = True
    extra_columns = (*_IntervalMethod.extra_columns, "reinit", "propagated", "window")

    @classmethod
    def _hybrid_config(cls, ctx: MethodContext):
        t = ctx.config.hybrid_track
        return pipeline_variant(ctx.config.hybrid, t.orientation_splits, t.refine_angle_cell_deg,
                                suspect_arc_ratio=t.suspect_arc_ratio, crossing_lines=t.crossing_lines,
                                contractor=ctx.config.hybrid.contractor,
                                orientation_end_splits=t.orientation_end_splits)

    def __init__(self, ctx: MethodContext, rng: np.random.Generator) -> None:
        super().__init__(ctx, rng)
        self.bounds = OdometryBounds.from_config(ctx.config.odometry)
        self.tcfg = ctx.config.hybrid_track
        self.anchor: np.ndarray | None = None
        self.poly: np.ndarray | None = None  # previous set (anchor frame)
        self.arc: Arc | None = None
        self.estimator = WindowEstimator(ctx, self.pipeline, self.bounds, self.tcfg)
        self.reinits = 0
        self.last_pose: np.ndarray | None = None  # the previous estimate (anchor frame)

    # -------------------------------------------------------------------------------------------- the set
    def _propagated(self, frame: Frame) -> tuple[np.ndarray, Arc] | None:
        """The previous set moved by this frame's odometry, ∩ this frame's prior, in the anchor frame; None
        without a previous set or odometry, an empty polygon when the intersection is empty."""
        if self.poly is None or frame.odometry is None or not np.all(np.isfinite(frame.odometry.delta)):
            return None
        moved, lo, width = propagate_set(self.poly, self.arc.lo, self.arc.width, frame.odometry.delta,
                                         self.bounds)
        p = frame.prior
        c = np.array([p.x, p.y]) - self.anchor
        r = float(np.nextafter(p.pos_radius_m, np.inf))
        poly = clip_halfplanes(moved, HalfPlanes.from_box(c[0] - r, c[1] - r, c[0] + r, c[1] + r))
        arcs = intersect(Arc(lo, width), Arc.around(p.yaw, p.yaw_radius_rad))
        if len(poly) == 0 or not arcs:
            return np.zeros((0, 2)), Arc(0.0, 0.0)
        return poly, arc_hull(arcs) if len(arcs) > 1 else arcs[0]

    def process(self, frame: Frame) -> Estimate:
        prior = frame.prior
        if prior is None:
            raise ValueError(f"frame {frame.index}: hybrid-track needs a prior")
        if self.anchor is None:
            self.anchor = self.estimator.anchor = np.array([prior.x, prior.y])
        t0 = time.perf_counter()
        prop = self._propagated(frame)
        t_prop = time.perf_counter() - t0
        reinit = 0
        fs: FeasibleSet
        self._reused = 0.0
        if prop is not None and len(prop[0]):
            shift = np.array([prior.x, prior.y]) - self.anchor
            local = prop[0] - shift
            if self.pipeline.uses_grid:  # the scan-to-grid contractor inside the propagated set
                guess = None
                if self.last_pose is not None:  # the estimate's search also starts from the odometry's
                    guess = compose(self.last_pose, np.asarray(frame.odometry.delta))
                    guess[:2] -= shift
                fs = self.pipeline.grid_set(frame, init=(local, prop[1]), guess=guess)
            else:
                fs = self.pipeline.feasible_set(frame, init=(local, prop[1]))
            if fs.status == "empty_set":
                reinit = 1
                fs = self._feasible(frame)
        else:
            reinit = int(prop is not None)  # the propagated set left the prior
            fs = self._feasible(frame)
        self.reinits += reinit
        stages = {"propagate": t_prop, **fs.stages}
        extra = {**self._extra(fs), "reinit": reinit, "propagated": int(prop is not None and not reinit),
                 "window": 0}

        # the set of this frame (anchor frame)
        if fs.status == "ok":
            poly = fs.polygon + (fs.origin - self.anchor)
            arc = fs.theta
        elif fs.status == "no_facades" and prop is not None and not reinit:
            poly, arc = prop  # nothing measured: the propagated set
        elif fs.status == "no_facades":
            self._reset(prior)
            stages["optimize"] = 0.0
            extra["window"] = 0
            return prior_estimate(prior, frame, status="no_facades", stages=stages, extra=extra)
        else:  # empty even from the prior: no set to carry
            self.poly, self.arc, self.last_pose = None, None, None
            self.window.clear()
            stages.setdefault("polygon", 0.0)
            stages["optimize"] = 0.0
            return Estimate(frame.index, frame.timestamp_s, "empty_set", stages=stages, extra=extra,
                            message="measurements inconsistent with the map under the stated bounds")
        self.poly, self.arc = poly, arc

        if fs.grid_estimate is not None:  # the grid contractor's maximum-consensus pose inside the tracked set
            pose = np.concatenate([fs.grid_estimate[:2] + (fs.origin - self.anchor), fs.grid_estimate[2:]])
            self.window.clear()
        else:  # the estimate: sliding-window bounded optimisation
            t1 = time.perf_counter()
            pose, iters, cost = self.estimator.estimate(frame, fs, poly, arc, reinit)
            stages["optimize"] = time.perf_counter() - t1
            extra.update(window=len(self.window), lm_iterations=iters, lm_cost=cost)
        self.last_pose = np.asarray(pose, dtype=float).copy()
        lo = arc.normalized()
        world = pose[:2] + self.anchor
        return Estimate(
            frame.index, frame.timestamp_s, "ok", x=float(world[0]), y=float(world[1]),
            yaw=float(wrap_angle(pose[2])), theta_lo=lo.lo, theta_hi=lo.hi,
            polygon=Polygon(poly + self.anchor), stages=stages, extra=extra,
        )

    @property
    def window(self) -> deque[_WindowFrame]:
        """The estimate's sliding window (:class:`WindowEstimator`)."""
        return self.estimator.window

    def _reset(self, prior) -> None:
        """No set to carry (a first frame without facades): start again from the next frame's measurements."""
        self.poly = box_vertices(-prior.pos_radius_m, -prior.pos_radius_m, prior.pos_radius_m, prior.pos_radius_m)
        self.poly = self.poly + (np.array([prior.x, prior.y]) - self.anchor)
        self.arc = Arc.around(prior.yaw, prior.yaw_radius_rad)
        self.last_pose = None
        self.window.clear()

    # -------------------------------------------------------------------------------------------- estimate
