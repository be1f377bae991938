"""Figures of ``hybridloc eval`` (matplotlib, Agg, no pyplot state): one PNG per function.

- ``trajectory.png``: the map (when it can be loaded), the truth, every method's estimates and the feasible
  polygons of every k-th frame;
- ``errors.png``: translation and yaw error over the frames;
- ``set_size.png``: half the shorter / longer side of the minimum-area rectangle and the orientation radius;
- ``integrity.png``: a Stanford-style diagram, translation error against the protection radius (largest
  distance from the estimate to a vertex of its polygon) with the diagonal and the count of misleading
  information (error > radius);
- ``runtime.png``: mean time per frame, stacked by stage (fusion paper Table 2 as bars);
- ``mae.png``: MAE x / y with standard-error bars per test location (fusion paper Fig. 10), when the
  estimates carry a ``location`` column.

Coordinates are drawn relative to a round origin of the map frame (named in the axis labels) so that the
ticks stay readable at UTM magnitudes.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import numpy as np
import shapely
from matplotlib.collections import LineCollection
from matplotlib.colors import LogNorm
from matplotlib.figure import Figure
from matplotlib.patches import PathPatch
from matplotlib.path import Path as MplPath
from matplotlib.ticker import NullFormatter

from ..errors import HybridlocError
from .metrics import Metrics, RunInfo, order_methods
from .tables import display_name

log = logging.getLogger(__name__)

COLORS = {
    "hybrid": "tab:blue",
    "unbounded": "tab:orange",
    "mcl": "tab:green",
    "ekf": "tab:red",
    "amcl": "tab:purple",
    "iamcl": "tab:brown",
    "prior": "tab:gray",
}
_CYCLE = ("tab:pink", "tab:olive", "tab:cyan", "gold", "navy")
DPI = 130


def color(method: str, order: list[str]) -> str:
    if method in COLORS:
        return COLORS[method]
    others = [m for m in order if m not in COLORS]
    return _CYCLE[others.index(method) % len(_CYCLE)] if method in others else "black"


def polygons_path(geoms, offset: tuple[float, float] = (0.0, 0.0)) -> MplPath | None:
    """One compound matplotlib path of (multi)polygons with their holes (non-zero rule: exteriors
    counter-clockwise, holes clockwise), shifted by ``-offset``; None when there is nothing to draw."""
    geoms = np.asarray([g for g in geoms if g is not None and not g.is_empty], dtype=object)
    if not len(geoms):
        return None
    parts = shapely.get_parts(shapely.orient_polygons(geoms, exterior_cw=False))
    rings = shapely.get_rings(parts[shapely.get_type_id(parts) == 3])
    if not len(rings):
        return None
    coords, ring_idx = shapely.get_coordinates(rings, return_index=True)
    codes = np.full(len(coords), MplPath.LINETO, dtype=np.uint8)
    first = np.r_[True, ring_idx[1:] != ring_idx[:-1]]
    last = np.r_[ring_idx[1:] != ring_idx[:-1], True]
    codes[first] = MplPath.MOVETO
    codes[last] = MplPath.CLOSEPOLY
    return MplPath(coords - np.asarray(offset), codes)


def load_plot_map(run: RunInfo, map_path: str | Path | None = None) -> Any:
    """The building map for the trajectory plot: ``map_path`` (``--map``), else run.json's map; loaded with
    the run's own map configuration. Returns None (with a warning) when there is no map or it cannot be read
    — the plot is then drawn without it."""
    path = map_path if map_path is not None else run.map
    if not path:
        return None
    if not Path(path).exists():
        log.warning("map %s not found; trajectory plot drawn without the map", path)
        return None
    from ..config import RunConfig, build_config

    try:
        cfg = build_config(dict(run.config), "config.yaml") if run.config else RunConfig()
        from .runner import load_maps

        building_map, _grid, _landmarks = load_maps(str(path), cfg)
    except (HybridlocError, ImportError, OSError, ValueError) as exc:
        log.warning("map %s could not be loaded (%s); trajectory plot drawn without the map", path, exc)
        return None
    if building_map is not None and run.crs and building_map.crs != run.crs:
        log.warning("map %s is in %s but the results in %s; map not drawn", path, building_map.crs, run.crs)
        return None
    return building_map


def _origin(metrics: Metrics) -> tuple[float, float]:
    xs, ys = [], []
    for t in metrics.per_frame.values():
        for cx, cy in (("gt_easting_m", "gt_northing_m"), ("easting_m", "northing_m")):
            x, y = t[cx].to_numpy(float), t[cy].to_numpy(float)
            ok = np.isfinite(x) & np.isfinite(y)
            xs.append(x[ok])
            ys.append(y[ok])
    x, y = np.concatenate(xs), np.concatenate(ys)
    if not len(x):
        return 0.0, 0.0
    return float(np.floor(x.min() / 100.0) * 100.0), float(np.floor(y.min() / 100.0) * 100.0)


def _truth(metrics: Metrics):
    """(frame, x, y, yaw) of the ground truth, from the first method that has it."""
    for t in metrics.per_frame.values():
        if t["has_truth"].any():
            s = t[t["has_truth"].to_numpy()]
            return (
                s["frame"].to_numpy(),
                s["gt_easting_m"].to_numpy(float),
                s["gt_northing_m"].to_numpy(float),
                s["gt_yaw_rad"].to_numpy(float),
            )
    return None


def _set_methods(metrics: Metrics) -> list[str]:
    return [m for m in order_methods(metrics.per_frame) if metrics.per_frame[m]["has_set"].any()]


def _save(fig: Figure, path: Path, tight: bool = False) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=DPI, **({"bbox_inches": "tight", "pad_inches": 0.15} if tight else {}))
    return path


def plot_trajectory(metrics: Metrics, path: Path, building_map: Any = None, every: int | None = None) -> Path:
    """Trajectory over the map with the feasible polygons of every ``every``-th frame (default: about 30
    polygons) and each method's estimates."""
    order = order_methods(metrics.per_frame)
    e0, n0 = _origin(metrics)
    crs = metrics.run.crs or "map frame"
    truth = _truth(metrics)
    # view: the truth, and the estimates near it (a diverged estimate tens of km away would shrink the
    # drive to a dot; it is left out of the view), the figure shaped like it
    xs, ys = [], []
    for t in metrics.per_frame.values():
        for cx, cy in (("gt_easting_m", "gt_northing_m"), ("easting_m", "northing_m")):
            x, y = t[cx].to_numpy(float), t[cy].to_numpy(float)
            ok = np.isfinite(x) & np.isfinite(y)
            xs.append(x[ok])
            ys.append(y[ok])
    x_all, y_all = np.concatenate(xs), np.concatenate(ys)
    if truth is not None and len(truth[1]):
        tx, ty = np.asarray(truth[1], float), np.asarray(truth[2], float)
        near = (x_all >= tx.min() - 50) & (x_all <= tx.max() + 50) & (y_all >= ty.min() - 50) & (y_all <= ty.max() + 50)
        x_all, y_all = x_all[near], y_all[near]
    set_methods = _set_methods(metrics)
    view = None
    aspect = 0.8
    if len(x_all):
        margin = 15.0
        view = (x_all.min() - margin, y_all.min() - margin, x_all.max() + margin, y_all.max() + margin)
        aspect = (view[3] - view[1]) / (view[2] - view[0])
    # no layout engine: a fixed-aspect axes with an outside legend, cropped by bbox_inches="tight"
    fig = Figure(figsize=(9.0, float(np.clip(9.0 * aspect, 3.5, 12.0)) + 1.0))
    ax = fig.add_subplot()
    if building_map is not None and view is not None:
        _draw_map(ax, building_map, view, (e0, n0))
    for m in set_methods:
        t = metrics.per_frame[m]
        sel = t[t["has_set"].to_numpy()]
        k = every or max(1, len(sel) // 30)
        p = polygons_path(sel["geometry"].to_numpy(object)[::k], (e0, n0))
        if p is not None:
            ax.add_patch(
                PathPatch(
                    p,
                    facecolor=color(m, order),
                    edgecolor=color(m, order),
                    alpha=0.18,
                    lw=0.8,
                    label=f"{display_name(m)} sets (1 frame in {k})"
                    if k > 1
                    else f"{display_name(m)} sets",
                )
            )
    if truth is not None:
        ax.plot(
            truth[1] - e0,
            truth[2] - n0,
            "-",
            color="black",
            lw=1.4,
            label="ground truth" + (" (SLAM reference)" if metrics.run.slam_reference else ""),
        )
    for m in order:
        t = metrics.per_frame[m]
        s = t[t["has_estimate"].to_numpy()]
        if len(s):
            ax.plot(
                s["easting_m"].to_numpy(float) - e0,
                s["northing_m"].to_numpy(float) - n0,
                ".",
                ms=3,
                color=color(m, order),
                label=display_name(m),
            )
    ax.set_aspect("equal", adjustable="box")
    if view is not None:
        ax.set_xlim(view[0] - e0, view[2] - e0)
        ax.set_ylim(view[1] - n0, view[3] - n0)
    ax.set_xlabel(f"easting − {e0:.0f} m ({crs})")
    ax.set_ylabel(f"northing − {n0:.0f} m")
    ax.set_title(_short_title(metrics, "Trajectory and feasible sets"))
    ax.grid(True, lw=0.3, alpha=0.5)
    ax.legend(loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize=8, markerscale=3)
    return _save(fig, path, tight=True)


def _draw_map(
    ax, building_map: Any, view: tuple[float, float, float, float], origin: tuple[float, float]
) -> None:
    window = shapely.box(*view)
    buildings = building_map.buildings
    if buildings:
        foot = np.asarray([b.footprint for b in buildings], dtype=object)
        foot = foot[shapely.intersects(foot, window)]
        p = polygons_path(foot, origin)
        if p is not None:
            ax.add_patch(PathPatch(p, facecolor="0.85", edgecolor="0.55", lw=0.5, label="buildings (map)"))
            return
    fac = building_map.facades
    idx = building_map.facades_near(*view) if len(fac) else np.zeros(0, dtype=np.int64)
    if len(idx):
        seg = np.stack([fac.a1[idx], fac.a2[idx]], axis=1) - np.asarray(origin)
        ax.add_collection(LineCollection(seg, colors="0.4", lw=0.8, label="walls (map)"))
    else:
        log.warning("the map has no building or wall within the trajectory's view; drawn without it")


def _short_title(metrics: Metrics, what: str) -> str:
    from .tables import title

    return f"{what}\n{title(metrics)}"


def plot_errors(metrics: Metrics, path: Path) -> Path:
    """Translation error (m) and signed, wrapped yaw error (deg) against the frame number."""
    order = order_methods(metrics.per_frame)
    fig = Figure(figsize=(10, 6), layout="constrained")
    ax_t, ax_y = fig.subplots(2, 1, sharex=True)
    for m in order:
        t = metrics.per_frame[m]
        s = t[t["has_truth"].to_numpy()]
        if not np.isfinite(s["err_t_m"].to_numpy(float)).any():
            continue
        f = s["frame"].to_numpy()
        ax_t.plot(f, s["err_t_m"].to_numpy(float), lw=0.9, color=color(m, order), label=display_name(m))
        ax_y.plot(f, np.rad2deg(s["err_yaw_rad"].to_numpy(float)), lw=0.9, color=color(m, order))
    ax_t.set_ylabel("translation error (m)")
    ax_y.set_ylabel("yaw error (deg, wrapped)")
    ax_y.axhline(0.0, color="0.3", lw=0.5)
    ax_y.set_xlabel("frame")
    ax_t.set_title(_short_title(metrics, "Errors over time"))
    for ax in (ax_t, ax_y):
        ax.grid(True, lw=0.3, alpha=0.5)
    ax_t.legend(fontsize=8, ncols=min(len(order), 6))
    return _save(fig, path)


def plot_set_size(metrics: Metrics, path: Path) -> Path | None:
    """Half the shorter / longer side of the minimum-area rectangle (m) and the orientation radius (deg)
    per frame for every method that writes sets; None when none does."""
    methods = _set_methods(metrics)
    if not methods:
        return None
    order = order_methods(metrics.per_frame)
    fig = Figure(figsize=(10, 7), layout="constrained")
    axes = fig.subplots(3, 1, sharex=True)
    for m in methods:
        t = metrics.per_frame[m]
        f = t["frame"].to_numpy()
        c = color(m, order)
        axes[0].plot(f, t["small_radius_m"].to_numpy(float), lw=0.9, color=c, label=display_name(m))
        axes[1].plot(f, t["large_radius_m"].to_numpy(float), lw=0.9, color=c)
        axes[2].plot(f, np.rad2deg(t["theta_radius_rad"].to_numpy(float)), lw=0.9, color=c)
    axes[0].set_ylabel("smaller side\nradius (m)")
    axes[1].set_ylabel("larger side\nradius (m)")
    axes[2].set_ylabel("orientation\nradius (deg)")
    axes[2].set_xlabel("frame")
    axes[0].set_title(_short_title(metrics, "Size of the feasible pose sets"))
    for ax in axes:
        ax.grid(True, lw=0.3, alpha=0.5)
        ax.set_ylim(bottom=0)
    axes[0].legend(fontsize=8)
    return _save(fig, path)


def plot_integrity(metrics: Metrics, path: Path) -> Path | None:
    """Stanford-style integrity diagram per set method: translation error against the protection radius.

    Points below the diagonal (error > radius) are misleading information: the truth is farther from the
    estimate than any point of the set, so the set missed it. None when no method has sets and truth.
    """
    methods = [m for m in _set_methods(metrics) if metrics.methods[m].integrity_frames > 0]
    if not methods:
        return None
    fig = Figure(figsize=(5.2 * len(methods), 5.0), layout="constrained")
    axes = np.atleast_1d(fig.subplots(1, len(methods), squeeze=False)[0])
    for ax, m in zip(axes, methods, strict=True):
        t = metrics.per_frame[m]
        s = t[(t["has_set"] & t["has_estimate"] & t["has_truth"]).to_numpy()]
        err = s["err_t_m"].to_numpy(float)
        pr = s["protection_radius_m"].to_numpy(float)
        top = float(max(err.max(), pr.max()) * 1.05) or 1.0
        bins = np.linspace(0.0, top, 60)
        _, _, _, img = ax.hist2d(err, pr, bins=[bins, bins], cmin=1, norm=LogNorm(), cmap="viridis")
        cbar = fig.colorbar(img, ax=ax, label="frames per bin", shrink=0.8)
        top_count = np.nanmax(img.get_array())
        ticks = [v for v in (1, 2, 5, 10, 20, 50, 100, 200, 500, 1000, 2000, 5000) if v <= top_count]
        cbar.set_ticks(ticks, labels=[str(v) for v in ticks])
        cbar.ax.yaxis.set_minor_formatter(NullFormatter())
        ax.plot([0, top], [0, top], "k-", lw=1.0)
        mi = int((err > pr).sum())
        n = len(err)
        box = {"facecolor": "white", "alpha": 0.85, "edgecolor": "none"}
        ax.text(
            0.03,
            0.97,
            f"error ≤ radius: {n - mi} ({100.0 * (n - mi) / n:.1f} %)",
            transform=ax.transAxes,
            va="top",
            fontsize=9,
            bbox=box,
        )
        ax.text(
            0.97,
            0.03,
            f"misleading (error > radius): {mi} ({100.0 * mi / n:.1f} %)",
            transform=ax.transAxes,
            ha="right",
            va="bottom",
            fontsize=9,
            color="darkred",
            bbox=box,
        )
        ax.set_xlim(0, top)
        ax.set_ylim(0, top)
        ax.set_aspect("equal")
        ax.set_xlabel("translation error (m)")
        ax.set_ylabel("protection radius (m)")
        ax.set_title(f"{display_name(m)}: {n} frames", fontsize=10)
    fig.suptitle(_short_title(metrics, "Integrity (Stanford diagram)"), fontsize=10)
    return _save(fig, path)


def plot_runtime(metrics: Metrics, path: Path) -> Path | None:
    """Mean time per frame of every method, stacked by its ``t_<stage>_s`` stages (rest = untimed): in
    seconds (left) and as shares of each method's time (right, so that fast methods' stages stay visible)."""
    order = [m for m in order_methods(metrics.methods) if metrics.methods[m].mean_runtime_s is not None]
    if not order:
        return None
    stages = list(dict.fromkeys(s for m in order for s in metrics.stages.get(m, ())))
    heights = np.array(
        [[metrics.methods[m].runtime_stages_s.get(st) or 0.0 for m in order] for st in stages]
    ).reshape(len(stages), len(order))
    total = np.array([metrics.methods[m].mean_runtime_s for m in order], dtype=float)
    rest = np.clip(total - heights.sum(axis=0), 0.0, None)
    parts = np.vstack([heights, rest[None, :]])
    labels = [*stages, "other / untimed"]
    colors = [f"C{i % 10}" for i in range(len(stages))] + ["0.8"]
    fig = Figure(figsize=(max(8.0, 2.2 * len(order) + 4), 5.0), layout="constrained")
    ax_s, ax_p = fig.subplots(1, 2)
    xs = np.arange(len(order))
    denom = np.where(parts.sum(axis=0) > 0, parts.sum(axis=0), 1.0)
    for ax, data in ((ax_s, parts), (ax_p, 100.0 * parts / denom)):
        bottom = np.zeros(len(order))
        for h, lab, c in zip(data, labels, colors, strict=True):
            if h.any():
                ax.bar(xs, h, bottom=bottom, color=c, label=lab, width=0.6)
            bottom += h
        ax.set_xticks(xs, [display_name(m) for m in order], rotation=20 if len(order) > 4 else 0)
        ax.grid(True, axis="y", lw=0.3, alpha=0.5)
    for x, v, top in zip(xs, total, parts.sum(axis=0), strict=True):
        ax_s.text(x, max(v, top), f"{v:.3g} s", ha="center", va="bottom", fontsize=9)
    ax_s.set_ylabel("mean time per frame (s)")
    highest = float(max(total.max(), parts.sum(axis=0).max()))
    ax_s.set_ylim(0, highest * 1.15 if highest > 0 else 1.0)
    ax_p.set_ylabel("share of the method's time (%)")
    ax_p.set_ylim(0, 100)
    ax_p.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    fig.suptitle(_short_title(metrics, "Runtime per stage"), fontsize=10)
    return _save(fig, path)


def plot_mae(metrics: Metrics, path: Path) -> Path | None:
    """Fusion paper Fig. 10: MAE in x and y per location and method, with standard-error bars; None when
    the estimates have no ``location`` column."""
    if not metrics.locations:
        return None
    methods = order_methods(metrics.locations)
    locs = sorted({loc.location for m in methods for loc in metrics.locations[m]})
    fig = Figure(figsize=(max(7.0, 1.6 * len(locs) * 2), 4.5), layout="constrained")
    axes = fig.subplots(1, 2, sharey=True)
    width = 0.8 / len(methods)
    order = order_methods(metrics.per_frame)
    for ax, axis in zip(axes, ("x", "y"), strict=True):
        for j, m in enumerate(methods):
            by = {e.location: e for e in metrics.locations[m]}
            val = np.array([getattr(by[lo], f"mae_{axis}_m") if lo in by else np.nan for lo in locs], float)
            se = np.array([getattr(by[lo], f"mae_{axis}_se_m") if lo in by else np.nan for lo in locs], float)
            pos = np.arange(len(locs)) - 0.4 + width * (j + 0.5)
            ax.bar(
                pos,
                np.nan_to_num(val),
                width=width,
                color=color(m, order),
                label=display_name(m),
                yerr=np.nan_to_num(se),
                capsize=3,
                error_kw={"lw": 0.8},
            )
        ax.set_xticks(np.arange(len(locs)), [f"location {lo}" for lo in locs])
        ax.set_title(f"{axis.upper()} position", fontsize=10)
        ax.grid(True, axis="y", lw=0.3, alpha=0.5)
    axes[0].set_ylabel("mean absolute error (m)")
    axes[0].legend(fontsize=8)
    fig.suptitle(_short_title(metrics, "MAE with standard-error bars"), fontsize=10)
    return _save(fig, path)


PLOT_FORMATS = ("png", "pdf", "svg")
"""File formats of the figures (``eval --plot-format``): raster PNG, or vector PDF / SVG for papers."""


def plot_components(metrics: Metrics, path: Path, building_map: Any = None) -> Path | None:
    """For each method with ``sets.csv`` (``hybrid-global``): its disjoint sets over the map in the frame with
    the most sets (the earliest such frame), each set labelled with its yaw arc, the truth as an arrow, the
    estimate as a dot. None when no method writes sets."""
    names = [m for m in order_methods(metrics.sets) if len(metrics.sets[m])]
    if not names:
        return None
    fig = Figure(figsize=(7.0 * len(names), 6.5), layout="constrained")
    axes = fig.subplots(1, len(names), squeeze=False)
    for ax, name in zip(axes[0], names, strict=True):
        sets = metrics.sets[name]
        counts = sets.groupby("frame").size()
        frame = int(counts.idxmax())
        rows = sets[sets["frame"] == frame]
        geoms = rows["geometry"].to_numpy(object)
        x0, y0, x1, y1 = shapely.total_bounds(geoms)
        pad = 0.15 * max(x1 - x0, y1 - y0, 20.0)
        view = (x0 - pad, y0 - pad, x1 + pad, y1 + pad)
        origin = (float(np.floor(view[0])), float(np.floor(view[1])))
        if building_map is not None:
            _draw_map(ax, building_map, view, origin)
        for k, (g, lo, hi) in enumerate(zip(geoms, rows["theta_lo_rad"], rows["theta_hi_rad"], strict=True)):
            p = polygons_path([g], origin)
            col = _CYCLE[k % len(_CYCLE)]
            ax.add_patch(PathPatch(p, facecolor=col, alpha=0.35, edgecolor=col, lw=1.0,
                                   label="sets" if k == 0 else None))
            c = g.representative_point()
            ax.annotate(f"{np.rad2deg(lo):.0f}°…{np.rad2deg(hi):.0f}°", (c.x - origin[0], c.y - origin[1]), fontsize=7,
                        ha="center")
        t = metrics.per_frame[name]
        row = t[t["frame"] == frame]
        if len(row) and row["has_truth"].iloc[0]:
            gx, gy, gyaw = (float(row[c].iloc[0]) for c in ("gt_easting_m", "gt_northing_m", "gt_yaw_rad"))
            ax.arrow(gx - origin[0], gy - origin[1], 4 * np.cos(gyaw), 4 * np.sin(gyaw), color="red", width=0.3,
                     label="truth")
        if len(row) and row["has_estimate"].iloc[0]:
            ax.plot(float(row["easting_m"].iloc[0]) - origin[0], float(row["northing_m"].iloc[0]) - origin[1], "k.",
                    ms=8, label="estimate")
        ax.set_xlim(view[0] - origin[0], view[2] - origin[0])
        ax.set_ylim(view[1] - origin[1], view[3] - origin[1])
        ax.set_aspect("equal")
        ax.set_xlabel(f"easting − {origin[0]:.0f} m")
        ax.set_ylabel(f"northing − {origin[1]:.0f} m")
        ax.set_title(f"{display_name(name)}: frame {frame}, {len(rows)} sets", fontsize=9)
        ax.grid(True, lw=0.3, alpha=0.5)
        ax.legend(loc="upper right", fontsize=7)
    fig.suptitle(_short_title(metrics, "Disjoint pose sets"), fontsize=9)
    return _save(fig, path)


def write_plots(
    metrics: Metrics, out_dir: Path, building_map: Any = None, every: int | None = None, fmt: str = "png"
) -> list[Path]:
    """Every figure that applies to these results into ``out_dir`` (created), as ``fmt`` files (one of
    :data:`PLOT_FORMATS`, matplotlib picks the backend from the suffix); returns the files written."""
    if fmt not in PLOT_FORMATS:
        raise ValueError(f"plot format {fmt!r}: expected one of {', '.join(PLOT_FORMATS)}")
    out_dir = Path(out_dir)
    made = [
        plot_trajectory(metrics, out_dir / f"trajectory.{fmt}", building_map, every),
        plot_errors(metrics, out_dir / f"errors.{fmt}") if _truth(metrics) is not None else None,
        plot_set_size(metrics, out_dir / f"set_size.{fmt}"),
        plot_integrity(metrics, out_dir / f"integrity.{fmt}"),
        plot_runtime(metrics, out_dir / f"runtime.{fmt}"),
        plot_mae(metrics, out_dir / f"mae.{fmt}"),
        plot_components(metrics, out_dir / f"components.{fmt}", building_map),
    ]
    return [p for p in made if p is not None]
