# Fig. 13 ablation (2): IMU + encoders + RGB-D (QR codes, Eq. 3, 4, 11); no LiDAR corners.
extends: indoor_all.yaml
methods: [ekf]
ekf:
  indoor: {use_camera: true, use_lidar: false}
