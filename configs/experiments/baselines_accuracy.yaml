# docs/baselines.md "Accuracy on simulated drives": MCL (400 particles) and the outdoor EKF on one procedural drive
# (HDL-64, 200 frames, simulator seed 1, priors ±5 m / ±10°) with an exact map and with the `osm` map error, over the
# run seeds 0–9 (MCL's random draws; the EKF and the prior do not depend on them). No data needed; about 3 min:
#
#   hybridloc sweep configs/experiments/baselines_accuracy.yaml --out results/baselines_accuracy --workers 2
#
# results/baselines_accuracy/summary.md: mean ± std over the seeds; runs.csv: each seed's figures.
name: baselines_accuracy
methods: [mcl, ekf, prior]
seeds: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]

datasets:
  - name: procedural_exact
    simulate: {procedural: true, frames: 200, seed: 1, sensor: hdl64, map_error: none}
  - name: procedural_osm
    simulate: {procedural: true, frames: 200, seed: 1, sensor: hdl64, map_error: osm}
