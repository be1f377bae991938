"""Configuration of the declared odometry bounds (DESIGN §2 ``--odometry-bounds``) and of ``hybrid-track``."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid")


class OdometryConfig(_Section):
    """The dataset's odometry is trusted to these bounds: per frame-to-frame increment, in the body frame of
    the earlier pose, ``|error dx|, |error dy| ≤ trans_bound_m + trans_bound_frac·‖(dx, dy)‖`` and
    ``|error dyaw| ≤ yaw_bound_deg``. A simulated scenario declares its own (``simulate --odometry-noise``);
    KITTI OXTS increments and laser logs get these values."""

    trans_bound_frac: float = Field(0.02, ge=0, lt=0.7071, description="share of the step length (per axis)")
    trans_bound_m: float = Field(0.02, ge=0, description="constant part of the translation bound (m, per axis)")
    yaw_bound_deg: float = Field(0.1, ge=0, description="bound of the yaw increment's error (deg per step)")


class TrackConfig(_Section):
    """``hybrid-track``: the feasible set carried through time; the estimate from a sliding window."""

    window: int = Field(10, ge=1, description="frames in the sliding-window optimisation (1 = per-frame LM)")
    line_sigma_m: float = Field(
        0.1, gt=0, description="standard deviation of a point-to-facade residual (m) in the window (as weights)",
    )
    points_per_match: float = Field(
        400.0, gt=0, description="at most this many of a matched facade's points count as independent observations "
        "(its points share the facade's map error; on a 120-frame OSM drive fewer (4 at σ 0.5 m, 30 at 0.3 m) gave "
        "a larger RMSE: 1.87 / 1.36 m against 1.33 m)",
    )
    max_iterations: int = Field(15, ge=1, description="iterations of the window optimisation")
