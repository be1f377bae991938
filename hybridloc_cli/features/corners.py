"""Corner features of a planar range scan and of a building map (fusion paper §3.2).

Pipeline for a scan (:func:`extract_corners`), each stage a function of its own:

1. :func:`median_filter_ranges` — median filter over consecutive returns (removes range spikes, Lim et al.).
2. :func:`adaptive_breakpoints` — Adaptive Breakpoint clustering (Borges & Aldon 2004; fusion paper
   Eq. 5–7): consecutive points p_{n−1}, p_n belong to different clusters when
   ``‖p_n − p_{n−1}‖ > D_max = r_{n−1}·sin Δθ / sin(λ − Δθ) + 3σ_r``.
3. :func:`lshape_candidates` — each cluster is cut at the vertices of its polyline (iterative end-point
   fit) that turn by a clear angle, and the points on both sides of each vertex form one L candidate: a
   cluster that is one L stays whole, a room or a U-shaped facade gives one candidate per corner.
4. :func:`fit_lshapes` — search-based rectangle fitting with the variance criterion (Zhang et al. 2017,
   "Efficient L-shape fitting for vehicle detection using laser scanners", Algorithm 4) over every cluster at
   once, then a total-least-squares line through each of the two legs it found, so that the corner (the legs'
   intersection) is not limited to right angles or to the search step.
5. Acceptance: enough points and length on both legs, straight legs (RMS), a clear angle between them, the
   corner close to the data (not extrapolated across an occlusion).

Each corner is described in the sensor frame by its position, its orientation β (the direction of the
bisector of the two legs, pointing from the corner along the legs) and whether it is *convex* as seen by
the sensor (a building's outer corner: the sensor lies outside the wedge of the legs) or *concave* (an inner
corner: the sensor lies inside the wedge).

:func:`map_corners` finds the same features in a map: the vertices where two facades meet at a clear angle,
with the same β and convexity as seen from outside the building.

Loops run over clusters or angles only where noted; everything per point is vectorised (``reduceat`` over
the contiguous clusters).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage
from scipy.spatial import cKDTree

from .scan2d import Beams


# ---- 1. median filter --------------------------------------------------------------------------------
def median_filter_ranges(ranges: np.ndarray, window: int, wrap: bool = True) -> np.ndarray:
    """Median filter over ``window`` consecutive beams.

    Parameters
    ----------
    ranges
        (M,) ranges (m) in beam order; ``inf`` = no return (a window of mostly missing beams stays missing).
    window
        Filter length in beams (1 = no filtering; an even length is rounded up to odd).
    wrap
        The scan covers 360°: the last beam neighbours the first.

    Returns
    -------
    numpy.ndarray
        (M,) filtered ranges.
    """
    r = np.asarray(ranges, dtype=float)
    w = int(window)
    if w <= 1 or len(r) == 0:
        return r.copy()
    if w % 2 == 0:
        w += 1
    return ndimage.median_filter(r, size=w, mode="wrap" if wrap else "nearest")


# ---- 2. adaptive breakpoints -------------------------------------------------------------------------
@dataclass(frozen=True)
class Clusters:
    """Points of a scan split into clusters that are contiguous runs.

    ``points``: (K, 2) sensor-frame points (m) in scan order (rotated so that no cluster wraps around);
    ``ranges``/``angles``: (K,) their polar coordinates; ``starts``/``counts``: (C,) first index and length of
    each cluster; ``labels``: (K,) cluster of each point.
    """

    points: np.ndarray
    ranges: np.ndarray
    angles: np.ndarray
    starts: np.ndarray
    counts: np.ndarray

    @property
    def labels(self) -> np.ndarray:
        return np.repeat(np.arange(len(self.starts)), self.counts)

    def __len__(self) -> int:
        return len(self.starts)

    def select(self, keep: np.ndarray) -> Clusters:
        """The clusters where ``keep`` ((C,) bool) is True, points re-packed."""
        keep = np.asarray(keep, dtype=bool)
        mask = np.repeat(keep, self.counts)
        counts = self.counts[keep]
        starts = np.cumsum(counts) - counts
        return Clusters(self.points[mask], self.ranges[mask], self.angles[mask], starts, counts)


def breakpoint_threshold(
    r_prev: np.ndarray, dtheta: np.ndarray, lambda_rad: float, sigma_r: float
) -> np.ndarray:
    """``D_max`` of the fusion paper Eq. 6–7 ((…) m); ``inf``-free: a gap Δθ ≥ λ always breaks (returns 0)."""
    dtheta = np.abs(np.asarray(dtheta, dtype=float))
    denom = np.sin(lambda_rad - dtheta)
    with np.errstate(divide="ignore", invalid="ignore"):
        d = r_prev * np.sin(dtheta) / denom + 3.0 * sigma_r
    return np.where(dtheta < lambda_rad, d, 0.0)


def adaptive_breakpoints(beams: Beams, lambda_rad: float, sigma_r: float) -> Clusters:
    """Adaptive Breakpoint clustering of the beams with a return (fusion paper Eq. 5–7).

    Beams without a return are skipped; Δθ is the angle between consecutive *valid* beams, so a missing beam
    widens the threshold as the geometry says instead of always splitting. A full-circle scan joins the last
    and the first cluster when no breakpoint lies between them.

    Parameters
    ----------
    beams
        The (filtered) scan, beams in azimuth order.
    lambda_rad
        λ, the worst-case incidence angle of a surface (rad), Eq. 6.
    sigma_r
        Range noise σ_r (m), Eq. 7.

    Returns
    -------
    Clusters
        Contiguous clusters; a scan with fewer than two returns gives one or no cluster.
    """
    v = beams.valid
    r = beams.ranges[v]
    a = beams.angles[v]
    pts = np.stack([r * np.cos(a), r * np.sin(a)], axis=1)
    k = len(r)
    if k == 0:
        z = np.zeros(0, dtype=np.int64)
        return Clusters(pts, r, a, z, z)
    dtheta = np.diff(a)
    step = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    brk = step > breakpoint_threshold(r[:-1], dtheta, lambda_rad, sigma_r)  # break between i and i+1
    if beams.full_circle and k > 2:
        wrap_dtheta = a[0] + 2 * np.pi - a[-1]
        wrap_brk = bool(
            np.linalg.norm(pts[0] - pts[-1]) > breakpoint_threshold(r[-1], wrap_dtheta, lambda_rad, sigma_r)
        )
        if brk.any() and not wrap_brk:
            # rotate so that the scan starts right after the first breakpoint: no cluster wraps around;
            # the pair (last, first) is joined, the first breakpoint becomes the end of the scan
            first = int(np.flatnonzero(brk)[0]) + 1
            order = np.r_[first:k, 0:first]
            pts, r, a = pts[order], r[order], a[order]
            brk = np.r_[brk[first:], False, brk[: first - 1]]
    starts = np.r_[0, np.flatnonzero(brk) + 1]
    counts = np.diff(np.r_[starts, k])
    return Clusters(pts, r, a, starts.astype(np.int64), counts.astype(np.int64))


# ---- 2b. L candidates: split clusters at their polyline vertices --------------------------------------
def polyline_vertices(clusters: Clusters, tolerance_m: float) -> np.ndarray:
    """Interior vertices of each cluster's polyline by iterative end-point fit (split only, Douglas–Peucker).

    All open segments of all clusters are split in parallel, level by level: a segment whose farthest
    interior point lies more than ``tolerance_m`` from its chord is cut there.

    Parameters
    ----------
    clusters
        Contiguous clusters.
    tolerance_m
        Split tolerance (m).

    Returns
    -------
    numpy.ndarray
        Sorted indices (into ``clusters.points``) of the vertices.
    """
    pts = clusters.points
    seg_s = clusters.starts.astype(np.int64)
    seg_e = (clusters.starts + clusters.counts - 1).astype(np.int64)
    found = []
    while True:
        act = seg_e - seg_s >= 2
        seg_s, seg_e = seg_s[act], seg_e[act]
        if len(seg_s) == 0:
            break
        lens = seg_e - seg_s - 1
        sid = np.repeat(np.arange(len(seg_s)), lens)
        first = np.cumsum(lens) - lens
        ii = seg_s[sid] + 1 + (np.arange(lens.sum()) - first[sid])
        a, b, q = pts[seg_s[sid]], pts[seg_e[sid]], pts[ii]
        ab = b - a
        L = np.hypot(ab[:, 0], ab[:, 1])
        cross = np.abs(ab[:, 0] * (q[:, 1] - a[:, 1]) - ab[:, 1] * (q[:, 0] - a[:, 0]))
        d = np.where(L > 1e-9, cross / np.maximum(L, 1e-9), np.hypot(*(q - a).T))
        dmax = np.maximum.reduceat(d, first)
        hit = np.flatnonzero(d == dmax[sid])
        _, pos = np.unique(sid[hit], return_index=True)
        kidx = ii[hit[pos]]
        split = dmax > tolerance_m
        if not split.any():
            break
        k = kidx[split]
        found.append(k)
        seg_s, seg_e = np.r_[seg_s[split], k], np.r_[k, seg_e[split]]
    return np.sort(np.concatenate(found)) if found else np.zeros(0, dtype=np.int64)


def lshape_candidates(clusters: Clusters, tolerance_m: float, min_turn_rad: float) -> Clusters:
    """Sub-clusters around each polyline vertex that turns by at least ``min_turn_rad``: the points from the
    previous vertex (or the cluster's start) to the next one (or its end), so that a cluster holding several
    corners (a room, a U-shaped facade) yields one L per corner and a cluster that is one L stays whole.
    """
    v = polyline_vertices(clusters, tolerance_m)
    if len(v) == 0:
        z = np.zeros(0, dtype=np.int64)
        return Clusters(clusters.points[:0], clusters.ranges[:0], clusters.angles[:0], z, z)
    lab = clusters.labels
    ends = clusters.starts + clusters.counts - 1
    pts = clusters.points
    for _ in range(3):  # drop shallow vertices (a bump on a wall), then recompute neighbours
        c = lab[v]
        prev = np.r_[-1, v[:-1]]
        nxt = np.r_[v[1:], -1]
        prev = np.where((np.r_[-1, c[:-1]] == c), prev, clusters.starts[c])
        nxt = np.where((np.r_[c[1:], -1] == c), nxt, ends[c])
        d1 = pts[v] - pts[prev]
        d2 = pts[nxt] - pts[v]
        turn = np.abs(np.arctan2(d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0], np.einsum("kd,kd->k", d1, d2)))
        keep = turn >= min_turn_rad
        if keep.all():
            break
        v = v[keep]
        if len(v) == 0:
            z = np.zeros(0, dtype=np.int64)
            return Clusters(pts[:0], clusters.ranges[:0], clusters.angles[:0], z, z)
    counts = nxt - prev + 1
    starts = np.cumsum(counts) - counts
    idx = np.repeat(prev, counts) + (np.arange(counts.sum()) - np.repeat(starts, counts))
    return Clusters(pts[idx], clusters.ranges[idx], clusters.angles[idx], starts, counts)


# ---- 3. L-shape fitting ------------------------------------------------------------------------------
@dataclass(frozen=True)
class LShapes:
    """L-shapes fitted to clusters, one row per cluster (sensor frame).

    ``corner``: (C, 2) intersection of the two leg lines (m); ``leg_dir``: (C, 2, 2) unit vectors from the
    corner along each leg; ``leg_points``: (C, 2) points assigned to each leg; ``leg_length``: (C, 2)
    extent of each leg's points along it (m); ``leg_rms``: (C, 2) RMS distance of the leg's points from its
    line (m);
    ``gap``: (C,) distance from the corner to the nearest point of the cluster (m); ``theta``: (C,) best
    rectangle direction of the search (rad, [0, π/2)).
    """

    corner: np.ndarray
    leg_dir: np.ndarray
    leg_points: np.ndarray
    leg_length: np.ndarray
    leg_rms: np.ndarray
    gap: np.ndarray
    theta: np.ndarray

    @property
    def opening(self) -> np.ndarray:
        """(C,) angle between the legs (rad, (0, π])."""
        c = np.clip(np.einsum("ij,ij->i", self.leg_dir[:, 0], self.leg_dir[:, 1]), -1.0, 1.0)
        return np.arccos(c)

    @property
    def bisector(self) -> np.ndarray:
        """(C,) direction of the legs' bisector (rad), pointing from the corner along the legs."""
        b = self.leg_dir[:, 0] + self.leg_dir[:, 1]
        return np.arctan2(b[:, 1], b[:, 0])


#: points per cluster the L-shape direction search looks at (strided); the leg fits use all points
SEARCH_POINTS = 48


def _seg_sum(values: np.ndarray, starts: np.ndarray) -> np.ndarray:
    """Sums over contiguous segments along the last axis (``np.add.reduceat``)."""
    return np.add.reduceat(values, starts, axis=-1)


def _rectangle_cost(
    pts: np.ndarray, starts: np.ndarray, counts: np.ndarray, theta: np.ndarray
) -> tuple[np.ndarray, tuple[np.ndarray, ...]]:
    """Variance criterion of Zhang et al. (2017) for rectangle directions ``theta``.

    ``theta`` is (A, 1) (the same A angles for every point) or (A, K) (per point, constant over each
    cluster). Returns the (A, C) cost var(E1) + var(E2) and the (A, K) distances of every point to the
    max/min bounds along e1 and e2.
    """
    ct, st = np.cos(theta), np.sin(theta)
    c1 = ct * pts[None, :, 0] + st * pts[None, :, 1]  # (A, K)
    c2 = -st * pts[None, :, 0] + ct * pts[None, :, 1]
    d1max = np.repeat(np.maximum.reduceat(c1, starts, axis=1), counts, axis=1) - c1
    d1min = c1 - np.repeat(np.minimum.reduceat(c1, starts, axis=1), counts, axis=1)
    d2max = np.repeat(np.maximum.reduceat(c2, starts, axis=1), counts, axis=1) - c2
    d2min = c2 - np.repeat(np.minimum.reduceat(c2, starts, axis=1), counts, axis=1)
    d1 = np.minimum(d1max, d1min)
    d2 = np.minimum(d2max, d2min)
    on1 = d1 < d2
    cost = np.zeros((c1.shape[0], len(starts)))
    for d, m in ((d1, on1), (d2, ~on1)):
        dm = np.where(m, d, 0.0)
        n = _seg_sum(m.astype(float), starts)
        sm = _seg_sum(dm, starts)
        q = _seg_sum(dm * dm, starts)
        nn = np.maximum(n, 1.0)
        cost += np.where(n > 0, q / nn - (sm / nn) ** 2, 0.0)
    return cost, (d1max, d1min, d2max, d2min)


def _tls_lines(pts: np.ndarray, key: np.ndarray, w: np.ndarray, nb: int):
    """Total least-squares lines of weighted point groups.

    Returns per group (nb,): count, centroid x, y, unit normal (nx, ny), offset (n·p = offset) and RMS
    distance of the group's points from its line (NaN for empty groups).
    """
    n = np.bincount(key, w, nb)
    with np.errstate(invalid="ignore", divide="ignore"):
        mx = np.bincount(key, w * pts[:, 0], nb) / n
        my = np.bincount(key, w * pts[:, 1], nb) / n
        dxp, dyp = pts[:, 0] - mx[key], pts[:, 1] - my[key]
        sxx = np.bincount(key, w * dxp * dxp, nb)
        syy = np.bincount(key, w * dyp * dyp, nb)
        sxy = np.bincount(key, w * dxp * dyp, nb)
        phi = 0.5 * np.arctan2(2 * sxy, sxx - syy)  # direction of each line
        lam_min = 0.5 * (sxx + syy) - np.sqrt((0.5 * (sxx - syy)) ** 2 + sxy**2)
        rms = np.sqrt(np.maximum(lam_min, 0.0) / n)
    nx_, ny_ = -np.sin(phi), np.cos(phi)
    off = nx_ * mx + ny_ * my
    return n, mx, my, nx_, ny_, off, rms


def fit_lshapes(clusters: Clusters, step_rad: float) -> LShapes:
    """Fit an L-shape to every cluster (Zhang et al. 2017, variance criterion) and refine its legs.

    For each search direction θ ∈ [0, π/2) the points are projected on e1 = (cos θ, sin θ) and
    e2 = (−sin θ, cos θ); each point goes to the rectangle edge it is closer to (distance d1 to the nearer of
    the two e1-bounds, d2 to the nearer e2-bound), and the direction minimising var(E1) + var(E2) wins. The
    points of each of the two edges (those on the majority side of that edge's bounds) then get a total
    least-squares line, and the corner is the lines' intersection.

    Parameters
    ----------
    clusters
        Contiguous clusters, each with at least 3 points.
    step_rad
        Angle step of the search (rad).

    Returns
    -------
    LShapes
        One row per cluster; clusters that are not an L (a leg with < 2 points, parallel legs) have NaN
        corners and zero leg counts.
    """
    pts = clusters.points
    starts = clusters.starts
    nc = len(starts)
    if nc == 0:
        e = np.zeros((0,))
        return LShapes(
            np.zeros((0, 2)), np.zeros((0, 2, 2)), np.zeros((0, 2)), np.zeros((0, 2)), np.zeros((0, 2)), e, e
        )
    lab = clusters.labels
    counts = clusters.counts
    # the direction search runs on at most SEARCH_POINTS evenly strided points per cluster (it only decides
    # which points go to which leg; the legs are then fitted to every point)
    stride = np.maximum(1, -(-counts // SEARCH_POINTS))
    pos = np.arange(len(lab)) - starts[lab]
    sub = np.flatnonzero(pos % stride[lab] == 0)
    s_counts = np.bincount(lab[sub], minlength=nc)
    s_starts = np.cumsum(s_counts) - s_counts
    s_pts, s_lab = pts[sub], lab[sub]
    # coarse-to-fine search of the variance criterion: a grid of 4 steps, then ±2 steps around its best
    coarse = 4.0 * step_rad
    if coarse < np.pi / 4:
        grid = np.arange(0.0, np.pi / 2, coarse)[:, None]  # (A, 1): the same angles for every point
        cost, _ = _rectangle_cost(s_pts, s_starts, s_counts, grid)
        th0 = grid[np.argmin(cost, axis=0), 0]  # (C,)
        fine = th0[s_lab][None, :] + (np.arange(-2, 3) * step_rad)[:, None]  # (5, K')
    else:
        fine = np.arange(0.0, np.pi / 2, step_rad)[:, None]
    cost, _ = _rectangle_cost(s_pts, s_starts, s_counts, fine)
    best = np.argmin(cost, axis=0)
    th = np.mod(fine[best, s_starts] if fine.shape[1] > 1 else fine[best, 0], np.pi / 2)  # (C,)
    _, (d1max, d1min, d2max, d2min) = _rectangle_cost(pts, starts, counts, th[lab][None, :])
    d1 = np.minimum(d1max, d1min)[0]
    d2 = np.minimum(d2max, d2min)[0]
    # edge assignment at the best direction, with the side (max or min bound) of each edge
    leg0 = d1 < d2  # points on an edge of normal e1
    leg = np.where(leg0, 0, 1)
    side = np.where(leg0, d1max[0] < d1min[0], d2max[0] < d2min[0])
    # keep, per cluster and leg, only the points on the majority side
    n_side = np.zeros((nc, 2, 2))
    np.add.at(n_side, (lab, leg, side.astype(np.int64)), 1.0)
    major = n_side[:, :, 1] >= n_side[:, :, 0]  # (C, 2) True: the max-side bound
    use = side == major[lab, leg]
    # total least squares line per (cluster, leg), then re-assign every point to the nearer of its
    # cluster's two lines and fit again: the rectangle's assignment is only right for right angles
    key = lab * 2 + leg
    nb = 2 * nc
    for it in range(3):
        n, mx, my, nx_, ny_, off, rms = _tls_lines(pts, key, use.astype(float), nb)
        if it == 2:
            break
        d0 = np.abs(nx_[2 * lab] * pts[:, 0] + ny_[2 * lab] * pts[:, 1] - off[2 * lab])
        d1_ = np.abs(nx_[2 * lab + 1] * pts[:, 0] + ny_[2 * lab + 1] * pts[:, 1] - off[2 * lab + 1])
        ok_c = np.isfinite(off[0::2]) & np.isfinite(off[1::2])
        new_leg = np.where(ok_c[lab], np.where(d1_ < d0, 1, 0), leg)
        new_use = np.where(ok_c[lab], True, use)
        if np.array_equal(new_leg, leg) and np.array_equal(new_use, use):
            break
        leg, use = new_leg, new_use
        key = lab * 2 + leg
    ux, uy = ny_, -nx_
    # intersection of the two lines of each cluster (Cramer's rule)
    a11, a12, b1 = nx_[0::2], ny_[0::2], off[0::2]
    a21, a22, b2 = nx_[1::2], ny_[1::2], off[1::2]
    det = a11 * a22 - a12 * a21
    with np.errstate(invalid="ignore", divide="ignore"):
        cx = (b1 * a22 - a12 * b2) / det
        cy = (a11 * b2 - b1 * a21) / det
    bad = (n[0::2] < 2) | (n[1::2] < 2) | ~(np.abs(det) >= 1e-6)
    cx[bad] = np.nan
    cy[bad] = np.nan
    corner = np.stack([cx, cy], axis=1)
    # legs point from the corner towards their points' centroid
    u = np.stack([ux, uy], axis=1).reshape(nc, 2, 2)
    m = np.stack([mx, my], axis=1).reshape(nc, 2, 2)
    sgn = np.sign(np.einsum("cld,cld->cl", m - corner[:, None, :], u))
    sgn[sgn == 0] = 1.0
    u = u * sgn[..., None]
    # leg extents along their direction; gap = nearest cluster point to the corner
    proj = np.einsum("kd,kd->k", pts - corner[lab], u[lab, leg])
    hi = np.full(nb, -np.inf)
    lo = np.full(nb, np.inf)
    fin = use & np.isfinite(proj)
    np.maximum.at(hi, key[fin], proj[fin])
    np.minimum.at(lo, key[fin], proj[fin])
    length = np.where(n > 0, hi - lo, 0.0)
    length = np.nan_to_num(length, nan=0.0, neginf=0.0, posinf=0.0)
    dist = np.linalg.norm(pts - corner[lab], axis=1)
    gap = np.minimum.reduceat(np.where(np.isnan(dist), np.inf, dist), starts)
    return LShapes(
        corner=corner,
        leg_dir=u,
        leg_points=n.reshape(nc, 2),
        leg_length=length.reshape(nc, 2),
        leg_rms=np.nan_to_num(rms, nan=np.inf).reshape(nc, 2),
        gap=gap,
        theta=th,
    )


# ---- 4. corners of a scan ----------------------------------------------------------------------------
@dataclass(frozen=True)
class CornerParams:
    """Parameters of :func:`extract_corners` (see :class:`~hybridloc_cli.config.methods.EKFConfig`)."""

    median_window: int = 5
    abp_lambda_rad: float = np.deg2rad(10.0)
    abp_sigma_r_m: float = 0.03
    lshape_step_rad: float = np.deg2rad(1.0)
    min_cluster_points: int = 8
    min_leg_points: int = 4
    min_leg_length_m: float = 1.0
    max_leg_rms_m: float = 0.15
    min_corner_angle_rad: float = np.deg2rad(30.0)
    max_corner_gap_m: float = 1.0
    split_tolerance_m: float = 0.2

    @classmethod
    def from_config(cls, cfg) -> CornerParams:
        return cls(
            median_window=cfg.median_window,
            abp_lambda_rad=float(np.deg2rad(cfg.abp_lambda_deg)),
            abp_sigma_r_m=cfg.abp_sigma_r_m,
            lshape_step_rad=float(np.deg2rad(cfg.lshape_step_deg)),
            min_cluster_points=cfg.min_cluster_points,
            min_leg_points=cfg.min_leg_points,
            min_leg_length_m=cfg.min_leg_length_m,
            max_leg_rms_m=cfg.max_leg_rms_m,
            min_corner_angle_rad=float(np.deg2rad(cfg.min_corner_angle_deg)),
            max_corner_gap_m=cfg.max_corner_gap_m,
            split_tolerance_m=cfg.split_tolerance_m,
        )


@dataclass(frozen=True)
class Corners:
    """Corner features, one row each.

    ``xy``: (K, 2) position (m); ``bisector``: (K,) orientation β (rad) of the legs' bisector, pointing from
    the corner along the legs; ``opening``: (K,) angle between the legs (rad); ``convex``: (K,) bool, convex
    as seen from the sensor (scan corners) / from outside the building (map corners). Frame: sensor frame
    for scan corners, map (or local) frame for map corners.
    """

    xy: np.ndarray
    bisector: np.ndarray
    opening: np.ndarray
    convex: np.ndarray

    def __len__(self) -> int:
        return len(self.xy)

    def subset(self, idx) -> Corners:
        return Corners(self.xy[idx], self.bisector[idx], self.opening[idx], self.convex[idx])


def extract_corners(beams: Beams, params: CornerParams) -> Corners:
    """Corners of a planar scan: median filter → ABP clusters → L-shapes → accepted corners.

    Parameters
    ----------
    beams
        The scan in azimuth order (sensor frame).
    params
        Thresholds of each stage.

    Returns
    -------
    Corners
        Accepted corners in the sensor frame (possibly none).
    """
    # the median runs over consecutive *returns*: empty azimuth bins would otherwise dominate the windows
    v = beams.valid
    filt = Beams(
        beams.angles[v],
        median_filter_ranges(beams.ranges[v], params.median_window, beams.full_circle),
        beams.full_circle,
    )
    cl = adaptive_breakpoints(filt, params.abp_lambda_rad, params.abp_sigma_r_m)
    cl = cl.select(cl.counts >= max(params.min_cluster_points, 2 * params.min_leg_points))
    cl = lshape_candidates(cl, params.split_tolerance_m, params.min_corner_angle_rad)
    cl = cl.select(cl.counts >= 2 * params.min_leg_points)
    if len(cl) == 0:
        return Corners(np.zeros((0, 2)), np.zeros(0), np.zeros(0), np.zeros(0, dtype=bool))
    ls = fit_lshapes(cl, params.lshape_step_rad)
    opening = ls.opening
    ok = (
        np.isfinite(ls.corner).all(axis=1)
        & (ls.leg_points >= params.min_leg_points).all(axis=1)
        & (ls.leg_length >= params.min_leg_length_m).all(axis=1)
        & (ls.leg_rms <= params.max_leg_rms_m).all(axis=1)
        & (opening >= params.min_corner_angle_rad)
        & (opening <= np.pi - params.min_corner_angle_rad)
        & (ls.gap <= params.max_corner_gap_m)
    )
    c = ls.corner[ok]
    bis = ls.bisector[ok]
    # convex as seen from the sensor: the sensor (origin) lies outside the wedge of the legs
    b = np.stack([np.cos(bis), np.sin(bis)], axis=1)
    convex = np.einsum("kd,kd->k", -c, b) < 0
    return Corners(c, bis, opening[ok], convex)


# ---- corners of a map --------------------------------------------------------------------------------
def map_corners(
    a1: np.ndarray,
    a2: np.ndarray,
    min_corner_angle_rad: float,
    join_tolerance_m: float = 0.05,
) -> tuple[Corners, np.ndarray]:
    """Corners of a building map: vertices where one facade ends and the next one starts at a clear angle.

    Facades are oriented with the building on their left (outward normal = direction rotated by −90°, see
    :class:`~hybridloc_cli.types.Facades`), so at a shared vertex a left turn is a convex (outer) corner and
    a right turn a concave (inner) one.

    Parameters
    ----------
    a1, a2
        (N, 2) facade endpoints (m).
    min_corner_angle_rad
        Minimum turn between the two facades (rad); smaller turns are not corners.
    join_tolerance_m
        Endpoints closer than this count as the same vertex (m).

    Returns
    -------
    tuple
        (:class:`Corners` at the vertices with their β (bisector of the legs along the two facades), opening
        angle and convexity; (K, 2) int indices (incoming facade, outgoing facade) of each corner).
    """
    a1 = np.asarray(a1, dtype=float).reshape(-1, 2)
    a2 = np.asarray(a2, dtype=float).reshape(-1, 2)
    empty = (
        Corners(np.zeros((0, 2)), np.zeros(0), np.zeros(0), np.zeros(0, dtype=bool)),
        np.zeros((0, 2), dtype=np.int64),
    )
    if len(a1) < 2:
        return empty
    tree = cKDTree(a1)
    dist, j = tree.query(a2, k=1, distance_upper_bound=join_tolerance_m)
    i = np.flatnonzero(np.isfinite(dist) & (j != np.arange(len(a2))))
    j = j[i]
    if len(i) == 0:
        return empty
    di = a2[i] - a1[i]
    dj = a2[j] - a1[j]
    di /= np.linalg.norm(di, axis=1, keepdims=True)
    dj /= np.linalg.norm(dj, axis=1, keepdims=True)
    cross = di[:, 0] * dj[:, 1] - di[:, 1] * dj[:, 0]
    dot = np.einsum("kd,kd->k", di, dj)
    turn = np.arctan2(cross, dot)
    keep = (np.abs(turn) >= min_corner_angle_rad) & (np.abs(turn) <= np.pi - min_corner_angle_rad)
    i, j, di, dj, turn = i[keep], j[keep], di[keep], dj[keep], turn[keep]
    legs = -di + dj
    bis = np.arctan2(legs[:, 1], legs[:, 0])
    opening = np.arccos(np.clip(np.einsum("kd,kd->k", -di, dj), -1.0, 1.0))
    xy = 0.5 * (a2[i] + a1[j])
    return Corners(xy, bis, opening, turn > 0), np.stack([i, j], axis=1).astype(np.int64)
