"""Configuration of the declared odometry bounds (DESIGN §2 ``--odometry-bounds``) and of ``hybrid-track``."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

from .methods import LikelihoodConfig


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid")


class OdometryConfig(_Section):
    """The dataset's odometry is trusted to these bounds: per frame-to-frame increment, in the body frame of
    the earlier pose, ``|error dx|, |error dy| ≤ trans_bound_m + trans_bound_frac·‖(dx, dy)‖`` and
    ``|error dyaw| ≤ yaw_bound_deg + yaw_bound_frac·|dyaw| + yaw_bound_deg_per_m·‖(dx, dy)‖``. A simulated
    scenario declares its own (``simulate --odometry-noise``); KITTI OXTS increments and laser logs get these
    values."""

    trans_bound_frac: float = Field(0.02, ge=0, lt=0.7071, description="share of the step length (per axis)")
    trans_bound_m: float = Field(0.02, ge=0, description="constant part of the translation bound (m, per axis)")
    yaw_bound_deg: float = Field(0.1, ge=0, description="bound of the yaw increment's error (deg per step)")
    yaw_bound_frac: float = Field(
        0.0, ge=0, lt=1, description="... plus this share of the step's |dyaw| (a wheelbase error; config only)"
    )
    yaw_bound_deg_per_m: float = Field(
        0.0, ge=0, description="... plus this many degrees per metre of the step (unequal wheels; config only)"
    )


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
    lm_cost: Literal["weighted", "map-error"] = Field(
        "map-error",
        description="the window's line residuals: 'map-error' — each facade's offset and rotation errors are unknowns "
        "shared by every window frame that sees it (σ = hybrid.lm_map_sigma × the map bounds), marginalised in closed "
        "form, the points' σ their boxes' (as hybrid's default cost); 'weighted' — every frame's points weighted alone "
        "(line_sigma_m, points_per_match)",
    )
    set_prior: bool = Field(
        True, description="with 'map-error': each window frame's set (polygon × arc, moment-matched) as a Gaussian "
        "pseudo-measurement of its pose, as hybrid's map-error cost has it (without it, or with its information "
        "divided by the window length, the window drifted along the facades: docs/interval.md, Tracking)",
    )
    carry_prior: bool = Field(
        True, description="a frame leaving the window leaves its information behind: its own lines (each facade's map "
        "error marginalised over that frame alone), its set and carried priors, moved through the odometry onto the "
        "next frame (a fixed-lag smoother's marginalisation prior), so that frames without facades keep what the "
        "earlier ones measured (without it, a window of frames without facades floats and the next facade's set prior "
        "pulls it along the facade: docs/interval.md, Tracking)",
    )
    suspect_arc_ratio: float = Field(
        1.4, gt=1.0, description="hybrid.suspect_arc_ratio for the tracked measurements (safeguard 11): a match "
        "that binds an end of [θ] is a suspect when [θ] without it is this many times wider. Lower than hybrid's "
        "2.5 because the tracker's arc is already the narrow carried one, and a wrong match that cuts it by a third "
        "is carried on: with 2.5 the Kaiserslautern seed-1 tracked sets held the truth in 96.7 % of the frames, "
        "with 1.4 in 99.7 % (docs/interval.md, Tracking)",
    )
    crossing_lines: Literal["drop", "alternatives"] = Field(
        "drop",
        description="hybrid.crossing_lines for the tracked measurements (drop: with alternatives the tracked sets "
        "of the OSM / Kaiserslautern reproduce drives held the truth in 99.6 / 99.3 % of the frames instead of "
        "99.9 / 99.9 %; docs/interval.md, Tightness)",
    )
    orientation_splits: int = Field(
        4,
        ge=1,
        le=64,
        description="hybrid.orientation_splits for the tracked measurements (1: one arc). With 4 sub-arcs and 4 end "
        "splits the tracked sets of the nine reproduce drives hold the truth in every frame, as with one arc, and "
        "are 6–14 % smaller in small side, 0.2–9 % in orientation (session 35; earlier, before the corner trim and "
        "the peak rule, 4 sub-arcs lost the truth in up to 2 % of the frames; docs/interval.md, Tracking)",
    )
    orientation_end_splits: int = Field(
        4,
        ge=1,
        le=64,
        description="hybrid.orientation_end_splits for the tracked measurements: the first and last sub-arc that "
        "keep a polygon split again into this many pieces, each tested (1: off)",
    )
    refine_angle_cell_deg: float = Field(
        0.0,
        ge=0,
        description="hybrid.hough.refine_angle_cell_deg for the tracked measurements (0: the preset's coarse cells "
        "only; with 0.1° the tracked LoD2 seed-1 sets held the truth in 74.7 % of the frames instead of 96.0 %: "
        "a narrower wrong line is carried on; docs/interval.md, Tracking)",
    )


class GlobalConfig(_Section):
    """``hybrid-global``: every pose set consistent with the measurements inside a wide prior, as disjoint
    components, pruned over time (docs/interval.md, "Global localization")."""

    orientation_splits: int = Field(
        1,
        ge=1,
        le=64,
        description="hybrid.orientation_splits for every cell's run (1: one arc, as the figures of docs/interval.md "
        "'Global localization' were measured; pieces are carried over time as in hybrid-track)",
    )
    refine_angle_cell_deg: float = Field(
        0.0,
        ge=0,
        description="hybrid.hough.refine_angle_cell_deg for every cell's run (0: the preset's coarse cells only; "
        "with 0.1° the Kaiserslautern seed-0 drive held the truth in a set in 93.3 % of the frames instead of "
        "100 %: pieces are carried on, as in hybrid-track)",
    )
    prune_alternatives: bool = Field(
        False,
        description="hybrid.prune_alternatives for every cell's run (off: with it the Kaiserslautern seed-2 drive "
        "held the truth in a set in 96.7 % of the frames instead of 99.2 % — a wrong association the hull of a "
        "line's facades had tolerated; docs/interval.md, Global localization)",
    )
    suspect_arc_ratio: float = Field(
        1.4, gt=1.0, description="hybrid.suspect_arc_ratio for every cell's run (safeguard 11), as hybrid-track's: "
        "carried pieces are narrow, and a wrong match that cuts one by a third is carried on — with hybrid's 2.5 "
        "the Kaiserslautern seed-1 drive of make reproduce held the truth in a set in 95.7 % of the frames, with "
        "1.4 in 99.7 % (docs/interval.md, Global localization)",
    )
    crossing_lines: Literal["drop", "alternatives"] = Field(
        "drop",
        description="hybrid.crossing_lines for every cell's run (drop: an alternatives match relies on the pruning "
        "of a line's facades, which the cells run without; not measured with alternatives)",
    )
    cell_m: float = Field(
        10.0, gt=0, description="side of the position cells the prior box is tiled with (m); each cell × yaw cell "
        "is one run of the interval pipeline, the regime its association was tuned in (a ±5 m prior)",
    )
    cell_deg: float = Field(20.0, gt=0, le=360, description="width of the yaw cells (deg; the ±10° of the tuned prior)")
    split_factor: float = Field(
        1.5, ge=1.0, description="a carried piece wider than this × the cell (position side or yaw) is split in two",
    )
    score_decay: float = Field(
        0.8, ge=0, le=1,
        description="a piece's score: decay × its previous score + its evidence in this frame (evidence)",
    )
    evidence: Literal["field", "facades"] = Field(
        "field", description="a measured piece's evidence in a frame, at its bounded fit: 'field' — the mean over "
        "the frame's projected scan (hybrid_global.likelihood: its beams in the height band) of the likelihood "
        "field's log p(d) − log p(far) against the published facades, each return deep inside a building (the "
        "solid raster of solid_buildings) counting −(log p(0) − log p(far)) × inside_penalty; the same beams for "
        "every hypothesis, so more visible map gives no bonus; 'facades' — Σ over its matched facades of "
        "log(1 + the points within 0.3 m of the facade), which did not separate the hypotheses of the ambiguous "
        "start (docs/interval.md, Global localization)",
    )
    inside_penalty: float = Field(
        1.0, ge=0, description="evidence 'field': a return inside a solid building counts −this × the gain of a "
        "return on a facade (0: such returns count as far from the map)",
    )
    likelihood: LikelihoodConfig = Field(
        default_factory=LikelihoodConfig, description="evidence 'field': the likelihood field and the projected "
        "scan it scores (as mcl's)",
    )
    retest_every: int = Field(
        4, ge=1, description="a piece in which no line matched is tested by the pipeline again only every this many "
        "frames; it is carried untested in between — sound, a test only removes poses",
    )
    window_estimate: bool = Field(
        True, description="while a single set remains, the estimate is hybrid-track's sliding window "
        "(hybrid_track.*: the facades' map errors shared over the window, the carried prior) over the frames since "
        "it became single, each pose in its frame's set; off: each frame's own bounded LM in its best piece",
    )
    max_pieces: int = Field(
        20000, ge=1, description="refuse (frame status failed) a prior that needs more cells than this",
    )
    solid_buildings: bool = Field(
        True, description="free-space test: the sensor, its returns and its rays before them are never inside a "
        "published building (assumed solid, opaque in the scanned band, outline within the map bound + "
        "solid_margin_m); sub-boxes of every piece that contradict it are removed",
    )
    solid_margin_m: float = Field(
        0.5, ge=0, description="added to √2 × the map position bound when eroding footprints (m)")
    grid_free_space: bool = Field(
        True, description="with an occupancy-grid map (indoors): the sensor lies within √2 × the map position "
        "bound + solid_margin_m of a known-free cell of the grid; sub-boxes whose every pose puts it farther (in "
        "walls, unknown or unmapped space) are removed. Only the sensor is tested against the grid, not the rays "
        "(rays pass through open doors into unknown space); the wall blobs are too thin to erode into solid cells",
    )
    solid_raster_m: float = Field(0.5, gt=0, description="cell of the solid-building raster (m)")
    sub_cell_m: float = Field(2.5, gt=0, description="position side of the free-space test's sub-boxes (m)")
    sub_cell_deg: float = Field(5.0, gt=0, description="yaw width of the free-space test's sub-boxes (deg)")
    ray_sectors: int = Field(72, ge=1, description="azimuth sectors; one sample ray (its longest return) per sector")
    ray_fractions: tuple[float, ...] = Field(
        (0.2, 0.4, 0.6, 0.8, 0.95), description="free points along each sample ray, as fractions of its lower range",
    )
    mapped_walls: bool = Field(
        True, description="long walls in the scan are mapped: a sub-box is removed when at least max_unexplained "
        "long straight runs of returns have no published facade near them for any of its poses",
    )
    wall_min_support: int = Field(50, ge=10, description="boxes of a long run (mapped_walls)")
    wall_min_span_m: float = Field(6.0, gt=0, description="length of a long run (m; mapped_walls)")
    wall_tol_m: float = Field(1.0, ge=0, description="added to √2 × the map position bound around a run's point (m)")
    wall_tol_deg: float = Field(6.0, ge=0, description="added to the map angle bound for a run's direction (deg)")
    max_unexplained: int = Field(1, ge=1, description="runs without a facade that remove a sub-box (mapped_walls)")
    min_solid_hits: int = Field(
        2, ge=1, description="a sub-box is removed when at least this many sample points are inside a building "
        "for all its poses (1 would trust every single return)",
    )
