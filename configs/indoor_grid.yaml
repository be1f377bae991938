# The interval method against an occupancy grid beam by beam (hybrid.contractor: grid; docs/interval.md
# "Indoors"): SIVIA-style branch and bound with a q-relaxed intersection, from the prior's box. The bounds it
# states: at most 35 % of a frame's beams are outliers; every other beam's true endpoint lies within 0.10 m of
# an occupied cell and its ray crosses no occupied or unobserved cell until 0.3 m short of it (free space);
# the sensor stands in an observed free cell; ranges and beam directions within the sensor profile's bounds.
# Returns up to 30 m (the range the logs' reference maps are built to); longer ones give their free ray. For 2D laser logs with a grid
# (their reference map, a ROS map, the Wean map) and simulate-indoor scenarios.
hybrid:
  contractor: grid
  max_range_m: 30.0
  grid:
    delta_m: 0.10
    outlier_fraction: 0.35
    free_space: true
    free_clearance_m: 0.3
    resolution_m: 0.05
    resolution_deg: 0.25
