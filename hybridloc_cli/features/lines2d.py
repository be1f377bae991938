"""Wall lines of a planar range scan, and of a map's wall segments, for the ``ekf``'s line update.

A 2D indoor scan has about one usable corner (:mod:`.corners`), but every wall it sees is a line: the line's
distance and direction fix the lateral position and the heading even in a corridor without corners, which is
where the corner filter's error grows. The extraction is the classic split-and-fit of Arras & Siegwart
("Feature extraction and scene interpretation for map-based navigation and map building", 1997) and of
Nguyen et al. ("A comparison of line extraction algorithms using 2D range data", IROS 2005), on the stages
the corner extractor already has:

1. the median filter over consecutive returns and the Adaptive Breakpoint clusters
   (:func:`~.corners.filtered_clusters`, the corner pipeline's own first stages);
2. each cluster cut at its polyline vertices (iterative end-point fit, :func:`~.corners.polyline_vertices`);
   the vertex points themselves (a corner's mixed returns) belong to neither side;
3. a total-least-squares line per piece, from per-piece sums (``np.bincount``: no loop over pieces or
   points); pieces with too few points, too short or not straight (RMS) are dropped.

A line is kept in Hesse form in the sensor frame, ``n(φ)·p = ρ`` with ρ ≥ 0 (the normal points from the
sensor to the wall), with its extent (the projections of its first and last points on the line) and the
covariance of (ρ, φ) from the fit (:func:`line_covariance`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .corners import filtered_clusters, polyline_vertices
from .scan2d import Beams


@dataclass(frozen=True)
class LineParams:
    """Thresholds of :func:`extract_lines` (see :class:`~hybridloc_cli.config.methods.EKFConfig`)."""

    median_window: int = 5
    abp_lambda_rad: float = np.deg2rad(10.0)
    abp_sigma_r_m: float = 0.03
    split_tolerance_m: float = 0.1
    min_points: int = 8
    min_length_m: float = 0.5
    max_rms_m: float = 0.05

    @classmethod
    def from_config(cls, cfg) -> LineParams:
        return cls(
            median_window=cfg.median_window,
            abp_lambda_rad=float(np.deg2rad(cfg.abp_lambda_deg)),
            abp_sigma_r_m=cfg.abp_sigma_r_m,
            split_tolerance_m=cfg.line_split_tolerance_m,
            min_points=cfg.line_min_points,
            min_length_m=cfg.line_min_length_m,
            max_rms_m=cfg.line_max_rms_m,
        )


@dataclass(frozen=True)
class ScanLines:
    """Lines of one scan, one row each (sensor frame).

    ``rho`` (K,) distance of the line from the sensor (m, ≥ 0); ``phi`` (K,) direction of its normal (rad, from
    the sensor towards the line); ``t0``, ``t1`` (K,) extent along the direction ``phi + π/2`` (m);
    ``points`` (K,) points fitted; ``spread`` (K,) Σ (t_i − t̄)² (m²); ``tc`` (K,) t̄, the centroid's
    coordinate along the line (m); ``rms`` (K,) RMS distance of the points from the line (m).
    """

    rho: np.ndarray
    phi: np.ndarray
    t0: np.ndarray
    t1: np.ndarray
    points: np.ndarray
    spread: np.ndarray
    tc: np.ndarray
    rms: np.ndarray

    def __len__(self) -> int:
        return len(self.rho)

    @classmethod
    def empty(cls) -> ScanLines:
        z = np.zeros(0)
        return cls(z, z, z, z, np.zeros(0, dtype=np.int64), z, z, z)

    def endpoints(self) -> tuple[np.ndarray, np.ndarray]:
        """((K, 2), (K, 2)) the lines' end points in the sensor frame (m)."""
        n = np.stack([np.cos(self.phi), np.sin(self.phi)], axis=1)
        d = np.stack([-n[:, 1], n[:, 0]], axis=1)
        base = self.rho[:, None] * n
        return base + self.t0[:, None] * d, base + self.t1[:, None] * d


def line_covariance(lines: ScanLines, sigma_m: float, max_points: int) -> np.ndarray:
    """(K, 2, 2) covariance of each line's (ρ, φ).

    Points with independent errors of σ normal to the line (σ = hypot(fit RMS, ``sigma_m``)) give
    ``var φ = σ² / Σ(t_i − t̄)²`` and, the line being held at its centroid c (``ρ = n(φ)·c``),
    ``var ρ = σ²/n + t̄² var φ``, ``cov(ρ, φ) = t̄ var φ`` — the standard result of the TLS fit (Arras & Siegwart
    1997). Neighbouring returns of a real wall are not independent (its texture, the laser's range bias), so
    the count enters at most as ``max_points`` and the spread is scaled down by the same factor.
    """
    n = lines.points.astype(float)
    n_eff = np.minimum(n, float(max_points))
    s2 = np.maximum(lines.rms, 0.0) ** 2 + float(sigma_m) ** 2
    var_phi = s2 / np.maximum(lines.spread * (n_eff / n), 1e-9)
    C = np.empty((len(n), 2, 2))
    C[:, 0, 0] = s2 / n_eff + lines.tc**2 * var_phi
    C[:, 0, 1] = C[:, 1, 0] = lines.tc * var_phi
    C[:, 1, 1] = var_phi
    return C


def extract_lines(beams: Beams, params: LineParams) -> ScanLines:
    """Wall lines of a planar scan: median filter → ABP clusters → split at polyline vertices → TLS lines.

    Parameters
    ----------
    beams
        The scan in azimuth order (sensor frame).
    params
        Thresholds of each stage.

    Returns
    -------
    ScanLines
        Accepted lines in the sensor frame (possibly none).
    """
    cl = filtered_clusters(beams, params.median_window, params.abp_lambda_rad, params.abp_sigma_r_m)
    cl = cl.select(cl.counts >= params.min_points)
    if len(cl) == 0:
        return ScanLines.empty()
    pts = cl.points
    m = len(pts)
    vert = polyline_vertices(cl, params.split_tolerance_m)
    # piece boundaries: every cluster start and the point after every vertex; vertex points are left out
    bounds = np.unique(np.concatenate([cl.starts, vert + 1]))
    label = np.searchsorted(bounds, np.arange(m), side="right") - 1
    keep = np.ones(m, dtype=bool)
    keep[vert] = False
    p, lab = pts[keep], label[keep]
    k = len(bounds)
    cnt = np.bincount(lab, minlength=k).astype(float)
    ok = cnt >= params.min_points
    with np.errstate(invalid="ignore", divide="ignore"):
        mx = np.bincount(lab, p[:, 0], k) / cnt
        my = np.bincount(lab, p[:, 1], k) / cnt
        dx, dy = p[:, 0] - mx[lab], p[:, 1] - my[lab]
        sxx = np.bincount(lab, dx * dx, k)
        syy = np.bincount(lab, dy * dy, k)
        sxy = np.bincount(lab, dx * dy, k)
        # TLS: the direction of largest spread; the smallest eigenvalue is the squared residual sum
        half = 0.5 * (sxx + syy)
        root = np.sqrt(0.25 * (sxx - syy) ** 2 + sxy**2)
        lam_min = np.maximum(half - root, 0.0)
        lam_max = half + root
        ang = 0.5 * np.arctan2(2.0 * sxy, sxx - syy)  # line direction
        nx, ny = -np.sin(ang), np.cos(ang)
        rho = nx * mx + ny * my
        flip = rho < 0
        nx, ny, rho = np.where(flip, -nx, nx), np.where(flip, -ny, ny), np.abs(rho)
        # extent along d = (−ny, nx) about the foot of the normal
        t = -ny[lab] * p[:, 0] + nx[lab] * p[:, 1]
        t0 = np.full(k, np.inf)
        t1 = np.full(k, -np.inf)
        np.minimum.at(t0, lab, t)
        np.maximum.at(t1, lab, t)
        rms = np.sqrt(lam_min / cnt)
    tc = -ny * mx + nx * my
    ok &= (t1 - t0 >= params.min_length_m) & (rms <= params.max_rms_m) & np.isfinite(rho)
    idx = np.flatnonzero(ok)
    return ScanLines(
        rho=rho[idx],
        phi=np.arctan2(ny[idx], nx[idx]),
        t0=t0[idx],
        t1=t1[idx],
        points=cnt[idx].astype(np.int64),
        spread=lam_max[idx],
        tc=tc[idx],
        rms=rms[idx],
    )


__all__ = ["LineParams", "ScanLines", "extract_lines", "line_covariance"]
