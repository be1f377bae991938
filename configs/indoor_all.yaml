# Fusion paper, indoor (§4–5): the full system IMU+Enc+RGB-D+LiDAR (Fig. 10, Fig. 12, Table 2) and the AMCL /
# IAMCL baselines (Table 1). Use:  hybridloc run SCENARIO_DIR --config configs/indoor_all.yaml --out RESULTS
# The ablations of Fig. 13 extend this file: indoor_imu_enc.yaml, indoor_rgbd.yaml, indoor_lidar.yaml.
methods: [ekf, amcl, iamcl]
ekf:
  disagreement_threshold_m: 0.2     # D_ther = 200 mm (§4)
  # a 2D RPLIDAR in a room: short ranges and short walls
  min_range_m: 0.15
  max_range_m: 8.0
  azimuth_bins: 360
  min_cluster_points: 6
  min_leg_points: 4
  min_leg_length_m: 0.25
  max_leg_rms_m: 0.05
  max_corner_gap_m: 0.3
  abp_sigma_r_m: 0.01
  corner_sigma_m: 0.03
  corner_orientation_sigma_deg: 3.0
  # wheel encoders (4096 pulses/rev) + IMU: translation σ ≈ 3 % of the step, far below the car defaults
  motion: {alpha1: 0.01, alpha2: 0.0001, alpha3: 0.001, alpha4: 0.0001}
  indoor:
    use_camera: true
    use_lidar: true
    qr_yaw_sigma_deg: 1.0           # heading from the code's plane: measured error 0.5–1.0° (1 σ) in ubot-lab
