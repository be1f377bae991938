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
