"""Likelihood-field laser model of a 2D map (Thrun, Burgard & Fox 2005, §6.4), shared by the particle filters.

The model scores a beam end point by its distance ``d`` to the nearest obstacle of the map:
``p = z_hit · N(d; 0, σ_hit²) + z_rand / z_max`` (Table 6.3, likelihood_field_range_finder_model; beams
without a return are skipped), and a scan by the product over its beams, so a pose's log-likelihood is the
sum of ``log p`` over the beams transformed by that pose.

Distances come from a precomputed field. For a building map (a city: too large for one grid) the field is
**tiled**: the plane is cut into square tiles of ``tile_cells × tile_cells`` cells of ``resolution_m``; a tile
is built the first time a query needs it from the facades within ``max_distance_m`` of it — distances are
clamped at ``max_distance_m``, so nothing farther can matter — and kept in a least-recently-used cache. The
tiles a query touches are laid out in one contiguous mosaic so that a lookup is one vectorised gather.

Each tile is rasterised on a grid twice as fine as its cells (the segments sampled every h/8 and the fine
cells they fall in marked), ``scipy.ndimage.distance_transform_edt`` run on it, and the value at each coarse
cell centre (which is a fine cell centre) kept: the stored distance differs from the exact distance of the
cell centre to the nearest segment by at most √2·h/4 + h/16 ≈ 0.42 h, below half a cell. A query point takes
the value of the cell it falls in (nearest-cell lookup: another ≤ √2·h/2 of position error).

A field can also be made from an occupancy grid (indoor maps, :meth:`LikelihoodField.from_occupancy`) or
from any precomputed distance grid; those are a single fixed tile.

Coordinates: the field works in whatever frame its segments are given in. The filters use a *local* frame
(map coordinates minus an origin near the start) so that UTM coordinates of ~5e6 m never enter the
trigonometry; :meth:`LikelihoodField.from_map` takes that origin.
"""

from __future__ import annotations

import logging
import math
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numba import njit, prange
from scipy import ndimage

from ..config.methods import LikelihoodConfig

log = logging.getLogger(__name__)

#: (xmin, ymin, xmax, ymax) → ((K, 2) segment starts, (K, 2) segment ends), in the field's frame (m)
SegmentSource = Callable[[float, float, float, float], tuple[np.ndarray, np.ndarray]]


@dataclass(frozen=True)
class LikelihoodParams:
    """Parameters of the likelihood-field model.

    ``resolution_m``: cell size h. ``sigma_hit_m``: σ_hit. ``z_hit``, ``z_rand``: mixture weights.
    ``max_distance_m``: distances are clamped here. ``z_max_m``: the range limit of the beams, the support of
    the uniform random-measurement density.
    """

    resolution_m: float
    sigma_hit_m: float
    z_hit: float
    z_rand: float
    max_distance_m: float
    z_max_m: float

    @classmethod
    def from_config(cls, cfg: LikelihoodConfig) -> LikelihoodParams:
        return cls(
            resolution_m=cfg.resolution_m,
            sigma_hit_m=cfg.sigma_hit_m,
            z_hit=cfg.z_hit,
            z_rand=cfg.z_rand,
            max_distance_m=cfg.max_distance_m,
            z_max_m=cfg.max_range_m,
        )

    def log_prob_of_distance(self, d: np.ndarray) -> np.ndarray:
        """(…) log of ``z_hit·N(d; 0, σ_hit²) + z_rand/z_max`` for distances ``d`` (m)."""
        d = np.asarray(d, dtype=float)
        s = self.sigma_hit_m
        with np.errstate(divide="ignore"):
            log_hit = np.log(self.z_hit) - 0.5 * (d / s) ** 2 - math.log(s * math.sqrt(2 * math.pi))
            log_rand = np.log(self.z_rand / self.z_max_m)
        return np.logaddexp(log_hit, log_rand)


def segments_from_map(bmap, origin: np.ndarray) -> SegmentSource:
    """A :data:`SegmentSource` over a :class:`~hybridloc_cli.types.BuildingMap`'s facades, shifted by
    ``origin`` ((2,) map-frame metres) into the local frame."""
    ox, oy = float(origin[0]), float(origin[1])
    a1_all = bmap.facades.a1 - (ox, oy)
    a2_all = bmap.facades.a2 - (ox, oy)

    def source(xmin: float, ymin: float, xmax: float, ymax: float) -> tuple[np.ndarray, np.ndarray]:
        idx = bmap.facades_near(xmin + ox, ymin + oy, xmax + ox, ymax + oy)
        return a1_all[idx], a2_all[idx]

    return source


def distance_grid(
    a1: np.ndarray,
    a2: np.ndarray,
    x0: float,
    y0: float,
    nx: int,
    ny: int,
    resolution_m: float,
    max_distance_m: float,
) -> np.ndarray:
    """Distances of cell centres to the nearest of a set of segments, by a supersampled EDT.

    Parameters
    ----------
    a1, a2
        (K, 2) segment endpoints (m), in the frame of the grid.
    x0, y0
        Lower-left corner of cell (0, 0) (m); cell (row i, column j) has its centre at
        (x0 + (j + ½)h, y0 + (i + ½)h).
    nx, ny
        Columns and rows.
    resolution_m
        Cell size h (m).
    max_distance_m
        Distances are clamped here; segments farther than this from the grid are irrelevant.

    Returns
    -------
    numpy.ndarray
        (ny, nx) float32 distances (m), within 0.42 h of the exact ones (see the module docstring).
    """
    h = float(resolution_m)
    f = h / 2.0  # fine spacing; coarse centre j is fine centre 2j + 1 (+ pad)
    pad = int(math.ceil((max_distance_m + h) / f))
    fx, fy = 2 * nx + 1 + 2 * pad, 2 * ny + 1 + 2 * pad
    a1 = np.asarray(a1, dtype=float).reshape(-1, 2)
    a2 = np.asarray(a2, dtype=float).reshape(-1, 2)
    if len(a1) == 0:
        return np.full((ny, nx), max_distance_m, dtype=np.float32)
    lengths = np.linalg.norm(a2 - a1, axis=1)
    counts = np.ceil(lengths / (h / 8.0)).astype(np.int64) + 1
    seg = np.repeat(np.arange(len(a1)), counts)
    starts = np.cumsum(counts) - counts
    t = (np.arange(counts.sum()) - starts[seg]) / np.maximum(counts[seg] - 1, 1)
    pts = a1[seg] + t[:, None] * (a2 - a1)[seg]
    kx = np.rint((pts[:, 0] - x0) / f).astype(np.int64) + pad
    ky = np.rint((pts[:, 1] - y0) / f).astype(np.int64) + pad
    inside = (kx >= 0) & (kx < fx) & (ky >= 0) & (ky < fy)
    if not inside.any():
        return np.full((ny, nx), max_distance_m, dtype=np.float32)
    free = np.ones((fy, fx), dtype=bool)
    free[ky[inside], kx[inside]] = False
    d = ndimage.distance_transform_edt(free, sampling=f)
    coarse = d[pad + 1 : pad + 1 + 2 * ny : 2, pad + 1 : pad + 1 + 2 * nx : 2]
    return np.minimum(coarse, max_distance_m).astype(np.float32)


class LikelihoodField:
    """Distance and log-likelihood lookups over a 2D map, tiled and built lazily.

    Parameters
    ----------
    params
        The model parameters.
    source
        Where a tile's segments come from (:func:`segments_from_map`, or a fixed set via
        :meth:`from_segments`); None for a fixed grid (:meth:`from_distance_grid`).
    tile_cells
        Tile side in cells.
    max_tiles
        Tiles kept in memory; also bounds the mosaic a query can need.

    Notes
    -----
    Every query point outside the region the field covers counts as ``max_distance_m`` from the map.
    """

    def __init__(
        self,
        params: LikelihoodParams,
        source: SegmentSource | None,
        *,
        tile_cells: int = 128,
        max_tiles: int = 256,
    ) -> None:
        self.params = params
        self._source = source
        self.tile_cells = int(tile_cells)
        self.max_tiles = int(max_tiles)
        self._tiles: OrderedDict[tuple[int, int], tuple[np.ndarray, np.ndarray]] = OrderedDict()
        self.tiles_built = 0
        # mosaic: distance and log-likelihood tables, lower-left corner, tile range (i0, j0, i1, j1) inclusive
        self._dist = np.zeros((0, 0), dtype=np.float32)
        self._logp = np.zeros((0, 0), dtype=np.float32)
        self._corner = (0.0, 0.0)
        self._range: tuple[int, int, int, int] | None = None
        self._logp_far = float(params.log_prob_of_distance(params.max_distance_m))

    # ---- construction ----------------------------------------------------------------------------------
    @classmethod
    def from_map(cls, bmap, params: LikelihoodParams, origin: np.ndarray, **kw) -> LikelihoodField:
        """Field of a building map's facades in the local frame ``map − origin`` ((2,) m)."""
        return cls(params, segments_from_map(bmap, origin), **kw)

    @classmethod
    def from_segments(cls, a1: np.ndarray, a2: np.ndarray, params: LikelihoodParams, **kw) -> LikelihoodField:
        """Field of a fixed set of segments ((K, 2) endpoints, m)."""
        a1 = np.asarray(a1, dtype=float).reshape(-1, 2)
        a2 = np.asarray(a2, dtype=float).reshape(-1, 2)
        lo = np.minimum(a1, a2)
        hi = np.maximum(a1, a2)

        def source(xmin, ymin, xmax, ymax):
            m = (hi[:, 0] >= xmin) & (lo[:, 0] <= xmax) & (hi[:, 1] >= ymin) & (lo[:, 1] <= ymax)
            return a1[m], a2[m]

        return cls(params, source, **kw)

    @classmethod
    def from_distance_grid(
        cls, dist: np.ndarray, corner: tuple[float, float], params: LikelihoodParams
    ) -> LikelihoodField:
        """A fixed field from a precomputed (ny, nx) distance grid (m) whose cell (0, 0) has its lower-left
        corner at ``corner`` (m) and cells of ``params.resolution_m``; row index grows with y."""
        self = cls(params, None)
        d = np.minimum(np.asarray(dist, dtype=np.float32), np.float32(params.max_distance_m))
        self._dist = d
        self._logp = params.log_prob_of_distance(d).astype(np.float32)
        self._corner = (float(corner[0]), float(corner[1]))
        self._range = None
        return self

    @classmethod
    def from_occupancy(
        cls, occupied: np.ndarray, corner: tuple[float, float], params: LikelihoodParams
    ) -> LikelihoodField:
        """A fixed field of an occupancy grid (nav2_amcl's map likelihood field).

        Parameters
        ----------
        occupied
            (ny, nx) bool, True where a cell is an obstacle; row 0 is the lowest y (flip a PGM image first).
        corner
            Lower-left corner of cell (0, 0) in the map frame (m) (ROS map_server ``origin``).
        params
            Model parameters; ``params.resolution_m`` must be the grid's resolution.
        """
        occ = np.asarray(occupied, dtype=bool)
        if occ.any():
            d = ndimage.distance_transform_edt(~occ, sampling=params.resolution_m)
        else:
            d = np.full(occ.shape, params.max_distance_m)
        return cls.from_distance_grid(d, corner, params)

    # ---- tiles and mosaic -------------------------------------------------------------------------------
    @property
    def tile_size_m(self) -> float:
        return self.tile_cells * self.params.resolution_m

    def _tile(self, i: int, j: int) -> tuple[np.ndarray, np.ndarray]:
        """(distance, log-likelihood) tables of tile (i, j), from the cache or built now."""
        key = (i, j)
        t = self._tiles.get(key)
        if t is not None:
            self._tiles.move_to_end(key)
            return t
        p = self.params
        size = self.tile_size_m
        x0, y0 = i * size, j * size
        r = p.max_distance_m + 2 * p.resolution_m
        a1, a2 = self._source(x0 - r, y0 - r, x0 + size + r, y0 + size + r)
        d = distance_grid(a1, a2, x0, y0, self.tile_cells, self.tile_cells, p.resolution_m, p.max_distance_m)
        t = (d, p.log_prob_of_distance(d).astype(np.float32))
        self._tiles[key] = t
        self.tiles_built += 1
        while len(self._tiles) > self.max_tiles:
            self._tiles.popitem(last=False)
        return t

    def ensure(self, xmin: float, ymin: float, xmax: float, ymax: float) -> None:
        """Make the mosaic cover the box (m, field frame); builds missing tiles. A fixed field ignores it.

        The mosaic grows by one tile beyond what is asked so that a slowly moving query region does not
        re-assemble it every frame. It never exceeds ``max_tiles`` tiles: a larger box is cut to the part
        around its centre (points outside count as far from the map).
        """
        if self._source is None:
            return
        size = self.tile_size_m
        need = (
            math.floor(xmin / size),
            math.floor(ymin / size),
            math.floor(xmax / size),
            math.floor(ymax / size),
        )
        cur = self._range
        if (
            cur is not None
            and cur[0] <= need[0]
            and cur[1] <= need[1]
            and need[2] <= cur[2]
            and need[3] <= cur[3]
        ):
            return
        i0, j0, i1, j1 = need[0] - 1, need[1] - 1, need[2] + 1, need[3] + 1
        side = max(2, int(math.isqrt(self.max_tiles)))
        if i1 - i0 + 1 > side or j1 - j0 + 1 > side:
            ci, cj = (i0 + i1) // 2, (j0 + j1) // 2
            if i1 - i0 + 1 > side:
                i0, i1 = ci - side // 2, ci - side // 2 + side - 1
            if j1 - j0 + 1 > side:
                j0, j1 = cj - side // 2, cj - side // 2 + side - 1
            log.debug("likelihood field: query box needs > %d tiles; cut around its centre", side * side)
        tc = self.tile_cells
        dist = np.empty(((j1 - j0 + 1) * tc, (i1 - i0 + 1) * tc), dtype=np.float32)
        logp = np.empty_like(dist)
        for j in range(j0, j1 + 1):
            for i in range(i0, i1 + 1):
                rows = slice((j - j0) * tc, (j - j0 + 1) * tc)
                cols = slice((i - i0) * tc, (i - i0 + 1) * tc)
                dist[rows, cols], logp[rows, cols] = self._tile(i, j)
        self._dist = dist
        self._logp = logp
        self._corner = (i0 * size, j0 * size)
        self._range = (i0, j0, i1, j1)

    def _cells(self, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        h = self.params.resolution_m
        col = np.floor((pts[..., 0] - self._corner[0]) / h).astype(np.int64)
        row = np.floor((pts[..., 1] - self._corner[1]) / h).astype(np.int64)
        ny, nx = self._dist.shape
        ok = (col >= 0) & (col < nx) & (row >= 0) & (row < ny)
        flat = np.where(ok, row * nx + col, 0)
        return flat, ok

    def _bbox_ensure(self, pts: np.ndarray) -> None:
        """Cover the points' bounding box; when it is larger than the mosaic may be, cover the part around
        the points' median (a few far-off points must not move the field away from the others)."""
        if self._source is None or pts.size == 0:
            return
        x, y = pts[..., 0].ravel(), pts[..., 1].ravel()
        lo = np.array([x.min(), y.min()])
        hi = np.array([x.max(), y.max()])
        half = 0.5 * (max(2, math.isqrt(self.max_tiles)) - 2) * self.tile_size_m
        if np.any(hi - lo > 2 * half):
            c = np.array([np.median(x), np.median(y)])
            lo, hi = np.maximum(lo, c - half), np.minimum(hi, c + half)
        self.ensure(float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1]))

    # ---- queries ----------------------------------------------------------------------------------------
    def distance(self, points: np.ndarray) -> np.ndarray:
        """Clamped distance (m) to the nearest map segment of the cell each point falls in.

        Parameters
        ----------
        points
            (…, 2) points in the field's frame (m).

        Returns
        -------
        numpy.ndarray
            (…) float distances, ``max_distance_m`` outside the field.
        """
        pts = np.asarray(points, dtype=float)
        self._bbox_ensure(pts)
        flat, ok = self._cells(pts)
        if self._dist.size == 0:
            return np.full(pts.shape[:-1], self.params.max_distance_m)
        return np.where(ok, self._dist.ravel()[flat], self.params.max_distance_m).astype(float)

    @property
    def logp_far(self) -> float:
        """log p of a point beyond ``max_distance_m`` from every facade (what :meth:`log_prob` gives off the field)."""
        return self._logp_far

    def log_prob(self, points: np.ndarray) -> np.ndarray:
        """(…) ``log(z_hit·N(d; σ_hit) + z_rand/z_max)`` of beam end points (…, 2) in the field's frame."""
        pts = np.asarray(points, dtype=float)
        self._bbox_ensure(pts)
        if self._logp.size == 0:
            return np.full(pts.shape[:-1], self._logp_far)
        flat, ok = self._cells(pts)
        return np.where(ok, self._logp.ravel()[flat], self._logp_far)

    def beam_points(self, poses: np.ndarray, beams_xy: np.ndarray) -> np.ndarray:
        """(P, B, 2) end points in the field's frame of beams ``beams_xy`` (B, 2, sensor frame, m) cast
        from poses (P, 3)."""
        poses = np.asarray(poses, dtype=float)
        b = np.asarray(beams_xy, dtype=float).reshape(-1, 2)
        c, s = np.cos(poses[:, 2])[:, None], np.sin(poses[:, 2])[:, None]
        pts = np.empty((len(poses), len(b), 2))
        pts[..., 0] = poses[:, 0, None] + c * b[None, :, 0] - s * b[None, :, 1]
        pts[..., 1] = poses[:, 1, None] + s * b[None, :, 0] + c * b[None, :, 1]
        return pts

    def log_likelihood(self, poses: np.ndarray, beams_xy: np.ndarray) -> np.ndarray:
        """Log-likelihood of a scan from each pose: Σ over beams of :meth:`log_prob` of the end points.

        Parameters
        ----------
        poses
            (P, 3) sensor poses (x m, y m, yaw rad) in the field's frame.
        beams_xy
            (B, 2) beam end points in the sensor frame (m), beams without a return removed.

        Returns
        -------
        numpy.ndarray
            (P,) log-likelihoods (Thrun et al. 2005, Table 6.3, in log form).
        """
        poses = np.asarray(poses, dtype=float)
        b = np.asarray(beams_xy, dtype=float)
        if len(b) == 0:
            return np.zeros(len(poses))
        if self._source is None and self._logp.size:
            # a fixed grid (occupancy maps, precomputed fields): transform, cell and gather fused per pose in a
            # compiled loop, with the arithmetic of beam_points / _cells / log_prob — no (P, B, 2) temporaries
            return _log_likelihood_fixed(
                np.ascontiguousarray(poses.reshape(-1, 3)), np.ascontiguousarray(b.reshape(-1, 2)), self._logp,
                float(self._corner[0]), float(self._corner[1]), float(self.params.resolution_m),
                # the gather path's np.where(float32 grid, far) gives far in float32 (NEP 50)
                float(np.float32(self._logp_far)) if self._logp.dtype == np.float32 else float(self._logp_far),
            )
        return self.log_prob(self.beam_points(poses, b)).sum(axis=1, dtype=float)


@njit(cache=True, nogil=True)
def _log_likelihood_fixed(poses, b, logp, cx, cy, h, far):  # pragma: no cover - compiled
    """Σ over beams of the fixed grid's log p at each pose's beam end points (see
    :meth:`LikelihoodField.log_likelihood`; the same floor / bounds as ``_cells``, pairwise-free summation in
    beam order)."""
    n = poses.shape[0]
    ny, nx = logp.shape
    out = np.empty(n)
    for k in range(n):
        c = np.cos(poses[k, 2])
        s = np.sin(poses[k, 2])
        x0 = poses[k, 0]
        y0 = poses[k, 1]
        acc = 0.0
        for i in range(b.shape[0]):
            px = x0 + c * b[i, 0] - s * b[i, 1]
            py = y0 + s * b[i, 0] + c * b[i, 1]
            col = int(np.floor((px - cx) / h))
            row = int(np.floor((py - cy) / h))
            if col >= 0 and col < nx and row >= 0 and row < ny:
                acc += logp[row, col]
            else:
                acc += far
        out[k] = acc
    return out


class BeamModel:
    """The beam range-finder model of a 2D occupancy grid (Thrun, Burgard & Fox 2005, §6.3, Table 6.1; nav2's
    ``beam`` laser model): each beam's measured range ``z`` against the range ``z*`` ray-cast from the pose
    through the grid's wall cells,
    ``p = z_hit·N(z; z*, σ_hit²) + z_short·η·λ·e^(−λz)·[z < z*] + z_max·[z ≥ z_max_m] + z_rand/z_max_m``
    (η = 1 / (1 − e^(−λz*))). Unlike the likelihood field it knows what a particle can *see*: a beam that would
    pass through a wall is unlikely, one that ends short of it (a person, clutter) is explained by ``z_short``.
    Ray casting: an exact grid traversal (Amanatides & Woo 1987) to the first wall cell, compiled, in parallel
    over the particles.

    ``walls``: (H, W) bool, row = y; ``corner``: (x, y) of cell (0, 0)'s lower-left corner in the filter's frame.
    """

    def __init__(self, walls: np.ndarray, corner, resolution_m: float, *, sigma_hit_m: float, z_hit: float,
                 z_short: float, z_max: float, z_rand: float, lambda_short: float, max_range_m: float) -> None:
        self.walls = np.ascontiguousarray(walls, dtype=np.bool_)
        self.corner = (float(corner[0]), float(corner[1]))
        self.resolution_m = float(resolution_m)
        self.params = (float(sigma_hit_m), float(z_hit), float(z_short), float(z_max), float(z_rand),
                       float(lambda_short), float(max_range_m))

    def expected_ranges(self, poses: np.ndarray, bearings: np.ndarray) -> np.ndarray:
        """(P, B) ranges ray-cast from ``poses`` (P, 3) along ``bearings`` (B,) (sensor frame), capped at
        ``max_range_m``."""
        return _cast(np.ascontiguousarray(poses, dtype=float), np.ascontiguousarray(bearings, dtype=float),
                     self.walls, self.corner[0], self.corner[1], self.resolution_m, self.params[-1])

    def log_likelihood(self, poses: np.ndarray, beams_xy: np.ndarray) -> np.ndarray:
        """(P,) Σ over beams of log p (beam end points ``beams_xy`` (B, 2) in the sensor frame)."""
        b = np.asarray(beams_xy, dtype=float).reshape(-1, 2)
        if len(b) == 0:
            return np.zeros(len(poses))
        z = np.hypot(b[:, 0], b[:, 1])
        return _beam_log_likelihood(np.ascontiguousarray(poses, dtype=float).reshape(-1, 3), z,
                                    np.arctan2(b[:, 1], b[:, 0]), self.walls, self.corner[0], self.corner[1],
                                    self.resolution_m, *self.params)


@njit(cache=True, nogil=True, inline="always")
def _cast_one(x, y, a, walls, cx, cy, h, rmax):  # pragma: no cover - compiled
    """Distance from (x, y) along angle ``a`` to the first wall cell (its entry), ``rmax`` if none within."""
    ny, nx = walls.shape
    dx, dy = math.cos(a), math.sin(a)
    fx, fy = (x - cx) / h, (y - cy) / h
    col, row = int(math.floor(fx)), int(math.floor(fy))
    if col < 0 or col >= nx or row < 0 or row >= ny:
        return rmax
    if walls[row, col]:
        return 0.0
    step_c = 1 if dx > 0 else -1
    step_r = 1 if dy > 0 else -1
    inf = 1e300
    t_dc = abs(h / dx) if dx != 0.0 else inf
    t_dr = abs(h / dy) if dy != 0.0 else inf
    t_c = ((col + 1 - fx) if dx > 0 else (fx - col)) * h / abs(dx) if dx != 0.0 else inf
    t_r = ((row + 1 - fy) if dy > 0 else (fy - row)) * h / abs(dy) if dy != 0.0 else inf
    while True:
        if t_c < t_r:
            t = t_c
            col += step_c
            t_c += t_dc
        else:
            t = t_r
            row += step_r
            t_r += t_dr
        if t >= rmax or col < 0 or col >= nx or row < 0 or row >= ny:
            return rmax
        if walls[row, col]:
            return t


@njit(cache=True, parallel=True)
def _cast(poses, bearings, walls, cx, cy, h, rmax):  # pragma: no cover - compiled
    out = np.empty((poses.shape[0], bearings.shape[0]))
    for k in prange(poses.shape[0]):
        for i in range(bearings.shape[0]):
            out[k, i] = _cast_one(poses[k, 0], poses[k, 1], poses[k, 2] + bearings[i], walls, cx, cy, h, rmax)
    return out


@njit(cache=True, parallel=True)
def _beam_log_likelihood(poses, z, bearings, walls, cx, cy, h, sigma, z_hit, z_short, z_max, z_rand, lam,
                         rmax):  # pragma: no cover - compiled
    n = poses.shape[0]
    out = np.empty(n)
    norm = z_hit / (sigma * math.sqrt(2.0 * math.pi))
    for k in prange(n):
        acc = 0.0
        for i in range(z.shape[0]):
            zs = _cast_one(poses[k, 0], poses[k, 1], poses[k, 2] + bearings[i], walls, cx, cy, h, rmax)
            e = (z[i] - zs) / sigma
            p = norm * math.exp(-0.5 * e * e)
            if z[i] < zs and zs > 1e-9:
                p += z_short * lam * math.exp(-lam * z[i]) / (1.0 - math.exp(-lam * zs))
            if z[i] >= rmax:
                p += z_max
            else:
                p += z_rand / rmax
            acc += math.log(p)
        out[k] = acc
    return out
