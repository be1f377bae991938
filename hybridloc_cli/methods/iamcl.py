"""``iamcl``: iterative AMCL (Chung & Lin 2022) as the fusion paper describes it (§1, §5): AMCL whose
accuracy is
raised "by increasing the frequency of updates and the number of particles" — it re-runs its update while its
confidence is low, at a computational cost the paper measures as ≈ 19× AMCL's (Table 2: 2.09 s vs 0.112 s).

Here, on top of :class:`~hybridloc_cli.methods.amcl.AMCLLocalizer` with its own configuration
(``iamcl.base``, by default updating every 5 cm / 0.05 rad instead of 25 cm / 0.2 rad):

* after each AMCL update, the confidence is the normalised effective sample size ``ESS / N`` of the weighted
  particles (Kish's ``1 / Σ w²``, before resampling): close to 1 when the particles agree with the scan as the
  motion model predicted, small when the scan picks out few of them (a surprise, an ambiguity);
* while it is below ``confidence_threshold`` and fewer than ``max_iterations`` updates were made on this scan
  (and the update was not tempered: a global localization that has not converged yet, see ``amcl``),
  the particle set is grown by ``particle_growth`` (resampled from the current weights, up to
  ``base.max_particles``), roughened (Gaussian jitter ``roughening_m`` / ``roughening_deg``, so that
  repeated updates on one scan explore instead of collapsing), weighted with the same scan and KLD-resampled.

The original IAMCL's exact trigger is not given in the fusion paper; the ESS confidence is our reading
(docs/indoor.md).
"""

from __future__ import annotations

import time

import numpy as np

from ..config.methods import AMCLConfig, IAMCLConfig
from ..types import Frame, wrap_angle
from .amcl import AMCLLocalizer, cluster_estimate, particle_spread
from .base import MethodContext
from .particles import effective_sample_size


class IAMCLLocalizer(AMCLLocalizer):
    """Iterative AMCL; see the module docstring."""

    name = "iamcl"
    extra_columns = (*AMCLLocalizer.extra_columns, "iterations")

    def __init__(self, ctx: MethodContext, rng: np.random.Generator) -> None:
        super().__init__(ctx, rng)
        self.icfg: IAMCLConfig = ctx.config.iamcl

    @classmethod
    def config_section(cls, ctx: MethodContext) -> AMCLConfig:
        return ctx.config.iamcl.base

    def filter_update(self, frame: Frame, xy: np.ndarray, times: dict) -> dict:
        out = super().filter_update(frame, xy, times)
        ic = self.icfg
        it = 1
        t0 = time.perf_counter()
        # a tempered update (global localization, not yet converged: beta < 1) already spends all of the
        # scan's evidence the particle set can hold; repeating it would count the same scan again
        while self.beta >= 1.0 and self.ess_fraction < ic.confidence_threshold and it < ic.max_iterations:
            n = min(int(np.ceil(len(self.particles) * ic.particle_growth)), self.cfg.max_particles)
            idx = self.rng.choice(len(self.particles), size=n, p=self.weights)
            p = self.particles[idx].copy()
            p[:, :2] += self.rng.normal(0.0, ic.roughening_m, (n, 2))
            p[:, 2] = wrap_angle(p[:, 2] + self.rng.normal(0.0, np.deg2rad(ic.roughening_deg), n))
            self.particles = p
            self.weights = np.full(n, 1.0 / n)
            self._weight(xy)
            self.last = cluster_estimate(self.particles, self.weights, self.cfg)
            self.ess_fraction = effective_sample_size(self.weights) / n
            self.spread_m = particle_spread(self.particles, self.weights)
            self._resample(frame, 0.0)
            it += 1
        times["weight"] = times.get("weight", 0.0) + time.perf_counter() - t0
        out["iterations"] = it
        self._iterations = it
        return out

    def process(self, frame: Frame):
        self._iterations = 0
        est = super().process(frame)
        extra = dict(est.extra)
        extra["iterations"] = self._iterations
        from dataclasses import replace

        return replace(est, extra=extra)


__all__ = ["IAMCLLocalizer"]
