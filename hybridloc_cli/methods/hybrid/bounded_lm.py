"""Point-to-facade least squares (interval paper §VI, Eq. 10–11) and the two solvers.

Residual of a measured point m_l (sensor frame, 2D) associated with facade F_i (published line α_m, d_m in
the local frame)::

    f(p) = (cos α_m, sin α_m)·(R(θ)·m_l + t) − d_m,     p = (t_x, t_y, θ)           (Eq. 10)

``F(p) = f(p)ᵀ f(p)``, all points weighted equally (Eq. 11) — ``hybrid.lm_cost: paper``.

``hybrid.lm_cost: map-error`` (beyond the paper, the default): the published facade is not the true wall — its
offset and direction are off by up to the map bounds, by the same amount for every point on it. Eq. 11 treats
each of a facade's hundreds of points as independent evidence, so two nearly parallel facades whose published
directions differ by the map's angle error "intersect" tens of metres along the street, and the optimum slides
there (to the set's boundary: 4–7 m from the truth on a Karlsruhe LoD2 drive while the set's centroid was
0.1–0.3 m off). With the map error as per-facade unknowns — an offset δd and a rotation δα about the facade's
middle, zero-mean with σ = bound/√3 (uniform within the bound) — the residual of point j on facade i is
``f_j − δd_i − δα_i s_j`` (``s_j`` its position along the facade) plus the prior terms ``σ_p δd_i / σ_d`` and
``σ_p δα_i / σ_α``; minimised over the unknowns in closed form (a 2 × 2 solve per facade), the residual vector
is a fixed linear map of f, so LM runs on it unchanged. A direction the facades fix only through their
published angles is then (nearly) flat, and the isotropic damping does not move along it.

* :func:`bounded_lm` — Levenberg–Marquardt whose every iterate stays in the feasible set Φ × [θ]: a step
  that would leave it is recomputed with a higher damping factor (the paper's modification), until it fits or
  the damping exceeds its limit (then the iterate stays where it is). Starts inside the set.
* :func:`unbounded_lm` — the same residuals and association, solved by plain LM, the paper's comparison:
  by default the very same iteration as :func:`bounded_lm` with the bound check removed (so the two differ
  only in the bounds, as in the paper's Tables I–III), or ``solver="scipy-lm"``:
  ``scipy.optimize.least_squares(method="lm")`` (MINPACK). With a single matched facade the position along it
  is unobservable; MINPACK then drifts along that null direction (measured: 0.9–136 km on frames of a
  simulated drive), which says more about MINPACK's handling of rank deficiency than about bounds, so it is
  not the default. Our damping is isotropic in the position (Marquardt's in the yaw), so it does not move
  along a position direction with no gradient (Marquardt's ``diag(JᵀJ)`` does, unless the direction is an
  axis).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
from scipy.optimize import least_squares

from ...geometry.polygon import HalfPlanes


@dataclass(frozen=True)
class Problem:
    """Stacked association: ``points`` (M, 2) sensor frame; ``normals`` (M, 2) and ``offsets`` (M,) of each
    point's facade line in the local map frame."""

    points: np.ndarray
    normals: np.ndarray
    offsets: np.ndarray
    #: the map-error cost (module docstring): (M,) facade of each point (0 … G−1), (M,) its position along
    #: the facade from the facade's middle (m), and (σ_p, σ_d, σ_α) — point, offset (m) and direction (rad)
    group: np.ndarray | None = None
    lever: np.ndarray | None = None
    sigmas: tuple[float, float, float] = (1.0, 1.0, 1.0)
    #: a Gaussian pseudo-measurement of the pose, residual ``prior_sqrt_info @ (p − prior_mean)`` (appended)
    prior_mean: np.ndarray | None = None
    prior_sqrt_info: np.ndarray | None = None
    #: (G,) the map's facade index of each group (which facade's map error the group's unknowns are)
    facades: np.ndarray | None = None

    def _raw(self, p: np.ndarray) -> np.ndarray:
        c, s = np.cos(p[2]), np.sin(p[2])
        x = c * self.points[:, 0] - s * self.points[:, 1] + p[0]
        y = s * self.points[:, 0] + c * self.points[:, 1] + p[1]
        return self.normals[:, 0] * x + self.normals[:, 1] * y - self.offsets

    def _raw_jacobian(self, p: np.ndarray) -> np.ndarray:
        c, s = np.cos(p[2]), np.sin(p[2])
        dx = -s * self.points[:, 0] - c * self.points[:, 1]
        dy = c * self.points[:, 0] - s * self.points[:, 1]
        nx, ny = self.normals[:, 0], self.normals[:, 1]
        return np.stack([nx, ny, nx * dx + ny * dy], axis=1)

    @cached_property
    def _facade_normal_equations(self) -> tuple[int, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Per facade the 2 × 2 normal equations of (δd, δα) — they depend on the levers only: (G, w0, w1,
        w2, det)."""
        g, s = self.group, self.lever
        sp, sd, sa = self.sigmas
        n = int(g.max()) + 1
        w0 = np.bincount(g, minlength=n).astype(float) + (sp / sd) ** 2
        w1 = np.bincount(g, weights=s, minlength=n)
        w2 = np.bincount(g, weights=s * s, minlength=n) + (sp / sa) ** 2
        return n, w0, w1, w2, w0 * w2 - w1 * w1

    def _marginal(self, f: np.ndarray) -> np.ndarray:
        """[f − δd − δα·s ; σ_p δd / σ_d ; σ_p δα / σ_α] with (δd, δα) per facade minimising its squared norm;
        ``f`` (M,) or (M, k) — linear in f, so a Jacobian maps the same way."""
        g, s = self.group, self.lever
        sp, sd, sa = self.sigmas
        n, w0, w1, w2, det = self._facade_normal_equations
        cols = f.reshape(len(g), -1)
        k = cols.shape[1]
        gk = (g[None, :] + n * np.arange(k)[:, None]).ravel()  # facade × column, column-major
        r0 = np.bincount(gk, weights=cols.T.ravel(), minlength=n * k).reshape(k, n).T
        r1 = np.bincount(gk, weights=(cols * s[:, None]).T.ravel(), minlength=n * k).reshape(k, n).T
        dd = (w2[:, None] * r0 - w1[:, None] * r1) / det[:, None]  # (G, k)
        da = (w0[:, None] * r1 - w1[:, None] * r0) / det[:, None]
        res = np.concatenate([cols - dd[g] - da[g] * s[:, None], (sp / sd) * dd, (sp / sa) * da], axis=0)
        return res[:, 0] if f.ndim == 1 else res

    def residuals(self, p: np.ndarray) -> np.ndarray:
        f = self._raw(p)
        f = f if self.group is None else self._marginal(f)
        if self.prior_mean is None:
            return f
        return np.concatenate([f, self.prior_sqrt_info @ (np.asarray(p, float) - self.prior_mean)])

    def jacobian(self, p: np.ndarray) -> np.ndarray:
        J = self._raw_jacobian(p)
        J = J if self.group is None else self._marginal(J)
        return J if self.prior_mean is None else np.concatenate([J, self.prior_sqrt_info], axis=0)


@dataclass(frozen=True)
class LMResult:
    p: np.ndarray
    cost: float
    iterations: int
    rejected_outside: int


def bounded_lm(
    problem: Problem,
    p0: np.ndarray,
    region: HalfPlanes | None,
    theta_lo: float,
    theta_hi: float,
    *,
    max_iterations: int = 50,
    damping: float = 1e-3,
    increase: float = 10.0,
    max_damping: float = 1e12,
    tol: float = 1e-10,
) -> LMResult:
    """LM inside ``region`` (position half-planes) × [theta_lo, theta_hi]; ``p0`` must lie inside.
    ``region=None`` removes the bounds (plain LM)."""

    def inside(p):
        if region is None:
            return True
        return bool(region.contains(p[None, :2])[0]) and theta_lo <= p[2] <= theta_hi

    p = np.asarray(p0, dtype=float).copy()
    f = problem.residuals(p)
    cost = float(f @ f)
    lam = damping
    outside = 0
    it = 0
    for it in range(1, max_iterations + 1):
        J = problem.jacobian(p)
        A = J.T @ J
        g = J.T @ f
        # damping: isotropic in the position (the mean of its two diagonal entries), Marquardt's in the yaw.
        # A position direction the residuals do not see (along a single facade) is then an eigenvector of
        # A + λD with no gradient, and no step moves along it; Marquardt's diag(JᵀJ) would, for any facade
        # not parallel to an axis.
        dp = max(0.5 * (A[0, 0] + A[1, 1]), 1e-12)
        D = np.diag([dp, dp, max(A[2, 2], 1e-12)])
        improved = False
        while lam <= max_damping:
            try:
                step = np.linalg.solve(A + lam * D, -g)
            except np.linalg.LinAlgError:
                lam *= increase
                continue
            cand = p + step
            if not inside(cand):
                outside += 1
                lam *= increase
                continue
            fc = problem.residuals(cand)
            cc = float(fc @ fc)
            if cc < cost:
                rel = (cost - cc) / max(cost, 1e-300)
                p, f, cost = cand, fc, cc
                lam = max(lam / increase, 1e-12)
                improved = True
                if rel < tol or np.max(np.abs(step)) < 1e-9:
                    return LMResult(p, cost, it, outside)
                break
            lam *= increase
        if not improved:
            break
    return LMResult(p, cost, it, outside)


def unbounded_lm(problem: Problem, p0: np.ndarray, *, max_iterations: int = 50, solver: str = "lm",
                 **lm_options) -> LMResult:
    """Plain LM on the same residuals: ``solver="lm"`` (the bounded iteration without bounds) or
    ``"scipy-lm"`` (MINPACK)."""
    if solver == "lm":
        return bounded_lm(problem, p0, None, -np.inf, np.inf, max_iterations=max_iterations, **lm_options)
    if len(problem.points) < 3:
        return LMResult(np.asarray(p0, float), float("nan"), 0, 0)
    res = least_squares(
        problem.residuals,
        np.asarray(p0, dtype=float),
        jac=problem.jacobian,
        method="lm",
        max_nfev=max_iterations * 10,
        xtol=1e-12,
        ftol=1e-12,
    )
    return LMResult(res.x, float(2.0 * res.cost), int(res.nfev), 0)
