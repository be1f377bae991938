"""Building footprints → facades: the straight wall segments a LiDAR can see.

Pipeline (:func:`build_facades`), vectorised over all buildings of a map at once:

1. **Rings → segments.** Every ring of every footprint (exteriors and courtyards) is oriented so that the
   outward normal of :class:`~hybridloc_cli.types.Facades` — ``(a2 − a1)`` rotated by −90°, i.e. the
   right-hand side — is the side the wall is seen from: exteriors counter-clockwise (normal points out of
   the building), holes clockwise (normal points into the courtyard). Vertices closer than 1 cm are merged
   first.
2. **Collinear neighbours merged.** Consecutive segments of a ring whose directions differ by less than
   ``merge_angle_rad`` form one run; a run becomes the chord from its first to its last vertex, provided every
   segment of the run stays within ``merge_angle_rad`` of the chord and every vertex within
   ``merge_tolerance_m`` of it — otherwise (a curved wall of many small turns, a kinked wall) the run is split
   at the vertex farthest from the chord, Douglas–Peucker style, until it does. The interval method reads a
   facade as one straight wall whose endpoints carry the map bounds: a seen piece of a kinked wall deviates
   from the chord's line by the kink (an angle) and by up to its vertex's distance from the chord, which the
   bounds do not cover — so only vertices that are collinear to within the tolerance (a straight wall drawn
   with extra vertices) are merged; a real kink stays two facades.
3. **Shared walls removed.** A segment that another segment covers within ``shared_tolerance_m`` and that
   faces the opposite way (two touching buildings, or a zero-width spike) cannot be seen from anywhere; the
   covered part is removed, uncovered parts of a partially shared wall stay.
4. **Short segments dropped** (``min_length_m``).

The facade endpoints carry the map's uncertainty ``pos_bound_m`` / ``angle_bound_rad`` (interval paper
§III-C, the map error bounds of the line model used in eqs. (3)–(6)).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import shapely

from ..types import Facades, wrap_angle

#: vertices of one ring closer than this (m) are merged before segments are formed
VERTEX_TOLERANCE_M = 0.01


def _empty() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    z2 = np.zeros((0, 2))
    return z2, z2.copy(), np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)


def oriented(footprints: Sequence) -> np.ndarray:
    """Footprints with exteriors counter-clockwise and holes clockwise (object array of shapely polygons)."""
    geoms = np.empty(len(footprints), dtype=object)
    geoms[:] = list(footprints)
    return shapely.orient_polygons(geoms, exterior_cw=False)


def ring_segments(footprints: Sequence) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """All wall segments of all rings, oriented for outward normals.

    Parameters
    ----------
    footprints
        N shapely Polygons / MultiPolygons in the map frame (m).

    Returns
    -------
    a1, a2
        (M, 2) segment start / end points (m, map frame), right-hand side = outside.
    building
        (M,) index of the footprint each segment belongs to.
    ring
        (M,) ring id (consecutive segments of one ring share it and are in ring order).
    """
    if len(footprints) == 0:
        return _empty()
    geoms = shapely.remove_repeated_points(oriented(footprints), tolerance=VERTEX_TOLERANCE_M)
    geoms = shapely.orient_polygons(geoms, exterior_cw=False)  # repeated-point removal keeps order; be sure
    polys, poly_building = shapely.get_parts(geoms, return_index=True)
    is_poly = shapely.get_type_id(polys) == shapely.GeometryType.POLYGON
    polys, poly_building = polys[is_poly], poly_building[is_poly]
    rings, ring_poly = shapely.get_rings(polys, return_index=True)
    coords, coord_ring = shapely.get_coordinates(rings, return_index=True)
    if len(coords) < 2:
        return _empty()
    same = coord_ring[1:] == coord_ring[:-1]
    a1 = coords[:-1][same]
    a2 = coords[1:][same]
    ring = coord_ring[:-1][same]
    keep = np.any(a1 != a2, axis=1)
    a1, a2, ring = a1[keep], a2[keep], ring[keep]
    building = poly_building[ring_poly[ring]]
    return a1, a2, building.astype(np.int64), ring.astype(np.int64)


def _group_starts(labels: np.ndarray) -> np.ndarray:
    """Start indices of the runs of equal consecutive labels."""
    return np.flatnonzero(np.r_[True, labels[1:] != labels[:-1]])


def merge_collinear(a1: np.ndarray, a2: np.ndarray, ring: np.ndarray, merge_angle_rad: float,
                    merge_tolerance_m: float = np.inf) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Merge consecutive segments of each ring whose directions differ by less than ``merge_angle_rad``.

    Parameters
    ----------
    a1, a2
        (M, 2) segments in ring order (m), as from :func:`ring_segments`.
    ring
        (M,) ring id, contiguous per ring.
    merge_angle_rad
        Angle threshold (rad). 0 disables merging.
    merge_tolerance_m
        A run's interior vertices must also lie within this distance (m) of its chord; a run that does not is
        split like one whose angles deviate too much.

    Returns
    -------
    a1, a2
        (K, 2) merged segments (m); each is the chord of a run of original segments whose endpoints are
        original vertices.
    index
        (K,) index into the input of the first segment of each run (to carry per-segment data along).
    """
    m = len(a1)
    if m == 0 or merge_angle_rad <= 0:
        return a1, a2, np.arange(m)
    d = a2 - a1
    ang = np.arctan2(d[:, 1], d[:, 0])
    starts = _group_starts(ring)
    lengths = np.diff(np.r_[starts, m])
    ring_of = np.repeat(np.arange(len(starts)), lengths)
    pos = np.arange(m)
    local = pos - starts[ring_of]
    prev = np.where(local == 0, starts[ring_of] + lengths[ring_of] - 1, pos - 1)
    brk = np.abs(wrap_angle(ang - ang[prev])) >= merge_angle_rad
    # a ring without a corner (a polygonised circle) starts a run at its first vertex; splitting does the rest
    first = np.minimum.reduceat(np.where(brk, pos, m), starts)
    first = np.where(first >= starts + lengths, starts, first)
    # roll every ring so that it starts at a corner: runs then never wrap around the ring's seam
    order = starts[ring_of] + (local + (first - starts)[ring_of]) % lengths[ring_of]
    a1, a2, ang, brk = a1[order], a2[order], ang[order], brk[order]
    brk[starts] = True

    while True:
        run_start = np.flatnonzero(brk)
        run_end = np.r_[run_start[1:], m] - 1
        run = np.cumsum(brk) - 1
        chord = a2[run_end] - a1[run_start]
        chord_len = np.hypot(chord[:, 0], chord[:, 1])
        chord_ang = np.arctan2(chord[:, 1], chord[:, 0])
        dev = np.abs(wrap_angle(ang - chord_ang[run]))
        rel = a1 - a1[run_start][run]
        u = np.divide(chord, chord_len[:, None], out=np.zeros_like(chord), where=chord_len[:, None] > 1e-9)
        perp = np.abs(rel[:, 0] * u[run, 1] - rel[:, 1] * u[run, 0])
        dist = np.where(chord_len[run] > 1e-9, perp, np.hypot(rel[:, 0], rel[:, 1]))
        bad = ((np.maximum.reduceat(dev, run_start) >= merge_angle_rad)
               | (np.maximum.reduceat(dist, run_start) > merge_tolerance_m)) & (run_end > run_start)
        if not bad.any():
            break
        # split each bad run at its interior vertex farthest from the chord (from its start if the chord is
        # degenerate, e.g. a whole closed ring)
        cand = bad[run] & (pos != run_start[run])
        dist = np.where(cand, dist, -1.0)
        best = np.maximum.reduceat(dist, run_start)
        hit = np.flatnonzero(cand & (dist == best[run]))
        _, first_hit = np.unique(run[hit], return_index=True)
        brk[hit[first_hit]] = True

    return a1[run_start], a2[run_end], order[run_start]


def shared_wall_pieces(a1: np.ndarray, a2: np.ndarray, tolerance_m: float
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Remove the parts of segments covered by an opposite-facing segment within ``tolerance_m``.

    Parameters
    ----------
    a1, a2
        (M, 2) oriented segments (m, map frame).
    tolerance_m
        Two segments coincide where the other's line lies within this distance (m).

    Returns
    -------
    a1, a2
        (K, 2) visible pieces (m), in input order; a piece keeps its segment's direction.
    index
        (K,) input segment each piece comes from.
    """
    m = len(a1)
    if m == 0:
        return a1, a2, np.arange(0)
    lines = shapely.linestrings(np.stack([a1, a2], axis=1))
    # candidate pairs: envelopes grown by the tolerance meet (the exact test below decides; an envelope query
    # is ~2.5× faster than a ``dwithin`` predicate on 90 000 segments)
    lo = np.minimum(a1, a2) - tolerance_m
    hi = np.maximum(a1, a2) + tolerance_m
    qi, qj = shapely.STRtree(lines).query(shapely.box(lo[:, 0], lo[:, 1], hi[:, 0], hi[:, 1]))
    d = a2 - a1
    seg_len = np.hypot(d[:, 0], d[:, 1])
    u = d / seg_len[:, None]
    sel = (qi != qj) & (np.einsum("ij,ij->i", u[qi], u[qj]) < 0.0)
    qi, qj = qi[sel], qj[sel]
    # j's endpoints in i's frame: t along i, s to its left
    p1 = a1[qj] - a1[qi]
    p2 = a2[qj] - a1[qi]
    ui = u[qi]
    t1 = p1[:, 0] * ui[:, 0] + p1[:, 1] * ui[:, 1]
    t2 = p2[:, 0] * ui[:, 0] + p2[:, 1] * ui[:, 1]
    s1 = ui[:, 0] * p1[:, 1] - ui[:, 1] * p1[:, 0]
    s2 = ui[:, 0] * p2[:, 1] - ui[:, 1] * p2[:, 0]
    lo = np.maximum(0.0, np.minimum(t1, t2))
    hi = np.minimum(seg_len[qi], np.maximum(t1, t2))
    span = np.where(np.abs(t2 - t1) > 1e-12, t2 - t1, 1.0)
    s_lo = s1 + (s2 - s1) * (lo - t1) / span
    s_hi = s1 + (s2 - s1) * (hi - t1) / span
    cover = (hi - lo > tolerance_m) & (np.abs(s_lo) <= tolerance_m) & (np.abs(s_hi) <= tolerance_m)
    ci, lo, hi = qi[cover], lo[cover], hi[cover]

    # uncovered pieces of each covered segment: complement of the union of its covered intervals
    order = np.lexsort((lo, ci))
    ci, lo, hi = ci[order], lo[order], hi[order]
    if len(ci):
        grp_start = _group_starts(ci)
        grp = np.cumsum(np.r_[True, ci[1:] != ci[:-1]]) - 1
        offset = grp * (seg_len.max() + 1.0)  # keeps the running maximum inside each segment's group
        reach = np.maximum.accumulate(hi + offset) - offset
        prev_reach = np.r_[0.0, reach[:-1]]
        prev_reach[grp_start] = 0.0
        gap_lo, gap_hi, gap_seg = prev_reach, lo, ci  # gaps before each interval (incl. from t = 0)
        grp_end = np.r_[grp_start[1:], len(ci)] - 1
        tail_lo, tail_hi, tail_seg = reach[grp_end], seg_len[ci[grp_end]], ci[grp_end]
        p_lo = np.r_[gap_lo, tail_lo]
        p_hi = np.r_[gap_hi, tail_hi]
        p_seg = np.r_[gap_seg, tail_seg]
        ok = p_hi - p_lo > 1e-9
        p_lo, p_hi, p_seg = p_lo[ok], p_hi[ok], p_seg[ok]
    else:
        p_lo = p_hi = np.zeros(0)
        p_seg = np.zeros(0, dtype=np.int64)
    covered = np.zeros(m, dtype=bool)
    covered[ci] = True
    whole = np.flatnonzero(~covered)
    seg = np.r_[whole, p_seg].astype(np.int64)
    t_lo = np.r_[np.zeros(len(whole)), p_lo]
    t_hi = np.r_[seg_len[whole], p_hi]
    order = np.lexsort((t_lo, seg))
    seg, t_lo, t_hi = seg[order], t_lo[order], t_hi[order]
    return a1[seg] + u[seg] * t_lo[:, None], a1[seg] + u[seg] * t_hi[:, None], seg


def build_facades(footprints: Sequence, *, merge_angle_rad: float, min_length_m: float,
                  shared_tolerance_m: float, pos_bound_m: float = 0.0,
                  angle_bound_rad: float = 0.0, merge_tolerance_m: float = np.inf) -> Facades:
    """Facades of a building map (see the module docstring for the four steps).

    Parameters
    ----------
    footprints
        N shapely Polygons / MultiPolygons in the map frame (m); index = building index.
    merge_angle_rad
        Collinear neighbours whose directions differ by less than this (rad) are merged.
    merge_tolerance_m
        ... provided every merged vertex lies within this distance (m) of the merged chord.
    min_length_m
        Segments shorter than this (m) after merging and shared-wall removal are dropped.
    shared_tolerance_m
        Opposite-facing segments within this distance (m) hide each other.
    pos_bound_m, angle_bound_rad
        The map uncertainty stored with the facades (interval paper §III-C).

    Returns
    -------
    Facades
        ``a1``, ``a2`` (F, 2) in the map frame (m), outward normal = (a2 − a1) rotated −90°;
        ``building`` (F,).
    """
    a1, a2, building, ring = ring_segments(footprints)
    a1, a2, idx = merge_collinear(a1, a2, ring, merge_angle_rad, merge_tolerance_m)
    building = building[idx]
    a1, a2, idx = shared_wall_pieces(a1, a2, shared_tolerance_m)
    building = building[idx]
    keep = np.hypot(*(a2 - a1).T) >= max(min_length_m, 1e-9)
    return Facades(np.ascontiguousarray(a1[keep]), np.ascontiguousarray(a2[keep]), building[keep],
                   float(pos_bound_m), float(angle_bound_rad))
