# Fig. 13 ablation (1): IMU + encoders only (dead reckoning from the first prior).
extends: indoor_all.yaml
methods: [ekf]
ekf:
  indoor: {use_camera: false, use_lidar: false}
