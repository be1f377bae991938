# The interval method indoors (no paper compares it there): walls of the occupancy grid as facades, 2D scan
# points as boxes. Map bounds of two 5 cm cells and 2°; the iHT tuned for 360-beam scans (walls of 12+ returns).
# On simulate-indoor ubot-lab (seed 0, frames 0-300; docs/interval.md "Indoors"): 300 frames ok, 99.0 % of
# frames contain the truth, average set radii 0.25 / 0.36 m, orientation 3.5°; RMSE bounded 0.167 m.
# map.occupancy_walls: lines fits straight walls to dashed grids (laser logs).
map:
  pos_bound_m: 0.10
  angle_bound_deg: 2.0
hybrid:
  # lines shared with a non-parallel wall's are dropped (the default), not kept as alternatives: at indoor
  # corners alternatives held the truth in 97.5 % of ubot-lab location D's 120 frames instead of 99.2 %
  crossing_lines: drop
  max_range_m: 16.0
  max_facade_distance_m: 16.0
  hough:
    preset: planar   # 0.5° × 2 cm cells, peaks ≥ 0.95·v and 5× the mean, walls of 12+ returns, facades ≥ 0.5 m
