"""Orientation contraction (interval paper §V-C, Eq. 5).

For each matched pair (local line L_i, facade F_i) the sensor's yaw is the difference of the two normals'
angles, ``θ ∈ [α_m,i] − [α_l,i]``; with the prior, ``[θ] = [θ_init] ∩ ⋂_i ([α_m,i] − [α_l,i])``. The
intersection is taken on the circle (``geometry.angles``): each difference is an arc, arcs are intersected
modulo 2π. An empty result means the measurements contradict the map under the stated bounds
(status ``empty_set``). If the result has two pieces (possible only when [θ_init] is wider than π) the
shortest arc containing both is reported.
"""

from __future__ import annotations

import numpy as np

from ...geometry.angles import TWO_PI, Arc, arc_hull, intersect_many
from ...geometry.interval import Interval


def contract_orientation(theta_init: Arc, alpha_m: list[Interval], alpha_l: list[Interval]) -> Arc | None:
    """Eq. 5. ``alpha_m``, ``alpha_l``: scalar Intervals per match. Returns None for the empty set."""
    arcs = [theta_init] + [Arc.from_interval(am - al) for am, al in zip(alpha_m, alpha_l, strict=True)]
    pieces = intersect_many(arcs)
    if not pieces:
        return None
    return arc_hull(pieces)


def binding_matches(theta_init: Arc, alpha_m: list[Interval],
                    alpha_l: list[Interval]) -> tuple[Arc | None, dict[int, Arc]]:
    """Eq. 5's [θ] and, for each match that binds one of its ends, [θ] without that match.

    When the intersection is one arc, every match's arc contains it, so leaving out a match changes [θ] only
    if its arc ends nearest to an end of [θ] (the largest lower end, the smallest upper end): at most two
    matches, and the hull of [θ] and those leave-one-out arcs is the q = 1 relaxed arc (θ in all matches'
    arcs but at most one; [θ_init] is never left out). Returns (None, {}) for an empty [θ] and ([θ], {}) when
    it has two pieces or fewer than two matches."""
    arcs = [Arc.from_interval(am - al) for am, al in zip(alpha_m, alpha_l, strict=True)]
    pieces = intersect_many([theta_init] + arcs)
    if not pieces:
        return None, {}
    whole = arc_hull(pieces)
    if len(pieces) > 1 or whole.full or len(arcs) < 2:
        return whole, {}
    lo_gap = [np.mod(whole.lo - a.lo + np.pi, TWO_PI) - np.pi if not a.full else np.inf for a in arcs]
    hi_gap = [np.mod(a.hi - whole.hi + np.pi, TWO_PI) - np.pi if not a.full else np.inf for a in arcs]
    out: dict[int, Arc] = {}
    for k in sorted({int(np.argmin(lo_gap)), int(np.argmin(hi_gap))}):
        if np.isfinite(lo_gap[k]) or np.isfinite(hi_gap[k]):
            out[k] = arc_hull(intersect_many([theta_init] + arcs[:k] + arcs[k + 1:]))
    return whole, out
