"""benchmarks/interval_ablation.py's exact set (x), the oracle behind the documented floors of the reproduce
targets: it must contain the true pose whenever the published facades are within the bounds (else the "floor"
would be too small), and exclude poses the bounds rule out (else it would not be a floor)."""

from __future__ import annotations

import importlib.util
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from hybridloc_cli.geometry.angles import Arc
from hybridloc_cli.geometry.interval import Interval

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def ablation():
    spec = importlib.util.spec_from_file_location("interval_ablation", ROOT / "benchmarks" / "interval_ablation.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _scene(rng, pos_bound, angle_bound):
    """Three true walls around a pose (roughly at right angles), their published copies (each endpoint moved
    within ± pos_bound per axis, kept only where the direction stays within angle_bound), and each wall's exact
    line in the sensor frame."""
    truth = np.array([rng.uniform(-2, 2), rng.uniform(-2, 2), rng.uniform(-np.pi, np.pi)])
    a1s, a2s, normals, lines = [], [], [], []
    phi0 = rng.uniform(0, 2 * np.pi)
    for k in range(3):
        phi = phi0 + k * np.pi / 2 + (rng.uniform(-0.3, 0.3) if k else 0.0)
        n = np.array([np.cos(phi), np.sin(phi)])  # outward normal, seen from the sensor: d < 0
        u = np.array([-n[1], n[0]])
        centre = truth[:2] - rng.uniform(6, 20) * n + rng.uniform(-5, 5) * u
        half = rng.uniform(3, 10)
        v1, v2 = centre - half * u, centre + half * u
        while True:
            p1 = v1 + rng.uniform(-pos_bound, pos_bound, 2)
            p2 = v2 + rng.uniform(-pos_bound, pos_bound, 2)
            d = p2 - p1
            if abs(np.angle(np.exp(1j * (np.arctan2(d[1], d[0]) - np.arctan2(u[1], u[0]))))) <= angle_bound:
                break
        pn = np.array([d[1], -d[0]]) / np.linalg.norm(d)
        pn = pn if pn @ n > 0 else -pn
        a1s.append(p1), a2s.append(p2), normals.append(pn)
        a_l = float(phi - truth[2])
        d_l = float(n @ (v1 - truth[:2]))
        eps = 1e-9
        lines.append(SimpleNamespace(facades=(k,), line=SimpleNamespace(alpha=Interval(a_l - eps, a_l + eps),
                                                                        d=Interval(d_l - eps, d_l + eps))))
    pub = SimpleNamespace(facades=SimpleNamespace(a1=np.array(a1s), a2=np.array(a2s), normal=np.array(normals)))
    return truth, pub, lines


@pytest.mark.parametrize("seed", range(40))
def test_the_exact_set_holds_the_truth_and_nothing_the_bounds_rule_out(ablation, seed):
    from shapely.geometry import MultiPoint, Point, Polygon

    rng = np.random.default_rng(seed)
    pos_bound, angle_bound = 0.9, np.deg2rad(3.5)
    truth, pub, seen = _scene(rng, pos_bound, angle_bound)
    origin = np.zeros(2)
    th0 = Arc.around(truth[2] + rng.uniform(-0.1, 0.1), np.deg2rad(10.0))
    poly, arc = ablation.exact_set(pub, seen, origin, 5.0, th0, pos_bound, angle_bound)
    assert arc is not None and arc.contains(truth[2])
    assert Polygon(poly).buffer(1e-6).contains(Point(truth[:2]))
    # every pose the bounds allow (checked directly on random poses) is inside — an enclosure up to the θ
    # sampling (0.02°: a few mm of lever at these ranges) — and the set is not larger than those poses' hull
    # (else the documented floors would be too high): half of the poses from the prior, half from the set's box
    n = 20000
    lo, hi = np.min(poly, axis=0), np.max(poly, axis=0)
    t = np.concatenate([rng.uniform(-5.0, 5.0, (n // 2, 2)), rng.uniform(lo, hi, (n // 2, 2))])
    th = np.concatenate([th0.lo + rng.uniform(0.0, th0.width, n // 2), arc.lo + rng.uniform(0.0, arc.width, n // 2)])
    ok = np.ones(n, bool)
    for m in seen:
        ang = m.line.alpha.mid + th
        nw = np.stack([np.cos(ang), np.sin(ang)], axis=1)
        off = m.line.d.mid + np.einsum("ij,ij->i", nw, t)
        slack = pos_bound * np.abs(nw).sum(axis=1)
        f = m.facades[0]
        for p in (pub.facades.a1[f], pub.facades.a2[f]):
            ok &= np.abs(nw @ p - off) <= slack
        pn = pub.facades.normal[f]
        ok &= np.abs(np.angle(np.exp(1j * (ang - np.arctan2(pn[1], pn[0]))))) <= angle_bound
    hull = Polygon(poly).buffer(0.01)
    assert all(hull.contains(Point(q)) for q in t[ok])
    assert all(arc.contains(a) for a in th[ok])
    sampled = MultiPoint(t[ok]).convex_hull
    assert Polygon(poly).area <= 1.15 * sampled.area + 0.05
    # and it is a real contraction: three walls leave far less than the 10 m × 10 m prior
    assert Polygon(poly).area < 0.5 * 100.0 and not ok.all()
