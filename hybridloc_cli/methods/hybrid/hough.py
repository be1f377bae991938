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

import threading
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
    # the step test (below): 0.15 m / 0.3 until session 35 missed a 0.15 m jog with noise near the bounds (box
    # world 10907: the measured step 0.1–0.15 m, 0.3–0.4 of the one line's squared residuals)
    min_step_m: float = 0.10
    max_step_ratio: float = 0.4
    second_line_fraction: float = 0.3
    max_lines: int = 3
    refine_angle_cell_rad: float = 0.0


@dataclass(frozen=True)
class LocalLine:
    """A local line segment L_i = {[a_l,1], [a_l,2], [α_l], [d_l]} (sensor frame) and its support.

    ``alpha``, ``d``: scalar Intervals; ``ends``: (2,) indices of the two end boxes; ``support``: indices
    into the boxes; ``votes``: the peak value; ``length``: distance of the two end boxes' centres (m);
    ``primary``: the peak line's own supporting boxes; ``hypotheses``: how many lines were hulled;
    ``claim_only``: extracted for a facade shorter than the minimum length — it never constrains the pose
    alone, but claims its boxes so that another facade's line made of them is recognised as shared.
    ``pivot``, ``e``: the same line in the iHT's own form about its cluster's reference point p (sensor
    frame, an exact point): n(α)·(m − p) ∈ [e] for α ∈ [α_l] — [d_l] = [e] + n([α_l])·p loses the coupling
    of α and d, which the position stripes use (``position._stripes_rigorous``); None for a line that is
    not one cluster's (merged lines).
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
    pivot: np.ndarray | None = None
    e: Interval | None = None


#: numba's workqueue threading layer (the fallback without OpenMP or TBB) is not thread-safe: one parallel
#: launch at a time per process
_LAUNCH = threading.Lock()

#: coarse cells of the two-level peak search: _COARSE_ROWS angle rows × 2**_COARSE_SHIFT distance cells
_COARSE_SHIFT = 3
_COARSE_ROWS = 2


def _down(x):
    return np.nextafter(x, -np.inf)


def _up(x):
    return np.nextafter(x, np.inf)


def interval_hough_many(
    boxes: Boxes2D,
    clusters: list[np.ndarray],
    alpha_wins: Interval,
    d_wins: Interval,
    params: HoughParams,
    facades: list[int],
    claim_only: list[bool],
    threads: int = 1,
) -> list[LocalLine | None]:
    """For each box cluster (sorted box indices) the line with the highest support in its window
    (``alpha_wins``, ``d_wins``: (C,) Intervals), or None (not enough support / no peak); all clusters of a
    frame in one compiled call over ``threads`` threads (0: numba's default, all cores; the result does not
    depend on the number).

    Beyond the paper, two safeguards make the extracted line contain the true one more often:

    * *competing lines*: after the peak line's supporting boxes are taken out of the accumulator, a second
      (third) line with at least ``second_line_fraction`` of the peak's support and ``min_support`` boxes
      may be the facade's true wall just as well (two parallel walls, a balcony plane); the result is then
      the hull of all of them — wider, and still containing the true line if it is any of them;
    * *gaps*: supporting boxes separated by more than ``max_gap_m`` along the line are separate structures
      that line up by chance; each run is extracted again on its own and the runs' lines are hulled;
    * *jogs*: a support thicker than ``max_thickness_m`` across its total-least-squares line (5–95 %
      quantiles) is two offset parallel walls taken for one tilted line; each side (the step test's two runs
      below when it finds them, else the two sides of that line) is extracted on its own and the lines are
      hulled. A thinner jog hides in the tilt (a line through both walls leaves residuals
      of about a quarter of the step): a support that splits along the line into two parallel runs offset by
      ≥ ``min_step_m``, whose fit leaves ≤ ``max_step_ratio`` of the one line's squared residuals, is split
      there (``_kernels._step_split``; ``min_step_m`` infinite turns it off). When a gap split keeps the
      unsplit line for runs too small for lines of their own and those runs are such parallel offset lines
      (``_kernels._parallel_runs``), each run's own line (minimum support 5) is hulled with it.

    The segment's support is the union of the hulled lines' supports; ``primary`` (the peak line's own
    support) feeds the least squares. ``claim_only`` skips the segment-length test (see :class:`LocalLine`).
    """
    out: list[LocalLine | None] = [None] * len(clusters)
    da, dd = params.angle_cell_rad, params.distance_cell_m
    todo, members, steps, a0s, n_as = [], [], [], [], []
    for c, cluster in enumerate(clusters):
        if len(cluster) < params.min_support:
            continue
        step = 1
        if len(cluster) > params.max_boxes:
            # a subset (every k-th box) keeps soundness: no box is shrunk; support counts are scaled back
            step = int(np.ceil(len(cluster) / params.max_boxes))
            cluster = cluster[::step]
        a0 = float(alpha_wins.lo[c])
        todo.append(c)
        members.append(cluster)
        steps.append(step)
        a0s.append(a0)
        n_as.append(max(1, int(np.ceil((float(alpha_wins.hi[c]) - a0) / da))))
    if not todo:
        return out
    # Each cluster votes about its own reference point p (the mean of its box centres, sensor frame): the
    # line n(α)·(m − p) = e. A box's vote over an angle cell then spreads by |s − s_p|·cell (s: position
    # along the line) instead of |s|·cell, and e does not move with α — far walls seen obliquely get
    # narrow [α_l] and [d_l] instead of a long diagonal band of kept cells hulled into a box. Each box is
    # re-expressed as a polar box about p that encloses its annular sector (:func:`recentred_boxes`), so the
    # kernels' enclosure argument holds unchanged; the window and the result are converted with interval
    # arithmetic: e = d − n(α)·p and d = e + n(α)·p.
    # polar form: n(α)·m = ρ·cos(α − φ) for α in the cell, ρ ∈ [ρ], φ ∈ [φ]. cos over the interval
    # x ∈ x₀ ± w (x₀ = α_c − φ_c, w = half cell + rad φ) is enclosed by cos x₀ ± (w·|sin x₀| + w²/2)
    # (Taylor with remainder); cos x₀, sin x₀ by the angle-addition formulas (_kernels._row).
    sizes = np.array([len(m) for m in members], dtype=np.int64)
    starts = np.r_[0, np.cumsum(sizes)].astype(np.int64)
    flat = np.concatenate(members).astype(np.int64)
    # (each cluster's .mean(axis=0), bit for bit, in one compiled call)
    refs = _kernels.cluster_means(np.ascontiguousarray(boxes.centre, dtype=np.float64), flat, starts)
    rho_p, psi_p = _polar_point(refs)
    a_wins = Interval(alpha_wins.lo[todo], alpha_wins.hi[todo])
    d_win_c = Interval(d_wins.lo[todo], d_wins.hi[todo])
    e_wins = d_win_c - rho_p * (a_wins - psi_p).cos()
    d0s = [float(v) for v in e_wins.lo]
    n_ds = [max(1, int(np.ceil((float(hi) - lo) / dd))) for lo, hi in zip(d0s, e_wins.hi, strict=True)]
    allm = np.arange(int(starts[-1]), dtype=np.int64)
    owner = np.repeat(np.arange(len(members)), sizes)
    if threads == 0:
        from numba import get_num_threads

        threads = get_num_threads()
    rho_lo, rho_hi, phic, dphi = recentred_boxes_flat(boxes.rho, boxes.phi, flat, refs[owner], threads)
    w = 0.5 * da + dphi
    centre = boxes.centre[flat] - refs[owner]
    n_threads = max(1, min(int(threads), len(todo)))
    min_supports = np.array([params.min_support / st for st in steps], dtype=np.float64)
    kernel = _kernels.extract_many if n_threads > 1 else _kernels.extract_many_serial
    with _LAUNCH:
        v1s, hyps, hyp_starts, n_hyp, labels = kernel(
            rho_lo, rho_hi, phic, w, np.ascontiguousarray(centre[:, 0]),
            np.ascontiguousarray(centre[:, 1]), allm, starts, np.array(a0s), np.array(n_as, dtype=np.int64),
            np.array(d0s), np.array(n_ds, dtype=np.int64), da, dd, np.argsort(-sizes, kind="stable"), n_threads,
            params.peak_fraction, params.significance, min_supports, params.second_line_fraction,
            params.max_lines, params.max_gap_m,
            np.array([params.max_thickness_m, params.min_step_m, params.max_step_ratio]), _COARSE_SHIFT, _COARSE_ROWS,
        )
    # every hypothesis of every cluster at once: its [α] and [e] cells, and [d] = [e] + n([α])·p back at the
    # sensor origin, inside the window the true line lies in
    qs = np.flatnonzero(np.asarray(n_hyp) > 0)
    if not len(qs):
        return out
    nh = np.asarray(n_hyp, dtype=np.int64)[qs]
    row_q = np.repeat(qs, nh)
    rows = np.concatenate([np.arange(int(hyp_starts[q]), int(hyp_starts[q]) + int(n_hyp[q])) for q in qs])
    h = np.asarray(hyps)[rows].astype(np.float64)
    a0v, d0v = np.asarray(a0s)[row_q], np.asarray(d0s)[row_q]
    a_all = Interval(_down(a0v + da * h[:, 0]), _up(a0v + da * (h[:, 1] + 1)))
    e_all = Interval(_down(d0v + dd * h[:, 2]), _up(d0v + dd * (h[:, 3] + 1)))
    if 0.0 < params.refine_angle_cell_rad < da:
        a_all, e_all = _refine(a_all, e_all, rows, np.asarray(hyp_starts), np.asarray(labels), owner, rho_lo, rho_hi,
                               phic, dphi, centre, params, n_threads)
    d_all = (e_all + rho_p[row_q] * (a_all - psi_p[row_q]).cos()).intersect(d_win_c[row_q])
    live = ~d_all.is_empty()  # a hypothesis with no line in the window is not the facade's
    bounds = np.r_[0, np.cumsum(nh)]
    for i, q in enumerate(qs.tolist()):
        sel = np.flatnonzero(live[bounds[i]:bounds[i + 1]]) + bounds[i]
        if not len(sel):
            continue
        c = todo[q]
        cluster = members[q]
        lab = labels[starts[q]:starts[q + 1]]
        # the hypotheses' supports are disjoint subsets of the (sorted) cluster: their union, sorted
        union = cluster[lab >= 0]
        if len(union) > 1 and np.any(np.diff(union) <= 0):  # a caller's unsorted cluster
            union = np.unique(union)
        out[c] = _segment(boxes, a_all[sel], d_all[sel], cluster[lab == 0], union, int(v1s[q]) * steps[q], params,
                          facades[c], claim_only[c], refs[q], e_all[sel])
    return out


def _refine(a_all: Interval, e_all: Interval, rows: np.ndarray, hyp_starts: np.ndarray, labels: np.ndarray,
            owner: np.ndarray, rho_lo, rho_hi, phic, dphi, centre, params: HoughParams,
            n_threads: int) -> tuple[Interval, Interval]:
    """Each hypothesis' [α] × [e] again with angle cells of ``params.refine_angle_cell_rad``: an iHT over the
    hypothesis' own supporting boxes in the window of its coarse cells, its kept cells (≥ peak_fraction of
    the fine peak) hulled. A coarse cell's kept region is the true set of lines widened by up to a whole
    cell on each side (a box votes in a cell if it meets *some* line of the cell); the fine cells shrink that
    margin, and the measured [α_l] of a 0.5° cell shrinks from a median of 2.0° to about 1° on the LoD2 drives.

    The same guarantee as the coarse pass: a fine cell lies inside a coarse one, so its votes are a subset of
    that cell's and the fine peak is at most the coarse one; the cell of the true line has a vote from every
    box of the true wall, so when those are ≥ peak_fraction × the coarse peak (the coarse pass's assumption)
    the true line's fine cell is kept. Rows are ``rows`` (global hypothesis ids, as ``hyps``' rows)."""
    daf, dd = params.refine_angle_cell_rad, params.distance_cell_m
    pos = np.flatnonzero(labels >= 0)  # flat box positions supporting some hypothesis
    gid = hyp_starts[owner[pos]] + labels[pos]
    row = np.searchsorted(rows, gid)
    ok = (row < len(rows)) & (rows[np.minimum(row, len(rows) - 1)] == gid)
    pos, row = pos[ok], row[ok]
    order = np.argsort(row, kind="stable")
    members = pos[order].astype(np.int64)
    sizes = np.bincount(row, minlength=len(rows)).astype(np.int64)
    starts = np.r_[0, np.cumsum(sizes)].astype(np.int64)
    a0s = np.asarray(a_all.lo, dtype=np.float64)
    n_as = np.maximum(1, np.ceil((a_all.hi - a_all.lo) / daf)).astype(np.int64)
    d0s = np.asarray(e_all.lo, dtype=np.float64)
    n_ds = np.maximum(1, np.ceil((e_all.hi - e_all.lo) / dd)).astype(np.int64)
    w = 0.5 * daf + dphi
    # the first line of each hypothesis' boxes (extract_many with significance 0, one line, no splits: the
    # same cells, peak_many skips what only the splits and the labels need)
    kernel = _kernels.peak_many if n_threads > 1 else _kernels.peak_many_serial
    with _LAUNCH:
        hyps, got = kernel(rho_lo, rho_hi, phic, w, members, starts, a0s, n_as, d0s, n_ds, daf, dd,
                           np.argsort(-sizes, kind="stable"), n_threads, params.peak_fraction, np.ones(len(rows)),
                           _COARSE_SHIFT, _COARSE_ROWS)
    got = np.asarray(got) & (sizes > 0)
    if not got.any():
        return a_all, e_all
    h = np.asarray(hyps).astype(np.float64)
    a_f = Interval(_down(a0s + daf * h[:, 0]), _up(a0s + daf * (h[:, 1] + 1)))
    e_f = Interval(_down(d0s + dd * h[:, 2]), _up(d0s + dd * (h[:, 3] + 1)))
    lo_a = np.where(got, np.maximum(a_all.lo, a_f.lo), a_all.lo)
    hi_a = np.where(got, np.minimum(a_all.hi, a_f.hi), a_all.hi)
    lo_e = np.where(got, np.maximum(e_all.lo, e_f.lo), e_all.lo)
    hi_e = np.where(got, np.minimum(e_all.hi, e_f.hi), e_all.hi)
    return Interval(lo_a, hi_a), Interval(lo_e, hi_e)


def _polar_point(p: np.ndarray) -> tuple[Interval, Interval]:
    """Range and bearing of exact points p (N, 2) as Intervals enclosing the true values (a few ulp)."""
    r = np.hypot(p[:, 0], p[:, 1])
    psi = np.arctan2(p[:, 1], p[:, 0])
    return Interval.around(r, 4e-16 * r), Interval.around(psi, 4e-16 * (1.0 + np.abs(psi)))


def recentred_boxes(rho: Interval, phi: Interval, ref: np.ndarray, threads: int = 1) -> tuple[np.ndarray, ...]:
    """Polar boxes about the points ``ref`` (N, 2) enclosing the annular sectors [ρ] × [φ] (about the origin),
    compiled (``_kernels.recentred``); :func:`recentred_boxes_numpy` is the same computation in numpy (the
    reference the tests compare with) and holds the argument. Returns (ρ_lo, ρ_hi, bearing centre, bearing
    half-width), each (N,), widened for rounding."""
    ref = np.ascontiguousarray(ref, dtype=np.float64)
    args = (np.ascontiguousarray(rho.lo, dtype=np.float64), np.ascontiguousarray(rho.hi, dtype=np.float64),
            np.ascontiguousarray(phi.lo, dtype=np.float64), np.ascontiguousarray(phi.hi, dtype=np.float64),
            np.ascontiguousarray(ref[:, 0]), np.ascontiguousarray(ref[:, 1]))
    if threads > 1 and len(args[0]) > 4096:
        with _LAUNCH:
            return _kernels.recentred_parallel(*args)
    return _kernels.recentred(*args)


def recentred_boxes_flat(rho: Interval, phi: Interval, flat: np.ndarray, ref: np.ndarray,
                         threads: int = 1) -> tuple[np.ndarray, ...]:
    """:func:`recentred_boxes` of ``rho[flat]``, ``phi[flat]`` about ``ref`` (one point per entry of ``flat``,
    a box may repeat: one per cluster holding it) — the same values; the part that depends on the box only
    (its sector's rectangle: two cosines, two sines) is computed once per box (per thread: one parallel region,
    ``_kernels.recentred_flat``)."""
    ref = np.ascontiguousarray(ref, dtype=np.float64)
    args = (np.ascontiguousarray(rho.lo, dtype=np.float64), np.ascontiguousarray(rho.hi, dtype=np.float64),
            np.ascontiguousarray(phi.lo, dtype=np.float64), np.ascontiguousarray(phi.hi, dtype=np.float64),
            np.ascontiguousarray(flat, dtype=np.int64), np.ascontiguousarray(ref[:, 0]),
            np.ascontiguousarray(ref[:, 1]))
    if threads > 1 and len(flat) > 4096:
        with _LAUNCH:
            return _kernels.recentred_flat_parallel(*args, int(threads))
    return _kernels.recentred_flat(*args)


def recentred_boxes_numpy(rho: Interval, phi: Interval, ref: np.ndarray) -> tuple[np.ndarray, ...]:
    """Polar boxes about the points ``ref`` (N, 2) enclosing the annular sectors [ρ] × [φ] (about the origin).

    The sector lies in the rectangle u ∈ [ρ_lo·cos Δ, ρ_hi], v ∈ ±ρ_hi·sin Δ of the frame along its centre
    azimuth (Δ its half-width); seen from ``ref`` that rectangle has its distances between the nearest point
    and the farthest corner, and its bearings within the largest corner angle from the bearing of its centre
    (a convex polygon seen from outside; the full circle when ``ref`` is inside). Returns (ρ_lo, ρ_hi,
    bearing centre, bearing half-width), each (N,), widened for rounding."""
    phic = phi.mid
    dlt = np.nextafter(np.maximum(phi.hi - phic, phic - phi.lo), np.inf)
    dlt = np.minimum(dlt, 0.5 * np.pi)
    c, s = np.cos(phic), np.sin(phic)
    u_lo = np.maximum(rho.lo * np.cos(dlt) * (1 - 1e-12) - 1e-12, 0.0)
    u_hi = rho.hi * (1 + 1e-12) + 1e-12
    v_hi = rho.hi * np.sin(dlt) * (1 + 1e-12) + 1e-12
    pu = ref[:, 0] * c + ref[:, 1] * s
    pv = -ref[:, 0] * s + ref[:, 1] * c
    dx = np.maximum(np.maximum(u_lo - pu, pu - u_hi), 0.0)
    dy = np.maximum(np.maximum(-v_hi - pv, pv - v_hi), 0.0)
    inside = (dx == 0.0) & (dy == 0.0)
    r_lo = np.maximum(np.hypot(dx, dy) * (1 - 1e-12) - 1e-9, 0.0)
    cu = np.stack([u_lo, u_lo, u_hi, u_hi], axis=1) - pu[:, None]
    cv = np.stack([-v_hi, v_hi, -v_hi, v_hi], axis=1) - pv[:, None]
    r_hi = np.sqrt(np.max(cu * cu + cv * cv, axis=1)) * (1 + 1e-12) + 1e-9
    mu = 0.5 * (u_lo + u_hi) - pu  # the rectangle's centre seen from ref (rectangle frame)
    rel = np.arctan2(cv, cu) - np.arctan2(-pv, mu)[:, None]
    rel = np.abs(np.mod(rel + np.pi, 2 * np.pi) - np.pi)
    half = np.where(inside, np.pi, np.max(rel, axis=1) * (1 + 1e-12) + 1e-12)
    bearing = np.arctan2(-pv, mu) + phic  # back to the sensor frame's angles
    r_lo = np.where(inside, 0.0, r_lo)
    return r_lo, r_hi, bearing, half


def _segment(boxes: Boxes2D, alphas: Interval, ds: Interval, primary: np.ndarray, support: np.ndarray, votes: int,
             params: HoughParams, facade: int, claim_only: bool, pivot: np.ndarray | None = None,
             es: Interval | None = None) -> LocalLine | None:
    """The hull of a cluster's line hypotheses (``alphas``, ``ds``, ``es``: (H,) Intervals) as one segment
    (``primary``: the first hypothesis' support; ``support``: the union of all of theirs, sorted), or None when
    it is too short."""
    one = len(alphas.lo) == 1  # (most clusters: the same values without numpy's reductions)
    am = float(alphas.mid[0]) if one else float(np.mean(alphas.mid))
    proj = boxes.centre[support] @ np.array([-np.sin(am), np.cos(am)])
    i1, i2 = support[int(np.argmin(proj))], support[int(np.argmax(proj))]
    length = float(np.linalg.norm(boxes.centre[i2] - boxes.centre[i1]))
    if length < params.min_length_m and not claim_only:
        return None
    if one:
        alpha, d = Interval(float(alphas.lo[0]), float(alphas.hi[0])), Interval(float(ds.lo[0]), float(ds.hi[0]))
        e = None if es is None else Interval(float(es.lo[0]), float(es.hi[0]))
    else:
        alpha = Interval(float(np.min(alphas.lo)), float(np.max(alphas.hi)))
        d = Interval(float(np.min(ds.lo)), float(np.max(ds.hi)))
        e = None if es is None else Interval(float(np.min(es.lo)), float(np.max(es.hi)))
    return LocalLine(facade, alpha, d, np.array([i1, i2]), support, votes, length, primary, len(alphas.lo),
                     claim_only, None if e is None else np.array(pivot, dtype=float), e)


def warm_up() -> None:
    """Compile (or load from numba's cache) the iHT kernels with the argument types of real calls: a wall of
    boxes 10 m ahead. The first compilation takes about half a minute; ``make install`` runs this once."""
    t = np.linspace(-5.0, 5.0, 400)
    x, y = np.full_like(t, 10.0), t
    rho_c, phi_c = np.hypot(x, y), np.arctan2(y, x)
    rho = Interval(rho_c - 0.05, rho_c + 0.05)
    phi = Interval(phi_c - 1e-3, phi_c + 1e-3)
    boxes = Boxes2D(rho, phi, np.stack([x, y], axis=1), np.arange(len(t)))
    win_a = Interval(np.full(2, -0.3), np.full(2, 0.3))
    win_d = Interval(np.full(2, 8.0), np.full(2, 12.0))
    refined = HoughParams(np.deg2rad(0.5), 0.01, 0.98, 2.0, 150, 3.0, refine_angle_cell_rad=np.deg2rad(0.1))
    for threads in (1, 2):  # the serial and the parallel kernel (and the refinement's)
        interval_hough_many(boxes, [np.arange(len(t))] * 2, win_a, win_d, refined, [0, 1], [False] * 2,
                            threads=threads)
    big = np.arange(5000) % len(t)  # the parallel re-centring runs above 4096 boxes
    recentred_boxes(rho[big], phi[big], np.zeros((len(big), 2)) + 1.0, threads=2)
    for threads in (1, 2):
        recentred_boxes_flat(rho, phi, big, np.zeros((len(big), 2)) + 1.0, threads=threads)
    # the corner trim's kernel (localizer.corner_returns_many): the same wall as one line
    _kernels.corner_returns_many(x, y, np.arange(len(t), dtype=np.int64), np.array([0, len(t)], dtype=np.int64),
                                 np.array([np.pi]), 0.98, 0.1, 20, 4.0, 0.1)
