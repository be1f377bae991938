# hybrid-track on 2D laser logs with the scan-to-grid contractor (docs/interval.md "Indoors"): the sets of
# configs/indoor_grid.yaml carried from scan to scan with the odometry's declared bounds. The logs' synthetic
# odometry is then drawn within 0.8 × those bounds (dataset.odometry_model: bounded; every method of the run
# sees the same odometry) instead of the logs' default Gaussian model (α = 0.05, 0.01, 0.05, 0.01). The bounds
# are those of wheel odometry, per scan step: translation 5 % of the step + 2 cm per axis; heading 0.2° + 3 %
# of the turn + 1° per metre (a wheelbase error grows the heading error with the turn, unequal wheel
# diameters with the distance; UMBmark-sized systematic errors of ~1–3 %). These logs' steps are 0.1 m
# (freiburg-079) to 3 m apart, with in-place turns of up to ~60°, so a bound per step alone would be either far
# too loose on the short steps or too tight on the long ones.
extends: indoor_grid.yaml
dataset:
  odometry_model: bounded
odometry:
  trans_bound_frac: 0.05
  trans_bound_m: 0.02
  yaw_bound_deg: 0.2
  yaw_bound_frac: 0.03
  yaw_bound_deg_per_m: 1.0
