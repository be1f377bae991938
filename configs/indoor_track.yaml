# hybrid-track on 2D laser logs with the scan-to-grid contractor (docs/interval.md "Indoors"): the sets of
# configs/indoor_grid.yaml carried from scan to scan with the odometry's declared bounds. The logs' synthetic
# odometry is then drawn within 0.8 × those bounds (dataset.odometry_model: bounded; every method of the run
# sees the same odometry): 5 % + 5 cm per axis and 2° per scan — wheel odometry over steps of ~1 m (up to 3 m)
# and in-place turns of up to ~60° — instead of the logs' default Gaussian model (α = 0.05, 0.01, 0.05, 0.01).
extends: indoor_grid.yaml
dataset:
  odometry_model: bounded
odometry:
  trans_bound_frac: 0.05
  trans_bound_m: 0.05
  yaw_bound_deg: 2.0
