"""Map error: the *published* map is the true one disturbed within declared bounds (interval paper §III-C).

Models (bounds: position per axis, facade direction):

- ``none``: the truth (0 m, 0°).
- ``lod2``: a rigid per-building jitter (translation + rotation about the building's centre), within ±0.9 m /
  ±3.5°.
- ``osm``: a spatially correlated regional offset (a random lattice with spacing ``regional_scale_m``,
  bilinearly interpolated at the building centre) + per-building jitter + generalisation (Douglas–Peucker
  with ``generalisation_m``, buildings under ``min_building_area_m2`` dropped), within ±1.8 m / ±4.5°.
- ``kitti-osm``: the same with ±2.5 m / ±6°.

The guarantee, for every published facade p_a → p_b (an edge of a published footprint ring): p_a and p_b are
the images of true footprint vertices v_a and v_b (Douglas–Peucker keeps a subset of the vertices), and

- |p_a − v_a| and |p_b − v_b| ≤ ``pos_bound`` per axis,
- the direction of p_b − p_a is within ± ``angle_bound`` of the true wall's v_b − v_a, and of every true wall
  of at least ``MIN_WALL_M`` between v_a and v_b,
- every true vertex that generalisation removed between v_a and v_b lies within ``pos_bound`` of the published
  segment (the true walls it stands for stay inside the bound).

How it holds by construction: the generalisation moves no kept vertex and keeps dropped ones within its
tolerance τ of the chord; a rigid motion (R, t) about the centre c moves a vertex v by (R − I)(v − c) + t,
whose per-axis size is at most |t|∞ + 2 sin(|δθ|/2)·|v − c|. Each building draws t first (regional +
jitter) and then δθ within ± min(angle_bound, 2 asin((B − τ − |t|∞) / (2 r_max))), r_max its largest vertex
distance from c, so every vertex stays within B − τ and every dropped vertex within B of the published
segment. The chord's direction turns by exactly δθ; the true walls a chord stands for differ from it by the
generalisation angle γ_g (measured per building), so δθ is drawn within ± (angle_bound − γ_g) — and a building
whose γ_g would take more than half the angle bound is published without generalisation.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely
from scipy.interpolate import RegularGridInterpolator
from shapely.geometry import Polygon

from ..config.simulation import MapErrorConfig
from ..types import Building

_SAFETY = 0.995  # keep the draws a hair inside the bounds (rounding of written coordinates)
MIN_WALL_M = 1.0  # shorter walls are no facades (MapConfig.min_facade_length_m)


@dataclass(frozen=True)
class RigidError:
    """The disturbance of one building: p = R(δθ) (q − centre) + centre + translation (map frame, m)."""

    centre: np.ndarray
    rotation_rad: float
    translation: np.ndarray

    def apply(self, xy: np.ndarray) -> np.ndarray:
        """(N, 2) → (N, 2)."""
        c, s = np.cos(self.rotation_rad), np.sin(self.rotation_rad)
        d = xy - self.centre
        return (
            np.column_stack([c * d[:, 0] - s * d[:, 1], s * d[:, 0] + c * d[:, 1]])
            + self.centre
            + self.translation
        )

    def inverse(self, xy: np.ndarray) -> np.ndarray:
        c, s = np.cos(self.rotation_rad), np.sin(self.rotation_rad)
        d = xy - self.centre - self.translation
        return np.column_stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]]) + self.centre


@dataclass(frozen=True)
class PublishedMap:
    """The disturbed map: ``buildings`` (published footprints, same ids as the truth, some dropped),
    ``errors``: building id → its :class:`RigidError`, ``generalised``: building id → the true footprint
    after generalisation and before the rigid motion; bounds as declared."""

    buildings: tuple[Building, ...]
    errors: dict
    generalised: dict
    model: str
    pos_bound_m: float
    angle_bound_deg: float


def _regional_field(extent, scale: float, amp: float, rng: np.random.Generator):
    xmin, ymin, xmax, ymax = extent
    gx = np.arange(xmin - scale, xmax + 2 * scale, scale)
    gy = np.arange(ymin - scale, ymax + 2 * scale, scale)
    vals = rng.uniform(-amp, amp, (len(gx), len(gy), 2))
    return RegularGridInterpolator((gx, gy), vals, method="linear", bounds_error=False, fill_value=None)


def publish_map(
    buildings: tuple[Building, ...],
    cfg: MapErrorConfig,
    rng: np.random.Generator,
    generalise: bool = True,
) -> PublishedMap:
    """Disturb ``buildings`` (map frame) with the error model ``cfg.model``.

    Parameters
    ----------
    buildings : the true buildings.
    cfg : model, bounds and the shares of the bound given to each error source.
    rng : random generator.
    generalise : apply the generalisation of the OSM models (False for CityGML, whose LoD2 surfaces are
        disturbed rigidly only).
    """
    pos_b, ang_b = cfg.resolved_bounds()
    model = cfg.model
    if model == "none" or not buildings:
        return PublishedMap(tuple(buildings), {}, {b.id: b.footprint for b in buildings}, model, pos_b, ang_b)
    osm_like = model in ("osm", "kitti-osm")
    tau = cfg.generalisation_m if (osm_like and generalise) else 0.0
    tau = min(tau, 0.25 * pos_b)
    budget = _SAFETY * pos_b - tau
    reg = cfg.regional_fraction * pos_b if osm_like else 0.0
    jit = cfg.jitter_fraction * pos_b
    if reg + jit > 0.9 * budget:  # leave at least 10 % of the budget to the rotation
        k = 0.9 * budget / (reg + jit)
        reg, jit = reg * k, jit * k
    cents = np.array([shapely.get_coordinates(b.footprint.centroid)[0] for b in buildings])
    ext = (cents[:, 0].min(), cents[:, 1].min(), cents[:, 0].max(), cents[:, 1].max())
    field = _regional_field(ext, cfg.regional_scale_m, reg, rng) if reg > 0 else None
    regional = field(cents) if field is not None else np.zeros((len(buildings), 2))
    out, errors, gen = [], {}, {}
    for b, c, r_off in zip(buildings, cents, regional, strict=True):
        fp = b.footprint
        if osm_like and generalise:
            if fp.area < cfg.min_building_area_m2:
                continue
            g = shapely.simplify(fp, tau, preserve_topology=True) if tau > 0 else fp
            if g.is_empty or not g.is_valid:
                g = fp
        else:
            g = fp
        # the generalisation turns the true walls a chord stands for: the rotation gets what is left
        gen_angle = facade_errors(fp, g, None)["angle_rad"] if g is not fp else 0.0
        if gen_angle >= 0.5 * np.deg2rad(ang_b) * _SAFETY:
            g, gen_angle = fp, 0.0
        t = np.clip(r_off, -reg, reg) + rng.uniform(-jit, jit, 2)
        xy = shapely.get_coordinates(g)
        r_max = float(np.max(np.linalg.norm(xy - c, axis=1)))
        rem = max(0.0, budget - float(np.max(np.abs(t))))
        rot_max = min(
            np.deg2rad(ang_b) * _SAFETY - gen_angle,
            2.0 * np.arcsin(min(1.0, rem / (2.0 * max(r_max, 1e-9)))),
        )
        err = RigidError(c, float(rng.uniform(-rot_max, rot_max)), t)
        pub = shapely.transform(g, err.apply)
        out.append(Building(b.id, pub, b.height_m, b.ground_z_m, ()))
        errors[b.id] = err
        gen[b.id] = g
    return PublishedMap(tuple(out), errors, gen, model, pos_b, ang_b)


def _rings(poly) -> list[np.ndarray]:
    rings = []
    for p in shapely.get_parts(poly):
        rings.append(np.asarray(p.exterior.coords)[:-1])
        rings.extend(np.asarray(r.coords)[:-1] for r in p.interiors)
    return rings


def facade_errors(true_fp: Polygon, published_fp: Polygon, error: RigidError | None) -> dict[str, float]:
    """Worst errors of the published facades of one building against the true walls.

    Each published vertex is mapped back with the building's rigid error to the true vertex it came from
    (exact up to rounding); then, per published edge, the endpoint displacements (per axis), the direction
    difference, and the distance of every dropped true vertex to the published segment are measured.

    Returns
    -------
    dict with ``pos_m`` (max per-axis endpoint displacement), ``angle_rad`` (max direction difference between
    a published facade and any true wall ≥ ``MIN_WALL_M`` it stands for), ``chord_angle_rad`` (the same for
    the chord v_a → v_b),
    ``dropped_m`` (max distance of a removed true vertex from its published facade), ``match_m`` (max
    distance between a back-mapped published vertex and its true vertex: ~0 unless the correspondence broke).
    """
    worst = {
        "pos_m": 0.0,
        "angle_rad": 0.0,
        "chord_angle_rad": 0.0,
        "dropped_m": 0.0,
        "match_m": 0.0,
        "facades": 0,
    }
    true_rings = _rings(true_fp)
    for ring in _rings(published_fp):
        back = error.inverse(ring) if error is not None else ring
        # the true ring this one came from: the one whose vertices it matches best
        best = None
        for tr in true_rings:
            d = np.linalg.norm(back[:, None, :] - tr[None, :, :], axis=-1)
            jj = np.argmin(d, axis=1)
            m = float(d[np.arange(len(jj)), jj].max())
            if best is None or m < best[0]:
                best = (m, tr, jj)
        m, tr, ii = best
        worst["match_m"] = max(worst["match_m"], m)
        v = tr[ii]
        disp = np.abs(ring - v)
        worst["pos_m"] = max(worst["pos_m"], float(disp.max()))
        n = len(ring)
        for e in range(n):  # per published facade (a loop over map edges, not over points)
            a, b = ring[e], ring[(e + 1) % n]
            va, vb = v[e], v[(e + 1) % n]
            ang = np.arctan2(b[1] - a[1], b[0] - a[0]) - np.arctan2(vb[1] - va[1], vb[0] - va[0])
            ang = abs((ang + np.pi) % (2 * np.pi) - np.pi)
            worst["chord_angle_rad"] = max(worst["chord_angle_rad"], float(ang))
            i0, i1 = ii[e], ii[(e + 1) % n]
            walls = np.arange(i0, i1 + (len(tr) if i1 <= i0 else 0)) % len(tr)  # true walls i → i+1
            w0, w1 = tr[walls], tr[(walls + 1) % len(tr)]
            long = np.linalg.norm(w1 - w0, axis=1) >= MIN_WALL_M
            if long.any():
                dw = w1[long] - w0[long]
                wa = np.arctan2(b[1] - a[1], b[0] - a[0]) - np.arctan2(dw[:, 1], dw[:, 0])
                wa = np.abs((wa + np.pi) % (2 * np.pi) - np.pi)
                worst["angle_rad"] = max(worst["angle_rad"], float(wa.max()))
            span = walls[1:]
            if len(span):
                seg = shapely.LineString([a, b])
                dd = shapely.distance(seg, shapely.points(tr[np.asarray(span)]))
                worst["dropped_m"] = max(worst["dropped_m"], float(np.max(dd)))
            worst["facades"] += 1
    return worst
