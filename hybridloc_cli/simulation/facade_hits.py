"""Which published facade each simulated return hit: the truth behind the association metrics of ``eval``.

The methods see the *published* map. A return on a building wall (class ``WALL``, not an outlier) hit the
true wall of building k at the exact point p (map frame); the building's rigid map error maps p to the
point it stands for in the published map, err_k(p), which lies on the published wall (within the
generalisation tolerance τ for the OSM models). The return is attributed to the facade of the same
published building — as ``hybridloc run`` loads the written map (``maps.load_map``, default ``MapConfig``) —
that faces the sensor and lies nearest to err_k(p), if it is within τ + 5 cm; otherwise (walls the
loader dropped: shared walls, pieces under ``min_facade_length_m``; the sides of recessed entrances;
buildings the map error dropped) to none.

Files of the scenario directory (docs/simulation.md):

- ``facades.csv``: ``facade,building,x1_m,y1_m,x2_m,y2_m,length_m`` — every facade of the published map as
  loaded (index, building id as the loader names it, endpoints in the map frame with the outward normal on
  the right of a1 → a2);
- ``facade_hits.csv``: ``frame,facade,hits,band_hits`` — one row per frame and facade with at least one
  return: ``hits`` every attributed return, ``band_hits`` those the interval method's box stage keeps by
  default (measured height above the ground under the sensor in ``HybridConfig.ground_band_m``, horizontal
  range ≤ ``HybridConfig.max_range_m``; before its ``max_boxes`` subsampling);
- ``velodyne_points/facades/NNNNNNNNNN.bin``: int32 per return of the sweep (same order as the ``.bin``
  points), the facade index of ``facades.csv`` or −1.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np
import pandas as pd

from ..types import BuildingMap
from .maperror import PublishedMap
from .world import OUTLIER_FLAG, WALL, World

#: added to the generalisation tolerance when attributing a hit to a published facade (m)
ATTRIBUTION_SLACK_M = 0.05


def published_building_ids(map_path: Path) -> dict[str, str]:
    """Loaded building id → true building id of a published map: an OSM map written by ``simulate`` tags
    each building (``way/N`` / ``relation/N`` once loaded) with ``ref:hybridloc`` = its true id; a CityGML
    one keeps the ids (empty mapping)."""
    if map_path.suffix != ".osm":
        return {}
    from lxml import etree

    out = {}
    root = etree.parse(str(map_path)).getroot()
    for kind in ("way", "relation"):
        for el in root.iter(kind):
            ref = el.find("tag[@k='ref:hybridloc']")
            if ref is not None:
                out[f"{kind}/{el.get('id')}"] = ref.get("v")
    return out


@dataclass
class FacadeAttribution:
    """Attributes returns to the facades of the loaded published map (see the module docstring).

    ``facades_of``: true building index → (indices into ``published.facades``); ``errors``: true building
    index → its :class:`~hybridloc_cli.simulation.maperror.RigidError` (None: published unmoved).
    """

    published: BuildingMap
    world: World
    facades_of: dict[int, np.ndarray]
    errors: dict[int, object]
    tolerance_m: float
    band_m: tuple[float, float]
    max_range_m: float
    mount_height_m: float

    @classmethod
    def build(cls, published: BuildingMap, truth: PublishedMap, true_ids: list[str], world: World,
              map_path: Path, tolerance_m: float, mount_height_m: float) -> FacadeAttribution:
        """``true_ids``: id of each true building (index = the world primitives' ``owner``)."""
        from ..config.methods import HybridConfig

        to_true = published_building_ids(map_path)
        loaded_ids = [to_true.get(b.id, b.id) for b in published.buildings]
        by_id: dict[str, list[int]] = {}
        fb = published.facades.building
        for f, bi in enumerate(fb.tolist()):
            by_id.setdefault(loaded_ids[bi], []).append(f)
        facades_of, errors = {}, {}
        for k, bid in enumerate(true_ids):
            if bid in by_id:
                facades_of[k] = np.asarray(by_id[bid], dtype=np.int64)
                errors[k] = truth.errors.get(bid)
        h = HybridConfig()
        return cls(published, world, facades_of, errors, float(tolerance_m), tuple(h.ground_band_m),
                   float(h.max_range_m), float(mount_height_m))

    @cached_property
    def _owner(self) -> np.ndarray:
        """(P,) building index of each world primitive (−1: clutter, ground)."""
        return np.array([p.owner for p in self.world.primitives], dtype=np.int64)

    def attribute(self, T_w_velo: np.ndarray, points: np.ndarray, true_points: np.ndarray,
                  label: np.ndarray, primitive: np.ndarray) -> np.ndarray:
        """(N,) int32 facade index (or −1) of each return.

        Parameters
        ----------
        T_w_velo : (4, 4) LiDAR pose in the map frame.
        points, true_points : (N, 3) measured / exact hit points, sensor frame (m).
        label : (N,) class with the outlier flag; primitive : (N,) world primitive index (< 0: none).
        """
        out = np.full(len(points), -1, dtype=np.int32)
        wall = ((np.asarray(label) & 0xFF) == WALL) & ((np.asarray(label) & OUTLIER_FLAG) == 0) & (primitive >= 0)
        idx = np.flatnonzero(wall)
        if not len(idx):
            return out
        owners = self._owner[primitive[idx]]
        xy = (true_points[idx] @ T_w_velo[:3, :3].T + T_w_velo[:3, 3])[:, :2]
        sensor = T_w_velo[:2, 3][None, :]
        fac = self.published.facades
        for k in np.unique(owners):
            fids = self.facades_of.get(int(k))
            if fids is None or not len(fids):
                continue
            sel = np.flatnonzero(owners == k)
            err = self.errors.get(int(k))
            q = err.apply(xy[sel]) if err is not None else xy[sel]
            s = err.apply(sensor)[0] if err is not None else sensor[0]
            a1, a2, n = fac.a1[fids], fac.a2[fids], fac.normal[fids]
            facing = np.einsum("ij,ij->i", n, s[None, :] - a1) > 0.0
            d = a2 - a1
            L2 = np.einsum("ij,ij->i", d, d)
            rel = q[:, None, :] - a1[None, :, :]  # (P, F, 2)
            t = np.clip(np.einsum("pfj,fj->pf", rel, d) / L2[None, :], 0.0, 1.0)
            dist = np.linalg.norm(rel - t[..., None] * d[None, :, :], axis=-1)
            dist = np.where(facing[None, :], dist, np.inf)
            best = np.argmin(dist, axis=1)
            ok = dist[np.arange(len(sel)), best] <= self.tolerance_m
            out[idx[sel[ok]]] = fids[best[ok]]
        return out

    def in_band(self, points: np.ndarray) -> np.ndarray:
        """(N,) bool: the returns the interval method's box stage keeps by default (height band, range)."""
        h = points[:, 2] + self.mount_height_m
        hor = np.hypot(points[:, 0], points[:, 1])
        return (h >= self.band_m[0]) & (h <= self.band_m[1]) & (hor > 1e-6) & (hor <= self.max_range_m)


def hit_rows(frame: int, facade: np.ndarray, band: np.ndarray) -> list[tuple[int, int, int, int]]:
    """``facade_hits.csv`` rows of one frame: (frame, facade, hits, band_hits) per facade hit."""
    sel = facade >= 0
    if not sel.any():
        return []
    ids, hits = np.unique(facade[sel], return_counts=True)
    band_hits = np.bincount(np.searchsorted(ids, facade[sel & band]), minlength=len(ids))
    return [(frame, int(f), int(h), int(b)) for f, h, b in zip(ids, hits, band_hits, strict=True)]


def write_facades(path: Path, published: BuildingMap) -> None:
    """``facades.csv`` of the loaded published map."""
    fac = published.facades
    pd.DataFrame({
        "facade": np.arange(len(fac), dtype=np.int64),
        "building": [published.buildings[b].id for b in fac.building],
        "x1_m": fac.a1[:, 0], "y1_m": fac.a1[:, 1], "x2_m": fac.a2[:, 0], "y2_m": fac.a2[:, 1],
        "length_m": fac.length,
    }).to_csv(path, index=False, lineterminator="\n", float_format="%.4f")


def write_hits(path: Path, rows: list[tuple[int, int, int, int]]) -> None:
    """``facade_hits.csv``: ``frame,facade,hits,band_hits``."""
    pd.DataFrame(rows, columns=["frame", "facade", "hits", "band_hits"]).astype("int64").to_csv(
        path, index=False, lineterminator="\n")
