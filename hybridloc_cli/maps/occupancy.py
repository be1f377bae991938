"""Occupancy grids: ROS map_server PGM + YAML, the CMU Wean Hall ``.dat`` map, grids built from laser logs,
and the conversion of occupied cells to wall segments (``types.Facades`` / ``BuildingMap``) so that the
facade-based methods (interval method, MCL/AMCL likelihood fields) run indoors.

Conventions
-----------
* :class:`OccupancyGrid` stores ``prob`` (H, W): P(occupied) in [0, 1], ``nan`` for unknown, with **row 0 at
  the lowest y** (the ROS ``nav_msgs/OccupancyGrid`` order, i.e. the PGM image flipped upside down).
* ``origin`` = (x, y, yaw): the map-frame pose (m, rad) of the lower-left corner of cell (row 0, col 0), as in
  map_server's YAML. The centre of cell (r, c) is ``origin_xy + R(yaw) · ((c + ½)·res, (r + ½)·res)``.
* The map frame of an occupancy grid is called ``"local"`` (run.json ``crs``).

ROS map_server semantics (``mode: trinary``, the default): for a pixel value v of a PGM with maxval 255,
``p = (255 − v) / 255`` (``negate: 0``) or ``p = v / 255`` (``negate: 1``); p > ``occupied_thresh`` is
occupied, p < ``free_thresh`` free, anything else unknown. ``mode: scale`` keeps p between the thresholds
(linearly) instead of marking it unknown; ``mode: raw`` takes v as the value in percent (0–100, other values
unknown). The alpha channel of images is not supported (PGM has none).
"""

from __future__ import annotations

import gzip
import logging
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np
import yaml

from ..errors import MapFormatError
from ..types import Building, BuildingMap, Facades

log = logging.getLogger(__name__)

LOCAL_CRS = "local"

# Cells darker than this probability (PGM grey 191 and darker) count as walls when a map looks resampled
# (see OccupancyGrid.wall_thresh and the Willow Garage PROVENANCE).
RESAMPLED_WALL_THRESH = 0.25


@dataclass(frozen=True)
class OccupancyGrid:
    """A 2D occupancy grid in a local metric map frame.

    Parameters
    ----------
    prob
        (H, W) float32, P(occupied) in [0, 1], ``nan`` = unknown; row 0 is the lowest y.
    resolution_m
        Cell edge length (m).
    origin
        (x m, y m, yaw rad): pose of the lower-left corner of cell (0, 0) in the map frame.
    occupied_thresh, free_thresh
        Trinary thresholds: p > occupied_thresh is occupied, p < free_thresh free.
    wall_thresh
        Threshold used for walls (ray casting, likelihood fields, wall segments). Equals ``occupied_thresh``
        unless the loader found the map resampled (walls grey) and lowered it; see :func:`read_ros_map`.
    source, format
        File it came from and its format name (``ros-map``, ``wean-dat``, ``log-reference``).
    """

    prob: np.ndarray
    resolution_m: float
    origin: tuple[float, float, float] = (0.0, 0.0, 0.0)
    occupied_thresh: float = 0.65
    free_thresh: float = 0.196
    wall_thresh: float | None = None
    source: str = ""
    format: str = "ros-map"
    warnings: tuple[str, ...] = field(default=())

    def __post_init__(self) -> None:
        if not isinstance(self.prob, np.ndarray) or self.prob.ndim != 2:
            raise ValueError(
                f"OccupancyGrid.prob: expected a 2D array, got {getattr(self.prob, 'shape', None)}"
            )
        if not self.resolution_m > 0:
            raise ValueError(f"OccupancyGrid.resolution_m: expected > 0, got {self.resolution_m}")
        if self.wall_thresh is None:
            object.__setattr__(self, "wall_thresh", float(self.occupied_thresh))

    # --- geometry -----------------------------------------------------------------------------------
    @property
    def shape(self) -> tuple[int, int]:
        """(H, W) = (rows along y, columns along x)."""
        return self.prob.shape  # type: ignore[return-value]

    @property
    def width_m(self) -> float:
        return self.shape[1] * self.resolution_m

    @property
    def height_m(self) -> float:
        return self.shape[0] * self.resolution_m

    @property
    def crs(self) -> str:
        return LOCAL_CRS

    def _rot(self) -> np.ndarray:
        c, s = np.cos(self.origin[2]), np.sin(self.origin[2])
        return np.array([[c, -s], [s, c]])

    def cell_to_world(self, rows, cols) -> np.ndarray:
        """Map-frame centres (..., 2) (m) of cells given by (fractional) row / column indices."""
        rows = np.asarray(rows, dtype=float)
        cols = np.asarray(cols, dtype=float)
        local = np.stack([(cols + 0.5) * self.resolution_m, (rows + 0.5) * self.resolution_m], axis=-1)
        return local @ self._rot().T + np.asarray(self.origin[:2])

    def world_to_cell(self, xy) -> tuple[np.ndarray, np.ndarray]:
        """Integer (rows, cols) of the cells containing map-frame points ``xy`` (..., 2) (m); may be outside
        the grid (check with :meth:`inside`)."""
        local = (np.asarray(xy, dtype=float) - np.asarray(self.origin[:2])) @ self._rot()
        cols = np.floor(local[..., 0] / self.resolution_m).astype(np.int64)
        rows = np.floor(local[..., 1] / self.resolution_m).astype(np.int64)
        return rows, cols

    def inside(self, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        h, w = self.shape
        return (rows >= 0) & (rows < h) & (cols >= 0) & (cols < w)

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """(min_x, min_y, max_x, max_y) of the grid's extent in the map frame (m)."""
        h, w = self.shape
        corners = np.array([[0, 0], [w, 0], [w, h], [0, h]], dtype=float) * self.resolution_m
        xy = corners @ self._rot().T + np.asarray(self.origin[:2])
        return (float(xy[:, 0].min()), float(xy[:, 1].min()), float(xy[:, 0].max()), float(xy[:, 1].max()))

    # --- semantics ----------------------------------------------------------------------------------
    @cached_property
    def occupied(self) -> np.ndarray:
        """(H, W) bool, p > occupied_thresh (map_server trinary semantics)."""
        with np.errstate(invalid="ignore"):
            return self.prob > self.occupied_thresh

    @cached_property
    def free(self) -> np.ndarray:
        """(H, W) bool, p < free_thresh."""
        with np.errstate(invalid="ignore"):
            return self.prob < self.free_thresh

    @cached_property
    def unknown(self) -> np.ndarray:
        """(H, W) bool, neither occupied nor free (includes ``nan``)."""
        return ~(self.occupied | self.free)

    @cached_property
    def walls(self) -> np.ndarray:
        """(H, W) bool, p > wall_thresh: the cells that reflect a laser beam."""
        with np.errstate(invalid="ignore"):
            return self.prob > self.wall_thresh

    def trinary(self) -> np.ndarray:
        """(H, W) int8 in ROS OccupancyGrid values: 100 occupied, 0 free, −1 unknown."""
        out = np.full(self.shape, -1, dtype=np.int8)
        out[self.free] = 0
        out[self.occupied] = 100
        return out

    def wall_points(self) -> np.ndarray:
        """(K, 2) map-frame centres (m) of the wall cells."""
        r, c = np.nonzero(self.walls)
        return self.cell_to_world(r, c)

    def distance_to_walls(self, max_distance_m: float | None = None) -> np.ndarray:
        """(H, W) Euclidean distance (m) from each cell centre to the nearest wall cell centre
        (scipy ``distance_transform_edt``), clamped at ``max_distance_m``; the likelihood field's table."""
        from scipy.ndimage import distance_transform_edt

        if not self.walls.any():
            d = np.full(self.shape, np.inf if max_distance_m is None else max_distance_m)
        else:
            d = distance_transform_edt(~self.walls) * self.resolution_m
        if max_distance_m is not None:
            d = np.minimum(d, max_distance_m)
        return d.astype(np.float32)

    def with_wall_thresh(self, wall_thresh: float) -> OccupancyGrid:
        return OccupancyGrid(
            self.prob,
            self.resolution_m,
            self.origin,
            self.occupied_thresh,
            self.free_thresh,
            float(wall_thresh),
            self.source,
            self.format,
            self.warnings,
        )

    # --- walls as facades -----------------------------------------------------------------------------
    def to_building_map(
        self,
        min_segment_length_m: float = 0.3,
        simplify_tolerance_m: float | None = None,
        min_blob_area_m2: float | None = None,
    ) -> BuildingMap:
        """Wall segments of the grid as a :class:`~hybridloc_cli.types.BuildingMap` (crs ``"local"``).

        See :func:`walls_to_building_map`.
        """
        return walls_to_building_map(self, min_segment_length_m, simplify_tolerance_m, min_blob_area_m2)


# ------------------------------------------------------------------------------------------------------
# ROS map_server
# ------------------------------------------------------------------------------------------------------
def _read_pgm(path: Path) -> np.ndarray:
    """Read a binary (P5) or ASCII (P2) PGM into (H, W) uint8/uint16 (image row 0 = top)."""
    import cv2

    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise MapFormatError(f"{path}: cannot read the map image (expected a PGM/PNG that OpenCV reads)")
    if img.ndim == 3:
        img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    return img


def read_ros_map(
    yaml_path: str | Path,
    occupied_thresh: float | None = None,
    free_thresh: float | None = None,
    wall_thresh: float | None = None,
) -> OccupancyGrid:
    """Read a ROS map_server map (YAML + image).

    Parameters
    ----------
    yaml_path
        The map's YAML (``image``, ``resolution``, ``origin``, ``negate``, ``occupied_thresh``,
        ``free_thresh``, optional ``mode``).
    occupied_thresh, free_thresh
        Override the YAML's thresholds.
    wall_thresh
        Probability above which a cell is a wall (laser-reflecting). Default: ``occupied_thresh``, except
        when the map looks **resampled** — fewer than 20 % of the cells darker than grey 191 pass
        ``occupied_thresh`` (the Willow Garage map: 527 of 8 635) — then 0.25 is used and a WARNING says so.

    Raises
    ------
    MapFormatError
        Missing or malformed YAML keys, unreadable image.
    """
    yaml_path = Path(yaml_path)
    try:
        meta = yaml.safe_load(yaml_path.read_text())
    except FileNotFoundError:
        raise MapFormatError(f"{yaml_path}: map YAML not found") from None
    except yaml.YAMLError as exc:
        raise MapFormatError(f"{yaml_path}: not valid YAML ({exc})") from None
    if not isinstance(meta, dict):
        raise MapFormatError(f"{yaml_path}: expected a map_server YAML mapping (image, resolution, origin)")
    for key in ("image", "resolution", "origin"):
        if key not in meta:
            raise MapFormatError(
                f"{yaml_path}: map_server YAML lacks {key!r} (expected image, resolution, origin)"
            )
    try:
        res = float(meta["resolution"])
        origin = tuple(float(v) for v in meta["origin"])
        negate = int(meta.get("negate", 0))
        occ_t = (
            float(meta.get("occupied_thresh", 0.65)) if occupied_thresh is None else float(occupied_thresh)
        )
        free_t = float(meta.get("free_thresh", 0.196)) if free_thresh is None else float(free_thresh)
    except (TypeError, ValueError):
        raise MapFormatError(
            f"{yaml_path}: resolution/origin/negate/thresholds must be numbers (origin: [x, y, yaw])"
        ) from None
    if len(origin) != 3 or res <= 0:
        raise MapFormatError(f"{yaml_path}: expected origin [x, y, yaw] and resolution > 0")
    mode = str(meta.get("mode", "trinary"))
    if mode not in ("trinary", "scale", "raw"):
        raise MapFormatError(f"{yaml_path}: mode {mode!r}: expected trinary, scale or raw")
    img_path = Path(str(meta["image"]))
    if not img_path.is_absolute():
        img_path = yaml_path.parent / img_path
    img = _read_pgm(img_path)
    maxval = 65535.0 if img.dtype == np.uint16 else 255.0
    v = np.flipud(img).astype(np.float64)  # row 0 = lowest y

    if mode == "raw":
        prob = np.where((v >= 0) & (v <= 100), v / 100.0, np.nan)
    else:
        p = v / maxval if negate else (maxval - v) / maxval
        if mode == "trinary":
            prob = np.where(p > occ_t, 1.0, np.where(p < free_t, 0.0, np.nan))
            prob_raw = p
        else:  # scale: keep intermediate values
            prob = np.where(p > occ_t, 1.0, np.where(p < free_t, 0.0, p))
            prob_raw = p
    warnings: list[str] = []
    if mode != "raw":
        # walls from the raw darkness, not from the trinary value, so that wall_thresh can be below occ_t
        n_occ = int((prob_raw > occ_t).sum())
        n_dark = int((prob_raw > RESAMPLED_WALL_THRESH).sum())
        if wall_thresh is None:
            wall_thresh = occ_t
            if n_dark > 0 and n_occ < 0.2 * n_dark and occ_t > RESAMPLED_WALL_THRESH:
                wall_thresh = RESAMPLED_WALL_THRESH
                msg = (
                    f"{yaml_path}: only {n_occ} cells pass occupied_thresh {occ_t:g} but {n_dark} are darker "
                    f"than grey 191 (map resampled, walls grey): using wall_thresh {RESAMPLED_WALL_THRESH:g} "
                    "for walls"
                )
                log.warning(msg)
                warnings.append(msg)
        # store P(occ) with the raw darkness where it marks walls; unknown stays nan
        prob = np.where(prob_raw > wall_thresh, np.maximum(prob_raw, np.nan_to_num(prob, nan=0.0)), prob)
    return OccupancyGrid(
        prob=prob.astype(np.float32),
        resolution_m=res,
        origin=origin,  # type: ignore[arg-type]
        occupied_thresh=occ_t,
        free_thresh=free_t,
        wall_thresh=wall_thresh,
        source=str(yaml_path),
        format="ros-map",
        warnings=tuple(warnings),
    )


def write_ros_map(grid: OccupancyGrid, yaml_path: str | Path) -> Path:
    """Write ``grid`` as map_server YAML + PGM (trinary: 0 occupied, 254 free, 205 unknown).

    The PGM goes next to the YAML with the same stem. Returns the YAML path.
    """
    import cv2

    yaml_path = Path(yaml_path)
    pgm = yaml_path.with_suffix(".pgm")
    img = np.full(grid.shape, 205, dtype=np.uint8)
    img[grid.free] = 254
    img[grid.occupied | grid.walls] = 0
    cv2.imwrite(str(pgm), np.flipud(img))
    meta = {
        "image": pgm.name,
        "resolution": float(grid.resolution_m),
        "origin": [float(v) for v in grid.origin],
        "negate": 0,
        "occupied_thresh": float(grid.occupied_thresh),
        "free_thresh": float(grid.free_thresh),
        "mode": "trinary",
    }
    yaml_path.write_text(yaml.safe_dump(meta, sort_keys=False))
    return yaml_path


# ------------------------------------------------------------------------------------------------------
# CMU Wean Hall (.dat, beesoft map format)
# ------------------------------------------------------------------------------------------------------
def read_wean_map(path: str | Path) -> OccupancyGrid:
    """Read the CMU Wean Hall map (``wean.dat`` or ``.dat.gz``, beesoft format).

    The file has 7 header lines (``robot_specifications->global_mapsize_x 8000`` … in cm,
    ``robot_specifications->resolution 10`` cm, ``global_map[0]: 800 800``) then 800 lines of 800 values,
    ``-1`` = unknown. The values are **P(free)** despite ``instruct.txt`` (corridors ≥ 0.9, thin wall outlines
    ≤ 0.1; see the data's PROVENANCE), so P(occupied) = 1 − value.

    Orientation, checked against the laser data: line i of the file is grid row ``799 − i`` (y = (799 − i) ·
    10 cm, the first line is the top of the map), value j of a line is column j (x) — the course's own reader
    (``np.flipud`` of the lines, then ``map[y, x]``). The mirror image (line i = row i) is the wrong one: an
    exhaustive search of the first 250 scans' odometry submap over the whole map, then a pose-tracking filter
    from each of the 5 best starts over the whole log, explains the scans far better in this orientation
    (mean per-beam log-likelihood of the best start 0.12 vs 0.03 on ``robotdata1``, 0.36 vs 0.23 on
    ``robotdata3``; in the mirror image the best ``robotdata3`` track casts beams through walls), and both
    logs then start at the same door (41.3 m, 40.0 m) heading ≈ 170°. ``tests/test_indoor_global.py``
    repeats the check with global AMCL (slow). A rotation of the map cannot be told from the data (the logs'
    odometry frame is arbitrary); origin (0, 0) is the lower-left corner of row 0, metres.
    """
    path = Path(path)
    opener = gzip.open if path.suffix == ".gz" else open
    try:
        with opener(path, "rt") as fh:
            header = [fh.readline() for _ in range(7)]
            values = np.loadtxt(fh, dtype=np.float32)
    except FileNotFoundError:
        raise MapFormatError(f"{path}: map file not found") from None
    except (OSError, ValueError) as exc:
        raise MapFormatError(f"{path}: cannot read a beesoft .dat map ({exc})") from None
    spec: dict[str, float] = {}
    size = None
    for line in header:
        parts = line.split()
        if len(parts) == 2 and parts[0].startswith("robot_specifications->"):
            spec[parts[0].split("->", 1)[1]] = float(parts[1])
        elif line.startswith("global_map[0]:") and len(parts) == 3:
            size = (int(parts[1]), int(parts[2]))
    if size is None or "resolution" not in spec:
        raise MapFormatError(
            f"{path}: expected beesoft header lines 'robot_specifications->resolution N' and "
            "'global_map[0]: SX SY'"
        )
    if values.ndim != 2 or values.shape != size:
        raise MapFormatError(f"{path}: expected {size[0]} rows of {size[1]} values, got {values.shape}")
    res_m = spec["resolution"] / 100.0
    # file line i → grid row (rows − 1 − i), value j → column j (see the docstring for how this was checked)
    pfree = values[::-1]
    prob = np.where(pfree < 0, np.nan, 1.0 - pfree).astype(np.float32)
    ox = spec.get("autoshifted_x", 0.0) / 100.0
    oy = spec.get("autoshifted_y", 0.0) / 100.0
    return OccupancyGrid(
        prob=prob,
        resolution_m=res_m,
        origin=(ox, oy, 0.0),
        occupied_thresh=0.65,
        free_thresh=0.196,
        wall_thresh=0.65,
        source=str(path),
        format="wean-dat",
    )


def read_occupancy(path: str | Path, **kw) -> OccupancyGrid:
    """Read any supported occupancy grid: a map_server YAML or a beesoft ``.dat[.gz]`` (chosen from the
    contents, not only the name)."""
    path = Path(path)
    if not path.is_file():
        raise MapFormatError(f"{path}: occupancy map not found")
    head = (gzip.open(path, "rb") if path.suffix == ".gz" else open(path, "rb")).read(256)
    text = head.decode("latin-1", errors="replace")
    if "robot_specifications" in text:
        return read_wean_map(path)
    if "image:" in text or "resolution:" in text:
        return read_ros_map(path, **kw)
    raise MapFormatError(
        f"{path}: not an occupancy map (expected a map_server YAML with image/resolution/origin or a beesoft "
        ".dat with robot_specifications header)"
    )


def looks_like_occupancy(path: str | Path) -> bool:
    """True when ``path`` is a map_server YAML or a beesoft map (cheap sniff for map detection)."""
    path = Path(path)
    if not path.is_file():
        return False
    try:
        opener = gzip.open if path.suffix == ".gz" else open
        with opener(path, "rb") as fh:
            text = fh.read(512).decode("latin-1", errors="replace")
    except OSError:
        return False
    return "robot_specifications" in text or ("image:" in text and "resolution:" in text)


# ------------------------------------------------------------------------------------------------------
# Grids built from scans and reference poses (log-odds)
# ------------------------------------------------------------------------------------------------------
def build_from_scans(
    poses: np.ndarray,
    ranges: np.ndarray,
    angles: np.ndarray,
    resolution_m: float = 0.05,
    max_range_m: float = 30.0,
    l_occ: float = 0.85,
    l_free: float = -0.4,
    l_clamp: float = 5.0,
    margin_m: float = 1.0,
    source: str = "",
) -> OccupancyGrid:
    """Occupancy grid from laser scans taken at known (reference) poses, by a log-odds update.

    Each beam marks the cells along its ray as free (``l_free``) and its end cell as occupied (``l_occ``);
    beams without a return (``inf``) or longer than ``max_range_m`` mark free space up to ``max_range_m``
    only.
    Rays are sampled every 0.7 cell, all beams of a chunk at once (a vectorised stand-in for Bresenham's line
    drawing that may skip a cell the ray only grazes), and accumulated with ``numpy.bincount``, each cell
    counted once per beam (its end cell once per scan).

    Parameters
    ----------
    poses
        (N, 3) laser poses (x m, y m, yaw rad) in the map frame.
    ranges
        (N, M) ranges (m), ``inf`` = no return.
    angles
        (M,) or (N, M) beam angles (rad) in the laser frame, counter-clockwise from its forward axis.
    """
    poses = np.asarray(poses, dtype=float)
    ranges = np.asarray(ranges, dtype=float)
    n, m = ranges.shape
    ang = np.broadcast_to(np.asarray(angles, dtype=float), (n, m))
    hit = np.isfinite(ranges) & (ranges <= max_range_m) & (ranges > 0)
    rr = np.where(hit, ranges, max_range_m)
    world_ang = poses[:, 2:3] + ang
    ex = poses[:, 0:1] + rr * np.cos(world_ang)
    ey = poses[:, 1:2] + rr * np.sin(world_ang)
    xs = np.concatenate([poses[:, 0], ex[hit]])
    ys = np.concatenate([poses[:, 1], ey[hit]])
    x0, y0 = xs.min() - margin_m, ys.min() - margin_m
    w = int(np.ceil((xs.max() + margin_m - x0) / resolution_m))
    h = int(np.ceil((ys.max() + margin_m - y0) / resolution_m))
    logodds = np.zeros((h, w), dtype=np.float32)
    step = 0.7 * resolution_m

    # free space: every beam sampled every 0.7 cell up to one cell short of its end, in chunks of beams
    # (np.repeat lays the variable-length rays end to end); a sample counts when it enters a new cell of
    # its beam
    hw = h * w
    lengths = np.maximum(rr - resolution_m, 0.0).ravel()
    counts = np.ceil(lengths / step).astype(np.int64)
    ang_flat = world_ang.ravel()
    free_hits = np.zeros(hw, dtype=np.int64)
    budget = 4_000_000
    b0 = 0
    cum = np.cumsum(counts)
    while b0 < len(counts):
        base = cum[b0 - 1] if b0 else 0
        b1 = int(np.searchsorted(cum, base + budget, side="right"))
        b1 = max(b1, b0 + 1)
        cnt = counts[b0:b1]
        tot = int(cnt.sum())
        if tot:
            seg = np.repeat(np.arange(b0, b1), cnt)
            starts = np.repeat(np.cumsum(cnt) - cnt, cnt)
            t = (np.arange(tot) - starts) * step
            k = seg // m
            px = poses[k, 0] + t * np.cos(ang_flat[seg])
            py = poses[k, 1] + t * np.sin(ang_flat[seg])
            c = np.floor((px - x0) / resolution_m).astype(np.int64)
            r = np.floor((py - y0) / resolution_m).astype(np.int64)
            ok = (r >= 0) & (r < h) & (c >= 0) & (c < w)
            flat = r * w + c
            new = np.ones(tot, dtype=bool)
            new[1:] = (flat[1:] != flat[:-1]) | (seg[1:] != seg[:-1])
            free_hits += np.bincount(flat[ok & new], minlength=hw)
        b0 = b1
    logodds += (l_free * free_hits).reshape(h, w).astype(np.float32)
    # end cells: once per scan
    ks, bs = np.nonzero(hit)
    hc = np.floor((ex[ks, bs] - x0) / resolution_m).astype(np.int64)
    hr = np.floor((ey[ks, bs] - y0) / resolution_m).astype(np.int64)
    ok = (hr >= 0) & (hr < h) & (hc >= 0) & (hc < w)
    keys = np.unique(ks[ok] * hw + hr[ok] * w + hc[ok])
    logodds += (l_occ * np.bincount(keys % hw, minlength=hw)).reshape(h, w).astype(np.float32)
    np.clip(logodds, -l_clamp, l_clamp, out=logodds)
    seen = logodds != 0
    p = 1.0 - 1.0 / (1.0 + np.exp(logodds))
    prob = np.where(seen, p, np.nan).astype(np.float32)
    return OccupancyGrid(
        prob=prob,
        resolution_m=resolution_m,
        origin=(float(x0), float(y0), 0.0),
        occupied_thresh=0.65,
        free_thresh=0.196,
        wall_thresh=0.65,
        source=source,
        format="log-reference",
    )


def rasterize_segments(
    a1: np.ndarray,
    a2: np.ndarray,
    bounds: tuple[float, float, float, float],
    resolution_m: float,
    thickness_m: float = 0.1,
    free_polygons=None,
    source: str = "",
) -> OccupancyGrid:
    """Occupancy grid of wall segments (the simulator's published map).

    Cells within ``thickness_m / 2`` of a segment are occupied, except those whose centre lies inside
    ``free_polygons`` (shapely geometry in the map frame: the rooms), which are free — so a wall's occupied
    cells lie on its material side and the free/occupied edge is within half a cell of the true surface.
    Everything else is unknown.
    """
    import cv2

    x0, y0, x1, y1 = bounds
    w = int(np.ceil((x1 - x0) / resolution_m))
    h = int(np.ceil((y1 - y0) / resolution_m))
    occ = np.zeros((h, w), dtype=np.uint8)
    free = np.zeros((h, w), dtype=np.uint8)
    shift = 4  # sub-pixel precision of cv2 drawing
    scale = (1 << shift) / resolution_m

    def to_px(p):
        return np.round((np.asarray(p) - [x0, y0]) * scale - 0.5 * (1 << shift)).astype(np.int64)

    if free_polygons is not None:
        import shapely

        # exactly the cells whose centre lies inside the free space (cv2.fillPoly would add its edge pixels)
        cx = x0 + (np.arange(w) + 0.5) * resolution_m
        cy = y0 + (np.arange(h) + 0.5) * resolution_m
        gx, gy = np.meshgrid(cx, cy)
        free = shapely.contains_xy(free_polygons, gx, gy).astype(np.uint8)
    thick = max(1, int(round(thickness_m / resolution_m)))
    for p, q in zip(to_px(a1), to_px(a2), strict=True):
        cv2.line(occ, tuple(int(v) for v in p), tuple(int(v) for v in q), 1, thickness=thick, shift=shift)
    prob = np.full((h, w), np.nan, dtype=np.float32)
    prob[occ.astype(bool)] = 1.0
    if free_polygons is not None:
        # cells whose centre is in free space are free: walls lie on the material side of each segment
        prob[free.astype(bool)] = 0.0
    else:
        prob[free.astype(bool) & ~occ.astype(bool)] = 0.0
    return OccupancyGrid(prob, resolution_m, (float(x0), float(y0), 0.0), source=source, format="ros-map")


# ------------------------------------------------------------------------------------------------------
# Occupancy → wall segments
# ------------------------------------------------------------------------------------------------------
def _miter_offset(xy: np.ndarray, dist: float) -> np.ndarray:
    """Vertices (K, 2) of a closed ring (no repeated last vertex) moved by ``dist`` to the right of the
    direction of travel, each edge parallel to itself (miter joins, limited to 2 × dist)."""
    d_next = np.roll(xy, -1, axis=0) - xy
    d_next /= np.maximum(np.linalg.norm(d_next, axis=1, keepdims=True), 1e-12)
    d_prev = np.roll(d_next, 1, axis=0)
    n_next = np.stack([d_next[:, 1], -d_next[:, 0]], axis=1)
    n_prev = np.stack([d_prev[:, 1], -d_prev[:, 0]], axis=1)
    m = n_prev + n_next
    denom = 1.0 + np.einsum("kd,kd->k", n_prev, n_next)
    scale = np.where(denom > 0.5, 1.0 / np.maximum(denom, 1e-12), 0.0)
    off = m * scale[:, None]
    bad = denom <= 0.5  # turns sharper than 120°: plain normal offset
    off[bad] = n_next[bad]
    return xy + dist * off


def _refined_polygon(contour: np.ndarray, approx: np.ndarray) -> np.ndarray | None:
    """Vertices (K, 2) of a Douglas–Peucker polygon refined to sub-cell accuracy: each edge is replaced by the
    total-least-squares line of the contour pixels it simplifies, each vertex by the intersection of its two
    edges' lines (kept as is where they are nearly parallel or the intersection moves it by > 2 cells).
    ``contour`` (N, 2) and ``approx`` (K, 2) in pixel coordinates (col, row)."""
    n, k = len(contour), len(approx)
    if k < 3:
        return approx.astype(float) if k else None
    key = {(int(c), int(r)): i for i, (c, r) in enumerate(contour)}
    idx = np.array([key.get((int(c), int(r)), -1) for c, r in approx])
    if np.any(idx < 0):
        return approx.astype(float)
    lines = []
    for e in range(k):  # a loop over the polygon's edges (tens), not over points
        i0, i1 = idx[e], idx[(e + 1) % k]
        seg = np.arange(i0, i1 + 1) if i1 >= i0 else np.r_[np.arange(i0, n), np.arange(0, i1 + 1)]
        pts = contour[seg].astype(float)
        c = pts.mean(axis=0)
        _, _, vt = np.linalg.svd(pts - c, full_matrices=False)
        lines.append((c, vt[0]))  # point on the line, direction
    out = approx.astype(float).copy()
    for v in range(k):
        (p1, d1), (p2, d2) = lines[v - 1], lines[v]
        a = np.array([d1, -d2]).T
        if abs(np.linalg.det(a)) < 0.1:  # nearly parallel edges: keep the DP vertex
            continue
        t = np.linalg.solve(a, p2 - p1)[0]
        q = p1 + t * d1
        if np.linalg.norm(q - out[v]) <= 2.0:
            out[v] = q
    return out


def walls_to_building_map(
    grid: OccupancyGrid,
    min_segment_length_m: float = 0.3,
    simplify_tolerance_m: float | None = None,
    min_blob_area_m2: float | None = None,
) -> BuildingMap:
    """Wall cells → straight wall segments with outward normals facing free space.

    Each 8-connected blob of wall cells (after a 3 × 3 morphological closing that bridges one-cell gaps) gives
    one :class:`~hybridloc_cli.types.Building` (footprint: its outer outline). Every contour of the blob —
    its outline and each hole (a room it encloses) — is traced by OpenCV ``findContours``, simplified by
    Douglas–Peucker (``approxPolyDP``, tolerance default 1.5 cells) and oriented so that the material is on
    the left of travel: outlines counter-clockwise, holes clockwise. Every edge's outward normal, ``(a2 −
    a1)``
    rotated by −90°, then points away from the material into the space a laser sees the wall from. The rings
    run through the centres of the boundary cells; each is moved half a cell towards free space (a miter
    offset, edges kept parallel) so that segments lie on the cells' outer edges, where the wall surface is.
    Contours are handled one by one (not as polygons with holes) because thin walls, one or two cells thick,
    make outline and hole nearly coincide and a polygon with holes invalid. Edges shorter than
    ``min_segment_length_m`` are dropped; blobs smaller than ``min_blob_area_m2`` (default 4 cells) skipped.

    Returns
    -------
    BuildingMap
        ``crs = "local"``, ``format = "occupancy-walls"``, one building per blob, facades in the map frame.
    """
    import cv2
    from shapely.geometry import Polygon

    res = grid.resolution_m
    tol_px = 1.5 if simplify_tolerance_m is None else simplify_tolerance_m / res
    min_area = 4 * res * res if min_blob_area_m2 is None else min_blob_area_m2
    mask = grid.walls.astype(np.uint8)
    mask = cv2.morphologyEx(mask, cv2.MORPH_CLOSE, np.ones((3, 3), np.uint8))
    padded = np.pad(mask, 1)  # contours of blobs touching the border stay closed
    n_lab, labels, stats, _ = cv2.connectedComponentsWithStats(padded, connectivity=8)
    contours, hierarchy = cv2.findContours(padded, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_NONE)
    buildings: list[Building] = []
    a1s: list[np.ndarray] = []
    a2s: list[np.ndarray] = []
    bidx: list[np.ndarray] = []
    if hierarchy is None:
        return BuildingMap(
            LOCAL_CRS,
            grid.source,
            "occupancy-walls",
            (),
            Facades(np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0, dtype=np.int64)),
            source_crs=LOCAL_CRS,
        )
    hier = hierarchy[0]

    def ring(cnt: np.ndarray, material_left_ccw: bool) -> np.ndarray | None:
        approx = _refined_polygon(cnt[:, 0, :], cv2.approxPolyDP(cnt, tol_px, True)[:, 0, :])
        if approx is None or len(approx) < 3:
            return None
        xy = grid.cell_to_world(approx[:, 1] - 1.0, approx[:, 0] - 1.0)
        area2 = np.sum(xy[:, 0] * np.roll(xy[:, 1], -1) - np.roll(xy[:, 0], -1) * xy[:, 1])
        ccw = area2 > 0
        if ccw != material_left_ccw:
            xy = xy[::-1]
        return _miter_offset(xy, 0.5 * res)

    for i, cnt in enumerate(contours):
        if hier[i][3] != -1:  # a hole: handled with its parent
            continue
        x, y = int(cnt[0, 0, 0]), int(cnt[0, 0, 1])
        blob_cells = int(stats[labels[y, x], cv2.CC_STAT_AREA]) if n_lab > 1 else len(cnt)
        if blob_cells * res * res < min_area:
            continue
        outline = ring(cnt, True)
        if outline is None:
            # a straight thin blob: its two farthest contour points make a wall seen from both sides
            pts = grid.cell_to_world(cnt[:, 0, 1] - 1.0, cnt[:, 0, 0] - 1.0)
            d = np.linalg.norm(pts[:, None] - pts[None], axis=2)
            j, k = np.unravel_index(np.argmax(d), d.shape)
            if d[j, k] < min_segment_length_m:
                continue
            outline = np.array([pts[j], pts[k]])
        rings = [outline]
        child = hier[i][2]
        while child != -1:
            h = ring(contours[child], False)
            if h is not None:
                rings.append(h)
            child = hier[child][0]
        b = len(buildings)
        fp = Polygon(outline) if len(outline) >= 3 else Polygon(np.vstack([outline, outline[::-1] + 1e-6]))
        if not fp.is_valid:
            fp = fp.buffer(0)
        buildings.append(Building(id=f"blob{i}", footprint=fp))
        for xy in rings:
            p, q = xy, np.roll(xy, -1, axis=0)
            if len(xy) == 2:  # the thin-blob line, both directions
                p, q = xy, xy[::-1]
            keep = np.linalg.norm(q - p, axis=1) >= min_segment_length_m
            a1s.append(p[keep])
            a2s.append(q[keep])
            bidx.append(np.full(int(keep.sum()), b, dtype=np.int64))
    if a1s:
        a1, a2, bi = np.concatenate(a1s), np.concatenate(a2s), np.concatenate(bidx)
    else:
        a1, a2, bi = np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0, dtype=np.int64)
    return BuildingMap(
        crs=LOCAL_CRS,
        source=grid.source,
        format="occupancy-walls",
        buildings=tuple(buildings),
        facades=Facades(a1, a2, bi),
        source_crs=LOCAL_CRS,
        warnings=grid.warnings,
    )


def wall_lines_to_building_map(
    grid: OccupancyGrid,
    min_length_m: float = 0.5,
    max_gap_m: float = 0.3,
    tolerance_cells: float = 1.5,
    min_cells: int = 6,
    min_free_share: float = 0.15,
) -> BuildingMap:
    """Straight walls fitted to the wall cells, each face that looks into free space a facade.

    A grid built from a laser log has dashed walls (1° beams a few metres away leave gaps between 5 cm cells);
    traced as contours (:func:`walls_to_building_map`) a wall becomes many short pieces at slightly different
    angles, both faces of every dash. Here OpenCV's probabilistic Hough transform (``HoughLinesP``, 0.25°,
    gaps up to ``max_gap_m`` bridged) proposes segments, longest first; each takes the unassigned wall cells
    within ``tolerance_cells`` of its line, is refitted to them by total least squares (three rounds), and is
    split where the cells along it leave a gap wider than ``max_gap_m``; pieces of ``min_cells`` cells and
    ``min_length_m`` become walls and their cells are assigned. Each wall gives one facade per face whose
    strip 1.5–6.5 cells beyond the outermost cells holds free cells (at least 2, and ``min_free_share`` of the
    other face's count: a wall between two rooms has two facades, the outer wall of a building one), on the
    cells' outer edge (outward normal towards the free side). One building per wall (its cells' rectangle).
    A loop over proposed segments (hundreds), each vectorised over the cells."""
    import cv2
    from shapely.geometry import Polygon

    res = grid.resolution_m
    rows, cols = np.nonzero(grid.walls)
    pts = grid.cell_to_world(rows, cols)
    mask = cv2.morphologyEx(grid.walls.astype(np.uint8), cv2.MORPH_CLOSE, np.ones((3, 3), np.uint8))
    segs = cv2.HoughLinesP(mask * 255, 1, np.pi / 720, max(4, int(round(0.2 / res))),
                           minLineLength=max(2, int(round(min_length_m / res))),
                           maxLineGap=max(1, int(round(max_gap_m / res))))
    walls: list[tuple] = []
    if segs is not None and len(pts):
        segs = segs.reshape(-1, 4).astype(float)  # (col, row) endpoints
        a = grid.cell_to_world(segs[:, 1], segs[:, 0])
        b = grid.cell_to_world(segs[:, 3], segs[:, 2])
        free = np.ones(len(pts), dtype=bool)
        tol = tolerance_cells * res
        for k in np.argsort(-np.linalg.norm(b - a, axis=1)):
            p0, u = a[k], b[k] - a[k]
            length = float(np.linalg.norm(u))
            if length <= 0.0:
                continue
            u = u / length
            for _ in range(3):  # take the cells near the line, refit the line to them
                q = pts - p0
                e, s_ = q @ np.array([-u[1], u[0]]), q @ u
                sel = free & (np.abs(e) <= tol) & (s_ >= -max_gap_m) & (s_ <= length + max_gap_m)
                if sel.sum() < min_cells:
                    break
                c = pts[sel].mean(axis=0)
                vt = np.linalg.svd(pts[sel] - c, full_matrices=False)[2][0]
                u = vt if vt @ u >= 0 else -vt
                along = (pts[sel] - c) @ u
                p0, length = c + along.min() * u, float(along.max() - along.min())
            n = np.array([-u[1], u[0]])
            q = pts - p0
            e, s_ = q @ n, q @ u
            sel = np.flatnonzero(free & (np.abs(e) <= tol) & (s_ >= -max_gap_m) & (s_ <= length + max_gap_m))
            if len(sel) < min_cells:
                continue
            sel = sel[np.argsort(s_[sel])]
            for part in np.split(sel, np.flatnonzero(np.diff(s_[sel]) > max_gap_m) + 1):
                if len(part) < min_cells:
                    continue
                s0, s1 = s_[part].min() - 0.5 * res, s_[part].max() + 0.5 * res
                if s1 - s0 < min_length_m:
                    continue
                free[part] = False
                # each face on the outer edge of the wall's cells — of nine in ten of them: a crossing wall's
                # corner cells inside the tolerance band must not push it out
                lo, hi = np.quantile(e[part], [0.1, 0.9])
                walls.append((p0, u, n, s0, s1, lo - 0.5 * res, hi + 0.5 * res))
    buildings: list[Building] = []
    a1s, a2s, bidx = [], [], []
    offsets = np.arange(1.5, 7.0, 1.0) * res
    for p0, u, n, s0, s1, e_lo, e_hi in walls:
        corners = [p0 + s0 * u + e_lo * n, p0 + s1 * u + e_lo * n, p0 + s1 * u + e_hi * n, p0 + s0 * u + e_hi * n]
        b = len(buildings)
        buildings.append(Building(id=f"wall{b}", footprint=Polygon(corners)))
        along = np.arange(s0 + 0.5 * res, s1, res)
        counts = []
        for side, edge in ((1.0, e_hi), (-1.0, e_lo)):
            probe = p0 + along[None, :, None] * u + (edge + side * offsets)[:, None, None] * n
            r, c = grid.world_to_cell(probe.reshape(-1, 2))
            inside = grid.inside(r, c)
            counts.append(int(np.count_nonzero(grid.free[r[inside], c[inside]])))
        for (side, edge), seen in zip(((1.0, e_hi), (-1.0, e_lo)), counts, strict=True):
            # a face looks into free space: free cells in the strip beyond it, not few against the other face's
            if seen < 2 or seen < min_free_share * max(counts):
                continue
            m1, m2 = p0 + s0 * u + edge * n, p0 + s1 * u + edge * n
            out = side * n  # the facade's outward normal is (a2 − a1) turned by −90°
            if (m2 - m1) @ np.array([-out[1], out[0]]) < 0:
                m1, m2 = m2, m1
            a1s.append(m1)
            a2s.append(m2)
            bidx.append(b)
    return BuildingMap(
        crs=LOCAL_CRS,
        source=grid.source,
        format="occupancy-walls",
        buildings=tuple(buildings),
        facades=Facades(np.array(a1s).reshape(-1, 2), np.array(a2s).reshape(-1, 2), np.array(bidx, dtype=np.int64)),
        source_crs=LOCAL_CRS,
        warnings=grid.warnings,
    )


#: shortest wall segment kept for occupancy maps (m); MapConfig.min_facade_length_m is meant for buildings
INDOOR_MIN_SEGMENT_M = 0.25


def load_occupancy(path: str | Path) -> OccupancyGrid:
    """The runner's entry point: :func:`read_occupancy`."""
    return read_occupancy(path)


def occupancy_to_building_map(grid: OccupancyGrid, map_cfg=None) -> BuildingMap:
    """Wall segments of ``grid`` (:func:`walls_to_building_map`, segments ≥ ``INDOOR_MIN_SEGMENT_M``; with
    ``map_cfg.occupancy_walls = "lines"`` :func:`wall_lines_to_building_map`) with the
    map bounds of ``map_cfg`` (a :class:`~hybridloc_cli.config.MapConfig`: ``pos_bound_m``,
    ``angle_bound_deg``) set on the facades."""
    if map_cfg is not None and map_cfg.occupancy_walls == "lines":
        bmap = wall_lines_to_building_map(grid)
    else:
        bmap = walls_to_building_map(grid, min_segment_length_m=INDOOR_MIN_SEGMENT_M)
    if map_cfg is None:
        return bmap
    from dataclasses import replace

    f = bmap.facades.with_bounds(float(map_cfg.pos_bound_m), float(np.deg2rad(map_cfg.angle_bound_deg)))
    return replace(bmap, facades=f)


__all__ = [
    "LOCAL_CRS",
    "INDOOR_MIN_SEGMENT_M",
    "load_occupancy",
    "occupancy_to_building_map",
    "OccupancyGrid",
    "read_ros_map",
    "write_ros_map",
    "read_wean_map",
    "read_occupancy",
    "looks_like_occupancy",
    "build_from_scans",
    "rasterize_segments",
    "walls_to_building_map",
    "wall_lines_to_building_map",
]
