"""Planar rigid motions SE(2): the one place where poses are composed, inverted and differenced, where the
odometry noise model lives, and its interval (bounded-error) counterpart.

A pose or an increment is a (…, 3) array ``(x m, y m, yaw rad)``, vectorised over the leading axes; yaw is
wrapped to (−π, π]. ``compose(a, b)`` is ``a ⊕ b`` (``b`` expressed in ``a``'s frame), ``between(a, b)`` is
``a⁻¹ ⊕ b``: the increment from the earlier pose ``a`` to the later pose ``b`` in ``a``'s body frame — what an
odometry sensor reports.

Odometry noise (probabilistic)
    The model of Thrun, Burgard & Fox (*Probabilistic Robotics*, 2005, Table 5.6; nav2_amcl's differential
    model): an increment is split into a rotation δrot1 towards the direction of travel, a translation δtrans
    ≥ 0 and a second rotation δrot2, each perturbed by a zero-mean Gaussian of variance
    ``α1·r1² + α2·δtrans²``, ``α3·δtrans² + α4·(r1² + r2²)``, ``α1·r2² + α2·δtrans²``. Reverse motion: δrot1
    is then ≈ ±π, and ``r1``, ``r2`` are the angles of δrot1, δrot2 to the *nearest of 0 and π* — reversing is
    not mistaken for a half turn (nav2's convention), and a backward step gets the noise of the same forward
    step. Below :data:`MIN_TRANSLATION_M` the direction of travel is undefined and δrot1 = 0.

Odometry bounds (interval)
    DESIGN §2 ``--odometry-bounds FRAC,M,DEG``: for each increment, in the earlier pose's body frame,
    ``|e_dx|, |e_dy| ≤ M + FRAC·‖(dx, dy)‖`` of the *true* increment and ``|e_dyaw| ≤ DEG``.
    :meth:`OdometryBounds.increment_box` bounds the true increment from the *measured* one,
    :func:`compose_box` is the interval ⊕, and :func:`propagate_set` carries a pose set (convex polygon ×
    arc) through an increment: a sound, outward-rounded polygon enclosure of the Minkowski sum
    ``Φ ⊕ {R(θ)·d : θ ∈ [θ], d ∈ [d]}`` and the arc ``[θ] + [dyaw]``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .interval import Interval

TWO_PI = 2.0 * np.pi
#: below this translation (m) the direction of travel is undefined and δrot1 is set to 0
MIN_TRANSLATION_M = 1e-3
#: sub-arcs of at most this width (rad) when a box is swept over an orientation arc
MAX_SWEEP_STEP_RAD = np.deg2rad(2.0)


def wrap_angle(a):
    """Wrap angles (radians, scalar or array) to (−π, π]."""
    w = np.mod(np.asarray(a, dtype=float) + np.pi, TWO_PI) - np.pi
    w = np.where(w <= -np.pi, w + TWO_PI, w)
    return float(w) if np.ndim(w) == 0 else w


# ------------------------------------------------------------------------------------------------------
# poses
# ------------------------------------------------------------------------------------------------------
def compose(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a ⊕ b`` for (…, 3) poses (broadcasting): ``b`` expressed in ``a``'s frame, the result in ``a``'s
    parent frame, yaw wrapped to (−π, π]."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[..., 0] = a[..., 0] + c * b[..., 0] - s * b[..., 1]
    out[..., 1] = a[..., 1] + s * b[..., 0] + c * b[..., 1]
    out[..., 2] = wrap_angle(a[..., 2] + b[..., 2])
    return out


def inverse(a: np.ndarray) -> np.ndarray:
    """``a⁻¹`` for (…, 3) poses: ``compose(a, inverse(a)) = 0``."""
    a = np.asarray(a, dtype=float)
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    out = np.empty(a.shape)
    out[..., 0] = -c * a[..., 0] - s * a[..., 1]
    out[..., 1] = s * a[..., 0] - c * a[..., 1]
    out[..., 2] = wrap_angle(-a[..., 2])
    return out


def between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The increment ``a⁻¹ ⊕ b`` from the earlier pose ``a`` to the later pose ``b``, in ``a``'s body frame
    ((…, 3) → (…, 3)); ``compose(a, between(a, b)) = b``."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    dx, dy = b[..., 0] - a[..., 0], b[..., 1] - a[..., 1]
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[..., 0] = c * dx + s * dy
    out[..., 1] = -s * dx + c * dy
    out[..., 2] = wrap_angle(b[..., 2] - a[..., 2])
    return out


# ------------------------------------------------------------------------------------------------------
# odometry noise model (probabilistic)
# ------------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class OdometryControls:
    """Increments as (δrot1, δtrans, δrot2) with the noise variances of each (rad², m², rad²); floats for one
    increment, (N,) arrays for many."""

    rot1: float | np.ndarray
    trans: float | np.ndarray
    rot2: float | np.ndarray
    var_rot1: float | np.ndarray
    var_trans: float | np.ndarray
    var_rot2: float | np.ndarray


def _to_nearest_0_or_pi(a: np.ndarray) -> np.ndarray:
    return np.minimum(np.abs(wrap_angle(a)), np.abs(wrap_angle(a - np.pi)))


def odometry_controls(delta: np.ndarray, alphas: Sequence[float]) -> OdometryControls:
    """Split odometry increments into rotation–translation–rotation and their noise variances.

    Parameters
    ----------
    delta
        (3,) or (N, 3) increments (dx m, dy m, dyaw rad) in the earlier pose's frame.
    alphas
        (α1, α2, α3, α4) (rad²/rad², rad²/m², m²/m², m²/rad²).

    Returns
    -------
    OdometryControls
        δrot1, δtrans, δrot2 and their variances; floats for a (3,) input.

    References
    ----------
    Thrun, Burgard, Fox, *Probabilistic Robotics*, 2005, Table 5.6; reverse motion as nav2_amcl.
    """
    a1, a2, a3, a4 = (float(a) for a in alphas)
    d = np.asarray(delta, dtype=float)
    trans = np.hypot(d[..., 0], d[..., 1])
    rot1 = np.where(trans >= MIN_TRANSLATION_M, np.arctan2(d[..., 1], d[..., 0]), 0.0)
    rot2 = wrap_angle(d[..., 2] - rot1)
    r1, r2 = _to_nearest_0_or_pi(rot1), _to_nearest_0_or_pi(rot2)
    vals = (rot1, trans, rot2, a1 * r1**2 + a2 * trans**2, a3 * trans**2 + a4 * (r1**2 + r2**2),
            a1 * r2**2 + a2 * trans**2)
    if d.ndim == 1:
        vals = tuple(float(v) for v in vals)
    return OdometryControls(*vals)


def perturb_odometry(delta: np.ndarray, alphas: Sequence[float], normals: np.ndarray) -> np.ndarray:
    """Increments perturbed by the odometry noise model (sample_motion_model_odometry).

    Parameters
    ----------
    delta
        (3,) or (N, 3) true increments (dx m, dy m, dyaw rad) in the earlier pose's frame; NaN rows stay NaN.
    alphas
        (α1, α2, α3, α4), see :func:`odometry_controls`.
    normals
        (…, 3) standard normal samples (broadcast against ``delta``): the noise of δrot1, δtrans, δrot2 is
        ``σ·normals[..., k]``.

    Returns
    -------
    numpy.ndarray
        The perturbed increments, shape of the broadcast, yaw wrapped.
    """
    u = odometry_controls(np.asarray(delta, dtype=float).reshape(-1, 3), alphas)
    z = np.asarray(normals, dtype=float)
    shape = np.broadcast_shapes(np.shape(delta), z.shape)
    z = np.broadcast_to(z, shape).reshape(-1, 3)
    rot1 = u.rot1 + np.sqrt(u.var_rot1) * z[:, 0]
    trans = u.trans + np.sqrt(u.var_trans) * z[:, 1]
    rot2 = u.rot2 + np.sqrt(u.var_rot2) * z[:, 2]
    out = np.stack([trans * np.cos(rot1), trans * np.sin(rot1), wrap_angle(rot1 + rot2)], axis=-1)
    return out.reshape(shape)


def bounded_increment_errors(true_delta: np.ndarray, bounds: tuple[float, float, float], fraction: float,
                             correlation_frames: float, rng: np.random.Generator, yaw_frac: float = 0.0,
                             yaw_deg_per_m: float = 0.0) -> np.ndarray:
    """(K, 3) errors (m, m, rad) of K true increments (K, 3) within ``fraction`` × the bounds (FRAC, M, DEG):
    ``e_k = fraction · b_k · (0.7·β + 0.3·w_k)`` with ``b_k`` the bounds of the true increment, ``β = ±U[0.5, 1]³``
    constant (a scale / bias part) and ``w_k`` a first-order filtered ``U[−1, 1]³`` (time constant
    ``correlation_frames``); the yaw bound ``DEG + yaw_frac·|dyaw| + yaw_deg_per_m·‖d‖`` (see
    :class:`OdometryBounds`): the bounded odometry of ``simulate --odometry-noise`` and of laser logs with
    ``dataset.odometry_model: bounded``."""
    frac, m, deg = (float(v) for v in bounds)
    k = len(true_delta)
    beta = rng.choice([-1.0, 1.0], 3) * rng.uniform(0.5, 1.0, 3)
    xi = rng.uniform(-1.0, 1.0, (k, 3))
    rho = float(np.exp(-1.0 / correlation_frames))
    w = np.empty((k, 3))
    prev = xi[0] if k else np.zeros(3)
    for i in range(k):  # a first-order filter over K ≤ thousands of steps (3 values each)
        prev = rho * prev + (1.0 - rho) * xi[i] if i else prev
        w[i] = prev
    u = 0.7 * beta + 0.3 * w
    bt = m + frac * np.hypot(true_delta[:, 0], true_delta[:, 1])
    by = np.deg2rad(deg) + yaw_frac * np.abs(true_delta[:, 2]) + np.deg2rad(yaw_deg_per_m) * np.hypot(
        true_delta[:, 0], true_delta[:, 1])
    b = np.stack([bt, bt, by], axis=1)
    return fraction * b * u


# ------------------------------------------------------------------------------------------------------
# odometry bounds (interval counterpart)
# ------------------------------------------------------------------------------------------------------
def _up(x):
    return np.nextafter(x, np.inf)


def _down(x):
    return np.nextafter(x, -np.inf)


@dataclass(frozen=True)
class OdometryBounds:
    """Declared odometry error bounds (DESIGN §2): ``|e_dx|, |e_dy| ≤ trans_m + trans_frac·‖d_true‖`` (body
    frame of the earlier pose) and ``|e_dyaw| ≤ yaw_rad + yaw_frac·|dyaw_true| + yaw_per_m·‖d_true‖`` per
    increment (the last two 0 unless configured: a heading error growing with the turn — a wheelbase error —
    and with the distance — unequal wheel diameters)."""

    trans_frac: float
    trans_m: float
    yaw_rad: float
    yaw_frac: float = 0.0
    yaw_per_m: float = 0.0

    def __post_init__(self) -> None:
        for name in ("trans_frac", "trans_m", "yaw_rad", "yaw_frac", "yaw_per_m"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise ValueError(f"OdometryBounds.{name}: expected a finite value ≥ 0, got {v}")
        if self.trans_frac >= 1.0 / np.sqrt(2.0):
            raise ValueError(f"OdometryBounds.trans_frac: expected < 0.7071, got {self.trans_frac}")
        if self.yaw_frac >= 1.0:
            raise ValueError(f"OdometryBounds.yaw_frac: expected < 1, got {self.yaw_frac}")

    @classmethod
    def from_config(cls, odo) -> OdometryBounds:
        """From the ``odometry`` config section (``trans_bound_frac``, ``trans_bound_m``, ``yaw_bound_deg``,
        ``yaw_bound_frac``, ``yaw_bound_deg_per_m``)."""
        return cls(float(odo.trans_bound_frac), float(odo.trans_bound_m), float(np.deg2rad(odo.yaw_bound_deg)),
                   float(odo.yaw_bound_frac), float(np.deg2rad(odo.yaw_bound_deg_per_m)))

    def yaw_bound(self, true_delta: np.ndarray) -> np.ndarray:
        """(…,) the yaw bound of true increments (…, 3)."""
        d = np.asarray(true_delta, dtype=float)
        return self.yaw_rad + self.yaw_frac * np.abs(d[..., 2]) + self.yaw_per_m * np.hypot(d[..., 0], d[..., 1])

    def measured_yaw_bound(self, measured: np.ndarray) -> np.ndarray:
        """(…,) a sound bound of the yaw error given the *measured* increment: from ``|dyaw_true| ≤ |dỹaw| + e``
        and ``‖d_true‖ ≤ ‖d̃‖ + √2·e_t`` (``e_t`` :meth:`measured_translation_bound`),
        ``e ≤ (yaw_rad + yaw_frac·|dỹaw| + yaw_per_m·(‖d̃‖ + √2·e_t)) / (1 − yaw_frac)``, rounded up."""
        d = np.asarray(measured, dtype=float)
        if self.yaw_frac == 0.0 and self.yaw_per_m == 0.0:
            return np.broadcast_to(_up(self.yaw_rad), d.shape[:-1]).astype(float)
        dist = _up(_up(np.hypot(d[..., 0], d[..., 1]) * (1 + 1e-15))
                   + _up(_up(np.sqrt(2.0)) * self.measured_translation_bound(d)))
        num = _up(_up(self.yaw_rad + _up(self.yaw_frac * np.abs(d[..., 2]))) + _up(self.yaw_per_m * dist))
        den = _down(1.0 - self.yaw_frac)
        return _up(_up(num / den) * (1 + 1e-15))

    def translation_bound(self, true_delta: np.ndarray) -> np.ndarray:
        """(…,) the per-axis translation bound of true increments (…, 3)."""
        d = np.asarray(true_delta, dtype=float)
        return self.trans_m + self.trans_frac * np.hypot(d[..., 0], d[..., 1])

    def measured_translation_bound(self, measured: np.ndarray) -> np.ndarray:
        """(…,) a sound per-axis bound of the translation error given the *measured* increment: from
        ``‖d_true‖ ≤ ‖d̃‖ + √2·e`` and ``e ≤ M + FRAC·‖d_true‖``, ``e ≤ (M + FRAC·‖d̃‖) / (1 − √2·FRAC)``,
        rounded up."""
        d = np.asarray(measured, dtype=float)
        num = _up(_up(self.trans_m + _up(self.trans_frac * _up(np.hypot(d[..., 0], d[..., 1]) * (1 + 1e-15)))))
        den = _down(1.0 - _up(self.trans_frac * _up(np.sqrt(2.0))))
        return _up(_up(num / den) * (1 + 1e-15))

    def increment_box(self, measured: np.ndarray) -> tuple[Interval, Interval, Interval]:
        """Enclosure of the true increment ([dx], [dy], [dyaw]) given a measured (3,) or (N, 3) increment."""
        d = np.asarray(measured, dtype=float)
        e = self.measured_translation_bound(d)
        return (Interval.around(d[..., 0], e), Interval.around(d[..., 1], e),
                Interval.around(d[..., 2], self.measured_yaw_bound(d)))


def compose_box(x: Interval, y: Interval, th: Interval, dx: Interval, dy: Interval, dth: Interval
                ) -> tuple[Interval, Interval, Interval]:
    """Interval ``⊕``: an enclosure (outward rounded) of ``{p ⊕ d : p ∈ [x]×[y]×[θ], d ∈ [dx]×[dy]×[dθ]}``;
    the yaw is not wrapped (it is a real interval on the branch of ``[θ] + [dθ]``)."""
    c, s = th.cos(), th.sin()
    return x + (c * dx - s * dy), y + (s * dx + c * dy), th + dth


def swept_box(dx: Interval, dy: Interval, lo: float, width: float) -> np.ndarray:
    """Points (K, 2) whose convex hull encloses ``{R(θ)·d : θ ∈ [lo, lo + width], d ∈ [dx] × [dy]}`` (scalar
    intervals): for sub-arcs of at most :data:`MAX_SWEEP_STEP_RAD`, each corner's arc is enclosed by its two
    end points and the meeting point of the end tangents (at radius ``r / cos(h)``, h = half the sub-arc);
    the rotated box at any θ is the hull of its rotated corners, so the hull of all points encloses the sweep
    (up to rounding, which :func:`propagate_set` covers)."""
    corners = np.array([[dx.lo, dy.lo], [dx.hi, dy.lo], [dx.hi, dy.hi], [dx.lo, dy.hi]], dtype=float)
    n = max(1, int(np.ceil(min(width, TWO_PI) / MAX_SWEEP_STEP_RAD)))
    step = min(width, TWO_PI) / n
    a = lo + step * np.arange(n + 1)  # sub-arc ends
    mids = a[:-1] + 0.5 * step
    grow = 1.0 / np.cos(0.5 * step) * (1.0 + 1e-12)
    ang = np.concatenate([a, mids])
    scale = np.concatenate([np.ones(n + 1), np.full(n, grow)])
    c, s = np.cos(ang) * scale, np.sin(ang) * scale
    px = c[:, None] * corners[None, :, 0] - s[:, None] * corners[None, :, 1]
    py = s[:, None] * corners[None, :, 0] + c[:, None] * corners[None, :, 1]
    return np.stack([px.ravel(), py.ravel()], axis=1)


#: directions of the support function that represents a propagated set (its polygon has at most this many
#: edges; an edge of length L between two directions costs at most L·tan(π/K)/2 of outward slack, ~4 cm for
#: L = 10 m; a polygon whose edges lie on these directions is represented exactly, so it does not accumulate)
SUPPORT_DIRECTIONS = 360


def propagate_set(polygon: np.ndarray, theta_lo: float, theta_width: float, measured: np.ndarray,
                  bounds: OdometryBounds) -> tuple[np.ndarray, float, float]:
    """Carry a pose set through a measured odometry increment under its declared bounds.

    Parameters
    ----------
    polygon
        (V, 2) convex position polygon (CCW, any fixed frame, e.g. local to a map origin).
    theta_lo, theta_width
        The orientation arc ``[θ_lo, θ_lo + width]`` (rad) of the set.
    measured
        (3,) measured increment (dx m, dy m, dyaw rad) in the earlier pose's body frame.
    bounds
        The declared error bounds.

    Returns
    -------
    (vertices, lo, width)
        A convex polygon (V', 2, CCW) enclosing ``{t + R(θ)·d : t ∈ Φ, θ ∈ [θ], d ∈ [d]}`` with ``[d]`` the
        true increments consistent with ``measured`` (:meth:`OdometryBounds.increment_box`); and the arc
        ``[θ] + [dyaw]`` (outward rounded).

    Notes
    -----
    The Minkowski sum is built from support functions, ``h_{Φ⊕Q}(n) = h_Φ(n) + h_Q(n)`` (Q = the swept
    increment box, :func:`swept_box`), sampled in :data:`SUPPORT_DIRECTIONS` directions: the polygon is the
    intersection of those support half-planes, every offset raised by ``1e-9·(1 + |coordinates|)`` m to cover
    rounding. Its size stays bounded however many steps are taken.
    """
    from scipy.spatial import ConvexHull

    poly = np.asarray(polygon, dtype=float)
    dx, dy, dth = bounds.increment_box(np.asarray(measured, dtype=float))
    q = swept_box(dx, dy, float(theta_lo), float(theta_width))
    k = SUPPORT_DIRECTIONS
    ang = TWO_PI * np.arange(k) / k
    n = np.stack([np.cos(ang), np.sin(ang)], axis=1)
    scale = float(np.max(np.abs(poly)) + np.max(np.abs(q)))
    eps = 1e-9 * (1.0 + scale)
    h = np.max(poly @ n.T, axis=0) + np.max(q @ n.T, axis=0) + eps
    # vertices: intersections of consecutive support lines (every support line touches the set)
    n2, h2 = np.roll(n, -1, axis=0), np.roll(h, -1)
    det = n[:, 0] * n2[:, 1] - n[:, 1] * n2[:, 0]
    vx = (h * n2[:, 1] - h2 * n[:, 1]) / det
    vy = (n[:, 0] * h2 - n2[:, 0] * h) / det
    v = np.stack([vx, vy], axis=1)
    try:  # the hull removes rounding-sized inversions at degenerate edges (it only adds area)
        out = v[ConvexHull(v).vertices]
    except Exception:  # noqa: BLE001 - a degenerate (point-like) set: its bounding box, widened
        lo, hi = v.min(axis=0) - eps, v.max(axis=0) + eps
        out = np.array([[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]]])
    new_lo = float(_down(_down(theta_lo + float(dth.lo)) - 1e-13))
    new_width = float(_up(_up(float(theta_width) + _up(float(dth.hi) - float(dth.lo))) + 2e-13))
    return out, new_lo, new_width
