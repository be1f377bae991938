"""Scan-to-map alignment inside a prior: the pose in a box × yaw interval whose scan fits the likelihood field
best, by an exhaustive coarse search and a local refinement (both vectorised over the candidate poses).

The EKF uses it to start from where the first scan fits the map instead of the prior's centre
(``ekf.init_align``): the corner association of Eq. 9–10 needs a prediction within a few decimetres, and a
GNSS-like prior of 5 m radius admits wrong corners through the gate (docs/indoor.md, "The EKF on the logs").
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..types import wrap_angle
from .likelihood import LikelihoodField

#: candidate poses scored per vectorised block (poses × beams lookups stay below ~4 M)
_BLOCK = 60_000


@dataclass(frozen=True)
class Alignment:
    """Result of :func:`align_scan`: the best pose (3,) (x m, y m, yaw rad, field frame), its mean per-beam
    log-likelihood, and the number of candidate poses scored."""

    pose: np.ndarray
    mean_log_likelihood: float
    candidates: int


def _scores(field: LikelihoodField, poses: np.ndarray, xy: np.ndarray) -> np.ndarray:
    block = max(1, _BLOCK * 60 // max(len(xy), 1))
    return np.concatenate(
        [field.log_likelihood(poses[k : k + block], xy) for k in range(0, len(poses), block)]
    ) if len(poses) else np.zeros(0)


def _grid(centre: np.ndarray, half: np.ndarray, step: np.ndarray) -> np.ndarray:
    """(N, 3) poses on a regular grid centred on ``centre`` with half-widths ``half`` and steps ``step``."""
    axes = [
        c + np.arange(-np.floor(h / s), np.floor(h / s) + 1) * s for c, h, s in zip(centre, half, step, strict=True)
    ]
    g = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    g[:, 2] = wrap_angle(g[:, 2])
    return g


def align_scan(
    field: LikelihoodField,
    xy: np.ndarray,
    box: tuple[float, float, float, float],
    yaw: float,
    yaw_radius: float,
    step_m: float = 0.2,
    step_rad: float = np.deg2rad(2.0),
    keep: int = 20,
    refinements: int = 2,
    prior: tuple[np.ndarray, np.ndarray] | None = None,
    exponent: float = 1.0,
) -> Alignment:
    """The pose in ``box`` × [yaw ± yaw_radius] that maximises the scan's likelihood-field log-likelihood.

    Coarse search on a grid of ``step_m`` × ``step_rad``; the ``keep`` best poses are refined ``refinements``
    times on grids of half the previous step (±1 previous step around each), and the best of all wins.

    Parameters
    ----------
    field
        The map's likelihood field (any frame; ``box`` is in that frame).
    xy
        (B, 2) beam end points in the sensor frame (m).
    box
        (xmin, ymin, xmax, ymax) of the prior (m).
    yaw, yaw_radius
        Centre and half-width of the prior's yaw interval (rad).
    step_m, step_rad
        Coarse grid steps.
    keep, refinements
        Candidates carried into each refinement; refinement rounds.
    prior, exponent
        ``(mean (3,), inverse covariance (3, 3))`` of a Gaussian prior on the pose: the search then maximises
        ``exponent · ℓ − ½ dᵀ Σ⁻¹ d`` (the MAP pose; ``exponent`` < 1 because a scan's beams are correlated)
        instead of ℓ. The EKF's association passes its prediction, so that of two poses the scan fits about
        equally well (a room turned by 90°) the one the odometry supports wins.

    Raises
    ------
    ValueError
        A scan without beams (nothing to align).
    """
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    if len(xy) == 0:
        raise ValueError("scan alignment: the scan has no beams")
    xmin, ymin, xmax, ymax = box
    centre = np.array([(xmin + xmax) / 2, (ymin + ymax) / 2, yaw])
    step = np.array([step_m, step_m, step_rad])
    poses = _grid(centre, np.array([(xmax - xmin) / 2, (ymax - ymin) / 2, yaw_radius]), step)

    def score(p: np.ndarray) -> np.ndarray:
        ll = _scores(field, p, xy)
        if prior is None:
            return ll
        d = p - prior[0]
        d[:, 2] = wrap_angle(d[:, 2])
        return float(exponent) * ll - 0.5 * np.einsum("ni,ij,nj->n", d, prior[1], d)

    s = score(poses)
    n = len(poses)
    for _ in range(int(refinements)):
        top = poses[np.argsort(s)[::-1][:keep]]
        fine = step / 2
        local = _grid(np.zeros(3), step, fine)
        cand = (top[:, None, :] + local[None]).reshape(-1, 3)
        cand[:, 2] = wrap_angle(cand[:, 2])
        cs = score(cand)
        poses, s = np.vstack([top, cand]), np.concatenate([s[np.argsort(s)[::-1][:keep]], cs])
        n += len(cand)
        step = fine
    k = int(np.argmax(s))
    ll = float(s[k]) if prior is None else float(_scores(field, poses[k : k + 1], xy)[0])
    return Alignment(poses[k].copy(), ll / len(xy), n)


def pose_distribution(
    field: LikelihoodField,
    xy: np.ndarray,
    pose: np.ndarray,
    half: tuple[float, float] = (0.3, np.deg2rad(3.0)),
    step: tuple[float, float] = (0.05, np.deg2rad(0.5)),
    exponent: float = 0.25,
    floor: tuple[float, float] = (0.02, np.deg2rad(0.5)),
) -> tuple[np.ndarray, np.ndarray]:
    """Mean and covariance of the scan's pose around an aligned ``pose``, from the likelihood over a window.

    The poses of a regular grid of half-widths ``half`` (position m, yaw rad) and steps ``step`` around ``pose``
    are weighted by ``exp(exponent · (ℓ − ℓ_max))`` (ℓ the scan's log-likelihood; ``exponent`` < 1 because the
    beams of one scan are not independent, as AMCL's ``likelihood_exponent``); the weighted mean and covariance
    are returned, plus ``floor`` σ² on the diagonal for the grid and the field's 5 cm cells. A direction the scan
    does not constrain (along a corridor) keeps a variance near the window's, a sharp fit one near the floor —
    the sampled covariance of Olson's correlative scan matching ("Real-time correlative scan matching",
    ICRA 2009).

    Returns
    -------
    tuple
        ((3,) mean pose (x m, y m, yaw rad), (3, 3) covariance).
    """
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    pose = np.asarray(pose, dtype=float)
    local = _grid(np.zeros(3), np.array([half[0], half[0], half[1]]), np.array([step[0], step[0], step[1]]))
    cand = pose[None, :] + local
    s = _scores(field, cand, xy)
    w = np.exp(float(exponent) * (s - s.max()))
    w /= w.sum()
    mu = w @ local
    d = local - mu
    cov = (d * w[:, None]).T @ d + np.diag([floor[0] ** 2, floor[0] ** 2, floor[1] ** 2])
    mean = pose + mu
    mean[2] = wrap_angle(mean[2])
    return mean, 0.5 * (cov + cov.T)


__all__ = ["Alignment", "align_scan", "pose_distribution"]
