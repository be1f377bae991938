"""``mcl``: Monte Carlo localization, the interval paper's baseline (§VII).

As the paper sets it up: ``particles`` (400) drawn uniformly in the *first* frame's prior box × yaw interval;
each frame the particles are moved with the odometry motion model (:mod:`.motion`), weighted with the
likelihood field of the building map (:mod:`.likelihood`) for the projected, subsampled scan
(:mod:`hybridloc_cli.features.scan2d`), and resampled with the low-variance sampler (:mod:`.particles`)
when the effective sample size falls below ``resample_ess_fraction``·N. The estimate is the weighted mean of
the particles after resampling (circular mean for the yaw). Later priors are not used (MCL tracks from the
first one), so a filter that converged on a wrong mode stays there — the behaviour the paper compares
against.

Weights are carried across frames (w ← w·p(z | x)) and only reset by resampling. The filter works in a local
frame (the map minus the first prior's centre, rounded to 1 m) and writes absolute coordinates.
"""

from __future__ import annotations

import logging
import time

import numpy as np

from ..config.methods import MCLConfig
from ..features.scan2d import Beams, project_scan, subsample_beams
from ..types import Estimate, Frame
from .base import Localizer, MethodContext
from .likelihood import LikelihoodField, LikelihoodParams
from .motion import sample_odometry
from .particles import (
    effective_sample_size,
    normalize_log_weights,
    systematic_resample,
    uniform_poses,
    weighted_mean_pose,
)

log = logging.getLogger(__name__)


def scan_beams(frame: Frame, ctx: MethodContext, cfg) -> Beams:
    """The frame's scan projected (nearest return per azimuth bin in the height band) and subsampled to
    ``cfg.beams`` beams (``cfg``: a :class:`~hybridloc_cli.config.methods.LikelihoodConfig`)."""
    beams = project_scan(
        frame.scan,
        mount_height_m=ctx.sensor.mount_height_m,
        height_band_m=cfg.height_band_m,
        azimuth_bins=cfg.azimuth_bins,
        min_range_m=cfg.min_range_m,
        max_range_m=cfg.max_range_m,
    )
    return subsample_beams(beams, cfg.beams)


class MCLLocalizer(Localizer):
    """Monte Carlo localization in a building map; see the module docstring."""

    name = "mcl"
    requires = frozenset({"scan", "prior", "odometry", "map"})
    stages = ("scan", "predict", "weight", "resample")
    extra_columns = ("ess", "beams", "resampled")
    stateful = True

    def __init__(self, ctx: MethodContext, rng: np.random.Generator) -> None:
        super().__init__(ctx, rng)
        self.cfg: MCLConfig = ctx.config.mcl
        self.params = LikelihoodParams.from_config(self.cfg.likelihood)
        self.origin: np.ndarray | None = None
        self.field: LikelihoodField | None = None
        self.particles: np.ndarray | None = None  # (N, 3) local frame
        self.weights: np.ndarray | None = None  # (N,)

    def _initialise(self, frame: Frame) -> None:
        p = frame.prior
        if p is None:
            raise ValueError(
                f"frame {frame.index}: mcl draws its particles in a prior, and this frame has none"
            )
        self.origin = np.array([round(p.x), round(p.y)], dtype=float)
        lc = self.cfg.likelihood
        self.field = LikelihoodField.from_map(
            self.ctx.map, self.params, self.origin, tile_cells=lc.tile_cells, max_tiles=lc.max_tiles
        )
        xmin, ymin, xmax, ymax = p.box()
        box = (xmin - self.origin[0], ymin - self.origin[1], xmax - self.origin[0], ymax - self.origin[1])
        n = self.cfg.particles
        self.particles = uniform_poses(n, box, p.yaw, p.yaw_radius_rad, self.rng)
        self.weights = np.full(n, 1.0 / n)

    def process(self, frame: Frame) -> Estimate:
        times: dict[str, float] = {}
        t0 = time.perf_counter()
        first = self.particles is None
        if first:
            self._initialise(frame)
        beams = scan_beams(frame, self.ctx, self.cfg.likelihood)
        xy = beams.xy()
        t1 = time.perf_counter()
        times["scan"] = t1 - t0
        # predict: move every particle with the sampled odometry motion model
        if not first:
            if frame.odometry is None:
                log.warning("mcl: frame %d has no odometry; particles are not moved", frame.index)
            else:
                self.particles = sample_odometry(
                    self.particles, frame.odometry.delta, self.cfg.motion.alphas, self.rng
                )
        t2 = time.perf_counter()
        times["predict"] = t2 - t1
        # weight: likelihood field of the map (tiles around the cloud are built on demand)
        if len(xy):
            reach = float(np.max(np.abs(xy))) if len(xy) else 0.0
            lo = self.particles[:, :2].min(axis=0) - reach
            hi = self.particles[:, :2].max(axis=0) + reach
            self.field.ensure(lo[0], lo[1], hi[0], hi[1])
            ll = self.field.log_likelihood(self.particles, xy)
            with np.errstate(divide="ignore"):
                log_w = np.log(self.weights)
            self.weights = normalize_log_weights(log_w + ll)
        t3 = time.perf_counter()
        times["weight"] = t3 - t2
        # resample when the effective sample size is low; estimate = weighted mean after resampling
        ess = effective_sample_size(self.weights)
        resampled = ess < self.cfg.resample_ess_fraction * len(self.weights)
        if resampled:
            idx = systematic_resample(self.weights, self.rng)
            self.particles = self.particles[idx]
            self.weights = np.full(len(idx), 1.0 / len(idx))
        mean = weighted_mean_pose(self.particles, self.weights)
        times["resample"] = time.perf_counter() - t3
        return Estimate(
            frame=frame.index,
            timestamp_s=frame.timestamp_s,
            status="ok",
            x=float(mean[0] + self.origin[0]),
            y=float(mean[1] + self.origin[1]),
            yaw=float(mean[2]),
            stages=times,
            extra={"ess": ess, "beams": len(xy), "resampled": bool(resampled)},
        )
