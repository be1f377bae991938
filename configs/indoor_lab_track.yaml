# hybrid-track with the scan-to-grid contractor on simulate-indoor scenarios (ubot-lab; docs/indoor.md
# "Interval tracking on ubot-lab"): the contractor of configs/indoor_grid.yaml, carried from frame to frame with the
# scenario's own encoder + IMU odometry (the dataset's default; no synthetic odometry) under the bounds its
# scenario.yaml declares (odometry_bounds:, derived by simulate-indoor from its error model: wheel calibration,
# 5 sigma of the slip, one encoder pulse, the chord model, the IMU bias and its walk over the run and 5 sigma of
# its noise, x 1.25; seeds 0-2: 3.9 % of the step + 7.2 mm, 0.54 deg per 0.2 s frame). No odometry section here:
# one would override the scenario's (configs/indoor_track.yaml's are the laser logs'). The scan bounds are the
# logs' (35 % outliers, delta 0.10 m): the 20 ms laser latency, the skew of a 10 Hz head while the robot turns,
# the 0.5 deg / 1.1 cm mount error, people and glass make at most 18 % of a frame's beams outliers at the true
# pose (seeds 0-2, every frame; benchmarks/bench_ubot_track.py measures it).
extends: indoor_grid.yaml
