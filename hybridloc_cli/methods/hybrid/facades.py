"""Interval parameters of map facades in a local frame (interval paper §III-C, Eq. 2).

A published facade with endpoints a₁, a₂ and map uncertainty (±e per axis, ±δ in direction) stands for every
true facade whose endpoints lie in the boxes ``[a_k] = a_k − o ± e`` (local frame with origin o) and whose
outward normal angle lies in ``[α_m] = α ± δ``. Its line parameter ``d = n(α)·a`` for the true line therefore
lies in ``[d_m] = n([α_m])·[a₁] ∩ n([α_m])·[a₂]`` (the true line passes through both true endpoints). The extent
along the facade direction ``u(α) = n(α + π/2)`` is ``[d_m,∥] = u([α_m])·[a₁] ⊔ u([α_m])·[a₂]`` (Eq. 7).

All of it is computed in a local frame: absolute UTM coordinates (~5·10⁶ m) would turn an angle uncertainty
into metres of lever arm.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...geometry.interval import Interval
from ...types import Facades


@dataclass(frozen=True)
class FacadeParams:
    """Interval parameters of F facades in a local frame (all (F,) Intervals unless noted).

    ``ids``: (F,) indices into the map's facades; ``a1x, a1y, a2x, a2y``: endpoint boxes; ``alpha``: outward
    normal angle; ``cos``, ``sin``: of ``alpha``; ``d``: line parameter; ``dpar``: extent along the facade
    direction; ``alpha_mid``: (F,) published angle; ``d_mid``: (F,) published line parameter in the local
    frame; ``length``: (F,) published length (m).
    """

    ids: np.ndarray
    a1x: Interval
    a1y: Interval
    a2x: Interval
    a2y: Interval
    alpha: Interval
    cos: Interval
    sin: Interval
    d: Interval
    dpar: Interval
    alpha_mid: np.ndarray
    d_mid: np.ndarray
    length: np.ndarray

    def __len__(self) -> int:
        return len(self.ids)


def facade_endpoints(facades: Facades, ids: np.ndarray, ox, oy) -> tuple[Interval, ...]:
    """The endpoint boxes ``[a₁] − o``, ``[a₂] − o`` (x, y each) and ``[α_m]`` of ``facades[ids]``; ``ox``,
    ``oy``: the origin, a scalar or one per facade."""
    e = facades.pos_bound_m
    a1, a2 = facades.a1[ids], facades.a2[ids]
    # a − o, outward rounded, then ± e
    a1x = (Interval.point(a1[:, 0]) - ox).inflate(e)
    a1y = (Interval.point(a1[:, 1]) - oy).inflate(e)
    a2x = (Interval.point(a2[:, 0]) - ox).inflate(e)
    a2y = (Interval.point(a2[:, 1]) - oy).inflate(e)
    am = facades.alpha[ids]
    return a1x, a1y, a2x, a2y, Interval.around(am, facades.angle_bound_rad + 1e-15 * (1.0 + np.abs(am)))


def facade_params(facades: Facades, ids: np.ndarray, origin: np.ndarray) -> FacadeParams:
    """Interval parameters of ``facades[ids]`` relative to ``origin`` (2,) in the map frame."""
    ids = np.asarray(ids, dtype=np.int64)
    ox, oy = float(origin[0]), float(origin[1])
    a1 = facades.a1[ids]
    a1x, a1y, a2x, a2y, alpha = facade_endpoints(facades, ids, ox, oy)
    alpha_mid = facades.alpha[ids]
    c, s = alpha.cos(), alpha.sin()
    d1 = c * a1x + s * a1y
    d2 = c * a2x + s * a2y
    d = d1.intersect(d2)
    # the true line passes through both true endpoints, so d lies in both; an empty intersection cannot
    # happen for consistent bounds, fall back to the hull (still an enclosure) if rounding makes it so
    empty = d.is_empty()
    if np.any(empty):
        h = d1.hull(d2)
        d = Interval(np.where(empty, h.lo, d.lo), np.where(empty, h.hi, d.hi))
    # u(α) = n(α + π/2) = (−sin α, cos α)
    p1 = -s * a1x + c * a1y
    p2 = -s * a2x + c * a2y
    dpar = p1.hull(p2)
    n_mid = facades.normal[ids]
    d_mid = n_mid[:, 0] * (a1[:, 0] - ox) + n_mid[:, 1] * (a1[:, 1] - oy)
    return FacadeParams(
        ids, a1x, a1y, a2x, a2y, alpha, c, s, d, dpar, alpha_mid, d_mid, facades.length[ids]
    )
