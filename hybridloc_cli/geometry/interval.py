"""Vectorised interval arithmetic with outward rounding.

An :class:`Interval` holds two float64 arrays of equal shape, the lower and upper bounds. Every operation
returns an interval that *encloses* the exact result over all points of its operands (the inclusion
property): results of IEEE-754 ``+ − ×`` are correctly rounded to nearest, so widening each computed bound by
one ulp outward (``np.nextafter``) encloses the exact value. ``sin``/``cos`` of numpy are not correctly
rounded; their bounds are widened by :data:`TRIG_SLACK` (absolute, ≈ 18 ulp at 1), far more than any libm /
SIMD implementation's error, and the extrema ±1 are included whenever a critical point might lie inside the
argument interval (the test is made with a safety margin, so a near-miss widens rather than narrows).

An empty interval has ``lo > hi`` (``lo = +inf, hi = −inf``). Operations on empty operands give empty results
for ``intersect``; arithmetic on empty intervals is not meaningful and callers check :meth:`is_empty` first.

References
----------
L. Jaulin, M. Kieffer, O. Didrit, É. Walter, *Applied Interval Analysis*, Springer 2001 (the interval paper's
[13]).
"""

from __future__ import annotations

import numpy as np

TWO_PI = 2.0 * np.pi
#: absolute widening of sin/cos results (≈ 18 ulp of 1.0)
TRIG_SLACK = 4e-15
_INF = np.inf


def _down(x: np.ndarray) -> np.ndarray:
    return np.nextafter(x, -_INF)


def _up(x: np.ndarray) -> np.ndarray:
    return np.nextafter(x, _INF)


def _arr(x) -> np.ndarray:
    return np.asarray(x, dtype=np.float64)


class Interval:
    """Closed intervals ``[lo, hi]``, element-wise over numpy arrays (broadcasting like numpy)."""

    __slots__ = ("lo", "hi")
    __array_priority__ = 1000  # make ndarray ⊙ Interval defer to Interval's reflected operators

    def __init__(self, lo, hi=None) -> None:
        lo = _arr(lo)
        hi = lo if hi is None else _arr(hi)
        if lo.shape != hi.shape:
            lo, hi = np.broadcast_arrays(lo, hi)
        self.lo = lo
        self.hi = hi

    # ---------------------------------------------------------------- construction
    @classmethod
    def point(cls, x) -> Interval:
        """Degenerate intervals [x, x] (x is exactly representable: it is a float64 already)."""
        x = _arr(x)
        return cls(x, x.copy())

    @classmethod
    def around(cls, mid, rad) -> Interval:
        """[mid − rad, mid + rad], rounded outward."""
        mid, rad = _arr(mid), _arr(rad)
        return cls(_down(mid - rad), _up(mid + rad))

    @classmethod
    def empty(cls, shape=()) -> Interval:
        return cls(np.full(shape, _INF), np.full(shape, -_INF))

    # ---------------------------------------------------------------- properties
    @property
    def shape(self) -> tuple[int, ...]:
        return self.lo.shape

    def __len__(self) -> int:
        return len(self.lo)

    def __getitem__(self, idx) -> Interval:
        return Interval(self.lo[idx], self.hi[idx])

    def __repr__(self) -> str:
        if self.lo.ndim == 0:
            return f"Interval([{self.lo!r}, {self.hi!r}])"
        return f"Interval(shape={self.shape})"

    def is_empty(self) -> np.ndarray:
        return ~(self.lo <= self.hi)

    @property
    def mid(self) -> np.ndarray:
        """Midpoints (rounded to nearest; not an enclosure)."""
        return 0.5 * self.lo + 0.5 * self.hi

    @property
    def rad(self) -> np.ndarray:
        """Upper bound of the radius (half width)."""
        return _up(0.5 * _up(self.hi - self.lo))

    @property
    def width(self) -> np.ndarray:
        return _up(self.hi - self.lo)

    def contains(self, x) -> np.ndarray:
        x = _arr(x)
        return (self.lo <= x) & (x <= self.hi)

    def encloses(self, other: Interval) -> np.ndarray:
        return (self.lo <= other.lo) & (other.hi <= self.hi)

    # ---------------------------------------------------------------- set operations
    def intersect(self, other: Interval) -> Interval:
        other = as_interval(other)
        return Interval(np.maximum(self.lo, other.lo), np.minimum(self.hi, other.hi))

    def hull(self, other: Interval) -> Interval:
        other = as_interval(other)
        return Interval(np.minimum(self.lo, other.lo), np.maximum(self.hi, other.hi))

    def intersects(self, other: Interval) -> np.ndarray:
        other = as_interval(other)
        return (self.lo <= other.hi) & (other.lo <= self.hi)

    def inflate(self, r) -> Interval:
        """[lo − r, hi + r], rounded outward (r ≥ 0)."""
        r = _arr(r)
        return Interval(_down(self.lo - r), _up(self.hi + r))

    # ---------------------------------------------------------------- arithmetic
    def __neg__(self) -> Interval:
        return Interval(-self.hi, -self.lo)

    def __add__(self, other) -> Interval:
        other = as_interval(other)
        return Interval(_down(self.lo + other.lo), _up(self.hi + other.hi))

    __radd__ = __add__

    def __sub__(self, other) -> Interval:
        other = as_interval(other)
        return Interval(_down(self.lo - other.hi), _up(self.hi - other.lo))

    def __rsub__(self, other) -> Interval:
        return as_interval(other) - self

    def __mul__(self, other) -> Interval:
        other = as_interval(other)
        a, b, c, d = self.lo, self.hi, other.lo, other.hi
        p1, p2, p3, p4 = a * c, a * d, b * c, b * d
        lo = np.minimum(np.minimum(p1, p2), np.minimum(p3, p4))
        hi = np.maximum(np.maximum(p1, p2), np.maximum(p3, p4))
        return Interval(_down(lo), _up(hi))

    __rmul__ = __mul__

    def sqr(self) -> Interval:
        """x² (tighter than x·x: the dependency is respected)."""
        a, b = self.lo, self.hi
        lo2, hi2 = a * a, b * b
        hi = np.maximum(lo2, hi2)
        lo = np.where((a <= 0) & (b >= 0), 0.0, np.minimum(lo2, hi2))
        return Interval(np.maximum(_down(lo), 0.0), _up(hi))

    # ---------------------------------------------------------------- elementary functions
    def cos(self) -> Interval:
        """cos over each interval: maxima at 2kπ, minima at π + 2kπ."""
        return _periodic(self, np.cos, max_phase=0.0, min_phase=np.pi)

    def sin(self) -> Interval:
        """sin over each interval: maxima at π/2 + 2kπ, minima at −π/2 + 2kπ."""
        return _periodic(self, np.sin, max_phase=0.5 * np.pi, min_phase=-0.5 * np.pi)


def as_interval(x) -> Interval:
    """An Interval as is; numbers and arrays as degenerate intervals."""
    return x if isinstance(x, Interval) else Interval.point(x)


def _contains_phase(lo: np.ndarray, hi: np.ndarray, phase: float) -> np.ndarray:
    """Whether some ``phase + 2kπ`` may lie in [lo, hi] (true on near misses: conservative)."""
    eps = 1e-12 * np.maximum(1.0, np.maximum(np.abs(lo), np.abs(hi)))
    k = np.ceil((lo - eps - phase) / TWO_PI)
    return phase + k * TWO_PI <= hi + eps


def _periodic(x: Interval, f, max_phase: float, min_phase: float) -> Interval:
    lo, hi = x.lo, x.hi
    flo, fhi = f(lo), f(hi)
    rlo = np.minimum(flo, fhi) - TRIG_SLACK
    rhi = np.maximum(flo, fhi) + TRIG_SLACK
    full = (hi - lo) >= TWO_PI
    rhi = np.where(full | _contains_phase(lo, hi, max_phase), 1.0, np.minimum(rhi, 1.0))
    rlo = np.where(full | _contains_phase(lo, hi, min_phase), -1.0, np.maximum(rlo, -1.0))
    empty = ~(lo <= hi)
    return Interval(np.where(empty, _INF, rlo), np.where(empty, -_INF, rhi))


# -------------------------------------------------------------------- vectors and boxes
def dot2(ax: Interval, ay: Interval, bx: Interval, by: Interval) -> Interval:
    """Interval dot product ax·bx + ay·by (broadcasting)."""
    return ax * bx + ay * by


def rotate_box(bx: Interval, by: Interval, theta: Interval) -> tuple[Interval, Interval]:
    """Enclosure of {R(θ)·(x, y) : θ ∈ [θ], x ∈ [x], y ∈ [y]} as a box (x', y')."""
    c, s = theta.cos(), theta.sin()
    return c * bx - s * by, s * bx + c * by


def polar_to_box(rho: Interval, phi: Interval) -> tuple[Interval, Interval]:
    """Enclosure of {ρ(cos φ, sin φ) : ρ ∈ [ρ], φ ∈ [φ]} as a box — tight, since each coordinate depends on φ
    through a single occurrence."""
    return rho * phi.cos(), rho * phi.sin()


def box_hull(bx: Interval, by: Interval, axis=None) -> tuple[Interval, Interval]:
    """Hull of a set of boxes."""
    return (
        Interval(np.min(bx.lo, axis=axis), np.max(bx.hi, axis=axis)),
        Interval(np.min(by.lo, axis=axis), np.max(by.hi, axis=axis)),
    )
