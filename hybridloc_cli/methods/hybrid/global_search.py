"""The ``hybrid-global`` method: every pose set consistent with the measurements inside a wide prior.

When the prior is tens of metres wide and the heading unknown, one run of the interval pipeline over the
whole prior box is useless: every facade in range becomes a candidate for every cluster and the association
the pipeline's soundness rests on ("the lines are associated with the right facades") fails. This method
keeps the pipeline in the regime it was built and tuned for (a ±5 m / ±10° prior) by tiling the prior and
testing the tiles, SIVIA style (a box is dropped only on a proof that it holds no consistent pose):

1. **Cells** (first frame, or after every set died): the prior box is tiled with square cells of side
   ``hybrid_global.cell_m`` and the prior's yaw arc (up to the full circle) with arcs of ``cell_deg``; the
   cells cover the prior exactly (shared edges, arcs overlapping by the rounding slack).
2. **Free space and long walls** (:func:`carve`): each piece is cut into sub-boxes; those that put the sensor
   or the scan's rays inside a solid building (:mod:`.free_space`), or that leave a long straight run of
   returns without a published facade (:mod:`.completeness`), are removed; the rest is regrouped into pieces.
3. **Test and contract** every piece with the interval pipeline, :meth:`HybridPipeline.feasible_set` with the
   piece as ``init`` and the frame's boxes computed once: an empty result proves that no pose of the piece is
   consistent with the measurements, a non-empty one replaces the piece by its contraction, and a piece
   without any matched line stays as it is (re-tested every ``retest_every`` frames).
4. **Carry** the pieces to the next frame with the bounded odometry (:func:`geometry.se2.propagate_set`, the
   propagation of ``hybrid-track``), ∩ the next prior; pieces that grew beyond ``split_factor`` × a cell are
   bisected (widest side or the arc), pieces that fall into the same cell-sized bin are merged into their
   convex hull × arc hull when that still fits a cell. Both cover at least the same poses.
5. **Components**: pieces that touch (positions within 1 µm and arcs intersecting) are connected; each
   connected group becomes one component, its convex hull × the hull of its arcs (a single POLYGON in
   sets.csv); components whose hulls still overlap are merged until they are disjoint.
6. **Estimate**: every measured piece gets the bounded Levenberg–Marquardt of ``hybrid`` inside its set and an
   evidence at that fit (``hybrid_global.evidence``: by default the likelihood field of the published facades
   over the frame's whole projected scan, :meth:`HybridGlobalLocalizer.field_evidence`; or Σ over its matched
   facades of log(1 + the points on that facade)); a piece scores ``score_decay`` × its previous score + its
   evidence, a component its best piece; the estimate is the best component's best piece's fit (its centre,
   or the odometry prediction, when none of it was measured). The scores only rank: the sets do not depend
   on them.

Why it is sound: the cells cover the prior, so the truth is in one of them; the two extra tests remove only
sub-boxes that contradict their stated assumptions (docs/interval.md); the pipeline run on a piece keeps the
truth under the single-frame method's assumptions (bounds hold, associations right); splitting, merging and
hulls only enlarge the covered set; the propagation encloses every motion within the odometry bounds. So
whenever those assumptions hold at every frame, the truth is in one of the pieces, hence in one component.
If every piece dies, an assumption failed: the method re-initialises from the prior's cells in the same frame
(column ``reinit`` = 1).

Cost: the first frame has ⌈2R / cell⌉² × ⌈yaw width / cell_deg⌉ cells, proportional to the prior's area; the
cheap tests of step 2 run on all of them, the pipeline only on what survives (measured in docs/interval.md).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np
import shapely
from scipy import sparse
from shapely.geometry import Polygon

from ...geometry.angles import ANGLE_SLACK, TWO_PI, Arc, arc_hull, intersect, wrap_pi
from ...geometry.polygon import (
    HalfPlanes,
    box_vertices,
    clip_halfplanes,
    convex_hull,
    halfplanes_of_polygon,
    polygon_centroid,
)
from ...geometry.se2 import OdometryBounds, compose, propagate_set
from ...types import Estimate, Frame, PoseSet, Prior
from ..base import MethodContext
from ..likelihood import LikelihoodField, LikelihoodParams
from ..mcl import scan_beams
from ..prior import prior_estimate
from .bounded_lm import bounded_lm
from .completeness import strong_lines, unexplained
from .free_space import RaySamples, SolidRaster, prune_boxes, ray_samples
from .localizer import STAGES, FeasibleSet, _IntervalMethod, _lm_options, pipeline_variant
from .track import WindowEstimator

GLOBAL_STAGES = ("propagate", "boxes", "free_space", *STAGES[1:-1], "evidence", "components", "optimize")
#: positions closer than this (m) count as touching when pieces are connected into components
TOUCH_M = 1e-6
#: a point within this distance of its facade line at the fitted pose counts for the piece's evidence (m)
INLIER_M = 0.3


@dataclass
class Piece:
    """One box-like part of the hypothesis set, in the method's anchor frame (map frame minus ``anchor``)."""

    poly: np.ndarray  # (V, 2) convex, counter-clockwise
    arc: Arc
    score: float = 0.0
    measured: bool = False  # contracted by a measurement at some frame
    wait: int = 0  # frames until the pipeline tests it again (pieces without matched lines are tested in turn)
    fs: FeasibleSet | None = field(default=None, repr=False)  # this frame's pipeline result when ``ok``
    fit: tuple | None = None  # this frame's bounded LM in the piece: (x, y, yaw) anchor frame, iterations, cost

    def extent(self) -> np.ndarray:
        return self.poly.max(axis=0) - self.poly.min(axis=0)


def prior_box(prior: Prior, anchor: np.ndarray) -> tuple[float, float, float, float]:
    """The prior's Φ_init in the anchor frame, widened by one ulp (rounding of the shift)."""
    r = float(np.nextafter(prior.pos_radius_m, np.inf))
    cx, cy = prior.x - anchor[0], prior.y - anchor[1]
    return (float(np.nextafter(cx - r, -np.inf)), float(np.nextafter(cy - r, -np.inf)),
            float(np.nextafter(cx + r, np.inf)), float(np.nextafter(cy + r, np.inf)))


def prior_arc(prior: Prior) -> Arc:
    """The prior's yaw arc (full circle for a yaw radius ≥ π)."""
    if prior.yaw_radius_rad >= np.pi:
        return Arc(-np.pi, TWO_PI)
    return Arc.around(prior.yaw, prior.yaw_radius_rad)


def prior_cells(prior: Prior, anchor: np.ndarray, cell_m: float, cell_rad: float) -> list[Piece]:
    """Cells tiling the prior box × its yaw arc: ⌈2R / cell_m⌉² squares (shared edges: their union is the box)
    times ⌈width / cell_rad⌉ arcs (each widened by the angle slack at both ends, so they overlap)."""
    x0, y0, x1, y1 = prior_box(prior, anchor)
    n = max(1, math.ceil((x1 - x0) / cell_m - 1e-9))
    ex = np.linspace(x0, x1, n + 1)
    ey = np.linspace(y0, y1, n + 1)
    ex[-1], ey[-1] = x1, y1
    arc0 = prior_arc(prior)
    width = min(arc0.width, TWO_PI)
    m = max(1, math.ceil(width / cell_rad - 1e-9))
    w = width / m
    arcs = [Arc(arc0.lo + j * w - ANGLE_SLACK, w + 2 * ANGLE_SLACK) for j in range(m)] if m > 1 else [arc0]
    cells = []
    for i in range(n):
        for j in range(n):
            poly = box_vertices(ex[i], ey[j], ex[i + 1], ey[j + 1])
            cells.extend(Piece(poly, a) for a in arcs)
    return cells



def split_piece(piece: Piece, max_side: float, max_width: float) -> list[Piece]:
    """Bisect a piece (the polygon across its wider bounding-box side at the middle, or the arc in two halves
    overlapping by the slack) until every part fits ``max_side`` × ``max_width``. The parts cover the piece:
    each half-plane clip is widened by the polygon module's slack."""
    out, stack = [], [piece]
    while stack:
        p = stack.pop()
        lo, hi = p.poly.min(axis=0), p.poly.max(axis=0)
        ext = hi - lo
        if ext.max() > max_side:
            ax = int(np.argmax(ext))
            mid = 0.5 * (lo[ax] + hi[ax])
            nrm = np.zeros((1, 2))
            nrm[0, ax] = 1.0
            for sign in (1.0, -1.0):
                part = clip_halfplanes(p.poly, HalfPlanes(sign * nrm, np.array([sign * mid])))
                if len(part):
                    stack.append(replace(p, poly=part, fs=None))
        elif min(p.arc.width, TWO_PI) > max_width:
            h = 0.5 * min(p.arc.width, TWO_PI)
            stack.append(replace(p, arc=Arc(p.arc.lo - ANGLE_SLACK, h + 2 * ANGLE_SLACK), fs=None))
            stack.append(replace(p, arc=Arc(p.arc.lo + h - ANGLE_SLACK, h + 2 * ANGLE_SLACK), fs=None))
        else:
            out.append(p)
    return out


def merge_pieces(pieces: list[Piece], cell_m: float, cell_rad: float, max_side: float, max_width: float
                 ) -> list[Piece]:
    """Merge the pieces whose bounding-box centre and arc middle fall into the same cell-sized bin into their
    convex hull × arc hull when that fits ``max_side`` × ``max_width`` (a superset of the group: sound)."""
    if len(pieces) < 2:
        return pieces
    lo = np.array([p.poly.min(axis=0) for p in pieces])
    hi = np.array([p.poly.max(axis=0) for p in pieces])
    c = 0.5 * (lo + hi)
    mids = np.array([np.mod(p.arc.lo + 0.5 * min(p.arc.width, TWO_PI), TWO_PI) for p in pieces])
    keys = np.stack([np.floor(c[:, 0] / cell_m), np.floor(c[:, 1] / cell_m), np.floor(mids / cell_rad)], axis=1)
    _, group = np.unique(keys, axis=0, return_inverse=True)
    group = group.ravel()
    out: list[Piece] = []
    for g in np.unique(group):
        idx = np.flatnonzero(group == g)
        if len(idx) == 1:
            out.append(pieces[idx[0]])
            continue
        glo, ghi = lo[idx].min(axis=0), hi[idx].max(axis=0)
        arc = arc_hull([pieces[i].arc for i in idx])
        if np.max(ghi - glo) <= max_side and min(arc.width, TWO_PI) <= max_width:
            poly = convex_hull(np.concatenate([pieces[i].poly for i in idx]))
            out.append(Piece(poly, arc, max(pieces[i].score for i in idx), any(pieces[i].measured for i in idx),
                             min(pieces[i].wait for i in idx)))
        else:
            out.extend(pieces[i] for i in idx)
    return out


def carve(pieces: list[Piece], raster: SolidRaster | None, samples: RaySamples | None, sub_m: float, sub_rad: float,
          min_hits: int, walls: Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray] | None = None,
          sensor: SolidRaster | None = None) -> list[Piece]:
    """The free-space test (SIVIA's "outside" test at one level): each piece's bounding box × arc is cut into
    sub-boxes of at most ``sub_m`` × ``sub_rad``; sub-boxes outside the polygon or inconsistent with free space
    (:func:`free_space.prune_boxes`) are removed; every connected group of the rest becomes a piece (the
    polygon clipped to the group's bounding box × the group's arc), so the pieces cover every pose of the
    input that the test could not exclude. ``walls(boxes, parents, parent_of)``: a further test giving True
    for the sub-boxes to remove (the long-wall test, :func:`completeness.unexplained`). ``sensor``: a raster
    the sensor cannot be wholly inside (an occupancy grid's space beyond reach of its free cells,
    :meth:`SolidRaster.from_grid`); sub-boxes wholly in it are removed before the other tests."""
    from scipy import ndimage

    grids, parts, parents, parent_of = [], [], [], []
    for k, p in enumerate(pieces):
        lo, hi = p.poly.min(axis=0), p.poly.max(axis=0)
        nx = max(1, math.ceil((hi[0] - lo[0]) / sub_m - 1e-9))
        ny = max(1, math.ceil((hi[1] - lo[1]) / sub_m - 1e-9))
        width = min(p.arc.width, TWO_PI)
        nt = max(1, math.ceil(width / sub_rad - 1e-9))
        ex, ey = np.linspace(lo[0], hi[0], nx + 1), np.linspace(lo[1], hi[1], ny + 1)
        ex[-1], ey[-1] = hi[0], hi[1]
        et = p.arc.lo + width * np.arange(nt + 1) / nt
        I, J, K = np.meshgrid(np.arange(nx), np.arange(ny), np.arange(nt), indexing="ij")
        grids.append((p, ex, ey, et, (nx, ny, nt)))
        parts.append(np.stack([ex[I.ravel()], ey[J.ravel()], ex[I.ravel() + 1], ey[J.ravel() + 1],
                               et[K.ravel()] - ANGLE_SLACK, et[K.ravel() + 1] + ANGLE_SLACK], axis=1))
        parents.append([lo[0], lo[1], hi[0], hi[1], et[0] - ANGLE_SLACK, et[-1] + ANGLE_SLACK])
        parent_of.append(np.full(len(parts[-1]), k))
    if not parts:
        return []
    allb = np.concatenate(parts)
    parents_a, parent_of_a = np.array(parents), np.concatenate(parent_of)
    bad = np.zeros(len(allb), dtype=bool)
    if sensor is not None:
        bad = sensor.all_solid(allb[:, 0], allb[:, 1], allb[:, 2], allb[:, 3])

    def test_rest(test):  # ``test(boxes, parents, parent_of)`` on the boxes not yet removed
        keep = np.flatnonzero(~bad)
        if len(keep):
            used = np.unique(parent_of_a[keep])
            remap = np.full(len(parents_a), -1)
            remap[used] = np.arange(len(used))
            bad[keep] |= test(allb[keep], parents_a[used], remap[parent_of_a[keep]])

    if raster is not None:
        test_rest(lambda bx, par, par_of: prune_boxes(raster, samples, bx, par, par_of, min_hits))
    if walls is not None:
        test_rest(walls)
    out: list[Piece] = []
    start = 0
    for (p, ex, ey, et, shape), part in zip(grids, parts, strict=True):
        n = len(part)
        keep = ~bad[start:start + n]
        start += n
        # sub-boxes that miss the polygon: some edge's half-plane excludes the whole box
        hp = halfplanes_of_polygon(p.poly)
        nrm = hp.normals
        bx = np.where(nrm[None, :, 0] > 0, part[:, None, 0], part[:, None, 2])
        by = np.where(nrm[None, :, 1] > 0, part[:, None, 1], part[:, None, 3])
        low = bx * nrm[None, :, 0] + by * nrm[None, :, 1]  # min of n·q over the box
        keep &= ~np.any(low > hp.offsets[None, :] + 1e-9 * (1.0 + np.abs(hp.offsets[None, :])), axis=1)
        if keep.all():
            out.append(p)
            continue
        if not keep.any():
            continue
        labels, count = ndimage.label(keep.reshape(shape), structure=np.ones((3, 3, 3), dtype=bool))
        for g in range(1, count + 1):
            ii, jj, kk = np.nonzero(labels == g)
            box = HalfPlanes.from_box(ex[ii.min()], ey[jj.min()], ex[ii.max() + 1], ey[jj.max() + 1])
            poly = clip_halfplanes(p.poly, box)
            if not len(poly):
                continue
            t_lo, t_hi = et[kk.min()], et[kk.max() + 1]
            arc = p.arc if (kk.min() == 0 and kk.max() == shape[2] - 1) else Arc(
                t_lo - ANGLE_SLACK, t_hi - t_lo + 2 * ANGLE_SLACK)
            out.append(Piece(poly, arc, p.score, p.measured, p.wait))
    return out


def _arcs_meet(lo_a: np.ndarray, w_a: np.ndarray, lo_b: np.ndarray, w_b: np.ndarray) -> np.ndarray:
    """Whether arcs a and b (elementwise) intersect, within twice the slack."""
    wa, wb = np.minimum(w_a, TWO_PI), np.minimum(w_b, TWO_PI)
    d = np.mod(lo_b - lo_a, TWO_PI)  # start of b seen from the start of a
    tol = 4 * ANGLE_SLACK
    return (d <= wa + tol) | (TWO_PI - d <= wb + tol) | (wa >= TWO_PI - tol) | (wb >= TWO_PI - tol)


def _overlap_graph(polys: list[np.ndarray], lo: np.ndarray, width: np.ndarray) -> sparse.csr_matrix:
    """(N, N) sparse adjacency: positions within :data:`TOUCH_M` of each other (an STR tree's query) and arcs
    intersecting."""
    n = len(polys)
    geoms = np.array([Polygon(p) for p in polys], dtype=object)
    i, j = shapely.STRtree(geoms).query(geoms, predicate="dwithin", distance=TOUCH_M)
    keep = (i < j) & _arcs_meet(lo[i], width[i], lo[j], width[j])
    i, j = i[keep], j[keep]
    return sparse.csr_matrix((np.ones(2 * len(i)), (np.r_[i, j], np.r_[j, i])), shape=(n, n))


@dataclass(frozen=True)
class Component:
    """A connected group of pieces: the convex hull of their polygons × the hull of their arcs."""

    members: tuple[int, ...]
    poly: np.ndarray
    arc: Arc
    score: float


def components_of(pieces: list[Piece]) -> list[Component]:
    """Disjoint components: connected groups of overlapping pieces, hulled, merged until the hulls are
    disjoint. Sorted by score, best first."""
    if not pieces:
        return []
    groups = [[i] for i in range(len(pieces))]
    polys = [p.poly for p in pieces]
    arcs = [p.arc for p in pieces]
    while True:
        lo = np.array([a.lo for a in arcs])
        width = np.array([a.width for a in arcs])
        n_comp, label = sparse.csgraph.connected_components(_overlap_graph(polys, lo, width), directed=False)
        if n_comp == len(groups):
            break
        new_groups, new_polys, new_arcs = [], [], []
        for c in range(n_comp):
            idx = np.flatnonzero(label == c)
            new_groups.append(sorted(m for k in idx for m in groups[k]))
            new_polys.append(polys[idx[0]] if len(idx) == 1 else convex_hull(np.concatenate([polys[k] for k in idx])))
            new_arcs.append(arcs[idx[0]] if len(idx) == 1 else arc_hull([arcs[k] for k in idx]))
        groups, polys, arcs = new_groups, new_polys, new_arcs
    comps = [Component(tuple(g), polys[k], arcs[k], max(pieces[i].score for i in g)) for k, g in enumerate(groups)]
    return sorted(comps, key=lambda c: (-c.score, len(c.members)))


class HybridGlobalLocalizer(_IntervalMethod):
    """Global localization: every pose set consistent with the measurements in a wide prior, as disjoint
    components (``sets.csv``), pruned over time with the bounded odometry."""

    name = "hybrid-global"

    @classmethod
    def _hybrid_config(cls, ctx):
        g = ctx.config.hybrid_global
        return pipeline_variant(ctx.config.hybrid, g.orientation_splits, g.refine_angle_cell_deg,
                                prune_alternatives=g.prune_alternatives, crossing_lines=g.crossing_lines,
                                suspect_arc_ratio=g.suspect_arc_ratio)
    requires = frozenset({"scan", "prior", "map"})
    stages = GLOBAL_STAGES

    @classmethod
    def applicable(cls, ctx: MethodContext) -> bool:
        """Scan and map, and either priors or an occupancy grid whose free space bounds the pose (no prior:
        the CMU Wean logs; :meth:`grid_prior`)."""
        if super().applicable(ctx):
            return True
        have = set(ctx.provides) | ({"map"} if ctx.map is not None else set())
        return ctx.occupancy is not None and cls.requires - {"prior"} <= have
    stateful = True
    writes_sets = True
    extra_columns = ("components", "pieces", "measured_pieces", "reinit", "matches", "score", "long_runs",
                     "lm_iterations", "lm_cost")

    def __init__(self, ctx: MethodContext, rng: np.random.Generator) -> None:
        super().__init__(ctx, rng)
        self.map_ = ctx.map
        self.gcfg = ctx.config.hybrid_global
        self.bounds = OdometryBounds.from_config(ctx.config.odometry)
        self.cell_rad = float(np.deg2rad(self.gcfg.cell_deg))
        self.anchor: np.ndarray | None = None
        self.pieces: list[Piece] | None = None
        self.raster: SolidRaster | None = None
        self.field: LikelihoodField | None = None  # evidence 'field': the facades' likelihood field, anchor frame
        self.estimator = WindowEstimator(ctx, self.pipeline, self.bounds, ctx.config.hybrid_track)
        self._single = False  # the previous frame ended with a single set
        self.last: np.ndarray | None = None  # the previous estimate (x, y, yaw), anchor frame
        self.predicted: np.ndarray | None = None  # the previous estimate moved by this frame's odometry
        self.sensor_raster: SolidRaster | None = None  # grid_free_space: where the sensor cannot be
        self._grid_prior: Prior | None = None

    def grid_prior(self, frame: Frame) -> Prior:
        """The prior of a frame without one (global localization on an occupancy grid, as ``amcl``'s global
        initialisation): the square around the bounding box of the grid's known-free cells (each cell whole,
        widened by √2 × the map position bound + ``solid_margin_m``, the margin of the grid free-space test),
        any yaw. Sound when the sensor is in the mapped free space within that margin — the assumption of
        ``grid_free_space``, which removes the rest of the square in the first frame."""
        grid = self.ctx.occupancy
        if grid is None:
            raise ValueError(f"frame {frame.index}: hybrid-global needs a prior, or an occupancy grid to bound the "
                             "pose without one (--map a ROS map_server YAML or a beesoft .dat)")
        if self._grid_prior is None:
            r, c = np.nonzero(grid.free)
            if not len(r):
                raise ValueError(f"{grid.source}: the occupancy grid has no free cell to bound the pose in")
            half = 0.5 * grid.resolution_m * np.sqrt(2.0)  # a cell's corners from its centre
            xy = grid.cell_to_world(r, c)
            lo, hi = xy.min(axis=0) - half - self._grid_margin(), xy.max(axis=0) + half + self._grid_margin()
            cx, cy = 0.5 * (lo + hi)
            self._grid_prior = Prior(frame.index, frame.timestamp_s, float(cx), float(cy), 0.0,
                                     float(0.5 * np.max(hi - lo)), float(np.pi))
        return replace(self._grid_prior, frame=frame.index, timestamp_s=frame.timestamp_s)

    def _grid_margin(self) -> float:
        return float(np.sqrt(2.0) * self.map_.facades.pos_bound_m + self.gcfg.solid_margin_m)

    # ------------------------------------------------------------------------------------------ pieces
    def _cells(self, prior: Prior) -> list[Piece]:
        n = math.ceil(2 * prior.pos_radius_m / self.gcfg.cell_m - 1e-9) ** 2 * math.ceil(
            min(prior_arc(prior).width, TWO_PI) / self.cell_rad - 1e-9)
        if n > self.gcfg.max_pieces:
            raise ValueError(
                f"frame {prior.frame}: a prior of radius {prior.pos_radius_m:g} m needs {n} cells of "
                f"{self.gcfg.cell_m:g} m × {self.gcfg.cell_deg:g}°, more than hybrid_global.max_pieces = "
                f"{self.gcfg.max_pieces}")
        return prior_cells(prior, self.anchor, self.gcfg.cell_m, self.cell_rad)

    def _carried(self, frame: Frame) -> list[Piece] | None:
        """The previous pieces moved by this frame's odometry under its bounds, ∩ this frame's prior; None
        without pieces or without odometry (then the method starts again from the prior's cells)."""
        if self.pieces is None or frame.odometry is None or not np.all(np.isfinite(frame.odometry.delta)):
            return None
        planes = HalfPlanes.from_box(*prior_box(frame.prior, self.anchor))
        parc = prior_arc(frame.prior)
        out = []
        for p in self.pieces:
            moved, lo, width = propagate_set(p.poly, p.arc.lo, p.arc.width, frame.odometry.delta, self.bounds)
            poly = clip_halfplanes(moved, planes)
            if not len(poly):
                continue
            for a in intersect(Arc(lo, width), parc):
                out.append(Piece(poly, a, p.score, p.measured, max(p.wait - 1, 0)))
        g = self.gcfg
        side, wmax = g.split_factor * g.cell_m, g.split_factor * self.cell_rad
        out = merge_pieces(out, g.cell_m, self.cell_rad, side, wmax)
        return [q for p in out for q in split_piece(p, side, wmax)]

    def _solid(self, prior: Prior) -> SolidRaster:
        """The solid-building raster covering the prior box and the sensor's range around it (rebuilt with a
        margin when the prior leaves it)."""
        g, h = self.gcfg, self.ctx.config.hybrid
        x0, y0, x1, y1 = prior_box(prior, self.anchor)
        reach = h.max_range_m + 5.0
        need = (x0 - reach, y0 - reach, x1 + reach, y1 + reach)
        if self.raster is None or not self.raster.covers(*need):
            m = 50.0
            ext = (need[0] - m, need[1] - m, need[2] + m, need[3] + m)
            self.raster = SolidRaster.build(self.map_, self.anchor, ext, g.solid_raster_m, g.solid_margin_m,
                                            float(h.ground_band_m[1]))
        return self.raster

    def _uses_grid(self) -> bool:
        return self.gcfg.grid_free_space and self.ctx.occupancy is not None

    def _sensor_raster(self, prior: Prior) -> SolidRaster | None:
        """grid_free_space: the raster of the space farther than the margin from the grid's free cells, over
        the prior box (rebuilt with a margin when the prior leaves it); None without a grid."""
        if not self._uses_grid():
            return None
        x0, y0, x1, y1 = prior_box(prior, self.anchor)
        if self.sensor_raster is None or not self.sensor_raster.covers(x0, y0, x1, y1):
            m = 20.0
            grid = self.ctx.occupancy
            self.sensor_raster = SolidRaster.from_grid(grid, self.anchor, (x0 - m, y0 - m, x1 + m, y1 + m),
                                                       grid.resolution_m, self._grid_margin())
        return self.sensor_raster

    def _carve(self, frame: Frame, pieces: list[Piece], boxes, st: dict[str, float]) -> list[Piece]:
        t0 = time.perf_counter()
        g = self.gcfg
        if (g.solid_buildings or g.mapped_walls or self._uses_grid()) and pieces:
            samples = ray_samples(boxes, g.ray_sectors, tuple(g.ray_fractions)) if g.solid_buildings else None
            raster = self._solid(frame.prior) if g.solid_buildings else None
            walls = None
            fac = self.map_.facades
            reach = self.ctx.config.hybrid.max_range_m + 2 * g.cell_m
            x0, y0, x1, y1 = prior_box(frame.prior, self.anchor)
            near = self.map_.facades_near(x0 - reach + self.anchor[0], y0 - reach + self.anchor[1],
                                          x1 + reach + self.anchor[0], y1 + reach + self.anchor[1])
            if g.mapped_walls and len(near):  # (a map without facades here does not cover the area: no test)
                lines = strong_lines(boxes, g.wall_min_support, g.wall_min_span_m)
                sub = fac.subset(near)

                def walls(bx, par, par_of):
                    return unexplained(lines, sub, bx, par, par_of, self.anchor, g.wall_tol_m,
                                       g.wall_tol_deg) >= g.max_unexplained

                self._runs = len(lines)
            pieces = carve(pieces, raster, samples, g.sub_cell_m, float(np.deg2rad(g.sub_cell_deg)),
                           g.min_solid_hits, walls, self._sensor_raster(frame.prior))
            side, wmax = g.split_factor * g.cell_m, g.split_factor * self.cell_rad
            pieces = merge_pieces(pieces, g.cell_m, self.cell_rad, side, wmax)
        st["free_space"] = st.get("free_space", 0.0) + time.perf_counter() - t0
        return pieces

    def _measure(self, frame: Frame, pieces: list[Piece], boxes, st: dict[str, float]) -> list[Piece]:
        """Every piece through the free-space test and the interval pipeline: dropped when empty, contracted
        when lines matched."""
        pieces = self._carve(frame, pieces, boxes, st)
        shift = np.array([frame.prior.x, frame.prior.y]) - self.anchor
        decay = self.gcfg.score_decay
        kept = []
        every = self.gcfg.retest_every
        for p in pieces:
            if p.wait > 0:  # not its turn: carried untested (a test could only shrink it)
                kept.append(Piece(p.poly, p.arc, decay * p.score, p.measured, p.wait))
                continue
            fs = self.pipeline.feasible_set(frame, init=(p.poly - shift, p.arc), boxes=boxes)
            for k, v in fs.stages.items():
                if k != "boxes":
                    st[k] = st.get(k, 0.0) + v
            if fs.status == "empty_set":
                continue
            if fs.status == "ok":
                fit, evidence = self._fit(fs, frame)
                if self.gcfg.evidence != "facades":  # the field's evidence is added below, all fits at once
                    evidence = 0.0
                kept.append(Piece(fs.polygon + (fs.origin - self.anchor), fs.theta, decay * p.score + evidence, True,
                                  fs=fs, fit=fit))
            else:  # no line matched: nothing learnt here; tested again in ``retest_every`` frames
                kept.append(Piece(p.poly, p.arc, decay * p.score, p.measured, every - 1))
        if self.gcfg.evidence == "field":  # replace the facade evidence by the field's, all fits at once
            fitted = [i for i, p in enumerate(kept) if p.fit is not None]
            if fitted:
                t0 = time.perf_counter()
                ev = self.field_evidence(frame, np.array([kept[i].fit[0] for i in fitted]))
                for i, e in zip(fitted, ev, strict=True):
                    q = kept[i]
                    kept[i] = replace(q, score=q.score + float(e))
                st["evidence"] = st.get("evidence", 0.0) + time.perf_counter() - t0
        return kept

    def field_evidence(self, frame: Frame, poses: np.ndarray) -> np.ndarray:
        """(P,) evidence of poses (P, 3) (anchor frame) in this frame: the mean over the frame's projected scan
        (``hybrid_global.likelihood``) of log p(d) − log p(far) of the likelihood field of the published facades
        (Thrun et al. 2005, §6.4, as ``mcl``: 0 for a return far from every facade, the most for one on a
        facade), a return inside the solid raster (deep inside a published building) counting
        −``inside_penalty`` × (log p(0) − log p(far)). Every hypothesis scores the same returns, so a hypothesis
        that sees more of the map gets no bonus for it; one that puts returns far from walls or inside buildings
        loses."""
        g = self.gcfg
        if self.field is None:
            self.field = LikelihoodField.from_map(self.map_, LikelihoodParams.from_config(g.likelihood), self.anchor,
                                                  tile_cells=g.likelihood.tile_cells, max_tiles=g.likelihood.max_tiles)
        xy = scan_beams(frame, self.ctx, g.likelihood).xy()
        if not len(xy):
            return np.zeros(len(poses))
        pts = self.field.beam_points(poses, xy)  # (P, B, 2)
        far = self.field.logp_far
        gain = self.field.log_prob(pts) - far
        if g.inside_penalty > 0 and g.solid_buildings:
            top = float(self.field.params.log_prob_of_distance(0.0)) - far
            raster = self._solid(frame.prior)
            solid = raster.all_solid(pts[..., 0], pts[..., 1], pts[..., 0], pts[..., 1])
            gain = np.where(solid, -g.inside_penalty * top, gain)
        return gain.mean(axis=1)

    # ------------------------------------------------------------------------------------------ frame
    def process(self, frame: Frame) -> Estimate:
        if frame.prior is None and self.ctx.occupancy is not None:  # no prior: the grid's free space bounds it
            frame = replace(frame, prior=self.grid_prior(frame))
        prior = frame.prior
        if prior is None:
            raise ValueError(f"frame {frame.index}: hybrid-global needs a prior (a position radius and a yaw radius)")
        if not (np.isfinite(prior.pos_radius_m) and prior.pos_radius_m > 0 and np.isfinite(prior.yaw_radius_rad)):
            raise ValueError(
                f"frame {frame.index}: hybrid-global needs a prior with a finite position radius > 0 (m) and a "
                f"yaw radius (rad), got pos_radius_m={prior.pos_radius_m!r}, yaw_radius_rad={prior.yaw_radius_rad!r}")
        if self.anchor is None:
            self.anchor = self.estimator.anchor = np.array([prior.x, prior.y])
        st: dict[str, float] = {}
        t0 = time.perf_counter()
        odo = frame.odometry
        self.predicted = None
        if self.last is not None and odo is not None and np.all(np.isfinite(odo.delta)):
            self.predicted = compose(self.last, np.asarray(odo.delta, dtype=float))
        self.last = None
        carried = self._carried(frame)
        st["propagate"] = time.perf_counter() - t0
        t1 = time.perf_counter()
        boxes = self.pipeline.frame_boxes(frame)
        st["boxes"] = time.perf_counter() - t1
        reinit = 0
        self._runs = 0
        pieces = self._measure(frame, carried, boxes, st) if carried else []
        if not pieces:  # first frame, no odometry, or every carried piece died (then: re-initialise)
            reinit = int(carried is not None)
            pieces = self._measure(frame, self._cells(prior), boxes, st)
        t2 = time.perf_counter()
        self.pieces = pieces or None
        comps = components_of(pieces)
        st["components"] = time.perf_counter() - t2
        extra = {"components": len(comps), "pieces": len(pieces),
                 "measured_pieces": sum(p.measured for p in pieces), "reinit": reinit, "matches": 0,
                 "score": float("nan"), "long_runs": self._runs, "lm_iterations": 0, "lm_cost": float("nan")}
        for s in GLOBAL_STAGES[:-1]:
            st.setdefault(s, 0.0)
        if not pieces:
            st["optimize"] = 0.0
            return Estimate(frame.index, frame.timestamp_s, "empty_set", stages=st, extra=extra,
                            message="measurements inconsistent with the map under the stated bounds in every cell "
                                    "of the prior")
        sets = tuple(self._pose_set(c) for c in comps)
        if not any(p.measured for p in pieces):  # nothing matched anywhere, ever: the prior and its centre
            st["optimize"] = 0.0
            est = prior_estimate(prior, frame, status="no_facades", stages=st, extra=extra)
            return replace(est, components=sets)
        t3 = time.perf_counter()
        best = comps[0]
        pose, piece = self._estimate(best, pieces, frame)
        single = len(comps) == 1
        if self.gcfg.window_estimate and single:  # one set: the tracker's window over the frames since
            restart = int(not self._single or reinit)
            p, it, c = self.estimator.estimate(frame, piece.fs, best.poly, best.arc, restart)
            pose = (float(p[0]), float(p[1]), float(p[2]), it, c)
        else:
            self.estimator.window.clear()
        self._single = single
        extra.update(score=best.score, matches=len(piece.fs.matches) if piece.fs is not None else 0)
        if piece.fs is not None:
            extra.update(lm_iterations=pose[3], lm_cost=pose[4])
        st["optimize"] = time.perf_counter() - t3
        self.last = np.array(pose[:3], dtype=float)
        chosen = sets[0]
        return Estimate(frame.index, frame.timestamp_s, "ok", x=float(pose[0] + self.anchor[0]),
                        y=float(pose[1] + self.anchor[1]), yaw=float(wrap_pi(pose[2])), theta_lo=chosen.theta_lo,
                        theta_hi=chosen.theta_hi, polygon=chosen.polygon, stages=st, extra=extra, components=sets)

    def _pose_set(self, c: Component) -> PoseSet:
        a = c.arc.normalized()
        return PoseSet(Polygon(c.poly + self.anchor), a.lo, a.hi, c.score)

    def _start(self, poly: np.ndarray, arc: Arc, frame: Frame) -> np.ndarray:
        """The LM's start in a piece (anchor frame): the previous estimate moved by the odometry when that lies
        in the piece (the LM's isotropic damping then keeps it where the residuals see nothing, e.g. along a
        single facade: dead reckoning there), else the piece's centroid and its arc's middle."""
        th = arc.to_interval_near(frame.prior.yaw)
        q = self.predicted
        if q is not None and halfplanes_of_polygon(poly).contains(q[None, :2])[0] and arc.contains(q[2]):
            yaw = float(th.lo) + np.mod(q[2] - float(th.lo), 2 * np.pi)
            return np.array([q[0], q[1], min(yaw, float(th.hi))])
        c = polygon_centroid(poly)
        return np.array([c[0], c[1], float(th.mid)])

    def _fit(self, fs: FeasibleSet, frame: Frame) -> tuple[tuple, float]:
        """The bounded LM of ``hybrid`` inside a piece's contracted set, and the piece's evidence in this frame:
        Σ over its matched facades of log(1 + the points within ``INLIER_M`` of that facade at the fit), so
        that more matched facades count more than more points, and a fit that leaves points off their facade
        counts less. Returns ((x, y, yaw) in the anchor frame, iterations, cost), evidence."""
        th = fs.theta.to_interval_near(frame.prior.yaw)
        o = fs.origin - self.anchor
        p0 = self._start(fs.polygon + o, fs.theta, frame)
        p0[:2] -= o
        p0[2] = float(th.lo) + np.mod(p0[2] - float(th.lo), 2 * np.pi)
        h = self.ctx.config.hybrid
        pb = self.pipeline.problem(fs, p0)
        res = bounded_lm(pb, p0, halfplanes_of_polygon(fs.polygon), float(th.lo), float(th.hi),
                         max_iterations=h.lm_max_iterations, **_lm_options(h))
        r = np.abs(pb.residuals(res.p))
        _, group = np.unique(np.round(np.c_[pb.normals, pb.offsets], 9), axis=0, return_inverse=True)
        inliers = np.bincount(group.ravel(), weights=(r <= INLIER_M).astype(float))
        pose = (float(res.p[0] + o[0]), float(res.p[1] + o[1]), float(res.p[2]))
        return (pose, res.iterations, res.cost), float(np.sum(np.log1p(inliers)))

    def _estimate(self, comp: Component, pieces: list[Piece], frame: Frame) -> tuple[tuple, Piece]:
        """(x, y, yaw, LM iterations, LM cost) in the anchor frame and the piece it came from: the bounded LM
        of ``hybrid`` in the component's best piece measured in this frame, else that piece's centre."""
        members = [pieces[i] for i in comp.members]
        now = [p for p in members if p.fs is not None]
        piece = max(now or members, key=lambda p: p.score)
        if piece.fit is None:
            q = self._start(piece.poly, piece.arc, frame)
            return (q[0], q[1], q[2], 0, float("nan")), piece
        (x, y, yaw), iters, cost = piece.fit
        return (x, y, yaw, iters, cost), piece
