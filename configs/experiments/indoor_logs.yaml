# Real-log benchmark of the indoor baselines (issue 13): AMCL and the EKF on every corrected CARMEN log of the
# data root × seeds 0, 1, 2. Each log is localised against the occupancy grid built from its own reference
# poses (SLAM-corrected, not independent truth: the tables say so), with odometry derived from consecutive
# reference poses and seeded noise (docs/indoor.md "Laser logs").
#   hybridloc sweep configs/experiments/indoor_logs.yaml --out results/indoor_logs --workers 2
name: indoor_logs
datasets:
  - {name: acapulco, path: "${HYBRIDLOC_DATA}/radish_carmen_corrected_logs/acapulco-corrected.log.gz"}
  - {name: belgioioso, path: "${HYBRIDLOC_DATA}/radish_carmen_corrected_logs/belgioioso-corrected.log.gz"}
  - {name: csail, path: "${HYBRIDLOC_DATA}/radish_carmen_corrected_logs/csail-corrected.log.gz"}
  - {name: edmonton, path: "${HYBRIDLOC_DATA}/radish_carmen_corrected_logs/edmonton-corrected.log.gz"}
  - {name: fhw, path: "${HYBRIDLOC_DATA}/radish_carmen_corrected_logs/fhw-corrected.log.gz"}
  - {name: freiburg-079, path: "${HYBRIDLOC_DATA}/radish_carmen_corrected_logs/freiburg-079-corrected.log.gz"}
  - {name: freiburg-101, path: "${HYBRIDLOC_DATA}/radish_carmen_corrected_logs/freiburg-101-corrected.log.gz"}
  - {name: freiburg-campus, path: "${HYBRIDLOC_DATA}/radish_carmen_corrected_logs/freiburg-campus-corrected.log.gz"}
  - {name: infinite-corridor,
     path: "${HYBRIDLOC_DATA}/radish_carmen_corrected_logs/infinite-corridor-corrected.log.gz"}
  - {name: intel, path: "${HYBRIDLOC_DATA}/radish_carmen_corrected_logs/intel-corrected.log.gz"}
  - {name: orebro, path: "${HYBRIDLOC_DATA}/radish_carmen_corrected_logs/orebro-corrected.log.gz"}
  # the Freiburg robot-mapping course's CSAIL log (raw odometry + scan-matched poses as reference)
  - {name: freiburg-csail, path: "${HYBRIDLOC_DATA}/freiburg_robot_mapping_exercise_data/csail.log"}
methods: [amcl, ekf]
seeds: [0, 1, 2]
