"""The drive: a route along the street network, smoothed and offset into the right-hand lane, with a speed
profile (cruise speeds, curve limits, stops at junctions) sampled at the LiDAR rate.

Street networks come from OSM highways, the procedural grid, or — for CityGML, which has no streets — the
medial axis of the free space between buildings (Voronoi diagram of densely sampled footprint boundaries,
kept where the clearance to every building is large enough). The route is a random walk on the 2-core of that
graph (no dead ends, no U-turns) that prefers unvisited streets.
"""

from __future__ import annotations

from dataclasses import dataclass

import networkx as nx
import numpy as np
import shapely
from scipy.ndimage import gaussian_filter1d
from shapely.geometry import LineString, MultiLineString

from ..config.simulation import TrajectoryConfig
from ..errors import ConfigError


@dataclass(frozen=True)
class Trajectory:
    """Poses of the vehicle reference point (the IMU) at the frame times.

    ``t``: (N,) s from frame 0; ``xy``: (N, 2) map frame (m); ``yaw``: (N,) grid yaw (rad, unwrapped);
    ``speed``: (N,) m/s; ``yaw_rate``: (N,) rad/s; ``accel``: (N,) longitudinal m/s²; ``path``: the
    smoothed lane path (M, 2) it follows; ``s``: (N,) arc position on it (m); ``stopped``: (N,) bool.
    """

    t: np.ndarray
    xy: np.ndarray
    yaw: np.ndarray
    speed: np.ndarray
    yaw_rate: np.ndarray
    accel: np.ndarray
    path: np.ndarray
    s: np.ndarray
    stopped: np.ndarray


def street_graph(streets, buildings_union, clearance_m: float) -> nx.Graph:
    """Graph of street segments between junctions, without segments closer than ``clearance_m`` to a
    building; reduced to the 2-core of its largest component (every node has degree ≥ 2)."""
    lines = [LineString(s) for s in streets if len(s) >= 2]
    if not lines:
        return nx.Graph()
    noded = shapely.get_parts(shapely.line_merge(shapely.node(MultiLineString(lines))))
    g = nx.Graph()
    for seg in noded:
        if seg.length < 0.5:
            continue
        if buildings_union is not None and seg.distance(buildings_union) < clearance_m:
            continue
        c = np.asarray(seg.coords)
        a, b = tuple(np.round(c[0], 2)), tuple(np.round(c[-1], 2))
        if a == b:
            continue
        if g.has_edge(a, b) and g.edges[a, b]["length"] <= seg.length:
            continue
        g.add_edge(a, b, coords=c, length=seg.length)
    if g.number_of_nodes() == 0:
        return g
    core = nx.k_core(g, 2)
    if core.number_of_nodes() == 0:
        return core
    comp = max(
        nx.connected_components(core),
        key=lambda c: sum(core.edges[e]["length"] for e in core.subgraph(c).edges),
    )
    return nx.Graph(core.subgraph(comp))


def medial_axis(buildings_union, extent, spacing_m: float, clearance_m: float) -> list[np.ndarray]:
    """Centre lines of the free space between buildings ((K, 2) arrays, map frame).

    Points are sampled every ``spacing_m`` on each building's outline and on the border of ``extent``; the
    Voronoi ridges between points of *different* objects (two buildings, or a building and the border)
    approximate the medial axis of the corridors between them. Ridges closer than ``clearance_m`` to a
    building are dropped.
    """
    from scipy.spatial import Voronoi

    xmin, ymin, xmax, ymax = extent
    frame = shapely.box(xmin, ymin, xmax, ymax)
    objects = [frame.exterior] + [
        p.exterior for p in shapely.get_parts(buildings_union) if p.geom_type == "Polygon"
    ]
    sites, owner = [], []
    for k, ring in enumerate(objects):
        xy = shapely.get_coordinates(shapely.segmentize(ring, spacing_m))[:-1]
        sites.append(xy)
        owner.append(np.full(len(xy), k))
    pts = np.concatenate(sites)
    own = np.concatenate(owner)
    vor = Voronoi(pts)
    rp = np.asarray(vor.ridge_points)
    rv = np.asarray(vor.ridge_vertices)
    keep = (own[rp[:, 0]] != own[rp[:, 1]]) & np.all(rv >= 0, axis=1)
    segs = vor.vertices[rv[keep]]  # (M, 2, 2)
    lines = shapely.linestrings(segs)
    free = frame.buffer(-clearance_m).difference(buildings_union.buffer(clearance_m))
    kept = shapely.intersection(lines, free)
    kept = kept[~shapely.is_empty(kept)]
    merged = shapely.line_merge(shapely.union_all(kept))
    return [
        np.asarray(p.coords)
        for p in shapely.get_parts(merged)
        if p.geom_type == "LineString" and p.length > 0.5
    ]


def _route(g: nx.Graph, length_m: float, rng: np.random.Generator) -> tuple[np.ndarray, list[float]]:
    """A random walk of at least ``length_m`` on ``g`` → (polyline (K, 2), arc lengths of its junctions)."""
    nodes = sorted(g.nodes)
    cen = np.mean(np.array(nodes), axis=0)
    # start near the centre of the network, at a junction of streets lined with buildings when there is one
    d = np.linalg.norm(np.array(nodes) - cen, axis=1)
    lined = np.array([max((g.edges[n, m].get("lined", 1.0) for m in g.neighbors(n)), default=0.0) for n in nodes])
    d = d + 1000.0 * (lined < 0.5)
    near = np.argsort(d)[: max(3, len(nodes) // 4)]
    cur = nodes[int(rng.choice(near))]
    nbrs = sorted(g.neighbors(cur))
    nxt = nbrs[int(rng.integers(len(nbrs)))]
    visits: dict = {}
    pts = [np.asarray(cur)]
    junctions: list[float] = []
    total = 0.0
    prev = cur
    cur = nxt
    while True:
        e = g.edges[prev, cur]
        c = e["coords"]
        if np.linalg.norm(c[0] - np.asarray(prev)) > np.linalg.norm(c[-1] - np.asarray(prev)):
            c = c[::-1]
        pts.extend(c[1:])
        total += e["length"]
        key = (min(prev, cur), max(prev, cur))
        visits[key] = visits.get(key, 0) + 1
        if g.degree[cur] >= 3:
            junctions.append(total)
        if total >= length_m:
            break
        cand = sorted(n for n in g.neighbors(cur) if n != prev)
        if not cand:  # cannot happen on a 2-core, except for a 2-node multi-edge
            cand = [prev]
        din = np.asarray(cur) - np.asarray(prev)
        w = []
        for n in cand:
            cc = g.edges[cur, n]["coords"]
            first = cc[1] if np.linalg.norm(cc[0] - np.asarray(cur)) < 1e-6 else cc[-2]
            dout = first - np.asarray(cur)
            cosang = np.dot(din, dout) / (np.linalg.norm(din) * np.linalg.norm(dout) + 1e-12)
            k = (min(cur, n), max(cur, n))
            # prefer streets lined with buildings (a drive should see facades), then going straight
            lined = g.edges[cur, n].get("lined", 1.0)
            w.append((0.15 + lined) * (1.5 if cosang > 0.9 else 1.0) / (1.0 + 4.0 * visits.get(k, 0)))
        w = np.asarray(w) / np.sum(w)
        prev, cur = cur, cand[int(rng.choice(len(cand), p=w))]
    path = np.asarray(pts)
    keep = np.concatenate([[True], np.linalg.norm(np.diff(path, axis=0), axis=1) > 1e-6])
    return path[keep], junctions


def _resample(path: np.ndarray, step: float) -> tuple[np.ndarray, np.ndarray]:
    seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    ss = np.arange(0.0, s[-1], step)
    return np.column_stack([np.interp(ss, s, path[:, 0]), np.interp(ss, s, path[:, 1])]), ss


def fov_sectors(xy: np.ndarray, yaw: np.ndarray, azimuth_range_rad: tuple[float, float], radius_m: float,
                n_arc: int = 33) -> np.ndarray:
    """(N,) shapely polygons: each pose's field of view (the azimuth range about its heading, out to
    ``radius_m``; a full circle has no apex)."""
    a0, a1 = azimuth_range_rad
    ang = np.linspace(a0, a1, n_arc)
    arc = np.stack([xy[:, 0, None] + radius_m * np.cos(yaw[:, None] + ang),
                    xy[:, 1, None] + radius_m * np.sin(yaw[:, None] + ang)], axis=-1)
    if a1 - a0 < 2 * np.pi - 1e-9:
        arc = np.concatenate([xy[:, None, :], arc], axis=1)
    return shapely.polygons(arc)


def view_share(traj: Trajectory, buildings_union, azimuth_range_rad: tuple[float, float], radius_m: float) -> float:
    """Share of the frames whose field of view meets a building footprint."""
    return float(np.mean(shapely.intersects(buildings_union, fov_sectors(traj.xy, traj.yaw, azimuth_range_rad,
                                                                          radius_m))))


def plan_trajectory(
    streets,
    buildings_union,
    frames: int,
    cfg: TrajectoryConfig,
    rng: np.random.Generator,
    max_tries: int = 20,
    azimuth_range_rad: tuple[float, float] | None = None,
) -> Trajectory:
    """Plan a drive of ``frames`` frames at ``cfg.rate_hz`` along the streets.

    With a sensor narrower than 360° (``azimuth_range_rad``) and ``cfg.view_candidates`` > 1, that many valid
    routes are planned and the one with a building in the field of view in the most frames is driven (a
    forward-looking sensor on a street with buildings on one side, set back, sees none of them).

    Parameters
    ----------
    streets : sequence of (K, 2) street centre lines, map frame (m).
    buildings_union : shapely geometry of every building footprint (for the clearance), or None.
    frames : number of frames.
    cfg : trajectory parameters.
    rng : random generator.
    azimuth_range_rad : the sensor's horizontal field of view (min, max) about the heading, or None.

    Raises
    ------
    ConfigError
        When the street network has no cycle with enough clearance, or no route keeps ``min_clearance_m``.
    """
    dt = 1.0 / cfg.rate_hz
    g = street_graph(streets, buildings_union, cfg.min_clearance_m + cfg.lane_offset_m)
    if g.number_of_edges() == 0:
        raise ConfigError(
            "map: no street loop with enough clearance to the buildings "
            f"(≥ {cfg.min_clearance_m + cfg.lane_offset_m:.1f} m) for a drive"
        )
    if buildings_union is not None:
        # share of each street's points with a building within 25 m ("lined" streets are preferred)
        for _, _, e in g.edges(data=True):
            pts = shapely.points(e["coords"][:: max(1, len(e["coords"]) // 20)])
            e["lined"] = float(np.mean(shapely.distance(buildings_union, pts) < 25.0))
    need = frames * dt * cfg.speed_range_mps[1] + 80.0
    step = 0.25
    last_err = ""
    narrow = azimuth_range_rad is not None and azimuth_range_rad[1] - azimuth_range_rad[0] < 2 * np.pi - 1e-9
    wanted = cfg.view_candidates if narrow and buildings_union is not None else 1
    found: list[tuple[float, Trajectory]] = []
    for _ in range(max_tries if wanted == 1 else max(max_tries, 3 * wanted)):
        centre, junctions = _route(g, need, rng)
        # lane offset to the right; smooth the corners (a Gaussian along the arc ≈ fillets)
        line = LineString(centre)
        off = line.offset_curve(-cfg.lane_offset_m, join_style="mitre", mitre_limit=5.0)
        if off.geom_type != "LineString" or off.length < 0.8 * line.length:
            last_err = "lane offset broke the path"
            continue
        lane, _ = _resample(np.asarray(off.coords), step)
        sigma = 0.45 * cfg.turn_radius_m / step
        pad = int(4 * sigma)
        lane_p = np.concatenate([np.repeat(lane[:1], pad, 0), lane, np.repeat(lane[-1:], pad, 0)])
        smooth = gaussian_filter1d(lane_p, sigma, axis=0, mode="nearest")[pad:-pad]
        path, s = _resample(smooth, step)
        if buildings_union is not None:
            dmin = shapely.distance(buildings_union, shapely.points(path)).min()
            if dmin < cfg.min_clearance_m:
                last_err = f"route passes {dmin:.1f} m from a building"
                continue
        traj = _speed_profile(path, s, junctions, frames, dt, cfg, rng, line.length)
        if traj is None:
            last_err = "route too short"
            continue
        if wanted == 1:
            return traj
        found.append((view_share(traj, buildings_union, azimuth_range_rad, cfg.view_radius_m), traj))
        if len(found) == wanted:
            break
    if found:
        return max(found, key=lambda f: f[0])[1]  # the first of the best
    raise ConfigError(f"map: could not plan a {frames}-frame drive along the streets ({last_err})")


def _speed_profile(path, s, junctions, frames, dt, cfg, rng, centre_length):
    step = s[1] - s[0]
    head = np.unwrap(np.arctan2(np.gradient(path[:, 1]), np.gradient(path[:, 0])))
    kappa = np.abs(np.gradient(head, step))
    kappa = gaussian_filter1d(kappa, 2.0)
    # cruise speed changes at each junction; stops at some junctions
    scale = s[-1] / centre_length
    jpos = np.array([j * scale for j in junctions if 5.0 < j * scale < s[-1] - 5.0])
    bounds = np.concatenate([[0.0], jpos, [s[-1] + 1.0]])
    cruise = rng.uniform(*cfg.speed_range_mps, len(bounds) - 1)
    vmax = cruise[np.clip(np.searchsorted(bounds, s, side="right") - 1, 0, len(cruise) - 1)]
    vmax = np.minimum(vmax, np.sqrt(cfg.lateral_accel_mps2 / np.maximum(kappa, 1e-6)))
    stops = jpos[rng.random(len(jpos)) < cfg.stop_probability]
    # stop a few metres before the junction (at the stop line)
    stop_s = np.clip(stops - 6.0, 1.0, None)
    stop_idx = np.searchsorted(s, stop_s)
    stop_idx = stop_idx[stop_idx < len(s)]
    v = vmax.copy()
    v[stop_idx] = 0.0
    a = cfg.accel_mps2
    for i in range(1, len(v)):  # forward pass: acceleration limit (loop over path samples, not points)
        v[i] = min(v[i], np.sqrt(v[i - 1] ** 2 + 2 * a * step))
    for i in range(len(v) - 2, -1, -1):  # backward pass: deceleration limit
        v[i] = min(v[i], np.sqrt(v[i + 1] ** 2 + 2 * a * step))
    vm = 0.5 * (v[1:] + v[:-1])
    dts = step / np.maximum(vm, 1e-3)
    dts = np.minimum(dts, 2.0 * np.sqrt(2 * step / a))  # the interval that ends / starts at v = 0
    tt = np.concatenate([[0.0], np.cumsum(dts)])
    # dwell at each stop
    dwell = np.zeros(len(s))
    dwell[stop_idx] = rng.uniform(*cfg.stop_duration_s, len(stop_idx))
    cum = np.cumsum(dwell)
    t_arrive = tt + np.concatenate([[0.0], cum[:-1]])
    t_leave = tt + cum
    t_knots = np.stack([t_arrive, t_leave], axis=1).ravel()
    s_knots = np.repeat(s, 2)
    frame_t = np.arange(frames) * dt
    if frame_t[-1] > t_knots[-1]:
        return None
    sf = np.interp(frame_t, t_knots, s_knots)
    x = np.interp(sf, s, path[:, 0])
    y = np.interp(sf, s, path[:, 1])
    yaw = np.interp(sf, s, head)
    stopped = np.zeros(frames, bool)
    for ta, tl in zip(t_arrive[stop_idx], t_leave[stop_idx], strict=True):
        stopped |= (frame_t >= ta) & (frame_t <= tl)
    # velocities from the sampled poses (central differences of the continuous profile)
    eps = 1e-3
    s_p = np.interp(frame_t + eps, t_knots, s_knots)
    s_m = np.interp(np.maximum(frame_t - eps, 0.0), t_knots, s_knots)
    speed = (s_p - s_m) / (frame_t + eps - np.maximum(frame_t - eps, 0.0))
    yaw_rate = (np.interp(s_p, s, head) - np.interp(s_m, s, head)) / (
        frame_t + eps - np.maximum(frame_t - eps, 0.0)
    )
    accel = np.gradient(speed, dt) if frames > 1 else np.zeros(1)
    return Trajectory(frame_t, np.column_stack([x, y]), yaw, speed, yaw_rate, accel, path, sf, stopped)
