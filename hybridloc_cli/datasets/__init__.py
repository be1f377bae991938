"""Datasets: KITTI raw, KITTI odometry, scenario directories, 2D laser logs; priors."""
