"""Free space: a pose is impossible where the scan would see through a building (``hybrid-global``).

The interval pipeline only uses where the facades are seen; a wide prior also needs where they are *not*:
a LiDAR ray travels through free space up to its return, so a pose that puts a return, or a point of a
ray before its return, inside a solid building — or the sensor itself — is inconsistent with the map.

Assumption (stated in docs/interval.md, on by default for ``hybrid-global`` only, ``hybrid_global.solid_buildings``):
every building of the published map exists, is solid and opaque in the scanned height band (its height, when
known, at least the band's top), and its true outline is the published one with every vertex moved by at most
the map's position bound per axis (plus ``solid_margin_m`` for generalisation). Then every point farther than
``d = √2·pos_bound + margin`` inside a published footprint is inside the true building: moving the vertices
along straight lines moves every boundary point by at most d, so the boundary never crosses such a point.

:class:`SolidRaster` marks the raster cells lying wholly inside the footprints eroded by d (a cell is marked
only when its centre is inside the footprint eroded by d + half the cell's diagonal), and answers "is this
whole axis-aligned box solid?" in O(1) from a summed-area table. :func:`prune_boxes` tests pose boxes
(x, y, θ) against sample rays of the scan: a box is removed when the sensor box is wholly solid, or when at
least ``min_hits`` sample points (free points along rays, returns) are wholly solid for every pose of the box
(their world bounding boxes computed with sound cos/sin bounds of the angle interval, widened outward).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely

from ...features.boxes import Boxes2D
from ...types import BuildingMap

#: outward widening of computed coordinates (m): far above the rounding of the few operations involved
COORD_SLACK = 1e-9
#: widening of cos / sin bounds (numpy's are within an ulp)
TRIG_SLACK = 1e-12


@dataclass(frozen=True)
class SolidRaster:
    """Cells of side ``res`` (anchor frame, origin ``(x0, y0)``) wholly inside a solid building."""

    x0: float
    y0: float
    res: float
    sat: np.ndarray  # (H + 1, W + 1) summed-area table of the (H, W) solid mask, rows = y

    @property
    def shape(self) -> tuple[int, int]:
        return (self.sat.shape[0] - 1, self.sat.shape[1] - 1)

    def covers(self, xmin: float, ymin: float, xmax: float, ymax: float) -> bool:
        h, w = self.shape
        return (xmin >= self.x0 and ymin >= self.y0 and xmax <= self.x0 + w * self.res
                and ymax <= self.y0 + h * self.res)

    @classmethod
    def from_mask(cls, mask: np.ndarray, res: float, x0: float = 0.0, y0: float = 0.0) -> SolidRaster:
        """The raster of a (H, W) boolean mask (rows = y) whose cell (0, 0) has its lower-left corner at (x0, y0)."""
        h, w = mask.shape
        sat = np.zeros((h + 1, w + 1), dtype=np.int32)
        sat[1:, 1:] = np.cumsum(np.cumsum(mask, axis=0, dtype=np.int32), axis=1)
        return cls(float(x0), float(y0), float(res), sat)

    @classmethod
    def build(cls, bmap: BuildingMap, anchor: np.ndarray, extent: tuple[float, float, float, float], res: float,
              margin_m: float, min_height_m: float) -> SolidRaster:
        """Raster over ``extent`` (anchor frame) of the published footprints eroded by √2·pos_bound + margin."""
        x0, y0, x1, y1 = extent
        w = max(1, int(np.ceil((x1 - x0) / res)))
        h = max(1, int(np.ceil((y1 - y0) / res)))
        d = np.sqrt(2.0) * bmap.facades.pos_bound_m + margin_m + res * np.sqrt(2.0) / 2.0
        mask = np.zeros((h, w), dtype=bool)
        window = shapely.box(x0 + anchor[0], y0 + anchor[1], x1 + anchor[0], y1 + anchor[1])
        xs = x0 + (np.arange(w) + 0.5) * res + anchor[0]
        ys = y0 + (np.arange(h) + 0.5) * res + anchor[1]
        for b in bmap.buildings:
            if b.height_m is not None and b.height_m < min_height_m:
                continue
            fp = b.footprint
            if fp is None or fp.is_empty or not fp.intersects(window):
                continue
            core = fp.buffer(-d)
            if core.is_empty:
                continue
            bx0, by0, bx1, by1 = core.bounds
            i0, i1 = np.searchsorted(xs, bx0), np.searchsorted(xs, bx1, side="right")
            j0, j1 = np.searchsorted(ys, by0), np.searchsorted(ys, by1, side="right")
            if i1 <= i0 or j1 <= j0:
                continue
            gx, gy = np.meshgrid(xs[i0:i1], ys[j0:j1])
            mask[j0:j1, i0:i1] |= shapely.contains_xy(core, gx, gy)
        return cls.from_mask(mask, res, x0, y0)

    @classmethod
    def from_grid(cls, grid, anchor: np.ndarray, extent: tuple[float, float, float, float], res: float,
                  dist_m: float) -> SolidRaster:
        """Raster over ``extent`` (anchor frame) of the cells lying wholly farther than ``dist_m`` from every
        known-free cell of the occupancy grid ``grid`` (walls, unknown and unmapped space beyond the margin).

        A raster cell is marked when the grid cell containing its centre is farther than ``dist_m`` + half the
        raster cell's diagonal + a grid cell's diagonal from the nearest free cell centre (a free cell reaches
        half its diagonal from its centre, the raster centre is within half a diagonal of its grid cell's
        centre): every point of the marked cell is then farther than ``dist_m`` from every free point. Centres
        outside the grid count by their distance to the grid's nearest cell (nothing outside is free)."""
        from scipy.ndimage import distance_transform_edt

        x0, y0, x1, y1 = extent
        w = max(1, int(np.ceil((x1 - x0) / res)))
        h = max(1, int(np.ceil((y1 - y0) / res)))
        g = grid.resolution_m
        need = dist_m + res * np.sqrt(2.0) / 2.0 + g * np.sqrt(2.0)
        pad = int(np.ceil(need / g)) + 2  # unknown cells around the grid: distances beyond it stay exact
        free = np.pad(grid.free, pad, constant_values=False)
        d = distance_transform_edt(~free) * g if free.any() else np.full(free.shape, np.inf)
        xs = x0 + (np.arange(w) + 0.5) * res + anchor[0]
        ys = y0 + (np.arange(h) + 0.5) * res + anchor[1]
        gx, gy = np.meshgrid(xs, ys)
        rows, cols = grid.world_to_cell(np.stack([gx, gy], axis=-1))
        rows, cols = rows + pad, cols + pad
        H, W = free.shape
        inside = (rows >= 0) & (rows < H) & (cols >= 0) & (cols < W)
        # beyond the padded grid every point is farther than ``need`` from the free cells (the pad is wider)
        mask = np.where(inside, d[np.clip(rows, 0, H - 1), np.clip(cols, 0, W - 1)] > need, True)
        return cls.from_mask(mask, res, x0, y0)

    def _counts(self, xmin, ymin, xmax, ymax):
        h, w = self.shape
        i0 = np.floor((xmin - COORD_SLACK - self.x0) / self.res)
        i1 = np.floor((xmax + COORD_SLACK - self.x0) / self.res)
        j0 = np.floor((ymin - COORD_SLACK - self.y0) / self.res)
        j1 = np.floor((ymax + COORD_SLACK - self.y0) / self.res)
        inside = (i0 >= 0) & (j0 >= 0) & (i1 < w) & (j1 < h)
        i0c, i1c = np.clip(i0, 0, w - 1).astype(np.int64), np.clip(i1, 0, w - 1).astype(np.int64)
        j0c, j1c = np.clip(j0, 0, h - 1).astype(np.int64), np.clip(j1, 0, h - 1).astype(np.int64)
        s = self.sat
        count = s[j1c + 1, i1c + 1] - s[j0c, i1c + 1] - s[j1c + 1, i0c] + s[j0c, i0c]
        return count, (i1c - i0c + 1) * (j1c - j0c + 1), inside

    def any_solid(self, xmin: np.ndarray, ymin: np.ndarray, xmax: np.ndarray, ymax: np.ndarray) -> np.ndarray:
        """Whether each box touches a solid cell (its part inside the raster)."""
        return self._counts(xmin, ymin, xmax, ymax)[0] > 0

    def touch_all_inside(self, xmin: np.ndarray, ymin: np.ndarray, xmax: np.ndarray, ymax: np.ndarray
                         ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`any_solid`, :meth:`all_solid` and whether the box lies inside the raster, from one query."""
        count, cells, inside = self._counts(xmin, ymin, xmax, ymax)
        return count > 0, inside & (count == cells), inside

    def all_solid(self, xmin: np.ndarray, ymin: np.ndarray, xmax: np.ndarray, ymax: np.ndarray) -> np.ndarray:
        """Whether each box [xmin, xmax] × [ymin, ymax] (anchor frame) lies wholly in solid cells (arrays of one
        shape; boxes reaching outside the raster are not solid)."""
        count, cells, inside = self._counts(xmin, ymin, xmax, ymax)
        return inside & (count == cells)


def cos_sin_bounds(lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Bounds (cos_min, cos_max, sin_min, sin_max) of cos and sin over the angle intervals [lo, hi] (rad),
    elementwise: the ends, and ±1 where a critical point lies in the interval; widened by :data:`TRIG_SLACK`."""
    cl, ch = np.cos(lo), np.cos(hi)
    sl, sh = np.sin(lo), np.sin(hi)
    cmin, cmax = np.minimum(cl, ch), np.maximum(cl, ch)
    smin, smax = np.minimum(sl, sh), np.maximum(sl, sh)

    def has(k0: float) -> np.ndarray:  # a point k0 + 2πk inside [lo, hi] (tested with a margin)
        k = np.ceil((lo - k0) / (2 * np.pi) - 1e-9)
        return k0 + 2 * np.pi * k <= hi + 1e-9

    cmax = np.where(has(0.0), 1.0, cmax)
    cmin = np.where(has(np.pi), -1.0, cmin)
    smax = np.where(has(np.pi / 2), 1.0, smax)
    smin = np.where(has(-np.pi / 2), -1.0, smin)
    return (np.maximum(cmin - TRIG_SLACK, -1.0), np.minimum(cmax + TRIG_SLACK, 1.0),
            np.maximum(smin - TRIG_SLACK, -1.0), np.minimum(smax + TRIG_SLACK, 1.0))


@dataclass(frozen=True)
class RaySamples:
    """Sensor-frame points the scan says are free or a return: range interval [s_lo, s_hi] (m) and azimuth
    interval [phi_lo, phi_hi] (rad), (K,) each."""

    s_lo: np.ndarray
    s_hi: np.ndarray
    phi_lo: np.ndarray
    phi_hi: np.ndarray

    def __len__(self) -> int:
        return len(self.s_lo)


def ray_samples(boxes: Boxes2D, sectors: int, fractions: tuple[float, ...]) -> RaySamples:
    """Per azimuth sector, the return of the longest certain range: its box, and free points at ``fractions``
    of its lower range bound (the true range is at least that, so the ray is free before it)."""
    if len(boxes) == 0:
        z = np.zeros(0)
        return RaySamples(z, z, z, z)
    rlo, rhi = np.asarray(boxes.rho.lo, float), np.asarray(boxes.rho.hi, float)
    plo, phi = np.asarray(boxes.phi.lo, float), np.asarray(boxes.phi.hi, float)
    mid = np.mod(0.5 * (plo + phi), 2 * np.pi)
    sec = np.minimum((mid / (2 * np.pi) * sectors).astype(np.int64), sectors - 1)
    order = np.lexsort((-rlo, sec))  # by sector, longest lower range first
    first = order[np.r_[True, sec[order][1:] != sec[order][:-1]]]
    s_lo = [rlo[first]]
    s_hi = [rhi[first]]
    for f in fractions:
        s_lo.append(f * rlo[first])
        s_hi.append(f * rlo[first])
    n = len(fractions) + 1
    return RaySamples(np.concatenate(s_lo), np.concatenate(s_hi), np.tile(plo[first], n), np.tile(phi[first], n))


def _world_boxes(samples: RaySamples, j: np.ndarray, x0, y0, x1, y1, trig):
    """World bounding boxes of samples ``j`` seen from the pose boxes (arrays of one shape); ``trig``: the
    (cos_min, cos_max, sin_min, sin_max) of their angle intervals."""
    cmin, cmax, smin, smax = trig
    sl, sh = samples.s_lo[j], samples.s_hi[j]
    return (x0 + np.minimum(sl * cmin, sh * cmin) - COORD_SLACK, y0 + np.minimum(sl * smin, sh * smin) - COORD_SLACK,
            x1 + np.maximum(sl * cmax, sh * cmax) + COORD_SLACK, y1 + np.maximum(sl * smax, sh * smax) + COORD_SLACK)


def prune_boxes(raster: SolidRaster, samples: RaySamples, boxes: np.ndarray, parents: np.ndarray,
                parent_of: np.ndarray, min_hits: int, max_pairs: int = 1 << 21) -> np.ndarray:
    """(B,) True for the pose boxes (rows ``x0, y0, x1, y1, t0, t1``: anchor frame, rad) that are inconsistent
    with free space: the sensor box wholly solid, or ≥ ``min_hits`` samples wholly solid for every pose.

    ``parents`` (P, 6) are boxes containing them (``parent_of``: (B,) row of each box's parent): a sample
    whose world box seen from the parent touches no solid cell cannot be wholly solid from any of its
    children, so only the other (parent, sample) pairs are evaluated for the children."""
    bad = raster.all_solid(boxes[:, 0], boxes[:, 1], boxes[:, 2], boxes[:, 3])
    if len(samples) == 0 or len(boxes) == 0:
        return bad
    jj = np.arange(len(samples))
    # relevance per parent: the sample's world box from the parent reaches a solid cell
    rel = np.zeros((len(parents), len(samples)), dtype=bool)
    step = max(1, max_pairs // len(samples))
    for a in range(0, len(parents), step):
        P = parents[a:a + step, :, None]
        trig = cos_sin_bounds(samples.phi_lo[None, :] + P[:, 4], samples.phi_hi[None, :] + P[:, 5])
        w = _world_boxes(samples, jj[None, :], P[:, 0], P[:, 1], P[:, 2], P[:, 3], trig)
        rel[a:a + step] = raster.any_solid(*w)
    # the boxes' yaw intervals repeat (cells share their arcs): cos / sin bounds once per (interval, sample)
    tu, tinv = np.unique(boxes[:, 4:6], axis=0, return_inverse=True)
    tinv = tinv.ravel()
    table = cos_sin_bounds(samples.phi_lo[None, :] + tu[:, :1], samples.phi_hi[None, :] + tu[:, 1:])
    per_parent = rel.sum(axis=1)
    pj = np.nonzero(rel)[1]  # relevant samples, grouped by parent (row-major)
    start = np.concatenate([[0], np.cumsum(per_parent)[:-1]])
    n_pairs = per_parent[parent_of]
    hits = np.zeros(len(boxes))
    todo = np.flatnonzero((n_pairs >= min_hits) & ~bad)
    ends = np.cumsum(n_pairs[todo])
    a = 0
    while a < len(todo):  # chunks of at most max_pairs (box, sample) pairs
        base = ends[a - 1] if a else 0
        b = max(a + 1, int(np.searchsorted(ends, base + max_pairs, side="right")))
        idx = todo[a:b]
        cnt = n_pairs[idx]
        bi = np.repeat(idx, cnt)
        off = np.arange(int(cnt.sum())) - np.repeat(np.cumsum(cnt) - cnt, cnt)
        j = pj[np.repeat(start[parent_of[idx]], cnt) + off]
        u = tinv[bi]
        w = _world_boxes(samples, j, boxes[bi, 0], boxes[bi, 1], boxes[bi, 2], boxes[bi, 3],
                         tuple(t[u, j] for t in table))
        hits += np.bincount(bi, weights=raster.all_solid(*w), minlength=len(boxes))
        a = b
    return bad | (hits >= min_hits)
