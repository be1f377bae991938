"""Scenario simulator: worlds over real or procedural maps, LiDAR ray casting, map errors, priors."""
