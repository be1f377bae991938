"""Map-line selection (interval paper §V-A, Eq. 3–4).

Every local box is transformed to the map frame with the interval prior pose (Eq. 3)::

    [m_m] = [t_init] + [ρ]·(cos([φ] + [θ_init]), sin([φ] + [θ_init]))

(the polar form: φ + θ occurs once, so the enclosure is tight). A box is associated with facade F_i when it
meets the facade's line band, ``n([α_m])·[m_m] ∩ [d_m] ≠ ∅``, and lies between its endpoint boxes,
``([a₁] ⊔ [a₂]) ∩ [m_m] ≠ ∅`` (Eq. 4). One box may be associated with several facades; each facade gets its
cluster.

Cost: boxes are first grouped into polar cells (``cell_deg`` × ``cell_m`` of azimuth × horizontal range); the
Eq. 4 tests run on the cells' hull boxes (C × F tests instead of N × F) and a cell that passes brings all its
member boxes. A cell's hull encloses its members, so every box that passes Eq. 4 on its own is in its
facade's cluster; the few extra members of a passing cell are boxes a cell's width away (1° × 1 m, against an
inflation of the prior's ±10° × ±5 m), which the Hough transform sorts out like any other non-wall box.
Candidate facades come from the map's STRtree (``BuildingMap.facades_near``), so the cost does not grow
with the map.
"""

from __future__ import annotations

import numpy as np

from ...features.boxes import Boxes2D
from ...geometry.interval import Interval
from .facades import FacadeParams


def transform_polar(rho: Interval, phi: Interval, tx: Interval, ty: Interval, theta: Interval):
    """Eq. 3 on polar boxes: enclosure of ``t + R(θ)·ρ(cos φ, sin φ)`` as map-frame boxes."""
    ang = phi + theta
    return tx + rho * ang.cos(), ty + rho * ang.sin()


def _eq4(mx: Interval, my: Interval, fp: FacadeParams) -> np.ndarray:
    """(B, F) boolean: box b meets facade f's line band and its endpoint hull (Eq. 4)."""
    bxlo, bxhi = mx.lo[:, None], mx.hi[:, None]
    bylo, byhi = my.lo[:, None], my.hi[:, None]
    hxlo = np.minimum(fp.a1x.lo, fp.a2x.lo)[None, :]
    hxhi = np.maximum(fp.a1x.hi, fp.a2x.hi)[None, :]
    hylo = np.minimum(fp.a1y.lo, fp.a2y.lo)[None, :]
    hyhi = np.maximum(fp.a1y.hi, fp.a2y.hi)[None, :]
    between = (bxlo <= hxhi) & (hxlo <= bxhi) & (bylo <= hyhi) & (hylo <= byhi)
    # n([α])·[m]: interval products by bounds (plain float), widened below
    c_lo, c_hi = fp.cos.lo[None, :], fp.cos.hi[None, :]
    s_lo, s_hi = fp.sin.lo[None, :], fp.sin.hi[None, :]
    px = np.stack([c_lo * bxlo, c_lo * bxhi, c_hi * bxlo, c_hi * bxhi])
    py = np.stack([s_lo * bylo, s_lo * byhi, s_hi * bylo, s_hi * byhi])
    lo = px.min(axis=0) + py.min(axis=0)
    hi = px.max(axis=0) + py.max(axis=0)
    # values are < 1e4 m: the float error of these few operations is < 1e-11 m; 1e-9 encloses it
    slack = 1e-9
    band = (lo - slack <= fp.d.hi[None, :]) & (fp.d.lo[None, :] <= hi + slack)
    return between & band


def select_clusters(
    boxes: Boxes2D,
    fp: FacadeParams,
    tx: Interval,
    ty: Interval,
    theta: Interval,
    *,
    cell_deg: float = 1.0,
    cell_m: float = 1.0,
) -> list[np.ndarray]:
    """Clusters of box indices (sorted), one per facade of ``fp`` (Eq. 3–4, at the level of polar cells).
    ``tx, ty, theta``: scalar Intervals of the prior pose in the same local frame as ``fp``."""
    n = len(boxes)
    if n == 0 or len(fp) == 0:
        return [np.zeros(0, dtype=np.int64) for _ in range(len(fp))]
    # polar cells of the boxes
    ka = np.floor(boxes.phi.mid / np.deg2rad(cell_deg)).astype(np.int64)
    kr = np.floor(boxes.rho.mid / cell_m).astype(np.int64)
    key = (ka - ka.min()) * (kr.max() - kr.min() + 1) + (kr - kr.min())
    uniq, inv = np.unique(key, return_inverse=True)
    c = len(uniq)
    rho_lo = np.full(c, np.inf)
    rho_hi = np.full(c, -np.inf)
    phi_lo = np.full(c, np.inf)
    phi_hi = np.full(c, -np.inf)
    np.minimum.at(rho_lo, inv, boxes.rho.lo)
    np.maximum.at(rho_hi, inv, boxes.rho.hi)
    np.minimum.at(phi_lo, inv, boxes.phi.lo)
    np.maximum.at(phi_hi, inv, boxes.phi.hi)
    cx, cy = transform_polar(Interval(rho_lo, rho_hi), Interval(phi_lo, phi_hi), tx, ty, theta)
    cell_ok = _eq4(cx, cy, fp)  # (C, F)
    # members of each cell, contiguous after sorting by cell
    order = np.argsort(inv, kind="stable")
    bounds = np.r_[0, np.cumsum(np.bincount(inv, minlength=c))]
    out = []
    for f in range(len(fp)):
        cells = np.flatnonzero(cell_ok[:, f])
        if len(cells) == 0:
            out.append(np.zeros(0, dtype=np.int64))
            continue
        lens = bounds[cells + 1] - bounds[cells]
        starts = np.repeat(bounds[cells] - np.r_[0, np.cumsum(lens)[:-1]], lens)
        idx = order[starts + np.arange(lens.sum())]
        out.append(np.sort(idx))
    return out
