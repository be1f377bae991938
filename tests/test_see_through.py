"""A building wall is opaque in the box stage's height band: a line the scan sees through is not a wall.

Found on a simulated Karlsruhe OSM drive (seed 1, odometry noise): from frame 100 a row of street trees was the
only line in the window of a facade hidden behind it, and `hybrid-track`'s set missed the truth in 45 of the
last 50 frames. The lower rays pass between and under the crowns to the wall behind, so many boxes of the
line's azimuth bins lie far behind it; on a wall none do.
"""

from __future__ import annotations

import numpy as np

from hybridloc_cli.features.boxes import Boxes2D
from hybridloc_cli.geometry.interval import Interval
from hybridloc_cli.methods.hybrid.hough import LocalLine
from hybridloc_cli.methods.hybrid.localizer import behind_shares


def _boxes(points: np.ndarray) -> Boxes2D:
    rho, phi = np.hypot(points[:, 0], points[:, 1]), np.arctan2(points[:, 1], points[:, 0])
    return Boxes2D(Interval(rho - 0.05, rho + 0.05), Interval(phi - 0.002, phi + 0.002), points,
                   np.arange(len(points)))


def _line(support: np.ndarray) -> LocalLine:
    return LocalLine(0, Interval(np.pi - 0.01, np.pi + 0.01), Interval(-10.2, -9.8), support[[0, -1]], support,
                     len(support), 8.0, support)


def _scene(rng, n_rays: int, trees: bool, occluder: bool = False):
    """Rays fanning over ±20° towards a wall 10 m ahead (x = 10), 4 rings each. ``trees``: the line is a row of
    trunks 10 m ahead and the wall is 4.5 m behind it; the two lower rings of a ray between trunks (and one
    of four through the crowns) reach the wall. ``occluder``: a car 6 m ahead hides part of a wall."""
    az = rng.uniform(-np.deg2rad(20), np.deg2rad(20), n_rays)
    pts, on_line = [], []
    for a in az:
        d = np.array([np.cos(a), np.sin(a)])
        y = 10.0 * np.tan(a)
        for ring in range(4):
            if trees:
                in_trunk = (y % 4.0) < 1.2  # trunks and crowns every 4 m
                through = (not in_trunk and ring < 2) or (in_trunk and ring == 0)
                r = (14.5 if through else 10.0) / np.cos(a)
                on = not through
            elif occluder and -1.0 < y < 1.0 and ring < 2:
                r, on = 6.0 / np.cos(a), False
            else:
                r, on = 10.0 / np.cos(a), True
            pts.append(r * d + rng.uniform(-0.02, 0.02, 2))
            on_line.append(on)
    return np.array(pts), np.flatnonzero(on_line)


def test_a_wall_is_opaque_and_a_tree_row_is_not():
    rng = np.random.default_rng(3)
    wall_pts, wall_sup = _scene(rng, 400, trees=False)
    tree_pts, tree_sup = _scene(rng, 400, trees=True)
    car_pts, car_sup = _scene(rng, 400, trees=False, occluder=True)
    wall, tree, car = (behind_shares([_line(s)], _boxes(p), 2.5)[0] for p, s in
                       ((wall_pts, wall_sup), (tree_pts, tree_sup), (car_pts, car_sup)))
    assert wall == 0.0
    assert car == 0.0  # something in front of a wall does not make it transparent
    assert tree > 0.3


def test_a_recess_within_the_margin_is_not_seen_through():
    """A generalised facade whose wall steps back 1.5 m over part of its length: those boxes lie behind the
    fitted line by less than the margin (2.5 m), so the wall is still opaque."""
    rng = np.random.default_rng(4)
    pts, sup = _scene(rng, 400, trees=False)
    step = pts[:, 1] > 2.0
    pts[step, 0] += 1.5
    share = behind_shares([_line(np.flatnonzero(~step))], _boxes(pts), 2.5)[0]
    assert share == 0.0
