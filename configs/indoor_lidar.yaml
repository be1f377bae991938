# Fig. 13 ablation (3): IMU + encoders + LiDAR corners (gated association; Eq. 9 needs the camera); no RGB-D.
extends: indoor_all.yaml
methods: [ekf]
ekf:
  indoor: {use_camera: false, use_lidar: true}
