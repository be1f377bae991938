"""Geometry: outward-rounded interval arithmetic, circular angle intervals, SE(2), convex polygons."""
