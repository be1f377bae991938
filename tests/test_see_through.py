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


def _behind_shares_per_line(lines, boxes, margin_m):
    """The see-through test as it was written before it ran over all lines at once (per line, in numpy): the
    reference the compiled candidate filter must equal bit for bit."""
    from hybridloc_cli.geometry.angles import wrap_pi
    from hybridloc_cli.methods.hybrid.localizer import BEHIND_BIN_RAD, _tls_normal

    def wrap1(a):
        w = (a + np.pi) % (2.0 * np.pi) - np.pi
        return w + 2.0 * np.pi if w <= -np.pi else w

    out = np.zeros(len(lines))
    ph, ctr = boxes.phi.mid, boxes.centre
    order = np.argsort(ph, kind="stable")
    ph_sorted = ph[order]
    for i, ln in enumerate(lines):
        prim = np.asarray(ln.primary, dtype=np.int64)
        if len(prim) < 3:
            continue
        q = ctr[prim]
        c0 = q.mean(axis=0)
        n = _tls_normal(q - c0)
        if n @ c0 > 0:
            n = -n
        p_prim = ph[prim]
        pc = float(np.arctan2(np.mean(np.sin(p_prim)), np.mean(np.cos(p_prim))))
        rel = wrap_pi(p_prim - pc)
        lo, hi = float(rel.min()), float(rel.max())
        k_prim = np.floor(rel / BEHIND_BIN_RAD).astype(np.int64)
        k0 = int(k_prim.min())
        held = np.zeros(int(k_prim.max()) - k0 + 1, dtype=bool)
        held[k_prim - k0] = True
        a, b = wrap1(pc + lo - 1e-9), wrap1(pc + hi + 1e-9)
        if hi - lo >= np.pi:
            cand = np.arange(len(ph))
        elif a <= b:
            cand = order[np.searchsorted(ph_sorted, a, "left"):np.searchsorted(ph_sorted, b, "right")]
        else:
            cand = np.concatenate([order[np.searchsorted(ph_sorted, a, "left"):],
                                   order[:np.searchsorted(ph_sorted, b, "right")]])
        r = wrap_pi(ph[cand] - pc)
        keep = (r >= lo) & (r <= hi)
        in_bins = cand[keep][held[np.floor(r[keep] / BEHIND_BIN_RAD).astype(np.int64) - k0]]
        if not len(in_bins):
            continue
        s = ctr[in_bins] @ n - float(n @ c0)
        out[i] = float(np.mean(s < -margin_m))
    return out


def test_the_shares_over_all_lines_equal_the_per_line_test():
    """behind_shares (all lines' element-wise work at once, the candidate boxes filtered in one compiled call)
    gives bit for bit what the per-line test gave: random scenes of walls and clutter all around the sensor,
    lines across the ±π seam, lines wider than half a turn, lines of 0–2 boxes, repeated boxes."""
    rng = np.random.default_rng(11)
    for _ in range(60):
        n = int(rng.integers(50, 3000))
        pts = rng.uniform(-60.0, 60.0, (n, 2))
        wall = rng.random(n) < 0.5
        pts[wall, 0] = rng.choice([-12.0, 9.0, 20.0]) + rng.normal(0.0, 0.1, wall.sum())
        boxes = _boxes(pts)
        lines = []
        for _ in range(int(rng.integers(1, 12))):
            kind = rng.integers(0, 4)
            if kind == 0:  # boxes of one azimuth range (some across the seam at ±π)
                c = rng.uniform(-np.pi, np.pi)
                rel = np.abs(((boxes.phi.mid - c) + np.pi) % (2 * np.pi) - np.pi)
                sup = np.flatnonzero(rel < rng.uniform(0.01, 0.6))
            elif kind == 1:  # anywhere (wider than half a turn)
                sup = rng.choice(n, int(rng.integers(3, 200)))
            elif kind == 2:  # too few
                sup = rng.choice(n, int(rng.integers(0, 3)))
            else:  # the wall's boxes
                sup = np.flatnonzero(wall)[: int(rng.integers(3, 400))]
            if len(sup) == 0:
                sup = np.zeros(0, dtype=np.int64)
            lines.append(LocalLine(0, Interval(0.0, 0.1), Interval(-10.0, -9.0), np.zeros(2, dtype=np.int64),
                                   sup, len(sup), 5.0, sup))
        margin = float(rng.choice([0.5, 2.5]))
        got = behind_shares(lines, boxes, margin)
        want = _behind_shares_per_line(lines, boxes, margin)
        assert np.array_equal(got.view(np.int64), want.view(np.int64))


def _elevated_scene(rng, n_rays: int, kind: str):
    """Rays of a 3D scanner (8 rings from −1° to +6° elevation) fanning over ±20° towards a line 10 m ahead
    (x = 10) with a tall building 30 m ahead behind it. ``kind``: ``low_wall`` — a wall whose top is 0.5 m above
    the sensor: the upper rings pass over it to the building (a garage row before a house); ``trees`` —
    trunks every 4 m and crowns from 0.3 to 2 m above the sensor: the lower rays between the trunks and some
    through the leaves reach the building, below the crowns' top. Returns (points (N, 2), heights (N,) relative
    to the sensor, the line's support)."""
    az = rng.uniform(-np.deg2rad(20), np.deg2rad(20), n_rays)
    el = np.deg2rad(np.linspace(-1.0, 6.0, 8))
    pts, z, on_line = [], [], []
    for a in az:
        d = np.array([np.cos(a), np.sin(a)])
        y = 10.0 * np.tan(a)
        for e in el:
            z_line = 10.0 * np.tan(e)
            if kind == "low_wall":
                hit = z_line <= 0.5
            else:  # crowns from 0.3 m to 2 m (three of four rays hit the leaves), trunks 0.4 m wide
                hit = z_line <= 2.0 and ((y % 4.0) < 0.4 or (z_line >= 0.3 and rng.random() < 0.75))
            x = 10.0 if hit else 30.0
            pts.append(x / np.cos(a) * d + rng.uniform(-0.02, 0.02, 2))
            z.append(x * np.tan(e))
            on_line.append(hit)
    return np.array(pts), np.array(z), np.flatnonzero(on_line)


def test_rays_over_a_low_wall_do_not_make_it_transparent():
    """Found on the simulated Karlsruhe OSM drive of `make reproduce` (seed 0, frames 220–244): a 53 m garage-row
    facade 24–45 m away, 2.6 m high, whose upper rays reach a house 50 m away within the height band — 21 % of
    its azimuth bins' boxes behind it, so the see-through test dropped a correct line in 25 frames. A ray that
    passes the line above the line's highest return is no evidence that the wall lets rays through: with the
    boxes' heights those rays are left out, and the tree row is still seen through."""
    rng = np.random.default_rng(5)
    pts, z, sup = _elevated_scene(rng, 300, "low_wall")
    boxes = _boxes(pts)
    assert behind_shares([_line(sup)], boxes, 2.5)[0] > 0.3  # without heights: seen through
    assert behind_shares([_line(sup)], boxes, 2.5, z)[0] == 0.0
    pts, z, sup = _elevated_scene(rng, 300, "trees")
    assert behind_shares([_line(sup)], _boxes(pts), 2.5, z)[0] > 0.3
    # a 2D scan (every height 0) gives what it gave without heights
    pts, sup = _scene(rng, 400, trees=True)
    flat = np.zeros(len(pts))
    assert behind_shares([_line(sup)], _boxes(pts), 2.5, flat)[0] == behind_shares([_line(sup)], _boxes(pts), 2.5)[0]
