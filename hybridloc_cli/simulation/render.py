"""``hybridloc show``: one frame's LiDAR points over the building map, with the true pose, the prior box and
the sensor's heading — for any dataset the loaders read (scenario directories, KITTI raw / odometry).

The points are placed with the frame's true pose (the prior's centre when the dataset has no truth), projected
onto the ground plane and coloured by their height in the sensor frame; the map's footprints are grey, its
facades black, so a look shows whether the points sit on the walls.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from ..errors import DatasetError

log = logging.getLogger(__name__)


def render_frame(
    dataset_path: str | Path,
    frame: int,
    out_path: str | Path,
    map_path: str | Path | None = None,
    view_radius_m: float = 60.0,
    max_points: int = 80_000,
    seed: int = 0,
    dpi: int = 130,
) -> Path:
    """Render frame ``frame`` of a dataset as a PNG.

    Parameters
    ----------
    dataset_path : a dataset directory (``datasets.detect``).
    frame : 0-based frame index.
    out_path : the PNG to write.
    map_path : building map; default: the dataset's own (scenario.yaml's ``map``).
    view_radius_m : half the side of the square shown, around the pose (m).
    max_points : at most this many points are drawn (an evenly spaced subset).
    seed : seeds what the loader derives (GNSS priors when the dataset ships none).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import shapely
    from matplotlib.collections import LineCollection
    from matplotlib.patches import Rectangle, Wedge

    from ..config import RunConfig
    from ..config.core import MapConfig
    from ..datasets import dataset_crs, detect, open_dataset
    from ..maps import load_map

    info = detect(dataset_path)
    cfg = RunConfig()
    mpath = Path(map_path) if map_path is not None else info.map_path
    bmap = None
    if mpath is not None:
        pos_b, ang_b = info.map_bounds if info.map_bounds is not None else (MapConfig().pos_bound_m, 0.0)
        bmap = load_map(mpath, config=MapConfig(pos_bound_m=pos_b, angle_bound_deg=ang_b))
    crs = bmap.crs if bmap is not None else dataset_crs(info, cfg)
    if crs is None:
        raise DatasetError(f"{dataset_path}: no map and no georeference; give --map FILE")
    ds = open_dataset(info, cfg, crs, np.random.default_rng(seed))
    if not 0 <= frame < len(ds):
        raise DatasetError(f"{dataset_path}: frame {frame} out of range (the dataset has {len(ds)} frames)")
    fr = ds[frame]
    pose = fr.truth
    if pose is None and fr.prior is not None:
        from ..types import Pose2

        pose = Pose2(fr.prior.x, fr.prior.y, fr.prior.yaw)
    if pose is None:
        raise DatasetError(f"{dataset_path}: frame {frame} has neither truth nor a prior to place the points")
    pts = fr.scan.points
    if len(pts) > max_points:
        pts = pts[:: int(np.ceil(len(pts) / max_points))]
    c, s = np.cos(pose.yaw), np.sin(pose.yaw)
    wx = pose.x + c * pts[:, 0] - s * pts[:, 1]
    wy = pose.y + s * pts[:, 0] + c * pts[:, 1]
    r = view_radius_m
    view = (pose.x - r, pose.y - r, pose.x + r, pose.y + r)

    fig, ax = plt.subplots(figsize=(8.5, 8))
    if bmap is not None:
        for b in bmap.buildings:
            if not shapely.intersects(b.footprint, shapely.box(*view)):
                continue
            for poly in shapely.get_parts(b.footprint):
                x, y = poly.exterior.xy
                ax.fill(np.asarray(x) - pose.x, np.asarray(y) - pose.y, color="0.85", zorder=1, lw=0)
        idx = bmap.facades_near(*view)
        segs = np.stack([bmap.facades.a1[idx], bmap.facades.a2[idx]], axis=1) - np.array([pose.x, pose.y])
        ax.add_collection(LineCollection(segs, colors="k", linewidths=0.8, zorder=2, label="map facades"))
    # ground returns (within 0.25 m of the lowest decile) light grey; everything else coloured by height
    z = pts[:, 2]
    z_ground = float(np.percentile(z, 10))
    low = z < z_ground + 0.25
    ax.scatter(
        wx[low] - pose.x, wy[low] - pose.y, s=0.15, color="0.55", zorder=3, lw=0, label="ground returns"
    )
    hi = np.flatnonzero(~low)
    hi = hi[np.argsort(z[hi])]
    sc = ax.scatter(
        wx[hi] - pose.x,
        wy[hi] - pose.y,
        c=z[hi],
        s=0.6,
        cmap="viridis",
        vmin=z_ground,
        vmax=max(float(np.percentile(z[hi], 99)) if len(hi) else 1.0, z_ground + 1.0),
        zorder=3,
        lw=0,
    )
    fig.colorbar(sc, ax=ax, shrink=0.8, label="height in the sensor frame (m)")
    if fr.prior is not None:
        p = fr.prior
        ax.add_patch(
            Rectangle(
                (p.x - p.pos_radius_m - pose.x, p.y - p.pos_radius_m - pose.y),
                2 * p.pos_radius_m,
                2 * p.pos_radius_m,
                fill=False,
                ec="tab:orange",
                lw=1.5,
                zorder=4,
                label="prior box",
            )
        )
        ax.add_patch(
            Wedge(
                (p.x - pose.x, p.y - pose.y),
                0.8 * p.pos_radius_m,
                np.rad2deg(p.yaw - p.yaw_radius_rad),
                np.rad2deg(p.yaw + p.yaw_radius_rad),
                color="tab:orange",
                alpha=0.25,
                zorder=4,
                label="prior yaw",
            )
        )
    L = 0.15 * r
    ax.annotate(
        "",
        xy=(L * c, L * s),
        xytext=(0, 0),
        arrowprops=dict(arrowstyle="-|>", color="tab:red", lw=2.5, mutation_scale=18),
        zorder=6,
    )
    ax.plot(
        [0], [0], "o", color="tab:red", ms=5, zorder=6, label="true pose, heading" if fr.truth else "prior"
    )
    ax.set_xlim(-r, r)
    ax.set_ylim(-r, r)
    ax.set_aspect("equal")
    ax.set_xlabel(f"easting − {pose.x:.1f} (m)")
    ax.set_ylabel(f"northing − {pose.y:.1f} (m)")
    ax.set_title(f"{ds.name} frame {frame} ({len(fr.scan)} points, {crs})", fontsize=10)
    ax.legend(loc="upper right", fontsize=8, markerscale=6)
    fig.tight_layout()
    out = Path(out_path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=dpi)
    plt.close(fig)
    return out
