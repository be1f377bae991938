"""Compiled kernels of the interval Hough transform (numba).

The accumulator is a scatter-add over (box, angle cell) pairs: each pair adds one vote to a run of distance
cells. These kernels use plain IEEE-754 double arithmetic (no fastmath), so the enclosure argument of
:mod:`.hough` holds unchanged: the distance interval of a box in a cell is ``[ρ]·(cos x₀ ± (w|sin x₀| +
w²/2))`` widened by 1e-9 m for the rounding of these few operations, then quantised outward (:func:`_row`).

The peak search (:func:`fine_peak`) never builds the fine accumulator: it is a branch-and-bound over 2D
coarse cells whose counts bound the fine cells inside them, with fine votes computed only for the coarse
cells that can hold the peak or a kept cell — and it returns exactly what the dense accumulator
(:func:`vote_ranges` → :func:`accumulate` → :func:`peak`, the reference the tests compare with) gives.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange


@njit(cache=True, nogil=True)
def _cells(clo, chi, rl, rh, widen, d0, dd, n_d):
    """Distance-cell range (a, c) of [ρ]·[clo, chi] (ρ ∈ [rl, rh], rl ≥ 0) widened by ``widen`` metres and
    quantised outward, clamped to the window of n_d cells from d0, and whether it meets the window."""
    lo = clo * rl if clo >= 0.0 else clo * rh
    hi = chi * rh if chi >= 0.0 else chi * rl
    lo -= widen
    hi += widen
    a = int(np.floor((lo - d0) / dd))
    c = int(np.floor((hi - d0) / dd))
    ok = c >= 0 and a < n_d
    if a < 0:
        a = 0
    if c > n_d - 1:
        c = n_d - 1
    return a, c, ok


@njit(cache=True, nogil=True)
def _row(cb, sb, wb, rl, rh, caj, saj, d0, dd, n_d):
    """Distance-cell range (a, c) of one box (cos/sin of its azimuth centre cb, sb; half-width wb of the
    angle cell plus its azimuth radius; horizontal range [rl, rh]) in one angle cell (cos/sin of its centre
    caj, saj), clamped to the window, and whether it meets the window."""
    cx = caj * cb + saj * sb
    sx = saj * cb - caj * sb
    bound = wb * abs(sx) + 0.5 * wb * wb + 1e-14
    return _cells(cx - bound, cx + bound, rl, rh, 1e-9, d0, dd, n_d)


@njit(cache=True, nogil=True)
def vote_ranges(rho_lo, rho_hi, phic, w, ac, d0, dd, n_d):
    """Distance-cell range [k_lo, k_hi] of every box (B) in every angle cell (A, centres ``ac``), and
    whether it meets the window at all: (k_lo, k_hi, valid), each (B, A) — the dense reference."""
    nb = rho_lo.shape[0]
    na = ac.shape[0]
    k_lo = np.empty((nb, na), dtype=np.int32)
    k_hi = np.empty((nb, na), dtype=np.int32)
    valid = np.empty((nb, na), dtype=np.bool_)
    ca = np.cos(ac)
    sa = np.sin(ac)
    for b in range(nb):
        cb = np.cos(phic[b])
        sb = np.sin(phic[b])
        for j in range(na):
            a, c, ok = _row(cb, sb, w[b], rho_lo[b], rho_hi[b], ca[j], sa[j], d0, dd, n_d)
            k_lo[b, j] = a
            k_hi[b, j] = c
            valid[b, j] = ok
    return k_lo, k_hi, valid


@njit(cache=True, nogil=True)
def group_ranges(rho_lo, rho_hi, phic, w, ac, d0, dd, n_d, group):
    """Per box and group of ``group`` consecutive angle cells, a distance-cell range containing the box's
    range in every cell of the group (g_lo, g_hi; g_ok false where none of them meets the window), each
    (B, G), computed once per group instead of once per cell, and an upper bound of the total number of
    fine votes (the range width times the group's cells, summed).

    Why it contains the cell ranges: with x₀ the centre of a cell and w its half-width (+ the azimuth
    radius), Taylor gives cos x₀ + w|sin x₀| ≤ cos(x₀ ∓ w) + w²/2, so the cell's upper bound cos x₀ +
    w|sin x₀| + w²/2 is at most max cos over the cell + w²; the group's Taylor form around its centre X₀
    with half-width W, cos X₀ + W|sin X₀| + W²/2, is at least max cos over the group. Adding w² (and 1e-12
    for the rounding of both computations) to the group's bound therefore covers every cell's bound; the
    same for the lower ends. Both map monotonically to distances and cells.

    Returns (cb, sb, ca, sa, g_lo, g_hi, g_ok, total_hi): cos/sin of the boxes' azimuth centres and of the
    cells' centres (for :func:`_row`), the group ranges, the bound."""
    nb = rho_lo.shape[0]
    na = ac.shape[0]
    ng = (na + group - 1) // group
    cb = np.empty(nb)
    sb = np.empty(nb)
    for b in range(nb):  # as vote_ranges computes them
        cb[b] = np.cos(phic[b])
        sb[b] = np.sin(phic[b])
    ca = np.cos(ac)
    sa = np.sin(ac)
    gcen = np.empty(ng)
    ghalf = np.empty(ng)
    nrows = np.empty(ng, dtype=np.int64)
    for g in range(ng):
        j0 = g * group
        j1 = min(na, (g + 1) * group) - 1
        gcen[g] = 0.5 * (ac[j0] + ac[j1])
        ghalf[g] = 0.5 * (ac[j1] - ac[j0]) * (1.0 + 1e-12)
        nrows[g] = j1 - j0 + 1
    cg = np.cos(gcen)
    sg = np.sin(gcen)
    g_lo = np.empty((nb, ng), dtype=np.int32)
    g_hi = np.empty((nb, ng), dtype=np.int32)
    g_ok = np.empty((nb, ng), dtype=np.bool_)
    total_hi = 0
    for b in range(nb):
        wb = w[b]
        rl = rho_lo[b]
        rh = rho_hi[b]
        for g in range(ng):
            cx = cg[g] * cb[b] + sg[g] * sb[b]
            sx = sg[g] * cb[b] - cg[g] * sb[b]
            ww = ghalf[g] + wb
            bound = ww * abs(sx) + 0.5 * ww * ww + wb * wb + 1e-12
            a, c, ok = _cells(cx - bound, cx + bound, rl, rh, 2e-9, d0, dd, n_d)
            g_lo[b, g] = a
            g_hi[b, g] = c
            g_ok[b, g] = ok
            if ok:
                total_hi += (c - a + 1) * nrows[g]
    return cb, sb, ca, sa, g_lo, g_hi, g_ok, total_hi


@njit(cache=True, nogil=True)
def total_votes(rho_lo, rho_hi, cb, sb, w, ca, sa, d0, dd, n_d):
    """The exact number of fine votes of all boxes (the accumulator's sum)."""
    nb = rho_lo.shape[0]
    na = ca.shape[0]
    t = 0
    for b in range(nb):
        for j in range(na):
            a, c, ok = _row(cb[b], sb[b], w[b], rho_lo[b], rho_hi[b], ca[j], sa[j], d0, dd, n_d)
            if ok:
                t += c - a + 1
    return t


@njit(cache=True, nogil=True)
def accumulate(k_lo, k_hi, valid, mask, n_d):
    """The dense accumulator (A, n_d) of the boxes with ``mask`` set and their total number of votes — the
    reference :func:`fine_peak` must agree with (tests)."""
    nb, na = k_lo.shape
    n_cols = n_d
    diff = np.zeros((na, n_cols + 1), dtype=np.int32)
    total = 0
    for b in range(nb):
        if not mask[b]:
            continue
        for j in range(na):
            if valid[b, j]:
                a = k_lo[b, j]
                c = k_hi[b, j]
                total += c - a + 1
                diff[j, a] += 1
                diff[j, c + 1] -= 1
    acc = np.empty((na, n_cols), dtype=np.int32)
    for j in range(na):
        run = 0
        for k in range(n_cols):
            run += diff[j, k]
            acc[j, k] = run
    return acc, total


@njit(cache=True, nogil=True)
def supporters(rho_lo, rho_hi, cb, sb, w, ca, sa, d0, dd, n_d, row_kmin, row_kmax, pool, row_lo, row_hi):
    """Boxes of ``pool`` that voted for a kept cell: in some row j with a kept cell (all within row_lo …
    row_hi), the box's range meets [row_kmin[j], row_kmax[j]]."""
    nb = rho_lo.shape[0]
    out = np.zeros(nb, dtype=np.bool_)
    for b in range(nb):
        if pool[b]:
            out[b] = _supports(b, rho_lo, rho_hi, cb, sb, w, ca, sa, d0, dd, n_d, row_kmin, row_kmax, row_lo, row_hi)
    return out


@njit(cache=True, nogil=True)
def _supports(b, rho_lo, rho_hi, cb, sb, w, ca, sa, d0, dd, n_d, row_kmin, row_kmax, row_lo, row_hi):
    """Whether box ``b`` voted for a kept cell (:func:`supporters`' test for one box)."""
    for j in range(max(0, row_lo), min(ca.shape[0], row_hi + 1)):
        if row_kmax[j] < 0:
            continue
        a, c, ok = _row(cb[b], sb[b], w[b], rho_lo[b], rho_hi[b], ca[j], sa[j], d0, dd, n_d)
        if ok and a <= row_kmax[j] and c >= row_kmin[j]:
            return True
    return False


@njit(cache=True, nogil=True)
def supporters_dense(k_lo, k_hi, valid, row_kmin, row_kmax, pool):
    """:func:`supporters` from the dense ranges (the reference)."""
    nb, na = k_lo.shape
    out = np.zeros(nb, dtype=np.bool_)
    for b in range(nb):
        if not pool[b]:
            continue
        for j in range(na):
            if row_kmax[j] >= 0 and valid[b, j] and k_lo[b, j] <= row_kmax[j] and k_hi[b, j] >= row_kmin[j]:
                out[b] = True
                break
    return out


@njit(cache=True, nogil=True)
def peak(acc, fraction, shift):
    """Peak value v of a dense accumulator and, for the cells ≥ fraction·v: per row the lowest and highest
    kept distance cell (absolute: column + ``shift``; 2⁴⁰ / −1 where the row keeps none) and the hull
    (row_lo, row_hi, k_min, k_max) — the reference of :func:`fine_peak`."""
    na, nd = acc.shape
    v = 0
    for j in range(na):
        for k in range(nd):
            if acc[j, k] > v:
                v = acc[j, k]
    level = fraction * v
    big = 1 << 40
    row_kmin = np.full(na, big, dtype=np.int64)
    row_kmax = np.full(na, -1, dtype=np.int64)
    row_lo, row_hi, k_min, k_max = na, -1, big, -1
    for j in range(na):
        for k in range(nd):
            if acc[j, k] >= level and v > 0:
                if k + shift < row_kmin[j]:
                    row_kmin[j] = k + shift
                if k + shift > row_kmax[j]:
                    row_kmax[j] = k + shift
        if row_kmax[j] >= 0:
            if j < row_lo:
                row_lo = j
            if j > row_hi:
                row_hi = j
            if row_kmin[j] < k_min:
                k_min = row_kmin[j]
            if row_kmax[j] > k_max:
                k_max = row_kmax[j]
    return v, row_kmin, row_kmax, row_lo, row_hi, k_min, k_max


@njit(cache=True, nogil=True)
def fine_peak(rho_lo, rho_hi, cb, sb, w, ca, sa, d0, dd, n_d, g_lo, g_hi, g_ok, mask, fraction, shift, group,
              stop_below=0.0):
    """The peak v of the fine accumulator of the masked boxes and its kept cells (≥ fraction·v), exactly as
    the dense accumulator gives them (``g_*`` and the cos/sin arrays: :func:`group_ranges`).

    A branch-and-bound over 2D coarse cells (the group's angle cells × 2**shift distance cells), whose counts
    bound every fine cell inside them from above; fine votes are computed only for the coarse cells that can
    matter:

    1. the coarse accumulator; its maximum is the *bound*; below ``stop_below`` no line can be left: stop;
    2. refine the coarse maximum and two neighbours on each side of it: v₀ ≤ v. Every coarse cell refined
       from here on holds ≥ fraction·v₀: they are listed once;
    3. refine every listed cell ≥ L = max(v₀, stop_below): if v ≥ stop_below, the fine maximum lies in one
       of them (its coarse cell holds ≥ v ≥ L), so the best refined cell is v; if that is below
       ``stop_below``, so is v: stop;
    4. refine every listed cell ≥ fraction·v: every kept cell is refined.

    Returns (bound, v, row_kmin, row_kmax, row_lo, row_hi, k_min, k_max), the last six like :func:`peak`;
    ``v`` = −1 when stopped.
    """
    nb = rho_lo.shape[0]
    na = ca.shape[0]
    ng = g_lo.shape[1]
    n_c = ((n_d - 1) >> shift) + 1
    width = 1 << shift
    coarse = np.zeros((ng, n_c + 1), dtype=np.int32)
    for b in range(nb):
        if not mask[b]:
            continue
        for g in range(ng):
            if g_ok[b, g]:
                coarse[g, g_lo[b, g] >> shift] += 1
                coarse[g, (g_hi[b, g] >> shift) + 1] -= 1
    vc, gc, kc = 0, 0, 0
    for g in range(ng):
        run = 0
        for k in range(n_c):
            run += coarse[g, k]
            coarse[g, k] = run
            if run > vc:
                vc, gc, kc = run, g, k
    big = 1 << 40
    row_kmin = np.full(na, big, dtype=np.int64)
    row_kmax = np.full(na, -1, dtype=np.int64)
    if vc == 0 or vc < stop_below:
        return vc, -1 if vc < stop_below else 0, row_kmin, row_kmax, na, -1, big, -1
    # refined cells: (group, column) and their fine block (group rows × width)
    cap = 64
    cell_g = np.empty(cap, dtype=np.int64)
    cell_k = np.empty(cap, dtype=np.int64)
    blocks = np.zeros((cap, group, width), dtype=np.int32)
    done = np.zeros((ng, n_c), dtype=np.bool_)
    # 2. the coarse maximum and its neighbours
    n = 0
    for k in range(max(0, kc - 2), min(n_c, kc + 3)):
        cell_g[n] = gc
        cell_k[n] = k
        done[gc, k] = True
        n += 1
    _refine(rho_lo, rho_hi, cb, sb, w, ca, sa, d0, dd, n_d, g_lo, g_hi, g_ok, mask, cell_g, cell_k, blocks, 0, n,
            shift, group, ng, n_c)
    v0 = _block_max(blocks, 0, n)
    # the cells that may be refined later: ≥ fraction·v₀, not refined yet
    level0 = fraction * v0
    m = 0
    for g in range(ng):
        for k in range(n_c):
            if coarse[g, k] >= level0 and not done[g, k]:
                m += 1
    cand_g = np.empty(m, dtype=np.int64)
    cand_k = np.empty(m, dtype=np.int64)
    m = 0
    for g in range(ng):
        for k in range(n_c):
            if coarse[g, k] >= level0 and not done[g, k]:
                cand_g[m] = g
                cand_k[m] = k
                m += 1
    if n + m > cap:
        cap = n + m
        cg2 = np.empty(cap, dtype=np.int64)
        ck2 = np.empty(cap, dtype=np.int64)
        bl2 = np.zeros((cap, group, width), dtype=np.int32)
        cg2[:n] = cell_g[:n]
        ck2[:n] = cell_k[:n]
        bl2[:n] = blocks[:n]
        cell_g, cell_k, blocks = cg2, ck2, bl2
    used = np.zeros(m, dtype=np.bool_)
    # 3. every cell that can hold the maximum
    level = max(float(v0), stop_below)
    n1 = n
    for i in range(m):
        if coarse[cand_g[i], cand_k[i]] >= level:
            cell_g[n] = cand_g[i]
            cell_k[n] = cand_k[i]
            used[i] = True
            n += 1
    if n > n1:
        _refine(rho_lo, rho_hi, cb, sb, w, ca, sa, d0, dd, n_d, g_lo, g_hi, g_ok, mask, cell_g, cell_k, blocks, n1,
                n, shift, group, ng, n_c)
    v = max(v0, _block_max(blocks, n1, n))
    if v < stop_below:
        return vc, -1, row_kmin, row_kmax, na, -1, big, -1
    row_lo, row_hi, k_min, k_max = na, -1, big, -1
    if v == 0:
        return vc, v, row_kmin, row_kmax, row_lo, row_hi, k_min, k_max
    # 4. every cell that can hold a kept cell
    level = fraction * v
    n1 = n
    for i in range(m):
        if not used[i] and coarse[cand_g[i], cand_k[i]] >= level:
            cell_g[n] = cand_g[i]
            cell_k[n] = cand_k[i]
            n += 1
    if n > n1:
        _refine(rho_lo, rho_hi, cb, sb, w, ca, sa, d0, dd, n_d, g_lo, g_hi, g_ok, mask, cell_g, cell_k, blocks, n1,
                n, shift, group, ng, n_c)
    for i in range(n):
        for r in range(group):
            j = cell_g[i] * group + r
            if j >= na:
                break
            for k in range(width):
                if blocks[i, r, k] >= level:
                    kk = (cell_k[i] << shift) + k
                    if kk < row_kmin[j]:
                        row_kmin[j] = kk
                    if kk > row_kmax[j]:
                        row_kmax[j] = kk
    for j in range(na):
        if row_kmax[j] >= 0:
            if j < row_lo:
                row_lo = j
            if j > row_hi:
                row_hi = j
            if row_kmin[j] < k_min:
                k_min = row_kmin[j]
            if row_kmax[j] > k_max:
                k_max = row_kmax[j]
    return vc, v, row_kmin, row_kmax, row_lo, row_hi, k_min, k_max


@njit(cache=True, nogil=True)
def _block_max(blocks, i0, i1):
    v = 0
    for i in range(i0, i1):
        for r in range(blocks.shape[1]):
            for k in range(blocks.shape[2]):
                if blocks[i, r, k] > v:
                    v = blocks[i, r, k]
    return v


@njit(cache=True, nogil=True)
def _refine(rho_lo, rho_hi, cb, sb, w, ca, sa, d0, dd, n_d, g_lo, g_hi, g_ok, mask, cell_g, cell_k, blocks, i0,
            i1, shift, group, ng, n_c):
    """Fine counts of the coarse cells i0 … i1 − 1 of (cell_g, cell_k) into blocks[i0:i1]."""
    nb = rho_lo.shape[0]
    na = ca.shape[0]
    width = 1 << shift
    # the cells per group, by column: slot[g, k] = block index or -1 (only the groups involved)
    groups = np.unique(cell_g[i0:i1])
    gpos = np.full(ng, -1, dtype=np.int64)
    for q in range(groups.shape[0]):
        gpos[groups[q]] = q
    slot = np.full((groups.shape[0], n_c), -1, dtype=np.int64)
    kmin = np.full(groups.shape[0], n_c, dtype=np.int64)
    kmax = np.full(groups.shape[0], -1, dtype=np.int64)
    for i in range(i0, i1):
        q = gpos[cell_g[i]]
        slot[q, cell_k[i]] = i
        kmin[q] = min(kmin[q], cell_k[i])
        kmax[q] = max(kmax[q], cell_k[i])
    diff = np.zeros((i1 - i0, group, width + 1), dtype=np.int32)
    for b in range(nb):
        if not mask[b]:
            continue
        for q in range(groups.shape[0]):
            g = groups[q]
            if not g_ok[b, g] or (g_hi[b, g] >> shift) < kmin[q] or (g_lo[b, g] >> shift) > kmax[q]:
                continue
            for r in range(group):
                j = g * group + r
                if j >= na:
                    break
                a, c, ok = _row(cb[b], sb[b], w[b], rho_lo[b], rho_hi[b], ca[j], sa[j], d0, dd, n_d)
                if not ok:
                    continue
                for col in range(max(a >> shift, kmin[q]), min(c >> shift, kmax[q]) + 1):
                    i = slot[q, col]
                    if i < 0:
                        continue
                    base = col << shift
                    diff[i - i0, r, max(a, base) - base] += 1
                    diff[i - i0, r, min(c, base + width - 1) - base + 1] -= 1
    for i in range(i0, i1):
        for r in range(group):
            run = 0
            for q in range(width):
                run += diff[i - i0, r, q]
                blocks[i, r, q] = run


# --- the whole extraction of one cluster (hough.interval_hough_many's peel loop, gap and jog splits)


_MIN_BEND_SIDE = 5  # boxes on each side of a bend split (fewer: a segment's direction is noise)


@njit(cache=True, nogil=True)
def _across(x, y):
    """Signed offsets of points from their total-least-squares line (the minor axis of their covariance)."""
    n = x.shape[0]
    mx = 0.0
    my = 0.0
    for i in range(n):
        mx += x[i]
        my += y[i]
    mx /= n
    my /= n
    sxx = 0.0
    syy = 0.0
    sxy = 0.0
    for i in range(n):
        qx = x[i] - mx
        qy = y[i] - my
        sxx += qx * qx
        syy += qy * qy
        sxy += qx * qy
    t = 0.5 * np.arctan2(2.0 * sxy, sxx - syy)  # direction of the major axis
    ct = np.cos(t)
    st = np.sin(t)
    out = np.empty(n)
    for i in range(n):
        out[i] = (y[i] - my) * ct - (x[i] - mx) * st
    return out


@njit(cache=True, nogil=True)
def _quantile(sorted_x, q):
    """Quantile of sorted values with linear interpolation (numpy's default method)."""
    n = sorted_x.shape[0]
    pos = q * (n - 1)
    k = int(np.floor(pos))
    k1 = min(k + 1, n - 1)
    return sorted_x[k] + (sorted_x[k1] - sorted_x[k]) * (pos - k)


@njit(cache=True, nogil=True)
def _prefix_sums(px, py, am, order):
    """Prefix sums over boxes sorted along a line of normal angle ``am`` (``order``) of u, u², v, v², uv — u
    along the line, v across it, both from the first box — for least-squares fits of every split in O(1)."""
    m = order.shape[0]
    ca = np.cos(am)
    sa = np.sin(am)
    s = np.empty(m)
    r = np.empty(m)
    for i in range(m):
        j = order[i]
        s[i] = -px[j] * sa + py[j] * ca
        r[i] = px[j] * ca + py[j] * sa
    s0 = s[0]
    r0 = r[0]
    c1 = np.zeros(m + 1)
    c2 = np.zeros(m + 1)
    d1 = np.zeros(m + 1)
    d2 = np.zeros(m + 1)
    e1 = np.zeros(m + 1)
    for i in range(m):
        u = s[i] - s0
        v = r[i] - r0
        c1[i + 1] = c1[i] + u
        c2[i + 1] = c2[i] + u * u
        d1[i + 1] = d1[i] + v
        d2[i + 1] = d2[i] + v * v
        e1[i + 1] = e1[i] + u * v
    return c1, c2, d1, d2, e1


@njit(cache=True, nogil=True)
def _bend_split(px, py, am, order, min_side, max_bend):
    """Whether boxes lined up along a line of normal angle ``am`` are two straight pieces rather than one (a
    recess, a sawtooth of parallel walls, a bend): the position in ``order`` (the boxes sorted along the line)
    of the best two-segment least-squares fit of the offsets across the line, if both segments' directions
    differ from the whole's by more than ``max_bend`` (rad); else −1 (one straight line)."""
    m = order.shape[0]
    if m < 2 * min_side:
        return -1
    c1, c2, d1, d2, e1 = _prefix_sums(px, py, am, order)
    best = np.inf
    kbest = -1
    bl = 0.0
    br = 0.0
    slopes = np.zeros(2)
    for k in range(min_side, m - min_side + 1):
        sse = 0.0
        for side in range(2):
            a, b = (0, k) if side == 0 else (k, m)
            n = b - a
            su = c1[b] - c1[a]
            suu = c2[b] - c2[a] - su * su / n
            sv = d1[b] - d1[a]
            svv = d2[b] - d2[a] - sv * sv / n
            suv = e1[b] - e1[a] - su * sv / n
            if suu <= 0.0:
                sse = np.inf
                break
            slopes[side] = suv / suu
            sse += svv - suv * suv / suu
        if sse < best:
            best = sse
            kbest = k
            bl = slopes[0]
            br = slopes[1]
    if kbest < 0:
        return -1
    su = c1[m]
    suu = c2[m] - su * su / m
    if suu <= 0.0:
        return -1
    bw = np.arctan((e1[m] - su * d1[m] / m) / suu)
    if abs(np.arctan(bl) - bw) > max_bend and abs(np.arctan(br) - bw) > max_bend:
        return kbest
    return -1


@njit(cache=True, nogil=True)
def _search(geo_rl, geo_rh, cb, sb, w, ca, sa, d0, dd, n_d, g_lo, g_hi, g_ok, pool, k, v1, state, fraction,
            significance, min_support, second_fraction, shift, group, cells, total_hi):
    """The k-th line of a peel: (status, v, row_lo, row_hi, k_min, k_max, supporting boxes). status 0: a
    line; 1: no line can be left (stop); 2: the first peak is not significant. The supporters leave ``pool``."""
    stop = min_support if k == 0 else max(min_support, second_fraction * v1)
    bound, v, row_kmin, row_kmax, r_lo, r_hi, kmin, kmax = fine_peak(
        geo_rl, geo_rh, cb, sb, w, ca, sa, d0, dd, n_d, g_lo, g_hi, g_ok, pool, fraction, shift, group, stop
    )
    empty = np.empty(0, dtype=np.int64)
    if v < 0:
        return 1, bound, r_lo, r_hi, kmin, kmax, empty
    if k == 0 and fraction * v < significance * total_hi / cells:  # the bound does not decide: the exact mean
        if state[0] < 0:
            state[0] = total_votes(geo_rl, geo_rh, cb, sb, w, ca, sa, d0, dd, n_d)
        if fraction * v < significance * state[0] / cells:
            return 2, v, r_lo, r_hi, kmin, kmax, empty
    sup = supporters(geo_rl, geo_rh, cb, sb, w, ca, sa, d0, dd, n_d, row_kmin, row_kmax, pool, r_lo, r_hi)
    idx = np.flatnonzero(sup)
    for i in idx:
        pool[i] = False
    return 0, v, r_lo, r_hi, kmin, kmax, idx


@njit(cache=True, nogil=True)
def _record(hyps, n_hyp, label, r_lo, r_hi, kmin, kmax, idx):
    hyps[n_hyp, 0] = r_lo
    hyps[n_hyp, 1] = r_hi
    hyps[n_hyp, 2] = kmin
    hyps[n_hyp, 3] = kmax
    for i in idx:
        label[i] = n_hyp
    return n_hyp + 1


@njit(cache=True, nogil=True)
def _step_split(px, py, am, order, min_side, min_step, max_ratio):
    """Whether boxes lined up along a line of normal angle ``am`` are two *parallel* runs offset across it (a
    jog between two walls) rather than one wall: the position in ``order`` (the boxes sorted along the line)
    of the best split into two runs of ≥ ``min_side`` boxes fitted by two lines of one common direction, if
    their offset at equal position differs by ≥ ``min_step`` and that fit leaves ≤ ``max_ratio`` of the one
    line's squared residuals; else −1. (A tilted line through both walls leaves residuals of about a quarter
    of the step; noise about a wall leaves a ratio near 1.)"""
    m = order.shape[0]
    if m < 2 * min_side or not (min_step < np.inf):
        return -1
    c1, c2, d1, d2, e1 = _prefix_sums(px, py, am, order)
    su = c1[m]
    suu = c2[m] - su * su / m
    svv = d2[m] - d1[m] * d1[m] / m
    suv = e1[m] - su * d1[m] / m
    if suu <= 0.0:
        return -1
    sse1 = svv - suv * suv / suu
    if not (sse1 > 0.0):
        return -1
    best = np.inf
    kbest = -1
    step = 0.0
    for k in range(min_side, m - min_side + 1):
        n0 = k
        n1 = m - k
        a_u = c1[k]
        b_u = c1[m] - c1[k]
        a_v = d1[k]
        b_v = d1[m] - d1[k]
        uu = (c2[k] - a_u * a_u / n0) + (c2[m] - c2[k] - b_u * b_u / n1)
        vv = (d2[k] - a_v * a_v / n0) + (d2[m] - d2[k] - b_v * b_v / n1)
        uv = (e1[k] - a_u * a_v / n0) + (e1[m] - e1[k] - b_u * b_v / n1)
        if uu <= 0.0:
            continue
        b = uv / uu
        sse = vv - b * uv
        if sse < best:
            best = sse
            kbest = k
            step = (b_v / n1 - b * b_u / n1) - (a_v / n0 - b * a_u / n0)
    if kbest < 0 or abs(step) < min_step or best > max_ratio * sse1:
        return -1
    return kbest


@njit(cache=True, nogil=True)
def _parallel_runs(px, py, am, split, n_runs, min_side, min_step, max_ratio):
    """Whether the gap-split runs ``split`` (0 … n_runs − 1 per box) of a support along a line of normal angle
    ``am`` are parallel lines offset across it — one common direction with an offset per run, the offsets of
    the runs with ≥ ``min_side`` boxes ≥ ``min_step`` apart, leaving ≤ ``max_ratio`` of the one line's squared
    residuals — the gap-split form of :func:`_step_split` (two walls of a jog with a gap between them)."""
    if not (min_step < np.inf):
        return False
    ca = np.cos(am)
    sa = np.sin(am)
    n = np.zeros(n_runs)
    su = np.zeros(n_runs)
    sv = np.zeros(n_runs)
    suu = np.zeros(n_runs)
    svv = np.zeros(n_runs)
    suv = np.zeros(n_runs)
    m = px.shape[0]
    u0 = -px[0] * sa + py[0] * ca
    v0 = px[0] * ca + py[0] * sa
    for i in range(m):
        r = split[i]
        u = -px[i] * sa + py[i] * ca - u0
        v = px[i] * ca + py[i] * sa - v0
        n[r] += 1.0
        su[r] += u
        sv[r] += v
        suu[r] += u * u
        svv[r] += v * v
        suv[r] += u * v
    tu = 0.0
    tv = 0.0
    tuu = 0.0
    tvv = 0.0
    tuv = 0.0
    uu = 0.0
    vv = 0.0
    uv = 0.0
    for r in range(n_runs):
        tu += su[r]
        tv += sv[r]
        tuu += suu[r]
        tvv += svv[r]
        tuv += suv[r]
        if n[r] > 0:
            uu += suu[r] - su[r] * su[r] / n[r]
            vv += svv[r] - sv[r] * sv[r] / n[r]
            uv += suv[r] - su[r] * sv[r] / n[r]
    c_uu = tuu - tu * tu / m
    c_uv = tuv - tu * tv / m
    if c_uu <= 0.0 or uu <= 0.0:
        return False
    sse1 = tvv - tv * tv / m - c_uv * c_uv / c_uu
    if not (sse1 > 0.0):
        return False
    b = uv / uu
    if vv - b * uv > max_ratio * sse1:
        return False
    lo = np.inf
    hi = -np.inf
    for r in range(n_runs):
        if n[r] >= min_side:
            a = (sv[r] - b * su[r]) / n[r]
            lo = min(lo, a)
            hi = max(hi, a)
    return hi - lo >= min_step


@njit(cache=True, nogil=True)
def _jog_split(px, py, am, order, jog, split):
    """Whether a support (box centres px, py; ``order``: sorted along the line of normal angle ``am``) is a jog
    — thicker than ``jog[0]`` across its total-least-squares line (5–95 % quantiles), or two parallel runs
    offset by ≥ ``jog[1]`` (:func:`_step_split`, residual ratio ≤ ``jog[2]``) — and if so its two sides in
    ``split`` (0 / 1 per box): the two runs when the step test finds them, else (a thick support that is no
    step, e.g. two overlapping parallel planes) the two sides of its total-least-squares line."""
    m = px.shape[0]
    # a step between two parallel runs along the line: the sides are the runs, for a thin jog (the tilted line
    # through both walls absorbs part of the step, so the support is thin) and a thick one (the sides of its
    # tilted line mix both walls where the tilt carries a wall across it)
    k_step = _step_split(px, py, am, order, _MIN_BEND_SIDE, jog[1], jog[2])
    if k_step > 0:
        for i in range(m):
            split[order[i]] = 0 if i < k_step else 1
        return True
    resid = _across(px, py)
    srt = np.sort(resid)
    if _quantile(srt, 0.95) - _quantile(srt, 0.05) > jog[0]:
        for i in range(m):
            split[i] = 0 if resid[i] < 0 else 1
        return True
    return False


@njit(cache=True, nogil=True)
def _along(cx, cy, idx, a0, da, r_lo, r_hi):
    """A line's support laid out along it: the midpoint ``am`` of its angle rows r_lo…r_hi (cells of ``da``
    from ``a0``) and the supporters' centres px, py with their positions along the line of normal angle am."""
    m = idx.shape[0]
    alo = np.nextafter(a0 + da * r_lo, -np.inf)
    ahi = np.nextafter(a0 + da * (r_hi + 1), np.inf)
    am = 0.5 * alo + 0.5 * ahi
    ux, uy = -np.sin(am), np.cos(am)
    px = np.empty(m)
    py = np.empty(m)
    proj = np.empty(m)
    for i in range(m):
        px[i] = cx[idx[i]]
        py[i] = cy[idx[i]]
        proj[i] = px[i] * ux + py[i] * uy
    return am, px, py, proj


@njit(cache=True, nogil=True)
def _members(nb, idx, split, part):
    """The pool of a split's part: a mask over the ``nb`` boxes of ``idx[split == part]``."""
    sub = np.zeros(nb, dtype=np.bool_)
    for i in range(idx.shape[0]):
        if split[i] == part:
            sub[idx[i]] = True
    return sub


@njit(cache=True, nogil=True)
def _run_jog_lines(rho_lo, rho_hi, cb, sb, w, ca, sa, d0, dd, n_d, g_lo, g_hi, g_ok, state, fraction, significance,
                   min_support, second_fraction, shift, group, cells, total_hi, cx, cy, a0, da, jog, a_lo, a_hi,
                   idr, hyps, n_hyp, label):
    """A gap-split run's line (cells rows a_lo…a_hi, supporters ``idr``) that is itself a jog: each side with
    ≥ ``min_support`` boxes gets its own first line instead (not tested again). Returns (n_hyp, jogged)."""
    m = idr.shape[0]
    am, px, py, proj = _along(cx, cy, idr, a0, da, a_lo, a_hi)
    split = np.zeros(m, dtype=np.int64)
    if m < min_support or not _jog_split(px, py, am, np.argsort(proj), jog, split):
        return n_hyp, False
    nb = rho_lo.shape[0]
    for side in range(2):
        n_side = 0
        for i in range(m):
            if split[i] == side:
                n_side += 1
        if n_side < min_support:
            continue
        st, vr, b_lo, b_hi, c_lo, c_hi, ids = _search(
            rho_lo, rho_hi, cb, sb, w, ca, sa, d0, dd, n_d, g_lo, g_hi, g_ok, _members(nb, idr, split, side), 0, 0,
            state, fraction, significance, min_support, second_fraction, shift, group, cells, total_hi)
        if st == 0 and ids.shape[0] >= 2:
            n_hyp = _record(hyps, n_hyp, label, b_lo, b_hi, c_lo, c_hi, ids)
    return n_hyp, True


@njit(cache=True, nogil=True)
def extract_lines(rho_lo, rho_hi, phic, w, ac, d0, dd, n_d, cx, cy, fraction, significance, min_support,
                  second_fraction, max_lines, max_gap, jog, shift, group, a0, da):
    """Every line hypothesis of one cluster in one call, outside the GIL — hough.interval_hough_many's peel of up
    to ``max_lines`` competing lines, each split at gaps > ``max_gap`` along it or at a jog — a support thicker
    than ``jog[0]`` (5–95 % quantiles) across its total-least-squares line, or one that :func:`_step_split` finds
    to be two parallel runs offset by ≥ ``jog[1]`` (residual ratio ≤ ``jog[2]``) —, a split's runs extracted
    again on their own (their first line; a gap-split run's line that is itself a jog gives way to its sides':
    :func:`_run_jog_lines`).

    Returns (v1: the first peak, hyps (H, 4): row_lo, row_hi, k_min, k_max of each hypothesis in order,
    label (B,): the hypothesis each box supports, or −1; supports are disjoint)."""
    nb = rho_lo.shape[0]
    na = ac.shape[0]
    cb, sb, ca, sa, g_lo, g_hi, g_ok, total_hi = group_ranges(rho_lo, rho_hi, phic, w, ac, d0, dd, n_d, group)
    label = np.full(nb, -1, dtype=np.int64)
    hyps = np.empty((nb + max_lines, 4), dtype=np.int64)
    n_hyp = 0
    state = np.full(1, -1, dtype=np.int64)  # the exact total of votes, once needed
    cells = float(na * n_d)
    pool = np.ones(nb, dtype=np.bool_)
    v1 = 0
    for k in range(max_lines):
        status, v, r_lo, r_hi, kmin, kmax, idx = _search(
            rho_lo, rho_hi, cb, sb, w, ca, sa, d0, dd, n_d, g_lo, g_hi, g_ok, pool, k, v1, state, fraction,
            significance, min_support, second_fraction, shift, group, cells, total_hi)
        if status != 0:
            if k == 0:
                return v, hyps[:0], label
            break
        if k == 0:
            v1 = v
        m = idx.shape[0]
        if m < 2:
            continue
        am, px, py, proj = _along(cx, cy, idx, a0, da, r_lo, r_hi)
        split = np.zeros(m, dtype=np.int64)  # run of each supporting box
        n_runs = 0
        order = np.argsort(proj)
        big_gap = False
        for i in range(m - 1):
            if proj[order[i + 1]] - proj[order[i]] > max_gap:
                big_gap = True
                break
        keep_unsplit = False
        if big_gap:
            # separate structures lined up by chance: every run gets its own extraction; if the runs lie on
            # one straight line (one wall seen through an occlusion) a run too small for a line of its own
            # keeps the unsplit line
            run = 0
            for i in range(m - 1):
                if proj[order[i + 1]] - proj[order[i]] > max_gap:
                    run += 1
                split[order[i + 1]] = run
            n_runs = run + 1
            keep_unsplit = _bend_split(px, py, am, order, _MIN_BEND_SIDE, da) < 0
        elif m >= min_support:
            # a thick support is two offset parallel walls (a jog) seen as one tilted line: the sides of a
            # total-least-squares line through it are extracted on their own
            if _jog_split(px, py, am, order, jog, split):
                n_runs = 2
        if n_runs == 0:
            n_hyp = _record(hyps, n_hyp, label, r_lo, r_hi, kmin, kmax, idx)
            continue
        sizes = np.zeros(n_runs, dtype=np.int64)
        for i in range(m):
            sizes[split[i]] += 1
        got = np.zeros(n_runs, dtype=np.bool_)
        jogged = np.zeros(n_runs, dtype=np.bool_)  # a gap-split run whose own line was a jog
        for r in np.argsort(-sizes, kind="mergesort"):  # the largest first; ties in run order
            if sizes[r] < min_support:
                continue
            sub = _members(nb, idx, split, r)
            # the run's own first line (its competing lines are peeled with it, then dropped)
            v1r = 0
            for kr in range(max_lines):
                st, vr, a_lo, a_hi, b_lo, b_hi, idr = _search(
                    rho_lo, rho_hi, cb, sb, w, ca, sa, d0, dd, n_d, g_lo, g_hi, g_ok, sub, kr, v1r, state,
                    fraction, significance, min_support, second_fraction, shift, group, cells, total_hi)
                if st != 0:
                    break
                if kr == 0:
                    v1r = vr
                if idr.shape[0] >= 2:
                    if big_gap:
                        # the run's line may itself be a jog's tilted line: then its sides', not it
                        n_hyp, jogged[r] = _run_jog_lines(
                            rho_lo, rho_hi, cb, sb, w, ca, sa, d0, dd, n_d, g_lo, g_hi, g_ok, state, fraction,
                            significance, min_support, second_fraction, shift, group, cells, total_hi, cx, cy, a0,
                            da, jog, a_lo, a_hi, idr, hyps, n_hyp, label)
                        if jogged[r]:
                            break
                    n_hyp = _record(hyps, n_hyp, label, a_lo, a_hi, b_lo, b_hi, idr)
                    got[r] = True
                    break
        # a gap-split run that gave no line of its own (too few boxes, no significant peak) on a straight
        # support may be the true wall: the unsplit line stays a hypothesis, supported by those runs' boxes
        # (not after a jog or a bend: the unsplit line is then none of the walls')
        if not keep_unsplit:
            continue
        n_left = 0
        for i in range(m):
            if not got[split[i]] and not jogged[split[i]]:
                n_left += 1
        if n_left > 0:
            left = np.empty(n_left, dtype=np.int64)
            j = 0
            for i in range(m):
                if not got[split[i]] and not jogged[split[i]]:
                    left[j] = idx[i]
                    j += 1
            n_hyp = _record(hyps, n_hyp, label, r_lo, r_hi, kmin, kmax, left)
            # the runs may be the two walls of a jog with a gap between them, which the straightness test
            # takes for one line: then the unsplit line is their chord, no wall's, and each run's own line
            # (below the minimum support: it only widens the hull) joins it, its boxes left to the unsplit line
            if _parallel_runs(px, py, am, split, n_runs, _MIN_BEND_SIDE, jog[1], jog[2]):
                no_label = np.empty(0, dtype=np.int64)
                for r in range(n_runs):
                    if got[r] or jogged[r] or sizes[r] < _MIN_BEND_SIDE:
                        continue
                    pool_r = _members(nb, idx, split, r)
                    st, vr, a_lo, a_hi, b_lo, b_hi, idr = _search(
                        rho_lo, rho_hi, cb, sb, w, ca, sa, d0, dd, n_d, g_lo, g_hi, g_ok, pool_r, 0, 0, state,
                        fraction, 0.0, float(_MIN_BEND_SIDE), second_fraction, shift, group, cells, total_hi)
                    if st == 0 and idr.shape[0] >= 2:
                        n_hyp = _record(hyps, n_hyp, label, a_lo, a_hi, b_lo, b_hi, no_label)
    return v1, hyps[:n_hyp], label


@njit(cache=True, nogil=True)
def _extract_cluster(c, rho_lo, rho_hi, phic, w, cx, cy, members, starts, a0s, n_as, d0s, n_ds, da, dd, fraction,
                     significance, min_supports, second_fraction, max_lines, max_gap, jog, shift, group,
                     v1, hyps, hyp_starts, n_hyp, labels):
    """:func:`extract_lines` of cluster c of :func:`extract_many`, its results written into the outputs."""
    idx = members[starts[c]:starts[c + 1]]
    ac = a0s[c] + da * np.arange(n_as[c]) + 0.5 * da
    v, h, lab = extract_lines(rho_lo[idx], rho_hi[idx], phic[idx], w[idx], ac, d0s[c], dd, n_ds[c], cx[idx], cy[idx],
                              fraction, significance, min_supports[c], second_fraction, max_lines, max_gap,
                              jog, shift, group, a0s[c], da)
    v1[c] = v
    n_hyp[c] = h.shape[0]
    hyps[hyp_starts[c]:hyp_starts[c] + h.shape[0]] = h
    labels[starts[c]:starts[c + 1]] = lab


@njit(cache=True, nogil=True)
def _outputs(starts, max_lines):
    n = starts.shape[0] - 1
    hyp_starts = np.zeros(n + 1, dtype=np.int64)
    for c in range(n):
        hyp_starts[c + 1] = hyp_starts[c] + (starts[c + 1] - starts[c]) + max_lines
    return (np.zeros(n, dtype=np.int64), np.empty((hyp_starts[n], 4), dtype=np.int64), hyp_starts,
            np.zeros(n, dtype=np.int64), np.full(starts[n], -1, dtype=np.int64))


@njit(cache=True, nogil=True, parallel=True)
def extract_many(rho_lo, rho_hi, phic, w, cx, cy, members, starts, a0s, n_as, d0s, n_ds, da, dd, order,
                 n_threads, fraction, significance, min_supports, second_fraction, max_lines, max_gap,
                 jog, shift, group):
    """:func:`extract_lines` for many clusters of one frame, spread over ``n_threads`` threads (round robin
    over ``order``, the clusters by decreasing size, so the threads get similar work). Cluster c has the boxes
    members[starts[c]:starts[c + 1]] (indices into the frame's box arrays) and the window of n_as[c] angle
    cells from a0s[c], n_ds[c] distance cells from d0s[c].

    Returns (v1 (C,), hyps (Σ(B_c + max_lines), 4), hyp_starts (C + 1,) — cluster c's hypotheses are
    hyps[hyp_starts[c]:hyp_starts[c] + n_hyp[c]] —, n_hyp (C,), labels (Σ B_c,) aligned with members)."""
    n = starts.shape[0] - 1
    v1, hyps, hyp_starts, n_hyp, labels = _outputs(starts, max_lines)
    for t in prange(n_threads):
        for q in range(t, n, n_threads):
            _extract_cluster(order[q], rho_lo, rho_hi, phic, w, cx, cy, members, starts, a0s, n_as, d0s, n_ds, da,
                             dd, fraction, significance, min_supports, second_fraction, max_lines, max_gap,
                             jog, shift, group, v1, hyps, hyp_starts, n_hyp, labels)
    return v1, hyps, hyp_starts, n_hyp, labels


@njit(cache=True, nogil=True)
def extract_many_serial(rho_lo, rho_hi, phic, w, cx, cy, members, starts, a0s, n_as, d0s, n_ds, da, dd, order,
                        n_threads, fraction, significance, min_supports, second_fraction, max_lines, max_gap,
                        jog, shift, group):
    """:func:`extract_many` on the calling thread only (no parallel launch: no idle worker threads)."""
    n = starts.shape[0] - 1
    v1, hyps, hyp_starts, n_hyp, labels = _outputs(starts, max_lines)
    for c in range(n):
        _extract_cluster(c, rho_lo, rho_hi, phic, w, cx, cy, members, starts, a0s, n_as, d0s, n_ds, da, dd,
                         fraction, significance, min_supports, second_fraction, max_lines, max_gap, jog,
                         shift, group, v1, hyps, hyp_starts, n_hyp, labels)
    return v1, hyps, hyp_starts, n_hyp, labels


@njit(cache=True, nogil=True)
def _has_supporters(rho_lo, rho_hi, cb, sb, w, ca, sa, d0, dd, n_d, row_kmin, row_kmax, pool, row_lo, row_hi,
                    need):
    """Whether at least ``need`` boxes of ``pool`` are :func:`supporters` (the same test, stopping at the
    ``need``-th)."""
    found = 0
    for b in range(rho_lo.shape[0]):
        if pool[b] and _supports(b, rho_lo, rho_hi, cb, sb, w, ca, sa, d0, dd, n_d, row_kmin, row_kmax, row_lo, row_hi):
            found += 1
            if found >= need:
                return True
    return found >= need


@njit(cache=True, nogil=True)
def _peak_cluster(c, rho_lo, rho_hi, phic, w, members, starts, a0s, n_as, d0s, n_ds, da, dd, fraction, min_supports,
                  shift, group, hyps, got):
    """Cluster c of :func:`peak_many`: the first line of :func:`extract_lines` with ``significance`` 0, one line
    and no gap or jog splits (the refinement's call), without its supporters' list (only whether it has two)."""
    idx = members[starts[c]:starts[c + 1]]
    ac = a0s[c] + da * np.arange(n_as[c]) + 0.5 * da
    rl, rh, pc, ww = rho_lo[idx], rho_hi[idx], phic[idx], w[idx]
    d0, n_d = d0s[c], n_ds[c]
    cb, sb, ca, sa, g_lo, g_hi, g_ok, _ = group_ranges(rl, rh, pc, ww, ac, d0, dd, n_d, group)
    pool = np.ones(idx.shape[0], dtype=np.bool_)
    _, v, row_kmin, row_kmax, r_lo, r_hi, kmin, kmax = fine_peak(
        rl, rh, cb, sb, ww, ca, sa, d0, dd, n_d, g_lo, g_hi, g_ok, pool, fraction, shift, group, min_supports[c])
    if v < 0:
        return
    if not _has_supporters(rl, rh, cb, sb, ww, ca, sa, d0, dd, n_d, row_kmin, row_kmax, pool, r_lo, r_hi, 2):
        return
    hyps[c, 0] = r_lo
    hyps[c, 1] = r_hi
    hyps[c, 2] = kmin
    hyps[c, 3] = kmax
    got[c] = True


@njit(cache=True, nogil=True, parallel=True)
def peak_many(rho_lo, rho_hi, phic, w, members, starts, a0s, n_as, d0s, n_ds, da, dd, order, n_threads, fraction,
              min_supports, shift, group):
    """What :func:`extract_many` gives with ``significance`` 0, ``second_fraction`` 1, ``max_lines`` 1 and no
    gap or jog splits (``max_gap``, ``jog`` thickness and step infinite; hough._refine's call): per cluster its one
    hypothesis (hyps (C, 4): row_lo, row_hi, k_min, k_max) where got[c] — the same cells, without listing the
    supporters, sorting them along the line and measuring their thickness (nothing of which that call uses)."""
    n = starts.shape[0] - 1
    hyps = np.zeros((n, 4), dtype=np.int64)
    got = np.zeros(n, dtype=np.bool_)
    for t in prange(n_threads):
        for q in range(t, n, n_threads):
            _peak_cluster(order[q], rho_lo, rho_hi, phic, w, members, starts, a0s, n_as, d0s, n_ds, da, dd, fraction,
                          min_supports, shift, group, hyps, got)
    return hyps, got


@njit(cache=True, nogil=True)
def peak_many_serial(rho_lo, rho_hi, phic, w, members, starts, a0s, n_as, d0s, n_ds, da, dd, order, n_threads,
                     fraction, min_supports, shift, group):
    """:func:`peak_many` on the calling thread only."""
    n = starts.shape[0] - 1
    hyps = np.zeros((n, 4), dtype=np.int64)
    got = np.zeros(n, dtype=np.bool_)
    for c in range(n):
        _peak_cluster(c, rho_lo, rho_hi, phic, w, members, starts, a0s, n_as, d0s, n_ds, da, dd, fraction,
                      min_supports, shift, group, hyps, got)
    return hyps, got


@njit(cache=True, nogil=True)
def _corner(cu, cv, base, m2, mx):
    """Fold one corner (cu, cv) of the sector's rectangle into the largest squared distance and the largest
    bearing offset from ``base``."""
    q = cu * cu + cv * cv
    if q > m2:
        m2 = q
    rel = abs(np.mod(np.arctan2(cv, cu) - base + np.pi, 2.0 * np.pi) - np.pi)
    if rel > mx:
        mx = rel
    return m2, mx


@njit(cache=True, nogil=True)
def _sector_rect(rl, rh, plo, phi_):
    """The part of :func:`_recentred_one` that depends on the box only: its centre azimuth, cos / sin of it
    and the rectangle u ∈ [u_lo, u_hi], v ∈ ±v_hi enclosing the sector in the frame along that azimuth."""
    phic = 0.5 * plo + 0.5 * phi_
    dlt = np.nextafter(max(phi_ - phic, phic - plo), np.inf)
    if dlt > 0.5 * np.pi:
        dlt = 0.5 * np.pi
    c = np.cos(phic)
    s = np.sin(phic)
    u_lo = max(rl * np.cos(dlt) * (1 - 1e-12) - 1e-12, 0.0)
    u_hi = rh * (1 + 1e-12) + 1e-12
    v_hi = rh * np.sin(dlt) * (1 + 1e-12) + 1e-12
    return phic, c, s, u_lo, u_hi, v_hi


@njit(cache=True, nogil=True)
def _seen_from(phic, c, s, u_lo, u_hi, v_hi, rx, ry):
    """The rest of :func:`_recentred_one`: the rectangle of :func:`_sector_rect` seen from (rx, ry)."""
    pu = rx * c + ry * s
    pv = -rx * s + ry * c
    dx = max(max(u_lo - pu, pu - u_hi), 0.0)
    dy = max(max(-v_hi - pv, pv - v_hi), 0.0)
    mu = 0.5 * (u_lo + u_hi) - pu  # the rectangle's centre seen from ref (rectangle frame)
    base = np.arctan2(-pv, mu)
    m2, mx = _corner(u_lo - pu, -v_hi - pv, base, 0.0, 0.0)
    m2, mx = _corner(u_lo - pu, v_hi - pv, base, m2, mx)
    m2, mx = _corner(u_hi - pu, -v_hi - pv, base, m2, mx)
    m2, mx = _corner(u_hi - pu, v_hi - pv, base, m2, mx)
    r_hi = np.sqrt(m2) * (1 + 1e-12) + 1e-9
    if dx == 0.0 and dy == 0.0:  # ref inside the rectangle: every bearing
        return 0.0, r_hi, base + phic, np.pi
    return max(np.hypot(dx, dy) * (1 - 1e-12) - 1e-9, 0.0), r_hi, base + phic, mx * (1 + 1e-12) + 1e-12


@njit(cache=True, nogil=True)
def _recentred_one(rl, rh, plo, phi_, rx, ry):
    phic, c, s, u_lo, u_hi, v_hi = _sector_rect(rl, rh, plo, phi_)
    return _seen_from(phic, c, s, u_lo, u_hi, v_hi, rx, ry)


@njit(cache=True, nogil=True)
def recentred(rho_lo, rho_hi, phi_lo, phi_hi, ref_x, ref_y):
    """Polar boxes about the points ``ref`` enclosing the annular sectors [ρ] × [φ] (about the origin): the
    compiled body of :func:`.hough.recentred_boxes` (the same operations per box as its numpy reference, the
    same widening for rounding). Returns (ρ_lo, ρ_hi, bearing centre, bearing half-width), each (N,)."""
    n = rho_lo.shape[0]
    r_lo = np.empty(n)
    r_hi = np.empty(n)
    bearing = np.empty(n)
    half = np.empty(n)
    for i in range(n):
        r_lo[i], r_hi[i], bearing[i], half[i] = _recentred_one(rho_lo[i], rho_hi[i], phi_lo[i], phi_hi[i],
                                                               ref_x[i], ref_y[i])
    return r_lo, r_hi, bearing, half


@njit(cache=True, nogil=True, parallel=True)
def recentred_parallel(rho_lo, rho_hi, phi_lo, phi_hi, ref_x, ref_y):
    """:func:`recentred` over numba's threads (the result is the same)."""
    n = rho_lo.shape[0]
    r_lo = np.empty(n)
    r_hi = np.empty(n)
    bearing = np.empty(n)
    half = np.empty(n)
    for i in prange(n):
        r_lo[i], r_hi[i], bearing[i], half[i] = _recentred_one(rho_lo[i], rho_hi[i], phi_lo[i], phi_hi[i],
                                                               ref_x[i], ref_y[i])
    return r_lo, r_hi, bearing, half


@njit(cache=True, nogil=True)
def _recentred_range(rho_lo, rho_hi, phi_lo, phi_hi, flat, ref_x, ref_y, i0, i1, r_lo, r_hi, bearing, half):
    """Entries i0 … i1 − 1 of :func:`recentred_flat`, each box's :func:`_sector_rect` computed at its first
    entry in the range and reused for the others (its own cache: one per thread)."""
    nb = rho_lo.shape[0]
    rect = np.empty((6, nb))
    done = np.zeros(nb, dtype=np.bool_)
    for i in range(i0, i1):
        b = flat[i]
        if not done[b]:
            rect[0, b], rect[1, b], rect[2, b], rect[3, b], rect[4, b], rect[5, b] = _sector_rect(
                rho_lo[b], rho_hi[b], phi_lo[b], phi_hi[b])
            done[b] = True
        r_lo[i], r_hi[i], bearing[i], half[i] = _seen_from(rect[0, b], rect[1, b], rect[2, b], rect[3, b],
                                                           rect[4, b], rect[5, b], ref_x[i], ref_y[i])


@njit(cache=True, nogil=True)
def recentred_flat(rho_lo, rho_hi, phi_lo, phi_hi, flat, ref_x, ref_y):
    """:func:`recentred` of the boxes ``flat`` (indices into the frame's box arrays, a box may repeat) about
    ``ref`` (one point per entry of ``flat``): the same values, the box-only part computed once per box."""
    n = flat.shape[0]
    r_lo = np.empty(n)
    r_hi = np.empty(n)
    bearing = np.empty(n)
    half = np.empty(n)
    _recentred_range(rho_lo, rho_hi, phi_lo, phi_hi, flat, ref_x, ref_y, 0, n, r_lo, r_hi, bearing, half)
    return r_lo, r_hi, bearing, half


@njit(cache=True, nogil=True, parallel=True)
def recentred_flat_parallel(rho_lo, rho_hi, phi_lo, phi_hi, flat, ref_x, ref_y, n_threads):
    """:func:`recentred_flat` over ``n_threads`` threads in one parallel region (contiguous ranges of
    entries, each with its own per-box cache; the result is the same)."""
    n = flat.shape[0]
    r_lo = np.empty(n)
    r_hi = np.empty(n)
    bearing = np.empty(n)
    half = np.empty(n)
    chunk = (n + n_threads - 1) // n_threads
    for t in prange(n_threads):
        _recentred_range(rho_lo, rho_hi, phi_lo, phi_hi, flat, ref_x, ref_y, t * chunk, min(n, (t + 1) * chunk),
                         r_lo, r_hi, bearing, half)
    return r_lo, r_hi, bearing, half


# --- the see-through test (localizer.behind_shares)


@njit(cache=True, nogil=True)
def _wrap_pi(a):
    """``geometry.angles.wrap_pi`` of one float, bit for bit: ``%`` is CPython's float remainder (fmod, then the
    divisor's sign), which is numpy's ``np.mod``."""
    w = (a + np.pi) % (2.0 * np.pi) - np.pi
    return w + 2.0 * np.pi if w <= -np.pi else w


@njit(cache=True, nogil=True)
def _held_box(ph, i, pc, lo, hi, k0, held, at, bin_rad):
    r = _wrap_pi(ph[i] - pc)
    if r < lo or r > hi:
        return False
    return held[at + int(np.floor(r / bin_rad)) - k0]


@njit(cache=True, nogil=True)
def held_bin_boxes(ph, order, pcs, lo, hi, ia, ib, mode, k0, held, held_at, bin_rad):
    """The boxes of each line's held azimuth bins (localizer.behind_shares): line j's candidates — every box
    (``mode`` 0, in index order), ``order[ia:ib]`` (1) or ``order[ia:]`` then ``order[:ib]`` (2) — whose
    azimuth relative to the line's ``pcs[j]``, wrapped to (−π, π], lies in [lo, hi] and in a held 0.2° bin
    (``held[held_at[j] + floor(r / bin_rad) − k0[j]]``). Returns (boxes, bounds): line j's boxes are
    boxes[bounds[j]:bounds[j + 1]], in candidate order."""
    n_l = pcs.shape[0]
    nb = ph.shape[0]
    total = 0
    for j in range(n_l):
        if mode[j] == 0:
            total += nb
        elif mode[j] == 1:
            total += max(0, ib[j] - ia[j])
        else:
            total += nb - ia[j] + ib[j]
    out = np.empty(total, dtype=np.int64)
    bounds = np.zeros(n_l + 1, dtype=np.int64)
    m = 0
    for j in range(n_l):
        pc, a, b, k, at = pcs[j], lo[j], hi[j], k0[j], held_at[j]
        if mode[j] == 0:
            for i in range(nb):
                if _held_box(ph, i, pc, a, b, k, held, at, bin_rad):
                    out[m] = i
                    m += 1
        else:
            end = ib[j] if mode[j] == 1 else nb
            for t in range(ia[j], end):
                if _held_box(ph, order[t], pc, a, b, k, held, at, bin_rad):
                    out[m] = order[t]
                    m += 1
            if mode[j] == 2:
                for t in range(ib[j]):
                    if _held_box(ph, order[t], pc, a, b, k, held, at, bin_rad):
                        out[m] = order[t]
                        m += 1
        bounds[j + 1] = m
    return out[:m], bounds


@njit(cache=True, nogil=True)
def cluster_means(centre, flat, starts):
    """(C, 2) the mean of each cluster's box centres (``centre[flat[starts[c]:starts[c + 1]]]``, each cluster
    non-empty) as numpy's ``.mean(axis=0)`` of the gathered (n, 2) array computes it: each column summed in
    order from the first row (numpy sums along the slow axis row by row, not pairwise), then divided by n."""
    n = starts.shape[0] - 1
    out = np.empty((n, 2))
    for k in range(n):
        s0, s1 = starts[k], starts[k + 1]
        x = centre[flat[s0], 0]
        y = centre[flat[s0], 1]
        for i in range(s0 + 1, s1):
            x += centre[flat[i], 0]
            y += centre[flat[i], 1]
        out[k, 0] = x / (s1 - s0)
        out[k, 1] = y / (s1 - s0)
    return out


@njit(cache=True, nogil=True)
def _median(x):
    """Median of ``x`` as numpy computes it (the mean of the two middle values for an even count)."""
    s = np.sort(x)
    n = s.shape[0]
    h = n // 2
    return s[h] if n % 2 else 0.5 * (s[h - 1] + s[h])


@njit(cache=True, nogil=True)
def corner_returns_many(cx, cy, flat, starts, alphas, peak_fraction, trim_end, min_boxes, sigmas, min_m):
    """The end boxes of every line that are returns of another wall at its ends (``localizer.corner_returns``
    documents the rule): line i's peak-support boxes are ``flat[starts[i]:starts[i + 1]]`` (centres cx, cy), its
    normal direction ``alphas[i]``. Returns (bad, fired): the flat mask of the boxes to remove and, per line,
    whether there are more than the peak rule tolerates (only then are its boxes marked)."""
    n_lines = starts.shape[0] - 1
    bad = np.zeros(flat.shape[0], dtype=np.bool_)
    fired = np.zeros(n_lines, dtype=np.bool_)
    for i in range(n_lines):
        s0, s1 = starts[i], starts[i + 1]
        n = s1 - s0
        if n < min_boxes:
            continue
        ux, uy = -np.sin(alphas[i]), np.cos(alphas[i])
        s = np.empty(n)
        for j in range(n):
            s[j] = cx[flat[s0 + j]] * ux + cy[flat[s0 + j]] * uy
        ss = np.sort(s)
        lo, hi = _quantile(ss, trim_end), _quantile(ss, 1.0 - trim_end)
        mid = (s > lo) & (s < hi)
        m, mx, my = 0, 0.0, 0.0
        for j in range(n):
            if mid[j]:
                m += 1
                mx += cx[flat[s0 + j]]
                my += cy[flat[s0 + j]]
        if m < min_boxes // 2:
            continue
        mx /= m
        my /= m
        a, b, c = 0.0, 0.0, 0.0  # the scatter matrix of the middle's centred boxes
        for j in range(n):
            if mid[j]:
                dx, dy = cx[flat[s0 + j]] - mx, cy[flat[s0 + j]] - my
                a += dx * dx
                b += dx * dy
                c += dy * dy
        # the unit normal of the total-least-squares line: the eigenvector of the smaller eigenvalue
        lam = 0.5 * (a + c) - np.hypot(0.5 * (a - c), b)
        wx, wy = b, lam - a
        vx, vy = lam - c, b
        if wx * wx + wy * wy < vx * vx + vy * vy:
            wx, wy = vx, vy
        nw = np.hypot(wx, wy)
        nx, ny = (wx / nw, wy / nw) if nw > 0.0 else (1.0, 0.0)
        res = np.empty(n)
        for j in range(n):
            res[j] = (cx[flat[s0 + j]] - mx) * nx + (cy[flat[s0 + j]] - my) * ny
        mid_res = res[mid]
        spread = 1.4826 * _median(np.abs(mid_res - _median(mid_res)))
        off = ~mid & (np.abs(res) > max(sigmas * spread, min_m))
        if np.count_nonzero(off) > (1.0 - peak_fraction) * n:
            fired[i] = True
            bad[s0:s1] = off
    return bad, fired
