"""Odometry motion model shared by the filters (``mcl``, ``ekf``, ``amcl``, ``iamcl``).

The robot moves by an odometry increment ``delta = (dx, dy, dyaw)`` expressed in its previous frame. The model
of Thrun, Burgard & Fox (*Probabilistic Robotics*, 2005, §5.4, Table 5.6) decomposes the increment into a
first rotation δrot1 (towards the direction of travel), a translation δtrans and a second rotation δrot2,
perturbs each with zero-mean Gaussian noise of variance

* ``α1·δrot1² + α2·δtrans²`` for δrot1 (and the same with δrot2 for δrot2),
* ``α3·δtrans² + α4·(δrot1² + δrot2²)`` for δtrans,

and composes the perturbed motion with the pose. This is also nav2_amcl's differential-drive model
(``motion_model/differential_motion_model.cpp``). Two details follow nav2: a translation below
:data:`MIN_TRANSLATION_M` has no direction (δrot1 = 0), and a backward motion (δrot1 ≈ ±π) scales the rotation
noise by the angle to the nearest of 0 and π, so that reversing is not mistaken for a half turn.

:func:`sample_odometry` draws particles (vectorised over particles); :func:`propagate_odometry` is the EKF's
linearised version (mean, Jacobians and process noise of the same model); :func:`increment_covariance`,
:func:`fuse_yaw_rate` and :func:`propagate_increment` split it so that a gyro's yaw increment can condition
the odometry increment first.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..geometry.se2 import (  # noqa: F401 - the model's pieces live in geometry.se2, re-exported here
    MIN_TRANSLATION_M,
    OdometryControls,
    compose,
    odometry_controls,
    wrap_angle,
)


def sample_odometry(
    poses: np.ndarray, delta: np.ndarray, alphas: Sequence[float], rng: np.random.Generator
) -> np.ndarray:
    """Move particles by an odometry increment with sampled noise (sample_motion_model_odometry).

    Parameters
    ----------
    poses
        (N, 3) particle poses (x m, y m, yaw rad) in the map frame.
    delta
        (3,) odometry increment (dx m, dy m, dyaw rad) in the previous robot frame.
    alphas
        (α1, α2, α3, α4) noise parameters (variances, see the module docstring).
    rng
        Source of the noise.

    Returns
    -------
    numpy.ndarray
        (N, 3) moved poses, yaw wrapped to (−π, π].

    References
    ----------
    Thrun, Burgard, Fox, *Probabilistic Robotics*, 2005, Table 5.6.
    """
    poses = np.asarray(poses, dtype=float)
    n = len(poses)
    u = odometry_controls(delta, alphas)
    noise = rng.standard_normal((3, n))
    rot1 = u.rot1 - np.sqrt(u.var_rot1) * noise[0]
    trans = u.trans - np.sqrt(u.var_trans) * noise[1]
    rot2 = u.rot2 - np.sqrt(u.var_rot2) * noise[2]
    heading = poses[:, 2] + rot1
    out = np.empty_like(poses)
    out[:, 0] = poses[:, 0] + trans * np.cos(heading)
    out[:, 1] = poses[:, 1] + trans * np.sin(heading)
    out[:, 2] = wrap_angle(heading + rot2)
    return out


def increment_covariance(delta: np.ndarray, alphas: Sequence[float]) -> np.ndarray:
    """(3, 3) covariance of an odometry increment (dx, dy, dyaw) in the previous robot frame.

    The first-order propagation ``V' M V'ᵀ`` of the (δrot1, δtrans, δrot2) noise variances ``M`` (Thrun et al.
    2005, Table 5.6) through ``(dx, dy, dyaw) = (δtrans cos δrot1, δtrans sin δrot1, δrot1 + δrot2)``.
    """
    u = odometry_controls(delta, alphas)
    c, s = np.cos(u.rot1), np.sin(u.rot1)
    V = np.array([[-u.trans * s, c, 0.0], [u.trans * c, s, 0.0], [1.0, 0.0, 1.0]])
    M = np.diag([u.var_rot1, u.var_trans, u.var_rot2])
    return V @ M @ V.T


def fuse_yaw_rate(
    delta: np.ndarray, cov: np.ndarray, yaw_increment: float, variance: float
) -> tuple[np.ndarray, np.ndarray]:
    """Condition an odometry increment on a gyro's yaw increment (``wu·dt``, variance ``variance``).

    A Kalman update of the increment with the measurement ``dyaw``: the yaw increment is pulled towards the
    gyro's and the position parts move with their correlation to it; the lateral noise that the gyro does not
    observe stays. Returns the (3,) increment and its (3, 3) covariance.
    """
    delta = np.asarray(delta, dtype=float)
    s = cov[2, 2] + variance
    if s <= 0:
        return delta.copy(), cov.copy()
    k = cov[:, 2] / s
    out = delta + k * wrap_angle(yaw_increment - delta[2])
    out[2] = wrap_angle(out[2])
    c = cov - np.outer(k, cov[2, :])
    return out, 0.5 * (c + c.T)


def propagate_increment(
    x: np.ndarray, P: np.ndarray, delta: np.ndarray, delta_cov: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """EKF prediction ``x ⊕ delta`` with ``P' = Jₓ P Jₓᵀ + J_δ Σ_δ J_δᵀ``.

    Parameters
    ----------
    x, P
        (3,) state (x m, y m, yaw rad) and (3, 3) covariance.
    delta, delta_cov
        (3,) increment in the previous robot frame and its (3, 3) covariance.
    """
    x = np.asarray(x, dtype=float)
    c, s = np.cos(x[2]), np.sin(x[2])
    dx, dy = float(delta[0]), float(delta[1])
    Jx = np.array([[1.0, 0.0, -s * dx - c * dy], [0.0, 1.0, c * dx - s * dy], [0.0, 0.0, 1.0]])
    Jd = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    P_new = Jx @ P @ Jx.T + Jd @ delta_cov @ Jd.T
    return compose(x, delta), 0.5 * (P_new + P_new.T)


def propagate_odometry(
    x: np.ndarray, P: np.ndarray, delta: np.ndarray, alphas: Sequence[float]
) -> tuple[np.ndarray, np.ndarray]:
    """EKF prediction with the odometry motion model.

    Mean ``x ⊕ delta``; covariance ``G P Gᵀ + V M Vᵀ`` with ``G`` the Jacobian with respect to the state,
    ``V`` the Jacobian with respect to (δrot1, δtrans, δrot2) and ``M`` their noise variances (Thrun et al.
    2005, §7.4 with the odometry model of Table 5.6), computed as :func:`propagate_increment` of
    :func:`increment_covariance` (V = J_δ V').

    Parameters
    ----------
    x
        (3,) state (x m, y m, yaw rad).
    P
        (3, 3) state covariance.
    delta
        (3,) odometry increment (dx m, dy m, dyaw rad) in the previous robot frame.
    alphas
        (α1, α2, α3, α4).

    Returns
    -------
    tuple
        ((3,) predicted state, (3, 3) predicted covariance).
    """
    return propagate_increment(x, P, delta, increment_covariance(delta, alphas))
