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
from . import _kernels


@dataclass(frozen=True)
class HoughParams:
    angle_cell_rad: float
    distance_cell_m: float
    peak_fraction: float
    significance: float
    min_support: int
    min_length_m: float
    max_boxes: int = 1000
    max_gap_m: float = 3.0
    max_thickness_m: float = 0.3
    second_line_fraction: float = 0.3
    max_lines: int = 3


@dataclass(frozen=True)
class LocalLine:
    """A local line segment L_i = {[a_l,1], [a_l,2], [α_l], [d_l]} (sensor frame) and its support.

    ``alpha``, ``d``: scalar Intervals; ``ends``: (2,) indices of the two end boxes; ``support``: indices
    into the boxes; ``votes``: the peak value; ``length``: distance of the two end boxes' centres (m);
    ``primary``: the peak line's own supporting boxes; ``hypotheses``: how many lines were hulled;
    ``claim_only``: extracted for a facade shorter than the minimum length — it never constrains the pose
    alone, but claims its boxes so that another facade's line made of them is recognised as shared.
    """

    facade: int
    alpha: Interval
    d: Interval
    ends: np.ndarray
    support: np.ndarray
    votes: int
    length: float
    primary: np.ndarray
    hypotheses: int = 1
    claim_only: bool = False


#: coarse cells of the two-level peak search: _COARSE_ROWS angle rows × 2**_COARSE_SHIFT distance cells
_COARSE_SHIFT = 3
_COARSE_ROWS = 2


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
    claim_only: bool = False,
) -> LocalLine | None:
    """The line with the highest support in a box cluster, or None (not enough support / no peak).

    Beyond the paper, two safeguards make the extracted line contain the true one more often:

    * *competing lines*: after the peak line's supporting boxes are taken out of the accumulator, a second
      (third) line with at least ``second_line_fraction`` of the peak's support and ``min_support`` boxes
      may be the facade's true wall just as well (two parallel walls, a balcony plane); the result is then
      the hull of all of them — wider, and still containing the true line if it is any of them;
    * *gaps*: supporting boxes separated by more than ``max_gap_m`` along the line are separate structures
      that line up by chance; each run is extracted again on its own and the runs' lines are hulled;
    * *jogs*: a support thicker than ``max_thickness_m`` across its total-least-squares line (5–95 %
      quantiles) is two offset parallel walls taken for one tilted line; each side is extracted on its own
      and the lines are hulled.

    The segment's support is the union of the hulled lines' supports; ``primary`` (the peak line's own
    support) feeds the least squares. ``claim_only`` skips the segment-length test (see :class:`LocalLine`).
    """
    if len(cluster) < params.min_support:
        return None
    step = 1
    if len(cluster) > params.max_boxes:
        # a subset (every k-th box) keeps soundness: no box is shrunk; support counts are scaled back
        step = int(np.ceil(len(cluster) / params.max_boxes))
        cluster = cluster[::step]
    min_support = params.min_support / step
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
    cen = boxes.centre[cluster]
    v1, cells, label = _kernels.extract_lines(
        rho.lo, rho.hi, phic, w, ac, d0, dd, n_d, np.ascontiguousarray(cen[:, 0]), np.ascontiguousarray(cen[:, 1]),
        params.peak_fraction, params.significance, float(min_support), params.second_line_fraction,
        params.max_lines, params.max_gap_m, params.max_thickness_m, _COARSE_SHIFT, _COARSE_ROWS, a0, da,
    )
    if len(cells) == 0:
        return None
    hyps = []
    for h, (r_lo, r_hi, kmin, kmax) in enumerate(cells.tolist()):
        alpha = Interval(_down(a0 + da * r_lo), _up(a0 + da * (r_hi + 1)))
        d = Interval(_down(d0 + dd * kmin), _up(d0 + dd * (kmax + 1)))
        sup = cluster[label == h]
        hyps.append((alpha, d, sup, sup))
    alphas = [h[0] for h in hyps]
    ds = [h[1] for h in hyps]
    supports = [h[2] for h in hyps]
    primary = hyps[0][3]
    support = np.unique(np.concatenate(supports))
    am = float(np.mean([float(a.mid) for a in alphas]))
    proj = boxes.centre[support] @ np.array([-np.sin(am), np.cos(am)])
    i1, i2 = support[int(np.argmin(proj))], support[int(np.argmax(proj))]
    length = float(np.linalg.norm(boxes.centre[i2] - boxes.centre[i1]))
    if length < params.min_length_m and not claim_only:
        return None
    alpha = Interval(min(float(a.lo) for a in alphas), max(float(a.hi) for a in alphas))
    d = Interval(min(float(x.lo) for x in ds), max(float(x.hi) for x in ds))
    return LocalLine(facade, alpha, d, np.array([i1, i2]), support, int(v1 * step), length, primary, len(alphas),
                     claim_only)
