"""Configuration sections of the localization methods (one model per method family)."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid")


class HoughConfig(_Section):
    """Interval Hough transform (interval paper §V-B). ``preset`` fills the values not given explicitly."""

    preset: Literal["paper", "authors-code"] = "paper"
    angle_cell_deg: float | None = Field(None, gt=0)
    distance_cell_m: float | None = Field(None, gt=0)
    peak_fraction: float | None = Field(None, gt=0, le=1, description="cells ≥ this × the peak are kept")
    significance: float | None = Field(None, gt=0, description="kept level must exceed this × mean cell value")
    min_support: int | None = Field(None, ge=1, description="minimum number of boxes supporting the line")
    min_facade_length_m: float | None = Field(None, ge=0)

    def resolved(self) -> dict:
        base = HOUGH_PRESETS[self.preset]
        return {k: (getattr(self, k) if getattr(self, k) is not None else v) for k, v in base.items()}


HOUGH_PRESETS: dict[str, dict] = {
    # the paper's text: 0.95·v, 5× the mean; cell sizes and support are not stated there
    "paper": dict(
        angle_cell_deg=1.0,
        distance_cell_m=0.05,
        peak_fraction=0.95,
        significance=5.0,
        min_support=30,
        min_facade_length_m=1.0,
    ),
    # the values of the authors' later code: 0.5° × 1 cm cells, 0.98·v, 2×, ≥ 150 boxes, facades ≥ 3 m
    "authors-code": dict(
        angle_cell_deg=0.5,
        distance_cell_m=0.01,
        peak_fraction=0.98,
        significance=2.0,
        min_support=150,
        min_facade_length_m=3.0,
    ),
}


class HybridConfig(_Section):
    """The interval method (``hybrid`` and ``unbounded``)."""

    ground_band_m: tuple[float, float] = Field(
        (0.5, 3.5), description="keep points whose height above the ground under the sensor is in this band (m)"
    )
    max_range_m: float = Field(60.0, gt=0, description="ignore returns farther than this (m)")
    max_boxes: int = Field(20000, ge=100, description="keep at most this many boxes (a subset, never shrunk)")
    max_facade_distance_m: float = Field(70.0, gt=0)
    polygon_mode: Literal["paper", "rigorous"] = Field(
        "rigorous", description="paper: stripes at α_mid; rigorous: widened for the lever arm of [θ]"
    )
    polygon_refinements: int = Field(2, ge=0, description="re-centre and recompute the rigorous polygon")
    hough: HoughConfig = Field(default_factory=HoughConfig)
    lm_max_iterations: int = Field(50, ge=1)
    lm_initial_damping: float = Field(1e-3, gt=0)
    lm_damping_increase: float = Field(10.0, gt=1)
    lm_max_damping: float = Field(1e12, gt=0)
    max_points_per_facade: int = Field(400, ge=10, description="residual points kept per matched facade")


class MotionConfig(_Section):
    """Odometry motion model noise (Thrun et al., sample_motion_model_odometry α1..α4)."""

    alpha1: float = Field(0.05, ge=0, description="rotation noise from rotation")
    alpha2: float = Field(0.01, ge=0, description="rotation noise from translation (rad/m)")
    alpha3: float = Field(0.05, ge=0, description="translation noise from translation")
    alpha4: float = Field(0.01, ge=0, description="translation noise from rotation (m/rad)")


class LikelihoodConfig(_Section):
    """Likelihood-field sensor model (Thrun et al. §6.4)."""

    resolution_m: float = Field(0.2, gt=0)
    sigma_hit_m: float = Field(0.5, gt=0)
    z_hit: float = Field(0.9, ge=0, le=1)
    z_rand: float = Field(0.1, ge=0, le=1)
    max_distance_m: float = Field(5.0, gt=0, description="distances are clamped here")
    beams: int = Field(180, ge=1, description="beams kept after subsampling the projected scan")


class MCLConfig(_Section):
    particles: int = Field(400, ge=1)
    resample_ess_fraction: float = Field(0.5, gt=0, le=1)
    motion: MotionConfig = Field(default_factory=MotionConfig)
    likelihood: LikelihoodConfig = Field(default_factory=LikelihoodConfig)


class EKFConfig(_Section):
    median_window: int = Field(5, ge=1)
    abp_lambda_deg: float = Field(10.0, gt=0, description="λ of the adaptive breakpoint detector")
    abp_sigma_r_m: float = Field(0.03, ge=0)
    lshape_step_deg: float = Field(1.0, gt=0)
    min_cluster_points: int = Field(8, ge=3)
    gate_chi2: float = Field(9.21, gt=0, description="Mahalanobis gate (χ², 2 dof, 99 %)")
    disagreement_threshold_m: float = Field(2.0, gt=0, description="D_ther of the fusion switch (0.2 indoors)")
    motion: MotionConfig = Field(default_factory=MotionConfig)


class AMCLConfig(_Section):
    """Parameter names follow nav2 AMCL where they fit."""

    min_particles: int = Field(500, ge=1)
    max_particles: int = Field(10000, ge=1)
    pf_err: float = Field(0.01, gt=0)
    pf_z: float = Field(0.99, gt=0)
    resample_interval: int = Field(1, ge=1)
    recovery_alpha_slow: float = Field(0.001, ge=0)
    recovery_alpha_fast: float = Field(0.1, ge=0)
    kld_bin_m: float = Field(0.5, gt=0)
    kld_bin_deg: float = Field(10.0, gt=0)
    motion: MotionConfig = Field(default_factory=MotionConfig)
    likelihood: LikelihoodConfig = Field(default_factory=LikelihoodConfig)


class IAMCLConfig(_Section):
    base: AMCLConfig = Field(default_factory=AMCLConfig)
    max_iterations: int = Field(5, ge=1, description="AMCL updates repeated while confidence is low")
    confidence_threshold: float = Field(0.5, gt=0, le=1)
    particle_growth: float = Field(2.0, ge=1)
