# `make reproduce`: the papers' experiments as a sweep (docs/reproduce.md). Run by `hybridloc reproduce`, which
# reads this file, applies its options (--frames, --seeds, --scenarios, --data) and writes results/paper/summary.md
# and summary.json from the sweep's runs.csv (mean ± std over the seeds). `hybridloc sweep` runs it as it is too.
#
# Dataset names are `<scenario>` or `<scenario>.<run>`: the runs of one scenario share its simulated drive (the
# four indoor runs are one simulation each seed, evaluated with four configurations). A dataset whose map is
# missing from the data root is replaced by its `fallback:` (the procedural city), and the summary says so.
# The longest runs come first, so that the last wave of runs is short: Kaiserslautern (HDL-64 scans, ≈ 130–155 s of
# CPU each), then the indoor full system (≈ 65 s), the Karlsruhe drives (≈ 50–75 s), the indoor ablations (7–35 s);
# Dask starts ready tasks in the file's order (the simulations first). The summary's order is the papers'.
name: reproduce
methods: [all]
seeds: [0, 1, 2]
plots: true

# shared blocks (YAML anchors; `<<:` merges a block into a mapping)
x-indoor: &indoor {scenario: ubot-lab, locations: [A, B, C, D], repeats: 5, seed: "{seed}"}
# Every outdoor drive: 300 frames at 10 Hz, the prior ± 5 m / ± 10° (interval paper §VII), and dead-reckoned
# odometry whose per-step errors stay within 2 % + 2 cm and 0.1° (drawn at ≤ 80 % of them) for every method alike;
# the bounds are declared in the scenario, so hybrid-track carries its sets under exactly these.
x-drive: &drive {frames: 300, seed: "{seed}", prior_radius: 5.0, prior_yaw_deg: 10.0,
                 odometry.bounds: [0.02, 0.02, 0.1]}
x-karlsruhe: &karlsruhe
  <<: *drive
  map: "${HYBRIDLOC_DATA}/citygml_karlsruhe_g3m/lindenallee_kranichweg_v1.gml"
  map_crs: "EPSG:31467"           # the file names no srsName: DHDN / Gauss-Krüger zone 3 (its PROVENANCE.md)
  sensor: cepton-vista
x-procedural-vista: &procedural-vista {<<: *drive, procedural: true, sensor: cepton-vista}

datasets:
  # Table III: an HDL-64 over Kaiserslautern city-centre OSM, map error kitti-osm (± 2.5 m, ± 6°)
  - name: kaiserslautern_kitti_osm
    simulate:
      <<: *drive
      map: "${HYBRIDLOC_DATA}/osm_kaiserslautern/kaiserslautern_cc.osm.gz"
      sensor: hdl64
      map_error: kitti-osm
      map_error.pos_bound_m: 2.5
      map_error.angle_bound_deg: 6.0
    config: ../paper_kitti_osm.yaml
    fallback:
      name: procedural_kitti_osm
      simulate: {<<: *drive, procedural: true, sensor: hdl64, map_error: kitti-osm, map_error.pos_bound_m: 2.5,
                 map_error.angle_bound_deg: 6.0}
      config: ../paper_kitti_osm.yaml
  # fusion paper Fig. 10, Table 2 (full system) and Fig. 13 (the EKF's sensor ablations)
  - name: indoor_ubot_lab
    simulate_indoor: *indoor
    config: ../indoor_all.yaml
    methods: [ekf, amcl, iamcl]
  - name: indoor_ubot_lab.imu_enc
    simulate_indoor: *indoor
    config: ../indoor_imu_enc.yaml
    methods: [ekf]
  - name: indoor_ubot_lab.rgbd
    simulate_indoor: *indoor
    config: ../indoor_rgbd.yaml
    methods: [ekf]
  - name: indoor_ubot_lab.lidar
    simulate_indoor: *indoor
    config: ../indoor_lidar.yaml
    methods: [ekf]
  # interval paper Table I: map error lod2 (± 0.9 m, ± 3.5°)
  - name: karlsruhe_lod2
    simulate: {<<: *karlsruhe, map_error: lod2, map_error.pos_bound_m: 0.9, map_error.angle_bound_deg: 3.5}
    config: ../paper_lod2.yaml
    fallback:
      name: procedural_lod2
      simulate: {<<: *procedural-vista, map_error: lod2, map_error.pos_bound_m: 0.9, map_error.angle_bound_deg: 3.5}
      config: ../paper_lod2.yaml
  # Table II: the same drive (same seed), map error osm (± 1.8 m, ± 4.5°)
  - name: karlsruhe_osm
    simulate: {<<: *karlsruhe, map_error: osm, map_error.pos_bound_m: 1.8, map_error.angle_bound_deg: 4.5}
    config: ../paper_osm.yaml
    fallback:
      name: procedural_osm
      simulate: {<<: *procedural-vista, map_error: osm, map_error.pos_bound_m: 1.8, map_error.angle_bound_deg: 4.5}
      config: ../paper_osm.yaml
