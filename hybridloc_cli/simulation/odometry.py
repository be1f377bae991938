"""Dead-reckoned OXTS with bounded increment errors (``simulate --odometry-noise FRAC,M,DEG``).

Real odometry is not exact: its per-step errors are mostly systematic (a speed scale error, a gyro bias) plus
a slowly varying part. The simulator draws, for each LiDAR increment (body frame of the earlier pose), errors

    e_k = f · b_k · (0.7·β + 0.3·w_k),   β = ±U[0.5, 1]³ constant,   w_k = ρ·w_{k−1} + (1 − ρ)·ξ_k,  ξ_k ~ U[−1, 1]³

with ``b_k = (M + FRAC·‖d_k‖, M + FRAC·‖d_k‖, DEG)`` the declared bounds of the *true* increment ``d_k``,
``f`` = ``odometry.error_fraction`` (0.8) and ``ρ = exp(−1 / correlation_frames)``; since |β|, |w_k| ≤ 1 every
error is within ``f`` times its bound by construction, and the systematic part keeps most errors at 35–100 %
of that. The measured increments are turned back into the
OXTS velocities (``vf``, ``vl``, ``wu``) that the KITTI loader integrates (``datasets.kitti.oxts_odometry``:
trapezoid of consecutive velocities, a constant twist over Δt, conjugated by the IMU's pose in the LiDAR
frame), so ``hybridloc run`` sees exactly these increments (up to float rounding, ~1e-12 m).
"""

from __future__ import annotations

import numpy as np

from ..geometry.se2 import between, bounded_increment_errors, compose, inverse


def velocities_for_increments(delta_lidar: np.ndarray, dt: np.ndarray, C: np.ndarray, v0: np.ndarray) -> np.ndarray:
    """OXTS velocities (N, 3) = (vf m/s, vl m/s, wu rad/s) whose integration by the KITTI loader gives the
    LiDAR increments ``delta_lidar`` (N−1, 3) over ``dt`` (N−1,) s.

    ``C``: (3,) the IMU's planar pose in the LiDAR frame; ``v0``: (3,) the velocities at frame 0. The loader
    integrates the trapezoid mean ``½(v_{k−1} + v_k)`` as a constant twist, so ``v_k = 2·mean_k − v_{k−1}``.
    """
    d_imu = compose(compose(inverse(C), delta_lidar), C)
    th = d_imu[:, 2]
    small = np.abs(th) < 1e-9
    th_safe = np.where(small, 1.0, th)
    a = np.where(small, 1.0 - th**2 / 6.0, np.sin(th_safe) / th_safe)
    b = np.where(small, th / 2.0, (1.0 - np.cos(th_safe)) / th_safe)
    det = (a * a + b * b) * dt
    mean = np.stack([(a * d_imu[:, 0] + b * d_imu[:, 1]) / det, (-b * d_imu[:, 0] + a * d_imu[:, 1]) / det,
                     th / dt], axis=1)
    v = np.empty((len(delta_lidar) + 1, 3))
    v[0] = v0
    for k in range(len(mean)):  # the trapezoid recursion is sequential (N frames, 3 values)
        v[k + 1] = 2.0 * mean[k] - v[k]
    return v


def dead_reckoned_oxts(lidar_poses: np.ndarray, t: np.ndarray, C: np.ndarray, v0: np.ndarray,
                       bounds: tuple[float, float, float], fraction: float, correlation_frames: float,
                       rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """(velocities (N, 3), errors (N−1, 3)) of a drive's LiDAR poses (N, 3) at times ``t`` (N,)."""
    true_d = between(lidar_poses[:-1], lidar_poses[1:])
    err = bounded_increment_errors(true_d, bounds, fraction, correlation_frames, rng)
    meas = true_d + err
    return velocities_for_increments(meas, np.diff(t), C, v0), err
