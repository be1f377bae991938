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

Speed: a 2D scan has a few hundred points in a handful of clusters, so numpy's per-call overhead, not the
arithmetic, set the cost (1.2 ms per RPLIDAR scan; the L-shape fit of a quarter of the scan took 64 % of
the time of the whole scan's). The breakpoint test, the polyline split, the L candidates and the L-shape fit
are therefore compiled with numba (``_abp_breaks``, ``_split_vertices``, ``_candidate_spans``,
``_fit_lshape_kernel``; ``cache=True``), with the arithmetic of the vectorised version they replaced:
identical corners on 126 simulated RPLIDAR scans and 30 HDL-64-like scans, L-shape fits equal to 2·10⁻¹⁴ on
300 random cluster sets; 0.24 ms per scan.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit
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
    k = len(r)
    if k == 0:
        z = np.zeros(0, dtype=np.int64)
        return Clusters(np.zeros((0, 2)), r, a, z, z)
    # break between i and i+1 (Eq. 5-7); a full circle whose last and first points join is rotated to start
    # right after the first breakpoint, so that no cluster wraps around (compiled: one pass over the beams)
    rot, brk = _abp_breaks(r, a, float(lambda_rad), float(sigma_r), bool(beams.full_circle))
    if rot:
        order = np.r_[rot:k, 0:rot]
        r, a = r[order], a[order]
        brk = np.concatenate([brk[rot:], np.zeros(1, dtype=bool), brk[: rot - 1]])
    pts = np.stack([r * np.cos(a), r * np.sin(a)], axis=1)
    starts = np.r_[0, np.flatnonzero(brk) + 1]
    counts = np.diff(np.r_[starts, k])
    return Clusters(pts, r, a, starts.astype(np.int64), counts.astype(np.int64))


# ---- 2b. L candidates: split clusters at their polyline vertices --------------------------------------
def polyline_vertices(clusters: Clusters, tolerance_m: float) -> np.ndarray:
    """Interior vertices of each cluster's polyline by iterative end-point fit (split only, Douglas–Peucker).

    A segment whose farthest interior point lies more than ``tolerance_m`` from its chord is cut there (the
    first of equally far points), recursively, cluster by cluster (:func:`_split_vertices`, compiled).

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
    if len(clusters) == 0:
        return np.zeros(0, dtype=np.int64)
    return _split_vertices(
        np.ascontiguousarray(clusters.points, dtype=np.float64),
        clusters.starts.astype(np.int64),
        clusters.counts.astype(np.int64),
        float(tolerance_m),
    )


def lshape_candidates(clusters: Clusters, tolerance_m: float, min_turn_rad: float) -> Clusters:
    """Sub-clusters around each polyline vertex that turns by at least ``min_turn_rad``: the points from the
    previous vertex (or the cluster's start) to the next one (or its end), so that a cluster holding several
    corners (a room, a U-shaped facade) yields one L per corner and a cluster that is one L stays whole.

    Vertices that turn less (a bump on a wall) are dropped and the neighbours of the others recomputed, up to
    three rounds (after a third round that still dropped some, the spans are those computed in it, the dropped
    vertices' own included; their L fits are rejected by the opening test). Compiled: :func:`_candidate_spans`.
    """
    v = polyline_vertices(clusters, tolerance_m)
    if len(v) == 0:
        z = np.zeros(0, dtype=np.int64)
        return Clusters(clusters.points[:0], clusters.ranges[:0], clusters.angles[:0], z, z)
    idx, counts = _candidate_spans(
        np.ascontiguousarray(clusters.points, dtype=np.float64),
        clusters.starts.astype(np.int64),
        clusters.counts.astype(np.int64),
        v,
        float(min_turn_rad),
    )
    starts = np.cumsum(counts) - counts
    return Clusters(clusters.points[idx], clusters.ranges[idx], clusters.angles[idx], starts, counts)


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


def fit_lshapes(clusters: Clusters, step_rad: float) -> LShapes:
    """Fit an L-shape to every cluster (Zhang et al. 2017, variance criterion) and refine its legs.

    For each search direction θ ∈ [0, π/2) the points are projected on e1 = (cos θ, sin θ) and
    e2 = (−sin θ, cos θ); each point goes to the rectangle edge it is closer to (distance d1 to the nearer of
    the two e1-bounds, d2 to the nearer e2-bound), and the direction minimising var(E1) + var(E2) wins. The
    search runs on at most :data:`SEARCH_POINTS` evenly strided points per cluster (it only decides which
    points go to which leg), coarse to fine: a grid of 4 steps, then ±2 steps around its best. The points of
    each of the two edges (those on the majority side of that edge's bounds) then get a total least-squares
    line; every point is re-assigned to the nearer of the two lines and the lines refitted (up to twice: the
    rectangle's assignment is only right for right angles), and the corner is the lines' intersection.
    Compiled cluster by cluster (:func:`_fit_lshape_kernel`); per cluster the work is a few passes over its
    points.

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
        corners.
    """
    nc = len(clusters)
    if nc == 0:
        e = np.zeros((0,))
        return LShapes(
            np.zeros((0, 2)), np.zeros((0, 2, 2)), np.zeros((0, 2)), np.zeros((0, 2)), np.zeros((0, 2)), e, e
        )
    corner, leg_dir, leg_points, leg_length, leg_rms, gap, theta = _fit_lshape_kernel(
        np.ascontiguousarray(clusters.points, dtype=np.float64),
        clusters.starts.astype(np.int64),
        clusters.counts.astype(np.int64),
        float(step_rad),
        SEARCH_POINTS,
    )
    return LShapes(corner, leg_dir, leg_points, leg_length, leg_rms, gap, theta)


# ---- compiled kernels (numba; one pass per cluster instead of tens of numpy calls over all clusters) ------
@njit(cache=True, nogil=True, error_model="numpy")
def _abp_breaks(r, a, lam, sig, full_circle):  # pragma: no cover - compiled
    """Breakpoints of :func:`adaptive_breakpoints`: ((k − 1,) bool, break between i and i + 1) and the
    rotation (index of the new first point, 0 = none) that keeps a full circle's clusters contiguous."""
    k = r.shape[0]
    x = r * np.cos(a)
    y = r * np.sin(a)
    brk = np.zeros(max(k - 1, 0), dtype=np.bool_)
    first = -1
    for i in range(k - 1):
        dth = abs(a[i + 1] - a[i])
        thr = r[i] * np.sin(dth) / np.sin(lam - dth) + 3.0 * sig if dth < lam else 0.0
        dx, dy = x[i + 1] - x[i], y[i + 1] - y[i]
        if np.sqrt(dx * dx + dy * dy) > thr:
            brk[i] = True
            if first < 0:
                first = i
    rot = 0
    if full_circle and k > 2 and first >= 0:
        dth = abs(a[0] + 2 * np.pi - a[k - 1])
        thr = r[k - 1] * np.sin(dth) / np.sin(lam - dth) + 3.0 * sig if dth < lam else 0.0
        dx, dy = x[0] - x[k - 1], y[0] - y[k - 1]
        if not np.sqrt(dx * dx + dy * dy) > thr:
            rot = first + 1
    return rot, brk


@njit(cache=True, nogil=True)
def _candidate_spans(pts, starts, counts, v, min_turn):  # pragma: no cover - compiled
    """Point indices (concatenated) and lengths of the L candidates of :func:`lshape_candidates` around the
    sorted polyline vertices ``v``."""
    cl = np.searchsorted(starts, v, side="right") - 1  # cluster of each vertex
    nv = v.shape[0]
    prev = np.empty(nv, dtype=np.int64)
    nxt = np.empty(nv, dtype=np.int64)
    for _ in range(3):  # drop shallow vertices, then recompute the neighbours
        nv = v.shape[0]
        prev = np.empty(nv, dtype=np.int64)
        nxt = np.empty(nv, dtype=np.int64)
        keep = np.empty(nv, dtype=np.bool_)
        for i in range(nv):
            c = cl[i]
            prev[i] = v[i - 1] if i > 0 and cl[i - 1] == c else starts[c]
            nxt[i] = v[i + 1] if i + 1 < nv and cl[i + 1] == c else starts[c] + counts[c] - 1
            d1x, d1y = pts[v[i], 0] - pts[prev[i], 0], pts[v[i], 1] - pts[prev[i], 1]
            d2x, d2y = pts[nxt[i], 0] - pts[v[i], 0], pts[nxt[i], 1] - pts[v[i], 1]
            turn = abs(np.arctan2(d1x * d2y - d1y * d2x, d1x * d2x + d1y * d2y))
            keep[i] = turn >= min_turn
        if keep.all():
            break
        v, cl = v[keep], cl[keep]
        if v.shape[0] == 0:
            return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    n = nxt - prev + 1
    idx = np.empty(n.sum(), dtype=np.int64)
    k = 0
    for i in range(n.shape[0]):
        for j in range(n[i]):
            idx[k] = prev[i] + j
            k += 1
    return idx, n


@njit(cache=True, nogil=True)
def _split_vertices(pts, starts, counts, tol):  # pragma: no cover - compiled
    """Douglas–Peucker split vertices of every cluster (see :func:`polyline_vertices`); sorted int64."""
    n = pts.shape[0]
    out = np.empty(n, dtype=np.int64)
    nout = 0
    stack_s = np.empty(n + 2, dtype=np.int64)
    stack_e = np.empty(n + 2, dtype=np.int64)
    for c in range(starts.shape[0]):
        top = 0
        stack_s[0] = starts[c]
        stack_e[0] = starts[c] + counts[c] - 1
        top = 1
        while top > 0:
            top -= 1
            s = stack_s[top]
            e = stack_e[top]
            if e - s < 2:
                continue
            ax, ay = pts[s, 0], pts[s, 1]
            abx, aby = pts[e, 0] - ax, pts[e, 1] - ay
            length = np.sqrt(abx * abx + aby * aby)
            dmax = -1.0
            kmax = -1
            for i in range(s + 1, e):
                qx, qy = pts[i, 0] - ax, pts[i, 1] - ay
                if length > 1e-9:
                    d = abs(abx * qy - aby * qx) / length
                else:
                    d = np.sqrt(qx * qx + qy * qy)
                if d > dmax:
                    dmax = d
                    kmax = i
            if dmax > tol:
                out[nout] = kmax
                nout += 1
                stack_s[top], stack_e[top] = s, kmax
                stack_s[top + 1], stack_e[top + 1] = kmax, e
                top += 2
    return np.sort(out[:nout])


@njit(cache=True, nogil=True)
def _variance_cost(x, y, th):  # pragma: no cover - compiled
    """var(E1) + var(E2) of Zhang et al.'s criterion for rectangle direction ``th`` ((m,) points x, y)."""
    c, s = np.cos(th), np.sin(th)
    m = x.shape[0]
    lo1, hi1, lo2, hi2 = np.inf, -np.inf, np.inf, -np.inf
    c1 = np.empty(m)
    c2 = np.empty(m)
    for i in range(m):
        c1[i] = c * x[i] + s * y[i]
        c2[i] = -s * x[i] + c * y[i]
        lo1, hi1 = min(lo1, c1[i]), max(hi1, c1[i])
        lo2, hi2 = min(lo2, c2[i]), max(hi2, c2[i])
    n1 = n2 = 0.0
    s1 = s2 = q1 = q2 = 0.0
    for i in range(m):
        d1 = min(hi1 - c1[i], c1[i] - lo1)
        d2 = min(hi2 - c2[i], c2[i] - lo2)
        if d1 < d2:
            n1 += 1.0
            s1 += d1
            q1 += d1 * d1
        else:
            n2 += 1.0
            s2 += d2
            q2 += d2 * d2
    cost = 0.0
    if n1 > 0:
        cost += q1 / n1 - (s1 / n1) ** 2
    if n2 > 0:
        cost += q2 / n2 - (s2 / n2) ** 2
    return cost


@njit(cache=True, nogil=True)
def _tls_line(x, y, w):  # pragma: no cover - compiled
    """Total least-squares line of the points with weight ``w`` (0/1): (count, centroid x, y, unit normal
    nx, ny, offset n·p, RMS distance from the line); NaN geometry for an empty set."""
    n = 0.0
    sx = sy = 0.0
    for i in range(x.shape[0]):
        n += w[i]
        sx += w[i] * x[i]
        sy += w[i] * y[i]
    if n == 0.0:
        return 0.0, np.nan, np.nan, np.nan, np.nan, np.nan, np.nan
    mx, my = sx / n, sy / n
    sxx = syy = sxy = 0.0
    for i in range(x.shape[0]):
        dx, dy = x[i] - mx, y[i] - my
        sxx += w[i] * dx * dx
        syy += w[i] * dy * dy
        sxy += w[i] * dx * dy
    phi = 0.5 * np.arctan2(2.0 * sxy, sxx - syy)  # direction of the line
    lam = 0.5 * (sxx + syy) - np.sqrt((0.5 * (sxx - syy)) ** 2 + sxy * sxy)
    rms = np.sqrt(max(lam, 0.0) / n)
    nx, ny = -np.sin(phi), np.cos(phi)
    return n, mx, my, nx, ny, nx * mx + ny * my, rms


@njit(cache=True, nogil=True)
def _fit_lshape_kernel(pts, starts, counts, step, search_points):  # pragma: no cover - compiled
    """Per-cluster L-shape fit of :func:`fit_lshapes`; returns its arrays (corner, leg_dir, leg_points,
    leg_length, leg_rms, gap, theta)."""
    nc = starts.shape[0]
    corner = np.full((nc, 2), np.nan)
    leg_dir = np.full((nc, 2, 2), np.nan)
    leg_points = np.zeros((nc, 2))
    leg_length = np.zeros((nc, 2))
    leg_rms = np.full((nc, 2), np.inf)
    gap = np.full(nc, np.inf)
    theta = np.zeros(nc)
    half = np.pi / 2
    for c in range(nc):
        a, m = starts[c], counts[c]
        x = pts[a : a + m, 0]
        y = pts[a : a + m, 1]
        # direction search on the strided subset, coarse to fine
        stride = max(1, -(-m // search_points))
        xs = x[::stride].copy()
        ys = y[::stride].copy()
        coarse = 4.0 * step
        if coarse < np.pi / 4:
            best, th0 = np.inf, 0.0
            for g in np.arange(0.0, half, coarse):
                v = _variance_cost(xs, ys, g)
                if v < best:
                    best, th0 = v, g
            best, th = np.inf, th0
            for k in range(-2, 3):
                g = th0 + k * step
                v = _variance_cost(xs, ys, g)
                if v < best:
                    best, th = v, g
        else:
            best, th = np.inf, 0.0
            for g in np.arange(0.0, half, step):
                v = _variance_cost(xs, ys, g)
                if v < best:
                    best, th = v, g
        th = th % half
        theta[c] = th
        # edge assignment at the best direction, with the side (max or min bound) of each edge
        ct, st = np.cos(th), np.sin(th)
        c1 = ct * x + st * y
        c2 = -st * x + ct * y
        lo1, hi1, lo2, hi2 = c1.min(), c1.max(), c2.min(), c2.max()
        leg = np.empty(m, dtype=np.int64)
        side = np.empty(m, dtype=np.int64)
        n_side = np.zeros((2, 2))
        for i in range(m):
            d1max, d1min = hi1 - c1[i], c1[i] - lo1
            d2max, d2min = hi2 - c2[i], c2[i] - lo2
            if min(d1max, d1min) < min(d2max, d2min):  # on an edge of normal e1
                leg[i] = 0
                side[i] = 1 if d1max < d1min else 0
            else:
                leg[i] = 1
                side[i] = 1 if d2max < d2min else 0
            n_side[leg[i], side[i]] += 1.0
        # keep, per leg, only the points on the majority side
        w0 = np.zeros(m)
        w1 = np.zeros(m)
        for i in range(m):
            major = 1 if n_side[leg[i], 1] >= n_side[leg[i], 0] else 0
            if side[i] == major:
                if leg[i] == 0:
                    w0[i] = 1.0
                else:
                    w1[i] = 1.0
        # TLS line per leg, then every point re-assigned to the nearer line and refitted (twice at most)
        for it in range(3):
            l0 = _tls_line(x, y, w0)
            l1 = _tls_line(x, y, w1)
            if it == 2 or not (np.isfinite(l0[5]) and np.isfinite(l1[5])):
                break
            changed = False
            for i in range(m):
                e0 = abs(l0[3] * x[i] + l0[4] * y[i] - l0[5])
                e1 = abs(l1[3] * x[i] + l1[4] * y[i] - l1[5])
                new = 1 if e1 < e0 else 0
                if new != leg[i] or (w0[i] + w1[i]) == 0.0:
                    changed = True
                leg[i] = new
                w0[i] = 1.0 - new
                w1[i] = float(new)
            if not changed:
                break
        lines = (l0, l1)
        # intersection of the two lines (Cramer's rule)
        det = l0[3] * l1[4] - l0[4] * l1[3]
        cx = (l0[5] * l1[4] - l0[4] * l1[5]) / det
        cy = (l0[3] * l1[5] - l0[5] * l1[3]) / det
        if l0[0] < 2 or l1[0] < 2 or not (abs(det) >= 1e-6):
            cx, cy = np.nan, np.nan
        corner[c, 0], corner[c, 1] = cx, cy
        for k in range(2):
            ln = lines[k]
            leg_points[c, k] = ln[0]
            if np.isfinite(ln[6]):
                leg_rms[c, k] = ln[6]
            # legs point from the corner towards their points' centroid
            ux, uy = ln[4], -ln[3]
            dot = (ln[1] - cx) * ux + (ln[2] - cy) * uy
            sgn = 1.0 if dot >= 0 else (-1.0 if dot < 0 else np.nan)
            leg_dir[c, k, 0], leg_dir[c, k, 1] = sgn * ux, sgn * uy
        # leg extents along their direction; gap = nearest cluster point to the corner
        hi = np.array([-np.inf, -np.inf])
        lo = np.array([np.inf, np.inf])
        for i in range(m):
            k = leg[i]
            if (w0[i] if k == 0 else w1[i]) > 0:
                proj = (x[i] - cx) * leg_dir[c, k, 0] + (y[i] - cy) * leg_dir[c, k, 1]
                if np.isfinite(proj):
                    hi[k] = max(hi[k], proj)
                    lo[k] = min(lo[k], proj)
            d = np.sqrt((x[i] - cx) ** 2 + (y[i] - cy) ** 2)
            if d < gap[c]:
                gap[c] = d
        for k in range(2):
            ext = hi[k] - lo[k]
            leg_length[c, k] = ext if (leg_points[c, k] > 0 and np.isfinite(ext)) else 0.0
    return corner, leg_dir, leg_points, leg_length, leg_rms, gap, theta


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


def filtered_clusters(beams: Beams, median_window: int, lambda_rad: float, sigma_r: float) -> Clusters:
    """Stages 1–2 shared by the corner and the wall-line extraction: the median filter over consecutive
    *returns* (empty azimuth bins would otherwise dominate the windows), then the ABP clusters."""
    v = beams.valid
    filt = Beams(
        beams.angles[v], median_filter_ranges(beams.ranges[v], median_window, beams.full_circle), beams.full_circle
    )
    return adaptive_breakpoints(filt, lambda_rad, sigma_r)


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
    cl = filtered_clusters(beams, params.median_window, params.abp_lambda_rad, params.abp_sigma_r_m)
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
