"""Scenario simulator: worlds over real or procedural maps, LiDAR ray casting, map errors, priors.

``simulate(params, out_dir, rng)`` writes one drive as a scenario directory (DESIGN §3); the stages live in
``city`` (procedural map), ``trajectory`` (the drive), ``scene`` and ``world`` (3D world, ray casting),
``lidar`` (sweeps with bounded noise), ``maperror`` (the published map) and ``writers`` (the files).
"""

from .simulate import simulate

__all__ = ["simulate"]
