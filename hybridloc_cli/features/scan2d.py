"""A 3D LiDAR scan as a 2D range scan: the nearest return per azimuth bin within a height band.

The 2D filters (``mcl``, ``ekf``, ``amcl``) see a building map as wall segments, so they need the scan as a
planar laser would see it. :func:`project_scan` keeps the points whose height above the ground under the
sensor lies in a band (default 1.8–4 m: above parked cars and pedestrians, below most eaves), bins them by
azimuth and keeps the nearest horizontal return of each bin; bins without a return get range ``inf`` (like a
2D scanner's no-return). A scan that already is 2D (``Scan.ranges``/``Scan.angles`` set, e.g. a CARMEN log or
the RPLIDAR) is taken beam by beam instead. :func:`subsample_beams` then keeps a fixed number of returns,
evenly spaced over the valid ones (nav2_amcl's ``max_beams``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..types import Scan


@dataclass(frozen=True)
class Beams:
    """A planar range scan in the sensor frame, ordered by azimuth.

    ``angles``: (M,) azimuth of each beam (rad, counter-clockwise from the forward axis; the azimuth of the
    kept point, or the bin centre for a bin without a return). ``ranges``: (M,) horizontal range (m), ``inf``
    where there is no return. ``full_circle``: the beams cover 360° (the first follows the last).
    """

    angles: np.ndarray
    ranges: np.ndarray
    full_circle: bool = True

    def __len__(self) -> int:
        return len(self.ranges)

    @property
    def valid(self) -> np.ndarray:
        """(M,) bool, beams with a finite return."""
        return np.isfinite(self.ranges)

    def xy(self) -> np.ndarray:
        """(K, 2) sensor-frame points (m) of the beams with a return, in beam order."""
        v = self.valid
        r, a = self.ranges[v], self.angles[v]
        return np.stack([r * np.cos(a), r * np.sin(a)], axis=1)


def project_scan(
    scan: Scan,
    *,
    mount_height_m: float,
    height_band_m: tuple[float, float],
    azimuth_bins: int,
    min_range_m: float = 0.0,
    max_range_m: float = np.inf,
) -> Beams:
    """Project a scan to the nearest return per azimuth bin inside a height band.

    Parameters
    ----------
    scan
        The sweep; ``scan.points`` (N, 3) in the sensor frame (x forward, y left, z up; m). When
        ``scan.ranges`` and ``scan.angles`` are set (a 2D scanner) they are used directly and the height band
        and bins do not apply.
    mount_height_m
        Height of the sensor above the ground (m); the ground under the sensor is at z = −mount_height_m.
    height_band_m
        (low, high) heights above that ground (m) of the points kept.
    azimuth_bins
        Number of equal azimuth bins over (−π, π].
    min_range_m, max_range_m
        Horizontal ranges outside [min, max] are dropped (m).

    Returns
    -------
    Beams
        ``azimuth_bins`` beams (or the scanner's own beams), ``inf`` where no point was kept.
    """
    if scan.ranges is not None and scan.angles is not None:
        r = np.asarray(scan.ranges, dtype=float).copy()
        a = np.asarray(scan.angles, dtype=float)
        r[~np.isfinite(r) | (r < min_range_m) | (r > max_range_m)] = np.inf
        order = np.argsort(a, kind="stable")
        span = float(a.max() - a.min()) if len(a) > 1 else 0.0
        step = span / max(len(a) - 1, 1)
        return Beams(angles=a[order], ranges=r[order], full_circle=span + 1.5 * step >= 2 * np.pi)
    pts = scan.points
    lo, hi = height_band_m
    z = np.ascontiguousarray(pts[:, 2])  # comparisons on a contiguous copy are ~10× faster than strided
    keep = np.flatnonzero((z >= lo - mount_height_m) & (z <= hi - mount_height_m))
    sel = pts.take(keep, axis=0)
    x, y = sel[:, 0], sel[:, 1]
    r = np.sqrt(x * x + y * y)
    inr = np.flatnonzero((r >= min_range_m) & (r <= max_range_m))
    x, y, r = x.take(inr), y.take(inr), r.take(inr)
    az = np.arctan2(y, x)
    k = int(azimuth_bins)
    b = np.floor((az + np.pi) * (k / (2 * np.pi))).astype(np.int64)
    np.clip(b, 0, k - 1, out=b)
    ranges = np.full(k, np.inf)
    np.minimum.at(ranges, b, r)
    angles = -np.pi + (np.arange(k) + 0.5) * (2 * np.pi / k)
    nearest = r == ranges[b]
    angles[b[nearest]] = az[nearest]
    return Beams(angles=angles, ranges=ranges, full_circle=True)


def subsample_beams(beams: Beams, n: int) -> Beams:
    """Keep at most ``n`` beams with a return, evenly spaced over the valid beams in azimuth order.

    Parameters
    ----------
    beams
        The projected scan.
    n
        Number of beams wanted (nav2_amcl ``max_beams``).

    Returns
    -------
    Beams
        min(n, valid) beams, all with finite ranges.
    """
    idx = np.flatnonzero(beams.valid)
    if len(idx) > n:
        pick = np.unique(np.round(np.linspace(0, len(idx) - 1, n)).astype(np.int64))
        idx = idx[pick]
    return Beams(angles=beams.angles[idx], ranges=beams.ranges[idx], full_circle=False)
