"""Compiled Sutherland–Hodgman clipping of a convex polygon by half-planes (numba): the body of
:func:`.polygon.clip_halfplanes`, the same operations per vertex and plane as its numpy reference
:func:`.polygon.clip_halfplanes_numpy` (plain IEEE-754 doubles, no fastmath), so the slack argument of
:mod:`.polygon` holds unchanged."""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def clip(poly, normals, offs, tol):
    """Vertices (V', 2) of the convex polygon ``poly`` (V, 2, CCW) ∩ {p : normals·p ≤ offs} (offsets already
    widened), (0, 2) when empty or when fewer than 3 vertices remain after dropping repeats (≤ ``tol``)."""
    cap = poly.shape[0] + normals.shape[0] + 1
    cur = np.empty((cap, 2))
    nxt = np.empty((cap, 2))
    s = np.empty(cap)
    n = poly.shape[0]
    for i in range(n):
        cur[i, 0] = poly[i, 0]
        cur[i, 1] = poly[i, 1]
    for k in range(normals.shape[0]):
        if n == 0:
            break
        nx, ny, c = normals[k, 0], normals[k, 1], offs[k]
        n_in = 0
        for i in range(n):
            s[i] = (cur[i, 0] * nx + cur[i, 1] * ny) - c
            if s[i] <= 0.0:
                n_in += 1
        if n_in == n:
            continue
        if n_in == 0:
            return np.zeros((0, 2))
        m = 0
        for i in range(n):
            j = i + 1 if i + 1 < n else 0
            a_in = s[i] <= 0.0
            if a_in:
                nxt[m, 0] = cur[i, 0]
                nxt[m, 1] = cur[i, 1]
                m += 1
            if a_in != (s[j] <= 0.0):
                t = s[i] / (s[i] - s[j])
                nxt[m, 0] = cur[i, 0] + t * (cur[j, 0] - cur[i, 0])
                nxt[m, 1] = cur[i, 1] + t * (cur[j, 1] - cur[i, 1])
                m += 1
        cur, nxt = nxt, cur
        n = m
    if n < 3:
        return np.zeros((0, 2))
    out = np.empty((n, 2))
    m = 0
    for i in range(n):
        j = i + 1 if i + 1 < n else 0
        dx = cur[i, 0] - cur[j, 0]
        dy = cur[i, 1] - cur[j, 1]
        if np.sqrt(dx * dx + dy * dy) > tol:
            out[m, 0] = cur[i, 0]
            out[m, 1] = cur[i, 1]
            m += 1
    if m < 3:
        return np.zeros((0, 2))
    return out[:m].copy()
