"""Position polygon (interval paper §V-D, Eq. 6–9, Fig. 7–8).

Each match (local line L_i, facade F_i) gives two stripes: one along the facade's normal (Eq. 6: the distance
of the sensor to the wall) and one along the facade (Eq. 7–8: the seen segment overlaps the facade). Their
intersection with Φ_init is the feasible position set, computed exactly as a convex polygon
(``geometry.polygon``).

Two modes:

``paper``
    As written in the paper: the facade normal is fixed to ``α_m,mid`` (Eq. 6, 8), ``[d_⊥] = [d_m] − [d_l]``,
    ``[d_∥] = [d_m,∥] − [d_l,∥]`` with the segment ends of the iHT, one stripe pair per (line, facade) pair.
    Not rigorous: the true normal differs from ``α_m,mid`` by up to the facade's angle bound, and over a
    lever arm of metres that moves the stripe.

``rigorous`` (default)
    Encloses every position consistent with the stated bounds. For the true facade direction
    ``α* ∈ [α*] = [α_m] ∩ ([θ] + [α_l])`` (after Eq. 5) and a reference point c (the current polygon's centre),
    the sensor position t satisfies

    * normal stripe: ``n(α*)·(t − c) = n(α*)·(q − c) − d_l`` for the true wall point q of the true segment
      nearest to c, ``q ∈ [1−λ][a₁] + λ[a₂]`` (a convex combination of the true endpoints lies on the true
      wall, so q carries no angle lever);
    * parallel stripe: ``u(α*)·(t − c) ∈ u(α*)·[a₁ − c] ⊔ u(α*)·[a₂ − c] − u(α_l)·p`` for some supporting
      box p (a seen point lies on the facade), enclosed by the hull over all supporting boxes.

    Fixing the stripe normal to a direction ``α_c`` costs at most ``|t − c|·|α_c − α*| ≤ R·max|α_c − [α*]|``
    (R = max distance of Φ from c), added to both sides. Dot products use centred forms
    (``|m₀|·cos([α] − ψ₀)`` plus the box term) that avoid the dependency effect of
    ``cos[α]·[x] + sin[α]·[y]``. The polygon is recomputed ``refinements`` times around its new centre,
    shrinking R.

    A match may hold several candidate facades (a line extracted from the same boxes for collinear or
    nearly parallel facades): the line belongs to one of them, so the constraint is the *union* of their
    stripes, enclosed by the hull along a common direction.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...features.boxes import Boxes2D
from ...geometry.angles import Arc
from ...geometry.interval import Interval
from ...geometry.polygon import HalfPlanes, box_vertices, clip_halfplanes, polygon_centroid
from ...types import Facades
from .facades import facade_params
from .hough import LocalLine

HALF_PI = Interval(np.nextafter(0.5 * np.pi, -np.inf), np.nextafter(0.5 * np.pi, np.inf))


@dataclass(frozen=True)
class Match:
    """A local line and the facade(s) it belongs to (indices into the map's facades; one of them is right;
    the first is the one the line was extracted for)."""

    facades: tuple[int, ...]
    line: LocalLine

    @property
    def facade(self) -> int:
        return self.facades[0]


def _abs(iv: Interval) -> Interval:
    lo = np.where(iv.lo >= 0, iv.lo, np.where(iv.hi <= 0, -iv.hi, 0.0))
    hi = np.maximum(np.abs(iv.lo), np.abs(iv.hi))
    return Interval(lo, hi)


def ndot_box(alpha: Interval, bx: Interval, by: Interval) -> Interval:
    """Enclosure of ``{n(α)·m : α ∈ [α], m ∈ [bx] × [by]}`` in centred form:
    ``|m₀|·cos([α] − ψ₀) + [−1, 1]·(|cos [α]|·r_x + |sin [α]|·r_y)`` with m₀ the box centre."""
    mx, my = bx.mid, by.mid
    rx = np.nextafter(np.maximum(bx.hi - mx, mx - bx.lo), np.inf)
    ry = np.nextafter(np.maximum(by.hi - my, my - by.lo), np.inf)
    r0 = np.hypot(mx, my)
    r0 = Interval(r0 * (1 - 4e-16), r0 * (1 + 4e-16))
    psi = np.arctan2(my, mx)
    psi = Interval.around(psi, 4e-16 * (1.0 + np.abs(psi)))
    core = r0 * (alpha - psi).cos()
    box = _abs(alpha.cos()) * rx + _abs(alpha.sin()) * ry
    return core + Interval(-box.hi, box.hi)


def polar_dot(alpha: Interval, rho: Interval, phi: Interval) -> Interval:
    """Enclosure of ``{n(α)·ρ(cos φ, sin φ)} = [ρ]·cos([α] − [φ])``."""
    return rho * (alpha - phi).cos()


def support_extents(matches: list[Match], boxes: Boxes2D) -> Interval:
    """(K,) hull over each match's supporting boxes of ``u([α_l])·[box]`` (the seen extent along the line)."""
    sup = np.concatenate([m.line.support for m in matches])
    owner = np.concatenate([np.full(len(m.line.support), k) for k, m in enumerate(matches)])
    al = Interval(np.array([float(m.line.alpha.lo) for m in matches]),
                  np.array([float(m.line.alpha.hi) for m in matches]))
    au = al + HALF_PI
    vals = polar_dot(au[owner], boxes.rho[sup], boxes.phi[sup])
    starts = np.r_[0, np.cumsum([len(m.line.support) for m in matches])[:-1]]
    return Interval(np.minimum.reduceat(vals.lo, starts), np.maximum.reduceat(vals.hi, starts))


def _pairs(matches: list[Match]) -> tuple[np.ndarray, np.ndarray]:
    """Flattened (match index, facade) pairs."""
    owner = np.concatenate([np.full(len(m.facades), k) for k, m in enumerate(matches)])
    fids = np.concatenate([np.asarray(m.facades, dtype=np.int64) for m in matches])
    return owner, fids


def _line_intervals(matches: list[Match], attr: str, owner: np.ndarray) -> Interval:
    lo = np.array([float(getattr(m.line, attr).lo) for m in matches])
    hi = np.array([float(getattr(m.line, attr).hi) for m in matches])
    return Interval(lo[owner], hi[owner])


def _stripes_rigorous(
    facades: Facades,
    matches: list[Match],
    extents: Interval,
    theta: Arc,
    ref: np.ndarray,
    R: float,
) -> tuple[HalfPlanes, bool]:
    """Stripes in coordinates ``t − ref`` (map frame). Returns (planes, empty)."""
    owner, fids = _pairs(matches)
    fp = facade_params(facades, fids, ref)
    al = _line_intervals(matches, "alpha", owner)
    dl = _line_intervals(matches, "d", owner)
    # [α*] = [α_m] ∩ ([θ] + [α_l]), θ on the branch of each pair
    th_mid = theta.lo + 0.5 * theta.width
    shift = np.round(((fp.alpha.mid - al.mid) - th_mid) / (2 * np.pi)) * 2 * np.pi
    th = Interval(np.nextafter(theta.lo + shift - 1e-13, -np.inf),
                  np.nextafter(theta.lo + theta.width + shift + 1e-13, np.inf))
    a_star = fp.alpha.intersect(th + al)
    emp = a_star.is_empty()
    # a pair with an empty [α*] cannot be the right facade; a match whose pairs are all empty is a contradiction
    n_match = len(matches)
    alive = np.zeros(n_match, dtype=bool)
    np.logical_or.at(alive, owner, ~emp)
    if not alive.all():
        return HalfPlanes(np.zeros((0, 2)), np.zeros(0)), True
    keep = ~emp
    if not keep.all():
        owner, fids, a_star, dl = owner[keep], fids[keep], a_star[keep], dl[keep]
        fp = facade_params(facades, fids, ref)
    # common direction per match: middle of the hull of its pairs' [α*]
    g_lo = np.full(n_match, np.inf)
    g_hi = np.full(n_match, -np.inf)
    np.minimum.at(g_lo, owner, a_star.lo)
    np.maximum.at(g_hi, owner, a_star.hi)
    ac = 0.5 * (g_lo + g_hi)
    dev = np.maximum(np.abs(a_star.hi - ac[owner]), np.abs(ac[owner] - a_star.lo))
    lever = np.nextafter(R * dev * (1 + 1e-12) + 1e-12, np.inf)
    # normal stripe: the wall point nearest to ref (the origin of this frame)
    a1 = np.stack([fp.a1x.mid, fp.a1y.mid], axis=1)
    a2 = np.stack([fp.a2x.mid, fp.a2y.mid], axis=1)
    seg = a2 - a1
    lam = np.clip(-np.einsum("ij,ij->i", a1, seg) / np.maximum(np.einsum("ij,ij->i", seg, seg), 1e-12), 0.0, 1.0)
    one_minus = Interval(np.nextafter(1.0 - lam, -np.inf), np.nextafter(1.0 - lam, np.inf))
    lam_iv = Interval.point(lam)
    qx = one_minus * fp.a1x + lam_iv * fp.a2x
    qy = one_minus * fp.a1y + lam_iv * fp.a2y
    dn = ndot_box(a_star, qx, qy) - dl
    n_lo, n_hi = dn.lo - lever, dn.hi + lever
    # parallel stripe: the facade's extent minus the seen extent
    au = a_star + HALF_PI
    e = ndot_box(au, fp.a1x, fp.a1y).hull(ndot_box(au, fp.a2x, fp.a2y))
    dp = e - extents[owner]
    p_lo, p_hi = dp.lo - lever, dp.hi + lever
    # union over each match's pairs → hull
    lo_n = np.full(n_match, np.inf)
    hi_n = np.full(n_match, -np.inf)
    lo_p = np.full(n_match, np.inf)
    hi_p = np.full(n_match, -np.inf)
    np.minimum.at(lo_n, owner, n_lo)
    np.maximum.at(hi_n, owner, n_hi)
    np.minimum.at(lo_p, owner, p_lo)
    np.maximum.at(hi_p, owner, p_hi)
    nrm = np.stack([np.cos(ac), np.sin(ac)], axis=1)
    par = np.stack([-np.sin(ac), np.cos(ac)], axis=1)
    planes = HalfPlanes.from_stripes(np.concatenate([nrm, par]), np.r_[lo_n, lo_p], np.r_[hi_n, hi_p])
    return planes, False


def _stripes_paper(facades: Facades, matches: list[Match], boxes: Boxes2D, origin: np.ndarray) -> HalfPlanes:
    # one line, one facade, as in the paper: the facade the line was extracted for
    owner = np.arange(len(matches))
    fids = np.array([m.facade for m in matches], dtype=np.int64)
    fp = facade_params(facades, fids, origin)
    dl = _line_intervals(matches, "d", owner)
    au = _line_intervals(matches, "alpha", owner) + HALF_PI
    ends = np.concatenate([matches[k].line.ends for k in owner])
    e_owner = np.repeat(np.arange(len(owner)), 2)
    dl_par = polar_dot(au[e_owner], boxes.rho[ends], boxes.phi[ends])
    dl_par = Interval(np.minimum(dl_par.lo[0::2], dl_par.lo[1::2]), np.maximum(dl_par.hi[0::2], dl_par.hi[1::2]))
    dn = fp.d - dl
    dp = fp.dpar - dl_par
    am = fp.alpha_mid
    nrm = np.stack([np.cos(am), np.sin(am)], axis=1)
    par = np.stack([-np.sin(am), np.cos(am)], axis=1)
    return HalfPlanes.from_stripes(np.concatenate([nrm, par]), np.r_[dn.lo, dp.lo], np.r_[dn.hi, dp.hi])


def _shift(planes: HalfPlanes, c: np.ndarray) -> HalfPlanes:
    """Half-planes in coordinates t − c → in coordinates t (n·t ≤ h + n·c, widened for rounding)."""
    off = planes.offsets + planes.normals @ c
    return HalfPlanes(planes.normals, off + 1e-12 * (1.0 + np.abs(off)))


def position_polygon(
    facades: Facades,
    matches: list[Match],
    boxes: Boxes2D,
    theta: Arc,
    origin: np.ndarray,
    prior_radius: float,
    *,
    mode: str = "rigorous",
    refinements: int = 2,
) -> np.ndarray:
    """The feasible position polygon, vertices (V, 2) counter-clockwise in the local frame of ``origin``
    (the prior centre; Φ_init = [−r, r]²); (0, 2) when empty."""
    r = float(np.nextafter(prior_radius, np.inf))
    poly = box_vertices(-r, -r, r, r)
    if not matches:
        return poly
    if mode == "paper":
        return clip_halfplanes(poly, _stripes_paper(facades, matches, boxes, origin))
    extents = support_extents(matches, boxes)
    c = np.zeros(2)
    for _ in range(refinements + 1):
        ref = origin + c
        c = ref - origin  # exact (Sterbenz): the stripes' frame is t − ref = (t − origin) − c
        R = float(np.nextafter(np.max(np.linalg.norm(poly - c, axis=1)) * (1 + 1e-12), np.inf))
        planes, empty = _stripes_rigorous(facades, matches, extents, theta, ref, R)
        if empty:
            return np.zeros((0, 2))
        poly = clip_halfplanes(poly, _shift(planes, c))
        if len(poly) == 0:
            return poly
        c = polygon_centroid(poly)
    return poly
