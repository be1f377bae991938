"""Configuration sections of the localization methods (one model per method family)."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid")


class HoughConfig(_Section):
    """Interval Hough transform (interval paper §V-B). ``preset`` fills the values not given explicitly."""

    preset: Literal["auto", "paper", "authors-code", "planar"] = Field(
        "authors-code",
        description="planar: for 2D scanners (a 180-361-beam scan has far fewer than authors-code's 150 boxes on a "
        "wall); auto: planar for 2D scanners, authors-code otherwise",
    )
    angle_cell_deg: float | None = Field(None, gt=0)
    distance_cell_m: float | None = Field(None, gt=0)
    peak_fraction: float | None = Field(None, gt=0, le=1, description="cells ≥ this × the peak are kept")
    significance: float | None = Field(None, gt=0, description="kept level must exceed this × mean cell value")
    min_support: int | None = Field(None, ge=1, description="minimum number of boxes supporting the line")
    min_facade_length_m: float | None = Field(None, ge=0)
    refine_angle_cell_deg: float | None = Field(
        None, ge=0,
        description="each line's [α_l] × [e] again with angle cells this fine, over its own boxes in the window of "
        "its coarse cells (sound under the coarse pass's assumption; narrower lines); 0 turns it off",
    )

    def resolved(self, sensor_kind: str = "3d") -> dict:
        """The values in force: those given explicitly, the rest from the preset (``auto``: by sensor kind)."""
        preset = self.preset if self.preset != "auto" else ("planar" if sensor_kind == "2d" else "authors-code")
        base = HOUGH_PRESETS[preset]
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
        refine_angle_cell_deg=0.0,
    ),
    # the values of the authors' later code: 0.5° × 1 cm cells, 0.98·v, 2×, ≥ 150 boxes, facades ≥ 3 m; beyond
    # it, each line refined with 0.1° cells (docs/interval.md "Tightness")
    "authors-code": dict(
        angle_cell_deg=0.5,
        distance_cell_m=0.01,
        peak_fraction=0.98,
        significance=2.0,
        min_support=150,
        min_facade_length_m=3.0,
        refine_angle_cell_deg=0.1,
    ),
    # 2D scanners (laser logs, RPLIDAR): one return per beam, so a wall gives tens of boxes, not hundreds, and
    # indoor walls are short: the paper's peak rule with walls of 12+ returns, 0.5 m facades (the values
    # configs/indoor_hybrid.yaml was tuned with on 360-beam scans)
    "planar": dict(
        angle_cell_deg=0.5,
        distance_cell_m=0.02,
        peak_fraction=0.95,
        significance=5.0,
        min_support=12,
        min_facade_length_m=0.5,
        refine_angle_cell_deg=0.1,
    ),
}


class GridContractorConfig(_Section):
    """The scan-to-grid contractor (``hybrid.contractor: grid``; docs/interval.md "Indoors"): the pose set of a
    2D scan against an occupancy grid by branch and bound with a q-relaxed intersection. The bounds it states:
    at most ``outlier_fraction`` of a frame's beams are outliers; every other beam's true endpoint lies within
    ``delta_m`` of an occupied cell and (``free_space``) its ray crosses no occupied or unobserved cell before
    ``free_clearance_m`` short of it; ranges and beam directions within the sensor profile's bounds."""

    delta_m: float = Field(
        0.10, gt=0,
        description="an inlier beam's true endpoint lies within this distance of an occupied cell (m): the map's "
        "error plus what the cells leave out",
    )
    outlier_fraction: float = Field(
        0.35, ge=0, lt=1,
        description="at most this share of a frame's beams are outliers (people, glass, what the grid lacks): the "
        "q of the relaxed intersection. On the corrected logs' grids up to a third of the beams at the reference "
        "pose lie farther than 0.1 m from any occupied cell (docs/interval.md 'Indoors')",
    )
    free_space: bool = Field(
        True,
        description="use the rays too: an inlier beam's ray is free (no occupied or unobserved cell) up to "
        "free_clearance_m short of its return, and the sensor stands in an observed free cell; returns beyond "
        "hybrid.max_range_m give their free ray up to that range",
    )
    free_clearance_m: float = Field(
        0.3, ge=0,
        description="how far short of its return an inlier's ray may already be inside the wall's cells (m; rays "
        "grazing a wall run along its cells)",
    )
    resolution_m: float = Field(0.05, gt=0, description="pose boxes are bisected down to this width in x and y (m)")
    resolution_deg: float = Field(0.25, gt=0, description="... and this width in θ (°)")
    max_boxes: int = Field(
        200_000, ge=100,
        description="bisection stops when the kept boxes would exceed this many (the set is then coarser, still an "
        "enclosure; column 'relaxed' = 0, 'candidates' = kept boxes)",
    )


class HybridConfig(_Section):
    """The interval method (``hybrid`` and ``unbounded``)."""

    contractor: Literal["lines", "grid"] = Field(
        "lines",
        description="lines: the paper's pipeline (scan lines matched to map facades, iHT, stripes); grid: a 2D scan "
        "against an occupancy grid beam by beam (hybrid.grid; needs an occupancy grid: a ROS map or a laser log's "
        "reference map). `unbounded` needs line matches and returns the prior under grid",
    )
    grid: GridContractorConfig = Field(default_factory=GridContractorConfig)

    ground_band_m: tuple[float, float] = Field(
        (1.8, 4.0),
        description="keep points whose height above the ground under the sensor is in this band (m); above "
        "cars and hedges, below most eaves (on the SemanticKITTI scans 45-54 % of nearest returns in it are "
        "buildings, 5-14 % in 0.5-3.5 m)",
    )
    max_range_m: float = Field(60.0, gt=0, description="ignore returns farther than this (m)")
    max_boxes: int = Field(20000, ge=100, description="keep at most this many boxes (a subset, never shrunk)")
    max_boxes_per_facade: int = Field(1000, ge=50, description="iHT on at most this many boxes of a cluster")
    threads: int = Field(
        0, ge=0, le=256,
        description="threads for the per-facade interval Hough transforms of a frame (0: all cores; results are "
        "identical for any number)",
    )
    max_facade_distance_m: float = Field(70.0, gt=0)
    polygon_mode: Literal["paper", "rigorous"] = Field(
        "rigorous", description="paper: stripes at α_mid; rigorous: widened for the lever arm of [θ]"
    )
    polygon_refinements: int = Field(2, ge=0, description="re-centre and recompute the rigorous polygon")
    corner_exclusion: bool = Field(
        False,
        description="a line that shares a few boxes at one of its ends with the line of a facade not nearly parallel "
        "to its own (returns of the perpendicular wall at a corner) is extracted again without them (sound; fewer "
        "tilted lines, but about 1.5x the Hough time on real KITTI scans)",
    )
    corner_trim: bool = Field(
        True,
        description="a line whose peak support holds, at its ends, boxes off the line its middle gives (returns of the "
        "perpendicular walls at a corner) is extracted again without them (sound: boxes only leave a cluster; see "
        "docs/interval.md, Additions for soundness 4)",
    )
    prune_alternatives: bool = Field(
        True,
        description="a line matched to several facades keeps, per orientation sub-arc and refinement, only the "
        "facades whose stripes meet the polygon and the other matches' stripes before they are hulled (sound; "
        "smaller sets on dense maps)",
    )
    crossing_lines: Literal["drop", "alternatives"] = Field(
        "drop",
        description="a line sharing boxes with the line of a facade that is not nearly parallel to its own (or that "
        "such a facade's window could have given): drop it as ambiguous, or keep it as a match naming those "
        "facades too (one of them is its wall), extracted again over the union of their windows — at a corner "
        "without the boxes the two lines share. alternatives: 2–9 % smaller sets on the simulated drives, but on "
        "the real KITTI scans 5 of 10 sets miss the truth (docs/interval.md, Tightness) — not the default",
    )
    crossing_share: Literal["peak", "support"] = Field(
        "peak",
        description="what makes two lines of facades that are not nearly parallel ambiguous (shared lines): their "
        "peak lines share boxes (peak), or any hypothesis hulled into their supports does (support, the rule before "
        "session 34). With corner_trim, peak matches 1-5 % more of the seen facades on the simulated reproduce "
        "drives, with smaller sets there (docs/interval.md, Additions for soundness 4); without corner_trim it "
        "exposes short walls' lines tilted by corner returns",
    )
    orientation_splits: int = Field(
        4,
        ge=1,
        le=64,
        description="rigorous polygon per this many sub-arcs of the contracted [θ], the set their hull (smaller "
        "lever arms; sub-arcs without a polygon leave [θ]); each costs one more polygon",
    )
    orientation_end_splits: int = Field(
        1,
        ge=1,
        le=16,
        description="the first and the last sub-arc with a polygon split again into this many pieces, pieces "
        "without a polygon leaving [θ] (1: off): [θ]'s ends at a finer step for 2 × this many more polygons",
    )
    passes: int = Field(
        1,
        ge=1,
        le=5,
        description="run selection, iHT and contraction again with the previous pass's set as Φ_init (smaller "
        "windows: fewer competing lines); each pass costs about one more frame's time",
    )
    relax_one_match: bool = Field(
        True,
        description="when the set is empty, tolerate one wrong association: the hull of the leave-one-out sets "
        "(column 'relaxed' = 1)",
    )
    suspect_arc_ratio: float = Field(
        2.5, ge=0,
        description="a match whose arc alone cuts [θ] to less than 1/ratio of the other matches' intersection is "
        "a suspected wrong association: the set becomes the hull of the set with and without it (column "
        "'suspects'; only widens the set; 0: off)",
    )
    suspect_min_matches: int = Field(
        4, ge=2, description="matches a frame needs before suspect_arc_ratio applies (the rest's consensus)",
    )
    max_behind_share: float = Field(
        0.15, ge=0, le=1,
        description="a wall is opaque in the height band: a line is not used when more than this share of the band "
        "boxes in its azimuth bins lie over behind_margin_m behind it (rays passing a row of trees; column "
        "'see_through'); 1 turns the test off",
    )
    behind_margin_m: float = Field(2.5, gt=0, description="how far behind a line a box counts as seen through it (m)")
    behind_heights: bool = Field(
        False,
        description="the see-through test leaves out rays that pass the line above its highest return (over a low "
        "building to a taller one behind it, not through it). On the simulated reproduce drives: orientation radius "
        "and RMSE of hybrid lower, small side 0.02 m larger, hybrid-track's RMSE on the OSM drives 1.01 -> 1.14 m "
        "(docs/interval.md, Additions for soundness 10) - not the default",
    )
    hough: HoughConfig = Field(default_factory=HoughConfig)
    lm_max_iterations: int = Field(50, ge=1)
    lm_cost: Literal["paper", "map-error"] = Field(
        "map-error",
        description="the bounded LM's cost: 'paper' Eq. 11 (every point independent); 'map-error' each matched "
        "facade's offset and direction as unknowns within the map bounds, marginalised, and the set as a "
        "moment-matched prior (docs/interval.md 'The estimate'). `unbounded` keeps Eq. 11 (the paper's comparison)",
    )
    lm_map_sigma: float = Field(
        0.333, gt=0, le=1,
        description="lm_cost 'map-error': σ of a facade's offset and direction error as a fraction of the map "
        "bounds (1/3: the bound read as 3σ; 0.577 = 1/√3 would be uniform within the bound)",
    )
    lm_initial_damping: float = Field(1e-3, gt=0)
    lm_damping_increase: float = Field(10.0, gt=1)
    lm_max_damping: float = Field(1e12, gt=0)
    unbounded_solver: Literal["lm", "scipy-lm"] = Field(
        "lm", description="unbounded: the bounded LM without bounds, or MINPACK (scipy least_squares 'lm')"
    )
    max_points_per_facade: int = Field(400, ge=10, description="residual points kept per matched facade")


class MotionConfig(_Section):
    """Odometry motion model noise (Thrun et al. 2005, Table 5.6, sample_motion_model_odometry).

    The odometry increment is split into a first rotation δrot1, a translation δtrans and a second rotation
    δrot2; each is perturbed by zero-mean Gaussian noise of **variance** ``α1·δrot1² + α2·δtrans²``
    (rotations) and ``α3·δtrans² + α4·(δrot1² + δrot2²)`` (translation), as in the book and nav2_amcl.
    """

    alpha1: float = Field(0.05, ge=0, description="rotation variance per squared rotation (rad²/rad²)")
    alpha2: float = Field(0.01, ge=0, description="rotation variance per squared translation (rad²/m²)")
    alpha3: float = Field(0.05, ge=0, description="translation variance per squared translation (m²/m²)")
    alpha4: float = Field(0.01, ge=0, description="translation variance per squared rotation (m²/rad²)")

    @property
    def alphas(self) -> tuple[float, float, float, float]:
        return (self.alpha1, self.alpha2, self.alpha3, self.alpha4)

    @classmethod
    def outdoor(cls) -> MotionConfig:
        """Defaults for a car's odometry at 10 Hz: ~10 % translation and ~0.6°/m heading noise (1 σ)."""
        return cls(alpha1=0.02, alpha2=1e-4, alpha3=0.01, alpha4=1e-4)


class LikelihoodConfig(_Section):
    """Likelihood-field sensor model (Thrun et al. 2005, §6.4) and the 2D scan it scores.

    Distances to the nearest facade are precomputed on tiles of ``resolution_m`` cells around the robot
    (``scipy.ndimage.distance_transform_edt``) and clamped at ``max_distance_m``; a beam ending at distance d
    from the map has density ``z_hit·N(d; 0, σ_hit²) + z_rand / z_max`` with z_max the beam range limit.
    """

    resolution_m: float = Field(0.2, gt=0)
    sigma_hit_m: float = Field(0.5, gt=0)
    z_hit: float = Field(0.9, ge=0, le=1)
    z_rand: float = Field(0.1, ge=0, le=1)
    max_distance_m: float = Field(5.0, gt=0, description="distances are clamped here")
    beams: int = Field(180, ge=1, description="beams kept after subsampling the projected scan")
    azimuth_bins: int = Field(720, ge=8, description="azimuth bins of the projected scan (nearest return)")
    height_band_m: tuple[float, float] = Field(
        (1.8, 4.0),
        description="3D scans: keep points this high above the ground under the sensor (m); above most cars",
    )
    min_range_m: float = Field(1.0, ge=0, description="ignore returns closer than this (m)")
    max_range_m: float = Field(60.0, gt=0, description="farther returns are dropped (m); z_max")
    tile_cells: int = Field(128, ge=16, description="tile side in cells; tiles are built as the robot moves")
    max_tiles: int = Field(256, ge=4, description="tiles kept in memory (least recently used dropped)")


class MCLConfig(_Section):
    """Monte Carlo localization as the interval paper's baseline (§VII): particles uniform in the first prior
    box × yaw interval, odometry motion model, likelihood field, systematic resampling, weighted mean."""

    particles: int = Field(400, ge=1)
    resample_ess_fraction: float = Field(0.5, gt=0, le=1, description="resample when ESS < this × N")
    motion: MotionConfig = Field(default_factory=MotionConfig.outdoor)
    likelihood: LikelihoodConfig = Field(default_factory=LikelihoodConfig)


class EKFConfig(_Section):
    """Feature EKF of the fusion paper: odometry (+ yaw rate) prediction, LiDAR corner corrections
    (median filter, ABP Eq. 5–7, L-shape fitting, Eq. 10), a second pose source (GNSS outdoors), robust
    state-vector fusion with the disagreement switch (Eq. 12–14, Algorithm 1)."""

    median_window: int = Field(5, ge=1, description="median filter window over consecutive beams (odd)")
    abp_lambda_deg: float = Field(10.0, gt=0, lt=90, description="λ of the adaptive breakpoint test (Eq. 6)")
    abp_sigma_r_m: float = Field(0.03, ge=0, description="range noise σ_r of the breakpoint test (Eq. 7)")
    lshape_step_deg: float = Field(1.0, gt=0, description="angle step of the L-shape search (Zhang 2017)")
    min_cluster_points: int = Field(8, ge=3)
    min_leg_points: int = Field(4, ge=2, description="points on each leg of an accepted L")
    min_leg_length_m: float = Field(1.0, gt=0, description="length of each leg of an accepted L (m)")
    max_leg_rms_m: float = Field(0.15, gt=0, description="RMS distance of leg points from their line (m)")
    min_corner_angle_deg: float = Field(
        30.0, gt=0, lt=90, description="corners whose legs deviate less than this from straight are dropped"
    )
    max_corner_gap_m: float = Field(1.0, gt=0, description="corner within this of a scan point (m)")
    split_tolerance_m: float = Field(0.2, gt=0, description="split tolerance of L candidates (m)")
    azimuth_bins: int = Field(1440, ge=8, description="azimuth bins of the projected scan")
    height_band_m: tuple[float, float] = Field((1.8, 4.0), description="3D scans: band above the ground (m)")
    min_range_m: float = Field(1.0, ge=0)
    max_range_m: float = Field(40.0, gt=0, description="corners farther than this are not used (m)")
    corner_sigma_m: float = Field(0.1, gt=0, description="σ of a corner position, added to the map bound (m)")
    corner_orientation_sigma_deg: float = Field(3.0, gt=0, description="σ of the measured L orientation")
    use_corner_orientation: bool = Field(True, description="measure yaw by the L orientation (Eq. 10c)")
    lever_arm_m: float = Field(0.0, description="L_h of Eq. 10: LiDAR ahead of the estimated origin (m)")
    gate_chi2: float = Field(
        9.21, gt=0, description="Mahalanobis gate (χ² of 2 dof, 99 %); the same probability is used for 3 dof"
    )
    iterations: int = Field(5, ge=1, description="iterated-EKF linearisations of the corner update (1 = EKF)")
    gnss_sigma_scale: float = Field(
        0.577, gt=0, description="σ of the GNSS pose = this × the prior's radius (1/√3: uniform error)"
    )
    yaw_rate_sigma_rad_s: float = Field(0.005, gt=0, description="σ of the yaw rate (IMU) when there is one")
    disagreement_threshold_m: float = Field(2.0, gt=0, description="D_ther of the fusion switch (0.2 indoor)")
    use_gnss: bool = Field(
        True,
        description="outdoors (no landmark file): the frames' priors correct the state as GNSS pose measurements "
        "(the first initialises it either way); false = the LiDAR configuration, odometry + corners only",
    )
    map_bounds_in_corner_sigma: bool = Field(
        True,
        description="add the map's declared position / angle bounds (as uniform variances) to each map corner's "
        "σ; false for a map built from the same scans (a laser log's grid), whose corners are as good as the scan's",
    )
    init_align: bool = Field(
        False,
        description="start from the pose in the first prior where the first scan fits the map best (exhaustive "
        "likelihood-field search, methods/align.py) instead of the prior's centre",
    )
    use_lines: bool = Field(
        False,
        description="beyond the paper: also correct with the scan's wall lines matched to the map's wall segments "
        "(methods/ekf_lines.py; on by default on the laser logs, whose scans see a corner in a fraction of frames)",
    )
    line_split_tolerance_m: float = Field(0.05, gt=0, description="split tolerance of the wall-line pieces (m)")
    line_min_points: int = Field(8, ge=3, description="points of an accepted wall line")
    line_min_length_m: float = Field(0.5, gt=0, description="length of an accepted wall line (m)")
    line_max_rms_m: float = Field(0.03, gt=0, description="RMS distance of a wall line's points from it (m)")
    line_sigma_m: float = Field(0.02, gt=0, description="σ of a point normal to its wall line, beside the fit RMS")
    line_max_points: int = Field(
        20, ge=2, description="a line counts at most this many points (neighbouring returns are correlated)"
    )
    line_map_sigma_m: float = Field(0.05, ge=0, description="σ of a map wall's distance (m)")
    line_map_sigma_deg: float = Field(1.0, ge=0, description="σ of a map wall's direction (deg)")
    line_overlap_tolerance_m: float = Field(
        0.5, ge=0, description="a scan line may miss its map segment's extent by this much (m)"
    )
    association_align: bool = Field(
        False,
        description="associate the features at the pose where the scan fits the map best near the prediction "
        "(methods/align.py) instead of at the prediction; the update still starts from the prediction",
    )
    association_map: bool = Field(
        False,
        description="that search maximises the scan's likelihood (with scan_match_exponent) times the prediction's "
        "Gaussian (the MAP pose) instead of the likelihood alone",
    )
    association_recovery_ll: float = Field(
        0.0,
        ge=0,
        description="when that search's best fit is worse per beam than the median of the last 30 by this much, "
        "search the heading over the full circle and take that when it fits better by as much (0 = off)",
    )
    scan_match_poor_fit_ll: float = Field(
        0.0,
        ge=0,
        description="a scan whose alignment (after that recovery) still fits worse per beam than the median of the "
        "last 30 by this much gives no scan-match pose measurement while the prior is a pose source (use_gnss): the "
        "map does not explain it, so its best fit is no evidence of the pose; without another source the scan match "
        "is kept (0 = off)",
    )
    scan_match_in_prior: bool = Field(
        False,
        description="the scan-matched pose is no measurement when it lies outside the frame's prior (its heading "
        "outside the prior's yaw interval or its position outside the prior's box): the prior bounds the true pose, "
        "so such a fit is a wrong one — in a rectilinear building a heading 90° off fits the walls as well (only "
        "with use_gnss: the LiDAR configuration does not use the prior)",
    )
    association_align_sigmas: float = Field(3.0, gt=0, description="search half-width in σ of the prediction")
    association_align_max_m: float = Field(1.0, gt=0, description="largest position half-width of that search (m)")
    association_align_max_deg: float = Field(45.0, gt=0, le=180, description="largest yaw half-width (deg)")
    scan_match: Literal["off", "fallback", "always"] = Field(
        "off",
        description="the aligned pose (needs association_align) as a pose measurement, with the sampled covariance "
        "of the likelihood around it (methods/align.py): only in frames whose features match nothing "
        "(fallback), or stacked with the features in every frame (always)",
    )
    scan_match_window_sigmas: float = Field(
        0.0, ge=0, description="half-width of the scan-matched pose's covariance window in σ of the prediction "
        "(clipped to 0.3–1.5 m, 3–10°); 0 = a fixed ±0.3 m × ±3°",
    )
    scan_match_exponent: float = Field(
        0.25, gt=0, le=1, description="likelihood exponent of that covariance (the beams are correlated)"
    )
    init_align_sigma_m: float = Field(0.1, gt=0, description="position σ of the aligned start (m)")
    init_align_sigma_deg: float = Field(1.0, gt=0, description="yaw σ of the aligned start (deg)")
    init_likelihood: LikelihoodConfig = Field(
        default_factory=lambda: _amcl_likelihood(), description="likelihood field and beams of the alignment"
    )
    motion: MotionConfig = Field(default_factory=MotionConfig.outdoor)
    indoor: EKFIndoorConfig = Field(default_factory=lambda: EKFIndoorConfig())


def _amcl_likelihood() -> LikelihoodConfig:
    """nav2_amcl's likelihood-field defaults: σ_hit 0.2 m, z_hit = z_rand = 0.5, laser_likelihood_max_dist
    2 m, max_beams 60; 2D scanner ranges (RPLIDAR: 0.15–16 m)."""
    return LikelihoodConfig(
        resolution_m=0.05, sigma_hit_m=0.2, z_hit=0.5, z_rand=0.5, max_distance_m=2.0, beams=60,
        min_range_m=0.15, max_range_m=16.0,
    )


class EKFIndoorConfig(_Section):
    """The indoor pose sources of the ``ekf`` (fusion paper §3, ``methods/ekf_sources.py``), used when the run has
    a landmark file: the RGB-D camera's QR codes (Eq. 3, 4, 11) and the LiDAR corner selected by the code
    (Eq. 9, 10). ``use_camera`` / ``use_lidar`` switch the sources for the ablations of Fig. 13."""

    use_camera: bool = Field(True, description="QR-code pose source (RGB-D)")
    use_lidar: bool = Field(True, description="LiDAR corner source")
    qr_backend: Literal["zxing", "opencv"] = Field(
        "zxing",
        description="QR decoder (features/qr.py detect_qr): zxing-cpp (0.7 ms per 640×480 view) or OpenCV's "
        "QRCodeDetector (the reference; ~100× slower, decodes to ≈3.5 m where zxing reads codes at 4.4 m)",
    )
    min_qr_side_px: float = Field(
        46.0,
        ge=0,
        description="codes whose mean image side is shorter are not used (the heading from the code's plane "
        "degrades with range): OpenCV's decoding limit in ubot-lab (last decoded at 47 px, 3.0 m; 0.30 m codes)",
    )
    qr_heading: Literal["plane", "motion", "state"] = Field(
        "plane",
        description="heading of the QR pose: from the code's plane (depth at its corners), Eq. 11c "
        "(consecutive positions), or the predicted state",
    )
    depth_sigma_k: float = Field(1.5e-3, ge=0, description="depth σ = k·d² (1/m) of the code's centre")
    depth_bias_sigma_m: float = Field(0.02, ge=0, description="allowance for view-dependent depth bias (m)")
    pixel_sigma_px: float = Field(1.0, gt=0, description="σ of the code's centre pixel")
    qr_yaw_sigma_deg: float = Field(3.0, gt=0, description="σ of the heading from the code's plane")
    max_qr_corner_distance_m: float = Field(
        1.0, gt=0, description="Eq. 9: the nearest scan corner must be within this of the code's centre"
    )
    corner_fallback: bool = Field(
        True, description="without a decoded code, associate corners by the gated nearest-neighbour rule"
    )
    landmark_snap_m: float = Field(
        0.15, ge=0, description="map corners within this of a landmark-file corner take its coordinates"
    )
    switch_on_measurements: bool = Field(
        True,
        description="the fusion switch compares the positions the sensors measured (Eq. 10, Eq. 11; "
        "Algorithm 1 line 28) rather than the two corrected states",
    )


class AMCLConfig(_Section):
    """Adaptive MCL (fusion paper Table 1: 10 000 particles, likelihood field, differential drive).

    Parameter names follow nav2_amcl where they fit. KLD sampling (Fox 2003) sizes the particle set between
    ``min_particles`` and ``max_particles`` with error ``pf_err`` at quantile ``pf_z`` over bins of
    ``kld_bin_m`` × ``kld_bin_m`` × ``kld_bin_deg``; the filter updates only after the odometry moved
    ``update_min_d`` or turned ``update_min_a`` since the last update (nav2 defaults 0.25 m, 0.2 rad).
    Random-particle recovery is off by default, as in nav2 (``recovery_alpha_slow = recovery_alpha_fast = 0``);
    on the Intel log it lets a few lucky random particles capture the estimate.
    ``likelihood.resolution_m`` applies to building maps; an occupancy grid uses its own resolution.
    """

    min_particles: int = Field(500, ge=1)
    max_particles: int = Field(10000, ge=1)
    pf_err: float = Field(0.01, gt=0, lt=1, description="KLD error bound ε")
    pf_z: float = Field(0.99, gt=0.5, lt=1, description="KLD quantile 1 − δ")
    resample_interval: int = Field(1, ge=1, description="filter updates between resamplings")
    recovery_alpha_slow: float = Field(0.0, ge=0, le=1, description="long-term likelihood average rate (0 = off)")
    recovery_alpha_fast: float = Field(0.0, ge=0, le=1, description="short-term likelihood average rate (0 = off)")
    update_min_d: float = Field(0.25, ge=0, description="translation that triggers a filter update (m)")
    update_min_a: float = Field(0.2, ge=0, description="rotation that triggers a filter update (rad)")
    kld_bin_m: float = Field(0.5, gt=0)
    kld_bin_deg: float = Field(10.0, gt=0)
    estimate: Literal["cluster", "mean"] = Field(
        "cluster", description="cluster: mean of the heaviest particle cluster (nav2); mean: all particles"
    )
    cluster_radius_m: float = Field(0.5, gt=0, description="particles this close to the heaviest bin's mean")
    init_particles: int | None = Field(
        None, ge=1, description="particles drawn at the start, in the first prior or over free space (max)"
    )
    global_init: bool = Field(
        False,
        description="draw the first particles uniformly over the occupancy grid's free space (nav2 "
        "global_localization) even when the first frame has a prior; a run without priors always does",
    )
    global_temper_ess: float = Field(
        0.3,
        ge=0,
        lt=1,
        description="global localization, until converged: each scan's likelihood is raised to the power "
        "β ≤ 1 that keeps this share of effective particles (adaptive tempering; 0 = full updates)",
    )
    converged_spread_m: float = Field(
        0.5, gt=0, description="converged once the RMS distance of all particles from their mean is below this"
    )
    likelihood_exponent: float = Field(
        1.0,
        gt=0,
        le=1,
        description="each scan's log-likelihood is multiplied by this before it weights the particles "
        "(1 = the independent-beam product of nav2's likelihood_field_prob; < 1 for beams whose errors are "
        "correlated: people, clutter, map errors; docs/indoor.md)",
    )
    laser_model_type: Literal["likelihood_field", "beam"] = Field(
        "likelihood_field",
        description="nav2 laser_model_type: likelihood_field (end points against the distance field) or beam "
        "(each beam's range against the range ray-cast from the particle in the occupancy grid: z_hit, z_short, "
        "z_max, z_rand; occupancy maps only)",
    )
    z_short: float = Field(0.05, ge=0, le=1, description="beam model: weight of unexpectedly short readings")
    z_max: float = Field(0.05, ge=0, le=1, description="beam model: weight of max-range readings")
    lambda_short: float = Field(0.1, gt=0, description="beam model: rate of the short readings' exponential (1/m)")
    do_beamskip: bool = Field(False, description="nav2 do_beamskip: leave out beams most particles cannot explain")
    beam_skip_distance: float = Field(0.5, gt=0, description="nav2 beam_skip_distance (m)")
    beam_skip_threshold: float = Field(0.3, gt=0, lt=1, description="nav2 beam_skip_threshold")
    beam_skip_error_threshold: float = Field(0.9, gt=0, le=1, description="nav2 beam_skip_error_threshold")
    motion: MotionConfig = Field(
        default_factory=lambda: MotionConfig(alpha1=0.2, alpha2=0.2, alpha3=0.2, alpha4=0.2),
        description="nav2_amcl's default alpha1..alpha4 (0.2 each)",
    )
    likelihood: LikelihoodConfig = Field(default_factory=_amcl_likelihood)


class IAMCLConfig(_Section):
    """Iterative AMCL (Chung & Lin 2022, as the fusion paper describes it): AMCL updated more often, and while
    its confidence — the normalised effective sample size ESS/N of the weighted particles — is below
    ``confidence_threshold``,
    the update is repeated on the same scan (up to ``max_iterations``) with the particle set grown by
    ``particle_growth`` (up to ``base.max_particles``) and roughened by ``roughening_m`` / ``roughening_deg``."""

    base: AMCLConfig = Field(
        default_factory=lambda: AMCLConfig(update_min_d=0.05, update_min_a=0.05, min_particles=2000)
    )
    max_iterations: int = Field(5, ge=1, description="AMCL updates repeated while confidence is low")
    confidence_threshold: float = Field(0.5, gt=0, le=1)
    particle_growth: float = Field(2.0, ge=1)
    roughening_m: float = Field(0.02, ge=0, description="σ of the jitter added before a repeated update (m)")
    roughening_deg: float = Field(1.0, ge=0, description="σ of the yaw jitter before a repeated update (deg)")
