# The bounded estimate's cost (docs/interval.md "The estimate"): the paper's Eq. 11 against the map-error cost
# (hybrid.lm_cost: map-error, σ = hybrid.lm_map_sigma × the map bounds) on the three outdoor drives of
# `make reproduce` — the same simulator parameters, so the same drives (in one DIR with a reproduction, the
# simulations are shared). Needs the real maps (HYBRIDLOC_DATA). About 15 min on 2 cores:
#
#   hybridloc sweep configs/experiments/lm_cost.yaml --out results/lm_cost --workers 2
#
# results/lm_cost/summary.md has the mean ± std over the seeds; the `paper` rows of both lm_map_sigma values are
# the same runs' settings twice (σ is not used by Eq. 11).
name: lm_cost
methods: [hybrid, mcl, prior]
seeds: [0, 1, 2]
grid:
  hybrid.lm_cost: [paper, map-error]
  hybrid.lm_map_sigma: [0.333, 0.577]

x-drive: &drive {frames: 300, seed: "{seed}", prior_radius: 5.0, prior_yaw_deg: 10.0,
                 odometry.bounds: [0.02, 0.02, 0.1]}
x-karlsruhe: &karlsruhe
  <<: *drive
  map: "${HYBRIDLOC_DATA}/citygml_karlsruhe_g3m/lindenallee_kranichweg_v1.gml"
  map_crs: "EPSG:31467"
  sensor: cepton-vista

datasets:
  - name: kaiserslautern_kitti_osm
    simulate:
      <<: *drive
      map: "${HYBRIDLOC_DATA}/osm_kaiserslautern/kaiserslautern_cc.osm.gz"
      sensor: hdl64
      map_error: kitti-osm
      map_error.pos_bound_m: 2.5
      map_error.angle_bound_deg: 6.0
    config: ../paper_kitti_osm.yaml
  - name: karlsruhe_lod2
    simulate: {<<: *karlsruhe, map_error: lod2, map_error.pos_bound_m: 0.9, map_error.angle_bound_deg: 3.5}
    config: ../paper_lod2.yaml
  - name: karlsruhe_osm
    simulate: {<<: *karlsruhe, map_error: osm, map_error.pos_bound_m: 1.8, map_error.angle_bound_deg: 4.5}
    config: ../paper_osm.yaml
