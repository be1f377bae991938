"""The compiled Hough kernels: the two-level peak search equals the dense accumulator, and the votes enclose
the exact distance of every point of a box in every angle cell."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hybridloc_cli.methods.hybrid import _kernels


def _random_votes(rng, nb=300, na=20, n_d=700):
    k_lo = rng.integers(0, n_d, (nb, na)).astype(np.int32)
    width = rng.integers(0, 40, (nb, na)).astype(np.int32)
    # a "wall": many boxes voting around one cell
    wall = rng.random(nb) < 0.4
    k_lo[wall] = (350 + rng.integers(-3, 4, (wall.sum(), na))).astype(np.int32)
    k_hi = np.minimum(k_lo + width, n_d - 1).astype(np.int32)
    valid = rng.random((nb, na)) < 0.95
    return k_lo, k_hi, valid, n_d


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 10_000), st.floats(0.5, 1.0))
def test_two_level_peak_equals_the_dense_accumulator(seed, fraction):
    rng = np.random.default_rng(seed)
    k_lo, k_hi, valid, n_d = _random_votes(rng)
    mask = rng.random(len(k_lo)) < 0.8
    acc, total = _kernels.accumulate(k_lo, k_hi, valid, mask, n_d)
    dense = _kernels.peak(acc, fraction, 0)
    fast = _kernels.fine_peak(k_lo, k_hi, valid, mask, n_d, fraction, 4)
    assert fast[0] == dense[0] and fast[1] == total
    for a, b in zip(fast[2:], dense[1:], strict=True):
        assert np.array_equal(np.asarray(a), np.asarray(b))
    # the dense accumulator itself against brute force
    brute = np.zeros_like(acc)
    for b in np.flatnonzero(mask):
        for j in range(acc.shape[0]):
            if valid[b, j]:
                brute[j, k_lo[b, j] : k_hi[b, j] + 1] += 1
    assert np.array_equal(acc, brute)


@pytest.mark.parametrize("seed", range(5))
def test_votes_enclose_the_exact_distances(seed):
    rng = np.random.default_rng(seed)
    nb, da, dd = 200, np.deg2rad(0.5), 0.01
    rho_c = rng.uniform(3, 60, nb)
    phi_c = rng.uniform(-np.pi, np.pi, nb)
    drho, dphi = 0.05, np.deg2rad(0.1)
    a0 = rng.uniform(-np.pi, np.pi)
    ac = a0 + da * (np.arange(30) + 0.5)
    d0, n_d = -80.0, 16000
    w = 0.5 * da + dphi
    k_lo, k_hi, valid = _kernels.vote_ranges(rho_c - drho, rho_c + drho, phi_c, np.full(nb, w), ac, d0, dd, n_d)
    # sample points of each box and angles of each cell: their exact distance lies in the voted cells
    for _ in range(20):
        r = rho_c + rng.uniform(-drho, drho, nb)
        p = phi_c + rng.uniform(-dphi, dphi, nb)
        a = ac[None, :] + rng.uniform(-0.5 * da, 0.5 * da, (nb, len(ac)))
        d = r[:, None] * np.cos(a - p[:, None])
        k = np.floor((d - d0) / dd)
        assert np.all(~valid | ((k_lo <= k) & (k <= k_hi)))
