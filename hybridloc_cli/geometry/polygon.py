"""Convex position polygons from stripes (interval paper Eq. 6–9, Fig. 8).

A *stripe* is ``{p : d_lo ≤ n·p ≤ d_hi}`` for a unit normal n. The feasible positions are the intersection
of the initial box Φ_init with every stripe — a convex polygon, and the intersection of half-planes *is* the
minimal convex polygon enclosing that set (it equals the set). Two ways to compute it:

* :func:`clip_halfplanes` — Sutherland–Hodgman clipping of Φ_init by each half-plane (vectorised over the
  vertices). This is the default.
* :func:`corner_deletion` — the paper's method (Fig. 8): all intersections of all bordering lines are
  candidate corners; a candidate is deleted when it lies outside some stripe; the convex hull of the rest is
  the polygon.

Soundness with floating point: every half-plane offset is widened by :data:`PLANE_SLACK` (a relative
1e-12 of the coordinate scale, at least 1e-9 m) before clipping, so rounding in the computed vertices (of
order 1e-15 × scale) cannot cut into the exact set. Work in a local frame (coordinates of tens of metres),
not absolute UTM.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

PLANE_SLACK_MIN = 1e-9


def _next(a: np.ndarray) -> np.ndarray:
    """``np.roll(a, -1, axis=0)`` (the next vertex of each), without np.roll's per-call overhead (the same
    values: this runs on small polygons many times per frame)."""
    return np.concatenate((a[1:], a[:1]))


@dataclass(frozen=True)
class HalfPlanes:
    """``normals`` (K, 2) unit vectors and ``offsets`` (K,): the set ``{p : normals·p ≤ offsets}``."""

    normals: np.ndarray
    offsets: np.ndarray

    def __post_init__(self) -> None:
        if self.normals.ndim != 2 or self.normals.shape[1] != 2 or self.offsets.shape != (len(self.normals),):
            raise ValueError("HalfPlanes: expected normals (K, 2) and offsets (K,)")

    def __len__(self) -> int:
        return len(self.offsets)

    @classmethod
    def from_stripes(cls, normals: np.ndarray, d_lo: np.ndarray, d_hi: np.ndarray) -> HalfPlanes:
        """Half-planes of stripes ``d_lo ≤ n·p ≤ d_hi``: ``n·p ≤ d_hi`` and ``−n·p ≤ −d_lo``."""
        normals = np.asarray(normals, dtype=float).reshape(-1, 2)
        return cls(
            np.concatenate([normals, -normals]),
            np.concatenate([np.asarray(d_hi, float).ravel(), -np.asarray(d_lo, float).ravel()]),
        )

    @classmethod
    def from_box(cls, xmin: float, ymin: float, xmax: float, ymax: float) -> HalfPlanes:
        n = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])
        return cls(n, np.array([xmax, -xmin, ymax, -ymin], dtype=float))

    def __add__(self, other: HalfPlanes) -> HalfPlanes:
        return HalfPlanes(np.concatenate([self.normals, other.normals]), np.concatenate([self.offsets, other.offsets]))

    def widened(self, slack: float) -> HalfPlanes:
        return HalfPlanes(self.normals, self.offsets + slack)

    def contains(self, points: np.ndarray, tol: float = 0.0) -> np.ndarray:
        """(M,) whether each of ``points`` (M, 2) satisfies every half-plane (within ``tol``)."""
        pts = np.atleast_2d(points)
        return np.all(pts @ self.normals.T <= self.offsets + tol, axis=1)


def _slack(scale: float) -> float:
    return max(PLANE_SLACK_MIN, 1e-12 * scale)


def clip_halfplanes(vertices: np.ndarray, planes: HalfPlanes) -> np.ndarray:
    """Clip a convex polygon (vertices (V, 2), counter-clockwise) by half-planes. Returns (V', 2) CCW
    vertices, empty (0, 2) when the intersection is empty (or degenerates below the slack). Compiled
    (``_clip.clip``); :func:`clip_halfplanes_numpy` is the same computation in numpy."""
    from ._clip import clip

    poly = np.ascontiguousarray(vertices, dtype=np.float64).reshape(-1, 2)
    scale = float(np.max(np.abs(poly))) if len(poly) else 1.0
    offs = np.ascontiguousarray(planes.offsets + _slack(scale), dtype=np.float64)
    return clip(poly, np.ascontiguousarray(planes.normals, dtype=np.float64).reshape(-1, 2), offs, 1e-12)


def clip_halfplanes_numpy(vertices: np.ndarray, planes: HalfPlanes) -> np.ndarray:
    """:func:`clip_halfplanes` in numpy (the reference the tests compare the compiled one with)."""
    poly = np.asarray(vertices, dtype=float)
    scale = float(np.max(np.abs(poly))) if len(poly) else 1.0
    offs = planes.offsets + _slack(scale)
    normals = planes.normals
    if len(poly) and len(offs) > 4:
        # planes that every vertex satisfies cannot cut (the clipped polygon stays inside the start): skip
        # them all at once; one that no vertex satisfies empties the polygon
        s0 = poly @ normals.T - offs
        if np.any(np.all(s0 > 0.0, axis=0)):
            return np.zeros((0, 2))
        cuts = np.flatnonzero(np.any(s0 > 0.0, axis=0))
        normals, offs = normals[cuts], offs[cuts]
    for n, c in zip(normals, offs, strict=True):
        if len(poly) == 0:
            break
        s = poly @ n - c  # > 0 outside
        inside = s <= 0.0
        if inside.all():
            continue
        if not inside.any():
            return np.zeros((0, 2))
        nxt = _next(poly)
        s_nxt = _next(s)
        crossing = inside != (s_nxt <= 0.0)
        # intersection of edge i → i+1 with the line n·p = c
        t = np.where(crossing, s / np.where(crossing, s - s_nxt, 1.0), 0.0)
        cut = poly + t[:, None] * (nxt - poly)
        # output per edge: the start vertex if inside, then the crossing point if the edge crosses
        keep = np.stack([inside, crossing], axis=1).ravel()
        cand = np.stack([poly, cut], axis=1).reshape(-1, 2)
        poly = cand[keep]
    if len(poly) < 3:
        return np.zeros((0, 2))
    return _dedupe(poly)


def _dedupe(poly: np.ndarray, tol: float = 1e-12) -> np.ndarray:
    d = np.linalg.norm(poly - _next(poly), axis=1)
    out = poly[d > tol]
    return out if len(out) >= 3 else np.zeros((0, 2))


def corner_deletion(planes: HalfPlanes) -> np.ndarray:
    """The paper's Fig. 8 method: intersect all bordering lines pairwise, delete the points outside some
    stripe/half-plane, return the convex hull of the rest (CCW, (V, 2); empty when nothing remains)."""
    from scipy.spatial import ConvexHull, QhullError

    n, c = planes.normals, planes.offsets
    k = len(c)
    i, j = np.triu_indices(k, 1)
    a = n[i]
    b = n[j]
    det = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
    ok = np.abs(det) > 1e-12
    i, j, det, a, b = i[ok], j[ok], det[ok], a[ok], b[ok]
    # solve [a; b] p = [c_i; c_j]
    px = (c[i] * b[:, 1] - a[:, 1] * c[j]) / det
    py = (a[:, 0] * c[j] - c[i] * b[:, 0]) / det
    pts = np.stack([px, py], axis=1)
    scale = float(np.max(np.abs(pts))) if len(pts) else 1.0
    keep = planes.contains(pts, tol=_slack(scale) + 1e-9 * max(1.0, scale))
    pts = pts[keep]
    if len(pts) < 3:
        return np.zeros((0, 2))
    try:
        hull = ConvexHull(pts)
    except QhullError:
        return np.zeros((0, 2))
    return pts[hull.vertices]  # ConvexHull gives 2D vertices counter-clockwise


def box_vertices(xmin: float, ymin: float, xmax: float, ymax: float) -> np.ndarray:
    return np.array([[xmin, ymin], [xmax, ymin], [xmax, ymax], [xmin, ymax]], dtype=float)


def polygon_area(v: np.ndarray) -> float:
    if len(v) < 3:
        return 0.0
    x, y = v[:, 0], v[:, 1]
    return 0.5 * float(np.dot(x, _next(y)) - np.dot(y, _next(x)))


def polygon_centroid(v: np.ndarray) -> np.ndarray:
    x, y = v[:, 0], v[:, 1]
    cross = x * _next(y) - _next(x) * y
    a = cross.sum() / 2.0
    if abs(a) < 1e-15:
        return v.mean(axis=0)
    cx = ((x + _next(x)) * cross).sum() / (6 * a)
    cy = ((y + _next(y)) * cross).sum() / (6 * a)
    return np.array([cx, cy])


def polygon_covariance(v: np.ndarray) -> np.ndarray:
    """(2, 2) covariance of the uniform distribution over the simple polygon ``v`` (its second area moments
    about the centroid over the area); a degenerate polygon gives its vertices' covariance."""
    x, y = v[:, 0], v[:, 1]
    x1, y1 = _next(x), _next(y)
    cross = x * y1 - x1 * y
    a = cross.sum() / 2.0
    if abs(a) < 1e-12:
        return np.cov(v.T, bias=True) if len(v) > 1 else np.zeros((2, 2))
    cx = ((x + x1) * cross).sum() / (6 * a)
    cy = ((y + y1) * cross).sum() / (6 * a)
    sxx = (cross * (x * x + x * x1 + x1 * x1)).sum() / (12 * a) - cx ** 2
    syy = (cross * (y * y + y * y1 + y1 * y1)).sum() / (12 * a) - cy ** 2
    sxy = (cross * (x * y1 + 2 * x * y + 2 * x1 * y1 + x1 * y)).sum() / (24 * a) - cx * cy
    return np.array([[sxx, sxy], [sxy, syy]])


def convex_hull(points: np.ndarray) -> np.ndarray:
    """Counter-clockwise vertices (V, 2) of the convex hull of ``points`` (N, 2); for collinear or coincident
    points (no 2D hull) the bounding box widened by the plane slack, which still contains them."""
    from scipy.spatial import ConvexHull, QhullError

    pts = np.asarray(points, dtype=float).reshape(-1, 2)
    if len(pts) >= 3:
        try:
            return pts[ConvexHull(pts).vertices]  # scipy gives 2D hulls counter-clockwise
        except QhullError:
            pass
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    s = _slack(float(np.max(np.abs(pts))) if len(pts) else 1.0)
    return box_vertices(lo[0] - s, lo[1] - s, hi[0] + s, hi[1] + s)


def halfplanes_of_polygon(v: np.ndarray) -> HalfPlanes:
    """Half-planes of a convex polygon (outward normals), given counter-clockwise or clockwise."""
    if polygon_area(v) < 0:
        v = v[::-1]
    e = _next(v) - v
    n = np.stack([e[:, 1], -e[:, 0]], axis=1)
    L = np.linalg.norm(n, axis=1)
    ok = L > 0
    n = n[ok] / L[ok, None]
    return HalfPlanes(n, np.einsum("ij,ij->i", n, v[ok]))
