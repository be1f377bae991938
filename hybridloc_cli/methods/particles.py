"""Particle-filter core shared by ``mcl``, ``amcl`` and ``iamcl`` (the ``pf/`` part of nav2_amcl).

Pure functions over arrays: particles are (N, 3) poses (x m, y m, yaw rad) in the map frame and (N,) weights
that sum to one. Nothing here knows about maps or sensors.
"""

from __future__ import annotations

import numpy as np

from ..types import wrap_angle


def normalize_log_weights(log_w: np.ndarray) -> np.ndarray:
    """Weights from log-weights, normalised to sum to one without overflow.

    Parameters
    ----------
    log_w
        (N,) unnormalised log-weights; ``-inf`` is allowed (weight 0).

    Returns
    -------
    numpy.ndarray
        (N,) weights ≥ 0 summing to one. If every log-weight is ``-inf`` (or NaN) the weights are uniform:
        the measurement carried no information the particles could be ranked by.
    """
    log_w = np.asarray(log_w, dtype=float)
    finite = np.isfinite(log_w)
    if not finite.any():
        return np.full(len(log_w), 1.0 / len(log_w))
    w = np.exp(np.where(finite, log_w - log_w[finite].max(), -np.inf))
    return w / w.sum()


def effective_sample_size(weights: np.ndarray) -> float:
    """Kish's effective sample size ``1 / Σ wᵢ²`` of normalised weights (N for uniform weights, 1 for one)."""
    w = np.asarray(weights, dtype=float)
    return float(1.0 / np.sum(w * w))


def systematic_resample(weights: np.ndarray, rng: np.random.Generator, n: int | None = None) -> np.ndarray:
    """Low-variance (systematic) resampling.

    One uniform offset ``u ~ U[0, 1/n)`` and the ``n`` equally spaced pointers ``u + k/n`` select particles
    from the cumulative weights. Particle ``i`` is copied ``⌊n·wᵢ⌋`` or ``⌈n·wᵢ⌉`` times and its expected
    number of copies is exactly ``n·wᵢ`` (unbiased).

    Parameters
    ----------
    weights
        (N,) normalised weights.
    rng
        Source of the single random offset.
    n
        Number of particles to draw (default N).

    Returns
    -------
    numpy.ndarray
        (n,) int64 indices into the particles, non-decreasing.

    References
    ----------
    Thrun, Burgard, Fox, *Probabilistic Robotics*, 2005, Table 4.4 (low_variance_sampler).
    """
    w = np.asarray(weights, dtype=float)
    n = len(w) if n is None else int(n)
    cum = np.cumsum(w)
    cum /= cum[-1]
    pointers = (rng.random() + np.arange(n)) / n
    idx = np.searchsorted(cum, pointers, side="right")
    return np.minimum(idx, len(w) - 1).astype(np.int64)


def weighted_mean_pose(poses: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Weighted mean of poses; the yaw is the circular mean ``atan2(Σ w sin ψ, Σ w cos ψ)``.

    Parameters
    ----------
    poses
        (N, 3) poses (x m, y m, yaw rad).
    weights
        (N,) weights (normalised or not).

    Returns
    -------
    numpy.ndarray
        (3,) mean pose, yaw in (−π, π].
    """
    p = np.asarray(poses, dtype=float)
    w = np.asarray(weights, dtype=float)
    w = w / w.sum()
    x = float(w @ p[:, 0])
    y = float(w @ p[:, 1])
    yaw = float(np.arctan2(w @ np.sin(p[:, 2]), w @ np.cos(p[:, 2])))
    return np.array([x, y, wrap_angle(yaw)])


def weighted_covariance(poses: np.ndarray, weights: np.ndarray, mean: np.ndarray | None = None) -> np.ndarray:
    """(3, 3) weighted covariance of poses around ``mean`` (yaw differences wrapped)."""
    p = np.asarray(poses, dtype=float)
    w = np.asarray(weights, dtype=float)
    w = w / w.sum()
    m = weighted_mean_pose(p, w) if mean is None else np.asarray(mean, dtype=float)
    d = p - m
    d[:, 2] = wrap_angle(d[:, 2])
    return (d * w[:, None]).T @ d


def uniform_poses(
    n: int,
    box: tuple[float, float, float, float],
    yaw: float,
    yaw_radius: float,
    rng: np.random.Generator,
) -> np.ndarray:
    """``n`` poses drawn uniformly in an axis-aligned box × yaw interval.

    Parameters
    ----------
    n
        Number of poses.
    box
        (xmin, ymin, xmax, ymax) in the map frame (m).
    yaw, yaw_radius
        Centre and half-width of the yaw interval (rad).
    rng
        Source of the samples.

    Returns
    -------
    numpy.ndarray
        (n, 3) poses, yaw wrapped to (−π, π].
    """
    xmin, ymin, xmax, ymax = box
    u = rng.random((n, 3))
    out = np.empty((n, 3))
    out[:, 0] = xmin + (xmax - xmin) * u[:, 0]
    out[:, 1] = ymin + (ymax - ymin) * u[:, 1]
    out[:, 2] = wrap_angle(yaw + yaw_radius * (2.0 * u[:, 2] - 1.0))
    return out
