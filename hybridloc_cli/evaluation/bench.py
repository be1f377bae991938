"""``hybridloc bench``: wall and CPU time per frame of each method and of each of its stages.

A benchmark, not a timed test (DESIGN §2): it measures and prints; nothing fails on a slow machine. Three
suites:

* ``kitti`` — the real KITTI odometry seq. 00 scans (``kitti_odometry_seq00_drive0027``: frames 0–9,
  ~120 k points each, HDL-64E) through the seq-00 loader of ``configs/kitti_odometry_00.yaml`` (UTM, seeded
  ±5 m / ±10° priors, derived odometry). No building map of that area ships with the data, so the map is
  made from the SemanticKITTI building labels (class 50) of the same scans (:func:`label_building_map`):
  real facade geometry and counts for the timings, **not** a map to measure accuracy against.
* ``simulated`` — a small procedural scenario simulated on the fly (HDL-64, map error ``lod2``, odometry
  errors within 80 % of the bounds 2 % + 2 cm / 0.1° per step, as ``simulate --odometry-noise 0.02,0.02,0.1``
  and ``make reproduce``) into a temporary directory and read back through the runner like any scenario: the
  bounds ``scenario.yaml`` declares are the run's ``odometry.*``, as for ``hybridloc run DIR``.
* ``indoor`` — the fusion paper's targets on a short ``simulate-indoor`` drive (location A, one round trip):
  the EKF step with the images already decoded (and without the camera stage), QR detection per 640 × 480
  image, AMCL at 10 000 particles updating on every frame, and the ``indoor_all.yaml`` methods per frame.

A suite whose input data is absent (the real KITTI scans, their labels) is reported as not available
(``"skipped"``); a suite that raises is reported as ``"failed"`` with the error, beside the other suites'
timings, and ``hybridloc bench`` then exits 1 (:class:`BenchFailed`): a crash is never a skip.

Per method the first frame is reported apart (it builds likelihood tiles, corner maps, the first particle
set). Every method is fed the suite's consecutive frames in order, so the sequential ones run as in
``hybridloc run``: ``hybrid-track`` starts from its single-frame set at the first (warm-up) frame and from then
on carries the set with the odometry; its rows count the frames that started from the propagated set and the
re-initialisations (``counts``), and its target is ``hybrid``'s median on the same frames of the same suite
(issue 12: the tracker must not be slower than the single-frame method).

Times are ``time.perf_counter`` (wall) and ``time.process_time`` (CPU of this process, all its threads): on a
shared machine the wall time is inflated by other load, the CPU time much less; both are reported.

Library use::

    from hybridloc_cli.evaluation.bench import bench, render_text
    res = bench(frames=10)
    print(render_text(res))
"""

from __future__ import annotations

import os
import platform
import tempfile
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ConfigError, HybridlocError
from ..paths import configs_dir, data_root
from ..types import Frame

KITTI_CONFIG = configs_dir() / "kitti_odometry_00.yaml"
INDOOR_CONFIG = configs_dir() / "indoor_all.yaml"
KITTI_DIR = "kitti_odometry_seq00_drive0027"
SUITES = ("kitti", "simulated", "indoor")
OUTDOOR_METHODS = ("hybrid", "unbounded", "hybrid-track", "mcl", "ekf")
INDOOR_METHODS = ("ekf", "amcl", "iamcl")
BUILDING_CLASS = 50  # SemanticKITTI "building"
#: the simulated drive's odometry bounds FRAC, M, DEG (errors drawn within 80 % of them), as ``make reproduce``'s
SIM_ODOMETRY_BOUNDS = (0.02, 0.02, 0.1)
#: per method, the integer columns of its rows summed over the timed frames (how a sequential method ran)
FRAME_COUNTS: dict[str, tuple[str, ...]] = {"hybrid-track": ("propagated", "reinit")}


class BenchFailed(HybridlocError):
    """One or more suites raised; ``result`` holds the whole benchmark (the failed suites' ``"failed"``)."""

    def __init__(self, result: dict[str, Any]) -> None:
        self.result = result
        failed = {k: v["failed"] for k, v in result["suites"].items() if "failed" in v}
        super().__init__(
            "bench: suite(s) failed: " + "; ".join(f"{k}: {why}" for k, why in failed.items())
        )


@dataclass(frozen=True)
class Target:
    """A time budget of ours (``target_s``) and the paper's measurement (``paper_s``), per frame / call.

    ``relative_to``: the budget is that method's measured median in the same suite (wall against wall, CPU
    against CPU) instead of a fixed ``target_s``."""

    key: str
    label: str
    suite: str
    method: str
    target_s: float | None
    paper_s: float | None
    paper_note: str = ""
    relative_to: str | None = None


#: Our budgets (the brief of this project) beside the papers' measurements.
TARGETS = (
    Target(
        "hybrid",
        "hybrid per frame (HDL-64, real scans)",
        "kitti",
        "hybrid",
        0.025,
        0.098,
        "interval paper §VII-A, i7-9850H, Cepton Vista drive T_1",
    ),
    Target(
        "hybrid_sim",
        "hybrid per frame (HDL-64, simulated)",
        "simulated",
        "hybrid",
        0.025,
        0.098,
        "interval paper §VII-A",
    ),
    Target(
        "hybrid_track",
        "hybrid-track per frame (real scans), target ≤ hybrid's",
        "kitti",
        "hybrid-track",
        None,
        None,
        relative_to="hybrid",
    ),
    Target(
        "hybrid_track_sim",
        "hybrid-track per frame (simulated drive), target ≤ hybrid's",
        "simulated",
        "hybrid-track",
        None,
        None,
        relative_to="hybrid",
    ),
    Target(
        "mcl",
        "mcl per frame, 400 particles (real scans)",
        "kitti",
        "mcl",
        0.015,
        1.3,
        "interval paper §VII-A, MCL with 400 particles",
    ),
    Target(
        "mcl_sim",
        "mcl per frame, 400 particles (simulated)",
        "simulated",
        "mcl",
        0.015,
        1.3,
        "interval paper §VII-A",
    ),
    Target("ekf", "ekf per frame (real scans)", "kitti", "ekf", 0.005, None),
    Target("ekf_sim", "ekf per frame (simulated)", "simulated", "ekf", 0.005, None),
    Target(
        "indoor_ekf_step",
        "indoor EKF step (no image decoding, no camera stage)",
        "indoor",
        "ekf_step",
        0.002,
        None,
    ),
    Target(
        "indoor_ekf_frame",
        "indoor EKF per frame, images decoded, QR detection in",
        "indoor",
        "ekf_decoded",
        None,
        0.036,
        "fusion paper Table 2 (feature extraction to output)",
    ),
    Target("qr", "QR detection per 640 × 480 image", "indoor", "qr_detection", 0.030, None),
    Target(
        "amcl_10k",
        "AMCL update at 10 000 particles",
        "indoor",
        "amcl_10000",
        0.040,
        0.112,
        "fusion paper Table 2 (AMCL)",
    ),
    Target(
        "iamcl",
        "IAMCL per frame (indoor_all.yaml)",
        "indoor",
        "iamcl",
        None,
        2.09,
        "fusion paper Table 2 (IAMCL)",
    ),
)


# ------------------------------------------------------------------------------------------------------
# statistics
# ------------------------------------------------------------------------------------------------------
def _stats(values: Sequence[float]) -> dict[str, float | None]:
    a = np.asarray(values, dtype=float)
    if a.size == 0:
        return {"median": None, "mean": None, "p90": None, "n": 0}
    return {
        "median": float(np.median(a)),
        "mean": float(a.mean()),
        "p90": float(np.percentile(a, 90)),
        "n": int(a.size),
    }


def time_calls(fn: Callable[[Any], Any], items: Sequence[Any], repeat: int = 1) -> dict[str, Any]:
    """Wall and CPU time of ``fn(item)`` for every item (``repeat`` passes), in seconds."""
    wall, cpu = [], []
    for _ in range(repeat):
        for it in items:
            t0, c0 = time.perf_counter(), time.process_time()
            fn(it)
            wall.append(time.perf_counter() - t0)
            cpu.append(time.process_time() - c0)
    return {"calls": len(wall), "wall_s": _stats(wall), "cpu_s": _stats(cpu)}


def time_localizer(
    cls,
    ctx,
    frames: Sequence[Frame],
    repeat: int = 1,
    seed: int = 0,
    exclude_stages: Sequence[str] = (),
    counts: Sequence[str] = (),
) -> dict[str, Any]:
    """Run a localizer over ``frames`` in order (a fresh instance per pass) and time each ``process`` call.

    The first frame of each pass is reported apart (``first_frame_s``); the others give wall / CPU statistics,
    per-stage statistics of the method's own ``t_<stage>_s`` timings, and the status counts.
    ``exclude_stages``: also report ``step_s``, the wall time minus those stages (e.g. the camera stage).
    ``counts``: also report ``counts``, the sums of these integer columns of the rows (``Estimate.extra``) over
    the timed frames (e.g. ``hybrid-track``'s ``propagated`` and ``reinit``).
    """
    from ..methods.base import MethodContext

    wall, cpu, step, first = [], [], [], []
    stages: dict[str, list[float]] = {s: [] for s in cls.stages}
    status: dict[str, int] = {}
    summed = {c: 0 for c in counts}
    for r in range(repeat):
        run_ctx = MethodContext(**{**ctx.__dict__, "extra": dict(ctx.extra)})  # no cache shared across passes
        loc = cls(run_ctx, np.random.default_rng([seed, r]))
        for k, f in enumerate(frames):
            t0, c0 = time.perf_counter(), time.process_time()
            est = loc.process(f)
            dt, dc = time.perf_counter() - t0, time.process_time() - c0
            if k == 0:
                first.append(dt)
                continue
            wall.append(dt)
            cpu.append(dc)
            status[est.status] = status.get(est.status, 0) + 1
            for c in counts:
                summed[c] += int(est.extra.get(c, 0))
            for s in cls.stages:
                if s in est.stages:
                    stages[s].append(float(est.stages[s]))
            if exclude_stages:
                step.append(dt - sum(float(est.stages.get(s, 0.0)) for s in exclude_stages))
    out = {
        "frames_timed": len(wall),
        "first_frame_s": float(np.mean(first)) if first else None,
        "wall_s": _stats(wall),
        "cpu_s": _stats(cpu),
        "stages_s": {s: _stats(v) for s, v in stages.items() if v},
        "status": status,
    }
    if counts:
        out["counts"] = summed
    if exclude_stages:
        out["step_s"] = _stats(step)
        out["step_excludes"] = list(exclude_stages)
    return out


# ------------------------------------------------------------------------------------------------------
# suites
# ------------------------------------------------------------------------------------------------------
def label_building_map(
    frames: Sequence[Frame],
    labels: Sequence[np.ndarray],
    crs: str,
    map_cfg,
    resolution_m: float = 0.2,
    band_m: tuple[float, float] = (0.5, 4.5),
    mount_height_m: float = 1.73,
    min_hits: int = 2,
):
    """A building map from labelled scans at known poses (for timings only).

    The points labelled building (SemanticKITTI class 50) whose height above the ground under the sensor is
    in ``band_m`` are placed in the map frame with each frame's true 2D pose (level sensor assumed),
    rasterised at ``resolution_m`` (cells hit at least ``min_hits`` times are walls, the rest free) and
    traced into wall segments by :func:`~hybridloc_cli.maps.occupancy.walls_to_building_map`; of each thin
    wall's two outlines only the segments whose outward normal faces some sensor pose are kept. Facade
    bounds: ``map_cfg``'s.

    Parameters
    ----------
    frames : frames with ``truth`` (LiDAR pose, map frame) and ``scan.points`` (N, 3) in the LiDAR frame (m).
    labels : per frame (N,) uint32 SemanticKITTI labels (lower 16 bits: class).
    crs : the map frame's CRS (the frames' UTM zone).
    """
    from ..maps.occupancy import OccupancyGrid, walls_to_building_map

    pts = []
    for f, lab in zip(frames, labels, strict=True):
        p = np.asarray(f.scan.points)[:, :3]
        if len(lab) != len(p):
            raise ConfigError(f"frame {f.index}: {len(lab)} labels for {len(p)} points")
        h = p[:, 2] + mount_height_m
        keep = ((lab & 0xFFFF) == BUILDING_CLASS) & (h >= band_m[0]) & (h <= band_m[1])
        q = p[keep, :2]
        c, s = np.cos(f.truth.yaw), np.sin(f.truth.yaw)
        pts.append(
            np.column_stack([c * q[:, 0] - s * q[:, 1] + f.truth.x, s * q[:, 0] + c * q[:, 1] + f.truth.y])
        )
    xy = np.concatenate(pts)
    if len(xy) == 0:
        raise ConfigError("no building points in the labelled scans")
    x0, y0 = np.floor(xy.min(axis=0)) - 2.0
    cols = np.floor((xy[:, 0] - x0) / resolution_m).astype(np.int64)
    rows = np.floor((xy[:, 1] - y0) / resolution_m).astype(np.int64)
    h, w = int(rows.max()) + 3, int(cols.max()) + 3
    hits = np.bincount(rows * w + cols, minlength=h * w).reshape(h, w)
    prob = np.where(hits >= min_hits, 1.0, 0.0).astype(np.float32)
    grid = OccupancyGrid(
        prob,
        resolution_m,
        (float(x0), float(y0), 0.0),
        source="SemanticKITTI building labels",
        format="labels-raster",
    )
    bmap = walls_to_building_map(grid, min_segment_length_m=1.0, simplify_tolerance_m=0.3)
    # a thin wall blob has an outline on both sides: keep the segments whose outward normal faces a pose
    poses = np.array([[f.truth.x, f.truth.y] for f in frames])
    fac = bmap.facades
    mid = 0.5 * (fac.a1 + fac.a2)
    facing = np.einsum("fk,fpk->fp", fac.normal, poses[None, :, :] - mid[:, None, :]) > 0
    fac = fac.subset(np.flatnonzero(facing.any(axis=1)))
    fac = fac.with_bounds(float(map_cfg.pos_bound_m), float(np.deg2rad(map_cfg.angle_bound_deg)))
    return replace(
        bmap,
        crs=crs,
        source_crs=crs,
        facades=fac,
        source="SemanticKITTI building labels (class 50)",
        format="labels-raster",
    )


def _kitti_suite(data_root: Path, frames: int, repeat: int, methods: Sequence[str],
                 overrides: dict[str, Any]) -> dict[str, Any]:
    from ..datasets import dataset_crs, detect, open_dataset
    from ..methods import METHODS
    from ..methods.base import MethodContext
    from ..sensors import get_profile
    from .runner import config_for_run

    seq = data_root / KITTI_DIR
    if not (seq / "velodyne").is_dir():
        return {"skipped": f"{seq}/velodyne not found (set HYBRIDLOC_DATA or --data)"}
    _, cfg = config_for_run(KITTI_CONFIG, None, {"dataset.path": str(seq), **overrides})
    info = detect(seq)
    crs = dataset_crs(info, cfg)
    ds = open_dataset(info, cfg, crs, np.random.default_rng([cfg.seed, 0]))
    n = min(len(ds), frames + 1)
    every = [ds[i] for i in range(len(ds))]  # the map is made from every labelled scan, whatever ``frames``
    fr = every[:n]
    labels = []
    for f in every:
        p = seq / "labels" / f"{f.index:06d}.label"
        if not p.exists():
            return {"skipped": f"{p} not found: the label map needs the SemanticKITTI labels"}
        labels.append(np.fromfile(p, dtype=np.uint32))
    t0 = time.perf_counter()
    bmap = label_building_map(every, labels, crs, cfg.map)
    t_map = time.perf_counter() - t0
    ctx = MethodContext(cfg, get_profile("hdl64"), crs, frozenset(ds.provides), map=bmap)
    out: dict[str, Any] = {
        "description": "real KITTI seq. 00 scans (HDL-64E), map from their SemanticKITTI building labels",
        "frames_available": len(ds),
        "frames_used": n,
        "points_per_scan": int(np.mean([len(f.scan.points) for f in fr])),
        "map": {
            "facades": len(bmap.facades),
            "buildings": len(bmap.buildings),
            "build_s": t_map,
            "note": "made from the same scans: for timings, not for accuracy",
        },
        "methods": {},
    }
    for m in methods:
        if m not in OUTDOOR_METHODS:
            continue
        cls = METHODS[m]
        if not cls.applicable(ctx):
            out["methods"][m] = {"skipped": f"needs {', '.join(sorted(cls.requires))}"}
            continue
        out["methods"][m] = time_localizer(cls, ctx, fr, repeat, counts=FRAME_COUNTS.get(m, ()))
    return out


def _simulated_suite(frames: int, repeat: int, methods: Sequence[str], seed: int,
                     overrides: dict[str, Any]) -> dict[str, Any]:
    from ..config import load_config
    from ..config.simulation import load_simulation_config
    from ..methods import METHODS
    from ..simulation import simulate
    from .runner import prepare

    with tempfile.TemporaryDirectory(prefix="hybridloc-bench-") as tmp:
        scfg = load_simulation_config(
            None,
            {
                "frames": frames + 1,
                "sensor": "hdl64",
                "seed": seed,
                "map_error.model": "lod2",
                "city.blocks_x": 2,
                "city.blocks_y": 2,
                "odometry.bounds": list(SIM_ODOMETRY_BOUNDS),
            },
        )
        t0 = time.perf_counter()
        simulate(scfg, Path(tmp) / "scenario")
        t_sim = time.perf_counter() - t0
        inputs = prepare(Path(tmp) / "scenario", load_config(None, {"seed": seed, **overrides}), methods=["prior"])
        fr = [inputs.dataset[i] for i in inputs.frames]
        ctx = inputs.context
        out: dict[str, Any] = {
            "description": "procedural city (2 × 2 blocks), simulated HDL-64 with map error lod2, odometry "
            "errors within 80 % of its bounds",
            "frames_used": len(fr),
            "points_per_scan": int(np.mean([len(f.scan.points) for f in fr])),
            "simulate_s": t_sim,
            "map": {"facades": len(ctx.map.facades), "buildings": len(ctx.map.buildings)},
            # what the run trusts (``odometry.*``: the bounds scenario.yaml declares, unless ``--set odometry.…``)
            "odometry_bounds": ctx.config.odometry.model_dump(),
            "odometry_declared": (inputs.info.extra.get("config_defaults") or {}).get("odometry"),
            "methods": {},
        }
        for m in methods:
            if m not in OUTDOOR_METHODS:
                continue
            cls = METHODS[m]
            if not cls.applicable(ctx):
                out["methods"][m] = {"skipped": f"needs {', '.join(sorted(cls.requires))}"}
                continue
            out["methods"][m] = time_localizer(cls, ctx, fr, repeat, counts=FRAME_COUNTS.get(m, ()))
    return out


@dataclass(frozen=True)
class _DecodedCamera:
    """A camera frame whose images are already decoded (the bench's 'no image decoding')."""

    rgb_image: np.ndarray
    depth_image: np.ndarray
    intrinsics: Any
    extrinsics: Any

    def rgb(self) -> np.ndarray:
        return self.rgb_image

    def depth_m(self) -> np.ndarray:
        return self.depth_image


def _indoor_suite(frames: int, repeat: int, methods: Sequence[str], seed: int) -> dict[str, Any]:
    from ..methods import METHODS

    # the simulator, the methods and the configuration ship with hybridloc: their absence is a failure
    missing = [m for m in INDOOR_METHODS if m not in METHODS]
    if missing:
        raise HybridlocError(f"method(s) {', '.join(missing)} not in METHODS")
    from ..config import load_config
    from ..features.qr import detect_qr
    from ..simulation.indoor import IndoorSimConfig, simulate_indoor
    from .runner import prepare

    with tempfile.TemporaryDirectory(prefix="hybridloc-bench-") as tmp:
        d = Path(tmp) / "indoor"
        t0 = time.perf_counter()
        simulate_indoor(d, IndoorSimConfig(seed=seed, locations=("A",), repeats=1))
        t_sim = time.perf_counter() - t0
        cfg = load_config(INDOOR_CONFIG, {"seed": seed})
        inputs = prepare(d, cfg, methods=["ekf"])
        n = min(len(inputs.dataset), frames + 1)
        fr = [inputs.dataset[i] for i in range(n)]
        decoded = []
        for f in fr:
            cam = f.extras.get("camera")
            if cam is not None:
                cam = _DecodedCamera(cam.rgb(), cam.depth_m(), cam.intrinsics, cam.extrinsics)
                f = replace(f, extras={**f.extras, "camera": cam})
            decoded.append(f)
        images = [f.extras["camera"].rgb() for f in decoded if "camera" in f.extras]
        ctx = inputs.context
        out: dict[str, Any] = {
            "description": "simulate-indoor ubot-lab, location A, one round trip (RPLIDAR, RGB-D 640 × 480)",
            "frames_used": n,
            "simulate_s": t_sim,
            "methods": {},
        }
        if "ekf" in methods:
            out["methods"]["ekf_decoded"] = time_localizer(
                METHODS["ekf"], ctx, decoded, repeat, seed, exclude_stages=("camera",)
            )
            step = out["methods"]["ekf_decoded"]["step_s"]
            out["methods"]["ekf_step"] = {"wall_s": step, "note": "ekf per frame minus its camera stage"}
        if images:
            found = sum(bool(detect_qr(im)) for im in images)
            out["methods"]["qr_detection"] = {
                **time_calls(detect_qr, images, repeat),
                "image_shape": list(images[0].shape),
                "images_with_a_decoded_code": found,
            }
        else:
            out["methods"]["qr_detection"] = {"skipped": "no camera images in the frames used"}
        if "amcl" in methods:
            data = cfg.model_dump()
            data["amcl"].update(
                min_particles=10000,
                max_particles=10000,
                init_particles=10000,
                update_min_d=0.0,
                update_min_a=0.0,
            )
            from ..config import build_config
            from ..methods.base import MethodContext

            ctx10k = MethodContext(**{**ctx.__dict__, "config": build_config(data)})
            out["methods"]["amcl_10000"] = {
                **time_localizer(METHODS["amcl"], ctx10k, fr, repeat, seed),
                "note": "10 000 particles fixed (min = max), an update on every frame",
            }
        for m in ("ekf", "amcl", "iamcl"):
            if m in methods:
                out["methods"][m] = time_localizer(METHODS[m], ctx, fr, repeat, seed)
    return out


# ------------------------------------------------------------------------------------------------------
# the benchmark
# ------------------------------------------------------------------------------------------------------
def bench(
    frames: int = 10,
    methods: Sequence[str] | None = None,
    suites: Sequence[str] | None = None,
    repeat: int = 1,
    data: str | Path | None = None,
    seed: int = 0,
    progress: Callable[[str], None] | None = None,
    threads: int | None = None,
    raise_on_failure: bool = True,
    overrides: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Time every method (and stage) on each suite; returns a JSON-ready dict (see :func:`render_text`).

    Parameters
    ----------
    frames : timed frames per suite (one more is run first and reported apart; the KITTI suite has at most 9).
    methods : subset of hybrid, unbounded, hybrid-track, mcl, ekf, amcl, iamcl (default: all).
    suites : subset of kitti, simulated, indoor (default: all).
    repeat : passes over the frames (a fresh localizer each).
    data : data root (default: ``$HYBRIDLOC_DATA``, else ``../shared/data`` next to the repository).
    progress : called with a line when a suite starts.
    threads : ``hybrid.threads`` of the outdoor suites (None: the configuration's default, all cores; it is
        ``hybrid-track``'s too).
    raise_on_failure : raise :class:`BenchFailed` (carrying the result) when a suite raised; else return the
        result with that suite's ``"failed"``.
    overrides : dotted configuration keys for the outdoor suites (``bench --set``), e.g.
        ``{"hybrid.orientation_splits": 4}``; a key the configuration does not have is a ConfigError.
    """
    if frames < 1:
        raise ConfigError(f"--frames {frames}: expected at least 1")
    if repeat < 1:
        raise ConfigError(f"--repeat {repeat}: expected at least 1")
    known = tuple(dict.fromkeys(OUTDOOR_METHODS + INDOOR_METHODS))
    methods = list(methods) if methods else list(known)
    bad = [m for m in methods if m not in known]
    if bad:
        raise ConfigError(
            f"--methods: unknown method(s) {', '.join(bad)}; expected some of: {', '.join(known)}"
        )
    suites = list(suites) if suites else list(SUITES)
    bad = [s for s in suites if s not in SUITES]
    if bad:
        raise ConfigError(
            f"--suites: unknown suite(s) {', '.join(bad)}; expected some of: {', '.join(SUITES)}"
        )
    root = (
        Path(data)
        if data is not None
        else (data_root() or Path(os.environ.get("HYBRIDLOC_DATA") or "../shared/data"))
    )
    say = progress or (lambda s: None)
    overrides = dict(overrides or {})
    if threads is not None:
        overrides["hybrid.threads"] = int(threads)
    res: dict[str, Any] = {
        "machine": {
            "load_average_1min": os.getloadavg()[0],
            "cpus": os.cpu_count(),
            "python": platform.python_version(),
            "numpy": np.__version__,
            "platform": platform.platform(),
        },
        "settings": {"frames": frames, "repeat": repeat, "methods": methods, "suites": suites, "seed": seed,
                     "threads": threads, "overrides": overrides},
        "suites": {},
    }
    t_all = time.perf_counter()
    for s in suites:
        say(f"bench: {s} …")
        t0 = time.perf_counter()
        try:
            if s == "kitti":
                out = _kitti_suite(root, frames, repeat, methods, overrides)
            elif s == "simulated":
                out = _simulated_suite(frames, repeat, methods, seed, overrides)
            else:
                out = _indoor_suite(frames, repeat, methods, seed)
        except Exception as exc:  # noqa: BLE001 - reported as the suite's failure, raised below (BenchFailed)
            out = {"failed": f"{type(exc).__name__}: {exc}"}
            say(f"bench: {s} FAILED: {out['failed']}")
        out["seconds"] = time.perf_counter() - t0
        res["suites"][s] = out
    res["machine"]["load_average_1min_end"] = os.getloadavg()[0]
    res["seconds"] = time.perf_counter() - t_all
    res["targets"] = target_rows(res)
    if raise_on_failure and any("failed" in v for v in res["suites"].values()):
        raise BenchFailed(res)
    return res


def target_rows(res: Mapping[str, Any]) -> list[dict[str, Any]]:
    """Each :data:`TARGETS` entry with the measured median wall / CPU time (None = not available).

    A relative target (``relative_to``) takes that method's medians in the same suite as ``target_s`` (wall)
    and ``target_cpu_s`` (CPU); None when that method was not timed there."""
    rows = []
    for t in TARGETS:
        suite = res["suites"].get(t.suite) or {}
        m = (suite.get("methods") or {}).get(t.method) or {}
        wall = (m.get("wall_s") or {}).get("median")
        cpu = (m.get("cpu_s") or {}).get("median")
        target, target_cpu = t.target_s, t.target_s
        if t.relative_to is not None:
            ref = (suite.get("methods") or {}).get(t.relative_to) or {}
            target = (ref.get("wall_s") or {}).get("median")
            target_cpu = (ref.get("cpu_s") or {}).get("median")
        why = None
        if wall is None:
            why = (
                (f"suite failed: {suite['failed']}" if "failed" in suite else None)
                or suite.get("skipped")
                or m.get("skipped")
                or ("not run" if t.suite not in res["settings"]["suites"] else "not available")
            )
        rows.append(
            {
                "key": t.key,
                "what": t.label,
                "suite": t.suite,
                "wall_median_s": wall,
                "cpu_median_s": cpu,
                "target_s": target,
                "target_cpu_s": target_cpu,
                "relative_to": t.relative_to,
                "paper_s": t.paper_s,
                "paper_note": t.paper_note,
                "within_target": None if wall is None or target is None else bool(wall <= target),
                "within_target_cpu": None if cpu is None or target_cpu is None else bool(cpu <= target_cpu),
                "not_available": why,
            }
        )
    return rows


def _ms(v: float | None) -> str:
    return "–" if v is None else f"{1e3 * v:.2f}"


def _threads_text(threads: int | None) -> str:
    if threads is None or threads == 0:
        from numba import get_num_threads

        return f"all cores ({get_num_threads()} threads; --threads 1 for one)"
    return f"{threads} thread{'s' if threads > 1 else ''}"


def render_text(res: Mapping[str, Any]) -> str:
    """The benchmark as text tables (milliseconds)."""
    mc = res["machine"]
    lines = [
        f"hybridloc bench — {mc['platform']}, {mc['cpus']} CPUs, load average {mc['load_average_1min']:.2f} "
        f"(start) / {mc.get('load_average_1min_end', float('nan')):.2f} (end); {res['seconds']:.0f} s",
        "Times in ms per frame (first frame of each method excluded); wall = perf_counter, cpu = "
        "process_time (all threads).",
        f"hybrid/unbounded/hybrid-track: iHT on {_threads_text(res['settings'].get('threads'))}.",
        "",
    ]
    head = (
        f"{'suite / method':<28}{'n':>5}{'wall med':>10}{'mean':>9}{'p90':>9}{'cpu med':>10}{'mean':>9}"
        f"{'first':>9}"
    )
    for name, suite in res["suites"].items():
        if "failed" in suite:
            lines += [f"{name}: FAILED ({suite['failed']})", ""]
            continue
        if "skipped" in suite:
            lines += [f"{name}: not available ({suite['skipped']})", ""]
            continue
        extra = []
        if "points_per_scan" in suite:
            extra.append(f"{suite['points_per_scan']} points/scan")
        if "map" in suite:
            extra.append(f"map {suite['map']['facades']} facades")
        if "odometry_bounds" in suite:
            ob = suite["odometry_bounds"]
            extra.append(
                f"odometry bounds {100 * ob['trans_bound_frac']:g} % + {100 * ob['trans_bound_m']:g} cm / "
                f"{ob['yaw_bound_deg']:g}° per step"
            )
        lines += [
            f"{name}: {suite.get('description', '')}" + (f" ({', '.join(extra)})" if extra else ""),
            head,
        ]
        for m, t in suite["methods"].items():
            if "skipped" in t:
                lines.append(f"  {m:<26}not available ({t['skipped']})")
                continue
            w, c = t.get("wall_s") or {}, t.get("cpu_s") or {}
            n = t.get("frames_timed", t.get("calls", w.get("n", 0)))
            lines.append(
                f"  {m:<26}{n:>5}{_ms(w.get('median')):>10}{_ms(w.get('mean')):>9}{_ms(w.get('p90')):>9}"
                f"{_ms(c.get('median')):>10}{_ms(c.get('mean')):>9}{_ms(t.get('first_frame_s')):>9}"
            )
            for s, st in (t.get("stages_s") or {}).items():
                lines.append(
                    "    "
                    f"{'t_' + s:<24}{st['n']:>5}{_ms(st['median']):>10}{_ms(st['mean']):>9}"
                    f"{_ms(st['p90']):>9}"
                )
            if t.get("counts"):
                lines.append(
                    "    frames: " + ", ".join(f"{k} {v} of {n}" for k, v in t["counts"].items())
                )
        lines.append("")
    lines += [
        "Targets (median per frame / call, ms)",
        f"{'what':<62}{'wall':>9}{'cpu':>9}{'target':>9}{'paper':>9}  verdict",
    ]
    for r in res["targets"]:
        if r["not_available"]:
            verdict = f"not available: {r['not_available']}"
        elif r["within_target"] is None and r.get("relative_to"):
            verdict = f"no reference: {r['relative_to']} not timed in this suite"
        elif r["within_target"] is None:
            verdict = "no target (paper value for comparison)"
        else:
            verdict = (
                "within target"
                if r["within_target"]
                else ("over target" + (" (CPU within)" if r["within_target_cpu"] else ""))
            )
        lines.append(
            f"{r['what']:<62}{_ms(r['wall_median_s']):>9}{_ms(r['cpu_median_s']):>9}{_ms(r['target_s']):>9}"
            f"{_ms(r['paper_s']):>9}  {verdict}"
        )
    notes = [r for r in res["targets"] if r["paper_note"]]
    if notes:
        lines += ["", "Paper values: " + "; ".join(f"{r['key']}: {r['paper_note']}" for r in notes) + "."]
    return "\n".join(lines) + "\n"


__all__ = [
    "TARGETS",
    "BenchFailed",
    "Target",
    "bench",
    "label_building_map",
    "render_text",
    "target_rows",
    "time_calls",
    "time_localizer",
]
