"""The ``hybrid`` and ``unbounded`` methods: the interval paper's pipeline, frame by frame.

:meth:`HybridPipeline.feasible_set` reads as the paper's Fig. 1: LiDAR boxes → map-line selection (Eq. 3–4)
→ interval Hough transform per cluster → orientation contraction (Eq. 5) → position polygon (Eq. 6–9). The
two methods then solve the same least-squares problem (Eq. 10–11): ``hybrid`` with the bounded LM inside the
set, ``unbounded`` with plain LM.

Status rules (DESIGN §3): no line matched to any facade → ``no_facades`` (the prior set and its centre);
orientation or position set empty → ``empty_set`` (the measurements contradict the map under the stated
bounds; no estimate).

An addition to the paper, for soundness: a local line extracted for two facades that are not the same
line under the map bounds is ambiguous under the prior (parallel facades a few metres apart) and is not
used; collinear facades sharing a line keep their normal stripes but not their parallel ones.
"""

from __future__ import annotations

import time
from collections import OrderedDict
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from scipy import sparse
from shapely.geometry import Polygon

from ...config.methods import HybridConfig
from ...errors import ConfigError
from ...features.boxes import Boxes2D, lidar_boxes
from ...geometry.angles import ANGLE_SLACK, Arc, arc_hull, intersect, wrap_pi
from ...geometry.interval import Interval
from ...geometry.polygon import (
    clip_halfplanes,
    convex_hull,
    halfplanes_of_polygon,
    polygon_centroid,
    polygon_covariance,
)
from ...sensors import LidarProfile
from ...types import BuildingMap, Estimate, Frame, Prior
from ..base import REUSED_KEY, Localizer, MethodContext
from ..prior import prior_estimate
from . import _kernels
from .bounded_lm import LMResult, Problem, bounded_lm, unbounded_lm
from .facades import facade_params
from .grid import Beams, WallRaster, best_pose, box_corners
from .grid import contract as grid_contract
from .hough import HoughParams, LocalLine, interval_hough_many
from .orientation import binding_matches, contract_orientation
from .position import Match, ndot_box, position_polygon, position_polygons, support_extents
from .select import select_clusters

STAGES = ("boxes", "select", "hough", "orientation", "polygon", "optimize")


@dataclass
class FeasibleSet:
    """What the interval part found in one frame (local frame with origin = prior centre)."""

    status: str
    origin: np.ndarray
    prior: Prior
    boxes: Boxes2D | None = None
    matches: list[Match] = field(default_factory=list)
    theta: Arc | None = None
    polygon: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    candidates: int = 0
    dropped_ambiguous: int = 0
    see_through: int = 0
    relaxed: int = 0
    excluded: list[int] = field(default_factory=list)
    suspects: int = 0
    stages: dict[str, float] = field(default_factory=dict)
    #: ``hybrid.contractor: grid``: the estimate chosen inside the set (local frame: x, y, yaw) and the
    #: contractor's counts (beams used, pose boxes kept)
    grid_estimate: np.ndarray | None = None
    grid_beams: int = 0
    grid_kept: int = 0


def hough_params(cfg: HybridConfig, sensor_kind: str = "3d") -> HoughParams:
    h = cfg.hough.resolved(sensor_kind)
    return HoughParams(
        angle_cell_rad=float(np.deg2rad(h["angle_cell_deg"])),
        distance_cell_m=float(h["distance_cell_m"]),
        peak_fraction=float(h["peak_fraction"]),
        significance=float(h["significance"]),
        min_support=int(h["min_support"]),
        min_length_m=float(h["min_facade_length_m"]),
        max_boxes=int(cfg.max_boxes_per_facade),
        refine_angle_cell_rad=float(np.deg2rad(h["refine_angle_cell_deg"])),
    )


#: share of a line's boxes (by position along it) at each end where returns of a crossing wall count as a corner
CORNER_END = 0.15


class HybridPipeline:
    """The interval localization of one frame against a building map (no state between frames)."""

    def __init__(self, bmap: BuildingMap, sensor: LidarProfile, cfg: HybridConfig, grid=None) -> None:
        self.map = bmap
        self.sensor = sensor
        self.cfg = cfg
        self.hough = hough_params(cfg, sensor.kind)
        self._raster = None
        if cfg.contractor == "grid":
            if grid is None:
                raise ConfigError(
                    "hybrid.contractor: grid needs an occupancy grid (--map a ROS map / Wean map, or a laser log "
                    "with reference poses); expected one, the run has none"
                )
            if sensor.kind != "2d":
                raise ConfigError(
                    f"hybrid.contractor: grid is for 2D scanners; sensor {sensor.name!r} is {sensor.kind} "
                    "(expected a planar laser: laser logs, simulate-indoor, a 2D bag topic)"
                )
            self._raster = WallRaster.build(grid, cfg.grid.delta_m, free_space=cfg.grid.free_space)

    def refined_set(self, frame: Frame) -> FeasibleSet:
        """:meth:`feasible_set` from the prior, then ``hybrid.passes − 1`` more passes, each with the previous
        set as Φ_init (selection and iHT windows shrink, so fewer competing lines are hulled). Each pass's set
        is a subset of the one before, so the guarantee carries over; a relaxed set (one association assumed
        wrong) or a pass without a consistent set ends the passes with the set before it. Stage times add up.
        With ``hybrid.contractor: grid`` the set is :meth:`grid_set`'s instead."""
        if self._raster is not None:
            return self.grid_set(frame)
        fs = self.feasible_set(frame)
        for _ in range(self.cfg.passes - 1):
            if fs.status != "ok" or fs.relaxed:
                break
            shift = fs.origin - np.array([frame.prior.x, frame.prior.y])
            nxt = self.feasible_set(frame, init=(fs.polygon + shift, fs.theta), boxes=fs.boxes)
            if nxt.status != "ok":
                break
            for k, v in fs.stages.items():
                nxt.stages[k] = nxt.stages.get(k, 0.0) + v
            fs = nxt
        return fs

    def grid_beams(self, frame: Frame) -> Beams:
        """The frame's beams as the grid contractor uses them (returns up to ``hybrid.max_range_m``, the free
        rays of longer ones; the sensor profile's range and direction bounds)."""
        g = self.cfg.grid
        return Beams.from_points(frame.scan.points, self.sensor.range_bound_m,
                                 float(np.deg2rad(self.sensor.azimuth_bound_deg)), self.sensor.min_range_m,
                                 min(self.cfg.max_range_m, self.sensor.max_range_m),
                                 free_clearance_m=g.free_clearance_m if g.free_space else None)

    @property
    def uses_grid(self) -> bool:
        """Whether the sets come from the scan-to-grid contractor (``hybrid.contractor: grid``)."""
        return self._raster is not None

    def grid_set(self, frame: Frame, init: tuple[np.ndarray, Arc] | None = None,
                 guess: np.ndarray | None = None) -> FeasibleSet:
        """The scan-to-grid contractor's set (:mod:`.grid`) from the prior's box, and its estimate. Status
        ``ok``, or ``empty_set`` when no pose of the prior keeps enough beams near walls. ``init``: a set known
        to hold the pose instead of the prior (``hybrid-track``'s propagated set: a convex polygon (V, 2, CCW)
        in the local frame of the prior centre and an arc); the search starts from its bounding box and arc,
        drops boxes outside the polygon and the set is clipped to it. ``guess``: a pose (local frame) the
        estimate's search also starts from."""
        g = self.cfg.grid
        ras = self._raster
        pr = frame.prior
        origin = np.array([pr.x, pr.y])
        t0 = time.perf_counter()
        beams = self.grid_beams(frame)
        region = None
        if init is None:
            c = ras.to_grid(origin)
            th = pr.yaw - ras.origin[2]
            r, t = pr.pos_radius_m, pr.yaw_radius_rad
            box = np.array([c[0] - r, c[0] + r, c[1] - r, c[1] + r, th - t, th + t])
        else:
            clip, arc0 = np.asarray(init[0], dtype=float), init[1]
            v = ras.to_grid(clip + origin)
            # rotating into the grid frame rounds: widen by far more than that
            sl = 1e-9 * (1.0 + float(np.max(np.abs(v))))
            region = halfplanes_of_polygon(v).widened(sl)
            th = arc0.to_interval_near(pr.yaw)
            box = np.array([v[:, 0].min() - sl, v[:, 0].max() + sl, v[:, 1].min() - sl, v[:, 1].max() + sl,
                            float(th.lo) - ras.origin[2] - ANGLE_SLACK, float(th.hi) - ras.origin[2] + ANGLE_SLACK])
        t1 = time.perf_counter()
        gs = grid_contract(ras, beams, box, g.outlier_fraction, g.resolution_m, float(np.deg2rad(g.resolution_deg)),
                           max_boxes=g.max_boxes, region=region)
        t2 = time.perf_counter()
        stages = {"boxes": t1 - t0, "polygon": t2 - t1}
        if gs.empty:
            return FeasibleSet("empty_set", origin, pr, stages=stages, grid_beams=len(beams))
        b = gs.boxes
        corners = ras.to_map(box_corners(b)) - origin
        # rotating the grid frame into the map frame rounds: widen the hull by far more than that
        poly = convex_hull(corners)
        poly = poly + 1e-9 * np.sign(poly - poly.mean(axis=0))
        if init is not None:  # the pose is in both
            poly = clip_halfplanes(poly, halfplanes_of_polygon(np.asarray(init[0], dtype=float)).widened(1e-9))
            if len(poly) < 3:
                return FeasibleSet("empty_set", origin, pr, stages=stages, grid_beams=len(beams))
        theta = Arc(float(b[:, 4].min()) + ras.origin[2] - ANGLE_SLACK,
                    float(b[:, 5].max() - b[:, 4].min()) + 2 * ANGLE_SLACK)
        t3 = time.perf_counter()
        gp = None
        if guess is not None:
            gq = np.asarray(guess, dtype=float)
            gp = np.concatenate([ras.to_grid(gq[:2] + origin), [gq[2] - ras.origin[2]]])[None, :]
            # the set's θ range is on the branch of the boxes: move the guess onto it
            gp[0, 2] = b[:, 4].min() + np.mod(gp[0, 2] - b[:, 4].min(), 2 * np.pi)
        p = best_pose(ras, beams, gs, guesses=gp)
        est = np.concatenate([ras.to_map(p[:2]) - origin, [p[2] + ras.origin[2]]])
        stages["optimize"] = time.perf_counter() - t3
        return FeasibleSet("ok", origin, pr, theta=theta, polygon=poly, stages=stages, grid_estimate=est,
                           grid_beams=len(beams), grid_kept=len(b), candidates=int(gs.truncated))

    def frame_boxes(self, frame: Frame) -> Boxes2D:
        """The frame's LiDAR boxes (§III-B), as :meth:`feasible_set` computes them."""
        cfg = self.cfg
        return lidar_boxes(
            frame.scan,
            self.sensor,
            band=tuple(cfg.ground_band_m),
            max_range_m=cfg.max_range_m,
            max_boxes=cfg.max_boxes,
            rng=np.random.default_rng(frame.index),
        )

    def feasible_set(self, frame: Frame, init: tuple[np.ndarray, Arc] | None = None,
                     boxes: Boxes2D | None = None) -> FeasibleSet:
        """The frame's feasible set. ``init``: an initial set other than the prior box — a convex polygon
        (V, 2, CCW) in the local frame of the prior centre and an orientation arc (``hybrid-track`` passes the
        propagated set ∩ the prior); the selection and the iHT then use its bounding box and arc as Φ_init,
        and the set's local frame (``FeasibleSet.origin``) is centred on that box. ``boxes``: the frame's boxes
        from :meth:`frame_boxes`, for a caller that runs many initial sets on one frame (``hybrid-global``);
        by default they are computed here (the same boxes)."""
        cfg, prior = self.cfg, frame.prior
        if prior is None:
            raise ValueError(f"frame {frame.index}: the interval method needs a prior")
        o = np.array([prior.x, prior.y])
        r = prior.pos_radius_m
        clip = None
        if init is not None:  # the local frame is then centred on the initial polygon's bounding box
            clip, arc0 = np.asarray(init[0], dtype=float), init[1]
            centre = 0.5 * (clip.min(axis=0) + clip.max(axis=0))
            o = o + centre
            clip = clip - (o - np.array([prior.x, prior.y]))  # exact shift of the frame, up to one rounding
            lo, hi = np.nextafter(clip.min(axis=0), -np.inf), np.nextafter(clip.max(axis=0), np.inf)
            r = float(np.nextafter(max(np.max(np.abs(lo)), np.max(np.abs(hi))), np.inf))
        st: dict[str, float] = {}
        t0 = time.perf_counter()

        # LiDAR measurements → 2D boxes (§III-B): height band, a sound subset
        if boxes is None:
            boxes = self.frame_boxes(frame)
        t1 = time.perf_counter()
        st["boxes"] = t1 - t0
        fs = FeasibleSet("no_facades", o, prior, boxes=boxes, stages=st)

        # Map-line selection (Eq. 3–4): candidate facades near Φ_init, visible from it, long enough
        reach = r + min(cfg.max_facade_distance_m, cfg.max_range_m)
        ids = self.map.facades_near(o[0] - reach, o[1] - reach, o[0] + reach, o[1] + reach)
        fac = self.map.facades
        if len(ids):  # facades shorter than the minimum only claim their boxes (see hough.LocalLine)
            ids = ids[fac.length[ids] >= min(1.0, self.hough.min_length_m)]
        tx = Interval(np.nextafter(-r, -np.inf), np.nextafter(r, np.inf))
        ty = tx
        theta_init = Arc.around(prior.yaw, prior.yaw_radius_rad)
        if clip is not None:
            tx, ty, theta_init = Interval(lo[0], hi[0]), Interval(lo[1], hi[1]), arc0
        th_iv = theta_init.to_interval_near(prior.yaw)
        fp = facade_params(fac, ids, o)
        # the sensor sees a facade from its outer side: d_l = d_m − n·t < 0 must be possible in Φ_init
        reach_d = ndot_box(fp.alpha, Interval(np.full(len(ids), tx.lo), np.full(len(ids), tx.hi)),
                           Interval(np.full(len(ids), ty.lo), np.full(len(ids), ty.hi)))
        d_win_all = fp.d - reach_d
        visible = d_win_all.lo < 0.0
        keep = np.flatnonzero(visible)
        fp = facade_params(fac, ids[keep], o)
        d_win_all = d_win_all[keep]
        fs.candidates = len(keep)
        clusters = select_clusters(boxes, fp, tx, ty, th_iv)
        t2 = time.perf_counter()
        st["select"] = t2 - t1

        # Interval Hough transform per cluster, in a facade-centred window (§V-B)
        d_wins = Interval(d_win_all.lo, np.minimum(d_win_all.hi, 0.0))
        short = (fp.length < self.hough.min_length_m).tolist()
        alpha_wins = fp.alpha - th_iv
        results = interval_hough_many(boxes, clusters, alpha_wins, d_wins, self.hough, fp.ids.tolist(), short,
                                      threads=cfg.threads)
        found = [k for k, line in enumerate(results) if line is not None]
        if found and cfg.max_behind_share < 1.0:  # a wall is opaque: lines the scan sees through are not walls
            share = behind_shares([results[k] for k in found], boxes, cfg.behind_margin_m,
                                  frame.scan.points[boxes.index, 2] if cfg.behind_heights else None)
            fs.see_through = int(np.sum(share > cfg.max_behind_share))
            found = [k for k, s in zip(found, share, strict=True) if s <= cfg.max_behind_share]
        if found and cfg.corner_exclusion:
            found, results = self._without_corners(results, found, clusters, boxes, fp, alpha_wins, d_wins, short)
        if found and cfg.corner_trim:
            found, results = self._corner_trimmed(results, found, clusters, boxes, fp, alpha_wins, d_wins, short)
        lines: list[LocalLine] = [results[k] for k in found]
        fits = _window_fits(lines, found, fp, alpha_wins, d_wins, clusters, len(boxes))
        alt: list[int] = []
        matches, dropped = _resolve_shared(lines, fac, len(boxes), fits, cfg.crossing_lines, alt, cfg.crossing_share)
        if alt:
            matches, lost = self._alternative_lines(matches, alt, boxes, fp, alpha_wins, d_wins)
            dropped += lost
        fs.matches, fs.dropped_ambiguous = matches, dropped
        t3 = time.perf_counter()
        st["hough"] = t3 - t2
        if not matches:
            st["orientation"] = st["polygon"] = 0.0
            return fs

        # Orientation contraction (Eq. 5) and position polygon (Eq. 6–9)
        reduced: list[Match] = []
        theta, poly = self._sets(matches, theta_init, boxes, o, r, st, clip, reduced)
        if theta is not None and len(poly):
            fs.matches = reduced  # a facade that fits no pose of the set is none of the least squares' choices
            if cfg.suspect_arc_ratio > 0 and len(matches) >= cfg.suspect_min_matches:
                theta, poly, suspects = self._with_suspects(matches, theta, poly, theta_init, boxes, o, r, st, clip)
                fs.suspects = len(suspects)
                if len(suspects) == 1:  # the estimate's least squares leave it out (it stays in the set)
                    fs.excluded = suspects
        if theta is None or len(poly) == 0:
            # the measurements contradict the map: some association is wrong. With relaxation on, tolerate one
            # wrong match: the set is the hull of the sets without each match (sound if at most one is wrong)
            if cfg.relax_one_match and len(matches) >= 2:
                theta, poly, dropped_k = self._relaxed(matches, theta_init, boxes, o, r, st, clip)
                if theta is not None:
                    fs.relaxed = 1
                    fs.excluded = dropped_k
        fs.theta = theta
        fs.polygon = poly if theta is not None else np.zeros((0, 2))
        fs.status = "ok" if theta is not None and len(fs.polygon) else "empty_set"
        return fs

    def _alternative_lines(self, matches, alt, boxes, fp, alpha_wins, d_wins) -> tuple[list[Match], int]:
        """The lines of ``hybrid.crossing_lines`` alternatives (``matches[k]`` for k in ``alt``) extracted again
        from their own supporting boxes over the hull of the windows of every facade the match names: whichever
        of them the boxes' wall is, its line lies in that hull, so the iHT's assumption is the same as for a
        line of one facade. A match whose line is not found again is not used. Returns (matches, lost)."""
        index = {int(f): k for k, f in enumerate(fp.ids)}
        ks = [[index[f] for f in matches[j].facades if f in index] for j in alt]
        lo_a, hi_a, lo_d, hi_d = [], [], [], []
        for row in ks:
            ref = float(alpha_wins.mid[row[0]])
            shift = 2 * np.pi * np.round((ref - alpha_wins.mid[row]) / (2 * np.pi))  # unwrapped near the first
            lo_a.append(float(np.min(alpha_wins.lo[row] + shift)))
            hi_a.append(float(np.max(alpha_wins.hi[row] + shift)))
            lo_d.append(float(np.min(d_wins.lo[row])))
            hi_d.append(float(np.max(d_wins.hi[row])))
        # the shifts are multiples of 2π computed in floating point: widen by a few ulps of 2π
        pad = 8 * np.spacing(2 * np.pi)
        again = interval_hough_many(
            boxes, [np.sort(matches[j].line.support) for j in alt],
            Interval(np.nextafter(np.array(lo_a) - pad, -np.inf), np.nextafter(np.array(hi_a) + pad, np.inf)),
            Interval(np.array(lo_d), np.array(hi_d)), self.hough, [matches[j].line.facade for j in alt],
            [False] * len(alt), threads=self.cfg.threads)
        out, lost = list(matches), 0
        for j, line in zip(alt, again, strict=True):
            if line is None:
                out[j] = None
                lost += 1
            else:
                out[j] = Match(matches[j].facades, line)
        return [m for m in out if m is not None], lost

    def _corner_trimmed(self, results, found, clusters, boxes, fp, alpha_wins, d_wins, short):
        """Lines extracted again without the returns of a perpendicular wall at their ends
        (``hybrid.corner_trim``, :func:`corner_returns`). Removing boxes from a cluster never makes the true line
        inconsistent with the rest (the iHT's assumption — the wall's boxes are at least peak_fraction of the
        peak — only gets easier to meet), so the guarantee is unchanged. A cluster that gives no line any more
        leaves ``found``. Returns (found, results)."""
        prims = [np.asarray(results[k].primary, dtype=np.int64) for k in found]
        bad, fired = corner_returns_many(boxes.centre, prims, np.array([float(results[k].alpha.mid) for k in found]),
                                         self.hough.peak_fraction)
        hit = np.flatnonzero(fired)
        if not len(hit):
            return found, results
        at = np.r_[0, np.cumsum([len(q) for q in prims])]
        ks = [found[i] for i in hit]
        cl = [np.setdiff1d(clusters[found[i]], prims[i][bad[at[i]:at[i + 1]]]) for i in hit]
        results = list(results)
        for k, line in zip(ks, self._extract_again(ks, cl, boxes, fp, alpha_wins, d_wins, short), strict=True):
            results[k] = line
        return [k for k in found if results[k] is not None], results

    def _extract_again(self, ks, cl, boxes, fp, alpha_wins, d_wins, short) -> list:
        """The lines of candidate facades ``ks`` (indices into ``fp``) extracted again from the clusters ``cl``
        (one call, their own windows)."""
        ks_arr = np.array(ks)
        return interval_hough_many(boxes, cl, alpha_wins[ks_arr], d_wins[ks_arr], self.hough,
                                   fp.ids[ks_arr].tolist(), [short[k] for k in ks], threads=self.cfg.threads)

    def _without_corners(self, results, found, clusters, boxes, fp, alpha_wins, d_wins, short):
        """Lines extracted again without the boxes they share with the line of a facade that is not nearly
        parallel to their own (``hybrid.corner_exclusion``). Near a building's corner a facade's box cluster
        holds returns of the perpendicular wall; a few of them tilt the peak line (measured on the seed-2 LoD2
        drive, frame 22: 13 boxes of facade 212 and 10 of clutter among 236 of facade 211 tilt its line by
        0.54°, outside the true wall's direction). Boxes that lie on another wall's line are removed from the
        cluster and the line is extracted again. A line sharing more than a tenth of its support is left to
        ``_resolve_shared`` (ambiguous), and fewer shared boxes than the peak rule tolerates are left in.
        Removing boxes never makes the true line inconsistent with the rest,
        so the iHT's assumption (the wall's boxes are at least peak_fraction of the peak) only gets easier to
        meet. Returns (found, results), the re-extracted lines in place (a cluster that gives no line any more
        keeps its first one)."""
        lines = [results[k] for k in found]
        overlap, size = _support_overlap(lines, len(boxes))
        np.fill_diagonal(overlap, 0)
        crossing = ~_nearly_parallel(self.map.facades, fp.ids[found])
        small = overlap <= SHARED_FRACTION * np.minimum(size[:, None], size[None, :])
        pair = (overlap > 0) & crossing & small
        # fewer shared boxes than the peak rule tolerates (1 − peak_fraction of the support) cannot move it much
        tolerated = (1.0 - self.hough.peak_fraction) * size
        todo = np.flatnonzero(pair.any(axis=1) & ((overlap * pair).sum(axis=1) > tolerated))
        if not len(todo):
            return found, results
        cl, ks = [], []
        for i in todo:
            theirs = np.concatenate([lines[j].support for j in np.flatnonzero(pair[i])])
            shared = np.intersect1d(lines[i].support, theirs)
            # a corner: the shared boxes lie at an end of the line (most of them beyond CORNER_END of its
            # extent from the nearer end), not spread along it like returns of a row of trees
            am = float(lines[i].alpha.mid)
            u = np.array([-np.sin(am), np.cos(am)])
            s_all = boxes.centre[lines[i].support] @ u
            lo, hi = np.quantile(s_all, [CORNER_END, 1.0 - CORNER_END])
            s_sh = boxes.centre[shared] @ u
            if np.mean((s_sh <= lo) | (s_sh >= hi)) < 0.5:
                continue
            k = found[i]
            cl.append(np.setdiff1d(clusters[k], theirs, assume_unique=False))
            ks.append(k)
        if not ks:
            return found, results
        results = list(results)
        for k, line in zip(ks, self._extract_again(ks, cl, boxes, fp, alpha_wins, d_wins, short), strict=True):
            if line is not None:
                results[k] = line
        return found, results

    def _sets(self, matches, theta_init, boxes, o, r, st, clip=None,
              reduced: list | None = None) -> tuple[Arc | None, np.ndarray]:
        """[θ] (Eq. 5) and Φ (Eq. 6–9) of a list of matches; (None, empty) when [θ] is empty. ``clip``: an
        initial polygon inside the box of half-size ``r`` (the set is intersected with it). ``reduced``: a
        list that receives the matches without the facades pruned on the way (same order and length)."""
        fac = self.map.facades
        t4 = time.perf_counter()
        # a match's facades that fit no pose of the set leave it (position._prune_pairs), and the set is
        # computed once more without them: a narrower [α_m] hull for Eq. 5, shorter levers for the stripes
        first = None
        for attempt in range(2):
            t3 = time.perf_counter()
            # a match naming facades of different directions keeps those that fit [θ] (None: one keeps none)
            alternatives = self.cfg.crossing_lines == "alternatives"
            fitting = _fitting_facades(fac, matches, theta_init) if alternatives else matches
            theta = None if fitting is None else contract_orientation(
                theta_init, [_alpha_hull(fac, m) for m in fitting], [m.line.alpha for m in fitting])
            matches = fitting if fitting is not None else matches
            t4 = time.perf_counter()
            st["orientation"] = st.get("orientation", 0.0) + (t4 - t3)
            if theta is None:
                st.setdefault("polygon", 0.0)
                return None, np.zeros((0, 2))
            theta, poly, gone = self._split_polygon(matches, boxes, theta, o, r, prune=attempt == 0, start=first)
            if first is not None and theta is not None and len(poly):  # both sets hold the pose
                poly = clip_halfplanes(poly, halfplanes_of_polygon(first))
            if theta is None or attempt == 1 or gone is None or not gone.any():
                break
            fewer = _without_pairs(matches, gone)
            if fewer is None:  # every facade of some match is out: no pose (cannot happen with a polygon)
                break
            st["polygon"] = st.get("polygon", 0.0) + (time.perf_counter() - t4)
            matches, theta_init, first = fewer, theta, poly
        if reduced is not None:
            reduced[:] = matches
        if theta is None:
            st["polygon"] = st.get("polygon", 0.0) + (time.perf_counter() - t4)
            return None, np.zeros((0, 2))
        if clip is not None and len(poly):  # (clipping the initial polygon by the few stripes' edges is cheaper)
            poly = clip_halfplanes(clip, halfplanes_of_polygon(poly))
        st["polygon"] = st.get("polygon", 0.0) + (time.perf_counter() - t4)
        return theta, poly

    def _split_polygon(self, matches, boxes, theta: Arc, o, r, prune: bool = True,
                       start: np.ndarray | None = None) -> tuple[Arc | None, np.ndarray, np.ndarray | None]:
        """Φ for [θ] as the hull of the polygons of ``hybrid.orientation_splits`` sub-arcs of [θ] (the true θ
        is in one of them, so the hull encloses Φ), and [θ] contracted to the hull of the sub-arcs whose
        polygon is not empty. Per sub-arc the facade directions [α*] = [α_m] ∩ ([θ_k] + [α_l]) are narrower,
        so the lever term R·|α_c − [α*]| of each stripe shrinks, and a sub-arc for which the stripes do not
        meet inside Φ_init cannot hold the true heading. The third value: (P,) bool over the matches'
        (match, facade) pairs (``position._pairs`` order), True for a pair that is the right one for no θ in
        [θ] (None when pruning is off). ``start``: a polygon known to hold the position for θ in [θ] (the
        set of a first computation); the sub-arcs start from it instead of the whole arc's polygon."""
        fac, k = self.map.facades, self.cfg.orientation_splits
        mode, ref = self.cfg.polygon_mode, self.cfg.polygon_refinements
        # with sub-arcs the whole arc's polygon is only their common start: one pass (its re-centrings
        # are done per sub-arc; measured on 40 LoD2 frames: the same sets, 26 → 23 ms per frame)
        ext = support_extents(matches, boxes) if mode == "rigorous" and matches else None
        prune = prune and self.cfg.prune_alternatives and mode == "rigorous"
        n_pairs = sum(len(m.facades) for m in matches)
        out1 = np.zeros((1, n_pairs), dtype=bool) if prune and n_pairs > len(matches) else None
        split = k > 1 and mode == "rigorous" and not theta.full
        if start is not None and split:
            whole = start
        else:
            whole = position_polygon(fac, matches, boxes, theta, o, r, mode=mode, refinements=ref if k <= 1 else 0,
                                     extents=ext, prune=prune, pair_out=out1, start=start)
        if not split or not len(whole):
            return theta, whole, None if out1 is None else out1[0]
        step = theta.width / k
        subs = []
        for i in range(k):  # consecutive sub-arcs share their ends exactly: their union covers [θ]
            lo = theta.lo + i * step
            hi = theta.hi if i == k - 1 else theta.lo + (i + 1) * step
            subs.append(Arc(lo - ANGLE_SLACK, (hi - lo) + 2.0 * ANGLE_SLACK))
        # started from the whole arc's polygon (it holds the position too): short levers from the start
        outk = np.zeros((k, n_pairs), dtype=bool) if out1 is not None else None
        # (a second computation from a first one's set: one pass suffices)
        n_ref = 0 if start is not None else max(0, ref - 1)
        got = position_polygons(fac, matches, boxes, subs, o, r, refinements=n_ref, start=whole, extents=ext,
                                prune=prune, pair_out=outk)
        polys = [p for p in got if len(p)]
        arcs = [a for a, p in zip(subs, got, strict=True) if len(p)]
        if polys and self.cfg.orientation_end_splits > 1:
            arcs, polys = self._shave_ends(matches, boxes, arcs, polys, o, r, ext, prune)
        if not polys:
            return None, np.zeros((0, 2)), None
        # a pair out for the whole arc, or out for every sub-arc, is the right one for no θ in [θ]
        gone = None if outk is None else (out1[0] | outk.all(axis=0))
        hull = polys[0] if len(polys) == 1 else convex_hull(np.concatenate(polys))
        # the contracted arc never exceeds [θ] (the sub-arcs' slack beyond its ends is cut off again)
        lo = max(arcs[0].lo, theta.lo)
        hi = min(arcs[-1].hi, theta.hi)
        return Arc(lo, hi - lo), hull, gone

    def _shave_ends(self, matches, boxes, arcs: list[Arc], polys: list[np.ndarray], o, r, ext, prune: bool
                    ) -> tuple[list[Arc], list[np.ndarray]]:
        """The first and the last of the sub-arcs that have a polygon (``arcs``, ``polys``, in order) split again
        into ``hybrid.orientation_end_splits`` pieces, each piece's polygon started from its sub-arc's: the
        pieces cover the sub-arc (their ends shared exactly, as the sub-arcs'), so a piece without a polygon
        cannot hold the true heading and leaves [θ], and the sub-arc's polygon becomes the hull of its pieces'
        (each inside the sub-arc's). Only [θ]'s ends are refined — where the set's size is decided at the cost of
        2 × this many polygons instead of a finer split of the whole arc. A sub-arc none of whose pieces has a
        polygon is dropped (then the next one is not refined: [θ] stays sound, only less tight)."""
        m = self.cfg.orientation_end_splits
        ends = [0] if len(arcs) == 1 else [0, len(arcs) - 1]
        new_arcs, new_polys = list(arcs), list(polys)
        for e in ends:
            a = arcs[e]
            step = a.width / m
            pieces = []
            for i in range(m):
                lo = a.lo + i * step
                hi = a.hi if i == m - 1 else a.lo + (i + 1) * step
                pieces.append(Arc(lo - ANGLE_SLACK, (hi - lo) + 2.0 * ANGLE_SLACK))
            got = position_polygons(self.map.facades, matches, boxes, pieces, o, r, refinements=0, start=polys[e],
                                    extents=ext, prune=prune)
            keep = [i for i, g in enumerate(got) if len(g)]
            if not keep:
                new_arcs[e], new_polys[e] = None, None
                continue
            lo, hi = pieces[keep[0]].lo, pieces[keep[-1]].hi
            new_arcs[e] = Arc(lo, hi - lo)
            kept = [got[i] for i in keep]
            new_polys[e] = kept[0] if len(kept) == 1 else convex_hull(np.concatenate(kept))
        pairs = [(a, p) for a, p in zip(new_arcs, new_polys, strict=True) if a is not None]
        return [a for a, _ in pairs], [p for _, p in pairs]

    def _with_suspects(self, matches, theta, poly, theta_init, boxes, o, r, st, clip=None):
        """The set widened against one wrong association that cuts [θ] (``hybrid.suspect_arc_ratio``).

        A match whose arc alone makes Eq. 5's [θ] ``suspect_arc_ratio`` times narrower than the other matches'
        intersection (one match against the consensus of the rest: measured on the Kaiserslautern drive, a line
        tilted by clutter whose arc excludes the true yaw by 2°) is a suspect; the set becomes the hull of the
        set and the set computed without the suspect (at most the two matches that bind [θ]'s ends). This only
        widens the set, so the guarantee is unchanged; with a wrong suspect it holds the truth as long as the
        other matches are right. Returns (θ, polygon, the suspects' indices in ``matches``)."""
        fac = self.map.facades
        t0 = time.perf_counter()
        whole, without = binding_matches(theta_init, [_alpha_hull(fac, m) for m in matches],
                                         [m.line.alpha for m in matches])
        ratio = self.cfg.suspect_arc_ratio
        suspects = [k for k, a in without.items() if a.width > ratio * max(whole.width, 1e-12)]
        st["orientation"] = st.get("orientation", 0.0) + (time.perf_counter() - t0)
        arcs, polys = [theta], [poly]
        for k in suspects:
            th, p = self._sets(matches[:k] + matches[k + 1:], theta_init, boxes, o, r, st, clip)
            if th is not None and len(p):
                arcs.append(th)
                polys.append(p)
        if len(polys) == 1:
            return theta, poly, suspects
        return arc_hull(arcs), convex_hull(np.concatenate(polys)), suspects

    def _relaxed(self, matches, theta_init, boxes, o, r, st, clip=None) -> tuple[Arc | None, np.ndarray, list[int]]:
        """The q = 1 relaxed sets: the hull of the non-empty sets of every leave-one-out subset, the arc hull
        of their orientations, and the matches whose removal gave a non-empty set."""
        pieces, arcs, dropped = [], [], []
        for k in range(len(matches)):
            th, poly = self._sets(matches[:k] + matches[k + 1:], theta_init, boxes, o, r, st, clip)
            if th is not None and len(poly):
                pieces.append(poly)
                arcs.append(th)
                dropped.append(k)
        if not pieces:
            return None, np.zeros((0, 2)), []
        verts = convex_hull(np.concatenate(pieces))
        theta = arc_hull(arcs) if len(arcs) > 1 else arcs[0]
        return theta, verts, dropped

    def problem(self, fs: FeasibleSet, p0: np.ndarray, map_error: bool = False) -> Problem:
        """Stack Eq. 10 over the supporting points of every match (at most ``max_points_per_facade`` each).
        A match with several candidate facades uses the one that fits its points best at ``p0``.
        ``map_error``: the cost with each facade's map error as unknowns (``hybrid.lm_cost: map-error``,
        :mod:`.bounded_lm`), σ = ``hybrid.lm_map_sigma`` × the map bounds and the points' σ = their boxes'
        mean range radius / √3, and the set (polygon × [θ]) as a moment-matched Gaussian prior centred on
        ``p0``."""
        fac = self.map.facades
        pts, nrm, off, grp, lev, rad, fid = [], [], [], [], [], [], []
        cap = self.cfg.max_points_per_facade
        c, s = np.cos(p0[2]), np.sin(p0[2])
        # after a relaxation that found exactly one inconsistent match, that match is left out
        skip = set(fs.excluded) if len(fs.excluded) == 1 else set()
        for k, m in enumerate(fs.matches):
            if k in skip:
                continue
            sup = m.line.primary
            if len(sup) > cap:
                sup = sup[:: int(np.ceil(len(sup) / cap))]
            q = fs.boxes.centre[sup]
            world = np.stack([c * q[:, 0] - s * q[:, 1] + p0[0], s * q[:, 0] + c * q[:, 1] + p0[1]], axis=1)
            best, best_err = m.facades[0], np.inf
            for f in m.facades:
                n = fac.normal[f]
                d = float(n @ (fac.a1[f] - fs.origin))
                err = float(np.mean(np.abs(world @ n - d)))
                if err < best_err:
                    best, best_err = f, err
            n = fac.normal[best]
            pts.append(q)
            nrm.append(np.broadcast_to(n, (len(sup), 2)))
            off.append(np.full(len(sup), float(n @ (fac.a1[best] - fs.origin))))
            if map_error:
                mid = 0.5 * (fac.a1[best] + fac.a2[best]) - fs.origin
                grp.append(np.full(len(sup), len(grp), dtype=np.int64))
                fid.append(best)
                lev.append((world - mid) @ np.array([-n[1], n[0]]))
                rad.append(fs.boxes.rho.hi[sup] - fs.boxes.rho.lo[sup])
        pb = Problem(np.concatenate(pts), np.concatenate(nrm), np.concatenate(off))
        if not map_error:
            return pb
        k = self.cfg.lm_map_sigma
        sigmas = (max(0.5 * float(np.mean(np.concatenate(rad))), 1e-3) / np.sqrt(3.0),
                  max(fac.pos_bound_m, 1e-3) * k, max(fac.angle_bound_rad, 1e-5) * k)
        # the set itself as the prior: the uniform distribution over polygon × [θ], moment-matched (a direction
        # the facades leave flat then stays at the set's centre instead of drifting along the valley)
        th = fs.theta.to_interval_near(float(p0[2]))
        cov = np.zeros((3, 3))
        cov[:2, :2] = polygon_covariance(fs.polygon)
        cov[2, 2] = float(th.hi - th.lo) ** 2 / 12.0
        cov += np.diag([1e-6, 1e-6, 1e-10])
        sqrt_info = sigmas[0] * np.linalg.cholesky(np.linalg.inv(cov)).T
        return Problem(pb.points, pb.normals, pb.offsets, np.concatenate(grp), np.concatenate(lev), sigmas,
                       np.asarray(p0, float).copy(), sqrt_info, np.array(fid, dtype=np.int64))


    def bounded_estimate(self, fs: FeasibleSet, map_error: bool) -> LMResult:
        """``hybrid``'s estimate in an ``ok`` set: the bounded LM inside polygon × [θ] (the branch near the
        prior's yaw), started at the polygon's centroid and the arc's middle."""
        th = fs.theta.to_interval_near(fs.prior.yaw)
        c = polygon_centroid(fs.polygon)
        p0 = np.array([c[0], c[1], float(th.mid)])
        h = self.cfg
        return bounded_lm(self.problem(fs, p0, map_error), p0, halfplanes_of_polygon(fs.polygon), float(th.lo),
                          float(th.hi), max_iterations=h.lm_max_iterations, **_lm_options(h))


def _without_pairs(matches: list[Match], gone: np.ndarray) -> list[Match] | None:
    """The matches without the (match, facade) pairs flagged in ``gone`` (``position._pairs`` order); None
    when a match would keep no facade."""
    out, i = [], 0
    for m in matches:
        keep = tuple(f for j, f in enumerate(m.facades) if not gone[i + j])
        i += len(m.facades)
        if not keep:
            return None
        out.append(m if len(keep) == len(m.facades) else Match(keep, m.line))
    return out


def _merge(group: list[LocalLine], best: LocalLine) -> LocalLine:
    """One line standing for a group: the hull of the members' [α_l], [d_l], the union of their supports;
    the best-supported member's own support stays the primary one (least squares)."""
    return _merge_many([(group, best)])[0]


def _merge_many(groups: list[tuple[list[LocalLine], LocalLine]]) -> list[LocalLine]:
    """:func:`_merge` of each (group, best), the pivot forms of all groups in one ``ndot_box`` call
    (element-wise the same operations as one call per group)."""
    out: list[LocalLine | None] = [None] * len(groups)
    parts, blocks = [], []  # (index, alpha, d, support) of the groups to merge; their pivot blocks
    for q, (group, best) in enumerate(groups):
        if len(group) == 1:
            out[q] = group[0]
            continue
        ref = float(best.alpha.mid)
        shifts = [2 * np.pi * np.round((ref - float(g.alpha.mid)) / (2 * np.pi)) for g in group]
        alpha = Interval(min(float(g.alpha.lo) + k for g, k in zip(group, shifts, strict=True)),
                         max(float(g.alpha.hi) + k for g, k in zip(group, shifts, strict=True)))
        d = Interval(min(float(g.d.lo) for g in group), max(float(g.d.hi) for g in group))
        support = np.unique(np.concatenate([g.support for g in group]))
        parts.append((q, alpha, d, support))
        # the pivot form about the best line's reference point: a member's n(α)·(m − p_g) ∈ [e_g] is
        # n(α)·(m − p) ∈ [e_g] + n([α_g])·(p_g − p) there (rounding of p_g − p covered by 1e-12 m)
        if all(g.pivot is not None and g.e is not None for g in group):
            k = np.array(shifts)
            a_lo = np.array([float(g.alpha.lo) for g in group])
            a_hi = np.array([float(g.alpha.hi) for g in group])
            v = np.array([g.pivot for g in group], dtype=float) - best.pivot
            blocks.append((q, np.where(k != 0, a_lo + k, a_lo), np.where(k != 0, a_hi + k, a_hi), v,
                           np.array([float(g.e.lo) for g in group]), np.array([float(g.e.hi) for g in group])))
    es: dict[int, Interval] = {}
    if blocks:
        cat = [np.concatenate([b[i] for b in blocks]) for i in range(1, 6)]
        ag = Interval(cat[0], cat[1])
        eg = Interval(cat[3], cat[4]) + ndot_box(ag, Interval.around(cat[2][:, 0], 1e-12),
                                                 Interval.around(cat[2][:, 1], 1e-12))
        at = 0
        for b in blocks:
            n = len(b[1])
            es[b[0]] = Interval(float(np.min(eg.lo[at:at + n])), float(np.max(eg.hi[at:at + n])))
            at += n
    for q, alpha, d, support in parts:
        group, best = groups[q]
        e = es.get(q)
        pivot = best.pivot if e is not None else None
        out[q] = LocalLine(best.facade, alpha, d, best.ends, support, best.votes, best.length, best.primary,
                           sum(g.hypotheses for g in group), False, pivot, e)
    return out


def _fitting_facades(fac, matches: list[Match], theta: Arc) -> list[Match] | None:
    """The matches without the facades whose Eq. 5 arc ``[α_m] − [α_l]`` misses ``theta`` (same order and
    length); None when a match keeps none. Sound: the true heading is in ``theta`` and in its true facade's
    arc, so the true facade stays; a match naming facades of different directions (``hybrid.crossing_lines``)
    then constrains [θ] by the directions that can hold it instead of by the hull of all of them."""
    out = []
    for m in matches:
        if len(m.facades) == 1:
            out.append(m)
            continue
        keep = tuple(f for f in m.facades
                     if intersect(theta, Arc.from_interval(_alpha_hull(fac, Match((f,), m.line)) - m.line.alpha)))
        if not keep:
            return None
        out.append(m if len(keep) == len(m.facades) else Match(keep, m.line))
    return out


def _alpha_hull(fac, m: Match) -> Interval:
    """Hull of the candidate facades' [α_m] (unwrapped near the first one)."""
    a = fac.alpha[np.asarray(m.facades)]
    a = a[0] + np.array([wrap_pi(v - a[0]) for v in a])
    d = fac.angle_bound_rad + 1e-15 * (1 + np.abs(a))
    return Interval(np.nextafter(np.min(a - d), -np.inf), np.nextafter(np.max(a + d), np.inf))


#: azimuth bins (rad) of the see-through test: only bins that hold some of the line's peak support count
BEHIND_BIN_RAD = float(np.deg2rad(0.2))


def behind_shares(lines: list[LocalLine], boxes: Boxes2D, margin_m: float, z: np.ndarray | None = None) -> np.ndarray:
    """(L,) per line, the share of the frame's boxes in the line's azimuth bins (0.2° bins holding some of
    its peak support) that lie more than ``margin_m`` behind the total-least-squares line through that support.

    A building wall is opaque in the box stage's height band, so every ray of those bins stops at it and the
    share is ~0 (at most 0.6 % on the real KITTI seq-00 frames; recessed parts of a generalised facade lie
    within the margin). A line through tree trunks and crowns, or other clutter a facade's window holds, lets
    the lower rays through to the wall behind it. Measured on simulated drives (every third frame, matches
    judged by the simulator's per-return facade labels): correct matches 0.12 at the 95th percentile (OSM,
    388 matches; LoD2, 260), wrong ones 0.17–0.35 (street trees; docs/interval.md, safeguard 10). Dropping a
    line only removes a constraint, so the test cannot make a set exclude the truth.

    ``z``: (N,) the boxes' heights relative to the sensor (m; 0 for a 2D scan). A ray that passes the line's
    wall above the highest return of its peak support (by more than 0.1 m; the ray straight from the sensor
    to its box) went over the wall, not through it — a low building before a taller one (a garage row 2.6 m
    high on the Karlsruhe LoD2 map let 21 % of its bins' rays reach a house 50 m away) — and leaves both the
    count and the share's denominator. Trees keep their share: rays between trunks and through leaves pass
    below the crowns' top. Without ``z`` every box counts (as with a 2D scan)."""
    out = np.zeros(len(lines))
    use = [i for i, ln in enumerate(lines) if len(ln.primary) >= 3]
    if not use:
        return out
    ph = boxes.phi.mid
    ctr = boxes.centre
    # per line: the support's total-least-squares line and circular mean azimuth (each line's own reductions,
    # as numpy sums them); everything element-wise below in one call over all lines' boxes
    prims = [np.asarray(lines[i].primary, dtype=np.int64) for i in use]
    sizes = np.array([len(p) for p in prims], dtype=np.int64)
    starts = np.r_[0, np.cumsum(sizes)]
    allp = np.concatenate(prims)
    p_all = ph[allp]
    sin_all, cos_all = np.sin(p_all), np.cos(p_all)
    normals = []
    pcs = np.empty(len(use))
    for j, prim in enumerate(prims):
        q = ctr[prim]
        c0 = q.mean(axis=0)
        n = _tls_normal(q - c0)
        if n @ c0 > 0:  # the normal towards the sensor: the sensor is in front (positive side)
            n = -n
        normals.append((n, float(n @ c0)))
        s0, s1 = starts[j], starts[j + 1]
        pcs[j] = float(np.arctan2(np.mean(sin_all[s0:s1]), np.mean(cos_all[s0:s1])))  # circular mean
    line_of = np.repeat(np.arange(len(use)), sizes)
    rel = wrap_pi(p_all - pcs[line_of])
    lo, hi = np.minimum.reduceat(rel, starts[:-1]), np.maximum.reduceat(rel, starts[:-1])
    k_prim = np.floor(rel / BEHIND_BIN_RAD).astype(np.int64)
    k0, k1 = np.minimum.reduceat(k_prim, starts[:-1]), np.maximum.reduceat(k_prim, starts[:-1])
    held_at = np.r_[0, np.cumsum(k1 - k0 + 1)]
    held = np.zeros(int(held_at[-1]), dtype=bool)  # each line's bins holding peak support
    held[held_at[line_of] + k_prim - k0[line_of]] = True
    # the boxes within each line's azimuth range: a cheap pre-filter on the raw azimuths (widened for
    # rounding), then the exact test on the few that pass — the same boxes as testing all of them
    order = np.argsort(ph, kind="stable")  # the boxes by raw azimuth: each line's range is one or two slices
    ph_sorted = ph[order]
    a = wrap_pi(pcs + lo - 1e-9)
    b = wrap_pi(pcs + hi + 1e-9)
    ia, ib = np.searchsorted(ph_sorted, a, "left"), np.searchsorted(ph_sorted, b, "right")
    mode = np.where(hi - lo >= np.pi, 0, np.where(a <= b, 1, 2)).astype(np.int64)
    # every kept box's bin lies between its line's first and last held one (r within [lo, hi])
    in_bins, bounds = _kernels.held_bin_boxes(ph, order, pcs, lo, hi, ia.astype(np.int64), ib.astype(np.int64),
                                              mode, k0, held, held_at.astype(np.int64), BEHIND_BIN_RAD)
    for j, i in enumerate(use):
        sel = in_bins[bounds[j]:bounds[j + 1]]
        if not len(sel):
            continue
        n, off = normals[j]
        s = ctr[sel] @ n - off
        behind = s < -margin_m
        if z is not None and np.any(behind):
            top = float(np.max(z[prims[j]]))
            over = np.zeros(len(sel), dtype=bool)
            nb = ctr[sel[behind]] @ n
            over[behind] = z[sel[behind]] * (off / nb) > top + 0.1
            behind &= ~over
            n_sel = len(sel) - int(np.count_nonzero(over))
            out[i] = np.count_nonzero(behind) / n_sel if n_sel else 0.0
            continue
        out[i] = np.count_nonzero(behind) / len(sel)  # the share: the mean of the booleans
    return out


#: :func:`corner_returns`: the ends of a line (this share of its boxes, by position along it), the least number
#: of its boxes, the robust standard deviations and the least distance (m) off the middle's line that mark an end
#: box as another wall's
TRIM_END = 0.1
TRIM_MIN_BOXES = 20
TRIM_SIGMAS = 4.0
TRIM_MIN_M = 0.1


def corner_returns(q: np.ndarray, alpha: float, peak_fraction: float) -> np.ndarray | None:
    """(N,) which of a line's peak-support boxes ``q`` (N, 2; the line's normal direction ``alpha``) are returns
    of another wall at its ends, or None when there are too few to tilt the line.

    At a building's corner the perpendicular wall's returns near the corner fall in the line's iHT cells: they lie
    at the line's end, off its line by up to a cell, all on one side, and a few of them tilt a short wall's peak
    line beyond the bounds (found on random box worlds of the paper preset, seeds 132088829 and 1310150277: a 5 m
    wall of 35-40 boxes, 9 + 4 of them on the walls at its two corners; and on the Kaiserslautern seed-1 drive of
    `make reproduce`, frame 255: 8 of 218). The middle of the line (all but ``TRIM_END`` of the boxes at each end,
    along it) gives the wall's total-least-squares line and its spread (1.4826 × the median absolute deviation);
    an end box more than ``TRIM_SIGMAS`` spreads and ``TRIM_MIN_M`` off that line is another wall's. They count
    when there are more than the peak rule tolerates (1 − ``peak_fraction`` of the boxes). A straight wall's
    noise seldom reaches that far (``tests/test_corner_trim.py``)."""
    q = np.ascontiguousarray(q, dtype=np.float64)
    bad, fired = corner_returns_many(q, [np.arange(len(q))], np.array([alpha]), peak_fraction)
    return bad if fired[0] else None


def corner_returns_many(centre: np.ndarray, supports: list[np.ndarray], alphas: np.ndarray,
                        peak_fraction: float) -> tuple[np.ndarray, np.ndarray]:
    """:func:`corner_returns` of many lines in one compiled call: line i's peak support is ``centre[supports[i]]``
    (centre (B, 2)). Returns (bad, fired): the mask over the concatenated supports and, per line, whether its
    marked boxes are to leave (the mask is False on the other lines' boxes)."""
    sizes = [len(q) for q in supports]
    flat = np.concatenate(supports).astype(np.int64, copy=False) if supports else np.zeros(0, dtype=np.int64)
    return _kernels.corner_returns_many(np.ascontiguousarray(centre[:, 0]), np.ascontiguousarray(centre[:, 1]),
                                        flat, np.r_[0, np.cumsum(sizes)].astype(np.int64),
                                        np.asarray(alphas, dtype=np.float64), float(peak_fraction), TRIM_END,
                                        TRIM_MIN_BOXES, TRIM_SIGMAS, TRIM_MIN_M)


def _tls_normal(d: np.ndarray) -> np.ndarray:
    """Unit normal of the total-least-squares line through centred points ``d`` (N, 2): the eigenvector of the
    smaller eigenvalue of their 2 × 2 scatter matrix, in closed form."""
    a, b, c = float(d[:, 0] @ d[:, 0]), float(d[:, 0] @ d[:, 1]), float(d[:, 1] @ d[:, 1])
    lam = 0.5 * (a + c) - float(np.hypot(0.5 * (a - c), b))
    u, v = np.array([b, lam - a]), np.array([lam - c, b])
    w = u if u @ u >= v @ v else v
    nw = float(np.hypot(w[0], w[1]))
    return w / nw if nw > 0.0 else np.array([1.0, 0.0])


#: a line counts as one another candidate facade could have given when more than this share of its peak
#: support lies in that facade's cluster (Eq. 4) and its [α_l] × [d_l] meets that facade's window
WINDOW_FIT_SHARE = 0.5


def _window_fits(lines: list[LocalLine], own: list[int], fp, alpha_wins: Interval, d_wins: Interval,
                 clusters: list[np.ndarray], n_boxes: int) -> list[np.ndarray]:
    """Per extracted line, the other candidate facades (map indices) whose iHT could have extracted that
    line too: most of its peak support lies in the facade's cluster (the boxes that can lie on it under the
    bounds, Eq. 4) and its [α_l] × [d_l] meets the facade's window. If the line's wall is such a facade's,
    the line names the wrong facade — so the line is ambiguous between them, whether or not that facade's
    own iHT found another (stronger) wall in its window. ``own``: each line's index into ``fp``."""
    if not lines or len(fp) < 2:
        return [np.zeros(0, dtype=np.int64) for _ in lines]
    prim = [np.asarray(ln.primary, dtype=np.int64) for ln in lines]
    n_prim, n_clu = [len(q) for q in prim], [len(c) for c in clusters]
    # built in compressed form directly (rows of P: the lines' primaries; columns of C: the clusters), the same
    # 0/1 matrices as from coordinates: the product counts each line's primary boxes in each cluster exactly
    P = sparse.csr_matrix((np.ones(sum(n_prim)), np.concatenate(prim), np.r_[0, np.cumsum(n_prim)]),
                          shape=(len(lines), n_boxes))
    C = sparse.csc_matrix((np.ones(sum(n_clu)), np.concatenate(clusters).astype(np.int64, copy=False),
                           np.r_[0, np.cumsum(n_clu)]), shape=(n_boxes, len(clusters)))
    inside = (P @ C).toarray() > WINDOW_FIT_SHARE * np.maximum(n_prim, 1)[:, None]
    la = Interval(np.array([float(ln.alpha.lo) for ln in lines]), np.array([float(ln.alpha.hi) for ln in lines]))
    ld = Interval(np.array([float(ln.d.lo) for ln in lines]), np.array([float(ln.d.hi) for ln in lines]))
    # angles meet on the circle: the half-widths add up to at least the wrapped distance of the mid-points
    gap = np.abs(wrap_pi(la.mid[:, None] - alpha_wins.mid[None, :]))
    a_meet = gap <= 0.5 * (la.hi - la.lo)[:, None] + 0.5 * (alpha_wins.hi - alpha_wins.lo)[None, :] + 1e-12
    d_meet = (ld.lo[:, None] <= d_wins.hi[None, :] + 1e-12) & (d_wins.lo[None, :] <= ld.hi[:, None] + 1e-12)
    fit = inside & a_meet & d_meet
    fit[np.arange(len(lines)), own] = False
    return [fp.ids[np.flatnonzero(row)] for row in fit]


#: lines sharing more than this fraction of the smaller support were extracted from the same boxes
SHARED_FRACTION = 0.1

#: ``hybrid.crossing_lines: alternatives``: a line that shares at least this fraction of its own support with a
#: non-parallel facade's line is that line's wall seen from both windows; a smaller share is a corner, whose
#: few boxes of the other wall may tilt the line beyond the bounds, so they leave it before it is extracted
#: again (measured on the reproduce drives: keeping them lost the truth in 2 of 900 OSM frames)
SAME_LINE_FRACTION = 0.5


def _support_overlap(lines: list[LocalLine], n_boxes: int, primary: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """(L, L) boxes shared by each pair of lines' supports (the diagonal: each support's size) and (L,) the
    sizes as floats; ``primary``: of their peak lines' supports instead."""
    sets = [np.asarray(ln.primary if primary else ln.support, dtype=np.int64) for ln in lines]
    sizes = [len(q) for q in sets]
    cols = np.concatenate(sets)
    # in compressed form directly: row i holds line i's support (the same matrix as from coordinates)
    M = sparse.csr_matrix((np.ones(len(cols), dtype=np.int32), cols, np.r_[0, np.cumsum(sizes)]),
                          shape=(len(lines), n_boxes))
    overlap = (M @ M.T).toarray()
    return overlap, np.diag(overlap).astype(float)


def _parallel_tolerance(fac) -> float:
    """How far two facades' directions may differ and still count as nearly parallel: twice the map's angle
    bound and a degree."""
    return 2.0 * fac.angle_bound_rad + np.deg2rad(1.0)


def _nearly_parallel(fac, fids: np.ndarray) -> np.ndarray:
    """(F, F) whether each pair of ``fac[fids]`` is nearly parallel (:func:`_parallel_tolerance`)."""
    a = fac.alpha[np.asarray(fids)]
    return np.abs(wrap_pi(a[:, None] - a[None, :])) <= _parallel_tolerance(fac)


def _resolve_shared(lines: list[LocalLine], fac, n_boxes: int, fits: list[np.ndarray] | None = None,
                    crossing: str = "drop", alternatives: list[int] | None = None,
                    crossing_share: str = "peak") -> tuple[list[Match], int]:
    """Resolve lines extracted from the same boxes (more than a tenth of the smaller support shared) for several
    facades.

    Shared boxes lie on one wall, which is one of the sharing lines' facades. A line sharing boxes with the line
    of a facade that is not nearly parallel to its own (beyond twice the map's angle bound and a degree) is
    ambiguous and not used. ``crossing_share="peak"`` (``hybrid.crossing_share``): only when their peak lines
    (``primary``) share boxes — the other hypotheses hulled into a support may cross another wall's boxes
    without the line being that wall's; nearly parallel lines group through any shared box of their supports
    either way. The other lines are grouped by sharing; a group of
    nearly parallel facades becomes one match whose constraint is the union of theirs (the hull of their lines,
    including the lines of parallel partners that were dropped as ambiguous, since the shared boxes may be those
    partners' walls); a group whose chain of parallel pairs spreads beyond the tolerance is not used either.
    (Before, one non-parallel pair anywhere in a chain of sharing lines dropped the whole chain.)

    ``crossing="alternatives"`` (``hybrid.crossing_lines``) keeps each of those unused lines as a match of its
    own line naming its own facade, the facades of every line it shares boxes with and the facades whose
    windows could have given it: the same assumption as a parallel group's (the shared boxes lie on one wall,
    which is one of the sharing lines' facades; a line a window could have given may be that facade's wall),
    so the match holds its true facade. A line sharing less than :data:`SAME_LINE_FRACTION` of its support with
    a non-parallel line is a corner: the shared boxes (the other wall's, at the corner) leave its support.
    Its line was extracted in its own facade's window, which need not hold another named facade's wall line
    (the peak may be cut off at the window's edge): the caller extracts it again over the union of the named
    facades' windows (:meth:`HybridPipeline._alternative_lines`; the indices of these matches go to
    ``alternatives``). A named facade whose direction fits no θ of the set leaves the
    match before Eq. 5 (``_fitting_facades``) and the position stage prunes the rest per sub-arc. Returns
    (matches, number of lines not used)."""
    if not lines:
        return [], 0
    overlap, size = _support_overlap(lines, n_boxes)
    share = overlap > SHARED_FRACTION * np.minimum(size[:, None], size[None, :])
    # with "peak" a crossing pair is one wall seen from two windows (or a corner) only when the peak lines share
    # boxes
    if crossing_share == "peak":
        ov_p, size_p = _support_overlap(lines, n_boxes, primary=True)
        peak_share = ov_p > SHARED_FRACTION * np.minimum(size_p[:, None], size_p[None, :])
    else:  # any shared box of the supports
        peak_share = share
    tol_a = _parallel_tolerance(fac)
    fid = np.array([ln.facade for ln in lines])
    a = fac.alpha[fid]
    parallel = _nearly_parallel(fac, fid)
    ambiguous = np.any(peak_share & ~parallel, axis=1)
    share &= parallel | peak_share
    if fits is None:
        fits = [np.zeros(0, dtype=np.int64) for _ in lines]
    # a line another candidate facade's window could have given: ambiguous between the two facades — not used
    # when that facade is not nearly parallel, one of the match's facades when it is
    for i, g in enumerate(fits):
        if len(g) and np.any(np.abs(wrap_pi(fac.alpha[g] - a[i])) > tol_a):
            ambiguous[i] = True
    keep = np.flatnonzero(~ambiguous)
    unused = list(np.flatnonzero(ambiguous))
    merging: list[tuple[tuple[int, ...], tuple[list[LocalLine], LocalLine]]] = []
    n_groups, label = (sparse.csgraph.connected_components(sparse.csr_matrix(share[np.ix_(keep, keep)]),
                                                           directed=False) if len(keep) else (0, keep))
    for g in range(n_groups):
        members = keep[label == g]
        spread = np.abs(wrap_pi(a[members][:, None] - a[members][None, :])).max()
        if spread > tol_a:
            unused.extend(members)
            continue
        usable = [i for i in members if not lines[i].claim_only]
        if not usable:
            continue
        # dropped lines sharing boxes with a member and parallel to every member: their walls are candidates
        extra = np.flatnonzero(ambiguous & np.any(share[:, members], axis=1) & np.all(parallel[:, members], axis=1))
        group = list(members) + list(extra)
        # the line belongs to one facade of the group, and any member's line may be the true one: hull them
        best = usable[int(np.argmax([lines[i].votes for i in usable]))]
        fitting = {int(f) for i in group for f in fits[i]
                   if abs(wrap_pi(fac.alpha[f] - fac.alpha[lines[best].facade])) <= tol_a}
        others = sorted(({int(fid[i]) for i in group} | fitting) - {lines[best].facade})
        merging.append(((lines[best].facade, *others), ([lines[i] for i in group], lines[best])))
    # every group's line at once (its pivot forms in one call)
    matches = [Match(f, ln) for (f, _), ln in zip(merging, _merge_many([g for _, g in merging]), strict=True)]
    if crossing != "alternatives":
        return matches, len(unused)
    dropped = 0
    for i in sorted(int(i) for i in unused):
        if lines[i].claim_only:
            dropped += 1
            continue
        cross = np.flatnonzero(share[i] & ~parallel[i])
        line = lines[i]
        corner = cross[overlap[i, cross] < SAME_LINE_FRACTION * size[i]]
        if len(corner):  # a corner: the few boxes it shares with the other wall's line leave it
            theirs = np.concatenate([lines[j].support for j in corner])
            line = replace(line, support=np.setdiff1d(line.support, theirs))
        others = sorted(({int(fid[j]) for j in np.flatnonzero(share[i])} | {int(f) for f in fits[i]})
                        - {int(fid[i])})
        if alternatives is not None:
            alternatives.append(len(matches))
        matches.append(Match((int(fid[i]), *others), line))
    return matches, dropped


#: scan indices of a match's primary support written per match (``match_sample``)
MATCH_SAMPLE = 16


def match_columns(fs: FeasibleSet, fac) -> dict[str, str]:
    """The frame's matches as text columns (docs/interval.md, *Extra columns*), for eval's association
    metrics; nothing here feeds back into the method.

    ``match_facades``: per match (``;``-separated) its facades (``|``-separated, the first the one its line
    was extracted for), each as its endpoints ``x1 y1 x2 y2`` in the map frame (m, 4 decimals) — an
    identity that does not depend on the order in which a map is loaded; ``match_support``: per match the
    number of boxes of its primary support; ``match_sample``: per match up to ``MATCH_SAMPLE`` scan indices
    (space-separated, evenly spread) of the returns of that support.
    """
    fac_txt, sup_txt, sample_txt = [], [], []
    for m in fs.matches:
        fac_txt.append("|".join(
            f"{fac.a1[f, 0]:.4f} {fac.a1[f, 1]:.4f} {fac.a2[f, 0]:.4f} {fac.a2[f, 1]:.4f}" for f in m.facades))
        prim = np.asarray(m.line.primary, dtype=np.int64)
        sup_txt.append(str(len(prim)))
        if len(prim) > MATCH_SAMPLE:
            prim = prim[np.linspace(0, len(prim) - 1, MATCH_SAMPLE).round().astype(np.int64)]
        sample_txt.append(" ".join(str(int(i)) for i in fs.boxes.index[prim]) if fs.boxes is not None else "")
    return {"match_facades": ";".join(fac_txt), "match_support": ";".join(sup_txt),
            "match_sample": ";".join(sample_txt)}


def _lm_options(h: HybridConfig) -> dict[str, float]:
    return {"damping": h.lm_initial_damping, "increase": h.lm_damping_increase, "max_damping": h.lm_max_damping}


def pipeline_variant(h: HybridConfig, orientation_splits: int, refine_angle_cell_deg: float,
                     **more: Any) -> HybridConfig:
    """``hybrid.*`` with a method's own orientation sub-arcs and line refinement (and any other ``hybrid``
    keys): how ``hybrid-track`` and ``hybrid-global`` configure their interval pipeline (the line pipeline,
    unless ``more`` names a ``contractor``: ``hybrid-track`` keeps ``hybrid.contractor``)."""
    hough = h.hough.model_copy(update={"refine_angle_cell_deg": refine_angle_cell_deg})
    return h.model_copy(update={"orientation_splits": orientation_splits, "hough": hough, "contractor": "lines",
                                **more})


def _cache(ctx: MethodContext) -> OrderedDict:
    return ctx.extra.setdefault("_hybrid_sets", OrderedDict())


class _IntervalMethod(Localizer):
    requires = frozenset({"scan", "prior", "map"})
    stages = STAGES
    extra_columns = ("matches", "candidates", "boxes", "ambiguous", "see_through", "relaxed", "suspects",
                     "lm_iterations",
                     "lm_cost", "match_facades", "match_support", "match_sample", "grid_beams", "grid_kept")

    def __init__(self, ctx: MethodContext, rng: np.random.Generator) -> None:
        super().__init__(ctx, rng)
        cfg = self._hybrid_config(ctx)
        self.pipeline = HybridPipeline(ctx.map, ctx.sensor, cfg,
                                       grid=getattr(ctx, "occupancy", None) if cfg.contractor == "grid" else None)
        self._reused = 0.0
        # methods share a frame's set only when their pipelines are configured alike
        self._settings = self.pipeline.cfg.model_dump_json()

    @classmethod
    def _hybrid_config(cls, ctx: MethodContext) -> HybridConfig:
        """The interval pipeline's settings for this method (``hybrid`` and ``unbounded``: ``hybrid.*``)."""
        return ctx.config.hybrid

    def _feasible(self, frame: Frame) -> FeasibleSet:
        """The feasible set of a frame, shared between ``hybrid`` and ``unbounded`` in the same process."""
        cache = _cache(self.ctx)
        key = (frame.index, frame.timestamp_s, self._settings)
        self._reused = 0.0
        if key in cache:
            fs = cache[key]
            self._reused = float(sum(fs.stages.values()))
            return fs
        fs = self.pipeline.refined_set(frame)
        cache[key] = fs
        while len(cache) > 4:
            cache.popitem(last=False)
        return fs

    def _extra(self, fs: FeasibleSet, iters: int = 0, cost: float = float("nan")) -> dict[str, Any]:
        return {
            REUSED_KEY: self._reused,
            "matches": len(fs.matches),
            "candidates": fs.candidates,
            "boxes": len(fs.boxes) if fs.boxes is not None else 0,
            "ambiguous": fs.dropped_ambiguous,
            "see_through": fs.see_through,
            "relaxed": fs.relaxed,
            "suspects": fs.suspects,
            "lm_iterations": iters,
            "lm_cost": cost,
            **match_columns(fs, self.pipeline.map.facades),
            "grid_beams": fs.grid_beams,
            "grid_kept": fs.grid_kept,
        }


class HybridLocalizer(_IntervalMethod):
    """Interval localization + bounded Levenberg–Marquardt inside the feasible set."""

    name = "hybrid"

    def process(self, frame: Frame) -> Estimate:
        fs = self._feasible(frame)
        stages = dict(fs.stages)
        if fs.status == "no_facades":
            stages["optimize"] = 0.0
            return prior_estimate(fs.prior, frame, status="no_facades", stages=stages, extra=self._extra(fs))
        if fs.status == "empty_set":
            stages.setdefault("polygon", 0.0)
            stages["optimize"] = 0.0
            return Estimate(frame.index, frame.timestamp_s, "empty_set", stages=stages, extra=self._extra(fs),
                            message="measurements inconsistent with the map under the stated bounds")
        t0 = time.perf_counter()
        if fs.grid_estimate is not None:  # hybrid.contractor: grid: the set's maximum-consensus pose
            res = LMResult(fs.grid_estimate, float("nan"), 0, 0)
        else:
            res = self.pipeline.bounded_estimate(fs, self.ctx.config.hybrid.lm_cost == "map-error")
            stages["optimize"] = time.perf_counter() - t0
        lo = fs.theta.normalized()
        return Estimate(
            frame.index, frame.timestamp_s, "ok",
            x=float(fs.origin[0] + res.p[0]), y=float(fs.origin[1] + res.p[1]), yaw=float(wrap_pi(res.p[2])),
            theta_lo=lo.lo, theta_hi=lo.hi,
            polygon=Polygon(fs.polygon + fs.origin),
            stages=stages, extra=self._extra(fs, res.iterations, res.cost),
        )


class UnboundedLocalizer(_IntervalMethod):
    """The same association, the paper's least squares (Eq. 11, whatever ``hybrid.lm_cost``), solved by plain LM
    without the bounds: the paper's comparison (Tables I–III)."""

    name = "unbounded"

    def process(self, frame: Frame) -> Estimate:
        fs = self._feasible(frame)
        stages = dict(fs.stages)
        if not fs.matches:
            stages["optimize"] = 0.0
            est = prior_estimate(fs.prior, frame, status="no_facades", stages=stages, extra=self._extra(fs))
            return Estimate(**{**est.__dict__, "polygon": None, "theta_lo": float("nan"), "theta_hi": float("nan")})
        t0 = time.perf_counter()
        if fs.status == "ok":
            theta_iv = fs.theta.to_interval_near(fs.prior.yaw)
            c = polygon_centroid(fs.polygon)
            p0 = np.array([c[0], c[1], float(theta_iv.mid)])
        else:  # the set is empty, but the association exists: start from the prior
            p0 = np.array([0.0, 0.0, fs.prior.yaw])
        h = self.ctx.config.hybrid
        res = unbounded_lm(self.pipeline.problem(fs, p0), p0, max_iterations=h.lm_max_iterations,
                           solver=h.unbounded_solver, **_lm_options(h) if h.unbounded_solver == "lm" else {})
        stages["optimize"] = time.perf_counter() - t0
        return Estimate(
            frame.index, frame.timestamp_s, "ok",
            x=float(fs.origin[0] + res.p[0]), y=float(fs.origin[1] + res.p[1]), yaw=float(wrap_pi(res.p[2])),
            stages=stages, extra=self._extra(fs, res.iterations, res.cost),
        )
