"""``hybrid.crossing_lines: alternatives``: a line whose boxes a non-parallel facade's line holds too is kept as
a match naming both facades (one of them is its wall), a corner's lines are still dropped, and a facade whose
direction fits no θ of the set leaves such a match before Eq. 5."""

from __future__ import annotations

import numpy as np
from boxworld import make_scene
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from shapely import affinity
from shapely.geometry import Point, Polygon, box

from hybridloc_cli.config import RunConfig
from hybridloc_cli.geometry.angles import Arc
from hybridloc_cli.geometry.interval import Interval
from hybridloc_cli.methods.hybrid import localizer
from hybridloc_cli.methods.hybrid.hough import LocalLine
from hybridloc_cli.methods.hybrid.localizer import HybridPipeline, _fitting_facades, _resolve_shared
from hybridloc_cli.methods.hybrid.position import Match
from hybridloc_cli.sensors import get_profile
from hybridloc_cli.types import Facades

PROFILE = get_profile("hdl64")
BOUND = np.deg2rad(6.0)


def _facades() -> Facades:
    """A: a wall at x = 15 facing the sensor at the origin (outward normal −x); D: a wall near it whose
    normal is 20° away from A's (beyond 2 × 6° + 1°: not nearly parallel)."""
    a = np.pi + np.deg2rad(20.0)
    u = np.array([-np.sin(a), np.cos(a)])
    c = np.array([14.0, 3.0])
    a1 = np.array([(15.0, 8.0), tuple(c - 3 * u)])
    a2 = np.array([(15.0, -8.0), tuple(c + 3 * u)])
    return Facades(a1, a2, np.arange(2)).with_bounds(2.5, BOUND)


def _line(facade: int, boxes: np.ndarray, alpha: float = np.pi) -> LocalLine:
    return LocalLine(facade, Interval(alpha - 0.01, alpha + 0.01), Interval(-15.2, -14.8), boxes[[0, -1]], boxes,
                     len(boxes), 8.0, boxes)


def test_a_line_whose_boxes_a_crossing_line_holds_names_both_facades():
    """A's line from its 150 boxes; D's window holds 100 of them and its iHT takes them (D's own wall is not
    seen). Dropping both loses A's wall; with alternatives each line — D's, all of whose boxes are A's line's
    too, and A's, two thirds of whose are D's — is a match naming D and A (A's is the wall), with all its
    boxes (a share that large is one wall's, not a corner's)."""
    fac = _facades()
    lines = [_line(0, np.arange(150)), _line(1, np.arange(50, 150))]
    drop, n_drop = _resolve_shared(lines, fac, 200)
    assert drop == [] and n_drop == 2
    alt, n_alt = _resolve_shared(lines, fac, 200, crossing="alternatives")
    assert [(m.line.facade, set(m.facades)) for m in alt] == [(0, {0, 1}), (1, {0, 1})]
    assert [len(m.line.support) for m in alt] == [150, 100] and n_alt == 0


def test_a_corners_lines_leave_out_the_boxes_they_share():
    """Two walls meeting at a corner: their lines share the 15 corner boxes — a tenth of the smaller support
    but not the same wall. Those few boxes of the other wall may tilt each line beyond the bounds, so with
    alternatives each line keeps only the boxes the other does not have (they are extracted again from those)
    and names both facades; with ``drop`` neither is used."""
    fac = _facades()
    lines = [_line(0, np.arange(0, 150)), _line(1, np.arange(135, 235))]
    assert _resolve_shared(lines, fac, 300) == ([], 2)
    alt, dropped = _resolve_shared(lines, fac, 300, crossing="alternatives")
    assert dropped == 0 and [(m.line.facade, set(m.facades)) for m in alt] == [(0, {0, 1}), (1, {0, 1})]
    assert np.array_equal(alt[0].line.support, np.arange(0, 135))
    assert np.array_equal(alt[1].line.support, np.arange(150, 235))


def test_a_facade_whose_direction_fits_no_heading_leaves_the_match():
    """Eq. 5 for a match naming A and D: θ ∈ [α_m] − [α_l] for A or for D. With the true heading 0 and
    [θ_init] = ±10° only A's arc meets it (D's is 20° ± 6.6° away): D leaves and the match constrains [θ] as
    A's alone; a prior arc that meets neither facade's arc leaves no facade (None)."""
    fac = _facades()
    m = Match((1, 0), _line(1, np.arange(100)))
    (out,) = _fitting_facades(fac, [m], Arc.around(0.0, np.deg2rad(10.0)))
    assert out.facades == (0,)
    assert _fitting_facades(fac, [m], Arc.around(np.deg2rad(10.0), np.deg2rad(5.0)))[0].facades == (1, 0)
    assert _fitting_facades(fac, [m], Arc.around(np.deg2rad(19.0), np.deg2rad(10.0)))[0].facades == (1,)
    assert _fitting_facades(fac, [m], Arc.around(np.deg2rad(-40.0), np.deg2rad(5.0))) is None
    assert _fitting_facades(fac, [Match((0,), m.line)], Arc.around(np.deg2rad(-40.0), np.deg2rad(5.0)))[0].facades \
        == (0,), "a single facade is never removed here (Eq. 5 decides)"


def _cfg(crossing: str) -> RunConfig:
    cfg = RunConfig()
    cfg.hybrid.hough.preset = "authors-code"
    cfg.hybrid.crossing_lines = crossing
    return cfg


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(0, 2**31 - 1))
def test_truth_is_inside_the_set_with_alternatives_in_random_scenes(seed):
    """Containment as a property with ``crossing_lines: alternatives`` (random buildings, map jitter and LiDAR
    noise inside their bounds, a prior holding the truth): never an empty set, the truth inside every set."""
    scene = make_scene(np.random.default_rng(seed), PROFILE)
    fs = HybridPipeline(scene.published, PROFILE, _cfg("alternatives").hybrid).feasible_set(scene.frame)
    assert fs.status in ("ok", "no_facades"), f"seed {seed}: {fs.status}"
    if fs.status == "ok":
        t = scene.truth
        assert Polygon(fs.polygon + fs.origin).distance(Point(t.x, t.y)) <= 1e-3, f"seed {seed}"
        assert fs.theta.contains(t.yaw), f"seed {seed}"
    else:
        assert not fs.matches


def _street(rng) -> list[Polygon]:
    """Houses along both sides of a street, each turned by up to ±25° and 0.5–2.5 m from its neighbour: the
    facades of neighbours are not parallel and lie in each other's windows (what gives crossing lines)."""
    polys: list[Polygon] = []
    for side in (-1, 1):
        x = -30.0
        while x < 30:
            w, depth = rng.uniform(6, 11), rng.uniform(8, 12)
            p = affinity.rotate(box(-w / 2, -depth / 2, w / 2, depth / 2), rng.uniform(-25, 25), origin=(0, 0))
            p = affinity.translate(p, x + w / 2, side * (rng.uniform(7, 9) + depth / 2))
            if all(p.distance(q) >= 0.5 for q in polys) and p.distance(Point(0, 0)) > 6:
                polys.append(p)
            x += w + rng.uniform(0.5, 2.5)
    return polys


def _street_set(seed: int, crossing: str):
    scene = make_scene(np.random.default_rng(seed), PROFILE, buildings=_street(np.random.default_rng(seed + 1000)))
    return scene, HybridPipeline(scene.published, PROFILE, _cfg(crossing).hybrid).feasible_set(scene.frame)


def _inside(fs, t) -> bool:
    return Polygon(fs.polygon + fs.origin).distance(Point(t.x, t.y)) <= 1e-3 and bool(fs.theta.contains(t.yaw))


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(0, 2**31 - 1))
def test_truth_is_inside_the_set_with_alternatives_in_random_streets(seed):
    scene, fs = _street_set(seed, "alternatives")
    assert fs.status == "ok", f"seed {seed}: {fs.status}"
    assert _inside(fs, scene.truth), f"seed {seed}"


def test_alternatives_are_used_in_streets_and_make_the_sets_smaller(monkeypatch):
    """Over 30 streets (seeds 0–29): some frames keep crossing lines as alternatives (measured: 4), every set
    holds the truth in both modes, and the sets are smaller on average (measured: 20.6 against 22.1 m²)."""
    used = []
    real = localizer.HybridPipeline._alternative_lines

    def counting(self, matches, alt, *args):
        used.append(len(alt))
        return real(self, matches, alt, *args)

    monkeypatch.setattr(localizer.HybridPipeline, "_alternative_lines", counting)
    areas = {"drop": [], "alternatives": []}
    for seed in range(30):
        for mode in areas:
            scene, fs = _street_set(seed, mode)
            assert fs.status == "ok" and _inside(fs, scene.truth), f"seed {seed} ({mode})"
            areas[mode].append(Polygon(fs.polygon).area)
    assert len(used) >= 3
    assert np.mean(areas["alternatives"]) < 0.97 * np.mean(areas["drop"])


def _sup_line(facade: int, primary: np.ndarray, extra: np.ndarray, alpha: float = np.pi) -> LocalLine:
    support = np.union1d(primary, extra)
    return LocalLine(facade, Interval(alpha - 0.01, alpha + 0.01), Interval(-15.2, -14.8), primary[[0, -1]],
                     support, len(primary), 8.0, primary)


def test_with_crossing_share_peak_a_crossing_line_is_ambiguous_only_through_its_peak_lines_boxes():
    """``hybrid.crossing_share: peak``. A line's support is the union of the hypotheses the iHT hulled; only
    the peak line's (``primary``) is what the line was fitted to. Found on the simulated Karlsruhe OSM drive of
    `make reproduce` (seed 0, frames 146–162): the line of an 8.8 m facade hulled a second hypothesis through 27
    boxes of a wall 42° away; the two lines shared those boxes and both were dropped, though neither peak line
    held a box of the other's wall — 92 seen facades of that drive went unmatched for that reason. With
    ``peak`` (the default) a crossing pair is ambiguous when the peak lines share boxes (a corner; the same wall
    seen from two windows); parallel partners group through any shared box of their supports either way (the
    hull of a group only widens the constraint)."""
    fac = _facades()
    a = _sup_line(0, np.arange(150), np.arange(300, 330))
    d = _sup_line(1, np.arange(300, 400), np.zeros(0, dtype=np.int64), alpha=np.pi + np.deg2rad(20.0))
    matches, dropped = _resolve_shared([a, d], fac, 500, crossing_share="peak")
    assert dropped == 0 and [m.facades for m in matches] == [(0,), (1,)]
    # support (the rule before session 34): the supports' shared boxes decide
    assert _resolve_shared([a, d], fac, 500, crossing_share="support") == ([], 2)
    # the peak lines share boxes (a corner): ambiguous either way
    d2 = _sup_line(1, np.arange(130, 230), np.zeros(0, dtype=np.int64), alpha=np.pi + np.deg2rad(20.0))
    assert _resolve_shared([a, d2], fac, 500, crossing_share="peak") == ([], 2)
    # a parallel facade's line whose second hypothesis runs through A's boxes: one match naming both
    both = Facades(np.array([(15.0, 8.0), (16.0, 20.0)]), np.array([(15.0, -8.0), (16.0, 9.0)]),
                   np.arange(2)).with_bounds(2.5, BOUND)
    c = _sup_line(1, np.arange(400, 480), np.arange(100, 130))
    for rule in ("peak", "support"):
        (m,) = _resolve_shared([a, c], both, 500, crossing_share=rule)[0]
        assert set(m.facades) == {0, 1}
