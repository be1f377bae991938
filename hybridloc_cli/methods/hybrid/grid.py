"""The scan-to-grid contractor: the pose set of a 2D scan against an occupancy grid (``hybrid.contractor: grid``).

Indoors the map is an occupancy grid and the line pipeline's facades are traced from it; on grids built from
laser logs those walls are dashed and fragmentary, and the line pipeline loses the truth in ~10 % of the
frames (docs/interval.md, "Indoors"). This contractor uses the grid directly, as the classic set-membership
localizers do (SIVIA with a q-relaxed intersection, e.g. Kieffer, Jaulin, Walter & Meizel 2000): every beam
says "my true endpoint lies near a wall", and a pose is feasible when enough beams agree.

Assumption (the stated bounds): the true beam ranges are within ``range_bound_m`` of the measured ones and
their directions within ``azimuth_bound_deg`` (the sensor profile); of the N beams of a frame with a return
inside ``max_range_m``, at most ⌊q·N⌋ are *outliers* (``outlier_fraction`` q: people, glass, things the grid
lacks); the true endpoint of every other beam lies within ``delta_m`` of an occupied cell of the grid (a cell
with P(occupied) above the grid's wall threshold, taken as its whole square). Then the true pose is in the
set returned, which is an outer enclosure:

* :class:`WallRaster` marks every cell whose square lies within ``delta_m`` of an occupied cell's square
  (tested on the cell centres with the slack of both half-diagonals, so it can only mark too many), and
  answers "does this axis-aligned box touch a marked cell / lie wholly in marked cells" from a summed-area
  table in O(1).
* :func:`contract` branches and bounds over pose boxes (x, y, θ), starting from the prior's box: for each
  box every beam's endpoint is enclosed by a world box (sound cos / sin bounds of the angle interval, the
  range interval, widened outward), so a beam whose box touches no marked cell is an outlier for *every*
  pose of the box, and a beam whose box lies wholly in marked cells is an inlier for every pose. A box with
  more than ⌊q·N⌋ certain outliers is removed; a box with at least N − ⌊q·N⌋ certain inliers is wholly
  feasible and kept without bisection; the others are bisected along their widest dimension (x, y in m, θ
  scaled by ``lever_m``) down to ``resolution_m`` / ``resolution_deg``, where they are kept. A beam decided
  for a box is decided for its children (their endpoint boxes are inside the parent's), so only the
  undecided (box, beam) pairs are tested again.

The set is the convex hull of the kept boxes (x, y) × the hull of their θ intervals; the estimate is the
centre of the kept box whose centre pose has the smallest robust cost Σ min(dᵢ, 2·delta)² (dᵢ: the distance
of beam i's endpoint from the nearest occupied cell centre) — a maximum-consensus pick inside the set.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from ...geometry.polygon import HalfPlanes, convex_hull, halfplanes_of_polygon
from ...maps.occupancy import OccupancyGrid
from .free_space import COORD_SLACK, SolidRaster, cos_sin_bounds

#: (box, beam) pairs evaluated at once (memory: a few arrays of this many float64)
MAX_PAIRS = 1 << 21


@dataclass(frozen=True)
class WallRaster:
    """An occupancy grid as the contractor reads it, in the grid's own frame (origin at its lower-left corner).

    ``marked``: the cells within ``delta_m`` of an occupied cell; ``solid`` (free-space tests on): the cells a
    ray cannot cross, occupied or never observed — both summed-area tables answering box queries in O(1)
    (:class:`~.free_space.SolidRaster`); ``dist`` the distance (m) of each cell centre from the nearest occupied
    cell centre (for the estimate's cost); ``origin`` the grid's (x, y, yaw) in the map frame."""

    marked: SolidRaster
    solid: SolidRaster | None
    dist: np.ndarray
    origin: tuple[float, float, float]
    delta_m: float

    @property
    def res(self) -> float:
        return self.marked.res

    @property
    def shape(self) -> tuple[int, int]:
        return self.marked.shape

    @classmethod
    def build(cls, grid: OccupancyGrid, delta_m: float, free_space: bool = True) -> WallRaster:
        raw = np.asarray(grid.prob, dtype=float)
        occ = np.nan_to_num(raw, nan=0.0) > float(grid.wall_thresh)
        res = float(grid.resolution_m)
        if occ.any():
            dist = ndimage.distance_transform_edt(~occ) * res
        else:
            dist = np.full(occ.shape, np.inf)
        # squares within delta of each other ⇒ centres within delta + 2·(half-diagonal): mark generously
        mark = dist <= delta_m + np.sqrt(2.0) * res * (1.0 + 1e-9) + COORD_SLACK
        solid = SolidRaster.from_mask(occ | np.isnan(raw), res) if free_space else None
        return cls(SolidRaster.from_mask(mark, res), solid, dist.astype(np.float32),
                   tuple(float(v) for v in grid.origin), float(delta_m))

    def touch_and_inside(self, xmin, ymin, xmax, ymax) -> tuple[np.ndarray, np.ndarray]:
        """(touches a marked cell, lies wholly in marked cells) for boxes in the grid frame (elementwise)."""
        touch, inside, _ = self.marked.touch_all_inside(xmin, ymin, xmax, ymax)
        return touch, inside

    def solid_touch_and_inside(self, xmin, ymin, xmax, ymax) -> tuple[np.ndarray, np.ndarray]:
        """(touches a solid cell, lies wholly in solid cells) for boxes in the grid frame; a box reaching out of
        the grid touches (the outside is unobserved) and is not wholly solid."""
        touch, wholly, in_grid = self.solid.touch_all_inside(xmin, ymin, xmax, ymax)
        return touch | ~in_grid, wholly

    def distance(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Distance (m) of grid-frame points from the nearest occupied cell centre (inf outside the grid)."""
        h, w = self.shape
        c = np.floor(x / self.res).astype(np.int64)
        r = np.floor(y / self.res).astype(np.int64)
        ok = (c >= 0) & (c < w) & (r >= 0) & (r < h)
        out = np.full(np.shape(x), np.inf)
        out[ok] = self.dist[r[ok], c[ok]]
        return out

    # map frame <-> grid frame (the grid's origin pose)
    def to_grid(self, xy: np.ndarray) -> np.ndarray:
        ox, oy, oth = self.origin
        c, s = np.cos(oth), np.sin(oth)
        d = np.asarray(xy, dtype=float) - np.array([ox, oy])
        return np.stack([c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1]], axis=-1)

    def to_map(self, xy: np.ndarray) -> np.ndarray:
        ox, oy, oth = self.origin
        c, s = np.cos(oth), np.sin(oth)
        p = np.asarray(xy, dtype=float)
        return np.stack([c * p[..., 0] - s * p[..., 1] + ox, s * p[..., 0] + c * p[..., 1] + oy], axis=-1)


@dataclass(frozen=True)
class Beams:
    """The beams of one frame used by the contractor: range interval [r_lo, r_hi] (m, r_lo > 0) and azimuth
    interval [phi_lo, phi_hi] (rad, sensor frame), (N,) each; ``r``, ``phi`` the measured values."""

    r: np.ndarray
    phi: np.ndarray
    r_lo: np.ndarray
    r_hi: np.ndarray
    phi_lo: np.ndarray
    phi_hi: np.ndarray
    #: (N,) the beam's return is used (False: a return beyond max_range, only its free ray is)
    has_end: np.ndarray | None = None
    #: (N, S) distances along the ray known to be free for an inlier (0: no sample)
    free_s: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.r)

    @classmethod
    def from_points(cls, points: np.ndarray, range_bound_m: float, azimuth_bound_rad: float,
                    min_range_m: float, max_range_m: float, free_clearance_m: float | None = None,
                    free_fractions: tuple[float, ...] = (0.25, 0.5, 0.75, 1.0)) -> Beams:
        """Beams from a 2D scan's points (sensor frame; z ignored), those with min_range + range_bound <
        range; returns beyond ``max_range_m`` are kept for their free ray only. ``free_clearance_m`` (None: no
        free-space samples): the ray of an inlier is free up to this much short of its true return (and up to
        ``max_range_m``); samples at ``free_fractions`` of that length."""
        p = np.asarray(points, dtype=float)
        r = np.hypot(p[:, 0], p[:, 1])
        keep = np.isfinite(r) & (r > max(min_range_m, 0.0) + range_bound_m)
        if free_clearance_m is None:
            keep &= r <= max_range_m
        r = r[keep]
        phi = np.arctan2(p[keep, 1], p[keep, 0])
        # the measured angle from atan2 is within an ulp or so: widened with the bound
        a = azimuth_bound_rad + 1e-12
        r_lo = r - range_bound_m - COORD_SLACK
        free_s = None
        if free_clearance_m is not None:
            length = np.minimum(r_lo - free_clearance_m, max_range_m)
            free_s = np.clip(length, 0.0, None)[:, None] * np.asarray(free_fractions)[None, :]
        return cls(r, phi, r_lo, r + range_bound_m + COORD_SLACK, phi - a, phi + a, r <= max_range_m, free_s)


@dataclass
class GridSet:
    """The contractor's result in the grid frame: kept boxes (K, 6) rows ``x0, x1, y0, y1, t0, t1``;
    ``need`` the certain inliers a pose needs; ``tested`` the (box, beam) pairs tested; ``sure`` / ``out`` (K,)
    each box's certain inliers and outliers; ``truncated`` when ``max_boxes`` stopped
    the bisection (the set is then coarser, still an enclosure)."""

    boxes: np.ndarray
    beams: int
    need: int
    tested: int
    truncated: bool
    sure: np.ndarray
    out: np.ndarray

    @property
    def empty(self) -> bool:
        return len(self.boxes) == 0


def _endpoint_boxes(beams: Beams, j: np.ndarray, bx: np.ndarray, trig) -> tuple[np.ndarray, ...]:
    """World (grid-frame) boxes of beams ``j`` seen from pose boxes ``bx`` (rows x0 x1 y0 y1 ...), given the
    cos / sin bounds ``trig`` of their angle intervals (elementwise)."""
    cmin, cmax, smin, smax = trig
    rlo, rhi = beams.r_lo[j], beams.r_hi[j]
    # r·c over r ∈ [rlo, rhi] (rlo > 0), c ∈ [cmin, cmax]: extremes at the corners
    pxlo = np.minimum(rlo * cmin, rhi * cmin)
    pxhi = np.maximum(rlo * cmax, rhi * cmax)
    pylo = np.minimum(rlo * smin, rhi * smin)
    pyhi = np.maximum(rlo * smax, rhi * smax)
    sl = COORD_SLACK
    return (bx[:, 0] + pxlo - sl, bx[:, 2] + pylo - sl, bx[:, 1] + pxhi + sl, bx[:, 3] + pyhi + sl)


def _sample_boxes(sk: np.ndarray, bx: np.ndarray, trig) -> tuple[np.ndarray, ...]:
    """World boxes of the points at distance ``sk`` (≥ 0) along the beams seen from pose boxes ``bx``."""
    cmin, cmax, smin, smax = trig
    sl = COORD_SLACK
    return (bx[:, 0] + sk * cmin - sl, bx[:, 2] + sk * smin - sl, bx[:, 1] + sk * cmax + sl, bx[:, 3] + sk * smax + sl)


def contract(raster: WallRaster, beams: Beams, box: np.ndarray, outlier_fraction: float, resolution_m: float,
             resolution_rad: float, max_boxes: int = 200_000, region: HalfPlanes | None = None) -> GridSet:
    """Branch and bound over pose boxes from ``box`` (6,) = x0, x1, y0, y1, t0, t1 (grid frame, rad); see the
    module docstring. ``region``: a convex polygon's half-planes (grid frame) the position is known to lie in
    (``hybrid-track``'s propagated set): a box whose rectangle lies wholly outside one of them is dropped
    untested.

    Only what can move the result is bisected: the set is reported as the convex hull of the kept boxes × the
    hull of their θ intervals, so a box lying strictly inside the hull of all the boxes still kept and strictly
    inside their θ range is left whole (its parts could only lie inside too); each round re-tests that as the
    boundary boxes shrink or die. Returns every kept box with its counts."""
    n = len(beams)
    allowed = int(np.floor(outlier_fraction * n + 1e-9))
    need = n - allowed
    b0 = np.asarray(box, dtype=float).reshape(1, 6)
    if n == 0:
        return GridSet(b0, 0, 0, 0, False, np.zeros(1, np.int64), np.zeros(1, np.int64))
    boxes = b0
    undecided = np.ones((1, n), dtype=bool)
    sure = np.zeros(1, dtype=np.int64)  # certain inliers
    out = np.zeros(1, dtype=np.int64)   # certain outliers
    new = np.ones(1, dtype=bool)
    settled: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
    h_settled = np.full(len(_DIRS), -np.inf)  # support function of the settled boxes
    t_lo, t_hi = np.inf, -np.inf  # θ range of the settled boxes
    tested = 0
    truncated = False
    while len(boxes):
        if region is not None:  # outside the known region: no pose of the box is possible
            far = _outside(boxes, region) & new
            out[far] = allowed + 1
            new &= ~far
        tested += _test(raster, beams, boxes, undecided, sure, out, new)
        alive = out <= allowed
        if raster.solid is not None:  # the sensor itself stands in an observed free cell
            alive &= ~raster.solid_touch_and_inside(boxes[:, 0], boxes[:, 2], boxes[:, 1], boxes[:, 3])[1]
        boxes, undecided, sure, out = boxes[alive], undecided[alive], sure[alive], out[alive]
        wx = boxes[:, 1] - boxes[:, 0]
        wy = boxes[:, 3] - boxes[:, 2]
        wt = boxes[:, 5] - boxes[:, 4]
        final = (sure >= need) | ((wx <= resolution_m) & (wy <= resolution_m) & (wt <= resolution_rad))
        if final.any():
            fb = boxes[final]
            settled.append((fb, sure[final], out[final]))
            h_settled = np.maximum(h_settled, _support(fb).max(axis=0))
            t_lo, t_hi = min(t_lo, float(fb[:, 4].min())), max(t_hi, float(fb[:, 5].max()))
            keep = ~final
            boxes, undecided, sure, out = boxes[keep], undecided[keep], sure[keep], out[keep]
            wx, wy, wt = wx[keep], wy[keep], wt[keep]
        if not len(boxes):
            break
        # boundary boxes: not strictly inside everything kept (its support function in 64 directions: a
        # polygon around the hull, so a box left whole may touch the hull, which then only includes it), or at
        # an end of the θ range
        sup = _support(boxes)
        hk = np.maximum(h_settled, sup.max(axis=0))
        lo = min(t_lo, float(boxes[:, 4].min()))
        hi = max(t_hi, float(boxes[:, 5].max()))
        edge = np.any(sup >= hk - 1e-9, axis=1) | (boxes[:, 4] <= lo + 1e-12) | (boxes[:, 5] >= hi - 1e-12)
        if not edge.any():
            break
        if len(boxes) + int(edge.sum()) + sum(len(b) for b, _, _ in settled) > max_boxes:
            truncated = True
            break
        rest = ~edge
        sb = boxes[edge]
        dim = np.argmax(np.stack([wx[edge] / resolution_m, wy[edge] / resolution_m, wt[edge] / resolution_rad],
                                 axis=1), axis=1)
        lo_b, hi_b = sb.copy(), sb.copy()
        rows = np.arange(len(sb))
        mid = 0.5 * (sb[rows, 2 * dim] + sb[rows, 2 * dim + 1])
        lo_b[rows, 2 * dim + 1] = mid
        hi_b[rows, 2 * dim] = mid
        ue, se, oe = undecided[edge], sure[edge], out[edge]
        boxes = np.concatenate([boxes[rest], lo_b, hi_b])
        undecided = np.concatenate([undecided[rest], ue, ue])
        sure = np.concatenate([sure[rest], se, se])
        out = np.concatenate([out[rest], oe, oe])
        new = np.concatenate([np.zeros(int(rest.sum()), dtype=bool), np.ones(2 * len(sb), dtype=bool)])
    parts = settled + ([(boxes, sure, out)] if len(boxes) else [])
    if not parts:
        return GridSet(np.zeros((0, 6)), n, need, tested, truncated, np.zeros(0, np.int64), np.zeros(0, np.int64))
    return GridSet(np.concatenate([p[0] for p in parts]), n, need, tested, truncated,
                   np.concatenate([p[1] for p in parts]), np.concatenate([p[2] for p in parts]))


def _outside(boxes: np.ndarray, region: HalfPlanes) -> np.ndarray:
    """(B,) whether each box's xy rectangle lies wholly outside one of ``region``'s half-planes (n·p ≤ c: the
    rectangle's least n·p exceeds c)."""
    n, c = region.normals, region.offsets
    lo_x = np.where(n[:, 0] >= 0, 1, 0)  # the coordinate that minimises n·p: x0 for n_x ≥ 0
    lo_y = np.where(n[:, 1] >= 0, 1, 0)
    xs = np.stack([boxes[:, 1], boxes[:, 0]], axis=1)  # [x1, x0]: index 1 = x0
    ys = np.stack([boxes[:, 3], boxes[:, 2]], axis=1)
    least = xs[:, lo_x] * n[:, 0] + ys[:, lo_y] * n[:, 1]
    return np.any(least > c, axis=1)


def _test(raster: WallRaster, beams: Beams, boxes: np.ndarray, undecided: np.ndarray, sure: np.ndarray,
          out: np.ndarray, new: np.ndarray) -> int:
    """Test the undecided beams of the ``new`` boxes (in place: counts, undecided); returns the pairs tested."""
    rows = np.flatnonzero(new)
    bi_all, j_all = np.nonzero(undecided[rows])
    if not len(bi_all):
        return 0
    bi_all = rows[bi_all]
    # the boxes' θ intervals repeat (bisection halves them alike): cos / sin bounds once per (interval, beam)
    key, tinv = np.unique(boxes[:, 4] + 1j * boxes[:, 5], return_inverse=True)
    tinv = tinv.ravel()
    table = cos_sin_bounds(key.real[:, None] + beams.phi_lo[None, :], key.imag[:, None] + beams.phi_hi[None, :])
    for a in range(0, len(bi_all), MAX_PAIRS):
        bi, j = bi_all[a:a + MAX_PAIRS], j_all[a:a + MAX_PAIRS]
        u = tinv[bi]
        trig = tuple(t[u, j] for t in table)
        bx = boxes[bi]
        touch, inside = raster.touch_and_inside(*_endpoint_boxes(beams, j, bx, trig))
        if beams.has_end is not None:
            free_only = ~beams.has_end[j]
            touch |= free_only
            inside |= free_only
        if beams.free_s is not None and raster.solid is not None:
            for k in range(beams.free_s.shape[1]):
                sk = beams.free_s[j, k]
                has = sk > 0
                wb = _sample_boxes(sk, bx, trig)
                hit, wholly = raster.solid_touch_and_inside(*wb)
                touch &= ~(wholly & has)   # the ray certainly crosses a solid cell: an outlier
                inside &= ~(hit & has)     # it may cross one: not certainly an inlier
        out += np.bincount(bi[~touch], minlength=len(boxes))
        sure += np.bincount(bi[inside], minlength=len(boxes))
        undecided[bi, j] = touch & ~inside
    return len(bi_all)


#: directions of the support function that decides which boxes lie inside the set's hull
_DIRS = np.stack([np.cos(np.arange(64) * np.pi / 32), np.sin(np.arange(64) * np.pi / 32)], axis=1)


def _support(b: np.ndarray) -> np.ndarray:
    """(B, 64) max of u·p over each box's xy rectangle, for the directions u of :data:`_DIRS`."""
    cx, cy = 0.5 * (b[:, 0] + b[:, 1]), 0.5 * (b[:, 2] + b[:, 3])
    hx, hy = 0.5 * (b[:, 1] - b[:, 0]), 0.5 * (b[:, 3] - b[:, 2])
    u = _DIRS
    return cx[:, None] * u[:, 0] + cy[:, None] * u[:, 1] + hx[:, None] * np.abs(u[:, 0]) + hy[:, None] * np.abs(u[:, 1])


def box_corners(b: np.ndarray) -> np.ndarray:
    """(4K, 2) the xy corners of pose boxes ``b`` (K, 6)."""
    return np.concatenate([b[:, [0, 2]], b[:, [1, 2]], b[:, [0, 3]], b[:, [1, 3]]])


def _hull_vertices(pts: np.ndarray) -> np.ndarray:
    return convex_hull(pts) if len(pts) else pts


def robust_cost(raster: WallRaster, beams: Beams, poses: np.ndarray, chunk: int = 4096) -> np.ndarray:
    """(P,) Σ_i min(d_i, 2·delta)² over the beams at the (grid-frame) poses ``poses`` (P, 3)."""
    cap = 2.0 * raster.delta_m
    out = np.empty(len(poses))
    for a in range(0, len(poses), chunk):
        p = poses[a:a + chunk]
        ang = p[:, 2:3] + beams.phi[None, :]
        x = p[:, 0:1] + beams.r * np.cos(ang)
        y = p[:, 1:2] + beams.r * np.sin(ang)
        d = np.minimum(raster.distance(x, y), cap)
        if beams.has_end is not None:
            d = np.where(beams.has_end[None, :], d, 0.0)
        if beams.free_s is not None and raster.solid is not None:
            # a ray through a solid cell costs as much as a return far from every wall
            crossed = np.zeros(d.shape, dtype=bool)
            for k in range(beams.free_s.shape[1]):
                sk = beams.free_s[:, k][None, :]
                fx, fy = p[:, 0:1] + sk * np.cos(ang), p[:, 1:2] + sk * np.sin(ang)
                crossed |= (sk > 0) & raster.solid_touch_and_inside(fx, fy, fx, fy)[1]
            d = np.where(crossed, cap, d)
        out[a:a + chunk] = (d * d).sum(axis=1)
    return out


def best_pose(raster: WallRaster, beams: Beams, gs: GridSet, candidates: int = 20000, spread_m: float = 0.5,
              starts: int = 64, step_m: float = 0.2, step_rad: float = np.deg2rad(1.0), min_step_m: float = 0.005,
              min_step_rad: float = np.deg2rad(0.025), guesses: np.ndarray | None = None) -> np.ndarray:
    """(3,) the estimate (grid frame), the pose of least :func:`robust_cost` found by a multi-start pattern
    search inside the set: the kept box centres (at most ``candidates`` boxes, fewest certain outliers first)
    are scored, the best of each ``spread_m`` cell of the plane (at most ``starts`` of them, best first) start
    a pattern search (26 moves, steps halved down to ``min_step``; all starts at once) that stays inside the
    set's hull and θ range. Coarse boxes (left whole inside the hull) have poor centres, so one start per cell
    keeps a well-fitting region with only coarse boxes in play. ``guesses`` (K, 3): more starts (e.g. the
    previous estimate moved by the odometry), used where they lie inside the set's hull and θ range."""
    b = gs.boxes
    order = np.lexsort((-gs.sure, gs.out))[:candidates]
    cen = np.stack([0.5 * (b[order, 0] + b[order, 1]), 0.5 * (b[order, 2] + b[order, 3]),
                    0.5 * (b[order, 4] + b[order, 5])], axis=1)
    cost = robust_cost(raster, beams, cen)
    cell = np.floor(cen[:, :2] / spread_m).astype(np.int64)
    by_cost = np.argsort(cost, kind="stable")
    _, first = np.unique(cell[by_cost], axis=0, return_index=True)
    sel = by_cost[np.sort(first)][:starts]  # the best centre of each cell, best cells first
    p, c = cen[sel].copy(), cost[sel].copy()
    hull = _hull_vertices(box_corners(b))
    planes = halfplanes_of_polygon(hull) if len(hull) >= 3 else None
    t_lo, t_hi = float(b[:, 4].min()), float(b[:, 5].max())
    if guesses is not None and len(guesses):
        g = np.asarray(guesses, dtype=float).reshape(-1, 3)
        g = g[(g[:, 2] >= t_lo) & (g[:, 2] <= t_hi)]
        if planes is not None and len(g):
            g = g[planes.contains(g[:, :2], tol=-1e-9)]
        if len(g):
            p, c = np.concatenate([p, g]), np.concatenate([c, robust_cost(raster, beams, g)])
    moves = np.stack(np.meshgrid([-1, 0, 1], [-1, 0, 1], [-1, 0, 1], indexing="ij"), axis=-1).reshape(-1, 3)
    moves = moves[np.any(moves != 0, axis=1)].astype(float)
    sm = np.full(len(p), step_m)
    sr = np.full(len(p), step_rad)
    active = np.ones(len(p), dtype=bool)
    while active.any():
        ia = np.flatnonzero(active)
        cand = p[ia, None, :] + moves[None, :, :] * np.stack([sm[ia], sm[ia], sr[ia]], axis=1)[:, None, :]
        cand = cand.reshape(-1, 3)
        ok = (cand[:, 2] >= t_lo) & (cand[:, 2] <= t_hi)
        if planes is not None:  # strictly inside the hull
            ok &= planes.contains(cand[:, :2], tol=-1e-9)
        cc = np.full(len(cand), np.inf)
        if ok.any():
            cc[ok] = robust_cost(raster, beams, cand[ok])
        cc = cc.reshape(len(ia), len(moves))
        k = np.argmin(cc, axis=1)
        better = cc[np.arange(len(ia)), k] < c[ia]
        up = ia[better]
        p[up] = cand.reshape(len(ia), len(moves), 3)[better, k[better]]
        c[up] = cc[better, k[better]]
        down = ia[~better]
        sm[down] *= 0.5
        sr[down] *= 0.5
        active = (sm >= min_step_m) | (sr >= min_step_rad)
    return p[int(np.argmin(c))]


def outliers_at(raster: WallRaster, beams: Beams, pose: np.ndarray) -> int:
    """The beams the contractor counts as certain outliers at the single pose ``pose`` (3,) (grid frame): the
    smallest number of outliers a set containing that pose can allow (the oracle floor of
    ``benchmarks/bench_grid_logs.py --oracle``)."""
    n = len(beams)
    box = np.array([[pose[0], pose[0], pose[1], pose[1], pose[2], pose[2]]], dtype=float)
    undecided = np.ones((1, n), dtype=bool)
    sure = np.zeros(1, dtype=np.int64)
    out = np.zeros(1, dtype=np.int64)
    _test(raster, beams, box, undecided, sure, out, np.ones(1, dtype=bool))
    return int(out[0])
