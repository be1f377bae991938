"""The LiDAR box model (interval paper §III-B, §V).

Each return is measured as range r, azimuth φ and elevation ε; the sensor guarantees the true values lie
within ``±range_bound_m``, ``±azimuth_bound_rad``, ``±elevation_bound_rad`` of the measured ones (the profile's
bounded error model). The true 3D point therefore lies in the polar box ``[r] × [φ] × [ε]``; projected to the
floor it lies in the annular sector ``[ρ] × [φ]`` with ``[ρ] = [r]·cos([ε])`` (horizontal range), and in the
axis-aligned box ``[x] × [y] = [ρ]·cos([φ]) × [ρ]·sin([φ])`` enclosing that sector. The pipeline works on the
polar form: it transforms tightly under an interval rotation (``φ + θ`` is a single occurrence) and gives the
interval Hough transform its tight votes; the Cartesian boxes are computed when first asked for.

Ground and overhanging points are removed by a height band (height above the ground under the sensor,
``z + mount_height``); 2D scanners have no band. Downsampling keeps soundness: a subset of the boxes is used,
no box is ever shrunk.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from ..geometry.interval import Interval
from ..sensors import LidarProfile
from ..types import Scan

#: relative slack for the rounding of r, φ, ε computed from x, y, z (a few ulp; 1e-12 is generous)
_REL = 1e-12


@dataclass(frozen=True)
class Boxes2D:
    """2D measurement boxes in the sensor frame.

    ``rho``, ``phi``: (N,) Interval, horizontal range (m) and azimuth (rad, CCW from the forward axis);
    ``centre``: (N, 2) the measured points projected to 2D (m); ``index``: (N,) indices of the points in the
    scan; ``x``, ``y``: (N,) Interval, the axis-aligned boxes enclosing the annular sectors (computed when
    first used: the pipeline works on the polar form).
    """

    rho: Interval
    phi: Interval
    centre: np.ndarray
    index: np.ndarray

    def __len__(self) -> int:
        return len(self.index)

    @cached_property
    def x(self) -> Interval:
        return self.rho * self.phi.cos()

    @cached_property
    def y(self) -> Interval:
        return self.rho * self.phi.sin()

    def subset(self, idx: np.ndarray) -> Boxes2D:
        return Boxes2D(self.rho[idx], self.phi[idx], self.centre[idx], self.index[idx])


def lidar_boxes(
    scan: Scan,
    profile: LidarProfile,
    *,
    band: tuple[float, float] | None = (0.5, 3.5),
    max_range_m: float = np.inf,
    max_boxes: int | None = None,
    rng: np.random.Generator | None = None,
) -> Boxes2D:
    """Boxes of the returns of one scan (interval paper §III-B).

    Parameters
    ----------
    scan
        Points (N, 3) in the sensor frame (m).
    profile
        Sensor profile with its error bounds; ``profile.kind == "2d"`` disables the height band.
    band
        Keep points whose height above the ground under the sensor, ``z + mount_height_m``, is within
        ``band`` (m). None keeps everything.
    max_range_m
        Drop returns farther than this (horizontal range).
    max_boxes
        Keep at most this many boxes: a seeded uniform subset (``rng``), never shrunk boxes.
    """
    p = np.asarray(scan.points, dtype=np.float64)
    if band is not None and profile.kind != "2d":
        # the band first (NaN heights fail it), then finiteness of the few points left
        h = p[:, 2] + profile.mount_height_m
        idx = np.flatnonzero((h >= band[0]) & (h <= band[1]))
        p = p[idx]
        fin = np.isfinite(p[:, 0]) & np.isfinite(p[:, 1])
    else:
        idx = np.arange(len(p))
        fin = np.isfinite(p).all(axis=1)
    if not fin.all():
        p, idx = p[fin], idx[fin]
    hor = np.hypot(p[:, 0], p[:, 1])
    ok = (hor > 1e-6) & (hor <= max_range_m)
    p, idx, hor = p[ok], idx[ok], hor[ok]
    if max_boxes is not None and len(idx) > max_boxes:
        if rng is None:
            rng = np.random.default_rng(0)
        sel = np.sort(rng.choice(len(idx), size=max_boxes, replace=False))
        p, idx, hor = p[sel], idx[sel], hor[sel]
    r = np.sqrt(hor * hor + p[:, 2] * p[:, 2])
    phi = np.arctan2(p[:, 1], p[:, 0])
    eps = np.arctan2(p[:, 2], hor)
    dr = profile.range_bound_m + _REL * r
    dphi = profile.azimuth_bound_rad + _REL * (1.0 + np.abs(phi))
    r_iv = Interval.around(r, dr)
    r_iv = Interval(np.maximum(r_iv.lo, 0.0), r_iv.hi)
    phi_iv = Interval.around(phi, dphi)
    if profile.kind == "2d" or profile.elevation_bound_rad == 0.0 and np.all(p[:, 2] == 0.0):
        rho = r_iv
    else:
        deps = profile.elevation_bound_rad + _REL * (1.0 + np.abs(eps))
        rho = r_iv * Interval.around(eps, deps).cos()
        rho = Interval(np.maximum(rho.lo, 0.0), rho.hi)
    return Boxes2D(rho, phi_iv, np.stack([p[:, 0], p[:, 1]], axis=1), idx)
