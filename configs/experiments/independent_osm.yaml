# Independent drives over OSM maps (issues 11 and 12): the setting of "What must hold" — an HDL-64, the published
# map's errors within 0.5 m / 1° (the `osm` model: regional offset + per-building jitter + generalisation)
# declared to the methods as ± 1.0 m / ± 2°, the prior ± 5 m / ± 10°, and dead-reckoned odometry whose per-step
# errors stay within 2 % + 2 cm and 0.1° (drawn at ≤ 80 % of them) for every method alike. Two maps the
# pipeline was not tuned on: the real OSM of West Oakland (osmnx test data) and the procedural city, 120 frames
# each, seeds 0–2 (docs/interval.md "Independent drives"). About 8 min on 2 cores:
#
#   hybridloc sweep configs/experiments/independent_osm.yaml --out results/independent_osm --workers 2
#
# results/independent_osm/summary.md has the mean ± std over the seeds.
name: independent_osm
methods: [hybrid, unbounded, hybrid-track, mcl]
seeds: [0, 1, 2]

x-drive: &drive {frames: 120, seed: "{seed}", sensor: hdl64, prior_radius: 5.0, prior_yaw_deg: 10.0,
                 map_error: osm, map_error.pos_bound_m: 0.5, map_error.angle_bound_deg: 1.0,
                 odometry.bounds: [0.02, 0.02, 0.1]}

datasets:
  - name: west_oakland
    simulate: {<<: *drive, map: "${HYBRIDLOC_DATA}/osm_osmnx_testdata/West-Oakland_2017-10-10.osm.bz2"}
    map_pos_bound: 1.0
    map_angle_bound: 2.0
  - name: procedural_osm
    simulate: {<<: *drive, procedural: true}
    map_pos_bound: 1.0
    map_angle_bound: 2.0
