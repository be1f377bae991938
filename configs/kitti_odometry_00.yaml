# KITTI odometry sequence 00 (= KITTI raw 2011_10_03_drive_0027, residential Karlsruhe): the shared folder
# kitti_odometry_seq00_drive0027 (scans of frames 0-9, KITTI_00_gt.txt, calib.txt without Tr).
#
# Georeferencing (docs/datasets.md, "KITTI odometry"): the anchor is the LiDAR at frame 0.
# - Position: the OXTS (IMU) fix of frame 0 quoted in the folder's PROVENANCE (lat 48.98254523586602,
#   lon 8.39036610004500, alt 116.382141113280 m) moved by the IMU->LiDAR lever arm of the 2011_10_03
#   calib_imu_to_velo.txt as quoted in public docs (T_velo_imu: T = -0.8086759 0.3195559 -0.7997231, R ~ I):
#   the LiDAR is 0.867 m from the fix (0.81 m ahead, 0.32 m right, 0.80 m up), roll/pitch at frame 0 taken
#   as 0 (their effect on the horizontal lever arm is a few cm).
# - Heading: fitted, not measured by a compass. KittiGps_converted.txt (GTSAM example data, 470 fixes at
#   ~1 Hz) ASSUMING its X/Y are east/north metres (the file does not say): a 2D rigid fit (rotation,
#   translation, and GPS-clock time offset) of the IMU positions of KITTI_00_gt.txt (cam0 pose . Tr . T_velo_imu)
#   to the fixes gives a rotation of 59.530 deg, RMS 0.315 m, max 0.636 m over 469 fixes, GT time 0 = 46534.939
#   s of day (fitting the LiDAR positions instead of the IMU's: 59.527 deg, RMS 0.583 m, as PROVENANCE's 0.63 m).
#   The rotation takes the level LiDAR frame of frame 0 to east/north, i.e. it is the LiDAR's geographic
#   heading (0 = east, CCW). tests/test_datasets_kitti_odometry.py recomputes both numbers from the files.
#   If the GPS axes were grid (UTM) axes instead, the true heading would be ~0.46 deg larger.
dataset:
  path: ${HYBRIDLOC_DATA}/kitti_odometry_seq00_drive0027
  poses_file: KITTI_00_gt.txt
  anchor_lat: 48.98255011309
  anchor_lon: 8.39037533634
  anchor_alt_m: 117.185
  anchor_heading_deg: 59.530
  # seq 00's Tr (Velodyne -> rectified cam0) from the KITTI odometry calib, quoted in PROVENANCE.md
  velo_to_cam: [4.276802385584e-04, -9.999672484946e-01, -8.084491683471e-03, -1.198459927713e-02,
                -7.210626507497e-03, 8.081198471645e-03, -9.999413164504e-01, -5.403984729748e-02,
                9.999738645903e-01, 4.859485810390e-04, -7.206933692422e-03, -2.921968648686e-01]
  # Odometry here is DERIVED (consecutive ground-truth relative poses + seeded noise), not measured.
  # alpha1..4 of the odometry motion model, car-like: 2 % of rotation, 0.18 deg per metre, 2 % of distance.
  odometry_noise: [0.0004, 0.00001, 0.0004, 0.0001]
prior:
  pos_radius_m: 5.0
  yaw_radius_deg: 10.0
