"""Circular angle intervals (arcs) and their intersection modulo 2π.

The interval paper's Eq. 5 intersects orientation intervals and notes that "the implementation of the
operation has to consider the modulo-2π problem" without giving it. Our choice, which is exact up to outward
rounding:

* an :class:`Arc` is ``[lo, lo + w]`` on the circle with ``0 ≤ w ≤ 2π`` (``w ≥ 2π`` is the whole circle); ``lo``
  is any real, the arc is the set ``{lo + s + 2kπ : s ∈ [0, w], k ∈ ℤ}``;
* the intersection of two arcs is computed by moving the second arc's start into ``[a.lo, a.lo + 2π)`` and
  intersecting with ``a`` both that copy and the copy shifted by −2π — on a circle two arcs meet in 0, 1 or 2
  pieces, and these two copies give all of them;
* every computed bound is widened by :data:`ANGLE_SLACK` (1e-13 rad) to absorb the rounding of the shift
  (``mod`` of values of size < 100 rad is exact to ~1e-14).

Containment of a yaw ψ in an arc: ``(ψ − lo) mod 2π ≤ w``. Results are reported with ``lo`` wrapped to
(−π, π] and ``hi = lo + w`` (so ``hi`` may exceed π), which is what ``theta_lo_rad``/``theta_hi_rad`` hold.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .interval import Interval
from .se2 import wrap_angle

TWO_PI = 2.0 * np.pi
ANGLE_SLACK = 1e-13


#: wrap to (−π, π] (the one definition is :func:`hybridloc_cli.geometry.se2.wrap_angle`)
wrap_pi = wrap_angle


@dataclass(frozen=True)
class Arc:
    """The arc ``[lo, lo + width]`` (radians, counter-clockwise), ``0 ≤ width``; ``width ≥ 2π`` = full circle."""

    lo: float
    width: float

    @classmethod
    def from_interval(cls, iv: Interval) -> Arc:
        lo, hi = float(iv.lo), float(iv.hi)
        return cls(lo, hi - lo)

    @classmethod
    def around(cls, mid: float, rad: float) -> Arc:
        return cls(float(mid) - float(rad) - ANGLE_SLACK, 2.0 * float(rad) + 2.0 * ANGLE_SLACK)

    @property
    def full(self) -> bool:
        return self.width >= TWO_PI

    @property
    def hi(self) -> float:
        return self.lo + self.width

    @property
    def mid(self) -> float:
        return wrap_pi(self.lo + 0.5 * self.width)

    @property
    def rad(self) -> float:
        return 0.5 * min(self.width, TWO_PI)

    def normalized(self) -> Arc:
        """Same arc with ``lo`` in (−π, π]: unchanged when it is there already, else wrapped and widened by
        :data:`ANGLE_SLACK` on both sides (the wrap rounds)."""
        if self.full:
            return Arc(-np.pi, TWO_PI)
        if -np.pi < self.lo <= np.pi:
            return self
        return Arc(wrap_pi(self.lo) - ANGLE_SLACK, self.width + 2.0 * ANGLE_SLACK)

    def contains(self, angle) -> np.ndarray | bool:
        if self.full:
            return np.ones(np.shape(angle), dtype=bool) if np.ndim(angle) else True
        d = np.mod(np.asarray(angle, dtype=float) - self.lo, TWO_PI)
        # within the slack of either end; just below lo, d comes out as ~2π
        r = (d <= self.width + ANGLE_SLACK) | (d >= TWO_PI - ANGLE_SLACK)
        return bool(r) if np.ndim(r) == 0 else r

    def to_interval_near(self, ref: float) -> Interval:
        """The arc as a real interval on the branch whose midpoint is nearest to ``ref``."""
        m = self.lo + 0.5 * self.width
        k = np.round((ref - m) / TWO_PI)
        lo = self.lo + k * TWO_PI
        return Interval(np.nextafter(lo - ANGLE_SLACK, -np.inf), np.nextafter(lo + self.width + ANGLE_SLACK, np.inf))


def intersect(a: Arc, b: Arc) -> list[Arc]:
    """All pieces of a ∩ b (0, 1 or 2 arcs), outward rounded."""
    if a.full:
        return [b.normalized()]
    if b.full:
        return [a.normalized()]
    start = a.lo + np.mod(b.lo - a.lo, TWO_PI)  # b's start moved into [a.lo, a.lo + 2π)
    out: list[Arc] = []
    for s in (start, start - TWO_PI):
        lo = max(a.lo, s)
        hi = min(a.hi, s + b.width)
        if hi >= lo - 2 * ANGLE_SLACK:
            out.append(Arc(lo - ANGLE_SLACK, max(hi - lo, 0.0) + 2 * ANGLE_SLACK))
    return [o.normalized() for o in out]


def intersect_many(arcs: list[Arc]) -> list[Arc]:
    """⋂ arcs as a list of disjoint arcs (empty list = empty set)."""
    if not arcs:
        raise ValueError("intersect_many needs at least one arc")
    pieces = [arcs[0].normalized()]
    for b in arcs[1:]:
        nxt: list[Arc] = []
        for p in pieces:
            nxt.extend(intersect(p, b))
        pieces = nxt
        if not pieces:
            break
    return pieces


def arc_hull(pieces: list[Arc]) -> Arc:
    """The shortest single arc containing all pieces (the complement of the largest gap of their union)."""
    if not pieces:
        raise ValueError("arc_hull of nothing")
    if len(pieces) == 1 or any(p.full for p in pieces):
        return pieces[0].normalized() if len(pieces) == 1 else Arc(-np.pi, TWO_PI)
    starts = np.array([np.mod(p.lo, TWO_PI) for p in pieces])
    order = np.argsort(starts)
    starts = starts[order]
    ends = starts + np.array([pieces[i].width for i in order])
    # the union as disjoint intervals on [s0, s0 + 2π) (running end: an arc may lie inside an earlier one)
    merged: list[list[float]] = []
    for s, e in zip(starts.tolist(), ends.tolist(), strict=True):
        if merged and s <= merged[-1][1]:
            merged[-1][1] = max(merged[-1][1], e)
        else:
            merged.append([s, e])
    # the last interval may reach past 2π onto the first ones
    while len(merged) > 1 and merged[-1][1] >= merged[0][0] + TWO_PI:
        merged[-1][1] = max(merged[-1][1], merged[0][1] + TWO_PI)
        merged.pop(0)
    if len(merged) == 1:
        lo, hi = merged[0]
        return Arc(-np.pi, TWO_PI) if hi - lo >= TWO_PI else Arc(lo, hi - lo).normalized()
    lo_m = np.array([m[0] for m in merged])
    hi_m = np.array([m[1] for m in merged])
    gaps = np.r_[lo_m[1:] - hi_m[:-1], lo_m[0] + TWO_PI - hi_m[-1]]  # gap after interval i
    g = int(np.argmax(gaps))
    if gaps[g] <= 0:
        return Arc(-np.pi, TWO_PI)
    lo = lo_m[(g + 1) % len(merged)]
    return Arc(lo, TWO_PI - gaps[g]).normalized()


def angular_difference(a, b):
    """Wrapped a − b in (−π, π]."""
    return wrap_pi(np.asarray(a, dtype=float) - np.asarray(b, dtype=float))
