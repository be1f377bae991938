"""Orientation contraction (interval paper §V-C, Eq. 5).

For each matched pair (local line L_i, facade F_i) the sensor's yaw is the difference of the two normals'
angles, ``θ ∈ [α_m,i] − [α_l,i]``; with the prior, ``[θ] = [θ_init] ∩ ⋂_i ([α_m,i] − [α_l,i])``. The
intersection is taken on the circle (``geometry.angles``): each difference is an arc, arcs are intersected
modulo 2π. An empty result means the measurements contradict the map under the stated bounds
(status ``empty_set``). If the result has two pieces (possible only when [θ_init] is wider than π) the
shortest arc containing both is reported.
"""

from __future__ import annotations

from ...geometry.angles import Arc, arc_hull, intersect_many
from ...geometry.interval import Interval


def contract_orientation(theta_init: Arc, alpha_m: list[Interval], alpha_l: list[Interval]) -> Arc | None:
    """Eq. 5. ``alpha_m``, ``alpha_l``: scalar Intervals per match. Returns None for the empty set."""
    arcs = [theta_init] + [Arc.from_interval(am - al) for am, al in zip(alpha_m, alpha_l, strict=True)]
    pieces = intersect_many(arcs)
    if not pieces:
        return None
    return arc_hull(pieces)
