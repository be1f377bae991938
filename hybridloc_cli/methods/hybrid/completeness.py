"""Long walls in the scan are mapped (``hybrid-global``): a pose is impossible where the map has no facade for
a long straight wall the scan shows.

The interval pipeline asks, for each map facade, which line of the scan it is; a wide prior also needs the
reverse question. Assumption (docs/interval.md, ``hybrid_global.mapped_walls``): every straight run of at
least ``min_support`` returns in the scanned band spanning at least ``min_span_m`` is part of a building wall
of the published map (up to ``max_unexplained`` − 1 such runs may be something else: a passing truck, an
unmapped wall). Then for the true pose, the middle point m of every such run lies on a true wall, hence
within √2·pos_bound of a published facade segment, and the run's direction is that wall's within the angle
bound (compared modulo π, so the side the wall is seen from does not matter).

:func:`strong_lines` extracts the runs map-free (a Hough transform of the box centres in the sensor frame,
peeled one line at a time); :func:`unexplained` counts, per pose box (x, y, θ), the runs that no facade can
explain for any pose of the box (the run's middle point's world box from sound cos / sin bounds, the
facade segment dilated by √2·pos_bound + ``tol_m`` tested against it by Liang–Barsky clipping, the
directions compared as intervals). Each test is conservative: it may fail to refute, never refutes wrongly
under the assumption.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...features.boxes import Boxes2D
from ...types import Facades
from .free_space import COORD_SLACK, cos_sin_bounds


@dataclass(frozen=True)
class StrongLines:
    """(L,) long straight runs of returns in the sensor frame: ``angle`` (rad, the line's direction, mod π),
    ``mid`` (L, 2) the middle of the run (m), ``span`` (m), ``support`` (boxes)."""

    angle: np.ndarray
    mid: np.ndarray
    span: np.ndarray
    support: np.ndarray

    def __len__(self) -> int:
        return len(self.angle)


def strong_lines(boxes: Boxes2D, min_support: int, min_span_m: float, max_gap_m: float = 1.5,
                 width_m: float = 0.3, max_lines: int = 12) -> StrongLines:
    """Runs of ≥ ``min_support`` box centres within ``width_m`` of a line, consecutive ones ≤ ``max_gap_m``
    apart along it, spanning ≥ ``min_span_m``: a Hough transform (1° × ``width_m`` cells), the best cell's
    points refined by total least squares, its longest run taken, its points removed, repeated."""
    pts = np.asarray(boxes.centre, dtype=float)
    ang_cells = np.deg2rad(np.arange(0.0, 180.0, 1.0))
    n = np.stack([np.cos(ang_cells), np.sin(ang_cells)], axis=1)
    alive = np.ones(len(pts), dtype=bool)
    out_a, out_m, out_s, out_n = [], [], [], []
    if len(pts) < min_support:
        return StrongLines(np.array(out_a), np.array(out_m).reshape(-1, 2), np.array(out_s), np.array(out_n))
    # The cells are [j·w, (j+1)·w) on each direction's offset axis, whichever points are left: the votes are
    # counted once and a used-up peak's points take theirs back (the same histogram as a recount).
    d = pts @ n.T  # (N, 180)
    lo = np.floor(d.min() / width_m)
    k = np.floor(d / width_m) - lo
    nb = int(k.max()) + 1
    flat = (k + nb * np.arange(len(ang_cells))[None, :]).astype(np.int64)
    hist = np.bincount(flat.ravel(), minlength=nb * len(ang_cells))
    for _ in range(max_lines):
        if int(alive.sum()) < min_support:
            break
        best = int(np.argmax(hist))
        if hist[best] < 0.5 * min_support:
            break
        ai, di = divmod(best, nb)
        near = alive & (np.abs(d[:, ai] - (lo + di + 0.5) * width_m) <= width_m)
        idx = np.flatnonzero(near)
        q = pts[idx]
        c = q.mean(axis=0)
        _, _, vt = np.linalg.svd(q - c, full_matrices=False)
        u = vt[0]  # direction
        nn = np.array([-u[1], u[0]])
        on = np.abs((pts[idx] - c) @ nn) <= width_m
        idx = idx[on]
        t = (pts[idx] - c) @ u
        order = np.argsort(t)
        ts = t[order]
        breaks = np.flatnonzero(np.diff(ts) > max_gap_m)
        starts = np.r_[0, breaks + 1]
        ends = np.r_[breaks, len(ts) - 1]
        runs = ends - starts + 1
        alive[idx] = False  # the whole peak is used up, whether a run qualifies or not
        hist -= np.bincount(flat[idx].ravel(), minlength=len(hist))
        j = int(np.argmax(ts[ends] - ts[starts]))
        span = float(ts[ends[j]] - ts[starts[j]])
        if runs[j] >= min_support and span >= min_span_m:
            med = idx[order[starts[j] + runs[j] // 2]]  # the run's median return (a measured point)
            out_a.append(float(np.mod(np.arctan2(u[1], u[0]), np.pi)))
            out_m.append(pts[med])
            out_s.append(span)
            out_n.append(int(runs[j]))
    return StrongLines(np.array(out_a), np.array(out_m).reshape(-1, 2), np.array(out_s), np.array(out_n))


def _segment_hits_box(a: np.ndarray, b: np.ndarray, x0, y0, x1, y1) -> np.ndarray:
    """Whether segments a→b ((…, 2) each) meet the boxes [x0, x1] × [y0, y1] (Liang–Barsky; broadcasting)."""
    dx, dy = b[..., 0] - a[..., 0], b[..., 1] - a[..., 1]
    t0 = np.zeros(np.broadcast_shapes(dx.shape, np.shape(x0)))
    t1 = np.ones_like(t0)
    for p, q in ((-dx, a[..., 0] - x0), (dx, x1 - a[..., 0]), (-dy, a[..., 1] - y0), (dy, y1 - a[..., 1])):
        with np.errstate(divide="ignore", invalid="ignore"):
            r = q / p
        par = np.abs(p) < 1e-15
        t0 = np.where(~par & (p < 0), np.maximum(t0, r), t0)
        t1 = np.where(~par & (p > 0), np.minimum(t1, r), t1)
        t1 = np.where(par & (q < 0), -1.0, t1)  # parallel and outside
    return t0 <= t1


def _angle_meets(line_lo: np.ndarray, line_hi: np.ndarray, fac_angle: np.ndarray, tol: float) -> np.ndarray:
    """Whether the directions [line_lo, line_hi] and fac_angle ± tol meet modulo π (broadcasting)."""
    mid = 0.5 * (line_lo + line_hi)
    half = 0.5 * (line_hi - line_lo) + tol
    d = np.mod(fac_angle - mid + 0.5 * np.pi, np.pi) - 0.5 * np.pi
    return np.abs(d) <= half + 1e-12


def unexplained(lines: StrongLines, fac: Facades, boxes: np.ndarray, parents: np.ndarray, parent_of: np.ndarray,
                anchor: np.ndarray, tol_m: float, tol_deg: float, max_triples: int = 1 << 21) -> np.ndarray:
    """(B,) number of strong lines no facade explains for any pose of each box (rows ``x0, y0, x1, y1, t0, t1``,
    anchor frame). Facades are first screened per parent box (``parents`` (P, 6) containing the boxes,
    ``parent_of`` (B,)): a facade that cannot explain a line from the parent cannot from any child."""
    nl, nb = len(lines), len(boxes)
    if nl == 0 or nb == 0 or len(fac) == 0:
        return np.full(nb, nl if len(fac) == 0 else 0, dtype=np.int64)
    a1, a2 = fac.a1 - anchor, fac.a2 - anchor
    fdir = np.mod(np.arctan2(a2[:, 1] - a1[:, 1], a2[:, 0] - a1[:, 0]), np.pi)
    reach = np.sqrt(2.0) * fac.pos_bound_m + tol_m
    tol_a = fac.angle_bound_rad + np.deg2rad(tol_deg)
    r = np.hypot(lines.mid[:, 0], lines.mid[:, 1])
    phi = np.arctan2(lines.mid[:, 1], lines.mid[:, 0])

    def world(bx):  # (K, L) world boxes of the lines' middle points, and the lines' world directions
        cmin, cmax, smin, smax = cos_sin_bounds(phi[None, :] + bx[:, 4:5], phi[None, :] + bx[:, 5:6])
        wx0 = bx[:, 0:1] + np.minimum(r * cmin, r * cmax) - reach - COORD_SLACK
        wx1 = bx[:, 2:3] + np.maximum(r * cmin, r * cmax) + reach + COORD_SLACK
        wy0 = bx[:, 1:2] + np.minimum(r * smin, r * smax) - reach - COORD_SLACK
        wy1 = bx[:, 3:4] + np.maximum(r * smin, r * smax) + reach + COORD_SLACK
        return (wx0, wy0, wx1, wy1), lines.angle[None, :] + bx[:, 4:5], lines.angle[None, :] + bx[:, 5:6]

    # screening per parent: (P, L, F) is too big at once; per parent the candidate facades of each line
    fmin, fmax = np.minimum(a1, a2), np.maximum(a1, a2)
    cand: list[list[np.ndarray]] = []
    step = max(1, max_triples // max(1, nl * len(fac)))
    for s in range(0, len(parents), step):
        P = parents[s:s + step]
        (wx0, wy0, wx1, wy1), alo, ahi = world(P)
        near = ((fmin[None, None, :, 0] <= wx1[..., None]) & (fmax[None, None, :, 0] >= wx0[..., None])
                & (fmin[None, None, :, 1] <= wy1[..., None]) & (fmax[None, None, :, 1] >= wy0[..., None]))
        near &= _angle_meets(alo[..., None], ahi[..., None], fdir[None, None, :], tol_a)
        for k in range(len(P)):
            cand.append([np.flatnonzero(near[k, j]) for j in range(nl)])
    counts = np.zeros(nb, dtype=np.int64)
    # children: per (box, line) whether a candidate facade segment meets the middle point's dilated world box
    (wx0, wy0, wx1, wy1), alo, ahi = world(boxes)
    for j in range(nl):
        ncand = np.array([len(cand[p][j]) for p in range(len(parents))])
        nc = ncand[parent_of]
        explained = np.zeros(nb, dtype=bool)
        todo = np.flatnonzero(nc > 0)
        if len(todo):
            fl = np.concatenate([cand[p][j] for p in range(len(parents))]) if ncand.sum() else np.zeros(0, int)
            start = np.r_[0, np.cumsum(ncand)[:-1]]
            ends = np.cumsum(nc[todo])
            a = 0
            while a < len(todo):
                base = ends[a - 1] if a else 0
                b = max(a + 1, int(np.searchsorted(ends, base + max_triples, side="right")))
                idx = todo[a:b]
                cnt = nc[idx]
                bi = np.repeat(idx, cnt)
                off = np.arange(int(cnt.sum())) - np.repeat(np.cumsum(cnt) - cnt, cnt)
                f = fl[np.repeat(start[parent_of[idx]], cnt) + off]
                ok = _angle_meets(alo[bi, j], ahi[bi, j], fdir[f], tol_a)
                ok &= _segment_hits_box(a1[f], a2[f], wx0[bi, j], wy0[bi, j], wx1[bi, j], wy1[bi, j])
                explained |= np.bincount(bi[ok], minlength=nb) > 0
                a = b
        counts += ~explained
    return counts
