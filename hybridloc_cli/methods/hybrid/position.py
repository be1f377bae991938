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
from .facades import facade_endpoints, facade_params
from .hough import LocalLine, _polar_point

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


def _stack(ivs: list[Interval]) -> Interval:
    """The intervals of ``ivs`` (each (P,)) one after another, (len(ivs)·P,)."""
    return Interval(np.concatenate([iv.lo for iv in ivs]), np.concatenate([iv.hi for iv in ivs]))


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
    (planes,) = _stripes_batch(facades, matches, extents, [theta], np.asarray(ref, float)[None, :],
                               np.array([R], dtype=float))
    if planes is None:
        return HalfPlanes(np.zeros((0, 2)), np.zeros(0)), True
    return planes, False


def _stripes_batch(
    facades: Facades,
    matches: list[Match],
    extents: Interval,
    arcs: list[Arc],
    refs: np.ndarray,
    Rs: np.ndarray,
    polys: list[np.ndarray] | None = None,
    out: np.ndarray | None = None,
) -> list[HalfPlanes | None]:
    """The stripes of every match for each of K orientation arcs at once: for arc k in coordinates
    ``t − refs[k]`` with the lever radius ``Rs[k]``; None where no pose with θ in that arc fits.

    ``polys``: per arc a convex polygon (same coordinates) known to hold the position; a match naming several
    facades then keeps only the facades whose own stripes meet that polygon and the other matches' stripes
    (:func:`_prune_pairs`) before its pairs are hulled. ``out``: (K, P) bool, set where a (match, facade) pair
    (:func:`_pairs` order) cannot be the right one for θ in arc k (no [α*], its two normal-stripe forms
    disjoint, pruned, or the arc holds no pose)."""
    owner0, fids0 = _pairs(matches)
    n_pair, n_arc, n_match = len(owner0), len(arcs), len(matches)
    kk = np.repeat(np.arange(n_arc), n_pair)
    owner, fids = np.tile(owner0, n_arc), np.tile(fids0, n_arc)
    grp = kk * n_match + owner  # (arc, match) groups
    n_grp = n_arc * n_match
    a1x, a1y, a2x, a2y, alpha_m = facade_endpoints(facades, fids, refs[kk, 0], refs[kk, 1])
    al = _line_intervals(matches, "alpha", owner)
    dl = _line_intervals(matches, "d", owner)
    th_lo = np.array([a.lo for a in arcs])[kk]
    th_w = np.array([a.width for a in arcs])[kk]
    # [α*] = [α_m] ∩ ([θ] + [α_l]), θ on the branch of each pair
    th_mid = th_lo + 0.5 * th_w
    shift = np.round(((alpha_m.mid - al.mid) - th_mid) / (2 * np.pi)) * 2 * np.pi
    th = Interval(np.nextafter(th_lo + shift - 1e-13, -np.inf), np.nextafter(th_lo + th_w + shift + 1e-13, np.inf))
    a_star = alpha_m.intersect(th + al)
    emp = a_star.is_empty()
    # a pair with an empty [α*] cannot be the right facade; a match whose pairs are all empty is a contradiction
    alive = np.zeros(n_grp, dtype=bool)
    np.logical_or.at(alive, grp, ~emp)
    dead = ~alive.reshape(n_arc, n_match).all(axis=1)
    keep = ~emp
    pid = np.arange(n_arc * n_pair)
    if not keep.all():
        sel = np.flatnonzero(keep)
        pid = pid[sel]
        kk, owner, grp, fids = kk[sel], owner[sel], grp[sel], fids[sel]
        a1x, a1y, a2x, a2y = a1x[sel], a1y[sel], a2x[sel], a2y[sel]
        a_star, dl, th_lo, th_w, th_mid = a_star[sel], dl[sel], th_lo[sel], th_w[sel], th_mid[sel]
    # common direction per (arc, match): middle of the hull of its pairs' [α*]
    g_lo = np.full(n_grp, np.inf)
    g_hi = np.full(n_grp, -np.inf)
    np.minimum.at(g_lo, grp, a_star.lo)
    np.maximum.at(g_hi, grp, a_star.hi)
    with np.errstate(invalid="ignore"):  # groups without a pair (dead arcs) get NaN, never used
        ac = 0.5 * (g_lo + g_hi)
    dev = np.maximum(np.abs(a_star.hi - ac[grp]), np.abs(ac[grp] - a_star.lo))
    lever = np.nextafter(Rs[kk] * dev * (1 + 1e-12) + 1e-12, np.inf)
    # normal stripe: the wall point nearest to ref (the origin of this frame)
    a1 = np.stack([a1x.mid, a1y.mid], axis=1)
    a2 = np.stack([a2x.mid, a2y.mid], axis=1)
    seg = a2 - a1
    seg2 = np.maximum(np.einsum("ij,ij->i", seg, seg), 1e-12)
    lam = np.clip(-np.einsum("ij,ij->i", a1, seg) / seg2, 0.0, 1.0)
    one_minus = Interval(np.nextafter(1.0 - lam, -np.inf), np.nextafter(1.0 - lam, np.inf))
    lam_iv = Interval.point(lam)
    qx = one_minus * a1x + lam_iv * a2x
    qy = one_minus * a1y + lam_iv * a2y
    # every point of the true line has the same n(α*)·q, the true endpoints too: n(α*)·[a₁] and n(α*)·[a₂]
    # enclose it as well. Where α* turns away from the published direction the two endpoint boxes project
    # apart by |a₂ − a₁|·|sin(α* − α_m)|, so for a long facade their intersection is far narrower than the
    # nearest-point form — the position information about the heading that a sub-arc's stripes then carry.
    # The same stripe from the line's pivot form n(α)·(m − p) ∈ [e] (hough.LocalLine): with α* = θ + α,
    # n(α)·p = n(α*)·R(θ)p, so n(α*)·(t − ref) ∈ n(α*)·(q' − ref − R(θ)p) − [e] for the true wall point q'
    # nearest to where the pivot lands — α* and the pivot's lever cancel, and what is left grows with the
    # width of [θ] (narrow under hybrid.orientation_splits) instead of with |p|·width([α_l]).
    # The parallel stripe: the facade's extent along u(α*) = n(α* + π/2) minus the seen extent.
    # Every n(·)·box of these forms in one ndot_box call over the stacked blocks (element-wise the same
    # operations as one call per form): [α*]·q, [α*]·[a₁], [α*]·[a₂], ([α*]·v), [α* + π/2]·[a₁], [α* + π/2]·[a₂]
    au = a_star + HALF_PI
    blk_a, blk_x, blk_y = [a_star, a_star, a_star], [qx, a1x, a2x], [qy, a1y, a2y]
    piv = np.array([m.line.pivot is not None for m in matches])
    if piv.any():
        has = piv[owner]
        pivots = np.array([m.line.pivot if m.line.pivot is not None else (0.0, 0.0) for m in matches], dtype=float)
        px0, py0 = pivots[owner, 0], pivots[owner, 1]
        e_lo = np.array([float(m.line.e.lo) if m.line.e is not None else 0.0 for m in matches])[owner]
        e_hi = np.array([float(m.line.e.hi) if m.line.e is not None else 0.0 for m in matches])[owner]
        rp, psi = _polar_point(np.stack([px0, py0], axis=1))
        ang = Interval(np.nextafter(th_lo, -np.inf), np.nextafter(th_lo + th_w, np.inf)) + psi
        rxp, ryp = rp * ang.cos(), rp * ang.sin()
        # q' on the published segment nearest to the pivot rotated by [θ]'s middle (any λ is sound)
        cm, sm = np.cos(th_mid), np.sin(th_mid)
        pw = np.stack([cm * px0 - sm * py0, sm * px0 + cm * py0], axis=1)
        lam2 = np.clip(np.einsum("ij,ij->i", pw - a1, seg) / seg2, 0.0, 1.0)
        om2 = Interval(np.nextafter(1.0 - lam2, -np.inf), np.nextafter(1.0 - lam2, np.inf))
        l2 = Interval.point(lam2)
        vx = om2 * a1x + l2 * a2x - rxp
        vy = om2 * a1y + l2 * a2y - ryp
        blk_a.append(a_star)
        blk_x.append(vx)
        blk_y.append(vy)
    blk_a += [au, au]
    blk_x += [a1x, a2x]
    blk_y += [a1y, a2y]
    nd = ndot_box(_stack(blk_a), _stack(blk_x), _stack(blk_y))
    P = len(a_star.lo)
    dots = [Interval(nd.lo[i * P:(i + 1) * P], nd.hi[i * P:(i + 1) * P]) for i in range(len(blk_a))]
    dn = dots[0] - dl
    n_lo, n_hi = dn.lo - lever, dn.hi + lever
    for d_end in dots[1:3]:
        de = d_end - dl
        n_lo, n_hi = np.maximum(n_lo, de.lo - lever), np.minimum(n_hi, de.hi + lever)
    if piv.any():
        dn2 = dots[3] - Interval(e_lo, e_hi)
        n_lo = np.where(has, np.maximum(n_lo, dn2.lo - lever), n_lo)
        n_hi = np.where(has, np.minimum(n_hi, dn2.hi + lever), n_hi)
    ext = dots[-2].hull(dots[-1])
    dp = ext - extents[owner]
    p_lo, p_hi = dp.lo - lever, dp.hi + lever
    # a pair whose two normal-stripe forms do not meet cannot be the right facade: out of the hull
    bad = n_lo > n_hi
    if bad.any():
        n_lo, n_hi = np.where(bad, np.inf, n_lo), np.where(bad, -np.inf, n_hi)
        p_lo, p_hi = np.where(bad, np.inf, p_lo), np.where(bad, -np.inf, p_hi)
    # union over each match's pairs → hull
    lo_n, hi_n, lo_p, hi_p = _group_hulls(grp, n_grp, n_lo, n_hi, p_lo, p_hi)
    if polys is not None and len(grp) > n_arc * n_match:  # some match names several facades
        drop = _prune_pairs(kk, grp, ac, n_match, n_lo, n_hi, p_lo, p_hi, (lo_n, hi_n, lo_p, hi_p), polys)
        if drop.any():
            n_lo, n_hi = np.where(drop, np.inf, n_lo), np.where(drop, -np.inf, n_hi)
            p_lo, p_hi = np.where(drop, np.inf, p_lo), np.where(drop, -np.inf, p_hi)
            lo_n, hi_n, lo_p, hi_p = _group_hulls(grp, n_grp, n_lo, n_hi, p_lo, p_hi)
    # no pair of a match left: no pose with θ in that arc
    dead |= ((lo_n > hi_n) | (lo_p > hi_p) | ~np.isfinite(ac)).reshape(n_arc, n_match).any(axis=1)
    if out is not None:
        flat = np.ones(n_arc * n_pair, dtype=bool)
        flat[pid] = ~np.isfinite(n_lo) | (n_lo > n_hi)
        flat = flat.reshape(n_arc, n_pair)
        flat[dead] = True
        out |= flat
    out: list[HalfPlanes | None] = []
    for k in range(n_arc):
        if dead[k]:
            out.append(None)
            continue
        g = slice(k * n_match, (k + 1) * n_match)
        nrm = np.stack([np.cos(ac[g]), np.sin(ac[g])], axis=1)
        par = np.stack([-np.sin(ac[g]), np.cos(ac[g])], axis=1)
        out.append(HalfPlanes.from_stripes(np.concatenate([nrm, par]), np.r_[lo_n[g], lo_p[g]],
                                           np.r_[hi_n[g], hi_p[g]]))
    return out


def _group_hulls(grp, n_grp, n_lo, n_hi, p_lo, p_hi) -> tuple[np.ndarray, ...]:
    """Per (arc, match) group the hull of its pairs' normal and parallel stripes (lo > hi: no pair)."""
    lo_n = np.full(n_grp, np.inf)
    hi_n = np.full(n_grp, -np.inf)
    lo_p = np.full(n_grp, np.inf)
    hi_p = np.full(n_grp, -np.inf)
    np.minimum.at(lo_n, grp, n_lo)
    np.maximum.at(hi_n, grp, n_hi)
    np.minimum.at(lo_p, grp, p_lo)
    np.maximum.at(hi_p, grp, p_hi)
    return lo_n, hi_n, lo_p, hi_p


#: rounds of :func:`_prune_pairs` (a pruned pair narrows its match's hull, which may prune others)
PRUNE_ROUNDS = 2


def _prune_pairs(kk, grp, ac, n_match, n_lo, n_hi, p_lo, p_hi, hulls, polys) -> np.ndarray:
    """(P,) the (match, facade) pairs that cannot be the right facade: for arc k, a pair of a match naming
    several facades whose own two stripes do not meet ``polys[k]`` ∩ the other matches' (hulled) stripes.

    Sound: every match has its right facade among its own (the association assumption), and under the
    stated bounds that pair's stripes and every other match's hull contain the true position, which lies in
    ``polys[k]`` when θ is in arc k — so the right pair always meets the rest and is never dropped. A dropped
    pair only leaves its match's hull, which may shrink it (and then prune pairs of other matches: a second
    round). A pair's stripes lie inside its own match's hull, so "meets polys[k] ∩ the others" is "meets
    polys[k] ∩ every match's hull": one clip per arc, then a separating-axis test of each pair's rectangle
    (its two stripes are perpendicular) against that polygon, vectorised over the pairs."""
    lo_n, hi_n, lo_p, hi_p = (h.copy() for h in hulls)
    gone0 = ~np.isfinite(n_lo) | (n_lo > n_hi)  # pairs already out (the 'bad' ones)
    drop = gone0.copy()
    counts = np.bincount(grp[~gone0], minlength=len(lo_n))
    cos_a, sin_a = np.cos(ac), np.sin(ac)
    for _ in range(PRUNE_ROUNDS):
        changed = False
        for k, poly in enumerate(polys):
            g = np.arange(k * n_match, (k + 1) * n_match)
            cand = np.flatnonzero((kk == k) & ~drop & (counts[grp] > 1))
            if poly is None or not len(poly) or not len(cand):
                continue
            if np.any(lo_n[g] > hi_n[g]) or np.any(~np.isfinite(ac[g])):
                continue  # a dead arc: no pose in it anyway
            nrm = np.stack([cos_a[g], sin_a[g]], axis=1)
            par = np.stack([-sin_a[g], cos_a[g]], axis=1)
            inner = clip_halfplanes(poly, HalfPlanes.from_stripes(np.concatenate([nrm, par]), np.r_[lo_n[g], lo_p[g]],
                                                                   np.r_[hi_n[g], hi_p[g]]))
            if not len(inner):
                continue  # the caller's clip finds the arc empty
            out = ~_meets_rectangles(inner, cos_a[grp[cand]], sin_a[grp[cand]], n_lo[cand], n_hi[cand], p_lo[cand],
                                     p_hi[cand])
            if not out.any():
                continue
            gone = cand[out]
            drop[gone] = True
            counts = np.bincount(grp[~drop], minlength=len(lo_n))
            changed = True
            for gj in np.unique(grp[gone]):
                live = np.flatnonzero((grp == gj) & ~drop)
                if not len(live):  # no facade of this match fits: no pose with θ in arc k
                    lo_n[gj], hi_n[gj] = np.inf, -np.inf
                    break
                lo_n[gj], hi_n[gj] = n_lo[live].min(), n_hi[live].max()
                lo_p[gj], hi_p[gj] = p_lo[live].min(), p_hi[live].max()
        if not changed:
            break
    return drop & ~gone0


def _meets_rectangles(poly: np.ndarray, c, s, u_lo, u_hi, v_lo, v_hi) -> np.ndarray:
    """(P,) whether the convex polygon (V, 2) meets each rectangle u ∈ [u_lo, u_hi], v ∈ [v_lo, v_hi] in the
    frame u = (c, s)·x, v = (−s, c)·x (separating axes: the rectangle's two and the polygon's edge normals);
    touching within a small slack counts as meeting (never a pair pruned by rounding)."""
    tol = 1e-9 * (1.0 + float(np.max(np.abs(poly))))
    u = c[:, None] * poly[None, :, 0] + s[:, None] * poly[None, :, 1]  # (P, V)
    v = -s[:, None] * poly[None, :, 0] + c[:, None] * poly[None, :, 1]
    sep = (u.max(axis=1) < u_lo - tol) | (u.min(axis=1) > u_hi + tol)
    sep |= (v.max(axis=1) < v_lo - tol) | (v.min(axis=1) > v_hi + tol)
    # the polygon's edge half-planes as geometry.polygon.halfplanes_of_polygon gives them, inline: the polygon
    # comes from clip_halfplanes, so it is counter-clockwise, and skipping the orientation test and the
    # HalfPlanes object saves 1–2 ms per real KITTI frame (this runs per sub-arc and round)
    # np.roll(poly, -1, axis=0) − poly without np.roll's overhead; CCW: outward normals (e_y, −e_x)
    e = np.concatenate((poly[1:], poly[:1])) - poly
    nl = np.hypot(e[:, 0], e[:, 1])
    keep = nl > 0
    nx, ny = e[keep, 1] / nl[keep], -e[keep, 0] / nl[keep]
    off = nx * poly[keep, 0] + ny * poly[keep, 1]
    # the rectangle's corners in the map frame: u·(c, s) + v·(−s, c)
    cu = np.stack([u_lo, u_lo, u_hi, u_hi], axis=1)
    cv = np.stack([v_lo, v_hi, v_lo, v_hi], axis=1)
    cx = cu * c[:, None] - cv * s[:, None]
    cy = cu * s[:, None] + cv * c[:, None]
    proj = cx[:, :, None] * nx[None, None, :] + cy[:, :, None] * ny[None, None, :]  # (P, 4, E)
    sep |= np.any(proj.min(axis=1) > off[None, :] + tol, axis=1)
    return ~sep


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
    start: np.ndarray | None = None,
    extents: Interval | None = None,
    prune: bool = True,
    pair_out: np.ndarray | None = None,
) -> np.ndarray:
    """The feasible position polygon, vertices (V, 2) counter-clockwise in the local frame of ``origin``
    (the prior centre; Φ_init = [−r, r]²); (0, 2) when empty. ``start``: a convex polygon (CCW, same frame)
    known to hold the position, used instead of Φ_init (its smaller radius shortens the lever arms)."""
    r = float(np.nextafter(prior_radius, np.inf))
    if mode == "paper":
        poly = box_vertices(-r, -r, r, r)
        return clip_halfplanes(poly, _stripes_paper(facades, matches, boxes, origin)) if matches else poly
    (poly,) = position_polygons(facades, matches, boxes, [theta], origin, prior_radius, refinements=refinements,
                                start=start, extents=extents, prune=prune,
                                pair_out=pair_out)
    return poly


def position_polygons(
    facades: Facades,
    matches: list[Match],
    boxes: Boxes2D,
    arcs: list[Arc],
    origin: np.ndarray,
    prior_radius: float,
    *,
    refinements: int = 2,
    start: np.ndarray | None = None,
    extents: Interval | None = None,
    prune: bool = True,
    pair_out: np.ndarray | None = None,
) -> list[np.ndarray]:
    """:func:`position_polygon` (rigorous) for each of several orientation arcs, the stripes of all arcs
    computed together; (0, 2) for an arc without a position. ``extents``: :func:`support_extents` of the
    matches when the caller has them. ``prune``: a match naming several facades keeps, per arc and
    refinement, only those whose stripes meet the current polygon and the other matches' stripes
    (:func:`_prune_pairs`; sound, and the hull of the rest is narrower). ``pair_out``: (K, P) bool, set where
    a (match, facade) pair (:func:`_pairs` order) cannot be the right one for θ in arc k (see
    :func:`_stripes_batch`; an arc without a position sets its whole row)."""
    r = float(np.nextafter(prior_radius, np.inf))
    first = box_vertices(-r, -r, r, r) if start is None else np.asarray(start, dtype=float)
    if not matches:
        return [first.copy() for _ in arcs]
    if extents is None:
        extents = support_extents(matches, boxes)
    polys = [first] * len(arcs)
    c0 = np.zeros(2) if start is None else polygon_centroid(first)
    cs = [c0] * len(arcs)
    live = list(range(len(arcs)))
    for it in range(refinements + 1):
        if not live:
            break
        refs, Rs = [], []
        for k in live:
            ref = origin + cs[k]
            cs[k] = ref - origin  # exact (Sterbenz): the stripes' frame is t − ref = (t − origin) − c
            refs.append(ref)
            Rs.append(float(np.nextafter(np.max(np.linalg.norm(polys[k] - cs[k], axis=1)) * (1 + 1e-12), np.inf)))
        gone = None if pair_out is None else np.zeros((len(live), pair_out.shape[1]), dtype=bool)
        planes = _stripes_batch(facades, matches, extents, [arcs[k] for k in live], np.array(refs), np.array(Rs),
                                [polys[k] - cs[k] for k in live] if prune and it == refinements else None, gone)
        if pair_out is not None:
            pair_out[live] |= gone
        nxt = []
        for k, pl in zip(live, planes, strict=True):
            if pl is None:
                polys[k] = np.zeros((0, 2))
                continue
            polys[k] = clip_halfplanes(polys[k], _shift(pl, cs[k]))
            if len(polys[k]):
                cs[k] = polygon_centroid(polys[k])
                nxt.append(k)
            elif pair_out is not None:
                pair_out[k] = True
        live = nxt
    return polys
