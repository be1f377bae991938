"""``amcl``: adaptive Monte Carlo localization, the fusion paper's baseline (Table 1: differential-drive
motion model, likelihood field, up to 10 000 particles), after nav2_amcl.

Per frame (:meth:`AMCLLocalizer.process`):

1. accumulate the frame's odometry; the filter **updates** only when the accumulated motion exceeds
   ``update_min_d`` (m) or ``update_min_a`` (rad) since the last update (nav2's ``update_min_d/a``);
   otherwise the estimate is the last one composed with the accumulated odometry;
2. **predict**: every particle moved by the accumulated increment with the sampled odometry motion model
   (:func:`~hybridloc_cli.methods.motion.sample_odometry`, shared with ``mcl``);
3. **weight** with the likelihood field (:mod:`.likelihood`, shared with ``mcl``): of the occupancy grid's
   wall cells (indoors, nav2's map likelihood field) or of the building map's facades (outdoors, tiled); the
   scan's log-likelihood (the sum over its beams, nav2's ``likelihood_field_prob``) is multiplied by
   ``likelihood_exponent`` (≤ 1: the beams' errors are correlated — people, clutter, map errors — and the full
   product lets a group of them move the filter with certainty; docs/indoor.md measures it on the corrected
   logs). With ``do_beamskip`` (nav2's beam skipping, once converged) the beams that end within
   ``beam_skip_distance`` of the map for at most ``beam_skip_threshold`` of the particles are left out, unless
   at least ``beam_skip_error_threshold`` of the beams are;
4. **recovery**: short- and long-term averages of the measurement likelihood, ``w_fast`` and ``w_slow``
   (Thrun et al. 2005, Table 8.3, Augmented MCL); after resampling, a share ``max(0, 1 − w_fast/w_slow)`` of
   the particles is replaced by poses drawn uniformly in free space (occupancy) or in the frame's prior box
   (building maps). The averaged likelihood is the per-beam geometric mean ``exp(mean log p)`` of each
   particle's scan likelihood so that it stays in floating-point range (nav2 uses a sum of cubed beam
   probabilities instead, for the same reason);
5. **KLD resampling** every ``resample_interval`` updates (Fox 2003, "Adapting the sample set size using
   KL-distance sampling"): candidates are drawn i.i.d. from the weights; the set is the shortest prefix of
   ``n`` candidates with ``n ≥ (k − 1)/(2ε) · (1 − 2/(9(k−1)) + √(2/(9(k−1))) z)³`` where k is the number
   of histogram bins (``kld_bin_m``², ``kld_bin_deg``) that prefix occupies, clamped to
   [``min_particles``, ``max_particles``] — computed for every prefix at once (cumulative count of first
   occurrences), not sample by sample;
6. **estimate**: the weighted mean of the heaviest cluster (``estimate = "cluster"``: the heaviest KLD bin
   and every particle within ``cluster_radius_m`` of its mean; nav2 reports its heaviest cluster), or of all
   particles (``"mean"``).

The first frame's prior initialises the particles uniformly in its box × yaw interval (``init_particles``,
default ``max_particles``). **Global initialisation** (nav2's ``global_localization`` service): when the run
has no prior (the CMU Wean logs) or ``global_init`` is set, the first particles are drawn uniformly over the
free cells of the occupancy grid (uniform position within the cell, uniform yaw); KLD resampling then shrinks
the set as the filter converges. It needs an occupancy grid (a building map has no bounded free space).
The filter works in a local frame (map minus the first prior's centre, or the grid's centre, rounded to
1 m) and writes absolute coordinates.

Besides the pose, each frame reports ``spread_m`` — the weighted RMS distance of *all* particles from their
weighted mean at the last update (the convergence of a global localization: tens of metres while the set
covers the map, decimetres once it has one mode; ``std_m`` is the same for the heaviest cluster only) — and
``beam_ll``, the mean per-beam log-likelihood of this frame's scan at the reported estimate under the
filter's own likelihood field (how well the estimate explains the scan: ``log(z_hit·N(0; σ_hit) +
z_rand/z_max)`` for beams ending on a wall, ``log(z_rand/z_max)`` for beams ≥ ``max_distance_m`` from
every wall).
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass

import numpy as np
from scipy.stats import norm

from ..config.methods import AMCLConfig
from ..types import Estimate, Frame, wrap_angle
from .base import Localizer, MethodContext
from .likelihood import BeamModel, LikelihoodField, LikelihoodParams
from .mcl import scan_beams
from .motion import compose, sample_odometry
from .particles import effective_sample_size, normalize_log_weights, uniform_poses, weighted_mean_pose

log = logging.getLogger(__name__)


def kld_bound(k: np.ndarray, pf_err: float, pf_z: float) -> np.ndarray:
    """Fox's KLD sample bound for k occupied bins (array-valued; k ≤ 1 gives 1).

    ``n = (k − 1)/(2ε) · (1 − 2/(9(k − 1)) + √(2/(9(k − 1))) · z_{1−δ})³`` (Fox 2003, Eq. 13), with
    ε = ``pf_err`` and z the standard normal quantile of ``pf_z``.
    """
    k = np.asarray(k, dtype=float)
    z = float(norm.ppf(pf_z))
    km1 = np.maximum(k - 1.0, 1e-12)
    a = 2.0 / (9.0 * km1)
    n = km1 / (2.0 * pf_err) * (1.0 - a + np.sqrt(a) * z) ** 3
    return np.where(k <= 1, 1.0, n)


def pose_bins(poses: np.ndarray, bin_m: float, bin_rad: float) -> np.ndarray:
    """(N,) int64 histogram bin id of each pose (x, y, yaw) for bins bin_m × bin_m × bin_rad."""
    ix = np.floor(poses[:, 0] / bin_m).astype(np.int64)
    iy = np.floor(poses[:, 1] / bin_m).astype(np.int64)
    it = np.floor((wrap_angle(poses[:, 2]) + np.pi) / bin_rad).astype(np.int64)
    # pack into one integer (offsets keep the fields positive for maps up to ±2^20 bins)
    return ((ix + (1 << 20)) << 42) | ((iy + (1 << 20)) << 21) | it


def kld_sample(
    poses: np.ndarray,
    weights: np.ndarray,
    cfg: AMCLConfig,
    rng: np.random.Generator,
) -> tuple[np.ndarray, int]:
    """KLD-sampling resampling (see the module docstring, step 5).

    Parameters
    ----------
    poses
        (N, 3) particles (x m, y m, yaw rad).
    weights
        (N,) normalised weights.

    Returns
    -------
    ((n, 3) resampled particles with uniform weights, number of occupied bins k)
    """
    m = int(cfg.max_particles)
    cand = rng.choice(len(poses), size=m, p=weights)
    new = poses[cand]
    bins = pose_bins(new, cfg.kld_bin_m, np.deg2rad(cfg.kld_bin_deg))
    _, first = np.unique(bins, return_index=True)
    is_first = np.zeros(m, dtype=bool)
    is_first[first] = True
    k = np.cumsum(is_first)  # bins occupied by the first j + 1 candidates
    bound = np.clip(kld_bound(k, cfg.pf_err, cfg.pf_z), cfg.min_particles, cfg.max_particles)
    enough = np.flatnonzero(np.arange(1, m + 1) >= bound)
    n = int(enough[0]) + 1 if len(enough) else m
    return new[:n].copy(), int(k[n - 1])


def tempering_exponent(log_w: np.ndarray, ll: np.ndarray, ess_fraction: float, iterations: int = 30) -> float:
    """The largest exponent β ∈ [0, 1] whose tempered update ``w ∝ w₀ · p(z | x)^β`` keeps an effective sample
    size of at least ``ess_fraction`` · N (adaptive likelihood tempering; 1 when the full update already does).

    A scan of 60 beams multiplies independent beam likelihoods: over a particle set spread across a whole
    building it singles out one particle (ESS ≈ 1), whichever happens to lie nearest to *a* matching place —
    the filter collapses before the scans that tell corridors apart have been seen. Tempering spends only
    as much of the scan's evidence as the particle set can represent; the exponent is found by bisection
    (ESS falls monotonically with β for these weights in practice).

    Parameters
    ----------
    log_w
        (N,) current log-weights (−inf allowed).
    ll
        (N,) log-likelihood of the scan at each particle.
    ess_fraction
        Target share of effective particles, in (0, 1).
    iterations
        Bisection steps (β to 2^−iterations).

    References
    ----------
    Jasra, Stephens, Doucet & Tsagaris, "Inference for Lévy-driven stochastic volatility models via adaptive
    sequential Monte Carlo", Scand. J. Statist. 38 (2011) — β chosen so that the ESS meets a target;
    Deutscher, Blake & Reid, "Articulated body motion capture by annealed particle filtering", CVPR 2000.
    """
    n = len(ll)

    def ess(beta: float) -> float:
        w = normalize_log_weights(log_w + beta * ll)
        return effective_sample_size(w) / n

    if ess(1.0) >= ess_fraction:
        return 1.0
    lo, hi = 0.0, 1.0
    for _ in range(int(iterations)):  # bisection steps, not a loop over particles
        mid = 0.5 * (lo + hi)
        if ess(mid) >= ess_fraction:
            lo = mid
        else:
            hi = mid
    return lo


def particle_spread(poses: np.ndarray, weights: np.ndarray) -> float:
    """Weighted RMS distance (m) of the particles' positions from their weighted mean position.

    Parameters
    ----------
    poses
        (N, 3) particles (x m, y m, yaw rad).
    weights
        (N,) weights (normalised or not).
    """
    w = np.asarray(weights, dtype=float)
    w = w / w.sum()
    m = w @ poses[:, :2]
    d = poses[:, :2] - m
    return float(np.sqrt(w @ np.einsum("nd,nd->n", d, d)))


@dataclass(frozen=True)
class ClusterEstimate:
    """Estimate of a particle set: pose (3,), the weight share of the cluster it comes from, its weighted
    position standard deviation (m)."""

    pose: np.ndarray
    weight: float
    std_m: float


def cluster_estimate(poses: np.ndarray, weights: np.ndarray, cfg: AMCLConfig) -> ClusterEstimate:
    """The heaviest cluster's weighted mean (``cfg.estimate == "cluster"``) or the overall weighted mean."""
    w = weights / weights.sum()
    if cfg.estimate == "mean":
        mean = weighted_mean_pose(poses, w)
        sel = np.ones(len(w), dtype=bool)
    else:
        bins = pose_bins(poses, cfg.kld_bin_m, np.deg2rad(cfg.kld_bin_deg))
        uniq, inv = np.unique(bins, return_inverse=True)
        mass = np.bincount(inv, weights=w, minlength=len(uniq))
        top = int(np.argmax(mass))
        seed = inv == top
        centre = weighted_mean_pose(poses[seed], w[seed])
        d = np.hypot(poses[:, 0] - centre[0], poses[:, 1] - centre[1])
        dyaw = np.abs(wrap_angle(poses[:, 2] - centre[2]))
        sel = (d <= cfg.cluster_radius_m) & (dyaw <= 3 * np.deg2rad(cfg.kld_bin_deg))
        sel |= seed
        mean = weighted_mean_pose(poses[sel], w[sel])
    ws = w[sel] / w[sel].sum()
    var = ws @ ((poses[sel, 0] - mean[0]) ** 2 + (poses[sel, 1] - mean[1]) ** 2)
    return ClusterEstimate(mean, float(w[sel].sum()), float(np.sqrt(var)))


class AMCLLocalizer(Localizer):
    """Adaptive MCL on an occupancy grid or a building map; see the module docstring."""

    name = "amcl"
    requires = frozenset({"scan", "prior", "odometry", "map"})
    stages = ("scan", "predict", "weight", "resample")
    extra_columns = (
        "particles",
        "kld_bins",
        "updated",
        "confidence",
        "ess_fraction",
        "std_m",
        "spread_m",
        "converged",
        "beta",
        "beam_ll",
        "global_init",
        "location",
    )
    stateful = True

    @classmethod
    def applicable(cls, ctx: MethodContext) -> bool:
        """Scan, odometry and a map, and either priors or an occupancy grid to initialise globally in."""
        if super().applicable(ctx):
            return True
        # no priors: global initialisation over the occupancy grid's free space
        have = set(ctx.provides) | ({"map"} if ctx.map is not None else set())
        return ctx.occupancy is not None and cls.requires - {"prior"} <= have

    def __init__(self, ctx: MethodContext, rng: np.random.Generator) -> None:
        super().__init__(ctx, rng)
        self.cfg: AMCLConfig = self.config_section(ctx)
        self.origin: np.ndarray | None = None
        self.field: LikelihoodField | None = None
        self.particles: np.ndarray | None = None
        self.weights: np.ndarray | None = None
        self.pending = np.zeros(3)  # odometry accumulated since the last filter update (in that frame)
        self.w_slow = 0.0
        self.w_fast = 0.0
        self.updates = 0
        self.last = None  # ClusterEstimate of the last update (local frame)
        self.ess_fraction = 1.0  # effective sample size / N of the last update, before resampling
        self.spread_m = float("nan")  # RMS distance of all particles from their mean at the last update
        self.global_init = False
        self.converged = False  # the particles' spread has fallen below converged_spread_m
        self.beta = 1.0  # likelihood exponent of the last update (< 1: tempered, global localization)
        self.beams_skipped = 0  # beams left out by beam skipping in the last update
        self.beam_model: BeamModel | None = None  # laser_model_type: beam
        self._free_xy: np.ndarray | None = None

    @classmethod
    def config_section(cls, ctx: MethodContext) -> AMCLConfig:
        return ctx.config.amcl

    # ---- set-up --------------------------------------------------------------------------------------
    def _make_field(self) -> LikelihoodField:
        lc = self.cfg.likelihood
        grid = self.ctx.occupancy
        if grid is not None:
            # free cells (recovery particles, global initialisation), local frame
            r, c = np.nonzero(grid.free)
            self._free_xy = grid.cell_to_world(r, c) - self.origin
        if grid is not None and abs(grid.origin[2]) < 1e-9:
            params = LikelihoodParams(
                resolution_m=grid.resolution_m,
                sigma_hit_m=lc.sigma_hit_m,
                z_hit=lc.z_hit,
                z_rand=lc.z_rand,
                max_distance_m=lc.max_distance_m,
                z_max_m=lc.max_range_m,
            )
            corner = (grid.origin[0] - self.origin[0], grid.origin[1] - self.origin[1])
            if self.cfg.laser_model_type == "beam":
                self.beam_model = BeamModel(
                    grid.walls, corner, grid.resolution_m, sigma_hit_m=lc.sigma_hit_m, z_hit=lc.z_hit,
                    z_short=self.cfg.z_short, z_max=self.cfg.z_max, z_rand=lc.z_rand,
                    lambda_short=self.cfg.lambda_short, max_range_m=lc.max_range_m,
                )
            return LikelihoodField.from_occupancy(grid.walls, corner, params)
        if self.cfg.laser_model_type == "beam":
            raise ValueError(
                f"{self.name}.laser_model_type: beam needs an unrotated occupancy grid to ray-cast in (--map a ROS "
                "map_server YAML or a beesoft .dat, or a laser log's map); use likelihood_field with building maps"
            )
        params = LikelihoodParams.from_config(lc)
        return LikelihoodField.from_map(
            self.ctx.map, params, self.origin, tile_cells=lc.tile_cells, max_tiles=lc.max_tiles
        )

    def _initialise(self, frame: Frame) -> None:
        """The first particle set: uniform in the first prior, or over the grid's free space (global)."""
        p = frame.prior
        n = int(self.cfg.init_particles or self.cfg.max_particles)
        self.global_init = bool(self.cfg.global_init or p is None)
        if self.global_init:
            grid = self.ctx.occupancy
            if grid is None:
                why = "amcl.global_init is set" if p is not None else "this frame has no prior"
                raise ValueError(
                    f"frame {frame.index}: {self.name} needs an occupancy grid (--map a ROS map_server YAML or "
                    f"a beesoft .dat) to initialise globally ({why})"
                )
            xmin, ymin, xmax, ymax = grid.bounds
            self.origin = np.array([round((xmin + xmax) / 2), round((ymin + ymax) / 2)], dtype=float)
            self.field = self._make_field()
            if not len(self._free_xy):
                raise ValueError(f"{grid.source}: the occupancy grid has no free cell to draw particles in")
            self.particles = self._random_poses(n, frame)
        else:
            self.origin = np.array([round(p.x), round(p.y)], dtype=float)
            self.field = self._make_field()
            xmin, ymin, xmax, ymax = p.box()
            box = (xmin - self.origin[0], ymin - self.origin[1], xmax - self.origin[0], ymax - self.origin[1])
            self.particles = uniform_poses(n, box, p.yaw, p.yaw_radius_rad, self.rng)
        self.weights = np.full(n, 1.0 / n)

    def _random_poses(self, n: int, frame: Frame) -> np.ndarray:
        """Recovery particles: uniform over free cells (occupancy) or in the frame's prior box."""
        if self._free_xy is not None and len(self._free_xy):
            idx = self.rng.integers(0, len(self._free_xy), n)
            jitter = (self.rng.random((n, 2)) - 0.5) * self.ctx.occupancy.resolution_m
            xy = self._free_xy[idx] + jitter
            return np.column_stack([xy, self.rng.uniform(-np.pi, np.pi, n)])
        p = frame.prior
        xmin, ymin, xmax, ymax = p.box()
        box = (xmin - self.origin[0], ymin - self.origin[1], xmax - self.origin[0], ymax - self.origin[1])
        return uniform_poses(n, box, p.yaw, p.yaw_radius_rad, self.rng)

    # ---- filter steps ----------------------------------------------------------------------------------
    def _weight(self, xy: np.ndarray) -> np.ndarray:
        """Multiply the weights by the scan likelihood; returns each particle's per-beam mean
        log-likelihood."""
        if len(xy) == 0:
            return np.zeros(len(self.particles))
        if self.field._source is not None:
            reach = float(np.max(np.abs(xy)))
            lo = self.particles[:, :2].min(axis=0) - reach
            hi = self.particles[:, :2].max(axis=0) + reach
            self.field.ensure(lo[0], lo[1], hi[0], hi[1])
        ll = self._scan_log_likelihood(xy)
        # the weighting likelihood: the independent-beam product raised to likelihood_exponent (≤ 1)
        ll_w = self.cfg.likelihood_exponent * ll
        with np.errstate(divide="ignore"):
            log_w = np.log(self.weights)
        self.beta = 1.0
        if self.global_init and not self.converged and self.cfg.global_temper_ess > 0:
            self.beta = tempering_exponent(log_w, ll_w, self.cfg.global_temper_ess)
        self.weights = normalize_log_weights(log_w + self.beta * ll_w)
        return ll / len(xy)

    def _scan_log_likelihood(self, xy: np.ndarray) -> np.ndarray:
        """(N,) scan log-likelihood of each particle; with ``do_beamskip`` (nav2's beam skipping, once the
        set has converged) only over the beams whose end point lies within ``beam_skip_distance`` of the
        map for more than ``beam_skip_threshold`` of the particles — unless fewer than
        ``1 − beam_skip_error_threshold`` of the beams pass (then the set is likely wrong: all are used)."""
        cfg = self.cfg
        if self.beam_model is not None:
            self.beams_skipped = 0
            return self.beam_model.log_likelihood(self.particles, xy)
        if not (cfg.do_beamskip and self.converged):
            self.beams_skipped = 0
            return self.field.log_likelihood(self.particles, xy)
        pts = self.field.beam_points(self.particles, xy)
        agree = (self.field.distance(pts) < cfg.beam_skip_distance).mean(axis=0) > cfg.beam_skip_threshold
        skipped = int((~agree).sum())
        if skipped >= cfg.beam_skip_error_threshold * len(agree):
            agree[:] = True
        self.beams_skipped = int((~agree).sum())
        return self.field.log_prob(pts[:, agree]).sum(axis=1, dtype=float)

    def _recovery_update(self, mean_ll: np.ndarray) -> float:
        """Update w_slow / w_fast with this scan's average likelihood; returns the share to replace."""
        w_avg = float(np.mean(np.exp(mean_ll)))
        a_s, a_f = self.cfg.recovery_alpha_slow, self.cfg.recovery_alpha_fast
        if a_s <= 0 or a_f <= 0:
            return 0.0
        if self.w_slow == 0.0:
            self.w_slow, self.w_fast = w_avg, w_avg
        else:
            self.w_slow += a_s * (w_avg - self.w_slow)
            self.w_fast += a_f * (w_avg - self.w_fast)
        return max(0.0, 1.0 - self.w_fast / self.w_slow) if self.w_slow > 0 else 0.0

    def _resample(self, frame: Frame, p_random: float) -> int:
        self.particles, k = kld_sample(self.particles, self.weights, self.cfg, self.rng)
        n = len(self.particles)
        n_rand = int(self.rng.binomial(n, min(p_random, 1.0))) if p_random > 0 else 0
        if n_rand:
            self.particles[:n_rand] = self._random_poses(n_rand, frame)
        self.weights = np.full(n, 1.0 / n)
        return k

    def filter_update(self, frame: Frame, xy: np.ndarray, times: dict) -> dict:
        """Steps 2–6 for the accumulated motion; returns the extra columns of this update."""
        t1 = time.perf_counter()
        if np.any(self.pending != 0):
            self.particles = sample_odometry(self.particles, self.pending, self.cfg.motion.alphas, self.rng)
        self.pending = np.zeros(3)
        t2 = time.perf_counter()
        times["predict"] = t2 - t1
        mean_ll = self._weight(xy)
        p_random = self._recovery_update(mean_ll)
        t3 = time.perf_counter()
        times["weight"] = t3 - t2
        self.updates += 1
        est_before = cluster_estimate(self.particles, self.weights, self.cfg)
        self.ess_fraction = effective_sample_size(self.weights) / len(self.weights)
        self.spread_m = particle_spread(self.particles, self.weights)
        self.converged = self.converged or self.spread_m < self.cfg.converged_spread_m
        k = -1
        if self.updates % self.cfg.resample_interval == 0:
            k = self._resample(frame, p_random)
        times["resample"] = time.perf_counter() - t3
        self.last = est_before
        return {"kld_bins": k, "ess_fraction": self.ess_fraction}

    def moved_enough(self) -> bool:
        d = float(np.hypot(self.pending[0], self.pending[1]))
        return d >= self.cfg.update_min_d or abs(float(self.pending[2])) >= self.cfg.update_min_a

    def process(self, frame: Frame) -> Estimate:
        times: dict[str, float] = {"scan": 0.0, "predict": 0.0, "weight": 0.0, "resample": 0.0}
        t0 = time.perf_counter()
        first = self.particles is None
        if first:
            self._initialise(frame)
        elif frame.odometry is not None:
            self.pending = compose(self.pending, np.asarray(frame.odometry.delta, dtype=float))
        beams = scan_beams(frame, self.ctx, self.cfg.likelihood)
        xy = beams.xy()
        times["scan"] = time.perf_counter() - t0
        updated = first or self.moved_enough()
        extra = {}
        if updated:
            extra = self.filter_update(frame, xy, times)
            pose = self.last.pose
        else:
            pose = compose(self.last.pose, self.pending)
        beam_ll = float(self.field.log_likelihood(pose[None], xy)[0]) / len(xy) if len(xy) else float("nan")
        return Estimate(
            frame=frame.index,
            timestamp_s=frame.timestamp_s,
            status="ok",
            x=float(pose[0] + self.origin[0]),
            y=float(pose[1] + self.origin[1]),
            yaw=float(wrap_angle(pose[2])),
            stages=times,
            extra={
                "particles": len(self.particles),
                "kld_bins": extra.get("kld_bins", ""),
                "updated": bool(updated),
                "confidence": self.last.weight,
                "ess_fraction": self.ess_fraction,
                "std_m": self.last.std_m,
                "spread_m": self.spread_m,
                "converged": self.converged,
                "beta": self.beta,
                "beam_ll": beam_ll,
                "global_init": self.global_init,
                "location": frame.extras.get("location", ""),
            },
        )


__all__ = [
    "AMCLLocalizer",
    "kld_bound",
    "kld_sample",
    "pose_bins",
    "cluster_estimate",
    "ClusterEstimate",
    "particle_spread",
    "tempering_exponent",
]
