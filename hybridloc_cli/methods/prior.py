"""The ``prior`` method: the prior box and its centre.

The fallback every set-valued method shares (a frame where nothing can be matched returns exactly this, with
status ``no_facades``) and a sanity baseline: its error is the GNSS error, its set is Φ_init × [θ_init].
"""

from __future__ import annotations

from shapely.geometry import box

from ..types import Estimate, Frame, Prior
from .base import Localizer


def prior_estimate(prior: Prior, frame: Frame, status: str = "ok", **kw) -> Estimate:
    """Estimate = centre of Φ_init, set = Φ_init × [θ_init]."""
    return Estimate(
        frame=frame.index,
        timestamp_s=frame.timestamp_s,
        status=status,
        x=prior.x,
        y=prior.y,
        yaw=prior.yaw,
        theta_lo=prior.yaw - prior.yaw_radius_rad,
        theta_hi=prior.yaw + prior.yaw_radius_rad,
        polygon=box(*prior.box()),
        **kw,
    )


class PriorLocalizer(Localizer):
    name = "prior"
    requires = frozenset({"prior"})

    def process(self, frame: Frame) -> Estimate:
        if frame.prior is None:
            raise ValueError(f"frame {frame.index} has no prior")
        return prior_estimate(frame.prior, frame)
