"""The compiled Hough kernels: the branch-and-bound peak search equals the dense accumulator, and the votes
enclose the exact distance of every point of a box in every angle cell."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hybridloc_cli.methods.hybrid import _kernels


def _scene(rng, wall_fraction, nb=400, na=23):
    """Boxes of a random scene in polar form — a wall (a line seen at ranges 3–60 m) among clutter — and a
    window of angle and distance cells around the wall's line."""
    da, dd = np.deg2rad(rng.choice([0.5, 1.0])), rng.choice([0.01, 0.05])
    alpha, dist = rng.uniform(-np.pi, np.pi), rng.uniform(3.0, 30.0)
    n_wall = int(wall_fraction * nb)
    t = rng.uniform(-25.0, 25.0, n_wall)
    wall = np.stack([dist * np.cos(alpha) - t * np.sin(alpha), dist * np.sin(alpha) + t * np.cos(alpha)], axis=1)
    clutter = rng.uniform(-40.0, 40.0, (nb - n_wall, 2))
    p = np.concatenate([wall, clutter]) + rng.normal(0.0, 0.02, (nb, 2))
    rho_c, phi_c = np.hypot(p[:, 0], p[:, 1]), np.arctan2(p[:, 1], p[:, 0])
    drho, dphi = rng.uniform(0.01, 0.08, nb), np.deg2rad(rng.uniform(0.0, 0.3, nb))
    ac = alpha + rng.uniform(-0.2, 0.2) + da * (np.arange(na) - na / 2 + 0.5)
    n_d = int(rng.integers(200, 2500))
    d0 = dist - 0.5 * n_d * dd + rng.uniform(-1.0, 1.0)
    w = 0.5 * da + dphi
    return (rho_c - drho, rho_c + drho, phi_c, w, ac, d0, dd, n_d)


@settings(max_examples=150, deadline=None)
@given(st.integers(0, 10_000), st.floats(0.5, 1.0), st.sampled_from([1, 3, 4, 7]), st.sampled_from([1, 3, 4]),
       st.sampled_from([0.0, 0.05, 0.4]))
def test_branch_and_bound_peak_equals_the_dense_accumulator(seed, fraction, group, shift, wall):
    """Strong walls, weak ones and none (then the branch-and-bound refines many coarse cells)."""
    rng = np.random.default_rng(seed)
    rho_lo, rho_hi, phic, w, ac, d0, dd, n_d = _scene(rng, wall)
    k_lo, k_hi, valid = _kernels.vote_ranges(rho_lo, rho_hi, phic, w, ac, d0, dd, n_d)
    cb, sb, ca, sa, g_lo, g_hi, g_ok, total_hi = _kernels.group_ranges(rho_lo, rho_hi, phic, w, ac, d0, dd, n_d,
                                                                        group)
    geo = (rho_lo, rho_hi, cb, sb, w, ca, sa, d0, dd, n_d)
    # the group ranges contain every cell's range: the coarse counts bound the fine ones
    for g in range(g_lo.shape[1]):
        for j in range(g * group, min(len(ac), (g + 1) * group)):
            v = valid[:, j]
            assert np.all(g_ok[v, g]) and np.all(g_lo[v, g] <= k_lo[v, j]) and np.all(g_hi[v, g] >= k_hi[v, j])
    mask = rng.random(len(rho_lo)) < 0.8
    _, total = _kernels.accumulate(k_lo, k_hi, valid, np.ones(len(mask), dtype=bool), n_d)
    assert _kernels.total_votes(*geo) == total <= total_hi
    acc, _ = _kernels.accumulate(k_lo, k_hi, valid, mask, n_d)
    dense = _kernels.peak(acc, fraction, 0)
    bound, *fast = _kernels.fine_peak(*geo, g_lo, g_hi, g_ok, mask, fraction, shift, group)
    assert bound >= dense[0]  # the coarse maximum bounds the fine peak
    assert fast[0] == dense[0]
    for a, b in zip(fast[1:], dense[1:], strict=True):
        assert np.array_equal(np.asarray(a), np.asarray(b))
    # a stop level above the peak stops the search (v = -1), one at or below it does not change the result
    for stop in (float(bound) + 0.5, dense[0] + 0.5, float(dense[0]), 0.7 * dense[0]):
        got = _kernels.fine_peak(*geo, g_lo, g_hi, g_ok, mask, fraction, shift, group, stop)
        assert got[0] == bound
        if stop > dense[0]:
            assert got[1] == -1
        else:
            assert got[1] == dense[0]
            for a, b in zip(got[2:], dense[1:], strict=True):
                assert np.array_equal(np.asarray(a), np.asarray(b))
    # the supporters: computed on the fly = from the dense ranges = brute force over the kept cells' row hulls
    sup = _kernels.supporters(*geo, fast[1], fast[2], mask, fast[3], fast[4])
    assert np.array_equal(sup, _kernels.supporters_dense(k_lo, k_hi, valid, fast[1], fast[2], mask))
    kept = acc >= fraction * dense[0] if dense[0] > 0 else np.zeros_like(acc, dtype=bool)
    want = np.zeros(len(k_lo), dtype=bool)
    for j in np.flatnonzero(kept.any(axis=1)):
        ks = np.flatnonzero(kept[j])
        want |= mask & valid[:, j] & (k_lo[:, j] <= ks.max()) & (k_hi[:, j] >= ks.min())
    assert np.array_equal(sup, want)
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


def test_line_thickness_helpers_match_numpy():
    rng = np.random.default_rng(3)
    for n in (2, 3, 17, 400):
        x = rng.normal(size=n)
        srt = np.sort(x)
        got = [_kernels._quantile(srt, q) for q in (0.05, 0.95)]
        assert np.allclose(got, np.quantile(x, [0.05, 0.95]), rtol=0, atol=1e-12)
        rot = np.array([[0.6, 0.8], [-0.8, 0.6]])
        p = (rng.normal(size=(n, 2)) * [5.0, 0.1]) @ rot + [30.0, -7.0]
        _, _, vt = np.linalg.svd(p - p.mean(axis=0), full_matrices=False)
        want = (p - p.mean(axis=0)) @ vt[1]
        assert np.allclose(np.abs(_kernels._across(p[:, 0].copy(), p[:, 1].copy())), np.abs(want), atol=1e-9)


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**31 - 1), st.sampled_from([1, 2]))
def test_compiled_recentring_equals_its_numpy_reference(seed, threads):
    """``hough.recentred_boxes`` (compiled, serial or over threads) gives what its numpy reference
    ``recentred_boxes_numpy`` gives — the enclosure argument and its property test are written for that one —
    on boxes at 1–80 m, of any width, about reference points anywhere (some inside their box): to a few ulps,
    since numpy's cos / sin / arctan2 are CPU-dispatched SIMD code and the kernel's are LLVM's libm calls (they
    differ by an ulp on some CPUs: 197 of 6000 values by ≤ 8.9e-16 on an AMD EPYC), while both widen every
    bound by ≥ 1e-12 relative — a thousand times more."""
    from hybridloc_cli.geometry.interval import Interval
    from hybridloc_cli.methods.hybrid.hough import recentred_boxes, recentred_boxes_numpy

    rng = np.random.default_rng(seed)
    n = 6000
    rc, pc = rng.uniform(1.0, 80.0, n), rng.uniform(-np.pi, np.pi, n)
    dr, dp = rng.uniform(0.0, 0.3, n), rng.uniform(0.0, np.deg2rad(rng.choice([0.2, 5.0, 120.0])), n)
    ref = rng.uniform(-60.0, 60.0, (n, 2))
    ref[:50] = np.stack([rc[:50] * np.cos(pc[:50]), rc[:50] * np.sin(pc[:50])], axis=1)  # inside the sector
    rho, phi = Interval(rc - dr, rc + dr), Interval(pc - dp, pc + dp)
    got = recentred_boxes(rho, phi, ref, threads)
    want = recentred_boxes_numpy(rho, phi, ref)
    for g, w in zip(got, want, strict=True):
        np.testing.assert_allclose(g, w, rtol=1e-14, atol=1e-14)


@settings(max_examples=15, deadline=None)
@given(st.integers(0, 2**31 - 1), st.sampled_from([1, 2]))
def test_recentring_by_index_equals_recentring_of_the_gathered_boxes(seed, threads):
    """``hough.recentred_boxes_flat`` (what the iHT calls: the frame's boxes, the clusters' box indices, which
    repeat across clusters, and one reference point per entry) gives bit for bit what ``recentred_boxes`` gives
    on the gathered boxes: only the box-only part is computed once per box instead of once per entry."""
    from hybridloc_cli.geometry.interval import Interval
    from hybridloc_cli.methods.hybrid.hough import recentred_boxes, recentred_boxes_flat

    rng = np.random.default_rng(seed)
    n = 3000
    rc, pc = rng.uniform(1.0, 80.0, n), rng.uniform(-np.pi, np.pi, n)
    dr, dp = rng.uniform(0.0, 0.3, n), rng.uniform(0.0, np.deg2rad(rng.choice([0.2, 5.0, 120.0])), n)
    rho, phi = Interval(rc - dr, rc + dr), Interval(pc - dp, pc + dp)
    flat = rng.integers(0, n, 9000)
    ref = rng.uniform(-60.0, 60.0, (len(flat), 2))
    ref[:50] = np.stack([rc[flat[:50]] * np.cos(pc[flat[:50]]), rc[flat[:50]] * np.sin(pc[flat[:50]])], axis=1)
    got = recentred_boxes_flat(rho, phi, flat, ref, threads)
    want = recentred_boxes(rho[flat], phi[flat], ref, threads)
    for g, w in zip(got, want, strict=True):
        np.testing.assert_array_equal(g, w)


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**31 - 1), st.sampled_from([1, 2]), st.sampled_from([0.9, 0.98, 1.0]))
def test_refinement_peaks_equal_the_one_line_extraction(seed, threads, fraction):
    """``_kernels.peak_many`` (the refinement's kernel) gives the cells ``extract_many`` gives with the
    refinement's arguments (significance 0, one line, no splits) — and a hypothesis exactly where it gives one —
    on clusters of walls and clutter of every size (empty, one box, a few, hundreds), sharing boxes."""
    rng = np.random.default_rng(seed)
    rho_lo, rho_hi, phic, w, ac, d0, dd, n_d = _scene(rng, rng.choice([0.0, 0.05, 0.4, 0.9]), nb=600)
    da = float(ac[1] - ac[0])
    c = int(rng.integers(1, 12))
    sizes = rng.choice([0, 1, 2, 3, 20, 300], c)
    members = np.concatenate([np.sort(rng.choice(len(rho_lo), s, replace=False)) for s in sizes]).astype(np.int64)
    starts = np.r_[0, np.cumsum(sizes)].astype(np.int64)
    a0s = ac[0] - 0.5 * da + rng.uniform(-0.05, 0.05, c)
    n_as = rng.integers(1, len(ac) + 1, c).astype(np.int64)
    d0s = d0 + rng.uniform(-0.5, 0.5, c)
    n_ds = rng.integers(1, n_d + 1, c).astype(np.int64)
    order = np.argsort(-sizes, kind="stable")
    cx, cy = rng.normal(size=len(rho_lo)), rng.normal(size=len(rho_lo))
    ones = np.ones(c)
    geo = (rho_lo, rho_hi, phic, w)
    _, hyps, hs, n_hyp, _ = _kernels.extract_many_serial(*geo, cx, cy, members, starts, a0s, n_as, d0s, n_ds, da, dd,
                                                         order, 1, fraction, 0.0, ones, 1.0, 1, np.inf,
                                                         np.array([np.inf, np.inf, 0.0]), 3, 2)
    kernel = _kernels.peak_many if threads > 1 else _kernels.peak_many_serial
    got_h, got = kernel(*geo, members, starts, a0s, n_as, d0s, n_ds, da, dd, order, threads, fraction, ones, 3, 2)
    assert np.array_equal(got, n_hyp > 0)
    assert np.array_equal(got_h[got], hyps[hs[:-1]][got])


def test_cluster_means_equal_numpy_bit_for_bit():
    """``_kernels.cluster_means`` (the iHT's reference points) gives bit for bit numpy's ``.mean(axis=0)`` of
    each cluster's gathered centres, for clusters of 1 to 3000 boxes (numpy sums the slow axis in order)."""
    rng = np.random.default_rng(5)
    centre = rng.normal(size=(20000, 2)) * rng.uniform(1.0, 80.0, (20000, 1)) + [30.0, -12.0]
    for _ in range(40):
        sizes = rng.integers(1, 3000, int(rng.integers(1, 12)))
        members = [np.sort(rng.choice(len(centre), s, replace=False)) for s in sizes]
        want = np.array([centre[m].mean(axis=0) for m in members])
        got = _kernels.cluster_means(centre, np.concatenate(members), np.r_[0, np.cumsum(sizes)])
        assert np.array_equal(got.view(np.int64), want.view(np.int64))


def _wall_points(rng, lengths, step, noise):
    """Centres of boxes on parallel walls along a random direction, each offset by ``step`` across it from the
    one before and continuing where it ends; the normal angle of their total-least-squares line; the counts."""
    phi = rng.uniform(-np.pi, np.pi)
    u, n = np.array([np.cos(phi), np.sin(phi)]), np.array([-np.sin(phi), np.cos(phi)])
    s, off, sizes = [], [], []
    start = 0.0
    for k, length in enumerate(lengths):
        t = np.sort(rng.uniform(start, start + length, int(25 * length)))
        s.append(t)
        sizes.append(len(t))
        off.append(np.full(t.shape, k * step) + rng.uniform(-noise, noise, t.shape))
        start += length
    s, off = np.concatenate(s), np.concatenate(off)
    p = rng.uniform(-20, 20, 2) + s[:, None] * u + off[:, None] * n
    c = p - p.mean(axis=0)
    _, _, vt = np.linalg.svd(c, full_matrices=False)
    am = np.arctan2(vt[1, 1], vt[1, 0])
    return p, am, sizes


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_the_step_test_splits_a_thin_jog_at_the_step_and_never_one_wall(seed):
    """``_kernels._step_split`` (jogs the thickness test misses): two parallel walls 3–10 m long offset by
    0.2–0.35 m, boxes ± 3 cm about them, are split exactly where the first ends; one wall with boxes ± 5 cm
    about it is never split."""
    rng = np.random.default_rng(seed)
    lengths = rng.uniform(3.0, 10.0, 2)
    p, am, sizes = _wall_points(rng, lengths, rng.uniform(0.2, 0.35), 0.03)
    order = np.argsort(-p[:, 0] * np.sin(am) + p[:, 1] * np.cos(am))
    k = _kernels._step_split(p[:, 0], p[:, 1], am, order, _kernels._MIN_BEND_SIDE, 0.15, 0.3)
    assert k > 0 and set(order[:k]) in (set(range(sizes[0])), set(range(sizes[0], len(p)))), f"seed {seed}"
    p, am, _ = _wall_points(rng, [rng.uniform(6.0, 20.0)], 0.0, 0.05)
    order = np.argsort(-p[:, 0] * np.sin(am) + p[:, 1] * np.cos(am))
    assert _kernels._step_split(p[:, 0], p[:, 1], am, order, _kernels._MIN_BEND_SIDE, 0.15, 0.3) == -1



@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_the_gap_split_runs_of_a_jog_are_told_from_one_wall_seen_through_an_occlusion(seed):
    """``_kernels._parallel_runs`` (a jog whose walls a gap separates, so the runs are split at the gap and the
    step test never sees them together): two parallel walls 2–6 m long offset by 0.2–0.35 m with 3–8 m between
    them along the line, boxes ± 3 cm about them, are parallel offset runs; one wall with the same gap and
    boxes ± 5 cm about it is not."""
    rng = np.random.default_rng(seed)
    for step, noise, want in ((rng.uniform(0.2, 0.35), 0.03, True), (0.0, 0.05, False)):
        p, am, sizes = _wall_points(rng, rng.uniform(2.0, 6.0, 2), step, noise)
        u = np.array([np.cos(am + np.pi / 2), np.sin(am + np.pi / 2)])
        gap = rng.uniform(3.0, 8.0)
        sign = np.sign(np.dot(p[sizes[0]:].mean(axis=0) - p[:sizes[0]].mean(axis=0), u))
        p[sizes[0]:] += sign * gap * u  # the second wall moved on along the line
        split = np.r_[np.zeros(sizes[0]), np.ones(sizes[1])].astype(np.int64)
        got = _kernels._parallel_runs(p[:, 0], p[:, 1], am, split, 2, _kernels._MIN_BEND_SIDE, 0.15, 0.3)
        assert got == want, f"seed {seed}, step {step:.2f}"


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_a_thick_jogs_sides_are_its_two_walls(seed):
    """``_kernels._jog_split`` on a jog thicker than the thickness test (two parallel walls 4–15 m long
    offset by 0.35–0.6 m, boxes ± 3 cm about them): the sides are the two walls. The sides of the tilted
    line through both (the split before session 33) mix them where the tilt carries a wall across it —
    box-world seed 86823913: a 0.46 m jog between a 6.4 m and a 13.75 m wall, whose side of 155 boxes was
    again a line through both walls, 1.7° off them."""
    rng = np.random.default_rng(seed)
    p, am, sizes = _wall_points(rng, rng.uniform(4.0, 15.0, 2), rng.uniform(0.35, 0.6), 0.03)
    order = np.argsort(-p[:, 0] * np.sin(am) + p[:, 1] * np.cos(am))
    split = np.zeros(len(p), dtype=np.int64)
    assert _kernels._jog_split(p[:, 0], p[:, 1], am, order, np.array([0.3, 0.15, 0.3]), split)
    walls = np.r_[np.zeros(sizes[0]), np.ones(sizes[1])].astype(np.int64)
    assert np.array_equal(split, walls) or np.array_equal(split, 1 - walls), f"seed {seed}"
