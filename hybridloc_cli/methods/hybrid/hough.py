"""Interval Hough transform, iHT (interval paper §V-B, Fig. 5–6).

Votes use the polar form of the boxes, ``[d] = [ρ]·cos([α_j] − [φ])``: the annular sector of a return
contains the true point and each variable occurs once, so the interval is tight (the Cartesian
``cos([α])·[x] + sin([α])·[y]`` of the paper's Fig. 5 encloses it too, but wider). The cosine over the cell is
enclosed by its first-order Taylor form with the remainder bound, which costs two multiplications per vote.

For one facade's box cluster, an accumulator over a facade-centred window of angle × distance: the window
holds every local line the facade can produce under the prior, ``[α_l] ⊆ [α_m] − [θ_init]`` and
``[d_l] ⊆ [d_m] − n([α_m])·[t_init]`` (local line convention: outward facade normal seen from the sensor, so
``d_l < 0``). Each box votes, in every angle cell ``[α_j]``, for every distance cell its interval distance
``[d] = cos([α_j])·[x] + sin([α_j])·[y]`` touches — the lowest lower and highest upper cell bound that include
the interval (outward quantisation, Fig. 6a). Votes are accumulated with a difference array and a cumulative
sum (O(boxes × angle cells + cells)).

Peak selection: v = the highest cell; the cells ≥ ``peak_fraction``·v are kept if that level is at least
``significance`` × the mean cell value and v ≥ ``min_support``; their hull gives ``[α_l]``, ``[d_l]`` (Fig.
6b). The boxes that voted for a kept cell support the line; the two of them farthest apart along it are the
segment's end boxes ``[a_l,1]``, ``[a_l,2]``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...features.boxes import Boxes2D
from ...geometry.interval import Interval


@dataclass(frozen=True)
class HoughParams:
    angle_cell_rad: float
    distance_cell_m: float
    peak_fraction: float
    significance: float
    min_support: int
    min_length_m: float
    max_boxes: int = 1000


@dataclass(frozen=True)
class LocalLine:
    """A local line segment L_i = {[a_l,1], [a_l,2], [α_l], [d_l]} (sensor frame) and its support.

    ``alpha``, ``d``: scalar Intervals; ``ends``: (2,) indices of the two end boxes; ``support``: indices
    into the boxes; ``votes``: the peak value; ``length``: distance of the two end boxes' centres (m).
    """

    facade: int
    alpha: Interval
    d: Interval
    ends: np.ndarray
    support: np.ndarray
    votes: int
    length: float


def _down(x):
    return np.nextafter(x, -np.inf)


def _up(x):
    return np.nextafter(x, np.inf)


def interval_hough(
    boxes: Boxes2D,
    cluster: np.ndarray,
    alpha_win: Interval,
    d_win: Interval,
    params: HoughParams,
    facade: int = -1,
) -> LocalLine | None:
    """The line with the highest support in a box cluster, or None (not enough support / no peak)."""
    if len(cluster) < params.min_support:
        return None
    if len(cluster) > params.max_boxes:
        # a subset (every k-th box) keeps soundness: no box is shrunk
        step = int(np.ceil(len(cluster) / params.max_boxes))
        cluster = cluster[::step]
        if len(cluster) < params.min_support:
            return None
    da, dd = params.angle_cell_rad, params.distance_cell_m
    a0 = float(alpha_win.lo)
    n_a = max(1, int(np.ceil((float(alpha_win.hi) - a0) / da)))
    d0 = float(d_win.lo)
    n_d = max(1, int(np.ceil((float(d_win.hi) - d0) / dd)))
    a_lo = a0 + da * np.arange(n_a)
    # polar form: n(α)·m = ρ·cos(α − φ) for α in the cell, ρ ∈ [ρ], φ ∈ [φ]. cos over the interval
    # x ∈ x₀ ± w (x₀ = α_c − φ_c, w = half cell + rad φ) is enclosed by cos x₀ ± (w·|sin x₀| + w²/2)
    # (Taylor with remainder); cos x₀, sin x₀ by the angle-addition formulas.
    ac = a_lo + 0.5 * da
    rho = boxes.rho[cluster]
    phi = boxes.phi[cluster]
    phic = phi.mid
    w = 0.5 * da + np.nextafter(np.maximum(phi.hi - phic, phic - phi.lo), np.inf)
    cb, sb = np.cos(phic)[:, None], np.sin(phic)[:, None]
    ca, sa = np.cos(ac)[None, :], np.sin(ac)[None, :]
    cx = ca * cb + sa * sb  # cos(α_c − φ_c), (B, A)
    sx = sa * cb - ca * sb  # sin(α_c − φ_c)
    wb = w[:, None]
    bound = wb * np.abs(sx) + 0.5 * wb * wb + 1e-14
    clo, chi = cx - bound, cx + bound
    rlo, rhi = rho.lo[:, None], rho.hi[:, None]
    lo = np.where(clo >= 0, clo * rlo, clo * rhi)
    hi = np.where(chi >= 0, chi * rhi, chi * rlo)
    # |values| < 1e3 m: the float error of these operations is < 1e-12 m; 1e-9 m encloses it
    lo -= 1e-9
    hi += 1e-9
    k_lo = np.floor((lo - d0) / dd).astype(np.int64)  # (B, A)
    k_hi = np.floor((hi - d0) / dd).astype(np.int64)
    valid = (k_hi >= 0) & (k_lo < n_d)
    k_lo = np.clip(k_lo, 0, n_d - 1)
    k_hi = np.clip(k_hi, 0, n_d - 1)
    rows = np.broadcast_to(np.arange(n_a)[None, :], k_lo.shape)
    stride = n_d + 1
    start = (rows * stride + k_lo)[valid]
    stop = (rows * stride + k_hi + 1)[valid]
    diff = np.bincount(start, minlength=n_a * stride) - np.bincount(stop, minlength=n_a * stride)
    acc = np.cumsum(diff.reshape(n_a, stride), axis=1)[:, :n_d]
    v = int(acc.max())
    if v < params.min_support:
        return None
    level = params.peak_fraction * v
    if level < params.significance * float(acc.mean()):
        return None
    sel = acc >= level
    sel_rows = np.flatnonzero(sel.any(axis=1))
    ks = np.nonzero(sel)
    kmin, kmax = int(ks[1].min()), int(ks[1].max())
    alpha = Interval(_down(a0 + da * sel_rows.min()), _up(a0 + da * (sel_rows.max() + 1)))
    d = Interval(_down(d0 + dd * kmin), _up(d0 + dd * (kmax + 1)))
    # supporting boxes: voted for a kept cell of some kept row
    row_kmin = np.where(sel, np.arange(n_d)[None, :], n_d).min(axis=1)
    row_kmax = np.where(sel, np.arange(n_d)[None, :], -1).max(axis=1)
    sup = np.zeros(len(cluster), dtype=bool)
    for j in sel_rows:
        sup |= valid[:, j] & (k_lo[:, j] <= row_kmax[j]) & (k_hi[:, j] >= row_kmin[j])
    support = cluster[sup]
    if len(support) < 2:
        return None
    am = float(alpha.mid)
    u = np.array([-np.sin(am), np.cos(am)])
    proj = boxes.centre[support] @ u
    i1, i2 = support[int(np.argmin(proj))], support[int(np.argmax(proj))]
    length = float(np.linalg.norm(boxes.centre[i2] - boxes.centre[i1]))
    if length < params.min_length_m:
        return None
    return LocalLine(facade, alpha, d, np.array([i1, i2]), support, v, length)
