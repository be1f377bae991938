"""Compiled kernels of the interval Hough transform (numba).

The accumulator is a scatter-add over (box, angle cell) pairs: each pair adds one vote to a run of distance
cells. In numpy that takes some thirty passes over (B, A) temporaries per cluster; these kernels do it in one
pass each, with the same IEEE-754 double arithmetic (no fastmath), so the enclosure argument of
:mod:`.hough` holds unchanged: the distance interval of a box in a cell is ``[ρ]·(cos x₀ ± (w|sin x₀| +
w²/2))`` widened by 1e-9 m for the rounding of these few operations, then quantised outward.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def vote_ranges(rho_lo, rho_hi, phic, w, ac, d0, dd, n_d):
    """Distance-cell range [k_lo, k_hi] of every box (B) in every angle cell (A, centres ``ac``), and
    whether it meets the window at all. Returns (k_lo, k_hi, valid), each (B, A)."""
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
        wb = w[b]
        rl = rho_lo[b]
        rh = rho_hi[b]
        for j in range(na):
            cx = ca[j] * cb + sa[j] * sb
            sx = sa[j] * cb - ca[j] * sb
            bound = wb * abs(sx) + 0.5 * wb * wb + 1e-14
            clo = cx - bound
            chi = cx + bound
            lo = clo * rl if clo >= 0.0 else clo * rh
            hi = chi * rh if chi >= 0.0 else chi * rl
            lo -= 1e-9
            hi += 1e-9
            a = int(np.floor((lo - d0) / dd))
            c = int(np.floor((hi - d0) / dd))
            ok = c >= 0 and a < n_d
            if a < 0:
                a = 0
            if c > n_d - 1:
                c = n_d - 1
            k_lo[b, j] = a
            k_hi[b, j] = c
            valid[b, j] = ok
    return k_lo, k_hi, valid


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
def supporters(k_lo, k_hi, valid, row_kmin, row_kmax, pool):
    """Boxes of ``pool`` that voted for a kept cell: in some row j with a kept cell, the box's range meets
    [row_kmin[j], row_kmax[j]]."""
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
def fine_peak(k_lo, k_hi, valid, mask, n_d, fraction, shift):
    """The peak of the fine accumulator of the masked boxes and its kept cells (≥ fraction·v), exactly as a
    full fine accumulator would give them, without building one:

    1. a coarse accumulator (cells of 2**shift fine cells) — a coarse cell's count bounds every fine cell
       inside it from above;
    2. a fine pass over the coarse maximum's column and its neighbours gives v₀ ≤ v;
    3. a fine cell ≥ fraction·v ≥ fraction·v₀ can only lie in a coarse column with a cell ≥ fraction·v₀: the
       fine pass over the hull of those columns holds the true maximum and every kept cell.

    Returns (v, total votes, row_kmin, row_kmax, row_lo, row_hi, k_min, k_max) like :func:`peak`.
    """
    nb, na = k_lo.shape
    n_c = ((n_d - 1) >> shift) + 1
    coarse = np.zeros((na, n_c + 1), dtype=np.int32)
    total = 0
    for b in range(nb):
        if not mask[b]:
            continue
        for j in range(na):
            if valid[b, j]:
                a = k_lo[b, j]
                c = k_hi[b, j]
                total += c - a + 1
                coarse[j, a >> shift] += 1
                coarse[j, (c >> shift) + 1] -= 1
    vc, kc = 0, 0
    for j in range(na):
        run = 0
        for k in range(n_c):
            run += coarse[j, k]
            coarse[j, k] = run
            if run > vc:
                vc, kc = run, k
    big = 1 << 40
    row_kmin = np.full(na, big, dtype=np.int64)
    row_kmax = np.full(na, -1, dtype=np.int64)
    if vc == 0:
        return 0, total, row_kmin, row_kmax, na, -1, big, -1
    # 2. fine pass around the coarse maximum
    f0 = max(0, (kc - 1) << shift)
    f1 = min(n_d, (kc + 2) << shift)
    acc0 = _fine(k_lo, k_hi, valid, mask, f0, f1)
    v0 = 0
    for j in range(na):
        for k in range(f1 - f0):
            if acc0[j, k] > v0:
                v0 = acc0[j, k]
    # 3. columns that may hold kept cells
    level0 = fraction * v0
    clo, chi = -1, -1
    for j in range(na):
        for k in range(n_c):
            if coarse[j, k] >= level0:
                if clo < 0 or k < clo:
                    clo = k
                if k > chi:
                    chi = k
    g0 = clo << shift
    g1 = min(n_d, (chi + 1) << shift)
    acc = _fine(k_lo, k_hi, valid, mask, g0, g1)
    v = 0
    for j in range(na):
        for k in range(g1 - g0):
            if acc[j, k] > v:
                v = acc[j, k]
    level = fraction * v
    row_lo, row_hi, k_min, k_max = na, -1, big, -1
    for j in range(na):
        for k in range(g1 - g0):
            if acc[j, k] >= level and v > 0:
                kk = k + g0
                if kk < row_kmin[j]:
                    row_kmin[j] = kk
                if kk > row_kmax[j]:
                    row_kmax[j] = kk
        if row_kmax[j] >= 0:
            if j < row_lo:
                row_lo = j
            if j > row_hi:
                row_hi = j
            if row_kmin[j] < k_min:
                k_min = row_kmin[j]
            if row_kmax[j] > k_max:
                k_max = row_kmax[j]
    return v, total, row_kmin, row_kmax, row_lo, row_hi, k_min, k_max


@njit(cache=True, nogil=True)
def _fine(k_lo, k_hi, valid, mask, f0, f1):
    """Fine accumulator of the masked boxes over distance cells f0 … f1 − 1."""
    nb, na = k_lo.shape
    n = f1 - f0
    diff = np.zeros((na, n + 1), dtype=np.int32)
    for b in range(nb):
        if not mask[b]:
            continue
        for j in range(na):
            if valid[b, j]:
                a = k_lo[b, j]
                c = k_hi[b, j]
                if c < f0 or a >= f1:
                    continue
                a = max(a, f0) - f0
                c = min(c, f1 - 1) - f0
                diff[j, a] += 1
                diff[j, c + 1] -= 1
    acc = np.empty((na, n), dtype=np.int32)
    for j in range(na):
        run = 0
        for k in range(n):
            run += diff[j, k]
            acc[j, k] = run
    return acc


@njit(cache=True, nogil=True)
def coarse_max(k_lo, k_hi, valid, mask, n_d, shift):
    """The largest count of the coarse accumulator (cells of 2**shift fine cells) of the masked boxes: an
    upper bound of the fine accumulator's peak, for deciding cheaply that no line is left."""
    nb, na = k_lo.shape
    n_c = ((n_d - 1) >> shift) + 1
    coarse = np.zeros((na, n_c + 1), dtype=np.int32)
    for b in range(nb):
        if not mask[b]:
            continue
        for j in range(na):
            if valid[b, j]:
                coarse[j, k_lo[b, j] >> shift] += 1
                coarse[j, (k_hi[b, j] >> shift) + 1] -= 1
    vc = 0
    for j in range(na):
        run = 0
        for k in range(n_c):
            run += coarse[j, k]
            if run > vc:
                vc = run
    return vc
