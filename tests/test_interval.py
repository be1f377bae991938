"""Enclosure of every interval operation: random points of the operands map inside the result, and our
result encloses an independent outward-rounded implementation (mpmath's ``iv``, and codac when present)."""

from __future__ import annotations

import math

import mpmath
import numpy as np
from conftest import skip_unless_ci
from hypothesis import given, settings
from hypothesis import strategies as st

from hybridloc_cli.geometry.interval import Interval, dot2, polar_to_box, rotate_box

finite = st.floats(min_value=-1e3, max_value=1e3, allow_nan=False, allow_infinity=False)
angles = st.floats(min_value=-20.0, max_value=20.0, allow_nan=False)
widths = st.floats(min_value=0.0, max_value=5.0, allow_nan=False)


def iv(lo, w):
    return Interval(np.array([lo]), np.array([lo + w]))


def samples(x: Interval, n=64, seed=0):
    rng = np.random.default_rng(seed)
    lo, hi = float(x.lo[0]), float(x.hi[0])
    return np.concatenate([[lo, hi], rng.uniform(lo, hi, n)])


def mp_iv(x: Interval):
    return mpmath.iv.mpf([float(x.lo[0]), float(x.hi[0])])


def encloses_mp(ours: Interval, ref) -> bool:
    # ref is an mpmath interval (outward rounded at 53 bits); ours must contain it
    return mpmath.mpf(float(ours.lo[0])) <= ref.a and ref.b <= mpmath.mpf(float(ours.hi[0]))


@settings(max_examples=300, deadline=None)
@given(finite, widths, finite, widths)
def test_add_sub_mul_enclose(a, wa, b, wb):
    x, y = iv(a, wa), iv(b, wb)
    mpmath.iv.prec = 53
    for op, mop in ((Interval.__add__, lambda p, q: p + q), (Interval.__sub__, lambda p, q: p - q),
                    (Interval.__mul__, lambda p, q: p * q)):
        r = op(x, y)
        assert encloses_mp(r, mop(mp_iv(x), mp_iv(y)))
        xs, ys = samples(x), samples(y)
        vals = mop(xs[:, None], ys[None, :])
        assert np.all(vals >= r.lo[0]) and np.all(vals <= r.hi[0])


@settings(max_examples=400, deadline=None)
@given(angles, st.floats(min_value=0.0, max_value=7.0))
def test_sin_cos_enclose(a, w):
    x = iv(a, w)
    mpmath.iv.prec = 53
    for ours, ref, f in ((x.sin(), mpmath.iv.sin(mp_iv(x)), np.sin), (x.cos(), mpmath.iv.cos(mp_iv(x)), np.cos)):
        assert encloses_mp(ours, ref), (a, w, ours, ref)
        v = f(samples(x, 256))
        assert np.all(v >= ours.lo[0]) and np.all(v <= ours.hi[0])
        # not absurdly wide: within 1e-12 of mpmath's tight result
        assert float(ours.hi[0]) - float(ref.b) < 1e-12 and float(ref.a) - float(ours.lo[0]) < 1e-12


def test_sin_cos_extrema_included_exactly_at_critical_points():
    x = Interval(np.array([math.pi / 2 - 1e-9]), np.array([math.pi / 2 + 1e-9]))
    assert x.sin().hi[0] == 1.0
    y = Interval(np.array([math.pi]), np.array([math.pi]))
    assert y.cos().lo[0] == -1.0
    assert Interval(np.array([0.0]), np.array([7.0])).sin().lo[0] == -1.0


def test_outward_rounding_encloses_the_exact_sum_of_doubles():
    r = Interval.point(np.array([0.1])) + Interval.point(np.array([0.2]))
    mpmath.mp.prec = 200
    exact = mpmath.mpf(0.1) + mpmath.mpf(0.2)  # the real sum of the two doubles, not representable
    assert mpmath.mpf(r.lo[0]) < exact < mpmath.mpf(r.hi[0])
    assert r.hi[0] - r.lo[0] < 1e-15
    mpmath.mp.prec = 53


def test_sqr_respects_dependency():
    x = Interval(np.array([-2.0]), np.array([3.0]))
    s = x.sqr()
    assert s.lo[0] == 0.0 and 9.0 <= s.hi[0] < 9.0 + 1e-12
    assert (x * x).lo[0] < 0  # the naive product is wider


@settings(max_examples=200, deadline=None)
@given(finite, widths, finite, widths, angles, st.floats(min_value=0, max_value=0.5))
def test_rotate_box_encloses_rotated_points(x0, wx, y0, wy, t0, wt):
    bx, by, th = iv(x0, wx), iv(y0, wy), iv(t0, wt)
    rx, ry = rotate_box(bx, by, th)
    rng = np.random.default_rng(1)
    xs = rng.uniform(bx.lo[0], bx.hi[0], 500)
    ys = rng.uniform(by.lo[0], by.hi[0], 500)
    ts = rng.uniform(th.lo[0], th.hi[0], 500)
    px = np.cos(ts) * xs - np.sin(ts) * ys
    py = np.sin(ts) * xs + np.cos(ts) * ys
    assert np.all(rx.contains(px)) and np.all(ry.contains(py))


@settings(max_examples=200, deadline=None)
@given(st.floats(min_value=0.5, max_value=100), widths, angles, st.floats(min_value=0, max_value=0.5))
def test_polar_to_box_encloses(r0, wr, p0, wp):
    rho, phi = iv(r0, wr), iv(p0, wp)
    bx, by = polar_to_box(rho, phi)
    rng = np.random.default_rng(2)
    rs = rng.uniform(rho.lo[0], rho.hi[0], 500)
    ps = rng.uniform(phi.lo[0], phi.hi[0], 500)
    assert np.all(bx.contains(rs * np.cos(ps))) and np.all(by.contains(rs * np.sin(ps)))


@settings(max_examples=200, deadline=None)
@given(finite, widths, finite, widths, finite, widths, finite, widths)
def test_dot2_encloses(a, wa, b, wb, c, wc, d, wd):
    ax, ay, bx, by = iv(a, wa), iv(b, wb), iv(c, wc), iv(d, wd)
    r = dot2(ax, ay, bx, by)
    rng = np.random.default_rng(3)
    s = [rng.uniform(v.lo[0], v.hi[0], 300) for v in (ax, ay, bx, by)]
    vals = s[0] * s[2] + s[1] * s[3]
    assert np.all(r.contains(vals))


def test_set_operations():
    a = Interval(np.array([0.0, 5.0]), np.array([2.0, 6.0]))
    b = Interval(np.array([1.0, 7.0]), np.array([3.0, 8.0]))
    i = a.intersect(b)
    assert i.lo[0] == 1.0 and i.hi[0] == 2.0
    assert bool(i.is_empty()[1])
    h = a.hull(b)
    assert h.lo[1] == 5.0 and h.hi[1] == 8.0
    assert list(a.intersects(b)) == [True, False]


def test_cross_check_with_codac():
    """Our sin, cos and products enclose codac's (run in a subprocess: importing codac into a process breaks
    OpenCV's QR detector there — a cv::Mat step assertion — so it never enters the test process)."""
    import importlib.util
    import json
    import subprocess
    import sys

    if importlib.util.find_spec("codac") is None:
        skip_unless_ci("codac is not installed (a dev dependency)")
    rng = np.random.default_rng(7)
    los, ws = rng.uniform(-10, 10, 200), rng.uniform(0, 4, 200)
    cases = [(float(lo), float(lo + w)) for lo, w in zip(los, ws, strict=True)]
    script = (
        "import json, sys, codac\n"
        "out = []\n"
        "for lo, hi in json.loads(sys.stdin.read()):\n"
        "    x = codac.Interval(lo, hi)\n"
        "    out.append([[f.lb(), f.ub()] for f in (codac.sin(x), codac.cos(x), x * codac.cos(x))])\n"
        "print(json.dumps(out))\n"
    )
    res = subprocess.run([sys.executable, "-c", script], input=json.dumps(cases), capture_output=True, text=True,
                         check=True, timeout=120)
    ref = json.loads(res.stdout)
    for (lo, hi), theirs in zip(cases, ref, strict=True):
        ours = Interval(np.array([lo]), np.array([hi]))
        for mine, (tlo, thi) in zip((ours.sin(), ours.cos(), ours * ours.cos()), theirs, strict=True):
            assert mine.lo[0] <= tlo and thi <= mine.hi[0]
