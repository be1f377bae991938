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
from numba import njit

from ...features.boxes import Boxes2D
from ...geometry.interval import Interval
from .facades import FacadeParams


def transform_polar(rho: Interval, phi: Interval, tx: Interval, ty: Interval, theta: Interval):
    """Eq. 3 on polar boxes: enclosure of ``t + R(θ)·ρ(cos φ, sin φ)`` as map-frame boxes."""
    ang = phi + theta
    return tx + rho * ang.cos(), ty + rho * ang.sin()


def _eq4(mx: Interval, my: Interval, fp: FacadeParams) -> np.ndarray:
    """(B, F) boolean: box b meets facade f's line band and its endpoint hull (Eq. 4)."""
    return _eq4_kernel(mx.lo, mx.hi, my.lo, my.hi,
                       np.minimum(fp.a1x.lo, fp.a2x.lo), np.maximum(fp.a1x.hi, fp.a2x.hi),
                       np.minimum(fp.a1y.lo, fp.a2y.lo), np.maximum(fp.a1y.hi, fp.a2y.hi),
                       fp.cos.lo, fp.cos.hi, fp.sin.lo, fp.sin.hi, fp.d.lo, fp.d.hi)


@njit(cache=True, nogil=True)
def _eq4_kernel(bxlo, bxhi, bylo, byhi, hxlo, hxhi, hylo, hyhi, c_lo, c_hi, s_lo, s_hi, d_lo, d_hi):
    nb, nf = bxlo.shape[0], hxlo.shape[0]
    out = np.zeros((nb, nf), dtype=np.bool_)
    # values are < 1e4 m: the float error of these few operations is < 1e-11 m; 1e-9 encloses it
    slack = 1e-9
    for b in range(nb):
        for f in range(nf):
            if not (bxlo[b] <= hxhi[f] and hxlo[f] <= bxhi[b] and bylo[b] <= hyhi[f] and hylo[f] <= byhi[b]):
                continue
            # n([α])·[m]: interval products by bounds (plain float), widened by the slack
            p1, p2, p3, p4 = c_lo[f] * bxlo[b], c_lo[f] * bxhi[b], c_hi[f] * bxlo[b], c_hi[f] * bxhi[b]
            q1, q2, q3, q4 = s_lo[f] * bylo[b], s_lo[f] * byhi[b], s_hi[f] * bylo[b], s_hi[f] * byhi[b]
            lo = min(min(p1, p2), min(p3, p4)) + min(min(q1, q2), min(q3, q4))
            hi = max(max(p1, p2), max(p3, p4)) + max(max(q1, q2), max(q3, q4))
            out[b, f] = lo - slack <= d_hi[f] and d_lo[f] <= hi + slack
    return out


@njit(cache=True, nogil=True)
def _members(cell_ok, order, bounds, n_boxes):
    """Per facade, the members of its passing cells in ascending order: (indices, starts (F + 1,))."""
    nc, nf = cell_ok.shape
    starts = np.zeros(nf + 1, dtype=np.int64)
    for f in range(nf):
        t = 0
        for c in range(nc):
            if cell_ok[c, f]:
                t += bounds[c + 1] - bounds[c]
        starts[f + 1] = starts[f] + t
    out = np.empty(starts[nf], dtype=np.int64)
    mark = np.zeros(n_boxes, dtype=np.bool_)
    for f in range(nf):
        lo, hi = n_boxes, -1
        for c in range(nc):
            if cell_ok[c, f]:
                for i in range(bounds[c], bounds[c + 1]):
                    b = order[i]
                    mark[b] = True
                    lo = min(lo, b)
                    hi = max(hi, b)
        p = starts[f]
        for b in range(lo, hi + 1):
            if mark[b]:
                out[p] = b
                p += 1
                mark[b] = False
    return out, starts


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
    # the boxes sorted by cell (one stable sort: the members of each cell contiguous, the cells in ascending
    # key order — np.unique's cells, and the order np.argsort(inverse, kind="stable") gives)
    order = np.argsort(key, kind="stable")
    ks = key[order]
    first = np.flatnonzero(np.r_[True, ks[1:] != ks[:-1]])  # where each cell's run starts
    bounds = np.r_[first, n].astype(np.int64)
    # each cell's hull (min / max are exact: the same values as the per-box ufunc.at updates)
    rho_lo = np.minimum.reduceat(boxes.rho.lo[order], first)
    rho_hi = np.maximum.reduceat(boxes.rho.hi[order], first)
    phi_lo = np.minimum.reduceat(boxes.phi.lo[order], first)
    phi_hi = np.maximum.reduceat(boxes.phi.hi[order], first)
    cx, cy = transform_polar(Interval(rho_lo, rho_hi), Interval(phi_lo, phi_hi), tx, ty, theta)
    cell_ok = _eq4(cx, cy, fp)  # (C, F)
    idx, starts = _members(cell_ok, order.astype(np.int64), bounds, n)
    return [idx[starts[f]:starts[f + 1]] for f in range(len(fp))]
