# Interval paper §VII, Table I: "Evaluation of T_1 with LOD2 Map".
#   map uncertainty   ± 0.9 m horizontal position, ± 3.5° facade orientation (the LOD2 map)
#   initial pose      ± 5 m, ± 10° (the paper's GNSS prior)
#   MCL baseline      400 particles, uniform in the first prior box × yaw interval, weighted mean after
#                     resampling
# `hybridloc reproduce` simulates the drive with the `lod2` map-error model inside these bounds and runs this
# file (docs/reproduce.md). By hand:  hybridloc run SCENARIO_DIR --config configs/paper_lod2.yaml
# Everything else keeps hybridloc's defaults (written out in each run's config.yaml); in particular the
# position polygon is the rigorous one (hybrid.polygon_mode: rigorous), which widens the paper's stripes for
# the lever arm of [θ] so that the set provably contains the truth.
methods: [all]
map:
  pos_bound_m: 0.9
  angle_bound_deg: 3.5
prior:
  pos_radius_m: 5.0
  yaw_radius_deg: 10.0
mcl:
  particles: 400
# AMCL / IAMCL are the fusion paper's indoor baselines; their defaults are tuned for a 2D RPLIDAR (16 m range,
# 60 beams, nav2's likelihood field). Outdoors they use MCL's likelihood field (3D scan projected in the
# 1.8-4.0 m height band, 60 m range, 180 beams, σ_hit 0.5 m) and car odometry noise; with the indoor defaults
# they diverge on these drives (tens of metres).
amcl:
  motion: {alpha1: 0.02, alpha2: 0.0001, alpha3: 0.01, alpha4: 0.0001}
  likelihood: &outdoor_field
    resolution_m: 0.2
    sigma_hit_m: 0.5
    z_hit: 0.9
    z_rand: 0.1
    max_distance_m: 5.0
    beams: 180
    min_range_m: 1.0
    max_range_m: 60.0
iamcl:
  base:  # IAMCL's own update triggers and particle floor, restated (a partial `base` starts from AMCL's)
    update_min_d: 0.05
    update_min_a: 0.05
    min_particles: 2000
    motion: {alpha1: 0.02, alpha2: 0.0001, alpha3: 0.01, alpha4: 0.0001}
    likelihood: *outdoor_field
