# The tracker's sub-arcs and end splits at 8 against 4 (docs/interval.md "Tracking", "8 sub-arcs / 8 end
# splits": measured in session 36 and not kept — 0.1° of KITTI-OSM orientation for 15–45 % more time per frame)
# on the three outdoor drives of `make reproduce` (the same simulator parameters, so the same drives; the 4 + 4
# point is the default). Needs the real maps (HYBRIDLOC_DATA). About 17 min on 1 worker:
#
#   hybridloc sweep configs/experiments/track_splits8.yaml --out results/track_splits8 --workers 2
#
name: track_splits8
methods: [hybrid-track]
seeds: [0, 1, 2]
grid:
  hybrid_track.orientation_splits: [4, 8]
  hybrid_track.orientation_end_splits: [4, 8]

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
